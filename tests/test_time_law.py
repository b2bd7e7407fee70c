"""The half-sine time law of the baselines (ffplan.planner.baselines.time_law)."""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.baselines.straight_path import straight_path
from ffplan.planner.baselines.task import task_from_problem
from ffplan.planner.baselines.time_law import half_sine, half_sine_rate_ratio, knot_fidelity
from ffplan.planner.errors import InvalidRequestError

PROBLEM = "planar3-edm"
PAPER_LIKE_GOAL = {"goal": {"ee_position": [0.69, 0.88]}}
TANGENTIAL_GOAL = {"goal": {"ee_position": [1.30, 0.90]}}
TOL_GOAL = 1e-8           # end-effector error of a baseline at T [m]
TOL_TIME_LAW = 1e-9       # half-sine speed profile, relative [-]
TOL_FD = 1e-5             # knot rates vs finite differences of the knot positions (relative) [-]


@pytest.fixture(scope="module")
def paper_task():
    return task_from_problem(PROBLEM, PAPER_LIKE_GOAL)


def test_half_sine_time_law(paper_task):
    path = straight_path(paper_task)
    T, N = paper_task.T, 100
    t, q, qd = half_sine(path, T, N)
    L = path.length
    speed = np.linalg.norm(qd, axis=1)
    expect = np.pi * L / (2 * T) * np.sin(np.pi * t / T)
    np.testing.assert_allclose(speed, expect, rtol=TOL_TIME_LAW, atol=1e-12)
    assert speed[0] == 0 and speed[-1] == 0
    np.testing.assert_allclose(q[0], paper_task.q0, atol=1e-15)
    assert np.linalg.norm(paper_task.robot.ee_local(q[-1]) - paper_task.goal_local) < TOL_GOAL
    # knot rates are the time derivative of the knot positions (central differences of q(t))
    h = 1e-6
    for k in (10, 37, 50, 81):
        tp, tm = t[k] + h, t[k] - h
        sp = L * (1 - np.cos(np.pi * tp / T)) / 2
        sm = L * (1 - np.cos(np.pi * tm / T)) / 2
        fd = (path.point(sp) - path.point(sm)) / (2 * h)
        np.testing.assert_allclose(qd[k], fd, rtol=TOL_FD, atol=1e-9)


def test_knot_fidelity_and_rate_ratio(paper_task):
    """A straight joint line timed with many knots is followed by its Hermite interpolant; the
    estimated rate ratio matches the knots' own."""
    r = paper_task.robot
    path = straight_path(paper_task)
    t, q, qd = half_sine(path, paper_task.T, 100)
    assert knot_fidelity(r, path, t, q, qd, paper_task.T) < 1e-6
    vl = np.where(r.velocity_limit > 0, r.velocity_limit, np.inf)
    D = np.repeat((q[-1] - q[0])[None], 3, 0)
    Q = q[0] + np.linspace(0, 1, 3)[:, None] * (q[-1] - q[0])
    assert half_sine_rate_ratio(r, Q, D, paper_task.T) == pytest.approx(float(np.max(np.abs(qd) / vl)), rel=1e-6)
    with pytest.raises(InvalidRequestError):
        half_sine(path, paper_task.T, 1)
