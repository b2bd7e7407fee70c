"""The Virtual Manipulator (VM) of a free-floating serial robot (paper Sec. IV-A, eqs. 1-5).

The VM is a fixed-base kinematic chain whose base, the *virtual ground* (VG),
is the system centre of mass (fixed in W under free-floating motion with zero
momentum) and whose end point coincides with the real end effector E.  Its
first link turns with the spacecraft (a spherical joint at the VG), the
others turn (or slide) with the real joints.

Construction from the pinocchio model's own bodies (body 0 = spacecraft,
bodies 1..n = links; ``M_k`` their masses, ``M`` the total):

* ``R_i`` — body-fixed vector from the CM ``C_i`` of body i to the joint
  ``J_i`` that carries body i+1 (``jointPlacements[i+1].translation - c_i``);
  for the last body, from ``C_n`` to E (the end-effector frame placement).
* ``L_i`` — body-fixed vector (in body i+1) from ``J_i`` to ``C_{i+1}``
  (``c_{i+1}``, plus the prismatic displacement).
* ``D_i = (sum_{k<=i} M_k / M) R_i``, ``H_i = (sum_{k<=i} M_k / M) L_i`` (eqs. 2-3),
  ``V_0 = D_0``, ``V_i = H_{i-1} + D_i`` (eq. 1), all fixed in body i.
* A prismatic VM joint slides ``P_i = (sum_{k<=i-1} M_k / M) T_i`` for a real
  slide ``T_i`` (eq. 5).

Then ``p_E = VG + sum_i Rot_i V_i`` where ``Rot_i`` is body i's attitude in W
(``Rot_0`` the spacecraft's).  This is an identity of the CM definition, so
it holds for any configuration; under free-floating motion VG is constant,
which is what makes the VM useful.

Everything here is vectorised over a leading batch axis (numpy only).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ffplan.planner.errors import RobotError
from ffplan.planner.model.robot import Robot

log = logging.getLogger(__name__)

_AXES = {"X": np.array([1.0, 0, 0]), "Y": np.array([0, 1.0, 0]), "Z": np.array([0, 0, 1.0])}


def _joint_kind(jm):
    """``("revolute"|"prismatic", unit axis (3,))`` of a 1-DOF pinocchio joint model."""
    name = jm.shortname()
    if name in ("JointModelRX", "JointModelRY", "JointModelRZ"):
        return "revolute", _AXES[name[-1]]
    if name in ("JointModelPX", "JointModelPY", "JointModelPZ"):
        return "prismatic", _AXES[name[-1]]
    if name == "JointModelRevoluteUnaligned":
        a = np.asarray(jm.axis, dtype=float)
        return "revolute", a / np.linalg.norm(a)
    if name == "JointModelPrismaticUnaligned":
        a = np.asarray(jm.axis, dtype=float)
        return "prismatic", a / np.linalg.norm(a)
    raise RobotError(f"the Virtual Manipulator does not support joint type {name}",
                     field="robot.urdf", value=name,
                     allowed="revolute (bounded) or prismatic manipulator joints")


def rodrigues(axis, angle):
    """Rotation matrices about a fixed unit ``axis`` by ``angle`` [rad]. Shape (K, 3, 3)."""
    angle = np.asarray(angle, dtype=float).reshape(-1)
    kx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    s = np.sin(angle)[:, None, None]
    c = np.cos(angle)[:, None, None]
    return np.eye(3)[None] + s * kx[None] + (1 - c) * (kx @ kx)[None]


def quat_to_rot(quat) -> np.ndarray:
    """Rotation matrices from quaternions in pinocchio's xyzw layout. Shape (K, 3, 3)."""
    qq = np.atleast_2d(np.asarray(quat, dtype=float))
    qq = qq / np.linalg.norm(qq, axis=1, keepdims=True)
    x, y, z, w = qq.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], axis=1)


