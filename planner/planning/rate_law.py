"""The seed's resolved-rate tracking as one compiled CasADi call (planar and spatial robots).

:func:`ffplan.planner.planning.seed_tracking.track_path` is the reference: the rate law

    qd = J^+ (xd_ref + K (x_ref - x)) + (I - J^+ J) (-k grad h)

evaluated with pinocchio and numpy at every stage of an explicit midpoint integration, about
a hundred Python evaluations per seed.  Here the same law is written on the CasADi twin
(:mod:`ffplan.planner.model.twin`), one midpoint step becomes one SX function and the whole
integration one ``mapaccum`` call; the abort test (joints beyond their limits by
:data:`~ffplan.planner.planning.seed_tracking.ABORT_LIMIT_RAD`, sigma_min below half the
margin, at the knots) is applied to the integrated nodes afterwards, which gives the same
nodes up to the abort point since the integration is deterministic.

Supported (:func:`supported`): the planar robots (2 position rows, the singularity rows
those) and the spatial ones (3 position rows; singularity rows the position rows or all six
of J*), free-floating or free-flying, with obstacles of every type and, on a spatial robot
whose problem keeps an arm-body margin, the body term
(:func:`~ffplan.planner.planning.seed_tracking.body_kept`, :func:`body_cost_sx`: the exact
segment-box distance, so the same term as the reference's).  Differences from the reference,
within its own approximations:

* the null-space gradient is exact (the reference differences it with
  :data:`~ffplan.planner.planning.seed_tracking.FD_STEP`);
* a link's distance to an obstacle box is the exact outside distance
  (:func:`ffplan.planner.ocp.segment_distance.box_sq`, 0 inside) where the reference samples
  the signed distance along the link;
* spatial: ``sigma_min`` of the singularity rows (6 x n, no closed form) enters the
  ``-log sigma`` term and its switch (below
  :data:`SIGMA_NULL_RANGE` x the margin) by the surrogate :func:`soft_neg_log_sigma`
  (``log tr((J J^T)^-64) / 128``): at most ``log(6) / 128`` above ``-log sigma_min``, with its
  gradient where the two smallest singular values differ by more than a few per cent (closer,
  the average of theirs, where the reference's differences jump between them), so the switch
  may turn on up to 1.4 % above the reference's sigma; the damping reads the position rows'
  sigma_min in closed form (:func:`sigma_3rows`), the abort the exact sigma_min of the knots
  (:func:`ffplan.planner.model.batch.sigma_mins`, one batched pass afterwards).

tests/test_rate_law.py compares the two.

Each function is built once per robot and structure (free-floating or not, obstacle types,
the body term) and kept on the robot; the step is compiled to C when the NLP's derivatives are
(:func:`ffplan.planner.ocp.compiled.enabled`, ``FFPLAN_JIT``; cached on disk like them, and in
the default mode compiled in the background while CasADi's VM evaluates it).  The
references along the path (minimum-jerk timing of the polyline) are computed in numpy.
"""
from __future__ import annotations

import threading

import casadi as ca
import numpy as np

from ffplan.planner.model.batch import sigma_mins
from ffplan.planner.model.body import base_box, body_segments
from ffplan.planner.model.momentum import singularity_rows
from ffplan.planner.model.robot import Robot
from ffplan.planner.model.twin import get_twin, quat_to_rot
from ffplan.planner.ocp import compiled
from ffplan.planner.ocp import segment_distance as sd
from ffplan.planner.ocp.structure import OBSTACLE_PARAMS, obstacle_parameters
from ffplan.planner.planning import seed_tracking as reference
from ffplan.planner.planning.path_timing import Polyline, minimum_jerk
from ffplan.planner.planning.seed_tracking import (
    ABORT_LIMIT_RAD,
    BODY_INFLUENCE_M,
    K_NULL,
    K_TRACK,
    OBSTACLE_INFLUENCE_M,
    PathTracking,
    body_kept,
    substeps_for,
    track_path,
)
from ffplan.planner.problem.spec import Problem

__all__ = ["supported", "TrackingLaw", "tracking_law", "track_path_compiled", "track", "sigma_3rows",
           "soft_neg_log_sigma", "box_sq_centred", "body_cost_sx", "SOFTMIN_SQUARINGS"]

