"""Figures (matplotlib, Agg backend; imported lazily by the commands that plot).

This module is shared: each section below belongs to the helper who wrote
it; add new functions in their own clearly separated section.

* Plan execution: :func:`plot_execution` (execution helper).
* Plans (``ffplan plan --plot``): :func:`ffplan.planner.viz.figures_plan.plot_plan`.
* Analysis (Secs. IV-VI, ``ffplan analyze``): :func:`fig_edm` (Figs. 6 / 8),
  :func:`fig_workspace` (Figs. 4-5), :func:`fig_piw` (Fig. 12),
  :func:`fig_singularity` (sigma_min(J*) with dynamic vs fixed-base singular
  sets); each computes through the algorithm modules, saves a PNG and returns
  a dict of the numbers it drew (for ``--json``).
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ffplan.planner.analysis import edm, jacobians, singularity as sg, workspace as wsm
from ffplan.planner.analysis import piw as piw_mod
from ffplan.planner.analysis.piw import analyze_workspace
from ffplan.planner.analysis.vm import VirtualManipulator, rodrigues
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import Robot

log = logging.getLogger(__name__)


# =============================================================================================
# Plan execution (ffplan.planner.sim.execute / ffplan simulate) — section owned by the execution helper
# =============================================================================================
def plot_execution(results, plan, path, title: str | None = None, labels=None, shells=None,
                   center=None):
    """Figure of one or more closed-loop runs of a plan (:class:`ffplan.planner.sim.execute.ExecutionResult`).

    Panels: (a) end-effector path in W — the plan (dashed), each run, the
    goal / regulated target, start and end points; (b) end-effector distance
    to the plan at the same time and to the goal [m] (log scale); (c) base
    attitude [rad] of each run and of the plan; (d) joint torques [N m] of the
    first run with the plan's inverse-dynamics torques (dashed) — or the jet
    wrench when the first run used jets.

    Args:
        results: an ExecutionResult or a list of them (same plan).
        plan: the :class:`ffplan.planner.results.plan.Plan` they executed.
        path: output file (PNG).
        labels: legend names (default: the controller names).
        shells: optional radius intervals [(R_lo, R_hi), ...] [m] about ``center``
            (e.g. the PDW of :func:`ffplan.planner.analysis.piw.analyze_workspace`), drawn
            as shaded annuli in panel (a).
        center: the shells' centre in W (e.g. the system CM), shape (2|3,).

    Returns:
        the path written.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = results if isinstance(results, (list, tuple)) else [results]
    labels = labels or [r.controller + (f" ({100 * r.model_error:g} % model error)" if r.model_error else "")
                        for r in runs]
    fig, ax = plt.subplots(2, 2, figsize=(11, 8.5))
    a, b, c, d = ax.ravel()
    pe = np.asarray(plan.ee)
    if shells and center is not None:
        from matplotlib.patches import Wedge
        for k, (r_lo, r_hi) in enumerate(shells):
            a.add_patch(Wedge((float(center[0]), float(center[1])), float(r_hi), 0, 360,
                              width=float(r_hi - r_lo), color="0.85", zorder=0,
                              label="PDW shells" if k == 0 else None))
        a.plot(float(center[0]), float(center[1]), "k+", ms=8, label="system CM")
    a.plot(pe[:, 0], pe[:, 1], "k--", lw=1.2, label="plan")
    goal = plan.goal.get("ee_position") if isinstance(plan.goal, dict) else None
    for r, lab in zip(runs, labels):
        (line,) = a.plot(r.ee[:, 0], r.ee[:, 1], lw=1.6, label=lab)
        a.plot(r.ee[-1, 0], r.ee[-1, 1], "o", color=line.get_color(), ms=7)
        if r.target is not None:
            a.plot(*r.target[:2], "x", color=line.get_color(), ms=10, mew=2)
    a.plot(pe[0, 0], pe[0, 1], "ks", ms=6, label="start")
    if goal is not None and len(goal) >= 2:
        a.plot(goal[0], goal[1], "k*", ms=14, label="goal")
    a.set_xlabel("x [m]")
    a.set_ylabel("y [m]")
    a.set_aspect("equal", adjustable="datalim")
    a.set_title("(a) end-effector path in W [m] (• end of run)")
    a.legend(fontsize=8, loc="best")

    for r, lab in zip(runs, labels):
        line = None
        if r.target is None:          # a tracker: distance to the plan at the same time
            err_plan = np.linalg.norm(r.ee - r.ee_ref, axis=1)
            (line,) = b.semilogy(r.t, np.maximum(err_plan, 1e-12), lw=1.4, label=f"{lab}: vs plan")
        if goal is not None or r.target is not None:
            g = np.asarray(r.target if r.target is not None else goal, dtype=float)[: r.ee.shape[1]]
            eg = np.linalg.norm(r.ee - g, axis=1)
            kw = {"color": line.get_color()} if line is not None else {}
            b.semilogy(r.t, np.maximum(eg, 1e-12), ":" if line is not None else "-", lw=1.4,
                       label=f"{lab}: vs goal", **kw)
    b.axvline(float(plan.t[-1] - plan.t[0]), color="0.6", lw=0.8)
    b.set_xlabel("t [s]")
    b.set_ylabel("end-effector error [m]")
    b.set_title("(b) end-effector error [m] (grey line: end of plan)")
    b.legend(fontsize=7)

    planar = np.asarray(plan.base).shape[1] == 3
    if planar:
        c.plot(np.asarray(plan.t) - plan.t[0], np.asarray(plan.base)[:, 2], "k--", lw=1.2, label="plan")
        for r, lab in zip(runs, labels):
            c.plot(r.t, r.base[:, 2], lw=1.4, label=lab)
        c.set_ylabel("base attitude θ [rad]")
    else:
        for r, lab in zip(runs, labels):
            qa = r.base[:, 3:7]
            qr = r.base_ref[:, 3:7]
            ang = 2 * np.arccos(np.clip(np.abs(np.sum(qa * qr, axis=1)), 0, 1))
            c.semilogy(r.t, np.maximum(ang, 1e-12), lw=1.4, label=lab)
        c.set_ylabel("base attitude error vs plan [rad]")
    c.set_xlabel("t [s]")
    c.set_title("(c) spacecraft attitude [rad]")
    c.legend(fontsize=8)

    r0 = runs[0]
    if np.any(r0.wrench != 0):
        names = ["fx", "fy", "tz"] if planar else ["fx", "fy", "fz", "tx", "ty", "tz"]
        for k in range(r0.wrench.shape[1]):
            d.plot(r0.t, r0.wrench[:, k], lw=1.2, label=names[k])
        d.set_ylabel("jet wrench (base frame) [N, N m]")
        d.set_title(f"(d) jet wrench [N, N m]: {labels[0]}", fontsize=10)
    else:
        for k in range(r0.tau.shape[1]):
            (line,) = d.plot(r0.t, r0.tau[:, k], lw=1.2, label=f"τ{k + 1}")
            d.plot(r0.t, r0.tau_ref[:, k], "--", color=line.get_color(), lw=0.9)
        d.set_ylabel("joint torque [N m]")
        d.set_title(f"(d) joint torques [N m]: {labels[0]}\n(dashed: the plan's inverse dynamics)", fontsize=10)
    d.set_xlabel("t [s]")
    d.legend(fontsize=8, ncol=2)
    fig.suptitle(title or f"{plan.problem}: closed-loop execution")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

