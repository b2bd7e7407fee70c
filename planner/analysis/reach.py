"""Reachable radii of the end effector (paper Sec. VI-F): the one computation behind the
reachable shell of the PIW analysis (:mod:`ffplan.planner.analysis.piw`) and the goal check
of a problem (:mod:`ffplan.planner.problem.reach`).

``R(q)`` is the end effector's distance from a centre that does not move with the joints:

* ``about="cm"`` — the system CM (free-floating: ``R(q) = |p_E - c|`` does not depend on
  the base attitude, so the end effector can reach exactly the shell
  ``R_min <= |x - c| <= R_max`` about the CM; the PIW is this interval minus the widened
  PDW).  Samples are evaluated on the Virtual Manipulator (vectorised);
* ``about="mount"`` — the arm mount, the origin of the first manipulator joint (free-flying:
  the jets hold the base, so the arm reaches about its mount).

Planar robots measure in the plane.  :func:`reachable_radii` returns ``(min R, max R)`` over
a joint box (:func:`ffplan.planner.analysis.jacobians.joint_box`): samples (a
:data:`GRID_POINTS`-per-axis grid for two joints, else ``n_samples`` uniform samples of a
seeded RNG), then a bounded local refinement of the smallest and of the largest sample
(:func:`ffplan.planner.analysis.zero_set.bounded_extremum`, on pinocchio's R of one
configuration).  The joint box is connected and R continuous, so the reachable radii are one
interval.  Results are memoised in a :class:`ReachCache` (default :data:`DEFAULT_REACH_CACHE`)
keyed by the robot model's numbers, so a model changed in memory never reuses another
model's radii.
"""
from __future__ import annotations

import hashlib
import threading

import numpy as np
import pinocchio as pin

from ffplan.planner.analysis.jacobians import joint_box
from ffplan.planner.analysis.vm import VirtualManipulator
from ffplan.planner.analysis.zero_set import bounded_extremum
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model.robot import Robot

__all__ = ["ABOUT", "N_SAMPLES", "GRID_POINTS", "radius_functions", "reachable_radii",
           "model_fingerprint", "ReachCache", "DEFAULT_REACH_CACHE"]

ABOUT = ("cm", "mount")
N_SAMPLES = 20000        # uniform joint samples (robots with more than two joints)
GRID_POINTS = 201        # grid per axis for two-joint robots


def _mount_radius(robot: Robot):
    """Scalar ``|p_E - p_mount|`` [m] with the base at the identity (pinocchio)."""
    model, data = robot.model, robot.data
    base = robot.identity_base()
    k = robot.ee_dim

    def radius(q) -> float:
        pin.framesForwardKinematics(model, data, robot.qfull(base, q))
        return float(np.linalg.norm(data.oMf[robot.ee_id].translation[:k] - data.oMi[2].translation[:k]))
    return radius


def _cm_radius(robot: Robot):
    """Scalar ``|p_E - c|`` [m] (pinocchio; equals the VM's radius)."""
    model, data = robot.model, robot.data
    base = robot.identity_base()
    k = robot.ee_dim

    def radius(q) -> float:
        qf = robot.qfull(base, q)
        pin.framesForwardKinematics(model, data, qf)
        c = pin.centerOfMass(model, data, qf, False)
        return float(np.linalg.norm(data.oMf[robot.ee_id].translation[:k] - c[:k]))
    return radius


def radius_functions(robot: Robot, about: str = "cm"):
    """``(R_many, R_one)``: R of joint samples, shape (K, n) -> (K,), and of one q -> float [m]."""
    if about not in ABOUT:
        raise InvalidRequestError(f"unknown reach centre {about!r}", field="about", value=about,
                                  allowed=" | ".join(ABOUT))
    if about == "cm":
        vm = VirtualManipulator.from_robot(robot)
        return vm.radius, _cm_radius(robot)
    one = _mount_radius(robot)
    return (lambda Q: np.array([one(q) for q in np.atleast_2d(Q)])), one


