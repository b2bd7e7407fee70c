"""Clearance geometry of the arm (ffplan.planner.model.geometry) against pinocchio placements."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from ffplan.planner.model.geometry import arm_segments, min_clearance, mount_point, segment_distance
from ffplan.planner.model.robot import get_robot
from ffplan.planner.problem.spec import Obstacle

TOL = 1e-12


def _sphere(c, r):
    return Obstacle(type="sphere", center=np.asarray(c, dtype=float), radius=float(r))


def test_segments_are_joint_origins_and_the_end_effector():
    r = get_robot("planar3")
    base, q = np.array([0.2, -0.1, 0.4]), np.array([0.3, -0.6, 0.9])
    S = arm_segments(r, base, q)
    assert S.shape == (3, 2, 2)
    pin.framesForwardKinematics(r.model, r.data, r.qfull(base, q))
    assert np.allclose(S[0, 0], r.data.oMi[2].translation[:2], atol=TOL)
    assert np.allclose(S[-1, 1], r.ee_position(base, q), atol=TOL)
    assert np.allclose(S[1:, 0], S[:-1, 1])
    assert np.allclose(mount_point(r, base), S[0, 0], atol=TOL)


def test_segment_distance_sphere_and_box():
    a, b = np.array([0.0, 0.0]), np.array([2.0, 0.0])
    assert segment_distance(_sphere([1.0, 1.0], 0.5), a, b) == pytest.approx(0.5, abs=TOL)
    assert segment_distance(_sphere([3.0, 0.0], 0.5), a, b) == pytest.approx(0.5, abs=TOL)   # the end
    assert segment_distance(_sphere([1.0, 0.1], 0.5), a, b) < 0               # intersecting
    assert segment_distance(_sphere([0.0, 1.0], 0.2), a, a) == pytest.approx(0.8, abs=TOL)   # a point
    box = Obstacle(type="box", center=np.array([1.0, 0.7]), half_extents=np.array([0.2, 0.2]))
    assert abs(segment_distance(box, a, b, step=0.001) - 0.5) < 1e-3
    r = get_robot("planar3")
    q = np.zeros(3)
    assert min_clearance([], r, r.identity_base(), q) == float("inf")
    S = arm_segments(r, r.identity_base(), q)
    far = _sphere(S[-1, 1] + [0.0, 1.0], 0.25)
    assert abs(min_clearance([far], r, r.identity_base(), q) - 0.75) < 1e-9
