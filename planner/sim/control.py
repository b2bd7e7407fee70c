"""The paper's controllers for free-floating and free-flying robots (Sec. VI-C, VI-G).

Every controller is a small class.  Free-floating controllers (base
unactuated) are called as ``ctrl(t, qfull, v) -> tau`` (joint torques [N m],
shape (n,)); the free-flying :class:`Coordinated` controller returns
``(tau, wrench)`` with the base wrench the jets apply, in the base frame
(pinocchio's generalised force of the root joint: planar ``[fx, fy, tz]``,
spatial ``[f (3); n (3)]`` [N, N m]).  ``qfull`` and ``v`` are the *measured*
pinocchio state (configuration, ``v = [base twist LOCAL; qd]``); the
controller's own model is the :class:`~ffplan.planner.model.robot.Robot` it was built with,
which may differ from the plant's (model error,
:func:`ffplan.planner.sim.model_error.perturbed_robot`).

* :class:`ComputedTorque` — joint space, Sec. VI-G:
  ``tau = H*(q) (qdd_d + Kd (qd_d - qd) + Kp (q_d - q)) + c*(q, qd)`` with the
  reduced inertia H* (eq. 22) and bias c* of :mod:`ffplan.planner.model.momentum`.
* :class:`ResolvedRate` — inertially referenced end point through J*
  (eq. 20-21): ``qd_ref = J*^+ (xd_d + Kx (x_d - x)) + N (qd_d + Kn (q_d - q))``, then a
  computed-torque joint-rate servo.
* :class:`ResolvedAcceleration` — ``qdd = J*^+ (xdd_d + Kd (xd_d - xd) + Kp (x_d - x) - Jd* qd)
  + N qdd_posture``, ``tau = H* qdd + c*``.
* :class:`TransposedJacobian` — eq. 24: ``tau = J*^T (Kp (x_des - x) - Kd xd)``.
* :class:`Coordinated` — eq. 18 (free-flying): spacecraft and end effector in
  task coordinates ``z``, ``Q_c = J_z^T {H~ (z̈_des + Kd ė + Kp e) + C~}`` with
  ``H~ = J_z^-T H+ J_z^-1`` and ``C~ = J_z^-T (h - H+ J_z^-1 J̇_z v)``.

References (the desired motion) are callables ``reference(t) -> (qfull_d,
v_d, a_d)`` giving the desired pinocchio configuration, velocity and
acceleration (see :func:`ffplan.planner.sim.execute.plan_reference`).

Task coordinates.  End effector: position in W, and its orientation when the
arm has enough joints (planar: ``theta_E`` if n >= 3; spatial: rotation if
n >= 6).  Spacecraft: the base frame (root joint) position and attitude.
Velocities are the LOCAL_WORLD_ALIGNED twists of those frames, so for the
spatial case the paper's Euler-angle rates ``S^-1 omega`` (eq. 15) are replaced
by the angular velocity and the attitude error by ``log3(R_des R^T)`` (no
representational singularities); in the planar case ``theta`` is exact.
For planar3: ``z = [x_E, y_E, theta_E, x_S, y_S, theta_S]`` (6 = nv, square
J_z); planar2: ``z = [x_E, y_E, x_S, y_S, theta_S]`` (5 = nv); spatial6:
12 = nv.  When ``dim z < nv`` (spatial7) the law is solved with the
pseudo-inverse of J_z plus a joint-posture term in its null space.
"""
from __future__ import annotations

import logging
from typing import Callable

import numpy as np
import pinocchio as pin

from ffplan.planner.model import momentum as mo
from ffplan.planner.model.resolved_rate import damped_pinv, tracking_rate
from ffplan.planner.model.robot import Robot
from ffplan.planner.sim.frames import (
    FrameKinematics,
    base_rows,
    ee_rows,
    free_floating_drift,
    pose_error,
    split_state,
)

log = logging.getLogger(__name__)

__all__ = ["CONTROLLERS", "Reference", "ComputedTorque", "ResolvedRate", "ResolvedAcceleration",
           "TransposedJacobian", "Coordinated"]

Reference = Callable[[float], tuple]   # t -> (qfull_d (nq,), v_d (nv,), a_d (nv,))

CONTROLLERS = ("computed-torque", "resolved-rate", "resolved-acceleration", "transposed-jacobian",
               "coordinated")


def _vec(x, n: int) -> np.ndarray:
    """A gain given as a scalar or a vector, as a vector of length n."""
    a = np.asarray(x, dtype=float)
    return np.full(n, float(a)) if a.ndim == 0 else a.reshape(n)


