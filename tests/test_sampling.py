"""Plan.sample / ffplan.planner.results.sampling: the plan's own interpolant, base motion and torques."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from plan_util import make_plan

from ffplan.planner.errors import InvalidRequestError, PlanFileError
from ffplan.planner.model import simulate
from ffplan.planner.model.robot import load_robot
from ffplan.planner.results.plan import Plan
from ffplan.planner.results.replay import robot_for_plan
from ffplan.planner.results.sampling import INTEGRATION_TOL, PlanSamples, sample_plan, uniform_times

KNOT_TOL = 1e-12      # samples at the knots vs the knots (q, qd: the interpolant is exact there)
BASE_TOL = 2 * INTEGRATION_TOL   # base, ee vs a fine RK4 reference: the error-controlled integration
                                 # targets INTEGRATION_TOL by its estimate (x2: the estimate's slack)
REF_SUBSTEPS = 200    # RK4 steps per knot interval of the fine reference
FD_H = 1e-5           # central-difference step [s]
FD_TOL = 1e-7         # central differences of the cubic: O(h^2) truncation plus round-off / h
TORQUE_TOL = 1e-9     # [N m] torques vs an independent pinocchio computation (ABA / CRBA + NLE)

CASES = [("planar3", "free-floating"), ("spatial7", "free-floating"), ("spatial7", "free-flying"),
         ("planar2", "free-flying")]


@pytest.fixture(scope="module", params=CASES, ids=lambda c: f"{c[0]}-{c[1]}")
def plan(request):
    robot, mode = request.param
    base0 = [0.1, -0.2, 0.3] if robot.startswith("planar") else [0.1, -0.2, 0.3, 0.1, 0.2, -0.1, 0.97]
    return make_plan(robot, mode, T=2.0, N=10, base0=base0)


def test_samples_at_knots_equal_the_knots(plan):
    s = plan.sample(plan.t)
    assert isinstance(s, PlanSamples) and len(s) == len(plan.t)
    np.testing.assert_allclose(s.t, plan.t, rtol=0, atol=0)
    np.testing.assert_allclose(s.q, plan.q, rtol=0, atol=KNOT_TOL)
    np.testing.assert_allclose(s.qd, plan.qd, rtol=0, atol=KNOT_TOL)
    np.testing.assert_allclose(s.base, plan.base, rtol=0, atol=BASE_TOL)
    np.testing.assert_allclose(s.ee, plan.ee, rtol=0, atol=BASE_TOL)


def test_shapes(plan):
    robot = robot_for_plan(plan)
    s = plan.sample(np.linspace(0, 2, 7))
    assert s.q.shape == s.qd.shape == s.qdd.shape == s.tau.shape == (7, robot.n)
    assert s.base.shape == (7, robot.pose_dim) and s.ee.shape == (7, robot.ee_dim) and s.com.shape == (7, 3)
    assert s.joint_names == plan.joint_names and s.mode == plan.mode


def test_end_effector_at_T_is_the_plans_last(plan):
    s = plan.sample([1.234, plan.t[-1]])
    np.testing.assert_allclose(s.ee[-1], plan.ee[-1], rtol=0, atol=BASE_TOL)


def test_qd_is_the_derivative_of_q_and_qdd_of_qd(plan):
    ts = np.array([0.13, 0.57, 1.01, 1.66])       # inside knot intervals (knots every 0.2 s)
    up, mid, down = plan.sample(ts + FD_H), plan.sample(ts), plan.sample(ts - FD_H)
    np.testing.assert_allclose((up.q - down.q) / (2 * FD_H), mid.qd, rtol=0, atol=FD_TOL)
    np.testing.assert_allclose((up.qd - down.qd) / (2 * FD_H), mid.qdd, rtol=0, atol=1e3 * FD_TOL)


def test_q_is_the_cubic_hermite_interpolant(plan):
    ts = np.linspace(0, 2, 37)
    q, qd, qdd = simulate.hermite(plan.t, plan.q, plan.qd, ts)
    s = plan.sample(ts)
    np.testing.assert_array_equal(s.q, q)
    np.testing.assert_array_equal(s.qdd, qdd)


def test_base_between_knots_matches_a_fine_reference(plan):
    robot = robot_for_plan(plan)
    grid = np.linspace(0, 2, 10 * 20 + 1)[1::7]        # off-knot points of the reference's RK4 grid
    s = plan.sample(grid)
    if plan.mode == "free-flying":
        np.testing.assert_array_equal(s.base, np.repeat(np.asarray(plan.base)[:1], len(grid), axis=0))
        return
    ff = simulate.free_floating(robot, plan.t, plan.q, plan.qd, plan.base[0], substeps=REF_SUBSTEPS,
                                t_out=grid)
    np.testing.assert_allclose(s.base, ff.base, rtol=0, atol=BASE_TOL)
    # zero momentum: the CM stays where it started
    np.testing.assert_allclose(s.com, np.repeat(s.com[:1], len(grid), axis=0), rtol=0, atol=1e-6)


def _base_twist_centroidal(robot, qf, qd):
    """Zero-momentum base twist from pinocchio's centroidal map (not the CRBA blocks the code uses)."""
    Ag = pin.computeCentroidalMap(robot.model, robot.data, qf)
    rows = [0, 1, 5] if robot.planar else list(range(6))
    Ag = Ag[rows]
    return -np.linalg.solve(Ag[:, : robot.nb], Ag[:, robot.nb:] @ qd)


