"""ffplan.planner.model.body: the spacecraft body box, which segments keep clear of it, their distance
to it (against brute force and coal), and ``limits.body_clearance_m``: the OCP's rows keeping a plan
clear, from the start whenever the problem keeps a margin, its own or the default (the
``default_on`` fixture turns the default on whatever validation's current default), and kept by
the re-solves.  The plans' clearances are checked here independently:
pinocchio's forward kinematics (ffplan.planner.model.geometry) and coal's segment-box distance."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from body_util import coal_box_distance
from reach_goals_util import reachable_goals

from ffplan import plan
from ffplan.planner.errors import ProblemError
from ffplan.planner.model.body import (
    BaseBox,
    base_box,
    body_clearance,
    body_clearances,
    body_distance_gradients,
    body_segment_distances,
    body_segments,
    box_distances,
    segments_in_base,
)
from ffplan.planner.model.geometry import arm_segments
from ffplan.planner.model.robot import get_robot
from ffplan.planner.ocp.structure import build_ocp
from ffplan.planner.planning import torque_limits as TL
from ffplan.planner.planning.attempt import attempt, path_joints
from ffplan.planner.planning.builds import BuildCache
from ffplan.planner.planning.pipeline import set_up
from ffplan.planner.planning.request import load_request
from ffplan.planner.planning.session import Planner
from ffplan.planner.planning.warmstart import SolutionLibrary, features
from ffplan.planner.problem import validation as V
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.results.dense_check import dense_check

BRUTE_POINTS = 2001       # points per segment of the brute-force distance
BRUTE_TOL_M = 1e-3        # its resolution on segments up to ~1 m [m]
COAL_TOL_M = 1e-9         # exact segment-box distance vs coal's [m]
ROUNDING_M = 1e-12        # the same distance computed another way: rounding only [m]
NODE_GAP_TOL_M = 0.01     # the OCP keeps the margin at Gauss nodes and knots; between them it may dip this much [m]
CROSSING_GOAL = [0.9, -0.3]   # planar3-edm: the plan without the rows passes through the body here
MARGIN_M = 0.05
CHECK_PER_INTERVAL = 40   # this file's dense samples per knot interval (the dense check takes 10)
BUDGET_S = 120.0          # planner budget on a loaded 2-core machine [s]
GOALS_SEED = 13           # seeded reachable planar3-edm goals (tests/reach_goals_util.py) ...
GOALS_DRAWN = 20
BESIDE_X_M = 1.0          # ... right of x = 1 m in W (the box's face is at 0.5 m, the mount at (0.5, 0)):
BESIDE_GOALS = 4          # reachable without swinging round the body; the first few of them


@pytest.fixture
def default_on(monkeypatch):
    """The default arm-body margin on (limits.body_clearance_m left out = BODY_CLEARANCE_M; off
    for planar robots in ffplan), so that planar3-edm and spatial7-reach exercise it."""
    monkeypatch.setitem(V.DEFAULT_BODY_CLEARANCE_M, "planar", V.BODY_CLEARANCE_M)
    monkeypatch.setitem(V.DEFAULT_BODY_CLEARANCE_M, "free-flyer", V.BODY_CLEARANCE_M)


def _independent_clearance(robot, p) -> float:
    """The plan's smallest arm-body distance at CHECK_PER_INTERVAL samples per interval: the
    interpolant's joints, pinocchio's segments (arm_segments) and coal's distance [m]."""
    box, idx = base_box(robot), body_segments(robot)
    S = p.sample(np.linspace(0, p.t[-1], CHECK_PER_INTERVAL * (len(p.t) - 1) + 1))
    return min(coal_box_distance(box, *arm_segments(robot, robot.identity_base(), q, full=True)[j])
               for q in S.q for j in idx)


def _brute(box, a, b) -> float:
    P = a + np.linspace(0, 1, BRUTE_POINTS)[:, None] * (b - a)
    L = (P - box.center) @ box.rotation
    return float(np.min(np.linalg.norm(np.maximum(np.abs(L) - box.size / 2, 0.0), axis=1)))


