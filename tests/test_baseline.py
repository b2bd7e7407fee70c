"""The EDM and straight-line baselines (ffplan.planner.baselines.baseline), on planar3-edm.

Ground truth is pinocchio: the free-floating attitude change of a path is
integrated by ffplan.planner.model.simulate.free_floating (zero-momentum base twist from
pinocchio's mass matrix), independently of the z2 null-space construction.

Two goals are used.  TANGENTIAL_GOAL F = (1.30, 0.90) m (planar3-edm's
first goal) is a *tangential* move (the end effector swings about the system CM); from its
start no short path on the minimum-disturbance surface reaches it (every
in-null(z2) path we found is 5-7 rad of joint motion against 0.9 rad for the
straight line), so there the EDM path costs more fuel than the arbitrary one.
The paper's experiment is a goal that the surface through I reaches directly;
PAPER_LIKE_GOAL (mostly towards the system CM) is such a goal on the same
start, and the paper's claims are checked there; it is now the goal that
planar3-edm ships with (the override is kept to make the test explicit).
"""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.baselines import baseline as bl
from ffplan.planner.model import momentum as mo
from ffplan.planner.model import simulate
from ffplan.planner.errors import InvalidRequestError, ProblemError, UnreachableGoalError
from ffplan.planner.model.robot import attitude_distance, get_robot

PROBLEM = "planar3-edm"
PAPER_LIKE_GOAL = {"goal": {"ee_position": [0.69, 0.88]}}
TANGENTIAL_GOAL = {"goal": {"ee_position": [1.30, 0.90]}}
TOL_ATT_EDM = 1e-4        # free-floating attitude change of an EDM path [rad] (brief)
TOL_NULL = 1e-8           # |z2 qd| / |qd| at the knots of the resolved-rate EDM path [-]
TOL_GOAL = 1e-8           # end-effector error of a baseline at T [m]
TOL_TIME_LAW = 1e-9       # half-sine speed profile, relative [-]
TOL_FD = 1e-5             # knot rates vs finite differences of the knot positions (relative) [-]
ANGULAR_FRACTION_MAX = 0.1   # "mostly translational": angular / total fuel of the EDM path [-]


@pytest.fixture(scope="module")
def paper_task():
    return bl.task_from_problem(PROBLEM, PAPER_LIKE_GOAL)


@pytest.fixture(scope="module")
def shipped_task():
    """The tangential goal (the fixture keeps its first name: planar3-edm shipped it at first)."""
    return bl.task_from_problem(PROBLEM, TANGENTIAL_GOAL)


@pytest.fixture(scope="module")
def paper_plans(paper_task):
    return bl.arbitrary_plan(paper_task), bl.edm_plan(paper_task)


def _ff_attitude(robot, plan):
    ff = simulate.free_floating(robot, plan.t, plan.q, plan.qd, plan.base[0], substeps=40)
    return max(attitude_distance(robot, b, plan.base[0]) for b in ff.base)


def test_task_from_problem_reads_the_problem():
    t = bl.task_from_problem(PROBLEM)
    assert t.robot.name == "planar3"
    np.testing.assert_allclose(t.q0, [0.6, 1.2, 0.9])
    np.testing.assert_allclose(t.goal, PAPER_LIKE_GOAL["goal"]["ee_position"])
    assert bl.task_from_problem(PROBLEM, TANGENTIAL_GOAL).goal.tolist() == [1.30, 0.90]
    assert t.T == 2.0
    # the base is held at the origin: the local goal is the goal
    np.testing.assert_allclose(t.goal_local, t.goal, atol=1e-15)


def test_goal_local_with_a_displaced_base():
    r = get_robot("planar3")
    base0 = np.array([0.3, -0.2, 0.7])
    q = np.array([0.2, 0.9, 0.4])
    F = r.ee_position(base0, q)
    task = bl.BaselineTask(r, q0=[0.6, 1.2, 0.9], goal=F, base0=base0)
    np.testing.assert_allclose(task.goal_local, bl.ee_local(r, q), atol=1e-12)


