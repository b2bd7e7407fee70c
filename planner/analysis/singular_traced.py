"""Singular curves of a planar robot by continuation (2-row J*: the singular set is 1-D for any n).

Seeds as in the sampling method (low-``sigma_min`` samples, stratified by radius,
projected onto the zero set of the maximal minors), then predictor-corrector
continuation along each curve — tangent = null vector of the minors' Jacobian,
minimum-norm Newton correction — in both directions until the curve closes, leaves
the joint box (it then ends on the face where it leaves) or ``max_steps`` steps of
``step`` [rad] are made.  Full-turn joints are periodic.
"""
from __future__ import annotations

import numpy as np

from ffplan.planner.analysis.jacobians import jacobian, joint_box, maximal_minors
from ffplan.planner.analysis.singular_set import BOX_TOL, SINGULAR_TOL, SingularSet
from ffplan.planner.analysis.vm import VirtualManipulator
from ffplan.planner.analysis.zero_set import project_to_zero_set
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import Robot

__all__ = ["stratified_seeds", "traced_singular_set"]


def stratified_seeds(R, s, count, bins: int = 8) -> list[int]:
    """Indices of the lowest-``s`` samples in each of ``bins`` radius strata, round robin."""
    edges = np.quantile(R, np.linspace(0, 1, bins + 1))
    strata = [np.flatnonzero((R >= a) & (R <= b)) for a, b in zip(edges[:-1], edges[1:])]
    strata = [st[np.argsort(s[st])] for st in strata]
    out: list[int] = []
    k = 0
    while len(out) < min(count, len(R)) and any(k < len(st) for st in strata):
        out += [int(st[k]) for st in strata if k < len(st) and int(st[k]) not in out]
        k += 1
    return out[:count]


class _Tracer:
    """The zero set of the scaled maximal minors in a (partly periodic) joint box."""

    def __init__(self, robot, rows, kind, lo, hi, scale, step):
        self.robot, self.rows, self.kind = robot, rows, kind
        self.lo, self.hi, self.scale, self.step = lo, hi, scale, step
        self.n = robot.n
        self.periodic = np.isclose(hi - lo, 2 * np.pi)

    def res(self, x):
        return maximal_minors(jacobian(self.robot, x, self.rows, self.kind)) / self.scale

    def dres(self, x, h=1e-7):
        cols = []
        for k in range(self.n):
            e = np.zeros(self.n)
            e[k] = h
            cols.append((self.res(x + e) - self.res(x - e)) / (2 * h))
        return np.column_stack(cols)

    def wrap(self, x):
        y = x.copy()
        p = self.periodic
        y[p] = (y[p] + np.pi) % (2 * np.pi) - np.pi
        return y

    def dist(self, a, b):
        d = np.abs(np.asarray(a) - np.asarray(b))
        d = np.where(self.periodic, np.minimum(d, 2 * np.pi - d), d)
        return np.linalg.norm(d, axis=-1)

    def correct(self, x):
        """Minimum-norm Newton onto the zero set: ``(x, converged)``."""
        for _ in range(10):
            r = self.res(x)
            if float(r @ r) < 1e-26:
                return x, True
            x = x - np.linalg.pinv(self.dres(x), rcond=1e-9) @ r
        r = self.res(x)
        return x, bool(float(r @ r) < 1e-22)

    def tangent(self, x):
        _, _, vt = np.linalg.svd(self.dres(x))
        return vt[-1]

    def outside(self, x):
        return bool(np.any(((x < self.lo - BOX_TOL) | (x > self.hi + BOX_TOL)) & ~self.periodic))

    def face_point(self, x, xc):
        """The curve's crossing of the box face between ``x`` (inside) and ``xc`` (outside):
        the coordinate that leaves first is fixed on its bound, Newton on the others."""
        d = xc - x
        t_best, k_best, b_best = 2.0, -1, 0.0
        for k in np.flatnonzero(~self.periodic):
            for b in (self.lo[k], self.hi[k]):
                if d[k] != 0 and (xc[k] - b) * (x[k] - b) < 0:
                    t = (b - x[k]) / d[k]
                    if t < t_best:
                        t_best, k_best, b_best = t, k, b
        if k_best < 0:
            return None
        y = x + t_best * d
        free = np.arange(self.n) != k_best
        for _ in range(20):
            y[k_best] = b_best
            r = self.res(y)
            if float(r @ r) < 1e-26:
                break
            y[free] -= np.linalg.pinv(self.dres(y)[:, free], rcond=1e-9) @ r
        y[k_best] = b_best
        r = self.res(y)
        if float(r @ r) >= 1e-22 or self.outside(y) or self.dist(y, x) > 2 * self.step:
            return None
        return self.wrap(y)

    def branch(self, x0, direction: float, max_steps: int):
        """Points along the curve from ``x0`` in one direction: ``(points, closed)``."""
        pts = [x0]
        t = direction * self.tangent(x0)
        h = step = self.step
        x = x0
        for it in range(max_steps):
            xc, ok = self.correct(x + h * t)
            if not ok or not (0.25 * h < self.dist(xc, x) < 2 * h):    # diverged or stalled
                h *= 0.5
                if h < 1e-4:
                    break
                continue
            if self.outside(xc):                 # the curve leaves the box: end on its face
                xb = self.face_point(x, xc)
                if xb is not None:
                    pts.append(xb)
                break
            xc = self.wrap(xc)
            tn = self.tangent(xc)
            if tn @ t < 0:
                tn = -tn
            x, t = xc, tn
            pts.append(x)
            h = min(step, 1.5 * h)
            if it > 5 and self.dist(x, x0) < 0.75 * step:
                return pts, True
        return pts, False

    def curve(self, x0, max_steps: int) -> np.ndarray:
        """The whole curve through ``x0`` (both directions unless it closes). Shape (K, n)."""
        forward, closed = self.branch(x0, 1.0, max_steps)
        if closed:
            return np.array(forward[::-1])
        backward, _ = self.branch(x0, -1.0, max_steps)
        return np.array(forward[::-1] + backward[1:])


