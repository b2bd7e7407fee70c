"""Ground truth for ffplan.planner.model.simulate.

(a) analytic planar two-body system: the base attitude is a function of the joint angle
    alone, theta(q) = theta0 + int f(q) dq, with f from angular momentum about the CM
    written in closed form from the URDF's masses, inertias and geometry (no pinocchio);
(b) conservation: torque-level simulation (pin.aba, base unactuated) keeps the momentum
    zero and the CM fixed; the kinematic free-floating simulation keeps the CM fixed and
    reproduces the torque-level base motion from the same joint trajectory;
(c) path dependence: a closed joint loop of planar3 leaves a net attitude change equal to
    an independent line integral, and the reversed loop undoes it;
(d) the cubic Hermite interpolant is exact for piecewise-constant accelerations;
(e) free-flying fuel against an independent fine quadrature of |w|_1.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from ffplan.planner.model import momentum as mo
from ffplan.planner.model import simulate
from ffplan.planner.model.robot import attitude_distance, load_robot
from conftest import ROBOT_NAMES

SEED = 4242
TOL_ANALYTIC = 1e-8      # free_floating attitude vs closed-form integral [rad]
TOL_F = 1e-12            # z2(q) (pinocchio) vs closed-form f(q) [-]
TOL_CONSERVE = 1e-9      # relative momentum / CM drift (scales defined in each test)
TOL_CROSS = 1e-8         # free_floating vs torque_driven base pose (Hermite knots 20 ms apart)
TOL_LOOP = 1e-9          # RK4 loop attitude change vs Gauss-Legendre line integral [rad]
TOL_REVERSE = 1e-8       # forward + reversed loop attitude change [rad]
MIN_LOOP_CHANGE = 1e-3   # a closed loop must leave at least this attitude change [rad]
TOL_HERMITE = 1e-12      # Hermite vs exact piecewise quadratic (scaled)
TOL_FUEL = 2e-3          # fuel (default 16 Simpson samples) vs a fine quadrature, relative: |w|_1 has
                         # kinks, Simpson is O(h^2) there; 10x inside the replay's 2 % tolerance
TOL_FUEL_FINE = 2e-5     # the same with 256 samples per interval (it converges to the reference)

# ---------------------------------------------------------------------------------------------
# (a) analytic two-body system
# ---------------------------------------------------------------------------------------------
# base: mass M0, izz I0, CM at C0 (base frame); joint at P (base frame) with yaw GAMMA;
# link: mass M1, izz I1, CM at D (link frame).  Chosen off-axis so no term vanishes.
M0, I0, C0 = 12.0, 2.1, np.array([0.07, -0.04])
P, GAMMA = np.array([0.45, 0.10]), 0.3
M1, I1, D = 3.5, 0.4, np.array([0.6, 0.08])

TWO_BODY_URDF = f"""<?xml version="1.0"?>
<robot name="two_body">
  <link name="base">
    <inertial><origin xyz="{C0[0]} {C0[1]} 0" rpy="0 0 0"/><mass value="{M0}"/>
      <inertia ixx="1.2" ixy="0" ixz="0" iyy="1.2" iyz="0" izz="{I0}"/></inertial>
  </link>
  <link name="link1">
    <inertial><origin xyz="{D[0]} {D[1]} 0" rpy="0 0 0"/><mass value="{M1}"/>
      <inertia ixx="0.25" ixy="0" ixz="0" iyy="0.25" iyz="0" izz="{I1}"/></inertial>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base"/><child link="link1"/>
    <origin xyz="{P[0]} {P[1]} 0" rpy="0 0 {GAMMA}"/><axis xyz="0 0 1"/>
    <limit lower="-3.1" upper="3.1" effort="10" velocity="3"/>
  </joint>
  <link name="ee"/>
  <joint name="ee_joint" type="fixed">
    <parent link="link1"/><child link="ee"/><origin xyz="1.0 0 0" rpy="0 0 0"/>
  </joint>
