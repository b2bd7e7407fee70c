"""Seed paths (initial guesses) for the OCP: OMPL paths inside the PIW, and a straight line.

A zero initial guess for the nonholonomic OCP makes Ipopt report an
infeasible problem on reachable goals (DESIGN §3); a dynamically consistent
seed avoids that.  Two seeds:

* :func:`ompl_seed` — OMPL (2.0.1, nanobind bindings) plans a geometric path
  and free-floating resolved-rate integration turns it into a joint
  trajectory:

  1. **Workspace path** (``RRTConnect`` over the end-effector position in W).
     A state ``x`` is valid when it is in the reachable shell about the
     centre (free-floating: the system CM ``c0``, fixed under zero momentum;
     free-flying: the arm mount), inside the *PIW component* that contains
     the start (ffplan.planner.analysis.singularity's ``in_piw`` radius intervals, Sec.
     VI-F), at least :data:`EE_CLEARANCE_M` from every obstacle, and outside
     the "forbidden balls" that step 3 adds.  Along a PIW path the
     resolved rate never meets a dynamic singularity.
  2. **Resolved rate.** The path is timed with the minimum-jerk law
     ``s(τ) = 10τ³ - 15τ⁴ + 6τ⁵`` (rest to rest) over the horizon and
     tracked by ``q̇ = J*⁺ (ẋ_ref + K (x_ref - x)) + (I - J*⁺J*) (-k ∇h)``
     (free-flying: the fixed-base Jacobian with the base held), with ``h``
     a joint-limit, singularity and link-clearance cost for redundant arms,
     and the base pose from momentum, ``v_b = Z(q) q̇`` (eq. 7-8).  The
     trajectory is sampled at the N+1 knots ``(q, q̇)``; the seed's base and
     end effector come from :func:`ffplan.planner.model.simulate.free_floating` of those
     knots, i.e. exactly what a replay of the seed would give.
  3. **Checks, lazily.** The knot trajectory (4 samples per interval) must
     keep ``σ_min(J) ≥ max(solver.sigma_margin, SIGMA_FLOOR)``, the joint
     limits, ``R(q)`` in the PIW band, and every arm segment (between joint
     origins and the end effector; :func:`segment_distance`) at least
     :data:`LINK_CLEARANCE_M` clear of the obstacles.  A violation adds a
     forbidden ball about the end effector where it happened and step 1 is
     repeated (at most :data:`MAX_REPLANS` times).

  **Goals outside the start's PIW component** (planar free-floating robots,
  e.g. a goal in the PDW, paper Figs. 13-14) get a *reorientation* seed:
  a goal configuration ``q_g`` with ``R(q_g) = |goal - c0|`` and
  ``σ_min(J*(q_g))`` above the margin, an OMPL ``RRTConnect`` path in
  *joint space* from ``q0`` to ``q_g`` whose states keep the singularity
  margin and the limits, and — because the attitude change along a joint
  path is path dependent (Sec. VI-F) — small joint-space loops at the start
  (Fig. 14's "small circles") whose size is tuned so that the base ends at
  the attitude from which ``q_g`` puts the end effector on the goal.
  Spatial robots (whose "full-row" singular set covers almost every radius,
  so the PIW is a small ball about the CM) are planned in the workspace
  without the PIW band — the PIW analysis is skipped for them unless the
  problem asks for the PIW constraint (``limits.piw``) — the singularity
  margin being checked in step 3; the seed's message says so.

* :func:`straight_seed` — the straight joint-space line from ``q0`` to an
  inverse-kinematics solution for the goal (the VM relation with the base
  attitude at its start value — or at the goal attitude when there is one —
  and the CM fixed; free-flying: the base held), timed with the
  minimum-jerk law.  For comparison; under free-floating motion it misses
  the goal by the attitude the motion itself induces.

The OMPL RNG is seeded from ``problem.solver.seed`` (OMPL refuses 0, which
becomes 1); the seed actually used is reported in :attr:`Seed.rng_seed`.
OMPL's planner runs until an exact solution is found or the time limit
passes, so a fixed seed gives the same path (checked in tests/test_seed.py).
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ffplan.planner.model import momentum as mo
from ffplan.planner.errors import FFPlanError
from ffplan.planner.problem.problem import Problem, reach_radii
from ffplan.planner.model.robot import Robot
from ffplan.planner.model.simulate import free_floating

log = logging.getLogger(__name__)

SUBSTEPS = 20              # resolved-rate steps per knot interval
K_TRACK = 20.0             # tracking feedback gain [1/s]
K_NULL = 2.0               # null-space gain [1/s]
EE_CLEARANCE_M = 0.04      # end-effector clearance from obstacles in the OMPL validity [m]
LINK_CLEARANCE_M = 0.005   # arm-segment clearance required on the final seed [m]
SIGMA_FLOOR = 0.02         # seeds keep sigma_min >= max(sigma_margin, this) [m/rad]
PIW_EDGE_M = 0.01          # keep this far inside the PIW band [m]
SHELL_EDGE_M = 0.02        # keep this far inside the reachable shell [m]
FORBID_RADIUS_M = 0.06     # radius of a forbidden ball added after a failed check [m]
MAX_REPLANS = 5
ABORT_LIMIT_RAD = 0.05     # resolved rate: abort an attempt this far beyond a joint limit [rad]
RHO_MAX = 0.6              # largest reorientation loop radius [rad]
OMPL_TIME_S = 2.0          # OMPL time limit per query [s]
ATT_TOL = 1e-6             # reorientation: attitude target tolerance [rad]


class SeedError(FFPlanError):
    """No seed path: OMPL found no valid path, or the path could not be turned into a trajectory."""

    code = "SOLVER_FAILED"


@dataclass
class Seed:
    """An initial guess for the OCP.

    Attributes:
        t: knot times [s]. Shape (N+1,).
        q, qd: joint angles [rad] and rates [rad/s] at the knots. Shape (N+1, n).
        base: base pose in W at the knots (planar [x, y, θ], spatial [x y z qx qy qz qw]),
            from a free-floating replay of the knots (free-flying: held). Shape (N+1, 3|7).
        ee: end-effector position in W at the knots [m]. Shape (N+1, 2|3).
        rng_seed: the OMPL RNG seed used (None for the straight seed).
        planner_name: "RRTConnect (workspace)", "RRTConnect (joint space) + reorientation", "straight".
        path_length: length of the geometric path [m] (workspace) or [rad] (joint space).
        status: "ok" (all checks passed), "unchecked" (straight seed with a failed check), "fallback".
        message: what was done and checked.
        path: the geometric path's waypoints. Shape (K, 2|3) in W or (K, n) in joint space.
        min_sigma: smallest sigma_min of the relevant Jacobian on the checked samples [m/rad].
        min_clearance: smallest arm-segment obstacle distance [m] (inf without obstacles).
        in_piw: all checked samples inside the PIW band (None when no band was used).
        piw_band: the PIW radius interval used [m], or None.
        plan_time_s: wall time to build the seed [s].
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    base: np.ndarray
    ee: np.ndarray
    rng_seed: int | None
    planner_name: str
    path_length: float
    status: str
    message: str
    path: np.ndarray | None = None
    min_sigma: float = float("nan")
    min_clearance: float = float("inf")
    in_piw: bool | None = None
    piw_band: tuple | None = None
    plan_time_s: float = 0.0
    checks: dict = field(default_factory=dict)

    def ee_error(self, goal) -> float:
        """Distance of the final end effector from ``goal`` [m]."""
        return float(np.linalg.norm(self.ee[-1] - np.asarray(goal, dtype=float)))


