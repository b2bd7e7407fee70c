"""Attitude algebra on CasADi expressions (SX / MX / DM): quaternions (xyzw) and planar rotations.

The OCP's spatial base attitude is a unit quaternion ``[qx, qy, qz, qw]``; a planar one
an angle ``theta`` [rad].  These helpers are written so that their derivatives exist
everywhere the transcription evaluates them (no ``|omega|`` in the exponential map).
"""
from __future__ import annotations

import casadi as ca

from ffplan.planner.model.twin import quat_to_rot

__all__ = ["quat_mul", "quat_conj", "quat_exp", "rot2", "attitude_rot"]


def quat_mul(a, b):
    """Hamilton product ``a (x) b`` of quaternions xyzw. Shape (4,)."""
    av, aw = a[0:3], a[3]
    bv, bw = b[0:3], b[3]
    return ca.vertcat(aw * bv + bw * av + ca.cross(av, bv), aw * bw - ca.dot(av, bv))


def quat_conj(a):
    """Conjugate (the inverse of a unit quaternion) xyzw. Shape (4,)."""
    return ca.vertcat(-a[0], -a[1], -a[2], a[3])


def quat_exp(omega):
    """Unit quaternion of the rotation vector ``omega`` [rad] (exp map), smooth at 0. Shape (4,).

    Uses the series of ``sin(t/2)/t`` and ``cos(t/2)`` in ``x = t^2`` up to
    ``x^5`` (t = |omega|): the truncation error is below 1e-16 for t <= 0.5 rad,
    and the function has no ``|omega|`` (whose derivative is undefined at 0).
    """
    x = ca.dot(omega, omega)
    s = 0.5 + x * (-1 / 48 + x * (1 / 3840 + x * (-1 / 645120 + x * (1 / 185794560
                                                                     - x / 81749606400))))
    c = 1 + x * (-1 / 8 + x * (1 / 384 + x * (-1 / 46080 + x * (1 / 10321920
                                                                - x / 3715891200))))
    return ca.vertcat(s * omega, c)


def rot2(theta):
    """Planar rotation matrix of the angle ``theta`` [rad]. Shape (2, 2)."""
    c, s = ca.cos(theta), ca.sin(theta)
    return ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))


def attitude_rot(planar: bool, att):
    """Rotation matrix of an attitude state: (2, 2) of ``theta`` (planar) or (3, 3) of a
    quaternion xyzw (spatial)."""
    return rot2(att) if planar else quat_to_rot(att)
