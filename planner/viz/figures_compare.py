"""Figure of ``ffplan compare`` (matplotlib, Agg backend; imported lazily by the command).

Kept apart from :mod:`ffplan.planner.viz.figures` (shared, rewritten by its owner) so
that the two cannot overwrite each other.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin


def plot_compare(result, path, instants: int = 5, title: str | None = None):
    """Figure of :func:`ffplan.planner.baselines.compare.compare`: the paths in the workspace and their jet wrenches.

    Top row, one panel per path (arbitrary, EDM, OCP): the arm drawn at
    ``instants`` evenly spaced times (light to dark) with the base held at its
    start pose, the end-effector trace, start I (square) and goal F (star);
    planar robots in the x-y plane of W, spatial robots in 3-D.  Bottom row:
    the jet wrench in the base frame over time (forces [N] solid, torques
    [N m] dashed), on a common scale (unless one path's peak is more than 5x
    another's: then each on its own, said in the title), with each path's fuel.

    Args:
        result: a :class:`ffplan.planner.baselines.compare.CompareResult`.
        path: output file (PNG).
        instants: arm drawings per path.

    Returns:
        the path written.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    task = result.task
    robot = task.robot
    rows = result.rows
    planar = robot.planar
    fig = plt.figure(figsize=(4.6 * len(rows), 8.6))
    names = ["fx", "fy", "tz"] if planar else ["fx", "fy", "fz", "tx", "ty", "tz"]
    nlin = 2 if planar else 3
    peaks = [float(np.max(np.abs(r.wrench))) for r in rows if r.ok and r.wrench is not None] or [1.0]
    wmax = max(peaks)
    common = wmax <= 5 * min(peaks)       # one scale unless a path's peak dwarfs the others

    def chain(q):
        qf = robot.qfull(task.base0, q)
        pin.forwardKinematics(robot.model, robot.data, qf)
        pin.updateFramePlacements(robot.model, robot.data)
        pts = [robot.data.oMi[j].translation.copy() for j in range(2, robot.model.njoints)]
        pts.append(robot.data.oMf[robot.ee_id].translation.copy())
        return np.array(pts)

    R0 = robot.base_rotation(task.base0)
    p0 = np.zeros(3)
    p0[: 2 if planar else 3] = task.base0[: 2 if planar else 3]
    base_sq = np.array([[-.5, -.5, 0], [.5, -.5, 0], [.5, .5, 0], [-.5, .5, 0], [-.5, -.5, 0]]) @ R0.T + p0
    titles = {"arbitrary": "arbitrary (straight joint line)", "edm": "EDM minimum disturbance",
              "ocp": "OCP (ffplan)"}
    for k, r in enumerate(rows):
        ax = fig.add_subplot(2, len(rows), k + 1, **({} if planar else {"projection": "3d"}))
        ttl = titles.get(r.name, r.name)
        if not r.ok:
            ax.set_title(f"{ttl}: {r.status}", fontsize=9)
            if planar:
                ax.text(0.5, 0.5, (r.message or r.status)[:60], ha="center", va="center", fontsize=8,
                        transform=ax.transAxes)
            continue
        q = np.asarray(r.plan.q)
        ee = np.asarray(r.plan.ee)
        for j, i in enumerate(np.linspace(0, len(q) - 1, instants).round().astype(int)):
            P = np.vstack([p0, chain(q[i])])          # base centre -> mount -> joints -> end effector
            shade = str(0.75 - 0.65 * j / max(1, instants - 1))
            if planar:
                ax.plot(P[:, 0], P[:, 1], "-o", color=shade, lw=2, ms=3)
            else:
                ax.plot(P[:, 0], P[:, 1], P[:, 2], "-o", color=shade, lw=2, ms=3)
        F = np.asarray(task.goal, dtype=float)
        if planar:
            ax.plot(base_sq[:, 0], base_sq[:, 1], "k-", lw=1)
            ax.plot(ee[:, 0], ee[:, 1], "C0-", lw=1.5, label="end effector")
            ax.plot(ee[0, 0], ee[0, 1], "ks", ms=7, label="I")
            ax.plot(F[0], F[1], "r*", ms=13, label="F")
            ax.set_aspect("equal", adjustable="datalim")
        else:
            ax.plot(ee[:, 0], ee[:, 1], ee[:, 2], "C0-", lw=1.5, label="end effector")
            ax.plot([ee[0, 0]], [ee[0, 1]], [ee[0, 2]], "ks", ms=6, label="I")
            ax.plot([F[0]], [F[1]], [F[2]], "r*", ms=12, label="F")
            ax.set_zlabel("z [m]")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(f"{ttl}\nfree-floating Δθ would be {r.ff_attitude_change_rad:.2g} rad", fontsize=9)
        if k == 0:
            ax.legend(fontsize=7, loc="best")

        bx = fig.add_subplot(2, len(rows), len(rows) + k + 1)
        W = np.asarray(r.wrench)
        for c in range(W.shape[1]):
            bx.plot(r.wrench_t, W[:, c], "-" if c < nlin else "--", lw=1.2, label=names[c])
        if common:
            bx.set_ylim(-1.05 * wmax, 1.05 * wmax)
        bx.set_xlabel("t [s]")
        bx.set_ylabel("jet wrench, base frame [N, N m]")
        bx.set_title(f"fuel {r.fuel:.3g} = linear {r.fuel_linear:.3g} + angular {r.fuel_angular:.3g}"
                     + ("" if common else "  (own scale)"), fontsize=9)
        bx.grid(alpha=0.3)
        bx.legend(fontsize=7, ncol=2)
    rt = result.ratios()
    lb = result.lower_bound
    sub = f"EDM / arbitrary = {rt['edm_over_arbitrary']:.3f} (paper 0.273)"
    if lb is not None:
        sub += f";  linear-fuel lower bound {lb.value:.3g} N s"
    fig.suptitle(title or f"{result.problem}: jets hold the base, T = {result.T:g} s — {sub}", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_study(study: dict, path, title: str | None = None):
    """Figure of :func:`ffplan.planner.baselines.study.run_study`: the paired distributions.

    Left: each goal's arbitrary, EDM and OCP fuel [N s] joined by a line (log scale; a missing
    path, failed or flagged for the limits, leaves a gap; dotted: arbitrary to OCP where the EDM
    path is missing).  Middle: EDM / arbitrary and OCP / EDM
    per goal (log scale) with their medians and quartiles and the paper's 0.273.  Right: each
    goal's ratios against its radius from the system CM.

    Args:
        study: the study dict.
        path: output file (PNG).

    Returns:
        the path written.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = study["rows"]
    names = ("arbitrary", "edm", "ocp")
    fig, axs = plt.subplots(1, 3, figsize=(15, 4.8))
    ax = axs[0]
    for r in rows:
        y = [r["fuel"][k] if r["fuel"][k] is not None else np.nan for k in names]
        ax.plot(range(3), y, "-o", color="0.6", lw=0.8, ms=3)
        if np.isnan(y[1]) and not (np.isnan(y[0]) or np.isnan(y[2])):
            ax.plot([0, 2], [y[0], y[2]], ":", color="0.75", lw=0.8)
    for i, k in enumerate(names):
        q = study["summary"]["fuel"][k]
        if q["median"] is not None:
            ax.plot([i - 0.2, i + 0.2], [q["median"]] * 2, "r-", lw=2.5)
    ax.set_xticks(range(3), [f"{k}\n{study['summary']['exists'][k]:.0%} exist" for k in names])
    ax.set_yscale("log")
    ax.set_ylabel("fuel [N s]")
    ax.set_title("fuel per goal (paired; red: median)", fontsize=9)
    bx = axs[1]
    ratios = ("edm_over_arbitrary", "ocp_over_edm", "ocp_over_bound")
    rng = np.random.default_rng(0)
    for i, k in enumerate(ratios):
        v = np.array([r["ratios"][k] for r in rows if r["ratios"][k] is not None], dtype=float)
        if v.size:
            bx.plot(i + rng.uniform(-0.12, 0.12, v.size), v, "o", ms=3.5, alpha=0.7)
            q = study["summary"][k]
            bx.errorbar([i + 0.25], [q["median"]], yerr=[[q["median"] - q["q1"]], [q["q3"] - q["median"]]],
                        fmt="rs", capsize=4)
    bx.axhline(0.160 / 0.587, color="k", ls=":", lw=1, label="paper EDM / arbitrary 0.273")
    bx.axhline(1.0, color="0.5", lw=0.8)
    bx.set_xticks(range(3), [f"{k}\nn = {study['summary'][k]['n']}" for k in ratios], fontsize=8)
    bx.set_yscale("log")
    bx.legend(fontsize=7)
    bx.set_title("ratios per goal (red: median and quartiles)", fontsize=9)
    cx = axs[2]
    drawn = False
    for k, m in zip(ratios, "o^s"):
        pts = [(r["radius_m"], r["ratios"][k]) for r in rows if r["ratios"][k] is not None]
        if pts:
            cx.plot(*np.array(pts).T, m, ms=4, label=k)
            drawn = True
    cx.set_yscale("log")
    cx.set_xlabel("goal radius from the system CM [m]")
    if drawn:
        cx.legend(fontsize=7)
    cx.set_title("ratios against the goal's radius", fontsize=9)
    fig.suptitle(title or f"{study['problem']}: {study['goals']} goals (seed {study['seed']}), T = {study['T_s']:g} s, "
                 f"lever arm {study['lever_arm_m']:g} m", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
