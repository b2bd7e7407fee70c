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
  (order ``2 nodes``; the prototype's RK4 at N = 40 stayed at 1.3e-6 rad,
  Gauss at N = 20 replayed to 2e-9, DESIGN §6).  A spatial attitude is a
  rotation, ``R' = R [omega]x`` with body-frame omega: each interval is
  split into ``substeps`` Lie-group steps of the 4th-order two-point Gauss
  Magnus method ``Omega = hs/2 (w1 + w2) + sqrt(3) hs^2 / 12 (w1 x w2)``
  (w1 at the earlier node), ``quat_{i+1} = quat_i (x) exp(Omega)``, which
  keeps the quaternion of unit norm by construction.
* **Base rate in closed form by default.**  ``omega = z2(q) qd`` is
  substituted at the nodes (:meth:`ffplan.planner.ocp.structure.Blocks._omega_expr`).  The
  alternatives (``base_rate = "algebraic"``: node base twists with the
  momentum equation as a constraint; ``"explicit"``: node omegas, optionally
  with node joint variables) have 2-7x cheaper Hessians but need 5x more
  Ipopt iterations (measurements in :mod:`ffplan.planner.ocp.structure`).
* **Base position: none.**  The CM is fixed (zero momentum), so positions in
  W follow from the attitude (:mod:`ffplan.planner.ocp.structure`).
* **Fuel (free-flying): exact L1 with slacks.**  At the Gauss nodes of every
  interval the jet wrench ``w`` is bounded by slacks ``s >= +-w`` and the cost
  is ``sum h weights s``, a smooth NLP whose optimum has ``s = |w|``.

Construction.  One SX function of one interval (dynamics, attitude step,
fuel slacks, torques, and the path constraints at its end knot) is built and
*mapped* over the N intervals in an MX graph; CasADi then differentiates one
interval, not N copies, which keeps building a spatial NLP to seconds.  The
start, goal, duration, weights, margin and obstacle geometry are NLP
parameters; joint / rate / torque limits, the PIW band and the fixed start are
bounds; so one built solver serves every request of that shape.

Derivatives (:data:`HESSIAN`, :data:`JACOBIAN` = ``"interval"``, the default).  The
Lagrangian is a sum of interval terms, so its Hessian is the sum of per-interval
SX Hessian blocks placed at their variables (and the constraint Jacobian the
stack of per-interval blocks); both are built here, mapped over the intervals
and handed to ``nlpsol`` (``hess_lag``, ``jac_g``) instead of CasADi's MX
differentiation of the mapped graph.  With the closed base rate the interval
function sees omega at its nodes as placeholder symbols and the Hessian uses the
chain rule through them (:func:`_closed_hessian`): omega's second derivatives
are taken in its 2n node arguments, not through the Magnus step.  spatial7-reach
(one loaded run, the same 6 goals from the OMPL seed): Hessian of the Lagrangian
53 -> 12.8 ms an evaluation (interval Hessian 200 k -> 89 k SX instructions with
the chain rule), constraint Jacobian 22.6 -> 7.8 ms; median solve 2181 -> 973 ms
(24 iterations either way); planar3-reach 30.4 -> 21.2 ms.  Both are checked
entry by entry against CasADi's own in ``tests/test_transcription.py``.
Optionally the interval function and its three derivative blocks are compiled to C
(:mod:`.compiled`, opt-in ``FFPLAN_JIT=1``).

Decision variables, stage by stage (k = 0..N-1): ``q_k (n), qd_k (n),
att_k (0|1|4), u_k (n), node joints (2 n M, node_vars only), vb_k (algebraic only),
s_k (nodes * nb, fuel only)``;
then ``q_N, qd_N, att_N``; then ``T`` (free final time only).
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ffplan.planner.ocp.structure import (
    WEIGHT_KEYS,
    OCP,
    Blocks,
    OCPStructure,
    gauss_legendre,
    param_layout,
    quat_conj,
    quat_exp,
    quat_mul,
)
from ffplan.planner.model.twin import quat_to_rot
from ffplan.planner.ocp import compiled

log = logging.getLogger(__name__)

NAME = "gauss"
INF = np.inf
MAGNUS_C = (0.5 - math.sqrt(3) / 6, 0.5 + math.sqrt(3) / 6)
COST_TERMS = ("effort", "rate", "attitude", "fuel")
HESSIAN = "interval"        # "interval" (assembled, solver_options) | "casadi" (nlpsol's own)
HESSIAN_CHAIN = True
JACOBIAN = "interval"       # "interval" (assembled) | "casadi"
# CasADi's common-subexpression elimination on the interval derivative functions: spatial7
# Hessian block 89.0 k -> 83.7 k instructions, 400 -> 365 us an evaluation (VM, 6 x 100 calls)
CSE = {"cse": True}


def _rot2(theta):
    c, s = ca.cos(theta), ca.sin(theta)
    return ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))


