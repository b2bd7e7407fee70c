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
FACE_SHORTFALL_M = np.log(64) * BODY_SOFT_M + 1e-9
EDGE_RATIO = 0.8                         # gap / distance beyond 5 cm of an edge or a corner: at least [1]
FD_STEP_M = 1e-6                         # central-difference step [m]
FD_TOL = 1e-6                            # its agreement with CasADi's gradient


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
    assert np.all(g <= d + 1e-12), float((g - d).max())
    assert np.all(g[d == 0] < 0)


def test_the_gap_is_close_to_the_distance_where_a_face_is_closest():
    """Segments above the +x face, inside its x-y and x-z extent, 0.5 mm .. 0.3 m from it."""
    rng = np.random.default_rng(1)
    A = np.column_stack([HALF[0] + rng.uniform(5e-4, 0.3, SEGMENTS),
                         rng.uniform(-HALF[1], HALF[1], SEGMENTS), rng.uniform(-HALF[2], HALF[2], SEGMENTS)])
    B = np.column_stack([A[:, 0] + rng.uniform(0.0, 0.5, SEGMENTS),
                         rng.uniform(-HALF[1], HALF[1], SEGMENTS), rng.uniform(-HALF[2], HALF[2], SEGMENTS)])
    short = box_distances(_box(), A, B) - _gaps(A, B)
    assert np.all(short >= 0)
    assert short.max() <= FACE_SHORTFALL_M, float(short.max())


def test_the_gap_keeps_most_of_the_distance_near_edges_and_corners():
    A, B = _segments(2)
    d = box_distances(_box(), A, B)
    far = d > 0.05
    ratio = _gaps(A, B)[far] / d[far]
    assert far.sum() > 1000
    assert ratio.min() >= EDGE_RATIO, float(ratio.min())


def test_inside_the_gap_is_below_minus_each_end_points_depth():
    """For every unit n, n.a - support(n) <= -(a's distance to the surface): so is the gap."""
    rng = np.random.default_rng(3)
    A = rng.uniform(-HALF, HALF, (SEGMENTS, 3))
    B = rng.uniform(-HALF, HALF, (SEGMENTS, 3))
    depth = np.maximum((HALF - np.abs(A)).min(axis=1), (HALF - np.abs(B)).min(axis=1))
    assert np.all(_gaps(A, B) <= -depth + 1e-12)


def test_inside_the_gap_grows_as_a_segment_moves_out_through_the_nearest_face():
    """The way out that the exact (flat) distance lacks: a segment inside the box, moved along
    +z through the nearer z face, has a gap that rises strictly until it is clear."""
    F = _gap_function()
    a0, b0 = np.array([0.1, -0.2, 0.05]), np.array([-0.3, 0.1, 0.1])
    zs = np.linspace(0.0, 0.5, 51)
    g = [float(F(a0 + [0, 0, z], b0 + [0, 0, z])) for z in zs]
    assert np.all(np.diff(g) > 0)
    assert g[0] < -0.1 and g[-1] > 0


@pytest.mark.parametrize("seed", [4, 5])
def test_the_gradient_is_the_finite_difference(seed):
    A, B = _segments(seed, spread=1.0)
    a, b = ca.SX.sym("a", 3), ca.SX.sym("b", 3)
    g = body_gap(a, b, HALF)
    G = ca.Function("G", [a, b], [g, ca.gradient(g, ca.vertcat(a, b))])
    F = _gap_function()
    for k in range(20):
        x = np.concatenate([A[k], B[k]])
        _, grad = G(x[:3], x[3:])
        fd = np.array([(float(F(*np.split(x + e, 2))) - float(F(*np.split(x - e, 2)))) / (2 * FD_STEP_M)
                       for e in np.eye(6) * FD_STEP_M])
        assert np.abs(np.asarray(grad).ravel() - fd).max() <= FD_TOL
