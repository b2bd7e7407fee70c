"""The checks that gate ``"solved"``: the "verify" step of the plan pipeline.

A plan whose NLP converged is ``"solved"`` only when

* the independent pinocchio replay (:func:`ffplan.planner.results.replay.replay`) passes:
  the plan's own base, end effector (within 1e-3 m, 1e-3 rad) and fuel (2 %) agree with it;
* the *replayed* plan meets its goal: end effector within ``goal.tolerance_m`` (default
  :data:`GOAL_TOL_M`), base attitude and end-effector orientation (when asked for) within
  ``goal.attitude_tolerance_rad`` (default :data:`ATT_GOAL_TOL_RAD`);
* it keeps the singularity margin at the knots (``solver.sigma_margin``, less
  :data:`~ffplan.planner.planning.attempt.SIGMA_SLACK`);
* between the knots (:func:`ffplan.planner.results.dense_check.dense_check`, dense samples of
  the plan's own interpolant): every link clear of every obstacle, the arm off the spacecraft's
  body (when the plan keeps a margin, ``limits.body_clearance_m``), the joints, rates and
  torques within the problem's limits, and ``sigma_min`` no further below
  ``solver.sigma_margin`` than :data:`~ffplan.planner.results.dense_check.DENSE_SIGMA_REL_TOL`
  of it, each within its named tolerance.  ``verification`` records the dense check
  (``dense_samples``, ``dense_min_clearance_m``, ``dense_min_sigma``, ...).

:func:`verify` puts the replay's figures into ``metrics``
(:func:`ffplan.planner.planning.metrics.apply_replay`: goal errors, attitude change,
clearance, fuel, peak torque and rate); the solver's stay in ``extra["solver_metrics"]``.

Otherwise it is ``"failed"`` with a SOLVER_FAILED error that lists every reason.
"""
from __future__ import annotations

import math
import time

from ffplan.planner.errors import SolverFailedError
from ffplan.planner.planning.attempt import SIGMA_SLACK
from ffplan.planner.planning.metrics import apply_replay
from ffplan.planner.problem.spec import GOAL_ATT_TOL_RAD, GOAL_TOL_M, Problem
from ffplan.planner.results.dense_check import CLEARANCE_TOL_M, dense_check
from ffplan.planner.results.plan import Plan
from ffplan.planner.results.replay import replay, verification_dict

__all__ = ["GOAL_TOL_M", "ATT_GOAL_TOL_RAD", "check_reasons", "verify", "mark_failed"]

ATT_GOAL_TOL_RAD = GOAL_ATT_TOL_RAD   # default goal.attitude_tolerance_rad [rad]; GOAL_TOL_M [m]


def check_reasons(problem: Problem, metrics: dict, clearance: bool = True) -> list[str]:
    """Why the plan's metrics miss the goal (``goal.tolerance_m``, ``goal.attitude_tolerance_rad``),
    the singularity margin or (``clearance``) the obstacles, by more than
    :data:`~ffplan.planner.results.dense_check.CLEARANCE_TOL_M` (empty: none)."""
    reasons = []
    tol, att_tol = problem.goal.tolerance_m, problem.goal.attitude_tolerance_rad
    if not metrics["ee_error_m"] <= tol:
        reasons.append(f"end effector {metrics['ee_error_m']:.3g} m from the goal > goal.tolerance_m "
                       f"= {tol:g} m")
    if not metrics.get("base_attitude_goal_error_rad", 0.0) <= att_tol:
        reasons.append(f"base attitude {metrics['base_attitude_goal_error_rad']:.3g} rad from its "
                       f"goal > goal.attitude_tolerance_rad = {att_tol:g} rad")
    if not metrics.get("ee_orientation_error_rad", 0.0) <= att_tol:
        reasons.append(f"end-effector orientation {metrics['ee_orientation_error_rad']:.3g} rad from "
                       f"its goal > goal.attitude_tolerance_rad = {att_tol:g} rad")
    margin = problem.solver.sigma_margin
    if margin > 0 and metrics["min_sigma_jstar"] < margin - SIGMA_SLACK:
        reasons.append(f"sigma_min {metrics['min_sigma_jstar']:.3g} below the margin {margin:g}")
    if clearance and metrics.get("min_obstacle_clearance_m", math.inf) < -CLEARANCE_TOL_M:
        reasons.append(f"a link is {-metrics['min_obstacle_clearance_m']:.3g} m inside an obstacle")
    return reasons


def verify(p: Plan, problem: Problem) -> list[str]:
    """Replay ``p`` and check it densely between its knots (sets ``p.verification``, the
    replayed ``metrics`` (:func:`~ffplan.planner.planning.metrics.apply_replay`) and
    ``metrics["replay_time_s"]``); return every reason it is not solved (the replay's, the
    dense check's, then :func:`check_reasons` on the replayed metrics)."""
    t0 = time.perf_counter()
    rep = replay(p)
    dense = dense_check(p, problem)
    p.verification = verification_dict(rep)
    p.verification.update(dense.to_dict())
    p.verification["passed"] = bool(rep.passed and dense.passed)
    p.verification["reasons"] = list(rep.reasons) + list(dense.reasons)
    apply_replay(p, problem, rep, dense)
    p.metrics["replay_time_s"] = time.perf_counter() - t0
    return list(rep.reasons) + list(dense.reasons) + check_reasons(problem, p.metrics, clearance=False)


def mark_failed(p: Plan, reasons: list[str]) -> None:
    """Turn a converged plan that failed its checks into a failed plan (in place)."""
    p.status = "failed"
    err = SolverFailedError("Ipopt converged but the plan failed its checks: " + "; ".join(reasons),
                            field="verification", value=reasons[0])
    p.error = {"code": err.code, "message": str(err)}