# --------------------------------------------------------------------------------------------
# geometry helpers
# --------------------------------------------------------------------------------------------
def _mount(robot: Robot, base) -> np.ndarray:
    pin.forwardKinematics(robot.model, robot.data, robot.qfull(base, np.zeros(robot.n)))
    return robot.data.oMi[2].translation[: robot.ee_dim].copy()


def arm_segments(robot: Robot, base, q) -> np.ndarray:
    """The arm as segments between consecutive joint origins and the end effector, in W [m].
    Shape (n, 2, 2|3)."""
    pin.framesForwardKinematics(robot.model, robot.data, robot.qfull(base, q))
    d = robot.ee_dim
    P = [robot.data.oMi[j].translation[:d].copy() for j in range(2, robot.model.njoints)]
    P.append(robot.data.oMf[robot.ee_id].translation[:d].copy())
    return np.array([[a, b] for a, b in zip(P[:-1], P[1:])])


def segment_distance(obstacle, a, b, step: float = 0.005) -> float:
    """Signed distance from the segment [a, b] to an obstacle [m] (< 0: they intersect).

    Spheres: exact (closest point of the segment to the centre).  Boxes: the minimum over
    points of the segment ``step`` apart [m] (and the signed box distance), exact to ``step``.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    ab = b - a
    L2 = float(ab @ ab)
    if obstacle.type == "sphere":
        s = 0.0 if L2 == 0 else min(1.0, max(0.0, float((obstacle.center - a) @ ab) / L2))
        return float(np.linalg.norm(a + s * ab - obstacle.center) - obstacle.radius)
    k = max(2, int(math.ceil(math.sqrt(L2) / step)) + 1)
    return float(min(obstacle.distance(a + s * ab) for s in np.linspace(0, 1, k)))


def min_clearance(problem: Problem, robot: Robot, base, q) -> float:
    """Smallest signed distance of the arm's segments to the obstacles [m] (inf without obstacles)."""
    if not problem.obstacles:
        return float("inf")
    S = arm_segments(robot, base, q)
    return float(min(segment_distance(o, a, b) for o in problem.obstacles for a, b in S))


def _Z(robot: Robot, q) -> np.ndarray:
    """Z = -A^-1 B (as :func:`ffplan.planner.model.momentum.base_rate_map`, from crba's upper triangle;
    ~4x cheaper: seeds evaluate it tens of thousands of times). Shape (nb, n)."""
    M = pin.crba(robot.model, robot.data, robot.qfull(robot.identity_base(), q))
    nb = robot.nb
    A = M[:nb, :nb].copy()
    il = _TRIL[nb]
    A[il] = A.T[il]
    return -np.linalg.solve(A, M[:nb, nb:])


_TRIL = {3: np.tril_indices(3, -1), 6: np.tril_indices(6, -1)}


def _z2(robot: Robot, q) -> np.ndarray:
    """Angular rows of Z (eq. 8). Shape (1, n) planar or (3, n)."""
    Z = _Z(robot, q)
    return Z[2:3] if robot.planar else Z[3:6]


def task_jacobian(robot: Robot, q, base, free_floating_mode: bool) -> np.ndarray:
    """End-effector position Jacobian in W: J* (free-floating) or the fixed-base J_q (base held).
    Shape (2|3, n) [m/rad]."""
    qf = robot.qfull(base, q)
    pin.computeJointJacobians(robot.model, robot.data, qf)
    pin.updateFramePlacements(robot.model, robot.data)
    J = pin.getFrameJacobian(robot.model, robot.data, robot.ee_id, pin.LOCAL_WORLD_ALIGNED)
    J = J[: robot.ee_dim]
    if free_floating_mode:
        return J[:, robot.nb:] + J[:, : robot.nb] @ _Z(robot, q)
    return J[:, robot.nb:].copy()


def sigma_check(robot: Robot, q, free_floating_mode: bool) -> float:
    """sigma_min of the Jacobian whose rank loss matters: J* (eq. 23, rows as
    :func:`ffplan.planner.model.momentum.singularity_rows`) for free-floating, the fixed-base J_q (same rows)
    for free-flying [m/rad]."""
    rows = mo.singularity_rows(robot)
    qf = robot.qfull(robot.identity_base(), q)
    pin.computeJointJacobians(robot.model, robot.data, qf)
    pin.updateFramePlacements(robot.model, robot.data)
    J = pin.getFrameJacobian(robot.model, robot.data, robot.ee_id, pin.LOCAL_WORLD_ALIGNED)
    J = J[:, robot.nb:] + J[:, : robot.nb] @ _Z(robot, q) if free_floating_mode else J[:, robot.nb:]
    if robot.planar:
        J = J[[0, 1]] if rows == "position" else J[[0, 1, 5]]
    else:
        J = J[:3] if rows == "position" else J
    return float(np.linalg.svd(J, compute_uv=False)[-1])


