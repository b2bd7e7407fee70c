"""Controllers of ffplan.planner.sim.control checked against plain references (pinocchio).

Ground truth is pinocchio's forward dynamics (``pin.aba``), its frame
kinematics and finite differences; the controllers' closed-form laws must
produce exactly the accelerations they promise.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from kin_util import ee_classical_acc, random_state

from ffplan.planner.sim import control as ctl
from ffplan.planner.sim.frames import FrameKinematics
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import get_robot

TOL_DYN = 1e-8        # accelerations from a linearising law vs pin.aba [rad/s^2, m/s^2]
TOL_KIN = 1e-9        # Jacobians / kinematics vs pinocchio [m/rad]
TOL_FD = 1e-6         # finite-difference checks (central differences, h = 1e-6)
SEED = 8
ROBOTS = ("planar2", "planar3", "spatial6", "spatial7")


def _const_ref(qf, v, a):
    return lambda t: (qf, v, a)


@pytest.mark.parametrize("name", ROBOTS)
def test_computed_torque_law_gives_commanded_acceleration_under_aba(name):
    """tau = H* u + c* applied to the free-floating plant (base unactuated) gives qdd = u."""
    robot = get_robot(name)
    rng = np.random.default_rng(SEED)
    ct = ctl.ComputedTorque(robot, None)
    worst = 0.0
    for _ in range(10):
        qf, v, _, q, qd = random_state(robot, rng)
        u = rng.normal(size=robot.n)
        tau = ct.torque(q, qd, u)
        a = pin.aba(robot.model, robot.model.createData(), qf, v, np.concatenate([np.zeros(robot.nb), tau]))
        worst = max(worst, float(np.max(np.abs(a[robot.nb:] - u))))
    print(f"{name}: computed torque |qdd - u| max {worst:.2e}")
    assert worst < TOL_DYN


def test_computed_torque_feedback_terms():
    """With position and velocity errors the commanded acceleration is qdd_d + Kd de + Kp e."""
    robot = get_robot("planar3")
    rng = np.random.default_rng(SEED + 1)
    qf, v, base, q, qd = random_state(robot, rng)
    qf_d = robot.qfull(base, q + np.array([0.01, -0.02, 0.03]))
    v_d = v.copy()
    v_d[robot.nb:] += np.array([0.1, 0.0, -0.1])
    a_d = np.concatenate([np.zeros(robot.nb), [0.5, -0.3, 0.2]])
    ct = ctl.ComputedTorque(robot, _const_ref(qf_d, v_d, a_d), kp=[100, 50, 25], kd=[20, 14, 10])
    tau = ct(0.0, qf, v)
    a = pin.aba(robot.model, robot.model.createData(), qf, v, np.concatenate([np.zeros(robot.nb), tau]))
    want = a_d[3:] + np.array([20, 14, 10]) * (v_d[3:] - qd) + np.array([100, 50, 25]) * (qf_d[4:] - q)
    assert np.max(np.abs(a[3:] - want)) < TOL_DYN


@pytest.mark.parametrize("name", ("planar3", "spatial7"))
def test_resolved_acceleration_achieves_task_acceleration(name):
    """The resolved-acceleration law makes the ee accelerate as commanded (position rows)."""
    robot = get_robot(name)
    rng = np.random.default_rng(SEED + 3)
    qf, v, base, q, qd = random_state(robot, rng)
    # a reference offset from the state: x_d, xd_d, xdd_d from the reference's own kinematics
    q_r = q + rng.uniform(-0.05, 0.05, robot.n)
    qd_r = qd + rng.uniform(-0.1, 0.1, robot.n)
    qf_r = robot.qfull(base, q_r)
    v_r = np.concatenate([mo.base_rate_map(robot, q_r) @ qd_r, qd_r])
    a_r = np.concatenate([np.zeros(robot.nb), rng.normal(size=robot.n)])
    c = ctl.ResolvedAcceleration(robot, _const_ref(qf_r, v_r, a_r), kp=100.0, kd=20.0, damping=0.0)
    tau = c(0.0, qf, v)
    a = pin.aba(robot.model, robot.model.createData(), qf, v, np.concatenate([np.zeros(robot.nb), tau]))
    acc = ee_classical_acc(robot, qf, v, a)[c.rows]
    p_d, R_d, xd_d, xdd_d, *_ = c.desired(0.0)
    p, R, xd = c.measured(qf, v)
    want = xdd_d + 20.0 * (xd_d - xd) + 100.0 * (p_d - p)[: len(c.rows)]
    assert np.max(np.abs(acc - want)) < TOL_DYN


def test_resolved_rate_commands_the_inverse_jacobian_rate():
    """With the joint-rate servo at zero error, qd_ref satisfies J* qd_ref = xd_d + Kx e (square planar2)."""
    robot = get_robot("planar2")
    rng = np.random.default_rng(SEED + 4)
    qf, v, base, q, qd = random_state(robot, rng)
    q_r = q + np.array([0.03, -0.02])
    qf_r = robot.qfull(base, q_r)
    qd_r = np.array([0.2, -0.1])
    v_r = np.concatenate([mo.base_rate_map(robot, q_r) @ qd_r, qd_r])
    a_r = np.zeros(robot.model.nv)
    c = ctl.ResolvedRate(robot, _const_ref(qf_r, v_r, a_r), kx=10.0, kv=40.0, damping=0.0)
    tau = c(0.0, qf, v)
    a = pin.aba(robot.model, robot.model.createData(), qf, v, np.concatenate([np.zeros(robot.nb), tau]))
    # the servo sets qdd = Kv (qd_ref - qd): recover qd_ref and check it against J*^-1 (xd_d + Kx e)
    qd_ref = qd + a[robot.nb:] / 40.0
    J = mo.generalized_jacobian(robot, q, base)
    p_d, _, xd_d, *_ = c.desired(0.0)
    e = (p_d - c.measured(qf, v)[0])[:2]
    assert np.max(np.abs(J @ qd_ref - (xd_d + 10.0 * e))) < TOL_DYN


@pytest.mark.parametrize("name", ROBOTS)
def test_transposed_jacobian_matches_eq24(name):
    """tau = J*^T (Kp (x_des - x) - Kd xd) with J* from ffplan.planner.model.momentum at the measured base."""
    robot = get_robot(name)
    rng = np.random.default_rng(SEED + 5)
    qf, v, base, q, qd = random_state(robot, rng)
    x = robot.ee_position(base, q)
    target = x + rng.uniform(-0.2, 0.2, robot.ee_dim)
    c = ctl.TransposedJacobian(robot, target, kp=30.0, kd=7.0)
    Js = mo.generalized_jacobian(robot, q, base)
    xd = Js @ qd                              # zero momentum: the ee velocity is J* qd (eq. 20)
    want = Js.T @ (30.0 * (target - x) - 7.0 * xd)
    assert np.max(np.abs(c(0.0, qf, v) - want)) < TOL_KIN


def test_transposed_jacobian_gives_no_torque_at_a_dynamic_singularity():
    """At a singular q (det J* = 0, eq. 23) an error along the left null vector of J* yields tau = 0.

    This is the equilibrium of Fig. 13: at rest, away from the target, no torque.
    """
    robot = get_robot("planar2")
    f = lambda q2: np.linalg.det(mo.generalized_jacobian(robot, [1.0, q2]))
    lo, hi = 0.05, 0.6                      # det J* changes sign on this bracket at q1 = 1 rad
    assert f(lo) * f(hi) < 0
    for _ in range(80):                       # bisection
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if f(lo) * f(mid) <= 0 else (mid, hi)
    qs = np.array([1.0, 0.5 * (lo + hi)])
    J = mo.generalized_jacobian(robot, qs)
    U, S, _ = np.linalg.svd(J)
    assert S[-1] < 1e-10
    base = robot.identity_base()
    x = robot.ee_position(base, qs)
    c = ctl.TransposedJacobian(robot, x + 0.3 * U[:, -1], kp=50.0, kd=20.0)
    tau = c(0.0, robot.qfull(base, qs), np.zeros(robot.model.nv))
    c_far = ctl.TransposedJacobian(robot, x + 0.3 * U[:, 0], kp=50.0, kd=20.0)
    tau_far = c_far(0.0, robot.qfull(base, qs), np.zeros(robot.model.nv))
    print(f"singular q = {qs}, |tau| along null direction {np.linalg.norm(tau):.2e}, "
          f"along range {np.linalg.norm(tau_far):.3g} N m")
    assert np.linalg.norm(tau) < 1e-8
    assert np.linalg.norm(tau_far) > 1.0


def _z(c, robot, qf):
    kin = FrameKinematics(robot)
    pose, _, _ = c.task(kin, qf, np.zeros(robot.model.nv))
    return pose


@pytest.mark.parametrize("name", ROBOTS)
def test_coordinated_task_jacobian_by_finite_differences(name):
    """z-dot = J_z v: the task error's change along pin.integrate(q, v h) matches -J_z v h."""
    robot = get_robot(name)
    rng = np.random.default_rng(SEED + 6)
    qf, v, *_ = random_state(robot, rng, zero_momentum=False)
    c = ctl.Coordinated(robot, None)
    _, Jz, _ = c.task(c.kin, qf, v)
    assert Jz.shape == (c.nz, robot.model.nv)
    h = 1e-6
    zp = _z(c, robot, pin.integrate(robot.model, qf, v * h))
    zm = _z(c, robot, pin.integrate(robot.model, qf, -v * h))
    # error(z(+h) as desired, z(-h) as actual) = z(+h) - z(-h) ~ 2 h J_z v
    fd = c.error(zp, zm) / (2 * h)
    assert np.max(np.abs(fd - Jz @ v)) < TOL_FD


