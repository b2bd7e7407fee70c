"""Seed path timing (ffplan.planner.planning.path_timing): minimum jerk, polylines, smoothing."""
from __future__ import annotations

import numpy as np

from ffplan.planner.planning.path_timing import Polyline, minimum_jerk, smooth_polyline

TOL_FD = 1e-6             # derivatives against central differences


def test_minimum_jerk_rest_to_rest():
    s, ds, dds = minimum_jerk(np.array([0.0, 1.0]))
    assert np.allclose(s, [0, 1]) and np.allclose(ds, 0) and np.allclose(dds, 0)
    tau, h = np.linspace(0.05, 0.95, 19), 1e-6
    sp, dsp, _ = minimum_jerk(tau + h)
    sm, dsm, _ = minimum_jerk(tau - h)
    s, ds, dds = minimum_jerk(tau)
    assert np.allclose(ds, (sp - sm) / (2 * h), atol=TOL_FD)
    assert np.allclose(dds, (dsp - dsm) / (2 * h), atol=TOL_FD)
    assert np.all(np.diff(s) > 0)
    assert minimum_jerk(1.5)[0] == 1.0 and minimum_jerk(-0.5)[0] == 0.0     # clipped


def test_polyline_arc_length():
    P = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 0.0], [3.0, 4.0]])     # a repeated waypoint
    L = Polyline(P)
    assert L.length == 7.0 and len(L.P) == 3
    x, t = L.at(1.5)
    assert np.allclose(x, [1.5, 0]) and np.allclose(t, [1, 0])
    x, t = L.at(5.0)
    assert np.allclose(x, [3, 2]) and np.allclose(t, [0, 1])
    assert np.allclose(L.at(-1)[0], P[0]) and np.allclose(L.at(99)[0], P[-1])
    point = Polyline(np.array([[1.0, 2.0]]))
    assert point.length == 0 and np.allclose(point.at(0.3)[0], [1, 2]) and not point.at(0.3)[1].any()


def test_smooth_polyline_keeps_the_ends_and_cuts_corners():
    P = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    S = smooth_polyline(P)
    assert np.allclose(S[0], P[0]) and np.allclose(S[-1], P[-1]) and len(S) > len(P)
    assert not any(np.allclose(p, P[1]) for p in S)          # the corner is cut
    assert Polyline(S).length < Polyline(P).length
    assert np.array_equal(smooth_polyline(P[:2]), P[:2])      # a segment stays


def test_at_many_is_at_at_every_arc_length():
    rng = np.random.default_rng(3)
    path = Polyline(rng.normal(size=(5, 2)))
    ls = np.concatenate([[-0.1, 0.0, path.length, path.length + 1.0], rng.uniform(0, path.length, 50)])
    X, T = path.at_many(ls)
    for l, x, t in zip(ls, X, T):
        x1, t1 = path.at(l)
        assert np.allclose(x, x1, atol=1e-15) and np.allclose(t, t1, atol=1e-15)
    X0, T0 = Polyline(np.zeros((2, 2))).at_many(ls)
    assert X0.shape == (len(ls), 2) and not T0.any()
