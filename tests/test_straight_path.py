"""The "arbitrary" baseline path (ffplan.planner.baselines.straight_path) and its fixed-base IK."""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.baselines.straight_path import GOAL_TOL_M, ik, straight_path
from ffplan.planner.baselines.task import BaselineTask, task_from_problem
from ffplan.planner.errors import InvalidRequestError, UnreachableGoalError
from ffplan.planner.model.robot import get_robot

PROBLEM = "planar3-edm"
PAPER_LIKE_GOAL = {"goal": {"ee_position": [0.69, 0.88]}}
TANGENTIAL_GOAL = {"goal": {"ee_position": [1.30, 0.90]}}


def test_straight_path_is_a_joint_line_to_an_ik_solution():
    task = task_from_problem(PROBLEM, PAPER_LIKE_GOAL)
    r = task.robot
    path = straight_path(task)
    qf = np.array(path.info["q_final"])
    assert np.linalg.norm(r.ee_local(qf) - task.goal_local) < 10 * GOAL_TOL_M
    assert path.length == pytest.approx(np.linalg.norm(qf - task.q0))
    for s in (0.0, 0.3 * path.length, path.length):
        assert np.allclose(path.point(s), task.q0 + s / path.length * (qf - task.q0))
    assert np.allclose(path.tangent(0.5), (qf - task.q0) / path.length)
    fixed = straight_path(task, q_final=qf + 0.01)
    assert np.allclose(fixed.info["q_final"], qf + 0.01)


def test_ik_and_its_errors():
    r = get_robot("planar3")
    q0 = np.array([0.6, 1.2, 0.9])
    goal = r.ee_local([0.2, 0.9, 0.4])
    q = ik(r, goal, q0)
    assert np.linalg.norm(r.ee_local(q) - goal) < GOAL_TOL_M
    with pytest.raises(UnreachableGoalError):
        straight_path(BaselineTask(r, q0=q0, goal=[5.0, 0.0]))
    with pytest.raises(InvalidRequestError):
        straight_path(BaselineTask(r, q0=q0, goal=r.ee_local(q0)), q_final=q0)