# =============================================================================================
# Analysis figures (ffplan analyze: EDM, workspaces, PIW/PDW, singularities) — analysis helper
# =============================================================================================
QUALITY = {   # grid sizes: "fast" for tests, "fine" for the README figures
    "fast": {"n_grid": 41, "edm_grid": 41, "edm_seeds": 8, "resolution": 0.05,
             "n_samples": 60_000, "n_attitudes": 36, "sing_samples": 600, "sing_refine": 24,
             "surface": 11},
    "fine": {"n_grid": 161, "edm_grid": 121, "edm_seeds": 16, "resolution": 0.02,
             "n_samples": 600_000, "n_attitudes": 120, "sing_samples": 4000, "sing_refine": 200,
             "surface": 25},
}


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _quality(quality: str) -> dict:
    if quality not in QUALITY:
        raise InvalidRequestError(f"unknown figure quality {quality!r}", field="quality",
                                  value=quality, allowed=" | ".join(QUALITY))
    return QUALITY[quality]


def _save(fig, out) -> str:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130, bbox_inches="tight")
    _plt().close(fig)
    return str(out)


SURFACE_TILT_DEG = (25.0, 35.0)   # (elevation, azimuth) offsets from the face-on view [deg]


def surface_view(points: np.ndarray, tilt=SURFACE_TILT_DEG) -> tuple[float, float]:
    """Camera angles ``(elev, azim)`` [deg] of matplotlib's 3-D axes that look at a surface
    nearly face-on: along its mean normal (the least principal axis of ``points``, shape (P, 3)),
    from the side of positive z, turned by ``tilt`` so its relief and all three axes stay
    readable (about 40 degrees off the normal; edge-on would be 90)."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    normal = np.linalg.svd(p - p.mean(axis=0), full_matrices=False)[2][-1]
    if normal[2] < 0:
        normal = -normal
    elev = float(np.degrees(np.arcsin(np.clip(normal[2], -1.0, 1.0))))
    azim = float(np.degrees(np.arctan2(normal[1], normal[0])))
    return float(np.clip(elev + tilt[0], -89.0, 89.0)), azim + tilt[1]


def camera_direction(elev: float, azim: float) -> np.ndarray:
    """Unit vector from the scene centre towards matplotlib's camera at ``(elev, azim)`` [deg]."""
    e, a = np.radians(elev), np.radians(azim)
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def _robot_drawing(ax, robot: Robot, base0, q0, label=True):
    """Spacecraft outline (its CM and the arm mount), the real chain and the CM, in W (planar)."""
    vm = VirtualManipulator.from_robot(robot, base0=base0, q0=q0)
    b = np.asarray(base0, dtype=float)
    Rb = robot.base_rotation(b)[:2, :2]
    # chain: base origin, joint origins, end effector (real robot, base at base0)
    pts = [b[:2].copy()]
    rot = robot.base_rotation(b)
    p = np.array([b[0], b[1], 0.0])
    for i in range(robot.n):
        p = p + rot @ vm.joint_trans[i]
        pts.append(p[:2].copy())
        rot = rot @ vm.placement_rot[i] @ rodrigues(vm.joint_axis[i], q0[i])[0]
    pts.append(robot.ee_position(b, q0))
    pts = np.array(pts)
    half = 0.5 * max(np.linalg.norm(vm.joint_trans[0][:2]), 0.2)
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1], [-1, -1]]) * half
    box = corners @ Rb.T + b[:2]
    ax.fill(box[:, 0], box[:, 1], color="0.55", alpha=0.6, lw=1, ec="0.2",
            label="spacecraft" if label else None)
    ax.plot(pts[:, 0], pts[:, 1], "-o", color="k", lw=2.5, ms=4, label="arm at start" if label else None)
    vmp = vm.link_points(b[2], q0)
    ax.plot(vmp[:, 0], vmp[:, 1], "--", color="tab:purple", lw=1.5,
            label="Virtual Manipulator" if label else None)
    ax.plot(*vm.vg[:2], marker="*", ms=14, color="gold", mec="k", ls="none",
            label="system CM (VG)" if label else None)
    return vm


