"""``ffplan export PLAN [--format csv|json] [--rate HZ] -o FILE``: a plan sampled uniformly in time.

CSV: ``t``, joint positions (one column per joint, named as in the plan's
``joint_names``), ``<joint>_vel``, ``<joint>_acc``, ``<joint>_effort``, the base pose
and the end effector, with a ``# units:`` comment line.  JSON: a ROS
``trajectory_msgs/JointTrajectory`` (see :mod:`ffplan.planner.results.export`).

Exit code 0 when written, 2 for invalid input (bad ``--rate``, missing output
folder, a plan without a trajectory): one line, printed by :mod:`ffplan.planner.cli.main`.
"""
from __future__ import annotations

from pathlib import Path

from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.results import export as ex
from ffplan.planner.results.plan import Plan


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "export", help="sample a plan uniformly and write it as CSV or ROS JointTrajectory JSON",
        description="Sample a plan's trajectory (the cubic Hermite interpolant of its knots, the base "
                    "motion, joint torques, end effector) at a fixed rate, the last sample at the end "
                    "time, and write it as CSV or as ROS trajectory_msgs/JointTrajectory JSON.")
    p.add_argument("plan", metavar="PLAN", help="plan JSON file (schema ffplan/plan@1)")
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="file to write (.csv or .json)")
    p.add_argument("--format", choices=ex.FORMATS, default=None,
                   help="csv or json (default: from the suffix of -o)")
    p.add_argument("--rate", default=ex.DEFAULT_RATE_HZ, metavar="HZ",
                   help=f"sample rate [Hz] (default {ex.DEFAULT_RATE_HZ:g})")
    p.set_defaults(func=run)


def output_format(path: str, fmt: str | None) -> str:
    """``fmt`` if given, else the suffix of ``path`` (``.csv`` / ``.json``)."""
    if fmt:
        return fmt
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in ex.FORMATS:
        raise InvalidRequestError(f"cannot tell the export format of {path}", field="--format",
                                  value=None, allowed=" | ".join(ex.FORMATS),
                                  hint="give --format or an -o ending in .csv or .json")
    return suffix


def run(args) -> int:
    rate = ex.check_rate(args.rate, field="--rate")
    fmt = output_format(args.output, args.format)
    ex.check_output(args.output, field="-o")
    plan = Plan.load(args.plan)
    write = ex.write_csv if fmt == "csv" else ex.write_joint_trajectory
    out = write(plan, args.output, rate, field="-o", rate_field="--rate")
    print(f"{fmt} written to {out}")
    return 0
