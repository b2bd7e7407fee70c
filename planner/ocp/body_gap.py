"""A smooth, signed, conservative arm-body clearance: the separating gap of a segment and a box.

For two convex sets the distance is the largest gap ``min_{x in A} n.x - max_{y in B} n.y``
over unit directions ``n`` (and, when they overlap, the largest is minus the depth).  For a
segment ``[a, b]`` and a box of half extents ``h`` (box axes, centre at 0) the gap along ``n``
is ``min(n.a, n.b) - sum_i |n_i| h_i``.  :func:`body_gap` takes it along a fixed set of
directions (the box's 26 face, edge and corner directions) and the 6 separating axes of the
segment and the box's edges (``+-(b - a) x e_i``), with the minimum and maximum smoothed by
log-sum-exp from below.  Every term is at most the distance, so the bound never overstates
the clearance.  It is used by the OCP's arm-body rows
(:class:`~ffplan.planner.ocp.path_terms.BodyClearance`); the dense check measures the exact
distance (:func:`ffplan.planner.model.body.box_distances`).
"""
from __future__ import annotations

import itertools

import casadi as ca
import numpy as np

__all__ = ["body_gap", "box_directions", "BODY_SOFT_M", "TINY_SQ_M2", "EXP_FLOOR"]

BODY_SOFT_M = 1e-3   # log-sum-exp scale of body_gap [m]: the rows keep log(32) .. log(64) x this beyond the margin
TINY_SQ_M2 = 1e-12   # added to |d x e_i|^2 in body_gap's normalisation [m^2] (a segment along e_i)
EXP_FLOOR = -40.0    # log-sum-exp terms below exp(EXP_FLOOR) are taken at it (no subnormal numbers)


def box_directions() -> np.ndarray:
    """The 26 unit directions of a box's faces, edges and corners in its axes (every nonzero
    sign pattern in {-1, 0, 1}^3, normalised). Shape (26, 3)."""
    D = np.array([s for s in itertools.product((-1.0, 0.0, 1.0), repeat=3) if any(s)])
    return D / np.linalg.norm(D, axis=1, keepdims=True)


def body_gap(a, b, h, soft: float = BODY_SOFT_M):
    """A smooth signed lower bound [m] on the distance of the segment ``[a, b]`` (box axes,
    centre at 0, SX shapes (3,)) from the box of half extents ``h`` (numeric, shape (3,)): the
    module's gaps, the two ends' minimum and the directions' maximum taken by log-sum-exp at
    scale ``soft`` [m] from below (less ``log(32) soft`` for the maximum).  Where a face is
    closest it is the distance less ``log(32) soft`` to ``log(64) soft`` (the ends' soft minimum
    adds up to ``log(2) soft``); near an edge or a corner, less
    still, as the best of the 32 directions is off the closest points' (tests/test_body_gap.py
    measures it); inside the box about minus the depth."""
    D = box_directions()
    d = b - a
    E = [ca.cross(d, ca.DM(np.eye(3)[i])) for i in range(3)]           # the segment x each axis
    E = [e / ca.sqrt(ca.sumsqr(e) + TINY_SQ_M2) for e in E]
    N = ca.vertcat(ca.DM(D), *[sg * e.T for e in E for sg in (1.0, -1.0)])      # (32, 3)
    support = ca.mtimes(ca.fabs(N), ca.DM(np.asarray(h, dtype=float)))
    ga, gb = N @ a - support, N @ b - support
    lo = ca.fmin(ga, gb)
    ends = lo - soft * ca.log(_exp((lo - ga) / soft) + _exp((lo - gb) / soft))
    top = ca.mmax(ends)
    return top + soft * ca.log(ca.sum1(_exp((ends - top) / soft))) - soft * np.log(int(N.shape[0]))


def _exp(x):
    """``exp(max(x, EXP_FLOOR))`` for ``x <= 0``: a term below ``exp(EXP_FLOOR)`` adds nothing
    the bound needs, and far smaller ones are subnormal numbers, whose arithmetic in the
    derivative code is many times slower (each sum stays <= its count, so the bound keeps below
    the distance)."""
    return ca.exp(ca.fmax(x, EXP_FLOOR))