def test_torques_match_an_independent_pinocchio_computation(plan):
    robot = robot_for_plan(plan)
    s = plan.sample(np.array([0.0, 0.31, 0.9, 1.55, 2.0]))
    for k in range(len(s)):
        qf = robot.qfull(s.base[k], s.q[k])
        if plan.mode == "free-floating":
            # forward dynamics with the base unactuated: the torques must give back qdd
            v = np.concatenate([_base_twist_centroidal(robot, qf, s.qd[k]), s.qd[k]])
            a = pin.aba(robot.model, robot.data, qf, v, np.concatenate([np.zeros(robot.nb), s.tau[k]]))
            np.testing.assert_allclose(a[robot.nb:], s.qdd[k], rtol=0, atol=TORQUE_TOL)
        else:
            # base held: tau = M_qq qdd + h_q(q, [0; qd])
            v = np.concatenate([np.zeros(robot.nb), s.qd[k]])
            M = pin.crba(robot.model, robot.data, qf)
            M = np.triu(M) + np.triu(M, 1).T
            h = pin.nonLinearEffects(robot.model, robot.data, qf, v)
            tau = M[robot.nb:, robot.nb:] @ s.qdd[k] + h[robot.nb:]
            np.testing.assert_allclose(s.tau[k], tau, rtol=0, atol=TORQUE_TOL)
    assert np.abs(s.tau).max() > 1e-3          # the motion needs torque: not a trivially zero check


def test_a_given_robot_samples_as_the_plans_own(plan):
    """sample_plan with the robot the caller loaded (another instance of the plan's robot, as
    the dense check passes its problem's) gives the same samples to the bit."""
    robot = robot_for_plan(plan)
    other = load_robot(robot.urdf_path, robot.root, robot.ee_frame)
    assert other is not robot
    t = np.linspace(0.0, 2.0, 23)
    a, b = sample_plan(plan, t), sample_plan(plan, t, robot=other)
    for f in ("q", "qd", "qdd", "tau", "base", "ee", "com"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


def test_scalar_time_and_times_near_knots(plan):
    s = plan.sample(0.4)
    assert len(s) == 1
    np.testing.assert_allclose(s.q[0], plan.q[2], rtol=0, atol=KNOT_TOL)
    s = plan.sample([0.4 + 1e-13, 2.0 + 1e-12])       # snapped onto the knots / clipped to T
    np.testing.assert_array_equal(s.t, [plan.t[2], plan.t[-1]])


def test_times_outside_the_plan_are_refused(plan):
    with pytest.raises(InvalidRequestError) as e:
        plan.sample([0.5, 2.1])
    assert e.value.field == "t" and "[0, 2] s" in str(e.value)
    with pytest.raises(InvalidRequestError):
        plan.sample([np.nan])
    with pytest.raises(InvalidRequestError):
        plan.sample([])


def test_a_plan_without_trajectory_is_refused():
    failed = Plan.from_dict({**make_plan().to_dict(), "status": "failed", "t": [], "q": [], "qd": [],
                             "base": [], "ee": []})
    with pytest.raises(PlanFileError) as e:
        sample_plan(failed, [0.0])
    assert e.value.field == "t" and "no trajectory" in str(e.value)


def test_a_plan_that_does_not_fit_its_robot_is_refused():
    p = make_plan()
    p.q = p.q[:, :2]
    with pytest.raises(PlanFileError) as e:
        p.sample([0.0])
    assert e.value.field == "q"


@pytest.mark.parametrize("t0,t1,rate,count", [(0.0, 2.0, 100.0, 201), (0.0, 2.0, 3.0, 7), (0.5, 1.0, 10.0, 6), (0.0, 2.05, 10.0, 22),
                                              (0.0, 0.3, 10.0, 4), (0.0, 1.0, 0.5, 2)])
def test_uniform_times_end_exactly_at_the_end(t0, t1, rate, count):
    ts = uniform_times(t0, t1, rate)
    assert len(ts) == count
    assert ts[0] == t0 and ts[-1] == t1
    d = np.diff(ts)
    assert np.all(d > 0) and np.all(d <= 1 / rate * (1 + 1e-9))
    np.testing.assert_allclose(d[:-1], 1 / rate, rtol=1e-9)
