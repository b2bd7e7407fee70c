"""Dynamic singularities, Path Dependent and Path Independent Workspaces (paper Sec. VI-F).

* A configuration ``q`` is *dynamically singular* when the generalized
  Jacobian ``J*(q)`` (eq. 20-21, :func:`ffplan.planner.model.momentum.generalized_jacobian`)
  loses rank: ``sigma_min(J*) = 0`` (eq. 23).  Because ``J*`` contains the
  momentum map, these configurations depend on the masses and inertias and
  differ from the fixed-base singular set (``J_q`` rank loss; planar2:
  ``q2 = 0, pi``).
* Rank loss is found as the common zeros of the *maximal minors* of the
  Jacobian (its determinant when square):

  - two joints (planar2): the determinant on a grid over the joint limits,
    sign changes on grid edges refined by bracketing root finding
    (:func:`find_root`) to machine precision, joined into curves by
    marching squares;
  - otherwise: seeded random samples within the joint limits, the ones with
    the smallest ``sigma_min`` projected onto the singular set by a bounded
    Levenberg-Marquardt iteration on the minors (:func:`project_to_zero_set`)
    and kept if ``sigma_min < SINGULAR_TOL`` there.

  (Plain numpy: scipy is not a dependency of ffplan.)

* ``R(q) = |p_E - c|`` (the VM's reach, :meth:`VirtualManipulator.radius`)
  does not depend on the base attitude, so every singular configuration
  marks a shell ``R = R(q_s)`` about the CM.  PDW = union of the radius
  intervals ``[R_min, R_max]`` of the singular set's components; PIW =
  reachable radii minus the PDW widened by ``margin``.

:func:`analyze_workspace` returns a :class:`PIWResult` (cached in the process
and on disk, see :func:`cache_dir`) whose :meth:`PIWResult.in_piw` is a pure
interval test for seed paths.  :func:`planning_piw` is the one PIW the planner,
the seeds and the case generator use (joint range of the problem's limits).

Every search keeps its singular points inside :func:`joint_box` (the
continuation ends a curve on the face where it leaves the box; a point a
Newton polish moved outside is dropped), so the PDW of ``joint_range="limits"``
holds only shells of configurations inside the URDF limits.
"""
from __future__ import annotations

import bisect
import hashlib
import itertools
import json
import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ffplan.planner.model import momentum as mo
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model import robot as robot_mod
from ffplan.planner.model.robot import Robot
from ffplan.planner.analysis import vm as vm_mod
from ffplan.planner.analysis.vm import VirtualManipulator

log = logging.getLogger(__name__)

SINGULAR_TOL = 1e-6      # sigma_min(J*) below which a refined point counts as singular [m/rad]
BOX_TOL = 1e-12          # a singular point may exceed the joint box by this much [rad]
ROWS = ("position", "full")
KINDS = ("dynamic", "fixed-base")
JOINT_RANGES = ("full", "limits")


def joint_box(robot: Robot, joint_range: str = "full") -> tuple[np.ndarray, np.ndarray]:
    """The joint-space box searched: ``(lower, upper)``, each shape (n,).

    ``"limits"``: the URDF limits.  ``"full"``: every revolute joint over
    ``[-pi, pi]`` (prismatic joints keep their limits).  The PIW guarantee
    (no dynamic singularity along a path in the PIW) holds for any motion only
    if every configuration that motion can visit was searched; free-floating
    resolved-rate motion is not confined to the joint limits, hence the
    default "full".
    """
    if joint_range not in JOINT_RANGES:
        raise InvalidRequestError(f"unknown joint range {joint_range!r}", field="joint_range",
                                  value=joint_range, allowed=" | ".join(JOINT_RANGES))
    lo, hi = robot.lower.copy(), robot.upper.copy()
    if joint_range == "full":
        m = robot.model
        for i in range(robot.n):
            if m.joints[i + 2].shortname().startswith(("JointModelR", "JointModelRevolute")):
                lo[i], hi[i] = -np.pi, np.pi
    return lo, hi


# --- small numerics (no scipy) ------------------------------------------------------
def find_root(f, a: float, b: float, fa: float | None = None, fb: float | None = None,
              xtol: float = 1e-14, maxiter: int = 200) -> float:
    """A root of ``f`` in ``[a, b]`` with ``f(a) f(b) <= 0`` (Illinois regula falsi + bisection)."""
    fa = f(a) if fa is None else fa
    fb = f(b) if fb is None else fb
    if fa == 0:
        return a
    if fb == 0:
        return b
    if (fa > 0) == (fb > 0):
        raise ValueError("find_root: no sign change on the bracket")
    side = 0
    for it in range(maxiter):
        if abs(b - a) <= xtol * (1 + abs(a) + abs(b)):
            break
        c = (a * fb - b * fa) / (fb - fa) if it % 4 != 3 else 0.5 * (a + b)
        if not (min(a, b) < c < max(a, b)):
            c = 0.5 * (a + b)
        fc = f(c)
        if fc == 0:
            return c
        if (fc > 0) == (fb > 0):
            b, fb = c, fc
            if side == -1:
                fa *= 0.5
            side = -1
        else:
            a, fa = c, fc
            if side == 1:
                fb *= 0.5
            side = 1
    return a if abs(fa) < abs(fb) else b


def project_to_zero_set(res, x0, lower, upper, maxiter: int = 60, h: float = 1e-7,
                        tol: float = 1e-15) -> np.ndarray:
    """Bounded Levenberg-Marquardt on ``res(x) -> (C,)`` from ``x0`` (finite-difference Jacobian).

    Returns the last iterate (inside ``[lower, upper]``); the caller checks the residual.
    """
    x = np.clip(np.asarray(x0, dtype=float), lower, upper)
    r = res(x)
    f = float(r @ r)
    lam = 1e-3
    n = len(x)
    for _ in range(maxiter):
        if f < tol:
            break
        Jr = np.empty((len(r), n))
        for k in range(n):
            e = np.zeros(n)
            e[k] = h
            Jr[:, k] = (res(np.clip(x + e, lower - 1, upper + 1)) - r) / h
        g = Jr.T @ r
        JtJ = Jr.T @ Jr
        improved = False
        for _ in range(12):
            A = JtJ + lam * (np.diag(np.diag(JtJ)) + 1e-12 * np.eye(n))
            try:
                dx = -np.linalg.lstsq(A, g, rcond=None)[0]
            except np.linalg.LinAlgError:
                break
            xn = np.clip(x + dx, lower, upper)
            rn = res(xn)
            fn = float(rn @ rn)
            if fn < f:
                x, r, f = xn, rn, fn
                lam = max(lam / 3, 1e-12)
                improved = True
                break
            lam *= 4
        if not improved:
            break
    return x


def newton_to_zero_set(res, x0, lower, upper, maxiter: int = 25, h: float = 1e-7,
                       tol: float = 1e-28) -> np.ndarray:
    """Minimum-norm Gauss-Newton on ``res(x) -> (C,)`` inside ``[lower, upper]`` from ``x0``.

    Active set: a coordinate on a bound whose step points outwards is frozen and the
    step recomputed on the others; backtracking on ``|res|^2``; stops when the residual
    stalls (less than a halving over 5 iterations).  Returns the last iterate (in the box);
    the caller checks the residual.  (Complements :func:`project_to_zero_set`, whose damped
    steps stall on the underdetermined systems of the radius sweep.)
    """
    x = np.clip(np.asarray(x0, dtype=float), lower, upper)
    n = len(x)
    r = res(x)
    f = float(r @ r)
    hist = [f]
    for it in range(maxiter):
        if f < tol:
            break
        D = np.empty((len(r), n))
        for k in range(n):
            e = np.zeros(n)
            e[k] = h
            D[:, k] = (res(x + e) - r) / h
        free = np.ones(n, dtype=bool)
        for _ in range(n):
            dx = np.zeros(n)
            if free.any():
                dx[free] = -np.linalg.pinv(D[:, free], rcond=1e-10) @ r
            out = free & (((x <= lower) & (dx < 0)) | ((x >= upper) & (dx > 0)))
            if not out.any():
                break
            free &= ~out
        a, moved = 1.0, False
        while a > 1e-4:
            xn = np.clip(x + a * dx, lower, upper)
            rn = res(xn)
            fn = float(rn @ rn)
            if fn < f:
                x, r, f, moved = xn, rn, fn, True
                break
            a *= 0.5
        if not moved:
            break
        hist.append(f)
        if len(hist) > 5 and f > 0.5 * hist[-6]:
            break
    return x


