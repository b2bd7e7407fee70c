"""Exact double integrator + Gauss–Legendre attitude quadrature (planar) / Gauss–Magnus steps (spatial).

Why this scheme (and not RK4 multiple shooting or generic collocation):

* **Joints: exact.**  The control is a piecewise-constant joint acceleration
  ``u_k`` on N intervals of length ``h = T/N``; ``q, qd`` at the knots obey
  the exact double integrator ``q_{k+1} = q_k + h qd_k + h^2/2 u_k``,
  ``qd_{k+1} = qd_k + h u_k`` (linear equalities, no integration error).
  Inside an interval ``q(tau) = q_k + qd_k tau + u_k tau^2 / 2`` *is* the
  cubic Hermite interpolant of the two knots, which is how the plan JSON
  defines the trajectory between knots: the plan replays exactly.
* **Attitude: a quadrature, not an ODE.**  The base angular velocity
  ``omega(q, qd)`` depends on the joint path only (eq. 8, 19), so over one
  interval the planar attitude change is ``int omega dt``, evaluated with
  ``nodes``-point Gauss–Legendre quadrature at the exact ``q(tau), qd(tau)``
  (order ``2 nodes``).  A spatial attitude is a
  rotation, ``R' = R [omega]x`` with body-frame omega: each interval is
  split into ``substeps`` Lie-group steps of the 4th-order two-point Gauss
  Magnus method ``Omega = hs/2 (w1 + w2) + sqrt(3) hs^2 / 12 (w1 x w2)``
  (w1 at the earlier node), ``quat_{i+1} = quat_i (x) exp(Omega)``, which
  keeps the quaternion of unit norm by construction.
* **Base rate in closed form by default** (:class:`~ffplan.planner.ocp.blocks.Blocks`),
  substituted at the nodes; the lifted alternatives are described in
  :mod:`ffplan.planner.ocp.structure`.
* **Base position: none.**  The CM is fixed (zero momentum), so positions in
  W follow from the attitude.
* **Fuel (free-flying): exact L1 with slacks.**  At the Gauss nodes of every
  interval the jet wrench ``w`` is bounded by slacks ``s >= +-w`` and the cost
  is ``sum h weights s``, a smooth NLP whose optimum has ``s = |w|``.

Construction.  The terms of the structure (:mod:`ffplan.planner.ocp.terms`) emit
their expressions on the symbols of one interval (:class:`Interval`) or of the
final knot (:class:`Terminal`); they are stacked into one SX function of one
interval and *mapped* over the N intervals in an MX graph, so CasADi works on
one interval, not N copies.  The start, goal, duration, weights, margin and
obstacle geometry are NLP parameters; joint / rate / torque limits, the PIW band
and the fixed start are bounds; so one built solver serves every request of
that shape.  The Hessian of the Lagrangian, the constraint Jacobian and the
objective's gradient are assembled from per-interval blocks
(:mod:`ffplan.planner.ocp.assembly`; :data:`HESSIAN`, :data:`JACOBIAN`).
Optionally the interval function and its three derivative blocks are compiled
to C (:mod:`ffplan.planner.ocp.compiled`, default ``FFPLAN_JIT=auto``).

The decision variables are laid out by :class:`~ffplan.planner.ocp.variables.Variables`.
"""
from __future__ import annotations

import logging
import math
import os
import time
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from ffplan.planner.errors import FFPlanError
from ffplan.planner.ocp import compiled
from ffplan.planner.ocp.assembly import (
    DerivativeBlocks,
    IntervalExpressions,
    assemble_gradient,
    assemble_hessian,
    assemble_jacobian,
    derivative_blocks,
)
from ffplan.planner.ocp.blocks import Blocks
from ffplan.planner.ocp.quaternion import attitude_rot, quat_exp, quat_mul
from ffplan.planner.ocp.structure import OCPStructure, interval_param_size, param_layout
from ffplan.planner.ocp.terms import COST_TERMS, TermSet, for_structure
from ffplan.planner.ocp.transcription import Transcription, nlp_graph
from ffplan.planner.ocp.variables import Variables

__all__ = ["NAME", "transcribe", "with_compiled", "CompileParts", "Transcription", "Interval",
           "Terminal", "gauss_legendre", "magnus_steps", "magnus_quadrature", "joint_path", "nodes_per_interval",
           "node_fractions", "step_functions", "interval_expressions", "terminal_function",
           "group_indices", "HESSIAN", "JACOBIAN", "HESSIAN_CHAIN", "COST_TERMS", "MAGNUS_C"]

