"""Geometric paths for the seeds and their timing.

* :class:`Polyline` — a polyline through waypoints (end-effector positions in W or joint
  angles), parametrised by arc length;
* :func:`smooth_polyline` — Chaikin corner cutting of an OMPL path;
* :func:`minimum_jerk` — the rest-to-rest time law ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5``.
"""
from __future__ import annotations

import numpy as np

__all__ = ["minimum_jerk", "Polyline", "smooth_polyline"]


def minimum_jerk(tau):
    """``(s, ds/dτ, d²s/dτ²)`` of ``s = 10τ³ - 15τ⁴ + 6τ⁵`` for τ in [0, 1] (floats for a
    scalar τ, arrays otherwise)."""
    tau = min(max(float(tau), 0.0), 1.0) if np.ndim(tau) == 0 else np.clip(tau, 0.0, 1.0)
    s = tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)
    ds = 30 * tau ** 2 * (1 - tau) ** 2
    dds = 60 * tau * (1 - tau) * (1 - 2 * tau)
    return s, ds, dds


class Polyline:
    """Arc-length parametrised polyline through waypoints ``P`` (shape (K, d)); repeated
    waypoints are dropped. ``length`` is its arc length (in the waypoints' unit)."""

    def __init__(self, P):
        P = np.asarray(P, dtype=float)
        keep = [0]
        for i in range(1, len(P)):
            if np.linalg.norm(P[i] - P[keep[-1]]) > 1e-12:
                keep.append(i)
        self.P = P[keep]
        seg = np.linalg.norm(np.diff(self.P, axis=0), axis=1) if len(self.P) > 1 else np.zeros(0)
        self.cum = np.concatenate([[0.0], np.cumsum(seg)])
        self.length = float(self.cum[-1])

    def at(self, l):
        """``(point (d,), unit tangent (d,))`` at arc length ``l`` (clipped to the ends)."""
        if self.length == 0:
            return self.P[0].copy(), np.zeros(self.P.shape[1])
        l = min(max(l, 0.0), self.length)
        k = min(int(np.searchsorted(self.cum, l, side="right") - 1), len(self.P) - 2)
        h = self.cum[k + 1] - self.cum[k]
        s = (l - self.cum[k]) / h
        return (1 - s) * self.P[k] + s * self.P[k + 1], (self.P[k + 1] - self.P[k]) / h

    def at_many(self, l) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`at` at many arc lengths ``l`` (shape (K,)) at once: points and unit tangents,
        each of shape (K, d)."""
        l = np.asarray(l, dtype=float)
        d = self.P.shape[1]
        if self.length == 0:
            return np.tile(self.P[0], (len(l), 1)), np.zeros((len(l), d))
        l = np.clip(l, 0.0, self.length)
        k = np.minimum(np.searchsorted(self.cum, l, side="right") - 1, len(self.P) - 2)
        h = self.cum[k + 1] - self.cum[k]
        s = ((l - self.cum[k]) / h)[:, None]
        return (1 - s) * self.P[k] + s * self.P[k + 1], (self.P[k + 1] - self.P[k]) / h[:, None]


def smooth_polyline(P, passes: int = 3):
    """Chaikin corner cutting (keeps the end points); returns shape (K', d)."""
    P = np.asarray(P, dtype=float)
    for _ in range(passes):
        if len(P) < 3:
            return P
        Q = [P[0]]
        for a, b in zip(P[:-1], P[1:]):
            Q.append(0.75 * a + 0.25 * b)
            Q.append(0.25 * a + 0.75 * b)
        Q.append(P[-1])
        P = np.array(Q)
    return P
