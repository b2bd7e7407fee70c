"""A smooth, signed, conservative arm-body clearance: the separating gap of a segment and a box.

For two convex sets the distance is the largest gap ``min_{x in A} n.x - max_{y in B} n.y``
over unit directions ``n`` (and, when they overlap, the largest is minus the depth).  For a
segment ``[a, b]`` and a box of half extents ``h`` (box axes, centre at 0) the gap along ``n``
is ``min(n.a, n.b) - sum_i |n_i| h_i``.  :func:`body_gap` takes it along a fixed set of
directions (the box's 26 face, edge and corner directions) and the 6 separating axes of the
segment and the box's edges (``+-(b - a) x e_i``, of length at most 1), with the minimum and
maximum smoothed by log-sum-exp from below.  Every term is at most the distance, so the bound
never overstates the clearance.  It is used by the OCP's arm-body rows
(:class:`~ffplan.planner.ocp.path_terms.BodyClearance`); the dense check measures the exact
distance (:func:`ffplan.planner.model.body.box_distances`).
"""
from __future__ import annotations

import itertools

import casadi as ca
import numpy as np

__all__ = ["body_gap", "box_directions", "BODY_SOFT_M", "SUPPORT_SMOOTH", "AXIS_TINY_M2", "DEGENERATE_FACTOR",
           "EXP_FLOOR"]

BODY_SOFT_M = 1e-3   # log-sum-exp scale of body_gap [m]: the rows keep up to log(64) x this beyond the margin
SUPPORT_SMOOTH = 1e-3   # |n_j| of a segment axis taken as sqrt(n_j^2 + this^2) [1]: overstates the support
AXIS_TINY_M2 = 1e-6  # |d x e_i|^2 below about this [m^2] (a segment along e_i, or a point): the axis fades
DEGENERATE_FACTOR = 4.0   # a faded axis's gap is lowered by up to this x sum(h) [1]: never the largest
EXP_FLOOR = -40.0    # log-sum-exp terms below exp(EXP_FLOOR) are taken at it (no subnormal numbers)


def box_directions() -> np.ndarray:
    """The 26 unit directions of a box's faces, edges and corners in its axes (every nonzero
    sign pattern in {-1, 0, 1}^3, normalised). Shape (26, 3)."""
    D = np.array([s for s in itertools.product((-1.0, 0.0, 1.0), repeat=3) if any(s)])
    return D / np.linalg.norm(D, axis=1, keepdims=True)


def body_gap(a, b, h, soft: float = BODY_SOFT_M):
    """A smooth signed lower bound [m] on the distance of the segment ``[a, b]`` (box axes,
    centre at 0, SX shapes (3,)) from the box of half extents ``h`` (numeric, shape (3,)): the
    gaps of :func:`_gaps`, the two ends' minimum and the directions' maximum taken by
    log-sum-exp at scale ``soft`` [m] from below (less ``log(32) soft`` for the maximum).  Where
    a face is closest it is at most ``log(64) soft`` short of the distance (the ends' soft
    minimum adds up to ``log(2) soft``); near an edge or a corner more, as the best of the 32
    directions is off the closest points' (tests/test_body_gap.py measures both); inside the box
    at most minus the depth of either end."""
    ga, gb = _gaps(a, b, np.asarray(h, dtype=float))
    lo = ca.fmin(ga, gb)
    ends = lo - soft * ca.log(_exp((lo - ga) / soft) + _exp((lo - gb) / soft))
    top = ca.mmax(ends)
    return top + soft * ca.log(ca.sum1(_exp((ends - top) / soft))) - soft * np.log(int(ga.numel()))


def _gaps(a, b, h):
    """The gaps ``n . a - s(n)`` and ``n . b - s(n)`` (SX (32,) each) along the 26
    :func:`box_directions` (exact support ``s``) and the 6 axes ``+-u / sqrt(|u|^2 + tiny)``,
    ``u = (b - a) x e_i``, whose length is at most 1 and whose support is smoothed from above
    (:data:`SUPPORT_SMOOTH`); an axis that fades (``|u| -> 0``) is lowered by
    ``DEGENERATE_FACTOR sum(h) tiny / (|u|^2 + tiny)``, so it never stands in for the others.
    Every term is at most the distance."""
    D = box_directions()
    N, support = ca.DM(D), ca.DM(np.abs(D) @ h)
    ga, gb = [N @ a - support], [N @ b - support]
    d = b - a
    for i in range(3):
        j, k = [x for x in range(3) if x != i]
        u = ca.cross(d, ca.DM(np.eye(3)[i]))                 # u_i = 0
        s2 = ca.sumsqr(u) + AXIS_TINY_M2
        n = u / ca.sqrt(s2)
        low = ca.sqrt(n[j] ** 2 + SUPPORT_SMOOTH ** 2) * h[j] + ca.sqrt(n[k] ** 2 + SUPPORT_SMOOTH ** 2) * h[k] \
            + DEGENERATE_FACTOR * float(h.sum()) * AXIS_TINY_M2 / s2
        for sg in (1.0, -1.0):
            ga.append(sg * ca.dot(n, a) - low)
            gb.append(sg * ca.dot(n, b) - low)
    return ca.vertcat(*ga), ca.vertcat(*gb)


def _exp(x):
    """``exp(max(x, EXP_FLOOR))`` for ``x <= 0``: a term below ``exp(EXP_FLOOR)`` adds nothing
    the bound needs, and far smaller ones are subnormal numbers, whose arithmetic in the
    derivative code is many times slower (each sum stays <= its count, so the bound keeps below
    the distance)."""
    return ca.exp(ca.fmax(x, EXP_FLOOR))
