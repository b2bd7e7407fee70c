"""Singular set of a two-joint robot with a square Jacobian: the zero set of ``det J`` on a grid.

The determinant is evaluated on :func:`ffplan.planner.analysis.jacobians.jacobian_grid`'s
nodes; every grid edge where it changes sign holds a root, refined by bracketing
(:func:`ffplan.planner.analysis.zero_set.find_root`) to machine precision; marching
squares joins the roots of each cell into curve segments (a saddle cell is resolved
by the value at its centre) and union-find labels the curves.  Finally the points of
extreme radius of every curve slide along it to the true extremes of ``R(q)``, so the
PDW interval ends do not depend on the grid resolution.  A full-turn axis is
periodic (its last node neighbours the first).
"""
from __future__ import annotations

import numpy as np

from ffplan.planner.analysis.jacobians import (
    JacobianGrid,
    jacobian,
    jacobian_grid,
    joint_box,
    maximal_minors,
)
from ffplan.planner.analysis.singular_set import SingularSet
from ffplan.planner.analysis.vm import VirtualManipulator
from ffplan.planner.analysis.zero_set import find_root, slide_extreme
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import Robot, wrap_angle

__all__ = ["grid_singular_set"]


class _UnionFind:
    def __init__(self, n):
        self.p = list(range(n))

    def find(self, a):
        while self.p[a] != a:
            self.p[a] = self.p[self.p[a]]
            a = self.p[a]
        return a

    def union(self, a, b):
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            self.p[rb] = ra


class _EdgeRoots:
    """Roots of ``det J`` on the sign-changing edges of a :class:`JacobianGrid`.

    An edge is ``(d, i, j)``: from node ``(i, j)`` along q1 (d = 0) or q2 (d = 1).
    ``index[edge]`` is the position of its root in ``points``.
    """

    def __init__(self, g: JacobianGrid, f_at):
        self.g, self.f_at = g, f_at
        self.axes = (g.q1, g.q2)
        self.sizes = g.det.shape
        self.index: dict = {}
        self.points: list = []

    def nxt(self, d, i):
        """Index after i on axis d, or None at a non-periodic end."""
        if i + 1 < self.sizes[d]:
            return i + 1
        return 0 if self.g.periodic[d] else None

    def coord(self, d, i, after):
        """Coordinate of node ``after`` (the neighbour of node i on axis d), unwrapped."""
        x = self.axes[d][after]
        return x + 2 * np.pi if after < i else x

    def root(self, key):
        """Index of the root on edge ``key`` (found on first use)."""
        if key in self.index:
            return self.index[key]
        g, F = self.g, self.g.det
        d, i, j = key
        if d == 0:
            i2 = self.nxt(0, i)
            t = find_root(lambda x: self.f_at((x, g.q2[j])), g.q1[i], self.coord(0, i, i2),
                          F[i, j], F[i2, j])
            p = (float(wrap_angle(t)) if g.periodic[0] else t, g.q2[j])
        else:
            j2 = self.nxt(1, j)
            t = find_root(lambda x: self.f_at((g.q1[i], x)), g.q2[j], self.coord(1, j, j2),
                          F[i, j], F[i, j2])
            p = (g.q1[i], float(wrap_angle(t)) if g.periodic[1] else t)
        self.index[key] = len(self.points)
        self.points.append(p)
        return self.index[key]

    def find_all(self, pos):
        """Roots on every edge whose end nodes differ in the sign mask ``pos``."""
        n1, n2 = self.sizes
        for i in range(n1):
            i2 = self.nxt(0, i)
            for j in range(n2):
                if i2 is not None and pos[i, j] != pos[i2, j]:
                    self.root((0, i, j))
                j2 = self.nxt(1, j)
                if j2 is not None and pos[i, j] != pos[i, j2]:
                    self.root((1, i, j))

    def segments(self, pos) -> list[tuple[int, int]]:
        """Marching squares: the curve pieces of every cell as pairs of root indices."""
        g, ix = self.g, self.index
        segs = []
        n1, n2 = self.sizes
        for i in range(n1):
            i2 = self.nxt(0, i)
            if i2 is None:
                continue
            for j in range(n2):
                j2 = self.nxt(1, j)
                if j2 is None:
                    continue
                # cell edges in cyclic order: bottom, right, top, left
                e = [(0, i, j), (1, i2, j), (0, i, j2), (1, i, j)]
                cross = [k for k in e if k in ix]
                if len(cross) == 2:
                    segs.append((ix[cross[0]], ix[cross[1]]))
                elif len(cross) == 4:          # saddle: decide by the value at the cell centre
                    c = (0.5 * (g.q1[i] + self.coord(0, i, i2)), 0.5 * (g.q2[j] + self.coord(1, j, j2)))
                    if (self.f_at(c) >= 0) == pos[i, j]:
                        segs += [(ix[e[0]], ix[e[1]]), (ix[e[2]], ix[e[3]])]
                    else:
                        segs += [(ix[e[0]], ix[e[3]]), (ix[e[1]], ix[e[2]])]
        return segs


