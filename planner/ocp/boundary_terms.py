"""Boundary conditions and limits: the terminal goals (constraints on the final knot) and the
bounds on decision variables (start state, rest to rest, joint / rate limits, unit
quaternion box, fuel slack sign, final-time bounds).

Registered in :data:`ffplan.planner.ocp.terms.CONSTRAINT_REGISTRY` (goals) and
:data:`ffplan.planner.ocp.terms.BOUNDS_REGISTRY` (bounds).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ffplan.planner.model.twin import quat_to_rot
from ffplan.planner.ocp.quaternion import attitude_rot, quat_conj, quat_mul
from ffplan.planner.ocp.term import TERMINAL, Constraint, VariableBounds

__all__ = ["GoalPosition", "GoalAttitude", "GoalOrientation", "JointLimits", "RateLimits",
           "StartState", "RestEnd", "UnitQuaternionBox", "SlackSign", "DurationBounds",
           "QUATERNION_BOX"]

QUATERNION_BOX = 1.01           # |quaternion entry| bound of the attitude knots (unit norm + slack):
                                # not tighter, see UnitQuaternionBox


# ---------------------------------------------------------------------------------------------
# terminal goals
# ---------------------------------------------------------------------------------------------
class GoalPosition(Constraint):
    """End-effector position at the final knot = goal, in W [m] (free-floating: through the
    CM relation ``c0 + R(att) (p_E - c)``)."""

    name = "goal_ee"
    stage = TERMINAL

    def expr(self, ctx):
        s, b = ctx.s, ctx.blocks
        if s.free_floating:
            r = b.r_local(ctx.qN)
            R = attitude_rot(s.planar, ctx.attN)
            ee = ctx.c0[:s.ee_dim] + R @ r if s.planar else ctx.c0 + R @ r
        else:
            ee = b.twin.ee_pos(ctx.base0, ctx.qN)
        return ee - ctx.p[ctx.lay["goal"]]


class GoalAttitude(Constraint):
    """Base attitude at the final knot = goal (planar: angle [rad]; spatial: vector part of
    the error quaternion ``goal^-1 (x) att``)."""

    name = "goal_att"
    stage = TERMINAL

    def active(self, s):
        return s.attitude_goal

    def expr(self, ctx):
        ga = ctx.p[ctx.lay["goal_att"]]
        if ctx.s.planar:
            return ctx.attN - ga
        return quat_mul(quat_conj(ga), ctx.attN)[0:3]


class GoalOrientation(Constraint):
    """End-effector orientation at the final knot = goal: the skew part of
    ``R_goal^T R_E`` (zero at the goal, smooth near it)."""

    name = "goal_eerot"
    stage = TERMINAL

    def active(self, s):
        return s.ee_orientation_goal

    def expr(self, ctx):
        s = ctx.s
        Rb = attitude_rot(s.planar, ctx.attN) if s.free_floating else ctx.base_rot0
        Rerr = quat_to_rot(ctx.p[ctx.lay["goal_eerot"]]).T @ (Rb @ ctx.blocks.ee_rot_local(ctx.qN))
        return ca.vertcat(Rerr[2, 1] - Rerr[1, 2], Rerr[0, 2] - Rerr[2, 0],
                          Rerr[1, 0] - Rerr[0, 1]) / 2


# ---------------------------------------------------------------------------------------------
# variable bounds
# ---------------------------------------------------------------------------------------------
class JointLimits(VariableBounds):
    """``lower <= q_k <= upper`` [rad] at every knot."""

    name = "joint_limits"

    def apply(self, lbx, ubx, idx, ocp):
        lim, iq = ocp.problem.limits, idx["q"]
        lbx[iq] = np.broadcast_to(np.asarray(lim.lower, dtype=float), iq.shape)
        ubx[iq] = np.broadcast_to(np.asarray(lim.upper, dtype=float), iq.shape)


class RateLimits(VariableBounds):
    """``|qd_k| <= rate`` [rad/s] at every knot."""

    name = "rate_limits"

    def apply(self, lbx, ubx, idx, ocp):
        rate, iqd = np.asarray(ocp.problem.limits.rate, dtype=float), idx["qd"]
        lbx[iqd] = np.broadcast_to(-rate, iqd.shape)
        ubx[iqd] = np.broadcast_to(rate, iqd.shape)


class StartState(VariableBounds):
    """The first knot is the start: ``q_0 = q_start``, ``qd_0 = 0`` and the start attitude."""

    name = "start"

    def apply(self, lbx, ubx, idx, ocp):
        iq, iqd = idx["q"], idx["qd"]
        lbx[iq[0]] = ubx[iq[0]] = np.asarray(ocp.problem.start.q, dtype=float)
        lbx[iqd[0]] = ubx[iqd[0]] = 0.0
        if ocp.structure.att_dim:
            ia = idx["att"]
            lbx[ia[0]] = ubx[ia[0]] = np.atleast_1d(ocp.att0)


class RestEnd(VariableBounds):
    """Rest at the end: ``qd_N = 0``."""

    name = "rest_end"

    def apply(self, lbx, ubx, idx, ocp):
        iqd = idx["qd"]
        lbx[iqd[-1]] = ubx[iqd[-1]] = 0.0


class UnitQuaternionBox(VariableBounds):
    """``|att_k entries| <= QUATERNION_BOX`` for a quaternion attitude (k >= 1): keeps Ipopt's
    iterates near the unit sphere the attitude step preserves.  The box is 1 % wide, not
    tighter: an attitude goal at (or near) the identity puts the final ``qw`` at 1, and with a
    box of ``1 + 1e-6`` that entry sat 1e-6 from its bound, where the barrier term swamps the
    dual infeasibility and Ipopt crawls in tiny steps (docs/benchmarks.md)."""

    name = "unit_quaternion"

    def active(self, s):
        return s.att_dim == 4

    def apply(self, lbx, ubx, idx, ocp):
        ia = idx["att"]
        lbx[ia[1:]] = -QUATERNION_BOX
        ubx[ia[1:]] = QUATERNION_BOX


class SlackSign(VariableBounds):
    """Fuel slacks ``s >= 0``."""

    name = "slack_sign"

    def active(self, s):
        return s.fuel

    def apply(self, lbx, ubx, idx, ocp):
        lbx[idx["s"]] = 0.0


class DurationBounds(VariableBounds):
    """``T_min <= T <= T_max`` [s] of a free final time
    (:class:`~ffplan.planner.ocp.structure.TimeHorizon`)."""

    name = "duration"

    def active(self, s):
        return s.free_time

    def apply(self, lbx, ubx, idx, ocp):
        lbx[idx["T"]], ubx[idx["T"]] = ocp.time.bounds
