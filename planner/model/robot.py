"""Robot models: a URDF, a root joint (``planar`` or ``free-flyer``) and an end-effector frame.

A :class:`Robot` wraps a ``pin.Model`` built with the root joint, with gravity
set to zero (the robot is in orbit; with URDF's default -9.81 m/s^2 momentum
would not be conserved).  Body 0 (the URDF's root link) is the spacecraft.

Configuration conventions used throughout ffplan:

* ``q`` — joint angles of the manipulator [rad]. Shape (n,).
* ``base`` — base pose in the inertial frame W.
  planar: ``[x, y, theta]`` [m, m, rad], shape (3,);
  free-flyer: ``[x, y, z, qx, qy, qz, qw]`` (pinocchio's layout), shape (7,).
* ``qfull`` — pinocchio configuration vector (planar: ``[x, y, cos, sin, q]``).
* ``v = [v_b; qd]`` — base twist in the base (LOCAL) frame then joint rates.
"""
from __future__ import annotations

import functools
import logging
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pinocchio as pin

from ffplan.planner.errors import (
    FrameNotFoundError,
    InertiaError,
    RobotError,
    UnknownRobotError,
    UnknownRootJointError,
    URDFNotFoundError,
)

from ffplan import problems as _problems_pkg

log = logging.getLogger(__name__)

# Shipped data: the ffplan.problems package. Robot paths in plan files are relative to its parent
# ("problems/robots/planar3.urdf"), the repository root in a checkout, the ffplan folder in a wheel.
PROBLEMS_DIR = Path(_problems_pkg.__file__).resolve().parent
DATA_ROOT = PROBLEMS_DIR.parent
ROBOTS_DIR = PROBLEMS_DIR / "robots"
ROOT_TYPES = ("planar", "free-flyer")


@dataclass
class Robot:
    """A free-floating / free-flying robot: pinocchio model plus ffplan's conventions."""

    name: str
    urdf_path: Path
    root: str
    ee_frame: str
    model: pin.Model = field(repr=False)

    def __post_init__(self):
        self.data = self.model.createData()
        self.ee_id = self.model.getFrameId(self.ee_frame)
        self.planar = self.root == "planar"
        self.nb = 3 if self.planar else 6          # base velocity dimension
        self.nbq = 4 if self.planar else 7         # base configuration dimension (pinocchio)
        self.n = self.model.nv - self.nb           # manipulator joints
        self.pose_dim = 3 if self.planar else 7    # ffplan base pose size
        self.ee_dim = 2 if self.planar else 3      # end-effector position size in W
        self.joint_names = [self.model.names[j] for j in range(2, self.model.njoints)]
        self.lower = np.array(self.model.lowerPositionLimit[self.nbq:], dtype=float)
        self.upper = np.array(self.model.upperPositionLimit[self.nbq:], dtype=float)
        self.velocity_limit = np.array(self.model.velocityLimit[self.nb:], dtype=float)
        self.effort_limit = np.array(self.model.effortLimit[self.nb:], dtype=float)
        self.total_mass = float(sum(inert.mass for inert in self.model.inertias))
        self.base_mass = float(self.model.inertias[1].mass)
        self.arm_mass = self.total_mass - self.base_mass

    # --- configuration helpers -------------------------------------------------
    def identity_base(self) -> np.ndarray:
        """The base pose at the origin of W. Shape (3,) or (7,)."""
        return np.zeros(3) if self.planar else np.array([0, 0, 0, 0, 0, 0, 1.0])

    def qfull(self, base, q) -> np.ndarray:
        """pinocchio configuration from ffplan base pose and joint angles. Shape (nq,)."""
        base = np.asarray(base, dtype=float)
        q = np.asarray(q, dtype=float)
        if self.planar:
            return np.concatenate([[base[0], base[1], np.cos(base[2]), np.sin(base[2])], q])
        return np.concatenate([base[:3], normalize_quaternion(base[3:7]), q])

    def split(self, qfull):
        """Inverse of :meth:`qfull`: ``(base, q)``."""
        qfull = np.asarray(qfull, dtype=float)
        if self.planar:
            return (np.array([qfull[0], qfull[1], np.arctan2(qfull[3], qfull[2])]),
                    qfull[4:].copy())
        return qfull[:7].copy(), qfull[7:].copy()

    def base_rotation(self, base) -> np.ndarray:
        """Rotation matrix of the base in W. Shape (3, 3)."""
        base = np.asarray(base, dtype=float)
        if self.planar:
            c, s = np.cos(base[2]), np.sin(base[2])
            return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        return pin.Quaternion(np.asarray(base[3:7])).normalized().toRotationMatrix()

    def random_q(self, rng: np.random.Generator, margin: float = 0.1) -> np.ndarray:
        """Uniform random joint angles inside the limits shrunk by ``margin`` [rad]."""
        return rng.uniform(self.lower + margin, self.upper - margin)

    def random_base(self, rng: np.random.Generator) -> np.ndarray:
        """A random base pose (position in a 1 m cube, uniform attitude)."""
        if self.planar:
            return np.array([*rng.uniform(-0.5, 0.5, 2), rng.uniform(-np.pi, np.pi)])
        quat = normalize_quaternion(rng.normal(size=4))       # attitude drawn before the position
        return np.concatenate([rng.uniform(-0.5, 0.5, 3), quat])

    def ee_position(self, base, q) -> np.ndarray:
        """End-effector position in W [m]. Shape (2,) planar or (3,)."""
        qf = self.qfull(base, q)
        pin.framesForwardKinematics(self.model, self.data, qf)
        return self.data.oMf[self.ee_id].translation[: self.ee_dim].copy()

    def ee_local(self, q) -> np.ndarray:
        """End-effector position in the base frame (the base at the origin of W) [m]. Shape (2|3,)."""
        return self.ee_position(self.identity_base(), q)

    def com(self, base, q) -> np.ndarray:
        """System centre of mass in W [m]. Shape (3,)."""
        return pin.centerOfMass(self.model, self.data, self.qfull(base, q)).copy()

    def base_attitude(self, base):
        """Planar: theta [rad] (float); spatial: quaternion xyzw, shape (4,)."""
        base = np.asarray(base, dtype=float)
        return float(base[2]) if self.planar else base[3:7].copy()

    def relpath(self) -> str:
        """URDF path relative to the repository root when inside it (plan JSON ``robot.urdf``)."""
        try:
            return str(self.urdf_path.resolve().relative_to(DATA_ROOT))
        except ValueError:
            return str(self.urdf_path.resolve())


