"""Diagnosis of an INFEASIBLE plan: the "diagnose" step of the plan pipeline.

A duration range (``horizon.duration = {min, max}``) is explained by :func:`diagnose_range`
(the shortest duration a minimum-time solve finds, the joints at their limits).  A fixed
duration as follows.

When a fixed-duration plan ends INFEASIBLE (most often the goal needs more time than the
horizon at the rate limits) and the problem's ``solver.diagnose`` is true (the default),
:func:`diagnose` re-solves the same request at :data:`DIAG_FACTOR` times the duration and,
when that is solved, with a free final time from that solution.  The plan stays failed, but
``error["message"]`` says what would work, ``error["suggested_duration_s"]`` gives a duration
and ``extra["diagnosis"]`` what was tried.  It runs within the request's budget (not at all
with less than :data:`DIAG_MIN_BUDGET_S` left).
"""
from __future__ import annotations

import math
import time

import numpy as np

from ffplan.planner.costs import DEFAULT_WEIGHTS
from ffplan.planner.errors import FFPlanError
from ffplan.planner.ocp.structure import first_ocp
from ffplan.planner.planning.guess import seed_from_plan
from ffplan.planner.planning.request import Request
from ffplan.planner.problem.loading import deep_merge, load_problem
from ffplan.planner.problem.spec import Problem
from ffplan.planner.results.plan import Plan

__all__ = ["DIAG_FACTOR", "DIAG_MIN_BUDGET_S", "DIAG_MIN_STEP_S", "DIAG_MARGIN", "DIAG_ROUND_S",
           "DIAG_MIN_DURATION_FRACTION", "LIMIT_FRACTION", "needs_diagnosis", "diagnose",
           "diagnose_range", "limiting_joints", "suggested_duration", "constraint_hint"]

DIAG_FACTOR = 3.0            # the diagnosis re-solves at this multiple of the duration
DIAG_MIN_BUDGET_S = 2.0      # no diagnosis with less budget left than this [s]
DIAG_MIN_STEP_S = 0.5        # no free-final-time step with less budget left than this [s]
DIAG_MARGIN = 1.10           # suggested duration >= this x the minimum time found
DIAG_ROUND_S = 0.1           # the suggestion is rounded up to a multiple of this [s]
DIAG_MIN_DURATION_FRACTION = 0.1   # free-time lower bound, as a fraction of the duration
LIMIT_FRACTION = 0.98        # a joint whose peak rate reaches this x its limit is "at its limit"
JOINT_LIMIT_TOL_RAD = 1e-3   # a joint this close to a bound of its range is "at its limit" [rad]


def needs_diagnosis(failed: Plan, problem: Problem) -> bool:
    """An INFEASIBLE plan of a fixed duration or a duration range (not a free final time given
    with ``free_time``) whose problem asks for the diagnosis."""
    return (failed.error["code"] == "INFEASIBLE" and problem.solver.diagnose
            and (not problem.horizon.free_time or problem.horizon.range))


def _tried(p: Plan, duration_s, free_time: bool, **more) -> dict:
    return {"duration_s": duration_s, "free_time": free_time, **more, "status": p.status,
            "code": (p.error or {}).get("code"), "plan_time_s": p.metrics.get("plan_time_s")}


def _longer_failed_note(p3: Plan, problem: Problem, T: float, T3: float) -> str:
    """The message suffix when the :data:`DIAG_FACTOR` x T variant is not solved either."""
    code = (p3.error or {}).get("code")
    if code == "TIMEOUT":
        return (f"; diagnosis: the budget ran out while re-solving with duration {T3:g} s "
                f"({DIAG_FACTOR:g}x {T:g} s)")
    hint = ("try removing goal.base_attitude or check" if problem.goal.base_attitude is not None
            else "check")
    return (f"; diagnosis: with duration {T3:g} s ({DIAG_FACTOR:g}x {T:g} s) it fails too "
            f"({code}): the goal may not be reachable within {T3:g} s under the problem's "
            f"constraints; {hint} {constraint_hint(problem)}")


