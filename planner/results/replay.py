"""Independent replay check of a plan (docs/plan-format.md, "verification").

A plan JSON claims a joint trajectory (knots ``t, q, qd``; cubic Hermite in
between), and the base motion and end-effector path that trajectory causes.
:func:`replay` re-integrates the joint trajectory with pinocchio (numeric, not
the CasADi twin) and compares:

* ``free-floating``: the zero-momentum base motion from ``plan.base[0]``
  (:func:`ffplan.planner.model.base_motion.zero_momentum_motion`: RK4 on pinocchio's base
  twists, the steps per knot interval doubled until Richardson's error estimate is at most
  :data:`INTEGRATION_TOL`, 1e-4 of the tolerances; the estimate is reported).  At every
  knot: base attitude (:func:`ffplan.planner.model.robot.attitude_distance`)
  against ``plan.base``, base position against ``plan.base`` and end-effector
  position against ``plan.ee``.
* ``free-flying``: the base is held at ``plan.base[0]`` by the jets.  At every
  knot: ``plan.base`` must equal ``plan.base[0]`` (attitude and position), the
  end effector follows from kinematics; the fuel ``∫ ||w||_1 dt`` of the jet
  wrench (:func:`ffplan.planner.model.simulate.free_flying`) must match
  ``plan.metrics["fuel"]`` within :data:`FUEL_REL_TOL` (relative to
  ``max(|claimed|, FUEL_ABS_FLOOR)``).

Position deviations (end effector and base) are checked against ``ee_tol``.
"""
from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ffplan.planner.model import simulate
from ffplan.planner.model.base_motion import zero_momentum_motion
from ffplan.planner.model.batch import ee_positions
from ffplan.planner.errors import PlanFileError
from ffplan.planner.results.plan import Plan
from ffplan.planner.results.sampling import INTEGRATION_TOL as SAMPLING_TOL
from ffplan.planner.results.sampling import plan_robot
from ffplan.planner.model.robot import Robot, attitude_distance, wrap_angle

log = logging.getLogger(__name__)

EE_TOL_M = 1e-3          # end-effector (and base) position deviation [m]
ATT_TOL_RAD = 1e-3       # base attitude deviation [rad]
FUEL_REL_TOL = 0.02      # relative fuel deviation [-]
FUEL_ABS_FLOOR = 1e-3    # [N s + N m s]: the fuel deviation is divided by max(|claimed|, this)
SUBSTEPS = 20            # Simpson sub-intervals per knot interval (free-flying fuel)
START_SUBSTEPS = 1       # free-floating: RK4 steps per knot interval to start from (then doubled)
INTEGRATION_TOL = SAMPLING_TOL   # free-floating: target of the integration error estimate [m, rad]
MODES = ("free-floating", "free-flying")



@dataclass
class ReplayReport:
    """Outcome of :func:`replay`.

    Deviations are maxima over the knots; ``nan`` where not applicable
    (e.g. fuel for a free-floating plan, everything for a plan without a
    trajectory).
    """

    mode: str
    n_knots: int
    max_ee_dev_m: float           # [m]
    max_attitude_dev_rad: float   # [rad]
    final_ee_dev_m: float         # [m] at the last knot
    max_base_pos_dev_m: float     # [m]
    fuel_replayed: float          # [N s + N m s] (free-flying), else nan
    fuel_claimed: float           # plan.metrics["fuel"] (free-flying), else nan
    fuel_rel_dev: float           # |replayed - claimed| / max(|claimed|, FUEL_ABS_FLOOR)
    passed: bool
    reasons: list = field(default_factory=list)   # one sentence per exceeded tolerance
    worst_ee_knot: int = -1
    worst_attitude_knot: int = -1
    ee_tol_m: float = EE_TOL_M
    att_tol_rad: float = ATT_TOL_RAD
    fuel_rel_tol: float = FUEL_REL_TOL
    substeps: int = SUBSTEPS
    fuel_linear_replayed: float = math.nan    # force part of fuel_replayed [N s] (free-flying)
    fuel_angular_replayed: float = math.nan   # torque part [N m s] (free-flying)
    integration_error: float = math.nan       # free-floating: error estimate of the base motion [m, rad]
    base_replayed: np.ndarray | None = field(default=None, repr=False)   # (N+1, 3|7) replayed base
    ee_replayed: np.ndarray | None = field(default=None, repr=False)     # (N+1, 2|3) replayed ee [m]

    def to_dict(self) -> dict:
        """The report's figures (the replayed arrays left out)."""
        return {k: v for k, v in asdict(self).items() if k not in ("base_replayed", "ee_replayed")}