@pytest.mark.parametrize("name", ["planar3", "spatial6", "spatial7"])
def test_segments_attached_at_the_mount_are_exempt(name):
    r = get_robot(name)
    idx = body_segments(r)
    S = segments_in_base(r, np.linspace(-0.5, 0.5, r.n))
    assert 0 not in idx and len(idx) >= r.n - 2
    assert all(np.linalg.norm(S[j, 0] - S[0, 0]) > 1e-6 for j in idx)
    W = arm_segments(r, r.identity_base(), np.linspace(-0.5, 0.5, r.n))     # the same segments in W
    assert np.allclose(W, S[..., : r.ee_dim], atol=1e-12)


@pytest.mark.parametrize("name", ["planar3", "spatial7"])
def test_body_clearance_equals_brute_force(name):
    r = get_robot(name)
    box, idx = base_box(r), body_segments(r)
    rng = np.random.default_rng(5)
    Q = rng.uniform(r.lower, r.upper, (12, r.n))
    want = np.array([min(_brute(box, *segments_in_base(r, q)[j]) for j in idx) for q in Q])
    got = body_clearances(r, Q)
    assert np.all(got <= want + ROUNDING_M) and np.all(got >= want - BRUTE_TOL_M), (got, want)
    np.testing.assert_allclose([body_clearance(r, q) for q in Q], got, rtol=0, atol=ROUNDING_M)
    assert np.any(got > 0.05) and np.any(got == 0.0)


@pytest.mark.parametrize("name", ["planar3", "spatial6", "spatial7"])
def test_body_clearances_are_the_least_segment_distance_to_the_bit(name):
    """The bounds that skip segments which cannot be the nearest leave the least distance as
    the exact distances of all segments give it (seeded configurations across the joint range,
    many with a link at or in the box)."""
    r = get_robot(name)
    rng = np.random.default_rng(11)
    Q = rng.uniform(r.lower, r.upper, (500, r.n))
    got = body_clearances(r, Q)
    want = body_segment_distances(r, Q).min(axis=1)
    np.testing.assert_array_equal(got, want)
    assert np.any(want == 0.0) and np.any(want > 0.05)


@pytest.mark.parametrize("name", ["planar3", "spatial6", "spatial7"])
def test_body_clearances_where_the_bounds_are_tight(name):
    """Joint angles at multiples of pi/2 (the home configuration first) put links along a box
    face's normal, where a segment's lower bound equals the nearest end's distance: rounding
    must not skip the nearest segment (it gave inf at planar3's and spatial7's home)."""
    r = get_robot(name)
    rng = np.random.default_rng(12)
    Q = np.clip(rng.choice([-np.pi / 2, 0.0, np.pi / 2, np.pi], size=(2000, r.n)), r.lower, r.upper)
    Q = np.vstack([np.zeros(r.n), Q])
    got = body_clearances(r, Q)
    want = body_segment_distances(r, Q).min(axis=1)
    assert np.isfinite(want).all()
    np.testing.assert_array_equal(got, want)


def test_box_distances_equal_coal():
    """Seeded segments against a rotated, off-centre box: some crossing it, some parallel to a face
    or a box axis, some points."""
    rng = np.random.default_rng(8)
    box = BaseBox(np.array([0.1, -0.2, 0.05]), pin.rpy.rpyToMatrix(0.3, -0.2, 1.0),
                  np.array([1.0, 0.6, 0.2]), "test")
    A = rng.uniform(-1.2, 1.2, (300, 3))
    B = rng.uniform(-1.2, 1.2, (300, 3))
    B[:50] = A[:50] + np.outer(rng.uniform(-1, 1, 50), box.rotation[:, 0])     # along a box axis
    B[50:100] = A[50:100] + np.cross(rng.uniform(-1, 1, (50, 3)), box.rotation[:, 2])   # in a face's plane
    B[100:110] = A[100:110] + 1e-9                                                 # (nearly) points
    got = box_distances(box, A, B)
    want = np.array([coal_box_distance(box, a, b) for a, b in zip(A, B)])
    assert np.abs(got - want).max() < COAL_TOL_M
    assert 20 < np.sum(got == 0.0) < 280            # both branches