def constraint_hint(problem: Problem) -> str:
    """The constraints a user may check when no duration helps: the limits (the torque limits
    when the problem sets them), the singularity margin (when on), the obstacles (when there
    are any) and the arm-body margin (when the problem keeps one)."""
    parts = ["limits.rate", "limits.joint"]
    if problem.limits.torque is not None and not problem.limits.torque_default:
        parts.append("limits.torque")
    if problem.solver.sigma_margin > 0:
        parts.append("solver.sigma_margin")
    if problem.obstacles:
        parts.append("the obstacles")
    m = problem.limits.body_clearance_m
    if m is not None:
        parts.append(f"limits.body_clearance_m ({m:g} m from the spacecraft body; false turns it off)")
    return ", ".join(parts)


def _free_time_overrides(problem: Problem, base_over: dict, T: float, T3: float) -> dict:
    """The request as a minimum-time problem with the final time in [0.1 T, 3 T]."""
    w = {k: 0.0 for k in problem.objective.weights}
    w.update(DEFAULT_WEIGHTS["time"])
    return deep_merge(base_over, {"horizon": {"duration": T3, "free_time": True, "max_duration": T3,
                                              "min_duration": DIAG_MIN_DURATION_FRACTION * T},
                                  "objective": {"type": "time", "weights": w}})


def _free_time_need_s(planner, req: Request, ft: dict, failed: Plan, diag: dict) -> float:
    """Budget [s] the free-time step needs: :data:`DIAG_MIN_STEP_S`, plus the last build time
    when its NLP is not built yet (inf when the variant is not a valid problem)."""
    need = DIAG_MIN_STEP_S
    try:
        ocp = first_ocp(load_problem(req.spec, ft), piw_cache=planner.piw)
        if ocp.structure not in planner.builds:
            need += float(failed.extra.get("build_time_s") or 0.0)   # a new NLP to build: as long again
    except FFPlanError as exc:
        diag["free_time_error"] = str(exc)
        need = math.inf
    return need


def suggested_duration(tmin: float, T: float, T3: float) -> float:
    """``ceil(1.1 T_min)`` to 0.1 s [s] when that lies in (T, 3T), else ``T3``."""
    z = round(math.ceil(DIAG_MARGIN * tmin / DIAG_ROUND_S - 1e-9) * DIAG_ROUND_S, 6)
    return z if T < z < T3 else T3


def _free_time_step(planner, req: Request, failed: Plan, base_over: dict, p3: Plan,
                    T: float, T3: float, diag: dict) -> float | None:
    """The minimum duration T_min [s] a free final time finds from the 3T solution (or None)."""
    ft = _free_time_overrides(req.problem, base_over, T, T3)
    remaining = req.remaining()
    need = _free_time_need_s(planner, req, ft, failed, diag)
    if remaining < need:
        diag["free_time_skipped"] = f"{remaining:.2f} s of budget left < {need:.2f} s"
        return None
    pt = planner.plan(req.spec, ft, time_budget_s=remaining, warm_start=False,
                      seed=seed_from_plan(p3, f"{T3:g} s solution"))
    diag["tried"].append(_tried(pt, pt.metrics.get("duration_s"), True,
                                bounds_s=[DIAG_MIN_DURATION_FRACTION * T, T3]))
    if not pt.solved:
        return None
    return float(pt.metrics["duration_s"])


def _suggestion_note(tmin: float | None, T: float, T3: float, z: float) -> str:
    if tmin is None:
        return (f"; diagnosis: with duration {T3:g} s ({DIAG_FACTOR:g}x {T:g} s) it is solved; "
                f"try --set horizon.duration={z:g}")
    if tmin > T:
        return (f"; diagnosis: the goal needs about {tmin:.2f} s under the problem's limits (solved "
                f"with duration {DIAG_FACTOR:g}T = {T3:g} s, then a free final time); "
                f"try --set horizon.duration={z:g}")
    return (f"; diagnosis: a free final time reaches the goal in {tmin:.2f} s <= {T:g} s, so the "
            f"failure at {T:g} s comes from the initial guesses; duration {T3:g} s "
            f"({DIAG_FACTOR:g}x) is solved: try --set horizon.duration={z:g}")


