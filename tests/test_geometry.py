"""Clearance geometry of the arm (ffplan.planner.model.geometry) against pinocchio placements."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from ffplan.planner.model.geometry import (
    arm_segments,
    min_clearance,
    mount_point,
    segment_distance,
    segments_distance,
)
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


DESCENT_SWEEPS = 300      # sweeps of the reference's exact coordinate descent
REF_TOL_M = 1e-9          # agreement with it [m]


def _descent_distance(a, b, p, r) -> float:
    """Reference: exact coordinate descent on the convex ``|a + s d1 - p - t d2|^2`` over
    ``[0, 1]^2`` (each step the clamped minimiser in one parameter), another algorithm than the
    closed-form candidates of ``segments_distance``."""
    d1, d2 = b - a, r - p
    s = t = 0.5
    for _ in range(DESCENT_SWEEPS):
        s = float(np.clip((p + t * d2 - a) @ d1 / max(d1 @ d1, 1e-300), 0, 1))
        t = float(np.clip((a + s * d1 - p) @ d2 / max(d2 @ d2, 1e-300), 0, 1))
    return float(np.linalg.norm(a + s * d1 - p - t * d2))


@pytest.mark.parametrize("d", [2, 3])
def test_segments_distance_equals_a_coordinate_descent(d):
    rng = np.random.default_rng(11 + d)
    for _ in range(40):
        a, b, p, r = rng.uniform(-1, 1, (4, d))
        if rng.random() < 0.2:
            r = p + 1e-3 * (r - p)                                 # near-degenerate segments too
        assert segments_distance(a, b, p, r) == pytest.approx(_descent_distance(a, b, p, r), abs=REF_TOL_M)


def test_capsule_distance_is_the_axis_distance_less_the_radius():
    cap = Obstacle(type="capsule", center=np.array([1.0, 1.0]), radius=0.25, half_axis=np.array([0.5, 0.0]))
    a, b = np.array([0.0, 0.0]), np.array([2.0, 0.0])
    assert segment_distance(cap, a, b) == pytest.approx(0.75, abs=TOL)          # parallel, 1 m apart
    assert cap.distance([2.0, 1.0]) == pytest.approx(np.hypot(0.5, 0.0) - 0.25, abs=TOL)   # past an end
    assert cap.distance([1.2, 1.1]) == pytest.approx(0.1 - 0.25, abs=TOL)        # inside
    crossing = Obstacle(type="capsule", center=np.array([1.0, 0.0]), radius=0.05, half_axis=np.array([0.0, 0.3]))
    assert segment_distance(crossing, a, b) == pytest.approx(-0.05, abs=TOL)     # the axis crosses the link
