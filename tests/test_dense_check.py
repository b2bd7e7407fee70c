"""The dense check between knots (ffplan.planner.results.dense_check): a solved plan passes, and
an obstacle, a joint limit or a singular configuration crossed only between the knots, built on
purpose, is caught."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from sigma_util import CROSSINGS, crossing_plan

from ffplan.planner.model import batch as bt
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.kept import RobotResults
from ffplan.planner.model.geometry import arm_segments, min_clearance, segment_distance
from ffplan.planner.model.robot import load_robot
from ffplan.planner.model.simulate import hermite
from ffplan.planner.ocp.structure import OBSTACLE_MARGIN_M
from ffplan.planner.planning.session import plan
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.problem.spec import Obstacle
from ffplan.planner.results import dense_check as dc

PROBLEM = "planar3-obstacle"
BUDGET = {"solver": {"time_budget_s": 120.0}}   # the suite shares 2 cores: no timing here
TOL_MARGIN_M = 1e-6      # the OCP's margin holds at its own points to Ipopt's tolerance [m]


@pytest.fixture(scope="module")
def solved():
    p = plan(PROBLEM, BUDGET)
    assert p.solved, p.error
    return load_problem(PROBLEM, BUDGET), p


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


def _coarse(p, every: int = 5):
    """The plan on every ``every``-th knot: its own Hermite interpolant moves the links far
    between the knots (a plan built to cross between them)."""
    sl = slice(None, None, every)
    return dataclasses.replace(p, t=np.asarray(p.t)[sl], q=np.asarray(p.q)[sl], qd=np.asarray(p.qd)[sl],
                               base=np.asarray(p.base)[sl], ee=np.asarray(p.ee)[sl])


def test_obstacle_crossed_between_knots_is_caught(solved):
    problem, fine = solved
    robot = problem.robot_model()
    assert (len(fine.t) - 1) % 5 == 0
    p = _coarse(fine)
    t = np.asarray(p.t)
    tm = np.sort(np.concatenate([t, 0.5 * (t[:-1] + t[1:])]))
    Sm = p.sample(tm)
    seen = [arm_segments(robot, b, qq) for b, qq in zip(Sm.base, Sm.q)]   # what a knot check sees
    frac = max(1, dc.SAMPLES_PER_INTERVAL // 4) / dc.SAMPLES_PER_INTERVAL   # a dense sample, not 0.5
    tq = t[:-1] + frac * np.diff(t)                                     # early in each interval
    Sq = p.sample(tq)
    radius = 0.01
    bad = None
    for k in range(len(tq)):                     # a small disc on a link early in an interval
        for a, b in arm_segments(robot, Sq.base[k], Sq.q[k]):
            o = Obstacle(type="sphere", center=0.5 * (a + b), radius=radius)
            if min(segment_distance(o, *ab) for S in seen for ab in S) > radius:
                bad, k_bad = o, k
                break
        if bad is not None:
            break
    assert bad is not None                      # some link sweeps far enough between the knots
    probe = dataclasses.replace(problem, obstacles=(bad,))
    assert _knot_and_mid_clearance(probe, robot, p) > 0        # invisible at knots and midpoints
    rep = dc.dense_check(p, probe)
    assert not rep.passed
    assert rep.min_clearance_m < -radius / 2                   # the link crosses the disc there
    assert abs(rep.min_clearance_t_s - tq[k_bad]) <= frac * (t[k_bad + 1] - t[k_bad])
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


def test_sigma_min_between_the_knots_is_measured(solved):
    """dense_min_sigma is the least sigma_min(J*) over the dense samples of the plan's own
    interpolant (per-sample pinocchio SVD here), at most the knots' minimum."""
    problem, p = solved
    rep = dc.dense_check(p, problem)
    robot = problem.robot_model()
    t = dc.dense_times(p.t)
    q, _, _ = hermite(np.asarray(p.t), np.asarray(p.q), np.asarray(p.qd), t)
    ref = [mo.sigma_min(robot, qq, free_floating=problem.free_floating) for qq in q]
    assert rep.min_sigma == pytest.approx(min(ref), rel=1e-9)
    assert rep.min_sigma_t_s == pytest.approx(t[int(np.argmin(ref))])
    assert rep.min_sigma <= p.metrics["min_sigma_jstar"] + 1e-12
    assert rep.to_dict()["dense_min_sigma"] == rep.min_sigma


