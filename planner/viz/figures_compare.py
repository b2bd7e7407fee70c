"""Figure of ``ffplan compare`` (matplotlib, Agg backend; imported lazily by the command).

Kept apart from :mod:`ffplan.planner.viz.figures` (shared, rewritten by its owner) so
that the two cannot overwrite each other.
"""
from __future__ import annotations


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
    import numpy as np
    import pinocchio as pin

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
