"""The OCP's dynamics as interval constraints: joint continuity, the base rate, the attitude.

* Joints: the exact double integrator of the piecewise-constant acceleration
  (``dyn_q``, ``dyn_qd``).
* Base rate at the scheme's nodes: nothing to constrain when it is substituted in
  closed form (the default); with a lifted base rate the momentum equation
  (``momentum``), the node joint variables (``nodes``) or the node omegas (``omega``).
* Attitude (free-floating): the end knot's attitude is the scheme's step from the
  start knot's along the node omegas (``attitude``).

Registered in :data:`ffplan.planner.ocp.terms.CONSTRAINT_REGISTRY`.
"""
from __future__ import annotations

import casadi as ca

from ffplan.planner.ocp.term import Constraint

__all__ = ["JointContinuity", "RateContinuity", "MomentumResidual", "NodeJoints", "NodeOmega",
           "AttitudeStep"]


class JointContinuity(Constraint):
    """``q_k+1 = q_k + h qd_k + h^2/2 u_k`` (exact) [rad]."""

    name = "dyn_q"

    def expr(self, ctx):
        h = ctx.h
        return ctx.q1 - (ctx.q + h * ctx.qd + 0.5 * h ** 2 * ctx.u)


class RateContinuity(Constraint):
    """``qd_k+1 = qd_k + h u_k`` (exact) [rad/s]."""

    name = "dyn_qd"

    def expr(self, ctx):
        return ctx.qd1 - (ctx.qd + ctx.h * ctx.u)


class MomentumResidual(Constraint):
    """Zero base momentum ``A vb + B qd = 0`` at every base-rate node, the node base twists
    ``vb`` being variables (``base_rate = "algebraic"``) [kg m/s, kg m^2/s]."""

    name = "momentum"

    def active(self, s):
        return s.free_floating and s.base_rate == "algebraic"

    def expr(self, ctx):
        vb = ctx.lifted_rates
        return ca.vertcat(*[ctx.blocks.momentum_b(qq, vb[:, j], qqd)
                            for j, (qq, qqd) in enumerate(ctx.node_states)])


class NodeJoints(Constraint):
    """The node joint variables equal the exact joint path at the nodes (``node_vars``)
    [rad, rad/s]."""

    name = "nodes"

    def active(self, s):
        return s.free_floating and s.node_vars and s.base_rate != "algebraic"

    def expr(self, ctx):
        n, qn = ctx.s.n, ctx.node_vars
        return ca.vertcat(*[ca.vertcat(qn[:n, j] - qq, qn[n:, j] - qqd)
                            for j, (qq, qqd) in enumerate(ctx.node_states)])


class NodeOmega(Constraint):
    """The node omega variables equal the base rate of the node joints
    (``base_rate = "explicit"``) [rad/s]."""

    name = "omega"

    def active(self, s):
        return s.free_floating and s.base_rate == "explicit"

    def expr(self, ctx):
        vb = ctx.lifted_rates
        return ca.vertcat(*[vb[:, j] - ctx.blocks.omega(qq, qqd)
                            for j, (qq, qqd) in enumerate(ctx.node_joints)])


class AttitudeStep(Constraint):
    """``att_k+1`` = the scheme's attitude step from ``att_k`` (free-floating)
    [rad | quaternion]."""

    name = "attitude"

    def active(self, s):
        return s.free_floating

    def expr(self, ctx):
        return ctx.att1 - ctx.attitude_end()
