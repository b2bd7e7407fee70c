"""OCP vs EDM vs straight line on one problem: the paper's fuel experiment (Sec. V, Figs. 7-8).

:func:`compare` runs three planners on the same problem, with the jets
holding the base (free-flying):

* ``arbitrary`` — straight joint-space line to an IK solution for F
  (:func:`ffplan.planner.baselines.baseline.arbitrary_plan`), half-sine time law;
* ``edm`` — the EDM minimum-disturbance path (:func:`ffplan.planner.baselines.baseline.edm_plan`),
  same time law;
* ``ocp`` — the optimal-control plan (:func:`ffplan.planner.planning.session.plan`).

Every path's fuel ``∫||w_base||₁ dt`` (split linear / angular), the attitude
change it would cause free-floating, its end-effector error and compute time
are recomputed here from its knots by the same code
(:func:`ffplan.planner.results.fuel.fuel_report`), and compared with the linear-fuel lower
bound (:func:`ffplan.planner.results.fuel.fuel_lower_bound`) and with the paper's ratio
EDM / arbitrary = 0.160 / 0.587.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ffplan.planner.baselines import baseline as bl
from ffplan.planner.baselines.study import limits_check, problem_limits
from ffplan.planner.baselines.task import BaselineTask, task_from_problem
from ffplan.planner.errors import FFPlanError
from ffplan.planner.planning import session
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.problem.spec import Problem
from ffplan.planner.results import fuel as fu
from ffplan.planner.results.plan import Plan, json_safe

log = logging.getLogger(__name__)

PAPER_FUEL = {"arbitrary": 0.587, "edm": 0.160}      # the paper's "units of fuel"
PAPER_RATIO = PAPER_FUEL["edm"] / PAPER_FUEL["arbitrary"]
PATHS = ("arbitrary", "edm", "ocp")
EDM_ZERO_TOL_RAD = 1e-4      # an EDM path disturbing the attitude more than this is flagged [rad]


@dataclass
class Row:
    """One planner's line of the comparison.

    Attributes:
        name: ``"arbitrary"``, ``"edm"`` or ``"ocp"``.
        status: ``"solved"``, ``"failed"`` or ``"unavailable"`` (not run).
        plan: the plan (None when unavailable or when the planner raised).
        fuel, fuel_linear, fuel_angular: [N s + N m s], [N s], [N m s] (nan without a trajectory).
        ff_attitude_change_rad: free-floating attitude change at the end [rad].
        ee_error_m: end-effector error at T with the base held [m].
        compute_time_s: wall time of the planner [s].
        replay_passed: :func:`ffplan.planner.results.replay.replay` of the plan passed.
        peak_rate_over_limit: max |qd| / the problem's rate limit over the knots [-] (> 1: flagged
            in ``message``; ``ffplan compare --goals`` excludes such paths).
        message: error / note.
        wrench_t, wrench: jet wrench samples (for the figure). Shapes (K,), (K, 3|6).
    """

    name: str
    status: str
    plan: Plan | None = None
    fuel: float = float("nan")
    fuel_linear: float = float("nan")
    fuel_angular: float = float("nan")
    ff_attitude_change_rad: float = float("nan")
    ee_error_m: float = float("nan")
    compute_time_s: float = float("nan")
    replay_passed: bool | None = None
    peak_rate_over_limit: float = float("nan")
    message: str = ""
    wrench_t: np.ndarray | None = field(default=None, repr=False)
    wrench: np.ndarray | None = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        return self.status == "solved" and np.isfinite(self.fuel)

    def to_dict(self) -> dict:
        d = {"path": self.name, "status": self.status, "fuel": self.fuel, "fuel_linear": self.fuel_linear,
             "fuel_angular": self.fuel_angular, "ff_attitude_change_rad": self.ff_attitude_change_rad,
             "ee_error_m": self.ee_error_m, "compute_time_s": self.compute_time_s,
             "replay_passed": self.replay_passed, "peak_rate_over_limit": self.peak_rate_over_limit,
             "message": self.message}
        if self.plan is not None:
            d["planner_info"] = {k: v for k, v in self.plan.extra.items()
                                 if k in ("planner", "method", "fallback", "note", "time_law", "knots",
                                          "joint_limits_ok", "redundant")}
        return d


@dataclass
class CompareResult:
    """Result of :func:`compare`: rows in :data:`PATHS` order, lower bound, ratios."""

    problem: str
    robot: str
    T: float
    rows: list
    lower_bound: fu.LowerBound | None
    task: BaselineTask = field(repr=False)
    lever_arm_m: float = 1.0     # [m] torque counts as torque / lever arm in ``fuel``

    def row(self, name: str) -> Row:
        for r in self.rows:
            if r.name == name:
                return r
        raise KeyError(name)

    def ratios(self) -> dict:
        """EDM / arbitrary (beside the paper's), OCP / EDM, OCP / arbitrary, fuel / bound of every path."""
        f = {r.name: r.fuel if r.ok else float("nan") for r in self.rows}
        out = {"edm_over_arbitrary": f.get("edm", np.nan) / f.get("arbitrary", np.nan),
               "paper_edm_over_arbitrary": PAPER_RATIO,
               "ocp_over_edm": f.get("ocp", np.nan) / f.get("edm", np.nan),
               "ocp_over_arbitrary": f.get("ocp", np.nan) / f.get("arbitrary", np.nan)}
        if self.lower_bound is not None and self.lower_bound.value > 0:
            for r in self.rows:
                out[f"{r.name}_linear_over_bound"] = (r.fuel_linear if r.ok else np.nan) / self.lower_bound.value
        return {k: float(v) for k, v in out.items()}

    def to_dict(self) -> dict:
        """JSON-safe (non-finite numbers become None)."""
        return json_safe({"problem": self.problem, "robot": self.robot, "T_s": self.T, "mode": "free-flying",
                "fuel_units": "N s: integral of |f_base|_1 + |tau_base|_1 / lever_arm dt",
                "lever_arm_m": self.lever_arm_m,
                "rows": [r.to_dict() for r in self.rows],
                "lower_bound": None if self.lower_bound is None else self.lower_bound.to_dict(),
                "ratios": self.ratios(), "paper_fuel": dict(PAPER_FUEL)})


def _row_from_plan(name: str, plan: Plan, task: BaselineTask, dt: float, limits: tuple, lever: float) -> Row:
    """Recompute the row's numbers from the plan's knots (never trust a planner's own claims);
    a path outside the problem's ``limits`` (lower, upper, rate) is flagged in its message.
    The fuel counts torque as torque / ``lever`` [m] (the problem's ``objective.lever_arm_m``)."""
    if plan.status != "solved" or len(plan.t) < 2:
        msg = (plan.error or {}).get("message", "") if isinstance(plan.error, dict) else ""
        return Row(name, "failed", plan=plan, compute_time_s=dt, message=msg or "no trajectory")
    rep = fu.fuel_report(task.robot, plan.t, plan.q, plan.qd, np.asarray(plan.base)[0], goal=task.goal)
    ver = plan.verification or {}
    msg = ""
    if name == "edm":
        msg = str(plan.extra.get("fallback") or plan.extra.get("note") or "")
        if plan.extra.get("redundant") and rep.ff_attitude_change_rad > EDM_ZERO_TOL_RAD:
            msg += (f"; this EDM path is not disturbance-free ({rep.ff_attitude_change_rad:.2g} rad): no short "
                    f"in-null(z2) path was found, and the {plan.extra.get('method')} path's discretisation "
                    "leaks attitude")
    lim = limits_check(plan, *limits)
    if not lim["ok"]:
        msg = (msg + "; " if msg else "") + "outside the problem's limits: " + lim["reason"]
    return Row(name, "solved", plan=plan, fuel=rep.fuel_linear + rep.fuel_angular / lever, fuel_linear=rep.fuel_linear, fuel_angular=rep.fuel_angular,
               ff_attitude_change_rad=rep.ff_attitude_change_rad, ee_error_m=rep.ee_error_m, compute_time_s=dt,
               replay_passed=ver.get("passed"), wrench_t=rep.t, wrench=rep.wrench, message=msg,
               peak_rate_over_limit=lim["peak_rate_over_limit"])


def _run_ocp(spec, overrides, time_budget_s, seed) -> Plan:
    kw = {}
    if time_budget_s is not None:
        kw["time_budget_s"] = time_budget_s
    if seed is not None:
        kw["seed"] = seed
    return session.plan(spec, overrides, **kw)


def compare(spec, overrides: dict | None = None, *, knots: int = bl.DEFAULT_KNOTS, run_ocp: bool = True,
            edm_method: str = "auto", time_budget_s: float | None = None, seed: int | None = None,
            bound_starts: int = fu.DEFAULT_STARTS) -> CompareResult:
    """Run the arbitrary, EDM and OCP planners on one problem and account their fuel.

    Args:
        spec: problem name, path, dict or :class:`ffplan.planner.problem.spec.Problem`.
        overrides: deep-merged into the problem.
        knots: knot intervals N of the baseline plans (their cubic Hermite
            replay must follow the timed path; default 100).
        run_ocp: also run :func:`ffplan.planner.planning.session.plan` (else the row is "unavailable").
        edm_method: :func:`ffplan.planner.baselines.edm_path.edm_path` method.
        time_budget_s, seed: passed to the OCP.
        bound_starts: random starts of the lower-bound NLP.

    Raises:
        FFPlanError subclasses for an invalid problem (a planner that fails
        gives a ``failed`` row instead).
    """
    problem = spec if isinstance(spec, Problem) and not overrides else load_problem(
        spec.to_dict() if isinstance(spec, Problem) else spec, overrides)
    task = task_from_problem(problem)
    limits = problem_limits(problem)
    lever = problem.objective.lever_arm_m
    rows = []
    for name, fn in (("arbitrary", lambda: bl.arbitrary_plan(task, knots)),
                     ("edm", lambda: bl.edm_plan(task, knots, method=edm_method))):
        t0 = time.perf_counter()
        try:
            plan = fn()
        except FFPlanError as exc:
            rows.append(Row(name, "failed", compute_time_s=time.perf_counter() - t0,
                            message=f"{exc.code}: {exc}"))
            continue
        rows.append(_row_from_plan(name, plan, task, time.perf_counter() - t0, limits, lever))
    if run_ocp:
        t0 = time.perf_counter()
        try:
            plan = _run_ocp(spec, overrides, time_budget_s, seed)
        except FFPlanError as exc:
            rows.append(Row("ocp", "failed", compute_time_s=time.perf_counter() - t0,
                            message=f"{exc.code}: {exc}"))
        else:
            rows.append(_row_from_plan("ocp", plan, task, time.perf_counter() - t0, limits, lever))
    else:
        rows.append(Row("ocp", "unavailable", message="not run (--no-ocp)"))
    ends = [np.asarray(r.plan.q)[-1] for r in rows if r.ok]
    try:
        lb = fu.fuel_lower_bound(task.robot, task.q0, task.goal_local, task.T, starts=bound_starts, seed=0,
                                 extra_starts=ends)
    except FFPlanError as exc:
        log.warning("fuel lower bound: %s", exc)
        lb = None
    return CompareResult(problem=task.problem, robot=task.robot.name, T=task.T, rows=rows, lower_bound=lb,
                         task=task, lever_arm_m=lever)


def _f(x, fmt="{:.4g}"):
    return "-" if x is None or not np.isfinite(x) else fmt.format(x)


def format_table(res: CompareResult) -> str:
    """The comparison as a text table plus the bound and ratio lines."""
    head = ("path", "status", "fuel", "angular", "linear", "ff dθ [rad]", "ee err [m]", "rate/limit", "time [s]",
            "replay")
    lines = []
    for r in res.rows:
        lines.append((r.name, r.status, _f(r.fuel), _f(r.fuel_angular), _f(r.fuel_linear),
                      _f(r.ff_attitude_change_rad, "{:.2e}"), _f(r.ee_error_m, "{:.1e}"),
                      _f(r.peak_rate_over_limit, "{:.2f}"), _f(r.compute_time_s, "{:.2f}"),
                      "-" if r.replay_passed is None else ("ok" if r.replay_passed else "FAIL")))
    w = [max(len(str(x)) for x in col) for col in zip(head, *lines)]
    fmt = "  ".join(f"{{:<{w[0]}}}" if i == 0 else f"{{:>{w[i]}}}" for i in range(len(head)))
    out = [f"ffplan compare {res.problem} (robot {res.robot}, T = {res.T:g} s, jets hold the base; "
           "fuel = ∫|w_base|₁ dt, linear [N s] + angular [N m s])", fmt.format(*head),
           fmt.format(*["-" * x for x in w])]
    out += [fmt.format(*ln) for ln in lines]
    rt = res.ratios()
    if res.lower_bound is not None:
        lb = res.lower_bound
        out.append(f"lower bound on linear fuel: {lb.value:.4g} N s  (2 m_arm |Δc_arm|₁ / T, min over the IK "
                   f"locus; {lb.converged}/{lb.starts} starts)")
    out.append(f"EDM / arbitrary = {_f(rt['edm_over_arbitrary'], '{:.3f}')}   "
               f"(paper: 0.160 / 0.587 = {PAPER_RATIO:.3f})")
    ocp = res.row("ocp")
    if ocp.ok:
        extra = ""
        if res.lower_bound is not None and res.lower_bound.value > 0:
            extra = f";  OCP linear fuel / bound = {_f(rt.get('ocp_linear_over_bound'), '{:.2f}')}"
        out.append(f"OCP / EDM = {_f(rt['ocp_over_edm'], '{:.3f}')},  OCP / arbitrary = "
                   f"{_f(rt['ocp_over_arbitrary'], '{:.3f}')}{extra}")
    for r in res.rows:
        if r.message and (r.status != "solved" or r.name == "edm" or "outside the problem's limits" in r.message):
            out.append(f"{r.name}: {r.message}")
    return "\n".join(out)


def write_plans(res: CompareResult, out_dir) -> dict:
    """Write every row's plan as ``<out_dir>/<problem>-<path>.json``; returns name -> path."""
    out = Path(out_dir)
    paths = {}
    for r in res.rows:
        if r.plan is not None:
            paths[r.name] = str(r.plan.save(out / f"{res.problem}-{r.name}.json"))
    return paths