SIGMA_TINY = 1e-12     # floor of sigma_min^2 under the square root (its gradient at 0) [m^2/rad^2]
DIST_TINY = 1e-12      # added to squared distances under the square root (a link through a centre) [m^2]
BOX_SAMPLES = 21       # points along a link for its depth inside a box
LIMIT_CENTRING = 0.1   # weight of the joint-centring term of h (as in null_gradient) [-]
SIGMA_NULL_RANGE = 3.0  # the -log(sigma) term of h is on below this x the margin (as in null_gradient)
OBSTACLE_WEIGHT = 50.0  # weight of the obstacle term of h (as in null_gradient) [1/m^2]
SORT6_NETWORK = ((0, 5), (1, 3), (2, 4), (1, 2), (3, 4), (0, 3), (2, 5), (0, 1), (2, 3), (4, 5),
                 (1, 2), (3, 4))   # comparators of a 6-input sorting network (Knuth 5.3.4)
SOFTMIN_SQUARINGS = 6   # spatial -log sigma_min surrogate: p = 2^this (soft_neg_log_sigma) [-]


def supported(robot: Robot) -> bool:
    """The compiled law covers this robot: a planar task (2 position rows) whose singularity
    rows are the position rows, or a spatial one (3 position rows; singularity rows of either
    kind)."""
    if robot.planar:
        return robot.ee_dim == 2 and singularity_rows(robot) == "position"
    return robot.ee_dim == 3


def _sigma_2rows(J):
    """Smallest singular value of a (2, n) SX matrix, closed form [m/rad]."""
    a, b, c = ca.dot(J[0, :], J[0, :]), ca.dot(J[0, :], J[1, :]), ca.dot(J[1, :], J[1, :])
    lam = 0.5 * (a + c) - ca.sqrt(0.25 * (a - c) ** 2 + b ** 2 + SIGMA_TINY ** 2)   # C1 at J J^T ~ I
    return ca.sqrt(ca.fmax(lam, SIGMA_TINY))


def sigma_3rows(J):
    """Smallest singular value of a (3, n) SX matrix [m/rad]: the least eigenvalue of the 3x3
    ``J J^T`` in closed form (the trigonometric solution of its characteristic cubic, the acos
    argument clipped to [-1, 1] where eigenvalues meet), floored at ``sqrt(SIGMA_TINY)``."""
    A = J @ J.T
    m = ca.trace(A) / 3
    off = A[0, 1] ** 2 + A[0, 2] ** 2 + A[1, 2] ** 2
    p = ca.sqrt(((A[0, 0] - m) ** 2 + (A[1, 1] - m) ** 2 + (A[2, 2] - m) ** 2 + 2 * off) / 6
                + SIGMA_TINY ** 2)
    r = ca.det((A - m * ca.SX.eye(3)) / p) / 2
    phi = ca.acos(ca.fmin(ca.fmax(r, -1), 1)) / 3
    return ca.sqrt(ca.fmax(m + 2 * p * ca.cos(phi + 2 * np.pi / 3), SIGMA_TINY))


def _spd_inverse(G):
    """Inverse of a symmetric positive definite (m, m) SX matrix by its Cholesky factor
    (``L^-T L^-1``; only the lower triangle of ``G`` is read).  The pivots are floored at
    :data:`SIGMA_TINY` (they are at least ``lambda_min(G)``, so the floor acts only where
    ``lambda_min < SIGMA_TINY``): at a singularity, where rounding makes a pivot 0 or
    negative, the inverse stays finite and large instead of NaN."""
    m = G.shape[0]
    L = [[None] * m for _ in range(m)]
    for j in range(m):
        pivot = G[j, j] - sum((L[j][k] ** 2 for k in range(j)), ca.SX(0))
        L[j][j] = ca.sqrt(ca.fmax(pivot, SIGMA_TINY))
        for i in range(j + 1, m):
            L[i][j] = (G[i, j] - sum((L[i][k] * L[j][k] for k in range(j)), ca.SX(0))) / L[j][j]
    X = [[ca.SX(0)] * m for _ in range(m)]            # X = L^-1, lower triangular
    for i in range(m):
        X[i][i] = 1 / L[i][i]
        for j in range(i):
            X[i][j] = -sum((L[i][k] * X[k][j] for k in range(j, i)), ca.SX(0)) / L[i][i]
    Xm = ca.vertcat(*[ca.horzcat(*row) for row in X])
    return Xm.T @ Xm


