"""Seed paths (initial guesses) for the OCP: OMPL paths inside the PIW, and a straight line.

A zero initial guess for the nonholonomic OCP makes Ipopt report an
infeasible problem on reachable goals (docs/physics.md, "Seed"); a dynamically consistent
seed avoids that.  :func:`make_seed` returns the seed ``problem.solver.initial_guess`` asks for:

* ``"ompl"`` — :func:`ffplan.planner.planning.ompl_seed.ompl_seed`: an OMPL workspace path
  inside the PIW band turned into a joint trajectory by free-floating resolved rate (goals
  outside the start's PIW interval of planar robots: the reorientation seed of
  :mod:`ffplan.planner.planning.reorientation_seed`); when it fails, the straight seed with
  ``status = "fallback"``;
* ``"straight"`` — :func:`straight_seed`: the straight joint-space line from ``q0`` to an
  inverse-kinematics solution for the goal (:func:`ik_goal`: the VM relation with the base
  attitude at its start value — or at the goal attitude when there is one — and the CM
  fixed; free-flying: the base held), timed with the minimum-jerk law.  For comparison;
  under free-floating motion it misses the goal by the attitude the motion itself induces.

Every seed is a :class:`~ffplan.planner.planning.seed_trajectory.Seed` whose base and end
effector are those of a replay of its knots, with the checks of
:func:`~ffplan.planner.planning.seed_trajectory.check_samples` recorded.
"""
from __future__ import annotations

import logging
import time

import numpy as np

from ffplan.planner.analysis.piw import piw_band
from ffplan.planner.analysis.piw_cache import PIWCache
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.kept import RobotResults
from ffplan.planner.planning.ompl_seed import OMPL_TIME_S, ompl_seed
from ffplan.planner.planning.seed_trajectory import (
    Seed,
    SeedError,
    check_samples,
    rate_ratio,
    seed_margin,
    timed_joint_path,
)
from ffplan.planner.problem.spec import Problem

log = logging.getLogger(__name__)

__all__ = ["Seed", "SeedError", "make_seed", "straight_seed", "ik_goal", "ompl_seed"]

IK_TOL_M = 1e-6            # an IK solution counts when its residual is below this [m]
IK_KEPT = 32               # ik_goal solutions kept per robot (the oldest dropped past this)
_IK_GOALS = RobotResults(IK_KEPT)


def _ik_residual(problem: Problem):
    """``f(q)``: end-effector error from the goal, in the base frame about the CM (free-floating,
    at the goal or start attitude) or in W with the base held (free-flying). Shape (2|3,)."""
    robot = problem.robot_model()
    g = np.asarray(problem.goal.ee_position, dtype=float)
    d = robot.ee_dim
    if not problem.free_floating:
        base0 = np.array(problem.start.base, dtype=float)
        return lambda q: robot.ee_position(base0, q) - g
    base_att = np.array(problem.start.base, dtype=float)
    if problem.goal.base_attitude is not None:
        if robot.planar:
            base_att[2] = float(problem.goal.base_attitude)
        else:
            base_att[3:7] = np.asarray(problem.goal.base_attitude, dtype=float)
    Rb = robot.base_rotation(base_att)[:d, :d]
    target = Rb.T @ (g - problem.start_com()[:d])
    return lambda q: mo.ee_cm_vector(robot, q) - target


def ik_goal(problem: Problem, q_init=None, rng: np.random.Generator | None = None,
            tol: float = 1e-9, max_iter: int = 200, restarts: int = 20):
    """Joint angles that put the end effector on the goal (position only) [rad]. Shape (n,).

    Free-floating: the VM relation with the CM fixed at ``c0`` and the base attitude at the
    goal attitude (when given) or the start attitude: ``c0 + R (r(q)) = goal`` with
    ``r(q) = p_E - c`` in base axes; free-flying: the base held at its start pose.  Damped
    least squares from ``q_init`` (default the start) and seeded random restarts; the solution
    within the limits with the largest sigma_min wins among the converged ones closest to
    ``q_init``.  Returns ``(q, residual [m])``.

    Without ``rng`` (the restarts seeded from ``solver.seed``) a solution is kept per robot
    under everything it depends on (:data:`IK_KEPT` of them; a robot's model is taken as fixed
    once loaded): the diagnosis of an INFEASIBLE request re-plans it at other durations, and
    the straight seed of each asks for the same goal again.
    """
    q_init = np.array(problem.start.q if q_init is None else q_init, dtype=float)
    if rng is not None:
        return _ik_search(problem, q_init, rng, tol, max_iter, restarts)
    ba = problem.goal.base_attitude
    key = (problem.mode, np.asarray(problem.goal.ee_position, dtype=float).tobytes(),
           None if ba is None else np.asarray(ba, dtype=float).tobytes(),
           np.asarray(problem.start.base, dtype=float).tobytes(),
           np.asarray(problem.start.q, dtype=float).tobytes(), q_init.tobytes(),
           int(problem.solver.seed), float(seed_margin(problem)), float(tol), int(max_iter), int(restarts))
    hit = _IK_GOALS.fetch(problem.robot_model(), key, lambda: _ik_search(
        problem, q_init, np.random.default_rng(problem.solver.seed), tol, max_iter, restarts))
    return hit[0].copy(), hit[1]


