"""ffplan.planner.planning.verify: the checks that gate "solved" (replay, goal, margin, clearance),
on the replayed figures (metrics from the replay, the solver's in extra.solver_metrics), each
compared with a reference computed apart from the replay (tests/indep_util.py)."""
from __future__ import annotations

import numpy as np
import pytest
from indep_util import base_held_torques, free_floating_base, hermite_at, jet_fuel
from plan_util import make_plan
from sigma_util import crossing_plan

from ffplan.planner.planning.attempt import SIGMA_SLACK
from ffplan.planner.planning.pipeline import solved_plan
from ffplan.planner.planning.request import load_request
from ffplan.planner.planning.verify import ATT_GOAL_TOL_RAD, GOAL_TOL_M, check_reasons, mark_failed, verify
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import attitude_distance
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.results.dense_check import dense_times

GOOD = {"ee_error_m": 0.5 * GOAL_TOL_M, "min_sigma_jstar": 1.0}
TIGHT_M = 1e-6          # replayed figures vs the reference RK4 [m, rad]: 10x the replay's error target 1e-7
FUEL_REL = 1e-4         # replayed fuel vs the reference quadrature (relative; measured 2e-6)
PEAK_REL = 1e-9         # peak torque / rate vs the same samples recomputed (relative)
SOLVER_LIE_M = 5e-4     # a solver's end-effector claim off by this is inside the replay's 1e-3 m
GOAL_OFFSET_M = 0.01    # the goal lies this far from where the plan ends [m]


def test_a_plan_within_every_tolerance_has_no_reasons():
    pr = load_problem("planar3-reach")
    assert check_reasons(pr, GOOD) == []
    assert check_reasons(pr, {**GOOD, "base_attitude_goal_error_rad": 0.9 * ATT_GOAL_TOL_RAD,
                              "min_obstacle_clearance_m": 0.0}) == []
    margin = pr.solver.sigma_margin
    assert check_reasons(pr, {**GOOD, "min_sigma_jstar": margin - 0.5 * SIGMA_SLACK}) == []


def test_each_check_names_its_reason():
    pr = load_problem("planar3-reach")
    margin = pr.solver.sigma_margin
    cases = {"goal.tolerance_m": {"ee_error_m": 2 * GOAL_TOL_M},
             "base attitude": {"base_attitude_goal_error_rad": 2 * ATT_GOAL_TOL_RAD},
             "orientation 0.0002 rad from its goal > goal.attitude_tolerance_rad":
                 {"ee_orientation_error_rad": 2 * ATT_GOAL_TOL_RAD},
             "sigma_min": {"min_sigma_jstar": margin - 2 * SIGMA_SLACK},
             "inside an obstacle": {"min_obstacle_clearance_m": -0.01}}
    for word, bad in cases.items():
        reasons = check_reasons(pr, {**GOOD, **bad})
        assert len(reasons) == 1 and word in reasons[0], (word, reasons)
    # without a margin sigma_min is not checked
    pr0 = load_problem("planar3-reach", {"solver": {"sigma_margin": 0.0}})
    assert check_reasons(pr0, {**GOOD, "min_sigma_jstar": 0.0}) == []


def test_the_problems_goal_tolerances_gate():
    loose = load_problem("planar3-reach", {"goal": {"tolerance_m": 1e-2, "attitude_tolerance_rad": 1e-2}})
    bad = {**GOOD, "ee_error_m": 5e-3, "base_attitude_goal_error_rad": 5e-3}
    assert check_reasons(loose, bad) == []
    reasons = check_reasons(load_problem("planar3-reach"), bad)
    assert len(reasons) == 2 and "goal.tolerance_m = 0.0001 m" in reasons[0]
    assert "goal.attitude_tolerance_rad = 0.0001 rad" in reasons[1]


