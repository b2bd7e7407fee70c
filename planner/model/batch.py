"""Pinocchio quantities at many configurations at once: one C++ call per sample, the linear
algebra batched in numpy.

The seeds, the replay and the dense check evaluate the same few quantities at hundreds of
samples; calling :mod:`ffplan.planner.model.momentum` per sample spends most of its time in
Python (building the configuration, small ``numpy.linalg`` calls).  Here the configurations
are built for all samples in one numpy expression, pinocchio runs once per sample and the
small solves / SVDs run batched.  Results agree with the per-sample functions to rounding
(tests/test_batch.py).

For a planar arm (revolute joints about +-z, joint placements turned about +z only) the end
effector's frame Jacobian and ``p_E - c``
with the base at the origin are closed-form numpy over pinocchio's placements and inertias
(:func:`_planar_jacobians`), as :func:`base_frame_points` is forward kinematics in numpy.

Shapes: ``Q`` (K, n) joint angles [rad], ``bases`` (K, 3|7) base poses (None: the base at the
origin of W).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ffplan.planner.model.kept import RobotResults
from ffplan.planner.model.momentum import singularity_rows
from ffplan.planner.model.robot import Robot

__all__ = ["qfull_batch", "base_rate_maps", "base_twists", "ee_positions", "coms", "ee_cm_vectors",
           "task_jacobians", "sigma_mins", "sigma_mins_and_ee_cm", "reduced_torques",
           "inverse_dynamics", "joint_origins", "base_frame_points"]


def qfull_batch(robot: Robot, bases, Q) -> np.ndarray:
    """pinocchio configurations of K samples (quaternions normalised; ``bases`` None: the base
    at the origin, the same numbers as the identity pose given for each). Shape (K, nq)."""
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    if bases is None:                         # one identity row, broadcast
        out = np.empty((len(Q), robot.nbq + Q.shape[1]))
        out[:, :robot.nbq] = _identity_configuration(robot)
        out[:, robot.nbq:] = Q
        return out
    return np.column_stack([_base_configurations(robot, np.atleast_2d(np.asarray(bases, dtype=float))), Q])


_IDENTITY = RobotResults(1)      # the identity base's configuration per robot


def _identity_configuration(robot: Robot) -> np.ndarray:
    """pinocchio's base configuration of the identity pose (read-only, kept per robot). Shape (1, 4|7)."""
    def compute():
        out = _base_configurations(robot, robot.identity_base()[None])
        out.flags.writeable = False
        return out
    return _IDENTITY.fetch(robot, "identity", compute)


def _base_configurations(robot: Robot, B: np.ndarray) -> np.ndarray:
    """pinocchio's base configurations of base poses ``B`` (K, 3|7). Shape (K, 4|7)."""
    if robot.planar:
        return np.column_stack([B[:, 0], B[:, 1], np.cos(B[:, 2]), np.sin(B[:, 2])])
    quat = B[:, 3:7] / np.linalg.norm(B[:, 3:7], axis=1, keepdims=True)
    return np.column_stack([B[:, :3], quat])


BLOCK_CACHE = 8      # crba results kept per robot (the last ones asked for): the margin trigger's
                     # pass at a plan's dense samples outlives the torque check's and the replay's
                     # passes (one per level) until the dense check asks for those samples again
SIGMA_CACHE = 4      # sigma_mins results kept per robot (the last ones asked for)
EIG_FLOOR = 1e-8     # sigma_mins: below this x the largest eigenvalue of J J^T, the SVD decides [-]


_LAST_BLOCKS = RobotResults(BLOCK_CACHE)
_LAST_SIGMAS = RobotResults(SIGMA_CACHE)


def _samples_key(A: np.ndarray) -> tuple:
    """The exact key of a float sample array: its shape and bytes (C order)."""
    A = np.ascontiguousarray(A, dtype=float)
    return A.shape, A.tobytes()


