"""Resolved-rate tracking of the workspace seed (ffplan.planner.planning.seed_tracking), and
its body term: the seed's null-space push away from the spacecraft's body, whose clearances are
measured independently here (pinocchio's segments, arm_segments, and coal's segment-box
distance over the seed's interpolated knots)."""
from __future__ import annotations

import numpy as np
import pytest
from body_util import coal_box_distance
from reach_goals_util import reachable_goals

from ffplan.planner.model.body import base_box, body_segments
from ffplan.planner.model.geometry import arm_segments
from ffplan.planner.model.simulate import free_floating, hermite
from ffplan.planner.planning import seed_tracking as ST
from ffplan.planner.planning.path_timing import Polyline
from ffplan.planner.model import momentum as mo
from ffplan.planner.planning.seed_tracking import (
    BODY_INFLUENCE_M,
    SUBSTEPS,
    body_cost,
    body_gradient,
    Kinematics,
    knots_from_fine,
    null_gradient,
    singularity_damping,
    substeps_for,
    track_path,
)
from ffplan.planner.planning.seed import make_seed
from ffplan.planner.planning.seed_trajectory import seed_margin
from ffplan.planner.problem import validation as V
from ffplan.planner.problem.loading import load_problem

TOL_TRACK_M = 1e-3        # the tracked path ends this close to its end point [m]
TOL_CM_M = 1e-6           # the replayed CM stays put under zero momentum [m]
TOL_KIN = 1e-12           # Kinematics vs the per-quantity momentum functions (rounding)
GOALS_SEED = 13           # seeded reachable spatial7-reach goals (tests/reach_goals_util.py, as bench_body)
PUSHED_GOAL = 8           # the one whose seed the body term moves off the body (measured: 0.002 -> 0.016 m)
GOALS_DRAWN = 20
SAMPLES = 10              # seed samples per knot interval
OLD_AT_MOST_M = 0.005     # without the body term that seed passes this close to the body [m] ...
GAIN_AT_LEAST_M = 0.01    # ... and the term adds at least this much clearance [m]


@pytest.fixture(scope="module")
def reach():
    return load_problem("planar3-reach")


def test_tracking_a_short_segment_reaches_its_end(reach):
    r = reach.robot_model()
    x0 = r.ee_position(reach.start.base, reach.start.q)
    x1 = x0 + np.array([0.05, -0.03])
    tr = track_path(reach, r, Polyline(np.vstack([x0, x1])), seed_margin(reach))
    assert not tr.aborted and tr.t_end == pytest.approx(reach.horizon.duration)
    assert len(tr.q) == reach.horizon.intervals * tr.substeps + 1 and tr.substeps == substeps_for(reach) >= SUBSTEPS
    assert np.linalg.norm(tr.x_end - x1) < TOL_TRACK_M
    t, q, qd = knots_from_fine(reach, tr)
    assert np.array_equal(t, reach.t_knots()) and not qd[0].any() and not qd[-1].any()
    ff = free_floating(r, t, q, qd, reach.start.base)
    assert np.abs(ff.com - ff.com[0]).max() < TOL_CM_M
    assert np.linalg.norm(ff.ee[-1] - x1) < 10 * TOL_TRACK_M


def test_tracking_aborts_below_the_margin(reach):
    r = reach.robot_model()
    x0 = r.ee_position(reach.start.base, reach.start.q)
    tr = track_path(reach, r, Polyline(np.vstack([x0, x0 + [0.05, 0.0]])), margin=10.0)
    assert tr.aborted and tr.t_end == 0.0 and len(tr.q) == 1 and np.allclose(tr.x_end, x0)


def test_damping_and_null_gradient(reach):
    assert singularity_damping(0.5, 0.1) == 0.0
    assert singularity_damping(0.05, 0.1) == pytest.approx(0.05 + 1e-4)
    r = reach.robot_model()
    mid = 0.5 * (r.lower + r.upper)
    g = null_gradient(reach, r, mid + 0.1, reach.start.base, margin=1e-6)
    assert np.allclose(g, 0.2 * 0.1 / (0.5 * (r.upper - r.lower)) ** 2)   # limit centring only


