"""``ffplan animate PLAN -o FILE.gif|.mp4|.html [--fps N] [--problem PROBLEM]``: a plan's animation.

The spacecraft and the arm moving (pinocchio frame placements), the system CM,
the end-effector trace, the goal, the obstacles and the time; planar robots in
their plane, spatial ones in 3-D (:mod:`ffplan.planner.viz.animation`).  The plan
JSON stores no obstacles: they come from the shipped problem the plan names, or
from ``--problem``.

Exit code 0 when written, 2 for invalid input (unknown suffix, missing output
folder, bad ``--fps``, ``.mp4`` without ffmpeg, a plan without a trajectory).
"""
from __future__ import annotations

from ffplan.planner.results.export import check_output
from ffplan.planner.results.plan import Plan
from ffplan.planner.viz import animation as an
from ffplan.planner.viz import scene


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "animate", help="animate a plan (GIF, MP4 or a self-contained HTML page)",
        description="Animate a plan: the spacecraft and arm moving, the CM, the end-effector trace, the "
                    "goal, obstacles and time. The output format follows the suffix of -o: .gif, .mp4 "
                    "(needs ffmpeg) or .html (self-contained, with play controls).")
    p.add_argument("plan", metavar="PLAN", help="plan JSON file (schema ffplan/plan@1)")
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="FILE.gif, FILE.mp4 or FILE.html")
    p.add_argument("--fps", default=scene.DEFAULT_FPS, metavar="N",
                   help=f"frames per second of plan time, played in real time (default {scene.DEFAULT_FPS})")
    p.add_argument("--problem", default=None, metavar="PROBLEM",
                   help="take the obstacles from this problem (name or TOML); default: the plan's own "
                        "problem if it is a shipped one")
    p.set_defaults(func=run)


def run(args) -> int:
    fps = scene.check_fps(args.fps, field="--fps")
    check_output(args.output, field="-o", suffixes=an.SUFFIXES)
    plan = Plan.load(args.plan)
    obstacles = scene.plan_obstacles(plan, args.problem)
    out = an.animate_plan(plan, args.output, fps=fps, obstacles=obstacles, field="-o")
    print(f"animation written to {out}")
    return 0
