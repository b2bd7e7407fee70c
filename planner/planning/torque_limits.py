"""The URDF's torque limits, added to the OCP when a solution needs them.

Every plan keeps the robot's joint torques within its effort limits (``problem.limits.torque``,
the URDF's unless the problem tightens them or ignores them, docs/problems.md).  A problem
that sets ``limits.torque`` itself is solved with the torque constraint
(:class:`~ffplan.planner.ocp.path_terms.TorqueLimits`) from the start.  With the URDF's default
limits (``limits.torque_default``) most solutions are far inside them, and the constraint (the
free-floating ``H* qdd + c*`` at every knot) is the dearest in the NLP, so it is added only
when the converged solution needs it: :func:`add_torque_limits` measures the solution's
torques (numerically, pinocchio: at the knots, and along the path when a knot comes near a
limit) and re-solves from it with the constraint (which keeps ``TORQUE_HEADROOM`` below the
limits) when they exceed :data:`RESOLVE_RATIO` of the limits, as
:func:`~ffplan.planner.planning.attempt.add_sigma_margin` does for the singularity margin.

The rows hold at the knots; between them the torque follows the joints and rates of the
interval's double integrator and can bulge past the limit (by a few per cent on spatial7).  The
trigger therefore looks along the path (:func:`path_torques`, the dense check's samples) when
the knots come near the limit, and :func:`tighten_torque_rows` re-solves a solution with the
rows whose path exceeds the limit with those intervals' bounds lowered by the bulge it
measured (``OCP.torque_scale``: the same NLP, new bounds, nothing to build or compile), at most
:data:`MAX_TIGHTENINGS` times.  The verify step checks the torques densely either way.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from ffplan.planner.analysis.piw_cache import PIWCache
from ffplan.planner.model import batch
from ffplan.planner.ocp.limit_terms import TORQUE_HEADROOM
from ffplan.planner.planning.attempt import Outcome, resolve_with
from ffplan.planner.planning.builds import BuildCache
from ffplan.planner.planning.request import Request
from ffplan.planner.planning.trajectory import interval_states
from ffplan.planner.results.dense_check import SAMPLES_PER_INTERVAL, TORQUE_REL_TOL

__all__ = ["RESOLVE_RATIO", "SCREEN_RATIO", "MAX_TIGHTENINGS", "MIN_SCALE", "knot_torques",
           "path_torques", "torque_ratio", "path_torque_ratio", "add_torque_limits",
           "tighten_torque_rows"]

RESOLVE_RATIO = 1.0   # re-solve with the constraint when the knot torques exceed this x the limits
                      # [-]; a solution inside them is kept (1 - TORQUE_HEADROOM would also give
                      # it the headroom, at the price of a re-solve and the build of the torque
                      # structure, 2-3 min for spatial robots without the JIT)
SCREEN_RATIO = 0.8    # knot torques all below this x the limits: the path between them is not
                      # sampled [-] (the bulge between knots is a few per cent of the limit)
MAX_TIGHTENINGS = 3   # re-solves with lowered torque bounds, at most [-]
MIN_SCALE = 0.5       # a torque row's bound is lowered to this x the rows' bound at the least [-]


def _torques(ocp, Q, QD, U) -> np.ndarray:
    """Joint torques [N m] at joint states ``Q, QD`` with accelerations ``U`` (pinocchio:
    free-floating ``H* u + c*``, free-flying RNEA with the base held). Shapes (K, n)."""
    robot = ocp.robot
    if ocp.structure.free_floating:
        return batch.reduced_torques(robot, Q, QD, U)
    ident = robot.identity_base()
    zero = np.zeros(robot.nb)
    return np.array([pin.rnea(robot.model, robot.data, robot.qfull(ident, q),
                              np.concatenate([zero, qd]), np.concatenate([zero, u]))[robot.nb:]
                     for q, qd, u in zip(Q, QD, U)])


def knot_torques(ocp, sol: dict) -> np.ndarray:
    """Joint torques [N m] at both knots of every interval with the interval's acceleration
    (what :class:`~ffplan.planner.ocp.path_terms.TorqueLimits` bounds), pinocchio: free-floating
    ``H* u + c*`` (:func:`ffplan.planner.model.batch.reduced_torques`, all knots at once),
    free-flying RNEA with the base held. Shape (2 N, n), rows ``(k, k+1)`` per interval ``k``."""
    q, qd, u = (np.asarray(sol[k], dtype=float) for k in ("q", "qd", "u"))
    N = len(u)
    # knot j of interval k: j = k (left) and k + 1 (right), interleaved
    J = np.repeat(np.arange(N), 2) + np.tile([0, 1], N)
    if ocp.structure.free_floating:        # one pinocchio pass per knot, two accelerations each
        return batch.reduced_torques(ocp.robot, q, qd, np.repeat(u, 2, axis=0), at=J)
    return _torques(ocp, q[J], qd[J], np.repeat(u, 2, axis=0))


def path_torques(ocp, sol: dict, per_interval: int = SAMPLES_PER_INTERVAL) -> np.ndarray:
    """Joint torques [N m] along every interval's double integrator at ``per_interval + 1``
    evenly spaced times, both knots included (the dense check's samples), as
    :func:`knot_torques`. Shape (N, per_interval + 1, n)."""
    Q, QD = interval_states(ocp, sol, np.arange(per_interval + 1) / per_interval)   # (N, P+1, n)
    n = Q.shape[-1]
    U = np.broadcast_to(np.asarray(sol["u"], dtype=float)[:, None], Q.shape)
    return _torques(ocp, Q.reshape(-1, n), QD.reshape(-1, n), U.reshape(-1, n)).reshape(Q.shape)


def _limit(ocp) -> np.ndarray:
    return np.broadcast_to(np.asarray(ocp.problem.limits.torque, dtype=float), (ocp.robot.n,))


def torque_ratio(ocp, sol: dict) -> float:
    """max |tau| / limit over :func:`knot_torques` and joints [-]."""
    return float(np.max(np.abs(knot_torques(ocp, sol)) / _limit(ocp)))


def path_torque_ratio(ocp, sol: dict) -> float:
    """max |tau| / limit along the path [-]: :func:`path_torques` when the knots reach
    :data:`SCREEN_RATIO` of the limits, else the knots' :func:`torque_ratio`."""
    ratio = torque_ratio(ocp, sol)
    if ratio <= SCREEN_RATIO:
        return ratio
    return float(np.max(np.abs(path_torques(ocp, sol)) / _limit(ocp)))


def add_torque_limits(req: Request, out: Outcome, builds: BuildCache, extra: dict,
                      piw: PIWCache | None = None) -> Outcome:
    """Re-solve with the torque constraint when the converged solution, solved without it,
    asks more than :data:`RESOLVE_RATIO` of the limits anywhere along its path
    (:func:`path_torque_ratio`; in place, keeping the solution's other constraints;
    ``extra["torque_resolve"]`` records it; ``piw``: the PIW cache of the OCP's PIW band); then
    :func:`tighten_torque_rows` (recorded as ``extra["torque_resolve_tightened"]``)."""
    r, s = out.result, out.ocp.structure
    if not (r.converged and req.problem.limits.torque is not None):
        return out
    if not s.torque:
        ratio = path_torque_ratio(out.ocp, out.transcription.unpack(r.x))
        if ratio <= RESOLVE_RATIO:
            return out
        rec = extra["torque_resolve"] = {"peak_torque_ratio_before": ratio}
        out = resolve_with(req, out, builds, extra, rec, "torque", "the torque limits", piw,
                           sigma=s.sigma, torque=True, body=s.body)
    return tighten_torque_rows(req, out, builds, extra)


def lowered_scale(ocp, T: np.ndarray) -> np.ndarray | None:
    """``OCP.torque_scale`` for path torques ``T`` (:func:`path_torques`, shape (N, P + 1, n))
    that pass the limits by more than the dense check accepts (``1 + TORQUE_REL_TOL``; None:
    they do not): the bound of every interval and joint whose path passes its limit is lowered
    by the bulge above its knots, to :data:`MIN_SCALE` of the rows' bound at the least.
    Shape (N, n)."""
    lim = _limit(ocp)
    A = np.abs(T)
    peak = A.max(axis=1)                                  # (N, n)
    if np.max(peak / lim) <= 1.0 + TORQUE_REL_TOL:
        return None
    bulge = np.maximum(peak - np.maximum(A[:, 0], A[:, -1]), 0.0)
    row = lim * (1.0 - TORQUE_HEADROOM)
    scale = np.ones_like(peak) if ocp.torque_scale is None else np.array(ocp.torque_scale, dtype=float)
    lowered = np.minimum(scale, np.maximum((row - bulge) / row, MIN_SCALE))
    return np.where(peak > RESOLVE_RATIO * lim, lowered, scale)


def tighten_torque_rows(req: Request, out: Outcome, builds: BuildCache, extra: dict) -> Outcome:
    """Re-solve a converged solution of the torque rows whose path exceeds the limits between
    the knots with the bounds of :func:`lowered_scale` (the same NLP: nothing is built), from
    the solution, at most :data:`MAX_TIGHTENINGS` times (in place;
    ``extra["torque_resolve_tightened"]`` records the peak ratios along the path before each
    round [-]).  A round that does not converge (or finds no time left) leaves the solution
    before it, bounds and all, for the verify step to judge."""
    for _ in range(MAX_TIGHTENINGS):
        r, ocp = out.result, out.ocp
        if not (r.converged and ocp.structure.torque):
            return out
        sol = out.transcription.unpack(r.x)
        if torque_ratio(ocp, sol) <= SCREEN_RATIO:
            return out
        T = path_torques(ocp, sol)
        scale = lowered_scale(ocp, T)
        if scale is None:
            return out
        rec = extra.setdefault("torque_resolve_tightened", {"peak_torque_ratio_before": []})
        rec["peak_torque_ratio_before"].append(float(np.max(np.abs(T) / _limit(ocp))))
        before = ocp.torque_scale
        ocp.torque_scale = scale
        out = resolve_with(req, out, builds, extra, rec, "torque-tighten", "the torque limits", ocp=ocp)
        if not out.result.converged:
            out.result, ocp.torque_scale = r, before
            return out
    return out
