"""Forward simulation of free-floating and free-flying motion with pinocchio.

* :func:`hermite` — the joint trajectory of a plan between knots: the cubic
  Hermite interpolant of ``(q, qd)`` (exact for piecewise-constant qdd).
* :func:`free_floating` — joint trajectory in, base motion out: integrates the
  zero-momentum base twist ``v_b = Z(q) qd`` (eq. 7) for the full base pose
  (position and attitude) with classical RK4.  The CM is *not* imposed: that it
  stays fixed is a check of the integration.
* :func:`free_flying` — joint trajectory in, jet wrench and fuel out (base held).
* :func:`torque_driven` — torque-level forward dynamics with ``pin.aba``, base
  unactuated (free-floating) or driven by a given base wrench (free-flying).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import Robot, normalize_base

log = logging.getLogger(__name__)


# The cubic Hermite basis functions of the interval fraction s and their derivatives, each
# ``a s^3 + b s^2 + c s + d``: rows (a, b, c, d); columns the factors of p0, m0, p1, m1 (the knot
# positions and the knot rates x h) for the position, the rate x h and the acceleration x h^2.
# Evaluated as ((a s^3 + b s^2) + c s) + d, whose zero terms add exact zeros: the rounding of
# the polynomials written out term by term.
_HERMITE = np.array([[[2, 0, 0], [1, 0, 0], [-2, 0, 0], [1, 0, 0]],          # s^3
                     [[-3, 6, 0], [-2, 3, 0], [3, -6, 0], [-1, 3, 0]],       # s^2
                     [[0, -6, 12], [1, -4, 6], [0, 6, -12], [0, -2, 6]],     # s
                     [[1, 0, -6], [0, 1, -4], [0, 0, 6], [0, 0, -2]]],       # 1
                    dtype=float)[..., None, None]                             # (4, 4, 3, 1, 1)
_HERMITE_ROWS = _HERMITE.reshape(4, 12, 1)      # the same, each coefficient's 12 polynomials as rows


HERMITE_KEPT = 2     # results of hermite at arrays of times kept (the newest first): the replay's
                     # samples come between the margin trigger's and the dense check's
_LAST_HERMITE: list = []    # [(key, result), ...] of the last calls at arrays of times


def hermite(t_knots, q, qd, t):
    """Cubic Hermite interpolant of joint knots.

    Args:
        t_knots: knot times [s]. Shape (N+1,).
        q, qd: joint angles [rad] and rates [rad/s] at the knots. Shape (N+1, n).
        t: query times [s] (scalar or shape (K,)), clipped to the knot span.

    Returns:
        ``(q(t), qd(t), qdd(t))``, each shape (K, n) (or (n,) for scalar t).

    The last :data:`HERMITE_KEPT` results at arrays of times are kept under the inputs' exact
    bytes and a call with the same inputs gets a copy: the singularity-margin trigger samples a
    solution at the dense check's times, and the dense check then samples the plan, the same
    knots, there.
    """
    tk = np.asarray(t_knots, dtype=float)
    if np.ndim(t) == 0:
        return _hermite(tk, q, qd, t)
    Q, Qd, tt = (np.ascontiguousarray(a, dtype=float) for a in (q, qd, t))
    key = (tk.tobytes(), Q.shape, Q.tobytes(), Qd.tobytes(), tt.tobytes())
    kept = list(_LAST_HERMITE)          # a snapshot (its contents are replaced in one assignment)
    for k, res in kept:
        if k == key:
            return tuple(a.copy() for a in res)
    out = _hermite(tk, Q, Qd, tt)
    _LAST_HERMITE[:] = [(key, tuple(a.copy() for a in out))] + kept[:HERMITE_KEPT - 1]   # callers may change theirs
    return out


BASES_KEPT = 6       # Hermite bases kept (the one asked for last first): a basis depends on the knot
                     # and sample times alone, which requests share (a fixed duration's seed check
                     # samples and knots)
_LAST_BASES: list = []      # [(key, (k, k + 1, h, h^2, C)), ...] (_basis)


def _basis(tk: np.ndarray, t) -> tuple:
    """``(k, k + 1, h, h^2, C)``: each sample's knot interval, its length [s] and the Hermite
    basis at its fraction of it (shape (4, 3, 1, K): position, rate x h, acceleration x h^2 rows
    per factor of p0, m0, p1, m1).  The last :data:`BASES_KEPT` for arrays of times are kept
    (read-only)."""
    scalar = np.ndim(t) == 0
    tt = np.atleast_1d(np.asarray(t, dtype=float))
    key = None if scalar else (tk.tobytes(), tt.tobytes())
    if key is not None:
        kept = list(_LAST_BASES)        # a snapshot (its contents are replaced in one assignment)
        for i, (kk, res) in enumerate(kept):
            if kk == key:               # asked for last: kept longest
                _LAST_BASES[:] = [kept[i]] + kept[:i] + kept[i + 1:]
                return res
    tt = np.minimum(np.maximum(tt, tk[0]), tk[-1])
    k = np.minimum(np.maximum(np.searchsorted(tk, tt, side="right") - 1, 0), len(tk) - 2)
    t0 = tk.take(k)
    h = tk.take(k + 1) - t0
    s = (tt - t0) / h
    s2 = s * s
    a, b, c, d = _HERMITE_ROWS                               # (12, 1) each: 2-D is cheaper to broadcast
    C = (((a * (s2 * s) + b * s2) + c * s) + d).reshape(4, 3, 1, len(k))   # the basis at s
    res = (k, k + 1, h, h ** 2, C)
    if key is not None:
        for a in res:
            a.flags.writeable = False
        _LAST_BASES[:] = [(key, res)] + kept[:BASES_KEPT - 1]
    return res


def _hermite(tk: np.ndarray, q, qd, t):
    QT = np.asarray(q, dtype=float).T
    QdT = np.asarray(qd, dtype=float).T
    scalar = np.ndim(t) == 0
    k, k1, h, h2, C = _basis(tk, t)
    X = np.empty((4, len(QT), len(k)))                        # p0, m0, p1, m1, shape (n, K) each
    QT.take(k, axis=1, out=X[0])
    QT.take(k1, axis=1, out=X[2])
    np.multiply(QdT.take(k, axis=1), h, out=X[1])
    np.multiply(QdT.take(k1, axis=1), h, out=X[3])
    W = C * X[:, None]                                       # (4, 3, n, K)
    S = ((W[0] + W[1]) + W[2]) + W[3]                        # the order of the sums written out
    S[1] /= h
    S[2] /= h2
    pos, vel, acc = np.ascontiguousarray(S.transpose(0, 2, 1))
    if scalar:
        return pos[0], vel[0], acc[0]
    return pos, vel, acc


@dataclass
class FreeFloatingResult:
    """Result of :func:`free_floating`. Arrays at the output times ``t`` (shape (K,))."""

    t: np.ndarray        # (K,) [s]
    q: np.ndarray        # (K, n) [rad]
    qd: np.ndarray       # (K, n) [rad/s]
    base: np.ndarray     # (K, 3|7) base pose in W
    ee: np.ndarray       # (K, 2|3) end-effector position in W [m]
    com: np.ndarray      # (K, 3) system CM in W [m]


def base_pose_rate(robot: Robot, base, vb) -> np.ndarray:
    """Time derivative of the ffplan base pose for a LOCAL base twist ``vb``."""
    R = robot.base_rotation(base)
    if robot.planar:
        return np.array([*(R[:2, :2] @ vb[:2]), vb[2]])
    x, y, z, w = base[3:7]
    wx, wy, wz = vb[3:6]
    # quaternion derivative  0.5 * q (x) (omega, 0), xyzw layout
    dq = 0.5 * np.array([w * wx + y * wz - z * wy,
                         w * wy + z * wx - x * wz,
                         w * wz + x * wy - y * wx,
                         -x * wx - y * wy - z * wz])
    return np.concatenate([R @ vb[:3], dq])


def integrate_base(robot: Robot, base0, h, vb, vb_mid) -> np.ndarray:
    """Classical RK4 of the base pose driven by a known LOCAL base twist.

    Args:
        base0: start pose. Shape (3,) or (7,).
        h: step sizes [s], scalar or shape (K-1,).
        vb: twist at the K nodes, shape (K, nb); vb_mid: at the step midpoints, shape (K-1, nb)
            (k2 and k3 of a step share the midpoint, k4 of a step is k1 of the next).

    Returns:
        Base poses at the nodes, shape (K, 3|7) (quaternion renormalised at every stage).
    """
    h = np.broadcast_to(np.asarray(h, dtype=float), (len(vb) - 1,))
    bases = np.empty((len(vb), robot.pose_dim))
    b = np.asarray(base0, dtype=float).copy()
    bases[0] = b
    for i in range(len(vb) - 1):
        hi = h[i]
        k1 = base_pose_rate(robot, b, vb[i])
        k2 = base_pose_rate(robot, normalize_base(robot, b + hi / 2 * k1), vb_mid[i])
        k3 = base_pose_rate(robot, normalize_base(robot, b + hi / 2 * k2), vb_mid[i])
        k4 = base_pose_rate(robot, normalize_base(robot, b + hi * k3), vb[i + 1])
        b = normalize_base(robot, b + hi / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
        bases[i + 1] = b
    return bases


def free_floating(robot: Robot, t_knots, q, qd, base0, substeps: int = 20,
                  t_out=None) -> FreeFloatingResult:
    """Integrate the base motion caused by a joint trajectory under zero momentum.

    Args:
        robot: the robot.
        t_knots: knot times [s]. Shape (N+1,).
        q, qd: joint knots [rad], [rad/s]. Shape (N+1, n); between knots the
            cubic Hermite interpolant is used.
        base0: base pose at t_knots[0]. Shape (3,) or (7,).
        substeps: RK4 steps per knot interval.
        t_out: output times (default: the knots); must be knot times or
            inside the span (outputs are taken at the nearest RK4 step).

    Returns:
        :class:`FreeFloatingResult`.
    """
    tk = np.asarray(t_knots, dtype=float)
    grid = [tk[0]]
    for a, b in zip(tk[:-1], tk[1:]):
        grid.extend(np.linspace(a, b, substeps + 1)[1:])
    grid = np.array(grid)

    # The base twist v_b = Z(q) qd depends on time only (not on the base pose): evaluate it once
    # at every RK4 stage time (grid points and midpoints; k2, k3 share the midpoint, k4 of a step
    # is k1 of the next).
    def twist_at(ts):
        qq, qqd, _ = hermite(tk, q, qd, ts)
        return np.array([mo.base_rate_map(robot, a) @ b for a, b in zip(qq, qqd)])

    vb_grid = twist_at(grid)
    vb_mid = twist_at(grid[:-1] + (grid[1:] - grid[:-1]) / 2)

    bases = integrate_base(robot, base0, np.diff(grid), vb_grid, vb_mid)
    if t_out is None:
        idx = np.arange(0, len(grid), substeps)
    else:
        idx = np.array([int(np.argmin(np.abs(grid - tt))) for tt in np.atleast_1d(t_out)])
    tt = grid[idx]
    qq, qqd, _ = hermite(tk, q, qd, tt)
    ee = np.array([robot.ee_position(bases[i], qq[j]) for j, i in enumerate(idx)])
    com = np.array([robot.com(bases[i], qq[j]) for j, i in enumerate(idx)])
    return FreeFloatingResult(t=tt, q=qq, qd=qqd, base=bases[idx], ee=ee, com=com)


@dataclass
class FreeFlyingResult:
    """Result of :func:`free_flying` (base held at its start pose by the jets)."""

    t: np.ndarray          # (K,) sample times [s]
    wrench: np.ndarray     # (K, 3|6) jet wrench in the base frame [N, N m]
    fuel: float            # integral of |w|_1 dt [N s + N m s]
    fuel_linear: float     # force part
    fuel_angular: float    # torque part
    ee: np.ndarray         # (N+1, 2|3) end effector at the knots in W [m]


def free_flying(robot: Robot, t_knots, q, qd, base0, samples_per_interval: int = 16) -> FreeFlyingResult:
    """Jet wrench and fuel for a joint trajectory with the base held at ``base0``.

    Fuel is ``∫ ||w||_1 dt``, integrated with the composite Simpson rule on
    ``samples_per_interval`` sub-intervals of every knot interval (even count).
    """
    tk = np.asarray(t_knots, dtype=float)
    m = samples_per_interval + (samples_per_interval % 2)
    ts, wts = [], []
    for a, b in zip(tk[:-1], tk[1:]):
        s = np.linspace(a, b, m + 1)
        w = np.ones(m + 1)
        w[1:-1:2], w[2:-1:2] = 4, 2
        ts.append(s)
        wts.append(w * (b - a) / (3 * m))
    ts = np.concatenate(ts)
    wts = np.concatenate(wts)
    # one-sided limit inside each interval: evaluate at slightly shifted interior times
    qq, qqd, qqdd = hermite(tk, q, qd, ts)
    # qdd is discontinuous at knots: use the interval's own value at the ends
    n_int = len(tk) - 1
    per = m + 1
    for i in range(n_int):
        a, b = tk[i], tk[i + 1]
        _, _, acc_a = hermite(tk, q, qd, a + 1e-12 * (b - a))
        _, _, acc_b = hermite(tk, q, qd, b - 1e-12 * (b - a))
        qqdd[i * per] = acc_a
        qqdd[i * per + per - 1] = acc_b
    W = np.array([mo.jet_wrench(robot, qq[i], qqd[i], qqdd[i]) for i in range(len(ts))])
    nlin = 2 if robot.planar else 3
    lin = float(np.sum(wts * np.abs(W[:, :nlin]).sum(axis=1)))
    ang = float(np.sum(wts * np.abs(W[:, nlin:]).sum(axis=1)))
    ee = np.array([robot.ee_position(base0, qk) for qk in np.asarray(q)])
    return FreeFlyingResult(t=ts, wrench=W, fuel=lin + ang, fuel_linear=lin, fuel_angular=ang, ee=ee)


@dataclass
class TorqueSimResult:
    """Result of :func:`torque_driven`."""

    t: np.ndarray       # (K,) [s]
    qfull: np.ndarray   # (K, nq) pinocchio configurations
    v: np.ndarray       # (K, nv) velocities [base twist LOCAL; qd]
    tau: np.ndarray     # (K, n) applied joint torques [N m]


def torque_driven(robot: Robot, qfull0, v0, tau_fn, T: float, dt: float = 1e-3,
                  base_wrench_fn=None, model=None) -> TorqueSimResult:
    """Integrate M(q) dv + h = [w_base; tau] with ``pin.aba`` and RK4 on the configuration manifold.

    Args:
        qfull0: initial pinocchio configuration. Shape (nq,).
        v0: initial velocity. Shape (nv,).
        tau_fn: ``tau_fn(t, qfull, v) -> tau`` joint torques [N m], shape (n,),
            held constant over each step (zero-order hold, as a digital controller).
        T: duration [s]; dt: step [s].
        base_wrench_fn: optional ``f(t, qfull, v) -> w`` base wrench (jets),
            shape (nb,); default zero (free-floating).
        model: optional pinocchio model for the plant (default ``robot.model``).
    """
    model = model or robot.model
    data = model.createData()
    nb = robot.nb
    steps = int(round(T / dt))
    qf = np.asarray(qfull0, dtype=float).copy()
    v = np.asarray(v0, dtype=float).copy()
    Q = np.empty((steps + 1, model.nq))
    V = np.empty((steps + 1, model.nv))
    TAU = np.zeros((steps + 1, robot.n))
    Q[0], V[0] = qf, v

    def acc(qc, vc, u):
        return pin.aba(model, data, qc, vc, u)

    def tangent_rate(d, vc):
        # only the base block of dIntegrate/dv differs from the identity
        J = pin.dIntegrate(model, qf, d, pin.ArgumentPosition.ARG1)
        out = np.array(vc, dtype=float)
        out[:nb] = np.linalg.solve(J[:nb, :nb], vc[:nb])
        return out

    for i in range(steps):
        t = i * dt
        tau = np.asarray(tau_fn(t, qf, v), dtype=float)
        wb = np.zeros(nb) if base_wrench_fn is None else np.asarray(base_wrench_fn(t, qf, v), dtype=float)
        u = np.concatenate([wb, tau])
        # RK4 in tangent coordinates d at qf (q = integrate(qf, d)): d' = dIntegrate_dv(qf, d)^-1 v.
        # (Combining the stage velocities v_i directly, which live in different tangent spaces,
        # is only 2nd order for the base pose: its twists do not commute.)
        a1 = acc(qf, v, u)
        d1 = v
        e2 = d1 * dt / 2
        q2 = pin.integrate(model, qf, e2)
        v2 = v + a1 * dt / 2
        a2 = acc(q2, v2, u)
        d2 = tangent_rate(e2, v2)
        e3 = d2 * dt / 2
        q3 = pin.integrate(model, qf, e3)
        v3 = v + a2 * dt / 2
        a3 = acc(q3, v3, u)
        d3 = tangent_rate(e3, v3)
        e4 = d3 * dt
        q4 = pin.integrate(model, qf, e4)
        v4 = v + a3 * dt
        a4 = acc(q4, v4, u)
        d4 = tangent_rate(e4, v4)
        qf = pin.integrate(model, qf, dt / 6 * (d1 + 2 * d2 + 2 * d3 + d4))
        v = v + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        Q[i + 1], V[i + 1], TAU[i] = qf, v, tau
    TAU[-1] = TAU[-2] if steps else 0
    return TorqueSimResult(t=np.arange(steps + 1) * dt, qfull=Q, v=V, tau=TAU)
