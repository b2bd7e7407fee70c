"""A joint path built to cross a singular configuration between two knots while every knot keeps
the singularity margin (the dense check's and the OCP's midpoint rows' test case).

The path is an exact double integrator, rest to rest: at rest at ``q_sing - 2 d dir`` up to knot
``k - 1``, accelerating over interval ``k - 1``, coasting over interval ``k`` (through ``q_sing``
at its midpoint), braking over interval ``k + 1``, at rest at ``q_sing + 2 d dir`` after; the
acceleration is ``2 d / h^2`` so the knots next to ``q_sing`` are ``q_sing -+ d dir``.
"""
from __future__ import annotations

import numpy as np

from ffplan.planner.model import simulate
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.results.plan import Plan

# the configurations the tests cross, and the step d [rad] to the knots beside them: every knot
# keeps the problem's margin there (checked by the tests with pinocchio)
CROSSINGS = {
    "planar3-reach": (np.zeros(3), np.array([0.0, 1.0, -1.0]), 0.3),           # arm straight
    "spatial7-reach": (np.array([0.2, 0.5, 0.1, 0.0, 0.2, 0.7, 0.1]), np.eye(7)[3], 0.3),   # elbow straight
}


def crossing_path(q_sing, direction, d: float, N: int, k: int, h: float):
    """Knots ``(t, q, qd, u)`` of the path in the module docstring, on ``N`` intervals of ``h``
    [s], crossing ``q_sing`` at the midpoint of interval ``k`` (1 <= k <= N - 2).
    Shapes (N+1,), (N+1, n), (N+1, n), (N, n)."""
    q_sing, direction = np.asarray(q_sing, dtype=float), np.asarray(direction, dtype=float)
    a = 2.0 * d / h ** 2
    u = np.zeros((N, len(q_sing)))
    u[k - 1], u[k + 1] = a * direction, -a * direction
    q = np.empty((N + 1, len(q_sing)))
    qd = np.zeros_like(q)
    q[0] = q_sing - 2.0 * d * direction
    for i in range(N):                    # exact double integrator, written out
        q[i + 1] = q[i] + h * qd[i] + 0.5 * h ** 2 * u[i]
        qd[i + 1] = qd[i] + h * u[i]
    return np.arange(N + 1) * h, q, qd, u


def crossing_plan(name: str, N: int = 4, k: int = 1, h: float = 1.0):
    """``(problem, plan)``: shipped problem ``name`` and a solved-status plan of its robot along
    :func:`crossing_path` of :data:`CROSSINGS` (free-floating base from the replay's integrator,
    so the replay passes it); slow enough (``h`` [s]) to keep the rate and torque limits."""
    problem = load_problem(name)
    robot = problem.robot_model()
    q_sing, direction, d = CROSSINGS[name]
    t, q, qd, _ = crossing_path(q_sing, direction, d, N, k, h)
    base = simulate.free_floating(robot, t, q, qd, np.asarray(problem.start.base, dtype=float),
                                  substeps=20).base
    ee = np.array([robot.ee_position(b, qq) for b, qq in zip(base, q)])
    plan = Plan(problem=name, status="solved",
                robot={"urdf": robot.relpath(), "root": robot.root, "ee_frame": robot.ee_frame},
                mode=problem.mode, goal={"ee_position": ee[-1].tolist()},
                joint_names=list(robot.joint_names), t=t, q=q, qd=qd, base=base, ee=ee, metrics={})
    return problem, plan
