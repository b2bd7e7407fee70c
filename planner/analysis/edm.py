"""The Enhanced Disturbance Map (paper Sec. V-A).

Under zero momentum a joint motion ``dq`` turns the spacecraft by
``dTheta = z2(q) dq`` (eq. 8; ``z2`` = angular rows of ``Z = -A^-1 B``,
:func:`ffplan.planner.model.momentum.edm_matrix`).  The SVD of ``z2`` gives, at every
configuration, the directions of zero disturbance (its null space) and the
largest disturbance per unit joint motion (its largest singular value,
``sigma_max`` [rad/rad]).

* planar2 (z2 is 1 x 2): the null space is a line field in the joint plane;
  its integral curves are the *minimum-disturbance lines* of Fig. 6, which
  :func:`edm_lines` traces with RK4 from seeds, coloured by ``sigma_max``.
* planar3 (1 x 3): the null space is a plane at each q.  This 2-D
  distribution is not integrable in general (the nonholonomy of Sec. VI-F),
  so :func:`min_disturbance_surface` sweeps the surface of Fig. 8 from an
  integral curve along a first null field (the *spine*) and, from each spine
  point, integral curves along the second, orthogonal null field (the
  *ribs*).  Every mesh point is reached from ``q0`` with zero disturbance
  along spine then rib; an arbitrary path inside the surface is not
  disturbance-free.
* spatial robots: :func:`disturbance_svd` (3 x n).

The unit null vectors are continuous functions of q (no sign flips):
planar2 ``n = (-g2, g1) / |g|``; planar3 ``n_a = P e / |P e|`` with ``P`` the
projector onto null(g) and ``e`` a fixed joint axis, ``n_b = g x n_a / |g x n_a|``.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ffplan.planner.model import momentum as mo
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model.robot import Robot

log = logging.getLogger(__name__)


def z2(robot: Robot, q) -> np.ndarray:
    """EDM disturbance matrix ``G = z2(q)`` [rad/rad]. Shape (1, n) planar, (3, n) spatial."""
    return mo.edm_matrix(robot, q)


def disturbance_svd(robot: Robot, q):
    """SVD of z2: ``(U, S, Vt)``; ``S[0]`` is the largest disturbance per unit joint motion
    [rad/rad] along ``Vt[0]``; rows ``Vt[len(S):]`` (and rows of zero S) span the null space."""
    return np.linalg.svd(z2(robot, q))


def max_disturbance(robot: Robot, q) -> float:
    """Largest singular value of z2 [rad/rad]."""
    return float(np.linalg.svd(z2(robot, q), compute_uv=False)[0])


def _need_planar(robot, n):
    if not robot.planar or robot.n != n:
        raise InvalidRequestError(f"this EDM tool needs a planar robot with {n} joints",
                                  field="robot", value=robot.name,
                                  allowed="planar2" if n == 2 else "planar3")


def null_direction(robot: Robot, q) -> np.ndarray:
    """Unit minimum-disturbance direction of a planar 2-joint robot, ``(-g2, g1)/|g|``. Shape (2,)."""
    g = z2(robot, q)[0]
    return np.array([-g[1], g[0]]) / np.linalg.norm(g)


def null_frame(robot: Robot, q, ref_axis: int = 0):
    """Orthonormal null basis ``(n_a, n_b)`` of z2 for a planar 3-joint robot, and ``g`` (the row)."""
    g = z2(robot, q)[0]
    u = g / np.linalg.norm(g)
    e = np.zeros(3)
    e[ref_axis] = 1.0
    a = e - (u @ e) * u
    a /= np.linalg.norm(a)
    b = np.cross(u, a)
    return a, b / np.linalg.norm(b), g


@dataclass
class EDMGrid:
    """``sigma_max`` of z2 and the unit null direction over a joint-plane grid (planar2).

    ``sigma[i, j]`` [rad/rad] and ``null[i, j]`` (unit, shape (2,)) at ``(q1[i], q2[j])``.
    """

    q1: np.ndarray
    q2: np.ndarray
    sigma: np.ndarray
    null: np.ndarray


def edm_grid(robot: Robot, n_grid: int = 41) -> EDMGrid:
    """Evaluate the planar2 EDM on an ``n_grid`` x ``n_grid`` grid over the joint limits."""
    _need_planar(robot, 2)
    q1 = np.linspace(robot.lower[0], robot.upper[0], n_grid)
    q2 = np.linspace(robot.lower[1], robot.upper[1], n_grid)
    sig = np.empty((n_grid, n_grid))
    nul = np.empty((n_grid, n_grid, 2))
    for i, a in enumerate(q1):
        for j, b in enumerate(q2):
            g = z2(robot, (a, b))[0]
            sig[i, j] = np.linalg.norm(g)
            nul[i, j] = np.array([-g[1], g[0]]) / sig[i, j]
    return EDMGrid(q1=q1, q2=q2, sigma=sig, null=nul)


@dataclass
class EDMLine:
    """A minimum-disturbance line (integral curve of the null field).

    ``s`` arc length in joint space from the seed [rad] (negative backwards),
    shape (K,); ``q`` (K, n) [rad]; ``sigma`` (K,) = sigma_max of z2 there [rad/rad];
    ``tangent`` (K, n) unit null direction at each point (``dq/ds``).
    """

    s: np.ndarray
    q: np.ndarray
    sigma: np.ndarray
    tangent: np.ndarray


def integrate_field(field, q0, length: float, step: float, lower, upper):
    """RK4 integral curve of a unit vector field ``field(q) -> (n,)`` from ``q0``.

    Integrates forward for ``length`` [rad] of arc (negative: backwards) or
    until it leaves ``[lower, upper]``. Returns ``(s, q, tangent)`` arrays.
    """
    sgn = 1.0 if length >= 0 else -1.0
    h = sgn * step
    q = np.asarray(q0, dtype=float).copy()
    S, Q, T = [0.0], [q.copy()], [field(q)]
    nsteps = int(np.ceil(abs(length) / step))
    for i in range(nsteps):
        k1 = T[-1]
        k2 = field(q + h / 2 * k1)
        k3 = field(q + h / 2 * k2)
        k4 = field(q + h * k3)
        qn = q + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if np.any(qn < lower) or np.any(qn > upper):
            break
        q = qn
        S.append((i + 1) * h)
        Q.append(q.copy())
        T.append(field(q))
    return np.array(S), np.array(Q), np.array(T)


def edm_line(robot: Robot, q0, length: float = 2 * np.pi, step: float = 0.02,
             both: bool = True) -> EDMLine:
    """The planar2 minimum-disturbance line through ``q0`` (forward and, if ``both``, backward)."""
    _need_planar(robot, 2)

    def field(q):
        return null_direction(robot, q)

    s, q, t = integrate_field(field, q0, length, step, robot.lower, robot.upper)
    if both:
        sb, qb, tb = integrate_field(field, q0, -length, step, robot.lower, robot.upper)
        s = np.concatenate([sb[::-1], s[1:]])
        q = np.vstack([qb[::-1], q[1:]])
        t = np.vstack([tb[::-1], t[1:]])
    sig = np.array([max_disturbance(robot, qq) for qq in q])
    return EDMLine(s=s, q=q, sigma=sig, tangent=t)


def edm_lines(robot: Robot, n_seeds: int = 12, step: float = 0.03, spacing: float | None = None,
              max_length: float = 4 * np.pi) -> list[EDMLine]:
    """A family of planar2 minimum-disturbance lines covering the joint plane (Fig. 6).

    Seeds on an ``n_seeds`` x ``n_seeds`` grid; a seed closer than ``spacing``
    [rad] (default: half the seed spacing) to an existing line is skipped.
    """
    _need_planar(robot, 2)
    g1 = np.linspace(robot.lower[0], robot.upper[0], n_seeds + 2)[1:-1]
    g2 = np.linspace(robot.lower[1], robot.upper[1], n_seeds + 2)[1:-1]
    sp = spacing if spacing is not None else 0.5 * (g1[1] - g1[0])
    lines: list[EDMLine] = []
    pts = np.zeros((0, 2))
    for a in g1:
        for b in g2:
            q0 = np.array([a, b])
            if len(pts) and np.min(np.linalg.norm(pts - q0, axis=1)) < sp:
                continue
            ln = edm_line(robot, q0, length=max_length, step=step)
            lines.append(ln)
            pts = np.vstack([pts, ln.q])
    return lines


@dataclass
class EDMSurface:
    """Minimum-disturbance surface of a planar 3-joint robot through ``q0`` (Fig. 8).

    ``q[i, j]`` [rad], shape (n_spine, n_rib, 3): rib j of spine point i
    (``j = n_rib // 2`` is the spine itself); ``sigma`` (n_spine, n_rib) =
    sigma_max of z2 [rad/rad]; ``valid`` (n_spine, n_rib) False where a rib
    left the joint limits (the point is then repeated).  ``spine_s``, ``rib_s``:
    arc lengths [rad].
    """

    q0: np.ndarray
    q: np.ndarray
    sigma: np.ndarray
    valid: np.ndarray
    spine_s: np.ndarray
    rib_s: np.ndarray
    ref_axis: int


def min_disturbance_surface(robot: Robot, q0, half_spine: float = 1.5, half_rib: float = 1.5,
                            n_spine: int = 21, n_rib: int = 21, step: float = 0.025,
                            ref_axis: int | None = None) -> EDMSurface:
    """Sweep the planar3 minimum-disturbance surface through ``q0``.

    Spine: integral curve of ``n_a`` through ``q0`` over ``[-half_spine, half_spine]`` [rad];
    ribs: integral curves of ``n_b`` from each spine point over ``[-half_rib, half_rib]``.
    ``ref_axis``: the joint axis ``e`` defining ``n_a`` (default: the one most
    orthogonal to ``g(q0)``).
    """
    _need_planar(robot, 3)
    q0 = np.asarray(q0, dtype=float)
    if ref_axis is None:
        ref_axis = int(np.argmin(np.abs(z2(robot, q0)[0])))
    lo, hi = robot.lower, robot.upper

    def fa(q):
        return null_frame(robot, q, ref_axis)[0]

    def fb(q):
        return null_frame(robot, q, ref_axis)[1]

    def sample(field, start, half, count):
        """Points at arc lengths linspace(-half, half, count) along the field's curve."""
        ss = np.linspace(-half, half, count)
        out = np.repeat(start[None], count, axis=0)
        ok = np.zeros(count, dtype=bool)
        c = count // 2
        ok[c] = True
        for sgn, idx in ((1.0, range(c + 1, count)), (-1.0, range(c - 1, -1, -1))):
            prev = start
            s_prev = 0.0
            for k in idx:
                ds = abs(ss[k]) - s_prev
                nsub = max(1, int(np.ceil(ds / step)))
                _, qq, _ = integrate_field(field, prev, sgn * ds, ds / nsub, lo, hi)
                if len(qq) < nsub + 1:
                    break
                prev = qq[-1]
                s_prev = abs(ss[k])
                out[k] = prev
                ok[k] = True
            # beyond an exit the last valid point is repeated
            last = None
            for k in idx:
                if ok[k]:
                    last = out[k]
                elif last is not None:
                    out[k] = last
        return ss, out, ok

    spine_s, spine, sok = sample(fa, q0, half_spine, n_spine)
    Q = np.empty((n_spine, n_rib, 3))
    V = np.zeros((n_spine, n_rib), dtype=bool)
    rib_s = np.linspace(-half_rib, half_rib, n_rib)
    for i in range(n_spine):
        _, rib, rok = sample(fb, spine[i], half_rib, n_rib)
        Q[i] = rib
        V[i] = rok & sok[i]
    sig = np.array([[max_disturbance(robot, Q[i, j]) for j in range(n_rib)] for i in range(n_spine)])
    return EDMSurface(q0=q0, q=Q, sigma=sig, valid=V, spine_s=spine_s, rib_s=rib_s,
                      ref_axis=ref_axis)


def line_trajectory(s, q_path, tangents, speed: float = 0.5):
    """Knots ``(t, q, qd)`` for moving along an integral curve at constant joint-space speed.

    ``s`` (K,) arc length [rad] (as returned by :func:`integrate_field`, the
    curve being parameterised by arc length since the field is unit),
    ``q_path`` (K, n) [rad], unit ``tangents`` (K, n); ``speed`` [rad/s].
    The cubic Hermite interpolant of these knots (the plan convention)
    follows the curve to O(ds^4).
    """
    s = np.asarray(s, dtype=float)
    return (s - s[0]) / speed, np.asarray(q_path, dtype=float), np.asarray(tangents, dtype=float) * speed
