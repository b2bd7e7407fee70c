"""The "arbitrary" baseline path: the straight joint-space line from q0 to an IK solution for F.

The IK (:func:`ik`) is fixed-base (the jets hold the base): damped least squares on the
end-effector position in the base frame, started at ``q0``.
"""
from __future__ import annotations

import numpy as np

from ffplan.planner.baselines.geometric_path import GeometricPath, check_limits
from ffplan.planner.baselines.task import BaselineTask
from ffplan.planner.errors import InvalidRequestError, UnreachableGoalError
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.resolved_rate import damped_pinv
from ffplan.planner.model.robot import Robot

__all__ = ["GOAL_TOL_M", "DAMPING", "ik", "straight_path"]

GOAL_TOL_M = 1e-9             # IK / Newton polish target [m]
DAMPING = 1e-3                # lambda of the IK damping (and of the least-disturbance law)


def ik(robot: Robot, goal_local, q_init, tol: float = GOAL_TOL_M, max_iter: int = 300) -> np.ndarray:
    """Fixed-base inverse kinematics by damped least squares from ``q_init``.

    Args:
        goal_local: end-effector goal in the base frame [m]. Shape (d,).
        q_init: start of the iteration [rad]. Shape (n,).

    Raises:
        UnreachableGoalError: no convergence (goal out of reach or a singular pose).
    """
    q = np.asarray(q_init, dtype=float).copy()
    goal_local = np.asarray(goal_local, dtype=float)
    for _ in range(max_iter):
        e = goal_local - robot.ee_local(q)
        if np.linalg.norm(e) < tol:
            return q
        J = mo.fixed_base_jacobian(robot, q)
        en = np.linalg.norm(e)
        step = damped_pinv(J, DAMPING if en > 1e-4 else 0.0) @ (e * min(1.0, 0.3 / en))
        q = q + step
    e = float(np.linalg.norm(goal_local - robot.ee_local(q)))
    if e < 1e3 * tol:
        return q
    raise UnreachableGoalError("inverse kinematics for the end-effector goal did not converge "
                               f"(residual {e:.3g} m)", field="goal.ee_position",
                               value=[float(x) for x in goal_local],
                               hint="the goal may be outside the fixed-base workspace")


def straight_path(task: BaselineTask, q_final=None) -> GeometricPath:
    """The "arbitrary" path: straight joint-space line from q0 to an IK solution for F.

    ``q_final`` (or ``task.q_final``) fixes the end; otherwise it is the damped
    least-squares IK solution started at q0 (base fixed).
    """
    robot = task.robot
    qf = q_final if q_final is not None else task.q_final
    qf = ik(robot, task.goal_local, task.q0) if qf is None else np.asarray(qf, dtype=float)
    d = qf - task.q0
    L = float(np.linalg.norm(d))
    if L < 1e-12:
        raise InvalidRequestError("the start already puts the end effector at the goal", field="goal.ee_position",
                                  value=task.goal.tolist(), allowed="a goal away from the start")
    u = d / L
    q0 = task.q0.copy()
    samples = q0 + np.linspace(0, 1, 201)[:, None] * d
    info = {"q_final": qf.tolist(), **check_limits(robot, samples)}
    return GeometricPath("arbitrary", L, lambda s: q0 + np.clip(s, 0, L) * u, lambda s: u.copy(), samples, info)
