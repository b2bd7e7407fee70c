"""The OCP's exact segment-obstacle distances (ffplan.planner.ocp.segment_distance) against coal
and against brute-force dense point sampling, on seeded random segments."""
from __future__ import annotations

import casadi as ca
import coal
import numpy as np
import pytest

from ffplan.planner.ocp import segment_distance as sd
from ffplan.planner.problem.spec import Obstacle
from ffplan.planner.results.dense_check import segment_obstacle_distance

TOL_EXACT_M = 1e-9      # closed form vs coal on the same geometry [m]
CASES = 60              # seeded random segments per shape and dimension
BRUTE_POINTS = 20001    # points on a segment for the brute-force minimum


def _fun(kind: str, d: int) -> ca.Function:
    a, b, c, h = (ca.SX.sym(k, d) for k in "abch")
    expr = {"point": sd.point_sq(a, b, c), "box": sd.box_sq(a, b, c, h),
            "segment": sd.segment_sq(a, b, c, h)}[kind]
    return ca.Function(kind, [a, b, c, h], [expr])


def _brute_box(a, b, c, h):
    s = np.linspace(0.0, 1.0, BRUTE_POINTS)[:, None]
    p = a + s * (b - a)
    return float(np.min(np.sum(np.maximum(np.abs(p - c) - h, 0.0) ** 2, axis=1)))


def _segments(rng, d):
    """Random segments near the origin, some short, some axis-parallel (the degenerate pieces)."""
    for i in range(CASES):
        a = rng.uniform(-1, 1, d)
        b = a + rng.uniform(-1, 1, d) * (1e-3 if i % 10 == 0 else 1.0)
        if i % 7 == 0:
            b[1:] = a[1:]                       # parallel to the x axis
        yield a, b


@pytest.mark.parametrize("d", [2, 3])
def test_point_distance_equals_coal_sphere(d):
    f = _fun("point", d)
    rng = np.random.default_rng(10 + d)
    for a, b in _segments(rng, d):
        c, r = rng.uniform(-1, 1, d), rng.uniform(0.05, 0.3)
        o = Obstacle(type="sphere", center=c, radius=r)
        ref = segment_obstacle_distance(o, a, b)
        got = float(np.sqrt(float(f(a, b, c, np.zeros(d))))) - r
        assert abs(got - ref) < TOL_EXACT_M, (a, b, c, r)


@pytest.mark.parametrize("d", [2, 3])
def test_box_distance_equals_coal_and_brute_force(d):
    f = _fun("box", d)
    rng = np.random.default_rng(20 + d)
    outside = 0
    for a, b in _segments(rng, d):
        c, h = rng.uniform(-0.5, 0.5, d), rng.uniform(0.05, 0.4, d)
        got = float(f(a, b, c, h))
        assert got <= _brute_box(a, b, c, h) + 1e-15             # never above a point's value
        assert abs(got - _brute_box(a, b, c, h)) < 1e-6          # brute force is exact to 1/20000
        ref = segment_obstacle_distance(Obstacle(type="box", center=c, half_extents=h), a, b)
        if ref > 0:
            outside += 1
            assert abs(np.sqrt(got) - ref) < TOL_EXACT_M, (a, b, c, h)
        else:
            assert got == 0.0
    assert outside > CASES // 4            # the cases exercise the outside branch


def _capsule(a, b):
    """A zero-radius coal capsule on the segment [a, b] and its pose (z along b - a)."""
    z = (b - a) / np.linalg.norm(b - a)
    x = np.cross(z, [0.3, 0.5, 0.8])
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z])
    return coal.Capsule(0.0, float(np.linalg.norm(b - a))), coal.Transform3s(R, 0.5 * (a + b))


def test_segment_segment_distance_equals_coal_capsules():
    f = _fun("segment", 3)
    rng = np.random.default_rng(31)
    for a, b in _segments(rng, 3):
        p = rng.uniform(-1, 1, 3)
        r = p + rng.uniform(-1, 1, 3)
        (s1, t1), (s2, t2) = _capsule(a, b), _capsule(p, r)
        ref = coal.distance(s1, t1, s2, t2, coal.DistanceRequest(), coal.DistanceResult())
        got = float(np.sqrt(float(f(a, b, p, r))))
        if ref > 0:
            assert abs(got - ref) < TOL_EXACT_M, (a, b, p, r)
        else:
            assert got < TOL_EXACT_M


def test_gradients_are_finite_and_match_finite_differences():
    """Ipopt needs first derivatives: the sphere and box distances are C1 (envelope)."""
    a, b, c, h = (ca.SX.sym(k, 2) for k in "abch")
    for expr in (sd.point_sq(a, b, c), sd.box_sq(a, b, c, h)):
        x = ca.vertcat(a, b)
        F = ca.Function("f", [x, c, h], [expr, ca.gradient(expr, x)])
        rng = np.random.default_rng(4)
        for _ in range(20):
            x0, c0, h0 = rng.uniform(-1, 1, 4), rng.uniform(-0.3, 0.3, 2), rng.uniform(0.05, 0.2, 2)
            v, g = F(x0, c0, h0)
            g = np.asarray(g).ravel()
            assert np.all(np.isfinite(g))
            eps = 1e-7
            fd = [(float(F(x0 + eps * e, c0, h0)[0]) - float(F(x0 - eps * e, c0, h0)[0])) / (2 * eps)
                  for e in np.eye(4)]
            assert np.allclose(g, fd, atol=1e-6)