def test_a_plan_that_stays_at_the_start_replays_but_misses_the_goal():
    req = load_request("planar3-reach")
    pr, r = req.problem, req.robot
    N = pr.horizon.intervals
    t = pr.t_knots()
    q = np.repeat(np.asarray(pr.start.q)[None], N + 1, axis=0)
    base = np.repeat(np.asarray(pr.start.base)[None], N + 1, axis=0)
    ee = np.array([r.ee_position(base[k], q[k]) for k in range(N + 1)])
    miss = float(np.linalg.norm(ee[-1] - pr.goal.ee_position))
    # the solver claims the goal is met: the replayed figure decides
    p = solved_plan(req, (t, q, np.zeros_like(q), base, ee),
                    {**GOOD, "ee_error_m": 0.0, "fuel": None}, {})
    reasons = verify(p, pr)
    assert p.verification["passed"] and p.metrics["replay_time_s"] >= 0
    assert len(reasons) == 1 and "from the goal" in reasons[0]
    assert p.metrics["ee_error_m"] == pytest.approx(miss, abs=TIGHT_M)
    assert p.extra["solver_metrics"]["ee_error_m"] == 0.0
    mark_failed(p, reasons)
    assert p.status == "failed" and p.error["code"] == "SOLVER_FAILED"
    assert "failed its checks" in p.error["message"]


def _request_for(name: str, plan, goal, **over):
    """A request of shipped problem ``name`` whose start is ``plan``'s and whose goal is ``goal``."""
    d = {"start": {"q": plan.q[0].tolist(), "base": plan.base[0].tolist()},
         "goal": {"ee_position": np.asarray(goal).tolist()}, "solver": {"sigma_margin": 0.0}}
    for k, v in over.items():
        d.setdefault(k, {}).update(v)
    return load_request(name, d)


def test_spatial_metrics_are_the_replays_not_the_solvers():
    """A spatial free-floating plan whose end-effector claim is off by SOLVER_LIE_M (the replay
    passes it): metrics give the replayed end and attitude, equal to a reference RK4."""
    plan = make_plan("spatial7", T=2.0, N=12)
    req = _request_for("spatial7-reach", plan, plan.ee[-1] + [GOAL_OFFSET_M, 0.0, 0.0],
                       limits={"ignore": ["position"]})   # the test motion's last joint passes its limit
    robot = req.robot
    ref_base = free_floating_base(robot, plan.t, plan.q, plan.qd, plan.base[0])
    ref_ee = robot.ee_position(ref_base[-1], plan.q[-1])
    lied = plan.ee.copy()
    lied[-1] += [SOLVER_LIE_M, 0.0, 0.0]
    claim = float(np.linalg.norm(lied[-1] - req.problem.goal.ee_position))
    p = solved_plan(req, (plan.t, plan.q, plan.qd, plan.base, lied),
                    {"ee_error_m": claim, "base_attitude_change_rad": 0.0,
                     "base_attitude_goal_error_rad": 0.0, "min_sigma_jstar": 1.0, "fuel": None}, {})
    reasons = verify(p, req.problem)
    m = p.metrics
    assert p.verification["passed"], p.verification["reasons"]
    want = float(np.linalg.norm(ref_ee - req.problem.goal.ee_position))
    assert m["ee_error_m"] == pytest.approx(want, abs=TIGHT_M) and abs(m["ee_error_m"] - claim) > 0.5 * SOLVER_LIE_M
    turn = attitude_distance(robot, ref_base[-1], ref_base[0])
    assert turn > 1e3 * TIGHT_M                                        # the base really turns
    assert m["base_attitude_change_rad"] == pytest.approx(turn, abs=TIGHT_M)
    assert m["base_attitude_goal_error_rad"] == pytest.approx(turn, abs=TIGHT_M)   # goal: "start"
    assert p.extra["solver_metrics"] == {"ee_error_m": claim, "base_attitude_change_rad": 0.0,
                                         "base_attitude_goal_error_rad": 0.0, "fuel": None}
    assert any("goal.tolerance_m" in r for r in reasons) and any("goal.attitude_tolerance_rad" in r for r in reasons)
    assert m["limits_ignored"] == ["position"]


def _ff_plan_and_request(**over):
    plan = make_plan("planar3", mode="free-flying", T=2.0, N=10)
    return plan, _request_for("planar3-edm", plan, plan.ee[-1], **over)


def _peak_torque(robot, plan) -> float:
    """max |tau| over the dense check's sample times, from RNEA with the base at rest [N m]."""
    taus = [np.abs(base_held_torques(robot, plan.base[0], *hermite_at(plan.t, plan.q, plan.qd, t)))
            for t in dense_times(plan.t)]
    return float(np.max(taus))


