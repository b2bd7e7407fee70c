"""The zero-momentum base motion of a joint trajectory, vectorised and error-controlled.

Under zero momentum the base twist ``v_b = Z(q) qd`` (LOCAL frame, eq. 7-8) is a function of
time alone along a given joint trajectory (the cubic Hermite interpolant of the knots,
:func:`ffplan.planner.model.simulate.hermite`), so the base pose obeys ``b' = f(b, v_b(t))``
with a known ``v_b(t)``.  Classical RK4 of that ODE — the scheme of
:func:`ffplan.planner.model.simulate.integrate_base`, the quaternion renormalised after every
stage — factors: every stage attitude is the step's start attitude times a rotation built from
the twists alone (planar: an added angle), so the per-step increments are computed for all
steps at once in numpy and only their composition is sequential.  :func:`integrate_twists`
is that RK4, equal to ``integrate_base`` to rounding.

:func:`zero_momentum_motion` controls the error: it integrates on a grid of ``m`` steps per
knot interval (refined by requested output times) and on the grid with every step halved,
takes the finer result and estimates its error by Richardson's rule ``|fine - coarse| / 15``
(RK4 is 4th order); while the estimate exceeds ``tol`` [m for the position, rad for the
attitude] ``m`` doubles; without output times the doubled grid is the last one halved, whose
twists and halved-step result it reuses (one new twist per new stage time).  The twists come from pinocchio (:func:`ffplan.planner.model.batch.base_twists`),
not from the OCP's CasADi expressions.  tests/test_base_motion.py checks the estimate
against a fine reference.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from ffplan.planner.model.batch import base_twists
from ffplan.planner.model.robot import Robot
from ffplan.planner.model.simulate import hermite

log = logging.getLogger(__name__)

__all__ = ["INTEGRATION_TOL", "MAX_SUBSTEPS", "RICHARDSON", "integrate_twists", "BaseMotion",
           "zero_momentum_motion", "refined_grid", "even_times"]

INTEGRATION_TOL = 1e-8     # default target of the error estimate [m, rad]
MAX_SUBSTEPS = 64          # steps per knot interval at most (then the estimate is reported as is)
RICHARDSON = 15.0          # 2^4 - 1: error of the halved-step RK4 result ~ |fine - coarse| / 15
SNAP_REL = 1e-9            # output times this close to a grid point (relative to max(1, T)) use it


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Quaternion products ``a ⊗ b``, xyzw layout. Shapes (..., 4)."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + bw * ax + ay * bz - az * by,
                     aw * by + bw * ay + az * bx - ax * bz,
                     aw * bz + bw * az + ax * by - ay * bx,
                     aw * bw - ax * bx - ay * by - az * bz], axis=-1)


def _unit(a: np.ndarray) -> np.ndarray:
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def _rotate(quat: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``quat`` (..., 4)."""
    u, w = quat[..., :3], quat[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def _rot2(theta: np.ndarray, v: np.ndarray) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    out = np.empty(v.shape)
    v0, v1 = v[..., 0], v[..., 1]
    np.subtract(c * v0, s * v1, out=out[..., 0])
    np.add(s * v0, c * v1, out=out[..., 1])
    return out


def _planar(base0, h, vb, vm) -> np.ndarray:
    K = len(h)
    out = np.empty((K + 1, 3))             # [p, th]; the sums as base0 + [0, cumsum(...)]
    out[0] = 0.0
    w1, wm = vb[:-1, 2], vm[:, 2]
    np.add.accumulate(h / 6 * (w1 + 4 * wm + vb[1:, 2]), out=out[1:, 2])
    out[:, 2] += base0[2]
    # the angles of the rotations: the stages' relative to the step's start, h/2 w1, h/2 wm,
    # h wm (k2, k3, k4), then the step's start angle; cos and sin of all at once
    ang = np.empty((4, K))
    half = h / 2
    np.multiply(half, w1, out=ang[0])
    np.multiply(half, wm, out=ang[1])
    np.multiply(h, wm, out=ang[2])
    ang[3] = out[:-1, 2]
    c, s = np.cos(ang), np.sin(ang)
    x, y = np.empty((3, K)), np.empty((3, K))   # the vectors the stage angles turn
    x[:2], y[:2] = vm[:, 0], vm[:, 1]
    x[2], y[2] = vb[1:, 0], vb[1:, 1]
    rx, ry = c[:3] * x - s[:3] * y, s[:3] * x + c[:3] * y
    h6 = h / 6
    dx = h6 * (((vb[:-1, 0] + 2 * rx[0]) + 2 * rx[1]) + rx[2])
    dy = h6 * (((vb[:-1, 1] + 2 * ry[0]) + 2 * ry[1]) + ry[2])
    np.add.accumulate(c[3] * dx - s[3] * dy, out=out[1:, 0])
    np.add.accumulate(s[3] * dx + c[3] * dy, out=out[1:, 1])
    out[:, :2] += base0[:2]
    return out


def _spatial(base0, h, vb, vm) -> np.ndarray:
    K = len(h)
    one = np.tile([0.0, 0.0, 0.0, 1.0], (K, 1))
    pure = (lambda w: np.concatenate([0.5 * w, np.zeros((len(w), 1))], axis=1))
    O1, Om, O4 = pure(vb[:-1, 3:6]), pure(vm[:, 3:6]), pure(vb[1:, 3:6])
    hh = h[:, None]
    s2 = _unit(one + hh / 2 * O1)
    k2 = _qmul(s2, Om)
    s3 = _unit(one + hh / 2 * k2)
    k3 = _qmul(s3, Om)
    s4 = _unit(one + hh * k3)
    k4 = _qmul(s4, O4)
    phi = _unit(one + hh / 6 * (O1 + 2 * k2 + 2 * k3 + k4))
    d = hh / 6 * (vb[:-1, :3] + 2 * _rotate(s2, vm[:, :3]) + 2 * _rotate(s3, vm[:, :3])
                  + _rotate(s4, vb[1:, :3]))
    quats = _composed(base0[3:7] / np.linalg.norm(base0[3:7]), phi)
    p = base0[:3] + np.concatenate([[np.zeros(3)], np.cumsum(_rotate(quats[:-1], d), axis=0)])
    out = np.column_stack([p, quats])
    out[0] = base0                         # the start pose as given (as integrate_base)
    return out


def _composed(q0: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """The unit quaternions ``q_0, q_0 phi_0, (q_0 phi_0) phi_1, ...``, each product normalised
    (xyzw layout; ``q0`` unit, shape (4,), ``phi`` the steps' increments, shape (K, 4)): the only
    sequential part of the spatial RK4, in Python floats (a numpy call per step costs more than
    the arithmetic at these sizes; the same products as :func:`_qmul`, to the bit,
    tests/test_base_motion.py). Shape (K + 1, 4)."""
    out = [q0.tolist()]
    ax, ay, az, aw = out[0]
    for bx, by, bz, bw in phi.tolist():
        x = aw * bx + bw * ax + ay * bz - az * by
        y = aw * by + bw * ay + az * bx - ax * bz
        z = aw * bz + bw * az + ax * by - ay * bx
        w = aw * bw - ax * bx - ay * by - az * bz
        n = math.sqrt(x * x + y * y + z * z + w * w)
        ax, ay, az, aw = x / n, y / n, z / n, w / n
        out.append([ax, ay, az, aw])
    return np.array(out)


def integrate_twists(robot: Robot, base0, h, vb, vb_mid) -> np.ndarray:
    """Classical RK4 of the base pose driven by a known LOCAL twist (vectorised; the scheme of
    :func:`ffplan.planner.model.simulate.integrate_base`).

    Args:
        base0: start pose. Shape (3,) or (7,).
        h: step sizes [s], scalar or shape (K-1,).
        vb: twists at the K nodes, shape (K, nb); vb_mid: at the step midpoints, shape (K-1, nb).

    Returns:
        Base poses at the nodes. Shape (K, 3|7).
    """
    vb, vb_mid = np.asarray(vb, dtype=float), np.asarray(vb_mid, dtype=float)
    h = np.asarray(h, dtype=float)
    if h.shape != (len(vb) - 1,):
        h = np.broadcast_to(h, (len(vb) - 1,)).astype(float)
    base0 = np.asarray(base0, dtype=float)
    return _planar(base0, h, vb, vb_mid) if robot.planar else _spatial(base0, h, vb, vb_mid)


def _halve(grid: np.ndarray) -> np.ndarray:
    out = np.empty(2 * len(grid) - 1)
    out[::2] = grid
    out[1::2] = 0.5 * (grid[:-1] + grid[1:])
    return out


def _pose_error(robot: Robot, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-row max of the position difference [m] and the attitude angle between poses [rad]."""
    nlin = 2 if robot.planar else 3
    dp = np.abs(a[:, :nlin] - b[:, :nlin]).max(axis=1)
    if robot.planar:
        return np.maximum(dp, np.abs(a[:, 2] - b[:, 2]))
    qa, qb = a[:, 3:7], b[:, 3:7] * np.sign(np.sum(a[:, 3:7] * b[:, 3:7], axis=1, keepdims=True))
    ang = 4.0 * np.arctan2(np.linalg.norm(qa - qb, axis=1), np.linalg.norm(qa + qb, axis=1))
    return np.maximum(dp, ang)


@dataclass
class _Level:
    """One grid's RK4 (:func:`_on_grid`): the grid [s] shape (M,), the stage times (nodes and
    midpoints of the halved grid) [s] shape (4M-3,), their base twists shape (4M-3, nb), and
    the poses on the halved grid shape (2M-1, 3|7)."""

    grid: np.ndarray
    stages: np.ndarray
    vb: np.ndarray
    fine: np.ndarray


def _stage_twists(robot: Robot, t_knots, q, qd, stages: np.ndarray, prev: _Level | None,
                  states=None) -> np.ndarray:
    """Base twists at ``stages`` [s] (sorted): those at a stage time of ``prev`` (the coarser
    level) are its own, the others from pinocchio (each sample's twist depends on its time
    alone, so the result equals the twists of all the stages); the joint states of the others
    are ``states`` (:func:`zero_momentum_motion`) when its times are theirs, else the
    Hermite interpolant's. Shape (len(stages), nb)."""
    vb = np.empty((len(stages), robot.nb))
    halved = (prev is not None and len(stages) == 2 * len(prev.stages) - 1
              and np.array_equal(stages[::2], prev.stages))
    if halved:                                   # prev's stages halved (no output times): every other
        new = slice(1, None, 2)
        vb[::2] = prev.vb
    else:
        known = np.zeros(len(stages), dtype=bool)
        if prev is not None:
            i = np.clip(np.searchsorted(prev.stages, stages), 0, len(prev.stages) - 1)
            known = prev.stages[i] == stages
            vb[known] = prev.vb[i[known]]
        new = ~known if known.any() else slice(None)
    times = stages[new]
    if len(times):
        if states is not None and np.array_equal(states[0], times):
            qq, qqd = states[1], states[2]
        else:
            qq, qqd, _ = hermite(t_knots, q, qd, times)
        vb[new] = base_twists(robot, qq, qqd)
    return vb


def _on_grid(robot: Robot, t_knots, q, qd, base0, grid, prev: _Level | None = None, states=None):
    """``(level, error estimate per grid point)``: RK4 on ``grid`` and on the grid halved (its
    twists are a subset of the halved grid's), Richardson's estimate.  ``prev``: the level
    before (its twists are reused where the stage times agree; its halved-grid poses are the
    coarse result when ``grid`` is its halved grid); ``states``: as :func:`_stage_twists`."""
    fine = _halve(grid)
    stages = _halve(fine)                        # nodes and midpoints of the halved grid
    vb = _stage_twists(robot, t_knots, q, qd, stages, prev, states)
    b_fine = integrate_twists(robot, base0, fine[1:] - fine[:-1], vb[::2], vb[1::2])
    if prev is not None and np.array_equal(grid, _halve(prev.grid)):
        b_coarse = prev.fine                     # the same RK4 on the same twists
    else:
        b_coarse = integrate_twists(robot, base0, grid[1:] - grid[:-1], vb[::4], vb[2::4])
    est = _pose_error(robot, b_fine[::2], b_coarse) / RICHARDSON
    return _Level(grid, stages, vb, b_fine), est


def refined_grid(t_knots, substeps: int, t_out=None) -> np.ndarray:
    """Each knot interval in ``substeps`` equal steps, refined by the times ``t_out`` (times within
    :data:`SNAP_REL` of a grid point replace it). Shape (M,)."""
    tk = np.asarray(t_knots, dtype=float)
    if substeps == 1:                      # the knots (as tk[:-1] + 0 (tk[1:] - tk[:-1]) gives them)
        grid = np.empty(len(tk))
        np.add(tk[:-1], 0.0, out=grid[:-1])
        grid[-1] = tk[-1]
    else:
        f = np.arange(substeps) / substeps
        grid = np.append((tk[:-1, None] + f[None, :] * (tk[1:] - tk[:-1])[:, None]).ravel(), tk[-1])
    if t_out is None:
        return grid
    tt = np.unique(np.asarray(t_out, dtype=float))
    tol = SNAP_REL * max(1.0, abs(float(tk[-1])))
    i = np.clip(np.searchsorted(tt, grid), 0, len(tt) - 1)
    j = np.clip(i - 1, 0, len(tt) - 1)
    near = np.minimum(np.abs(tt[i] - grid), np.abs(tt[j] - grid)) < tol
    return np.union1d(grid[~near], tt)


def even_times(t_knots, per_interval: int) -> np.ndarray:
    """``per_interval`` evenly spaced times in each knot interval and the last knot [s]; a
    power of two >= 4 by halving the intervals, so that they are the stage times of
    :func:`zero_momentum_motion` (without output times, from one step per interval) at
    ``per_interval / 4`` steps per interval, to the bit. Shape (N per_interval + 1,)."""
    tk = np.asarray(t_knots, dtype=float)
    m = int(per_interval)
    if m < 4 or m & (m - 1):
        return refined_grid(tk, m)
    out = tk
    while len(out) < m * (len(tk) - 1) + 1:
        out = _halve(out)
    return out


@dataclass
class BaseMotion:
    """Result of :func:`zero_momentum_motion`.

    Attributes:
        t: the integration grid [s] (knots, ``substeps`` steps per interval, the output times).
            Shape (M,).
        base: base poses on the grid. Shape (M, 3|7).
        substeps: RK4 steps per knot interval of the result (twice the grid's: the result is
            the halved-step one).
        error: the largest error estimate on the grid [m, rad].
    """

    t: np.ndarray
    base: np.ndarray
    substeps: int
    error: float

    def at(self, t) -> np.ndarray:
        """Poses at grid times ``t`` (each within :data:`SNAP_REL` of a grid point). Shape (K, 3|7)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        M, K = len(self.t), len(t)
        if K > 1 and (M - 1) % (K - 1) == 0 and np.array_equal(self.t[::(M - 1) // (K - 1)], t):
            return self.base[::(M - 1) // (K - 1)].copy()    # every m-th grid point (the knots of a grid)
        i = np.clip(np.searchsorted(self.t, t), 1, len(self.t) - 1)
        i = np.where(np.abs(self.t[i - 1] - t) < np.abs(self.t[i] - t), i - 1, i)
        return self.base[i]


def zero_momentum_motion(robot: Robot, t_knots, q, qd, base0, *, t_out=None,
                         tol: float = INTEGRATION_TOL, substeps: int = 1,
                         max_substeps: int = MAX_SUBSTEPS, states=None) -> BaseMotion:
    """The base motion of a joint trajectory under zero momentum, error-controlled (module doc).

    Args:
        t_knots: knot times [s]. Shape (N+1,).
        q, qd: joint knots [rad], [rad/s]. Shape (N+1, n).
        base0: base pose at ``t_knots[0]``. Shape (3,) or (7,).
        t_out: times inside the span that must be grid points [s]. Shape (K,).
        tol: target of the error estimate [m, rad].
        substeps: steps per knot interval to start with (doubled while the estimate exceeds tol).
        states: ``(t, q, qd)``, the knots' :func:`~ffplan.planner.model.simulate.hermite`
            interpolant already evaluated at times ``t`` [s] (shapes (K,), (K, n), (K, n)); used
            as the joint states of a level's new stage times when these are ``t`` exactly (the
            caller's check samples :func:`even_times` ``(t_knots, 4 substeps)`` are the first
            level's stage times), instead of interpolating them again.
    """
    tk = np.asarray(t_knots, dtype=float)
    base0 = np.asarray(base0, dtype=float)
    m = max(1, int(substeps))
    level = None
    while True:
        grid = _halve(level.grid) if level is not None and t_out is None else refined_grid(tk, m, t_out)
        level, est = _on_grid(robot, tk, q, qd, base0, grid, level, states)
        err = float(est.max()) if len(est) else 0.0
        if err <= tol or 2 * m > max_substeps:
            break
        m *= 2
    if err > tol:
        log.info("base motion: error estimate %.2e > %.2e at %d steps per interval", err, tol, m)
    return BaseMotion(t=grid, base=level.fine[::2], substeps=2 * m, error=err)