def wrap_angle(a):
    """Angle(s) wrapped to [-pi, pi) [rad] (scalar or array)."""
    return (np.asarray(a, dtype=float) + np.pi) % (2 * np.pi) - np.pi


def normalize_quaternion(quat) -> np.ndarray:
    """``quat / |quat|`` (any layout; here pinocchio's xyzw). Shape (4,)."""
    quat = np.asarray(quat, dtype=float)
    return quat / np.linalg.norm(quat)


def normalize_base(robot: Robot, base) -> np.ndarray:
    """A copy of the base pose with its quaternion of unit norm (planar poses unchanged).

    Integrators call it after every stage: the quaternion rate of
    :func:`ffplan.planner.model.simulate.base_pose_rate` keeps the norm only to first order.
    """
    base = np.array(base, dtype=float)
    if not robot.planar:
        base[3:7] /= np.linalg.norm(base[3:7])
    return base


def attitude_distance(robot: Robot, base_a, base_b) -> float:
    """Angle between two base attitudes [rad] (planar: wrapped difference of theta)."""
    if robot.planar:
        return abs(float(wrap_angle(float(base_a[2]) - float(base_b[2]))))
    qa = normalize_quaternion(base_a[3:7])
    qb = normalize_quaternion(base_b[3:7])
    if np.dot(qa, qb) < 0:
        qb = -qb
    # 4 atan2(|qa - qb|, |qa + qb|) = 2 arccos|qa . qb|, without arccos' loss of precision near 0
    return 4.0 * float(np.arctan2(np.linalg.norm(qa - qb), np.linalg.norm(qa + qb)))