def bounded_extremum(fun, x0, lower, upper, sign: float = 1.0, maxiter: int = 100,
                     h: float = 1e-7) -> tuple[np.ndarray, float]:
    """Local minimum of ``sign * fun`` in a box by projected gradient descent with backtracking.

    Returns ``(x, fun(x))``.
    """
    x = np.clip(np.asarray(x0, dtype=float), lower, upper)
    fx = sign * fun(x)
    step = 0.1
    n = len(x)
    for _ in range(maxiter):
        g = np.empty(n)
        for k in range(n):
            e = np.zeros(n)
            e[k] = h
            g[k] = (sign * fun(np.clip(x + e, lower, upper + h)) - fx) / h
        moved = False
        while step > 1e-12:
            xn = np.clip(x - step * g, lower, upper)
            fn = sign * fun(xn)
            if fn < fx - 1e-4 * float(g @ (x - xn)) and np.any(xn != x):
                x, fx = xn, fn
                step *= 2
                moved = True
                break
            step *= 0.5
        if not moved:
            break
    return x, sign * fx


# --- Jacobians ------------------------------------------------------------------
def jacobian(robot: Robot, q, rows: str, kind: str = "dynamic") -> np.ndarray:
    """``J*(q)`` (kind "dynamic") or the fixed-base ``J_q`` ("fixed-base"), base frame rows."""
    if kind == "dynamic":
        return mo.generalized_jacobian(robot, q, rows=rows)
    return mo.fixed_base_jacobian(robot, q, rows=rows)


def _check(rows, kind):
    if rows not in ROWS:
        raise InvalidRequestError(f"unknown Jacobian rows {rows!r}", field="rows", value=rows,
                                  allowed=" | ".join(ROWS))
    if kind not in KINDS:
        raise InvalidRequestError(f"unknown singularity kind {kind!r}", field="kind", value=kind,
                                  allowed=" | ".join(KINDS))


def maximal_minors(J: np.ndarray) -> np.ndarray:
    """All k x k minors of J with k = min(J.shape): zero together iff rank(J) < k. Shape (C,)."""
    m, n = J.shape
    if m == n:
        return np.array([np.linalg.det(J)])
    if m < n:
        return np.array([np.linalg.det(J[:, list(c)]) for c in itertools.combinations(range(n), m)])
    return np.array([np.linalg.det(J[list(c), :]) for c in itertools.combinations(range(m), n)])


def sigma_min(robot: Robot, q, rows: str | None = None, kind: str = "dynamic") -> float:
    """Smallest singular value of ``J*`` (or ``J_q``) at ``q`` [m/rad for position rows]."""
    rows = rows or mo.singularity_rows(robot)
    return float(np.linalg.svd(jacobian(robot, q, rows, kind), compute_uv=False)[-1])


@dataclass
class JacobianGrid:
    """``det`` and ``sigma_min`` of a Jacobian over a 2-D joint grid (two-joint robots).

    ``det[i, j]`` and ``sigma[i, j]`` at ``(q1[i], q2[j])``; shapes (n1, n2).
    ``periodic[k]``: axis k spans a full turn; its nodes are then offset by half
    a step from ``-pi`` (so that no node sits on ``q = 0`` or ``q = pi``) and
    the last node neighbours the first.
    """

    q1: np.ndarray
    q2: np.ndarray
    det: np.ndarray
    sigma: np.ndarray
    rows: str
    kind: str
    joint_range: str = "full"
    periodic: tuple = (False, False)


def _axis(lo, hi, n):
    if np.isclose(hi - lo, 2 * np.pi):
        h = 2 * np.pi / n
        return lo + h * (np.arange(n) + 0.5), True
    return np.linspace(lo, hi, n), False


def jacobian_grid(robot: Robot, n_grid: int = 121, rows: str | None = None,
                  kind: str = "dynamic", joint_range: str = "full") -> JacobianGrid:
    """Evaluate the Jacobian of a two-joint robot on an ``n_grid`` x ``n_grid`` grid over
    :func:`joint_box`. ``det`` is the determinant for a square Jacobian, else ``sigma_min``."""
    rows = rows or mo.singularity_rows(robot)
    _check(rows, kind)
    if robot.n != 2:
        raise InvalidRequestError("a joint-plane grid needs a robot with 2 joints", field="robot",
                                  value=robot.name, allowed="robots with n = 2 (planar2)")
    if not (isinstance(n_grid, (int, np.integer)) and n_grid >= 8):
        raise InvalidRequestError("grid size too small", field="n_grid", value=n_grid,
                                  allowed="integer >= 8")
    lo, hi = joint_box(robot, joint_range)
    q1, p1 = _axis(lo[0], hi[0], n_grid)
    q2, p2 = _axis(lo[1], hi[1], n_grid)
    det = np.empty((n_grid, n_grid))
    sig = np.empty((n_grid, n_grid))
    for i, a in enumerate(q1):
        for j, b in enumerate(q2):
            J = jacobian(robot, (a, b), rows, kind)
            s = np.linalg.svd(J, compute_uv=False)
            sig[i, j] = s[-1]
            det[i, j] = maximal_minors(J)[0] if J.shape[0] == J.shape[1] else s[-1]
    return JacobianGrid(q1=q1, q2=q2, det=det, sigma=sig, rows=rows, kind=kind,
                        joint_range=joint_range, periodic=(p1, p2))


# --- singular sets --------------------------------------------------------------
@dataclass
class SingularSet:
    """Singular configurations found in joint space.

    Attributes:
        robot_name, rows, kind: what was searched ("dynamic" = J*, "fixed-base" = J_q).
        method: "grid+root" (two joints), "continuation" (planar) or "radius-sweep" (spatial).
        q: singular configurations [rad]. Shape (K, n).
        radius: ``R(q)`` of each [m]. Shape (K,).
        component: connected-component label of each point (grid method; the
            sampling method labels by radius cluster). Shape (K,).
        segments: for the grid method, curve pieces in the joint plane as index
            pairs into ``q``. Shape (S, 2); empty otherwise.
        sigma_max: largest ``sigma_min`` at the returned points (a quality figure).
        resolution: grid size or sample counts used.
    """

    robot_name: str
    rows: str
    kind: str
    method: str
    q: np.ndarray
    radius: np.ndarray
    component: np.ndarray
    segments: np.ndarray
    sigma_max: float
    resolution: dict = field(default_factory=dict)

    def radius_intervals(self, merge_gap: float = 0.0) -> list[tuple[float, float]]:
        """Union of ``[R_min, R_max]`` over components, merged when closer than ``merge_gap`` [m]."""
        iv = []
        for c in np.unique(self.component):
            r = self.radius[self.component == c]
            iv.append((float(r.min()), float(r.max())))
        return merge_intervals(iv, merge_gap)

    def curves(self) -> list[np.ndarray]:
        """Joint-plane polylines (grid method): list of segment arrays, shape (S_c, 2, n) each."""
        out = []
        if len(self.segments) == 0:
            return out
        comp_of_seg = self.component[self.segments[:, 0]]
        for c in np.unique(comp_of_seg):
            s = self.segments[comp_of_seg == c]
            out.append(self.q[s])
        return out


def merge_intervals(iv, gap: float = 0.0) -> list[tuple[float, float]]:
    """Merge ``[(lo, hi), ...]`` that overlap or are closer than ``gap``; sorted."""
    out = []
    for lo, hi in sorted(iv):
        if out and lo <= out[-1][1] + gap:
            out[-1] = (out[-1][0], max(out[-1][1], hi))
        else:
            out.append((lo, hi))
    return out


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


def _wrap(x):
    return (x + np.pi) % (2 * np.pi) - np.pi


