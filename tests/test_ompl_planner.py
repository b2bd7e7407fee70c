"""OMPL for the seeds (ffplan.planner.planning.ompl_planner): RRTConnect in a box, RNG seeding."""
from __future__ import annotations

import numpy as np

from ffplan.planner.planning.ompl_planner import rrt_connect, set_ompl_seed


def _wall(x) -> bool:
    """Valid outside a wall x in [0.4, 0.6] with a gap at y > 0.8 (unit square)."""
    return not (0.4 <= x[0] <= 0.6 and x[1] < 0.8)


def _plan(seed):
    set_ompl_seed(seed)
    return rrt_connect(2, [0, 0], [1, 1], _wall, [0.1, 0.1], [0.9, 0.1], 1.0,
                       range_frac=0.1, resolution=0.002)


def test_rrt_connect_goes_through_the_gap_and_repeats_for_a_seed():
    P = _plan(7)
    assert P is not None and np.allclose(P[0], [0.1, 0.1]) and np.allclose(P[-1], [0.9, 0.1])
    assert all(_wall(p) for p in P)
    dense = np.vstack([a + s * (b - a) for a, b in zip(P[:-1], P[1:]) for s in np.linspace(0, 1, 400)])
    over = dense[(dense[:, 0] > 0.42) & (dense[:, 0] < 0.58)]
    assert len(over) and over[:, 1].min() > 0.8 - 0.01     # crosses through the gap (to OMPL's resolution)
    assert np.array_equal(P, _plan(7))
    assert set_ompl_seed(0) == 1 and set_ompl_seed(5) == 5


def test_rrt_connect_none_without_a_path():
    closed = rrt_connect(2, [0, 0], [1, 1], lambda x: not (0.4 <= x[0] <= 0.6), [0.1, 0.1],
                         [0.9, 0.1], 0.2)
    assert closed is None