</robot>
"""


def gauss_legendre(fun, a, b, npts=60, pieces=1):
    """Composite Gauss-Legendre quadrature of a scalar function (numpy only; scipy is not a dependency)."""
    x, w = np.polynomial.legendre.leggauss(npts)
    edges = np.linspace(a, b, pieces + 1)
    total = 0.0
    for lo, hi in zip(edges[:-1], edges[1:]):
        total += 0.5 * (hi - lo) * sum(wi * fun(0.5 * (hi - lo) * xi + 0.5 * (hi + lo)) for xi, wi in zip(x, w))
    return total


def _rot(a):
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def _cross(u, v):
    return u[0] * v[1] - u[1] * v[0]


def f_closed_form(q: float) -> float:
    """d theta / d q of the two-body system from zero angular momentum about the CM.

    rho = p1 - p0 = R(theta) s(q), s = (P - C0) + R(GAMMA + q) D, mu = M0 M1 / (M0 + M1):
    L = (I0 + I1 + mu |s|^2) theta' + (I1 + mu s x s') q' = 0.
    """
    mu = M0 * M1 / (M0 + M1)
    s = (P - C0) + _rot(GAMMA + q) @ D
    ds = _rot(GAMMA + q) @ np.array([-D[1], D[0]])
    return -(I1 + mu * _cross(s, ds)) / (I0 + I1 + mu * (s @ s))


@pytest.fixture(scope="module")
def two_body(tmp_path_factory):
    p = tmp_path_factory.mktemp("urdf") / "two_body.urdf"
    p.write_text(TWO_BODY_URDF)
    return load_robot(p, "planar", "ee")


def _swing(T, N):
    """0 -> ~2.5 rad -> 0 with a wiggle (non-monotone, non-trivial time law). Knots (t, q, qd)."""
    t = np.linspace(0.0, T, N + 1)
    w = np.pi / T
    q = 2.5 * np.sin(w * t) ** 2 * (1 + 0.15 * np.sin(6 * w * t))
    qd = (2.5 * 2 * np.sin(w * t) * np.cos(w * t) * w * (1 + 0.15 * np.sin(6 * w * t))
          + 2.5 * np.sin(w * t) ** 2 * 0.15 * 6 * w * np.cos(6 * w * t))
    return t, q[:, None], qd[:, None]


def test_two_body_rate_is_closed_form(two_body):
    worst = max(abs(mo.edm_matrix(two_body, [q])[0, 0] - f_closed_form(q)) for q in np.linspace(-3, 3, 61))
    print(f"\n(a) z2(q) vs closed form f(q): worst {worst:.2e}")
    assert worst < TOL_F


def test_two_body_attitude_is_integral_of_f(two_body):
    T, N = 4.0, 80
    t, q, qd = _swing(T, N)
    assert q.max() > 2.5 and np.any(np.diff(q[:, 0]) < 0) , "large swing out and back"
    theta0 = 0.37
    sim = simulate.free_floating(two_body, t, q, qd, np.array([0.1, -0.2, theta0]), substeps=10)
    expect = np.array([theta0 + gauss_legendre(f_closed_form, 0.0, qk, npts=60) for qk in q[:, 0]])
    # the quadrature has converged: 60 vs 30 points
    conv = max(abs(gauss_legendre(f_closed_form, 0.0, qk, 60) - gauss_legendre(f_closed_form, 0.0, qk, 30))
               for qk in q[::8, 0])
    assert conv < 1e-13
    err = np.abs(sim.base[:, 2] - expect)
    swing = np.ptp(sim.base[:, 2])
    back = abs(sim.base[-1, 2] - theta0)
    print(f"(a) attitude swing {swing:.4f} rad; worst |theta_sim - theta0 - int f| {err.max():.2e} rad; "
          f"return to start {back:.2e} rad")
    assert swing > 0.1, "the base really turns"
    assert err.max() < TOL_ANALYTIC
    assert q[-1, 0] == pytest.approx(0.0, abs=1e-12)
    assert back < TOL_ANALYTIC


# ---------------------------------------------------------------------------------------------
# (b) conservation
# ---------------------------------------------------------------------------------------------
def _smooth_torque(robot, rng, q0):
    """tau(t) = sum of 3 sines per joint, amplitude ~ 2 rad/s^2 times the diagonal of H*(q0)."""
    amp = 2.0 * np.diag(mo.reduced_inertia(robot, q0))
    a = rng.uniform(-1, 1, (robot.n, 3)) / 3
    om = rng.uniform(1.0, 6.0, 3)
    ph = rng.uniform(0, 2 * np.pi, (robot.n, 3))
    return lambda t, qf, v: amp * (a * np.sin(om * t + ph)).sum(axis=1)


def _momentum_full(robot, qf, v):
    h = pin.computeCentroidalMomentum(robot.model, robot.data, qf, v)
    return h.linear.copy(), h.angular.copy()


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_torque_driven_conserves_momentum_and_cm(robots, name):
    """Scales: |p| relative to max_t |p_arm|, |L| to max_t |L_arm| (momentum of the same joint rates
    with the base held still); CM drift relative to the end effector's largest displacement."""
    r = robots[name]
    rng = np.random.default_rng(SEED + ROBOT_NAMES.index(name))
    q0 = r.random_q(rng, margin=0.5)
    base0 = r.random_base(rng)
    res = simulate.torque_driven(r, r.qfull(base0, q0), np.zeros(r.model.nv), _smooth_torque(r, rng, q0),
                                 T=1.0, dt=2e-3)
    P, L, Pa, La, C, E = [], [], [], [], [], []
    for qf, v in zip(res.qfull[::10], res.v[::10]):
        p, l = _momentum_full(r, qf, v)
        va = v.copy()
        va[: r.nb] = 0
        pa, la = _momentum_full(r, qf, va)
        P.append(np.linalg.norm(p)); L.append(np.linalg.norm(l))
        Pa.append(np.linalg.norm(pa)); La.append(np.linalg.norm(la))
        C.append(pin.centerOfMass(r.model, r.data, qf).copy())
        pin.framesForwardKinematics(r.model, r.data, qf)
        E.append(r.data.oMf[r.ee_id].translation.copy())
    C, E = np.array(C), np.array(E)
    rel_p = max(P) / max(Pa)
    rel_l = max(L) / max(La)
    ee_disp = np.linalg.norm(E - E[0], axis=1).max()
    rel_c = np.linalg.norm(C - C[0], axis=1).max() / ee_disp
    q_end = r.split(res.qfull[-1])[1]
    print(f"\n(b) {name}: joint travel {np.abs(q_end - q0).max():.2f} rad, ee moved {ee_disp:.3f} m; "
          f"|p|/|p_arm| {rel_p:.2e}, |L|/|L_arm| {rel_l:.2e}, CM drift / ee travel {rel_c:.2e}")
    assert ee_disp > 0.05 and max(La) > 0, "the arm really moved"
    assert rel_p < TOL_CONSERVE
    assert rel_l < TOL_CONSERVE
    assert rel_c < TOL_CONSERVE

    # the kinematic simulator, fed the same joint trajectory, gives the same base motion
    k = 10                                     # knots every 20 ms
    t = res.t[::k]
    qs = np.array([r.split(qf)[1] for qf in res.qfull[::k]])
    ff = simulate.free_floating(r, t, qs, res.v[::k, r.nb:], base0, substeps=4)
    dev_pos = np.abs(ff.base[:, :3 if not r.planar else 2]
                     - np.array([r.split(qf)[0] for qf in res.qfull[::k]])[:, :3 if not r.planar else 2]).max()
    dev_att = max(attitude_distance(r, b, r.split(qf)[0]) for b, qf in zip(ff.base, res.qfull[::k]))
    print(f"    free_floating vs torque_driven base: position {dev_pos:.2e} m, attitude {dev_att:.2e} rad")
    assert dev_pos < TOL_CROSS and dev_att < TOL_CROSS


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_free_floating_keeps_cm_fixed(robots, name):
    """Random joint trajectory (random knots and rates, Hermite); CM drift relative to ee travel."""
    r = robots[name]
    rng = np.random.default_rng(SEED + 10 + ROBOT_NAMES.index(name))
    N, T = 12, 3.0
    t = np.linspace(0, T, N + 1)
    q = np.array([r.random_q(rng, margin=0.3) for _ in range(N + 1)])
    q = q[0] + 0.4 * (q - q[0])                  # stay within ~1 rad of the start
    qd = rng.uniform(-0.5, 0.5, (N + 1, r.n)) * r.velocity_limit
    qd[0] = qd[-1] = 0
    base0 = r.random_base(rng)
    drift = {}
    for substeps in (20, 40, 80):
        sim = simulate.free_floating(r, t, q, qd, base0, substeps=substeps)
        ee_disp = np.linalg.norm(sim.ee - sim.ee[0], axis=1).max()
        drift[substeps] = np.linalg.norm(sim.com - sim.com[0], axis=1).max() / ee_disp
    order = np.log2(drift[20] / drift[40])
    # momentum of the simulated motion at the knots (base twist Z qd, as integrated), vs the arm's own
    h = [np.linalg.norm(mo.momentum(r, b, qk, np.concatenate([mo.base_rate_map(r, qk) @ vk, vk])))
         for b, qk, vk in zip(sim.base, sim.q, sim.qd)]
    h_arm = [np.linalg.norm(mo.momentum(r, b, qk, np.concatenate([np.zeros(r.nb), vk])))
             for b, qk, vk in zip(sim.base, sim.q, sim.qd)]
    rel_h = max(h) / max(h_arm)
    print(f"\n(b) {name} free_floating: ee moved {ee_disp:.3f} m; CM drift / ee travel "
          + ", ".join(f"{v:.2e} ({k} steps)" for k, v in drift.items()) + f"; observed order {order:.2f}; |h|/|h_arm| {rel_h:.1e}")
    assert ee_disp > 0.05
    assert rel_h < TOL_CONSERVE
    assert drift[80] < TOL_CONSERVE
    assert order > 3.5, "RK4 is 4th order"