def _grid_singular_set(robot, rows, kind, n_grid, joint_range,
                       grid: JacobianGrid | None = None) -> SingularSet:
    """Zero set of ``det J`` on the grid: roots on sign-changing edges, joined by marching squares."""
    g = grid if grid is not None else jacobian_grid(robot, n_grid, rows, kind, joint_range)
    F = g.det
    pos = F >= 0
    n1, n2 = F.shape
    axes = (g.q1, g.q2)
    sizes = (n1, n2)

    def f_at(x):
        return maximal_minors(jacobian(robot, x, rows, kind))[0]

    def nxt(d, i):
        """Index after i on axis d, or None at a non-periodic end."""
        if i + 1 < sizes[d]:
            return i + 1
        return 0 if g.periodic[d] else None

    def coord(d, i, after):
        """Coordinate of node ``after`` (the neighbour of node i on axis d), unwrapped."""
        x = axes[d][after]
        return x + 2 * np.pi if after < i else x

    roots = {}                     # edge (d, i, j) -> index; d=0 along q1 from (i,j), d=1 along q2
    pts = []

    def edge_root(key):
        if key in roots:
            return roots[key]
        d, i, j = key
        if d == 0:
            i2 = nxt(0, i)
            fa, fb = F[i, j], F[i2, j]
            x0, x1 = g.q1[i], coord(0, i, i2)
            t = find_root(lambda x: f_at((x, g.q2[j])), x0, x1, fa, fb)
            p = (_wrap(t) if g.periodic[0] else t, g.q2[j])
        else:
            j2 = nxt(1, j)
            fa, fb = F[i, j], F[i, j2]
            x0, x1 = g.q2[j], coord(1, j, j2)
            t = find_root(lambda x: f_at((g.q1[i], x)), x0, x1, fa, fb)
            p = (g.q1[i], _wrap(t) if g.periodic[1] else t)
        roots[key] = len(pts)
        pts.append(p)
        return roots[key]

    for i in range(n1):
        i2 = nxt(0, i)
        for j in range(n2):
            if i2 is not None and pos[i, j] != pos[i2, j]:
                edge_root((0, i, j))
            j2 = nxt(1, j)
            if j2 is not None and pos[i, j] != pos[i, j2]:
                edge_root((1, i, j))
    segs = []
    for i in range(n1):
        i2 = nxt(0, i)
        if i2 is None:
            continue
        for j in range(n2):
            j2 = nxt(1, j)
            if j2 is None:
                continue
            # cell edges in cyclic order: bottom, right, top, left
            e = [(0, i, j), (1, i2, j), (0, i, j2), (1, i, j)]
            cross = [k for k in e if k in roots]
            if len(cross) == 2:
                segs.append((roots[cross[0]], roots[cross[1]]))
            elif len(cross) == 4:          # saddle: decide by the value at the cell centre
                c = (0.5 * (g.q1[i] + coord(0, i, i2)), 0.5 * (g.q2[j] + coord(1, j, j2)))
                if (f_at(c) >= 0) == pos[i, j]:
                    segs += [(roots[e[0]], roots[e[1]]), (roots[e[2]], roots[e[3]])]
                else:
                    segs += [(roots[e[0]], roots[e[3]]), (roots[e[1]], roots[e[2]])]
    uf = _UnionFind(len(pts))
    for a, b in segs:
        uf.union(a, b)
    q = np.array(pts, dtype=float).reshape(-1, 2)
    labels = np.array([uf.find(k) for k in range(len(pts))], dtype=int)
    comp = np.unique(labels, return_inverse=True)[1] if len(labels) else labels
    comp = np.asarray(comp, dtype=int).reshape(-1)
    vm = VirtualManipulator.from_robot(robot)
    radius = vm.radius(q) if len(q) else np.zeros(0)
    # slide the extreme points of every component along the curve to the true extremes of R
    lo, hi = joint_box(robot, joint_range)
    extra_q, extra_c = [], []
    for c in np.unique(comp):
        idx = np.flatnonzero(comp == c)
        for sign, k in ((-1.0, idx[np.argmin(radius[idx])]), (1.0, idx[np.argmax(radius[idx])])):
            x = _slide_extreme(vm, lambda z: f_at(z), q[k], sign, lo, hi)
            if x is not None:
                extra_q.append(x)
                extra_c.append(c)
    if extra_q:
        q = np.vstack([q, extra_q])
        comp = np.concatenate([comp, extra_c]).astype(int)
        radius = vm.radius(q)
    smax = max((sigma_min(robot, qq, rows, kind) for qq in q), default=0.0)
    return SingularSet(robot_name=robot.name, rows=rows, kind=kind, method="grid+root", q=q,
                       radius=radius, component=comp,
                       segments=np.array(segs, dtype=int).reshape(-1, 2), sigma_max=float(smax),
                       resolution={"grid": [int(n1), int(n2)], "joint_range": joint_range,
                                   "periodic": [bool(x) for x in g.periodic],
                                   "step_rad": [float(g.q1[1] - g.q1[0]), float(g.q2[1] - g.q2[0])]})


def _fd_grad(f, x, h=1e-7):
    g = np.empty(len(x))
    for k in range(len(x)):
        e = np.zeros(len(x))
        e[k] = h
        g[k] = (f(x + e) - f(x - e)) / (2 * h)
    return g


def _slide_extreme(vm, F, q0, sign, lo, hi, iters: int = 60):
    """Move along the zero set of the scalar ``F`` from ``q0`` to a local extremum of R.

    Projected-gradient steps on R tangent to ``F = 0``, each followed by Newton
    steps back onto ``F = 0``. Returns the point (``None`` if it left the set).
    """
    def R(x):
        return float(vm.radius(x))

    q = np.array(q0, dtype=float)
    step = 0.05
    moved = False
    for _ in range(iters):
        gR, gF = _fd_grad(R, q), _fd_grad(F, q)
        nF = float(gF @ gF)
        if nF == 0:
            break
        t = gR - (gR @ gF) / nF * gF
        nt = float(np.linalg.norm(t))
        if nt < 1e-12:
            break
        qn = np.clip(q + sign * step * t / nt, lo, hi)
        for _ in range(10):
            f = F(qn)
            if abs(f) < 1e-14:
                break
            g = _fd_grad(F, qn)
            qn = np.clip(qn - f / float(g @ g) * g, lo, hi)
        if abs(F(qn)) < 1e-12 and sign * (R(qn) - R(q)) > 0:
            q, moved = qn, True
            step *= 1.5
        else:
            step *= 0.5
            if step < 1e-10:
                break
    return q if moved else None


def _sampled_singular_set(robot, rows, kind, n_samples, n_refine, seed, merge_gap,
                          joint_range) -> SingularSet:
    rng = np.random.default_rng(seed)
    lo, hi = joint_box(robot, joint_range)
    Q = rng.uniform(lo, hi, size=(n_samples, robot.n))
    s = np.array([sigma_min(robot, qq, rows, kind) for qq in Q])
    order = np.argsort(s)[:n_refine]
    scale = max(float(np.median(s)), 1e-12)
    found = []
    for k in order:
        def res(x):
            return maximal_minors(jacobian(robot, x, rows, kind)) / scale
        x = project_to_zero_set(res, Q[k], lo, hi)
        sm = sigma_min(robot, x, rows, kind)
        if sm < SINGULAR_TOL:
            found.append((x, sm))
    q = np.array([f[0] for f in found]).reshape(-1, robot.n)
    vm = VirtualManipulator.from_robot(robot)
    radius = vm.radius(q) if len(q) else np.zeros(0)
    # components: clusters of radii closer than merge_gap
    comp = np.zeros(len(q), dtype=int)
    if len(q):
        o = np.argsort(radius)
        c = 0
        for a, b in zip(o[:-1], o[1:]):
            comp[a] = c
            if radius[b] - radius[a] > merge_gap:
                c += 1
        comp[o[-1]] = c
    return SingularSet(robot_name=robot.name, rows=rows, kind=kind, method="sampling+projection",
                       q=q, radius=radius, component=comp, segments=np.zeros((0, 2), dtype=int),
                       sigma_max=float(max((f[1] for f in found), default=0.0)),
                       resolution={"samples": int(n_samples), "refined": int(n_refine),
                                   "accepted": int(len(q)), "seed": int(seed),
                                   "joint_range": joint_range,
                                   "merge_gap_m": float(merge_gap)})


