"""Path constraints on every interval: fuel slacks, torque limits, singularity margin, PIW band,
obstacle clearance.

Knot constraints are taken at the interval's end knot ``k+1`` (the start knot is
fixed and checked when the problem is loaded).  Registered in
:data:`ffplan.planner.ocp.terms.CONSTRAINT_REGISTRY`.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ffplan.planner.ocp import segment_distance as sd
from ffplan.planner.ocp.body_planes import PLANE_VALUES
from ffplan.planner.ocp.limit_terms import TORQUE_HEADROOM
from ffplan.planner.ocp.quaternion import attitude_rot
from ffplan.planner.ocp.term import Constraint

__all__ = ["FuelSlack", "TorqueLimits", "SigmaMargin", "PIWBand", "ObstacleClearance", "BodyClearance",
           "world_points", "to_world", "attitude_at", "SMOOTH_M", "SIGMA_FRACTIONS"]

SMOOTH_M = 1e-4   # smoothing of the obstacle distance at 0 [m]: overstates it by <= SMOOTH_M^2 / 2d
SIGMA_FRACTIONS = (0.5, 1.0)   # where in an interval (fractions of h) SigmaMargin holds: midpoint, end knot


class FuelSlack(Constraint):
    """``s_j - w_j >= 0`` and ``s_j + w_j >= 0`` at the Gauss nodes: the slacks bound the
    jet wrench ``|w|`` [N, N m] (free-flying with fuel)."""

    name = "fuel"
    equality = False

    def active(self, s):
        return s.fuel

    def expr(self, ctx):
        rows = []
        for j, c in enumerate(map(float, ctx.gauss_nodes)):
            wj = ctx.blocks.wrench(*ctx.at(c * ctx.h), ctx.u)
            rows.append(ca.vertcat(ctx.slacks[:, j] - wj, ctx.slacks[:, j] + wj))
        return ca.vertcat(*rows)


class TorqueLimits(Constraint):
    """``|tau| <= (1 - TORQUE_HEADROOM) tau_max`` [N m] at both knots of the interval, with the
    interval's acceleration (free-floating: ``H* qdd + c*``; free-flying: base held); the
    headroom (:data:`ffplan.planner.ocp.limit_terms.TORQUE_HEADROOM`) is the feedback's share
    when the plan is flown.  ``ocp.torque_scale`` (shape (N, n), default all ones) scales the
    bound of joint j on interval k, where the torques between the knots exceed the limit
    (:func:`ffplan.planner.planning.torque_limits.tighten_torque_rows`)."""

    name = "torque"
    equality = False

    def active(self, s):
        return s.torque

    def expr(self, ctx):
        b = ctx.blocks
        tau = b.torque_ff if ctx.s.free_floating else b.torque_fixed
        return ca.vertcat(tau(ctx.q, ctx.qd, ctx.u), tau(ctx.q1, ctx.qd1, ctx.u))

    def bounds(self, ocp, rows):
        n = ocp.robot.n
        tmax = np.broadcast_to(np.asarray(ocp.problem.limits.torque, dtype=float), (n,))
        tt = tmax * (1.0 - TORQUE_HEADROOM)
        if ocp.torque_scale is None:
            tt = np.tile(tt, rows // n)
        else:             # rows (interval k, its two knots, joint j): scale[k, j] at both knots
            tt = np.repeat(np.asarray(ocp.torque_scale, dtype=float) * tt, 2, axis=0).ravel()
        return -tt, tt


class SigmaMargin(Constraint):
    """``sigma_min(J*) >= eps`` at the interval's midpoint and its end knot (``Blocks.sigma_con``;
    free-flying: ``Blocks.sigma_con_fixed``, the fixed-base Jacobian's), values >= 0.

    The joints at the midpoint are exact (the interval's double integrator, ``ctx.at``): at the
    knots alone a path may cross a singular set between two of them (the spatial arm's elbow
    straight) with every knot outside the margin.  The midpoint rows are closed values
    (``ctx.closed``, :meth:`ffplan.planner.ocp.blocks.Blocks.margin_derivs`): their second
    derivatives are taken in the n joints there, not in the interval's 3n + 1 variables.  The
    dense check gates the margin between the points
    (:data:`ffplan.planner.results.dense_check.DENSE_SIGMA_REL_TOL`).  Rows per interval: the
    margin's rows x :data:`SIGMA_FRACTIONS`."""

    name = "sigma"
    equality = False

    def active(self, s):
        return s.sigma

    def expr(self, ctx):
        b, fixed = ctx.blocks, not ctx.s.free_floating
        sig = b.sigma_con_fixed if fixed else b.sigma_con
        D = b.margin_derivs(fixed)
        eps = ctx.p[ctx.lay["eps"]]
        rows = []
        for f in SIGMA_FRACTIONS:
            if f == 1.0:
                rows.append(sig(ctx.q1, eps))
                continue
            qf = ctx.at(f * ctx.h)[0]
            rows.append(ctx.closed(sig(qf, eps), qf, lambda y, lam: D(y, eps, lam)))
        return ca.vertcat(*rows)


class PIWBand(Constraint):
    """``R_lo^2 <= |p_E - c|^2 <= R_hi^2`` [m^2] at the end knot: the end effector stays in
    the PIW radius band of the start and goal."""

    name = "piw"
    equality = False

    def active(self, s):
        return s.piw

    def expr(self, ctx):
        return ca.sumsqr(ctx.blocks.r_local(ctx.q1))

    def bounds(self, ocp, rows):
        lo, hi = ocp.piw_band
        return np.full(rows, lo ** 2), np.full(rows, hi ** 2)


def to_world(ctx, P, q, att):
    """Points ``P`` given in base axes with the base at the origin (3, K), as functions of the
    joints ``q``, placed in W [m]: the CM relation (free-floating) or the held base.
    Shape (2|3, K)."""
    s, b = ctx.s, ctx.blocks
    k = P.shape[1]
    if s.free_floating:
        rel = P - ca.repmat(b.c_local(q), 1, k)
        if s.planar:
            return ca.repmat(ctx.c0[:2], 1, k) + attitude_rot(True, att) @ rel[:2, :]
        return ca.repmat(ctx.c0, 1, k) + attitude_rot(False, att) @ rel
    if s.planar:
        return ca.repmat(ctx.base0[:2], 1, k) + ctx.base_rot0 @ P[:2, :]
    return ca.repmat(ctx.base0[:3], 1, k) + ctx.base_rot0 @ P


def world_points(ctx, q, att):
    """Sampled link points in W [m] (:func:`to_world` of ``Blocks.points_local``).
    Shape (2|3, P)."""
    return to_world(ctx, ctx.blocks.points_local(q), q, att)


def attitude_at(ctx, f: float):
    """The base attitude a fraction ``f`` into the interval: linear between the knots (planar),
    normalised linear (quaternion), None without one.  The attitude changes slowly over an
    interval; the clearance margin covers the difference."""
    A = ctx.s.att_dim
    if A == 0:
        return None
    a = (1.0 - f) * ctx.att + f * ctx.att1
    return a / ca.norm_2(a) if A == 4 else a


class ObstacleClearance(Constraint):
    """Every link segment outside every obstacle by the clearance margin, at the interval's
    Gauss nodes and its end knot (the start knot is fixed and checked at load).

    The distance is exact along the whole segment (:mod:`ffplan.planner.ocp.segment_distance`):
    sphere (a disc in the plane) ``dist(seg, c) - (r + m) >= 0``, capsule
    ``dist(seg, axis) - (r + m) >= 0``, axis-aligned box
    ``dist(seg, box) - m >= 0`` (smoothed at 0, :meth:`clearance`) [m].  The joints at the nodes are exact (the interval's
    double integrator), the attitude is interpolated (:func:`attitude_at`).  Rows per
    interval: obstacles x segments x (nodes + 1).
    """

    name = "obstacles"
    equality = False

    def active(self, s):
        return bool(s.obstacles)

    def expr(self, ctx):
        s, d = ctx.s, ctx.s.ee_dim
        fracs = [float(c) for c in ctx.gauss_nodes] + [1.0]
        ends = []
        for f in fracs:
            qq = ctx.q1 if f == 1.0 else ctx.at(f * ctx.h)[0]
            ends.append(to_world(ctx, ctx.blocks.segments_local(qq), qq, attitude_at(ctx, f)))
        vals = []
        for i, typ in enumerate(s.obstacles):
            ob = ctx.p[ctx.lay[f"obs{i}"]]
            oc, osz, omg, orad = ob[0:d], ob[3:3 + d], ob[6], ob[7]
            for E in ends:
                for j in range(E.shape[1] // 2):
                    vals.append(self.clearance(typ, E[:, 2 * j], E[:, 2 * j + 1], oc, osz, omg, orad))
        return ca.vertcat(*vals)

    @staticmethod
    def clearance(typ: str, a, b, centre, size, margin, radius=0.0):
        """Clearance value [m] (>= 0: clear by ``margin``) of the segment ``[a, b]``: the smoothed
        distance ``sqrt(d^2 + SMOOTH_M^2)`` less the radius and margin.  A distance, not its
        square, so the push off an obstacle does not vanish as a link nears its centre.
        ``size``: the sphere's radius (first entry), the box's half extents or the capsule's
        half axis; ``radius``: the capsule's."""
        if typ == "sphere":
            return ca.sqrt(sd.point_sq(a, b, centre) + SMOOTH_M ** 2) - (size[0] + margin)
        if typ == "capsule":
            return ca.sqrt(sd.segment_sq(a, b, centre - size, centre + size) + SMOOTH_M ** 2) - (radius + margin)
        return ca.sqrt(sd.box_sq(a, b, centre, size) + SMOOTH_M ** 2) - margin


class BodyClearance(Constraint):
    """Every arm segment not attached at the mount (:func:`ffplan.planner.model.body.body_segments`)
    ``limits.body_clearance_m`` [m] from the spacecraft's body box, at the interval's Gauss
    nodes and its end knot: both ends of each segment beyond its separating plane there,
    ``n . a - w >= 0`` and ``n . b - w >= 0`` (:mod:`ffplan.planner.ocp.body_planes`; the
    planes, with the margin in ``w``, are the interval's own parameters ``ctx.pk``, chosen from
    the start of each solve by :func:`ffplan.planner.planning.body_rows.set_body_planes`).  The
    end points in the box's axes are closed values (``ctx.closed``, ``Blocks.body_ends``,
    ``Blocks.body_end_derivs``): the rows' second derivatives are the forward kinematics',
    taken in the n joints at each point.  In base axes, so no attitude enters.  Rows per
    interval: (nodes + 1) x segments x 2 ends."""

    name = "body"
    equality = False

    def active(self, s):
        return bool(s.body)

    def expr(self, ctx):
        b, S = ctx.blocks, ctx.s.body
        planes = ca.reshape(ctx.pk, PLANE_VALUES, -1)                 # (4, (nodes + 1) S)
        rows = []
        for i, f in enumerate([float(x) for x in ctx.gauss_nodes] + [1.0]):
            qq = ctx.q1 if f == 1.0 else ctx.at(f * ctx.h)[0]
            e = ctx.closed(b.body_ends(qq), qq, b.body_end_derivs)       # (6 S,): a, b per segment
            for j in range(S):
                n, w = planes[:3, i * S + j], planes[3, i * S + j]
                rows += [ca.dot(n, e[6 * j + 3 * k:6 * j + 3 * k + 3]) - w for k in range(2)]
        return ca.vertcat(*rows)
