"""Resolved-rate tracking of a workspace path over the horizon: the workspace seed's joint motion.

The path (end-effector positions in W) is timed with the minimum-jerk law and tracked by

    qd = J^+ (xd_ref + K (x_ref - x)) + (I - J^+ J) (-k grad h)

(:func:`ffplan.planner.model.resolved_rate.tracking_rate`) with J = J* (free-floating, the
base pose following from momentum) or the fixed-base J_q (free-flying, base held); the
pseudo-inverse is damped near the singularity margin (:func:`singularity_damping`).  For a
redundant arm ``h`` (:func:`null_gradient`) keeps the joints centred, away from the
singularity and the links away from the obstacles.  The integration
(:func:`ffplan.planner.model.resolved_rate.integrate_rates`, explicit midpoint,
:data:`SUBSTEPS` steps per knot interval) stops early when the joints leave their limits
by :data:`ABORT_LIMIT_RAD` or ``sigma_min`` drops below half the margin: that attempt would
fail its checks anyway.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ffplan.planner.model import momentum as mo
from ffplan.planner.model.geometry import arm_segments, segment_distance
from ffplan.planner.model.resolved_rate import integrate_rates, tracking_rate
from ffplan.planner.model.robot import Robot
from ffplan.planner.planning.path_timing import Polyline, minimum_jerk
from ffplan.planner.planning.seed_trajectory import EE_CLEARANCE_M
from ffplan.planner.problem.spec import Problem

__all__ = ["SUBSTEPS", "K_TRACK", "K_NULL", "ABORT_LIMIT_RAD", "OBSTACLE_INFLUENCE_M",
           "singularity_damping", "null_gradient", "PathTracking", "track_path", "knots_from_fine"]

SUBSTEPS = 20              # resolved-rate steps per knot interval
K_TRACK = 20.0             # tracking feedback gain [1/s]
K_NULL = 2.0               # null-space gain [1/s]
ABORT_LIMIT_RAD = 0.05     # abort an attempt this far beyond a joint limit [rad]
OBSTACLE_INFLUENCE_M = 3 * EE_CLEARANCE_M   # links closer than this to an obstacle are pushed away [m]
FD_STEP = 1e-5             # finite-difference step of the null-space gradient [rad]


def singularity_damping(sigma_min: float, margin: float) -> float:
    """Damping lambda of the pseudo-inverse: 0 above the margin, growing below it [m/rad]."""
    return 0.0 if sigma_min > margin else (margin - sigma_min) + 1e-4


def _fd_gradient(f, q, f0) -> np.ndarray:
    return np.array([(f(q + FD_STEP * e) - f0) / FD_STEP for e in np.eye(len(q))])


def null_gradient(problem: Problem, robot: Robot, q, base, margin: float,
                  obs_gain: float = 1.0) -> np.ndarray:
    """Gradient of the null-space cost h(q): joint-limit centring, singularity and obstacles.
    Shape (n,)."""
    lo, hi = robot.lower, robot.upper
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    g = 2.0 * (q - mid) / half ** 2 * 0.1
    ff = problem.free_floating

    def sigma(qq):
        return mo.sigma_min(robot, qq, free_floating=ff)

    s0 = sigma(q)
    if s0 < 3 * margin:
        g -= _fd_gradient(sigma, q, s0) / max(s0, 1e-6)              # h += -log(sigma)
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


@dataclass
class PathTracking:
    """Result of :func:`track_path` on the fine grid (:data:`SUBSTEPS` steps per knot interval).

    Attributes:
        q, qd: joint angles [rad] and rates [rad/s] at the fine nodes reached. Shape (K, n).
        x_end: end effector at the last node reached (the abort point when aborted) [m].
        t_end: time of that node [s].
        aborted: the joints left their limits or sigma_min dropped below half the margin.
    """

    q: np.ndarray
    qd: np.ndarray
    x_end: np.ndarray
    t_end: float
    aborted: bool


def track_path(problem: Problem, robot: Robot, path: Polyline, margin: float,
               obs_gain: float = 1.0) -> PathTracking:
    """Track ``path`` (in W) over the horizon (module docstring)."""
    T, N = problem.horizon.duration, problem.horizon.intervals
    ff = problem.free_floating
    redundant = robot.n > robot.ee_dim
    L = path.length

    def rate(tt, q, base):
        s, ds, _ = minimum_jerk(tt / T)
        x_ref, tangent = path.at(L * s)
        x = robot.ee_position(base, q)
        J = mo.task_jacobian(robot, q, base, free_floating=ff)
        lam = singularity_damping(np.linalg.svd(J, compute_uv=False)[-1], margin)
        null = -K_NULL * null_gradient(problem, robot, q, base, margin, obs_gain) if redundant else None
        return tracking_rate(J, tangent * L * ds / T, x_ref - x, K_TRACK, damping=lam, null_rate=null)

    def abort(k, q, base):
        return k % SUBSTEPS == 0 and bool(
            np.any(q < robot.lower - ABORT_LIMIT_RAD) or np.any(q > robot.upper + ABORT_LIMIT_RAD)
            or mo.sigma_min(robot, q, free_floating=ff) < 0.5 * margin)

    tr = integrate_rates(robot, rate, problem.start.q, T, N * SUBSTEPS,
                         base0=problem.start.base, free_floating=ff, scheme="midpoint",
                         end_rate=False, abort=abort)
    qd = tr.qd
    if not tr.aborted:
        qd[0] = 0.0
    return PathTracking(q=tr.q, qd=qd, x_end=robot.ee_position(tr.base[-1], tr.q[-1]),
                        t_end=float(tr.t[-1]), aborted=tr.aborted)


def knots_from_fine(problem: Problem, tracking: PathTracking):
    """The knots ``(t, q, qd)`` of a completed tracking (every :data:`SUBSTEPS`-th node, at rest
    at both ends)."""
    N = problem.horizon.intervals
    idx = np.arange(0, N * SUBSTEPS + 1, SUBSTEPS)
    q, qd = tracking.q[idx].copy(), tracking.qd[idx].copy()
    qd[0] = 0.0
    qd[-1] = 0.0
    return problem.t_knots(), q, qd