def minimum_jerk(tau):
    """``(s, ds/dτ, d²s/dτ²)`` of ``s = 10τ³ - 15τ⁴ + 6τ⁵`` for τ in [0, 1]."""
    tau = np.clip(tau, 0.0, 1.0)
    s = tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)
    ds = 30 * tau ** 2 * (1 - tau) ** 2
    dds = 60 * tau * (1 - tau) * (1 - 2 * tau)
    return s, ds, dds


class _Polyline:
    """Arc-length parametrised polyline through waypoints (shape (K, d))."""

    def __init__(self, P):
        P = np.asarray(P, dtype=float)
        keep = [0]
        for i in range(1, len(P)):
            if np.linalg.norm(P[i] - P[keep[-1]]) > 1e-12:
                keep.append(i)
        self.P = P[keep]
        seg = np.linalg.norm(np.diff(self.P, axis=0), axis=1) if len(self.P) > 1 else np.zeros(0)
        self.cum = np.concatenate([[0.0], np.cumsum(seg)])
        self.length = float(self.cum[-1])

    def at(self, l):
        """Point and unit tangent at arc length l."""
        if self.length == 0:
            return self.P[0].copy(), np.zeros(self.P.shape[1])
        l = min(max(l, 0.0), self.length)
        k = min(int(np.searchsorted(self.cum, l, side="right") - 1), len(self.P) - 2)
        h = self.cum[k + 1] - self.cum[k]
        s = (l - self.cum[k]) / h
        return (1 - s) * self.P[k] + s * self.P[k + 1], (self.P[k + 1] - self.P[k]) / h


def _smooth_polyline(P, passes: int = 3):
    """Chaikin corner cutting (keeps the end points); returns shape (K', d)."""
    P = np.asarray(P, dtype=float)
    for _ in range(passes):
        if len(P) < 3:
            return P
        Q = [P[0]]
        for a, b in zip(P[:-1], P[1:]):
            Q.append(0.75 * a + 0.25 * b)
            Q.append(0.25 * a + 0.75 * b)
        Q.append(P[-1])
        P = np.array(Q)
    return P


# --------------------------------------------------------------------------------------------
# PIW
# --------------------------------------------------------------------------------------------
def piw_result(robot: Robot, joint_limits: bool = True):
    """The planning PIW of ``robot``: :func:`ffplan.planner.analysis.singularity.planning_piw` (cached there).

    With ``joint_limits`` the singular set is searched inside the URDF limits
    (``joint_range="limits"``): the seed checks the limits on every sample, so
    configurations outside them cannot occur on a seed; otherwise over
    [-pi, pi] (``"full"``).
    """
    from ffplan.planner.analysis.singularity import planning_piw
    return planning_piw(robot, joint_limits)


def piw_band(problem: Problem):
    """``(band, reason)``: the PIW radius interval [m] containing both the start and the goal
    radius about the CM, or ``None`` and why not (free-flying, start outside the PIW, goal in
    another component / the PDW)."""
    if not problem.free_floating:
        return None, "free-flying: the base is held, no dynamic singularities (PIW not used)"
    robot = problem.robot_model()
    res = piw_result(robot, problem.limits.joint)
    c0 = problem.start_com()
    R0 = mo.ee_cm_distance(robot, problem.start.q)
    Rg = res.radius_of(problem.goal.ee_position, c0)
    k0, kg = res.piw_component(R0), res.piw_component(Rg)
    if k0 < 0:
        return None, f"the start radius R(q0) = {R0:.3f} m is not in the PIW {res.piw_intervals}"
    if kg != k0:
        return None, (f"the goal radius {Rg:.3f} m is not in the start's PIW interval "
                      f"{tuple(round(x, 3) for x in res.piw_intervals[k0])} m")
    return tuple(float(x) for x in res.piw_intervals[k0]), f"PIW band {res.piw_intervals[k0]}"


# --------------------------------------------------------------------------------------------
# OMPL
# --------------------------------------------------------------------------------------------
def _ompl():
    import ompl.base as ob
    import ompl.geometric as og
    import ompl.util as ou
    ou.setLogLevel(ou.LogLevel.LOG_WARN)
    return ob, og, ou


def set_ompl_seed(seed: int) -> int:
    """Seed OMPL's RNG (0 is not allowed by OMPL and becomes 1). Returns the seed used.

    OMPL logs an error when seeding after its first RNG was made; the seed still
    governs every RNG made afterwards (tests/test_seed.py checks repeatability), so
    that message is silenced.
    """
    ob, og, ou = _ompl()
    s = int(seed) if int(seed) > 0 else 1
    ou.setLogLevel(ou.LogLevel.LOG_NONE)
    try:
        ou.RNG.setSeed(s)
    finally:
        ou.setLogLevel(ou.LogLevel.LOG_WARN)
    return s


def _rrt_connect(dim, low, high, valid, start, goal, time_limit, range_frac=0.05, resolution=0.005):
    """Plan with RRTConnect in a box of R^dim; returns waypoints (K, dim) or None."""
    ob, og, ou = _ompl()
    space = ob.RealVectorStateSpace(dim)
    b = ob.RealVectorBounds(dim)
    for i in range(dim):
        b.setLow(i, float(low[i]))
        b.setHigh(i, float(high[i]))
    space.setBounds(b)
    ss = og.SimpleSetup(space)
    ss.setStateValidityChecker(lambda s: bool(valid(np.array([s[i] for i in range(dim)]))))
    si = ss.getSpaceInformation()
    si.setStateValidityCheckingResolution(resolution)
    st, gl = space.allocState(), space.allocState()
    for i in range(dim):
        st[i], gl[i] = float(start[i]), float(goal[i])
    ss.setStartAndGoalStates(st, gl)
    planner = og.RRTConnect(si)
    planner.setRange(range_frac * float(np.max(np.asarray(high) - np.asarray(low))))
    ss.setPlanner(planner)
    ss.solve(float(time_limit))
    if not ss.haveExactSolutionPath():
        return None
    ss.simplifySolution()
    path = ss.getSolutionPath()
    return np.array([[s[i] for i in range(dim)] for s in path.getStates()])


