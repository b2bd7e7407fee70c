"""``ffplan plan PROBLEM [-o plan.json] [--set k=v ...] [--plot FILE.png] [--json]``.

Plans a shipped problem (by name) or a problem file (by path), writes the plan
JSON (schema ``ffplan/plan@1``, DESIGN §4) when ``-o`` is given, prints a
short human summary (or the plan JSON itself with ``--json``) and can plot the
joint, base-attitude and end-effector trajectories.

Exit code 0 when the plan is solved, 1 when it failed (Ipopt or the replay
check; the plan is still written), 2 for invalid input (one line, no traceback,
printed by :mod:`ffplan.planner.cli.main`).
"""
from __future__ import annotations

import math

from ffplan.planner.errors import InvalidRequestError


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "plan", help="plan a problem (OCP + Ipopt, replayed with pinocchio)",
        description="Plan PROBLEM (a name in problems/ or a TOML path) with the optimal-control "
                    "planner; every plan is replayed with pinocchio before it is reported solved.")
    p.add_argument("problem", metavar="PROBLEM", help="problem name (ffplan problems) or TOML file")
    p.add_argument("-o", "--output", metavar="PLAN.json", help="write the plan JSON here")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override a problem key, e.g. --set goal.ee_position=[0.5,0.4] (repeatable)")
    p.add_argument("--plot", metavar="FILE.png", help="plot joints, base attitude and end effector")
    p.add_argument("--json", action="store_true", help="print the plan JSON on stdout instead of the summary")
    p.add_argument("--time-budget", type=float, default=None, metavar="S",
                   help="wall-time budget [s] (default: the problem's solver.time_budget_s)")
    p.add_argument("--no-warm-start", action="store_true",
                   help="do not start from a previously solved plan of the same shape")
    p.add_argument("--seed", type=int, default=None, metavar="N", help="OMPL RNG seed (solver.seed)")
    p.set_defaults(func=run)


def _fmt(x, unit="", spec=".3g") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:{spec}}{unit}"


def summary(plan) -> str:
    """A few lines that say what the plan does and whether it was verified."""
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


def run(args) -> int:
    from ffplan.planner.planning.api import plan as make_plan
    from ffplan.planner.problem.problem import parse_set
    if args.time_budget is not None and not (math.isfinite(args.time_budget) and args.time_budget > 0):
        raise InvalidRequestError("--time-budget must be a positive number of seconds",
                                  field="--time-budget", value=args.time_budget, allowed="> 0 [s]")
    overrides = parse_set(args.sets) if args.sets else None
    p = make_plan(args.problem, overrides, time_budget_s=args.time_budget,
                  warm_start=not args.no_warm_start, seed=args.seed)
    if args.output:
        p.save(args.output)
    if args.plot:
        from ffplan.planner.viz.figures import plot_plan
        plot_plan(p, args.plot)
    if args.json:
        print(p.to_json(indent=None))
    else:
        print(summary(p))
        if args.output:
            print(f"  plan written to {args.output}")
        if args.plot:
            print(f"  plot written to {args.plot}")
    return 0 if p.solved else 1
