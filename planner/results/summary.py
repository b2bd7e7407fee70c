"""The human summary of a plan: what ``ffplan plan`` and ``ffplan query`` print."""
from __future__ import annotations

import math

NOISE_ABS = 1e-12      # |x| below this is numerical noise and printed as 0 (e.g. an attitude change [rad])
BUDGET_HINT = ("raise the budget with --time-budget S (ffplan plan) or --set solver.time_budget_s=S "
               "(plan, query; the problem key solver.time_budget_s)")


def _fmt(x, unit="", spec=".3g") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    if isinstance(x, float) and abs(x) < NOISE_ABS:
        x = 0.0
    return f"{x:{spec}}{unit}"


def _ipopt_line(m: dict) -> str:
    """What Ipopt did, or that it never ran (the budget spent before it started)."""
    tail = (f"(guess: {m.get('guess')}; plan {_fmt(m.get('plan_time_s'), ' s')})" if m.get("guess")
            else f"(plan {_fmt(m.get('plan_time_s'), ' s')})")
    if m.get("ipopt_status") is None:
        return f"  Ipopt not run {tail}"
    return (f"  Ipopt {m.get('ipopt_status')} in {m.get('ipopt_iterations')} iterations, "
            f"{_fmt(m.get('solve_time_s'), ' s')} {tail}")


def _error_lines(plan) -> list[str]:
    """The error, how to raise the budget after a TIMEOUT, and a diagnosis that was skipped."""
    code = plan.error.get("code")
    lines = [f"  error {code}: {plan.error.get('message')}"]
    if code == "TIMEOUT":
        lines.append(f"  hint: {BUDGET_HINT}")
    diag = (plan.extra or {}).get("diagnosis")
    if isinstance(diag, dict) and diag.get("skipped"):
        lines.append(f"  diagnosis skipped: {diag['skipped']}"
                     + ("; " + BUDGET_HINT if "budget" in str(diag["skipped"]) else ""))
    return lines


def plan_summary(plan) -> str:
    """A few lines that say what ``plan`` (a :class:`ffplan.planner.results.plan.Plan`) does and
    whether it was verified: status, Ipopt, end effector vs goal, base attitude, costs, replay.

    Printed by ``ffplan plan`` and ``ffplan query``.
    """
    m, v = plan.metrics, plan.verification
    lines = [f"{plan.problem}: {plan.status.upper()} ({plan.mode}, {len(plan.t)} knots, "
             f"T = {_fmt(plan.t[-1] if len(plan.t) else None, ' s')})"]
    if plan.error:
        lines += _error_lines(plan)
    lines.append(_ipopt_line(m))
    if len(plan.t):
        lines.append(f"  end effector {[round(float(x), 4) for x in plan.ee[-1]]} m, goal "
                     f"{plan.goal.get('ee_position')} m, error {_fmt(m.get('ee_error_m'), ' m')}")
        att = f"  base attitude change {_fmt(m.get('base_attitude_change_rad'), ' rad')}"
        if m.get("base_attitude_goal_error_rad") is not None:
            att += f" (goal error {_fmt(m.get('base_attitude_goal_error_rad'), ' rad')})"
        lines.append(att)
        costs = f"  effort {_fmt(m.get('effort'))}"
        if m.get("fuel") is not None:
            costs += f", fuel {_fmt(m.get('fuel'))} (replayed {_fmt(v.get('fuel_replayed'))})"
        costs += f", min sigma {_fmt(m.get('min_sigma_jstar'))}"
        if m.get("min_obstacle_clearance_m") is not None:
            costs += f", obstacle clearance {_fmt(m.get('min_obstacle_clearance_m'), ' m')}"
        lines.append(costs)
    if v.get("passed") is not None and v.get("max_ee_dev_m") is not None:
        lines.append(f"  replay {'passed' if v.get('passed') else 'FAILED'}: ee dev "
                     f"{_fmt(v.get('max_ee_dev_m'), ' m')}, attitude dev "
                     f"{_fmt(v.get('max_attitude_dev_rad'), ' rad')}")
    return "\n".join(lines)
