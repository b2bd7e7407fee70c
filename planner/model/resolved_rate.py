"""Resolved-rate motion: joint rates from an end-effector velocity, and their integration.

The pieces every resolved-rate user shares (the seeds, the EDM baseline, the
PIW path checks, the resolved-rate controller):

* :func:`damped_pinv` and :func:`tracking_rate` — the rate law
  ``qd = J^+ (xd_ref + K (x_ref - x)) + (I - J^+ J) qd_null`` with an optionally
  damped pseudo-inverse ``J^T (J J^T + lambda^2 I)^-1``;
* :func:`integrate_rates` — integration of ``qd = rate(t, q, base)`` on a uniform
  grid (classical RK4 or the explicit midpoint rule), the base pose following from
  zero momentum (``v_b = Z(q) qd``, eq. 7-8: free-floating), held (free-flying) or
  not tracked; an ``abort`` test may stop it early;
* :func:`track_path` — free-floating tracking of an end-effector path in W with the
  position rows of J* and a smooth time law (the PIW path checks).

Which Jacobian the law uses (J*, J_q, J restricted to a null space) and which
null-space rate is added are the caller's: they are inputs of the rate function.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import Robot, normalize_base
from ffplan.planner.model.simulate import base_pose_rate

__all__ = ["SCHEMES", "RateTrajectory", "TrackingResult", "damped_pinv", "sym_inverse", "tracking_rate", "smoothstep",
           "integrate_rates", "track_path"]

SCHEMES = ("rk4", "midpoint")

RateFn = Callable[[float, np.ndarray, "np.ndarray | None"], np.ndarray]   # (t, q, base) -> qd


def damped_pinv(J: np.ndarray, damping: float = 0.0, *, full_rank: bool = False) -> np.ndarray:
    """``J^T (J J^T + damping^2 I)^-1``; the Moore-Penrose pseudo-inverse for ``damping <= 0``
    (``full_rank``: the caller knows J has full row rank, so that is ``J^T (J J^T)^-1``, one
    solve instead of an SVD). Shape (n, m) for J of shape (m, n)."""
    if damping <= 0 and not full_rank:
        return np.linalg.pinv(J)
    G = J @ J.T
    G.flat[:: G.shape[0] + 1] += max(damping, 0.0) ** 2
    return J.T @ sym_inverse(G)


def sym_inverse(G: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive definite matrix; 2x2 and 3x3 in closed form (the adjugate
    over the determinant: at these sizes cheaper than a LAPACK call; only the diagonal and the
    upper triangle are read). Shape (m, m)."""
    m = G.shape[0]
    if m == 2:
        a, b, d = float(G[0, 0]), float(G[0, 1]), float(G[1, 1])
        return np.array([[d, -b], [-b, a]]) / (a * d - b * b)
    if m == 3:
        a, b, c = float(G[0, 0]), float(G[0, 1]), float(G[0, 2])
        d, e, f = float(G[1, 1]), float(G[1, 2]), float(G[2, 2])
        A, B, C = d * f - e * e, c * e - b * f, b * e - c * d
        return np.array([[A, B, C], [B, a * f - c * c, b * c - a * e],
                         [C, b * c - a * e, a * d - b * b]]) / (a * A + b * B + c * C)
    return np.linalg.inv(G)


def tracking_rate(J: np.ndarray, xd_ref, error, gain: float, *, damping: float = 0.0,
                  null_rate=None, full_rank: bool = False) -> np.ndarray:
    """Resolved-rate law ``J^+ (xd_ref + gain * error) + (I - J^+ J) null_rate``. Shape (n,).

    Args:
        J: task Jacobian, shape (m, n).
        xd_ref: reference task velocity, shape (m,); error: ``x_ref - x``, shape (m,).
        gain: feedback gain [1/s] (or [1/unit of the path parameter]).
        damping: lambda of :func:`damped_pinv`.
        null_rate: joint rate projected into the null space of J, shape (n,) (None: none).
        full_rank: J has full row rank (see :func:`damped_pinv`).
    """
    Jp = damped_pinv(J, damping, full_rank=full_rank)
    qd = Jp @ (xd_ref + gain * error)
    if null_rate is not None:
        qd = qd + null_rate - Jp @ (J @ null_rate)
    return qd