log = logging.getLogger(__name__)

NAME = "gauss"
MAGNUS_C = (0.5 - math.sqrt(3) / 6, 0.5 + math.sqrt(3) / 6)
HESSIAN = "interval"        # "interval" (assembled, solver_options) | "casadi" (nlpsol's own)
HESSIAN_CHAIN = True        # chain rule through a closed base rate in the assembled derivatives
JACOBIAN = "interval"       # "interval" (assembled) | "casadi"


# ---------------------------------------------------------------------------------------------
# the scheme: quadrature, Magnus steps, nodes
# ---------------------------------------------------------------------------------------------
def gauss_legendre(m: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes in [0, 1] and weights (sum 1). Shapes (m,), (m,)."""
    x, w = np.polynomial.legendre.leggauss(m)
    return (x + 1) / 2, w / 2


def magnus_steps(att, oms, h, substeps: int):
    """Attitude quaternion after ``substeps`` two-point Gauss Magnus steps over one interval.

    Args:
        att: quaternion ``[qx, qy, qz, qw]`` at the interval start (SX).
        oms: base angular velocities [rad/s] at the 2 Gauss nodes of each sub-step, in order.
            Length 2 * substeps.
        h: interval length [s]; substeps: number of equal sub-steps.

    Returns:
        The quaternion at the interval end. Shape (4,).
    """
    hs = h / substeps
    quat = att
    for i in range(substeps):
        o1, o2 = oms[2 * i], oms[2 * i + 1]
        Om = hs / 2 * (o1 + o2) + math.sqrt(3) * hs ** 2 / 12 * ca.cross(o1, o2)
        quat = quat_mul(quat, quat_exp(Om))
    return quat


def magnus_quadrature(oms, h, substeps: int):
    """Gauss quadrature of ``int |omega|^2 dt`` [rad^2/s] over one interval at the Magnus nodes."""
    hs = h / substeps
    cost = 0
    for i in range(substeps):
        cost = cost + hs / 2 * (ca.sumsqr(oms[2 * i]) + ca.sumsqr(oms[2 * i + 1]))
    return cost


def nodes_per_interval(s: OCPStructure) -> int:
    """Base-rate nodes per interval: Gauss nodes (planar) or 2 per Magnus step (spatial)."""
    if not s.free_floating:
        return 0
    return s.nodes if s.planar else 2 * s.substeps


def node_fractions(s: OCPStructure) -> np.ndarray:
    """Times of the base-rate nodes as fractions of an interval. Shape (M,)."""
    if s.planar or not s.free_floating:
        return gauss_legendre(s.nodes)[0]
    return np.array([(i + c) / s.substeps for i in range(s.substeps) for c in MAGNUS_C])


def joint_path(q, qd, u, tau):
    """``(q, qd)`` at ``tau`` [s] into an interval: the exact double integrator."""
    return q + qd * tau + 0.5 * u * tau ** 2, qd + u * tau


# ---------------------------------------------------------------------------------------------
# what the terms see
# ---------------------------------------------------------------------------------------------
class _Frame:
    """Parameters every context shares: start CM ``c0``, start base ``base0`` and its rotation."""

    def __init__(self, s: OCPStructure, blocks: Blocks, lay: dict):
        self.s, self.blocks, self.lay = s, blocks, lay
        self.p = ca.SX.sym("p", lay["_size"].stop)
        self.c0, self.base0 = self.p[lay["c0"]], self.p[lay["base0"]]
        self.base_rot0 = attitude_rot(s.planar, self.base0[2] if s.planar else self.base0[3:7])


class Interval(_Frame):
    """One interval's symbols (SX) and the Gauss scheme's discretisation on them.

    Symbols: ``xk``, ``xk1`` knot states (nxs,), ``uk`` interval variables (nus,), ``h``
    interval length [s], ``p`` parameters, ``pk`` the interval's own parameters (the arm-body
    rows' planes; None without them); views ``q, qd, att`` / ``q1, qd1, att1`` (knots k,
    k+1), ``u`` (control), ``node_vars`` (2n, M) node joints, ``lifted_rates`` (nb|na, M)
    node base twists / omegas, ``slacks`` (nb, nodes) fuel slacks (None when absent).
    Scheme: ``at(tau)``, ``node_states`` / ``node_joints`` (q, qd at the base-rate nodes),
    ``omegas`` (base angular velocity at each node), ``gauss_nodes`` / ``gauss_weights``,
    :meth:`attitude_end`, :meth:`omega_sq_integral`.  With the closed base rate the omegas
    are the placeholder symbols ``omega_symbols`` for ``omega(node_states)``.
    """

    def __init__(self, s: OCPStructure, blocks: Blocks, var: Variables, lay: dict):
        super().__init__(s, blocks, lay)
        n, M = s.n, var.M
        self.var = var
        self.xk, self.xk1 = ca.SX.sym("xk", var.nxs), ca.SX.sym("xk1", var.nxs)
        self.uk, self.h = ca.SX.sym("uk", var.nus), ca.SX.sym("h")
        npk = interval_param_size(s)
        self.pk = ca.SX.sym("pk", npk) if npk else None
        self.q, self.qd, self.att = self.xk[:n], self.xk[n:2 * n], self.xk[2 * n:]
        self.q1, self.qd1, self.att1 = self.xk1[:n], self.xk1[n:2 * n], self.xk1[2 * n:]
        sl = var.interval_slices()
        self.u = self.uk[sl["u"]]
        self.node_vars = ca.reshape(self.uk[sl["qn"]], 2 * n, M) if var.nnd else None
        self.lifted_rates = ca.reshape(self.uk[sl["vb"]], var.nvb // M, M) if var.nvb else None
        self.slacks = ca.reshape(self.uk[sl["s"]], s.nb, s.nodes) if var.ns else None
        self.gauss_nodes, self.gauss_weights = gauss_legendre(s.nodes)
        fr = node_fractions(s) if s.free_floating else []
        self.node_states = [self.at(float(f) * self.h) for f in fr]
        self.node_joints = ([(self.node_vars[:n, j], self.node_vars[n:, j]) for j in range(M)]
                            if var.nnd else self.node_states)
        self.omega_symbols = None
        self.omegas = self._node_omegas()
        self._closed = []           # (placeholder, y, value, (k, derivs)) of :meth:`closed`

    @property
    def args(self) -> tuple:
        """The interval function's inputs ``(x_k, x_k+1, u_k, h, p[, p_k])`` (``p_k``: the
        interval's own parameters, :func:`~ffplan.planner.ocp.structure.interval_param_size`,
        when there are any)."""
        return (self.xk, self.xk1, self.uk, self.h, self.p) + (() if self.pk is None else (self.pk,))

    @property
    def z(self):
        """The interval's variables ``(x_k, x_k+1, u_k[, h])``."""
        return ca.vertcat(self.xk, self.xk1, self.uk, *([self.h] if self.s.free_time else []))

    def at(self, tau):
        """``(q, qd)`` at ``tau`` [s] into the interval (exact)."""
        return joint_path(self.q, self.qd, self.u, tau)

    def _node_omegas(self) -> list:
        s, b = self.s, self.blocks
        if not s.free_floating:
            return []
        M = self.var.M
        if s.base_rate == "algebraic":
            return [self.lifted_rates[b.ang, j] for j in range(M)]
        if s.base_rate == "explicit":
            return [self.lifted_rates[:, j] for j in range(M)]
        if s.node_vars:
            return [b.omega(qq, qqd) for qq, qqd in self.node_joints]
        na = 1 if s.planar else 3
        self.omega_symbols = ca.SX.sym("o", na * M)
        return [self.omega_symbols[j * na:(j + 1) * na] for j in range(M)]

    def closed(self, value, y, derivs):
        """A placeholder (SX (k,)) for ``value``, an SX function of ``y`` (an SX vector of the
        interval's symbols) and the parameters ``p`` alone, which the derivative blocks
        differentiate by the chain rule
        (:func:`ffplan.planner.ocp.assembly.closed_hessian`): ``derivs(y, lam) -> (W, H)``, its
        Jacobian in ``y`` (k, dim y) and the Hessian of ``lam . value`` in ``y``."""
        k = int(value.numel())
        sym = ca.SX.sym(f"closed{len(self._closed)}", k)
        self._closed.append((sym, y, value, (k, derivs)))
        return sym

    def closed_form(self):
        """``(o, nodes, values, derivs)`` of the closed values: the placeholders, their arguments
        (the node states ``vertcat(q, qd)`` of a closed base rate, then those of
        :meth:`closed`), what they stand for and their derivatives ``(k_j, d_j)``; None when
        there are none."""
        syms, nodes, vals, derivs = [], [], [], []
        if self.omega_symbols is not None:
            n, b = self.s.n, self.blocks
            na = self.omega_symbols.numel() // len(self.node_states)
            for qq, qqd in self.node_states:
                y = ca.vertcat(qq, qqd)
                nodes.append(y)
                vals.append(b.omega(y[:n], y[n:]))
                derivs.append((na, lambda yy, lam: b.omega_derivs(yy[:n], yy[n:], lam)))
            syms.append(self.omega_symbols)
        for sym, y, value, d in self._closed:
            syms.append(sym)
            nodes.append(y)
            vals.append(value)
            derivs.append(d)
        if not syms:
            return None
        return ca.vertcat(*syms), nodes, ca.vertcat(*vals), derivs

    def attitude_end(self):
        """The attitude at the interval end from its start along the node omegas."""
        if self.s.planar:
            dth = sum(wq * om for wq, om in zip(map(float, self.gauss_weights), self.omegas))
            return self.att + self.h * dth
        return magnus_steps(self.att, self.omegas, self.h, self.s.substeps)

    def omega_sq_integral(self):
        """The scheme's quadrature of ``int |omega|^2 dt`` [rad^2/s] over the interval."""
        if self.s.planar:
            return self.h * sum(wq * om ** 2 for wq, om in zip(map(float, self.gauss_weights),
                                                               self.omegas))
        return magnus_quadrature(self.omegas, self.h, self.s.substeps)