def test_half_sine_time_law(paper_task):
    path = bl.straight_path(paper_task)
    T, N = paper_task.T, 100
    t, q, qd = bl.half_sine(path, T, N)
    L = path.length
    speed = np.linalg.norm(qd, axis=1)
    expect = np.pi * L / (2 * T) * np.sin(np.pi * t / T)
    np.testing.assert_allclose(speed, expect, rtol=TOL_TIME_LAW, atol=1e-12)
    assert speed[0] == 0 and speed[-1] == 0
    np.testing.assert_allclose(q[0], paper_task.q0, atol=1e-15)
    assert np.linalg.norm(bl.ee_local(paper_task.robot, q[-1]) - paper_task.goal_local) < TOL_GOAL
    # knot rates are the time derivative of the knot positions (central differences of q(t))
    h = 1e-6
    for k in (10, 37, 50, 81):
        tp, tm = t[k] + h, t[k] - h
        sp = L * (1 - np.cos(np.pi * tp / T)) / 2
        sm = L * (1 - np.cos(np.pi * tm / T)) / 2
        fd = (path.point(sp) - path.point(sm)) / (2 * h)
        np.testing.assert_allclose(qd[k], fd, rtol=TOL_FD, atol=1e-9)


def test_arbitrary_path_is_a_straight_joint_line(paper_plans, paper_task):
    arb, _ = paper_plans
    q = np.asarray(arb.q)
    d = q[-1] - q[0]
    u = d / np.linalg.norm(d)
    off = q - q[0] - np.outer((q - q[0]) @ u, u)
    assert np.max(np.abs(off)) < 1e-12
    assert arb.metrics["ee_error_m"] < TOL_GOAL
    print(f"\narbitrary: joint path {np.linalg.norm(d):.3f} rad, fuel {arb.metrics['fuel']:.4f}")


def test_edm_rates_lie_in_null_z2(paper_task):
    """Resolved-rate EDM path: every knot rate is in null(z2(q)) and the path ends at F."""
    path = bl.edm_path(paper_task, method="resolved-rate")
    t, q, qd = bl.half_sine(path, paper_task.T, 100)
    r = paper_task.robot
    worst = 0.0
    for qk, vk in zip(q[1:-1], qd[1:-1]):
        worst = max(worst, float(np.linalg.norm(mo.edm_matrix(r, qk) @ vk) / np.linalg.norm(vk)))
    print(f"\nmax |z2 qd| / |qd| at the knots: {worst:.2e}")
    assert worst < TOL_NULL
    assert np.linalg.norm(bl.ee_local(r, q[-1]) - paper_task.goal_local) < TOL_GOAL
    assert path.info["joint_limits_ok"]


def test_edm_free_floating_attitude_is_unchanged(paper_plans, paper_task):
    arb, edm = paper_plans
    r = paper_task.robot
    a_edm, a_arb = _ff_attitude(r, edm), _ff_attitude(r, arb)
    print(f"\nfree-floating attitude change: EDM {a_edm:.2e} rad, arbitrary {a_arb:.3e} rad")
    assert a_edm < TOL_ATT_EDM
    assert a_arb > 100 * TOL_ATT_EDM          # the straight line does disturb the base
    assert edm.metrics["ff_attitude_change_rad"] < TOL_ATT_EDM


def test_edm_beats_arbitrary_mostly_translational(paper_plans):
    arb, edm = paper_plans
    fa, fe = arb.metrics["fuel"], edm.metrics["fuel"]
    frac = edm.metrics["fuel_angular"] / fe
    print(f"\nfuel: arbitrary {fa:.4f} (angular {arb.metrics['fuel_angular']:.4f}), EDM {fe:.4f} "
          f"(angular {edm.metrics['fuel_angular']:.4f} = {100 * frac:.1f} %); "
          f"EDM / arbitrary = {fe / fa:.3f} (paper 0.160 / 0.587 = 0.273)")
    assert fe < fa
    assert frac < ANGULAR_FRACTION_MAX
    assert edm.extra["method"] == "resolved-rate"