@pytest.mark.parametrize("name", ROBOTS)
def test_coordinated_law_linearises_task_dynamics(name):
    """eq. 18 applied to the plant (base driven by the jets) gives z-ddot = z-ddot_ref exactly.

    z-ddot from pin.aba's accelerations and pinocchio's classical frame
    accelerations; z-ddot_ref = z-ddot_des + Kd e-dot + Kp e.
    """
    robot = get_robot(name)
    rng = np.random.default_rng(SEED + 7)
    qf, v, *_ = random_state(robot, rng, zero_momentum=False)
    qf_r = pin.integrate(robot.model, qf, rng.uniform(-0.05, 0.05, robot.model.nv))
    v_r = v + rng.uniform(-0.1, 0.1, robot.model.nv)
    a_r = rng.normal(size=robot.model.nv)
    kp, kd = 16.0, 10.0
    c = ctl.Coordinated(robot, _const_ref(qf_r, v_r, a_r), kp=kp, kd=kd)
    tau, w = c(0.0, qf, v)
    a = pin.aba(robot.model, robot.model.createData(), qf, v, np.concatenate([w, tau]))
    _, Jz, zdd = c.task(FrameKinematics(robot), qf, v, a)
    pose_r, Jz_r, zdd_r = c.task(FrameKinematics(robot), qf_r, v_r, a_r)
    e = c.error(pose_r, c.task(FrameKinematics(robot), qf, v)[0])
    want = zdd_r + kd * (Jz_r @ v_r - Jz @ v) + kp * e
    err = float(np.max(np.abs(zdd - want)))
    print(f"{name}: dim z = {c.nz}, nv = {robot.model.nv}, |z-ddot - ref| {err:.2e}")
    assert err < TOL_DYN


@pytest.mark.parametrize("name", ("planar2", "planar3", "spatial6"))
def test_coordinated_eq18_on_the_reference_is_inverse_dynamics(name):
    """At zero tracking error, eq. 18 (literal H~, C~, square J_z) feeds forward rnea(q, v, a_d)."""
    robot = get_robot(name)
    rng = np.random.default_rng(SEED + 8)
    qf, v, *_ = random_state(robot, rng, zero_momentum=False)
    a_d = rng.normal(size=robot.model.nv)
    c = ctl.Coordinated(robot, _const_ref(qf, v, a_d), kp=16.0, kd=10.0)
    assert c.nz == robot.model.nv                   # square J_z: the literal eq. 18 branch
    tau, w = c(0.0, qf, v)
    want = pin.rnea(robot.model, robot.model.createData(), qf, v, a_d)
    assert np.max(np.abs(np.concatenate([w, tau]) - want)) < TOL_DYN * max(1.0, np.max(np.abs(want)))
