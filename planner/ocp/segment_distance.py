"""Exact squared distances from a line segment (a link) to an obstacle, as CasADi expressions.

The OCP keeps every whole link segment ``[a, b]`` clear of each obstacle, not a few
points on it.  Each function here is the exact squared distance, written with
``fmin`` / ``fmax`` only, so no decision variables are added:

* **point (sphere / disc centre)**: the clamped projection ``s* = clip((c - a).(b - a) /
  |b - a|^2, 0, 1)``; ``|a + s* (b - a) - c|^2`` is the squared distance to a convex set,
  continuously differentiable in ``a, b, c`` (Danskin), which Ipopt needs.
* **axis-aligned box**: ``f(s) = sum_i max(|a_i + s d_i - c_i| - h_i, 0)^2`` is convex and
  piecewise quadratic in ``s``.  Its minimum over ``[0, 1]`` is attained at the ends, at a
  breakpoint (a coordinate crossing a face plane) or at the stationary point of one
  piece; every piece is a choice per axis of (inside, above, below), so the minimum of
  ``f`` over the clipped stationary points of all ``3^d`` choices, the ``2 d`` breakpoints
  and the ends is exact.  Since ``f`` is C1 in ``s``, the envelope's gradient is exact too.
  Inside the box the value is 0 (flat): the seeds keep links outside, and the margin is
  kept on the outside distance.
* **segment (capsule obstacle axis)**: the minimum over the ends of either segment
  projected on the other (clamped) and the clamped closed-form pair of the two lines.

Shapes: points are column vectors (d,), d = 2 (planar) or 3.
"""
from __future__ import annotations

import itertools

import casadi as ca

__all__ = ["point_sq", "box_sq", "segment_sq", "TINY"]

TINY = 1e-12   # added to squared lengths in denominators (a zero-length segment is a point)


def _clip01(x):
    return ca.fmin(ca.fmax(x, 0), 1)


def point_sq(a, b, c):
    """Squared distance [m^2] from segment ``[a, b]`` to point ``c``."""
    d = b - a
    s = _clip01(ca.dot(c - a, d) / (ca.dot(d, d) + TINY))
    return ca.sumsqr(a + s * d - c)


def _box_f(a, d, c, h, s):
    e = ca.fabs(a + s * d - c) - h
    return ca.sumsqr(ca.fmax(e, 0))


def box_sq(a, b, c, h):
    """Squared distance [m^2] from segment ``[a, b]`` to the axis-aligned box of centre ``c``
    and half extents ``h`` (0 when they intersect)."""
    d = b - a
    dim = int(a.numel())
    cands = [0.0, 1.0]
    for i in range(dim):                       # breakpoints: a face plane of axis i is crossed
        for sign in (-1.0, 1.0):
            cands.append(_clip01((c[i] + sign * h[i] - a[i]) / (d[i] + _signed_tiny(d[i]))))
    for choice in itertools.product((0, -1, 1), repeat=dim):
        if not any(choice):
            continue
        num, den = 0, 0
        for i, sg in enumerate(choice):        # piece: coordinate i beyond face c_i + sg h_i
            if sg:
                num += d[i] * (c[i] + sg * h[i] - a[i])
                den += d[i] ** 2
        cands.append(_clip01(num / (den + TINY)))
    vals = [_box_f(a, d, c, h, s) for s in cands]
    out = vals[0]
    for v in vals[1:]:
        out = ca.fmin(out, v)
    return out


def _signed_tiny(x):
    """``TINY`` with the sign of ``x`` (a denominator that never crosses 0)."""
    return ca.if_else(x >= 0, TINY, -TINY)


def segment_sq(a, b, p, r):
    """Squared distance [m^2] between segments ``[a, b]`` and ``[p, r]``.

    The minimum over: each end projected onto the other segment (4 terms), and the
    clamped closest pair of the two lines (exact when both parameters are interior).
    """
    d1, d2 = b - a, r - p
    w = a - p
    A, B, C = ca.dot(d1, d1), ca.dot(d1, d2), ca.dot(d2, d2)
    D, E = ca.dot(d1, w), ca.dot(d2, w)
    den = A * C - B * B
    s = _clip01((B * E - C * D) / (den + TINY))
    t = _clip01((A * E - B * D) / (den + TINY))
    vals = [point_sq(a, b, p), point_sq(a, b, r), point_sq(p, r, a), point_sq(p, r, b),
            ca.sumsqr(a + s * d1 - p - t * d2)]
    out = vals[0]
    for v in vals[1:]:
        out = ca.fmin(out, v)
    return out
