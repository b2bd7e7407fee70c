"""The EDM comparison as a study over many seeded goals (``ffplan compare PROBLEM --goals N``).

One goal says little about a method, so :func:`run_study` draws ``N`` goals in reach of the
problem's start (:func:`draw_goals`) and plans each three ways with the same robot, start,
duration and limits (:func:`run_goal`):

* ``arbitrary`` — the straight joint line to an IK solution of the goal, one path per IK
  solution found (:data:`IK_STARTS`: from the start ``q0`` and from the configuration the goal
  was drawn with); the row's arbitrary fuel is the least of those that respect the limits;
* ``edm`` — the EDM minimum-disturbance path (:func:`ffplan.planner.baselines.baseline.edm_plan`);
* ``ocp`` — the public planner (:func:`ffplan.planner.planning.session.plan`).

**Same rules for every path.**  The baselines keep the paper's half-sine time law over the
problem's duration T; a path whose peak joint rate exceeds the problem's rate limit (or that
leaves the joint limits) is *flagged and excluded*: its row keeps the numbers, status
``"limits"`` and the reason, and its fuel is null.  (Re-timing cannot rescue it at the same T:
the half-sine peak is only pi/2 above the least possible peak, L / T.)

**Fuel** of every path is recomputed from its knots by
:func:`ffplan.planner.results.fuel.fuel_report`, ``∫|f|₁ dt + ∫|τ|₁ dt / ℓ`` [N s] with the
lever arm ``ℓ`` [m]: the problem's ``objective.lever_arm_m`` (default 1 m, the plain ``∫|w|₁ dt``) or
the study's ``lever_arm_m``, which then overrides the problem's, so the OCP minimises the same fuel
every path is accounted with.  ``ocp_over_bound``
is the OCP's linear fuel over the lower bound on the linear fuel
(:func:`ffplan.planner.results.fuel.fuel_lower_bound`).

**Goals** (:func:`draw_goals`): joint configurations drawn uniformly inside the joint limits
(shrunk by :data:`DRAW_MARGIN_RAD`; optionally also within ``q0 ± spread_rad``), end effector placed with the base held at its start pose;
points closer than :data:`MIN_MOVE_M` to the start's end effector are dropped; the radius from
the system CM at the start is split into N equal-width strata and one point is drawn in each
(an empty stratum borrows from the nearest non-empty one).  Every goal is thus reachable within
the joint limits by construction (the drawn configuration reaches it).
"""
from __future__ import annotations

import logging
import queue
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ffplan.planner.baselines import baseline as bl
from ffplan.planner.baselines.straight_path import ik
from ffplan.planner.baselines.task import task_from_problem
from ffplan.planner.errors import FFPlanError, InvalidRequestError, UnreachableGoalError
from ffplan.planner.planning import session
from ffplan.planner.pool import WorkerPool
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.results import fuel as fu
from ffplan.planner.results.plan import Plan, json_safe

log = logging.getLogger(__name__)

__all__ = ["PATHS", "RATIOS", "StudyOptions", "Goal", "draw_goals", "run_goal", "run_study", "summarize",
           "quartiles", "wrap_into_limits", "problem_limits", "limits_check", "fmt_number", "format_study"]

PATHS = ("arbitrary", "edm", "ocp")
RATIOS = ("edm_over_arbitrary", "ocp_over_edm", "ocp_over_bound")
DRAW_MARGIN_RAD = 0.1         # goals are drawn from configurations this far inside the joint limits [rad]
MIN_MOVE_M = 0.1              # a goal at least this far from the start's end effector [m]
DRAW_SAMPLES_PER_GOAL = 200   # candidate configurations per goal
BRANCH_TOL_RAD = 1e-3         # two IK solutions closer than this are one [rad]
RATE_TOL = 1e-6               # a peak rate up to (1 + this) x the limit is within it [-]
LIMIT_TOL_RAD = 1e-3          # joint-limit tolerance [rad]: the Hermite overshoot between the nodes of a
                              # baseline path that touches a limit
IK_STARTS = ("q0", "drawn")
CALL_TARGET = "ffplan.planner.baselines.study:run_goal"