def soft_neg_log_sigma(Js):
    """Smooth surrogate of ``-log sigma_min(Js)`` for an (m, n) SX matrix of full row rank:
    ``log tr(G^-p) / (2 p)``, ``G = Js Js^T``, ``p = 2^SOFTMIN_SQUARINGS``.  Since
    ``lambda_min^-p <= tr(G^-p) <= m lambda_min^-p`` it lies in ``[-log sigma_min, -log
    sigma_min + log(m) / (2 p)]``, and its gradient is that of ``-log sigma_min`` up to the
    weights ``(sigma_min / sigma_i)^(2p)`` of the other singular values (smooth where two of
    them meet).  The powers are normalised squarings (``V <- V^2 / tr V^2``), so nothing
    overflows near a singularity; where ``lambda_min(G)`` falls below :data:`SIGMA_TINY`
    [m^2/rad^2] the Cholesky pivots' floor (:func:`_spd_inverse`) keeps it finite, its
    ``exp(-.)`` at most ``sqrt(m SIGMA_TINY)``."""
    V = _spd_inverse(Js @ Js.T)
    k = SOFTMIN_SQUARINGS
    t = ca.trace(V)
    log_tr = 2 ** k * ca.log(t)
    V = V / t
    for i in range(1, k + 1):
        V = V @ V
        t = ca.trace(V)
        log_tr = log_tr + 2 ** (k - i) * ca.log(t)
        V = V / t
    return log_tr / 2 ** (k + 1)


def _sort6(v: list) -> list:
    """Six SX scalars in ascending order (a 12-comparator sorting network of fmin / fmax)."""
    v = list(v)
    for i, j in SORT6_NETWORK:
        v[i], v[j] = ca.fmin(v[i], v[j]), ca.fmax(v[i], v[j])
    return v


def box_sq_centred(a, b, half):
    """Squared distance [m^2] of the segment ``[a, b]`` (3,) (SX) from the box of half extents
    ``half`` (3,) centred at 0 (0 when they meet): the piecewise-quadratic minimisation of
    :func:`ffplan.planner.model.body.closest_points` (the face-plane crossings sorted, here by
    a sorting network; on each of the 7 pieces the stationary point of the quadratic of the
    coordinates outside at its middle, clipped to it).  Exact as
    :func:`ffplan.planner.ocp.segment_distance.box_sq`, which tries all 26 sign choices, with
    half its operations; ``f`` is C1 along the segment, so the gradient (the minimiser held) is
    exact too."""
    d = b - a
    planes = []
    for i in range(3):
        inv = 1 / (d[i] + ca.if_else(d[i] >= 0, DIST_TINY, -DIST_TINY))
        planes += [ca.fmin(ca.fmax((s * half[i] - a[i]) * inv, 0), 1) for s in (1, -1)]
    T = [ca.SX(0)] + _sort6(planes) + [ca.SX(1)]
    out = None
    for lo, hi in zip(T[:-1], T[1:]):
        mid = 0.5 * (lo + hi)
        num, den = 0, 0
        for i in range(3):
            x = a[i] + mid * d[i]
            outside = ca.fabs(x) > half[i]
            num = num + ca.if_else(outside, (ca.sign(x) * half[i] - a[i]) * d[i], 0)
            den = den + ca.if_else(outside, d[i] ** 2, 0)
        t = ca.fmin(ca.fmax(ca.if_else(den > 0, num / (den + DIST_TINY), mid), lo), hi)
        f = ca.sumsqr(ca.fmax(ca.fabs(a + t * d) - half, 0))
        out = f if out is None else ca.fmin(out, f)
    return out


def body_cost_sx(robot: Robot, q, influence):
    """``sum_j max(0, influence - d_j(q))^2`` over the body segments
    (:func:`ffplan.planner.model.body.body_segments`), ``d_j`` the segment's exact distance
    from the body box [m] (:func:`box_sq_centred` in the box's axes, 0 when they meet), as SX
    of the joint angles ``q`` (n,) [rad]: the twin of
    :func:`ffplan.planner.planning.seed_tracking.body_cost` [m^2]."""
    tw, box = get_twin(robot), base_box(robot)
    ident = ca.DM(robot.identity_base())
    P = ca.horzcat(tw.joint_origins(ident, q), tw.ee_pos(ident, q))          # base frame (3, n + 1)
    E = ca.DM(box.rotation).T @ (P - ca.repmat(ca.DM(box.center), 1, P.shape[1]))
    half = ca.DM(box.size / 2)
    cost = 0
    for j in body_segments(robot):
        d = ca.sqrt(box_sq_centred(E[:, j], E[:, j + 1], half) + DIST_TINY)
        cost = cost + ca.fmax(0, influence - d) ** 2
    return cost


