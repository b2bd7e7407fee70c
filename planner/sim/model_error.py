"""Model error for the closed-loop simulations: a robot whose mass properties are off.

The plant keeps the true :class:`~ffplan.planner.model.robot.Robot`; the controller gets the
copy from :func:`perturbed_robot` (every body's mass and rotational inertia scaled, the
kinematics unchanged).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from ffplan.planner.model.robot import Robot

__all__ = ["perturbed_robot"]


def perturbed_robot(robot: Robot, fraction: float, rng: np.random.Generator | None = None,
                    signs=None) -> tuple[Robot, np.ndarray]:
    """A copy of ``robot`` whose mass properties are off by ``fraction``.

    Every body's mass and rotational inertia (about its own CM) are scaled by
    ``1 + fraction * s_j`` with ``s_j = +-1`` (``signs``, or random signs from
    ``rng``); the kinematics (link lengths, CM levers) are unchanged.  The
    plant keeps ``robot``; the controller gets the copy.

    Returns:
        ``(robot_copy, factors)`` with factors shape (number of bodies,).
    """
    model = pin.Model(robot.model)
    nbodies = model.njoints - 1
    if signs is None:
        rng = rng if rng is not None else np.random.default_rng(0)
        signs = rng.choice([-1.0, 1.0], size=nbodies)
    signs = np.asarray(signs, dtype=float).reshape(nbodies)
    factors = 1.0 + fraction * signs
    for j in range(1, model.njoints):
        inert = model.inertias[j]
        k = float(factors[j - 1])
        model.inertias[j] = pin.Inertia(inert.mass * k, inert.lever.copy(), inert.inertia * k)
    return Robot(name=f"{robot.name}~{fraction:g}", urdf_path=robot.urdf_path, root=robot.root,
                 ee_frame=robot.ee_frame, model=model), factors


# ----------------------------------------------------------------------------- kinematics helpers
