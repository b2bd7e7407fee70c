"""ffplan.planner.ocp.body_planes: the arm-body rows' separating planes never overstate the
clearance, are tight where a segment is close, and lead out of the box by the shortest way.
The reference distance is coal's (tests/body_util.py)."""
from __future__ import annotations

import numpy as np
import pytest
from body_util import coal_box_distance

from ffplan.planner.model.body import BaseBox
from ffplan.planner.ocp.body_planes import TOUCH_M, face_gaps, plane_faces, separating_planes

HALF = np.array([0.6, 0.45, 0.3])          # a box of another shape than the robots' [m]
BOX = BaseBox(np.zeros(3), np.eye(3), 2 * HALF, "test")
MARGIN_M = 0.02
COAL_TOL_M = 1e-9          # a plane's gap of its own segment vs coal's exact distance [m]
SEGMENTS = 400             # seeded segments around the box
UNIT_TOL = 1e-12           # |n| - 1 of a closest-point normal (rounding) [1]
ROUNDING_M = 1e-15         # a face plane's gap vs the face gap computed directly (rounding) [m]


def _segments(seed: int, k: int = SEGMENTS) -> np.ndarray:
    """Seeded segments (0.05-1 m long) whose midpoints lie within 0.5 m of the box, some inside.
    Shape (k, 2, 3)."""
    rng = np.random.default_rng(seed)
    mid = rng.uniform(-1.0, 1.0, size=(k, 3)) * (HALF + 0.5)
    d = rng.normal(size=(k, 3))
    d *= (rng.uniform(0.05, 1.0, size=(k, 1)) / 2) / np.linalg.norm(d, axis=1, keepdims=True)
    return np.stack([mid - d, mid + d], axis=1)


def _gap(plane, seg) -> float:
    """min(n . a, n . b) - w: how far the segment keeps beyond the plane's margin [m]."""
    return float(min(plane[:3] @ seg[0], plane[:3] @ seg[1]) - plane[3])


def test_a_segment_beyond_any_plane_keeps_the_margin():
    """Soundness: planes chosen at one set of segments, tried on another: whenever both ends of a
    segment lie beyond a plane, coal's distance to the box is at least the margin plus the gap."""
    planes = separating_planes(_segments(1), HALF, MARGIN_M).reshape(-1, 4)
    others = _segments(2)
    checked = 0
    for pl in planes[::4]:
        for seg in others:
            g = _gap(pl, seg)
            if g >= 0.0:
                checked += 1
                assert coal_box_distance(BOX, seg[0], seg[1]) >= MARGIN_M + g - COAL_TOL_M
    assert checked > 1000


def test_the_plane_of_a_segment_outside_is_tight_and_unit():
    """Outside the box a segment's own plane (margin 0) has it exactly its distance beyond it,
    its normal is a unit vector, and with the margin the gap is the distance less the margin."""
    S = _segments(3)
    P0, Pm = separating_planes(S, HALF, 0.0), separating_planes(S, HALF, MARGIN_M)
    np.testing.assert_allclose(np.linalg.norm(P0[:, :3], axis=1), 1.0, atol=UNIT_TOL)
    outside = 0
    for seg, p0, pm in zip(S, P0, Pm):
        d = coal_box_distance(BOX, seg[0], seg[1])
        if d > TOUCH_M:
            outside += 1
            assert abs(_gap(p0, seg) - d) <= COAL_TOL_M
            assert abs(_gap(pm, seg) - (d - MARGIN_M)) <= COAL_TOL_M
    assert outside > SEGMENTS // 2


def test_inside_the_box_the_plane_is_the_nearest_face():
    """A segment in the box takes the face it lies least deep behind: its gap is minus that
    depth (less the margin), and no face is nearer."""
    rng = np.random.default_rng(4)
    a = rng.uniform(-0.9, 0.9, size=(50, 3)) * HALF
    b = np.clip(a + rng.normal(scale=0.05, size=(50, 3)), -0.95 * HALF, 0.95 * HALF)
    S = np.stack([a, b], axis=1)
    P = separating_planes(S, HALF, MARGIN_M)
    for seg, pl in zip(S, P):
        depth = np.min(HALF - np.maximum(np.abs(seg[0]), np.abs(seg[1])))   # a lower bound on it
        assert np.count_nonzero(pl[:3]) == 1 and abs(np.abs(pl[:3]).sum() - 1.0) <= ROUNDING_M
        assert _gap(pl, seg) == pytest.approx(face_gaps(seg, HALF).max() - MARGIN_M, abs=ROUNDING_M)
        assert depth > 0 and _gap(pl, seg) <= -depth - MARGIN_M + ROUNDING_M


def test_a_planar_arm_never_gets_a_face_normal_to_its_plane():
    """For a planar arm (in the base's x-y plane, here a box as deep in z as it is wide) a point
    inside the box leaves by an x or y face, although the z face is nearer."""
    half = np.array([0.5, 0.5, 0.05])
    seg = np.array([[0.1, 0.2, 0.0], [0.1, 0.2, 0.0]])
    assert np.argmax(face_gaps(seg, half)) in (4, 5)                   # z nearest
    faces = plane_faces(np.eye(3), planar=True)
    assert faces.tolist() == [True] * 4 + [False] * 2 and plane_faces(np.eye(3), planar=False).all()
    pl = separating_planes(seg, half, MARGIN_M, faces)
    assert pl[2] == 0.0 and abs(pl[1]) == 1.0                          # +y: 0.3 m deep, the least in-plane


def test_a_tilted_box_of_a_planar_arm_keeps_its_in_plane_faces():
    """A planar arm's box whose z axis is tilted by 1e-3 rad (off-diagonal inertia) still has its
    z faces left out: a point inside leaves by an in-plane face, not one it cannot reach."""
    c, s_ = np.cos(1e-3), np.sin(1e-3)
    R = np.array([[c, 0.0, s_], [0.0, 1.0, 0.0], [-s_, 0.0, c]])
    faces = plane_faces(R, planar=True)
    assert faces.tolist() == [True] * 4 + [False] * 2
    pl = separating_planes(np.array([[0.1, 0.2, 0.0], [0.1, 0.2, 0.0]]), np.array([0.5, 0.5, 0.01]), MARGIN_M, faces)
    assert abs(pl[2]) == 0.0
