"""Numeric free-floating / free-flying quantities with pinocchio (DESIGN §2).

All functions take a :class:`~ffplan.planner.model.robot.Robot` and either the joint angles
``q`` (quantities that depend on the configuration only, evaluated with the
base at the origin of W) or a base pose as well.

Block notation: ``M = crba(qfull)`` split into ``A = M_bb`` (nb x nb),
``B = M_bq`` (nb x n), ``M_qq`` (n x n), with the base twist in the base's
LOCAL frame (pinocchio's convention).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from ffplan.planner.model.robot import Robot


def _qf(robot: Robot, q, base=None):
    return robot.qfull(robot.identity_base() if base is None else base, q)


def mass_matrix(robot: Robot, q, base=None) -> np.ndarray:
    """Joint-space inertia matrix M (symmetrised). Shape (nv, nv) [kg, kg m, kg m^2]."""
    M = pin.crba(robot.model, robot.data, _qf(robot, q, base))
    return np.triu(M) + np.triu(M, 1).T


def blocks(robot: Robot, q):
    """``(A, B, M_qq)`` blocks of the mass matrix."""
    M = mass_matrix(robot, q)
    nb = robot.nb
    return M[:nb, :nb], M[:nb, nb:], M[nb:, nb:]


def base_rate_map(robot: Robot, q) -> np.ndarray:
    """Z = -A^-1 B: base twist (LOCAL frame) from joint rates, eq. 7-8. Shape (nb, n).

    Planar rows: ``[vx, vy, omega_z]``; spatial rows: ``[v (3), omega (3)]``.
    """
    A, B, _ = blocks(robot, q)
    return -np.linalg.solve(A, B)


def base_rate_map_centroidal(robot: Robot, q) -> np.ndarray:
    """Z from pinocchio's centroidal map: Z = -A_g,b^-1 A_g,q (a cross-check). Shape (nb, n)."""
    Ag = pin.computeCentroidalMap(robot.model, robot.data, _qf(robot, q))
    rows = [0, 1, 5] if robot.planar else list(range(6))
    Ag = Ag[rows]
    return -np.linalg.solve(Ag[:, : robot.nb], Ag[:, robot.nb:])


def edm_matrix(robot: Robot, q) -> np.ndarray:
    """z2 (the EDM disturbance matrix G), angular rows of Z, eq. 8. Shape (1, n) planar or (3, n)."""
    Z = base_rate_map(robot, q)
    return Z[2:3] if robot.planar else Z[3:6]


def _frame_jacobian(robot: Robot, q, base):
    qf = _qf(robot, q, base)
    pin.computeJointJacobians(robot.model, robot.data, qf)
    pin.updateFramePlacements(robot.model, robot.data)
    return pin.getFrameJacobian(robot.model, robot.data, robot.ee_id, pin.LOCAL_WORLD_ALIGNED)


def generalized_jacobian(robot: Robot, q, base=None, rows: str = "position") -> np.ndarray:
    """J* = J_q + J_b Z (eq. 20-21), end-effector velocity in W from joint rates.

    ``rows``: ``"position"`` (planar (2, n), spatial (3, n)) or ``"full"``
    (planar ``[vx, vy, wz]`` (3, n), spatial ``[v; w]`` (6, n)).
    With ``base=None`` the base is at the origin of W (the paper's ^0 J*).
    """
    J = _frame_jacobian(robot, q, base)
    Js = J[:, robot.nb:] + J[:, : robot.nb] @ base_rate_map(robot, q)
    if robot.planar:
        return Js[[0, 1]] if rows == "position" else Js[[0, 1, 5]]
    return Js[:3] if rows == "position" else Js


def fixed_base_jacobian(robot: Robot, q, rows: str = "position") -> np.ndarray:
    """The ordinary (fixed-spacecraft) Jacobian J_q, same row convention as J*."""
    J = _frame_jacobian(robot, q, None)[:, robot.nb:]
    if robot.planar:
        return J[[0, 1]] if rows == "position" else J[[0, 1, 5]]
    return J[:3] if rows == "position" else J


def singularity_rows(robot: Robot) -> str:
    """Rows of J* whose rank loss is a dynamic singularity (eq. 23).

    planar2 (n = 2): position; planar3: position; spatial (n >= 6): full.
    """
    return "position" if robot.planar or robot.n < 6 else "full"


def sigma_min_jstar(robot: Robot, q, rows: str | None = None) -> float:
    """Smallest singular value of J* (dynamic singularity when 0), eq. 23 [m/rad]."""
    Js = generalized_jacobian(robot, q, rows=rows or singularity_rows(robot))
    return float(np.linalg.svd(Js, compute_uv=False)[-1])


def reduced_inertia(robot: Robot, q) -> np.ndarray:
    """H* = M_qq - M_qb A^-1 B, eq. 22. Shape (n, n)."""
    A, B, Mqq = blocks(robot, q)
    return Mqq - B.T @ np.linalg.solve(A, B)


def reduced_bias(robot: Robot, q, qd) -> np.ndarray:
    """c* = h_q - M_qb A^-1 h_b with h = rnea(q, [Z qd; qd], 0). Shape (n,) [N m]."""
    qd = np.asarray(qd, dtype=float)
    A, B, _ = blocks(robot, q)
    v = np.concatenate([base_rate_map(robot, q) @ qd, qd])
    h = pin.rnea(robot.model, robot.data, _qf(robot, q), v, np.zeros(robot.model.nv))
    nb = robot.nb
    return h[nb:] - B.T @ np.linalg.solve(A, h[:nb])


def ee_cm_distance(robot: Robot, q) -> float:
    """R(q) = |p_E - c|, independent of the base pose (Sec. VI-F) [m]."""
    qf = _qf(robot, q)
    c = pin.centerOfMass(robot.model, robot.data, qf)
    pin.framesForwardKinematics(robot.model, robot.data, qf)
    p = robot.data.oMf[robot.ee_id].translation
    d = p - c
    return float(np.linalg.norm(d[:2] if robot.planar else d))


def jet_wrench(robot: Robot, q, qd, qdd) -> np.ndarray:
    """Base wrench the jets must apply to hold the base still (free-flying).

    w = rnea(q, [0; qd], [0; qdd])[:nb], in the base frame. Shape (3,) planar
    ``[fx, fy, tz]`` [N, N, N m] or (6,) ``[f; tau]``.
    """
    z = np.zeros(robot.nb)
    v = np.concatenate([z, np.asarray(qd, dtype=float)])
    a = np.concatenate([z, np.asarray(qdd, dtype=float)])
    return pin.rnea(robot.model, robot.data, _qf(robot, q), v, a)[: robot.nb].copy()


def momentum(robot: Robot, base, q, v) -> np.ndarray:
    """Spatial momentum of the whole system about the CM, in W: ``[p (3); L (3)]``."""
    qf = robot.qfull(base, q)
    h = pin.computeCentroidalMomentum(robot.model, robot.data, qf, np.asarray(v, dtype=float))
    return np.concatenate([h.linear, h.angular])
