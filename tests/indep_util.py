"""Reference computations for tests, written apart from the package's integrators.

A plan claims a joint trajectory (knots ``t, q, qd``, cubic Hermite in between) and what it
causes: the free-floating base motion (zero momentum) or, base held, the jet wrench and its
fuel.  These functions compute those from pinocchio's own primitives (the centroidal momentum
map, RNEA, ``pin.integrate``) with other schemes than :mod:`ffplan.planner.model.simulate`:

* :func:`hermite_at`: the cubic Hermite interpolant in Bernstein form;
* :func:`free_floating_base`: classical RK4 on the base configuration, the base twist from
  ``computeCentroidalMap`` (not the package's ``base_rate_map``), many steps per interval;
* :func:`jet_fuel`: composite Gauss-Legendre quadrature of ``|w|_1``, ``w`` the base rows of
  RNEA with the base at rest (not Simpson's rule).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

GAUSS_POINTS = 4        # Gauss-Legendre points per sub-interval of jet_fuel
FUEL_SUBINTERVALS = 16  # sub-intervals per knot interval of jet_fuel
RK4_STEPS = 200         # RK4 steps per knot interval of free_floating_base


def hermite_at(t_knots, q, qd, t: float):
    """``(q(t), qd(t), qdd(t))`` of the cubic Hermite interpolant, each shape (n,), from its
    Bernstein control points ``q_k, q_k + h qd_k / 3, q_k+1 - h qd_k+1 / 3, q_k+1``."""
    tk = np.asarray(t_knots, dtype=float)
    k = int(min(max(np.searchsorted(tk, t, side="right") - 1, 0), len(tk) - 2))
    h = tk[k + 1] - tk[k]
    s = (t - tk[k]) / h
    Q, Qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
    b = [Q[k], Q[k] + h * Qd[k] / 3, Q[k + 1] - h * Qd[k + 1] / 3, Q[k + 1]]
    pos = (1 - s) ** 3 * b[0] + 3 * s * (1 - s) ** 2 * b[1] + 3 * s ** 2 * (1 - s) * b[2] + s ** 3 * b[3]
    vel = 3 * ((1 - s) ** 2 * (b[1] - b[0]) + 2 * s * (1 - s) * (b[2] - b[1]) + s ** 2 * (b[3] - b[2])) / h
    acc = 6 * ((1 - s) * (b[2] - 2 * b[1] + b[0]) + s * (b[3] - 2 * b[2] + b[1])) / h ** 2
    return pos, vel, acc


def _momentum_rows(robot) -> list[int]:
    """Rows of the centroidal momentum that a planar / spatial base has: (x, y, wz) or all six."""
    return [0, 1, 5] if robot.planar else list(range(6))


def base_twist(robot, qfull: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """The base velocity (pinocchio's, local frame) that keeps the momentum at zero. Shape (nb,)."""
    Ag = pin.computeCentroidalMap(robot.model, robot.data, qfull)[_momentum_rows(robot)]
    nb = robot.nb
    return -np.linalg.solve(Ag[:, :nb], Ag[:, nb:] @ qd)


def base_pose(robot, qfull: np.ndarray) -> np.ndarray:
    """The plan's base pose of a configuration: planar ``[x, y, theta]``, spatial
    ``[x, y, z, qx, qy, qz, qw]``."""
    if robot.planar:
        return np.array([qfull[0], qfull[1], np.arctan2(qfull[3], qfull[2])])
    return np.array(qfull[:7], dtype=float)


def free_floating_base(robot, t_knots, q, qd, base0, steps: int = RK4_STEPS) -> np.ndarray:
    """Base poses at the knots under zero momentum from ``base0`` (RK4, ``steps`` per interval;
    the joints follow the Hermite interpolant exactly). Shape (N+1, 3|7)."""
    nb = robot.nb
    tk = np.asarray(t_knots, dtype=float)

    def f(qf, t):
        qq, qqd, _ = hermite_at(tk, q, qd, t)
        qf = qf.copy()
        qf[-robot.n:] = qq
        v = np.zeros(robot.model.nv)
        v[:nb] = base_twist(robot, qf, qqd)
        return v

    def step(qf, dv):
        return pin.integrate(robot.model, qf, dv)

    X = robot.qfull(base0, np.asarray(q, dtype=float)[0])
    out = [base_pose(robot, X)]
    for a, b in zip(tk[:-1], tk[1:]):
        dt = (b - a) / steps
        for i in range(steps):
            t = a + i * dt
            k1 = f(X, t)
            k2 = f(step(X, 0.5 * dt * k1), t + 0.5 * dt)
            k3 = f(step(X, 0.5 * dt * k2), t + 0.5 * dt)
            k4 = f(step(X, dt * k3), t + dt)
            X = step(X, dt * (k1 + 2 * k2 + 2 * k3 + k4) / 6)
        out.append(base_pose(robot, X))
    return np.array(out)


def _rnea_base_held(robot, base0, qq, qqd, qqdd) -> np.ndarray:
    """RNEA with the base at rest at ``base0``: the generalised forces, base rows first. Shape (nv,)."""
    v = np.concatenate([np.zeros(robot.nb), qqd])
    a = np.concatenate([np.zeros(robot.nb), qqdd])
    return np.asarray(pin.rnea(robot.model, robot.data, robot.qfull(base0, qq), v, a), dtype=float)


def jet_wrench(robot, base0, qq, qqd, qqdd) -> np.ndarray:
    """The base wrench the jets apply to hold the base still (base rows of RNEA, base at rest
    at ``base0``); planar: (fx, fy, tz). Shape (3|6,)."""
    return _rnea_base_held(robot, base0, qq, qqd, qqdd)[:robot.nb]


def base_held_torques(robot, base0, qq, qqd, qqdd) -> np.ndarray:
    """The joint torques of a base-held motion [N m] (RNEA's joint rows). Shape (n,)."""
    return _rnea_base_held(robot, base0, qq, qqd, qqdd)[robot.nb:]


def jet_fuel(robot, t_knots, q, qd, base0) -> tuple[float, float]:
    """``(linear, angular)`` fuel ``int |f|_1 dt`` [N s] and ``int |tau|_1 dt`` [N m s] of a
    base-held plan (composite Gauss-Legendre, :data:`FUEL_SUBINTERVALS` x :data:`GAUSS_POINTS`
    per knot interval)."""
    x, wq = np.polynomial.legendre.leggauss(GAUSS_POINTS)
    nlin = 2 if robot.planar else 3
    lin = ang = 0.0
    tk = np.asarray(t_knots, dtype=float)
    for a, b in zip(tk[:-1], tk[1:]):
        edges = np.linspace(a, b, FUEL_SUBINTERVALS + 1)
        for lo, hi in zip(edges[:-1], edges[1:]):
            half = 0.5 * (hi - lo)
            for xi, wi in zip(x, wq):
                w = np.abs(jet_wrench(robot, base0, *hermite_at(tk, q, qd, lo + half * (xi + 1))))
                lin += half * wi * float(w[:nlin].sum())
                ang += half * wi * float(w[nlin:].sum())
    return lin, ang