def magnus_steps(att, oms, h, substeps: int):
    """Attitude quaternion after ``substeps`` two-point Gauss Magnus steps over one interval.

    Args:
        att: quaternion ``[qx, qy, qz, qw]`` at the interval start (SX).
        oms: base angular velocities [rad/s] at the 2 Gauss nodes of each sub-step, in order.
            Length 2 * substeps.
        h: interval length [s]; substeps: number of equal sub-steps.

    Returns:
        ``(quat, cost)``: the quaternion at the interval end and the Gauss quadrature of
        ``∫|omega|^2 dt`` over the interval [rad^2/s].
    """
    hs = h / substeps
    quat, cost = att, 0
    for i in range(substeps):
        o1, o2 = oms[2 * i], oms[2 * i + 1]
        Om = hs / 2 * (o1 + o2) + math.sqrt(3) * hs ** 2 / 12 * ca.cross(o1, o2)
        quat = quat_mul(quat, quat_exp(Om))
        cost = cost + hs / 2 * (ca.sumsqr(o1) + ca.sumsqr(o2))
    return quat, cost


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


@dataclass
class Transcription:
    """A transcribed NLP: symbols, expressions, index maps and bound builders.

    Attributes:
        structure: the :class:`~ffplan.planner.ocp.structure.OCPStructure`.
        x, p: decision variables (nx,) and parameters (np,) (MX).
        f: objective; g: constraints (ng,).
        idx: name -> integer index array of the variables: ``q``, ``qd`` (N+1, n),
            ``att`` (N+1, 0|1|4), ``u`` (N, n), ``vb`` (N, nb*M), ``s`` (N, nodes*nb),
            ``T`` (0|1,).
        gidx: constraint group name -> integer index array into g.
        cost_terms: ``Function(x, p) -> (effort, rate, attitude, fuel)`` unweighted.
        step_att: ``(q, qd, u, h, att) -> att_next`` (free-floating).
        node_values: ``(q, qd, u, h) -> (vb (nb, M), wrench (nb, nodes))``.
    """

    structure: OCPStructure
    x: ca.MX
    p: ca.MX
    f: ca.MX
    g: ca.MX
    idx: dict
    gidx: dict
    cost_terms: ca.Function | None = None
    step_att: ca.Function | None = None
    node_values: ca.Function | None = None
    hess_lag: ca.Function | None = None
    jac_g: ca.Function | None = None
    grad_f: ca.Function | None = None
    hess_parts: tuple = ()
    info: dict = field(default_factory=dict)

    @property
    def nx(self) -> int:
        return int(self.x.numel())

    @property
    def ng(self) -> int:
        return int(self.g.numel())

    # -------------------------------------------------------------------------- bounds
    def bounds(self, ocp: OCP):
        """``(lbx, ubx, lbg, ubg)`` for one request (numpy, shapes (nx,), (ng,))."""
        s, pr, robot = self.structure, ocp.problem, ocp.robot
        lbx = np.full(self.nx, -INF)
        ubx = np.full(self.nx, INF)
        lim = pr.limits
        lo = np.asarray(lim.lower, dtype=float)
        hi = np.asarray(lim.upper, dtype=float)
        rate = np.asarray(lim.rate, dtype=float)
        iq, iqd = self.idx["q"], self.idx["qd"]
        lbx[iq] = np.broadcast_to(lo, iq.shape)
        ubx[iq] = np.broadcast_to(hi, iq.shape)
        lbx[iqd] = np.broadcast_to(-rate, iqd.shape)
        ubx[iqd] = np.broadcast_to(rate, iqd.shape)
        q0 = np.asarray(pr.start.q, dtype=float)
        lbx[iq[0]] = ubx[iq[0]] = q0
        lbx[iqd[0]] = ubx[iqd[0]] = 0.0          # rest to rest
        lbx[iqd[-1]] = ubx[iqd[-1]] = 0.0
        if s.att_dim:
            ia = self.idx["att"]
            lbx[ia[0]] = ubx[ia[0]] = np.atleast_1d(ocp.att0)
            if s.att_dim == 4:
                lbx[ia[1:]] = -1.0 - 1e-6
                ubx[ia[1:]] = 1.0 + 1e-6
        if s.fuel:
            lbx[self.idx["s"]] = 0.0
        if s.free_time:
            lbx[self.idx["T"]] = ocp.T_bounds[0]
            ubx[self.idx["T"]] = ocp.T_bounds[1]
        lbg = np.zeros(self.ng)
        ubg = np.zeros(self.ng)
        for name, ii in self.gidx.items():
            if name in ("fuel", "sigma", "obstacles"):
                ubg[ii] = INF
            elif name == "torque":
                tmax = np.broadcast_to(np.asarray(lim.torque, dtype=float), (robot.n,))
                tt = np.tile(tmax, len(ii) // robot.n)
                lbg[ii], ubg[ii] = -tt, tt
            elif name == "piw":
                lo_r, hi_r = ocp.piw_band
                lbg[ii], ubg[ii] = lo_r ** 2, hi_r ** 2
        return lbx, ubx, lbg, ubg

    def equality_mask(self) -> list[bool]:
        """Which constraints are equalities (fixed by the structure; fatrop needs it)."""
        eq = np.ones(self.ng, dtype=bool)
        for name, ii in self.gidx.items():
            if name in ("fuel", "sigma", "obstacles", "torque", "piw"):
                eq[ii] = False
        return eq.tolist()

    def solver_options(self) -> dict:
        """nlpsol options of this NLP: the interval-assembled Hessian (:data:`HESSIAN`)."""
        out = {}
        if HESSIAN == "interval" and self.hess_lag is not None:
            out["hess_lag"] = self.hess_lag
        if JACOBIAN == "interval" and self.jac_g is not None:
            out["jac_g"] = self.jac_g
        if JACOBIAN == "interval" and self.grad_f is not None:
            out["grad_f"] = self.grad_f
        return out

    # -------------------------------------------------------------------------- packing
    def pack(self, guess: dict) -> np.ndarray:
        """Initial point from a dict of arrays keyed like :attr:`idx` (missing -> 0)."""
        x = np.zeros(self.nx)
        for k, ii in self.idx.items():
            if k in guess and guess[k] is not None and ii.size:
                x[ii] = np.broadcast_to(np.asarray(guess[k], dtype=float), ii.shape)
        return x

    def unpack(self, x) -> dict:
        """Solution arrays keyed like :attr:`idx` from a variable vector."""
        x = np.asarray(x, dtype=float).ravel()
        return {k: x[ii] for k, ii in self.idx.items()}


def transcribe(s: OCPStructure, blocks: Blocks) -> Transcription:
    """Build the NLP of a structure over the robot's :class:`~ffplan.planner.ocp.structure.Blocks`."""
    if s.scheme != NAME:
        raise ValueError(f"structure scheme {s.scheme!r} is not {NAME!r}")
    n, N, nb, A = s.n, s.N, s.nb, s.att_dim
    edim = 2 if s.planar else 3
    lay = param_layout(s)
    npar = lay["_size"].stop
    m = s.nodes
    gl_c, gl_w = gauss_legendre(m)
    M = nodes_per_interval(s)
    alg = s.free_floating and s.base_rate == "algebraic"
    expl = s.free_floating and s.base_rate == "explicit"
    na = 1 if s.planar else 3
    nvb = nb * M if alg else (na * M if expl else 0)
    nnd = 2 * n * M if (s.free_floating and s.node_vars) else 0
    ns = m * nb if s.fuel else 0
    nxs = 2 * n + A                 # knot state: q, qd, att
    nus = n + nnd + nvb + ns        # interval vars: u, node joints, vb, s
    nst = nxs + nus

    # ------------------------------------------------------------------ one interval (SX)
    xk = ca.SX.sym("xk", nxs)
    xk1 = ca.SX.sym("xk1", nxs)
    uk = ca.SX.sym("uk", nus)
    h = ca.SX.sym("h")
    p = ca.SX.sym("p", npar)
    c0, base0 = p[lay["c0"]], p[lay["base0"]]
    q, qd, att = xk[:n], xk[n:2 * n], xk[2 * n:]
    q1, qd1, att1 = xk1[:n], xk1[n:2 * n], xk1[2 * n:]
    u = uk[:n]
    qn = ca.reshape(uk[n:n + nnd], 2 * n, M) if nnd else None
    vbk = ca.reshape(uk[n + nnd:n + nnd + nvb], nvb // M, M) if (alg or expl) else None
    sk = ca.reshape(uk[n + nnd + nvb:], nb, m) if ns else None

    def at(tau):
        return q + qd * tau + 0.5 * u * tau ** 2, qd + u * tau

    groups: list[tuple[str, ca.SX]] = []
    closed_nodes: list = []          # y_j = (q, qd) at the base-rate nodes (closed base rate)
    o_sym = None
    groups.append(("dyn_q", q1 - (q + h * qd + 0.5 * h ** 2 * u)))
    groups.append(("dyn_qd", qd1 - (qd + h * u)))
    effort = h * ca.sumsqr(u)
    rate_cost = h * ca.sumsqr(qd) + h ** 2 * ca.dot(qd, u) + h ** 3 / 3 * ca.sumsqr(u)
    att_cost = ca.SX(0)
    fuel_cost = ca.SX(0)
    if s.free_floating:
        oms = []
        if alg:
            cols = []
            for j, f in enumerate(node_fractions(s)):
                qq, qqd = at(float(f) * h)
                cols.append(blocks.momentum_b(qq, vbk[:, j], qqd))
                oms.append(vbk[blocks.ang, j])
            groups.append(("momentum", ca.vertcat(*cols)))
        elif nnd:
            res, res2 = [], []
            for j, f in enumerate(node_fractions(s)):
                qq, qqd = at(float(f) * h)
                res.append(ca.vertcat(qn[:n, j] - qq, qn[n:, j] - qqd))
                if expl:
                    res2.append(vbk[:, j] - blocks.omega(qn[:n, j], qn[n:, j]))
                    oms.append(vbk[:, j])
                else:
                    oms.append(blocks.omega(qn[:n, j], qn[n:, j]))
            groups.append(("nodes", ca.vertcat(*res)))
            if expl:
                groups.append(("omega", ca.vertcat(*res2)))
        elif expl:
            res2 = []
            for j, f in enumerate(node_fractions(s)):
                res2.append(vbk[:, j] - blocks.omega(*at(float(f) * h)))
                oms.append(vbk[:, j])
            groups.append(("omega", ca.vertcat(*res2)))
        else:
            # omega as placeholder symbols o_j: the interval function substitutes
            # omega(y_j(z)); the Hessian uses the chain rule through them (_closed_hessian)
            o_sym = ca.SX.sym("o", na * M)
            for j, f in enumerate(node_fractions(s)):
                closed_nodes.append(ca.vertcat(*at(float(f) * h)))
                oms.append(o_sym[j * na:(j + 1) * na])
        if s.planar:
            dth = sum(wq * om for wq, om in zip(map(float, gl_w), oms))
            att_cost = h * sum(wq * om ** 2 for wq, om in zip(map(float, gl_w), oms))
            groups.append(("attitude", att1 - (att + h * dth)))
        else:
            quat, cost = magnus_steps(att, oms, h, s.substeps)
            att_cost += cost
            groups.append(("attitude", att1 - quat))
    if s.fuel:
        rows = []
        for j, (c, wq) in enumerate(zip(map(float, gl_c), map(float, gl_w))):
            wj = blocks.wrench(*at(c * h), u)
            rows.append(ca.vertcat(sk[:, j] - wj, sk[:, j] + wj))
            fuel_cost += h * wq * ca.sum1(sk[:, j])
        groups.append(("fuel", ca.vertcat(*rows)))
    if s.torque:
        tau_fn = blocks.torque_ff if s.free_floating else blocks.torque_fixed
        groups.append(("torque", ca.vertcat(tau_fn(q, qd, u), tau_fn(q1, qd1, u))))

    # path constraints at the end knot k+1 (the start knot is fixed and checked on load)
    def rot_of(a):
        return _rot2(a) if s.planar else quat_to_rot(a)

    base_rot0 = _rot2(base0[2]) if s.planar else quat_to_rot(base0[3:7])

    def world_points(qq, aa):
        P = blocks.points_local(qq)                       # (3, P) base axes, base at origin
        k = P.shape[1]
        if s.free_floating:
            rel = P - ca.repmat(blocks.c_local(qq), 1, k)
            if s.planar:
                return ca.repmat(c0[:2], 1, k) + rot_of(aa) @ rel[:2, :]
            return ca.repmat(c0, 1, k) + rot_of(aa) @ rel
        if s.planar:
            return ca.repmat(base0[:2], 1, k) + base_rot0 @ P[:2, :]
        return ca.repmat(base0[:3], 1, k) + base_rot0 @ P

    if s.sigma:
        sig = blocks.sigma_con if s.free_floating else blocks.sigma_con_fixed
        groups.append(("sigma", sig(q1, p[lay["eps"]])))
    if s.piw:
        groups.append(("piw", ca.sumsqr(blocks.r_local(q1))))
    if s.obstacles:
        # the end knot and the interval midpoint: exact joints; the midpoint attitude is the
        # average of the knots' (it changes slowly; the clearance margin covers the difference)
        qm = at(0.5 * h)[0]
        am = None
        if A == 1:
            am = 0.5 * (att + att1)
        elif A == 4:
            am = 0.5 * (att + att1)
            am = am / ca.norm_2(am)
        d = 2 if s.planar else 3
        vals = []
        for i, typ in enumerate(s.obstacles):
            ob = p[lay[f"obs{i}"]]
            oc, osz, omg = ob[0:d], ob[3:3 + d], ob[6]
            for qq, aa in ((qm, am), (q1, att1 if A else None)):
                Pw = world_points(qq, aa)
                for j in range(Pw.shape[1]):
                    dp = Pw[:, j] - oc
                    if typ == "sphere":
                        vals.append(ca.sumsqr(dp) - (osz[0] + omg) ** 2)
                    else:
                        a = (osz + omg) * d ** 0.125
                        vals.append(ca.sum1((dp / a) ** 8) - 1)
        groups.append(("obstacles", ca.vertcat(*vals)))

    g_int = ca.vertcat(*[ca.vec(e) for _, e in groups])
    costs = ca.vertcat(effort, rate_cost, att_cost, fuel_cost)
    g_phi, costs_phi = g_int, costs
    if o_sym is not None:
        om_all = ca.vertcat(*[blocks.omega(y[:n], y[n:]) for y in closed_nodes])
        F_phi = ca.Function("interval_o", [xk, xk1, uk, h, p, o_sym], [g_phi, costs_phi])
        g_int, costs = F_phi(xk, xk1, uk, h, p, om_all)
    F_int = ca.Function("interval", [xk, xk1, uk, h, p], [g_int, costs])
    offsets, off = {}, 0
    for name, e in groups:
        offsets[name] = np.arange(off, off + e.numel())
        off += e.numel()
    ngi = off

    # ------------------------------------------------------------------ terminal (SX)
    xN = ca.SX.sym("xN", nxs)
    qN, attN = xN[:n], xN[2 * n:]
    goal = p[lay["goal"]]
    tgroups = []
    if s.free_floating:
        r = blocks.r_local(qN)
        eeN = c0[:edim] + rot_of(attN) @ r if s.planar else c0 + rot_of(attN) @ r
    else:
        eeN = blocks.twin.ee_pos(base0, qN)
    tgroups.append(("goal_ee", eeN - goal))
    if s.attitude_goal:
        ga = p[lay["goal_att"]]
        tgroups.append(("goal_att", attN - ga if s.planar else quat_mul(quat_conj(ga), attN)[0:3]))
    if s.ee_orientation_goal:
        Rb = rot_of(attN) if s.free_floating else base_rot0
        Rerr = quat_to_rot(p[lay["goal_eerot"]]).T @ (Rb @ blocks.ee_rot_local(qN))
        tgroups.append(("goal_eerot", ca.vertcat(Rerr[2, 1] - Rerr[1, 2], Rerr[0, 2] - Rerr[2, 0],
                                                 Rerr[1, 0] - Rerr[0, 1]) / 2))
    F_term = ca.Function("terminal", [xN, p], [ca.vertcat(*[ca.vec(e) for _, e in tgroups])])

    # ------------------------------------------------------------------ the NLP (MX)
    nx = N * nst + nxs + (1 if s.free_time else 0)
    X = ca.MX.sym("x", nx)
    P = ca.MX.sym("p", npar)
    W = ca.reshape(X[:N * nst], nst, N)
    XK = ca.horzcat(W[:nxs, :], X[N * nst:N * nst + nxs])       # (nxs, N+1)
    UK = W[nxs:, :]
    T = X[nx - 1] if s.free_time else P[lay["T"]]
    hh = T / N
    # compiled interval functions (opt-in, ffplan.planner.ocp.compiled); the interval
    # function itself with its adjoint, which nlpsol needs for lam_p (its only derivative
    # use of f, g when hess_lag, jac_g and grad_f are the assembled ones)
    jit = compiled.enabled() and HESSIAN == "interval" and JACOBIAN == "interval"
    libs, t_jit, fresh = [], 0.0, False
    F_eval = F_int
    if jit:
        t0 = time.perf_counter()
        F_eval, info_f = compiled.compile_function(F_int, with_reverse=True)
        libs.append(info_f["path"])
        fresh = info_f["compiled_now"]
        t_jit = time.perf_counter() - t0
    G, C = F_eval.map(N)(XK[:, :N], XK[:, 1:], UK, hh, P)
    gN = F_term(XK[:, N], P)
    g = ca.vertcat(ca.vec(G), gN)
    csum = ca.sum2(C)                                            # (4,) effort, rate, att, fuel
    w = {k: P[lay["w"]][i] for i, k in enumerate(WEIGHT_KEYS)}
    f = w["effort"] * csum[0] + w["rate"] * csum[1]
    if s.free_floating:
        f += w["attitude"] * csum[2]
    if s.fuel:
        f += w["fuel"] * csum[3]
    if s.free_time:
        f += w["time"] * T

    # ------------------------------------------------------------------ index maps
    base = np.arange(N)[:, None] * nst
    last = N * nst
    idx = {
        "q": np.vstack([base + np.arange(n), last + np.arange(n)[None]]),
        "qd": np.vstack([base + n + np.arange(n), last + n + np.arange(n)[None]]),
        "att": np.vstack([base + 2 * n + np.arange(A), last + 2 * n + np.arange(A)[None]]),
        "u": base + nxs + np.arange(n),
        "qn": base + nxs + n + np.arange(nnd),
        "vb": base + nxs + n + nnd + np.arange(nvb),
        "s": base + nxs + n + nnd + nvb + np.arange(ns),
        "T": np.array([nx - 1]) if s.free_time else np.zeros(0, dtype=int),
    }
    gidx = {}
    for name, o in offsets.items():
        gidx[name] = (np.arange(N)[:, None] * ngi + o[None, :]).ravel()
    off = N * ngi
    for name, e in tgroups:
        gidx[name] = np.arange(off, off + e.numel())
        off += e.numel()
    cost_terms = ca.Function("cost_terms", [X, P], [csum])
    step_att, node_values = _interval_functions(s, blocks)
    # Hessian of the Lagrangian, interval by interval (SX), assembled over the NLP (MX)
    zk = [xk, xk1, uk] + ([h] if s.free_time else [])
    lg = ca.SX.sym("lg", ngi)
    wc = ca.SX.sym("wc", 4)                     # lam_f * cost weights (effort, rate, att, fuel)
    if o_sym is not None and HESSIAN_CHAIN:
        Hk = ca.triu(_closed_hessian(ca.dot(lg, g_phi) + ca.dot(wc, costs_phi), ca.vertcat(*zk),
                                     o_sym, closed_nodes, blocks, n, om_all))
    else:
        Lk = ca.dot(lg, g_int) + ca.dot(wc, costs)
        Hk = ca.triu(ca.hessian(Lk, ca.vertcat(*zk))[0])
    Hk_sp = Hk.sparsity()
    H_int = ca.Function("hess_interval", [xk, xk1, uk, h, p, lg, wc], [Hk.nz[:]], CSE)
    lgN = ca.SX.sym("lgN", F_term.size1_out(0))
    HN = ca.triu(ca.hessian(ca.dot(lgN, F_term(xN, p)), xN)[0])
    HN_sp = HN.sparsity()
    H_term = ca.Function("hess_terminal", [xN, p, lgN], [HN.nz[:]])
    # Jacobian of the constraints, interval by interval (chain rule through the base rate)
    zv = ca.vertcat(*zk)
    if o_sym is not None and HESSIAN_CHAIN:
        Jo = []
        for y in closed_nodes:
            Jo.append(blocks.omega_derivs(y[:n], y[n:], ca.SX.zeros(na))[0] @ ca.jacobian(y, zv))
        Jk = ca.jacobian(g_phi, zv) + ca.jacobian(g_phi, o_sym) @ ca.vertcat(*Jo)
        Jk = ca.substitute(Jk, o_sym, om_all)
    else:
        Jk = ca.jacobian(g_int, zv)
    J_int = ca.Function("jac_interval", [xk, xk1, uk, h, p], [g_int, Jk.nz[:]], CSE)
    gN_expr = F_term(xN, p)
    JN = ca.jacobian(gN_expr, xN)
    J_term = ca.Function("jac_terminal", [xN, p], [gN_expr, JN.nz[:]])
    # gradient of the objective, interval by interval
    wv = ca.SX.sym("wv", 4)
    phi = ca.dot(wv, costs)                     # reverse mode: one sweep through omega
    gz = ca.vertcat(phi, ca.gradient(phi, zv))
    Gf_int = ca.Function("grad_interval", [xk, xk1, uk, h, p, wv], [gz])
    n_hess, n_jac = H_int.n_instructions(), J_int.n_instructions()
    deriv = {"hessian": HESSIAN, "jacobian": JACOBIAN,
             "base_rate_chain_rule": bool(o_sym is not None and HESSIAN_CHAIN), "eval": "vm"}
    if jit:
        t0 = time.perf_counter()
        fns = []
        for fn in (H_int, J_int, Gf_int):
            fc, info_c = compiled.compile_function(fn)
            fns.append(fc)
            libs.append(info_c["path"])
            fresh = fresh or info_c["compiled_now"]
        H_int, J_int, Gf_int = fns
        t_jit += time.perf_counter() - t0
        deriv.update(eval="compiled", libraries=libs, compiled_now=fresh, compile_s=t_jit)
    grad_f = _assemble_gradient(s, N, nst, nxs, nus, nx, lay, Gf_int)
    log.info("interval derivatives: %s", deriv)
    hess_lag = _assemble_hessian(s, N, nst, nxs, nus, nx, ngi, lay, H_int, Hk_sp, H_term, HN_sp)
    jac_g = _assemble_jacobian(s, N, nst, nxs, nus, nx, ngi, lay, J_int, Jk.sparsity(), J_term,
                               JN.sparsity())
    return Transcription(structure=s, x=X, p=P, f=f, g=g, idx=idx, gidx=gidx,
                         cost_terms=cost_terms, step_att=step_att, node_values=node_values,
                         hess_lag=hess_lag, hess_parts=(H_int, H_term), jac_g=jac_g,
                         grad_f=grad_f,
                         info={"interval_function_instructions": F_int.n_instructions(),
                               "hess_interval_instructions": n_hess,
                               "jac_interval_instructions": n_jac,
                               "derivatives": deriv,
                               "ng_interval": ngi})


def _closed_hessian(L_phi, z, o, ys, blocks, n, om_all):
    """Exact Hessian in ``z`` of ``L(z) = L_phi(z, o(z))``, ``o_j = omega(y_j(z))``.

    The chain rule with the base rate's own derivatives at every node
    (``W_j = d omega / d y``, ``H_j = d^2 (lam_j . omega) / d y^2`` with ``lam_j = dL_phi/do_j``,
    :meth:`ffplan.planner.ocp.structure.Blocks.omega_derivs`):
    ``L_zz + L_zo J + J^T L_oz + J^T L_oo J + sum_j Y_j^T H_j Y_j + sum_jk (lam_j^T W_j)_k y_jk''``
    with ``Y_j = dy_j/dz``, ``J = [W_j Y_j]``.  ``omega``'s Hessian is taken in the 2n node
    variables once per node instead of through the whole interval (the Magnus step, the
    quaternion product, the costs), which is what makes it cheaper.
    """
    nzv = z.numel()
    Hfull, gfull = ca.hessian(L_phi, ca.vertcat(z, o))
    Hzz, Hzo, Hoo = Hfull[:nzv, :nzv], Hfull[:nzv, nzv:], Hfull[nzv:, nzv:]
    lam = gfull[nzv:]
    na = o.numel() // len(ys)
    Js, extra = [], ca.SX(nzv, nzv)
    for j, y in enumerate(ys):
        Y = ca.jacobian(y, z)
        lj = lam[j * na:(j + 1) * na]
        Wy, Hy = blocks.omega_derivs(y[:n], y[n:], lj)
        Js.append(Wy @ Y)
        extra += Y.T @ Hy @ Y
        gy = (lj.T @ Wy).T
        for k in range(y.numel()):
            if ca.depends_on(y[k], z) and not ca.is_linear(y[k], z):
                extra += gy[k] * ca.hessian(y[k], z)[0]
    J = ca.vertcat(*Js)
    HJ = Hzo @ J
    H = Hzz + HJ + HJ.T + J.T @ Hoo @ J + extra
    return ca.substitute(H, o, om_all)


def _z_map(s, N, nst, nxs, nus, nx):
    """Global variable indices ``(N, nz)`` of the interval arguments z = (x_k, x_k+1, u_k[, h])
    and their factors ``dx/dz`` (1, or 1/N for h = T/N)."""
    zi = np.concatenate([np.arange(nxs), nst + np.arange(nxs), nxs + np.arange(nus)])
    zf = np.ones(zi.size)
    gi = zi[None, :] + nst * np.arange(N)[:, None]
    if s.free_time:
        gi = np.hstack([gi, np.full((N, 1), nx - 1)])
        zf = np.append(zf, 1.0 / N)
    return gi, zf


def _cost_weights(s, w):
    """Weights of the interval cost terms (effort, rate, attitude, fuel) as the objective uses
    them, from the parameter slice ``w`` (MX)."""
    return ca.vertcat(w[WEIGHT_KEYS.index("effort")], w[WEIGHT_KEYS.index("rate")],
                      w[WEIGHT_KEYS.index("attitude")] if s.free_floating else 0,
                      w[WEIGHT_KEYS.index("fuel")] if s.fuel else 0)


def _assemble_gradient(s, N, nst, nxs, nus, nx, lay, Gf_int):
    """``grad_f(x, p) -> (f, df/dx)`` of the NLP from the per-interval cost gradients."""
    gi, zf = _z_map(s, N, nst, nxs, nus, nx)
    nzv = gi.shape[1]
    R = gi.ravel()
    Cc = np.arange(N * nzv)
    V = np.tile(zf, N)
    Smat = ca.DM.triplet(R.tolist(), Cc.tolist(), ca.DM(V), nx, N * nzv)
    X = ca.MX.sym("x", nx)
    P = ca.MX.sym("p", lay["_size"].stop)
    W = ca.reshape(X[:N * nst], nst, N)
    XK = ca.horzcat(W[:nxs, :], X[N * nst:N * nst + nxs])
    UK = W[nxs:, :]
    T = X[nx - 1] if s.free_time else P[lay["T"]]
    w = P[lay["w"]]
    Gb = Gf_int.map(N)(XK[:, :N], XK[:, 1:], UK, T / N, P, _cost_weights(s, w))   # (1 + nz, N)
    f = ca.sum2(Gb[0, :])
    grad = ca.mtimes(Smat, ca.vec(Gb[1:, :]))
    if s.free_time:
        wt = w[WEIGHT_KEYS.index("time")]
        f = f + wt * T
        e = np.zeros(nx)
        e[nx - 1] = 1.0
        grad = grad + wt * ca.DM(e)
    return ca.Function("nlp_grad_f", [X, P], [f, grad], ["x", "p"], ["f", "grad_f_x"])


def _assemble_jacobian(s, N, nst, nxs, nus, nx, ngi, lay, J_int, Jk_sp, J_term, JN_sp):
    """``jac_g(x, p) -> (g, dg/dx)`` of the NLP from the per-interval Jacobians (each
    constraint row belongs to one interval or to the terminal set)."""
    gi, zf = _z_map(s, N, nst, nxs, nus, nx)
    rows, cols = Jk_sp.get_triplet()
    rows, cols = np.asarray(rows), np.asarray(cols)
    nnzb = rows.size
    R = (np.arange(N)[:, None] * ngi + rows[None, :]).ravel()
    C = gi[:, cols].ravel()
    V = np.tile(zf[cols], N)
    rN, cN = JN_sp.get_triplet()
    R = np.concatenate([R, N * ngi + np.asarray(rN, dtype=int)])
    C = np.concatenate([C, N * nst + np.asarray(cN, dtype=int)])
    V = np.concatenate([V, np.ones(len(rN))])
    ng = N * ngi + J_term.size1_out(0)
    sp = ca.Sparsity.triplet(ng, nx, R.tolist(), C.tolist())
    ri, ci = sp.get_triplet()
    pos = {(a, b): i for i, (a, b) in enumerate(zip(ri, ci))}
    Smat = ca.DM.triplet([pos[(a, b)] for a, b in zip(R.tolist(), C.tolist())],
                         list(range(R.size)), ca.DM(V), sp.nnz(), R.size)
    X = ca.MX.sym("x", nx)
    P = ca.MX.sym("p", lay["_size"].stop)
    W = ca.reshape(X[:N * nst], nst, N)
    XK = ca.horzcat(W[:nxs, :], X[N * nst:N * nst + nxs])
    UK = W[nxs:, :]
    T = X[nx - 1] if s.free_time else P[lay["T"]]
    G, Jb = J_int.map(N)(XK[:, :N], XK[:, 1:], UK, T / N, P)
    gN, JNv = J_term(XK[:, N], P)
    nz = ca.mtimes(Smat, ca.vertcat(ca.vec(Jb), JNv))
    return ca.Function("nlp_jac_g", [X, P], [ca.vertcat(ca.vec(G), gN), ca.MX(sp, nz)],
                       ["x", "p"], ["g", "jac_g_x"])


def _assemble_hessian(s, N, nst, nxs, nus, nx, ngi, lay, H_int, Hk_sp, H_term, HN_sp):
    """``hess_lag(x, p, lam_f, lam_g) -> triu Hessian`` of the NLP from per-interval blocks.

    The Lagrangian is a sum of interval terms (constraints and costs of interval k depend on
    knots k, k+1, control k and, with a free final time, h = T/N) and the terminal term; its
    Hessian is the sum of the blocks placed at those variables.  The placement is a constant
    sparse matrix applied to the mapped blocks' nonzeros.
    """
    # global variable index (and the d z / d x factor) of every block row
    zi = np.concatenate([np.arange(nxs), nst + np.arange(nxs), nxs + np.arange(nus)])
    zf = np.ones(zi.size)
    if s.free_time:
        zi = np.append(zi, -1)
        zf = np.append(zf, 1.0 / N)
    rows, cols = Hk_sp.get_triplet()
    trip = {}
    nnzb = len(rows)
    for k in range(N):
        gi = np.where(zi >= 0, zi + k * nst, nx - 1)
        for e, (r, c) in enumerate(zip(rows, cols)):
            a, b = gi[r], gi[c]
            if a > b:
                a, b = b, a
            trip.setdefault((a, b), []).append((k * nnzb + e, zf[r] * zf[c]))
    rN, cN = HN_sp.get_triplet()
    for e, (r, c) in enumerate(zip(rN, cN)):
        a, b = N * nst + r, N * nst + c
        trip.setdefault((min(a, b), max(a, b)), []).append((N * nnzb + e, 1.0))
    keys = sorted(trip, key=lambda t: (t[1], t[0]))          # column-major
    sp = ca.Sparsity.triplet(nx, nx, [a for a, _ in keys], [b for _, b in keys])
    # sp's nonzero order is column-major: map each key to its nonzero index
    ri, ci = sp.get_triplet()
    pos = {(a, b): i for i, (a, b) in enumerate(zip(ri, ci))}
    mr, mc, mv = [], [], []
    for key, contrib in trip.items():
        for j, fac in contrib:
            mr.append(pos[key])
            mc.append(j)
            mv.append(fac)
    Smat = ca.DM.triplet(mr, mc, ca.DM(mv), sp.nnz(), N * nnzb + len(rN))
    X = ca.MX.sym("x", nx)
    P = ca.MX.sym("p", lay["_size"].stop)
    lam_f = ca.MX.sym("lam_f")
    ng = N * ngi + H_term.size1_in(2)
    lam_g = ca.MX.sym("lam_g", ng)
    W = ca.reshape(X[:N * nst], nst, N)
    XK = ca.horzcat(W[:nxs, :], X[N * nst:N * nst + nxs])
    UK = W[nxs:, :]
    T = X[nx - 1] if s.free_time else P[lay["T"]]
    wc = lam_f * _cost_weights(s, P[lay["w"]])
    LG = ca.reshape(lam_g[:N * ngi], ngi, N)
    Hb = H_int.map(N)(XK[:, :N], XK[:, 1:], UK, T / N, P, LG, wc)
    HNv = H_term(XK[:, N], P, lam_g[N * ngi:])
    nz = ca.mtimes(Smat, ca.vertcat(ca.vec(Hb), HNv))
    return ca.Function("nlp_hess_l", [X, P, lam_f, lam_g], [ca.MX(sp, nz)],
                       ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])


def _interval_functions(s: OCPStructure, blocks: Blocks):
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
        return q + qd * tau + 0.5 * u * tau ** 2, qd + u * tau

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
            quat, _ = magnus_steps(att, oms, h, s.substeps)
            step = ca.Function("step_att", [q, qd, u, h, att], [quat])
    else:
        VB = ca.SX.zeros(nb, 0)
    return step, ca.Function("node_values", [q, qd, u, h], [VB, W])