def _segments(tracer: _Tracer, curves, step: float) -> list[tuple[int, int]]:
    """Index pairs of consecutive curve points closer than ``3 step`` (joined pieces)."""
    segs, off = [], 0
    for c in curves:
        for i in range(len(c) - 1):
            if tracer.dist(c[i], c[i + 1]) < 3 * step:
                segs.append((off + i, off + i + 1))
        off += len(c)
    return segs


def traced_singular_set(robot: Robot, rows: str, kind: str, n_samples: int, n_refine: int,
                        seed: int, joint_range: str, step: float = 0.02,
                        max_steps: int = 4000) -> SingularSet:
    """The singular curves through the seeds (module docstring). Components are curves."""
    rng = np.random.default_rng(seed)
    lo, hi = joint_box(robot, joint_range)
    n = robot.n
    ff = kind == "dynamic"
    Q = rng.uniform(lo, hi, size=(n_samples, n))
    s0 = np.array([mo.sigma_min(robot, qq, free_floating=ff, rows=rows) for qq in Q])
    tr = _Tracer(robot, rows, kind, lo, hi, max(float(np.median(s0)), 1e-12), step)
    vm = VirtualManipulator.from_robot(robot)
    curves = []
    all_pts = np.zeros((0, n))
    rejected = 0
    for k in stratified_seeds(vm.radius(Q), s0, n_refine):
        x0, ok = tr.correct(project_to_zero_set(tr.res, Q[k], lo, hi))
        # the unbounded Newton polish may leave the box: such a seed is not a point of the
        # singular set inside the box (the parts inside are reached from other seeds)
        if not ok or tr.outside(x0) or mo.sigma_min(robot, x0, free_floating=ff, rows=rows) >= SINGULAR_TOL:
            rejected += ok and tr.outside(x0)
            continue
        x0 = tr.wrap(x0)
        if len(all_pts) and tr.dist(all_pts, x0).min() < 3 * step:
            continue
        curves.append(tr.curve(x0, max_steps))
        all_pts = np.vstack([all_pts] + curves[-1:])
    q = np.vstack(curves) if curves else np.zeros((0, n))
    comp = np.concatenate([np.full(len(c), i) for i, c in enumerate(curves)]).astype(int) \
        if curves else np.zeros(0, dtype=int)
    radius = vm.radius(q) if len(q) else np.zeros(0)
    idx = np.linspace(0, len(q) - 1, min(len(q), 200)).astype(int) if len(q) else []
    smax = max((mo.sigma_min(robot, q[i], free_floating=ff, rows=rows) for i in idx), default=0.0)
    return SingularSet(robot_name=robot.name, rows=rows, kind=kind, method="continuation",
                       q=q, radius=radius, component=comp,
                       segments=np.array(_segments(tr, curves, step), dtype=int).reshape(-1, 2),
                       sigma_max=float(smax),
                       resolution={"samples": int(n_samples), "seeds": int(n_refine),
                                   "curves": len(curves), "step_rad": step, "seed": int(seed),
                                   "joint_range": joint_range,
                                   "seeds_outside_box": int(rejected)})
