"""Joint paths of the baselines: arc-length parametrised paths and their Hermite form.

A :class:`GeometricPath` is a joint path ``q(s)`` with ``s`` its joint-space arc length;
:func:`hermite_path` builds one from cubic Hermite data on a uniform grid of a path
parameter sigma in [0, 1] (the EDM paths), inverting the arc length by Newton.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ffplan.planner.model.robot import Robot

__all__ = ["LIMIT_TOL_RAD", "GeometricPath", "check_limits", "hermite_point", "hermite_derivative",
           "hermite_path", "resample_hermite"]

LIMIT_TOL_RAD = 1e-7          # joint-limit tolerance of the checks [rad]


@dataclass
class GeometricPath:
    """A joint path parametrised by its joint-space arc length s ∈ [0, L] [rad].

    ``point(s)`` -> q (n,); ``tangent(s)`` -> unit dq/ds (n,).  ``samples`` are
    points along it for plotting. Shape (K, n).
    """

    kind: str
    length: float
    point: Callable[[float], np.ndarray]
    tangent: Callable[[float], np.ndarray]
    samples: np.ndarray
    info: dict = field(default_factory=dict)


def check_limits(robot: Robot, Q: np.ndarray) -> dict:
    """``joint_limits_ok`` and the smallest margin to a limit [rad] of joint samples Q (K, n)."""
    lo = float(np.min(Q - robot.lower))
    hi = float(np.min(robot.upper - Q))
    return {"joint_limits_ok": bool(min(lo, hi) >= -LIMIT_TOL_RAD), "joint_limit_margin_rad": min(lo, hi)}


def hermite_point(p0, p1, m0, m1, h, s):
    """Cubic Hermite segment of length ``h`` in sigma at ``s`` in [0, 1] (numpy or CasADi)."""
    s2, s3 = s * s, s * s * s
    return (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * h * m0 + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * h * m1


def hermite_derivative(p0, p1, m0, m1, h, s):
    """d/dsigma of the Hermite segment."""
    s2 = s * s
    return ((6 * s2 - 6 * s) * p0 + (3 * s2 - 4 * s + 1) * h * m0 + (-6 * s2 + 6 * s) * p1
            + (3 * s2 - 2 * s) * h * m1) / h


_GL_X, _GL_W = np.polynomial.legendre.leggauss(6)
_GL_X = 0.5 * (_GL_X + 1)
_GL_W = 0.5 * _GL_W


def hermite_path(kind: str, Q: np.ndarray, D: np.ndarray, info: dict | None = None) -> GeometricPath:
    """A :class:`GeometricPath` from cubic Hermite data on a uniform grid of σ ∈ [0, 1].

    Args:
        Q: points [rad]. Shape (K+1, n).
        D: derivatives dq/dσ at the points [rad]. Shape (K+1, n).

    The arc length s(σ) is integrated with 6-point Gauss-Legendre inside each
    segment; ``point(s)`` inverts it by Newton and ``tangent(s)`` is the unit
    Hermite derivative, so the two are consistent to round-off.
    """
    Q = np.asarray(Q, dtype=float)
    D = np.asarray(D, dtype=float)
    K = len(Q) - 1
    h = 1.0 / K

    def speed(i, tau):
        return np.linalg.norm(hermite_derivative(Q[i], Q[i + 1], D[i], D[i + 1], h, tau))

    def arc(i, tau):
        return h * tau * sum(w * speed(i, tau * x) for x, w in zip(_GL_X, _GL_W))

    seg = np.array([arc(i, 1.0) for i in range(K)])
    Sarc = np.concatenate([[0.0], np.cumsum(seg)])
    L = float(Sarc[-1])

    def locate(s):
        s = float(np.clip(s, 0.0, L))
        i = int(np.clip(np.searchsorted(Sarc, s, side="right") - 1, 0, K - 1))
        ds = seg[i]
        tau = 0.0 if ds <= 0 else (s - Sarc[i]) / ds
        for _ in range(20):
            g = speed(i, tau) * h
            if g <= 1e-300:
                break
            step = (s - Sarc[i] - arc(i, tau)) / g
            tau = float(np.clip(tau + step, 0.0, 1.0))
            if abs(step) < 1e-14:
                break
        return i, tau

    def point(s):
        i, tau = locate(s)
        return hermite_point(Q[i], Q[i + 1], D[i], D[i + 1], h, tau)

    def tangent(s):
        i, tau = locate(s)
        v = hermite_derivative(Q[i], Q[i + 1], D[i], D[i + 1], h, tau)
        nv = np.linalg.norm(v)
        if nv < 1e-300:
            v = Q[i + 1] - Q[i]
            nv = np.linalg.norm(v)
        return v / nv

    return GeometricPath(kind, L, point, tangent, Q.copy(), dict(info or {}))


def resample_hermite(Q, D, K):
    """Hermite data (uniform σ) resampled to K segments."""
    Ks = len(Q) - 1
    hs = 1.0 / Ks
    sig = np.linspace(0, 1, K + 1)
    Qn, Dn = np.empty((K + 1, Q.shape[1])), np.empty((K + 1, Q.shape[1]))
    for j, sg in enumerate(sig):
        i = min(int(sg * Ks), Ks - 1)
        tau = (sg - i * hs) / hs
        Qn[j] = hermite_point(Q[i], Q[i + 1], D[i], D[i + 1], hs, tau)
        Dn[j] = hermite_derivative(Q[i], Q[i + 1], D[i], D[i + 1], hs, tau)
    return Qn, Dn
