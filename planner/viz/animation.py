"""Animation of a plan (matplotlib ``FuncAnimation``): the spacecraft and the arm moving.

Each frame shows the base box (:func:`ffplan.planner.viz.scene.base_box`), the arm
from pinocchio's frame placements (segments between the joint origins and the end
effector, :func:`~ffplan.planner.viz.scene.link_segments`), the system centre of mass,
the end-effector trace so far (and the whole planned path faintly), the goal, the
obstacles and the time.  Planar robots are drawn in their plane, spatial ones in 3-D.
Frames are the plan sampled at ``fps`` in real time
(:func:`ffplan.planner.results.sampling.sample_plan`), the last one at the end time.

Outputs by suffix: ``.gif`` (Pillow writer), ``.mp4`` (ffmpeg; a clear error when
ffmpeg is not installed), ``.html`` (``FuncAnimation.to_jshtml``: one self-contained
page, the frames inlined as PNG data, with play / step / speed controls).
"""
from __future__ import annotations

import logging
import os
import re
from pathlib import Path

import numpy as np

from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.results.export import check_output, write_output
from ffplan.planner.results.sampling import plan_robot
from ffplan.planner.viz import scene

log = logging.getLogger(__name__)

SUFFIXES = (".gif", ".mp4", ".html")
EMBED_LIMIT_MB = 400.0           # matplotlib's cap on the size of to_jshtml's inlined frames
BOX_FACES = ((0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5))
COLORS = {"base": "#8fa8c8", "arm": "#1f4e9c", "ee": "#e07b00", "com": "black", "goal": "#d62728",
          "obstacle": "#7f7f7f"}