class Terminal(_Frame):
    """The final knot's symbols: ``xN`` (nxs,), views ``qN``, ``attN``; parameters ``p``."""

    def __init__(self, s: OCPStructure, blocks: Blocks, var: Variables, lay: dict):
        super().__init__(s, blocks, lay)
        self.xN = ca.SX.sym("xN", var.nxs)
        self.qN, self.attN = self.xN[:s.n], self.xN[2 * s.n:]


# ---------------------------------------------------------------------------------------------
# transcription
# ---------------------------------------------------------------------------------------------
def interval_expressions(ctx: Interval, terms: TermSet) -> tuple[IntervalExpressions, list]:
    """The stacked interval rows and costs of the terms, and ``[(group, rows)]``."""
    groups = [(t.name, t.expr(ctx)) for t in terms.interval]
    g = ca.vertcat(*[ca.vec(e) for _, e in groups])
    costs = ca.vertcat(*[t.expr(ctx) for t in terms.costs])
    g_phi, costs_phi, closed = g, costs, ctx.closed_form()
    o, nodes, om_all, derivs = closed if closed is not None else (None, [], None, [])
    if closed is not None:
        F_phi = ca.Function("interval_o", [*ctx.args, o], [g_phi, costs_phi])
        g, costs = F_phi(*ctx.args, om_all)
    F = ca.Function("interval", list(ctx.args), [g, costs])
    ie = IntervalExpressions(args=ctx.args, z=ctx.z, g=g, costs=costs, g_phi=g_phi,
                             costs_phi=costs_phi, o=o, nodes=nodes, om_all=om_all, function=F,
                             derivs=derivs)
    return ie, groups


