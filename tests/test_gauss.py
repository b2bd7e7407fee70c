"""ffplan.planner.ocp.gauss: exactness of the joints, accuracy of the attitude quadrature /
Magnus steps against pinocchio, fuel quadrature, the NLP's residuals at consistent points."""
from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from ffplan.planner.model import simulate
from ffplan.planner.model.robot import attitude_distance
from ffplan.planner.ocp import gauss
from ffplan.planner.ocp.blocks import get_blocks
from ffplan.planner.ocp.structure import build_ocp
from ffplan.planner.planning.guess import guess_from_trajectory
from ffplan.planner.planning.trajectory import fuel_claim, trajectory
from ffplan.planner.problem.loading import load_problem

TOL_EXACT = 1e-12          # double integrator vs cubic Hermite [rad]
TOL_PLANAR_ATT = 1e-8      # planar3, N = 20, 3 Gauss nodes vs fine RK4 [rad]
TOL_SPATIAL_ATT = 1e-6     # spatial7, default Magnus steps vs fine RK4 [rad]
FUEL_REL = 0.02            # Gauss fuel vs Simpson fuel (the replay's tolerance)
REF_SUBSTEPS = 100         # RK4 steps per interval of the reference integration


def _trajectory(robot, q0, T, N, rng, amp=0.8):
    """An exact double-integrator trajectory, rest to rest, smooth accelerations."""
    h = T / N
    tk = np.linspace(0, T, N + 1)
    w = rng.uniform(0.5, 1.5, size=robot.n)
    ph = rng.uniform(0, np.pi, size=robot.n)
    tm = tk[:-1] + h / 2
    u = amp * np.sin(2 * np.pi * np.outer(tm / T, w) + ph)
    u -= u.mean(axis=0)                         # sum u = 0: qd_N = 0
    q, qd = [np.asarray(q0, float)], [np.zeros(robot.n)]
    for k in range(N):
        q.append(q[-1] + h * qd[-1] + 0.5 * h * h * u[k])
        qd.append(qd[-1] + h * u[k])
    return tk, np.array(q), np.array(qd), u


def _attitudes(tr, q, qd, u, h, att0):
    att = [np.atleast_1d(np.asarray(att0, float))]
    for k in range(len(u)):
        att.append(np.asarray(tr.step_att(q[k], qd[k], u[k], h, att[-1])).ravel())
    return np.array(att)


def _table(rows):
    for r in rows:
        print("  " + "  ".join(f"{x}" for x in r))


def test_gauss_legendre_is_exact_to_degree_2m_minus_1():
    for m in (1, 2, 3, 4):
        x, w = gauss.gauss_legendre(m)
        assert abs(w.sum() - 1) < 1e-15
        for deg in range(2 * m):
            assert abs(np.dot(w, x ** deg) - 1 / (deg + 1)) < 1e-14
        assert abs(np.dot(w, x ** (2 * m)) - 1 / (2 * m + 1)) > 1e-6


def test_double_integrator_is_the_cubic_hermite():
    robot = load_problem("planar3-reach").robot_model()
    rng = np.random.default_rng(0)
    tk, q, qd, u = _trajectory(robot, robot.random_q(rng), 2.0, 20, rng)
    h = tk[1] - tk[0]
    for k in (0, 7, 19):
        for s in (0.1, 0.5, 0.9):
            tau = s * h
            qq, vv, aa = simulate.hermite(tk, q, qd, tk[k] + tau)
            assert np.allclose(qq, q[k] + qd[k] * tau + 0.5 * u[k] * tau ** 2, atol=TOL_EXACT)
            assert np.allclose(vv, qd[k] + u[k] * tau, atol=TOL_EXACT)
            assert np.allclose(aa, u[k], atol=1e-9)


def test_planar_attitude_quadrature_vs_pinocchio():
    pr = load_problem("planar3-reach")
    robot = pr.robot_model()
    q0 = np.asarray(pr.start.q)
    rows, err = [("N", "nodes", "max attitude error [rad]")], {}
    for N in (10, 20, 40):
        tk, q, qd, u = _trajectory(robot, q0, 2.0, N, np.random.default_rng(1))
        ref = simulate.free_floating(robot, tk, q, qd, pr.start.base, substeps=REF_SUBSTEPS)
        for nodes in (2, 3):
            ocp = build_ocp(pr, nodes=nodes, sigma=False)
            s = dataclasses.replace(ocp.structure, N=N)
            tr_step = gauss.step_functions(s, get_blocks(robot))[0]
            att = [np.array([pr.start.base[2]])]
            for k in range(N):
                att.append(np.asarray(tr_step(q[k], qd[k], u[k], tk[1], att[-1])).ravel())
            e = float(np.max(np.abs(np.array(att)[:, 0] - ref.base[:, 2])))
            err[(N, nodes)] = e
            rows.append((N, nodes, f"{e:.2e}"))
    print("\nplanar3 attitude: Gauss-Legendre quadrature vs pinocchio RK4")
    _table(rows)
    assert err[(20, 3)] <= TOL_PLANAR_ATT
    assert err[(40, 3)] < err[(10, 3)]
    assert err[(20, 2)] > err[(20, 3)]              # more nodes, more accurate


