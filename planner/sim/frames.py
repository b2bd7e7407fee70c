"""Frame kinematics for the controllers: end-effector and spacecraft poses, twists, Jacobians.

The controllers of :mod:`ffplan.planner.sim.control` work on the *measured* pinocchio state
``(qfull, v)`` (``v = [base twist LOCAL; qd]``).  Task rows select from 6-D
LOCAL_WORLD_ALIGNED twists: the end effector (:func:`ee_rows`: position, and the
orientation when the arm has enough joints) and the spacecraft (:func:`base_rows`).
Pose errors are ``desired - actual``, the rotation part ``log3(R_des R^T)`` (spatial) or the
wrapped angle difference (planar).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import Robot, wrap_angle

__all__ = ["LWA", "ee_rows", "base_rows", "FrameKinematics", "pose_error", "split_state",
           "free_floating_drift"]

LWA = pin.LOCAL_WORLD_ALIGNED


def ee_rows(robot: Robot, orientation: bool | None = None) -> list[int]:
    """Rows of a 6-D LOCAL_WORLD_ALIGNED twist used for the end effector.

    Default orientation: planar n >= 3 (theta_E), spatial n >= 6 (rotation).
    """
    if orientation is None:
        orientation = robot.n >= (3 if robot.planar else 6)
    if robot.planar:
        return [0, 1, 5] if orientation else [0, 1]
    return [0, 1, 2, 3, 4, 5] if orientation else [0, 1, 2]


def base_rows(robot: Robot) -> list[int]:
    """Rows of a 6-D twist for the spacecraft: planar ``[x, y, theta]``, spatial all six."""
    return [0, 1, 5] if robot.planar else [0, 1, 2, 3, 4, 5]


class FrameKinematics:
    """Frame kinematics of the end effector and the base on a private pinocchio Data.

    :meth:`update` with the state (and optionally ``v``, ``a``), then read poses, Jacobians
    (6 x nv, LOCAL_WORLD_ALIGNED), velocities and classical accelerations.
    """

    def __init__(self, robot: Robot):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()

    def update(self, qfull, v=None, a=None):
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, qfull)
        if v is None:
            pin.forwardKinematics(m, d, qfull)
        else:
            pin.forwardKinematics(m, d, qfull, v, np.zeros(m.nv) if a is None else a)
        pin.updateFramePlacements(m, d)

    def ee_pose(self):
        M = self.data.oMf[self.robot.ee_id]
        return M.translation.copy(), M.rotation.copy()

    def base_pose(self):
        M = self.data.oMi[1]
        return M.translation.copy(), M.rotation.copy()

    def ee_jacobian(self):
        return pin.getFrameJacobian(self.model, self.data, self.robot.ee_id, LWA)

    def base_jacobian(self):
        return pin.getJointJacobian(self.model, self.data, 1, LWA)

    def ee_acc(self):
        """Classical acceleration of the ee frame, [a_lin; alpha] (J a + Jd v). Shape (6,)."""
        return pin.getFrameClassicalAcceleration(self.model, self.data, self.robot.ee_id, LWA).vector.copy()

    def base_acc(self):
        return pin.getClassicalAcceleration(self.model, self.data, 1, LWA).vector.copy()

    def ee_vel(self):
        return pin.getFrameVelocity(self.model, self.data, self.robot.ee_id, LWA).vector.copy()


def pose_error(robot: Robot, p_d, R_d, p, R, rows) -> np.ndarray:
    """Error ``desired - actual`` in the 6-D row layout, restricted to ``rows``."""
    e = np.zeros(6)
    e[:3] = p_d - p
    if robot.planar:
        e[5] = wrap_angle(np.arctan2(R_d[1, 0], R_d[0, 0]) - np.arctan2(R[1, 0], R[0, 0]))
    else:
        e[3:] = pin.log3(R_d @ R.T)
    return e[rows]


def split_state(robot: Robot, qfull, v):
    """``(q, qd)``: the joint parts of a pinocchio configuration and velocity."""
    return np.asarray(qfull)[robot.nbq:], np.asarray(v)[robot.nb:]


def free_floating_drift(robot: Robot, kin: FrameKinematics, qfull, q, qd) -> tuple[np.ndarray, np.ndarray]:
    """End-effector acceleration at zero joint acceleration under zero momentum (Jd* qd).

    With ``v = [Z qd; qd]`` and the base rows of ``M dv + h = 0`` at ``qdd = 0``,
    the base acceleration is ``-A^-1 h_b``; the ee's classical acceleration at
    that ``dv`` is ``Jd* qd``.  Returns ``(drift (6,), v (nv,))``.
    """
    A, B, _ = mo.blocks(robot, q)
    Z = -np.linalg.solve(A, B)
    v = np.concatenate([Z @ qd, qd])
    h = pin.rnea(robot.model, robot.data, np.asarray(qfull), v, np.zeros(robot.model.nv))
    a = np.concatenate([-np.linalg.solve(A, h[: robot.nb]), np.zeros(robot.n)])
    kin.update(qfull, v, a)
    return kin.ee_acc(), v