def diagnose(planner, failed: Plan, req: Request) -> None:
    """Explain an INFEASIBLE fixed-duration plan: which duration would work (in place).

    ``planner`` is the session (:class:`ffplan.planner.planning.session.Planner`) whose
    ``plan`` re-solves the request (same spec and overrides, same seed pipeline, with
    ``solver.diagnose = false``) at ``DIAG_FACTOR x T``; when that is solved (and replayed),
    a free final time (objective ``"time"``, ``max_duration = 3T``, ``min_duration = 0.1 T``)
    from that solution estimates the minimum duration ``T_min`` [s] (a local optimum of Ipopt:
    an estimate, not a bound).  The plan stays ``"failed"`` / INFEASIBLE: ``error["message"]``
    is extended, ``error["suggested_duration_s"]`` set (:func:`suggested_duration`) and
    ``extra["diagnosis"]`` records the durations tried, their statuses and ``T_min``.  Every
    re-solve gets the budget left before ``req.deadline``.
    """
    if req.problem.horizon.range:
        diagnose_range(planner, failed, req)
        return
    t0 = time.perf_counter()
    problem = req.problem
    T = float(problem.horizon.duration)
    T3 = DIAG_FACTOR * T
    diag = {"tried": [], "T_min_s": None, "suggested_duration_s": None}
    failed.extra["diagnosis"] = diag
    remaining = req.deadline - t0
    if remaining < DIAG_MIN_BUDGET_S:
        diag["skipped"] = f"{remaining:.2f} s of budget left < {DIAG_MIN_BUDGET_S:g} s"
        return
    base_over = deep_merge(req.overrides or {}, {"solver": {"diagnose": False}})
    try:
        p3 = planner.plan(req.spec, deep_merge(base_over, {"horizon": {"duration": T3}}),
                          time_budget_s=remaining, warm_start=req.warm_start, seed=req.seed)
    except FFPlanError as exc:
        diag["skipped"] = f"the {T3:g} s variant is not a valid request: {exc}"
        return
    diag["tried"].append(_tried(p3, T3, False))
    if not p3.solved:
        failed.error["message"] += _longer_failed_note(p3, problem, T, T3)
        diag["time_s"] = time.perf_counter() - t0
        return
    tmin = _free_time_step(planner, req, failed, base_over, p3, T, T3, diag)
    z = T3 if tmin is None else suggested_duration(tmin, T, T3)
    diag["T_min_s"] = tmin
    diag["suggested_duration_s"] = z
    failed.error["message"] += _suggestion_note(tmin, T, T3, z)
    failed.error["suggested_duration_s"] = z
    diag["time_s"] = time.perf_counter() - t0


def limiting_joints(p: Plan, problem: Problem) -> list[str]:
    """The joints of a (minimum-time) plan that ride a limit: peak ``|qd|`` at least
    :data:`LIMIT_FRACTION` of the rate limit, or ``q`` within :data:`JOINT_LIMIT_TOL_RAD` of
    its range, e.g. ``["j2 at its rate limit 2 rad/s"]``."""
    out = []
    if len(p.qd) == 0:
        return out
    robot = problem.robot_model()
    rate = np.broadcast_to(np.asarray(problem.limits.rate, dtype=float), (robot.n,))
    peak = np.abs(np.asarray(p.qd)).max(axis=0)
    q = np.asarray(p.q)
    for j, name in enumerate(p.joint_names):
        if peak[j] >= LIMIT_FRACTION * rate[j]:
            out.append(f"{name} at its rate limit {rate[j]:g} rad/s")
        elif problem.limits.joint and (q[:, j].min() <= robot.lower[j] + JOINT_LIMIT_TOL_RAD
                                       or q[:, j].max() >= robot.upper[j] - JOINT_LIMIT_TOL_RAD):
            out.append(f"{name} at its joint limit [{robot.lower[j]:g}, {robot.upper[j]:g}] rad")
    return out