def _ik_search(problem: Problem, q_init: np.ndarray, rng: np.random.Generator, tol: float,
               max_iter: int, restarts: int) -> tuple[np.ndarray, float]:
    """:func:`ik_goal`'s damped least squares and restarts (raises :class:`SeedError` when none
    converges)."""
    robot = problem.robot_model()
    f = _ik_residual(problem)
    ff = problem.free_floating
    lo, hi = robot.lower, robot.upper

    def solve(q):
        for _ in range(max_iter):
            e = f(q)
            if np.linalg.norm(e) < tol:
                break
            J = np.array([(f(q + 1e-7 * ei) - e) / 1e-7 for ei in np.eye(robot.n)]).T
            dq = J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(robot.ee_dim), e)
            q_next = np.clip(q - dq, lo, hi)
            if q_next.tobytes() == q.tobytes():     # pinned at the limits: every further step is this one
                break
            q = q_next
        return q, float(np.linalg.norm(f(q)))

    best = None
    for r in range(restarts + 1):
        q, res = solve(q_init if r == 0 else rng.uniform(lo, hi))
        if res > IK_TOL_M:
            continue
        sigma = mo.sigma_min(robot, q, free_floating=ff)
        score = float(np.linalg.norm(q - q_init)) - 0.5 * sigma
        if best is None or score < best[0]:
            best = (score, q, res)
        if r == 0 and sigma > 2 * seed_margin(problem):
            break
    if best is None:
        raise SeedError("inverse kinematics found no configuration for the goal",
                        field="goal.ee_position", value=list(map(float, problem.goal.ee_position)),
                        allowed="a goal reachable within the joint limits")
    return best[1], best[2]


def straight_seed(problem: Problem, *, piw_cache: PIWCache | None = None) -> Seed:
    """Straight joint-space line to :func:`ik_goal`'s solution, minimum-jerk timing (module doc).

    Its samples are checked against the PIW band when there is one (``piw_cache``: the cache
    of the planning PIW, default the process' cache)."""
    t0 = time.perf_counter()
    robot = problem.robot_model()
    qg, res = ik_goal(problem)
    q0 = np.array(problem.start.q, dtype=float)
    seed, rep = timed_joint_path(problem, robot, np.vstack([q0, qg]))
    band = piw_band(problem, cache=piw_cache)[0] if problem.free_floating else None
    check = check_samples(problem, robot, rep, band, seed_margin(problem))
    check.checks["max_rate_ratio"] = rate_ratio(problem, seed.qd)
    seed.planner_name = "straight"
    seed.record(check, band)
    err = seed.ee_error(problem.goal.ee_position)
    seed.message = (f"straight joint line to an IK solution (residual {res:.1e} m), minimum-jerk "
                    f"timing; final ee error after the free-floating replay {err:.3e} m"
                    + ("" if check.ok else f"; check failed at {check.reason}"))
    seed.plan_time_s = time.perf_counter() - t0
    return seed


def make_seed(problem: Problem, *, time_limit_s: float = OMPL_TIME_S,
              piw_cache: PIWCache | None = None) -> Seed:
    """The initial guess ``problem.solver.initial_guess`` asks for.

    "ompl": :func:`~ffplan.planner.planning.ompl_seed.ompl_seed`; when it raises
    :class:`SeedError` the straight seed is returned with ``status = "fallback"`` and the
    reason in its message.  "straight": :func:`straight_seed`.  ``piw_cache``: the cache of
    the planning PIW (a planning session's; default the process' cache).
    """
    if problem.solver.initial_guess == "straight":
        return straight_seed(problem, piw_cache=piw_cache)
    try:
        return ompl_seed(problem, time_limit_s=time_limit_s, piw_cache=piw_cache)
    except SeedError as exc:
        log.warning("OMPL seed failed (%s); using the straight seed", exc)
        s = straight_seed(problem, piw_cache=piw_cache)
        s.status = "fallback"
        s.message = f"OMPL seed failed: {exc}; {s.message}"
        return s