def _swept_singular_set(robot, rows, kind, n_samples, n_refine, seed, joint_range,
                        dr: float = 0.05, seeds_per_radius: int = 3) -> SingularSet:
    """Spatial robots: for radii ``R_j`` every ``dr`` [m] over the reachable range, look for a
    singular configuration with ``R(q) = R_j`` (Levenberg-Marquardt on the minors and
    ``R(q) - R_j`` from the lowest-``sigma_min`` samples near that radius; for the radii
    missed, :func:`newton_to_zero_set` from more seeds), plus the
    :func:`_sampled_singular_set` projections.  Consecutive radii found form one component.
    A sampled estimate: a radius with no singular configuration found may still have one.
    """
    base = _sampled_singular_set(robot, rows, kind, n_samples, n_refine, seed, dr, joint_range)
    rng = np.random.default_rng(seed + 7)
    lo, hi = joint_box(robot, joint_range)
    vm = VirtualManipulator.from_robot(robot)
    Q = rng.uniform(lo, hi, size=(n_samples, robot.n))
    R = vm.radius(Q)
    s = np.array([sigma_min(robot, qq, rows, kind) for qq in Q])
    scale = max(float(np.median(s)), 1e-12)
    found = [(x, r) for x, r in zip(base.q, base.radius)]
    rlo, rhi = reachable_radii(robot, joint_range, n_samples=min(n_samples, 5000), seed=seed)
    radii = np.arange(rlo + dr / 2, rhi + dr / 2, dr)
    hit = np.zeros(len(radii), dtype=bool)
    for j, Rj in enumerate(radii):
        if any(abs(r - Rj) < dr / 2 for _, r in found):
            hit[j] = True
            continue
        near = np.argsort(np.abs(R - Rj))[: 4 * seeds_per_radius]    # nearest radii, then lowest sigma
        for k in near[np.argsort(s[near])][:seeds_per_radius]:
            def res(x, Rj=Rj):
                return np.concatenate([maximal_minors(jacobian(robot, x, rows, kind)) / scale,
                                       [float(vm.radius(x)) - Rj]])
            x = project_to_zero_set(res, Q[k], lo, hi)
            if sigma_min(robot, x, rows, kind) < SINGULAR_TOL and abs(float(vm.radius(x)) - Rj) < dr / 2:
                found.append((x, float(vm.radius(x))))
                hit[j] = True
                break
    # second pass for the radii missed: more seeds (the nearest radii, lowest sigma first) and
    # the active-set minimum-norm Newton, which does not stall where the damped steps do
    # (e.g. spatial6 within the limits: radii 0.125-0.325 m, all singular, were missed)
    second = 0
    for j in np.flatnonzero(~hit):
        Rj = radii[j]
        near = np.argsort(np.abs(R - Rj))[: 20 * seeds_per_radius]
        for k in near[np.argsort(s[near])][: 8 * seeds_per_radius]:
            def res(x, Rj=Rj):
                return np.concatenate([maximal_minors(jacobian(robot, x, rows, kind)) / scale,
                                       [float(vm.radius(x)) - Rj]])
            x = newton_to_zero_set(res, Q[k], lo, hi)
            if sigma_min(robot, x, rows, kind) < SINGULAR_TOL and abs(float(vm.radius(x)) - Rj) < dr / 2:
                found.append((x, float(vm.radius(x))))
                hit[j] = True
                second += 1
                break
    q = np.array([f[0] for f in found]).reshape(-1, robot.n)
    radius = np.array([f[1] for f in found])
    comp = np.zeros(len(q), dtype=int)
    if len(q):
        o = np.argsort(radius)
        c = 0
        for a, b in zip(o[:-1], o[1:]):
            comp[a] = c
            if radius[b] - radius[a] > 1.5 * dr:
                c += 1
        comp[o[-1]] = c
    smax = max((sigma_min(robot, x, rows, kind) for x in q), default=0.0)
    return SingularSet(robot_name=robot.name, rows=rows, kind=kind, method="radius-sweep",
                       q=q, radius=radius, component=comp, segments=np.zeros((0, 2), dtype=int),
                       sigma_max=float(smax),
                       resolution={"samples": int(n_samples), "seeds": int(n_refine), "dr_m": dr,
                                   "radii_tested": int(len(radii)), "radii_found": int(hit.sum()),
                                   "radii_found_second_pass": int(second),
                                   "seed": int(seed), "joint_range": joint_range})


def _stratified_seeds(R, s, count, bins: int = 8) -> list[int]:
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


def _traced_singular_set(robot, rows, kind, n_samples, n_refine, seed, joint_range,
                         step: float = 0.02, max_steps: int = 4000) -> SingularSet:
    """Singular curves of a planar robot (2-row J*: the singular set is 1-D for any n).

    Seeds as in the sampling method, then predictor-corrector continuation
    along each curve (tangent = null vector of the minors' Jacobian, minimum-
    norm Newton correction) in both directions until it closes, leaves the
    box or ``max_steps`` [step in rad].
    """
    rng = np.random.default_rng(seed)
    lo, hi = joint_box(robot, joint_range)
    n = robot.n
    periodic = np.isclose(hi - lo, 2 * np.pi)
    Q = rng.uniform(lo, hi, size=(n_samples, n))
    s0 = np.array([sigma_min(robot, qq, rows, kind) for qq in Q])
    scale = max(float(np.median(s0)), 1e-12)

    def res(x):
        return maximal_minors(jacobian(robot, x, rows, kind)) / scale

    def dres(x, r0, h=1e-7):
        D = np.empty((len(r0), n))
        for k in range(n):
            e = np.zeros(n)
            e[k] = h
            D[:, k] = (res(x + e) - res(x - e)) / (2 * h)
        return D

    def wrap(x):
        y = x.copy()
        y[periodic] = (y[periodic] + np.pi) % (2 * np.pi) - np.pi
        return y

    def dist(a, b):
        d = np.abs(np.asarray(a) - np.asarray(b))
        d = np.where(periodic, np.minimum(d, 2 * np.pi - d), d)
        return np.linalg.norm(d, axis=-1)

    def correct(x):
        for _ in range(10):
            r = res(x)
            if float(r @ r) < 1e-26:
                return x, True
            x = x - np.linalg.pinv(dres(x, r), rcond=1e-9) @ r
        r = res(x)
        return x, bool(float(r @ r) < 1e-22)

    def tangent(x):
        _, _, vt = np.linalg.svd(dres(x, res(x)))
        return vt[-1]

    def outside(x):
        return bool(np.any(((x < lo - BOX_TOL) | (x > hi + BOX_TOL)) & ~periodic))

    def face_point(x, xc):
        """The curve's crossing of the box face between ``x`` (inside) and ``xc`` (outside):
        the coordinate that leaves first is fixed on its bound, Newton on the others."""
        d = xc - x
        t_best, k_best, b_best = 2.0, -1, 0.0
        for k in np.flatnonzero(~periodic):
            for b in (lo[k], hi[k]):
                if d[k] != 0 and (xc[k] - b) * (x[k] - b) < 0:
                    t = (b - x[k]) / d[k]
                    if t < t_best:
                        t_best, k_best, b_best = t, k, b
        if k_best < 0:
            return None
        y = x + t_best * d
        free = np.arange(n) != k_best
        for _ in range(20):
            y[k_best] = b_best
            r = res(y)
            if float(r @ r) < 1e-26:
                break
            y[free] -= np.linalg.pinv(dres(y, r)[:, free], rcond=1e-9) @ r
        y[k_best] = b_best
        r = res(y)
        if float(r @ r) >= 1e-22 or outside(y) or dist(y, x) > 2 * step:
            return None
        return wrap(y)

    curves = []
    all_pts = np.zeros((0, n))
    rejected = 0
    for k in _stratified_seeds(VirtualManipulator.from_robot(robot).radius(Q), s0, n_refine):
        x0 = project_to_zero_set(res, Q[k], lo, hi)
        x0, ok = correct(x0)
        # the unbounded Newton polish may leave the box: such a seed is not a point of the
        # singular set inside the box (the parts inside are reached from other seeds)
        if not ok or outside(x0) or sigma_min(robot, x0, rows, kind) >= SINGULAR_TOL:
            rejected += ok and outside(x0)
            continue
        x0 = wrap(x0)
        if len(all_pts) and dist(all_pts, x0).min() < 3 * step:
            continue
        branches = []
        closed = False
        for direction in (1.0, -1.0):
            if closed:
                break
            pts = [x0]
            t = direction * tangent(x0)
            h = step
            x = x0
            for it in range(max_steps):
                xp = x + h * t
                xc, ok = correct(xp)
                if not ok or not (0.25 * h < dist(xc, x) < 2 * h):    # diverged or stalled
                    h *= 0.5
                    if h < 1e-4:
                        break
                    continue
                if outside(xc):                 # the curve leaves the box: end on its face
                    xb = face_point(x, xc)
                    if xb is not None:
                        pts.append(xb)
                    break
                xc = wrap(xc)
                tn = tangent(xc)
                if tn @ t < 0:
                    tn = -tn
                x, t = xc, tn
                pts.append(x)
                h = min(step, 1.5 * h)
                if it > 5 and dist(x, x0) < 0.75 * step:
                    closed = True
                    break
            branches.append(pts)
        pts = branches[0][::-1] + (branches[1][1:] if len(branches) > 1 else [])
        curves.append(np.array(pts))
        all_pts = np.vstack([all_pts] + curves[-1:])
    q = np.vstack(curves) if curves else np.zeros((0, n))
    comp = np.concatenate([np.full(len(c), i) for i, c in enumerate(curves)]).astype(int) \
        if curves else np.zeros(0, dtype=int)
    segs, off = [], 0
    for c in curves:
        for i in range(len(c) - 1):
            if dist(c[i], c[i + 1]) < 3 * step:
                segs.append((off + i, off + i + 1))
        off += len(c)
    vm = VirtualManipulator.from_robot(robot)
    radius = vm.radius(q) if len(q) else np.zeros(0)
    idx = np.linspace(0, len(q) - 1, min(len(q), 200)).astype(int) if len(q) else []
    smax = max((sigma_min(robot, q[i], rows, kind) for i in idx), default=0.0)
    return SingularSet(robot_name=robot.name, rows=rows, kind=kind, method="continuation",
                       q=q, radius=radius, component=comp,
                       segments=np.array(segs, dtype=int).reshape(-1, 2), sigma_max=float(smax),
                       resolution={"samples": int(n_samples), "seeds": int(n_refine),
                                   "curves": len(curves), "step_rad": step, "seed": int(seed),
                                   "joint_range": joint_range,
                                   "seeds_outside_box": int(rejected)})