def _distance(typ: str, a, b, par):
    """Signed distance [m] of the segment ``[a, b]`` (2|3,) to an obstacle with the
    :func:`~ffplan.planner.ocp.structure.obstacle_parameters` ``par`` (< 0: they meet).  A box:
    the exact distance outside; when the segment meets it, the deepest of
    :data:`BOX_SAMPLES` points along the segment (``max_i |p_i - c_i| - h_i``), so the null-space
    term pushes a link out of a box as the reference's sampled distance does."""
    dim = int(a.numel())
    c, size, radius = par[0:dim], par[3:3 + dim], par[7]
    if typ == "sphere":
        return ca.sqrt(sd.point_sq(a, b, c) + DIST_TINY) - size[0]
    if typ == "capsule":
        return ca.sqrt(sd.segment_sq(a, b, c - size, c + size) + DIST_TINY) - radius
    out_sq = sd.box_sq(a, b, c, size)
    depth = ca.mmin(ca.vertcat(*[ca.mmax(ca.fabs(a + f * (b - a) - c) - size)
                                 for f in np.linspace(0.0, 1.0, BOX_SAMPLES)]))
    return ca.if_else(out_sq > DIST_TINY, ca.sqrt(out_sq + DIST_TINY), ca.fmin(depth, 0))