@dataclass
class StudyOptions:
    """Settings of a study.

    Attributes:
        goals: number of goals N (>= 1).
        seed: seed of the goal draw (and of the OCP's seeded starts when ``ocp_seed`` is None).
        knots: knot intervals of the baseline plans.
        edm_steps: RK4 steps of the EDM resolved-rate path.
        edm_method: :func:`ffplan.planner.baselines.edm_path.edm_path` method.
        bound_starts: random starts of the lower-bound NLP.
        lever_arm_m: torque-to-force weighting of the fuel [m] (torque counts as torque / lever), for
            all three paths (the OCP's ``objective.lever_arm_m``); None: the problem's.
        time_budget_s: OCP time budget per goal [s] (None: the problem's).
        workers: worker processes (1: in this process).
        out: folder for every path's plan JSON (None: plans are not written).
        run_ocp: plan the OCP too.
        spread_rad: draw the goals' configurations within ``q0 ± spread_rad`` (clipped to the
            limits) [rad]; None: the whole joint range.
    """

    goals: int = 20
    seed: int = 0
    knots: int = 50
    edm_steps: int = 200
    edm_method: str = "auto"
    bound_starts: int = 4
    lever_arm_m: float | None = None
    time_budget_s: float | None = None
    workers: int = 1
    out: str | None = None
    run_ocp: bool = True
    spread_rad: float | None = None

    def check(self) -> None:
        """Raises InvalidRequestError naming the first bad field."""
        for name, lo in (("goals", 1), ("knots", 2), ("edm_steps", 10), ("bound_starts", 0), ("workers", 1)):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < lo:
                raise InvalidRequestError(f"{name} must be an integer >= {lo}", field=name, value=v,
                                          allowed=f">= {lo}")
        if self.lever_arm_m is not None and not (np.isfinite(self.lever_arm_m) and self.lever_arm_m > 0):
            raise InvalidRequestError("lever arm must be positive", field="lever_arm_m", value=self.lever_arm_m,
                                      allowed="> 0 m")
        if self.spread_rad is not None and not (np.isfinite(self.spread_rad) and self.spread_rad > 0):
            raise InvalidRequestError("spread must be positive", field="spread_rad", value=self.spread_rad,
                                      allowed="> 0 rad or None")


@dataclass
class Goal:
    """One drawn goal: ``index``, ``goal`` in W [m] (shape (d,)), ``radius_m`` from the system CM
    at the start, its stratum ``[lo, hi]`` [m] and ``q_drawn`` [rad] (a configuration reaching it)."""

    index: int
    goal: list
    radius_m: float
    stratum: list
    q_drawn: list


def draw_goals(problem, n: int, seed: int, overrides: dict | None = None,
               spread_rad: float | None = None) -> list[Goal]:
    """N seeded goals in reach of the problem's start, stratified by radius (module docstring);
    with ``spread_rad`` the configurations are drawn within ``q0 ± spread_rad`` [rad]."""
    task = task_from_problem(problem, overrides)
    robot = task.robot
    rng = np.random.default_rng(seed)
    c0 = robot.com(task.base0, task.q0)[: robot.ee_dim]
    ee0 = robot.ee_position(task.base0, task.q0)
    lo, hi = robot.lower + DRAW_MARGIN_RAD, robot.upper - DRAW_MARGIN_RAD
    if spread_rad is not None:
        lo, hi = np.maximum(lo, task.q0 - spread_rad), np.minimum(hi, task.q0 + spread_rad)
    Q = rng.uniform(lo, hi, size=(DRAW_SAMPLES_PER_GOAL * n, robot.n))
    E = np.array([robot.ee_position(task.base0, q) for q in Q])
    keep = np.linalg.norm(E - ee0, axis=1) >= MIN_MOVE_M
    Q, E = Q[keep], E[keep]
    if len(Q) == 0:
        raise UnreachableGoalError("no goal at least MIN_MOVE_M from the start could be drawn",
                                   field="goals", value=n, hint="check the joint limits of the robot")
    r = np.linalg.norm(E - c0, axis=1)
    edges = np.linspace(r.min(), r.max(), n + 1)
    which = np.clip(np.searchsorted(edges, r, side="right") - 1, 0, n - 1)
    goals = []
    for k in range(n):
        idx = np.flatnonzero(which == k)
        if idx.size == 0:           # borrow from the nearest stratum centre
            mid = 0.5 * (edges[k] + edges[k + 1])
            idx = np.argsort(np.abs(r - mid))[:1]
        i = int(rng.choice(idx))
        goals.append(Goal(k, E[i].tolist(), float(r[i]), [float(edges[k]), float(edges[k + 1])], Q[i].tolist()))
    return goals


