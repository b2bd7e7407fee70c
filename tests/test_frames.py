"""Frame kinematics of the controllers (ffplan.planner.sim.frames) against pinocchio."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from kin_util import ee_classical_acc, random_state

from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import get_robot
from ffplan.planner.sim.frames import (
    FrameKinematics,
    base_rows,
    ee_rows,
    free_floating_drift,
    pose_error,
    split_state,
)

TOL_DYN = 1e-8        # accelerations vs pin.aba [rad/s^2, m/s^2]
SEED = 8
ROBOTS = ("planar2", "planar3", "spatial6", "spatial7")


@pytest.mark.parametrize("name", ROBOTS)
def test_free_floating_drift_is_jstar_dot_qd(name):
    """ee acceleration under aba = J* qdd + drift (drift = Jd* qd from the controller's helper)."""
    robot = get_robot(name)
    rng = np.random.default_rng(SEED + 2)
    kin = FrameKinematics(robot)
    worst = 0.0
    for _ in range(5):
        qf, v, base, q, qd = random_state(robot, rng)
        tau = rng.normal(size=robot.n)
        a = pin.aba(robot.model, robot.model.createData(), qf, v, np.concatenate([np.zeros(robot.nb), tau]))
        acc = ee_classical_acc(robot, qf, v, a)
        drift, _ = free_floating_drift(robot, kin, qf, q, qd)
        Js = mo.generalized_jacobian(robot, q, base, rows="full")
        rows = [0, 1, 5] if robot.planar else list(range(6))
        pred = Js @ a[robot.nb:] + drift[rows]
        worst = max(worst, float(np.max(np.abs(acc[rows] - pred))))
    assert worst < TOL_DYN


def test_rows_errors_and_state_split():
    p2, p3, s7 = get_robot("planar2"), get_robot("planar3"), get_robot("spatial7")
    assert ee_rows(p2) == [0, 1] and ee_rows(p3) == [0, 1, 5] and ee_rows(s7) == list(range(6))
    assert ee_rows(p3, orientation=False) == [0, 1] and base_rows(p2) == [0, 1, 5]
    R = lambda a: np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])  # noqa: E731
    e = pose_error(p3, np.array([1.0, 2, 0]), R(3.1), np.zeros(3), R(-3.1), [0, 1, 5])
    assert np.allclose(e, [1, 2, 6.2 - 2 * np.pi])                       # wrapped angle
    Rs = pin.exp3(np.array([0.1, -0.2, 0.3]))
    assert np.allclose(pose_error(s7, np.zeros(3), Rs, np.zeros(3), np.eye(3), list(range(6)))[3:],
                       [0.1, -0.2, 0.3])
    rng = np.random.default_rng(SEED)
    qf, v, _, q, qd = random_state(p3, rng)
    qs, qds = split_state(p3, qf, v)
    assert np.array_equal(qs, q) and np.array_equal(qds, qd)


@pytest.mark.parametrize("name", ("planar3", "spatial7"))
def test_frame_kinematics_matches_pinocchio(name):
    robot = get_robot(name)
    rng = np.random.default_rng(SEED + 1)
    qf, v, base, q, _ = random_state(robot, rng)
    kin = FrameKinematics(robot)
    kin.update(qf, v)
    p, _ = kin.ee_pose()
    assert np.allclose(p[: robot.ee_dim], robot.ee_position(base, q))
    assert np.allclose(kin.base_pose()[0][: 2], base[:2])
    J = kin.ee_jacobian()
    assert np.allclose(kin.ee_vel(), J @ v)
    Js = (J[:, robot.nb:] + J[:, : robot.nb] @ mo.base_rate_map(robot, q))
    assert np.allclose(Js[: robot.ee_dim], mo.generalized_jacobian(robot, q, base))
