"""``ffplan plan PROBLEM [-o plan.json] [--set k=v ...] [--plot FILE.png] [--json]``.

Plans a shipped problem (by name) or a problem file (by path), writes the plan
JSON (schema ``ffplan/plan@1``, docs/plan-format.md) when ``-o`` is given, prints a
short human summary (or the plan JSON itself with ``--json``) and can plot the
joint, base-attitude and end-effector trajectories.

Exit code 0 when the plan is solved, 1 when it failed (Ipopt or the replay
check; the plan is still written), 2 for invalid input (one line, no traceback,
printed by :mod:`ffplan.planner.cli.main`).
"""
from __future__ import annotations

import math

from ffplan.planner.cli.paths import check_output
from ffplan.planner.cli.progress import Stages
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.planning.session import plan as make_plan
from ffplan.planner.problem.loading import parse_set
from ffplan.planner.results.summary import plan_summary
from ffplan.planner.viz.figures_plan import plot_plan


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


def run(args) -> int:
    if args.time_budget is not None and not (math.isfinite(args.time_budget) and args.time_budget > 0):
        raise InvalidRequestError("--time-budget must be a positive number of seconds",
                                  field="--time-budget", value=args.time_budget, allowed="> 0 [s]")
    check_output(args.output, "-o")
    check_output(args.plot, "--plot")
    with Stages("plan", total=1 + bool(args.plot)) as st:
        overrides = parse_set(args.sets) if args.sets else None
        budget = f"budget {args.time_budget:g} s" if args.time_budget else "the problem's budget"
        with st.stage(f"planning {args.problem} (build the NLP if new, solve, replay; {budget})"):
            p = make_plan(args.problem, overrides, time_budget_s=args.time_budget,
                          warm_start=not args.no_warm_start, seed=args.seed)
            if args.output:
                p.save(args.output)
        plotted = bool(args.plot) and len(p.t) >= 2          # a plan that failed early has no trajectory
        if plotted:
            with st.stage(f"figure {args.plot}"):
                plot_plan(p, args.plot)
    if args.json:
        print(p.to_json(indent=None))
    else:
        print(plan_summary(p))
        if args.output:
            print(f"  plan written to {args.output}")
        if plotted:
            print(f"  plot written to {args.plot}")
        elif args.plot:
            print(f"  no plot: the plan has no trajectory ({len(p.t)} knots)")
    return 0 if p.solved else 1
