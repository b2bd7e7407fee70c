"""Diagnosis of an INFEASIBLE fixed-duration plan: the "diagnose" step of the plan pipeline.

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

from ffplan.planner.costs import DEFAULT_WEIGHTS
from ffplan.planner.errors import FFPlanError
from ffplan.planner.ocp.structure import build_ocp
from ffplan.planner.planning.guess import seed_from_plan
from ffplan.planner.planning.request import Request
from ffplan.planner.problem.loading import deep_merge, load_problem
from ffplan.planner.problem.spec import Problem
from ffplan.planner.results.plan import Plan

__all__ = ["DIAG_FACTOR", "DIAG_MIN_BUDGET_S", "DIAG_MIN_STEP_S", "DIAG_MARGIN", "DIAG_ROUND_S",
           "DIAG_MIN_DURATION_FRACTION", "needs_diagnosis", "diagnose", "suggested_duration"]

DIAG_FACTOR = 3.0            # the diagnosis re-solves at this multiple of the duration
DIAG_MIN_BUDGET_S = 2.0      # no diagnosis with less budget left than this [s]
DIAG_MIN_STEP_S = 0.5        # no free-final-time step with less budget left than this [s]
DIAG_MARGIN = 1.10           # suggested duration >= this x the minimum time found
DIAG_ROUND_S = 0.1           # the suggestion is rounded up to a multiple of this [s]
DIAG_MIN_DURATION_FRACTION = 0.1   # free-time lower bound, as a fraction of the duration


def needs_diagnosis(failed: Plan, problem: Problem) -> bool:
    """An INFEASIBLE fixed-duration plan of a problem that asks for the diagnosis."""
    return (failed.error["code"] == "INFEASIBLE" and problem.solver.diagnose
            and not problem.horizon.free_time)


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
            f"constraints; {hint} the limits (limits.rate, limits.joint) and obstacles")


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
        ocp = build_ocp(load_problem(req.spec, ft), sigma=False, piw_cache=planner.piw)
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
