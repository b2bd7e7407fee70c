"""ffplan.planner.ocp.body_gap: the arm-body gap never overstates the exact segment-box distance
(ffplan.planner.model.body.box_distances, itself checked against coal in test_body), is close
to it where a face is closest, signed inside the box, and smooth."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from ffplan.planner.model.body import BaseBox, box_distances
from ffplan.planner.ocp.body_gap import BODY_SOFT_M, body_gap, box_directions

HALF = np.array([0.6, 0.4, 0.25])        # a box that is not a cube [m]
SEGMENTS = 4000                          # seeded random segments per test
# below the distance where a face is closest: log(32) of the directions, log(2) of the ends [m]
FACE_SHORTFALL_M = np.log(64) * BODY_SOFT_M
EDGE_RATIO = 0.75                        # gap / distance beyond 5 cm of the box: at least [1] (least seen 0.82)
EXACT_M = 1e-12                          # round-off in comparisons that hold exactly [m]
TILT_STEPS_RAD = (1e-4, 1e-5, 1e-6)      # second-difference steps of the tilt [rad]
MAX_CURVATURE = 1e4                      # |d^2 gap / d tilt^2| of the smooth gap: at most [m/rad^2]


def _gap_function() -> ca.Function:
    a, b = ca.SX.sym("a", 3), ca.SX.sym("b", 3)
    return ca.Function("gap", [a, b], [body_gap(a, b, HALF)])


def _gaps(A, B) -> np.ndarray:
    return np.asarray(_gap_function().map(len(A))(A.T, B.T)).ravel()


def _box() -> BaseBox:
    return BaseBox(np.zeros(3), np.eye(3), 2 * HALF, "test")


def _segments(seed: int, spread: float = 1.5, length: float = 0.6):
    rng = np.random.default_rng(seed)
    A = rng.uniform(-spread, spread, (SEGMENTS, 3))
    return A, A + rng.uniform(-length, length, (SEGMENTS, 3))


def test_the_directions_are_the_26_unit_sign_patterns():
    D = box_directions()
    assert D.shape == (26, 3)
    assert np.allclose(np.linalg.norm(D, axis=1), 1.0)
    assert len({tuple(np.sign(d)) for d in D}) == 26


def test_the_gap_never_overstates_the_distance():
    A, B = _segments(0)
    g, d = _gaps(A, B), box_distances(_box(), A, B)
    assert (d > 0).sum() > SEGMENTS // 2 and (d == 0).sum() > 100     # both cases are drawn
    assert np.all(g <= d + EXACT_M), float((g - d).max())
    assert np.all(g[d == 0] < 0)


def test_the_gap_is_close_to_the_distance_where_a_face_is_closest():
    """Segments above the +x face, inside its y and z extent, 0.5 mm .. 0.3 m from it."""
    rng = np.random.default_rng(1)
    A = np.column_stack([HALF[0] + rng.uniform(5e-4, 0.3, SEGMENTS),
                         rng.uniform(-HALF[1], HALF[1], SEGMENTS), rng.uniform(-HALF[2], HALF[2], SEGMENTS)])
    B = np.column_stack([A[:, 0] + rng.uniform(0.0, 0.5, SEGMENTS),
                         rng.uniform(-HALF[1], HALF[1], SEGMENTS), rng.uniform(-HALF[2], HALF[2], SEGMENTS)])
    short = box_distances(_box(), A, B) - _gaps(A, B)
    assert np.all(short >= 0)
    assert short.max() <= FACE_SHORTFALL_M, float(short.max())


def test_the_gap_keeps_most_of_the_distance_beyond_5_cm():
    A, B = _segments(2)
    d = box_distances(_box(), A, B)
    far = d > 0.05
    ratio = _gaps(A, B)[far] / d[far]
    assert far.sum() > 1000
    assert ratio.min() >= EDGE_RATIO, float(ratio.min())


def _inside_segments():
    """Seeded segments inside the box: random, along each box axis, and of zero length."""
    rng = np.random.default_rng(3)
    A = rng.uniform(-HALF, HALF, (SEGMENTS, 3))
    B = rng.uniform(-HALF, HALF, (SEGMENTS, 3))
    k = SEGMENTS // 4
    for i in range(3):                       # along axis i: b - a = t e_i
        B[k * i:k * (i + 1)] = A[k * i:k * (i + 1)]
        B[k * i:k * (i + 1), i] = rng.uniform(-HALF[i], HALF[i], k)
    B[3 * k:3 * k + 100] = A[3 * k:3 * k + 100]      # points
    return A, B


def test_inside_the_gap_is_below_minus_each_end_points_depth():
    """For every unit n, n.a - support(n) <= -(a's distance to the surface): so is the gap, also
    for segments along a box axis and points (whose segment axes fade)."""
    A, B = _inside_segments()
    depth = np.maximum((HALF - np.abs(A)).min(axis=1), (HALF - np.abs(B)).min(axis=1))
    assert np.all(_gaps(A, B) <= -depth + EXACT_M)


def test_inside_the_gap_grows_as_a_segment_moves_out_through_the_nearest_face():
    """The way out that the exact (flat) distance lacks: a segment inside the box, moved along
    +z through the nearer z face, has a gap that rises strictly until it is clear."""
    F = _gap_function()
    a0, b0 = np.array([0.1, -0.2, 0.05]), np.array([-0.3, 0.1, 0.1])
    zs = np.linspace(0.0, 0.5, 51)
    g = [float(F(a0 + [0, 0, z], b0 + [0, 0, z])) for z in zs]
    assert np.all(np.diff(g) > 0)
    assert g[0] < -0.1 and g[-1] > 0


@pytest.mark.parametrize("diagonal", [False, True])
def test_the_gap_is_smooth_as_a_link_tilts_through_parallel_to_a_face(diagonal):
    """A link 2 cm above the +z face, tilted through parallel to it (along x, or along the
    x-y diagonal): the second difference stays that of a smooth function (a kink, as an
    unsmoothed |n_j| in the support gave, makes it grow as 1 / step)."""
    F = _gap_function()
    u = np.array([1.0, 1.0, 0.0]) / np.sqrt(2) if diagonal else np.array([1.0, 0.0, 0.0])

    def gap(th):
        d = 0.2 * (np.cos(th) * u + np.sin(th) * np.array([0.0, 0.0, 1.0]))
        c = np.array([0.0, 0.0, HALF[2] + 0.02])
        return float(F(c - d, c + d))

    for step in TILT_STEPS_RAD:
        second = (gap(step) - 2 * gap(0.0) + gap(-step)) / step ** 2
        assert abs(second) <= MAX_CURVATURE, (step, second)