def _components(n_points: int, segs) -> np.ndarray:
    """Connected-component labels 0..C-1 of points joined by ``segs``. Shape (n_points,)."""
    uf = _UnionFind(n_points)
    for a, b in segs:
        uf.union(a, b)
    labels = np.array([uf.find(k) for k in range(n_points)], dtype=int)
    comp = np.unique(labels, return_inverse=True)[1] if len(labels) else labels
    return np.asarray(comp, dtype=int).reshape(-1)


def _slide_to_extremes(vm: VirtualManipulator, f_at, q, comp, lo, hi):
    """Add, per component, its points of smallest and largest R slid along the curve to the
    true extremes of R. Returns ``(q, comp, radius)``."""
    radius = vm.radius(q) if len(q) else np.zeros(0)
    extra_q, extra_c = [], []
    for c in np.unique(comp):
        idx = np.flatnonzero(comp == c)
        for sign, k in ((-1.0, idx[np.argmin(radius[idx])]), (1.0, idx[np.argmax(radius[idx])])):
            x = slide_extreme(lambda z: float(vm.radius(z)), f_at, q[k], sign, lo, hi)
            if x is not None:
                extra_q.append(x)
                extra_c.append(c)
    if extra_q:
        q = np.vstack([q, extra_q])
        comp = np.concatenate([comp, extra_c]).astype(int)
        radius = vm.radius(q)
    return q, comp, radius


def grid_singular_set(robot: Robot, rows: str, kind: str, n_grid: int, joint_range: str,
                      grid: JacobianGrid | None = None) -> SingularSet:
    """Zero set of ``det J`` on the grid (module docstring); ``grid`` reuses an evaluated one."""
    g = grid if grid is not None else jacobian_grid(robot, n_grid, rows, kind, joint_range)
    pos = g.det >= 0

    def f_at(x):
        return maximal_minors(jacobian(robot, x, rows, kind))[0]

    edges = _EdgeRoots(g, f_at)
    edges.find_all(pos)
    segs = edges.segments(pos)
    q = np.array(edges.points, dtype=float).reshape(-1, 2)
    comp = _components(len(edges.points), segs)
    lo, hi = joint_box(robot, joint_range)
    q, comp, radius = _slide_to_extremes(VirtualManipulator.from_robot(robot), f_at, q, comp, lo, hi)
    ff = kind == "dynamic"
    smax = max((mo.sigma_min(robot, qq, free_floating=ff, rows=rows) for qq in q), default=0.0)
    n1, n2 = g.det.shape
    return SingularSet(robot_name=robot.name, rows=rows, kind=kind, method="grid+root", q=q,
                       radius=radius, component=comp,
                       segments=np.array(segs, dtype=int).reshape(-1, 2), sigma_max=float(smax),
                       resolution={"grid": [int(n1), int(n2)], "joint_range": joint_range,
                                   "periodic": [bool(x) for x in g.periodic],
                                   "step_rad": [float(g.q1[1] - g.q1[0]), float(g.q2[1] - g.q2[0])]})