def _samples(robot: Robot, lo, hi, n_samples: int, seed: int) -> np.ndarray:
    """Joint samples in the box. Shape (K, n)."""
    if robot.n == 2:
        g = np.linspace(lo, hi, GRID_POINTS)
        return np.stack(np.meshgrid(g[:, 0], g[:, 1], indexing="ij"), -1).reshape(-1, 2)
    return np.random.default_rng(seed).uniform(lo, hi, size=(n_samples, robot.n))


def _compute(robot: Robot, joint_range: str, about: str, n_samples: int,
             seed: int) -> tuple[float, float]:
    lo, hi = joint_box(robot, joint_range)
    many, one = radius_functions(robot, about)
    Q = _samples(robot, lo, hi, n_samples, seed)
    R = many(Q)
    _, rmin = bounded_extremum(one, Q[np.argmin(R)], lo, hi, sign=1.0)
    _, rmax = bounded_extremum(one, Q[np.argmax(R)], lo, hi, sign=-1.0)
    return float(min(R.min(), rmin)), float(max(R.max(), rmax))


def model_fingerprint(robot: Robot) -> str:
    """Hash of what R(q) depends on: inertias, joint types, placements and limits, the
    end-effector frame and the root joint."""
    m = robot.model
    h = hashlib.sha256(robot.root.encode())
    for i in range(m.njoints):
        inertia = m.inertias[i]
        for a in (inertia.mass, inertia.lever, inertia.inertia, m.jointPlacements[i].homogeneous):
            h.update(np.asarray(a, dtype=float).tobytes())
        h.update(m.joints[i].shortname().encode())
    frame = m.frames[robot.ee_id]
    for a in (m.lowerPositionLimit, m.upperPositionLimit, frame.placement.homogeneous):
        h.update(np.asarray(a, dtype=float).tobytes())
    h.update(str(int(frame.parentJoint if hasattr(frame, "parentJoint") else frame.parent)).encode())
    return h.hexdigest()


class ReachCache:
    """Memo of :func:`reachable_radii` results (thread-safe), keyed by the model's numbers
    (:func:`model_fingerprint`), the joint range, the centre and the sampling."""

    def __init__(self):
        self._memo: dict = {}
        self._lock = threading.Lock()

    def get(self, robot: Robot, joint_range: str, about: str, n_samples: int,
            seed: int) -> tuple[float, float]:
        """The radii, computed on the first request of a key."""
        key = (model_fingerprint(robot), joint_range, about, int(n_samples), int(seed))
        with self._lock:
            hit = self._memo.get(key)
        if hit is None:
            hit = _compute(robot, joint_range, about, int(n_samples), int(seed))
            with self._lock:
                self._memo[key] = hit
        return hit

    def __len__(self) -> int:
        with self._lock:
            return len(self._memo)

    def clear(self) -> None:
        """Forget every result."""
        with self._lock:
            self._memo.clear()


DEFAULT_REACH_CACHE = ReachCache()


def reachable_radii(robot: Robot, joint_range: str = "full", n_samples: int = N_SAMPLES,
                    seed: int = 0, *, about: str = "cm",
                    cache: ReachCache | None = None) -> tuple[float, float]:
    """``(min R(q), max R(q))`` [m] over :func:`joint_box` ``(robot, joint_range)``.

    Args:
        joint_range: "limits" (the URDF limits) or "full" (revolute joints over [-pi, pi]).
        n_samples, seed: uniform samples and their RNG seed (robots with more than two joints;
            two-joint robots use a :data:`GRID_POINTS`-per-axis grid).
        about: "cm" (system CM, free-floating) or "mount" (arm mount, free-flying).
        cache: memo of results (default :data:`DEFAULT_REACH_CACHE`).
    """
    joint_box(robot, joint_range)                    # validates joint_range
    return (DEFAULT_REACH_CACHE if cache is None else cache).get(robot, joint_range, about,
                                                                 n_samples, seed)