# --------------------------------------------------------------------------------------------
# resolved rate
# --------------------------------------------------------------------------------------------
def _null_gradient(problem: Problem, robot: Robot, q, base, margin: float,
                   obs_gain: float = 1.0) -> np.ndarray:
    """Gradient of the null-space cost h(q): joint-limit centring, singularity and obstacles."""
    lo, hi = robot.lower, robot.upper
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    g = 2.0 * (q - mid) / half ** 2 * 0.1
    ff = problem.free_floating
    eps = 1e-5
    s0 = sigma_check(robot, q, ff)
    if s0 < 3 * margin:
        gs = np.array([(sigma_check(robot, q + eps * e, ff) - s0) / eps for e in np.eye(robot.n)])
        g -= gs / max(s0, 1e-6)              # h += -log(sigma)
    if problem.obstacles:
        def obs_cost(qq):
            S = arm_segments(robot, base, qq)
            c = 0.0
            for o in problem.obstacles:
                for a, b in S:
                    c += max(0.0, 3 * EE_CLEARANCE_M - segment_distance(o, a, b, 0.02)) ** 2
            return c
        c0 = obs_cost(q)
        if c0 > 0:
            g += 50.0 * obs_gain * np.array([(obs_cost(q + eps * e) - c0) / eps
                                             for e in np.eye(robot.n)])
    return g


def _resolved_rate(problem: Problem, robot: Robot, path: _Polyline, margin: float,
                   obs_gain: float = 1.0, abort_check: bool = True):
    """Track ``path`` (in W) over the horizon; returns the fine-grid (t, q, qd).

    With ``abort_check`` the integration stops early (t = None, and the arrays so far) when
    the joints leave their limits by ABORT_LIMIT_RAD or sigma_min drops below half the margin:
    that attempt would fail its checks anyway."""
    T, N = problem.horizon.duration, problem.horizon.intervals
    M = N * SUBSTEPS
    dt = T / M
    ff = problem.free_floating
    q = np.array(problem.start.q, dtype=float)
    base = np.array(problem.start.base, dtype=float)
    Q = np.empty((M + 1, robot.n))
    QD = np.zeros((M + 1, robot.n))
    Q[0] = q
    redundant = robot.n > robot.ee_dim
    L = path.length
    from ffplan.planner.model.simulate import _normalize, base_pose_rate

    def rate(tt, q, base):
        s, ds, _ = minimum_jerk(tt / T)
        x_ref, tangent = path.at(L * s)
        xd_ref = tangent * L * ds / T
        x = robot.ee_position(base, q)
        J = task_jacobian(robot, q, base, ff)
        sv = np.linalg.svd(J, compute_uv=False)
        lam = 0.0 if sv[-1] > margin else (margin - sv[-1]) + 1e-4
        Jp = J.T @ np.linalg.inv(J @ J.T + lam ** 2 * np.eye(J.shape[0]))
        qd = Jp @ (xd_ref + K_TRACK * (x_ref - x))
        if redundant:
            qd += (np.eye(robot.n) - Jp @ J) @ (-K_NULL * _null_gradient(problem, robot, q, base, margin,
                                                                      obs_gain))
        return qd

    def base_rate(q, qd, base):
        if not ff:
            return np.zeros_like(base)
        return base_pose_rate(robot, base, _Z(robot, q) @ qd)

    for k in range(M):
        tt = k * dt
        if abort_check and k % SUBSTEPS == 0 and (
                np.any(q < robot.lower - ABORT_LIMIT_RAD) or np.any(q > robot.upper + ABORT_LIMIT_RAD)
                or sigma_check(robot, q, ff) < 0.5 * margin):
            return None, Q[: k + 1], QD[: k + 1], robot.ee_position(base, q)
        qd1 = rate(tt, q, base)
        QD[k] = qd1
        qm = q + 0.5 * dt * qd1
        bm = _normalize(robot, base + 0.5 * dt * base_rate(q, qd1, base))
        qd2 = rate(tt + 0.5 * dt, qm, bm)
        base = _normalize(robot, base + dt * base_rate(qm, qd2, bm))
        q = q + dt * qd2
        Q[k + 1] = q
    QD[M] = 0.0
    QD[0] = 0.0
    return np.linspace(0, T, M + 1), Q, QD, robot.ee_position(base, q)


def _knots_from_fine(problem: Problem, Q, QD):
    N = problem.horizon.intervals
    idx = np.arange(0, N * SUBSTEPS + 1, SUBSTEPS)
    q, qd = Q[idx].copy(), QD[idx].copy()
    qd[0] = 0.0
    qd[-1] = 0.0
    return problem.t_knots(), q, qd


def _replay_knots(problem: Problem, robot: Robot, t, q, qd, samples: int = 4):
    """Base and ee at the knots, and the dense check samples (t, q, base) of the knot trajectory."""
    from ffplan.planner.model.simulate import hermite
    base0 = np.array(problem.start.base, dtype=float)
    N = len(t) - 1
    tt = np.linspace(t[0], t[-1], N * samples + 1)
    if problem.free_floating:
        sub = 4 * samples
        res = free_floating(robot, t, q, qd, base0, substeps=sub, t_out=tt)
        qs, bases = res.q, res.base
        kb = bases[::samples]
        kee = res.ee[::samples]
    else:
        qs, _, _ = hermite(t, q, qd, tt)
        bases = np.tile(base0, (len(tt), 1))
        kb = np.tile(base0, (N + 1, 1))
        kee = np.array([robot.ee_position(base0, qk) for qk in q])
    return kb, kee, tt, qs, bases


def _check(problem: Problem, robot: Robot, tt, qs, bases, band, margin):
    """Check dense samples; returns (ok, checks dict, index of the first failure or None, reason)."""
    ff = problem.free_floating
    sig = np.array([sigma_check(robot, qq, ff) for qq in qs])
    lim = problem.limits
    tol = 1e-9
    within = np.all((qs >= lim.lower - tol) & (qs <= lim.upper + tol), axis=1)
    clear = np.array([min_clearance(problem, robot, b, qq) for b, qq in zip(bases, qs)])
    if band is not None:
        R = np.array([mo.ee_cm_distance(robot, qq) for qq in qs])
        piw = (R >= band[0]) & (R <= band[1])
    else:
        R = None
        piw = np.ones(len(qs), dtype=bool)
    checks = {"min_sigma": float(sig.min()), "sigma_required": float(margin),
              "joint_limits_ok": bool(within.all()), "min_clearance_m": float(clear.min()),
              "in_piw": None if band is None else bool(piw.all()), "samples": int(len(qs)),
              "max_rate_ratio": None}
    bad = (sig < margin) | ~within | (clear < LINK_CLEARANCE_M) | ~piw
    if not bad.any():
        return True, checks, None, ""
    i = int(np.argmax(bad))
    why = []
    if sig[i] < margin:
        why.append(f"sigma_min {sig[i]:.4f} < {margin:.4f}")
    if not within[i]:
        why.append("joint limit")
    if clear[i] < LINK_CLEARANCE_M:
        why.append(f"obstacle clearance {clear[i]:.4f} m")
    if not piw[i]:
        why.append(f"R = {R[i]:.4f} m outside the PIW band")
    return False, checks, i, f"t = {tt[i]:.3f} s: " + ", ".join(why)