@dataclass
class RateTrajectory:
    """Result of :func:`integrate_rates` on the grid ``t_k = k T / steps`` (K = steps + 1 nodes,
    fewer when aborted).

    Attributes:
        t: node times [s] (or the path parameter). Shape (K,).
        q: joint angles [rad]. Shape (K, n).
        qd: the rate function at each node [rad/s]. Shape (K, n); the last row is zero when
            the end rate was not evaluated, and when aborted at that node.
        base: base pose at the nodes, shape (K, 3|7), or None when the base was not tracked.
        aborted: ``abort`` stopped the integration at node ``K - 1``.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    base: np.ndarray | None
    aborted: bool = False


def _base_rate(robot: Robot, free_floating: bool, q, qd, base):
    """Time derivative of the base pose: from zero momentum, zero when held."""
    if not free_floating:
        return np.zeros_like(base)
    return base_pose_rate(robot, base, mo.base_rate_map(robot, q) @ qd)


def _rk4_step(robot, rate, brate, t, h, q, b, k1q):
    if b is None:
        k2q = rate(t + h / 2, q + h / 2 * k1q, None)
        k3q = rate(t + h / 2, q + h / 2 * k2q, None)
        k4q = rate(t + h, q + h * k3q, None)
        return q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q), None
    k1b = brate(q, k1q, b)
    q2, b2 = q + h / 2 * k1q, normalize_base(robot, b + h / 2 * k1b)
    k2q = rate(t + h / 2, q2, b2)
    k2b = brate(q2, k2q, b2)
    q3, b3 = q + h / 2 * k2q, normalize_base(robot, b + h / 2 * k2b)
    k3q = rate(t + h / 2, q3, b3)
    k3b = brate(q3, k3q, b3)
    q4, b4 = q + h * k3q, normalize_base(robot, b + h * k3b)
    k4q = rate(t + h, q4, b4)
    k4b = brate(q4, k4q, b4)
    b = normalize_base(robot, b + h / 6 * (k1b + 2 * k2b + 2 * k3b + k4b))
    return q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q), b


def _midpoint_step(robot, rate, brate, t, h, q, b, k1q):
    half = h / 2
    qm = q + half * k1q
    bm = None if b is None else normalize_base(robot, b + half * brate(q, k1q, b))
    k2q = rate(t + half, qm, bm)
    if b is not None:
        b = normalize_base(robot, b + h * brate(qm, k2q, bm))
    return q + h * k2q, b


_STEPS = {"rk4": _rk4_step, "midpoint": _midpoint_step}


def integrate_rates(robot: Robot, rate: RateFn, q0, T: float, steps: int, *, base0=None,
                    free_floating: bool = True, scheme: str = "rk4", end_rate: bool = True,
                    abort: Callable[[int, np.ndarray, "np.ndarray | None"], bool] | None = None,
                    base_rate: Callable | None = None) -> RateTrajectory:
    """Integrate ``qd = rate(t, q, base)`` from ``q0`` over ``[0, T]`` in ``steps`` equal steps.

    Args:
        rate: the joint-rate law; receives the base pose (None when not tracked).
        q0: start joint angles [rad]. Shape (n,).
        T: duration [s] (or the path parameter's span); nodes ``t_k = k T / steps``, the last = T.
        base0: start base pose (shape (3,) or (7,)), integrated with the joints; None: no base.
        free_floating: the base follows zero momentum, ``v_b = Z(q) qd``; False: held at ``base0``.
        scheme: ``"rk4"`` (classical, 4 rate evaluations a step) or ``"midpoint"`` (2).
        end_rate: evaluate the rate at the last node too (else ``qd[-1] = 0``).
        abort: ``abort(k, q, base) -> bool`` tested at every node before its step; True stops there.
        base_rate: ``base_rate(q, qd, base) -> d base / dt`` (default: from zero momentum by
            pinocchio, zero when held); a caller whose rate law already has ``Z(q)`` passes its own.

    Returns:
        :class:`RateTrajectory`.  The quaternion of the base is renormalised after every stage.
    """
    if scheme not in _STEPS:
        raise InvalidRequestError(f"unknown integration scheme {scheme!r}", field="scheme",
                                  value=scheme, allowed=" | ".join(SCHEMES))
    step = _STEPS[scheme]
    brate = base_rate or (lambda qq, qqd, bb: _base_rate(robot, free_floating, qq, qqd, bb))
    h = T / steps
    t = np.arange(steps + 1) * h
    t[-1] = T
    q = np.array(q0, dtype=float)
    b = None if base0 is None else np.array(base0, dtype=float)
    Q = np.empty((steps + 1, len(q)))
    QD = np.zeros((steps + 1, len(q)))
    B = None if b is None else np.empty((steps + 1, len(b)))
    Q[0] = q
    if B is not None:
        B[0] = b
    for k in range(steps):
        if abort is not None and abort(k, q, b):
            return RateTrajectory(t[: k + 1], Q[: k + 1], QD[: k + 1],
                                  None if B is None else B[: k + 1], aborted=True)
        QD[k] = rate(t[k], q, b)
        q, b = step(robot, rate, brate, t[k], h, q, b, QD[k])
        Q[k + 1] = q
        if B is not None:
            B[k + 1] = b
    if end_rate:
        QD[steps] = rate(t[steps], q, b)
    return RateTrajectory(t, Q, QD, B)


@dataclass
class TrackingResult:
    """Free-floating resolved-rate motion along a path (:func:`track_path`).

    Arrays at the integration steps: ``t`` (K,) [s], ``q`` (K, n) [rad],
    ``base`` (K, 3|7), ``ee`` (K, dim) and ``x_des`` (K, dim) [m],
    ``sigma`` (K,) = sigma_min(J*) [m/rad] (position rows, base pose of the step).
    """

    t: np.ndarray
    q: np.ndarray
    base: np.ndarray
    ee: np.ndarray
    x_des: np.ndarray
    sigma: np.ndarray

    @property
    def final_error(self) -> float:
        """|ee - goal| at the end [m]."""
        return float(np.linalg.norm(self.ee[-1] - self.x_des[-1]))

    @property
    def max_tracking_error(self) -> float:
        """max_t |ee - x_des| [m]."""
        return float(np.max(np.linalg.norm(self.ee - self.x_des, axis=1)))

    @property
    def min_sigma(self) -> float:
        """min_t sigma_min(J*) [m/rad]."""
        return float(self.sigma.min())


def smoothstep(t: float, T: float) -> tuple[float, float]:
    """``(s, ds/dt)`` of the time law ``s = 3 tau^2 - 2 tau^3``, ``tau = t / T`` clipped to [0, 1]."""
    tau = min(max(t / T, 0.0), 1.0)
    return 3 * tau ** 2 - 2 * tau ** 3, (6 * tau - 6 * tau ** 2) / T


def track_path(robot: Robot, base0, q0, path, T: float, steps: int = 200,
               gain: float = 10.0) -> TrackingResult:
    """Integrate ``qd = J*(base, q)^+ (x_des' + gain (x_des - x))`` with the base from momentum.

    The base pose follows ``v_b = Z(q) qd`` (zero momentum), so the CM stays
    where it was; ``J*`` is the position-row generalized Jacobian in W.
    ``x_des(t) = path(s(t))`` with the time law of :func:`smoothstep`.
    Classical RK4, ``steps`` steps.

    Args:
        path: callable ``s -> (x(s), dx/ds)`` in W [m] (e.g. :class:`ffplan.planner.analysis.piw_path.PIWPath`).
        T: duration [s]; gain: position feedback [1/s].
    """
    def rate(t, q, b):
        s, sd = smoothstep(t, T)
        xd, dxds = path(s)
        J = mo.generalized_jacobian(robot, q, base=b, rows="position")
        return tracking_rate(J, dxds * sd, xd - robot.ee_position(b, q), gain)

    tr = integrate_rates(robot, rate, q0, T, steps, base0=base0, scheme="rk4", end_rate=False)
    ee = np.array([robot.ee_position(b, q) for b, q in zip(tr.base, tr.q)])
    x_des = np.array([path(smoothstep(t, T)[0])[0] for t in tr.t])
    sigma = np.array([np.linalg.svd(mo.generalized_jacobian(robot, q, base=b, rows="position"),
                                    compute_uv=False)[-1] for b, q in zip(tr.base, tr.q)])
    return TrackingResult(t=tr.t, q=tr.q, base=tr.base, ee=ee, x_des=x_des, sigma=sigma)