def test_a_start_inside_the_margin_is_refused(default_on):
    for over in ({"limits": {"body_clearance_m": 0.02}}, None):     # given, and the default
        with pytest.raises(ProblemError) as e:
            load_problem("planar3-reach", over)                     # folded over the base
        assert e.value.field == "start.q" and "limits.body_clearance_m = 0.02 m" in str(e.value)
        assert "limits.body_clearance_m = false" in e.value.hint
    assert "(the default)" in str(e.value)
    assert load_problem("planar3-reach", {"limits": {"body_clearance_m": False}}).limits.body_clearance_m is None
    for bad in (2.0, 0.0, -0.1):        # 0 would ask for plans the dense check refuses (touching)
        with pytest.raises(ProblemError) as e:
            load_problem("spatial7-reach", {"limits": {"body_clearance_m": bad}})
        assert e.value.field == "limits.body_clearance_m"
    assert load_problem("spatial7-reach", {"limits": {"body_clearance_m": True}}).limits.body_clearance_m > 0


def test_the_default_margin_is_on_for_spatial_robots_and_off_for_planar_ones():
    """The shipped problems leave the margin out: the spatial ones load with 0.02 m as the
    default, the planar ones without (docs/problems.md "The default")."""
    for name in ("spatial6-reach", "spatial7-reach", "spatial7-fuel"):
        L = load_problem(name).limits
        assert L.body_clearance_m == 0.02 and L.body_default, name
    for name in ("planar3-reach", "planar3-edm", "planar2-pdw"):
        L = load_problem(name).limits
        assert L.body_clearance_m is None and not L.body_default, name


def test_every_kept_margin_has_rows_from_the_start(default_on):
    default = load_problem("planar3-edm")
    given = load_problem("planar3-edm", {"limits": {"body_clearance_m": 0.02}})
    off = load_problem("planar3-edm", {"limits": {"body_clearance_m": False}})
    assert default.limits.body_default and default.limits.body_clearance_m == V.BODY_CLEARANCE_M
    assert not given.limits.body_default and not off.limits.body_default and off.limits.body_clearance_m is None
    assert build_ocp(given).structure.body and build_ocp(default).structure.body      # any OCP keeps it
    assert not build_ocp(default, body=False).structure.body and not build_ocp(off, body=True).structure.body
    for pr in (default, given):             # the pipeline builds both with the rows from the start
        assert set_up(Planner(), load_request(pr))[0].structure.body
    assert default.structure_key() == given.structure_key() != off.structure_key()
    lims = [x.to_dict()["limits"] for x in (default, given, off)]
    assert "body_clearance_m" not in lims[0] and lims[1]["body_clearance_m"] == 0.02
    assert lims[2]["body_clearance_m"] is False
    assert load_problem(default.to_dict()).limits.body_default        # the default loads back so


def test_the_rows_keep_a_plan_out_of_the_body_and_the_dense_check_catches_one_that_is_not(default_on):
    r = get_robot("planar3")
    out, plans = {}, {}
    for lim in (False, MARGIN_M):
        over = {"goal": {"ee_position": CROSSING_GOAL}, "limits": {"body_clearance_m": lim}}
        p = plan("planar3-edm", over, time_budget_s=BUDGET_S, warm_start=False)
        assert p.status == "solved", p.error
        out[lim], plans[lim] = _independent_clearance(r, p), p
        assert p.metrics["limits_body_clearance_m"] == (lim or None)
    assert out[False] == 0.0                                   # without the rows it passes through
    assert out[MARGIN_M] >= MARGIN_M - NODE_GAP_TOL_M, out
    assert plans[MARGIN_M].extra["ng"] > plans[False].extra["ng"]        # the rows from the start
    v = plans[MARGIN_M].verification
    assert v["dense_passed"] and v["dense_min_body_clearance_m"] >= MARGIN_M - NODE_GAP_TOL_M
    assert plans[False].verification["dense_min_body_clearance_m"] is None      # off: not checked
    strict = load_problem("planar3-edm", {"goal": {"ee_position": CROSSING_GOAL},
                                          "limits": {"body_clearance_m": MARGIN_M}})
    rep = dense_check(plans[False], strict)                    # the crossing plan, checked with the rows on
    assert not rep.passed and rep.min_body_clearance_m == 0.0
    assert "limits.body_clearance_m" in " ".join(rep.reasons)