def test_free_flying_fuel_and_peaks_are_the_replays():
    plan, req = _ff_plan_and_request()
    robot = req.robot
    lin, ang = jet_fuel(robot, plan.t, plan.q, plan.qd, plan.base[0])
    claimed = 1.01 * (lin + ang)                 # the solver's quadrature, 1 % off (replay allows 2 %)
    p = solved_plan(req, (plan.t, plan.q, plan.qd, plan.base, plan.ee),
                    {"ee_error_m": 0.0, "min_sigma_jstar": 1.0, "fuel": claimed}, {})
    assert verify(p, req.problem) == []
    m = p.metrics
    assert m["fuel"] == pytest.approx(lin + ang, rel=FUEL_REL) and p.extra["solver_metrics"]["fuel"] == claimed
    assert m["fuel_linear"] == pytest.approx(lin, rel=FUEL_REL) and m["fuel_angular"] == pytest.approx(ang, rel=FUEL_REL)
    peak = _peak_torque(robot, plan)
    assert m["peak_torque_nm"] == pytest.approx(peak, rel=PEAK_REL)
    assert m["peak_torque_ratio"] == pytest.approx(peak / robot.effort_limit.min(), rel=PEAK_REL)
    rates = [np.abs(hermite_at(plan.t, plan.q, plan.qd, t)[1]) for t in dense_times(plan.t)]
    assert m["peak_rate_rad_s"] == pytest.approx(float(np.max(rates)), rel=PEAK_REL)
    assert m["peak_rate_ratio"] == pytest.approx(float(np.max(rates)) / robot.velocity_limit.min(), rel=PEAK_REL)


def test_a_torque_over_the_limit_fails_unless_the_problem_ignores_it():
    plan, req = _ff_plan_and_request()
    peak = _peak_torque(req.robot, plan)
    arrays = (plan.t, plan.q, plan.qd, plan.base, plan.ee)
    _, tight = _ff_plan_and_request(limits={"torque": 0.5 * peak})
    p = solved_plan(tight, arrays, {"ee_error_m": 0.0, "min_sigma_jstar": 1.0,
                                    "fuel": sum(jet_fuel(req.robot, *arrays[:3], plan.base[0]))}, {})
    reasons = verify(p, tight.problem)
    assert len(reasons) == 1 and "joint torque" in reasons[0], reasons
    assert p.metrics["peak_torque_ratio"] == pytest.approx(2.0, rel=PEAK_REL)
    _, free = _ff_plan_and_request(limits={"ignore": ["effort"]})
    p = solved_plan(free, arrays, {"ee_error_m": 0.0, "min_sigma_jstar": 1.0,
                                   "fuel": sum(jet_fuel(req.robot, *arrays[:3], plan.base[0]))}, {})
    assert verify(p, free.problem) == [] and p.metrics["limits_ignored"] == ["effort"]


def test_a_plan_crossing_a_singular_configuration_between_knots_fails():
    """Every knot keeps solver.sigma_margin (pinocchio) and the replay meets the goal, but the
    path straightens the arm between two knots: the dense check's reason makes it fail, naming
    the margin."""
    _, plan = crossing_plan("planar3-reach")
    req = load_request("planar3-reach", {
        "start": {"q": plan.q[0].tolist(), "base": plan.base[0].tolist()},
        "goal": {"ee_position": plan.ee[-1].tolist(), "base_attitude": float(plan.base[-1, 2])}})
    robot = req.robot
    knots = min(mo.sigma_min(robot, qq, free_floating=True) for qq in plan.q)
    assert req.problem.solver.sigma_margin > 0 and knots >= req.problem.solver.sigma_margin
    p = solved_plan(req, (plan.t, plan.q, plan.qd, plan.base, plan.ee),
                    {"ee_error_m": 0.0, "min_sigma_jstar": knots, "fuel": None}, {})
    reasons = verify(p, req.problem)
    margin = req.problem.solver.sigma_margin
    assert len(reasons) == 1 and f"solver.sigma_margin = {margin:g}" in reasons[0], reasons
    assert not p.verification["passed"] and p.verification["reasons"] == reasons
    assert p.verification["dense_min_sigma"] < 0.5 * req.problem.solver.sigma_margin
    mark_failed(p, reasons)
    assert p.status == "failed" and "solver.sigma_margin" in p.error["message"]
