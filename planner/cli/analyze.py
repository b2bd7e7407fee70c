"""``ffplan analyze ROBOT``: the paper's analysis tools (Secs. IV-VI) as numbers and figures.

::

    ffplan analyze planar2                               # PIW / PDW summary
    ffplan analyze planar2 --json                        # the same as JSON
    ffplan analyze planar2 --figure piw -o piw.png       # Fig. 12: annuli about the CM
    ffplan analyze planar2 --figure edm -o edm.png       # Fig. 6: minimum-disturbance lines
    ffplan analyze planar3 --figure edm --q0 0.3,0.8,-0.6 -o surf.png   # Fig. 8 surface
    ffplan analyze planar3 --figure workspace -o ws.png  # Figs. 4-5
    ffplan analyze planar2 --figure singularity -o s.png # sigma_min(J*) heat map

ROBOT is a shipped robot name (``problems/robots/robots.toml``) or a URDF path
(then ``--root`` and ``--ee-frame``). With ``--figure`` and ``--json`` the
numbers the figure shows are printed as JSON.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ffplan.planner.analysis.piw import analyze_workspace
from ffplan.planner.cli.paths import check_output
from ffplan.planner.cli.progress import Stages
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model.robot import ROOT_TYPES, get_robot, load_robot
from ffplan.planner.viz import figures

FIGURE_NAMES = ("edm", "workspace", "piw", "singularity")


def add_parser(sub) -> None:
    p = sub.add_parser("analyze", help="workspaces, dynamic singularities, PIW/PDW, EDM (figures)",
                       description="Analysis tools of Dubowsky & Papadopoulos (1993): Virtual "
                                   "Manipulator workspaces, dynamic singularities and the "
                                   "PIW / PDW, the Enhanced Disturbance Map.")
    p.add_argument("robot", metavar="ROBOT", help="shipped robot name or URDF path")
    p.add_argument("--root", choices=ROOT_TYPES, default="planar", help="root joint for a URDF path")
    p.add_argument("--ee-frame", default="ee", help="end-effector frame for a URDF path")
    p.add_argument("--figure", choices=FIGURE_NAMES, help="draw this figure (needs -o)")
    p.add_argument("-o", "--output", metavar="FILE.png", help="figure file")
    p.add_argument("--json", action="store_true", help="print the numbers as JSON")
    p.add_argument("--margin", type=float, default=0.05, help="PDW widening [m] (default 0.05)")
    p.add_argument("--joint-range", choices=("full", "limits"), default="limits",
                   help="joint box searched for singularities: the URDF limits (limits, default: the "
                        "PIW the planner uses) or revolute joints over [-pi, pi] (full)")
    p.add_argument("--quality", choices=("fast", "fine"), default="fine",
                   help="grid / sample sizes (fast: coarse, seconds)")
    p.add_argument("--q0", metavar="Q1,Q2,...", help="start joint angles [rad] (CM, EDM surface)")
    p.set_defaults(func=run)


def _robot(args):
    path = Path(args.robot)
    if path.suffix == ".urdf" or path.exists():
        return load_robot(path, args.root, args.ee_frame)
    return get_robot(args.robot)


def _q0(args, robot):
    if not args.q0:
        return None
    try:
        q = np.array([float(x) for x in args.q0.split(",")])
    except ValueError as exc:
        raise InvalidRequestError("--q0 must be comma-separated numbers", field="q0",
                                  value=args.q0, allowed=f"{robot.n} numbers [rad]") from exc
    if q.shape != (robot.n,):
        raise InvalidRequestError(f"--q0 needs {robot.n} joint angles", field="q0", value=args.q0,
                                  allowed=f"{robot.n} comma-separated numbers [rad]")
    return q


def run(args) -> int:
    if args.figure and not args.output:
        raise InvalidRequestError("--figure needs an output file", field="output", value=None,
                                  allowed="-o FILE.png")
    if args.output and not args.figure:
        raise InvalidRequestError("-o writes a figure: say which with --figure", field="figure",
                                  value=None, allowed=" | ".join(FIGURE_NAMES))
    check_output(args.output, "-o")
    with Stages("analyze", total=2) as st:
        with st.stage(f"loading robot {args.robot}"):
            robot = _robot(args)
        q0 = _q0(args, robot)
        what = f"{args.figure} figure" if args.figure else "PIW / PDW"
        with st.stage(f"{what} of {robot.name} ({args.quality} quality)"):
            numbers = _figure(args, robot, q0) if args.figure else _numbers(args, robot, q0)
    if args.figure:
        numbers["output"] = str(args.output)
        if args.json:
            print(json.dumps(numbers, indent=2, default=float))
        else:
            print(f"wrote {args.output}")
        return 0
    if args.json:
        print(json.dumps(numbers, indent=2))
        return 0
    _print_numbers(robot, numbers)
    return 0


def _figure(args, robot, q0) -> dict:
    """Draw ``args.figure`` into ``args.output``; the numbers it shows."""
    fn = figures.FIGURES[args.figure]
    kw = {"quality": args.quality}
    if args.figure == "piw":
        kw.update(margin=args.margin, joint_range=args.joint_range, q0=q0)
    elif args.figure == "singularity":
        kw.update(joint_range=args.joint_range)
    else:
        kw.update(q0=q0)
    return fn(robot, args.output, **kw)


def _numbers(args, robot, q0) -> dict:
    """The PIW / PDW analysis as a dict (``PIWResult.to_dict`` plus the start CM)."""
    Qy = figures.QUALITY[args.quality]
    piw = analyze_workspace(robot, margin=args.margin, joint_range=args.joint_range,
                            n_grid=Qy["n_grid"], n_samples=Qy["sing_samples"],
                            n_refine=Qy["sing_refine"])
    d = piw.to_dict()
    if q0 is not None:
        d["com0_m"] = [float(x) for x in robot.com(robot.identity_base(), q0)]
    return d


def _print_numbers(robot, d: dict) -> None:
    """The human summary of :func:`_numbers`."""
    fmt = lambda iv: "  ".join(f"[{a:.4f}, {b:.4f}]" for a, b in iv) or "none"  # noqa: E731
    out = sys.stdout
    print(f"{robot.name}: radii about the system CM [m], J* rows '{d['rows']}', "
          f"joint range '{d['joint_range']}', margin {d['margin_m']} m", file=out)
    print(f"  reachable  [{d['reachable_m'][0]:.4f}, {d['reachable_m'][1]:.4f}]", file=out)
    print(f"  PDW        {fmt(d['pdw_intervals_m'])}", file=out)
    print(f"  PIW        {fmt(d['piw_intervals_m'])}", file=out)
    print(f"  singular set: {d['singular']['points']} points ({d['singular']['method']}, "
          f"{d['singular']['components']} components)", file=out)
    if "fixed_base_singular" in d:
        print(f"  fixed-base singular radii {fmt(d['fixed_base_singular']['radius_intervals_m'])}",
              file=out)