# --------------------------------------------------------------------------------------------
# seeds
# --------------------------------------------------------------------------------------------
def _rate_ratio(problem, qd):
    return float(np.max(np.abs(qd) / problem.limits.rate))


def ompl_seed(problem: Problem, *, time_limit_s: float = OMPL_TIME_S) -> Seed:
    """OMPL seed path turned into a joint trajectory (module docstring).

    Raises:
        SeedError: no valid path (message says which check failed and where).
    """
    t_start = time.perf_counter()
    robot = problem.robot_model()
    used_seed = set_ompl_seed(problem.solver.seed)
    if robot.planar or problem.limits.piw or not problem.free_floating:
        band, band_msg = piw_band(problem)
    else:
        # Spatial arms: the singular set of the full 6-row J* (wrist and elbow singularities)
        # spans almost every radius, so ffplan.planner.analysis.singularity's PIW is a small ball about the CM
        # (spatial6 / spatial7: < 0.6 m, inside the spacecraft).  Its analysis takes seconds;
        # it is skipped and the singularity margin is checked along the path instead.
        band, band_msg = None, ("spatial arm: PIW not analysed for the seed (the full-row "
                                "singular set covers almost every radius)")
    try:
        seed = _workspace_seed(problem, robot, used_seed, time_limit_s, band, band_msg)
    except SeedError as exc:
        if band is not None or not (problem.free_floating and robot.planar):
            raise
        log.info("workspace seed failed (%s); trying a reorientation seed", exc)
        seed = _reorientation_seed(problem, robot, used_seed, time_limit_s,
                                   f"{band_msg}; workspace seed failed ({exc.message})")
    seed.plan_time_s = time.perf_counter() - t_start
    return seed


def _workspace_seed(problem, robot, used_seed, time_limit_s, band, band_msg) -> Seed:
    ff = problem.free_floating
    d = robot.ee_dim
    margin = max(problem.solver.sigma_margin, SIGMA_FLOOR)
    if ff:
        centre = problem.start_com()[:d]
        rmin, rmax = reach_radii(robot, "cm", problem.limits.joint)
    else:
        centre = _mount(robot, problem.start.base)
        rmin, rmax = reach_radii(robot, "mount", problem.limits.joint)
    x0 = robot.ee_position(problem.start.base, problem.start.q)
    xg = np.asarray(problem.goal.ee_position, dtype=float)
    lo_r, hi_r = rmin + SHELL_EDGE_M, rmax - SHELL_EDGE_M
    if band is not None:
        lo_r, hi_r = max(lo_r, band[0] + PIW_EDGE_M), min(hi_r, band[1] - PIW_EDGE_M)
    forbidden: list[tuple[np.ndarray, float]] = []

    def valid(x, strict=True):
        r = float(np.linalg.norm(x - centre))
        if strict and not (lo_r <= r <= hi_r):
            return False
        for o in problem.obstacles:
            if o.distance(x) < EE_CLEARANCE_M:
                return False
        for c, rad in forbidden:
            if np.linalg.norm(x - c) < rad:
                return False
        return True

    for name, x in (("start", x0), ("goal", xg)):
        fld = "goal.ee_position" if name == "goal" else "start.q"
        r = float(np.linalg.norm(x - centre))
        if band is not None and not (band[0] <= r <= band[1]):
            raise SeedError(f"the {name} end effector is outside the PIW band {band}", field=fld,
                            value=x.tolist(), allowed=f"|x - CM| in {band} m")
        # an end point near the band / shell edge widens the band just enough to include it
        lo_r, hi_r = min(lo_r, r - 1e-6), max(hi_r, r + 1e-6)
        if not valid(x, strict=False):
            raise SeedError(f"the {name} end effector is within {EE_CLEARANCE_M} m of an obstacle",
                            field=fld, value=x.tolist(), allowed=f"clearance >= {EE_CLEARANCE_M} m")
    low, high = centre - rmax, centre + rmax
    last_reason = "no attempt"
    obs_gain = 1.0
    P = None
    max_attempts = MAX_REPLANS + 1 if (band is not None or not (ff and robot.planar)) else 2
    for attempt in range(max_attempts):
        if P is None:
            P = _rrt_connect(d, low, high, valid, x0, xg, time_limit_s,
                             range_frac=0.05, resolution=0.002)
        if P is None:
            raise SeedError(f"OMPL RRTConnect found no workspace path in {time_limit_s:g} s "
                            f"({band_msg}; {len(forbidden)} forbidden balls; last: {last_reason})",
                            field="goal.ee_position", value=xg.tolist(),
                            allowed="a goal connected to the start inside the valid region")
        Ps = _smooth_polyline(P)
        if not all(valid(p) or np.allclose(p, x0) or np.allclose(p, xg) for p in Ps):
            Ps = P
        path = _Polyline(Ps)
        tf, Q, QD, x_abort = _resolved_rate(problem, robot, path, margin, obs_gain)
        if tf is None:
            t_abort = (len(Q) - 1) * problem.horizon.duration / (problem.horizon.intervals * SUBSTEPS)
            last_reason = (f"t = {t_abort:.3f} s: the resolved rate left the joint limits or the "
                           f"singularity margin")
            if np.linalg.norm(x_abort - x0) < FORBID_RADIUS_M + 1e-3 or \
                    np.linalg.norm(x_abort - xg) < FORBID_RADIUS_M + 1e-3:
                break
            forbidden.append((x_abort, FORBID_RADIUS_M))
            P = None
            log.info("seed attempt %d aborted (%s): forbidding a ball at %s", attempt + 1,
                     last_reason, x_abort)
            continue
        t, q, qd = _knots_from_fine(problem, Q, QD)
        kb, kee, tt, qs, bases = _replay_knots(problem, robot, t, q, qd)
        ok, checks, i, reason = _check(problem, robot, tt, qs, bases, band, margin)
        checks["max_rate_ratio"] = _rate_ratio(problem, qd)
        checks["attempts"] = attempt + 1
        if ok:
            msg = (f"workspace RRTConnect path ({path.length:.3f} m, {len(P)} waypoints), "
                   f"resolved rate over {problem.horizon.duration:g} s; {band_msg}; "
                   f"min sigma {checks['min_sigma']:.4f} >= {margin:.4f}; "
                   f"final ee error {np.linalg.norm(kee[-1] - xg):.2e} m")
            if band is None and ff:
                msg += "; PIW band not applied (singularity margin checked along the path)"
            return Seed(t=t, q=q, qd=qd, base=kb, ee=kee, rng_seed=used_seed,
                        planner_name="RRTConnect (workspace)", path_length=path.length,
                        status="ok", message=msg, path=P, min_sigma=checks["min_sigma"],
                        min_clearance=checks["min_clearance_m"], in_piw=checks["in_piw"],
                        piw_band=band, checks=checks)
        last_reason = reason
        if "obstacle clearance" in reason and obs_gain < 16 and \
                checks["min_clearance_m"] > -EE_CLEARANCE_M:
            # a link grazes an obstacle: same path, stronger null-space avoidance (redundant arms)
            if robot.n > d:
                obs_gain *= 4.0
                log.info("seed attempt %d failed (%s): obstacle gain -> %g", attempt + 1, reason,
                         obs_gain)
                continue
        x_bad = robot.ee_position(bases[i], qs[i])
        if np.linalg.norm(x_bad - x0) < FORBID_RADIUS_M + 1e-3 or \
                np.linalg.norm(x_bad - xg) < FORBID_RADIUS_M + 1e-3:
            break
        forbidden.append((x_bad, FORBID_RADIUS_M))
        P = None
        log.info("seed attempt %d failed (%s): forbidding a ball at %s", attempt + 1, reason, x_bad)
    raise SeedError(f"no valid seed after {attempt + 1} attempts: {last_reason}",
                    field="goal.ee_position", value=xg.tolist(),
                    allowed="a goal reachable inside the PIW, clear of obstacles",
                    hint="lower solver.sigma_margin or move the obstacles / goal")


