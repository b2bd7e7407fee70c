"""OMPL seed paths and the straight seed.

Every claim of a seed is re-checked here from its knots alone with independent code:
the base motion by :func:`ffplan.planner.model.simulate.free_floating` (pinocchio, RK4), sigma_min by
:func:`ffplan.planner.model.momentum.sigma_min_jstar`, the PIW by :mod:`ffplan.planner.analysis.singularity` applied to
the replayed end-effector positions in W, obstacle clearance from pinocchio joint placements.
"""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.model import momentum as mo
from ffplan.planner.problem.problem import load_problem
from ffplan.planner.planning.seed import SeedError, make_seed, ompl_seed, piw_result, straight_seed
from ffplan.planner.model.simulate import free_floating, hermite

TOL_SEED_EE_M = 1e-3        # OMPL seed: final end effector within this of the goal [m]
TOL_REPLAY = 1e-7           # seed base/ee vs an independent replay of its knots (RK4 with other
                            # substeps: the discretisation difference over 10 s is ~6e-9)
TOL_IK_M = 1e-9             # straight seed, free-flying: IK end point on the goal [m]
SAMPLES = 8                 # check samples per knot interval
MIN_LINK_CLEARANCE_M = 0.0  # link points outside every obstacle


def _replay(p, s, samples=SAMPLES):
    """Dense samples of the seed's knot trajectory: (q, base, ee) with an independent replay."""
    r = p.robot_model()
    N = len(s.t) - 1
    tt = np.linspace(s.t[0], s.t[-1], N * samples + 1)
    if p.free_floating:
        res = free_floating(r, s.t, s.q, s.qd, p.start.base, substeps=4 * samples, t_out=tt)
        return res.q, res.base, res.ee
    qs, _, _ = hermite(s.t, s.q, s.qd, tt)
    b = np.tile(p.start.base, (len(tt), 1))
    return qs, b, np.array([r.ee_position(p.start.base, qq) for qq in qs])


