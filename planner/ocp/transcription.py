"""A transcribed NLP: its MX graph over the mapped interval function, index maps and bounds.

Scheme-independent: a scheme (:mod:`ffplan.planner.ocp.gauss`) provides the SX
function of one interval (constraint rows, interval costs) and the terminal
function; :func:`nlp_graph` maps the first over the N intervals and adds the
second and the weighted costs; :class:`Transcription` holds the result and
turns a request's numbers into bounds through the terms
(:mod:`ffplan.planner.ocp.terms`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ffplan.planner.costs import WEIGHT_KEYS
from ffplan.planner.ocp.assembly import interval_inputs
from ffplan.planner.ocp.structure import OCP, OCPStructure, TimeHorizon
from ffplan.planner.ocp.terms import TermSet
from ffplan.planner.ocp.variables import Variables

__all__ = ["Transcription", "nlp_graph", "objective"]

INF = np.inf


def objective(csum, w, T, terms: TermSet):
    """``f = sum_i w_i C_i + sum_d w_d T``: the interval costs summed over the intervals
    (``csum``, in ``terms.cost_names`` order) and the duration costs, weighted by the
    weight parameters ``w`` (:data:`WEIGHT_KEYS` order)."""
    parts = [w[WEIGHT_KEYS.index(t.name)] * csum[i] for i, t in enumerate(terms.costs)]
    parts += [w[WEIGHT_KEYS.index(t.name)] * T for t in terms.duration_costs]
    if not parts:
        return ca.MX(0)
    f = parts[0]
    for part in parts[1:]:
        f = f + part
    return f


def nlp_graph(var: Variables, lay: dict, time: TimeHorizon, interval: ca.Function,
              terminal: ca.Function, terms: TermSet):
    """``(x, p, f, g, csum)`` (MX): the NLP over the interval function mapped over the
    intervals and the terminal function at the last knot; ``csum`` the unweighted
    interval costs summed over the intervals (ncost,)."""
    N = var.N
    X = ca.MX.sym("x", var.nx)
    P = ca.MX.sym("p", lay["_size"].stop)
    XK, UK = var.split(X)
    T = time.final_time(X, P, lay)
    G, C = interval.map(N)(*interval_inputs(XK, UK, T, P, lay, N))
    g = ca.vertcat(ca.vec(G), terminal(XK[:, N], P))
    csum = ca.sum2(C)
    return X, P, objective(csum, P[lay["w"]], T, terms), g, csum


@dataclass
class Transcription:
    """A transcribed NLP: symbols, expressions, index maps and bound builders.

    Attributes:
        structure: the :class:`~ffplan.planner.ocp.structure.OCPStructure`.
        x, p: decision variables (nx,) and parameters (np,) (MX).
        f: objective; g: constraints (ng,).
        idx: name -> integer index array of the variables: ``q``, ``qd`` (N+1, n),
            ``att`` (N+1, 0|1|4), ``u`` (N, n), ``qn`` (N, 2nM), ``vb`` (N, nb*M),
            ``s`` (N, nodes*nb), ``T`` (0|1,).
        gidx: constraint group name -> integer index array into g.
        terms: the :class:`~ffplan.planner.ocp.terms.TermSet` of the NLP.
        cost_terms: ``Function(x, p) -> unweighted interval costs`` in ``terms.cost_names``
            order.
        step_att: ``(q, qd, u, h, att) -> att_next`` (free-floating).
        node_values: ``(q, qd, u, h) -> (vb (nb, M), wrench (nb, nodes))``.
        hess_lag, jac_g, grad_f: the assembled derivatives (:mod:`ffplan.planner.ocp.assembly`).
        mapped: ``step_att`` / ``node_values`` over all intervals (one call each), cached by
            their users (:mod:`ffplan.planner.planning.guess`).
        derivatives: ``{"hessian", "jacobian"}``: ``"interval"`` (assembled, passed to
            nlpsol) or ``"casadi"`` (nlpsol's own).
        compile_parts: the symbolic parts kept while the compiled derivatives are built in
            the background (:func:`ffplan.planner.ocp.gauss.with_compiled`), else None.
    """

    structure: OCPStructure
    x: ca.MX
    p: ca.MX
    f: ca.MX
    g: ca.MX
    idx: dict
    gidx: dict
    terms: TermSet
    cost_terms: ca.Function | None = None
    step_att: ca.Function | None = None
    node_values: ca.Function | None = None
    hess_lag: ca.Function | None = None
    jac_g: ca.Function | None = None
    grad_f: ca.Function | None = None
    hess_parts: tuple = ()
    derivatives: dict = field(default_factory=lambda: {"hessian": "interval",
                                                       "jacobian": "interval"})
    info: dict = field(default_factory=dict)
    mapped: dict = field(default_factory=dict)   # helpers over all intervals, built on first use
    compile_parts: object = None   # gauss.CompileParts while compiled derivatives are built

    @property
    def nx(self) -> int:
        return int(self.x.numel())

    @property
    def ng(self) -> int:
        return int(self.g.numel())

    @property
    def cost_names(self) -> tuple[str, ...]:
        """Names of the outputs of :attr:`cost_terms`."""
        return self.terms.cost_names

    def bounds(self, ocp: OCP):
        """``(lbx, ubx, lbg, ubg)`` for one request (numpy, shapes (nx,), (ng,))."""
        lbx = np.full(self.nx, -INF)
        ubx = np.full(self.nx, INF)
        for b in self.terms.bounds:
            b.apply(lbx, ubx, self.idx, ocp)
        lbg = np.zeros(self.ng)
        ubg = np.zeros(self.ng)
        for name, ii in self.gidx.items():
            lbg[ii], ubg[ii] = self.terms.constraint(name).bounds(ocp, len(ii))
        return lbx, ubx, lbg, ubg

    def equality_mask(self) -> list[bool]:
        """Which constraints are equalities (fixed by the structure; fatrop needs it)."""
        eq = np.ones(self.ng, dtype=bool)
        for name, ii in self.gidx.items():
            eq[ii] = self.terms.constraint(name).equality
        return eq.tolist()

    def solver_options(self) -> dict:
        """nlpsol options of this NLP: the assembled Hessian, Jacobian and gradient when
        :attr:`derivatives` asks for them."""
        out = {}
        if self.derivatives.get("hessian") == "interval" and self.hess_lag is not None:
            out["hess_lag"] = self.hess_lag
        if self.derivatives.get("jacobian") == "interval":
            if self.jac_g is not None:
                out["jac_g"] = self.jac_g
            if self.grad_f is not None:
                out["grad_f"] = self.grad_f
        return out

    def pack(self, guess: dict) -> np.ndarray:
        """Initial point from a dict of arrays keyed like :attr:`idx` (missing -> 0)."""
        x = np.zeros(self.nx)
        for k, ii in self.idx.items():
            if k in guess and guess[k] is not None and ii.size:
                x[ii] = np.broadcast_to(np.asarray(guess[k], dtype=float), ii.shape)
        return x

    def carried_multipliers(self, other: "Transcription", lam_g) -> np.ndarray:
        """``lam_g`` of a point of ``other`` (another structure of the same problem) laid out
        for this NLP: each constraint group both have with the same number of rows keeps its
        multipliers, the others start at 0. Shape (ng,)."""
        lam_g = np.asarray(lam_g, dtype=float).ravel()
        out = np.zeros(self.ng)
        for name, ii in self.gidx.items():
            jj = other.gidx.get(name)
            if jj is not None and len(jj) == len(ii):
                out[ii] = lam_g[jj]
        return out

    def unpack(self, x) -> dict:
        """Solution arrays keyed like :attr:`idx` from a variable vector."""
        x = np.asarray(x, dtype=float).ravel()
        return {k: x[ii] for k, ii in self.idx.items()}
