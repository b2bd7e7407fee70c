"""The dense check between knots (ffplan.planner.results.dense_check): a solved plan passes, and
an obstacle or a joint limit crossed only between the knots, built on purpose, is caught."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ffplan.planner.model.geometry import arm_segments, min_clearance
from ffplan.planner.model.simulate import hermite
from ffplan.planner.ocp.structure import OBSTACLE_MARGIN_M
from ffplan.planner.planning.session import plan
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.problem.spec import Obstacle
from ffplan.planner.results import dense_check as dc

PROBLEM = "planar3-obstacle"
TOL_MARGIN_M = 1e-6      # the OCP's margin holds at its own points to Ipopt's tolerance [m]


@pytest.fixture(scope="module")
def solved():
    p = plan(PROBLEM)
    assert p.solved, p.error
    return load_problem(PROBLEM), p


def _knot_and_mid_clearance(problem, robot, p) -> float:
    """Clearance at the knots and the interval midpoints only (what a knot check sees) [m]."""
    t, q, qd = np.asarray(p.t), np.asarray(p.q), np.asarray(p.qd)
    tm = np.sort(np.concatenate([t, 0.5 * (t[:-1] + t[1:])]))
    S = p.sample(tm)
    return min(min_clearance(problem.obstacles, robot, b, qq) for b, qq in zip(S.base, S.q))


def test_dense_times_include_the_knots_and_count():
    t = np.array([0.0, 0.5, 1.5])
    tt = dc.dense_times(t, 4)
    assert len(tt) == 2 * 4 + 1
    assert np.all(np.isin(t, tt)) and np.all(np.diff(tt) > 0)


def test_solved_plan_holds_the_margin_between_knots(solved):
    problem, p = solved
    rep = dc.dense_check(p, problem)
    assert rep.passed, rep.reasons
    assert rep.samples == (len(p.t) - 1) * dc.SAMPLES_PER_INTERVAL + 1
    # the OCP keeps OBSTACLE_MARGIN_M at its nodes; between them the dense samples stay clear
    assert 0.0 < rep.clearance_bound_m <= rep.min_clearance_m <= OBSTACLE_MARGIN_M + TOL_MARGIN_M
    assert rep.peak_rate_ratio < 1.0 and rep.rate_excursion < 0


def test_obstacle_crossed_between_knots_is_caught(solved):
    problem, p = solved
    robot = problem.robot_model()
    # the fastest-moving link a quarter into the interval where the arm moves most
    t = np.asarray(p.t)
    K = len(t) - 1
    segs = np.array([arm_segments(robot, np.asarray(b), np.asarray(qq)) for b, qq in zip(p.base, p.q)])
    k = int(np.argmax(np.linalg.norm(np.diff(segs, axis=0), axis=-1).max(axis=(1, 2))))
    assert 0 <= k < K
    tq = t[k] + 0.25 * (t[k + 1] - t[k])
    S = p.sample(np.array([tq]))
    S_k = arm_segments(robot, S.base[0], S.q[0])
    a, b = S_k[-1]
    bad = Obstacle(type="sphere", center=0.5 * (a + b), radius=0.004)   # on the last link
    probe = dataclasses.replace(problem, obstacles=(bad,))
    assert _knot_and_mid_clearance(probe, robot, p) > 0        # invisible at knots and midpoints
    rep = dc.dense_check(p, probe)
    assert not rep.passed
    assert rep.min_clearance_m < -bad.radius / 2
    assert abs(rep.min_clearance_t_s - tq) < 0.1 * (t[k + 1] - t[k])
    assert any("inside an obstacle" in r for r in rep.reasons)


def test_joint_limit_crossed_between_knots_is_caught(solved):
    problem, p = solved
    t, q, qd = np.asarray(p.t), np.asarray(p.q), np.asarray(p.qd)
    qq, _, _ = hermite(t, q, qd, np.linspace(t[0], t[-1], 40 * (len(t) - 1) + 1))
    # how far each joint's path goes beyond its knots' range: above the max, below the min
    over = np.concatenate([qq.max(axis=0) - q.max(axis=0), q.min(axis=0) - qq.min(axis=0)])
    i = int(np.argmax(over))
    j, up = i % robot_n(problem), i < robot_n(problem)
    assert over[i] > 10 * dc.JOINT_TOL_RAD         # some joint peaks between knots
    lo, hi = problem.limits.lower.copy(), problem.limits.upper.copy()
    if up:
        hi[j] = q[:, j].max() + 0.5 * over[i]      # every knot inside, the peak outside
    else:
        lo[j] = q[:, j].min() - 0.5 * over[i]
    assert np.all((q >= lo) & (q <= hi))
    probe = dataclasses.replace(problem, limits=dataclasses.replace(problem.limits, joint=True,
                                                                    lower=lo, upper=hi))
    rep = dc.dense_check(p, probe)
    assert not rep.passed
    assert 0.25 * over[i] < rep.joint_excursion_rad <= 0.5 * over[i] + 1e-12
    assert any("beyond its limit" in r for r in rep.reasons)


def robot_n(problem) -> int:
    return problem.robot_model().n
