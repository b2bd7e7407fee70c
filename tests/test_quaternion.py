"""ffplan.planner.ocp.quaternion: quaternion exp / product against pinocchio, planar rotations."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin

from ffplan.planner.ocp.quaternion import attitude_rot, quat_conj, quat_exp, quat_mul, rot2

TOL_QUAT = 1e-14


def _dm(x):
    return np.asarray(x, dtype=float).squeeze()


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


def test_conjugate_inverts_and_rotations_match():
    rng = np.random.default_rng(7)
    a = rng.normal(size=4)
    a /= np.linalg.norm(a)
    assert np.allclose(_dm(quat_mul(ca.DM(a), quat_conj(ca.DM(a)))), [0, 0, 0, 1], atol=TOL_QUAT)
    R = np.asarray(attitude_rot(False, ca.DM(a)))
    assert np.allclose(R, pin.Quaternion(a).toRotationMatrix(), atol=1e-12)
    th = 0.7
    R2 = np.asarray(rot2(th))
    assert np.allclose(R2, [[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]], atol=1e-15)
    assert np.allclose(np.asarray(attitude_rot(True, th)), R2)