def terminal_function(ctx: Terminal, terms: TermSet) -> tuple[ca.Function, list]:
    """``terminal(x_N, p) -> rows`` of the terminal terms, and ``[(group, rows)]``."""
    groups = [(t.name, t.expr(ctx)) for t in terms.terminal]
    rows = ca.vertcat(*[ca.vec(e) for _, e in groups])
    return ca.Function("terminal", [ctx.xN, ctx.p], [rows]), groups


def group_indices(N: int, groups: list, tgroups: list) -> dict:
    """Constraint group name -> indices into g: interval groups repeat every ``ngi`` rows
    (interval k at ``k ngi``), the terminal groups follow the N intervals."""
    offsets, off = {}, 0
    for name, e in groups:
        offsets[name] = np.arange(off, off + e.numel())
        off += e.numel()
    ngi = off
    gidx = {name: (np.arange(N)[:, None] * ngi + o[None, :]).ravel() for name, o in offsets.items()}
    off = N * ngi
    for name, e in tgroups:
        gidx[name] = np.arange(off, off + e.numel())
        off += e.numel()
    return gidx


@dataclass
class CompileParts:
    """What a transcription keeps while better compiled derivatives are built in the
    background: the symbolic interval function and blocks, what assembles the NLP from them
    (:func:`with_compiled`), and the index in :data:`~ffplan.planner.ocp.compiled.LEVELS` of
    the level it evaluates (-1: CasADi's VM)."""

    var: Variables
    lay: dict
    function: ca.Function          # the interval function (SX)
    terminal: ca.Function
    db: DerivativeBlocks           # the SX derivative blocks
    level: int = -1