class ComputedTorque:
    """Free-floating joint-space computed torque with H*, c* (Sec. VI-G, eq. 22).

    ``tau = H*(q) (qdd_d + Kd (qd_d - qd) + Kp (q_d - q)) + c*(q, qd)``.

    Args:
        robot: the controller's model.
        reference: ``t -> (qfull_d, v_d, a_d)``; only the joint parts are used.
        kp [1/s^2], kd [1/s]: scalar or shape (n,) gains.
    """

    free_flying = False
    name = "computed-torque"

    def __init__(self, robot: Robot, reference: Reference, kp=100.0, kd=20.0):
        self.robot, self.reference = robot, reference
        self.kp, self.kd = _vec(kp, robot.n), _vec(kd, robot.n)

    def torque(self, q, qd, qdd_cmd) -> np.ndarray:
        """The linearising law ``H*(q) u + c*(q, qd)`` for the auxiliary input ``u``. Shape (n,)."""
        return mo.reduced_inertia(self.robot, q) @ qdd_cmd + mo.reduced_bias(self.robot, q, qd)

    def __call__(self, t, qfull, v) -> np.ndarray:
        q, qd = split_state(self.robot, qfull, v)
        qf_d, v_d, a_d = self.reference(t)
        q_d, qd_d = split_state(self.robot, qf_d, v_d)
        u = a_d[self.robot.nb:] + self.kd * (qd_d - qd) + self.kp * (q_d - q)
        return self.torque(q, qd, u)


class _EndPoint:
    """Common parts of the inertially referenced end-point controllers (position rows of J*)."""

    free_flying = False

    def __init__(self, robot: Robot, reference: Reference, orientation: bool = False,
                 damping: float = 1e-3):
        self.robot, self.reference = robot, reference
        self.rows = ee_rows(robot, orientation)
        self.damping = float(damping)
        self.kin = FrameKinematics(robot)
        self.kin_d = FrameKinematics(robot)

    def jstar(self, qfull, q) -> np.ndarray:
        """J*(base, q) = J_q + J_b Z for the chosen rows, base attitude from ``qfull``. Shape (m, n)."""
        self.kin.update(qfull)
        J = self.kin.ee_jacobian()
        Z = mo.base_rate_map(self.robot, q)
        nb = self.robot.nb
        return (J[:, nb:] + J[:, :nb] @ Z)[self.rows]

    def desired(self, t):
        """Desired ee pose, velocity (rows) and acceleration (rows) from the reference state."""
        qf_d, v_d, a_d = self.reference(t)
        self.kin_d.update(qf_d, v_d, a_d)
        p, R = self.kin_d.ee_pose()
        return p, R, self.kin_d.ee_vel()[self.rows], self.kin_d.ee_acc()[self.rows], qf_d, v_d, a_d

    def measured(self, qfull, v):
        """Measured ee pose and twist rows (inertial measurement: from the true state)."""
        self.kin.update(qfull, v)
        p, R = self.kin.ee_pose()
        return p, R, self.kin.ee_vel()[self.rows]


class ResolvedRate(_EndPoint):
    """Resolved-rate control through J* with a computed-torque joint-rate servo.

    ``qd_ref = J*^+ (xd_d + Kx (x_d - x)) + (I - J*^+ J*) (qd_d + Kn (q_d - q))``;
    ``tau = H* (qdd_d + Kv (qd_ref - qd)) + c*``.
    """

    name = "resolved-rate"

    def __init__(self, robot, reference, kx=10.0, kv=40.0, kn=5.0, orientation=False, damping=1e-3):
        super().__init__(robot, reference, orientation, damping)
        self.kx, self.kv, self.kn = float(kx), _vec(kv, robot.n), float(kn)
        self._ct = ComputedTorque(robot, reference)

    def __call__(self, t, qfull, v):
        q, qd = split_state(self.robot, qfull, v)
        p_d, R_d, xd_d, _, qf_d, v_d, a_d = self.desired(t)
        p, R, _ = self.measured(qfull, v)
        e = pose_error(self.robot, p_d, R_d, p, R, self.rows)
        J = self.jstar(qfull, q)
        q_d = qf_d[self.robot.nbq:]
        qd_ref = tracking_rate(J, xd_d, e, self.kx, damping=self.damping,
                               null_rate=v_d[self.robot.nb:] + self.kn * (q_d - q))
        u = a_d[self.robot.nb:] + self.kv * (qd_ref - qd)
        return self._ct.torque(q, qd, u)