def singular_set(robot: Robot, kind: str = "dynamic", rows: str | None = None, *,
                 joint_range: str = "full", n_grid: int = 121, n_samples: int = 4000,
                 n_refine: int = 200, seed: int = 0, merge_gap: float = 0.05) -> SingularSet:
    """Find the singular set of ``J*`` (kind "dynamic") or ``J_q`` ("fixed-base").

    Args:
        joint_range: "full" | "limits", see :func:`joint_box`.
        n_grid: grid size per joint for two-joint robots with a square Jacobian.
        n_samples, n_refine, seed: sampling method (other robots): random
            configurations, how many of the lowest-``sigma_min`` ones to project.
        merge_gap: spatial robots: radius step of the sweep [m] (see :func:`_swept_singular_set`).
    """
    rows = rows or mo.singularity_rows(robot)
    _check(rows, kind)
    if _use_grid(robot, rows):
        S = _grid_singular_set(robot, rows, kind, n_grid, joint_range)
    elif jacobian_rows_count(robot, rows) == 2:
        S = _traced_singular_set(robot, rows, kind, n_samples, n_refine, seed, joint_range)
    else:
        S = _swept_singular_set(robot, rows, kind, n_samples, n_refine, seed, joint_range,
                                dr=merge_gap)
    return _inside_box(S, robot, joint_range)


def _inside_box(S: SingularSet, robot: Robot, joint_range: str) -> SingularSet:
    """``S`` without the points outside :func:`joint_box` (by more than :data:`BOX_TOL`).

    The searches keep their iterates in the box; this is the last guard, so that a
    point outside it can never widen the PDW of that box.  Segments touching a dropped
    point are dropped; components are relabelled 0..C-1.
    """
    lo, hi = joint_box(robot, joint_range)
    lo = np.where(np.isclose(hi - lo, 2 * np.pi), -np.inf, lo)     # periodic: wrapped anyway
    hi = np.where(np.isinf(lo), np.inf, hi)
    keep = np.all((S.q >= lo - BOX_TOL) & (S.q <= hi + BOX_TOL), axis=1) if len(S.q) else \
        np.zeros(0, dtype=bool)
    if keep.all():
        return S
    log.debug("singular set of %s (%s): %d of %d points outside the %s joint box dropped",
              S.robot_name, S.kind, int((~keep).sum()), len(keep), joint_range)
    new_index = np.cumsum(keep) - 1
    segs = S.segments
    if len(segs):
        segs = new_index[segs[keep[segs].all(axis=1)]]
    comp = S.component[keep]
    comp = np.unique(comp, return_inverse=True)[1].reshape(-1).astype(int) if len(comp) else comp
    res = dict(S.resolution, dropped_outside_box=int((~keep).sum()))
    return SingularSet(robot_name=S.robot_name, rows=S.rows, kind=S.kind, method=S.method,
                       q=S.q[keep], radius=S.radius[keep], component=comp,
                       segments=np.asarray(segs, dtype=int).reshape(-1, 2), sigma_max=S.sigma_max,
                       resolution=res)


def jacobian_rows_count(robot: Robot, rows: str) -> int:
    """Number of rows of J* for ``rows`` ("position": 2 planar / 3 spatial; "full": 3 / 6)."""
    return {(True, "position"): 2, (True, "full"): 3,
            (False, "position"): 3, (False, "full"): 6}[(robot.planar, rows)]


def _use_grid(robot, rows) -> bool:
    return robot.n == 2 and jacobian_rows_count(robot, rows) == 2


# --- reachable radii -------------------------------------------------------------
def reachable_radii(robot: Robot, joint_range: str = "full", n_samples: int = 20000,
                    seed: int = 0) -> tuple[float, float]:
    """``[min R(q), max R(q)]`` over :func:`joint_box` [m] (samples, then bounded local refinement).

    The joint box is connected and R continuous, so the reachable radii are one interval.
    """
    vm = VirtualManipulator.from_robot(robot)
    rng = np.random.default_rng(seed)
    blo, bhi = joint_box(robot, joint_range)
    if robot.n == 2:
        g = np.linspace(blo, bhi, 201)
        Q = np.stack(np.meshgrid(g[:, 0], g[:, 1], indexing="ij"), -1).reshape(-1, 2)
    else:
        Q = rng.uniform(blo, bhi, size=(n_samples, robot.n))
    R = vm.radius(Q)
    fun = lambda x: float(vm.radius(x))  # noqa: E731
    _, lo = bounded_extremum(fun, Q[np.argmin(R)], blo, bhi, sign=1.0)
    _, hi = bounded_extremum(fun, Q[np.argmax(R)], blo, bhi, sign=-1.0)
    return float(min(R.min(), lo)), float(max(R.max(), hi))


def subtract_intervals(base: tuple[float, float], holes, margin: float = 0.0) -> list[tuple[float, float]]:
    """``base`` minus the union of ``holes`` each widened by ``margin``; pieces under 1 um dropped."""
    lo, hi = base
    out = []
    cur = lo
    for a, b in merge_intervals([(a - margin, b + margin) for a, b in holes]):
        if b <= cur:
            continue
        if a > cur:
            out.append((cur, min(a, hi)))
        cur = max(cur, b)
        if cur >= hi:
            break
    if cur < hi:
        out.append((cur, hi))
    return [(a, b) for a, b in out if b - a > 1e-6]


# --- PIW --------------------------------------------------------------------------
@dataclass
class PIWResult:
    """Reachable, Path Dependent and Path Independent Workspaces as radius intervals about the CM.

    Attributes:
        robot_name, rows, margin: robot, Jacobian rows, PDW widening [m].
        joint_range: joint box searched ("full" | "limits", :func:`joint_box`).
        reachable: ``(R_min, R_max)`` over that box [m].
        pdw_intervals: radius intervals of the singular configurations [m] (not widened).
        piw_intervals: reachable minus the PDW widened by ``margin`` [m].
        com0: default CM for :meth:`in_piw`: the system CM in W for the base at
            the origin of W (W = base frame at t = 0) and ``q = 0`` clipped to the
            limits [m]. Shape (3,).  Pass ``com=robot.com(base0, q0)`` for another start.
        planar: planar robots measure distances in the xy plane.
        singular: the dynamic singular set used; fixed_singular: the fixed-base one.
        sigma_min_piw: smallest ``sigma_min(J*)`` seen on the analysis samples whose R is in the PIW.
    """

    robot_name: str
    rows: str
    margin: float
    reachable: tuple
    pdw_intervals: list
    piw_intervals: list
    com0: np.ndarray
    planar: bool
    joint_range: str
    singular: SingularSet = field(repr=False)
    fixed_singular: SingularSet | None = field(repr=False, default=None)
    sigma_min_piw: float = float("nan")

    def __post_init__(self):
        self._lo = [float(a) for a, _ in self.piw_intervals]
        self._hi = [float(b) for _, b in self.piw_intervals]
        c = np.asarray(self.com0, dtype=float)
        self._c = (float(c[0]), float(c[1]), float(c[2]))

    def radius_in_piw(self, R: float) -> bool:
        """True when the radius ``R`` [m] lies in a PIW interval (closed). Pure interval check."""
        k = bisect.bisect_right(self._lo, R) - 1
        return k >= 0 and R <= self._hi[k]

    def piw_component(self, R: float) -> int:
        """Index of the PIW interval containing ``R`` [m], or -1."""
        k = bisect.bisect_right(self._lo, R) - 1
        return k if k >= 0 and R <= self._hi[k] else -1

    def radius_of(self, point, com=None) -> float:
        """Distance of ``point`` (in W) from the CM [m]; xy only for planar robots."""
        cx, cy, cz = self._c if com is None else (float(com[0]), float(com[1]),
                                                   float(com[2]) if len(com) > 2 else 0.0)
        dx = float(point[0]) - cx
        dy = float(point[1]) - cy
        if self.planar:
            return math.sqrt(dx * dx + dy * dy)
        dz = float(point[2]) - cz
        return math.sqrt(dx * dx + dy * dy + dz * dz)

    def in_piw(self, point, com=None) -> bool:
        """Is the W point ``point`` in the PIW of a robot whose CM is ``com``?

        Args:
            point: position in W [m]: (2,) or (3,) for planar (z ignored), (3,) spatial.
            com: system CM in W [m] (fixed under free floating); default ``self.com0``
                (base at the origin of W, q = 0 clipped). Use ``robot.com(base0, q0)``.
        """
        return self.radius_in_piw(self.radius_of(point, com))

    def in_piw_many(self, points, com=None) -> np.ndarray:
        """Vectorised :meth:`in_piw` for points of shape (K, 2|3). Returns (K,) bool."""
        P = np.atleast_2d(np.asarray(points, dtype=float))
        c = np.asarray(self._c if com is None else com, dtype=float)
        d = P[:, :2] - c[:2] if self.planar else P[:, :3] - c[:3]
        R = np.linalg.norm(d, axis=1)
        ok = np.zeros(len(R), dtype=bool)
        for lo, hi in self.piw_intervals:
            ok |= (R >= lo) & (R <= hi)
        return ok

    def to_dict(self) -> dict:
        """JSON-able summary: intervals [m], widths, the singular sets' sizes."""
        def width(iv):
            return float(sum(b - a for a, b in iv))
        d = {"robot": self.robot_name, "rows": self.rows, "margin_m": self.margin,
             "joint_range": self.joint_range,
             "reachable_m": [float(x) for x in self.reachable],
             "pdw_intervals_m": [[float(a), float(b)] for a, b in self.pdw_intervals],
             "piw_intervals_m": [[float(a), float(b)] for a, b in self.piw_intervals],
             "piw_width_m": width(self.piw_intervals), "pdw_width_m": width(self.pdw_intervals),
             "com0_m": [float(x) for x in self.com0],
             "sigma_min_piw": float(self.sigma_min_piw),
             "singular": {"method": self.singular.method, "points": int(len(self.singular.q)),
                          "components": int(len(np.unique(self.singular.component))),
                          "max_sigma_at_points": self.singular.sigma_max,
                          "resolution": self.singular.resolution}}
        if self.fixed_singular is not None:
            d["fixed_base_singular"] = {
                "points": int(len(self.fixed_singular.q)),
                "radius_intervals_m": [[float(a), float(b)]
                                       for a, b in self.fixed_singular.radius_intervals()]}
        return d