# ---------------------------------------------------------------------------------------------
# (c) path dependence
# ---------------------------------------------------------------------------------------------
CENTER, RADIUS, Q3 = np.array([0.3, 0.8]), 0.6, 0.5


def _loop(T, N, reverse=False):
    """Circle in (q1, q2), q3 fixed; phi(t) smooth (rest to rest). Knots (t, q, qd)."""
    t = np.linspace(0.0, T, N + 1)
    s = t / T
    phi = 2 * np.pi * (s - np.sin(2 * np.pi * s) / (2 * np.pi))
    dphi = 2 * np.pi * (1 - np.cos(2 * np.pi * s)) / T
    if reverse:
        phi, dphi = -phi, -dphi
    q = np.stack([CENTER[0] + RADIUS * np.cos(phi), CENTER[1] + RADIUS * np.sin(phi), np.full_like(t, Q3)], 1)
    qd = np.stack([-RADIUS * np.sin(phi) * dphi, RADIUS * np.cos(phi) * dphi, np.zeros_like(t)], 1)
    return t, q, qd


def _line_integral(r, t, q, qd, npts=10):
    """int z2(q_h(t)) qd_h(t) dt along the Hermite path, Gauss-Legendre per knot interval."""
    x, w = np.polynomial.legendre.leggauss(npts)
    total = 0.0
    for a, b in zip(t[:-1], t[1:]):
        ts = 0.5 * (b - a) * x + 0.5 * (a + b)
        qq, qqd, _ = simulate.hermite(t, q, qd, ts)
        total += 0.5 * (b - a) * sum(wi * float(mo.edm_matrix(r, qi)[0] @ vi) for wi, qi, vi in zip(w, qq, qqd))
    return total