@pytest.mark.parametrize("name", ["planar3-reach", "spatial7-reach"])
def test_kinematics_agree_with_the_momentum_functions(name):
    pr = load_problem(name)
    r = pr.robot_model()
    rng = np.random.default_rng(4)
    q, base = r.random_q(rng), r.random_base(rng)
    k = Kinematics(pr, r).at(q, base)
    np.testing.assert_allclose(k["J"], mo.generalized_jacobian(r, q, base), rtol=0, atol=TOL_KIN)
    np.testing.assert_allclose(k["x"], r.ee_position(base, q), rtol=0, atol=TOL_KIN)
    np.testing.assert_allclose(k["Z"], mo.base_rate_map(r, q), rtol=0, atol=TOL_KIN)
    assert k["sigma"] == pytest.approx(mo.sigma_min(r, q, rows="position"), abs=TOL_KIN)
    assert k["sigma_sing"] == pytest.approx(mo.sigma_min(r, q), abs=TOL_KIN)


def test_the_body_gradient_is_the_derivative_of_the_body_cost():
    """body_gradient (analytic) against central differences of body_cost at seeded spatial7
    configurations, many of them with links inside the influence zone."""
    p = load_problem("spatial7-reach")
    r = p.robot_model()
    rng = np.random.default_rng(4)
    influence = p.limits.body_clearance_m + BODY_INFLUENCE_M
    near = 0
    for _ in range(40):
        q = r.random_q(rng, margin=0.2)
        Q = np.vstack([q + FD_H * e for e in np.eye(r.n)] + [q - FD_H * e for e in np.eye(r.n)])
        c = body_cost(r, Q, influence)
        ref = (c[:r.n] - c[r.n:]) / (2 * FD_H)
        g = body_gradient(r, q, influence)
        near += bool(np.any(ref))
        assert np.abs(g - ref).max() <= TOL_BODY_GRAD * max(1.0, np.abs(ref).max())
    assert near >= 20


FD_H = 1e-6             # central-difference step [rad]
TOL_BODY_GRAD = 1e-6    # analytic vs central differences (the FD error, ~h^2 and rounding / h)


@pytest.fixture
def default_on(monkeypatch):
    """The spatial default arm-body margin on, whatever validation's current default (on in ffplan,
    docs/problems.md)."""
    monkeypatch.setitem(V.DEFAULT_BODY_CLEARANCE_M, "free-flyer", V.BODY_CLEARANCE_M)


def _seed_clearance(problem, seed) -> float:
    """The seed's smallest arm-body distance over its interpolated knots: pinocchio's segments and
    coal's distance [m]."""
    robot = problem.robot_model()
    box, idx = base_box(robot), body_segments(robot)
    t = np.linspace(seed.t[0], seed.t[-1], SAMPLES * (len(seed.t) - 1) + 1)
    Q = hermite(seed.t, seed.q, seed.qd, t)[0]
    return min(coal_box_distance(box, *arm_segments(robot, robot.identity_base(), q, full=True)[j])
               for q in Q for j in idx)


def test_the_seed_pushes_the_links_away_from_the_body(default_on, monkeypatch):
    g = reachable_goals("spatial7-reach", GOALS_DRAWN, GOALS_SEED)[PUSHED_GOAL]
    pr = load_problem("spatial7-reach", {"goal": {"ee_position": g}})
    assert ST.body_kept(pr, pr.robot_model())
    new = _seed_clearance(pr, make_seed(pr))
    monkeypatch.setattr(ST, "BODY_WEIGHT", 0.0)             # the seed as it was: no body term
    old = _seed_clearance(pr, make_seed(pr))
    assert old <= OLD_AT_MOST_M and new >= old + GAIN_AT_LEAST_M, (old, new)


def test_the_body_term_is_for_spatial_robots_with_a_margin(default_on):
    for name, kept in (("spatial7-reach", True), ("spatial6-reach", True), ("planar3-edm", False)):
        pr = load_problem(name, {"limits": {"body_clearance_m": 0.05}})
        assert ST.body_kept(pr, pr.robot_model()) is kept
    off = load_problem("spatial7-reach", {"limits": {"body_clearance_m": False}})
    assert not ST.body_kept(off, off.robot_model())


def test_the_body_cost_is_zero_far_from_the_body_and_grows_towards_it():
    robot = load_problem("spatial7-reach").robot_model()
    q0 = np.array(load_problem("spatial7-reach").start.q, dtype=float)   # 0.1 m from the box
    assert ST.body_cost(robot, q0[None], 0.05)[0] == 0.0
    near = ST.body_cost(robot, q0[None], 0.15)[0]
    assert near > 0.0 and ST.body_cost(robot, q0[None], 0.3)[0] > near