class ResolvedAcceleration(_EndPoint):
    """Resolved-acceleration control through J* (free-floating, inertial end point).

    ``qdd = J*^+ (xdd_d + Kd (xd_d - xd) + Kp (x_d - x) - Jd* qd) + N (qdd_d + Kdn (qd_d - qd) + Kpn (q_d - q))``,
    ``tau = H* qdd + c*``; N = I - J*^+ J* (joint posture in the null space).
    """

    name = "resolved-acceleration"

    def __init__(self, robot, reference, kp=100.0, kd=20.0, kpn=25.0, kdn=10.0, orientation=False,
                 damping=1e-3):
        super().__init__(robot, reference, orientation, damping)
        self.kp, self.kd, self.kpn, self.kdn = float(kp), float(kd), float(kpn), float(kdn)
        self._ct = ComputedTorque(robot, reference)

    def __call__(self, t, qfull, v):
        q, qd = split_state(self.robot, qfull, v)
        p_d, R_d, xd_d, xdd_d, qf_d, v_d, a_d = self.desired(t)
        p, R, xd = self.measured(qfull, v)
        e = pose_error(self.robot, p_d, R_d, p, R, self.rows)
        drift, _ = free_floating_drift(self.robot, self.kin, qfull, q, qd)
        J = self.jstar(qfull, q)
        Jp = damped_pinv(J, self.damping)
        N = np.eye(self.robot.n) - Jp @ J
        nb, nbq = self.robot.nb, self.robot.nbq
        post = a_d[nb:] + self.kdn * (v_d[nb:] - qd) + self.kpn * (qf_d[nbq:] - q)
        qdd = Jp @ (xdd_d + self.kd * (xd_d - xd) + self.kp * e - drift[self.rows]) + N @ post
        return self._ct.torque(q, qd, qdd)


class TransposedJacobian:
    """Transposed generalized-Jacobian law, eq. 24: ``tau = J*^T (Kp (x_des - x) - Kd xd)``.

    Args:
        robot: the controller's model (J* uses its mass properties).
        target: desired ee position in W [m], shape (2|3,), or a callable ``t -> x_des``.
        kp [N/m], kd [N s/m]: scalar Cartesian gains.

    ``x`` and ``xd`` are the measured inertial ee position and velocity;
    J* = J*(base attitude, q) (eq. 21).  At a dynamic singularity (eq. 23) a
    Cartesian error in the left null space of J* produces no torque: the arm
    can come to rest away from the goal (Fig. 13).
    """

    free_flying = False
    name = "transposed-jacobian"

    def __init__(self, robot: Robot, target, kp=50.0, kd=20.0):
        self.robot = robot
        self.target = target
        self.kp, self.kd = float(kp), float(kd)
        self.rows = ee_rows(robot, orientation=False)
        self.kin = FrameKinematics(robot)

    def x_des(self, t) -> np.ndarray:
        return np.asarray(self.target(t) if callable(self.target) else self.target, dtype=float)

    def __call__(self, t, qfull, v):
        q, _ = split_state(self.robot, qfull, v)
        self.kin.update(qfull, v)
        p, _ = self.kin.ee_pose()
        x = p[: self.robot.ee_dim]
        xd = self.kin.ee_vel()[self.rows]
        J = self.kin.ee_jacobian()
        nb = self.robot.nb
        Js = (J[:, nb:] + J[:, :nb] @ mo.base_rate_map(self.robot, q))[self.rows]
        return Js.T @ (self.kp * (self.x_des(t) - x) - self.kd * xd)


