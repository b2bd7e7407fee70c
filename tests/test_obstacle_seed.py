"""ffplan.planner.planning.obstacle_seed: a joint-space seed around a disc on a link's sweep, and
its place in the pipeline (it replaces the straight line when the workspace seed fails); around
the spacecraft's body for a generated spatial7 goal beside it, where the workspace seed and the
straight joint line both pass through the body."""
from __future__ import annotations

import numpy as np
import pytest

from obstacle_util import PROBLEM, TIME_BUDGET_S, placements, reference_plan
from reach_goals_util import reachable_goals

from ffplan.planner.model.body import body_clearance, body_clearances
from ffplan.planner.model.geometry import min_clearance
from ffplan.planner.planning import obstacle_seed as os_
from ffplan.planner.planning.guess import needs_clearance_seed
from ffplan.planner.planning.seed import make_seed, straight_seed
from ffplan.planner.planning.seed_trajectory import SeedError
from ffplan.planner.planning.session import Planner
from ffplan.planner.problem.loading import load_problem

TOL_START_RAD = 1e-12     # the seed starts at the start configuration [rad]
BESIDE_SEED, BESIDE_GOAL = 2026, 8   # tests/reach_goals_util.py spatial7-reach goal (body margin 0.02 m)
                                     # whose IK solution nearest the start is inside the body box


@pytest.fixture(scope="module")
def placed():
    ob = placements(reference_plan(), 1, 3)[0]
    over = {"obstacles": [ob], "solver": {"time_budget_s": TIME_BUDGET_S}}
    return over, load_problem(PROBLEM, over)


def test_seed_goes_around_the_disc_to_near_the_goal(placed):
    _, problem = placed
    s = os_.obstacle_seed(problem)
    robot = problem.robot_model()
    assert np.max(np.abs(s.q[0] - problem.start.q)) < TOL_START_RAD
    assert np.all(s.qd[0] == 0) and np.all(s.qd[-1] == 0)
    assert np.all((s.q >= problem.limits.lower) & (s.q <= problem.limits.upper))
    # every waypoint of the path keeps the seed clearance at the attitude the path was planned at
    for q in s.path:
        base = os_.state_base(problem, robot, q)
        assert min_clearance(problem.obstacles, robot, base, q) >= os_.SEED_CLEARANCE_M
    # the re-solved goal configuration puts the replayed end effector near the goal
    start_miss = float(np.linalg.norm(robot.ee_position(problem.start.base, problem.start.q)
                                      - problem.goal.ee_position))
    assert s.ee_error(problem.goal.ee_position) < min(os_.REFINE_TOL_M, 0.1 * start_miss)
    assert s.planner_name.startswith("RRTConnect (joint space")


def test_state_base_keeps_the_centre_of_mass(placed):
    _, problem = placed
    robot = problem.robot_model()
    q = np.array([0.3, -1.2, 2.0])
    assert np.allclose(robot.com(os_.state_base(problem, robot, q), q), problem.start_com(), atol=1e-12)


def test_a_start_inside_the_clearance_is_refused(placed):
    over, _ = placed
    pr = load_problem(PROBLEM, {**over, "obstacles": [{"type": "sphere", "center": [0.528, 0.407],
                                                        "radius": 0.05}]})
    robot = pr.robot_model()
    assert 0 < min_clearance(pr.obstacles, robot, pr.start.base, pr.start.q) < os_.SEED_CLEARANCE_M
    with pytest.raises(SeedError) as e:
        os_.obstacle_seed(pr)
    assert e.value.field == "start.q"


def test_pipeline_uses_it_when_the_workspace_seed_fails(placed):
    over, problem = placed
    over = {**over, "solver": {**over["solver"], "diagnose": False}}
    p = Planner().plan(PROBLEM, over)          # a fresh session: no warm start
    seeds = [s["planner"] for s in p.extra.get("seeds", [])]
    assert any(s.startswith("RRTConnect (joint space") for s in seeds), (seeds, p.extra.get("seed_errors"))
    if p.solved:
        assert p.verification["dense_passed"] and p.verification["dense_min_clearance_m"] >= 0
    else:                                      # a detour may need more than the 2 s horizon
        assert p.error["code"] in ("INFEASIBLE", "SOLVER_FAILED"), p.error


def test_spatial7_seed_keeps_clear_of_the_body_where_the_others_pass_through_it():
    goal = reachable_goals("spatial7-reach", BESIDE_GOAL + 1, BESIDE_SEED, body_margin=0.02)[BESIDE_GOAL]
    pr = load_problem("spatial7-reach", {"goal": {"ee_position": goal}})
    robot, margin = pr.robot_model(), pr.limits.body_clearance_m
    assert margin is not None and body_clearance(robot, pr.start.q) > os_.BODY_SEED_FACTOR * margin
    for other in (make_seed(pr), straight_seed(pr)):
        assert body_clearances(robot, other.q).min() < margin and needs_clearance_seed(pr, other)
    s = os_.obstacle_seed(pr)
    for q in s.path:                 # the planned states keep the seed's body clearance
        assert body_clearance(robot, q) >= os_.BODY_SEED_FACTOR * margin
    assert body_clearances(robot, s.q).min() >= margin   # and its timed knots the margin
    assert not needs_clearance_seed(pr, s)
    assert "from the body" in s.message