def test_the_dense_torques_reuse_the_margin_triggers_mass_matrices(solved, monkeypatch):
    """The singularity-margin trigger takes sigma_min at the dense samples of a solution's plan
    (the problem's robot); the dense check then finds crba at those samples done (it samples with
    the problem's robot) and its torques are those of a fresh crba pass."""
    problem, p = solved
    robot = problem.robot_model()
    t = dc.dense_times(p.t)
    q, qd, qdd = hermite(np.asarray(p.t), np.asarray(p.q), np.asarray(p.qd), t)
    bt.sigma_mins(robot, q + 0.0, free_floating=problem.free_floating)      # the trigger's pass
    passes = []
    crba = bt._crba_blocks
    monkeypatch.setattr(bt, "_crba_blocks", lambda r, QF: passes.append(len(QF)) or crba(r, QF))
    rep = dc.dense_check(p, problem)
    assert len(t) not in passes                  # the base motion's own passes are at other times
    S = dc.sample_plan(p, t, kinematics=False, robot=robot)
    monkeypatch.setattr(bt, "_LAST_BLOCKS", RobotResults(bt.BLOCK_CACHE))   # forget the passes
    np.testing.assert_array_equal(S.tau, bt.reduced_torques(load_robot(robot.urdf_path, robot.root,
                                                                       robot.ee_frame), q, qd, qdd))
    assert rep.peak_torque_nm == float(np.max(np.abs(S.tau)))


@pytest.mark.parametrize("name", sorted(CROSSINGS))
def test_singular_configuration_crossed_between_knots_is_caught(name):
    """A plan through the arm-straight / elbow-straight configuration at the midpoint of one knot
    interval, every knot outside solver.sigma_margin (pinocchio, per knot): the dense check fails
    it for that reason alone, naming the margin, its value and its time."""
    problem, p = crossing_plan(name, N=4, k=1)
    robot, margin = problem.robot_model(), problem.solver.sigma_margin
    knots = [mo.sigma_min(robot, qq, free_floating=True) for qq in p.q]
    assert min(knots) >= margin                           # a knot check passes it
    rep = dc.dense_check(p, problem)
    t = dc.dense_times(p.t)
    q, _, _ = hermite(np.asarray(p.t), np.asarray(p.q), np.asarray(p.qd), t)
    ref = np.array([mo.sigma_min(robot, qq, free_floating=True) for qq in q])
    assert rep.min_sigma == pytest.approx(ref.min(), rel=1e-9, abs=1e-12)
    assert rep.min_sigma < 0.5 * margin
    assert rep.min_sigma_t_s == pytest.approx(0.5 * (p.t[1] + p.t[2]))    # the crossing's midpoint
    assert not rep.passed and len(rep.reasons) == 1, rep.reasons
    assert "solver.sigma_margin" in rep.reasons[0] and f"t = {rep.min_sigma_t_s:.4g} s" in rep.reasons[0]
    assert f"sigma_min {rep.min_sigma:.3g}" in rep.reasons[0]
    off = dataclasses.replace(problem, solver=dataclasses.replace(problem.solver, sigma_margin=0.0))
    assert dc.dense_check(p, off).passed                  # no margin: measured, not checked


def _with_margin(problem, margin):
    return dataclasses.replace(problem, solver=dataclasses.replace(problem.solver, sigma_margin=margin))


def test_sigma_gate_allows_a_sag_of_its_named_tolerance(solved):
    """Between the OCP's points sigma_min may sag below the margin by DENSE_SIGMA_REL_TOL of it:
    the solved plan's own dense minimum passes a margin it sags below by half the tolerance and
    fails one it sags below by twice it."""
    problem, p = solved
    low = dc.dense_check(p, problem).min_sigma
    assert low > 0
    tol = dc.DENSE_SIGMA_REL_TOL
    ok = dc.dense_check(p, _with_margin(problem, low / (1.0 - 0.5 * tol)))
    assert ok.passed, ok.reasons
    bad = dc.dense_check(p, _with_margin(problem, low / (1.0 - 2.0 * tol)))
    assert not bad.passed and [r for r in bad.reasons if "solver.sigma_margin" in r] == bad.reasons
