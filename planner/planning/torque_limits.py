"""The URDF's torque limits, added to the OCP when a solution needs them.

Every plan keeps the robot's joint torques within its effort limits (``problem.limits.torque``,
the URDF's unless the problem tightens them or ignores them, docs/problems.md).  A problem
that sets ``limits.torque`` itself is solved with the torque constraint
(:class:`~ffplan.planner.ocp.path_terms.TorqueLimits`) from the start.  With the URDF's default
limits (``limits.torque_default``) most solutions are far inside them, and the constraint (the
free-floating ``H* qdd + c*`` at every knot) is the dearest in the NLP, so it is added only
when the converged solution needs it: :func:`add_torque_limits` measures the solution's
torques at the knots (numerically, pinocchio) and re-solves from it with the constraint (which
keeps ``TORQUE_HEADROOM`` below the limits) when they exceed :data:`RESOLVE_RATIO` of the
limits, as :func:`~ffplan.planner.planning.attempt.add_sigma_margin` does for the singularity
margin.  The verify step checks the torques densely either way.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from ffplan.planner.analysis.piw_cache import PIWCache
from ffplan.planner.model import batch
from ffplan.planner.planning.attempt import Outcome, resolve_with
from ffplan.planner.planning.builds import BuildCache
from ffplan.planner.planning.request import Request

__all__ = ["RESOLVE_RATIO", "knot_torques", "torque_ratio", "add_torque_limits"]

RESOLVE_RATIO = 1.0   # re-solve with the constraint when the knot torques exceed this x the limits
                      # [-]; a solution inside them is kept (1 - TORQUE_HEADROOM would also give
                      # it the headroom, at the price of a re-solve and the build of the torque
                      # structure, 2-3 min for spatial robots without the JIT)


def knot_torques(ocp, sol: dict) -> np.ndarray:
    """Joint torques [N m] at both knots of every interval with the interval's acceleration
    (what :class:`~ffplan.planner.ocp.path_terms.TorqueLimits` bounds), pinocchio: free-floating
    ``H* u + c*`` (:func:`ffplan.planner.model.batch.reduced_torques`, all knots at once),
    free-flying RNEA with the base held. Shape (2 N, n), rows ``(k, k+1)`` per interval ``k``."""
    robot = ocp.robot
    q, qd, u = (np.asarray(sol[k], dtype=float) for k in ("q", "qd", "u"))
    N = len(u)
    # knot j of interval k: j = k (left) and k + 1 (right), interleaved
    J = np.repeat(np.arange(N), 2) + np.tile([0, 1], N)
    U = np.repeat(u, 2, axis=0)
    if ocp.structure.free_floating:
        return batch.reduced_torques(robot, q[J], qd[J], U)
    ident = robot.identity_base()
    zero = np.zeros(robot.nb)
    return np.array([pin.rnea(robot.model, robot.data, robot.qfull(ident, q[j]),
                              np.concatenate([zero, qd[j]]), np.concatenate([zero, uk]))[robot.nb:]
                     for j, uk in zip(J, U)])


def torque_ratio(ocp, sol: dict) -> float:
    """max |tau| / limit over :func:`knot_torques` and joints [-]."""
    lim = np.broadcast_to(np.asarray(ocp.problem.limits.torque, dtype=float), (ocp.robot.n,))
    return float(np.max(np.abs(knot_torques(ocp, sol)) / lim))


def add_torque_limits(req: Request, out: Outcome, builds: BuildCache, extra: dict,
                      piw: PIWCache | None = None, record_in: dict | None = None,
                      key: str = "torque_resolve") -> Outcome:
    """Re-solve with the torque constraint when the converged solution, solved without it,
    asks more than :data:`RESOLVE_RATIO` of the limits (in place, keeping the solution's other
    constraints; ``record_in[key]`` records it, default ``extra["torque_resolve"]``; ``piw``: the
    PIW cache of the OCP's PIW band)."""
    r, s = out.result, out.ocp.structure
    if not (r.converged and req.problem.limits.torque is not None and not s.torque):
        return out
    ratio = torque_ratio(out.ocp, out.transcription.unpack(r.x))
    if ratio <= RESOLVE_RATIO:
        return out
    rec = (extra if record_in is None else record_in)[key] = {"peak_torque_ratio_before": ratio}
    return resolve_with(req, out, builds, extra, rec, "torque", "the torque limits", piw,
                        sigma=s.sigma, torque=True, body=s.body)