# --- analysis, its caches, and the PIW used for planning ------------------------------------
CACHE_VERSION = 2        # bump when a change of the analysis changes its results (disk cache key)
CACHE_SCHEMA = "ffplan/piw-cache@1"
CACHE_ENV = "FFPLAN_CACHE_DIR"
PLANNING_MARGIN_M = 0.05  # PDW widening of the planning PIW [m] (see planning_piw)
CACHE_MAX_FILES = 200     # on writing, the oldest files beyond this many are removed

_CACHE: dict = {}         # in-process memo: cache key -> PIWResult
_CODE_HASH: list = []     # sha256 of the analysis sources, computed once per process
_CODE_FILES = (Path(__file__), Path(mo.__file__), Path(vm_mod.__file__), Path(robot_mod.__file__))


def cache_dir() -> Path:
    """Folder of the on-disk PIW cache: ``$FFPLAN_CACHE_DIR/piw``, default ``~/.cache/ffplan/piw``."""
    root = os.environ.get(CACHE_ENV) or str(Path.home() / ".cache" / "ffplan")
    return Path(root).expanduser() / "piw"


def _code_hash() -> str:
    """Hash of the sources that determine the analysis' numbers (an edit invalidates the cache)."""
    if not _CODE_HASH:
        h = hashlib.sha256()
        for path in _CODE_FILES:
            try:
                h.update(path.read_bytes())
            except OSError:
                h.update(f"<{path.name} unreadable>".encode())
        _CODE_HASH.append(h.hexdigest())
    return _CODE_HASH[0]


def _model_fingerprint(robot: Robot) -> str:
    """Hash of the pinocchio model's numbers (inertias, joint placements, limits), so that a
    model changed in memory after loading never hits the cache of its URDF file."""
    m = robot.model
    h = hashlib.sha256()
    for i in range(m.njoints):
        I = m.inertias[i]
        h.update(np.asarray([I.mass], dtype=float).tobytes())
        h.update(np.asarray(I.lever, dtype=float).tobytes())
        h.update(np.asarray(I.inertia, dtype=float).tobytes())
        h.update(np.asarray(m.jointPlacements[i].homogeneous, dtype=float).tobytes())
        h.update(m.joints[i].shortname().encode())
    for a in (m.lowerPositionLimit, m.upperPositionLimit):
        h.update(np.asarray(a, dtype=float).tobytes())
    F = m.frames[robot.ee_id]
    h.update(np.asarray(F.placement.homogeneous, dtype=float).tobytes())
    h.update(str(int(F.parentJoint if hasattr(F, "parentJoint") else F.parent)).encode())
    return h.hexdigest()


def _cache_key(robot: Robot, args: dict) -> tuple[str, dict]:
    """``(hex key, key material)``: URDF content, root joint, end-effector frame, model numbers,
    every analysis argument, :data:`CACHE_VERSION`, the analysis sources and library versions."""
    try:
        urdf = hashlib.sha256(robot.urdf_path.read_bytes()).hexdigest()
    except OSError:
        urdf = "unreadable:" + str(robot.urdf_path)
    import pinocchio as pin
    material = {"version": CACHE_VERSION, "urdf_sha256": urdf, "root": robot.root,
                "ee_frame": robot.ee_frame, "model": _model_fingerprint(robot), "args": args,
                "code": _code_hash(), "pinocchio": pin.__version__, "numpy": np.__version__}
    text = json.dumps(material, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest(), material


def _set_to_json(S: SingularSet | None):
    if S is None:
        return None
    return {"robot_name": S.robot_name, "rows": S.rows, "kind": S.kind, "method": S.method,
            "q": S.q.tolist(), "radius": S.radius.tolist(), "component": S.component.tolist(),
            "segments": S.segments.tolist(), "sigma_max": float(S.sigma_max),
            "resolution": S.resolution}


def _set_from_json(d, robot: Robot) -> SingularSet | None:
    """Rebuild a :class:`SingularSet`; ``ValueError`` / ``KeyError`` / ``TypeError`` if malformed."""
    if d is None:
        return None
    q = np.array(d["q"], dtype=float).reshape(-1, robot.n) if len(d["q"]) else np.zeros((0, robot.n))
    if q.ndim != 2 or q.shape[1] != robot.n:
        raise ValueError("singular points of the wrong shape")
    radius = np.array(d["radius"], dtype=float).reshape(-1)
    comp = np.array(d["component"], dtype=int).reshape(-1)
    segs = np.array(d["segments"], dtype=int).reshape(-1, 2)
    if len(radius) != len(q) or len(comp) != len(q):
        raise ValueError("singular set arrays of different lengths")
    if len(segs) and (segs.min() < 0 or segs.max() >= len(q)):
        raise ValueError("segment index out of range")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(radius))):
        raise ValueError("non-finite singular point")
    if d["kind"] not in KINDS or d["rows"] not in ROWS or not isinstance(d["resolution"], dict):
        raise ValueError("bad singular set header")
    return SingularSet(robot_name=robot.name, rows=str(d["rows"]), kind=str(d["kind"]),
                       method=str(d["method"]), q=q, radius=radius, component=comp, segments=segs,
                       sigma_max=float(d["sigma_max"]), resolution=dict(d["resolution"]))


def _intervals_from_json(v) -> list[tuple[float, float]]:
    out = [(float(a), float(b)) for a, b in v]
    for (a, b), nxt in zip(out, out[1:] + [None]):
        if not (math.isfinite(a) and math.isfinite(b) and a <= b) or (nxt and nxt[0] < b):
            raise ValueError("intervals not finite, ordered and disjoint")
    return out


def _piw_to_json(res: PIWResult, key: str, material: dict) -> dict:
    return {"schema": CACHE_SCHEMA, "key": key, "key_material": material,
            "result": {"rows": res.rows, "margin": res.margin, "joint_range": res.joint_range,
                       "reachable": list(res.reachable),
                       "pdw_intervals": [list(x) for x in res.pdw_intervals],
                       "piw_intervals": [list(x) for x in res.piw_intervals],
                       "com0": [float(x) for x in res.com0], "planar": bool(res.planar),
                       "sigma_min_piw": (float(res.sigma_min_piw) if math.isfinite(res.sigma_min_piw)
                                         else None),
                       "singular": _set_to_json(res.singular),
                       "fixed_singular": _set_to_json(res.fixed_singular)}}