def test_shipped_goal_edm_path_is_zero_disturbance(shipped_task):
    """On the shipped (tangential) goal the resolved-rate path leaves the joint limits, the
    fallback is the shortest in-null(z2) path; it must still not disturb the attitude."""
    edm = bl.edm_plan(shipped_task)
    arb = bl.arbitrary_plan(shipped_task)
    a = _ff_attitude(shipped_task.robot, edm)
    print(f"\nshipped goal: EDM ({edm.extra['method']}; {edm.extra.get('fallback')}) path "
          f"{edm.metrics['path_length_rad']:.2f} rad, fuel {edm.metrics['fuel']:.4f}, attitude {a:.2e} rad; "
          f"arbitrary {arb.metrics['path_length_rad']:.2f} rad, fuel {arb.metrics['fuel']:.4f}; "
          f"EDM / arbitrary = {edm.metrics['fuel'] / arb.metrics['fuel']:.3f}")
    assert a < TOL_ATT_EDM
    assert edm.metrics["ee_error_m"] < TOL_GOAL
    assert edm.extra["joint_limits_ok"]
    assert edm.verification["passed"]


def test_baseline_plans_replay(paper_plans):
    for p in paper_plans:
        v = p.verification
        assert v["passed"], v["reasons"]
        assert v["fuel_rel_dev"] < 0.02
        assert p.extra["knot_fidelity_ee_m"] < 1e-6     # Hermite of the knots follows the timed path
        assert p.mode == "free-flying" and np.all(np.asarray(p.base) == np.asarray(p.base)[0])


def test_non_redundant_arm_least_disturbance():
    """planar2: null(z2) is 1-D, the end effector needs 2: the disturbance cannot be zero."""
    r = get_robot("planar2")
    q0 = np.array([0.4, 1.1])
    F = r.ee_position(r.identity_base(), [0.9, 0.7])
    task = bl.BaselineTask(r, q0, F, 2.0)
    path = bl.edm_path(task)
    assert not path.info["redundant"]
    assert "one DOF short" in path.info["note"]
    plan = bl.path_plan(task, path)
    a = _ff_attitude(r, plan)
    print(f"\nplanar2 least-disturbance path: attitude change {a:.3e} rad; {path.info['note']}")
    assert a > 10 * TOL_ATT_EDM
    assert plan.metrics["ee_error_m"] < TOL_GOAL


def test_invalid_inputs():
    r = get_robot("planar3")
    with pytest.raises(ProblemError) as e:
        bl.BaselineTask(r, q0=[0.1, 0.2], goal=[1.0, 0.5])
    assert e.value.field == "start.q"
    with pytest.raises(ProblemError) as e:
        bl.BaselineTask(r, q0=[0.1, 0.2, 0.3], goal=[1.0, 0.5, 0.0])
    assert e.value.field == "goal.ee_position"
    with pytest.raises(ProblemError) as e:
        bl.BaselineTask(r, q0=[0.1, 0.2, 0.3], goal=[1.0, 0.5], T=0.0)
    assert e.value.field == "T"
    q0 = np.array([0.6, 1.2, 0.9])
    at_start = bl.BaselineTask(r, q0=q0, goal=bl.ee_local(r, q0))
    with pytest.raises(InvalidRequestError):
        bl.edm_path(at_start)
    with pytest.raises(InvalidRequestError) as e:
        bl.edm_path(bl.BaselineTask(r, q0=q0, goal=[1.0, 0.5]), method="zigzag")
    assert e.value.field == "edm.method"
    with pytest.raises(UnreachableGoalError):
        bl.straight_path(bl.BaselineTask(r, q0=q0, goal=[5.0, 0.0]))
