"""ffplan.planner.ocp.structure: the symbolic building blocks against pinocchio, the structure and parameters."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from ffplan.planner.model import momentum as mo
from ffplan.planner.ocp.structure import (
    WEIGHT_KEYS,
    OCPStructure,
    build_ocp,
    gauss_legendre,
    get_blocks,
    param_layout,
    quat_exp,
    quat_mul,
)
from ffplan.planner.problem.problem import load_problem
from ffplan.planner.model.robot import get_robot

TOL_TWIN = 1e-9            # symbolic blocks vs pinocchio (both double precision)
TOL_QUAT = 1e-14
ROBOTS = ["planar2", "planar3", "spatial6", "spatial7"]


def _dm(x):
    return np.asarray(x, dtype=float).squeeze()


@pytest.mark.parametrize("name", ROBOTS)
def test_base_rate_and_momentum_match_pinocchio(name):
    robot = get_robot(name)
    b = get_blocks(robot)
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = robot.random_q(rng)
        qd = rng.normal(size=robot.n)
        om = np.atleast_1d(_dm(b.omega(q, qd)))
        assert np.allclose(om, mo.edm_matrix(robot, q) @ qd, atol=TOL_TWIN, rtol=0)
        assert np.allclose(_dm(b.z2(q)), mo.edm_matrix(robot, q).squeeze(), atol=TOL_TWIN)
        vb = mo.base_rate_map(robot, q) @ qd
        assert np.allclose(_dm(b.base_twist(q, qd)), vb, atol=TOL_TWIN)
        # zero generalised momentum at the right base twist, not at another
        assert np.abs(_dm(b.momentum_b(q, vb, qd))).max() < 1e-9
        assert np.abs(_dm(b.momentum_b(q, vb + 0.1, qd))).max() > 1e-3


@pytest.mark.parametrize("name", ROBOTS)
def test_vm_form_of_jstar_matches_pinocchio(name):
    robot = get_robot(name)
    b = get_blocks(robot)
    rng = np.random.default_rng(2)
    for _ in range(5):
        q = robot.random_q(rng)
        J = np.atleast_2d(_dm(b.jstar(q)))
        ref = mo.generalized_jacobian(robot, q, rows=b.rows)
        assert np.allclose(J, ref, atol=TOL_TWIN), np.abs(J - ref).max()
        Jf = np.atleast_2d(_dm(b.jstar_full(q)))
        assert np.allclose(Jf, mo.generalized_jacobian(robot, q, rows="full"), atol=TOL_TWIN)
        r = _dm(b.r_local(q))
        Rq = mo.ee_cm_distance(robot, q)
        assert abs(np.linalg.norm(r) - Rq) < TOL_TWIN


@pytest.mark.parametrize("name", ["planar3", "spatial7"])
def test_sigma_constraint_sign(name):
    """planar (2 rows): both values >= 0 exactly when sigma_min >= eps; spatial: det sign."""
    robot = get_robot(name)
    b = get_blocks(robot)
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = robot.random_q(rng)
        s = np.linalg.svd(mo.generalized_jacobian(robot, q, rows=b.rows), compute_uv=False)
        for eps, inside in ((0.9 * s[-1], True), (1.1 * s[-1], False)):
            v = np.atleast_1d(_dm(b.sigma_con(q, eps)))
            if robot.planar:
                assert bool(np.all(v >= 0)) == inside
            elif inside:
                assert v[0] > 0
            elif len(s) > 1 and 1.1 * s[-1] < s[-2]:
                assert v[0] < 0          # exactly one eigenvalue below eps^2


@pytest.mark.parametrize("name", ["planar3", "spatial6"])
def test_torques_and_wrench_match_pinocchio(name):
    robot = get_robot(name)
    b = get_blocks(robot)
    rng = np.random.default_rng(4)
    model, data = robot.model, robot.data
    for _ in range(4):
        q = robot.random_q(rng)
        qd, qdd = rng.normal(size=robot.n), rng.normal(size=robot.n)
        tau = mo.reduced_inertia(robot, q) @ qdd + mo.reduced_bias(robot, q, qd)
        assert np.allclose(_dm(b.torque_ff(q, qd, qdd)), tau, atol=1e-8)
        # the free-floating torque is what pin.aba turns into these accelerations, base free
        qf = robot.qfull(robot.identity_base(), q)
        v = np.concatenate([mo.base_rate_map(robot, q) @ qd, qd])
        a = pin.aba(model, data, qf, v, np.concatenate([np.zeros(robot.nb), tau]))
        assert np.allclose(a[robot.nb:], qdd, atol=1e-7)
        z = np.zeros(robot.nb)
        full = pin.rnea(model, data, qf, np.concatenate([z, qd]), np.concatenate([z, qdd]))
        assert np.allclose(_dm(b.torque_fixed(q, qd, qdd)), full[robot.nb:], atol=TOL_TWIN)
        assert np.allclose(_dm(b.wrench(q, qd, qdd)), mo.jet_wrench(robot, q, qd, qdd), atol=TOL_TWIN)


@pytest.mark.parametrize("name", ["planar3", "spatial7"])
def test_link_points_are_on_the_arm(name):
    robot = get_robot(name)
    b = get_blocks(robot)
    q = robot.random_q(np.random.default_rng(5))
    P = np.asarray(b.points_local(q))
    qf = robot.qfull(robot.identity_base(), q)
    pin.framesForwardKinematics(robot.model, robot.data, qf)
    ee = robot.data.oMf[robot.ee_id].translation
    joints = [robot.data.oMi[j].translation for j in range(2, robot.model.njoints)]
    for pt in joints + [ee]:
        assert np.min(np.linalg.norm(P.T - pt, axis=1)) < TOL_TWIN
    assert P.shape[1] == b.n_points >= len(joints) + 1
    # the twin's public joint origins / placements at a random base pose, against pinocchio
    rng = np.random.default_rng(6)
    base = robot.random_base(rng)
    pin.forwardKinematics(robot.model, robot.data, robot.qfull(base, q))
    O = np.asarray(b.twin.joint_origins(base, q))
    ref = np.array([robot.data.oMi[j].translation for j in range(2, robot.model.njoints)]).T
    assert O.shape == (3, robot.n) and np.abs(O - ref).max() < TOL_TWIN
    R, p = b.twin.joint_placements(base, q)[robot.model.njoints - 1]
    assert np.abs(np.asarray(R) - robot.data.oMi[robot.model.njoints - 1].rotation).max() < TOL_TWIN
    assert np.abs(np.asarray(p).ravel() - ref[:, -1]).max() < TOL_TWIN


def test_quaternion_exp_and_product():
    rng = np.random.default_rng(6)
    for _ in range(20):
        w = rng.normal(size=3) * rng.uniform(0, 0.5)
        th = np.linalg.norm(w)
        ref = np.r_[np.sin(th / 2) * w / th, np.cos(th / 2)]
        assert np.allclose(_dm(quat_exp(ca.DM(w))), ref, atol=TOL_QUAT)
    assert np.allclose(_dm(quat_exp(ca.DM.zeros(3))), [0, 0, 0, 1])
    # derivative at zero is finite (no |omega| in the expression)
    x = ca.SX.sym("x", 3)
    J = ca.Function("J", [x], [ca.jacobian(quat_exp(x), x)])(ca.DM.zeros(3))
    assert np.all(np.isfinite(np.asarray(J)))
    # product against pinocchio's quaternion composition (xyzw)
    a, c = rng.normal(size=4), rng.normal(size=4)
    a, c = a / np.linalg.norm(a), c / np.linalg.norm(c)
    ref = (pin.Quaternion(a) * pin.Quaternion(c)).coeffs()
    assert np.allclose(_dm(quat_mul(ca.DM(a), ca.DM(c))), ref, atol=TOL_QUAT)


def test_gauss_legendre_is_exact_to_degree_2m_minus_1():
    for m in (1, 2, 3, 4):
        x, w = gauss_legendre(m)
        assert abs(w.sum() - 1) < 1e-15
        for deg in range(2 * m):
            assert abs(np.dot(w, x ** deg) - 1 / (deg + 1)) < 1e-14
        assert abs(np.dot(w, x ** (2 * m)) - 1 / (2 * m + 1)) > 1e-6


def test_structure_from_problems():
    s = build_ocp(load_problem("planar3-reach")).structure
    assert s.free_floating and s.attitude_goal and s.att_dim == 1 and not s.fuel and not s.torque
    assert s.sigma == (load_problem("planar3-reach").solver.sigma_margin > 0)
    e = build_ocp(load_problem("planar3-edm")).structure
    assert not e.free_floating and e.fuel and e.att_dim == 0
    t = build_ocp(load_problem("planar3-time")).structure
    assert t.free_time and t.torque
    o = build_ocp(load_problem("planar3-obstacle")).structure
    assert o.obstacles == ("sphere",)
    sp = build_ocp(load_problem("spatial7-reach")).structure
    assert sp.att_dim == 4 and sp.attitude_goal and sp.substeps >= 1
    # lazy margin: the api asks for the structure without the constraint first
    assert build_ocp(load_problem("planar3-reach"), sigma=False).structure.sigma is False


def test_same_shape_same_structure_other_numbers():
    a = build_ocp(load_problem("planar3-reach"))
    b = build_ocp(load_problem("planar3-reach", {"goal": {"ee_position": [0.40, 0.30]},
                                                 "horizon": {"duration": 2.5}}))
    assert a.structure == b.structure and hash(a.structure) == hash(b.structure)
    assert isinstance(a.structure, OCPStructure)
    assert not np.allclose(a.p, b.p)
    lay = a.layout
    assert np.allclose(b.p[lay["goal"]], [0.40, 0.30]) and b.p[lay["T"]][0] == 2.5
    c = build_ocp(load_problem("planar3-reach", {"horizon": {"intervals": 12}}))
    assert c.structure != a.structure


def test_parameter_layout_and_weights():
    pr = load_problem("planar3-time")
    o = build_ocp(pr)
    lay = param_layout(o.structure)
    assert lay["_size"].stop == len(o.p)
    w = o.p[lay["w"]]
    assert len(w) == len(WEIGHT_KEYS)
    assert w[WEIGHT_KEYS.index("time")] == 1.0
    assert w[WEIGHT_KEYS.index("effort")] == pr.objective.weights["effort"]
    assert np.allclose(o.p[lay["c0"]], pr.start_com())
    assert o.T_bounds[0] > 0 and o.T_bounds[1] == pr.horizon.max_duration