# ==== Fig. 6 / 8: Enhanced Disturbance Map ==================================================
def fig_edm(robot: Robot, out, quality: str = "fine", q0=None) -> dict:
    """planar2: minimum-disturbance lines over sigma_max(z2); planar3: the surface through q0."""
    Qy = _quality(quality)
    plt = _plt()
    if robot.planar and robot.n == 2:
        G = edm.edm_grid(robot, n_grid=Qy["edm_grid"])
        lines = edm.edm_lines(robot, n_seeds=Qy["edm_seeds"], step=0.03)
        from matplotlib.collections import LineCollection
        from matplotlib.colors import Normalize
        fig, ax = plt.subplots(figsize=(7.2, 6))
        norm = Normalize(vmin=float(G.sigma.min()), vmax=float(G.sigma.max()))
        ax.imshow(G.sigma.T, origin="lower", extent=(G.q1[0], G.q1[-1], G.q2[0], G.q2[-1]),
                  cmap="Greys", norm=norm, alpha=0.35, aspect="auto")
        segs, cols = [], []
        for ln in lines:
            segs += [ln.q[k:k + 2] for k in range(len(ln.q) - 1)]
            cols += list(0.5 * (ln.sigma[:-1] + ln.sigma[1:]))
        lc = LineCollection(segs, cmap="viridis", norm=norm, linewidths=1.8)
        lc.set_array(np.array(cols))
        ax.add_collection(lc)
        cb = fig.colorbar(lc, ax=ax)
        cb.set_label(r"max disturbance $\sigma_{max}(z_2)$ [rad/rad] (motion across a line)")
        ax.set_xlim(G.q1[0], G.q1[-1])
        ax.set_ylim(G.q2[0], G.q2[-1])
        ax.set_xlabel(r"$q_1$ [rad]")
        ax.set_ylabel(r"$q_2$ [rad]")
        ax.set_title(f"{robot.name}: Enhanced Disturbance Map over $q_1, q_2$ [rad] (Sec. V-A, Fig. 6)\n"
                     "lines: joint motions that leave the spacecraft attitude unchanged")
        _save(fig, out)
        return {"figure": "edm", "robot": robot.name, "lines": len(lines),
                "sigma_max_range": [float(G.sigma.min()), float(G.sigma.max())],
                "grid": list(G.sigma.shape)}
    if robot.planar and robot.n == 3:
        q0 = np.array([0.3, 0.8, -0.6]) if q0 is None else np.asarray(q0, dtype=float)
        k = Qy["surface"]
        S = edm.min_disturbance_surface(robot, q0, half_spine=1.5, half_rib=1.5, n_spine=k, n_rib=k)
        from matplotlib import cm
        from matplotlib.colors import Normalize
        norm = Normalize(vmin=float(S.sigma.min()), vmax=float(S.sigma.max()))
        fig = plt.figure(figsize=(8, 6.5))
        ax = fig.add_subplot(projection="3d")
        ax.plot_surface(S.q[..., 0], S.q[..., 1], S.q[..., 2], facecolors=cm.viridis(norm(S.sigma)),
                        rstride=1, cstride=1, linewidth=0.3, edgecolor="k", alpha=0.7, shade=False)
        c = k // 2
        ax.plot(S.q[:, c, 0], S.q[:, c, 1], S.q[:, c, 2], color="r", lw=2.5, label="spine")
        ax.scatter(*q0, color="r", s=40, label=r"$q_0$")
        sm = cm.ScalarMappable(norm=norm, cmap="viridis")
        cb = fig.colorbar(sm, ax=ax, shrink=0.7, pad=0.1)
        cb.set_label(r"max disturbance $\sigma_{max}(z_2)$ [rad/rad]")
        ax.set_xlabel(r"$q_1$ [rad]")
        ax.set_ylabel(r"$q_2$ [rad]")
        ax.set_zlabel(r"$q_3$ [rad]")
        pts = S.q.reshape(-1, 3)
        ax.set_box_aspect(np.maximum(np.ptp(pts[np.all(np.isfinite(pts), axis=1)], axis=0), 1e-3))
        elev, azim = surface_view(pts)
        ax.view_init(elev=elev, azim=azim)          # near face-on: the surface is not seen edge-on
        from matplotlib.ticker import MaxNLocator
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
            axis.set_major_locator(MaxNLocator(4))
        ax.legend(loc="lower left")
        ax.set_title(f"{robot.name}: minimum-disturbance surface through $q_0$ [rad] (Sec. V-B, Fig. 8)\n"
                     "each point reached from $q_0$ along spine then rib with zero attitude change")
        _save(fig, out)
        return {"figure": "edm", "robot": robot.name, "q0": q0.tolist(), "view_elev_azim_deg": [elev, azim],
                "mesh": [k, k], "valid_points": int(S.valid.sum()),
                "sigma_max_range": [float(S.sigma.min()), float(S.sigma.max())]}
    raise InvalidRequestError("the EDM figure needs a planar robot with 2 or 3 joints",
                              field="robot", value=robot.name, allowed="planar2, planar3")


