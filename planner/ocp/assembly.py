"""The NLP's derivatives assembled from per-interval SX blocks.

The Lagrangian of the transcribed NLP is a sum of interval terms (the
constraints and costs of interval k depend on knots k, k+1, the interval
variables k and, with a free final time, ``h = T/N``) and a terminal term.  So
its Hessian is the sum of per-interval SX Hessian blocks placed at their
variables, the constraint Jacobian the stack of per-interval blocks and the
objective's gradient the sum of per-interval gradients; each placement is a
constant sparse matrix applied to the nonzeros of the blocks mapped over the
intervals.  These functions are handed to ``nlpsol`` (``hess_lag``, ``jac_g``,
``grad_f``) instead of CasADi's MX differentiation of the mapped graph.

With the base rate in closed form the interval function sees omega at its
nodes as placeholder symbols, and the Hessian uses the chain rule through them
(:func:`closed_hessian`): omega's second derivatives are taken in its 2n node
arguments, not through the attitude step and the costs.  A term may close other
values the same way (:meth:`ffplan.planner.ocp.gauss.Interval.closed`: the singularity
margin inside an interval, whose second derivatives are then taken in the n joints
there, not in the interval's 3n + 1 variables).  Both are checked entry by entry
against CasADi's own derivatives in ``tests/test_assembly.py``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ffplan.planner.costs import WEIGHT_KEYS
from ffplan.planner.ocp.structure import TimeHorizon
from ffplan.planner.ocp.variables import Variables

__all__ = ["IntervalExpressions", "DerivativeBlocks", "closed_hessian", "cost_weights",
           "derivative_blocks", "interval_inputs", "assemble_gradient", "assemble_jacobian", "assemble_hessian",
           "CSE"]

# CasADi's common-subexpression elimination on the interval derivative functions
CSE = {"cse": True}


@dataclass
class IntervalExpressions:
    """One interval's constraint rows and costs as SX, built by the scheme from the terms.

    Attributes:
        args: the interval function's inputs ``(x_k, x_k+1, u_k, h, p[, p_k])`` (``p_k``: the
            interval's own parameters, when it has any).
        z: the interval's variables ``(x_k, x_k+1, u_k[, h])`` stacked. Shape (nz,).
        g, costs: constraint rows (ngi,) and interval costs (ncost,).
        g_phi, costs_phi: the same in the placeholders ``o`` of the closed base rate
            (equal to ``g, costs`` when there are none).
        o: placeholder symbols of the closed values (omega at the base-rate nodes, then
            those of :meth:`ffplan.planner.ocp.gauss.Interval.closed`), or None.
        nodes: the arguments ``y_j`` of the closed values (``(q, qd)`` at the base-rate nodes).
        om_all: the closed values stacked, what ``o`` stands for.
        derivs: per node ``(k_j, d_j)``: its number of values and ``d_j(y, lam) -> (W, H)``,
            their Jacobian in ``y`` (k_j, dim y) and the Hessian of ``lam . value`` in ``y``.
        function: ``interval(x_k, x_k+1, u_k, h, p[, p_k]) -> (g, costs)``.
    """

    args: tuple
    z: ca.SX
    g: ca.SX
    costs: ca.SX
    g_phi: ca.SX
    costs_phi: ca.SX
    o: ca.SX | None
    nodes: list
    om_all: ca.SX | None
    function: ca.Function
    derivs: list = field(default_factory=list)

    @property
    def ngi(self) -> int:
        return int(self.g.numel())

    @property
    def ncost(self) -> int:
        return int(self.costs.numel())


@dataclass
class DerivativeBlocks:
    """The per-interval and terminal derivative functions and their sparsities."""

    hess: ca.Function
    hess_sp: ca.Sparsity
    jac: ca.Function
    jac_sp: ca.Sparsity
    grad: ca.Function
    hess_term: ca.Function
    hess_term_sp: ca.Sparsity
    jac_term: ca.Function
    jac_term_sp: ca.Sparsity
    chain_rule: bool = False
    info: dict = field(default_factory=dict)


def closed_hessian(L_phi, z, o, ys, derivs: list, om_all):
    """Exact Hessian in ``z`` of ``L(z) = L_phi(z, o(z))``, ``o_j = v_j(y_j(z))``.

    The chain rule with the closed values' own derivatives at every node (``derivs[j] =
    (k_j, d_j)``, ``d_j(y, lam) -> (W_j, H_j)``: ``W_j = d v_j / d y``, ``H_j = d^2 (lam_j . v_j)
    / d y^2`` with ``lam_j = dL_phi/do_j``; the base rate's are
    :attr:`ffplan.planner.ocp.blocks.Blocks.omega_derivs`):
    ``L_zz + L_zo J + J^T L_oz + J^T L_oo J + sum_j Y_j^T H_j Y_j + sum_jk (lam_j^T W_j)_k y_jk''``
    with ``Y_j = dy_j/dz``, ``J = [W_j Y_j]``.  ``omega``'s Hessian is taken in the 2n node
    variables once per node instead of through the whole interval (the Magnus step, the
    quaternion product, the costs), which is what makes it cheaper.
    """
    nzv = z.numel()
    Hfull, gfull = ca.hessian(L_phi, ca.vertcat(z, o))
    Hzz, Hzo, Hoo = Hfull[:nzv, :nzv], Hfull[:nzv, nzv:], Hfull[nzv:, nzv:]
    lam = gfull[nzv:]
    Js, extra, off = [], ca.SX(nzv, nzv), 0
    for y, (k, d) in zip(ys, derivs):
        Y = ca.jacobian(y, z)
        lj = lam[off:off + k]
        off += k
        Wy, Hy = d(y, lj)
        Js.append(Wy @ Y)
        extra += Y.T @ Hy @ Y
        gy = (lj.T @ Wy).T
        for i in range(y.numel()):
            if ca.depends_on(y[i], z) and not ca.is_linear(y[i], z):
                extra += gy[i] * ca.hessian(y[i], z)[0]
    J = ca.vertcat(*Js)
    HJ = Hzo @ J
    H = Hzz + HJ + HJ.T + J.T @ Hoo @ J + extra
    return ca.substitute(H, o, om_all)


def cost_weights(names, w):
    """The weights of the named interval costs from the weight parameters ``w``
    (:data:`WEIGHT_KEYS` order). Shape (len(names),)."""
    return ca.vertcat(*[w[WEIGHT_KEYS.index(k)] for k in names])


# ---------------------------------------------------------------------------------------------
# per-interval derivative blocks (SX)
# ---------------------------------------------------------------------------------------------
def _hessian_block(ie: IntervalExpressions, chain: bool):
    lg = ca.SX.sym("lg", ie.ngi)
    wc = ca.SX.sym("wc", ie.ncost)              # lam_f * cost weights
    if chain:
        Hk = ca.triu(closed_hessian(ca.dot(lg, ie.g_phi) + ca.dot(wc, ie.costs_phi), ie.z,
                                    ie.o, ie.nodes, ie.derivs, ie.om_all))
    else:
        Hk = ca.triu(ca.hessian(ca.dot(lg, ie.g) + ca.dot(wc, ie.costs), ie.z)[0])
    return ca.Function("hess_interval", [*ie.args, lg, wc], [Hk.nz[:]], CSE), Hk.sparsity()


def _jacobian_block(ie: IntervalExpressions, chain: bool):
    if chain:
        Jo = [d(y, ca.SX.zeros(k))[0] @ ca.jacobian(y, ie.z) for y, (k, d) in zip(ie.nodes, ie.derivs)]
        Jk = ca.jacobian(ie.g_phi, ie.z) + ca.jacobian(ie.g_phi, ie.o) @ ca.vertcat(*Jo)
        Jk = ca.substitute(Jk, ie.o, ie.om_all)
    else:
        Jk = ca.jacobian(ie.g, ie.z)
    return ca.Function("jac_interval", list(ie.args), [ie.g, Jk.nz[:]], CSE), Jk.sparsity()


def _gradient_block(ie: IntervalExpressions):
    wv = ca.SX.sym("wv", ie.ncost)
    phi = ca.dot(wv, ie.costs)                  # reverse mode: one sweep through omega
    gz = ca.vertcat(phi, ca.gradient(phi, ie.z))
    return ca.Function("grad_interval", [*ie.args, wv], [gz])


def derivative_blocks(ie: IntervalExpressions, terminal: ca.Function,
                      chain: bool = True) -> DerivativeBlocks:
    """Hessian, Jacobian and gradient blocks of one interval and of the terminal function
    ``terminal(x_N, p)``; ``chain``: the chain rule through a closed base rate."""
    chain = bool(chain and ie.o is not None)
    H, Hsp = _hessian_block(ie, chain)
    J, Jsp = _jacobian_block(ie, chain)
    xN = ca.SX.sym("xN", terminal.size1_in(0))
    p = ca.SX.sym("p", terminal.size1_in(1))
    gN = terminal(xN, p)
    lgN = ca.SX.sym("lgN", terminal.size1_out(0))
    HN = ca.triu(ca.hessian(ca.dot(lgN, gN), xN)[0])
    JN = ca.jacobian(gN, xN)
    return DerivativeBlocks(
        hess=H, hess_sp=Hsp, jac=J, jac_sp=Jsp, grad=_gradient_block(ie),
        hess_term=ca.Function("hess_terminal", [xN, p, lgN], [HN.nz[:]]),
        hess_term_sp=HN.sparsity(),
        jac_term=ca.Function("jac_terminal", [xN, p], [gN, JN.nz[:]]), jac_term_sp=JN.sparsity(),
        chain_rule=chain)


# ---------------------------------------------------------------------------------------------
# assembly over the NLP (MX)
# ---------------------------------------------------------------------------------------------
def _nlp_symbols(var: Variables, lay: dict, time: TimeHorizon):
    """``(X, P, XK, UK, T)``: NLP symbols, the stages and the final time."""
    X = ca.MX.sym("x", var.nx)
    P = ca.MX.sym("p", lay["_size"].stop)
    XK, UK = var.split(X)
    return X, P, XK, UK, time.final_time(X, P, lay)


def interval_inputs(XK, UK, T, P, lay: dict, N: int) -> list:
    """The inputs of an interval function mapped over the ``N`` intervals: knots ``k`` and
    ``k+1``, the interval variables, ``h = T/N``, the parameters and, when there are any, each
    interval's own parameters (``lay["planes"]``, one column an interval)."""
    ins = [XK[:, :N], XK[:, 1:], UK, T / N, P]
    if "planes" in lay:
        sl = lay["planes"]
        ins.append(ca.reshape(P[sl], (sl.stop - sl.start) // N, N))
    return ins


def _placement(R, C, V, shape, nnz_in: int):
    """``(sparsity, S)``: the sparsity of the entries ``(R, C)`` and the constant matrix that maps
    the blocks' nonzeros (value factors ``V``) onto its nonzeros (summing duplicates)."""
    sp = ca.Sparsity.triplet(shape[0], shape[1], list(map(int, R)), list(map(int, C)))
    ri, ci = sp.get_triplet()
    pos = {(a, b): i for i, (a, b) in enumerate(zip(ri, ci))}
    rows = [pos[(int(a), int(b))] for a, b in zip(R, C)]
    return sp, ca.DM.triplet(rows, list(range(len(rows))), ca.DM(list(V)), sp.nnz(), nnz_in)


def assemble_gradient(var: Variables, lay: dict, time: TimeHorizon, grad: ca.Function,
                      cost_names, duration_names=()) -> ca.Function:
    """``grad_f(x, p) -> (f, df/dx)`` of the NLP from the per-interval cost gradients and the
    costs ``weight * T`` of ``duration_names``."""
    N, nx = var.N, var.nx
    gi, zf = var.z_map()
    nzv = gi.shape[1]
    Smat = ca.DM.triplet(gi.ravel().tolist(), np.arange(N * nzv).tolist(),
                         ca.DM(np.tile(zf, N)), nx, N * nzv)
    X, P, XK, UK, T = _nlp_symbols(var, lay, time)
    w = P[lay["w"]]
    Gb = grad.map(N)(*interval_inputs(XK, UK, T, P, lay, N), cost_weights(cost_names, w))
    f = ca.sum2(Gb[0, :])
    g = ca.mtimes(Smat, ca.vec(Gb[1:, :]))
    for name in duration_names:
        wt = w[WEIGHT_KEYS.index(name)]
        f = f + wt * T
        if time.free:
            e = np.zeros(nx)
            e[nx - 1] = 1.0
            g = g + wt * ca.DM(e)
    return ca.Function("nlp_grad_f", [X, P], [f, g], ["x", "p"], ["f", "grad_f_x"])


def assemble_jacobian(var: Variables, lay: dict, time: TimeHorizon,
                      db: DerivativeBlocks) -> ca.Function:
    """``jac_g(x, p) -> (g, dg/dx)`` of the NLP from the per-interval Jacobians (each
    constraint row belongs to one interval or to the terminal set)."""
    N, nst, nx = var.N, var.nst, var.nx
    ngi = db.jac.size1_out(0)
    gi, zf = var.z_map()
    rows, cols = (np.asarray(a, dtype=int) for a in db.jac_sp.get_triplet())
    rN, cN = (np.asarray(a, dtype=int) for a in db.jac_term_sp.get_triplet())
    R = np.concatenate([(np.arange(N)[:, None] * ngi + rows[None, :]).ravel(), N * ngi + rN])
    C = np.concatenate([gi[:, cols].ravel(), N * nst + cN])
    V = np.concatenate([np.tile(zf[cols], N), np.ones(len(rN))])
    ng = N * ngi + db.jac_term.size1_out(0)
    sp, Smat = _placement(R, C, V, (ng, nx), R.size)
    X, P, XK, UK, T = _nlp_symbols(var, lay, time)
    G, Jb = db.jac.map(N)(*interval_inputs(XK, UK, T, P, lay, N))
    gN, JNv = db.jac_term(XK[:, N], P)
    nz = ca.mtimes(Smat, ca.vertcat(ca.vec(Jb), JNv))
    return ca.Function("nlp_jac_g", [X, P], [ca.vertcat(ca.vec(G), gN), ca.MX(sp, nz)],
                       ["x", "p"], ["g", "jac_g_x"])


def _hessian_triplets(var: Variables, db: DerivativeBlocks):
    """Upper-triangle entries ``(R, C)`` of every block nonzero (interval blocks, then the
    terminal block) and their factors (products of ``dx/dz``)."""
    gi, zf = var.z_map()
    rows, cols = (np.asarray(a, dtype=int) for a in db.hess_sp.get_triplet())
    a, b = gi[:, rows], gi[:, cols]                            # (N, nnzb)
    R, C = np.minimum(a, b).ravel(), np.maximum(a, b).ravel()
    V = np.tile(zf[rows] * zf[cols], var.N)
    rN, cN = (np.asarray(x, dtype=int) + var.N * var.nst for x in db.hess_term_sp.get_triplet())
    return (np.concatenate([R, np.minimum(rN, cN)]), np.concatenate([C, np.maximum(rN, cN)]),
            np.concatenate([V, np.ones(len(rN))]))


def assemble_hessian(var: Variables, lay: dict, time: TimeHorizon, db: DerivativeBlocks,
                     cost_names) -> ca.Function:
    """``hess_lag(x, p, lam_f, lam_g) -> triu Hessian`` of the NLP from per-interval blocks.

    The Lagrangian's Hessian is the sum of the interval and terminal blocks placed at
    their variables (duplicates summed): a constant sparse matrix applied to the
    mapped blocks' nonzeros.
    """
    N, nx = var.N, var.nx
    ngi = db.jac.size1_out(0)
    R, C, V = _hessian_triplets(var, db)
    sp, Smat = _placement(R, C, V, (nx, nx), R.size)
    X, P, XK, UK, T = _nlp_symbols(var, lay, time)
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", N * ngi + db.hess_term.size1_in(2))
    wc = lam_f * cost_weights(cost_names, P[lay["w"]])
    Hb = db.hess.map(N)(*interval_inputs(XK, UK, T, P, lay, N), ca.reshape(lam_g[:N * ngi], ngi, N), wc)
    HNv = db.hess_term(XK[:, N], P, lam_g[N * ngi:])
    nz = ca.mtimes(Smat, ca.vertcat(ca.vec(Hb), HNv))
    return ca.Function("nlp_hess_l", [X, P, lam_f, lam_g], [ca.MX(sp, nz)],
                       ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