def _pyplot():
    """matplotlib's pyplot on the Agg backend (imported when drawing: every ffplan command imports
    this module through the CLI)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _frames(plan, fps: int) -> dict:
    """Everything each frame draws, in W [m]: arrays with the frame index first."""
    robot = plan_robot(plan)
    s = scene.frame_samples(plan, fps)
    box = scene.base_box(robot)
    segs = scene.link_segments(robot)
    ee3 = np.zeros((len(s), 3))
    ee3[:, : s.ee.shape[1]] = s.ee
    return {
        "robot": robot, "samples": s, "box": box,
        "segments": np.array([scene.world_segments(robot, b, q, segs) for b, q in zip(s.base, s.q)]),
        "joints": np.array([scene.joint_origins(robot, b, q) for b, q in zip(s.base, s.q)]),
        "corners": np.array([scene.base_corners(robot, box, b) for b in s.base]),
        "ee": ee3, "com": s.com,
    }


def _hull2d(p: np.ndarray) -> np.ndarray:
    """Convex hull of 2-D points, counter-clockwise (monotone chain). Shape (h, 2)."""
    pts = sorted(map(tuple, np.round(p, 12)))

    def turn(o, a, b):   # z of (a - o) x (b - o): > 0 for a left turn
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    def half(points):
        out = []
        for q in points:
            while len(out) >= 2 and turn(out[-2], out[-1], q) <= 0:
                out.pop()
            out.append(q)
        return out[:-1]
    return np.array(half(pts) + half(pts[::-1]))


def _goal(plan, dim: int) -> np.ndarray | None:
    g = plan.goal.get("ee_position") if isinstance(plan.goal, dict) else None
    if g is None:
        return None
    g3 = np.zeros(3)
    g3[: len(g)] = g
    return g3[:dim]


def _bounds(fr: dict, goal, obstacles, dim: int):
    pts = [fr["segments"].reshape(-1, 3), fr["corners"].reshape(-1, 3), fr["com"], fr["ee"]]
    for o in obstacles:
        lo, hi = scene.obstacle_extent(o)
        pts += [lo[None], hi[None]]
    if goal is not None:
        g = np.zeros(3)
        g[:dim] = goal
        pts.append(g[None])
    return scene.scene_bounds(np.vstack(pts)[:, :dim], margin=0.06)


def _title(plan) -> str:
    return f"{plan.problem} ({plan.mode}, {plan.robot.get('urdf', '').split('/')[-1]})"


def _planar(plan, fr: dict, obstacles, dpi: int):
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle, Polygon, Rectangle

    s = fr["samples"]
    fig, ax = _pyplot().subplots(figsize=(8.6, 6.4), dpi=dpi)
    goal = _goal(plan, 2)
    lo, hi = _bounds(fr, goal, obstacles, 2)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    fig.suptitle(_title(plan))
    for o in obstacles:
        c = np.asarray(o["center"], dtype=float)[:2]
        if o["type"] == "sphere":
            ax.add_patch(Circle(c, o["radius"], color=COLORS["obstacle"], alpha=0.7, label="obstacle",
                                zorder=3))
        elif o["type"] == "capsule":
            ax.add_patch(Polygon(scene.capsule_outline(o), closed=True, color=COLORS["obstacle"], alpha=0.7,
                                 label="obstacle", zorder=3))
        else:
            he = np.asarray(o["half_extents"], dtype=float)[:2]
            ax.add_patch(Rectangle(c - he, *(2 * he), color=COLORS["obstacle"], alpha=0.7, label="obstacle",
                                   zorder=3))
    ax.add_patch(Polygon(_hull2d(fr["corners"][0][:, :2]), closed=True, fill=False, ls="--", lw=0.8,
                         ec="0.5", label="base at t = 0"))
    ax.plot(s.ee[:, 0], s.ee[:, 1], ":", color=COLORS["ee"], lw=1, alpha=0.6, label="planned ee path")
    if goal is not None:
        ax.plot(*goal, "*", color=COLORS["goal"], ms=16, label="goal", zorder=6)
    base = ax.add_patch(Polygon(_hull2d(fr["corners"][0][:, :2]), closed=True, fc=COLORS["base"],
                                ec="#2c3e50", alpha=0.35, label="spacecraft", zorder=1))
    arm = ax.add_collection(LineCollection(fr["segments"][0][:, :, :2], lw=5, colors=COLORS["arm"],
                                           capstyle="round", label="arm", zorder=4))
    joints, = ax.plot([], [], "o", color="white", mec=COLORS["arm"], ms=6, zorder=5)
    trace, = ax.plot([], [], "-", color=COLORS["ee"], lw=2, label="ee trace")
    ee, = ax.plot([], [], "o", color=COLORS["ee"], ms=7, zorder=6)
    com, = ax.plot([], [], "P", color=COLORS["com"], ms=10, label="CM", zorder=6)
    clock = ax.set_title(" ", fontsize=12, family="monospace")
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=9, framealpha=0.85)
    fig.tight_layout()
    T = float(s.t[-1])

    def update(k):
        base.set_xy(_hull2d(fr["corners"][k][:, :2]))
        arm.set_segments(fr["segments"][k][:, :, :2])
        joints.set_data(fr["joints"][k][:, 0], fr["joints"][k][:, 1])
        trace.set_data(s.ee[: k + 1, 0], s.ee[: k + 1, 1])
        ee.set_data([s.ee[k, 0]], [s.ee[k, 1]])
        com.set_data([s.com[k, 0]], [s.com[k, 1]])
        clock.set_text(f"t = {s.t[k]:5.2f} s / {T:.2f} s")
        return base, arm, joints, trace, ee, com, clock
    return fig, update


def _sphere_mesh(c, r, n=14):
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n // 2 + 1))
    return c[0] + r * np.cos(u) * np.sin(v), c[1] + r * np.sin(u) * np.sin(v), c[2] + r * np.cos(v)


def _box_faces(ax, corners: np.ndarray, **style) -> list:
    """The six faces of a box (corners as :meth:`ffplan.planner.viz.scene.BaseBox.corners`) as surfaces."""
    out = []
    for f in BOX_FACES:
        c = corners[list(f)]
        grid = np.array([[c[0], c[1]], [c[3], c[2]]])          # 2 x 2 x 3, the face's corners in order
        out.append(ax.plot_surface(grid[..., 0], grid[..., 1], grid[..., 2], **style))
    return out


def _box_edges(corners: np.ndarray) -> np.ndarray:
    """The 12 edges of a box as one polyline broken by NaN rows. Shape (36, 3)."""
    pts = []
    for a in range(8):
        for b in range(a + 1, 8):
            if bin(a ^ b).count("1") == 1:                      # corners that differ along one axis
                pts += [corners[a], corners[b], np.full(3, np.nan)]
    return np.array(pts)


def _spatial(plan, fr: dict, obstacles, dpi: int):
    s = fr["samples"]
    fig = _pyplot().figure(figsize=(7.5, 7), dpi=dpi)
    ax = fig.add_subplot(projection="3d")
    goal = _goal(plan, 3)
    lo, hi = _bounds(fr, goal, obstacles, 3)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=22, azim=-55)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    fig.suptitle(_title(plan))
    for o in obstacles:
        c = np.asarray(o["center"], dtype=float)
        if o["type"] == "sphere":
            ax.plot_surface(*_sphere_mesh(c, o["radius"]), color=COLORS["obstacle"], alpha=0.35, lw=0)
        elif o["type"] == "capsule":
            ax.plot_surface(*scene.capsule_mesh(o), color=COLORS["obstacle"], alpha=0.35, lw=0)
        else:
            b = scene.BaseBox(c, np.eye(3), 2 * np.asarray(o["half_extents"], dtype=float), "obstacle")
            _box_faces(ax, b.corners(), color=COLORS["obstacle"], alpha=0.35, lw=0)
    ax.plot(*s.ee.T, ":", color=COLORS["ee"], lw=1, alpha=0.6, label="planned ee path")
    if goal is not None:
        ax.plot(*[[x] for x in goal], "*", color=COLORS["goal"], ms=16, label="goal")
    faces = _box_faces(ax, fr["corners"][0], color=COLORS["base"], alpha=0.3, lw=0)
    edges, = ax.plot(*_box_edges(fr["corners"][0]).T, "-", color="#2c3e50", lw=0.8, label="spacecraft")
    arm = [ax.plot(*seg.T, "-", color=COLORS["arm"], lw=5, solid_capstyle="round",
                   label="arm" if i == 0 else None)[0] for i, seg in enumerate(fr["segments"][0])]
    joints, = ax.plot([], [], [], "o", color="white", mec=COLORS["arm"], ms=5)
    trace, = ax.plot([], [], [], "-", color=COLORS["ee"], lw=2, label="ee trace")
    ee, = ax.plot([], [], [], "o", color=COLORS["ee"], ms=6)
    com, = ax.plot([], [], [], "P", color=COLORS["com"], ms=9, label="CM")
    clock = ax.set_title(" ", fontsize=12, family="monospace")
    ax.legend(loc="upper left", fontsize=8, framealpha=0.85)
    fig.tight_layout()
    T = float(s.t[-1])

    def update(k):
        for f in faces:
            f.remove()
        faces[:] = _box_faces(ax, fr["corners"][k], color=COLORS["base"], alpha=0.3, lw=0)
        edges.set_data_3d(*_box_edges(fr["corners"][k]).T)
        for line, seg in zip(arm, fr["segments"][k]):
            line.set_data_3d(*seg.T)
        joints.set_data_3d(*fr["joints"][k].T)
        trace.set_data_3d(*s.ee[: k + 1].T)
        ee.set_data_3d(*s.ee[k: k + 1].T)
        com.set_data_3d(*s.com[k: k + 1].T)
        clock.set_text(f"t = {s.t[k]:5.2f} s / {T:.2f} s")
        return [*faces, edges, *arm, joints, trace, ee, com, clock]
    return fig, update


def build_animation(plan, fps: int = scene.DEFAULT_FPS, obstacles=None, dpi: int = 80):
    """The figure and its ``FuncAnimation`` (one frame per sample at ``fps`` [1/s]), not yet saved.

    ``obstacles``: dicts ``{"type", "center", "radius" | "half_extents"}`` (default
    :func:`ffplan.planner.viz.scene.plan_obstacles`).
    """
    from matplotlib import animation as mpl_animation

    fps = scene.check_fps(fps)
    fr = _frames(plan, fps)
    obs = scene.plan_obstacles(plan) if obstacles is None else scene.obstacle_dicts(obstacles)
    fig, update = (_planar if fr["robot"].planar else _spatial)(plan, fr, obs, dpi)
    anim = mpl_animation.FuncAnimation(fig, update, frames=len(fr["samples"]), interval=1000.0 / fps,
                                       blit=False, repeat=True)
    return fig, anim


# matplotlib's player draws its buttons with Font Awesome from a CDN; these inline SVG icons
# (16 x 16 view box) replace it so that the page needs nothing from the network.
_ICONS = {
    "fa-play": '<polygon points="4,2 14,8 4,14"/>',
    "fa-play fa-flip-horizontal": '<polygon points="12,2 2,8 12,14"/>',
    "fa-pause": '<rect x="3" y="2" width="4" height="12"/><rect x="9" y="2" width="4" height="12"/>',
    "fa-step-forward": '<polygon points="3,2 11,8 3,14"/><rect x="11" y="2" width="2.5" height="12"/>',
    "fa-step-backward": '<polygon points="13,2 5,8 13,14"/><rect x="2.5" y="2" width="2.5" height="12"/>',
    "fa-fast-forward": '<polygon points="1,2 7,8 1,14"/><polygon points="7,2 13,8 7,14"/>'
                       '<rect x="13" y="2" width="2" height="12"/>',
    "fa-fast-backward": '<polygon points="15,2 9,8 15,14"/><polygon points="9,2 3,8 9,14"/>'
                        '<rect x="1" y="2" width="2" height="12"/>',
    "fa-minus": '<rect x="2" y="7" width="12" height="2.5"/>',
    "fa-plus": '<rect x="2" y="7" width="12" height="2.5"/><rect x="6.75" y="2" width="2.5" height="12"/>',
}


def offline_jshtml(body: str) -> str:
    """``to_jshtml`` output without its Font Awesome stylesheet link, the icons as inline SVG."""
    body = re.sub(r'<link rel="stylesheet"\s+href="https?://[^"]*font-awesome[^"]*">', "", body)

    def icon(m):
        shapes = _ICONS.get(m.group(1), '<circle cx="8" cy="8" r="5"/>')
        return (f'<svg width="14" height="14" viewBox="0 0 16 16" fill="currentColor" '
                f'aria-hidden="true">{shapes}</svg>')
    return re.sub(r'<i class="fa ([^"]*)"></i>', icon, body)


def html_page(body: str, title: str) -> str:
    """A complete HTML document around ``body`` (no external resources)."""
    return (f"<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{title}</title>\n"
            f"</head>\n<body style=\"font-family: sans-serif; margin: 12px\">\n{body}\n</body>\n</html>\n")


def animate_plan(plan, out, fps: int = scene.DEFAULT_FPS, obstacles=None, dpi: int = 80,
                 field: str = "output") -> Path:
    """Write the plan's animation to ``out`` (``.gif``, ``.mp4`` or ``.html``); returns the path.

    Raises:
        InvalidRequestError: unknown suffix, missing output folder, bad ``fps``, mp4 without
            ffmpeg (naming ``field`` for the output).
        PlanFileError: the plan has no trajectory.
    """
    import matplotlib
    from matplotlib import animation as mpl_animation

    p = check_output(out, field=field, suffixes=SUFFIXES)
    fps = scene.check_fps(fps)
    suffix = p.suffix.lower()
    if suffix == ".mp4" and not mpl_animation.writers.is_available("ffmpeg"):
        raise InvalidRequestError("writing .mp4 needs ffmpeg, which is not installed", field=field,
                                  value=str(p), allowed=".gif | .html",
                                  hint="install ffmpeg (e.g. apt-get install ffmpeg) or write a .gif or .html")
    fig, anim = build_animation(plan, fps=fps, obstacles=obstacles, dpi=dpi)
    try:
        if suffix == ".html":
            with matplotlib.rc_context({"animation.embed_limit": EMBED_LIMIT_MB}):
                body = anim.to_jshtml(fps=fps, embed_frames=True, default_mode="loop")
            write_output(p, html_page(offline_jshtml(body), _title(plan)), field=field)
        else:
            writer = (mpl_animation.PillowWriter(fps=fps) if suffix == ".gif"
                      else mpl_animation.FFMpegWriter(fps=fps))
            tmp = p.with_name(f".{p.stem}.{os.getpid()}.part{p.suffix}")   # renamed when complete
            try:
                anim.save(str(tmp), writer=writer, dpi=dpi)
                os.replace(tmp, p)
            finally:
                tmp.unlink(missing_ok=True)
    finally:
        _pyplot().close(fig)
    log.info("animation of %s written to %s", plan.problem, p)
    return p
