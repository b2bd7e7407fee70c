"""Model error of the closed-loop simulations (ffplan.planner.sim.model_error)."""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import get_robot
from ffplan.planner.sim.model_error import perturbed_robot

TOL_KIN = 1e-9        # kinematics of the copy vs the original [m]


def test_perturbed_robot_scales_mass_properties_only():
    robot = get_robot("planar3")
    pr, f = perturbed_robot(robot, 0.05, np.random.default_rng(3))
    assert set(np.round(f, 12)) <= {0.95, 1.05}
    for j in range(1, robot.model.njoints):
        assert pr.model.inertias[j].mass == pytest.approx(robot.model.inertias[j].mass * f[j - 1], rel=1e-12)
        assert np.allclose(pr.model.inertias[j].inertia, robot.model.inertias[j].inertia * f[j - 1])
    assert robot.model.inertias[1].mass == 30.0            # the original is untouched
    rng = np.random.default_rng(4)
    q, base = robot.random_q(rng), robot.random_base(rng)
    assert np.allclose(pr.ee_position(base, q), robot.ee_position(base, q), atol=TOL_KIN)
    assert not np.allclose(mo.reduced_inertia(pr, q), mo.reduced_inertia(robot, q))
    _, f2 = perturbed_robot(robot, 0.05, np.random.default_rng(3))
    assert np.array_equal(f, f2)
