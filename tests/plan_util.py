"""Plans for tests without the solver: a smooth joint motion, its base motion and end effector.

``make_plan`` builds a ``solved`` plan whose knots are exact samples of
``q(t) = q0 + A (1 - cos(pi t / T)) / 2`` (rest to rest), with the base from the
replay's zero-momentum integrator (free-floating) or held (free-flying), so that
``ffplan verify`` passes it.
"""
from __future__ import annotations

import numpy as np

from ffplan.planner.model import simulate
from ffplan.planner.model.robot import get_robot
from ffplan.planner.results.plan import Plan


def joint_motion(n: int, T: float):
    """``(q(t), qd(t))`` callables of the test motion, each returning shape (K, n) for t shape (K,)."""
    q0 = np.array([0.4 + 0.25 * j for j in range(n)]) * np.where(np.arange(n) % 2 == 0, 1.0, -1.0) + 0.9
    amp = np.array([0.6 - 0.05 * j for j in range(n)])

    def q(t):
        t = np.asarray(t, dtype=float)[:, None]
        return q0 + amp * (1 - np.cos(np.pi * t / T)) / 2

    def qd(t):
        t = np.asarray(t, dtype=float)[:, None]
        return amp * np.pi / (2 * T) * np.sin(np.pi * t / T)
    return q, qd


def make_plan(robot_name: str = "planar3", mode: str = "free-floating", T: float = 2.0, N: int = 10,
              base0=None, problem: str = "test-motion") -> Plan:
    robot = get_robot(robot_name)
    t = np.linspace(0.0, T, N + 1)
    qf, qdf = joint_motion(robot.n, T)
    q, qd = qf(t), qdf(t)
    b0 = robot.identity_base() if base0 is None else np.asarray(base0, dtype=float)
    if mode == "free-floating":
        base = simulate.free_floating(robot, t, q, qd, b0, substeps=20).base
    else:
        base = np.repeat(b0[None], N + 1, axis=0)
    ee = np.array([robot.ee_position(b, qq) for b, qq in zip(base, q)])
    metrics = {}
    if mode == "free-flying":
        metrics["fuel"] = simulate.free_flying(robot, t, q, qd, b0, samples_per_interval=20).fuel
    return Plan(problem=problem, status="solved",
                robot={"urdf": robot.relpath(), "root": robot.root, "ee_frame": robot.ee_frame},
                mode=mode, goal={"ee_position": ee[-1].tolist()}, joint_names=list(robot.joint_names),
                t=t, q=q, qd=qd, base=base, ee=ee, metrics=metrics)