def _mass_blocks(robot: Robot, QF) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``A = M_bb`` (K, nb, nb) symmetric, ``B = M_bq`` (K, nb, n), ``M`` (K, nv, nv, upper
    triangle) from crba, and the base rate maps ``Z = -A^-1 B`` (K, nb, n).  The last
    :data:`BLOCK_CACHE` results asked for per robot are kept (:data:`_LAST_BLOCKS`, read-only arrays):
    the singularity-margin trigger asks for sigma_min at a solution's dense samples and the
    dense check, after the replay, for the torques there, a seed's check for sigma_min at its
    base motion's stage times, and one crba pass serves both."""
    QF = np.ascontiguousarray(QF, dtype=float)
    key = _samples_key(QF)
    hit = _LAST_BLOCKS.get(robot, key)
    if hit is not None:
        return hit
    out = _kept_rows(robot, QF)
    if out is None:
        out = _crba_blocks(robot, QF)
    for a in out:
        a.flags.writeable = False
    _LAST_BLOCKS.put(robot, key, out)
    return out


def _kept_rows(robot: Robot, QF: np.ndarray) -> tuple | None:
    """The blocks of :func:`_mass_blocks` at ``QF`` (K, nq) from a kept pass whose every m-th
    configuration is ``QF``'s, to the bit (the knots among a plan's dense samples: the torque
    check's knots after the margin trigger's pass; pinocchio's results per sample do not depend
    on the batch), else None."""
    K = len(QF)
    if K < 2:
        return None
    for (shape, raw), blocks in reversed(_LAST_BLOCKS.items(robot)):
        M = shape[0]
        if shape[1:] != QF.shape[1:] or M <= K or (M - 1) % (K - 1):
            continue
        m = (M - 1) // (K - 1)
        if np.array_equal(np.frombuffer(raw, dtype=float).reshape(shape)[::m], QF):
            return tuple(np.ascontiguousarray(b[::m]) for b in blocks)
    return None


def _symmetric(U: np.ndarray) -> np.ndarray:
    """Symmetric matrices from their upper triangles (crba fills only those). Shape (K, m, m)."""
    S = U.copy()
    i, j = _upper_indices(U.shape[-1])
    S[:, j, i] = U[:, i, j]
    return S


