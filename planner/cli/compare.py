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

``--goals N [--seed S] [--workers W]`` runs the comparison as a study over N seeded goals in
reach of the start (:mod:`ffplan.planner.baselines.study`): a line per goal and the
distribution of EDM / arbitrary, OCP / EDM and OCP / bound (median, quartiles), progress on
stderr; ``--json`` prints ``rows`` and ``summary``; ``--plot`` draws the paired distributions;
``--out`` writes every path's plan JSON.  ``--lever-arm`` [m] weights the torque part of the
fuel (torque / lever arm) for all three paths.

Exit code 0 when every planner produced a path (a study: when it ran to the end), 1 when one
failed, 2 for invalid input.
"""
from __future__ import annotations

import json
import sys

from ffplan.planner.baselines import baseline as bl
from ffplan.planner.baselines import compare as cmp
from ffplan.planner.baselines import study as st
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.problem.loading import parse_set
from ffplan.planner.viz.figures_compare import plot_compare, plot_study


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
    p.add_argument("--goals", type=int, default=None, metavar="N",
                   help="a study over N seeded goals in reach of the start instead of the problem's goal")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the goal draw (--goals; default 0)")
    p.add_argument("--workers", type=int, default=1, metavar="W",
                   help="worker processes of the study (--goals; default 1: in this process)")
    p.add_argument("--spread", type=float, default=None, metavar="RAD",
                   help="draw the study's goals from configurations within start ± RAD (default: the whole "
                        "joint range)")
    p.add_argument("--lever-arm", type=float, default=None, metavar="M",
                   help="torque weighting of the fuel of all three paths: torque / lever arm [m] "
                        "(default: the problem's objective.lever_arm_m, 1 m unless set)")
    p.set_defaults(func=run)


def run(args) -> int:
    overrides = parse_set(args.sets) if args.sets else None
    knots = bl.DEFAULT_KNOTS if args.knots is None else args.knots
    if knots < 2:
        raise InvalidRequestError("--knots must be >= 2", field="--knots", value=knots, allowed=">= 2")
    if args.goals is not None:
        return run_study(args, overrides)
    res = cmp.compare(args.problem, overrides, knots=knots, run_ocp=not args.no_ocp,
                      edm_method=args.edm_method, time_budget_s=args.time_budget)
    out_dir = args.out or (f"compare-{res.problem}" if args.json else None)
    files = cmp.write_plans(res, out_dir) if out_dir else {}
    if args.plot:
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


def run_study(args, overrides) -> int:
    """``--goals N``: the study (:func:`ffplan.planner.baselines.study.run_study`)."""

    for flag, v, lo in (("--goals", args.goals, 1), ("--workers", args.workers, 1)):
        if v < lo:
            raise InvalidRequestError(f"{flag} must be >= {lo}", field=flag, value=v, allowed=f">= {lo}")
    if args.lever_arm is not None and not args.lever_arm > 0:
        raise InvalidRequestError("--lever-arm must be positive", field="--lever-arm", value=args.lever_arm,
                                  allowed="> 0 m")
    if args.spread is not None and not args.spread > 0:
        raise InvalidRequestError("--spread must be positive", field="--spread", value=args.spread,
                                  allowed="> 0 rad")
    opts = st.StudyOptions(goals=args.goals, seed=args.seed, workers=args.workers, lever_arm_m=args.lever_arm,
                           spread_rad=args.spread,
                           edm_method=args.edm_method, time_budget_s=args.time_budget, out=args.out,
                           run_ocp=not args.no_ocp, **({} if args.knots is None else {"knots": args.knots}))

    def progress(row, done, total):
        f = row["fuel"]
        print(f"[{done}/{total}] goal {row['index']}: arbitrary {st.fmt_number(f['arbitrary'])}, edm "
              f"{st.fmt_number(f['edm'])}, ocp {st.fmt_number(f['ocp'])}  ({row['wall_s']:.1f} s)", file=sys.stderr, flush=True)

    res = st.run_study(args.problem, opts, overrides, on_row=progress)
    if args.plot:
        plot_study(res, args.plot)
        res["figure"] = args.plot
    if args.json:
        print(json.dumps(res, indent=2, allow_nan=False))
    else:
        print(st.format_study(res))
        if args.plot:
            print(f"wrote {args.plot}")
    print(f"ffplan compare: {res['goals']} goals in {res['wall_s']:.0f} s", file=sys.stderr)
    return 0
