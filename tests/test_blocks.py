"""ffplan.planner.ocp.blocks: the symbolic building blocks against pinocchio, and their cache."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from ffplan.planner.model import momentum as mo
from ffplan.planner.model.body import body_segment_ends, body_segments
from ffplan.planner.model.robot import get_robot, load_robot
from ffplan.planner.ocp.blocks import DEFAULT_BLOCKS_CACHE, Blocks, BlocksCache, get_blocks

TOL_TWIN = 1e-9            # symbolic blocks vs pinocchio (both double precision)
FD_STEP = 1e-6             # central-difference step in the joints [rad]
TOL_FD_JAC = 1e-8          # body_end_derivs' Jacobian vs central differences [m/rad]
TOL_FD_HESS = 1e-6         # its Hessian vs central differences of the Jacobian (relative)
TOL_OMEGA_AD = 1e-10       # omega_derivs vs CasADi's AD of the twin's z2(q) qd (relative to max |.|)
TOL_FD_OMEGA = 1e-7        # omega_derivs' W vs central differences of pinocchio's z2 qd (relative)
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


@pytest.mark.parametrize("name", ["spatial6", "spatial7"])
def test_omega_derivs_match_ad_of_the_twins_z2_and_finite_differences(name):
    """``omega_derivs`` (the implicit-function form, spatial robots): ``W`` and the Hessian of
    ``lam . omega`` in ``(q, qd)`` against CasADi's AD of the twin's centroidal map
    ``z2(q) qd`` (a linear solve, not the blocks' adjugate), ``W`` against central differences
    of pinocchio's ``z2 qd`` and ``H`` against central differences of ``lam . W``."""
    robot = get_robot(name)
    b, tw, n = get_blocks(robot), get_blocks(robot).twin, robot.n
    q, qd, lam = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("lam", 3)
    y, om = ca.vertcat(q, qd), tw.z2(q) @ qd
    ref = ca.Function("ref", [q, qd, lam], [ca.jacobian(om, y), ca.hessian(ca.dot(lam, om), y)[0]])
    rng = np.random.default_rng(13)
    for _ in range(4):
        qv, qdv, lv = robot.random_q(rng), rng.normal(size=n), rng.normal(size=3)
        W, H = (np.asarray(ca.DM(x).full()) for x in b.omega_derivs(qv, qdv, lv))
        Wr, Hr = (np.asarray(ca.DM(x).full()) for x in ref(qv, qdv, lv))
        assert np.abs(Hr).max() > 0 and np.abs(W - Wr).max() <= TOL_OMEGA_AD * np.abs(Wr).max()
        assert np.abs(H - Hr).max() <= TOL_OMEGA_AD * np.abs(Hr).max(), np.abs(H - Hr).max()
        I = np.eye(2 * n) * FD_STEP
        yv = np.concatenate([qv, qdv])

        def om_pin(yy):
            return mo.edm_matrix(robot, yy[:n]) @ yy[n:]

        Wfd = np.stack([(om_pin(yv + d) - om_pin(yv - d)) / (2 * FD_STEP) for d in I], axis=1)
        assert np.abs(W - Wfd).max() <= TOL_FD_OMEGA * np.abs(W).max()
        Hfd = np.stack([(lv @ np.asarray(b.omega_derivs((yv + d)[:n], (yv + d)[n:], lv)[0])
                         - lv @ np.asarray(b.omega_derivs((yv - d)[:n], (yv - d)[n:], lv)[0]))
                        / (2 * FD_STEP) for d in I])
        assert np.abs(H - Hfd).max() <= TOL_FD_HESS * np.abs(H).max()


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
    """All values >= 0 exactly when sigma_min >= eps (planar: det and trace; spatial: the
    leading principal minors), also with two singular values below eps, where det S alone is
    positive again."""
    robot = get_robot(name)
    b = get_blocks(robot)
    rng = np.random.default_rng(3)
    two_below = 0
    for _ in range(10):
        q = robot.random_q(rng)
        s = np.linalg.svd(mo.generalized_jacobian(robot, q, rows=b.rows), compute_uv=False)
        cases = [(0.9 * s[-1], True), (1.1 * s[-1], False)]
        if len(s) > 2 and 1.1 * s[-2] < s[-3]:
            cases.append((1.1 * s[-2], False))      # two eigenvalues of J J^T below eps^2
        for eps, inside in cases:
            v = np.atleast_1d(_dm(b.sigma_con(q, eps)))
            assert bool(np.all(v >= 0)) == inside, (q, eps, s[-3:], v)
            if len(s) > 2 and eps == 1.1 * s[-2] and v[-1] > 0:
                two_below += 1                       # det S > 0 there: the old single row passed
    if not robot.planar:
        assert two_below > 0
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


def _fresh_planar2():
    """Another robot object of the shipped planar2 (not the get_robot cache's)."""
    from_cat = get_robot("planar2")
    return load_robot(from_cat.urdf_path, from_cat.root, from_cat.ee_frame, name="planar2")


@pytest.mark.parametrize("name", ["planar3", "spatial7"])
def test_body_ends_are_the_numpy_models_segment_ends(name):
    """``body_ends`` (the twin) against the numpy forward kinematics of the same segments in the
    box's axes (:func:`ffplan.planner.model.body.body_segment_ends`) at seeded joint angles: a
    wrong segment order, end or frame fails."""
    robot = get_robot(name)
    b = get_blocks(robot)
    rng = np.random.default_rng(11)
    Q = np.array([robot.random_q(rng) for _ in range(20)])
    E = body_segment_ends(robot, Q)                                              # (K, S, 2, 3)
    assert E.shape[1] == len(body_segments(robot)) > 0
    for q, e in zip(Q, E):
        assert np.abs(_dm(b.body_ends(q)) - e.ravel()).max() < TOL_TWIN


@pytest.mark.parametrize("name", ["planar3", "spatial7"])
def test_body_end_derivs_are_finite_differences_of_the_numpy_ends(name):
    """``body_end_derivs``: its Jacobian against central differences of the numpy ends
    (:func:`~ffplan.planner.model.body.body_segment_ends`), its Hessian of ``lam . ends``
    against central differences of that Jacobian."""
    robot = get_robot(name)
    b = get_blocks(robot)
    rng = np.random.default_rng(12)
    for _ in range(3):
        q = robot.random_q(rng)
        lam = rng.normal(size=6 * len(body_segments(robot)))
        W, H = (np.asarray(x) for x in b.body_end_derivs(q, lam))
        I = np.eye(robot.n) * FD_STEP
        Wfd = np.stack([(body_segment_ends(robot, q + d) - body_segment_ends(robot, q - d)).ravel() / (2 * FD_STEP)
                        for d in I], axis=1)
        assert np.abs(W - Wfd).max() <= TOL_FD_JAC
        Hfd = np.stack([(lam @ np.asarray(b.body_end_derivs(q + d, lam)[0])
                         - lam @ np.asarray(b.body_end_derivs(q - d, lam)[0])) / (2 * FD_STEP) for d in I])
        assert np.abs(H).max() > 0 and np.abs(H - Hfd).max() <= TOL_FD_HESS * np.abs(H).max()


def test_cache_is_by_robot_object_and_bounded():
    cache = BlocksCache(maxsize=2)
    a, b, c = get_robot("planar2"), _fresh_planar2(), _fresh_planar2()
    ba = cache.get(a)
    assert isinstance(ba, Blocks) and cache.get(a) is ba and len(cache) == 1
    bb = cache.get(b)
    assert bb is not ba and bb.robot is b            # same name, another object: its own
    cache.get(c)                                     # a is the least recently used: evicted
    assert len(cache) == 2 and cache.get(b) is bb and cache.get(a) is not ba
    cache.clear()
    assert len(cache) == 0


def test_default_cache_serves_get_blocks():
    r = get_robot("planar2")
    assert get_blocks(r) is DEFAULT_BLOCKS_CACHE.get(r)
    own = BlocksCache()
    assert get_blocks(r, own) is not get_blocks(r) and get_blocks(r, own) is own.get(r)
