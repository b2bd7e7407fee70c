"""Radius-interval algebra (ffplan.planner.analysis.intervals)."""
from __future__ import annotations

from ffplan.planner.analysis.intervals import merge_intervals, subtract_intervals


def test_interval_algebra():
    assert merge_intervals([(3, 4), (0, 1), (0.5, 2)]) == [(0, 2), (3, 4)]
    assert merge_intervals([(0, 1), (1.05, 2)], gap=0.1) == [(0, 2)]
    assert merge_intervals([(0, 1), (1.2, 2)], gap=0.1) == [(0, 1), (1.2, 2)]
    assert subtract_intervals((0, 10), [(2, 3), (9, 12)], margin=0.5) == [(0, 1.5), (3.5, 8.5)]
    assert subtract_intervals((0, 1), [(-1, 2)]) == []
    assert subtract_intervals((0, 1), []) == [(0, 1)]
    assert subtract_intervals((0, 1), [(0.5, 0.5 + 1e-7)], margin=0.0) == [(0, 0.5), (0.5 + 1e-7, 1)]
    assert subtract_intervals((0, 1), [(0.9999995, 2)]) == [(0, 0.9999995)]
    assert subtract_intervals((0, 1), [(1e-7, 0.5)]) == [(0.5, 1)]       # a piece under 1 um dropped