class TrackingLaw:
    """The rate law and one midpoint step of it, as CasADi functions, for one structure.

    ``step(x, ref, p) -> (x_next, out)``: ``x = [q (n); base (3|7)]``; ``ref = [x_ref,
    xd_ref]`` at the step's start and midpoint (4 d) [m, m/s], ``d = robot.ee_dim``; ``p =
    [h [s], margin [m/rad], obstacle gain [-], (only with ``body``:) body influence [m] and
    weight [1/m^2], obstacle parameters (OBSTACLE_PARAMS each)]``; ``out = [qd (n) at the
    start [rad/s], sigma_min of the singularity rows at the start [m/rad]]`` (spatial: the surrogate's,
    :func:`soft_neg_log_sigma`, within a factor ``m^(-1/2p)`` below it).  ``body``: the
    null-space cost has the body term (:func:`body_cost_sx`; spatial robots).
    """

    def __init__(self, robot: Robot, free_floating: bool, obstacle_types: tuple[str, ...],
                 body: bool = False):
        self.robot, self.free_floating, self.obstacle_types = robot, free_floating, obstacle_types
        self.body = bool(body) and not robot.planar
        n, d = robot.n, robot.ee_dim
        self._obs0 = 5 if self.body else 3              # first obstacle parameter
        self.nx, self.nref = n + robot.pose_dim, 4 * d
        self.np = self._obs0 + OBSTACLE_PARAMS * len(obstacle_types)
        q, base = ca.SX.sym("q", n), ca.SX.sym("base", robot.pose_dim)
        xr, xdr = ca.SX.sym("x_ref", d), ca.SX.sym("xd_ref", d)
        p = ca.SX.sym("p", self.np)
        rate = self._rate if robot.planar else self._rate_spatial
        qd, brate, sigma = rate(q, base, xr, xdr, p)
        self.rate = ca.Function("seed_rate", [q, base, xr, xdr, p], [qd, brate, sigma])
        self.step = self._step_function()
        self._maps: dict[tuple, ca.Function] = {}
        self._compiled: tuple | None = None     # (the step's final evaluation, its level)
        self._current: tuple = (self.step, "vm")  # the best evaluation so far (background mode)
        self._level = -1                        # its index in compiled.LEVELS (-1: the VM)

    def _rate(self, q, base, xr, xdr, p):
        robot, tw = self.robot, get_twin(self.robot)
        margin, gain = p[1], p[2]
        if self.free_floating:
            J = tw.jstar(base, q)
        else:
            J = tw.ee_jacobian(base, q)[[0, 1], robot.nb:]
        x = tw.ee_pos(base, q)
        sigma = _sigma_2rows(J)
        damp = ca.if_else(sigma > margin, 0, margin - sigma + 1e-4)
        Jp = J.T @ ca.inv(J @ J.T + damp ** 2 * ca.SX.eye(2))
        qd = Jp @ (xdr + K_TRACK * (xr - x))
        if robot.n > robot.ee_dim:
            h = self._null_cost(q, base, sigma, margin, gain, p)
            null = -K_NULL * ca.gradient(h, q)
            qd = qd + null - Jp @ (J @ null)
        if not self.free_floating:
            return qd, ca.SX.zeros(3), sigma
        vb = tw.Z(q) @ qd
        c, s = ca.cos(base[2]), ca.sin(base[2])
        brate = ca.vertcat(c * vb[0] - s * vb[1], s * vb[0] + c * vb[1], vb[2])
        return qd, brate, sigma

    def _rate_spatial(self, q, base, xr, xdr, p):
        """The spatial law: J* (or J_q) from one twin frame Jacobian and ``Z(q)``; the damping
        from the position rows' exact sigma_min (:func:`sigma_3rows`), the null-space
        ``-log sigma_min`` of the singularity rows by :func:`soft_neg_log_sigma`; the base
        pose rate with the quaternion's ``0.5 q (x) (omega, 0)``."""
        robot, tw = self.robot, get_twin(self.robot)
        nb, margin, gain = robot.nb, p[1], p[2]
        Jee = tw.ee_jacobian(base, q)
        Z = tw.z_centroidal(q) if self.free_floating else None
        Jall = Jee[:, nb:] + Jee[:, :nb] @ Z if self.free_floating else Jee[:, nb:]
        J = Jall[0:3, :]
        sigma = sigma_3rows(J)
        damp = ca.if_else(sigma > margin, 0, margin - sigma + 1e-4)
        Jp = J.T @ ca.inv(J @ J.T + damp ** 2 * ca.SX.eye(3))
        qd = Jp @ (xdr + K_TRACK * (xr - tw.ee_pos(base, q)))
        neg_log = soft_neg_log_sigma(Jall if singularity_rows(robot) == "full" else J)
        if robot.n > robot.ee_dim:
            h = self._null_cost(q, base, ca.exp(-neg_log), margin, gain, p, neg_log)
            null = -K_NULL * ca.gradient(h, q)
            qd = qd + null - Jp @ (J @ null)
        if not self.free_floating:
            return qd, ca.SX.zeros(robot.pose_dim), ca.exp(-neg_log)
        vb = Z @ qd
        x, y, z, w = base[3], base[4], base[5], base[6]
        wx, wy, wz = vb[3], vb[4], vb[5]
        dquat = 0.5 * ca.vertcat(w * wx + y * wz - z * wy, w * wy + z * wx - x * wz,
                                 w * wz + x * wy - y * wx, -x * wx - y * wy - z * wz)
        return qd, ca.vertcat(quat_to_rot(base[3:7]) @ vb[0:3], dquat), ca.exp(-neg_log)

    def _null_cost(self, q, base, sigma, margin, gain, p, neg_log=None):
        """h(q) of :func:`~ffplan.planner.planning.seed_tracking.null_gradient`: joint centring,
        ``-log sigma`` near the margin (its value frozen where it is off; ``neg_log``: the
        spatial surrogate of it), links near obstacles, the body term (:attr:`body`)."""
        robot = self.robot
        lo, hi = robot.lower, robot.upper
        mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        h = LIMIT_CENTRING * ca.sumsqr((q - mid) / half)
        s0 = ca.if_else(sigma < SIGMA_NULL_RANGE * margin, 1, 0)
        # d(-log sigma)/dq = -grad(sigma)/sigma; sigma >= sqrt(SIGMA_TINY) here
        h = h - s0 * ca.log(sigma) if neg_log is None else h + s0 * neg_log
        if self.obstacle_types:
            tw = get_twin(robot)
            P = ca.horzcat(tw.joint_origins(base, q)[0:robot.ee_dim, :], tw.ee_pos(base, q))
            cost = 0
            for i, typ in enumerate(self.obstacle_types):
                par = p[self._obs0 + OBSTACLE_PARAMS * i: self._obs0 + OBSTACLE_PARAMS * (i + 1)]
                for j in range(robot.n):
                    d = _distance(typ, P[:, j], P[:, j + 1], par)
                    cost = cost + ca.fmax(0, OBSTACLE_INFLUENCE_M - d) ** 2
            h = h + OBSTACLE_WEIGHT * gain * cost
        if self.body:
            h = h + p[4] * body_cost_sx(robot, q, p[3])
        return h

    def _normalized(self, b):
        """The base pose with its quaternion of unit norm (planar: unchanged; as
        :func:`ffplan.planner.model.robot.normalize_base` after every stage)."""
        return b if self.robot.planar else ca.vertcat(b[0:3], b[3:7] / ca.norm_2(b[3:7]))

    def _step_function(self) -> ca.Function:
        n = self.robot.n
        x, ref, p = ca.SX.sym("x", self.nx), ca.SX.sym("ref", self.nref), ca.SX.sym("p", self.np)
        q, b, hh = x[:n], x[n:], p[0]
        d = self.nref // 4
        k1, b1, s1 = self.rate(q, b, ref[0:d], ref[d:2 * d], p)
        qm, bm = q + hh / 2 * k1, self._normalized(b + hh / 2 * b1)
        k2, b2, _ = self.rate(qm, bm, ref[2 * d:3 * d], ref[3 * d:4 * d], p)
        x_next = ca.vertcat(q + hh * k2, self._normalized(b + hh * b2))
        return ca.Function("seed_step", [x, ref, p], [x_next, ca.vertcat(k1, s1)])

    def integrator(self, steps: int) -> ca.Function:
        """``steps`` midpoint steps in one call: ``(x0, [REF (4 d, steps); P (np, steps)]) -> (X
        (nx, steps), OUT (n + 1, steps))``, ``d = robot.ee_dim`` (the references and parameters
        stacked: each numpy argument of a CasADi call costs a conversion)."""
        with _LOCK:
            step, level = self.evaluated_step()
            F = self._maps.get((steps, level))
            if F is None:
                acc = step.mapaccum("seed_track", steps)
                x0, rp = ca.MX.sym("x0", self.nx), ca.MX.sym("ref_p", self.nref + self.np, steps)
                F = self._maps[(steps, level)] = ca.Function(
                    "seed_track_stacked", [x0, rp], acc.call([x0, rp[:self.nref, :], rp[self.nref:, :]]))
            return F

    def evaluated_step(self) -> tuple[ca.Function, str]:
        """The step and its evaluation (``"vm"`` or the flags): compiled to C when
        :func:`ffplan.planner.ocp.compiled.enabled` (cached on disk); in the background mode
        the best level on disk, the others compiled in the background meanwhile (the SX
        function, CasADi's VM, until one is there).  Called with the module's lock held."""
        if self._compiled is not None:
            return self._compiled
        mode = compiled.mode()
        if mode == "off":
            self._compiled = (self.step, "vm")
            return self._compiled
        if mode == "now":
            self._compiled = (compiled.compile_function(self.step)[0], " ".join(compiled.DEFAULT_FLAGS))
            return self._compiled
        best, missing = compiled.best_available([(self.step, False)], self._level)
        if best is not None:
            self._level, self._current = best[0], (best[2][0], " ".join(best[1]))
        if not missing:                     # the best level (or the last that did not fail)
            self._compiled = self._current
        return self._current