def _piw_from_json(d, robot: Robot, key: str, material: dict) -> PIWResult:
    """The cached result, or ``ValueError`` / ``KeyError`` / ``TypeError`` when the file is
    not for this key, malformed, or fails a spot check against pinocchio."""
    if not isinstance(d, dict) or d.get("schema") != CACHE_SCHEMA:
        raise ValueError("not a PIW cache file")
    if d.get("key") != key or d.get("key_material") != material:
        raise ValueError("stale: the key does not match")
    r = d["result"]
    if (r["rows"], r["joint_range"], float(r["margin"])) != (material["args"]["rows"],
                                                             material["args"]["joint_range"],
                                                             material["args"]["margin"]):
        raise ValueError("result does not match its key")
    reach = tuple(float(x) for x in r["reachable"])
    if len(reach) != 2 or not (0 <= reach[0] <= reach[1] < math.inf):
        raise ValueError("bad reachable radii")
    pdw = _intervals_from_json(r["pdw_intervals"])
    piw = _intervals_from_json(r["piw_intervals"])
    if any(a < reach[0] - 1e-12 or b > reach[1] + 1e-12 for a, b in piw):
        raise ValueError("PIW outside the reachable radii")
    com0 = np.array(r["com0"], dtype=float)
    if com0.shape != (3,) or not np.all(np.isfinite(com0)) or bool(r["planar"]) != robot.planar:
        raise ValueError("bad CM / planar flag")
    sing = _set_from_json(r["singular"], robot)
    fixed = _set_from_json(r["fixed_singular"], robot)
    if sing is None:
        raise ValueError("no singular set")
    # the intervals are what the stored singular set and reachable radii give
    if sing.radius_intervals() != pdw or subtract_intervals(reach, pdw, float(r["margin"])) != piw:
        raise ValueError("intervals inconsistent with the stored singular set")
    # spot check: a few stored singular points are singular and have the stored radius
    if len(sing.q):
        vm = VirtualManipulator.from_robot(robot)
        for k in np.unique(np.linspace(0, len(sing.q) - 1, 3).astype(int)):
            if abs(float(vm.radius(sing.q[k])) - sing.radius[k]) > 1e-9:
                raise ValueError("stored radius differs from R(q)")
            if sigma_min(robot, sing.q[k], sing.rows) >= SINGULAR_TOL:
                raise ValueError("stored singular point is not singular")
        if np.any((sing.radius < pdw[0][0] - 1e-9) | (sing.radius > pdw[-1][1] + 1e-9)):
            raise ValueError("singular radius outside the PDW")
    smin = r["sigma_min_piw"]
    return PIWResult(robot_name=robot.name, rows=str(r["rows"]), margin=float(r["margin"]),
                     reachable=reach, pdw_intervals=pdw, piw_intervals=piw, com0=com0,
                     planar=robot.planar, joint_range=str(r["joint_range"]), singular=sing,
                     fixed_singular=fixed, sigma_min_piw=float("nan") if smin is None else float(smin))


def _load_cached(path: Path, robot: Robot, key: str, material: dict) -> PIWResult | None:
    try:
        text = path.read_text()
    except FileNotFoundError:
        log.debug("PIW cache miss: %s", path)
        return None
    except OSError as exc:
        log.debug("PIW cache unreadable (%s): %s", exc, path)
        return None
    try:
        return _piw_from_json(json.loads(text), robot, key, material)
    except (ValueError, KeyError, TypeError, IndexError, AttributeError) as exc:
        log.debug("PIW cache file %s rejected (%s: %s); recomputing", path, type(exc).__name__, exc)
        return None


def _prune(folder: Path, keep: int = CACHE_MAX_FILES) -> None:
    """Remove the least recently modified cache files beyond ``keep`` (stale keys pile up as
    the code or the robots change)."""
    try:
        files = sorted(folder.glob("*.json"), key=lambda f: f.stat().st_mtime, reverse=True)
        for f in files[keep:]:
            f.unlink()
            log.debug("PIW cache pruned: %s", f)
    except OSError as exc:
        log.debug("PIW cache not pruned (%s)", exc)


def analyze_workspace(robot: Robot, margin: float = 0.05, *, rows: str | None = None,
                      joint_range: str = "full", n_grid: int = 121, n_samples: int = 4000,
                      n_refine: int = 200, seed: int = 0, disk_cache: bool = True) -> PIWResult:
    """Reachable radii, PDW and PIW of ``robot``.

    Cached in the process and on disk (JSON under :func:`cache_dir`, env ``FFPLAN_CACHE_DIR``):
    the key hashes the URDF file's content, root joint, end-effector frame, the model's
    numbers, every argument below, :data:`CACHE_VERSION` and the analysis sources.  A cache file
    that is unreadable, malformed, for another key, or whose spot check (stored singular points
    singular, radii = R(q)) fails is recomputed and rewritten (atomically); a cache folder that
    cannot be written is skipped.  Logged at debug level.

    Args:
        margin: PDW widening before subtraction [m] (>= 0).
        rows: Jacobian rows ("position" | "full"); default
            :func:`ffplan.planner.model.momentum.singularity_rows`.
        joint_range: "full" (revolute joints over [-pi, pi], the default: the
            PIW guarantee then holds for motions that leave the URDF limits too)
            or "limits" (URDF limits only), see :func:`joint_box`.  For planning use
            :func:`planning_piw`.
        n_grid: joint grid per axis (two-joint robots); n_samples, n_refine,
            seed: sampling (others), see :func:`singular_set`.
        disk_cache: read / write the on-disk cache (the in-process memo is always used).
    """
    if not (isinstance(margin, (int, float)) and margin >= 0 and math.isfinite(margin)):
        raise InvalidRequestError("margin must be a finite number >= 0", field="margin",
                                  value=margin, allowed=">= 0 [m]")
    rows = rows or mo.singularity_rows(robot)
    _check(rows, "dynamic")
    joint_box(robot, joint_range)                       # validates joint_range
    args = {"margin": float(margin), "rows": rows, "joint_range": joint_range, "n_grid": int(n_grid),
            "n_samples": int(n_samples), "n_refine": int(n_refine), "seed": int(seed)}
    key, material = _cache_key(robot, args)
    mem = (key, robot.name)
    if mem in _CACHE:
        return _CACHE[mem]
    path = cache_dir() / f"{key}.json"
    if disk_cache:
        res = _load_cached(path, robot, key, material)
        if res is not None:
            log.debug("PIW cache hit: %s (%s)", path, robot.name)
            _CACHE[mem] = res
            return res
    res = _analyze(robot, float(margin), rows, joint_range, n_grid, n_samples, n_refine, seed)
    if disk_cache:
        try:
            from ffplan.planner.results.plan import write_json_atomic
            write_json_atomic(path, _piw_to_json(res, key, material))
            log.debug("PIW cache written: %s", path)
            _prune(path.parent)
        except (OSError, TypeError, ValueError) as exc:
            log.debug("PIW cache not written (%s): %s", exc, path)
    _CACHE[mem] = res
    return res


def _analyze(robot, margin, rows, joint_range, n_grid, n_samples, n_refine, seed) -> PIWResult:
    if _use_grid(robot, rows):
        grid = jacobian_grid(robot, n_grid, rows, "dynamic", joint_range)
        sing = _inside_box(_grid_singular_set(robot, rows, "dynamic", n_grid, joint_range, grid),
                           robot, joint_range)
        fixed = _inside_box(_grid_singular_set(robot, rows, "fixed-base", n_grid, joint_range),
                            robot, joint_range)
        Qs = np.stack(np.meshgrid(grid.q1, grid.q2, indexing="ij"), -1).reshape(-1, 2)
        sig = grid.sigma.reshape(-1)
    else:
        sing = singular_set(robot, "dynamic", rows, joint_range=joint_range, n_samples=n_samples,
                            n_refine=n_refine, seed=seed, merge_gap=max(margin, 0.02))
        fixed = None
        rng = np.random.default_rng(seed + 1)
        blo, bhi = joint_box(robot, joint_range)
        Qs = rng.uniform(blo, bhi, size=(min(n_samples, 2000), robot.n))
        sig = np.array([sigma_min(robot, qq, rows) for qq in Qs])
    reach = reachable_radii(robot, joint_range, seed=seed)
    pdw = sing.radius_intervals()
    piw = subtract_intervals(reach, pdw, margin)
    vm = VirtualManipulator.from_robot(robot)
    Rs = vm.radius(Qs)
    inside = np.zeros(len(Rs), dtype=bool)
    for a, b in piw:
        inside |= (Rs >= a) & (Rs <= b)
    smin = float(sig[inside].min()) if inside.any() else float("nan")
    res = PIWResult(robot_name=robot.name, rows=rows, margin=float(margin), reachable=reach,
                    pdw_intervals=pdw, piw_intervals=piw, com0=vm.vg.copy(), planar=robot.planar,
                    joint_range=joint_range,
                    singular=sing, fixed_singular=fixed, sigma_min_piw=smin)
    log.info("PIW of %s (%s joint range): reachable %s, PDW %s, PIW %s", robot.name, joint_range,
             reach, pdw, piw)
    return res