def test_closed_loop_changes_attitude_and_reverses(robots):
    r = robots["planar3"]
    T, N = 2.0, 40
    t, q, qd = _loop(T, N)
    assert np.allclose(q[-1], q[0], atol=1e-12) and np.allclose(qd[[0, -1]], 0, atol=1e-12)
    base0 = np.array([0.0, 0.0, 0.2])
    fwd = simulate.free_floating(r, t, q, qd, base0, substeps=10)
    tb, qb, qdb = _loop(T, N, reverse=True)
    bwd = simulate.free_floating(r, tb, qb, qdb, base0, substeps=10)
    d_fwd = fwd.base[-1, 2] - base0[2]
    d_bwd = bwd.base[-1, 2] - base0[2]
    ref = _line_integral(r, t, q, qd)
    print(f"\n(c) planar3 loop: attitude change {d_fwd:.6e} rad (line integral {ref:.6e}, diff "
          f"{abs(d_fwd - ref):.2e}); reversed {d_bwd:.6e} rad, sum {abs(d_fwd + d_bwd):.2e}")
    assert abs(d_fwd) > MIN_LOOP_CHANGE
    assert abs(d_fwd - ref) < TOL_LOOP
    assert abs(d_fwd + d_bwd) < TOL_REVERSE
    # the ee does not return either (the base turned), though the joints did
    assert np.linalg.norm(fwd.ee[-1] - fwd.ee[0]) > 1e-3