def _compiled_functions(F: ca.Function, db: DerivativeBlocks):
    """The four compiled functions: the interval function (with its adjoint, which nlpsol
    needs for ``lam_p``) and the Hessian, Jacobian and gradient blocks: ``(f, with_reverse)``."""
    return ((F, True), (db.hess, False), (db.jac, False), (db.grad, False))


def _with_libraries(F: ca.Function, db: DerivativeBlocks, fns: list, libs: list, flags) -> tuple:
    """``(F_c, db_c, info)`` from the four compiled functions ``fns``."""
    db_c = replace(db, hess=fns[1], jac=fns[2], grad=fns[3])
    return fns[0], db_c, {"eval": "compiled", "flags": " ".join(flags), "libraries": libs}


def _compile_now(F: ca.Function, db: DerivativeBlocks) -> tuple:
    """Compile (or load) the four functions at :data:`~ffplan.planner.ocp.compiled.DEFAULT_FLAGS`
    now (:mod:`ffplan.planner.ocp.compiled`); ``(F_c, db_c, info)``."""
    t0, fns, libs, fresh = time.perf_counter(), [], [], False
    for fn, rev in _compiled_functions(F, db):
        fc, info = compiled.compile_function(fn, with_reverse=rev)
        fns.append(fc)
        libs.append(info["path"])
        fresh = fresh or info["compiled_now"]
    F_c, db_c, info = _with_libraries(F, db, fns, libs, compiled.DEFAULT_FLAGS)
    return F_c, db_c, info | {"compiled_now": fresh, "compile_s": time.perf_counter() - t0}


def _compile_background(F: ca.Function, db: DerivativeBlocks, above: int = -1) -> tuple:
    """:func:`ffplan.planner.ocp.compiled.best_available` for the four functions: ``(level,
    (F_c, db_c, info) or None, info of the levels still compiling)``."""
    best, missing = compiled.best_available(_compiled_functions(F, db), above)
    rest = {"compiling": [lib for _, _, libs in missing for lib in libs]} if missing else {}
    if best is None:
        return above, None, rest
    i, flags, fns, libs = best
    return i, _with_libraries(F, db, fns, libs, flags), rest


def transcribe(s: OCPStructure, blocks: Blocks, terms: TermSet | None = None) -> Transcription:
    """Build the NLP of a structure over the robot's :class:`~ffplan.planner.ocp.blocks.Blocks`.

    ``terms``: the OCP's terms (default: every registered term active in ``s``,
    :func:`ffplan.planner.ocp.terms.for_structure`).  With compiled derivatives in the
    background (:func:`ffplan.planner.ocp.compiled.mode`) and libraries still missing, the VM
    evaluates them and the transcription keeps its :class:`CompileParts`
    (``Transcription.compile_parts``) for :func:`with_compiled`.
    """
    if s.scheme != NAME:
        raise FFPlanError(f"structure scheme {s.scheme!r} is not {NAME!r}", field="scheme",
                          value=s.scheme, allowed=NAME)
    terms = for_structure(s) if terms is None else terms
    var, lay = Variables.of(s, nodes_per_interval(s)), param_layout(s)
    ie, groups = interval_expressions(Interval(s, blocks, var, lay), terms)
    F_term, tgroups = terminal_function(Terminal(s, blocks, var, lay), terms)
    db = derivative_blocks(ie, F_term, chain=HESSIAN_CHAIN)
    deriv = {"hessian": HESSIAN, "jacobian": JACOBIAN, "base_rate_chain_rule": db.chain_rule,
             "eval": "vm"}
    F_eval, db_eval, parts = ie.function, db, None
    if compiled.enabled() and HESSIAN == "interval" and JACOBIAN == "interval":
        if compiled.mode() == "now":
            level, best, rest = len(compiled.LEVELS) - 1, _compile_now(ie.function, db), {}
        else:
            level, best, rest = _compile_background(ie.function, db)
        if best is not None:
            F_eval, db_eval, info_c = best
            deriv.update(info_c)
        deriv.update(rest)
        if rest:
            parts = CompileParts(var, lay, ie.function, F_term, db, level)
    log.info("interval derivatives: %s", deriv)
    tr = _assemble(s, terms, var, lay, F_eval, F_term, db_eval, deriv, step_functions(s, blocks))
    tr.gidx = group_indices(s.N, groups, tgroups)
    tr.compile_parts = parts
    tr.info.update({"interval_function_instructions": ie.function.n_instructions(),
                    "hess_interval_instructions": db.hess.n_instructions(),
                    "jac_interval_instructions": db.jac.n_instructions(), "ng_interval": ie.ngi})
    return tr