def _range_note(pt: Plan, problem: Problem, tmin: float, tmax: float, T3: float) -> str:
    """The message suffix of a duration range's diagnosis from the minimum-time plan ``pt``."""
    if not pt.solved:
        code = (pt.error or {}).get("code")
        return (f"; diagnosis: no plan with any duration in [{tmin:g}, {T3:g}] s either "
                f"(minimum time: {code}); check {constraint_hint(problem)}"
                + (" or goal.base_attitude" if problem.goal.base_attitude is not None else ""))
    t_short = float(pt.metrics["duration_s"])
    why = limiting_joints(pt, problem)
    at = f" ({'; '.join(why)})" if why else ""
    if t_short > tmax:
        return (f"; diagnosis: no plan within the duration bounds [{tmin:g}, {tmax:g}] s: the "
                f"shortest duration found is {t_short:.2f} s{at}; try horizon.duration.max = "
                f"{suggested_duration(t_short, tmax, T3):g}")
    return (f"; diagnosis: a minimum-time solve reaches the goal in {t_short:.2f} s{at}, inside "
            f"[{tmin:g}, {tmax:g}] s, so the failure comes from the initial guesses")


def diagnose_range(planner, failed: Plan, req: Request) -> None:
    """Explain an INFEASIBLE plan of a duration range ``[min, max]`` (in place).

    Re-solves the request as a minimum-time problem (objective ``"time"``) with the range
    widened to ``[min, DIAG_FACTOR x max]``, within the budget left.  ``error["message"]`` says
    the shortest duration found and the joints at their limits (:func:`limiting_joints`),
    ``error["suggested_duration_s"]`` a ``horizon.duration.max`` [s] when the shortest is above
    the range, and ``extra["diagnosis"]`` the attempt (``T_min_s``: the shortest duration [s],
    ``limiting``: the joints at their limits).  The plan stays failed / INFEASIBLE.
    """
    t0 = time.perf_counter()
    hz = req.problem.horizon
    tmin, tmax = float(hz.min_duration), float(hz.max_duration)
    T3 = DIAG_FACTOR * tmax
    diag = {"tried": [], "T_min_s": None, "suggested_duration_s": None}
    failed.extra["diagnosis"] = diag
    remaining = req.deadline - t0
    if remaining < DIAG_MIN_BUDGET_S:
        diag["skipped"] = f"{remaining:.2f} s of budget left < {DIAG_MIN_BUDGET_S:g} s"
        return
    w = {k: 0.0 for k in req.problem.objective.weights}
    w.update(DEFAULT_WEIGHTS["time"])
    over = deep_merge(req.overrides or {}, {
        "solver": {"diagnose": False},
        "horizon": {"duration": {"min": tmin, "max": T3, "guess": min(max(hz.duration, tmin), T3)}},
        "objective": {"type": "time", "weights": w}})
    try:
        pt = planner.plan(req.spec, over, time_budget_s=remaining, warm_start=False, seed=req.seed)
    except FFPlanError as exc:
        diag["skipped"] = f"the minimum-time variant is not a valid request: {exc}"
        return
    diag["tried"].append(_tried(pt, pt.metrics.get("duration_s"), True, bounds_s=[tmin, T3]))
    failed.error["message"] += _range_note(pt, req.problem, tmin, tmax, T3)
    if pt.solved:
        t_short = float(pt.metrics["duration_s"])
        diag["T_min_s"] = t_short
        diag["limiting"] = limiting_joints(pt, req.problem)
        if t_short > tmax:
            z = suggested_duration(t_short, tmax, T3)
            diag["suggested_duration_s"] = failed.error["suggested_duration_s"] = z
    diag["time_s"] = time.perf_counter() - t0