def robot_for_plan(plan: Plan) -> Robot:
    """The robot a plan names, loaded once per file version (:func:`~ffplan.planner.results.sampling.plan_robot`)."""
    return plan_robot(plan)


def _check_arrays(plan: Plan, robot: Robot) -> None:
    """Shapes and finiteness of the trajectory arrays; raises PlanFileError naming the field."""
    N1 = len(plan.t)
    want = {"t": (N1,), "q": (N1, robot.n), "qd": (N1, robot.n),
            "base": (N1, robot.pose_dim), "ee": (N1, robot.ee_dim)}
    for k, shape in want.items():
        a = np.asarray(getattr(plan, k), dtype=float)
        if a.shape != shape:
            raise PlanFileError(f"plan field {k} has shape {a.shape} for robot with n = {robot.n}",
                                field=k, value=list(a.shape), allowed=str(shape))
        if not np.isfinite(a).all():
            bad = np.argwhere(~np.isfinite(a))[0].tolist()
            raise PlanFileError(f"plan field {k} has a null / non-finite entry at index {bad}", field=k,
                                allowed="finite numbers")
    t = np.asarray(plan.t, dtype=float)
    if N1 >= 2 and not (t[1:] > t[:-1]).all():
        raise PlanFileError("plan knot times are not strictly increasing", field="t")
    if not robot.planar:
        nq = np.linalg.norm(np.asarray(plan.base)[:, 3:7], axis=1)
        if np.any(nq < 1e-9):
            raise PlanFileError("plan base quaternion has zero norm", field="base",
                                allowed="[x, y, z, qx, qy, qz, qw] with a unit quaternion")