def _assemble(s: OCPStructure, terms: TermSet, var: Variables, lay: dict, F_eval: ca.Function,
              F_term: ca.Function, db: DerivativeBlocks, deriv: dict, steps) -> Transcription:
    """The NLP graph and its assembled derivatives from the evaluated interval functions."""
    X, P, f, g, csum = nlp_graph(var, lay, s.time, F_eval, F_term, terms)
    return Transcription(
        structure=s, x=X, p=P, f=f, g=g, idx=var.index_maps(), gidx={}, terms=terms,
        cost_terms=ca.Function("cost_terms", [X, P], [csum]),
        step_att=steps[0], node_values=steps[1],
        hess_lag=assemble_hessian(var, lay, s.time, db, terms.cost_names),
        jac_g=assemble_jacobian(var, lay, s.time, db),
        grad_f=assemble_gradient(var, lay, s.time, db.grad, terms.cost_names,
                                 [t.name for t in terms.duration_costs]),
        hess_parts=(db.hess, db.hess_term),
        derivatives={"hessian": HESSIAN, "jacobian": JACOBIAN}, info={"derivatives": deriv})


def with_compiled(tr: Transcription) -> Transcription | None:
    """``tr`` with the best compiled level of its :class:`CompileParts` that is now on disk,
    better than the one it evaluates (the same NLP: the graph and its derivatives assembled
    again, a fraction of a second); None while there is none (or when there are no parts).
    The new transcription keeps the parts while a still better level is to come; when every
    better level failed, ``tr`` drops its parts."""
    parts = tr.compile_parts
    if parts is None:
        return None
    level, best, rest = _compile_background(parts.function, parts.db, parts.level)
    if best is None:
        if not rest:
            tr.compile_parts = None
        return None
    F_c, db_c, info_c = best
    deriv = {k: v for k, v in tr.info["derivatives"].items() if k not in ("compiling", "libraries")}
    deriv |= info_c | rest
    new = _assemble(tr.structure, tr.terms, parts.var, parts.lay, F_c, parts.terminal, db_c,
                    deriv, (tr.step_att, tr.node_values))
    new.gidx = tr.gidx
    new.info = {**tr.info, "derivatives": deriv}
    new.compile_parts = replace(parts, level=level) if rest else None
    return new


def step_functions(s: OCPStructure, blocks: Blocks):
    """Numeric helpers with exactly the NLP's discretisation of one interval.

    ``step_att(q, qd, u, h, att) -> att_next`` (free-floating; None otherwise) and
    ``node_values(q, qd, u, h) -> (vb (nb, M) base twist at the nodes, wrench (nb, nodes)
    at the Gauss nodes)``.
    """
    n, nb = s.n, s.nb
    q, qd, u = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("u", n)
    h = ca.SX.sym("h")
    gl_c, gl_w = gauss_legendre(s.nodes)

    def at(tau):
        return joint_path(q, qd, u, tau)

    W = ca.horzcat(*[blocks.wrench(*at(c * h), u) for c in map(float, gl_c)])
    step = None
    if s.free_floating:
        fr = node_fractions(s)
        VB = ca.horzcat(*[blocks.base_twist(*at(float(f) * h)) for f in fr])
        oms = [blocks.omega(*at(float(f) * h)) for f in fr]
        if s.planar:
            att = ca.SX.sym("att", 1)
            step = ca.Function("step_att", [q, qd, u, h, att],
                               [att + h * sum(w * o for w, o in zip(map(float, gl_w), oms))])
        else:
            att = ca.SX.sym("att", 4)
            step = ca.Function("step_att", [q, qd, u, h, att],
                               [magnus_steps(att, oms, h, s.substeps)])
    else:
        VB = ca.SX.zeros(nb, 0)
    return step, ca.Function("node_values", [q, qd, u, h], [VB, W])
