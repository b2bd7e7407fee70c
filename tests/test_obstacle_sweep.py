"""Seeded disc and capsule placements on planar3-obstacle's arm sweep (tests/obstacle_util.py):
most are solved, and no solved plan enters an obstacle between its knots (an independent dense
check with coal at another sample spacing)."""
from __future__ import annotations

import numpy as np
import pytest

from obstacle_util import (
    ALONG_RANGE,
    CAPSULE_HALF_AXIS_RANGE_M,
    CAPSULE_RADIUS_RANGE_M,
    RADIUS_RANGE_M,
    START_GOAL_CLEAR_M,
    placements,
    reference_plan,
    solve_placement,
)

from ffplan.planner.model.geometry import arm_segments, min_clearance
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.results.dense_check import dense_times, segment_obstacle_distance

COUNT = 3                 # placements per obstacle kind in the suite (the distribution:
                          # tests/bench/bench_obstacle_sweep.py)
SEED = 1
MIN_SOLVED = 2            # of COUNT: a regression guard below the measured rate (docs/benchmarks.md)
KINDS = ("sphere", "capsule")
CHECK_SAMPLES = 7         # samples per knot interval of the independent check (coprime with 10)


@pytest.fixture(scope="module")
def ref():
    return reference_plan()


@pytest.fixture(scope="module", params=KINDS)
def solved_placements(ref, request):
    return [(ob, *solve_placement(ob, link_seed=True, diagnose=False))
            for ob in placements(ref, COUNT, SEED, kind=request.param)]


@pytest.mark.parametrize("kind", KINDS)
def test_placements_are_seeded_on_the_sweep_and_clear_of_start_and_goal(ref, kind):
    obs = placements(ref, COUNT, SEED, kind=kind)
    assert obs == placements(ref, COUNT, SEED, kind=kind)
    assert obs != placements(ref, COUNT, SEED + 1, kind=kind)
    pr = load_problem("planar3-obstacle", {"obstacles": obs})
    robot = pr.robot_model()
    k = len(ref.t) // 2
    for ob, o in zip(obs, pr.obstacles):
        assert ob["type"] == o.type == kind
        if kind == "sphere":
            assert RADIUS_RANGE_M[0] <= o.radius <= RADIUS_RANGE_M[1]
        else:
            assert CAPSULE_RADIUS_RANGE_M[0] <= o.radius <= CAPSULE_RADIUS_RANGE_M[1]
            assert CAPSULE_HALF_AXIS_RANGE_M[0] <= np.linalg.norm(o.half_axis) <= CAPSULE_HALF_AXIS_RANGE_M[1]
        # the reference crosses it at mid-motion: the disc is on the arm's sweep
        assert min_clearance([o], robot, np.asarray(ref.base[k]), np.asarray(ref.q[k])) < 0
        assert min_clearance([o], robot, pr.start.base, pr.start.q) >= START_GOAL_CLEAR_M
        assert o.distance(pr.goal.ee_position) >= START_GOAL_CLEAR_M
    assert 0 < ALONG_RANGE[0] < ALONG_RANGE[1] < 1


def test_most_placements_are_solved(solved_placements):
    n = sum(p.solved for _, _, p in solved_placements)
    assert n >= MIN_SOLVED, [
        (ob, p.error) for ob, _, p in solved_placements if not p.solved]
    for _, _, p in solved_placements:
        assert p.solved or p.error["code"] in ("SOLVER_FAILED", "INFEASIBLE", "TIMEOUT")


def test_no_solved_plan_enters_an_obstacle_between_samples(solved_placements):
    for ob, problem, p in solved_placements:
        if not p.solved:
            continue
        v = p.verification
        assert v["dense_passed"] and v["dense_samples"] > 10 * (len(p.t) - 1)
        assert v["dense_min_clearance_m"] >= 0 and v["dense_clearance_bound_m"] >= 0
        assert p.metrics["min_obstacle_clearance_m"] == v["dense_min_clearance_m"]
        # independent: coal on pinocchio placements at another spacing
        o = problem.obstacles[0]
        S = p.sample(dense_times(p.t, CHECK_SAMPLES))
        robot = problem.robot_model()
        c = min(segment_obstacle_distance(o, a, b) for bb, qq in zip(S.base, S.q)
                for a, b in arm_segments(robot, bb, qq))
        assert c >= 0, (ob, c)
