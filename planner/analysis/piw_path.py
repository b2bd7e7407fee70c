"""End-effector paths inside one PIW interval (paper Sec. VI-F, Figs. 12-14).

:func:`piw_path` joins two points in W whose radii about the CM lie in the same
PIW interval by a path that stays in it: the straight segment when its distance
to the CM stays inside the interval, else an arc at the start radius followed by
a radial segment.  Free-floating resolved-rate tracking of such a path
(:func:`ffplan.planner.model.resolved_rate.track_path`) never meets a dynamic singularity.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ffplan.planner.analysis.piw_result import PIWResult
from ffplan.planner.errors import InvalidRequestError

__all__ = ["PIWPath", "piw_path"]


@dataclass
class PIWPath:
    """An end-effector path in W about the CM ``com``: ``x(s)``, ``dx/ds`` for ``s`` in [0, 1].

    ``kind``: "straight" (the segment stays inside one radius interval) or
    "arc+radial" (an arc at the start radius about the CM — a great circle for
    spatial robots — then a radial segment to the goal).
    """

    kind: str
    com: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    length: float

    def __call__(self, s: float):
        """``(x(s), dx/ds)`` [m]. Shapes (dim,), (dim,)."""
        s = min(max(float(s), 0.0), 1.0)
        a, b = self.start, self.goal
        if self.kind == "straight":
            return a + s * (b - a), b - a
        c = self.com
        ra, rb = np.linalg.norm(a - c), np.linalg.norm(b - c)
        ua, ub = (a - c) / ra, (b - c) / rb
        ang = float(np.arccos(np.clip(ua @ ub, -1.0, 1.0)))
        la, lr = ang * ra, abs(rb - ra)
        f = la / (la + lr) if la + lr > 0 else 0.0
        if s < f:
            # slerp from ua to ub at radius ra
            w = ub - (ua @ ub) * ua
            nw = np.linalg.norm(w)
            if nw < 1e-12:                     # antipodal: any perpendicular direction
                w = (np.array([-ua[1], ua[0]]) if len(ua) == 2
                     else np.cross(ua, [1.0, 0, 0] if abs(ua[0]) < 0.9 else [0, 1.0, 0]))
                nw = np.linalg.norm(w)
            w = w / nw
            phi = ang * s / f
            u = np.cos(phi) * ua + np.sin(phi) * w
            du = (-np.sin(phi) * ua + np.cos(phi) * w) * ang / f
            return c + ra * u, ra * du
        r = ra + (rb - ra) * ((s - f) / (1 - f) if f < 1 else 1.0)
        return c + r * ub, (rb - ra) / (1 - f) * ub if f < 1 else np.zeros_like(ub)


def piw_path(piw: PIWResult, start, goal, com=None) -> PIWPath:
    """A path from ``start`` to ``goal`` (points in W) that stays inside one PIW interval.

    Straight when the segment's distance to the CM stays in the interval,
    else arc + radial. Raises :class:`InvalidRequestError` if the two points
    are not in the same PIW interval (no path inside the PIW joins them).
    """
    c = np.asarray(piw.com0 if com is None else com, dtype=float)
    dim = 2 if piw.planar else 3
    c = c[:dim] if len(c) >= dim else np.concatenate([c, np.zeros(dim - len(c))])
    a = np.asarray(start, dtype=float)[:dim]
    b = np.asarray(goal, dtype=float)[:dim]
    ka = piw.piw_component(float(np.linalg.norm(a - c)))
    kb = piw.piw_component(float(np.linalg.norm(b - c)))
    if ka < 0 or ka != kb:
        raise InvalidRequestError("start and goal are not in one PIW interval", field="goal",
                                  value=[float(x) for x in b],
                                  allowed=f"radii about the CM in one of {piw.piw_intervals}")
    lo, hi = piw.piw_intervals[ka]
    d = b - a
    t = float(np.clip(-(a - c) @ d / max(float(d @ d), 1e-300), 0.0, 1.0))
    if np.linalg.norm(a + t * d - c) >= lo:          # the farthest points are the ends (convexity)
        return PIWPath("straight", c, a, b, float(np.linalg.norm(d)))
    ra, rb = np.linalg.norm(a - c), np.linalg.norm(b - c)
    ang = float(np.arccos(np.clip((a - c) @ (b - c) / (ra * rb), -1, 1)))
    return PIWPath("arc+radial", c, a, b, float(ang * ra + abs(rb - ra)))
