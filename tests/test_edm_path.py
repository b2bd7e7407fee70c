"""The EDM path (ffplan.planner.baselines.edm_path): joint rates in null(z2), or least disturbance."""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.baselines.edm_path import edm_path, null_basis
from ffplan.planner.baselines.task import BaselineTask, task_from_problem
from ffplan.planner.baselines.time_law import half_sine
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import get_robot

PROBLEM = "planar3-edm"
PAPER_LIKE_GOAL = {"goal": {"ee_position": [0.69, 0.88]}}
TANGENTIAL_GOAL = {"goal": {"ee_position": [1.30, 0.90]}}
TOL_NULL = 1e-8           # |z2 qd| / |qd| at the knots of the resolved-rate EDM path [-]
TOL_GOAL = 1e-8           # end-effector error at the end of the path [m]


@pytest.fixture(scope="module")
def paper_task():
    return task_from_problem(PROBLEM, PAPER_LIKE_GOAL)


def test_edm_rates_lie_in_null_z2(paper_task):
    """Resolved-rate EDM path: every knot rate is in null(z2(q)) and the path ends at F."""
    path = edm_path(paper_task, method="resolved-rate")
    t, q, qd = half_sine(path, paper_task.T, 100)
    r = paper_task.robot
    worst = 0.0
    for qk, vk in zip(q[1:-1], qd[1:-1]):
        worst = max(worst, float(np.linalg.norm(mo.edm_matrix(r, qk) @ vk) / np.linalg.norm(vk)))
    print(f"\nmax |z2 qd| / |qd| at the knots: {worst:.2e}")
    assert worst < TOL_NULL
    assert np.linalg.norm(r.ee_local(q[-1]) - paper_task.goal_local) < TOL_GOAL
    assert path.info["joint_limits_ok"]


def test_edm_path_invalid_inputs():
    r = get_robot("planar3")
    q0 = np.array([0.6, 1.2, 0.9])
    at_start = BaselineTask(r, q0=q0, goal=r.ee_local(q0))
    with pytest.raises(InvalidRequestError):
        edm_path(at_start)
    with pytest.raises(InvalidRequestError) as e:
        edm_path(BaselineTask(r, q0=q0, goal=[1.0, 0.5]), method="zigzag")
    assert e.value.field == "edm.method"


def test_null_basis_is_orthonormal_and_annihilated():
    r = get_robot("planar3")
    z2 = mo.edm_matrix(r, [0.6, 1.2, 0.9])
    V = null_basis(z2)
    assert V.shape == (3, 2)
    assert np.allclose(V.T @ V, np.eye(2)) and np.abs(z2 @ V).max() < 1e-14
