"""The checks that gate ``"solved"``: the "verify" step of the plan pipeline.

A plan whose NLP converged is ``"solved"`` only when

* the independent pinocchio replay (:func:`ffplan.planner.results.replay.replay`) passes:
  end effector within 1e-3 m, base attitude within 1e-3 rad, fuel within 2 %;
* it meets its goal: end effector within :data:`GOAL_TOL_M`, base attitude and end-effector
  orientation (when asked for) within :data:`ATT_GOAL_TOL_RAD`;
* it keeps the singularity margin at the knots (``solver.sigma_margin``, less
  :data:`~ffplan.planner.planning.attempt.SIGMA_SLACK`);
* between the knots (:func:`ffplan.planner.results.dense_check.dense_check`, dense samples of
  the plan's own interpolant): every link clear of every obstacle, and the joints, rates and
  torques within the problem's limits, each within its named tolerance.  ``verification``
  records the dense check (``dense_samples``, ``dense_min_clearance_m``, ...) and
  ``metrics["min_obstacle_clearance_m"]`` is its clearance.

Otherwise it is ``"failed"`` with a SOLVER_FAILED error that lists every reason.
"""
from __future__ import annotations

import math
import time

from ffplan.planner.errors import SolverFailedError
from ffplan.planner.planning.attempt import SIGMA_SLACK
from ffplan.planner.problem.spec import Problem
from ffplan.planner.results.dense_check import CLEARANCE_TOL_M, dense_check
from ffplan.planner.results.plan import Plan
from ffplan.planner.results.replay import replay, verification_dict

__all__ = ["GOAL_TOL_M", "ATT_GOAL_TOL_RAD", "check_reasons", "verify", "mark_failed"]

GOAL_TOL_M = 1e-3          # end effector at the goal [m]
ATT_GOAL_TOL_RAD = 1e-3    # base attitude / end-effector orientation at its goal [rad]


def check_reasons(problem: Problem, metrics: dict, clearance: bool = True) -> list[str]:
    """Why the plan's metrics miss the goal, the singularity margin or (``clearance``) the
    obstacles, by more than :data:`~ffplan.planner.results.dense_check.CLEARANCE_TOL_M` (empty:
    none)."""
    reasons = []
    if metrics["ee_error_m"] > GOAL_TOL_M:
        reasons.append(f"end effector {metrics['ee_error_m']:.3g} m from the goal > {GOAL_TOL_M:g} m")
    if metrics.get("base_attitude_goal_error_rad", 0.0) > ATT_GOAL_TOL_RAD:
        reasons.append(f"base attitude {metrics['base_attitude_goal_error_rad']:.3g} rad from its "
                       f"goal > {ATT_GOAL_TOL_RAD:g} rad")
    if metrics.get("ee_orientation_error_rad", 0.0) > ATT_GOAL_TOL_RAD:
        reasons.append(f"end-effector orientation {metrics['ee_orientation_error_rad']:.3g} rad from "
                       f"its goal > {ATT_GOAL_TOL_RAD:g} rad")
    margin = problem.solver.sigma_margin
    if margin > 0 and metrics["min_sigma_jstar"] < margin - SIGMA_SLACK:
        reasons.append(f"sigma_min {metrics['min_sigma_jstar']:.3g} below the margin {margin:g}")
    if clearance and metrics.get("min_obstacle_clearance_m", math.inf) < -CLEARANCE_TOL_M:
        reasons.append(f"a link is {-metrics['min_obstacle_clearance_m']:.3g} m inside an obstacle")
    return reasons


def verify(p: Plan, problem: Problem) -> list[str]:
    """Replay ``p`` and check it densely between its knots (sets ``p.verification``,
    ``metrics["replay_time_s"]`` and, with obstacles, ``metrics["min_obstacle_clearance_m"]``);
    return every reason it is not solved (the replay's, the dense check's, then
    :func:`check_reasons` on the rest)."""
    t0 = time.perf_counter()
    rep = replay(p)
    dense = dense_check(p, problem)
    p.verification = verification_dict(rep)
    p.verification.update(dense.to_dict())
    p.verification["passed"] = bool(rep.passed and dense.passed)
    p.verification["reasons"] = list(rep.reasons) + list(dense.reasons)
    p.metrics["replay_time_s"] = time.perf_counter() - t0
    if problem.obstacles:
        p.metrics["min_obstacle_clearance_m"] = dense.min_clearance_m
    return list(rep.reasons) + list(dense.reasons) + check_reasons(problem, p.metrics, clearance=False)


def mark_failed(p: Plan, reasons: list[str]) -> None:
    """Turn a converged plan that failed its checks into a failed plan (in place)."""
    p.status = "failed"
    err = SolverFailedError("Ipopt converged but the plan failed its checks: " + "; ".join(reasons),
                            field="verification", value=reasons[0])
    p.error = {"code": err.code, "message": str(err)}