# --------------------------------------------------------------------------------------------
# reorientation seed (goal outside the start's PIW component)
# --------------------------------------------------------------------------------------------
def _radius_fn(robot):
    return lambda q: mo.ee_cm_distance(robot, q)


def _project_radius(robot, q, R_goal, iters=30):
    """Newton steps on R(q) = R_goal (minimum-norm), clipped to the limits."""
    q = np.array(q, dtype=float)
    Rf = _radius_fn(robot)
    for _ in range(iters):
        r = Rf(q) - R_goal
        if abs(r) < 1e-10:
            break
        g = np.array([(Rf(q + 1e-6 * e) - Rf(q - 1e-6 * e)) / 2e-6 for e in np.eye(robot.n)])
        q = np.clip(q - r * g / max(float(g @ g), 1e-12), robot.lower, robot.upper)
    return q, abs(Rf(q) - R_goal)


def _r_local(robot, q) -> np.ndarray:
    """p_E - c in base axes (base at the origin) [m]. Shape (2|3,)."""
    b = robot.identity_base()
    return robot.ee_position(b, q) - robot.com(b, q)[: robot.ee_dim]


def _attitude_change(robot, Qpath) -> float:
    """∫ z2(q) dq along a joint polyline (midpoint rule on each segment) [rad] (planar)."""
    tot = 0.0
    for a, b in zip(Qpath[:-1], Qpath[1:]):
        tot += float(_z2(robot, 0.5 * (a + b))[0] @ (b - a))
    return tot


def _densify(Qpath, step):
    out = [Qpath[0]]
    for a, b in zip(Qpath[:-1], Qpath[1:]):
        k = max(1, int(math.ceil(np.linalg.norm(b - a) / step)))
        for s in np.linspace(0, 1, k + 1)[1:]:
            out.append((1 - s) * a + s * b)
    return np.array(out)


def _loop(q0, u, w, rho, k, npts=48):
    """k joint-space circles of radius rho through q0 in the plane (u, w). Shape (k*npts+1, n)."""
    phi = np.linspace(0, 2 * np.pi * k, k * npts + 1)
    return q0 + rho * ((np.cos(phi) - 1)[:, None] * u + np.sin(phi)[:, None] * w)


