"""ffplan.planner.planning.metrics: goal errors and obstacle clearance of plan arrays (pinocchio)."""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from ffplan.planner.model.geometry import min_clearance
from ffplan.planner.planning.metrics import clearance, ee_orientation_error, goal_attitude_error
from ffplan.planner.problem.loading import load_problem


def _still(pr, N=4):
    r = pr.robot_model()
    t = np.linspace(0, pr.horizon.duration, N + 1)
    q = np.repeat(np.asarray(pr.start.q)[None], N + 1, axis=0)
    base = np.repeat(np.asarray(pr.start.base)[None], N + 1, axis=0)
    return r, t, q, np.zeros_like(q), base


def test_goal_attitude_error_planar_and_spatial():
    pr = load_problem("planar3-reach")
    r, t, q, qd, base = _still(pr)
    assert goal_attitude_error(pr, r, base) == pytest.approx(0.0, abs=1e-12)
    base[-1, 2] += 0.1
    assert goal_attitude_error(pr, r, base) == pytest.approx(0.1, abs=1e-12)
    ps = load_problem("spatial7-reach")
    r, t, q, qd, base = _still(ps)
    half = 0.05
    base[-1, 3:7] = [0, 0, math.sin(half), math.cos(half)]
    assert goal_attitude_error(ps, r, base) == pytest.approx(2 * half, abs=1e-9)


def test_ee_orientation_error_is_the_rotation_angle():
    pr = load_problem("spatial6-reach")
    r, t, q, qd, base = _still(pr)
    pin.framesForwardKinematics(r.model, r.data, r.qfull(base[-1], q[-1]))
    R = r.data.oMf[r.ee_id].rotation @ pin.exp3(np.array([0.0, 0.0, 0.2]))
    goal = pin.Quaternion(R).coeffs().tolist()
    pg = load_problem("spatial6-reach", {"goal": {"ee_orientation": goal}})
    assert ee_orientation_error(pg, r, base, q) == pytest.approx(0.2, abs=1e-9)


def test_clearance_at_knots_and_midpoints():
    pr = load_problem("planar3-reach")
    r, t, q, qd, base = _still(pr)
    assert clearance(pr, r, t, q, qd, base) == math.inf
    po = load_problem("planar3-reach", {"obstacles": [{"type": "sphere", "center": [1.5, 1.5],
                                                        "radius": 0.1}]})
    c = clearance(po, r, t, q, qd, base)
    assert c == pytest.approx(min_clearance(po.obstacles, r, base[0], q[0]), abs=1e-12) and c > 0
