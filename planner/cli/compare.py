"""``ffplan compare PROBLEM [--json] [--plot FILE.png] [--out DIR] [--set k=v ...]``.

Runs the arbitrary (straight joint line), EDM (minimum-disturbance) and OCP
plans on the same problem with the jets holding the base, and prints one
table: path, total / angular / linear fuel ∫|w_base|₁ dt, the free-floating
attitude change each path would cause without jets, end-effector error and
compute time; then the linear-fuel lower bound and the ratio EDM / arbitrary
beside the paper's 0.160 / 0.587 = 0.27.

``--json`` prints the same numbers as one JSON object and writes every path
as a plan JSON (``ffplan/plan@1``) into ``--out`` (default
``compare-<problem>``) so it can be replayed with ``ffplan verify``.
``--plot`` draws the paths in the workspace and their wrenches over time.

Exit code 0 when every planner produced a path, 1 when one failed, 2 for
invalid input.
"""
from __future__ import annotations

import json
import sys


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "compare", help="OCP vs EDM vs straight-line fuel on one problem (paper Sec. V)",
        description="Plan PROBLEM three ways (arbitrary straight joint line, EDM minimum-disturbance "
                    "path, OCP) with the jets holding the base, and compare their fuel, the attitude "
                    "change each would cause free-floating, and a lower bound on the linear fuel.")
    p.add_argument("problem", metavar="PROBLEM", help="problem name (ffplan problems) or TOML file")
    p.add_argument("--json", action="store_true",
                   help="print the numbers as JSON and write each path's plan JSON into --out")
    p.add_argument("--plot", metavar="FILE.png", help="figure: paths in the workspace and wrenches over time")
    p.add_argument("--out", metavar="DIR", help="write <problem>-{arbitrary,edm,ocp}.json here "
                   "(default with --json: compare-<problem>)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override a problem key, e.g. --set goal.ee_position=[0.69,0.88] (repeatable)")
    p.add_argument("--knots", type=int, default=None, metavar="N",
                   help="knot intervals of the baseline plans (default 100)")
    p.add_argument("--edm-method", choices=("auto", "resolved-rate", "shortest"), default="auto",
                   help="EDM path construction (default auto: resolved-rate, else shortest)")
    p.add_argument("--no-ocp", action="store_true", help="skip the OCP planner")
    p.add_argument("--time-budget", type=float, default=None, metavar="S", help="OCP wall-time budget [s]")
    p.set_defaults(func=run)


def run(args) -> int:
    from ffplan.planner.baselines import baseline as bl
    from ffplan.planner.baselines import compare as cmp
    from ffplan.planner.errors import InvalidRequestError
    from ffplan.planner.problem.problem import parse_set

    overrides = parse_set(args.sets) if args.sets else None
    knots = bl.DEFAULT_KNOTS if args.knots is None else args.knots
    if knots < 2:
        raise InvalidRequestError("--knots must be >= 2", field="--knots", value=knots, allowed=">= 2")
    res = cmp.compare(args.problem, overrides, knots=knots, run_ocp=not args.no_ocp,
                      edm_method=args.edm_method, time_budget_s=args.time_budget)
    out_dir = args.out or (f"compare-{res.problem}" if args.json else None)
    files = cmp.write_plans(res, out_dir) if out_dir else {}
    if args.plot:
        from ffplan.planner.viz.figures_compare import plot_compare
        plot_compare(res, args.plot)
    if args.json:
        d = res.to_dict()
        d["plan_files"] = files
        if args.plot:
            d["figure"] = args.plot
        print(json.dumps(d, indent=2, allow_nan=False))
    else:
        print(cmp.format_table(res))
        for name, path in files.items():
            print(f"wrote {path}")
        if args.plot:
            print(f"wrote {args.plot}")
    failed = [r.name for r in res.rows if r.status == "failed"]
    if failed:
        print(f"ffplan compare: {', '.join(failed)} failed", file=sys.stderr)
        return 1
    return 0
