"""The OMPL seed (ffplan.planner.planning.ompl_seed): workspace paths inside the PIW, tracked by
free-floating resolved rate; every claim re-checked from the knots (tests/seed_util.py)."""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.analysis.piw import piw_band, planning_piw
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import get_robot
from ffplan.planner.planning.ompl_seed import RESOLUTION, WorkspaceRegion, ompl_seed
from ffplan.planner.planning.seed import straight_seed
from ffplan.planner.planning.seed_trajectory import SeedError
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.problem.reach import reach_radii
from seed_util import TOL_SEED_EE_M, link_clearance, replay, verify


@pytest.fixture(scope="module")
def reach():
    return load_problem("planar3-reach")


def test_planar3_reach_seed_reaches_goal(reach):
    s = ompl_seed(reach)
    assert s.status == "ok" and s.rng_seed == reach.solver.seed
    # in the PIW whenever ffplan.planner.analysis.piw puts start and goal in one PIW interval
    err = verify(reach, s, piw=s.piw_band is not None)
    assert err < TOL_SEED_EE_M


def _piw_case(rng):
    """planar3-reach moved so that start and goal radii lie in one PIW interval of the current
    ffplan.planner.analysis.piw analysis (inside the joint limits), with a goal 90 deg round the CM."""
    r = get_robot("planar3")
    ws = planning_piw(r, True)
    lo, hi = max(ws.piw_intervals, key=lambda iv: iv[1] - iv[0])
    for _ in range(5000):
        # 1 rad inside the limits: starts close to a limit let the resolved rate run into it
        # (the PIW excludes singularities, not limits)
        q0 = r.random_q(rng, margin=1.0)
        R0 = mo.ee_cm_distance(r, q0)
        if lo + 0.05 < R0 < hi - 0.05 and mo.sigma_min(r, q0) > 0.3:
            break
    else:
        pytest.fail(f"no start found in the PIW interval {(lo, hi)}")
    c0 = r.com(r.identity_base(), q0)[:2]
    x0 = r.ee_position(r.identity_base(), q0)
    a = np.arctan2(*(x0 - c0)[::-1]) + np.pi / 2
    Rg = 0.5 * (R0 + min(hi - 0.05, R0 + 0.1))
    goal = c0 + Rg * np.array([np.cos(a), np.sin(a)])
    return load_problem("planar3-reach", {"start": {"q": q0.tolist()},
                                          "goal": {"ee_position": goal.tolist()}}), (lo, hi)


def test_seed_states_in_piw():
    p, band = _piw_case(np.random.default_rng(11))
    s = ompl_seed(p)
    assert s.status == "ok" and s.piw_band is not None
    assert s.piw_band[0] <= band[0] + 1e-12 or s.piw_band == tuple(band)
    print(f"PIW case: band {band}, start R {mo.ee_cm_distance(p.robot_model(), p.start.q):.3f} m")
    err = verify(p, s, piw=True)
    assert err < TOL_SEED_EE_M


def test_ompl_seed_deterministic_for_fixed_seed():
    p = load_problem("planar3-obstacle")
    a, b = ompl_seed(p), ompl_seed(p)
    assert np.array_equal(a.path, b.path) and np.array_equal(a.q, b.q)
    c = ompl_seed(load_problem("planar3-obstacle", {"solver": {"seed": 12345}}))
    assert c.rng_seed == 12345
    print(f"seed 8 path {a.path_length:.4f} m ({len(a.path)} waypoints), seed 12345 path "
          f"{c.path_length:.4f} m ({len(c.path)} waypoints)")
    assert not (a.path.shape == c.path.shape and np.array_equal(a.path, c.path))


def test_planar3_obstacle_seed_goes_around(reach):
    p = load_problem("planar3-obstacle")
    s = ompl_seed(p)
    assert s.status == "ok" and s.min_clearance >= 0
    err = verify(p, s, piw=s.piw_band is not None)
    assert err < TOL_SEED_EE_M
    # the straight joint line of the same problem hits the obstacle (what the seed avoids)
    st = straight_seed(p)
    qs, bases, _ = replay(p, st)
    hit = min(link_clearance(p, b, qq) for b, qq in zip(bases, qs))
    print(f"straight seed: min link clearance {hit:.4f} m, status {st.status}")
    assert hit < 0 and st.status == "unchecked"


