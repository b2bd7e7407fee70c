"""The arm-body rows as separating planes: each arm segment beyond a plane that clears the body box.

A segment ``[a, b]`` is at least ``m`` from a box when both of its ends lie beyond a plane
``n . x = support(n) + m`` (``n`` a unit normal, ``support(n) = sum_i |n_i| h_i`` the box's
farthest extent along it in the box's axes, centre at 0, half extents ``h``): the segment is
the convex hull of its ends and the box lies on the other side.  With the plane fixed the rows
``n . a - w >= 0`` and ``n . b - w >= 0`` (``w = support(n) + m``) are linear in the end
points, so their only curvature is the forward kinematics'.  The OCP's arm-body rows
(:class:`~ffplan.planner.ocp.path_terms.BodyClearance`) hold them at every row point, each
segment with its own plane, chosen from the path the NLP starts from (:func:`separating_planes`):

* outside the box, the plane normal to the line of the closest points (its gap is the exact
  distance: the rows are tight where the start is close, and a start that keeps the margin
  is feasible);
* touching or inside, the face both its ends lie farthest beyond (for a point inside, the
  nearest face; a segment across an edge may have a nearer oblique plane).

This is the convexification of the signed distance that sequential trajectory optimisers use
(TrajOpt), without their inner loop: a solve keeps the planes chosen at its start, and a
re-solve from a solution chooses them again around it.  It is conservative:
the distance is at least the gap beyond any plane.  The dense check measures the exact
distance (:func:`ffplan.planner.model.body.box_distances`).
"""
from __future__ import annotations

import numpy as np

from ffplan.planner.model.body import closest_points

__all__ = ["PLANE_VALUES", "TOUCH_M", "IN_PLANE_MIN", "face_gaps", "plane_faces", "separating_planes"]

PLANE_VALUES = 4          # a plane's parameters: unit normal (3, box axes), offset w [m]
TOUCH_M = 1e-6            # closer than this [m] a segment takes a face's plane (no closest-point line)
IN_PLANE_MIN = 0.5        # a box axis whose component in a planar arm's plane is below this (more
                          # than 60 deg out of it) counts as normal to the plane: beyond its faces
                          # the arm cannot move [1]
_SIGNS = np.array([1.0, -1.0] * 3)
_AXES = np.repeat(np.arange(3), 2)


def face_gaps(ends, half) -> np.ndarray:
    """How far [m] both ends of each segment lie beyond each face of the box (negative: not
    beyond it): ``min(s a_i, s b_i) - h_i`` for face ``k = 2 i + (s < 0)``.  ``ends``: end
    points in the box's axes, centre at 0, shape (..., 2, 3); ``half``: the box's half extents,
    shape (3,). Shape (..., 6)."""
    e = np.asarray(ends, dtype=float)
    return (_SIGNS * e[..., _AXES] - np.asarray(half, dtype=float)[_AXES]).min(axis=-2)


def plane_faces(rotation, planar: bool) -> np.ndarray:
    """The faces an arm can move beyond (booleans, shape (6,)): all for a spatial arm; for a
    planar arm (moving in its base's x-y plane) not those of a box axis (near) normal to that
    plane (:data:`IN_PLANE_MIN`; ``rotation``: the box axes in the base frame as columns, shape
    (3, 3))."""
    if not planar:
        return np.ones(6, dtype=bool)
    return np.repeat(np.linalg.norm(np.asarray(rotation, dtype=float)[:2, :], axis=0) >= IN_PLANE_MIN, 2)


def separating_planes(ends, half, margin: float, faces=None) -> np.ndarray:
    """Per segment a plane ``(n, w)`` beyond which both of its ends keep ``margin`` [m] from the
    box when ``n . a >= w`` and ``n . b >= w`` (module docstring; ``faces``: the faces allowed
    for segments touching or inside the box, shape (6,), default all).  ``ends``: shape
    (..., 2, 3), box axes.  Shape (..., 4): ``n`` (3, unit) then ``w`` [m]."""
    e = np.asarray(ends, dtype=float)
    h = np.asarray(half, dtype=float)
    x, y = closest_points(e[..., 0, :], e[..., 1, :], h)
    gap = np.linalg.norm(x - y, axis=-1, keepdims=True)
    g = face_gaps(e, h)
    if faces is not None:
        g = np.where(np.asarray(faces, dtype=bool), g, -np.inf)
    k = np.argmax(g, axis=-1)
    n_face = np.zeros(e.shape[:-2] + (3,))
    np.put_along_axis(n_face, (k // 2)[..., None], _SIGNS[k][..., None], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        n = np.where(gap > TOUCH_M, (x - y) / gap, n_face)
    w = np.abs(n) @ h + float(margin)
    return np.concatenate([n, w[..., None]], axis=-1)