def _reorientation_seed(problem, robot, used_seed, time_limit_s, band_msg) -> Seed:
    margin = max(problem.solver.sigma_margin, SIGMA_FLOOR)
    q0 = np.array(problem.start.q, dtype=float)
    th0 = float(problem.start.base[2])
    c0 = problem.start_com()[:2]
    g = np.asarray(problem.goal.ee_position, dtype=float)
    Rg = float(np.linalg.norm(g - c0))
    ang_goal = math.atan2(g[1] - c0[1], g[0] - c0[0])
    rng = np.random.default_rng(problem.solver.seed)
    lo, hi = robot.lower, robot.upper

    def valid_q(q):
        return bool(np.all(q >= lo) and np.all(q <= hi) and sigma_check(robot, q, True) >= margin)

    if not valid_q(q0):
        raise SeedError("the start is within the singularity margin", field="start.q",
                        value=q0.tolist(), allowed=f"sigma_min(J*) >= {margin}")
    # 1. goal configurations on the level set R(q) = Rg, above the margin
    cands = []
    for _ in range(120):
        qc, err = _project_radius(robot, rng.uniform(lo, hi), Rg)
        if err < 1e-8 and valid_q(qc) and sigma_check(robot, qc, True) >= 2 * margin:
            cands.append(qc)
    if not cands:
        raise SeedError(f"no configuration with R(q) = {Rg:.3f} m keeps sigma_min(J*) >= "
                        f"{2 * margin:.3f}", field="goal.ee_position", value=g.tolist(),
                        allowed="a goal radius reachable away from dynamic singularities")
    def mismatch0(qc, Pd):
        rl = _r_local(robot, qc)
        th_req = ang_goal - math.atan2(rl[1], rl[0])
        return (th_req - th0 - _attitude_change(robot, Pd) + math.pi) % (2 * math.pi) - math.pi

    # rank the candidates by the attitude mismatch a straight joint line would leave
    def rank(qc):
        Pd = _densify(np.vstack([q0, qc]), 0.05)
        return abs(mismatch0(qc, Pd)) + 0.05 * float(np.linalg.norm(qc - q0))
    cands.sort(key=rank)
    # 2. joint-space OMPL paths q0 -> q_g that keep the margin; attitude mismatch of each
    best = None
    tried = found = 0
    for qc in cands[:8]:
        tried += 1
        P = _rrt_connect(robot.n, lo, hi, valid_q, q0, qc, min(time_limit_s, 0.5),
                         range_frac=0.1, resolution=0.002)
        if P is None:
            continue
        found += 1
        Pd = _densify(P, 0.01)
        d1 = mismatch0(qc, Pd)
        length = float(np.sum(np.linalg.norm(np.diff(Pd, axis=0), axis=1)))
        score = abs(d1) + 0.05 * length
        if best is None or score < best[0]:
            best = (score, qc, P, Pd, d1)
        if abs(d1) < 0.02 or found >= 3:
            break
    if best is None:
        raise SeedError(f"OMPL found no joint path from the start to any of {tried} goal "
                        f"configurations keeping sigma_min(J*) >= {margin:.3f}",
                        field="goal.ee_position", value=g.tolist(),
                        allowed="a goal whose configurations connect to the start")
    _, qg, P, Pd, d1 = best
    # 3. reorientation loops at q0 in the joint plane with the largest attitude curl
    n = robot.n
    E = np.eye(n)
    planes = [(E[i], E[j]) for i in range(n) for j in range(i + 1, n)]

    def loop_change(u, w, rho, k=1):
        return _attitude_change(robot, _loop(q0, u, w, rho, k))

    def loop_ok(u, w, rho, k=1):
        return all(valid_q(qq) for qq in _loop(q0, u, w, rho, 1, 24))

    # candidate loops: every joint plane, 8 directions of the circle's centre from q0, the
    # largest valid radius up to RHO_MAX; keep the one that turns the base most per loop
    options = []
    for e1, e2 in planes:
        for a in np.linspace(0, 2 * np.pi, 8, endpoint=False):
            uu = math.cos(a) * e1 + math.sin(a) * e2
            ww = -math.sin(a) * e1 + math.cos(a) * e2
            rr = RHO_MAX
            while rr > 0.05 and not loop_ok(uu, ww, rr):
                rr *= 0.8
            if rr > 0.05:
                options.append((abs(loop_change(uu, ww, rr)), uu, ww, rr))
    if not options:
        raise SeedError("no valid reorientation loop at the start", field="start.q",
                        value=q0.tolist(), allowed="a start away from limits and singularities")
    _, u, w, rho_max = max(options, key=lambda o: o[0])
    dmax = loop_change(u, w, rho_max)
    if abs(d1) > ATT_TOL and abs(dmax) < 1e-9:
        raise SeedError("reorientation loops at the start do not change the attitude",
                        field="goal.ee_position", value=g.tolist())
    if dmax * d1 < 0:        # reverse the loop direction
        w = -w
        dmax = -dmax
    k = max(1, int(math.ceil(abs(d1) / abs(dmax) - 1e-12))) if abs(d1) > ATT_TOL else 0

    def build(rho):
        loops = _loop(q0, u, w, rho, k) if k > 0 else q0[None, :]
        return np.vstack([loops, Pd[1:]])

    def final_error(rho):
        Qp = build(rho)
        seed = _time_joint_path(problem, robot, Qp, substeps=6)
        return seed, float(np.linalg.norm(seed.ee[-1] - g)), Qp

    # 4. tune the loop radius on the replayed knots (secant on the attitude mismatch)
    def mismatch(rho):
        seed, _, Qp = final_error(rho)
        rl = _r_local(robot, seed.q[-1])
        th_req = ang_goal - math.atan2(rl[1], rl[0])
        return (th_req - float(seed.base[-1, 2]) + math.pi) % (2 * math.pi) - math.pi, seed, Qp

    if k > 0:
        # regula falsi (Illinois) on the replayed attitude mismatch, rho in (0, rho_max]
        a, b = 0.0, rho_max
        fa, _, _ = mismatch(a)
        fb, seed, Qp = mismatch(b)
        rho = b
        side = 0
        for _ in range(25):
            if fa * fb > 0 or abs(fb) < ATT_TOL:
                break
            rho = (a * fb - b * fa) / (fb - fa)
            fr, seed, Qp = mismatch(rho)
            if abs(fr) < ATT_TOL:
                break
            if fr * fb < 0:
                a, fa = b, fb
                side = 0
            else:
                fa *= 0.5 if side == 1 else 1.0
                side = 1
            b, fb = rho, fr
    else:
        rho = 0.0
        _, seed, Qp = mismatch(0.0)
    seed = _time_joint_path(problem, robot, Qp)
    seed.rng_seed = used_seed
    seed.path = Qp
    seed.planner_name = "RRTConnect (joint space) + reorientation"
    # checks on the replayed knots
    kb, kee, tt, qs, bases = _replay_knots(problem, robot, seed.t, seed.q, seed.qd)
    ok, checks, i, reason = _check(problem, robot, tt, qs, bases, None, margin)
    checks["max_rate_ratio"] = _rate_ratio(problem, seed.qd)
    checks["loops"] = k
    checks["loop_radius_rad"] = float(rho)
    seed.checks = checks
    seed.min_sigma = checks["min_sigma"]
    seed.min_clearance = checks["min_clearance_m"]
    err = seed.ee_error(g)
    seed.message = (f"{band_msg}: reorientation seed — {k} joint-space loop(s) of radius "
                    f"{rho:.3f} rad at the start, then a joint RRTConnect path to a configuration "
                    f"with R = {Rg:.3f} m; min sigma {checks['min_sigma']:.4f}; final ee error "
                    f"{err:.2e} m" + ("" if ok else f"; check failed at {reason}"))
    seed.status = "ok" if ok else "unchecked"
    return seed


