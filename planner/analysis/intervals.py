"""Interval algebra on radius intervals ``[(lo, hi), ...]`` [m]: union and difference.

The PDW is a union of radius intervals (:meth:`ffplan.planner.analysis.singular_set.SingularSet.radius_intervals`)
and the PIW the reachable interval minus the widened PDW (:func:`subtract_intervals`).
"""
from __future__ import annotations

__all__ = ["merge_intervals", "subtract_intervals"]


def merge_intervals(iv, gap: float = 0.0) -> list[tuple[float, float]]:
    """Merge ``[(lo, hi), ...]`` that overlap or are closer than ``gap``; sorted."""
    out = []
    for lo, hi in sorted(iv):
        if out and lo <= out[-1][1] + gap:
            out[-1] = (out[-1][0], max(out[-1][1], hi))
        else:
            out.append((lo, hi))
    return out


def subtract_intervals(base: tuple[float, float], holes, margin: float = 0.0) -> list[tuple[float, float]]:
    """``base`` minus the union of ``holes`` each widened by ``margin``; pieces under 1 um dropped."""
    lo, hi = base
    out = []
    cur = lo
    for a, b in merge_intervals([(a - margin, b + margin) for a, b in holes]):
        if b <= cur:
            continue
        if a > cur:
            out.append((cur, min(a, hi)))
        cur = max(cur, b)
        if cur >= hi:
            break
    if cur < hi:
        out.append((cur, hi))
    return [(a, b) for a, b in out if b - a > 1e-6]