# ==== Figs. 4-5: workspaces ===================================================================
def fig_workspace(robot: Robot, out, quality: str = "fine", q0=None) -> dict:
    """Planar: fixed, constrained-attitude and free workspaces in W; spatial: radial shells."""
    Qy = _quality(quality)
    plt = _plt()
    if robot.planar:
        w = wsm.planar_workspaces(robot, q0=q0, resolution=Qy["resolution"],
                                  n_samples=Qy["n_samples"], n_attitudes=Qy["n_attitudes"])
        d = w.to_dict()
        from matplotlib.colors import ListedColormap
        from matplotlib.patches import Patch
        code = np.zeros(w.fixed.occupied.shape)
        code[w.fixed.occupied] = 1
        code[w.constrained.occupied] = 2
        code[w.free.occupied] = 3
        cmap = ListedColormap(["white", "#d9d9d9", "#9ecae1", "#31a354"])
        fig, ax = plt.subplots(figsize=(7.2, 6.6))
        ax.imshow(code.T, origin="lower", extent=w.fixed.extent, cmap=cmap, vmin=0, vmax=3,
                  interpolation="nearest")
        # the fixed workspace's outline drawn over the others
        ax.contour(w.fixed.centres()[..., 0], w.fixed.centres()[..., 1], w.fixed.occupied.astype(float),
                   levels=[0.5], colors="0.4", linewidths=0.8)
        qq0 = np.clip(np.zeros(robot.n), robot.lower, robot.upper) if q0 is None else np.asarray(q0)
        _robot_drawing(ax, robot, w.base0, qq0)
        handles, _ = ax.get_legend_handles_labels()
        handles = [Patch(color="#d9d9d9", label=f"fixed spacecraft ({d['fixed']['area_m2']:.2f} m²)"),
                   Patch(color="#9ecae1", label=f"constrained attitude ({d['constrained']['area_m2']:.2f} m²)"),
                   Patch(color="#31a354", label=f"free ({d['free']['area_m2']:.2f} m²)")] + handles
        ax.legend(handles=handles, loc="upper left", fontsize=8, framealpha=0.9)
        occ = w.fixed.centres()[w.fixed.occupied]
        pad = 0.15 * float(np.ptp(occ[:, 0]))
        ax.set_xlim(occ[:, 0].min() - pad, occ[:, 0].max() + pad)
        ax.set_ylim(occ[:, 1].min() - pad, occ[:, 1].max() + 3 * pad)
        ax.set_aspect("equal")
        ax.set_xlabel("x in W [m]")
        ax.set_ylabel("y in W [m]")
        ax.set_title(f"{robot.name}: workspaces in W [m] (Sec. IV-B, Figs. 4-5), joint limits applied\n"
                     f"free = intersection over {w.n_attitudes} base attitudes; cells {w.resolution} m")
        _save(fig, out)
        return {"figure": "workspace", **d}
    w = wsm.spatial_workspaces(robot, q0=q0, n_samples=max(Qy["n_samples"] // 3, 20_000))
    d = w.to_dict()
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 4.8), layout="constrained")
    rows = [("fixed spacecraft", [w.fixed_shell], "0.6"),
            ("constrained attitude", [w.constrained_shell], "tab:blue"),
            ("free (all directions)", w.free_shells, "tab:green")]
    for k, (name, shells, col) in enumerate(rows):
        for a, b in shells:
            ax.barh(k, b - a, left=a, color=col, height=0.5)
        if not shells:
            ax.text(0.02, k, "none found", va="center")
    ax.set_yticks(range(len(rows)), [r[0] for r in rows])
    ax.set_xlabel("distance from the system CM [m]")
    ax.set_xlim(0.0, 1.05 * float(w.radius_bins[-1]))
    ax.set_title("(a) workspace shells about the CM [m]")
    centres = 0.5 * (w.radius_bins[:-1] + w.radius_bins[1:])
    ax2.plot(centres, w.coverage, "-o", ms=3)
    ax2.axhline(1.0, color="tab:green", ls="--", lw=1)
    ax2.set_xlabel("R = |p_E - c| [m]")
    ax2.set_ylabel(f"fraction of {w.n_directions} directions reached [-]")
    ax2.set_ylim(0.0, 1.08)
    ax2.set_title("(b) constrained workspace: directions reached per shell [-]")
    fig.suptitle(f"{robot.name}: workspaces about the system CM (Sec. IV-B), joint limits applied")
    _save(fig, out)
    return {"figure": "workspace", **d}