# ------------------------------------------------------------------------------------------------
# one goal
# ------------------------------------------------------------------------------------------------
def problem_limits(problem) -> tuple:
    """``(lower, upper, rate)`` of a :class:`~ffplan.planner.problem.spec.Problem`'s limits
    [rad], [rad], [rad/s]. Shapes (n,)."""
    lim = problem.limits
    return np.asarray(lim.lower, float), np.asarray(lim.upper, float), np.asarray(lim.rate, float)


def limits_check(plan: Plan, lower, upper, rate) -> dict:
    """Peak |qd| / rate limit and joint-limit check of a plan's knots: ``peak_rate_over_limit``,
    ``joint_limit_margin_rad``, ``ok`` and the ``reason`` when not ok."""
    q, qd = np.asarray(plan.q), np.asarray(plan.qd)
    vl = np.where(rate > 0, rate, np.inf)
    peak = float(np.max(np.abs(qd) / vl))
    margin = float(min(np.min(q - lower), np.min(upper - q)))
    ok_rate = peak <= 1.0 + RATE_TOL
    ok_pos = margin >= -LIMIT_TOL_RAD
    reason = []
    if not ok_rate:
        reason.append(f"peak joint rate {peak:.3g}x the limit")
    if not ok_pos:
        reason.append(f"leaves the joint limits by {-margin:.3g} rad")
    return {"peak_rate_over_limit": peak, "joint_limit_margin_rad": margin, "ok": ok_rate and ok_pos,
            "reason": "; ".join(reason)}


def _path_record(name: str, make: Callable[[], Plan], task, limits, lever: float, out: Path | None,
                 stem: str) -> dict:
    """Plan one path and account it: status ``ok`` / ``limits`` / ``failed`` and its numbers."""
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        plan = make()
    except FFPlanError as exc:
        return {"status": "failed", "reason": f"{exc.code}: {exc}", "compute_time_s": time.perf_counter() - t0}
    dt = time.perf_counter() - t0
    cpu = time.process_time() - c0
    if plan.status != "solved" or len(plan.t) < 2:
        err = plan.error if isinstance(plan.error, dict) else {}
        return {"status": "failed", "reason": f"{err.get('code', 'FAILED')}: {err.get('message', 'no trajectory')}",
                "compute_time_s": dt}
    if name == "ocp":           # recomputed from the knots; the baselines' metrics come from the same code
        rep = fu.fuel_report(task.robot, plan.t, plan.q, plan.qd, np.asarray(plan.base)[0], goal=task.goal)
        m = rep.summary()
    else:
        m = plan.metrics
    lim = limits_check(plan, *limits)
    ver = plan.verification or {}
    rec = {"status": "ok" if lim["ok"] else "limits", "reason": lim["reason"],
           "fuel": m["fuel_linear"] + m["fuel_angular"] / lever, "fuel_linear": m["fuel_linear"],
           "fuel_angular": m["fuel_angular"], "ff_attitude_change_rad": m["ff_attitude_change_rad"],
           "ee_error_m": m["ee_error_m"], "peak_rate_over_limit": lim["peak_rate_over_limit"],
           "joint_limit_margin_rad": lim["joint_limit_margin_rad"], "replay_passed": ver.get("passed"),
           "compute_time_s": dt, "compute_cpu_s": cpu, "q_final": np.asarray(plan.q)[-1].tolist()}
    if name == "edm":
        rec["method"] = plan.extra.get("method")
        rec["note"] = str(plan.extra.get("fallback") or "")
    if rec["replay_passed"] is False:
        rec["status"], rec["reason"] = "failed", "replay failed: " + "; ".join(ver.get("reasons", []))
    if out is not None:
        rec["plan_file"] = str(plan.save(out / f"{stem}-{name}.json"))
    return rec


def wrap_into_limits(q, lower, upper) -> np.ndarray:
    """Each angle shifted by a multiple of 2 pi to lie in [lower, upper] where one does (the same
    pose of a revolute joint); angles that fit no shift are left as they are [rad]. Shape (n,)."""
    q = np.asarray(q, dtype=float)
    w = lower + np.mod(q - lower, 2 * np.pi)
    return np.where((q >= lower) & (q <= upper), q, np.where(w <= upper, w, q))


