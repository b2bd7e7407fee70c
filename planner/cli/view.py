"""``ffplan view PLAN [-o FILE.html] [--open] [--fps N] [--problem PROBLEM]``: a 3-D view in the browser.

Writes one self-contained HTML page (meshcat's viewer inlined; it opens offline)
with the robot, the CM, the end-effector path, the goal and the obstacles, and an
animation of the plan with play / pause / time controls
(:mod:`ffplan.planner.viz.viewer`).  Without ``-o`` the page is written beside the
plan (``PLAN`` with the suffix ``.html``).  ``--open`` opens it in the default browser.

Exit code 0 when written, 2 for invalid input.
"""
from __future__ import annotations

from pathlib import Path

from ffplan.planner.results.export import check_output
from ffplan.planner.results.plan import Plan
from ffplan.planner.viz import viewer as vw
from ffplan.planner.viz import scene


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "view", help="interactive 3-D view of a plan in the browser (one self-contained HTML file)",
        description="Write an interactive 3-D view of a plan (meshcat, self-contained HTML with a time "
                    "slider and play button) and optionally open it in the browser.")
    p.add_argument("plan", metavar="PLAN", help="plan JSON file (schema ffplan/plan@1)")
    p.add_argument("-o", "--output", default=None, metavar="FILE.html",
                   help="page to write (default: PLAN with the suffix .html)")
    p.add_argument("--open", action="store_true", help="open the page in the default browser")
    p.add_argument("--fps", default=scene.DEFAULT_FPS, metavar="N",
                   help=f"animation key frames per second of plan time (default {scene.DEFAULT_FPS})")
    p.add_argument("--problem", default=None, metavar="PROBLEM",
                   help="take the obstacles from this problem (name or TOML); default: the plan's own "
                        "problem if it is a shipped one")
    p.set_defaults(func=run)


def run(args) -> int:
    fps = scene.check_fps(args.fps, field="--fps")
    out = args.output or str(Path(args.plan).with_suffix(".html"))
    check_output(out, field="-o", suffixes=vw.SUFFIXES)
    plan = Plan.load(args.plan)
    obstacles = scene.plan_obstacles(plan, args.problem)
    path = vw.write_view(plan, out, fps=fps, obstacles=obstacles, open_browser=args.open, field="-o")
    print(f"3-D view written to {path}" + (" (opened in the browser)" if args.open else ""))
    return 0
