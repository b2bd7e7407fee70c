"""Joint limits between the knots: the joint path of an interval stays inside the joint range;
the torque headroom the OCP keeps below the torque limits (:data:`TORQUE_HEADROOM`).

The joint bounds (:class:`~ffplan.planner.ocp.boundary_terms.JointLimits`) hold at the knots;
between them the joint path of an interval is the quadratic
``q(tau) = q_k + qd_k tau + u_k tau^2 / 2`` on ``[0, h]``, whose extremum can leave the range
when a joint turns near its limit.  In Bernstein form the quadratic's coefficients are
``q_k``, ``q_k + qd_k h / 2`` and ``q_{k+1}``, and the path lies in their convex hull; the
knots are bounded already, so bounding the middle coefficient by the joint range keeps the whole
path inside it (conservative: the hull may be a little larger than the path).  Registered in
:data:`ffplan.planner.ocp.terms.CONSTRAINT_REGISTRY`.
"""
from __future__ import annotations

import numpy as np

from ffplan.planner.ocp.term import Constraint

__all__ = ["JointRangeBetweenKnots", "TORQUE_HEADROOM"]

TORQUE_HEADROOM = 0.02   # the OCP keeps |tau| <= (1 - this) x the torque limit [-]: a plan at
                         # the limit leaves a computed-torque loop no room to correct, so flown
                         # it would saturate (ffplan simulate, tests/test_pipeline.py)


class JointRangeBetweenKnots(Constraint):
    """``lower <= q_k + qd_k h / 2 <= upper`` [rad] on every interval (module docstring);
    unbounded rows (``limits.joint = false``) are ``±inf``."""

    name = "joint_range"
    equality = False

    def expr(self, ctx):
        return ctx.q + ctx.qd * (ctx.h / 2)

    def bounds(self, ocp, rows):
        n = ocp.robot.n
        lim = ocp.problem.limits
        lo = np.broadcast_to(np.asarray(lim.lower, dtype=float), (n,))
        hi = np.broadcast_to(np.asarray(lim.upper, dtype=float), (n,))
        return np.tile(lo, rows // n), np.tile(hi, rows // n)