_LOCK = threading.Lock()     # one build / compile of a law at a time (the service plans in threads)


def tracking_law(robot: Robot, free_floating: bool, obstacle_types: tuple[str, ...],
                 body: bool = False) -> TrackingLaw:
    """The (cached on ``robot``) :class:`TrackingLaw` of a structure."""
    with _LOCK:
        laws = robot.__dict__.setdefault("_tracking_laws", {})
        key = (bool(free_floating), tuple(obstacle_types), bool(body))
        law = laws.get(key)
        if law is None:
            law = laws[key] = TrackingLaw(robot, free_floating, tuple(obstacle_types), body)
        return law


def _references(path: Polyline, T: float, times) -> np.ndarray:
    """``[x_ref, xd_ref]`` of the minimum-jerk timing of ``path`` at ``times`` [s]. Shape (K, 4)."""
    s, ds, _ = minimum_jerk(np.asarray(times) / T)
    L = path.length
    x, tangent = path.at_many(L * s)
    return np.hstack([x, tangent * (L * ds / T)[:, None]])


def _first_abort(robot: Robot, Q, sigma, margin: float, sub: int) -> int | None:
    """The first knot node (every ``sub``-th, before the last) where the reference aborts; a
    node that is not finite stops it too (at the knot before it; the reference would return
    it)."""
    bad = (np.any(Q[:-1] < robot.lower - ABORT_LIMIT_RAD, axis=1)
           | np.any(Q[:-1] > robot.upper + ABORT_LIMIT_RAD, axis=1) | ~(sigma >= 0.5 * margin))
    knot = np.arange(len(bad)) % sub == 0
    bad[~knot] = False
    finite = np.all(np.isfinite(Q), axis=1)
    if not finite.all():
        first = int(np.flatnonzero(~finite)[0])
        bad[np.flatnonzero(knot[:first])[-1] if first > 0 else 0] = True
    idx = np.flatnonzero(bad)
    return int(idx[0]) if len(idx) else None


