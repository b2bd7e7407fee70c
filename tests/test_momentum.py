"""Ground truth for ffplan.planner.model.momentum on 100 seeded random configurations of every robot.

Every quantity is checked against something computed another way with pinocchio:

* Z (crba blocks) against Z from the centroidal momentum map, and the momentum of
  [Z qd; qd] (pin.computeCentroidalMomentum) against zero;
* J*, Z and the fixed-base Jacobian against finite differences of *motion*: the joints
  are moved by ±h along each axis and the base is integrated with
  simulate.free_floating (central differences + one Richardson step, error O(h^4));
* H*, c* against pin.aba with the base unactuated, and the base rows of aba against
  d/dt (Z qd) (finite differences of Z);
* the jet wrench against the time derivative of the system momentum B(q) qd (Newton-Euler
  for the whole system with the base held), and against pin.aba (it holds the base still);
* sigma_min(J*) (:func:`ffplan.planner.model.momentum.sigma_min`) against the singular values of the finite-difference J*;
* R(q) = |p_E - c| against the distance computed in W for random base poses.

Errors are relative to max(1, max |reference|) unless said otherwise ("scaled").
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from ffplan.planner.model import momentum as mo
from ffplan.planner.model import simulate
from conftest import ROBOT_NAMES

SEED = 20240601
N_CONFIGS = 100
TOL_Z = 1e-9          # Z crba vs centroidal (scaled)
TOL_MOMENTUM = 1e-9   # |h([Z qd; qd])| / |h([0; qd])|
TOL_FD = 1e-8         # finite-difference J*, Z, J_q (scaled); FD error ~ h^4 ~ 1e-12
TOL_ABA = 1e-9        # H*^-1 (tau - c*) vs aba joint rows (scaled)
TOL_ABA_BASE = 1e-7   # aba base rows vs Z qdd + dZ/dt qd (finite-difference dZ/dt) (scaled)
TOL_JET = 1e-7        # jet wrench vs d/dt (B qd) by finite differences (scaled)
TOL_JET_ABA = 1e-9    # aba with the jet wrench: base acceleration 0, joints qdd (scaled)
TOL_SIGMA = 1e-8      # sigma_min vs svd of the FD J*, relative to sigma_max
TOL_EXACT = 1e-12     # two evaluations of the same quantity [m, m/rad]
TOL_R = 1e-12         # R(q) in W vs momentum.ee_cm_distance [m]
H_FD = 1e-3           # finite-difference step [rad] (Richardson with h and h/2)
H_T = 1e-3            # finite-difference time step [s] for d/dt quantities

WORST: dict = {}


def _scaled(err, ref) -> float:
    return float(np.max(np.abs(err)) / max(1.0, float(np.max(np.abs(ref)))))


def _configs(robot, seed_offset=0):
    rng = np.random.default_rng(SEED + 1000 * ROBOT_NAMES.index(robot.name) + seed_offset)
    for _ in range(N_CONFIGS):
        q = robot.random_q(rng)
        qd = rng.uniform(-1, 1, robot.n) * robot.velocity_limit
        yield rng, q, qd


def _record(name, key, val):
    WORST.setdefault(name, {})
    WORST[name][key] = max(WORST[name].get(key, 0.0), val)


@pytest.fixture(scope="module", autouse=True)
def _print_worst():
    yield
    print("\nworst errors (test_momentum):")
    for name, d in sorted(WORST.items()):
        print(f"  {name:9s} " + "  ".join(f"{k} {v:.2e}" for k, v in sorted(d.items())))


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_z_crba_vs_centroidal_and_zero_momentum(robots, name):
    r = robots[name]
    worst_z = worst_h = 0.0
    for rng, q, qd in _configs(r):
        Z = mo.base_rate_map(r, q)
        Zc = mo.base_rate_map_centroidal(r, q)
        assert Z.shape == (r.nb, r.n)
        worst_z = max(worst_z, _scaled(Z - Zc, Z))
        z2 = mo.edm_matrix(r, q)
        assert np.array_equal(z2, Z[2:3] if r.planar else Z[3:6])
        # zero momentum of the free-floating velocity, at a random base pose, in W
        base = r.random_base(rng)
        h0 = mo.momentum(r, base, q, np.concatenate([Z @ qd, qd]))
        href = mo.momentum(r, base, q, np.concatenate([np.zeros(r.nb), qd]))
        worst_h = max(worst_h, float(np.linalg.norm(h0) / np.linalg.norm(href)))
    _record(name, "Z_centroidal", worst_z)
    _record(name, "momentum", worst_h)
    assert worst_z < TOL_Z
    assert worst_h < TOL_MOMENTUM


def _ff_end(r, base0, q0, e, h):
    """Free-floating motion along q0 + s e, s: 0 -> h (h may be < 0). Returns (base, ee pos, ee rot)."""
    sgn = np.sign(h)
    res = simulate.free_floating(r, [0.0, abs(h)], np.array([q0, q0 + h * e]),
                                 np.array([sgn * e, sgn * e]), base0, substeps=2)
    b, q1 = res.base[-1], q0 + h * e
    pin.framesForwardKinematics(r.model, r.data, r.qfull(b, q1))
    return b, res.ee[-1], r.data.oMf[r.ee_id].rotation.copy()


def _rot_rate(Rp, Rm, h):
    """World angular velocity from R(+h), R(-h): log3(R+ R-^T) / 2h."""
    return pin.log3(Rp @ Rm.T) / (2 * h)


def _fd_columns(r, base0, q0, i):
    """Richardson-extrapolated d/ds of (ee position, ee angular, base position, base angular) along e_i."""
    e = np.zeros(r.n)
    e[i] = 1.0
    est = []
    for h in (H_FD, H_FD / 2):
        bp, pp, Rp = _ff_end(r, base0, q0, e, h)
        bm, pm, Rm = _ff_end(r, base0, q0, e, -h)
        if r.planar:
            wee = np.array([pin.log3(Rp @ Rm.T)[2] / (2 * h)])
            wb = np.array([(bp[2] - bm[2]) / (2 * h)])
            vb = (bp[:2] - bm[:2]) / (2 * h)
        else:
            wee = _rot_rate(Rp, Rm, h)
            Rbp, Rbm = r.base_rotation(bp), r.base_rotation(bm)
            wb = _rot_rate(Rbp, Rbm, h)
            vb = (bp[:3] - bm[:3]) / (2 * h)
        est.append(np.concatenate([(pp - pm) / (2 * h), wee, vb, wb]))
    return (4 * est[1] - est[0]) / 3


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_jstar_z_sigma_vs_free_floating_finite_differences(robots, name):
    r = robots[name]
    ne = r.ee_dim
    na = 1 if r.planar else 3
    nl = 2 if r.planar else 3
    worst_j = worst_z = worst_s = worst_fixed = 0.0
    for rng, q, _ in _configs(r, seed_offset=1):
        base0 = r.random_base(rng)
        cols = np.array([_fd_columns(r, base0, q, i) for i in range(r.n)]).T   # (ne + na + nl + na, n)
        J_fd = cols[: ne + na]
        Js = mo.generalized_jacobian(r, q, base0, rows="full")
        worst_j = max(worst_j, _scaled(Js - J_fd, J_fd))
        # base twist in W from Z (local): v_W = R v_local, w_W = R w_local
        Z = mo.base_rate_map(r, q)
        Rb = r.base_rotation(base0)
        if r.planar:
            Zw = np.vstack([Rb[:2, :2] @ Z[:2], Z[2:3]])
        else:
            Zw = np.vstack([Rb @ Z[:3], Rb @ Z[3:6]])
        worst_z = max(worst_z, _scaled(Zw - cols[ne + na:], cols[ne + na:]))
        # sigma_min on the rows that define dynamic singularities
        rows = mo.singularity_rows(r)
        J_rows = J_fd[:ne] if rows == "position" else J_fd
        s_fd = np.linalg.svd(J_rows, compute_uv=False)
        worst_s = max(worst_s, abs(mo.sigma_min(r, q) - s_fd[-1]) / s_fd[0])
        # fixed-base Jacobian: kinematics only, base held at base0
        Jq = mo.fixed_base_jacobian(r, q)
        est = [np.array([(r.ee_position(base0, q + h * ei) - r.ee_position(base0, q - h * ei)) / (2 * h)
                         for ei in np.eye(r.n)]).T for h in (H_FD, H_FD / 2)]
        Jq_fd = (4 * est[1] - est[0]) / 3
        # fixed_base_jacobian is evaluated with the base at the origin: rotate into W
        worst_fixed = max(worst_fixed, _scaled(Rb[:ne, :ne] @ Jq - Jq_fd, Jq_fd) if r.planar else
                          _scaled(Rb @ Jq - Jq_fd, Jq_fd))
    _record(name, "Jstar_fd", worst_j)
    _record(name, "Z_fd", worst_z)
    _record(name, "sigma_min", worst_s)
    _record(name, "Jq_fd", worst_fixed)
    assert worst_j < TOL_FD
    assert worst_z < TOL_FD
    assert worst_s < TOL_SIGMA
    assert worst_fixed < TOL_FD


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_hstar_cstar_vs_aba(robots, name):
    r = robots[name]
    worst_j = worst_b = 0.0
    for rng, q, qd in _configs(r, seed_offset=2):
        tau = rng.uniform(-1, 1, r.n) * r.effort_limit
        base = r.random_base(rng)               # aba must not depend on the base pose
        Z = mo.base_rate_map(r, q)
        v = np.concatenate([Z @ qd, qd])
        a = pin.aba(r.model, r.data, r.qfull(base, q), v, np.concatenate([np.zeros(r.nb), tau]))
        H = mo.reduced_inertia(r, q)
        assert np.allclose(H, H.T, atol=1e-12 * np.abs(H).max())
        assert np.linalg.eigvalsh(H).min() > 0
        qdd = np.linalg.solve(H, tau - mo.reduced_bias(r, q, qd))
        worst_j = max(worst_j, _scaled(a[r.nb:] - qdd, qdd))
        # base rows: d/dt (Z(q) qd) = Z qdd + (dZ/dt) qd along the motion
        est = []
        for dt in (H_T, H_T / 2):
            dZ = (mo.base_rate_map(r, q + dt * qd) - mo.base_rate_map(r, q - dt * qd)) / (2 * dt)
            est.append(dZ @ qd)
        Zdot_qd = (4 * est[1] - est[0]) / 3
        ab = Z @ a[r.nb:] + Zdot_qd
        worst_b = max(worst_b, _scaled(a[: r.nb] - ab, ab))
    _record(name, "Hstar_cstar_aba", worst_j)
    _record(name, "aba_base_rows", worst_b)
    assert worst_j < TOL_ABA
    assert worst_b < TOL_ABA_BASE


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_jet_wrench(robots, name):
    r = robots[name]
    worst_fd = worst_aba = 0.0
    for rng, q, qd in _configs(r, seed_offset=3):
        qdd = rng.uniform(-1, 1, r.n) * 2.0
        w = mo.jet_wrench(r, q, qd, qdd)
        assert w.shape == (r.nb,)

        # Newton-Euler for the whole system, base held at the origin (an inertial frame):
        # the jets' wrench is the rate of the system momentum, base rows of M [0; qd] = B(q) qd.
        def mom(t):
            qt = q + qd * t + 0.5 * qdd * t * t
            return mo.blocks(r, qt)[1] @ (qd + qdd * t)

        est = [(mom(dt) - mom(-dt)) / (2 * dt) for dt in (H_T, H_T / 2)]
        w_fd = (4 * est[1] - est[0]) / 3
        worst_fd = max(worst_fd, _scaled(w - w_fd, w_fd))
        # the same wrench (and the joint torques of rnea) hold the base still in forward dynamics
        qf = r.qfull(r.identity_base(), q)
        z = np.zeros(r.nb)
        tau = pin.rnea(r.model, r.data, qf, np.concatenate([z, qd]), np.concatenate([z, qdd]))[r.nb:]
        a = pin.aba(r.model, r.data, qf, np.concatenate([z, qd]), np.concatenate([w, tau]))
        worst_aba = max(worst_aba, _scaled(a - np.concatenate([z, qdd]), qdd))
    _record(name, "jet_fd", worst_fd)
    _record(name, "jet_aba", worst_aba)
    assert worst_fd < TOL_JET
    assert worst_aba < TOL_JET_ABA


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_ee_cm_distance_independent_of_base(robots, name):
    r = robots[name]
    worst = 0.0
    values = []
    for rng, q, _ in _configs(r, seed_offset=4):
        R = mo.ee_cm_distance(r, q)
        values.append(R)
        for _ in range(3):
            base = r.random_base(rng)
            d = r.ee_position(base, q) - r.com(base, q)[: r.ee_dim]
            worst = max(worst, abs(float(np.linalg.norm(d)) - R))
    _record(name, "R(q)", worst)
    assert worst < TOL_R
    assert np.std(values) > 1e-2, "R(q) varies with q (the test is not vacuous)"


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_base_rate_map_is_the_mass_matrix_solve_and_task_jacobians(robots, name):
    """Z from crba's upper triangle equals -A^-1 B of the symmetrised M exactly; the task
    Jacobian is J* or the base-held J_q (turned with the base), and sigma_min is theirs."""
    r = robots[name]
    for rng, q, _ in _configs(r, seed_offset=7):
        A, B, _ = mo.blocks(r, q)
        assert np.array_equal(mo.base_rate_map(r, q), -np.linalg.solve(A, B))
        base = r.random_base(rng)
        assert np.array_equal(mo.task_jacobian(r, q, base), mo.generalized_jacobian(r, q, base))
        Jq = mo.task_jacobian(r, q, base, free_floating=False)
        Rb = r.base_rotation(base)[: r.ee_dim, : r.ee_dim]
        assert np.allclose(Jq, Rb @ mo.fixed_base_jacobian(r, q), atol=TOL_EXACT)
        rows = mo.singularity_rows(r)
        assert mo.sigma_min(r, q) == float(np.linalg.svd(mo.generalized_jacobian(r, q, rows=rows),
                                                          compute_uv=False)[-1])
        assert mo.sigma_min(r, q, free_floating=False) == float(np.linalg.svd(
            mo.fixed_base_jacobian(r, q, rows=rows), compute_uv=False)[-1])
        v = mo.ee_cm_vector(r, q)
        d = r.ee_local(q) - r.com(r.identity_base(), q)[: r.ee_dim]
        assert v.shape == (r.ee_dim,) and np.allclose(v, d, atol=TOL_EXACT)