@dataclass
class VirtualManipulator:
    """Virtual Manipulator of a serial free-floating robot (eqs. 1-5).

    Attributes:
        robot_name: name of the robot it was built from.
        planar: True for a planar root joint (end points are 2-D).
        masses: body masses [kg], spacecraft first. Shape (n+1,).
        mass_ratio: ``sum_{k<=i} M_k / M``. Shape (n+1,) (last entry 1).
        R: the paper's ``R_i`` in body i [m]. Shape (n+1, 3).
        L: the paper's ``L_i`` in body i+1 at zero joint displacement [m]. Shape (n, 3).
        D, H: eqs. 2-3 [m]. Shapes (n+1, 3), (n, 3).
        V: VM link vectors ``V_i`` in body i at zero displacement [m]. Shape (n+1, 3).
        joint_kind: "revolute" | "prismatic" per joint. Length n.
        joint_axis: joint axes in the child body frame. Shape (n, 3).
        placement_rot: rotation of joint i's frame in its parent body. Shape (n, 3, 3).
        prismatic_ratio: VM slide per real slide (eq. 5), per joint (0 for revolute). Shape (n,).
        vg: virtual ground = system CM in W [m]. Shape (3,).
        joint_trans: real joint origins in their parent body [m]. Shape (n, 3).
        ee_trans: end-effector frame origin in the last body [m]. Shape (3,).
    """

    robot_name: str
    planar: bool
    masses: np.ndarray
    mass_ratio: np.ndarray
    R: np.ndarray
    L: np.ndarray
    D: np.ndarray
    H: np.ndarray
    V: np.ndarray
    joint_kind: list
    joint_axis: np.ndarray
    placement_rot: np.ndarray
    prismatic_ratio: np.ndarray
    vg: np.ndarray
    joint_trans: np.ndarray
    ee_trans: np.ndarray

    @property
    def n(self) -> int:
        """Number of manipulator joints."""
        return len(self.joint_kind)

    # --- construction -----------------------------------------------------------
    @classmethod
    def from_robot(cls, robot: Robot, base0=None, q0=None, vg=None) -> "VirtualManipulator":
        """Build the VM from ``robot.model`` (its inertias, joint placements, ee frame).

        The virtual ground is ``vg`` if given, else the system CM for the start
        state ``(base0, q0)`` (defaults: the base at the origin of W, i.e. W is
        the base frame at t = 0, and ``q0 = 0`` clipped to the joint limits).

        Raises :class:`RobotError` for a non-serial chain, an end-effector frame
        not on the last body, or an unsupported joint type.
        """
        m = robot.model
        nj = m.njoints            # universe, root (spacecraft), links
        for j in range(2, nj):
            if m.parents[j] != j - 1:
                raise RobotError("the Virtual Manipulator needs a serial chain",
                                 field="robot.urdf", value=str(robot.urdf_path),
                                 allowed="every joint's parent is the previous joint")
        ee_parent = m.frames[robot.ee_id].parentJoint
        if ee_parent != nj - 1:
            raise RobotError("the end-effector frame is not on the last link",
                             field="robot.ee_frame", value=robot.ee_frame,
                             allowed=f"a frame attached to joint {m.names[nj - 1]}")
        bodies = list(range(1, nj))      # spacecraft + links
        masses = np.array([m.inertias[j].mass for j in bodies])
        levers = np.array([np.asarray(m.inertias[j].lever, dtype=float) for j in bodies])
        ratio = np.cumsum(masses) / masses.sum()
        nb = len(bodies)
        R = np.empty((nb, 3))
        for i in range(nb - 1):
            R[i] = np.asarray(m.jointPlacements[bodies[i] + 1].translation) - levers[i]
        R[-1] = np.asarray(m.frames[robot.ee_id].placement.translation) - levers[-1]
        L = levers[1:].copy()
        D = ratio[:, None] * R
        H = ratio[:-1, None] * L
        V = D.copy()
        V[1:] += H
        kinds, axes, rots = [], [], []
        for j in range(2, nj):
            k, a = _joint_kind(m.joints[j])
            kinds.append(k)
            axes.append(a)
            rots.append(np.asarray(m.jointPlacements[j].rotation, dtype=float))
        pr = np.array([ratio[i] if k == "prismatic" else 0.0 for i, k in enumerate(kinds)])
        if vg is None:
            b0 = robot.identity_base() if base0 is None else base0
            qq0 = np.clip(np.zeros(robot.n), robot.lower, robot.upper) if q0 is None else q0
            vg = robot.com(b0, qq0)
        vg = np.asarray(vg, dtype=float).reshape(-1)
        if vg.shape not in ((2,), (3,)):
            raise RobotError("the virtual ground must be a 2-D or 3-D point", field="vg",
                             value=vg.tolist(), allowed="shape (2,) or (3,) [m]")
        vg = np.concatenate([vg, np.zeros(3 - len(vg))])
        jt = np.array([np.asarray(m.jointPlacements[j].translation, dtype=float) for j in range(2, nj)])
        return cls(robot_name=robot.name, planar=robot.planar, masses=masses, mass_ratio=ratio,
                   R=R, L=L, D=D, H=H, V=V, joint_kind=kinds, joint_axis=np.array(axes),
                   placement_rot=np.array(rots), prismatic_ratio=pr, vg=vg,
                   joint_trans=jt.reshape(-1, 3),
                   ee_trans=np.asarray(m.frames[robot.ee_id].placement.translation, dtype=float).copy())

    # --- kinematics ---------------------------------------------------------------
    def _base_rot(self, base_attitude, K):
        if self.planar:
            th = np.broadcast_to(np.asarray(base_attitude, dtype=float).reshape(-1), (K,))
            return rodrigues(_AXES["Z"], th)
        Rb = quat_to_rot(base_attitude)
        return np.broadcast_to(Rb, (K, 3, 3)) if len(Rb) == 1 else Rb

    def link_points(self, base_attitude, q, vg=None) -> np.ndarray:
        """VM joint points in W: VG, then the end of every V_i (the last one is E) [m].

        Args:
            base_attitude: planar theta [rad] (scalar or shape (K,)); spatial
                quaternion xyzw, shape (4,) or (K, 4).
            q: joint displacements [rad | m]. Shape (n,) or (K, n).
            vg: virtual ground [m] (default ``self.vg``). Shape (3,).

        Returns:
            Shape (K, n+2, 2|3), or (n+2, 2|3) for a single configuration.
        """
        q = np.asarray(q, dtype=float)
        single = q.ndim == 1
        Q = np.atleast_2d(q)
        K = len(Q)
        if Q.shape[1] != self.n:
            raise RobotError(f"q has {Q.shape[1]} joints, the VM {self.n}", field="q",
                             value=Q.shape[1], allowed=str(self.n))
        rot = np.array(self._base_rot(base_attitude, K))
        g = self.vg if vg is None else np.asarray(vg, dtype=float)
        pts = np.empty((K, self.n + 2, 3))
        pts[:, 0] = g
        p = pts[:, 0] + np.einsum("kab,b->ka", rot, self.V[0])
        pts[:, 1] = p
        for i in range(self.n):
            rot = rot @ self.placement_rot[i]
            vec = np.broadcast_to(self.V[i + 1], (K, 3))
            if self.joint_kind[i] == "revolute":
                rot = rot @ rodrigues(self.joint_axis[i], Q[:, i])
            else:
                vec = vec + self.prismatic_ratio[i] * Q[:, i, None] * self.joint_axis[i]
            p = p + np.einsum("kab,kb->ka", rot, vec)
            pts[:, i + 2] = p
        dim = 2 if self.planar else 3
        out = pts[..., :dim]
        return out[0] if single else out

    def fixed_base_end_point(self, base_pose, q) -> np.ndarray:
        """End effector of the REAL chain with the spacecraft held at ``base_pose`` [m].

        ``base_pose``: planar ``[x, y, theta]``, spatial ``[x, y, z, qx, qy, qz, qw]``.
        ``q``: shape (n,) or (K, n). Returns (2|3,) or (K, 2|3). (Fixed-spacecraft workspace.)
        """
        q = np.asarray(q, dtype=float)
        single = q.ndim == 1
        Q = np.atleast_2d(q)
        K = len(Q)
        b = np.asarray(base_pose, dtype=float)
        if self.planar:
            rot = np.array(self._base_rot(b[2], K))
            p = np.broadcast_to(np.array([b[0], b[1], 0.0]), (K, 3)).copy()
        else:
            rot = np.array(self._base_rot(b[3:7], K))
            p = np.broadcast_to(b[:3], (K, 3)).copy()
        for i in range(self.n):
            p = p + np.einsum("kab,b->ka", rot, self.joint_trans[i])
            rot = rot @ self.placement_rot[i]
            if self.joint_kind[i] == "revolute":
                rot = rot @ rodrigues(self.joint_axis[i], Q[:, i])
            else:
                p = p + np.einsum("kab,b->ka", rot, self.joint_axis[i]) * Q[:, i, None]
        p = p + np.einsum("kab,b->ka", rot, self.ee_trans)
        out = p[:, :2] if self.planar else p
        return out[0] if single else out

    def end_point(self, base_attitude, q, vg=None) -> np.ndarray:
        """VM end point = end effector in W under free-floating motion [m].

        Same arguments as :meth:`link_points`. Shape (2|3,) or (K, 2|3).
        """
        pts = self.link_points(base_attitude, q, vg=vg)
        return pts[..., -1, :]

    def reach_vector(self, q) -> np.ndarray:
        """``p_E - c`` in the spacecraft frame [m] (VM with identity attitude, VG at 0).

        Shape (2|3,) or (K, 2|3). Its norm is ``R(q)`` of Sec. VI-F.
        """
        att = 0.0 if self.planar else np.array([0, 0, 0, 1.0])
        return self.end_point(att, q, vg=np.zeros(3))

    def radius(self, q) -> np.ndarray:
        """``R(q) = |p_E - c|`` [m], vectorised. Shape () or (K,)."""
        return np.linalg.norm(self.reach_vector(q), axis=-1)


def virtual_manipulator(robot: Robot, base0=None, q0=None, vg=None) -> VirtualManipulator:
    """Shorthand for :meth:`VirtualManipulator.from_robot`."""
    return VirtualManipulator.from_robot(robot, base0=base0, q0=q0, vg=vg)