def _ik_branches(task, q_drawn) -> list:
    """Distinct IK solutions of the goal from :data:`IK_STARTS`, angles wrapped into the joint
    limits: ``[(start name, q_final)]``."""
    found = []
    r = task.robot
    for label, q_init in zip(IK_STARTS, (task.q0, np.asarray(q_drawn, dtype=float))):
        try:
            q = wrap_into_limits(ik(r, task.goal_local, q_init), r.lower, r.upper)
        except UnreachableGoalError:
            continue
        if all(np.linalg.norm(q - f) > BRANCH_TOL_RAD for _, f in found):
            found.append((label, q))
    return found


def _ratio(a, b):
    return None if a is None or b is None or not b > 0 else float(a / b)


def run_goal(args: dict) -> dict:
    """Plan one goal three ways; the row (JSON-safe dict, see :func:`run_study`).

    ``args``: ``problem``, ``overrides``, ``goal`` (a :class:`Goal` as a dict), ``options``
    (a :class:`StudyOptions` as a dict).  A pool *call* task target (:data:`CALL_TARGET`).
    """
    t_start, c_start = time.perf_counter(), time.process_time()
    opts = StudyOptions(**args["options"])
    g = Goal(**args["goal"])
    over = _merge(args.get("overrides"), {"goal": {"ee_position": list(g.goal)}})
    if opts.lever_arm_m is not None:
        over = _merge(over, {"objective": {"lever_arm_m": opts.lever_arm_m}})
    problem = load_problem(args["problem"], over)
    task = task_from_problem(problem)
    limits = problem_limits(problem)
    out = None if opts.out is None else Path(opts.out)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    stem = f"goal{g.index:03d}"
    lever = problem.objective.lever_arm_m
    branches = []
    for label, qf in _ik_branches(task, g.q_drawn):
        rec = _path_record("arbitrary", lambda qf=qf: bl.arbitrary_plan(task, opts.knots, q_final=qf), task,
                           limits, lever, out, f"{stem}-ik-{label}")
        rec["ik_start"] = label
        branches.append(rec)
    ok_br = [b for b in branches if b["status"] == "ok"]
    if ok_br:
        arb = dict(min(ok_br, key=lambda b: b["fuel"]))
    elif branches:
        arb = dict(branches[0])
        arb["reason"] = "; ".join(f"IK from {b['ik_start']}: {b['reason']}" for b in branches)
    else:
        arb = {"status": "failed", "reason": "no IK solution of the goal converged"}
    paths = {"arbitrary": arb,
             "edm": _path_record("edm", lambda: bl.edm_plan(task, opts.knots, method=opts.edm_method,
                                                             steps=opts.edm_steps), task, limits, lever, out, stem)}
    if opts.run_ocp:
        kw = {"seed": opts.seed}
        if opts.time_budget_s is not None:
            kw["time_budget_s"] = opts.time_budget_s
        paths["ocp"] = _path_record("ocp", lambda: session.plan(problem, **kw), task, limits, lever, out, stem)
    else:
        paths["ocp"] = {"status": "unavailable", "reason": "not run (--no-ocp)"}
    ends = [p["q_final"] for p in [*branches, paths["edm"], paths["ocp"]] if "q_final" in p]
    try:
        lb = fu.fuel_lower_bound(task.robot, task.q0, task.goal_local, task.T, starts=opts.bound_starts,
                                 seed=opts.seed, extra_starts=ends).value
    except FFPlanError as exc:
        log.warning("goal %d: fuel lower bound: %s", g.index, exc)
        lb = None
    row = _row(g, paths, branches, lb, time.perf_counter() - t_start)
    row["cpu_s"] = time.process_time() - c_start
    return json_safe(row)


def _row(g: Goal, paths: dict, branches: list, lb, wall: float) -> dict:
    def val(name, key):
        p = paths[name]
        return p.get(key) if p["status"] == "ok" else None

    fuel = {k: val(k, "fuel") for k in PATHS}
    ocp_lin = val("ocp", "fuel_linear")
    raw = {k: paths[k].get("fuel") if paths[k]["status"] in ("ok", "limits") else None for k in PATHS}
    return {"index": g.index, "goal": g.goal, "radius_m": g.radius_m, "stratum": g.stratum,
            "fuel": fuel,
            "reason": {k: paths[k].get("reason") or paths[k]["status"] for k in PATHS if fuel[k] is None},
            "fuel_linear": {k: val(k, "fuel_linear") for k in PATHS},
            "fuel_angular": {k: val(k, "fuel_angular") for k in PATHS},
            "lower_bound": lb,
            "peak_rate_over_limit": {k: paths[k].get("peak_rate_over_limit") for k in PATHS},
            "status": {k: paths[k]["status"] for k in PATHS},
            "ratios": {"edm_over_arbitrary": _ratio(fuel["edm"], fuel["arbitrary"]),
                       "ocp_over_edm": _ratio(fuel["ocp"], fuel["edm"]),
                       "ocp_over_bound": _ratio(ocp_lin, lb)},
            "ratios_ignoring_limits": {"edm_over_arbitrary": _ratio(raw["edm"], raw["arbitrary"]),
                                       "ocp_over_edm": _ratio(raw["ocp"], raw["edm"])},
            "paths": paths, "arbitrary_branches": branches, "wall_s": wall}