# ==== Fig. 12: reachable, PDW, PIW =============================================================
def fig_piw(robot: Robot, out, quality: str = "fine", margin: float = 0.05,
            joint_range: str = "full", q0=None) -> dict:
    """Annuli about the CM: reachable radii, PDW (red) and PIW (green), with the robot at start."""
    from matplotlib.patches import Annulus, Circle, Patch
    Qy = _quality(quality)
    plt = _plt()
    piw = analyze_workspace(robot, margin=margin, joint_range=joint_range, n_grid=Qy["n_grid"],
                            n_samples=Qy["sing_samples"], n_refine=Qy["sing_refine"])
    b0 = robot.identity_base()
    qq0 = np.clip(np.zeros(robot.n), robot.lower, robot.upper) if q0 is None else np.asarray(q0)
    c = robot.com(b0, qq0)[:2] if robot.planar else np.zeros(2)
    fig, ax = plt.subplots(figsize=(7.2, 6.8))

    def ring(a, b, **kw):
        if a <= 1e-9:
            return Circle(tuple(c), b, **kw)
        return Annulus(tuple(c), b, b - a, **kw)

    ax.add_patch(ring(*piw.reachable, color="0.9", zorder=0))
    for a, b in piw.pdw_intervals:
        ax.add_patch(ring(a, b, fc="#fc9272", ec="#de2d26", hatch="//", lw=0.8, zorder=1))
    for a, b in piw.piw_intervals:
        ax.add_patch(ring(a, b, fc="#a1d99b", ec="#31a354", lw=0.8, zorder=1))
    if robot.planar:
        _robot_drawing(ax, robot, b0, qq0)
    else:
        ax.plot(*c, marker="*", ms=14, color="gold", mec="k", ls="none", label="system CM")
    fmt = lambda iv: ", ".join(f"[{a:.3f}, {b:.3f}]" for a, b in iv) or "none"  # noqa: E731
    handles, _ = ax.get_legend_handles_labels()
    handles = [Patch(fc="0.9", label=f"reachable R in [{piw.reachable[0]:.3f}, {piw.reachable[1]:.3f}] m"),
               Patch(fc="#fc9272", ec="#de2d26", hatch="//", label=f"PDW: {fmt(piw.pdw_intervals)} m"),
               Patch(fc="#a1d99b", ec="#31a354", label=f"PIW: {fmt(piw.piw_intervals)} m")] + handles
    ax.legend(handles=handles, loc="upper left", fontsize=7.5, framealpha=0.9)
    r = piw.reachable[1] * 1.08
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r * 1.25)
    ax.set_aspect("equal")
    if robot.planar:
        ax.set_xlabel("x in W [m]")
        ax.set_ylabel("y in W [m]")
    else:
        ax.set_xlabel("radius about the CM [m] (any direction)")
        ax.set_ylabel("radius about the CM [m]")
    ax.set_title(f"{robot.name}: reachable, Path Dependent and Path Independent Workspaces [m] "
                 f"(Sec. VI-F, Fig. 12)\nshells about the CM; PDW widened by {margin} m; "
                 f"J* rows '{piw.rows}', joints '{joint_range}'", fontsize=10)
    _save(fig, out)
    return {"figure": "piw", **piw.to_dict()}


