"""Paths inside one PIW interval (ffplan.planner.analysis.piw_path) flown by free-floating
resolved rate (ffplan.planner.model.resolved_rate.track_path, base from momentum).

Inside the PIW the tracking never meets a dynamic singularity; radial paths into the PDW
sometimes do (paper Figs. 12-13).
"""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.analysis.piw import analyze_workspace
from ffplan.planner.analysis.piw_path import PIWPath, piw_path
from ffplan.planner.analysis.vm import VirtualManipulator
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model.resolved_rate import track_path
from ffplan.planner.model.robot import get_robot

MARGIN = 0.05             # PDW widening [m]
SIGMA_MARGIN = 0.02       # sigma_min(J*) must stay above this along PIW paths [m/rad]
TOL_REACH = 1e-4          # final end-effector error of resolved-rate motion [m]
N_GRID = 40               # coarse grid for tests


@pytest.fixture(scope="module")
def planar2():
    return get_robot("planar2")


@pytest.fixture(scope="module")
def piw(planar2):
    return analyze_workspace(planar2, margin=MARGIN, n_grid=N_GRID)


def _start_in(piw, robot, vm, k, rng):
    """A random configuration (base at the origin of W) whose R(q) is in PIW interval k."""
    lo, hi = piw.piw_intervals[k]
    Q = rng.uniform(-np.pi, np.pi, (20000, robot.n))
    R = vm.radius(Q)
    ok = np.flatnonzero((R > lo + 0.2 * (hi - lo)) & (R < hi - 0.2 * (hi - lo)))
    return Q[rng.choice(ok)]


def test_piw_points_reachable_by_free_floating_resolved_rate(planar2, piw):
    """Points the PIW test accepts are joined by straight / arc paths inside the PIW without
    sigma_min(J*) dropping below SIGMA_MARGIN (free-floating resolved rate, base from momentum)."""
    rng = np.random.default_rng(20240607)
    vm = VirtualManipulator.from_robot(planar2)
    base0 = planar2.identity_base()
    rows = []
    for trial in range(6):
        k = trial % len(piw.piw_intervals)
        q0 = _start_in(piw, planar2, vm, k, rng)
        com = planar2.com(base0, q0)
        start = planar2.ee_position(base0, q0)
        assert piw.in_piw(start, com=com)
        while True:                                    # a goal the PIW test accepts, same interval
            goal = com[:2] + rng.uniform(-2.1, 2.1, 2)
            if piw.in_piw(goal, com=com) and \
                    piw.piw_component(np.linalg.norm(goal - com[:2])) == k:
                break
        path = piw_path(piw, start, goal, com=com)
        T = max(1.0, path.length / 0.4)
        res = track_path(planar2, base0, q0, path, T=T, steps=int(60 * T))
        R = np.linalg.norm(res.ee - com[:2], axis=1)
        rows.append((k, path.kind, path.length, res.min_sigma, res.final_error))
        assert res.min_sigma > SIGMA_MARGIN
        assert res.final_error < TOL_REACH
        assert all(piw.radius_in_piw(float(x)) for x in R)
        # the CM did not move (momentum conservation of the integration)
        com_end = planar2.com(res.base[-1], res.q[-1])
        assert np.linalg.norm(com_end - com) < 1e-6
    assert {r[1] for r in rows} == {"straight", "arc+radial"} or len(rows) < 2
    print("\nPIW paths (interval, kind, length m, min sigma, final error m):\n"
          + "\n".join(f"  {k} {kind:10s} {L:.3f} {s:.4f} {e:.1e}" for k, kind, L, s, e in rows))


def test_paths_into_the_pdw_can_meet_a_dynamic_singularity(planar2, piw):
    """Contrast (paper Figs. 12-13): radial paths that enter the outer PDW are path dependent:
    some meet a dynamic singularity (sigma_min(J*) ~ 0, tracking fails), some do not."""
    rng = np.random.default_rng(5)
    vm = VirtualManipulator.from_robot(planar2)
    base0 = planar2.identity_base()
    outer = piw.pdw_intervals[-1]
    hit = miss = 0
    for _ in range(6):
        q0 = _start_in(piw, planar2, vm, len(piw.piw_intervals) - 1, rng)
        com = planar2.com(base0, q0)[:2]
        start = planar2.ee_position(base0, q0)
        u = (start - com) / np.linalg.norm(start - com)
        goal = com + u * (outer[1] - 0.1)
        path = PIWPath("straight", com, start, goal, float(np.linalg.norm(goal - start)))
        with np.errstate(all="ignore"):
            res = track_path(planar2, base0, q0, path, T=3.0, steps=150)
        if res.min_sigma < 0.1 * SIGMA_MARGIN:
            hit += 1
        elif res.final_error < TOL_REACH:
            miss += 1
    print(f"\nradial paths into the PDW: {hit} met a dynamic singularity, {miss} did not")
    assert hit >= 1 and miss >= 1


def test_piw_path_shapes_and_errors(planar2, piw):
    """A path starts and ends on its points, its derivative is the finite difference of x(s),
    and points in different PIW intervals (or outside) are refused."""
    c = piw.com0[:2]
    (a0, b0), (a1, b1) = piw.piw_intervals[0], piw.piw_intervals[-1]
    r = 0.5 * (a1 + b1)
    for goal_angle in (0.4, 2.8):                      # a chord that stays out, one that dips in
        start = c + r * np.array([1.0, 0.0])
        goal = c + r * np.array([np.cos(goal_angle), np.sin(goal_angle)])
        path = piw_path(piw, start, goal)
        assert np.allclose(path(0.0)[0], start) and np.allclose(path(1.0)[0], goal)
        for s in (0.1, 0.5, 0.9):
            h = 1e-6
            fd = (path(s + h)[0] - path(s - h)[0]) / (2 * h)
            assert np.allclose(path(s)[1], fd, atol=1e-5), (path.kind, s)
            assert piw.radius_in_piw(float(np.linalg.norm(path(s)[0] - c)))
    assert {piw_path(piw, c + r * np.array([1.0, 0]), c + r * np.array([np.cos(a), np.sin(a)])).kind
            for a in (0.4, 2.8)} == {"straight", "arc+radial"}
    if len(piw.piw_intervals) > 1:
        with pytest.raises(InvalidRequestError):
            piw_path(piw, c + 0.5 * (a0 + b0) * np.array([1.0, 0]), c + r * np.array([1.0, 0]))
    with pytest.raises(InvalidRequestError):
        piw_path(piw, c + r * np.array([1.0, 0]), c + (piw.reachable[1] + 1.0) * np.array([1.0, 0]))