# ---------------------------------------------------------------------------------------------
# (d) Hermite exactness
# ---------------------------------------------------------------------------------------------
def test_hermite_exact_for_piecewise_constant_acceleration():
    rng = np.random.default_rng(SEED + 99)
    n, N = 4, 15
    h = rng.uniform(0.05, 0.4, N)
    tk = np.concatenate([[0.0], np.cumsum(h)])
    acc = rng.normal(size=(N, n)) * 3
    q = np.empty((N + 1, n))
    qd = np.empty((N + 1, n))
    q[0], qd[0] = rng.normal(size=n), rng.normal(size=n)
    for k in range(N):
        q[k + 1] = q[k] + qd[k] * h[k] + 0.5 * acc[k] * h[k] ** 2
        qd[k + 1] = qd[k] + acc[k] * h[k]
    ts = np.sort(np.concatenate([rng.uniform(0, tk[-1], 500), tk[:-1] + 1e-9]))
    k = np.searchsorted(tk, ts, side="right") - 1
    tau = (ts - tk[k])[:, None]
    q_ex = q[k] + qd[k] * tau + 0.5 * acc[k] * tau ** 2
    qd_ex = qd[k] + acc[k] * tau
    Q, QD, QDD = simulate.hermite(tk, q, qd, ts)
    errs = (np.abs(Q - q_ex).max() / np.abs(q_ex).max(), np.abs(QD - qd_ex).max() / np.abs(qd_ex).max(),
            np.abs(QDD - acc[k]).max() / np.abs(acc).max())
    print(f"\n(d) hermite vs exact piecewise quadratic (scaled): q {errs[0]:.1e}, qd {errs[1]:.1e}, "
          f"qdd {errs[2]:.1e}")
    assert max(errs) < TOL_HERMITE
    # knots reproduced, scalar query shape, clipping outside the span
    Qk, QDk, _ = simulate.hermite(tk, q, qd, tk)
    assert np.allclose(Qk, q, atol=1e-13) and np.allclose(QDk, qd, atol=1e-13)
    q1, qd1, qdd1 = simulate.hermite(tk, q, qd, 0.5 * tk[-1])
    assert q1.shape == qd1.shape == qdd1.shape == (n,)
    assert np.allclose(simulate.hermite(tk, q, qd, tk[-1] + 5.0)[0], q[-1], atol=1e-13)


