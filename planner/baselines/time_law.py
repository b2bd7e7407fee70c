"""The paper's half-sine time law for the baseline paths (Sec. V, Fig. 7).

Speed along the path's joint-space arc length ``ds/dt = (pi L / 2T) sin(pi t / T)``, zero at
both ends (the paper uses T = 2 s).  :func:`half_sine` samples knots ``(t, q, qd)`` with ``qd``
equal to the path tangent times the path speed at every knot, so the cubic Hermite
interpolant a :class:`~ffplan.planner.results.plan.Plan` replays is faithful (use many
knots; :func:`knot_fidelity` measures it).
"""
from __future__ import annotations

import numpy as np

from ffplan.planner.baselines.geometric_path import GeometricPath, hermite_path
from ffplan.planner.baselines.task import PAPER_T
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model.robot import Robot
from ffplan.planner.model.simulate import hermite

__all__ = ["DEFAULT_KNOTS", "half_sine", "half_sine_rate_ratio", "knot_fidelity"]

DEFAULT_KNOTS = 100           # N intervals (N + 1 knots)


def half_sine(path: GeometricPath, T: float = PAPER_T, N: int = DEFAULT_KNOTS):
    """Time a path with the paper's half-sine speed profile.

    s(t) = L (1 - cos(π t / T)) / 2, ṡ(t) = (π L / 2T) sin(π t / T): speed zero
    at both ends, peak π L / (2T) at T/2.

    Returns:
        ``(t, q, qd)``: knot times [s] shape (N+1,), joint angles [rad] and
        rates [rad/s] shape (N+1, n), with ``qd = tangent(s) ṡ`` at every knot.
    """
    if not (isinstance(N, (int, np.integer)) and N >= 2):
        raise InvalidRequestError("number of knot intervals must be an integer >= 2", field="knots",
                                  value=N, allowed=">= 2")
    t = np.linspace(0.0, T, N + 1)
    s = path.length * (1 - np.cos(np.pi * t / T)) / 2
    sd = path.length * np.pi / (2 * T) * np.sin(np.pi * t / T)
    sd[0] = sd[-1] = 0.0
    q = np.array([path.point(si) for si in s])
    qd = np.array([path.tangent(si) * sdi for si, sdi in zip(s, sd)])
    return t, q, qd


def knot_fidelity(robot: Robot, path: GeometricPath, t, q, qd, T: float) -> float:
    """Largest end-effector distance [m] between the plan's Hermite interpolant and the timed path.

    Checked at the midpoints of the knot intervals.
    """
    tm = 0.5 * (t[:-1] + t[1:])
    qh, _, _ = hermite(t, q, qd, tm)
    s = path.length * (1 - np.cos(np.pi * tm / T)) / 2
    return float(max(np.linalg.norm(robot.ee_local(qh[i]) - robot.ee_local(path.point(si)))
                     for i, si in enumerate(s)))


def half_sine_rate_ratio(robot: Robot, Q: np.ndarray, D: np.ndarray, T: float) -> float:
    """Estimated max |qd_j| / limit_j of the Hermite path (Q, D) (:func:`hermite_path` data)
    timed by :func:`half_sine` over T [-]."""
    L = hermite_path("tmp", Q, D).length
    tang = np.abs(D) / np.maximum(np.linalg.norm(D, axis=1, keepdims=True), 1e-300)
    vl = np.where(robot.velocity_limit > 0, robot.velocity_limit, np.inf)
    return float(np.max(np.pi * L / (2 * T) * tang / vl))