# ==== sigma_min(J*) over joint space ===========================================================
def fig_singularity(robot: Robot, out, quality: str = "fine", joint_range: str = "full") -> dict:
    """planar2: heat map of sigma_min(J*) with the dynamic and fixed-base singular curves;
    planar3: the singular curves in joint space; spatial: sigma_min(J*) against R(q)."""
    Qy = _quality(quality)
    plt = _plt()
    if robot.planar and robot.n == 2:
        G = jacobians.jacobian_grid(robot, n_grid=Qy["n_grid"], joint_range=joint_range)
        S = sg.singular_set(robot, "dynamic", n_grid=Qy["n_grid"], joint_range=joint_range)
        F = sg.singular_set(robot, "fixed-base", n_grid=Qy["n_grid"], joint_range=joint_range)
        fig, ax = plt.subplots(figsize=(7.4, 6))
        im = ax.imshow(G.sigma.T, origin="lower", aspect="auto", cmap="magma",
                       extent=(G.q1[0], G.q1[-1], G.q2[0], G.q2[-1]))
        cb = fig.colorbar(im, ax=ax)
        cb.set_label(r"$\sigma_{min}(J^*)$ [m/rad]")
        for SS, col, ls, lab in ((S, "cyan", "-", "dynamic singularities (J*)"),
                                 (F, "white", "--", "fixed-base singularities (J_q)")):
            first = True
            for a, b in SS.segments:
                p, q = SS.q[a], SS.q[b]
                if np.max(np.abs(p - q)) > 1.0:          # wrap-around of a periodic axis
                    continue
                ax.plot([p[0], q[0]], [p[1], q[1]], color=col, ls=ls, lw=2,
                        label=lab if first else None)
                first = False
        lo, hi = robot.lower, robot.upper
        ax.plot([lo[0], hi[0], hi[0], lo[0], lo[0]], [lo[1], lo[1], hi[1], hi[1], lo[1]], ":",
                color="lime", lw=1.2, label="URDF joint limits")
        ax.set_xlabel(r"$q_1$ [rad]")
        ax.set_ylabel(r"$q_2$ [rad]")
        ax.legend(loc="upper right", fontsize=8, framealpha=0.85)
        ax.set_title(f"{robot.name}: dynamic vs fixed-base singularities over $q_1, q_2$ [rad] (Sec. VI-F, eq. 23)\n"
                     f"base {robot.base_mass:g} kg, arm {robot.arm_mass:g} kg")
        _save(fig, out)
        return {"figure": "singularity", "robot": robot.name,
                "dynamic_points": int(len(S.q)), "dynamic_curves": int(len(np.unique(S.component))),
                "dynamic_max_abs_q2_near_0": float(np.abs(S.q[np.abs(S.q[:, 1]) < 1, 1]).max())
                if np.any(np.abs(S.q[:, 1]) < 1) else None,
                "dynamic_radius_intervals_m": [list(x) for x in S.radius_intervals()],
                "fixed_radius_intervals_m": [list(x) for x in F.radius_intervals()],
                "sigma_range": [float(G.sigma.min()), float(G.sigma.max())]}
    if robot.planar:
        S = sg.singular_set(robot, "dynamic", n_samples=Qy["sing_samples"],
                            n_refine=Qy["sing_refine"], joint_range=joint_range)
        from matplotlib.colors import Normalize
        fig = plt.figure(figsize=(8, 6.5))
        ax = fig.add_subplot(projection="3d")
        norm = Normalize(vmin=float(S.radius.min()), vmax=float(S.radius.max())) if len(S.q) else None
        scat = ax.scatter(S.q[:, 0], S.q[:, 1], S.q[:, 2], c=S.radius, cmap="plasma", norm=norm, s=3,
                          label="dynamic singular curves (J*)")
        t = np.linspace(-np.pi, np.pi, 50)
        first = True
        for a in (0.0, np.pi):
            for b in (0.0, np.pi):
                if robot.n == 3:
                    ax.plot(t, np.full_like(t, a), np.full_like(t, b), "k--", lw=1,
                            label="fixed-base: $q_2, q_3 \\in \\{0, \\pi\\}$" if first else None)
                    first = False
        cb = fig.colorbar(scat, ax=ax, shrink=0.7, pad=0.1)
        cb.set_label("R(q) = |p_E - c| [m]")
        ax.set_xlabel(r"$q_1$ [rad]")
        ax.set_ylabel(r"$q_2$ [rad]")
        ax.set_zlabel(r"$q_3$ [rad]")
        ax.legend(loc="upper left", fontsize=8)
        ax.set_title(f"{robot.name}: dynamic singular set of J* in q [rad], coloured by R(q) [m]")
        _save(fig, out)
        return {"figure": "singularity", "robot": robot.name, "curves": int(len(np.unique(S.component))),
                "points": int(len(S.q)), "radius_intervals_m": [list(x) for x in S.radius_intervals()]}
    rng = np.random.default_rng(0)
    lo, hi = jacobians.joint_box(robot, joint_range)
    Q = rng.uniform(lo, hi, size=(Qy["sing_samples"], robot.n))
    sig = np.array([mo.sigma_min(robot, q) for q in Q])
    R = VirtualManipulator.from_robot(robot).radius(Q)
    piw = piw_mod.analyze_workspace(robot, joint_range=joint_range, n_samples=Qy["sing_samples"],
                                    n_refine=max(Qy["sing_refine"] // 10, 4))
    fig, ax = plt.subplots(figsize=(8, 5))
    for a, b in piw.pdw_intervals:
        ax.axvspan(a, b, color="#fc9272", alpha=0.4, lw=0)
    ax.scatter(R, sig, s=4, alpha=0.6, label="random configurations")
    ax.scatter(piw.singular.radius, np.zeros(len(piw.singular.radius)), color="r", marker="x", s=25,
               label="singular configurations found (PDW shaded)")
    ax.set_xlabel("R(q) = |p_E - c| [m]")
    ax.set_ylabel(f"sigma_min(J*) ({piw.rows} rows) [-]")
    ax.legend(fontsize=8)
    ax.set_title(f"{robot.name}: sigma_min(J*) [-] against the radius about the CM [m]")
    _save(fig, out)
    return {"figure": "singularity", "robot": robot.name, "samples": int(len(Q)),
            "pdw_intervals_m": [list(x) for x in piw.pdw_intervals]}


FIGURES = {"edm": fig_edm, "workspace": fig_workspace, "piw": fig_piw, "singularity": fig_singularity}