def _hermite_written_out(tk, q, qd, t):
    """The cubic Hermite basis written out term by term (the textbook polynomials, per sample)."""
    k = np.clip(np.searchsorted(tk, t, side="right") - 1, 0, len(tk) - 2)
    h = (tk[k + 1] - tk[k])[:, None]
    s = ((t - tk[k])[:, None]) / h
    p0, p1, m0, m1 = q[k], q[k + 1], qd[k] * h, qd[k + 1] * h
    s2, s3 = s * s, s * s * s
    pos = (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * m1
    vel = ((6 * s2 - 6 * s) * p0 + (3 * s2 - 4 * s + 1) * m0 + (-6 * s2 + 6 * s) * p1 + (3 * s2 - 2 * s) * m1) / h
    acc = ((12 * s - 6) * p0 + (6 * s - 4) * m0 + (-12 * s + 6) * p1 + (6 * s - 2) * m1) / h ** 2
    return pos, vel, acc


def test_hermite_is_the_basis_written_out_to_the_bit():
    """hermite evaluates all basis functions at once; its numbers are the written-out
    polynomials' to the bit (the same operations in the same order), on seeded random knots of
    several sizes and scales, and it returns C-ordered (K, n) arrays."""
    rng = np.random.default_rng(SEED + 7)
    for _ in range(200):
        N, n = int(rng.integers(1, 25)), int(rng.integers(1, 8))
        tk = np.cumsum(np.r_[rng.uniform(-2, 2), rng.uniform(1e-3, 2, N)])
        q = rng.normal(size=(N + 1, n)) * 10 ** rng.uniform(-3, 3)
        qd = rng.normal(size=(N + 1, n)) * 10 ** rng.uniform(-3, 3)
        t = np.concatenate([rng.uniform(tk[0], tk[-1], int(rng.integers(1, 200))), tk])
        got = simulate.hermite(tk, q, qd, t)
        for a, b in zip(got, _hermite_written_out(tk, q, qd, t)):
            np.testing.assert_array_equal(a, b)
            assert a.shape == (len(t), n) and a.flags.c_contiguous


def test_hermite_repeats_its_last_result_as_copies():
    """A second call with the same knots and times gets the first call's numbers, new arrays a
    caller may change without changing the next call's; other knots or times are computed."""
    rng = np.random.default_rng(SEED + 8)
    tk = np.linspace(0.0, 2.0, 6)
    q, qd = rng.normal(size=(6, 3)), rng.normal(size=(6, 3))
    t = np.linspace(0.0, 2.0, 31)
    first = simulate.hermite(tk, q, qd, t)
    ref = [a.copy() for a in first]
    first[0][:] = 0.0                                       # a caller changes its result
    again = simulate.hermite(tk, q, qd, t)
    for a, b in zip(again, ref):
        np.testing.assert_array_equal(a, b)
    assert not any(a is b for a, b in zip(again, first))
    q2 = q.copy()
    q2[2, 1] += 0.1
    moved = simulate.hermite(tk, q2, qd, t)
    for a, b in zip(moved, _hermite_written_out(tk, q2, qd, t)):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(moved[0], ref[0])
    for a, b in zip(simulate.hermite(tk, q, qd, t[:-1]), _hermite_written_out(tk, q, qd, t[:-1])):
        np.testing.assert_array_equal(a, b)


def test_hermite_keeps_a_result_across_one_other_call(monkeypatch):
    """The margin trigger's samples survive the replay's call in between (HERMITE_KEPT = 2):
    the third call is not computed again; a third set of inputs pushes the oldest out."""
    rng = np.random.default_rng(SEED + 9)
    tk = np.linspace(0.0, 1.0, 5)
    q, qd = rng.normal(size=(5, 2)), rng.normal(size=(5, 2))
    computed = []
    real = simulate._hermite
    monkeypatch.setattr(simulate, "_hermite", lambda *a: computed.append(1) or real(*a))
    dense, stages = np.linspace(0.0, 1.0, 41), np.linspace(0.0, 1.0, 17)
    first = simulate.hermite(tk, q, qd, dense)
    simulate.hermite(tk, q, qd, stages)
    again = simulate.hermite(tk, q, qd, dense)
    assert len(computed) == 2 and simulate.HERMITE_KEPT == 2
    for a, b in zip(again, first):
        np.testing.assert_array_equal(a, b)
    simulate.hermite(tk, q, qd, stages[:-1])             # kept now: these and the stages
    simulate.hermite(tk, q, qd, dense)
    assert len(computed) == 4


def test_a_kept_basis_serves_other_knot_values_at_the_same_times(monkeypatch):
    """The basis (intervals and polynomials at the samples' fractions) is kept by the knot and
    sample times alone: other knot values at those times reuse it with the written-out numbers
    to the bit; other knot times or sample times get their own."""
    rng = np.random.default_rng(SEED + 10)
    tk = np.linspace(0.0, 2.0, 6)
    t = np.linspace(0.0, 2.0, 33)
    monkeypatch.setattr(simulate, "_LAST_BASES", [])
    for _ in range(3):                                     # new knot values, the same times
        q, qd = rng.normal(size=(6, 2)), rng.normal(size=(6, 2))
        for a, b in zip(simulate.hermite(tk, q, qd, t), _hermite_written_out(tk, q, qd, t)):
            np.testing.assert_array_equal(a, b)
    assert len(simulate._LAST_BASES) == 1
    for tk2, t2 in ((tk * 1.5, t * 1.5), (tk, t[:-1])):
        for a, b in zip(simulate.hermite(tk2, q, qd, t2), _hermite_written_out(tk2, q, qd, t2)):
            np.testing.assert_array_equal(a, b)
    assert len(simulate._LAST_BASES) == 3


# ---------------------------------------------------------------------------------------------
# (e) free-flying fuel
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["planar3", "spatial7"])
def test_free_flying_fuel_vs_fine_quadrature(robots, name):
    r = robots[name]
    rng = np.random.default_rng(SEED + 50)
    N, T = 6, 2.0
    t = np.linspace(0, T, N + 1)
    q = r.random_q(rng, margin=0.5) + np.cumsum(rng.uniform(-0.2, 0.2, (N + 1, r.n)), axis=0)
    qd = rng.uniform(-0.3, 0.3, (N + 1, r.n))
    base0 = r.random_base(rng)
    ff = simulate.free_flying(r, t, q, qd, base0)
    ff_fine = simulate.free_flying(r, t, q, qd, base0, samples_per_interval=256)
    nlin = 2 if r.planar else 3

    def fuel_gl(pieces):
        """Composite 5-point Gauss-Legendre on `pieces` sub-intervals of every knot interval (nodes are
        interior, so qdd is the interval's own); |w| has kinks, so convergence is checked below."""
        x, wq = np.polynomial.legendre.leggauss(5)
        lin = ang = 0.0
        for a, b in zip(t[:-1], t[1:]):
            edges = np.linspace(a, b, pieces + 1)
            lo, hi = edges[:-1, None], edges[1:, None]
            ts = (0.5 * (hi - lo) * x + 0.5 * (hi + lo)).ravel()
            wts = (0.5 * (hi - lo) * wq).ravel()
            qq, qqd, qqdd = simulate.hermite(t, q, qd, ts)
            W = np.abs(np.array([mo.jet_wrench(r, *z) for z in zip(qq, qqd, qqdd)]))
            lin += float(wts @ W[:, :nlin].sum(axis=1))
            ang += float(wts @ W[:, nlin:].sum(axis=1))
        return lin, ang

    lin, ang = fuel_gl(200)
    lin2, ang2 = fuel_gl(100)
    conv = abs(lin + ang - lin2 - ang2) / (lin + ang)
    rel = abs(ff.fuel - (lin + ang)) / (lin + ang)
    rel_fine = abs(ff_fine.fuel - (lin + ang)) / (lin + ang)
    print(f"\n(e) {name}: fuel {ff.fuel:.6g} (linear {ff.fuel_linear:.4g}, angular {ff.fuel_angular:.4g}) vs "
          f"fine quadrature {lin + ang:.6g}: rel {rel:.1e}; with 256 samples rel {rel_fine:.1e} "
          f"(reference quadrature converged to {conv:.1e})")
    assert conv < 0.1 * TOL_FUEL_FINE
    assert rel < TOL_FUEL
    assert rel_fine < TOL_FUEL_FINE
    assert abs(ff.fuel_linear - lin) / lin < TOL_FUEL and abs(ff.fuel_angular - ang) / ang < TOL_FUEL
    assert np.allclose(ff.ee, [r.ee_position(base0, qk) for qk in q], atol=1e-14)