def _merge(a: dict | None, b: dict) -> dict:
    out = dict(a or {})
    for k, v in b.items():
        out[k] = _merge(out.get(k), v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


# ------------------------------------------------------------------------------------------------
# the study
# ------------------------------------------------------------------------------------------------
def quartiles(values) -> dict:
    """``median``, ``q1``, ``q3``, ``min``, ``max``, ``n`` of the finite values (None when empty)."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"median": None, "q1": None, "q3": None, "min": None, "max": None, "n": 0}
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return {"median": float(med), "q1": float(q1), "q3": float(q3), "min": float(v.min()), "max": float(v.max()),
            "n": int(v.size)}


def summarize(rows: list) -> dict:
    """The study's summary from its rows: quartiles of each ratio in :data:`RATIOS`, the fraction of
    goals (with both paths) where EDM beats the arbitrary path, how often each path exists."""
    out = {k: quartiles([r["ratios"][k] for r in rows]) for k in RATIOS}
    both = [r for r in rows if r["fuel"]["edm"] is not None and r["fuel"]["arbitrary"] is not None]
    out["edm_beats_arbitrary"] = (None if not both else
                                  float(np.mean([r["fuel"]["edm"] < r["fuel"]["arbitrary"] for r in both])))
    out["edm_beats_arbitrary_n"] = len(both)
    out["exists"] = {k: float(np.mean([r["fuel"][k] is not None for r in rows])) if rows else None for k in PATHS}
    out["status_counts"] = {k: {s: sum(r["status"][k] == s for r in rows)
                                for s in sorted({r["status"][k] for r in rows})} for k in PATHS}
    out["fuel"] = {k: quartiles([r["fuel"][k] for r in rows]) for k in PATHS}
    out["ignoring_limits"] = {k: quartiles([r["ratios_ignoring_limits"][k] for r in rows])
                              for k in ("edm_over_arbitrary", "ocp_over_edm")}
    return out


def _failed_row(g: Goal, message: str) -> dict:
    paths = {k: {"status": "failed", "reason": message} for k in PATHS}
    return json_safe(_row(g, paths, [], None, float("nan")))


def run_study(problem, opts: StudyOptions, overrides: dict | None = None,
              on_row: Callable[[dict, int, int], None] | None = None) -> dict:
    """Draw ``opts.goals`` goals and plan each three ways; ``{"problem", "rows", "summary", ...}``.

    Rows are in goal order.  ``on_row(row, done, total)`` is called as each finishes (progress).
    With ``opts.workers > 1`` the goals run in a :class:`~ffplan.planner.pool.WorkerPool` (one
    BLAS thread per worker), as batch planning does.
    """
    opts.check()
    if isinstance(problem, str) and Path(problem).suffix == ".toml":
        problem = str(Path(problem).resolve())
    task = task_from_problem(problem, overrides)
    lever = (opts.lever_arm_m if opts.lever_arm_m is not None
             else load_problem(problem, overrides).objective.lever_arm_m)
    t0 = time.perf_counter()
    goals = draw_goals(problem, opts.goals, opts.seed, overrides, opts.spread_rad)
    base = {"problem": problem if isinstance(problem, (str, dict)) else problem.to_dict(),
            "overrides": overrides, "options": asdict(opts)}
    rows: list = [None] * len(goals)
    done = 0

    def finish(i: int, row: dict) -> None:
        nonlocal done
        rows[i] = row
        done += 1
        if on_row is not None:
            on_row(row, done, len(goals))

    if opts.workers == 1:
        for g in goals:
            finish(g.index, run_goal({**base, "goal": asdict(g)}))
    else:
        _run_pool(goals, base, opts.workers, finish)
    return json_safe({"problem": task.problem, "robot": task.robot.name, "T_s": task.T, "mode": "free-flying",
                      "seed": opts.seed, "goals": opts.goals, "lever_arm_m": lever,
                      "ocp_objective_lever_arm_m": lever,
                      "fuel_units": "N s: integral of |f_base|_1 + |tau_base|_1 / lever_arm dt",
                      "goal_draw": {"margin_rad": DRAW_MARGIN_RAD, "min_move_m": MIN_MOVE_M,
                                    "spread_rad": opts.spread_rad,
                                    "strata": "equal-width radius from the system CM at the start"},
                      "rows": rows, "summary": summarize(rows), "wall_s": time.perf_counter() - t0})


def _run_pool(goals: list, base: dict, workers: int, finish) -> None:
    pool = WorkerPool(min(workers, len(goals)), queue_size=2 * len(goals) + 1, single_threaded=True,
                      name="ffplan-compare")
    answers: queue.SimpleQueue = queue.SimpleQueue()
    pool.start()
    try:
        for g in goals:
            pool.submit({"call": CALL_TARGET, "args": {**base, "goal": asdict(g)}}, None,
                        lambda res, g=g: answers.put((g, res)))
        for _ in goals:
            while True:
                try:
                    g, res = answers.get(timeout=0.5)
                    break
                except queue.Empty:
                    if pool.fatal:
                        raise InvalidRequestError(f"worker processes cannot start: {pool.fatal}", field="workers",
                                                  value=workers, allowed="workers that can import ffplan")
            finish(g.index, res.value if res.ok else _failed_row(g, f"{res.code}: {(res.error or {}).get('message')}"))
    finally:
        pool.shutdown(grace_s=0.0)


def fmt_number(x, f="{:.3g}") -> str:
    """``x`` formatted, ``-`` for None."""
    return "-" if x is None else f.format(x)


def format_study(res: dict) -> str:
    """The study as text: the distribution first, then one line per goal."""
    s = res["summary"]
    out = [f"ffplan compare {res['problem']} --goals {res['goals']} --seed {res['seed']} (robot {res['robot']}, "
           f"T = {res['T_s']:g} s, jets hold the base; fuel = ∫|f|₁ + |τ|₁/ℓ dt [N s], lever arm ℓ = "
           f"{res['lever_arm_m']:g} m)",
           "goals: configurations uniform inside the joint limits"
           + ("" if res["goal_draw"]["spread_rad"] is None else f" and start ± {res['goal_draw']['spread_rad']:g} rad")
           + ", strata of equal width in radius from the CM"]
    for k in RATIOS:
        q = s[k]
        out.append(f"{k:<20} median {fmt_number(q['median'])}  quartiles [{fmt_number(q['q1'])}, {fmt_number(q['q3'])}]  "
                   f"range [{fmt_number(q['min'])}, {fmt_number(q['max'])}]  n = {q['n']}")
    out.append(f"EDM cheaper than arbitrary on {fmt_number(s['edm_beats_arbitrary'], '{:.0%}')} of "
               f"{s['edm_beats_arbitrary_n']} goals with both paths")
    for k, q in s["ignoring_limits"].items():
        out.append(f"{k + ' (flagged paths kept)':<20} median {fmt_number(q['median'])}  quartiles [{fmt_number(q['q1'])}, "
                   f"{fmt_number(q['q3'])}]  n = {q['n']}")
    out.append("path exists (within limits): " + ", ".join(f"{k} {fmt_number(v, '{:.0%}')}" for k, v in s["exists"].items())
               + ";  statuses: " + "; ".join(f"{k} {v}" for k, v in s["status_counts"].items()))
    out.append(f"{'goal':>4}  {'F [m]':<24} {'arbitrary':>9} {'edm':>9} {'ocp':>9} {'bound':>8}  notes")
    for r in res["rows"]:
        f = r["fuel"]
        notes = "; ".join(f"{k}: {v}" for k, v in r["reason"].items())
        out.append(f"{r['index']:>4}  {str([round(x, 3) for x in r['goal']]):<24} {fmt_number(f['arbitrary']):>9} "
                   f"{fmt_number(f['edm']):>9} {fmt_number(f['ocp']):>9} {fmt_number(r['lower_bound']):>8}  {notes[:90]}")
    return "\n".join(out)