def track_path_compiled(problem: Problem, robot: Robot, path: Polyline, margin: float,
                        obs_gain: float = 1.0) -> PathTracking:
    """:func:`~ffplan.planner.planning.seed_tracking.track_path` by the compiled law (the
    robot must be :func:`supported`)."""
    T, N = problem.horizon.duration, problem.horizon.intervals
    sub = substeps_for(problem)
    steps = N * sub
    h = T / steps
    t = np.arange(steps + 1) * h
    t[-1] = T
    body = body_kept(problem, robot)
    law = tracking_law(robot, problem.free_floating, tuple(o.type for o in problem.obstacles), body)
    R = _references(path, T, np.concatenate([t[:-1], t[:-1] + h / 2]))
    REF = np.hstack([R[:steps], R[steps:]]).T
    par = np.concatenate([[h, margin, obs_gain]]
                         # the body weight read per call (a test turns the term off by it)
                         + ([[problem.limits.body_clearance_m + BODY_INFLUENCE_M, reference.BODY_WEIGHT]]
                            if body else [])
                         + [obstacle_parameters(o, robot.planar) for o in problem.obstacles])
    base0 = np.asarray(problem.start.base, dtype=float)
    x0 = np.concatenate([problem.start.q, base0])
    X, OUT = law.integrator(steps)(x0, np.vstack([REF, np.tile(par[:, None], (1, steps))]))
    X, OUT = np.asarray(X), np.asarray(OUT)
    n = robot.n
    Q = np.vstack([problem.start.q, X[:n].T])
    B = np.vstack([base0, X[n:].T])
    QD = np.vstack([OUT[:n].T, np.zeros((1, n))])
    sigma = OUT[n] if robot.planar else _knot_sigmas(problem, robot, Q, sub)
    k = _first_abort(robot, Q, sigma, margin, sub)
    aborted = k is not None
    if aborted:
        Q, B, QD = Q[: k + 1], B[: k + 1], QD[: k + 1].copy()
        QD[k] = 0.0
    else:
        QD[0] = 0.0
    return PathTracking(q=Q, qd=QD, x_end=robot.ee_position(B[-1], Q[-1]), t_end=float(t[len(Q) - 1]),
                        aborted=aborted, substeps=sub)


def _knot_sigmas(problem: Problem, robot: Robot, Q, sub: int) -> np.ndarray:
    """sigma_min of the singularity rows at the knot nodes (every ``sub``-th) of ``Q[:-1]`` that
    are finite, exact (:func:`ffplan.planner.model.batch.sigma_mins`, one batched pass), inf at
    the other nodes (the abort test reads the knots only) [m/rad]. Shape (len(Q) - 1,)."""
    out = np.full(len(Q) - 1, np.inf)
    idx = np.arange(0, len(Q) - 1, sub)
    idx = idx[np.all(np.isfinite(Q[idx]), axis=1)]
    if len(idx):
        out[idx] = sigma_mins(robot, Q[idx], free_floating=problem.free_floating)
    return out


def track(problem: Problem, robot: Robot, path: Polyline, margin: float,
          obs_gain: float = 1.0) -> PathTracking:
    """The seed's tracking: compiled where :func:`supported`, else the reference."""
    if supported(robot):
        return track_path_compiled(problem, robot, path, margin, obs_gain)
    return track_path(problem, robot, path, margin, obs_gain)