def replay(plan: Plan, *, ee_tol: float = EE_TOL_M, att_tol: float = ATT_TOL_RAD,
           fuel_rel_tol: float = FUEL_REL_TOL, substeps: int | None = None) -> ReplayReport:
    """Re-integrate a plan's joint trajectory with pinocchio and compare with its claims.

    Args:
        plan: the plan (as read by :meth:`Plan.load`).
        ee_tol: position tolerance [m] (end effector and base position).
        att_tol: base attitude tolerance [rad].
        fuel_rel_tol: relative fuel tolerance (free-flying) [-].
        substeps: free-floating: RK4 steps per knot interval to start from (default
            :data:`START_SUBSTEPS`; doubled until the error estimate is at most
            :data:`INTEGRATION_TOL`, the number used is reported); free-flying: Simpson
            sub-intervals per knot interval (default :data:`SUBSTEPS`).

    Raises:
        PlanFileError: the plan does not describe a trajectory of its robot
            (wrong mode, shapes, non-finite values).
        RobotError (subclasses): the plan's robot cannot be loaded.
    """
    if plan.mode not in MODES:
        raise PlanFileError(f"unknown plan mode {plan.mode!r}", field="mode", value=plan.mode,
                            allowed=" | ".join(MODES))
    robot = robot_for_plan(plan)
    nan = float("nan")
    start = START_SUBSTEPS if plan.mode == "free-floating" else SUBSTEPS
    tol = dict(ee_tol_m=ee_tol, att_tol_rad=att_tol, fuel_rel_tol=fuel_rel_tol, substeps=substeps or start)
    N1 = len(plan.t)
    if N1 < 2:
        why = f"plan has no trajectory to replay ({N1} knots, status {plan.status!r})"
        return ReplayReport(plan.mode, N1, nan, nan, nan, nan, nan, nan, nan, False, [why], **tol)
    _check_arrays(plan, robot)
    t = np.asarray(plan.t, dtype=float)
    q = np.asarray(plan.q, dtype=float)
    qd = np.asarray(plan.qd, dtype=float)
    base = np.asarray(plan.base, dtype=float)
    ee = np.asarray(plan.ee, dtype=float)
    reasons = []
    fuel_rep = fuel_claim = fuel_dev = nan
    fuel_parts = {}

    if plan.mode == "free-floating":
        bm = zero_momentum_motion(robot, t, q, qd, base[0], tol=INTEGRATION_TOL,
                                  substeps=substeps or start)
        base_rep = bm.at(t)
        ee_rep = ee_positions(robot, base_rep, q)
        tol["substeps"] = bm.substeps
        fuel_parts["integration_error"] = bm.error
    else:
        ff = simulate.free_flying(robot, t, q, qd, base[0], samples_per_interval=max(2, substeps or SUBSTEPS))
        base_rep = np.repeat(base[:1], N1, axis=0)
        ee_rep = ff.ee
        fuel_rep = ff.fuel
        fuel_parts = {"fuel_linear_replayed": float(ff.fuel_linear),
                      "fuel_angular_replayed": float(ff.fuel_angular)}
        claimed = plan.metrics.get("fuel") if isinstance(plan.metrics, dict) else None
        if isinstance(claimed, (int, float)) and not isinstance(claimed, bool) and math.isfinite(claimed):
            fuel_claim = float(claimed)
            fuel_dev = abs(fuel_rep - fuel_claim) / max(abs(fuel_claim), FUEL_ABS_FLOOR)
            if not fuel_dev <= fuel_rel_tol:
                reasons.append(f"fuel deviation {fuel_dev:.3g} (replayed {fuel_rep:.6g}, claimed "
                               f"{fuel_claim:.6g}) > tol {fuel_rel_tol:g} (relative)")
        else:
            reasons.append(f"free-flying plan claims no fuel (metrics.fuel = {claimed!r}); replayed "
                           f"{fuel_rep:.6g}")

    if robot.planar:            # attitude_distance's wrapped theta difference, all knots at once
        att = np.abs(wrap_angle(base_rep[:, 2] - base[:, 2]))
    else:
        att = np.array([attitude_distance(robot, base_rep[k], base[k]) for k in range(N1)])
    nlin = 2 if robot.planar else 3
    bpos = np.linalg.norm(base_rep[:, :nlin] - base[:, :nlin], axis=1)
    eed = np.linalg.norm(ee_rep - ee, axis=1)
    ka, ke, kb = int(np.argmax(att)), int(np.argmax(eed)), int(np.argmax(bpos))
    if not att[ka] <= att_tol:
        reasons.append(f"base attitude deviation {att[ka]:.3g} rad at knot {ka} (t = {t[ka]:.4g} s) > tol "
                       f"{att_tol:g} rad")
    if not eed[ke] <= ee_tol:
        reasons.append(f"end-effector deviation {eed[ke]:.3g} m at knot {ke} (t = {t[ke]:.4g} s) > tol "
                       f"{ee_tol:g} m")
    if not bpos[kb] <= ee_tol:
        reasons.append(f"base position deviation {bpos[kb]:.3g} m at knot {kb} (t = {t[kb]:.4g} s) > tol "
                       f"{ee_tol:g} m")
    rep = ReplayReport(mode=plan.mode, n_knots=N1, max_ee_dev_m=float(eed[ke]),
                       max_attitude_dev_rad=float(att[ka]), final_ee_dev_m=float(eed[-1]),
                       max_base_pos_dev_m=float(bpos[kb]), fuel_replayed=float(fuel_rep),
                       fuel_claimed=float(fuel_claim), fuel_rel_dev=float(fuel_dev),
                       passed=not reasons, reasons=reasons, worst_ee_knot=ke, worst_attitude_knot=ka,
                       base_replayed=base_rep, ee_replayed=ee_rep, **fuel_parts, **tol)
    log.debug("replay %s: ee %.3g m, attitude %.3g rad, passed %s", plan.problem, rep.max_ee_dev_m,
              rep.max_attitude_dev_rad, rep.passed)
    return rep


def verification_dict(report: ReplayReport) -> dict:
    """The plan JSON ``verification`` object: ``{max_ee_dev_m, max_attitude_dev_rad, passed, ...}``.

    Non-finite numbers become ``None`` when the plan is written.
    """
    return {
        "max_ee_dev_m": report.max_ee_dev_m,
        "max_attitude_dev_rad": report.max_attitude_dev_rad,
        "passed": bool(report.passed),
        "final_ee_dev_m": report.final_ee_dev_m,
        "max_base_pos_dev_m": report.max_base_pos_dev_m,
        "fuel_replayed": report.fuel_replayed,
        "fuel_rel_dev": report.fuel_rel_dev,
        "reasons": list(report.reasons),
        "tolerances": {"ee_m": report.ee_tol_m, "attitude_rad": report.att_tol_rad,
                       "fuel_rel": report.fuel_rel_tol},
        "method": (f"pinocchio, error-controlled RK4 ({report.substeps} steps per knot interval, "
                   f"error estimate {report.integration_error:.1e}), cubic Hermite joints"
                   if report.mode == "free-floating" else
                   f"pinocchio, Simpson {report.substeps} sub-intervals per knot interval (fuel), "
                   f"cubic Hermite joints"),
    }