def _link_clearance(p, base, q):
    """Smallest distance of the arm (segments between joint origins and the ee) to the obstacles:
    exact segment-sphere distance (the shipped obstacles are spheres), dense points for boxes."""
    import pinocchio as pin
    r = p.robot_model()
    pin.framesForwardKinematics(r.model, r.data, r.qfull(base, q))
    pts = [r.data.oMi[j].translation[: r.ee_dim].copy() for j in range(2, r.model.njoints)]
    pts.append(r.data.oMf[r.ee_id].translation[: r.ee_dim].copy())
    best = np.inf
    for o in p.obstacles:
        for a, b in zip(pts[:-1], pts[1:]):
            if o.type == "sphere":
                s = np.clip((o.center - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
                d = np.linalg.norm(a + s * (b - a) - o.center) - o.radius
            else:
                d = min(o.distance((1 - s) * a + s * b) for s in np.linspace(0, 1, 401))
            best = min(best, d)
    return best


def _verify(p, s, *, piw: bool):
    r = p.robot_model()
    N = p.horizon.intervals
    assert s.t.shape == (N + 1,) and s.q.shape == (N + 1, r.n) and s.qd.shape == (N + 1, r.n)
    assert s.base.shape == (N + 1, r.pose_dim) and s.ee.shape == (N + 1, r.ee_dim)
    assert np.allclose(s.q[0], p.start.q) and not s.qd[0].any() and not s.qd[-1].any()
    qs, bases, ees = _replay(p, s)
    # the seed's own base / ee are those of a replay of its knots
    assert np.abs(bases[::SAMPLES] - s.base).max() < TOL_REPLAY
    assert np.abs(ees[::SAMPLES] - s.ee).max() < TOL_REPLAY
    margin = max(p.solver.sigma_margin, 0.02)
    if p.free_floating:
        sig = np.array([mo.sigma_min_jstar(r, qq) for qq in qs])
    else:
        sig = np.array([np.linalg.svd(mo.fixed_base_jacobian(r, qq, rows=mo.singularity_rows(r)),
                                      compute_uv=False)[-1] for qq in qs])
    assert sig.min() >= margin, sig.min()
    assert np.all(qs >= r.lower) and np.all(qs <= r.upper)
    clear = min(_link_clearance(p, b, qq) for b, qq in zip(bases, qs))
    assert clear > MIN_LINK_CLEARANCE_M
    inside = None
    if piw:
        ws = piw_result(r, True)
        c0 = p.start_com()
        inside = [ws.in_piw(x, com=c0) for x in ees]
        assert all(inside), f"{inside.count(False)} samples outside the PIW"
    err = s.ee_error(p.goal.ee_position)
    print(f"{p.name}: {s.planner_name}, rng_seed {s.rng_seed}, path {s.path_length:.3f}, "
          f"final ee error {err:.2e} m, min sigma {sig.min():.4f} (>= {margin}), "
          f"min link clearance {clear:.4f} m, in PIW {None if inside is None else all(inside)}, "
          f"max rate/limit {s.checks.get('max_rate_ratio'):.2f}, {s.plan_time_s:.2f} s")
    return err


@pytest.fixture(scope="module")
def reach():
    return load_problem("planar3-reach")


def test_planar3_reach_seed_reaches_goal(reach):
    s = ompl_seed(reach)
    assert s.status == "ok" and s.rng_seed == reach.solver.seed
    # in the PIW whenever ffplan.planner.analysis.singularity puts start and goal in one PIW interval
    err = _verify(reach, s, piw=s.piw_band is not None)
    assert err < TOL_SEED_EE_M


def _piw_case(rng):
    """planar3-reach moved so that start and goal radii lie in one PIW interval of the current
    ffplan.planner.analysis.singularity analysis (inside the joint limits), with a goal 90 deg round the CM."""
    from ffplan.planner.model.robot import get_robot
    r = get_robot("planar3")
    ws = piw_result(r, True)
    lo, hi = max(ws.piw_intervals, key=lambda iv: iv[1] - iv[0])
    for _ in range(5000):
        # 1 rad inside the limits: the planning PIW within the limits (issue 3) reaches R = 0.91 m,
        # where starts closer to a limit let the resolved rate run into it (the PIW excludes
        # singularities, not limits; margin 0.5 rad: 4 of 16 draws failed, 1 rad: 2 of 16)
        q0 = r.random_q(rng, margin=1.0)
        R0 = mo.ee_cm_distance(r, q0)
        if lo + 0.05 < R0 < hi - 0.05 and mo.sigma_min_jstar(r, q0) > 0.3:
            break
    else:
        pytest.skip(f"no start found in the PIW interval {(lo, hi)}")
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
    err = _verify(p, s, piw=True)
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
    err = _verify(p, s, piw=s.piw_band is not None)
    assert err < TOL_SEED_EE_M
    # the straight joint line of the same problem hits the obstacle (what the seed avoids)
    st = straight_seed(p)
    qs, bases, _ = _replay(p, st)
    hit = min(_link_clearance(p, b, qq) for b, qq in zip(bases, qs))
    print(f"straight seed: min link clearance {hit:.4f} m, status {st.status}")
    assert hit < 0 and st.status == "unchecked"


def test_spatial7_reach_seed():
    p = load_problem("spatial7-reach")
    s = ompl_seed(p)
    assert s.status == "ok"
    # the spatial PIW (full-row singularities) does not contain this start: no band, margin checked
    assert s.piw_band is None and "PIW band not applied" in s.message
    err = _verify(p, s, piw=False)
    assert err < TOL_SEED_EE_M


def test_free_flying_seeds():
    p = load_problem("planar3-edm")
    s = ompl_seed(p)
    err = _verify(p, s, piw=False)
    assert err < TOL_SEED_EE_M
    assert np.allclose(s.base, p.start.base)          # held by the jets
    st = straight_seed(p)
    _verify(p, st, piw=False)
    assert st.ee_error(p.goal.ee_position) < TOL_IK_M


def test_straight_seed_misses_under_free_floating(reach):
    """The straight joint line to the IK solution (base attitude at its start value) ends away
    from the goal: the base turns during the motion (Sec. VI-F)."""
    st = straight_seed(reach)
    s = ompl_seed(reach)
    e_st, e_om = st.ee_error(reach.goal.ee_position), s.ee_error(reach.goal.ee_position)
    dth = abs(st.base[-1, 2] - reach.start.base[2])
    print(f"planar3-reach: straight seed misses by {e_st:.4f} m (base turned {dth:.4f} rad), "
          f"OMPL seed by {e_om:.2e} m")
    assert e_st > 10 * TOL_SEED_EE_M and dth > 1e-3 and e_om < TOL_SEED_EE_M


def test_goal_outside_piw_gets_reorientation_seed():
    """planar2-pdw: the goal is in the PDW and, with the base at its start attitude, out of the
    joint limits; the seed turns the base first with joint-space loops (paper Fig. 14)."""
    p = load_problem("planar2-pdw")
    with pytest.raises(SeedError):
        straight_seed(p)                 # no IK solution at the start attitude
    s = ompl_seed(p)
    assert s.status == "ok" and "reorientation" in s.planner_name and s.checks["loops"] >= 1
    err = _verify(p, s, piw=False)
    dth = s.base[-1, 2] - p.start.base[2]
    print(f"planar2-pdw: {s.checks['loops']} loop(s) of {s.checks['loop_radius_rad']:.3f} rad, "
          f"base turned {dth:.3f} rad")
    assert err < TOL_SEED_EE_M and abs(dth) > 0.1


def test_no_path_gives_typed_error_and_fallback(reach):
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
    s = make_seed(p, time_limit_s=0.3)
    assert s.status == "fallback" and s.planner_name == "straight" and "OMPL seed failed" in s.message