# ----------------------------------------------------------------------------- free-flying
class Coordinated:
    """Coordinated spacecraft / manipulator control of a free-flying robot, eq. 18.

    Task coordinates ``z = [ee rows; spacecraft rows]`` (module docstring);
    ``ż = J_z v`` (eq. 16), ``e = z_des - z``.  For square J_z the law is
    evaluated literally:

        H~ = J_z^-T M J_z^-1,   C~ = J_z^-T h - H~ J̇_z v,
        Q_c = J_z^T {H~ (z̈_des + Kd ė + Kp e) + C~}              (eq. 18)

    with ``M = crba``, ``h = rnea(q, v, 0)`` of the controller's model and
    ``J̇_z v`` the classical accelerations of the two frames at zero ``dv``.
    With a perfect model the error obeys ``ë + Kd ė + Kp e = 0`` (decoupled,
    exponential).  ``Q_c = [wrench (base frame); tau]``: pinocchio's root-joint
    force is the base wrench, so the paper's transmission Jacobian J_a (eq. 14)
    is the identity here.  For ``dim z < nv`` the pseudo-inverse is used with a
    joint-posture term (gains ``kpn``, ``kdn``) in the null space of J_z.

    Near a kinematic singularity of the arm J_z loses rank (planar3 with
    ``theta_E`` in z: ``q2 = 0``) and eq. 18 does not exist; when
    ``sigma_min(J_z) < sigma_damp`` the commanded ``dv`` uses the damped
    least-squares inverse ``J_z^T (J_z J_z^T + lambda^2 I)^-1`` with
    ``lambda^2 = damping^2 (1 - (sigma/sigma_damp)^2)`` (the bias ``h`` stays
    fully compensated) plus the posture term; ``damped_calls`` and
    ``min_sigma`` report it.

    Args:
        robot: the controller's model.
        reference: ``t -> (qfull_d, v_d, a_d)``.
        kp [1/s^2], kd [1/s]: scalar or shape (dim z,) gains.
        orientation: include the ee orientation rows (default: when the arm allows it).
    """

    free_flying = True
    name = "coordinated"

    def __init__(self, robot: Robot, reference: Reference, kp=16.0, kd=10.0, orientation=None,
                 kpn=25.0, kdn=10.0, sigma_damp=0.05, damping=0.05):
        self.robot, self.reference = robot, reference
        self.erows = ee_rows(robot, orientation)
        self.brows = base_rows(robot)
        self.nz = len(self.erows) + len(self.brows)
        self.kp, self.kd = _vec(kp, self.nz), _vec(kd, self.nz)
        self.kpn, self.kdn = float(kpn), float(kdn)
        self.kin = FrameKinematics(robot)
        self.kin_d = FrameKinematics(robot)
        self.data = robot.model.createData()
        self.last_error = np.zeros(self.nz)
        self.sigma_damp, self.damping = float(sigma_damp), float(damping)
        self.last_sigma = self.min_sigma = float("inf")
        self.damped_calls = 0

    def task(self, kin: FrameKinematics, qfull, v, a=None):
        """Task pose (positions, rotations), ż and (J̇_z v or z̈) from frame kinematics."""
        kin.update(qfull, v, a)
        pe, Re = kin.ee_pose()
        pb, Rb = kin.base_pose()
        Je, Jb = kin.ee_jacobian(), kin.base_jacobian()
        Jz = np.vstack([Je[self.erows], Jb[self.brows]])
        acc = np.concatenate([kin.ee_acc()[self.erows], kin.base_acc()[self.brows]])
        return (pe, Re, pb, Rb), Jz, acc

    def error(self, pose_d, pose) -> np.ndarray:
        """``z_des - z``. Shape (dim z,)."""
        (pe_d, Re_d, pb_d, Rb_d), (pe, Re, pb, Rb) = pose_d, pose
        return np.concatenate([pose_error(self.robot, pe_d, Re_d, pe, Re, self.erows),
                               pose_error(self.robot, pb_d, Rb_d, pb, Rb, self.brows)])

    def __call__(self, t, qfull, v):
        qfull, v = np.asarray(qfull, dtype=float), np.asarray(v, dtype=float)
        model = self.robot.model
        qf_d, v_d, a_d = self.reference(t)
        pose_d, Jz_d, zdd_d = self.task(self.kin_d, qf_d, v_d, a_d)
        zd_d = Jz_d @ v_d
        pose, Jz, Jdv = self.task(self.kin, qfull, v)
        zd = Jz @ v
        e = self.error(pose_d, pose)
        self.last_error = e
        zdd_ref = zdd_d + self.kd * (zd_d - zd) + self.kp * e
        M = pin.crba(model, self.data, qfull)
        M = np.triu(M) + np.triu(M, 1).T
        h = pin.rnea(model, self.data, qfull, v, np.zeros(model.nv))
        sig = np.linalg.svd(Jz, compute_uv=False)
        self.last_sigma = float(sig[-1])
        self.min_sigma = min(self.min_sigma, self.last_sigma)
        if self.last_sigma < self.sigma_damp:
            # near a kinematic singularity of J_z (the paper: eq. 18 needs J_z invertible): damped
            # least squares in the computed-torque form, bias h fully compensated
            self.damped_calls += 1
            lam2 = self.damping ** 2 * (1.0 - (self.last_sigma / self.sigma_damp) ** 2)
            Jd = Jz.T @ np.linalg.solve(Jz @ Jz.T + lam2 * np.eye(self.nz), np.eye(self.nz))
            N = np.eye(model.nv) - Jd @ Jz
            post = a_d + self.kdn * (v_d - v) + self.kpn * pin.difference(model, qfull, qf_d)
            Q = M @ (Jd @ (zdd_ref - Jdv) + N @ post) + h
        elif Jz.shape[0] == Jz.shape[1]:
            Jinv = np.linalg.inv(Jz)
            Ht = Jinv.T @ M @ Jinv                      # H~
            Ct = Jinv.T @ h - Ht @ Jdv                  # C~
            Q = Jz.T @ (Ht @ zdd_ref + Ct)              # eq. 18
        else:
            Jp = np.linalg.pinv(Jz)
            N = np.eye(model.nv) - Jp @ Jz
            post = a_d + self.kdn * (v_d - v) + self.kpn * pin.difference(model, qfull, qf_d)
            Q = M @ (Jp @ (zdd_ref - Jdv) + N @ post) + h
        nb = self.robot.nb
        return Q[nb:].copy(), Q[:nb].copy()
