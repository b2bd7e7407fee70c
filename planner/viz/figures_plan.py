"""The plan figure (``ffplan plan --plot``): the arm over time, as the paper's Fig. 14, and its signals.

Panels:

* arm snapshots in W, coloured by time: the spacecraft box, the links and joints, the system CM,
  the end-effector trace, the start, the goal and the obstacles.  Planar plans: one x-y panel;
  spatial plans: an x-y and an x-z panel (projections of the same snapshots).
* joint angles [rad] with the position limits, joint rates [rad/s] with the rate limits, joint
  torques [N m] from the inverse dynamics (:func:`ffplan.planner.results.sampling.sample_plan`)
  with the torque limits when there are any, and the base attitude [rad].

Limits come from the plan's problem when it is a shipped one (or ``problem`` is given), else
from the URDF.  Numbers at numerical noise (``|x| < NOISE_ABS``) are shown as 0.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ffplan.planner.errors import FFPlanError
from ffplan.planner.model.robot import PROBLEMS_DIR, normalize_quaternion
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.results.replay import robot_for_plan
from ffplan.planner.results.sampling import sample_plan
from ffplan.planner.viz import scene

log = logging.getLogger(__name__)

NOISE_ABS = 1e-12        # |x| below this is numerical noise, shown as 0
N_SNAPSHOTS = 7          # arm drawings over the plan
DENSE_PER_INTERVAL = 10  # samples per knot interval for the curves


@dataclass
class Limits:
    """Joint limits drawn on the plan figure: ``lower``/``upper`` [rad], ``rate`` [rad/s],
    ``torque`` [N m] (None: none enforced), each shape (n,); ``source`` says where from."""

    lower: np.ndarray
    upper: np.ndarray
    rate: np.ndarray
    torque: np.ndarray | None
    source: str


def noise_to_zero(x: float | None) -> float | None:
    """``x`` with numerical noise (|x| < :data:`NOISE_ABS`) replaced by 0."""
    if x is None:
        return None
    return 0.0 if abs(x) < NOISE_ABS else float(x)


def fmt_value(x, spec: str = ".3g") -> str:
    """``x`` formatted, noise shown as 0, None as "-"."""
    x = noise_to_zero(x if isinstance(x, (int, float)) and np.isfinite(x) else None)
    return "-" if x is None else format(x, spec)


def plan_limits(plan, robot, problem=None) -> Limits:
    """The limits to draw (see the module docstring)."""
    pr = None
    if problem is not None:
        pr = load_problem(problem)
    elif (PROBLEMS_DIR / f"{plan.problem}.toml").is_file():
        try:
            pr = load_problem(plan.problem)
        except FFPlanError as exc:
            log.info("limits from the URDF: shipped problem %s does not load (%s)", plan.problem, exc)
    if pr is not None and pr.robot_model().n == robot.n:
        L = pr.limits
        return Limits(np.asarray(L.lower, float), np.asarray(L.upper, float), np.asarray(L.rate, float),
                      None if L.torque is None else np.asarray(L.torque, float), f"problem {pr.name}")
    return Limits(robot.lower.copy(), robot.upper.copy(), np.asarray(robot.velocity_limit, float),
                  None, "URDF")


def _turn(o, a, b) -> float:
    """z of (a - o) x (b - o): > 0 for a left turn."""
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _hull(p: np.ndarray) -> np.ndarray:
    """Convex hull of 2-D points, closed (monotone chain). Shape (H+1, 2)."""
    pts = sorted(map(tuple, np.round(p, 12)))
    if len(pts) < 3:
        return np.array(pts + pts[:1])

    def half(seq):
        out = []
        for q in seq:
            while len(out) >= 2 and _turn(out[-2], out[-1], q) <= 0:
                out.pop()
            out.append(q)
        return out
    lo, hi = half(pts), half(pts[::-1])
    h = np.array(lo[:-1] + hi[:-1])
    return np.vstack([h, h[:1]])


def _obstacle_patch(o: dict, axes: tuple[int, int], first: bool):
    from matplotlib.patches import Circle, Polygon, Rectangle
    c = np.asarray(o["center"], float)
    c = np.append(c, 0.0) if len(c) == 2 else c
    kw = dict(fc="tab:red", ec="darkred", alpha=0.3, zorder=1, label="obstacle" if first else None)
    if o["type"] == "sphere":
        return Circle((c[axes[0]], c[axes[1]]), float(o["radius"]), **kw)
    if o["type"] == "capsule":
        return Polygon(scene.capsule_outline(o, axes), closed=True, **kw)
    h = np.asarray(o["half_extents"], float)
    h = np.append(h, 0.0) if len(h) == 2 else h
    return Rectangle((c[axes[0]] - h[axes[0]], c[axes[1]] - h[axes[1]]), 2 * h[axes[0]], 2 * h[axes[1]], **kw)


def _snapshots(ax, robot, plan, S, dense, axes, obstacles, cmap, norm) -> None:
    """Arm and spacecraft at the snapshot samples ``S``, projected on W's ``axes`` (e.g. (0, 2) = x-z)."""
    box = scene.base_box(robot)
    segs = scene.link_segments(robot)
    i, j = axes
    names = "xyz"
    for k, o in enumerate(obstacles):
        ax.add_patch(_obstacle_patch(o, axes, k == 0))
    for k in range(len(S.t)):
        col = cmap(norm(S.t[k]))
        hull = _hull(scene.base_corners(robot, box, S.base[k])[:, [i, j]])
        ax.fill(hull[:, 0], hull[:, 1], fc=col, ec=col, alpha=0.08, lw=0, zorder=2)
        ax.plot(hull[:, 0], hull[:, 1], "-", color=col, lw=1.0, alpha=0.9, zorder=2,
                label="spacecraft" if k == 0 else None)
        for s, (a, b) in enumerate(scene.world_segments(robot, S.base[k], S.q[k], segs)):
            ax.plot([a[i], b[i]], [a[j], b[j]], "-", color=col, lw=2.2, zorder=3,
                    label="arm" if k == 0 and s == 0 else None)
        jo = scene.joint_origins(robot, S.base[k], S.q[k])
        ax.plot(jo[:, i], jo[:, j], "o", color=col, ms=3.5, mec="k", mew=0.4, zorder=4)
        ax.plot(S.com[k, i], S.com[k, j], "+", color="k", ms=7, zorder=5,
                label="system CM" if k == 0 else None)
    ee = np.asarray(dense.ee, float)
    ee3 = np.column_stack([ee, np.zeros(len(ee))]) if ee.shape[1] == 2 else ee
    ax.plot(ee3[:, i], ee3[:, j], "-", color="tab:orange", lw=1.4, zorder=4, label="end-effector trace")
    ax.plot(ee3[0, i], ee3[0, j], "s", color="tab:green", ms=7, mec="k", zorder=6, label="start")
    goal = plan.goal.get("ee_position") if isinstance(plan.goal, dict) else None
    if goal is not None:
        g = np.asarray(goal, float)
        g = np.append(g, 0.0) if len(g) == 2 else g
        ax.plot(g[i], g[j], "*", color="red", ms=15, mec="k", zorder=7, label="goal")
    ax.set_xlabel(f"{names[i]} in W [m]")
    ax.set_ylabel(f"{names[j]} in W [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"arm over time, {names[i]}-{names[j]} plane [m] ({len(S.t)} snapshots)")
    ax.legend(fontsize=7, loc="best", framealpha=0.85)


def _limit_lines(ax, lo, hi, colors, label: str) -> None:
    """Dashed lines at each joint's finite limits in its colour (black once when all joints share
    them); one legend entry."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if len(lo) and np.all(lo == lo[0]) and np.all(hi == hi[0]):
        lo, hi, colors = lo[:1], hi[:1], ["k"]
    first = True
    for k, c in enumerate(colors):
        for v in (lo[k], hi[k]):
            if np.isfinite(v):
                ax.axhline(v, color=c, ls="--", lw=0.9, alpha=0.8, label=label if first else None)
                first = False


def _signals(ax_q, ax_qd, ax_tau, ax_att, plan, dense, limits: Limits) -> None:
    """Joint angles, rates, torques and base attitude against time, with the limits."""
    t = dense.t
    colors = [f"C{k}" for k in range(len(plan.joint_names))]
    for k, name in enumerate(plan.joint_names):
        ax_q.plot(t, dense.q[:, k], color=colors[k], label=name)
        ax_q.plot(plan.t, np.asarray(plan.q)[:, k], ".", color=colors[k], ms=4)
        ax_qd.plot(t, dense.qd[:, k], color=colors[k], label=name)
        ax_tau.plot(t, dense.tau[:, k], color=colors[k], label=name)
    _limit_lines(ax_q, limits.lower, limits.upper, colors, f"position limits ({limits.source})")
    _limit_lines(ax_qd, -limits.rate, limits.rate, colors, f"rate limits ({limits.source})")
    if limits.torque is not None:
        _limit_lines(ax_tau, -limits.torque, limits.torque, colors, f"torque limits ({limits.source})")
    base = np.asarray(dense.base, float)
    if base.shape[1] == 3:
        ax_att.plot(t, [noise_to_zero(x) for x in base[:, 2]], color="k", label="θ")
        ax_att.set_title("base attitude θ [rad]")
    else:
        q0 = normalize_quaternion(base[0, 3:7])
        ang = [2 * np.arccos(min(1.0, abs(float(np.dot(q0, normalize_quaternion(qk)))))) for qk in base[:, 3:7]]
        ax_att.plot(t, [noise_to_zero(a) for a in ang], color="k", label="rotation from the start")
        ax_att.set_title("base rotation from the start [rad]")
    goal_att = plan.goal.get("base_attitude") if isinstance(plan.goal, dict) else None
    if isinstance(goal_att, (int, float)) and base.shape[1] == 3:
        ax_att.axhline(goal_att, color="red", ls=":", label="goal attitude")
    for ax, title, unit in ((ax_q, "joint angles [rad] (dots: knots)", "angle [rad]"),
                            (ax_qd, "joint rates [rad/s]", "rate [rad/s]"),
                            (ax_tau, "joint torques [N m] (inverse dynamics of the interpolant)", "torque [N m]"),
                            (ax_att, None, "attitude [rad]")):
        if title:
            ax.set_title(title)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(unit)
        ax.legend(fontsize=7, loc="best", ncol=2, framealpha=0.85)
    ax_att.ticklabel_format(axis="y", useOffset=False)


def plot_plan(plan, path, title: str | None = None, problem=None, n_snapshots: int = N_SNAPSHOTS):
    """Write the figure of a plan (:func:`plan_figure`) to ``path`` (PNG) and return ``path``."""
    import matplotlib.pyplot as plt
    fig = plan_figure(plan, title, problem, n_snapshots)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return path


def plan_figure(plan, title: str | None = None, problem=None, n_snapshots: int = N_SNAPSHOTS):
    """The matplotlib Figure of a plan (see the module docstring).

    Args:
        plan: a :class:`ffplan.planner.results.plan.Plan` with a trajectory (at least 2 knots).
        title: the figure title (default: problem, status, mode, ee error, attitude change).
        problem: where to take the limits and obstacles from (name, path or Problem); default:
            the shipped problem the plan names, else the URDF and no obstacles.
        n_snapshots: arm drawings in the snapshot panel(s).
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    robot = robot_for_plan(plan)
    tk = np.asarray(plan.t, float)
    dense = sample_plan(plan, np.linspace(tk[0], tk[-1], DENSE_PER_INTERVAL * (len(tk) - 1) + 1))
    snaps = sample_plan(plan, np.linspace(tk[0], tk[-1], max(int(n_snapshots), 2)))
    limits = plan_limits(plan, robot, problem)
    obstacles = scene.plan_obstacles(plan, problem)
    spatial = np.asarray(plan.ee).shape[1] == 3
    fig = plt.figure(figsize=(12, 13.5), layout="constrained")
    gs = fig.add_gridspec(3, 2, height_ratios=[1.25, 1, 1])
    cmap, norm = plt.get_cmap("viridis"), Normalize(vmin=tk[0], vmax=tk[-1])
    top = [fig.add_subplot(gs[0, 0]), fig.add_subplot(gs[0, 1])] if spatial else [fig.add_subplot(gs[0, :])]
    for ax, axes in zip(top, [(0, 1), (0, 2)]):
        _snapshots(ax, robot, plan, snaps, dense, axes, obstacles, cmap, norm)
    cb = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=top, shrink=0.85, pad=0.02)
    cb.set_label("t [s] (snapshot colour)")
    axs = [fig.add_subplot(gs[1, 0]), fig.add_subplot(gs[1, 1]), fig.add_subplot(gs[2, 0]),
           fig.add_subplot(gs[2, 1])]
    _signals(*axs, plan, dense, limits)
    m = plan.metrics or {}
    fig.suptitle(title or f"{plan.problem}: {plan.status} ({plan.mode}, T = {fmt_value(tk[-1] - tk[0])} s); "
                 f"ee error {fmt_value(m.get('ee_error_m'), '.2g')} m, attitude change "
                 f"{fmt_value(m.get('base_attitude_change_rad'))} rad", fontsize=12)
    return fig
