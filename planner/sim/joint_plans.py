"""Plans from given joint trajectories (for tests and demos, not optimal plans).

:func:`joint_plan` wraps joint knots in a :class:`~ffplan.planner.results.plan.Plan` whose base
and end effector are those of a replay (free-floating) or of the held base (free-flying);
:func:`quintic_knots` gives rest-to-rest quintic knots between two configurations.
"""
from __future__ import annotations

import numpy as np

from ffplan.planner.model.robot import Robot
from ffplan.planner.model.simulate import free_floating
from ffplan.planner.results.plan import Plan

__all__ = ["joint_plan", "quintic_knots"]


def joint_plan(robot: Robot, t, q, qd, *, mode: str = "free-floating", base0=None,
               problem: str = "joint-trajectory", goal: dict | None = None) -> Plan:
    """A :class:`Plan` from a joint trajectory (for tests and demos, not an optimal plan).

    Base and end effector come from :func:`ffplan.planner.model.simulate.free_floating`
    (free-floating) or from the held base (free-flying).

    Args:
        t: knot times [s], shape (N+1,); q, qd: joint knots [rad], [rad/s], shape (N+1, n).
        base0: start base pose (default the identity).
    """
    t, q, qd = (np.asarray(a, dtype=float) for a in (t, q, qd))
    base0 = robot.identity_base() if base0 is None else np.asarray(base0, dtype=float)
    if mode == "free-floating":
        ff = free_floating(robot, t, q, qd, base0, substeps=40)
        base, ee = ff.base, ff.ee
    else:
        base = np.repeat(base0[None], len(t), axis=0)
        ee = np.array([robot.ee_position(base0, qk) for qk in q])
    goal = goal if goal is not None else {"ee_position": ee[-1].tolist()}
    return Plan(problem=problem, status="solved",
                robot={"urdf": robot.relpath(), "root": robot.root, "ee_frame": robot.ee_frame},
                mode=mode, goal=goal, joint_names=list(robot.joint_names), t=t, q=q, qd=qd,
                base=base, ee=ee, metrics={}, verification={"passed": True},
                extra={"planner": "execute.joint_plan"})


def quintic_knots(q0, q1, T: float, N: int):
    """Rest-to-rest quintic joint trajectory from ``q0`` to ``q1`` in ``T`` [s], N intervals.

    Returns ``(t (N+1,), q (N+1, n), qd (N+1, n))``.
    """
    q0, q1 = np.asarray(q0, dtype=float), np.asarray(q1, dtype=float)
    t = np.linspace(0.0, T, N + 1)
    s = t / T
    p = 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5
    dp = (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / T
    return t, q0 + p[:, None] * (q1 - q0), dp[:, None] * (q1 - q0)
