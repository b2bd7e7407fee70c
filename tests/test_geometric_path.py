"""Joint paths of the baselines (ffplan.planner.baselines.geometric_path): Hermite paths by arc length."""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.baselines.geometric_path import (
    check_limits,
    hermite_derivative,
    hermite_path,
    hermite_point,
    resample_hermite,
)
from ffplan.planner.model.robot import get_robot

TOL_ARC = 1e-10           # arc length of a polynomial path by 6-point Gauss-Legendre [rad]


def _circle(K):
    """A quarter circle of radius 1 in the (q1, q2) plane as Hermite data on K segments."""
    sig = np.linspace(0, 1, K + 1)
    a = 0.5 * np.pi * sig
    Q = np.stack([np.cos(a), np.sin(a)], 1)
    D = 0.5 * np.pi * np.stack([-np.sin(a), np.cos(a)], 1)
    return Q, D


def test_hermite_path_point_and_tangent_are_consistent():
    Q, D = _circle(40)
    path = hermite_path("circle", Q, D, {"x": 1})
    assert path.kind == "circle" and path.info == {"x": 1}
    assert path.length == pytest.approx(0.5 * np.pi, abs=1e-6)    # the Hermite arc is nearly a circle
    for s in np.linspace(0.05, path.length - 0.05, 7):
        h = 1e-6
        fd = (path.point(s + h) - path.point(s - h)) / (2 * h)
        assert np.allclose(fd, path.tangent(s), atol=1e-6)
        assert np.linalg.norm(path.tangent(s)) == pytest.approx(1.0)
    assert np.allclose(path.point(0.0), Q[0]) and np.allclose(path.point(path.length), Q[-1])
    line = hermite_path("line", np.array([[0.0, 0], [1, 0], [2, 0]]), np.full((3, 2), [2.0, 0]))
    assert line.length == pytest.approx(2.0, abs=TOL_ARC)


def test_resample_keeps_the_spline_and_limits_are_checked():
    Q, D = _circle(8)
    Qn, Dn = resample_hermite(Q, D, 16)
    assert np.allclose(Qn[::2], Q) and np.allclose(Dn[::2], D)
    h = 1 / 8
    mid = hermite_point(Q[3], Q[4], D[3], D[4], h, 0.5)
    assert np.allclose(Qn[7], mid) and np.allclose(Dn[7], hermite_derivative(Q[3], Q[4], D[3], D[4], h, 0.5))
    r = get_robot("planar2")
    inside = check_limits(r, np.zeros((3, 2)))
    assert inside["joint_limits_ok"] and inside["joint_limit_margin_rad"] > 0
    assert not check_limits(r, np.array([[r.upper[0] + 0.1, 0.0]]))["joint_limits_ok"]
