"""Shared helpers of the controller tests (test_frames, test_control): random states, pinocchio ee acceleration."""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from ffplan.planner.model import momentum as mo


def random_state(robot, rng, zero_momentum=True, speed=0.5):
    """(qfull, v, base, q, qd): a random pose, joint rates uniform in +-speed [rad/s], the base twist
    of zero momentum (or random)."""
    base = robot.random_base(rng)
    q = robot.random_q(rng)
    qd = rng.uniform(-speed, speed, robot.n)
    vb = mo.base_rate_map(robot, q) @ qd if zero_momentum else rng.uniform(-0.3, 0.3, robot.nb)
    return robot.qfull(base, q), np.concatenate([vb, qd]), base, q, qd


def ee_classical_acc(robot, qf, v, a):
    """The end effector's classical acceleration in W (pinocchio). Shape (6,)."""
    d = robot.model.createData()
    pin.forwardKinematics(robot.model, d, qf, v, a)
    pin.updateFramePlacements(robot.model, d)
    return pin.getFrameClassicalAcceleration(robot.model, d, robot.ee_id, pin.LOCAL_WORLD_ALIGNED).vector