def test_spatial_magnus_vs_pinocchio():
    pr = load_problem("spatial7-reach")
    robot = pr.robot_model()
    q0 = np.asarray(pr.start.q)
    base0 = np.asarray(pr.start.base)
    ocp = build_ocp(pr, sigma=False)
    N0, sub0 = ocp.structure.N, ocp.structure.substeps
    rows, err = [("N", "substeps", "max attitude error [rad]")], {}
    for N, sub in ((N0 // 2, sub0), (N0, sub0), (N0, 2 * sub0)):
        tk, q, qd, u = _trajectory(robot, q0, pr.horizon.duration, N, np.random.default_rng(2), 0.4)
        ref = simulate.free_floating(robot, tk, q, qd, base0, substeps=REF_SUBSTEPS // 2)
        s = dataclasses.replace(ocp.structure, N=N, substeps=sub)
        step = gauss.step_functions(s, get_blocks(robot))[0]
        att = [base0[3:7]]
        for k in range(N):
            att.append(np.asarray(step(q[k], qd[k], u[k], tk[1], att[-1])).ravel())
        e = max(attitude_distance(robot, np.r_[0, 0, 0, a], b) for a, b in zip(att, ref.base))
        nq = max(abs(np.linalg.norm(a) - 1) for a in att)
        err[(N, sub)] = e
        rows.append((N, sub, f"{e:.2e}", f"|quat| - 1 <= {nq:.1e}"))
    print("\nspatial7 attitude: 4th-order Gauss Magnus vs pinocchio RK4")
    _table(rows)
    assert err[(N0, sub0)] <= TOL_SPATIAL_ATT
    # 4th order: halving the step divides the error by ~16 (at least 8 here)
    assert err[(N0 // 2, sub0)] / err[(N0, sub0)] >= 8 or err[(N0, sub0)] < 1e-10


def test_fuel_quadrature_vs_simpson():
    pr = load_problem("planar3-edm")
    robot = pr.robot_model()
    ocp = build_ocp(pr, sigma=False)
    tr = gauss.transcribe(ocp.structure, get_blocks(robot))
    rng = np.random.default_rng(3)
    tk, q, qd, u = _trajectory(robot, pr.start.q, pr.horizon.duration, ocp.structure.N, rng)
    sol = {"q": q, "qd": qd, "u": u}
    claim = fuel_claim(ocp, tr, sol, pr.horizon.duration)
    ref = simulate.free_flying(robot, tk, q, qd, pr.start.base, samples_per_interval=64)
    rel = abs(claim["fuel"] - ref.fuel) / ref.fuel
    print(f"\nplanar3-edm fuel on a random trajectory: Gauss {claim['fuel']:.6f}, Simpson "
          f"{ref.fuel:.6f} (rel {rel:.1e}); linear {claim['fuel_linear']:.4f} / {ref.fuel_linear:.4f}")
    assert rel <= FUEL_REL


@pytest.mark.parametrize("name", ["planar3-reach", "spatial7-reach", "planar3-edm"])
def test_nlp_residuals_vanish_at_a_consistent_point(name):
    """At an exact double-integrator trajectory with the transcription's own attitude, every
    equality except the goals is zero, and the ee-goal residual is pinocchio's ee - goal."""
    pr = load_problem(name)
    robot = pr.robot_model()
    ocp = build_ocp(pr, sigma=False, body=False)     # the dynamics' rows (body rows: test_body_rows)
    s = ocp.structure
    tr = gauss.transcribe(s, get_blocks(robot))
    rng = np.random.default_rng(4)
    tk, q, qd, u = _trajectory(robot, pr.start.q, pr.horizon.duration, s.N, rng, 0.3)
    guess = guess_from_trajectory(ocp, tr, tk, q, qd)
    assert np.allclose(guess["u"], u, atol=1e-9)
    x = tr.pack(guess)
    G = np.asarray(ca.Function("g", [tr.x, tr.p], [tr.g])(x, ocp.p)).ravel()
    for grp in ("dyn_q", "dyn_qd", "attitude", "fuel"):
        if grp in tr.gidx:
            v = G[tr.gidx[grp]]
            if grp == "fuel":
                assert v.min() >= -1e-9              # slacks = |w|
            else:
                assert np.abs(v).max() < 1e-9, (grp, np.abs(v).max())
    sol = tr.unpack(x)
    _, _, _, base, ee = trajectory(ocp, sol, pr.horizon.duration)
    assert np.allclose(G[tr.gidx["goal_ee"]], ee[-1] - pr.goal.ee_position, atol=1e-9)
    # the base the CM relation gives is what pinocchio's free-floating replay gives
    if s.free_floating:
        ref = simulate.free_floating(robot, tk, q, qd, pr.start.base, substeps=40)
        nl = 2 if robot.planar else 3
        assert np.abs(ref.base[:, :nl] - base[:, :nl]).max() < 1e-6
