"""Resolved-rate tracking of a workspace path over the horizon: the workspace seed's joint motion.

The path (end-effector positions in W) is timed with the minimum-jerk law and tracked by

    qd = J^+ (xd_ref + K (x_ref - x)) + (I - J^+ J) (-k grad h)

(:func:`ffplan.planner.model.resolved_rate.tracking_rate`) with J = J* (free-floating, the
base pose following from momentum) or the fixed-base J_q (free-flying, base held); the
pseudo-inverse is damped near the singularity margin (:func:`singularity_damping`).  For a
redundant arm ``h`` (:func:`null_gradient`) keeps the joints centred, away from the
singularity, the links away from the obstacles and, on a spatial robot whose problem keeps an
arm-body margin (``limits.body_clearance_m``), the links away from the spacecraft's own body
(:func:`body_cost`: in the base frame, so it depends on the joints only).  The integration
(:func:`ffplan.planner.model.resolved_rate.integrate_rates`, explicit midpoint,
:func:`substeps_for` steps per knot interval: at least :data:`SUBSTEPS`, and enough that the
feedback gain times the step stays below :data:`MAX_GAIN_STEP`, inside the midpoint rule's
stability region) stops early when the joints leave their limits by :data:`ABORT_LIMIT_RAD`
or ``sigma_min`` drops below half the margin: that attempt would fail its checks anyway.

This is the reference: the seeds track by its compiled twin,
:func:`ffplan.planner.planning.rate_law.track` (tests/test_rate_law.py compares the two).

Every rate evaluation needs the task Jacobian, the end effector, ``Z(q)`` and
``sigma_min``: :class:`Kinematics` gets them from one pinocchio frame Jacobian and one CRBA
per (q, base) and keeps them for the base rate and the abort test at the same point.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ffplan.planner.model import momentum as mo
from ffplan.planner.model.body import body_distance_gradients, body_segment_distances
from ffplan.planner.model.geometry import arm_segments, segment_distance
from ffplan.planner.model.resolved_rate import integrate_rates, sym_inverse, tracking_rate
from ffplan.planner.model.robot import Robot
from ffplan.planner.model.simulate import base_pose_rate
from ffplan.planner.planning.path_timing import Polyline, minimum_jerk
from ffplan.planner.planning.seed_trajectory import EE_CLEARANCE_M
from ffplan.planner.problem.spec import Problem

__all__ = ["SUBSTEPS", "MAX_GAIN_STEP", "K_TRACK", "K_NULL", "ABORT_LIMIT_RAD", "OBSTACLE_INFLUENCE_M",
           "BODY_INFLUENCE_M", "BODY_WEIGHT", "singularity_damping", "null_gradient", "body_kept", "body_cost", "body_gradient",
           "substeps_for", "Kinematics", "PathTracking",
           "track_path", "knots_from_fine"]

SUBSTEPS = 2               # resolved-rate steps per knot interval, at least
MAX_GAIN_STEP = 1.5        # K_TRACK * step at most [-] (the midpoint rule is stable below 2)
K_TRACK = 20.0             # tracking feedback gain [1/s]
K_NULL = 2.0               # null-space gain [1/s]
ABORT_LIMIT_RAD = 0.05     # abort an attempt this far beyond a joint limit [rad]
OBSTACLE_INFLUENCE_M = 3 * EE_CLEARANCE_M   # links closer than this to an obstacle are pushed away [m]
FD_STEP = 1e-5             # finite-difference step of the null-space gradient [rad]
BODY_INFLUENCE_M = 0.1     # links closer than the body margin plus this to the body are pushed away [m]
BODY_WEIGHT = 50.0         # weight of the body term of h [1/m^2] (as the obstacles')


def singularity_damping(sigma_min: float, margin: float) -> float:
    """Damping lambda of the pseudo-inverse: 0 above the margin, growing below it [m/rad]."""
    return 0.0 if sigma_min > margin else (margin - sigma_min) + 1e-4


def _fd_gradient(f, q, f0) -> np.ndarray:
    return np.array([(f(q + FD_STEP * e) - f0) / FD_STEP for e in np.eye(len(q))])


def null_gradient(problem: Problem, robot: Robot, q, base, margin: float,
                  obs_gain: float = 1.0, sigma0: float | None = None) -> np.ndarray:
    """Gradient of the null-space cost h(q): joint-limit centring, singularity, the body and
    obstacles.  ``sigma0``: sigma_min at ``q`` when the caller has it. Shape (n,)."""
    lo, hi = robot.lower, robot.upper
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    g = 2.0 * (q - mid) / half ** 2 * 0.1
    ff = problem.free_floating

    def sigma(qq):
        return mo.sigma_min(robot, qq, free_floating=ff)

    s0 = sigma(q) if sigma0 is None else sigma0
    if s0 < 3 * margin:
        g -= _fd_gradient(sigma, q, s0) / max(s0, 1e-6)              # h += -log(sigma)
    if body_kept(problem, robot):
        g += BODY_WEIGHT * body_gradient(robot, q, problem.limits.body_clearance_m + BODY_INFLUENCE_M)
    if problem.obstacles:
        def obs_cost(qq):
            c = 0.0
            for o in problem.obstacles:
                for a, b in arm_segments(robot, base, qq):
                    c += max(0.0, OBSTACLE_INFLUENCE_M - segment_distance(o, a, b, 0.02)) ** 2
            return c
        c0 = obs_cost(q)
        if c0 > 0:
            g += 50.0 * obs_gain * _fd_gradient(obs_cost, q, c0)
    return g


def body_kept(problem: Problem, robot: Robot) -> bool:
    """Whether the null-space cost has the body term: a spatial robot and a body margin (the
    compiled law, :mod:`ffplan.planner.planning.rate_law`, has it for spatial robots only; the
    planar default margin is off, docs/problems.md)."""
    return problem.limits.body_clearance_m is not None and not robot.planar


def body_cost(robot: Robot, Q, influence: float) -> np.ndarray:
    """``sum_j max(0, influence - d_j(q))^2`` over the body segments
    (:func:`ffplan.planner.model.body.body_segments`), ``d_j`` the segment's exact distance
    from the body box [m] (:func:`ffplan.planner.model.body.body_segment_distances`), at each
    configuration of ``Q`` (shape (K, n)). Shape (K,)."""
    d = body_segment_distances(robot, Q)                                # (K, segments)
    return np.square(np.maximum(influence - d, 0.0)).sum(axis=1)


def body_gradient(robot: Robot, q, influence: float) -> np.ndarray:
    """Gradient of :func:`body_cost` at ``q`` (n,), analytic
    (:func:`ffplan.planner.model.body.body_distance_gradients`) [m^2/rad]. Shape (n,)."""
    d, G = body_distance_gradients(robot, q)
    return -2.0 * (np.maximum(influence - d, 0.0) @ G)


def substeps_for(problem: Problem) -> int:
    """Resolved-rate steps per knot interval (module docstring)."""
    h = problem.horizon.duration / problem.horizon.intervals
    return max(SUBSTEPS, int(math.ceil(K_TRACK * h / MAX_GAIN_STEP)))


def _sigma_min(J: np.ndarray) -> float:
    """Smallest singular value of a (2, n) matrix in closed form (the smaller eigenvalue of
    J J^T), of others by SVD."""
    if J.shape[0] != 2:
        return float(np.linalg.svd(J, compute_uv=False)[-1])
    a, b, c = float(J[0] @ J[0]), float(J[0] @ J[1]), float(J[1] @ J[1])
    lam = 0.5 * (a + c) - math.sqrt(max(0.25 * (a - c) ** 2 + b * b, 0.0))
    return math.sqrt(max(lam, 0.0))


class Kinematics:
    """What the rate law needs at ``(q, base)``, from one frame Jacobian and one CRBA, kept for
    the last two points evaluated: ``J`` task Jacobian in W (position rows; J* free-floating,
    J_q free-flying), ``x`` end effector in W [m], ``Z`` base rate map (free-floating, else
    None), ``sigma`` sigma_min of ``J`` and ``sigma_sing`` of the singularity rows
    (:func:`ffplan.planner.model.momentum.singularity_rows`) [m/rad]."""

    def __init__(self, problem: Problem, robot: Robot):
        self.robot, self.ff = robot, problem.free_floating
        d = robot.ee_dim
        self.pos = [0, 1] if robot.planar else [0, 1, 2]
        full = [0, 1, 5] if robot.planar else list(range(6))
        self.sing = self.pos if mo.singularity_rows(robot) == "position" else full
        self._cache: dict = {}
        self._d = d
        self._tril = np.tril_indices(robot.nb, -1)

    def at(self, q, base) -> dict:
        """``{J, x, Z, sigma, sigma_sing}`` at joint angles ``q`` (n,) [rad] and base pose
        ``base`` (3|7,) (None: the origin of W)."""
        key = (q.tobytes(), None if base is None else base.tobytes())
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        r = self.robot
        model, data, nb = r.model, r.data, r.nb
        qf = r.qfull(r.identity_base() if base is None else base, q)
        J6 = pin.computeFrameJacobian(model, data, qf, r.ee_id, pin.LOCAL_WORLD_ALIGNED)
        x = data.oMf[r.ee_id].translation[: self._d].copy()
        Z = None
        if self.ff:
            M = pin.crba(model, data, qf)               # upper triangle filled
            if nb == 3:                     # sym_inverse reads the upper triangle only
                Z = -sym_inverse(M[:3, :3]) @ M[:3, 3:]
            else:
                A = M[:nb, :nb].copy()
                A[self._tril] = A.T[self._tril]
                Z = -np.linalg.solve(A, M[:nb, nb:])
            Jall = J6[:, nb:] + J6[:, :nb] @ Z
        else:
            Jall = J6[:, nb:]
        J = Jall[self.pos]
        s = _sigma_min(J)
        s_sing = s if self.sing is self.pos else float(np.linalg.svd(Jall[self.sing], compute_uv=False)[-1])
        out = {"J": J, "x": x, "Z": Z, "sigma": s, "sigma_sing": s_sing}
        if len(self._cache) >= 2:
            self._cache.pop(next(iter(self._cache)))
        self._cache[key] = out
        return out


@dataclass
class PathTracking:
    """Result of :func:`track_path` on the fine grid (``substeps`` steps per knot interval).

    Attributes:
        q, qd: joint angles [rad] and rates [rad/s] at the fine nodes reached. Shape (K, n).
        x_end: end effector at the last node reached (the abort point when aborted) [m].
        t_end: time of that node [s].
        aborted: the joints left their limits or sigma_min dropped below half the margin.
        substeps: steps per knot interval (:func:`substeps_for`).
    """

    q: np.ndarray
    qd: np.ndarray
    x_end: np.ndarray
    t_end: float
    aborted: bool
    substeps: int = SUBSTEPS


def track_path(problem: Problem, robot: Robot, path: Polyline, margin: float,
               obs_gain: float = 1.0) -> PathTracking:
    """Track ``path`` (in W) over the horizon (module docstring)."""
    T, N = problem.horizon.duration, problem.horizon.intervals
    ff = problem.free_floating
    redundant = robot.n > robot.ee_dim
    L = path.length
    sub = substeps_for(problem)
    kin = Kinematics(problem, robot)

    def rate(tt, q, base):
        s, ds, _ = minimum_jerk(tt / T)
        x_ref, tangent = path.at(L * s)
        k = kin.at(q, base)
        lam = singularity_damping(k["sigma"], margin)
        null = (-K_NULL * null_gradient(problem, robot, q, base, margin, obs_gain, sigma0=k["sigma_sing"])
                if redundant else None)
        # full row rank: sigma > margin when undamped
        return tracking_rate(k["J"], tangent * L * ds / T, x_ref - k["x"], K_TRACK, damping=lam,
                             null_rate=null, full_rank=True)

    def base_rate(q, qd, base):
        if not ff:
            return np.zeros_like(base)
        return base_pose_rate(robot, base, kin.at(q, base)["Z"] @ qd)

    def abort(k, q, base):
        return k % sub == 0 and bool(
            np.any(q < robot.lower - ABORT_LIMIT_RAD) or np.any(q > robot.upper + ABORT_LIMIT_RAD)
            or kin.at(q, base)["sigma_sing"] < 0.5 * margin)

    tr = integrate_rates(robot, rate, problem.start.q, T, N * sub,
                         base0=np.asarray(problem.start.base, dtype=float), free_floating=ff,
                         scheme="midpoint", end_rate=False, abort=abort, base_rate=base_rate)
    qd = tr.qd
    if not tr.aborted:
        qd[0] = 0.0
    return PathTracking(q=tr.q, qd=qd, x_end=kin.at(tr.q[-1], tr.base[-1])["x"],
                        t_end=float(tr.t[-1]), aborted=tr.aborted, substeps=sub)


def knots_from_fine(problem: Problem, tracking: PathTracking):
    """The knots ``(t, q, qd)`` of a completed tracking (every ``tracking.substeps``-th node, at
    rest at both ends)."""
    N = problem.horizon.intervals
    idx = np.arange(0, N * tracking.substeps + 1, tracking.substeps)
    q, qd = tracking.q[idx].copy(), tracking.qd[idx].copy()
    qd[0] = 0.0
    qd[-1] = 0.0
    return problem.t_knots(), q, qd