def _check_inertias(model: pin.Model, path: Path) -> None:
    for j in range(1, model.njoints):
        inert = model.inertias[j]
        name = model.names[j]
        if not inert.mass > 0:
            raise InertiaError(f"body of joint '{name}' in {path.name} has non-positive mass",
                               field=f"{name}.mass", value=float(inert.mass), allowed="> 0 kg",
                               hint="give every link an <inertial> with a positive mass")
        ev = np.linalg.eigvalsh(inert.inertia)
        if ev.min() <= 0:
            raise InertiaError(
                f"body of joint '{name}' in {path.name} has an inertia that is not positive definite",
                field=f"{name}.inertia", value=[float(e) for e in ev],
                allowed="eigenvalues > 0 kg m^2",
                hint="check ixx, iyy, izz and the products of inertia in the URDF")
        # triangle inequality of principal moments (physical realisability)
        e = np.sort(ev)
        if e[0] + e[1] < e[2] * (1 - 1e-9):
            raise InertiaError(
                f"body of joint '{name}' in {path.name} violates the triangle inequality of inertia",
                field=f"{name}.inertia", value=[float(x) for x in e],
                allowed="I1 + I2 >= I3 for the principal moments",
                hint="the inertia cannot belong to a real rigid body")


def load_robot(urdf: str | Path, root: str, ee_frame: str, name: str | None = None) -> Robot:
    """Build a :class:`Robot` from a URDF file.

    Raises :class:`URDFNotFoundError`, :class:`UnknownRootJointError`,
    :class:`FrameNotFoundError` or :class:`InertiaError`.
    """
    path = Path(urdf)
    if not path.is_absolute() and not path.exists():
        cand = DATA_ROOT / path
        if cand.exists():
            path = cand
    if not path.is_file():
        raise URDFNotFoundError(f"URDF file not found: {path}", field="robot.urdf", value=str(urdf),
                                allowed="an existing .urdf file",
                                hint=f"shipped robots live in {ROBOTS_DIR}")
    if root == "planar":
        jm = pin.JointModelPlanar()
    elif root == "free-flyer":
        jm = pin.JointModelFreeFlyer()
    else:
        raise UnknownRootJointError(f"unknown root joint {root!r}", field="robot.root", value=root,
                                    allowed=" | ".join(ROOT_TYPES))
    try:  # urdfdom writes its own parse errors to stderr; catch malformed XML first
        ElementTree.parse(path)
    except ElementTree.ParseError as exc:
        raise RobotError(f"URDF {path.name} is not well-formed XML: {exc}", field="robot.urdf",
                         value=str(urdf)) from exc
    try:
        model = pin.buildModelFromUrdf(str(path), jm)
    except (RuntimeError, ValueError) as exc:
        raise RobotError(f"cannot parse URDF {path}: {exc}", field="robot.urdf", value=str(urdf)) from exc
    model.gravity = pin.Motion.Zero()
    if not model.existFrame(ee_frame):
        frames = [f.name for f in model.frames]
        raise FrameNotFoundError(f"end-effector frame {ee_frame!r} not in {path.name}",
                                 field="robot.ee_frame", value=ee_frame,
                                 allowed=", ".join(frames[-8:]))
    for j in range(2, model.njoints):
        if model.joints[j].nv != 1:
            raise RobotError(f"joint '{model.names[j]}' has {model.joints[j].nv} DOF",
                             field="robot.urdf", value=str(path),
                             allowed="revolute or prismatic manipulator joints")
    _check_inertias(model, path)
    return Robot(name=name or path.stem, urdf_path=path, root=root, ee_frame=ee_frame, model=model)


@functools.lru_cache(maxsize=None)
def robot_catalog() -> dict:
    """The shipped robots: name -> {urdf, root, ee_frame, description}."""
    with open(ROBOTS_DIR / "robots.toml", "rb") as f:
        return tomllib.load(f)


@functools.lru_cache(maxsize=32)
def get_robot(name: str) -> Robot:
    """A shipped robot by name (cached). Raises :class:`UnknownRobotError`."""
    cat = robot_catalog()
    if name not in cat:
        raise UnknownRobotError(f"unknown robot {name!r}", field="robot", value=name,
                                allowed=", ".join(sorted(cat)))
    e = cat[name]
    return load_robot(ROBOTS_DIR / e["urdf"], e["root"], e["ee_frame"], name=name)
