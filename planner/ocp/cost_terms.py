"""The OCP's cost terms, one class per weight name of :data:`ffplan.planner.costs.WEIGHT_KEYS`.

Every interval term is the exact integral of its integrand over one interval
where the joint path is polynomial, and the scheme's quadrature where it is not
(base rate, jet wrench).  Registered in :data:`ffplan.planner.ocp.terms.COST_REGISTRY`.
"""
from __future__ import annotations

import casadi as ca

from ffplan.planner.ocp.term import DURATION, CostTerm

__all__ = ["Effort", "RateCost", "AttitudeDisturbance", "FuelCost", "TimeCost"]


class Effort(CostTerm):
    """``int |qdd|^2 dt`` [rad^2/s^3]: the control is constant on an interval, so ``h |u|^2``."""

    name = "effort"

    def expr(self, ctx):
        return ctx.h * ca.sumsqr(ctx.u)


class RateCost(CostTerm):
    """``int |qd|^2 dt`` [rad^2/s], exact for ``qd(tau) = qd_k + u_k tau``."""

    name = "rate"

    def expr(self, ctx):
        h, qd, u = ctx.h, ctx.qd, ctx.u
        return h * ca.sumsqr(qd) + h ** 2 * ca.dot(qd, u) + h ** 3 / 3 * ca.sumsqr(u)


class AttitudeDisturbance(CostTerm):
    """``int |omega|^2 dt`` [rad^2/s] of the base (free-floating), the scheme's quadrature
    at the base-rate nodes."""

    name = "attitude"

    def active(self, s):
        return s.free_floating

    def expr(self, ctx):
        return ctx.omega_sq_integral()


class FuelCost(CostTerm):
    """``int |f|_1 + |tau|_1 / l dt`` [N s] of the jet wrench ``w = (f, tau)`` (free-flying, fuel
    weight > 0; ``l`` the objective's lever arm [m], parameter ``lever``): the Gauss quadrature
    of the slacks ``s >= |w|`` (:class:`~ffplan.planner.ocp.path_terms.FuelSlack`), whose
    optimum has ``s = |w|``."""

    name = "fuel"

    def active(self, s):
        return s.fuel

    def expr(self, ctx):
        nlin = 2 if ctx.s.planar else 3
        inv_lever = 1 / ctx.p[ctx.lay["lever"]]
        cost = ca.SX(0)
        for j, wq in enumerate(map(float, ctx.gauss_weights)):
            sl = ctx.slacks[:, j]
            cost += ctx.h * wq * (ca.sum1(sl[:nlin]) + inv_lever * ca.sum1(sl[nlin:]))
        return cost


class TimeCost(CostTerm):
    """The duration ``T`` [s] of a free final time (``weight * T``)."""

    name = "time"
    stage = DURATION

    def active(self, s):
        return s.free_time
