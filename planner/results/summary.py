"""The human summary of a plan: what ``ffplan plan`` and ``ffplan query`` print."""
from __future__ import annotations

import math


def _fmt(x, unit="", spec=".3g") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:{spec}}{unit}"


def plan_summary(plan) -> str:
    """A few lines that say what ``plan`` (a :class:`ffplan.planner.results.plan.Plan`) does and
    whether it was verified: status, Ipopt, end effector vs goal, base attitude, costs, replay.

    Printed by ``ffplan plan`` and ``ffplan query``.
    """
    m, v = plan.metrics, plan.verification
    lines = [f"{plan.problem}: {plan.status.upper()} ({plan.mode}, {len(plan.t)} knots, "
             f"T = {_fmt(plan.t[-1] if len(plan.t) else None, ' s')})"]
    if plan.error:
        lines.append(f"  error {plan.error.get('code')}: {plan.error.get('message')}")
    lines.append(f"  Ipopt {m.get('ipopt_status')} in {m.get('ipopt_iterations')} iterations, "
                 f"{_fmt(m.get('solve_time_s'), ' s')} (guess: {m.get('guess')}; "
                 f"plan {_fmt(m.get('plan_time_s'), ' s')})")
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
