"""ffplan.planner.planning.guess: the order of the initial guesses, the library's distance
rule, and plans as seeds (guess_from_trajectory's consistency is in tests/test_gauss.py)."""
from __future__ import annotations

import numpy as np

from ffplan.planner.ocp.structure import build_ocp
from ffplan.planner.analysis.piw import planning_piw
from ffplan.planner.planning.guess import candidates, seed_from_plan, straight_first
from ffplan.planner.planning.request import load_request
from ffplan.planner.planning.seed import Seed
from ffplan.planner.planning.warmstart import SolutionLibrary, features, max_distance
from ffplan.planner.results.plan import Plan


def _kinds(cs):
    return [c.kind for c in cs]


def _library_with(req, shift: float):
    key = build_ocp(req.problem, sigma=False).structure
    lib = SolutionLibrary()
    f = features(req.problem).copy()
    f[-1] += shift                                   # another duration: distance = shift
    lib.add(key, f, np.zeros(3), np.zeros(3), None)
    return key, lib


def test_warm_then_seed_then_straight():
    req = load_request("planar3-reach")
    key, lib = _library_with(req, 0.5 * max_distance(True))
    extra: dict = {}
    cs = candidates(req, key, features(req.problem), lib, extra)
    assert _kinds(cs) == ["warm", "seed", "straight"]
    assert abs(cs[0].distance - 0.5 * max_distance(True)) < 1e-12 and extra == {}


def test_far_or_refused_library_solutions_are_not_tried():
    req = load_request("planar3-reach")
    key, lib = _library_with(req, 2 * max_distance(True))
    extra: dict = {}
    assert _kinds(candidates(req, key, features(req.problem), lib, extra)) == ["seed", "straight"]
    assert abs(extra["library_nearest_distance"] - 2 * max_distance(True)) < 1e-12
    key, lib = _library_with(req, 0.0)
    cold = load_request("planar3-reach", warm_start=False)
    assert _kinds(candidates(cold, key, features(req.problem), lib, {})) == ["seed", "straight"]
    off = load_request("planar3-reach", {"solver": {"warm_start": False}})
    assert _kinds(candidates(off, key, features(req.problem), lib, {})) == ["seed", "straight"]


def test_no_second_chance_for_a_given_seed_or_the_straight_line():
    s = Seed(t=np.zeros(2), q=np.zeros((2, 3)), qd=np.zeros((2, 3)), base=np.zeros((2, 3)),
             ee=np.zeros((2, 2)), rng_seed=None, planner_name="given", path_length=0.0, status="ok",
             message="")
    lib = SolutionLibrary()
    req = load_request("planar3-reach", seed=s)
    assert _kinds(candidates(req, None, features(req.problem), lib, {})) == ["seed"]
    req = load_request("planar3-reach", {"solver": {"initial_guess": "straight"}})
    assert _kinds(candidates(req, None, features(req.problem), lib, {})) == ["seed"]


def test_a_plan_becomes_a_seed():
    t = np.linspace(0, 1, 5)
    q = np.tile([0.1, 0.2, 0.3], (5, 1))
    p = Plan(problem="x", status="solved", robot={}, mode="free-floating", goal={}, joint_names=[],
             t=t, q=q, qd=np.zeros_like(q), base=np.zeros((5, 3)), ee=np.zeros((5, 2)))
    s = seed_from_plan(p, "3 s solution")
    assert s.planner_name == "3 s solution" and s.status == "ok" and "3 s solution" in s.message
    assert np.array_equal(s.q, q) and np.array_equal(s.t, t) and s.rng_seed is None


def test_straight_line_first_only_outside_the_starts_piw_interval():
    """A planar free-floating goal in another PIW interval than the start (the OMPL seed could
    only fall back to the reorientation seed) tries the straight line first; a goal in the
    start's interval, a spatial robot or a problem asking for the straight line do not."""
    req = load_request("planar3-reach")
    pr = req.problem
    res = planning_piw(req.robot, pr.limits.joint)
    c0 = pr.start_com()
    k0 = res.piw_component(res.radius_of(pr.goal.ee_position, c0))
    hi = max(res.piw_intervals[k0][1] + 0.02, 1.30)            # beyond the start's interval [m]
    far = load_request("planar3-reach", {"goal": {"ee_position": [float(c0[0] + hi), float(c0[1])]}})
    assert res.piw_component(res.radius_of(far.problem.goal.ee_position, c0)) != k0
    assert not straight_first(req) and straight_first(far)
    lib = SolutionLibrary()
    assert _kinds(candidates(far, None, features(far.problem), lib, {})) == ["straight", "seed"]
    assert _kinds(candidates(req, None, features(req.problem), lib, {})) == ["seed", "straight"]
    assert not straight_first(load_request("spatial7-reach"))