def _time_joint_path(problem, robot, Qpath, substeps: int | None = None) -> Seed:
    """Minimum-jerk timing of a joint polyline over the horizon; knots, replayed base and ee."""
    Ps = _Polyline(Qpath)
    t = problem.t_knots()
    T = problem.horizon.duration
    q = np.empty((len(t), robot.n))
    qd = np.empty_like(q)
    for i, ti in enumerate(t):
        s, ds, _ = minimum_jerk(ti / T)
        p, tan = Ps.at(Ps.length * s)
        q[i], qd[i] = p, tan * Ps.length * ds / T
    qd[0] = qd[-1] = 0.0
    if substeps is not None and problem.free_floating:
        res = free_floating(robot, t, q, qd, np.array(problem.start.base, dtype=float),
                            substeps=substeps)
        kb, kee = res.base, res.ee
    else:
        kb, kee, _, _, _ = _replay_knots(problem, robot, t, q, qd)
    return Seed(t=t, q=q, qd=qd, base=kb, ee=kee, rng_seed=None, planner_name="",
                path_length=Ps.length, status="", message="", path=np.asarray(Qpath))


# --------------------------------------------------------------------------------------------
# IK and the straight seed
# --------------------------------------------------------------------------------------------
def ik_goal(problem: Problem, q_init=None, rng: np.random.Generator | None = None,
            tol: float = 1e-9, max_iter: int = 200, restarts: int = 20):
    """Joint angles that put the end effector on the goal (position only) [rad]. Shape (n,).

    Free-floating: the VM relation with the CM fixed at ``c0`` and the base attitude at the
    goal attitude (when given) or the start attitude: ``c0 + R (r(q)) = goal`` with
    ``r(q) = p_E - c`` in base axes; free-flying: the base held at its start pose.  Damped
    least squares from ``q_init`` (default the start) and seeded random restarts; the solution
    within the limits with the largest sigma_min wins among the converged ones closest to
    ``q_init``.  Returns ``(q, residual [m])``.
    """
    robot = problem.robot_model()
    rng = rng or np.random.default_rng(problem.solver.seed)
    g = np.asarray(problem.goal.ee_position, dtype=float)
    d = robot.ee_dim
    ff = problem.free_floating
    if ff:
        base_att = np.array(problem.start.base, dtype=float)
        if problem.goal.base_attitude is not None:
            if robot.planar:
                base_att[2] = float(problem.goal.base_attitude)
            else:
                base_att[3:7] = np.asarray(problem.goal.base_attitude, dtype=float)
        Rb = robot.base_rotation(base_att)[:d, :d]
        target = Rb.T @ (g - problem.start_com()[:d])
        f = lambda q: _r_local(robot, q) - target                      # noqa: E731
    else:
        base0 = np.array(problem.start.base, dtype=float)
        f = lambda q: robot.ee_position(base0, q) - g                  # noqa: E731
    lo, hi = robot.lower, robot.upper
    q_init = np.array(problem.start.q if q_init is None else q_init, dtype=float)

    def solve(q):
        for _ in range(max_iter):
            e = f(q)
            if np.linalg.norm(e) < tol:
                break
            J = np.array([(f(q + 1e-7 * ei) - e) / 1e-7 for ei in np.eye(robot.n)]).T
            dq = J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(d), e)
            q = np.clip(q - dq, lo, hi)
        return q, float(np.linalg.norm(f(q)))

    best = None
    for r in range(restarts + 1):
        qs = q_init if r == 0 else rng.uniform(lo, hi)
        q, res = solve(qs)
        if res > 1e-6:
            continue
        score = float(np.linalg.norm(q - q_init)) - 0.5 * sigma_check(robot, q, ff)
        if best is None or score < best[0]:
            best = (score, q, res)
        if r == 0 and sigma_check(robot, q, ff) > 2 * max(problem.solver.sigma_margin, SIGMA_FLOOR):
            break
    if best is None:
        raise SeedError("inverse kinematics found no configuration for the goal",
                        field="goal.ee_position", value=g.tolist(),
                        allowed="a goal reachable within the joint limits")
    return best[1], best[2]


def straight_seed(problem: Problem) -> Seed:
    """Straight joint-space line to :func:`ik_goal`'s solution, minimum-jerk timing (module doc)."""
    t0 = time.perf_counter()
    robot = problem.robot_model()
    qg, res = ik_goal(problem)
    q0 = np.array(problem.start.q, dtype=float)
    seed = _time_joint_path(problem, robot, np.vstack([q0, qg]))
    margin = max(problem.solver.sigma_margin, SIGMA_FLOOR)
    band, band_msg = piw_band(problem) if problem.free_floating else (None, "")
    kb, kee, tt, qs, bases = _replay_knots(problem, robot, seed.t, seed.q, seed.qd)
    ok, checks, i, reason = _check(problem, robot, tt, qs, bases, band, margin)
    checks["max_rate_ratio"] = _rate_ratio(problem, seed.qd)
    seed.planner_name = "straight"
    seed.status = "ok" if ok else "unchecked"
    seed.checks = checks
    seed.min_sigma, seed.min_clearance = checks["min_sigma"], checks["min_clearance_m"]
    seed.in_piw, seed.piw_band = checks["in_piw"], band
    err = seed.ee_error(problem.goal.ee_position)
    seed.message = (f"straight joint line to an IK solution (residual {res:.1e} m), minimum-jerk "
                    f"timing; final ee error after the free-floating replay {err:.3e} m"
                    + ("" if ok else f"; check failed at {reason}"))
    seed.plan_time_s = time.perf_counter() - t0
    return seed


def make_seed(problem: Problem, *, time_limit_s: float = OMPL_TIME_S) -> Seed:
    """The initial guess ``problem.solver.initial_guess`` asks for.

    "ompl": :func:`ompl_seed`; when it raises :class:`SeedError` the straight seed is returned
    with ``status = "fallback"`` and the reason in its message.  "straight": :func:`straight_seed`.
    """
    if problem.solver.initial_guess == "straight":
        return straight_seed(problem)
    try:
        return ompl_seed(problem, time_limit_s=time_limit_s)
    except SeedError as exc:
        log.warning("OMPL seed failed (%s); using the straight seed", exc)
        s = straight_seed(problem)
        s.status = "fallback"
        s.message = f"OMPL seed failed: {exc}; {s.message}"
        return s
