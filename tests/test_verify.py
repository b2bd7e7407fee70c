"""ffplan.planner.planning.verify: the checks that gate "solved" (replay, goal, margin, clearance)."""
from __future__ import annotations

import numpy as np

from ffplan.planner.planning.attempt import SIGMA_SLACK
from ffplan.planner.planning.pipeline import solved_plan
from ffplan.planner.planning.request import load_request
from ffplan.planner.planning.verify import ATT_GOAL_TOL_RAD, GOAL_TOL_M, check_reasons, mark_failed, verify
from ffplan.planner.problem.loading import load_problem

GOOD = {"ee_error_m": 0.5 * GOAL_TOL_M, "min_sigma_jstar": 1.0}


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
    cases = {"end effector": {"ee_error_m": 2 * GOAL_TOL_M},
             "base attitude": {"base_attitude_goal_error_rad": 2 * ATT_GOAL_TOL_RAD},
             "end-effector orientation": {"ee_orientation_error_rad": 2 * ATT_GOAL_TOL_RAD},
             "sigma_min": {"min_sigma_jstar": margin - 2 * SIGMA_SLACK},
             "inside an obstacle": {"min_obstacle_clearance_m": -0.01}}
    for word, bad in cases.items():
        reasons = check_reasons(pr, {**GOOD, **bad})
        assert len(reasons) == 1 and word in reasons[0], (word, reasons)
    # without a margin sigma_min is not checked
    pr0 = load_problem("planar3-reach", {"solver": {"sigma_margin": 0.0}})
    assert check_reasons(pr0, {**GOOD, "min_sigma_jstar": 0.0}) == []


def test_a_plan_that_stays_at_the_start_replays_but_misses_the_goal():
    req = load_request("planar3-reach")
    pr, r = req.problem, req.robot
    N = pr.horizon.intervals
    t = pr.t_knots()
    q = np.repeat(np.asarray(pr.start.q)[None], N + 1, axis=0)
    base = np.repeat(np.asarray(pr.start.base)[None], N + 1, axis=0)
    ee = np.array([r.ee_position(base[k], q[k]) for k in range(N + 1)])
    miss = float(np.linalg.norm(ee[-1] - pr.goal.ee_position))
    p = solved_plan(req, (t, q, np.zeros_like(q), base, ee),
                    {**GOOD, "ee_error_m": miss, "fuel": None}, {})
    reasons = verify(p, pr)
    assert p.verification["passed"] and p.metrics["replay_time_s"] >= 0
    assert len(reasons) == 1 and "from the goal" in reasons[0]
    mark_failed(p, reasons)
    assert p.status == "failed" and p.error["code"] == "SOLVER_FAILED"
    assert "failed its checks" in p.error["message"]