def test_spatial7_reach_seed():
    p = load_problem("spatial7-reach")
    s = ompl_seed(p)
    assert s.status == "ok"
    # the spatial PIW (full-row singularities) does not contain this start: no band, margin checked
    assert s.piw_band is None and "PIW band not applied" in s.message
    err = verify(p, s, piw=False)
    assert err < TOL_SEED_EE_M


def test_no_path_gives_typed_error(reach):
    g = reach.goal.ee_position
    # ten overlapping discs on a circle of 0.12 m about the goal: the goal itself is clear
    # (0.06 m > the 0.04 m ee clearance) but no path gets in
    ring = [{"type": "sphere", "center": (g + 0.12 * np.array([np.cos(a), np.sin(a)])).tolist(),
             "radius": 0.06} for a in np.linspace(0, 2 * np.pi, 10, endpoint=False)]
    p = load_problem("planar3-reach", {"obstacles": ring})
    with pytest.raises(SeedError) as ei:
        ompl_seed(p, time_limit_s=0.3)
    assert ei.value.field == "goal.ee_position" and ei.value.code == "SOLVER_FAILED"
    assert "found no workspace path" in str(ei.value)


def test_free_flying_ompl_seed_holds_the_base():
    p = load_problem("planar3-edm")
    s = ompl_seed(p)
    err = verify(p, s, piw=False)
    assert err < TOL_SEED_EE_M
    assert np.allclose(s.base, p.start.base)          # held by the jets


def _segment_points(region, resolution=RESOLUTION):
    lo, hi = region.bounds
    n = int(np.ceil(np.linalg.norm(region.xg - region.x0) / (resolution * np.linalg.norm(hi - lo)))) + 1
    return region.x0 + np.linspace(0, 1, n)[:, None] * (region.xg - region.x0)


def test_the_straight_segment_is_taken_exactly_when_each_checked_point_is_valid():
    """Seeded goals about planar3-reach's goal, each with a forbidden ball near the segment's
    middle: WorkspaceRegion.straight returns the segment iff every point at OMPL's motion
    resolution passes the region's own (per-point) validity test; a ball on its middle refuses
    it; the seed names the planner it used."""
    rng = np.random.default_rng(21)
    base = load_problem("planar3-reach")
    robot = base.robot_model()
    band, _ = piw_band(base)
    kinds = {True: 0, False: 0}
    for _ in range(60):
        g = np.asarray(base.goal.ee_position) + rng.uniform(-1.2, 1.2, size=2)
        if not _in_reach(robot, base, g):
            continue
        p = load_problem("planar3-reach", {"goal": {"ee_position": g.tolist()}})
        region = WorkspaceRegion(p, robot, band)
        try:
            region.admit_ends()
        except SeedError:
            continue
        mid = 0.5 * (region.x0 + region.xg)        # a ball near the segment: on it or not
        region.forbidden.append((tuple(mid + rng.uniform(-0.3, 0.3, size=2)), 0.06))
        expect = all(region.valid(tuple(x)) for x in _segment_points(region))
        got = region.straight()
        assert (got is not None) == expect
        kinds[expect] += 1
        if expect:
            assert np.array_equal(got, [region.x0, region.xg])
            dense = _segment_points(region, RESOLUTION / 10)          # 10x denser than checked
            bad = sum(not region.valid(tuple(x)) for x in dense)
            assert bad <= 2, f"{bad} of {len(dense)} points between the checked ones are invalid"
            region.forbidden.append((tuple(mid), 0.01))
            assert region.straight() is None
    print(f"straight segment valid on {kinds[True]} goals, refused on {kinds[False]}")
    assert kinds[True] >= 5 and kinds[False] >= 5, kinds
    s = ompl_seed(base)
    region = WorkspaceRegion(base, robot, band)
    region.admit_ends()
    name = "straight segment" if region.straight() is not None else "RRTConnect"
    assert s.planner_name == f"{name} (workspace)" and name in s.message


def _in_reach(robot, problem, g) -> bool:
    rmin, rmax = reach_radii(robot, "cm", problem.limits.joint)
    r = float(np.linalg.norm(g - problem.start_com()[:2]))
    return rmin + 0.03 < r < rmax - 0.03
