"""``ffplan verify PLAN.json [PLAN.json ...]``: replay plans with pinocchio and report deviations.

Each file is first checked against the JSON Schema of the format
(docs/schema/plan.schema.json, :mod:`ffplan.planner.results.schema`), then
replayed.  Exit code: 0 when every plan is within tolerance, 1 when some plan
exceeds a tolerance (the report says which), 2 when some file is unreadable or
not a valid plan (one line naming the field).  With several files the largest
code wins.
"""
from __future__ import annotations

import json
import math
import sys

from ffplan.planner.errors import FFPlanError
from ffplan.planner.results.plan import Plan
from ffplan.planner.results import replay as rp


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "verify", help="replay plan files with pinocchio and check their claims",
        description="Check each plan file against the ffplan/plan@1 JSON Schema, re-integrate its joint "
                    "trajectory (cubic Hermite through the knots) with pinocchio and compare base attitude, "
                    "end effector and fuel with what the plan claims. "
                    "Exit 0: all within tolerance; 1: a tolerance exceeded; 2: invalid plan file.")
    p.add_argument("plans", nargs="+", metavar="PLAN", help="plan JSON file(s) (schema ffplan/plan@1)")
    p.add_argument("--json", action="store_true", help="one JSON object per plan on stdout (JSON lines)")
    p.add_argument("--ee-tol", type=float, default=rp.EE_TOL_M, metavar="M",
                   help=f"end-effector / base position tolerance [m] (default {rp.EE_TOL_M:g})")
    p.add_argument("--att-tol", type=float, default=rp.ATT_TOL_RAD, metavar="RAD",
                   help=f"base attitude tolerance [rad] (default {rp.ATT_TOL_RAD:g})")
    p.add_argument("--fuel-tol", type=float, default=rp.FUEL_REL_TOL, metavar="REL",
                   help=f"relative fuel tolerance, free-flying (default {rp.FUEL_REL_TOL:g})")
    p.add_argument("--substeps", type=int, default=rp.SUBSTEPS, metavar="K",
                   help=f"integration steps per knot interval (default {rp.SUBSTEPS})")
    p.set_defaults(func=run)


def _num(x) -> float | None:
    return x if isinstance(x, (int, float)) and math.isfinite(x) else None


def _text(path: str, rep: rp.ReplayReport) -> str:
    head = f"{path}: {'PASS' if rep.passed else 'FAIL'} ({rep.mode}, {rep.n_knots} knots)"
    parts = [f"max ee dev {rep.max_ee_dev_m:.3g} m (tol {rep.ee_tol_m:g})",
             f"final ee dev {rep.final_ee_dev_m:.3g} m",
             f"max attitude dev {rep.max_attitude_dev_rad:.3g} rad (tol {rep.att_tol_rad:g})",
             f"max base position dev {rep.max_base_pos_dev_m:.3g} m"]
    if rep.mode == "free-flying":
        parts.append(f"fuel replayed {rep.fuel_replayed:.6g}, claimed {rep.fuel_claimed:.6g}, "
                     f"rel dev {rep.fuel_rel_dev:.3g} (tol {rep.fuel_rel_tol:g})")
    lines = [head, "  " + "; ".join(parts)]
    lines += [f"  exceeded: {r}" for r in rep.reasons]
    return "\n".join(lines)


def run(args) -> int:
    for name, val in (("--ee-tol", args.ee_tol), ("--att-tol", args.att_tol), ("--fuel-tol", args.fuel_tol)):
        if not (math.isfinite(val) and val > 0):
            print(f"ffplan verify: error INVALID_REQUEST: {name} must be a positive number; value: {val!r}",
                  file=sys.stderr)
            return 2
    if args.substeps < 1:
        print(f"ffplan verify: error INVALID_REQUEST: --substeps must be >= 1; value: {args.substeps}",
              file=sys.stderr)
        return 2
    worst = 0
    for path in args.plans:
        try:
            plan = Plan.load(path, validate=True)
            rep = rp.replay(plan, ee_tol=args.ee_tol, att_tol=args.att_tol, fuel_rel_tol=args.fuel_tol,
                            substeps=args.substeps)
        except FFPlanError as exc:
            print(f"ffplan verify: {path}: error {exc.code}: {exc}", file=sys.stderr)
            if args.json:
                print(json.dumps({"path": path, "passed": False, "exit": 2, "error": exc.to_dict()}))
            worst = max(worst, 2)
            continue
        code = 0 if rep.passed else 1
        worst = max(worst, code)
        if args.json:
            d = {k: (_num(v) if isinstance(v, float) else v) for k, v in rep.to_dict().items()}
            print(json.dumps({"path": path, "exit": code, **d}, allow_nan=False))
        else:
            print(_text(path, rep))
    return worst