def test_the_default_margin_has_rows_from_the_start(default_on):
    """Seeded goals beside the body: each plan keeps the default margin, solved with the rows
    from the start; planned with the margin off, some of the same goals come
    closer than the margin (the rows matter)."""
    r, margin = get_robot("planar3"), V.BODY_CLEARANCE_M
    goals = [g for g in reachable_goals("planar3-edm", GOALS_DRAWN, GOALS_SEED) if g[0] > BESIDE_X_M]
    closer, ng = 0, _ng_without_rows()
    for g in goals[:BESIDE_GOALS]:
        p = plan("planar3-edm", {"goal": {"ee_position": g}}, time_budget_s=BUDGET_S, warm_start=False)
        assert p.status == "solved", (g, p.error)
        assert _independent_clearance(r, p) >= margin - NODE_GAP_TOL_M, g
        assert p.verification["dense_min_body_clearance_m"] >= margin - NODE_GAP_TOL_M
        assert p.metrics["limits_body_clearance_m"] == margin and p.extra["ng"] > ng
        off = plan("planar3-edm", {"goal": {"ee_position": g}, "limits": {"body_clearance_m": False}},
                   time_budget_s=BUDGET_S, warm_start=False)
        assert off.status == "solved" and off.extra["ng"] == ng
        closer += _independent_clearance(r, off) < margin
    assert closer >= 1


def _ng_without_rows() -> int:
    """Constraint rows of planar3-edm's NLP without the body rows (the default's first solve)."""
    pr = load_problem("planar3-edm", {"limits": {"body_clearance_m": False}})
    return BuildCache().get(build_ocp(pr, sigma=False))[0].transcription.ng


def test_the_torque_re_solve_keeps_the_body_rows(default_on, monkeypatch):
    """A crossing goal solved with the default margin's rows from the start (the pipeline's
    set-up), then re-solved with the URDF's torque limits (the trigger replaced: any solution asks
    for them): the re-solve keeps the rows, and its solution the margin."""
    req = load_request("planar3-edm", {"goal": {"ee_position": CROSSING_GOAL}},
                       time_budget_s=BUDGET_S, warm_start=False)
    planner = Planner()
    ocp, built, _ = set_up(planner, req)
    extra: dict = {"attempts": []}
    out = attempt(req, ocp, built, SolutionLibrary(), features(req.problem), extra)
    assert out.result.converged and ocp.structure.body and not ocp.structure.torque
    monkeypatch.setattr(TL, "path_torque_ratio", lambda ocp, sol: 2.0)
    out = TL.add_torque_limits(req, out, planner.builds, extra)
    s = out.ocp.structure
    assert out.result.converged and s.torque and s.body == ocp.structure.body
    assert extra["torque_resolve"]["peak_torque_ratio_before"] == 2.0
    assert "torque" in [a.get("kind") for a in extra["attempts"]]
    Q = path_joints(out.ocp, out.transcription.unpack(out.result.x), CHECK_PER_INTERVAL)
    assert min(body_clearance(out.ocp.robot, q) for q in Q) >= V.BODY_CLEARANCE_M - NODE_GAP_TOL_M


FD_H_RAD = 1e-6             # central-difference step [rad]
TOL_GRAD = 1e-8             # analytic distance gradient vs central differences [m/rad]
TOL_SAME_M = 1e-12          # the same distances by two numpy paths (rounding) [m]
SMOOTH_M = 1e-3             # segments this far from the box: the distance is smooth there [m]


@pytest.mark.parametrize("name", ["spatial7", "spatial6"])
def test_body_distance_gradients_are_the_derivatives_of_the_exact_distances(name):
    """body_distance_gradients at seeded configurations: the distances are
    body_segment_distances' and the gradients their central differences (segments clear of
    the box by 1 mm, where the distance is smooth)."""
    r = get_robot(name)
    rng = np.random.default_rng(8)
    checked = 0
    for _ in range(30):
        q = r.random_q(rng, margin=0.2)
        d, G = body_distance_gradients(r, q)
        assert np.allclose(d, body_segment_distances(r, q[None])[0], rtol=0, atol=TOL_SAME_M)
        fd = np.array([(body_segment_distances(r, (q + FD_H_RAD * e)[None])[0]
                        - body_segment_distances(r, (q - FD_H_RAD * e)[None])[0]) / (2 * FD_H_RAD)
                       for e in np.eye(r.n)]).T
        ok = d > SMOOTH_M
        assert np.abs(G[ok] - fd[ok]).max(initial=0.0) <= TOL_GRAD
        assert np.all(G[d == 0] == 0)
        checked += int(ok.sum())
    assert checked > 50
