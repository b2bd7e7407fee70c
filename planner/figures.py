"""Figures (matplotlib, Agg backend; imported lazily by the commands that plot).

This module is shared: each section below belongs to the helper who wrote
it; add new functions in their own clearly separated section.
"""
from __future__ import annotations


# =============================================================================================
# Plan execution (planner.execute / ffplan simulate) — section owned by the execution helper
# =============================================================================================
def plot_execution(results, plan, path, title: str | None = None, labels=None):
    """Figure of one or more closed-loop runs of a plan (:class:`planner.execute.ExecutionResult`).

    Panels: (a) end-effector path in W — the plan (dashed), each run, the
    goal / regulated target, start and end points; (b) end-effector distance
    to the plan at the same time and to the goal [m] (log scale); (c) base
    attitude [rad] of each run and of the plan; (d) joint torques [N m] of the
    first run with the plan's inverse-dynamics torques (dashed) — or the jet
    wrench when the first run used jets.

    Args:
        results: an ExecutionResult or a list of them (same plan).
        plan: the :class:`planner.plan.Plan` they executed.
        path: output file (PNG).
        labels: legend names (default: the controller names).

    Returns:
        the path written.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    runs = results if isinstance(results, (list, tuple)) else [results]
    labels = labels or [r.controller + (f" ({100 * r.model_error:g} % model error)" if r.model_error else "")
                        for r in runs]
    fig, ax = plt.subplots(2, 2, figsize=(11, 8.5))
    a, b, c, d = ax.ravel()
    pe = np.asarray(plan.ee)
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
    a.set_title("(a) end-effector path in W (• end of run)")
    a.legend(fontsize=8, loc="best")

    for r, lab in zip(runs, labels):
        err_plan = np.linalg.norm(r.ee - r.ee_ref, axis=1)
        (line,) = b.semilogy(r.t, np.maximum(err_plan, 1e-12), lw=1.4, label=f"{lab}: vs plan")
        if goal is not None:
            eg = np.linalg.norm(r.ee - np.asarray(goal, dtype=float)[: r.ee.shape[1]], axis=1)
            b.semilogy(r.t, np.maximum(eg, 1e-12), ":", color=line.get_color(), lw=1.4, label=f"{lab}: vs goal")
    b.axvline(float(plan.t[-1] - plan.t[0]), color="0.6", lw=0.8)
    b.set_xlabel("t [s]")
    b.set_ylabel("end-effector error [m]")
    b.set_title("(b) tracking error (grey line: end of plan)")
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
    c.set_title("(c) spacecraft attitude")
    c.legend(fontsize=8)

    r0 = runs[0]
    if np.any(r0.wrench != 0):
        names = ["fx", "fy", "tz"] if planar else ["fx", "fy", "fz", "tx", "ty", "tz"]
        for k in range(r0.wrench.shape[1]):
            d.plot(r0.t, r0.wrench[:, k], lw=1.2, label=names[k])
        d.set_ylabel("jet wrench (base frame) [N, N m]")
        d.set_title(f"(d) jets of {labels[0]}")
    else:
        for k in range(r0.tau.shape[1]):
            (line,) = d.plot(r0.t, r0.tau[:, k], lw=1.2, label=f"τ{k + 1}")
            d.plot(r0.t, r0.tau_ref[:, k], "--", color=line.get_color(), lw=0.9)
        d.set_ylabel("joint torque [N m]")
        d.set_title(f"(d) torques of {labels[0]} (dashed: plan's inverse dynamics)")
    d.set_xlabel("t [s]")
    d.legend(fontsize=8, ncol=2)
    fig.suptitle(title or f"{plan.problem}: closed-loop execution")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
