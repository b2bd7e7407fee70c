"""Numeric free-floating / free-flying quantities with pinocchio (docs/physics.md).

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
    Only the blocks needed are read from crba's upper triangle (the seeds and the
    simulations evaluate Z at every integration stage).
    """
    M = pin.crba(robot.model, robot.data, _qf(robot, q))
    nb = robot.nb
    A = M[:nb, :nb].copy()
    lower = _TRIL[nb]
    A[lower] = A.T[lower]
    return -np.linalg.solve(A, M[:nb, nb:])


_TRIL = {3: np.tril_indices(3, -1), 6: np.tril_indices(6, -1)}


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


def _rows(robot: Robot, J: np.ndarray, rows: str) -> np.ndarray:
    """Rows of a 6-row LOCAL_WORLD_ALIGNED Jacobian (see :func:`generalized_jacobian`)."""
    if robot.planar:
        return J[[0, 1]] if rows == "position" else J[[0, 1, 5]]
    return J[:3] if rows == "position" else J


def generalized_jacobian(robot: Robot, q, base=None, rows: str = "position") -> np.ndarray:
    """J* = J_q + J_b Z (eq. 20-21), end-effector velocity in W from joint rates.

    ``rows``: ``"position"`` (planar (2, n), spatial (3, n)) or ``"full"``
    (planar ``[vx, vy, wz]`` (3, n), spatial ``[v; w]`` (6, n)).
    With ``base=None`` the base is at the origin of W (the paper's ^0 J*).
    """
    J = _frame_jacobian(robot, q, base)
    return _rows(robot, J[:, robot.nb:] + J[:, : robot.nb] @ base_rate_map(robot, q), rows)


def fixed_base_jacobian(robot: Robot, q, rows: str = "position", base=None) -> np.ndarray:
    """The ordinary (fixed-spacecraft) Jacobian J_q, same row convention as J*.

    ``base``: the held base pose (default the origin of W); J_q in W turns with it.
    """
    return _rows(robot, _frame_jacobian(robot, q, base)[:, robot.nb:], rows)


def task_jacobian(robot: Robot, q, base=None, *, free_floating: bool = True,
                  rows: str = "position") -> np.ndarray:
    """The end-effector Jacobian of a motion mode: J* (free-floating, the base moves by
    momentum) or J_q (free-flying, the jets hold the base). Shape as :func:`generalized_jacobian`."""
    if free_floating:
        return generalized_jacobian(robot, q, base, rows)
    return fixed_base_jacobian(robot, q, rows, base)


def singularity_rows(robot: Robot) -> str:
    """Rows of J* whose rank loss is a dynamic singularity (eq. 23).

    planar2 (n = 2): position; planar3: position; spatial (n >= 6): full.
    """
    return "position" if robot.planar or robot.n < 6 else "full"


def sigma_min(robot: Robot, q, *, free_floating: bool = True, rows: str | None = None) -> float:
    """Smallest singular value of the Jacobian whose rank loss matters [m/rad for position rows].

    Free-floating: J* (a dynamic singularity when 0, eq. 23); free-flying: the
    fixed-base J_q.  ``rows`` default :func:`singularity_rows`; base at the origin of W
    (the singular values do not depend on the base pose).
    """
    J = task_jacobian(robot, q, free_floating=free_floating, rows=rows or singularity_rows(robot))
    return float(np.linalg.svd(J, compute_uv=False)[-1])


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


def ee_cm_vector(robot: Robot, q) -> np.ndarray:
    """``p_E - c`` in the base frame (base at the origin of W) [m]. Shape (2,) planar or (3,)."""
    qf = _qf(robot, q)
    c = pin.centerOfMass(robot.model, robot.data, qf)
    pin.framesForwardKinematics(robot.model, robot.data, qf)
    d = robot.data.oMf[robot.ee_id].translation - c
    return d[: robot.ee_dim].copy()


def ee_cm_distance(robot: Robot, q) -> float:
    """R(q) = |p_E - c|, independent of the base pose (Sec. VI-F) [m]."""
    return float(np.linalg.norm(ee_cm_vector(robot, q)))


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