def planning_piw(robot: Robot, problem_limits: bool = True) -> PIWResult:
    """The PIW that planning uses (seeds, the OCP's PIW band, ``ffplan batch --in-piw`` cases).

    * Joint range: ``"limits"`` when the problem enforces the URDF joint limits
      (``problem_limits``, i.e. ``limits.joint``, the default): every state of a
      plan, a seed and a sampled goal configuration is then inside the limits, so
      the singular configurations that matter are the ones inside them.  Searching
      the full [-pi, pi] range instead would add shells of singular configurations
      no plan can reach (planar3: the PIW would shrink from two intervals, 1.05 m
      wide in total, to one 0.08 m wide).  Without joint limits: ``"full"``.
    * Margin :data:`PLANNING_MARGIN_M` = 0.05 m: the PDW shells are widened by it
      before they are subtracted.  It covers the resolution of the singular set
      (continuation step 0.02 rad, radius-sweep step 0.05 m for spatial robots)
      and lets the band constraint, enforced at the knots, hold between them; the
      distance to a singularity is further enforced by the ``sigma_min`` margin.
    * Analysis resolution: :func:`analyze_workspace`'s defaults (cached in the
      process and on disk, so every process after the first pays a file read).
    """
    return analyze_workspace(robot, PLANNING_MARGIN_M,
                             joint_range="limits" if problem_limits else "full")


# --- paths inside the PIW and free-floating resolved-rate motion ----------------------------
@dataclass
class PIWPath:
    """An end-effector path in W about the CM ``com``: ``x(s)``, ``dx/ds`` for ``s`` in [0, 1].

    ``kind``: "straight" (the segment stays inside one radius interval) or
    "arc+radial" (an arc at the start radius about the CM — a great circle for
    spatial robots — then a radial segment to the goal).
    """

    kind: str
    com: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    length: float

    def __call__(self, s: float):
        """``(x(s), dx/ds)`` [m]. Shapes (dim,), (dim,)."""
        s = min(max(float(s), 0.0), 1.0)
        a, b = self.start, self.goal
        if self.kind == "straight":
            return a + s * (b - a), b - a
        c = self.com
        ra, rb = np.linalg.norm(a - c), np.linalg.norm(b - c)
        ua, ub = (a - c) / ra, (b - c) / rb
        ang = float(np.arccos(np.clip(ua @ ub, -1.0, 1.0)))
        la, lr = ang * ra, abs(rb - ra)
        f = la / (la + lr) if la + lr > 0 else 0.0
        if s < f:
            # slerp from ua to ub at radius ra
            w = ub - (ua @ ub) * ua
            nw = np.linalg.norm(w)
            if nw < 1e-12:                     # antipodal: any perpendicular direction
                w = (np.array([-ua[1], ua[0]]) if len(ua) == 2
                     else np.cross(ua, [1.0, 0, 0] if abs(ua[0]) < 0.9 else [0, 1.0, 0]))
                nw = np.linalg.norm(w)
            w = w / nw
            phi = ang * s / f
            u = np.cos(phi) * ua + np.sin(phi) * w
            du = (-np.sin(phi) * ua + np.cos(phi) * w) * ang / f
            return c + ra * u, ra * du
        r = ra + (rb - ra) * ((s - f) / (1 - f) if f < 1 else 1.0)
        return c + r * ub, (rb - ra) / (1 - f) * ub if f < 1 else np.zeros_like(ub)


def piw_path(piw: PIWResult, start, goal, com=None) -> PIWPath:
    """A path from ``start`` to ``goal`` (points in W) that stays inside one PIW interval.

    Straight when the segment's distance to the CM stays in the interval,
    else arc + radial. Raises :class:`InvalidRequestError` if the two points
    are not in the same PIW interval (no path inside the PIW joins them).
    """
    c = np.asarray(piw.com0 if com is None else com, dtype=float)
    dim = 2 if piw.planar else 3
    c = c[:dim] if len(c) >= dim else np.concatenate([c, np.zeros(dim - len(c))])
    a = np.asarray(start, dtype=float)[:dim]
    b = np.asarray(goal, dtype=float)[:dim]
    ka = piw.piw_component(float(np.linalg.norm(a - c)))
    kb = piw.piw_component(float(np.linalg.norm(b - c)))
    if ka < 0 or ka != kb:
        raise InvalidRequestError("start and goal are not in one PIW interval", field="goal",
                                  value=[float(x) for x in b],
                                  allowed=f"radii about the CM in one of {piw.piw_intervals}")
    lo, hi = piw.piw_intervals[ka]
    d = b - a
    t = float(np.clip(-(a - c) @ d / max(float(d @ d), 1e-300), 0.0, 1.0))
    if np.linalg.norm(a + t * d - c) >= lo:          # the farthest points are the ends (convexity)
        return PIWPath("straight", c, a, b, float(np.linalg.norm(d)))
    ra, rb = np.linalg.norm(a - c), np.linalg.norm(b - c)
    ang = float(np.arccos(np.clip((a - c) @ (b - c) / (ra * rb), -1, 1)))
    return PIWPath("arc+radial", c, a, b, float(ang * ra + abs(rb - ra)))


@dataclass
class ResolvedRateResult:
    """Free-floating resolved-rate motion along a path (:func:`resolved_rate`).

    Arrays at the integration steps: ``t`` (K,) [s], ``q`` (K, n) [rad],
    ``base`` (K, 3|7), ``ee`` (K, dim) and ``x_des`` (K, dim) [m],
    ``sigma`` (K,) = sigma_min(J*) [m/rad].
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


def resolved_rate(robot: Robot, base0, q0, path, T: float, steps: int = 200,
                  gain: float = 10.0) -> ResolvedRateResult:
    """Integrate ``qd = J*(base, q)^+ (x_des' + gain (x_des - x))`` with the base from momentum.

    The base pose follows ``v_b = Z(q) qd`` (zero momentum), so the CM stays
    where it was; ``J*`` is the position-row generalized Jacobian in W.
    ``x_des(t) = path(s(t))`` with the smooth time law ``s = 3 tau^2 - 2 tau^3``,
    ``tau = t / T``. Classical RK4, ``steps`` steps.

    Args:
        path: callable ``s -> (x(s), dx/ds)`` in W [m] (e.g. :class:`PIWPath`).
        T: duration [s]; gain: position feedback [1/s].
    """
    from ffplan.planner.model.simulate import base_pose_rate  # local import: simulate imports momentum only

    def law(t):
        tau = min(max(t / T, 0.0), 1.0)
        return 3 * tau ** 2 - 2 * tau ** 3, (6 * tau - 6 * tau ** 2) / T

    def rhs(t, b, q):
        s, sd = law(t)
        xd, dxds = path(s)
        J = mo.generalized_jacobian(robot, q, base=b, rows="position")
        x = robot.ee_position(b, q)
        qd = np.linalg.lstsq(J, dxds * sd + gain * (xd - x), rcond=None)[0]
        vb = mo.base_rate_map(robot, q) @ qd
        return base_pose_rate(robot, b, vb), qd

    def norm(b):
        if not robot.planar:
            b = b.copy()
            b[3:7] /= np.linalg.norm(b[3:7])
        return b

    h = T / steps
    b = np.asarray(base0, dtype=float).copy()
    q = np.asarray(q0, dtype=float).copy()
    ts, Q, B, E, X, S = [], [], [], [], [], []
    for i in range(steps + 1):
        t = i * h
        ts.append(t)
        Q.append(q.copy())
        B.append(b.copy())
        E.append(robot.ee_position(b, q))
        X.append(path(law(t)[0])[0])
        S.append(np.linalg.svd(mo.generalized_jacobian(robot, q, base=b, rows="position"),
                               compute_uv=False)[-1])
        if i == steps:
            break
        k1b, k1q = rhs(t, b, q)
        k2b, k2q = rhs(t + h / 2, norm(b + h / 2 * k1b), q + h / 2 * k1q)
        k3b, k3q = rhs(t + h / 2, norm(b + h / 2 * k2b), q + h / 2 * k2q)
        k4b, k4q = rhs(t + h, norm(b + h * k3b), q + h * k3q)
        b = norm(b + h / 6 * (k1b + 2 * k2b + 2 * k3b + k4b))
        q = q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
    return ResolvedRateResult(t=np.array(ts), q=np.array(Q), base=np.array(B), ee=np.array(E),
                              x_des=np.array(X), sigma=np.array(S))
