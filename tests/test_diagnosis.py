"""ffplan.planner.planning.diagnosis: an INFEASIBLE fixed duration is explained by a longer one.

The infeasible request is chosen by a physical bound, not by a case that happened to fail:
planar3-reach restores the base attitude, and under zero momentum the CM stays at ``c0``, so
the final configuration ``q_g`` must put the Virtual Manipulator's end point on the goal with
the base at its start attitude (an IK family, one dimension for three joints).  Every joint
moves at most ``rate`` [rad/s] and the joint limits forbid wrapping, so no plan is shorter
than ``min over the IK family of max_i |q_g,i - q0_i| / rate_i`` [s] (:func:`travel_bound`).
A random goal whose bound exceeds the horizon is infeasible, whatever the solver does.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from ffplan.planner.analysis.piw import planning_piw
from ffplan.planner.analysis.vm import VirtualManipulator
from ffplan.planner.errors import ProblemError
from ffplan.planner.planning import diagnosis
from ffplan.planner.planning.request import load_request
from ffplan.planner.planning.session import Planner
from ffplan.planner.problem.loading import deep_merge, load_problem
from ffplan.planner.results.plan import Plan
from ffplan.planner.results.replay import replay

PROBLEM = "planar3-reach"
FIXED = {"horizon": {"duration": 2.0}}   # a fixed duration [s] (the shipped one is a range)
BUDGET_S = 120.0           # generous wall-time budget: seeds take seconds on a loaded 2-core box
EE_TOL_M = 1e-3            # replay tolerance [m]
ATT_TOL_RAD = 1e-3         # replay tolerance [rad]
Q1_GRID = 361              # first-joint grid of the IK family sweep
NEWTON_STARTS = 6          # Newton starts of the two remaining joints per grid value
NEWTON_ITERATIONS = 20
IK_TOL_M = 1e-10           # residual of an accepted IK solution [m]
GRID_SLACK_S = 0.02        # the swept bound may exceed the true one by the grid step / rate [s]
RATE_RAD_S = 0.5           # the request's joint rate limit (planar3-reach's 2 rad/s put nearly
                           # every reachable goal within its 2 s)
BOUND_OVER_T = (1.15, 1.45)   # pick a goal whose bound is this many horizons: infeasible at T,
                              # solvable well within DIAG_FACTOR x T
GOAL_SEED = 3


def _ik_family(vm: VirtualManipulator, att0: float, goal, lo, hi) -> np.ndarray:
    """Configurations in [lo, hi] with the VM end point at ``goal`` and the base at ``att0``
    (vectorised Newton on joints 2-3 for every first-joint grid value). Shape (K, 3)."""
    rng = np.random.default_rng(0)
    q1 = np.linspace(lo[0], hi[0], Q1_GRID)
    Q = np.column_stack([np.repeat(q1, NEWTON_STARTS),
                         rng.uniform(-np.pi, np.pi, size=(Q1_GRID * NEWTON_STARTS, 2))])
    h = 1e-7
    for _ in range(NEWTON_ITERATIONS):
        r = vm.end_point(att0, Q) - goal
        J = np.empty((len(Q), 2, 2))
        for j in (1, 2):
            Qh = Q.copy()
            Qh[:, j] += h
            J[:, :, j - 1] = (vm.end_point(att0, Qh) - goal - r) / h
        ok = np.abs(np.linalg.det(J)) > 1e-12
        step = np.zeros((len(Q), 2))
        step[ok] = np.linalg.solve(J[ok], r[ok][..., None])[..., 0]
        Q[:, 1:] -= np.clip(step, -0.5, 0.5)
    Q[:, 1:] = (Q[:, 1:] + np.pi) % (2 * np.pi) - np.pi          # the in-limits representative
    res = np.linalg.norm(vm.end_point(att0, Q) - goal, axis=1)
    keep = (res < IK_TOL_M) & np.all((Q >= lo) & (Q <= hi), axis=1)
    return Q[keep]


def travel_bound(problem, goal) -> float:
    """Shortest duration [s] any plan of ``problem`` to ``goal`` can have (module docstring)."""
    robot = problem.robot_model()
    vm = VirtualManipulator.from_robot(robot, base0=problem.start.base, q0=problem.start.q)
    att0 = float(problem.start.base[2])
    Q = _ik_family(vm, att0, np.asarray(goal, dtype=float), robot.lower, robot.upper)
    assert len(Q), "the goal has no IK solution with the start attitude"
    travel = np.abs(Q - problem.start.q) / problem.limits.rate
    return float(travel.max(axis=1).min())


def _request(goal) -> dict:
    return {"goal": {"ee_position": np.asarray(goal).tolist()}, "limits": {"rate": RATE_RAD_S},
            **FIXED}


@pytest.fixture(scope="module")
def infeasible_goal():
    """``(overrides, bound [s])``: the first random reachable goal (joint angles uniform in the
    limits, end point at the start attitude, in the start's PIW interval) whose travel bound at
    RATE_RAD_S is BOUND_OVER_T horizons."""
    pr = load_problem(PROBLEM, {"limits": {"rate": RATE_RAD_S}, **FIXED})
    robot = pr.robot_model()
    vm = VirtualManipulator.from_robot(robot, base0=pr.start.base, q0=pr.start.q)
    piw = planning_piw(robot, pr.limits.joint)
    c0 = pr.start_com()
    k0 = piw.piw_component(piw.radius_of(robot.ee_position(pr.start.base, pr.start.q), c0))
    T = pr.horizon.duration
    rng = np.random.default_rng(GOAL_SEED)
    for _ in range(400):
        goal = vm.end_point(float(pr.start.base[2]), rng.uniform(robot.lower, robot.upper))
        if piw.piw_component(piw.radius_of(goal, c0)) != k0:
            continue
        try:
            load_problem(PROBLEM, _request(goal))
        except ProblemError:
            continue
        bound = travel_bound(pr, goal)
        if BOUND_OVER_T[0] * T < bound < BOUND_OVER_T[1] * T:
            print(f"goal {np.round(goal, 3).tolist()} m: no plan shorter than {bound:.3f} s "
                  f"(horizon {T:g} s at {RATE_RAD_S:g} rad/s)")
            return _request(goal), bound
    pytest.fail("no random goal with the travel bound wanted")


def _roundtrip(plan: Plan) -> Plan:
    return Plan.from_dict(json.loads(plan.to_json()))


def test_travel_bound_of_the_shipped_goal_is_below_its_horizon():
    pr = load_problem(PROBLEM, FIXED)
    b = travel_bound(pr, pr.goal.ee_position)
    print(f"{PROBLEM}: shipped goal needs at least {b:.3f} s of the {pr.horizon.duration:g} s")
    assert 0 < b < pr.horizon.duration


def test_infeasible_duration_is_diagnosed_and_the_suggestion_is_solved(infeasible_goal):
    """The plan stays failed / INFEASIBLE, names a longer duration, and a fresh plan at that
    duration (the normal seed pipeline, no warm start) is solved and replays."""
    over, bound = infeasible_goal
    T = load_problem(PROBLEM, FIXED).horizon.duration
    planner = Planner()
    p = planner.plan(PROBLEM, over, time_budget_s=BUDGET_S, warm_start=False)
    d = p.extra.get("diagnosis")
    print(f"bound {bound:.3f} s > T = {T:g} s: {p.status} {p.error['code']}; diagnosis {d}; "
          f"message: {p.error['message']}")
    assert p.status == "failed" and not p.solved and p.error["code"] == "INFEASIBLE"
    runs = p.extra["attempts"]       # every guess failed: the first once more with the filter-only solver
    retry = [a for a in runs if a.get("line_search") == "filter"]
    assert len(retry) == 1 and retry[0]["kind"] == runs[0]["kind"]
    assert retry[0]["status"] != "Solve_Succeeded" and runs.index(retry[0]) > 0
    z = p.error["suggested_duration_s"]
    assert [t["status"] for t in d["tried"]] == ["solved", "solved"]
    assert d["T_min_s"] >= bound - GRID_SLACK_S          # no plan beats the physical bound
    assert T < d["T_min_s"] < z <= diagnosis.DIAG_FACTOR * T
    assert f"horizon.duration={z:g}" in p.error["message"]
    assert json.loads(p.to_json())["error"]["suggested_duration_s"] == z     # in the plan JSON
    p2 = planner.plan(PROBLEM, deep_merge(over, {"horizon": {"duration": z}}),
                      time_budget_s=BUDGET_S, warm_start=False)
    print(f"re-planned at {z:g} s: {p2.status}, ee err {p2.metrics['ee_error_m']:.1e} m, "
          f"plan {p2.metrics['plan_time_s']:.2f} s")
    assert p2.solved, p2.error
    rep = replay(_roundtrip(p2))
    assert rep.passed, rep.reasons
    assert rep.max_ee_dev_m <= EE_TOL_M and rep.max_attitude_dev_rad <= ATT_TOL_RAD


def test_diagnosis_can_be_turned_off_and_needs_budget(infeasible_goal):
    over, _ = infeasible_goal
    planner = Planner()
    off = planner.plan(PROBLEM, deep_merge(over, {"solver": {"diagnose": False}}),
                       time_budget_s=BUDGET_S, warm_start=False)
    assert off.error["code"] == "INFEASIBLE"
    assert "diagnosis" not in off.extra and "suggested_duration_s" not in off.error
    assert "diagnosis" not in off.error["message"]
    with pytest.raises(ProblemError) as ei:
        load_problem(PROBLEM, {"solver": {"diagnose": "yes"}})
    assert ei.value.field == "solver.diagnose"
    # less than DIAG_MIN_BUDGET_S left: nothing is re-solved, the plan is unchanged but for the note
    msg = off.error["message"]
    n_built = planner.builds.count
    req = load_request(PROBLEM, over, time_budget_s=0.5 * diagnosis.DIAG_MIN_BUDGET_S, warm_start=False)
    assert diagnosis.needs_diagnosis(off, req.problem)
    diagnosis.diagnose(planner, off, req)
    assert off.extra["diagnosis"]["tried"] == [] and "skipped" in off.extra["diagnosis"]
    assert off.error["message"] == msg and "suggested_duration_s" not in off.error
    assert off.status == "failed" and planner.builds.count == n_built


def test_suggested_duration_is_rounded_up_inside_the_bracket():
    assert diagnosis.suggested_duration(2.2, 2.0, 6.0) == pytest.approx(2.5)     # ceil(2.42) to 0.1
    assert diagnosis.suggested_duration(2.0 / 1.1, 2.0, 6.0) == 6.0             # not above T
    assert diagnosis.suggested_duration(5.9, 2.0, 6.0) == 6.0                   # not below 3T


def test_free_time_problems_are_not_diagnosed():
    pr = load_problem("planar3-time")
    failed = Plan(problem="x", status="failed", robot={}, mode="free-floating", goal={}, joint_names=[],
                  t=np.zeros(0), q=np.zeros((0, 3)), qd=np.zeros((0, 3)), base=np.zeros((0, 3)),
                  ee=np.zeros((0, 2)), error={"code": "INFEASIBLE", "message": "m"})
    assert not diagnosis.needs_diagnosis(failed, pr)
    assert diagnosis.needs_diagnosis(failed, load_problem(PROBLEM, FIXED))
    assert diagnosis.needs_diagnosis(failed, load_problem(PROBLEM))        # a duration range
    failed.error["code"] = "TIMEOUT"
    assert not diagnosis.needs_diagnosis(failed, load_problem(PROBLEM, FIXED))
    assert not diagnosis.needs_diagnosis(
        Plan.from_dict({**json.loads(failed.to_json()), "error": {"code": "INFEASIBLE", "message": "m"}}),
        load_problem(PROBLEM, {"solver": {"diagnose": False}}))


RANGE_MAX_S = 2.0          # upper duration bound of the range request [s] (below the goal's bound)


def test_infeasible_duration_range_says_the_shortest_duration_and_the_limiting_joint(infeasible_goal):
    """A duration range whose upper bound is below the goal's travel bound fails INFEASIBLE; the
    diagnosis's minimum-time solve finds a duration no shorter than the physical bound, names a
    joint at its rate limit, and a range up to the suggested bound is solved and replays."""
    over, bound = infeasible_goal
    rng = deep_merge(over, {"horizon": {"duration": {"min": 0.5, "max": RANGE_MAX_S}}})
    assert bound > RANGE_MAX_S
    planner = Planner()
    p = planner.plan(PROBLEM, rng, time_budget_s=BUDGET_S, warm_start=False)
    d = p.extra.get("diagnosis")
    print(f"bound {bound:.3f} s, range [0.5, {RANGE_MAX_S:g}] s: {p.status} "
          f"{(p.error or {}).get('code')}; diagnosis {d}; message: {(p.error or {}).get('message')}")
    assert p.status == "failed" and p.error["code"] == "INFEASIBLE"
    assert [t["status"] for t in d["tried"]] == ["solved"]
    assert d["T_min_s"] >= bound - GRID_SLACK_S
    assert "rate limit" in p.error["message"] and any("rate limit" in x for x in d["limiting"])
    z = p.error["suggested_duration_s"]
    assert RANGE_MAX_S < d["T_min_s"] < z <= diagnosis.DIAG_FACTOR * RANGE_MAX_S
    assert f"horizon.duration.max = {z:g}" in p.error["message"]
    p2 = planner.plan(PROBLEM, deep_merge(rng, {"horizon": {"duration": {"max": z}}}),
                      time_budget_s=BUDGET_S, warm_start=False)
    assert p2.solved, p2.error
    assert bound - GRID_SLACK_S <= p2.metrics["duration_s"] <= z
    rep = replay(_roundtrip(p2))
    assert rep.passed, rep.reasons


def test_the_hint_names_the_body_margin_only_where_one_is_kept():
    spatial = load_problem("spatial7-reach")
    assert spatial.limits.body_clearance_m is not None
    assert "limits.body_clearance_m" in diagnosis.constraint_hint(spatial)
    assert "limits.body_clearance_m" not in diagnosis.constraint_hint(load_problem("spatial7-reach",
                                                           {"limits": {"body_clearance_m": False}}))
    planar = load_problem("planar3-reach")
    assert planar.limits.body_clearance_m is None and "limits.body_clearance_m" not in diagnosis.constraint_hint(planar)
    assert "obstacles" not in diagnosis.constraint_hint(planar)
    assert "solver.sigma_margin" in diagnosis.constraint_hint(planar)          # on by default
    assert "limits.torque" not in diagnosis.constraint_hint(planar)            # the URDF's
    assert "limits.torque" in diagnosis.constraint_hint(load_problem("planar3-time"))   # set: 5 N m