@functools.lru_cache(maxsize=None)
def _upper_indices(m: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.triu_indices(m, 1)``, kept per size (building them costs more than using them)."""
    i, j = np.triu_indices(m, 1)
    i.flags.writeable = False
    j.flags.writeable = False
    return i, j


def _crba_blocks(robot: Robot, QF) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    nb, model, data, crba = robot.nb, robot.model, robot.data, pin.crba
    # one array from the list of pinocchio's results: cheaper than assigning each into an empty one
    M = np.array([crba(model, data, qf) for qf in QF]).reshape(len(QF), model.nv, model.nv)
    A = _symmetric(M[:, :nb, :nb])
    B = M[:, :nb, nb:]
    return A, B, M, _neg_solve(A, B)


# the adjugate of a 3 x 3 matrix a (row-major a0 .. a8): adj_ij = a[L1] a[L2] - a[R1] a[R2] at 3 i + j
_ADJ3 = tuple(np.array(v) for v in ([4, 2, 1, 5, 0, 2, 3, 1, 0], [8, 7, 5, 6, 8, 3, 7, 6, 4],
                                    [5, 1, 2, 3, 2, 0, 4, 0, 1], [7, 8, 4, 8, 6, 5, 6, 7, 3]))


def _neg_solve(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``-A^-1 B`` for the stacked ``A`` (K, m, m) and ``B`` (K, m, n): the adjugate over the
    determinant for m = 3 (a planar base: cheaper than LAPACK's batched LU at this size, the
    same to rounding, tests/test_batch.py), else LAPACK.  Each row's result depends on that
    row alone (a block whose determinant is 0 or not finite goes to LAPACK by itself, which
    raises on a singular one), as :func:`_kept_rows` needs. Shape (K, m, n)."""
    if A.shape[1:] != (3, 3) or not len(A):
        return -np.linalg.solve(A, B)
    F = A.reshape(len(A), 9)
    l1, l2, r1, r2 = _ADJ3
    C = F[:, l1] * F[:, l2] - F[:, r1] * F[:, r2]
    det = (F[:, 0] * C[:, 0] + F[:, 1] * C[:, 3]) + F[:, 2] * C[:, 6]
    ok = np.abs(det) > 0
    X = np.matmul(C.reshape(len(A), 3, 3), B)
    if ok.all():
        X /= -det[:, None, None]
        return X
    X[ok] /= -det[ok, None, None]
    X[~ok] = -np.linalg.solve(A[~ok], B[~ok])  # LAPACK says which is singular
    return X


def base_rate_maps(robot: Robot, Q) -> np.ndarray:
    """Z = -A^-1 B at each sample (base twist, LOCAL frame, from joint rates). Shape (K, nb, n)."""
    return _mass_blocks(robot, qfull_batch(robot, None, Q))[3]


def base_twists(robot: Robot, Q, QD) -> np.ndarray:
    """Zero-momentum base twists ``Z(q) qd`` (LOCAL frame). Shape (K, nb)."""
    return np.einsum("kij,kj->ki", base_rate_maps(robot, Q), np.atleast_2d(QD))


def ee_positions(robot: Robot, bases, Q) -> np.ndarray:
    """End-effector positions in W [m]. Shape (K, 2|3)."""
    QF = qfull_batch(robot, bases, Q)
    out = np.empty((len(QF), robot.ee_dim))
    model, data, fid, d = robot.model, robot.data, robot.ee_id, robot.ee_dim
    for k, qf in enumerate(QF):
        pin.forwardKinematics(model, data, qf)
        out[k] = pin.updateFramePlacement(model, data, fid).translation[:d]
    return out


def coms(robot: Robot, bases, Q) -> np.ndarray:
    """System centres of mass in W [m]. Shape (K, 3)."""
    QF = qfull_batch(robot, bases, Q)
    return np.array([pin.centerOfMass(robot.model, robot.data, qf) for qf in QF])


def ee_cm_vectors(robot: Robot, Q) -> np.ndarray:
    """``p_E - c`` in the base frame (base at the origin of W) [m]: in closed form for a
    :func:`_planar_arm`, else pinocchio per sample. Shape (K, 2|3)."""
    arm = _planar_arm(robot)
    if arm is not None:
        return _planar_jacobians(arm, np.atleast_2d(np.asarray(Q, dtype=float)), True)[1]
    QF = qfull_batch(robot, None, Q)
    out = np.empty((len(QF), robot.ee_dim))
    model, data, fid, d = robot.model, robot.data, robot.ee_id, robot.ee_dim
    for k, qf in enumerate(QF):
        c = pin.centerOfMass(model, data, qf)          # runs the forward kinematics
        out[k] = (pin.updateFramePlacement(model, data, fid).translation - c)[:d]
    return out


def _row_index(robot: Robot, rows: str) -> list[int]:
    if robot.planar:
        return [0, 1] if rows == "position" else [0, 1, 5]
    return [0, 1, 2] if rows == "position" else list(range(6))


def task_jacobians(robot: Robot, Q, bases=None, *, free_floating: bool = True,
                   rows: str = "position") -> np.ndarray:
    """J* (free-floating) or the fixed-base J_q (free-flying) at each sample, rows as
    :func:`ffplan.planner.model.momentum.generalized_jacobian`. Shape (K, m, n)."""
    return _task_jacobians(robot, Q, bases, free_floating, rows, False)[0]


def _task_jacobians(robot: Robot, Q, bases, free_floating: bool, rows: str,
                    ee_cm: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`task_jacobians` and, with ``ee_cm``, :func:`ee_cm_vectors` from the same pass
    over the samples (the same numbers; ``bases`` must then be None).  The frame Jacobians
    with the base at the origin of a :func:`_planar_arm` are in closed form for all samples at
    once (:func:`_planar_jacobians`, pinocchio's to rounding), the others pinocchio's per
    sample; ``Z`` is pinocchio's (crba, :func:`base_rate_maps`)."""
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    arm = _planar_arm(robot) if bases is None else None
    if arm is not None:                   # the rows asked for only
        J, V = _planar_jacobians(arm, Q, ee_cm, _row_index(robot, rows))
    else:
        J, V = _pinocchio_jacobians(robot, qfull_batch(robot, bases, Q), ee_cm)
        J = J[:, _row_index(robot, rows)]
    nb = robot.nb
    if not free_floating:
        return J[:, :, nb:], V
    Z = base_rate_maps(robot, Q)
    return J[:, :, nb:] + J[:, :, :nb] @ Z, V


def _pinocchio_jacobians(robot: Robot, QF, ee_cm: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """pinocchio's end-effector frame Jacobians (LOCAL_WORLD_ALIGNED, shape (K, 6, nv)) at the
    configurations ``QF`` and, with ``ee_cm``, ``p_E - c`` (shape (K, 2|3))."""
    model, data, fid = robot.model, robot.data, robot.ee_id
    J = np.empty((len(QF), 6, model.nv))
    if not ee_cm:
        for k, qf in enumerate(QF):
            J[k] = pin.computeFrameJacobian(model, data, qf, fid, pin.LOCAL_WORLD_ALIGNED)
        return J, None
    P, C = np.empty((len(QF), 3)), np.empty((len(QF), 3))
    for k, qf in enumerate(QF):
        J[k] = pin.computeFrameJacobian(model, data, qf, fid, pin.LOCAL_WORLD_ALIGNED)
        C[k] = pin.centerOfMass(model, data, qf)          # runs the forward kinematics
        P[k] = pin.updateFramePlacement(model, data, fid).translation
    return J, (P - C)[:, :robot.ee_dim]


@dataclass(frozen=True)
class _PlanarArm:
    """A planar robot's arm as :func:`_planar_jacobians` reads it (:func:`_planar_arm`), per arm
    joint (pinocchio index 2, 3, ...): parent index, placement in the parent (angle about z
    [rad], xy offset [m]), axis sign (+1: about +z), whether it moves the end effector, its
    body's mass [kg] and xy centre of mass in the joint frame [m]; the end effector's joint and
    xy offset in it; the base body's mass and xy centre of mass; the total mass [kg]."""

    parents: tuple
    angles: tuple
    offsets: tuple
    signs: tuple
    moves_ee: tuple
    masses: tuple
    levers: tuple
    ee_joint: int
    ee_offset: np.ndarray
    base_mass: float
    base_lever: np.ndarray
    total_mass: float
    nv: int


_PLANAR_ARMS = RobotResults(1)            # per robot: (its _PlanarArm or None,)
PLANAR_AXIS_TOL = 1e-12    # a joint axis / placement this close to z (in-plane) takes the planar path [-]


def _planar_arm(robot: Robot) -> _PlanarArm | None:
    """The :class:`_PlanarArm` of a planar robot whose base joint sits at the origin of its
    parent and whose arm joints are revolute about z with placements rotated about z only (every
    planar robot shipped), else None (pinocchio per sample); read once per robot (its model
    taken as fixed once loaded, as :class:`~ffplan.planner.model.kept.RobotResults`)."""
    return _PLANAR_ARMS.fetch(robot, "arm", lambda: (_read_planar_arm(robot) if robot.planar else None,))[0]


def _read_planar_arm(robot: Robot) -> _PlanarArm | None:
    """The :class:`_PlanarArm` of ``robot`` from its model, None when it has none (:func:`_planar_arm`)."""
    model = robot.model
    motions = _axis_motions(robot)
    if motions is None or robot.nb != 3:
        return None
    signs = []
    for col, w, _ in motions:
        if w is None or np.abs(w[:2]).max() > PLANAR_AXIS_TOL or abs(abs(w[2]) - 1.0) > PLANAR_AXIS_TOL:
            return None
        signs.append(float(np.sign(w[2])))
    if [col for col, _, _ in motions] != list(range(len(motions))):
        return None
    joints = range(2, model.njoints)
    angles = []
    for i in joints:
        Rp = np.asarray(model.jointPlacements[i].rotation)
        if (np.abs(Rp[2, :2]).max() > PLANAR_AXIS_TOL or np.abs(Rp[:2, 2]).max() > PLANAR_AXIS_TOL
                or abs(Rp[2, 2] - 1.0) > PLANAR_AXIS_TOL):          # a turn about +z only (not mirrored)
            return None
        angles.append(float(np.arctan2(Rp[1, 0], Rp[0, 0])))
    if not model.jointPlacements[1].isIdentity():
        return None
    f = model.frames[robot.ee_id]
    support = set(model.supports[f.parentJoint])
    inert = [model.inertias[i] for i in range(model.njoints)]
    return _PlanarArm(parents=tuple(model.parents[i] for i in joints), angles=tuple(angles),
                      offsets=tuple(np.array(model.jointPlacements[i].translation[:2]) for i in joints),
                      signs=tuple(signs), moves_ee=tuple(i in support for i in joints),
                      masses=tuple(inert[i].mass for i in joints),
                      levers=tuple(np.array(inert[i].lever[:2]) for i in joints), ee_joint=f.parentJoint,
                      ee_offset=np.array(f.placement.translation[:2]), base_mass=inert[1].mass,
                      base_lever=np.array(inert[1].lever[:2]), total_mass=sum(x.mass for x in inert[1:]),
                      nv=model.nv)


def _planar_fk(arm: _PlanarArm, Q: np.ndarray) -> tuple[dict, dict, np.ndarray, np.ndarray]:
    """Each joint frame's origin x, y [m] (by joint index, 1: the base at the origin, a float
    where it does not depend on ``Q``, else shape (K,)) and the ``cos``, ``sin`` of its world
    angle (shape (n, K), row ``j - 2`` for joint ``j``) of a :class:`_PlanarArm` at joint
    angles ``Q``: the angles first (parents come before their children), their cos and sin in
    one call each."""
    K, n = len(Q), len(arm.parents)
    th = np.empty((n, K))
    for j, (par, ang, sg) in enumerate(zip(arm.parents, arm.angles, arm.signs), start=2):
        np.add((0.0 if par == 1 else th[par - 2]) + ang, sg * Q[:, j - 2], out=th[j - 2])
    C, S = np.cos(th), np.sin(th)
    px, py = {1: 0.0}, {1: 0.0}
    for j, (par, off) in enumerate(zip(arm.parents, arm.offsets), start=2):
        c, s = (1.0, 0.0) if par == 1 else (C[par - 2], S[par - 2])
        px[j], py[j] = px[par] + (c * off[0] - s * off[1]), py[par] + (s * off[0] + c * off[1])
    return px, py, C, S


PLANAR_ROWS = (0, 1, 2, 3, 4, 5)    # the frame Jacobian's rows vx vy vz wx wy wz


def _planar_jacobians(arm: _PlanarArm, Q: np.ndarray, ee_cm: bool,
                      rows=PLANAR_ROWS) -> tuple[np.ndarray, np.ndarray | None]:
    """pinocchio's end-effector frame Jacobian (LOCAL_WORLD_ALIGNED, rows vx vy vz wx wy wz,
    those of ``rows`` only, shape (K, len(rows), nv)) of a :class:`_PlanarArm` with the base at
    the origin, and with ``ee_cm`` ``p_E - c`` (shape (K, 2)), in closed form for all samples at
    once: the world angle of each joint frame is its parent's plus the placement's angle plus
    ``sign q``, the joint origin its parent's plus the offset rotated by the parent's angle; a
    joint moving the end effector has the column ``sign (-(y_E - y_j), x_E - x_j, 0, 0, 0, 1)``,
    the base's vx, vy, wz the columns ``e_x``, ``e_y`` and ``(-y_E, x_E, 0, 0, 0, 1)`` (its
    origin at the origin of W)."""
    K = len(Q)
    px, py, C, S = _planar_fk(arm, Q)
    e = arm.ee_joint
    c, s = (1.0, 0.0) if e == 1 else (C[e - 2], S[e - 2])
    ox, oy = arm.ee_offset
    xe, ye = px[e] + (c * ox - s * oy), py[e] + (s * ox + c * oy)
    J = np.zeros((K, len(rows), arm.nv))
    for i, r in enumerate(rows):
        if r == 0:
            J[:, i, 0], J[:, i, 2] = 1.0, -ye
        elif r == 1:
            J[:, i, 1], J[:, i, 2] = 1.0, xe
        elif r == 5:
            J[:, i, 2] = 1.0
    for j, (sg, moves) in enumerate(zip(arm.signs, arm.moves_ee), start=2):
        if moves:
            for i, r in enumerate(rows):
                if r == 0:
                    J[:, i, j + 1] = -sg * (ye - py[j])
                elif r == 1:
                    J[:, i, j + 1] = sg * (xe - px[j])
                elif r == 5:
                    J[:, i, j + 1] = sg
    if not ee_cm:
        return J, None
    return J, _planar_ee_cm(arm, px, py, C, S, xe, ye)


def _planar_ee_cm(arm: _PlanarArm, px: dict, py: dict, C: np.ndarray, S: np.ndarray, xe, ye) -> np.ndarray:
    """``p_E - c`` [m] of :func:`_planar_jacobians` from :func:`_planar_fk`'s frames: every
    link's centre of mass at once, their mass-weighted sum joint by joint. Shape (K, 2)."""
    n = len(arm.masses)
    m = np.array(arm.masses)[:, None]
    lx, ly = (np.array([lv[k] for lv in arm.levers])[:, None] for k in (0, 1))
    X, Y = np.empty(C.shape), np.empty(C.shape)
    for j in range(2, n + 2):
        X[j - 2], Y[j - 2] = px[j], py[j]
    MX, MY = m * (X + (C * lx - S * ly)), m * (Y + (S * lx + C * ly))
    cx, cy = arm.base_mass * arm.base_lever[0], arm.base_mass * arm.base_lever[1]
    for k in range(n):
        cx, cy = cx + MX[k], cy + MY[k]
    return np.stack([xe - cx / arm.total_mass, ye - cy / arm.total_mass], axis=1)


def sigma_mins(robot: Robot, Q, *, free_floating: bool = True, rows: str | None = None) -> np.ndarray:
    """Smallest singular value of the mode's Jacobian at each sample (rows default
    :func:`ffplan.planner.model.momentum.singularity_rows`) [m/rad]. Shape (K,).

    The last :data:`SIGMA_CACHE` results per robot are kept under the samples' exact bytes,
    the mode and the rows (:data:`_LAST_SIGMAS`; a copy is returned): the singularity-margin
    trigger on a solution and the dense check on its plan ask for the same samples."""
    Q = np.ascontiguousarray(np.atleast_2d(np.asarray(Q, dtype=float)))
    rows = rows or singularity_rows(robot)
    key = (_samples_key(Q), bool(free_floating), rows)
    hit = _LAST_SIGMAS.get(robot, key)
    if hit is None:
        hit = _sigma_mins(robot, Q, free_floating, rows)
        hit.flags.writeable = False
        _LAST_SIGMAS.put(robot, key, hit)
    return hit.copy()


def sigma_mins_and_ee_cm(robot: Robot, Q, *, free_floating: bool = True,
                         rows: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(sigma_mins(robot, Q, ...), ee_cm_vectors(robot, Q))`` in one pass over the samples
    (a seed's check needs both at its samples). Shapes (K,), (K, 2|3)."""
    Q = np.ascontiguousarray(np.atleast_2d(np.asarray(Q, dtype=float)))
    rows = rows or singularity_rows(robot)
    J, V = _task_jacobians(robot, Q, None, free_floating, rows, True)
    sig = _smallest_singular_values(J)
    kept = sig.copy()
    kept.flags.writeable = False
    _LAST_SIGMAS.put(robot, (_samples_key(Q), bool(free_floating), rows), kept)
    return sig, V


def _sigma_mins(robot: Robot, Q: np.ndarray, free_floating: bool, rows: str) -> np.ndarray:
    return _smallest_singular_values(task_jacobians(robot, Q, free_floating=free_floating, rows=rows))


def _smallest_singular_values(J: np.ndarray) -> np.ndarray:
    """The smallest singular value of each of the Jacobians ``J`` (K, m, n). Shape (K,)."""
    if J.shape[1] > J.shape[2]:                  # more rows than joints: J J^T is singular
        return np.linalg.svd(J, compute_uv=False)[:, -1]
    # sqrt of the least eigenvalue of J J^T (m x m, symmetric), 3x faster than the SVD of J;
    # its rounding, ~1e-16 ||J||^2 on the eigenvalue, matters only near sigma = 0, where the
    # samples below EIG_FLOOR x ||J||^2 are taken from the SVD instead (tests/test_batch.py)
    S = J @ np.swapaxes(J, 1, 2)
    lo, hi = _least_and_largest(S)
    out = np.sqrt(np.maximum(lo, 0.0))
    small = lo <= EIG_FLOOR * hi
    if small.any():
        out[small] = np.linalg.svd(J[small], compute_uv=False)[:, -1]
    return out


def _least_and_largest(S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The least and the largest eigenvalue of each symmetric ``S`` (K, m, m): for m = 2 in closed
    form, ``(a + c) / 2 -+ hypot((a - c) / 2, b)`` (cheaper than LAPACK's batched call; both
    round to ~1e-16 of the largest), else LAPACK's. Shapes (K,), (K,)."""
    if S.shape[1] != 2:
        lam = np.linalg.eigvalsh(S)
        return lam[:, 0], lam[:, -1]
    a, b, c = S[:, 0, 0], S[:, 0, 1], S[:, 1, 1]
    mid, rad = 0.5 * (a + c), np.hypot(0.5 * (a - c), b)
    return mid - rad, mid + rad


def reduced_torques(robot: Robot, Q, QD, QDD, *, at=None) -> np.ndarray:
    """Free-floating joint torques ``H* qdd + c*`` (base unactuated, zero momentum) [N m].

    Equivalent to :func:`ffplan.planner.model.momentum.reduced_inertia` /
    :func:`~ffplan.planner.model.momentum.reduced_bias` per sample.  ``at``: the sample of
    ``Q, QD`` (shape (K, n)) each row of ``QDD`` (shape (R, n)) is taken at, shape (R,) (a
    state with several accelerations, the knots shared by two intervals: one crba pass per
    state); default one row per sample. One batched RNEA (:func:`inverse_dynamics`) at the
    rows' accelerations with the base's at zero gives the rest. Shape (R, n).
    """
    Q, QD, QDD = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (Q, QD, QDD))
    QF = qfull_batch(robot, None, Q)
    Z = _mass_blocks(robot, QF)[3]
    nb = robot.nb
    V = np.concatenate([np.einsum("kij,kj->ki", Z, QD), QD], axis=1)
    if at is not None:
        QF, V, Z = QF[at], V[at], Z[at]
    # RNEA with the base acceleration 0: r = M [0; qdd] + h = [B qdd + h_b; Mqq qdd + h_q]; the
    # unactuated base takes a_b = -A^-1 r_b, so tau = r_q + B^T a_b = r_q + Z^T r_b (= H* qdd + c*)
    acc = np.zeros((len(QDD), nb + QDD.shape[1]))
    acc[:, nb:] = QDD
    r = inverse_dynamics(robot, QF, V, acc)
    return r[:, nb:] + np.einsum("kji,kj->ki", Z, r[:, :nb])


_POOLS = RobotResults(1)          # per robot: the pinocchio ModelPool of inverse_dynamics


def inverse_dynamics(robot: Robot, QF, V, A) -> np.ndarray:
    """pinocchio's RNEA ``M(q) a + h(q, v)`` at configurations ``QF`` (K, nq), velocities ``V``
    and accelerations ``A`` (K, nv), all samples in one call (``pin.rneaInParallel`` on one
    thread, over a ModelPool kept per robot: cheaper than a Python loop of per-sample calls,
    the same to rounding; threads share the pool's one Data, safely since pinocchio's call
    holds the GIL, tests/test_batch.py). Shape (K, nv)."""
    QF, V, A = (np.ascontiguousarray(a, dtype=float) for a in (QF, V, A))
    nv, K = robot.model.nv, len(QF)
    tau = np.empty((nv, K), order="F")
    if K:
        pool = _POOLS.fetch(robot, "pool", lambda: pin.ModelPool(robot.model, 1))
        pin.rneaInParallel(1, pool, QF.T, V.T, A.T, tau)
    return tau.T


def joint_origins(robot: Robot, bases, Q, full: bool = False) -> np.ndarray:
    """World positions of the arm's joint origins and the end effector [m]: the points of
    :func:`ffplan.planner.model.geometry.arm_segments`. Shape (K, n + 1, 2|3); ``full``: all
    three coordinates also for a planar robot, shape (K, n + 1, 3)."""
    QF = qfull_batch(robot, bases, Q)
    model, data, fid = robot.model, robot.data, robot.ee_id
    d = 3 if full else robot.ee_dim
    out = np.empty((len(QF), robot.n + 1, d))
    for k, qf in enumerate(QF):
        pin.forwardKinematics(model, data, qf)
        for i, j in enumerate(range(2, model.njoints)):
            out[k, i] = data.oMi[j].translation[:d]
        out[k, -1] = pin.updateFramePlacement(model, data, fid).translation[:d]
    return out


_AXIS_MOTIONS = RobotResults(1)           # per robot: (its _axis_motions or None,)


def _axis_motions(robot: Robot) -> list | None:
    """Per arm joint ``(q column, rotation axis or None, translation axis or None)`` when every
    arm joint is a 1-DoF revolute or prismatic one (pinocchio's motion subspace ``S``), else None;
    read once per robot (its model taken as fixed once loaded, as
    :class:`~ffplan.planner.model.kept.RobotResults`)."""
    return _AXIS_MOTIONS.fetch(robot, "motions", lambda: (_read_axis_motions(robot),))[0]


def _read_axis_motions(robot: Robot) -> list | None:
    model = robot.model
    nq0, out = model.joints[1].nq, []
    for i in range(2, model.njoints):
        j = model.joints[i]
        if j.nq != 1 or j.nv != 1:
            return None
        jd = j.createData()
        j.calc(jd, pin.neutral(model))
        v, w = np.asarray(jd.S, dtype=float).ravel()[:3], np.asarray(jd.S, dtype=float).ravel()[3:]
        if np.any(v) == np.any(w):          # a helical (or degenerate) joint
            return None
        out.append((j.idx_q - nq0, w if np.any(w) else None, v if np.any(v) else None))
    return out


def _rotations(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rodrigues: rotations by ``angles`` [rad] (K,) about the unit ``axis``. Shape (K, 3, 3)."""
    x, y, z = axis
    Kx = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    s, c = np.sin(angles)[:, None, None], np.cos(angles)[:, None, None]
    return np.eye(3) + s * Kx + (1.0 - c) * (Kx @ Kx)


def base_frame_points(robot: Robot, Q) -> np.ndarray:
    """The points of :func:`joint_origins` in the base frame (base at the origin), all three
    coordinates [m]: forward kinematics in numpy over pinocchio's joint placements and axes,
    all samples at once (arms of revolute / prismatic joints; others by :func:`joint_origins`).
    Shape (K, n + 1, 3)."""
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    motions = _axis_motions(robot)
    if motions is None:
        return joint_origins(robot, None, Q, full=True)
    model, K = robot.model, len(Q)
    R = {1: np.broadcast_to(np.eye(3), (K, 3, 3))}
    p = {1: np.zeros((K, 3))}
    for i, (col, w, v) in zip(range(2, model.njoints), motions):
        par, pl = model.parents[i], model.jointPlacements[i]
        p[i] = p[par] + R[par] @ pl.translation
        Ri = R[par] @ pl.rotation
        if w is not None:
            R[i] = Ri @ _rotations(w, Q[:, col])
        else:
            R[i], p[i] = Ri, p[i] + np.einsum("kij,j,k->ki", Ri, v, Q[:, col])
    f = model.frames[robot.ee_id]
    ee = p[f.parentJoint] + R[f.parentJoint] @ f.placement.translation
    return np.stack([p[i] for i in range(2, model.njoints)] + [ee], axis=1)
