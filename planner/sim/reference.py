"""The desired motion of a plan on the control grid: what the controllers track.

:class:`PlanReference` samples a :class:`~ffplan.planner.results.plan.Plan` at ``t_i = i dt``:
the joints from the plan's cubic Hermite interpolant, the base from zero momentum
(free-floating) or held (free-flying), and the inverse dynamics of that motion.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import Robot
from ffplan.planner.model.simulate import hermite, integrate_base
from ffplan.planner.results.plan import Plan

__all__ = ["PlanReference"]


KNOT_SNAP_S = 1e-9   # a grid time this close to a knot is the knot [s]


def _snap_to_knots(tk, times):
    """``times`` with the ones within :data:`KNOT_SNAP_S` of a knot set to it, so that a grid
    time that rounding put just before a knot gets the acceleration of the interval it starts
    (held over the control step), not of the one before."""
    k = np.clip(np.searchsorted(tk, times), 1, len(tk) - 1)
    near = np.where(np.abs(times - tk[k - 1]) < np.abs(times - tk[k]), tk[k - 1], tk[k])
    return np.where(np.abs(times - near) < KNOT_SNAP_S, near, times)


def _joints(tk, Q, Qd, times):
    """Hermite interpolant of the knots, at rest after the last knot."""
    times = _snap_to_knots(tk, times)
    q, qd, qdd = hermite(tk, Q, Qd, times)
    after = times > tk[-1] + 1e-12
    qd[after] = 0.0
    qdd[after] = 0.0
    return q, qd, qdd


class PlanReference:
    """The plan's desired full state on the control grid: ``ref(t) -> (qfull_d, v_d, a_d)``.

    Joints: the plan's cubic Hermite interpolant (held at the last knot, at
    rest, after the plan ends).  Base: free-floating — the zero-momentum base
    motion, ``v_b = Z(q) qd`` integrated with RK4 at step ``dt`` from
    ``plan.base[0]``, ``dv_b = -A^-1 (B qdd + h_b)``; free-flying — held at
    ``plan.base[0]`` (``v_b = dv_b = 0``).  Computed with the true robot.

    Attributes (grid ``t_i = i dt``, i = 0..K-1): ``t`` (K,), ``qfull`` (K, nq),
    ``v`` (K, nv), ``a`` (K, nv), ``base`` (K, 3|7), ``ee`` (K, 2|3),
    ``tau`` (K, n) and ``wrench`` (K, nb): the inverse dynamics
    ``M a + h = [wrench; tau]`` of the reference (for free-floating plans the
    wrench is ~0: the plan is dynamically consistent).
    """

    def __init__(self, robot: Robot, plan: Plan, dt: float, duration: float):
        self.robot, self.dt = robot, float(dt)
        tk = np.asarray(plan.t, dtype=float)
        Q, Qd = np.asarray(plan.q, dtype=float), np.asarray(plan.qd, dtype=float)
        K = int(round(duration / dt)) + 1
        self.t = np.arange(K) * dt
        self.T_plan = float(tk[-1] - tk[0])
        tt = self.t + tk[0]
        q, qd, qdd = _joints(tk, Q, Qd, tt)
        base0 = np.asarray(plan.base[0], dtype=float)
        free_floating = plan.mode == "free-floating"
        if free_floating:
            qm, qdm, _ = _joints(tk, Q, Qd, tt + dt / 2)
            vb = np.array([mo.base_rate_map(robot, q[i]) @ qd[i] for i in range(K)])
            vb_mid = np.array([mo.base_rate_map(robot, qm[i]) @ qdm[i] for i in range(K - 1)])
            self.base = integrate_base(robot, base0, dt, vb, vb_mid)
        else:
            vb = np.zeros((K, robot.nb))
            self.base = np.tile(base0, (K, 1))
        self.qfull = np.array([robot.qfull(self.base[i], q[i]) for i in range(K)])
        self.v = np.hstack([vb, qd])
        self.a, self.tau, self.wrench = self._inverse_dynamics(qdd, free_floating)
        self.ee = np.array([robot.ee_position(self.base[i], q[i]) for i in range(K)])

    def _inverse_dynamics(self, qdd, free_floating: bool):
        """``(a (K, nv), tau (K, n), wrench (K, nb))``: the base acceleration of zero momentum
        (free-floating; zero when held) and ``M a + h = [wrench; tau]``."""
        robot = self.robot
        nb, K = robot.nb, len(self.t)
        data = robot.model.createData()
        ab = np.zeros((K, nb))
        tau = np.empty((K, robot.n))
        wrench = np.empty((K, nb))
        for i in range(K):
            M = pin.crba(robot.model, data, self.qfull[i])
            M = np.triu(M) + np.triu(M, 1).T
            h = pin.rnea(robot.model, data, self.qfull[i], self.v[i], np.zeros(robot.model.nv))
            if free_floating:
                ab[i] = -np.linalg.solve(M[:nb, :nb], M[:nb, nb:] @ qdd[i] + h[:nb])
            u = M @ np.concatenate([ab[i], qdd[i]]) + h
            tau[i], wrench[i] = u[nb:], u[:nb]
        return np.hstack([ab, qdd]), tau, wrench

    def index(self, t: float) -> int:
        """The grid index nearest to ``t`` [s] (clipped to the grid)."""
        return int(min(max(round(t / self.dt), 0), len(self.t) - 1))

    def __call__(self, t: float):
        i = self.index(t)
        if abs(t - self.t[i]) > 1e-9 and 0 < t < self.t[-1]:
            # between grid points: linear interpolation (controllers here run on the grid)
            j = min(int(t // self.dt), len(self.t) - 2)
            s = (t - self.t[j]) / self.dt
            qf = pin.interpolate(self.robot.model, self.qfull[j], self.qfull[j + 1], s)
            return qf, (1 - s) * self.v[j] + s * self.v[j + 1], (1 - s) * self.a[j] + s * self.a[j + 1]
        return self.qfull[i], self.v[i], self.a[i]
