"""Plans from joint trajectories (ffplan.planner.sim.joint_plans)."""
from __future__ import annotations

import numpy as np

from ffplan.planner.model.robot import get_robot
from ffplan.planner.model.simulate import free_floating
from ffplan.planner.sim.joint_plans import joint_plan, quintic_knots


def test_quintic_knots_rest_to_rest():
    t, q, qd = quintic_knots([0.0, 1.0], [1.0, -1.0], 2.0, 10)
    assert t.shape == (11,) and np.allclose(q[0], [0, 1]) and np.allclose(q[-1], [1, -1])
    assert not qd[0].any() and not qd[-1].any()
    assert np.allclose(qd[5], 1.875 / 2.0 * np.array([1.0, -2.0]))       # peak speed 15/8 at T/2


def test_joint_plan_replays_the_base():
    robot = get_robot("planar3")
    t, q, qd = quintic_knots([0.3, 0.8, 0.6], [-0.4, 1.4, -0.5], 2.0, 20)
    ff = joint_plan(robot, t, q, qd)
    assert ff.status == "solved" and ff.mode == "free-floating"
    ref = free_floating(robot, t, q, qd, robot.identity_base(), substeps=40)
    assert np.allclose(ff.base, ref.base) and np.allclose(ff.ee, ref.ee)
    assert ff.goal == {"ee_position": ff.ee[-1].tolist()}
    held = joint_plan(robot, t, q, qd, mode="free-flying", base0=[0.1, 0.2, 0.3])
    assert np.all(held.base == [0.1, 0.2, 0.3]) and np.allclose(held.ee[-1], robot.ee_position([0.1, 0.2, 0.3], q[-1]))
