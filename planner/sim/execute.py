"""Executing plans in simulation: controllers closing the loop on torque-level dynamics.

:func:`execute` runs a :class:`~ffplan.planner.results.plan.Plan` through one of the
controllers of :mod:`ffplan.planner.sim.control` on the full rigid-body dynamics

    M(qfull) dv + h(qfull, v) = [w_base; tau]

integrated by :func:`ffplan.planner.sim.closed_loop.closed_loop` (``pin.aba``, classical
RK4 in tangent coordinates of the configuration manifold) at a fixed step ``dt``;
the controller is sampled at the start of every step and its output held over
the step (zero-order hold, as a digital controller), tracking the plan's
:class:`~ffplan.planner.sim.reference.PlanReference`.  The base is unactuated
(``w_base = 0``) for free-floating controllers; the coordinated controller
drives it with jets.

Options: model error (the controller's model has every body's mass and
inertia off by a fraction, :func:`ffplan.planner.sim.model_error.perturbed_robot`; the plant
keeps the true model) and actuator saturation (joint torques clipped to the
URDF effort limits; jet force / torque clipped per axis to given limits).

The report (:class:`ExecutionResult`) compares the executed motion with the
plan: end-effector and base-attitude tracking errors, the end point against
the plan's end and goal, joint torques and jet usage against what the plan
itself needs (inverse dynamics of the plan's trajectory) and what it claims
(``plan.metrics``).
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ffplan.planner.errors import InvalidRequestError, PlanFileError
from ffplan.planner.model.robot import Robot, attitude_distance
from ffplan.planner.results.plan import Plan
from ffplan.planner.results.replay import robot_for_plan
from ffplan.planner.sim import control as ctl
from ffplan.planner.sim.closed_loop import DT, LoopTrace, closed_loop
from ffplan.planner.sim.model_error import perturbed_robot
from ffplan.planner.sim.reference import PlanReference

log = logging.getLogger(__name__)

__all__ = ["TJ_SETTLE_S", "FREE_FLOATING_CONTROLLERS", "GAINS", "ExecutionResult", "make_controller",
           "default_target", "execute"]

TJ_SETTLE_S = 15.0           # extra time after the plan for the (regulating) transposed-Jacobian law [s]
FREE_FLOATING_CONTROLLERS = ("computed-torque", "resolved-rate", "resolved-acceleration",
                             "transposed-jacobian")


@dataclass
class ExecutionResult:
    """What :func:`execute` reports. Arrays on the control grid (K samples).

    Scalars (``metrics``): see :func:`execute`'s docstring.
    """

    controller: str
    mode: str
    problem: str
    model_error: float
    dt: float
    duration: float
    t: np.ndarray                 # (K,) [s]
    q: np.ndarray                 # (K, n) [rad]
    qd: np.ndarray                # (K, n) [rad/s]
    base: np.ndarray              # (K, 3|7) base pose in W
    ee: np.ndarray                # (K, 2|3) ee position in W [m]
    tau: np.ndarray               # (K, n) applied joint torques [N m]
    wrench: np.ndarray            # (K, nb) applied jet wrench, base frame [N, N m]
    ee_ref: np.ndarray            # (K, 2|3) the plan's ee at the same times [m]
    base_ref: np.ndarray          # (K, 3|7) the plan's base at the same times
    tau_ref: np.ndarray           # (K, n) inverse dynamics of the plan [N m]
    task_error: np.ndarray | None = None   # (K, m) controller error (coordinated: z_des - z)
    target: list | None = None    # transposed Jacobian: the regulated ee target [m]
    model_factors: list = field(default_factory=list)
    metrics: dict = field(default_factory=dict)

    def to_dict(self, traces: bool = False) -> dict:
        d = {"controller": self.controller, "mode": self.mode, "problem": self.problem,
             "model_error": self.model_error, "dt": self.dt, "duration": self.duration,
             "model_factors": list(map(float, self.model_factors)), "target": self.target,
             "metrics": self.metrics}
        if traces:
            for k in ("t", "q", "qd", "base", "ee", "tau", "wrench", "ee_ref", "base_ref", "tau_ref"):
                d[k] = getattr(self, k)
        return d


def _gain_kwargs(gains: dict | None, allowed: tuple) -> dict:
    gains = dict(gains or {})
    bad = [k for k in gains if k not in allowed]
    if bad:
        raise InvalidRequestError(f"unknown controller gain {bad[0]!r}", field="gains", value=bad[0],
                                  allowed=", ".join(allowed))
    return gains


GAINS = {"computed-torque": ("kp", "kd"),
         "resolved-rate": ("kx", "kv", "kn", "orientation", "damping"),
         "resolved-acceleration": ("kp", "kd", "kpn", "kdn", "orientation", "damping"),
         "transposed-jacobian": ("kp", "kd"),
         "coordinated": ("kp", "kd", "orientation", "kpn", "kdn", "sigma_damp", "damping")}


def make_controller(name: str, robot: Robot, reference: PlanReference, plan: Plan, gains=None,
                    target=None):
    """Build the named controller of :mod:`ffplan.planner.sim.control` on the controller's ``robot``."""
    if name not in ctl.CONTROLLERS:
        raise InvalidRequestError(f"unknown controller {name!r}", field="controller", value=name,
                                  allowed=" | ".join(ctl.CONTROLLERS))
    kw = _gain_kwargs(gains, GAINS[name])
    if name == "computed-torque":
        return ctl.ComputedTorque(robot, reference, **kw)
    if name == "resolved-rate":
        return ctl.ResolvedRate(robot, reference, **kw)
    if name == "resolved-acceleration":
        return ctl.ResolvedAcceleration(robot, reference, **kw)
    if name == "transposed-jacobian":
        return ctl.TransposedJacobian(robot, target, **kw)
    return ctl.Coordinated(robot, reference, **kw)


def default_target(plan: Plan) -> np.ndarray:
    """The ee target for regulation: ``plan.goal.ee_position`` if given, else the plan's last ee."""
    g = plan.goal.get("ee_position") if isinstance(plan.goal, dict) else None
    if isinstance(g, (list, tuple)) and len(g) == np.asarray(plan.ee).shape[1]:
        return np.asarray(g, dtype=float)
    return np.asarray(plan.ee[-1], dtype=float)


def _check_plan(plan: Plan) -> None:
    """Typed errors for a plan that cannot be flown."""
    if plan.status != "solved":
        raise PlanFileError(f"plan status is {plan.status!r}: nothing to execute", field="status",
                            value=plan.status, allowed="solved")
    if plan.mode not in ("free-floating", "free-flying"):
        raise PlanFileError(f"unknown plan mode {plan.mode!r}", field="mode", value=plan.mode,
                            allowed="free-floating | free-flying")
    if len(plan.t) < 2:
        raise PlanFileError("plan has fewer than two knots", field="t", value=len(plan.t))


def _check_options(plan: Plan, name: str, model_error, dt) -> None:
    """Typed errors for a controller or option that does not fit the plan."""
    if name not in ctl.CONTROLLERS:
        raise InvalidRequestError(f"unknown controller {name!r}", field="controller", value=name,
                                  allowed=" | ".join(ctl.CONTROLLERS))
    if plan.mode == "free-flying" and name != "coordinated":
        raise InvalidRequestError(f"controller {name!r} is for free-floating plans; this plan is free-flying",
                                  field="controller", value=name, allowed="coordinated")
    if not (isinstance(model_error, (int, float)) and 0 <= model_error < 1):
        raise InvalidRequestError("model error must be a fraction in [0, 1)", field="model_error",
                                  value=model_error, allowed="0 <= model_error < 1")
    if not dt > 0:
        raise InvalidRequestError("step must be positive", field="dt", value=dt, allowed="> 0 s")
    if plan.mode == "free-flying":
        b = np.asarray(plan.base, dtype=float)
        if np.max(np.abs(b - b[0])) > 1e-9:
            raise InvalidRequestError("free-flying plan with a moving base is not supported", field="base",
                                      allowed="base held at plan.base[0]")


def _jet_limits(robot: Robot, thrust_limit, jet_torque_limit):
    """Per-axis base wrench limits, shape (nb,), or None when neither is given."""
    if thrust_limit is None and jet_torque_limit is None:
        return None
    nlin = 2 if robot.planar else 3
    f = np.inf if thrust_limit is None else float(thrust_limit)
    m = np.inf if jet_torque_limit is None else float(jet_torque_limit)
    return np.array([f] * nlin + [m] * (robot.nb - nlin))


def _start_state(robot: Robot, ref: PlanReference, initial_offset):
    """The plant's start: the plan's, plus the optional offset ``(dq_full (nv,), dv (nv,))``."""
    qf0, v0 = ref.qfull[0].copy(), ref.v[0].copy()
    if initial_offset is not None:
        dq, dv = (np.asarray(x, dtype=float) for x in initial_offset)
        qf0 = pin.integrate(robot.model, qf0, dq)
        v0 = v0 + dv
    return qf0, v0


def _num(x):
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) else None


@dataclass
class _Run:
    """What the metrics are computed from: the plant, the plan, its reference and the trace."""

    robot: Robot
    plan: Plan
    ref: PlanReference
    trace: LoopTrace
    ctrl: object
    target: np.ndarray
    saturate: bool
    wrench_limit: np.ndarray | None

    def __post_init__(self):
        bases, qs = zip(*(self.robot.split(x) for x in self.trace.qfull))
        self.bases, self.qs = np.array(bases), np.array(qs)
        self.K = len(self.trace.t)
        self.ee = np.array([self.robot.ee_position(self.bases[i], self.qs[i]) for i in range(self.K)])
        self.qd = self.trace.v[:, self.robot.nb:]
        self.T_plan = float(self.plan.t[-1] - self.plan.t[0])


def _end_metrics(r: _Run) -> dict:
    """The end of the run against the plan's end and the target."""
    robot, tr, plan = r.robot, r.trace, r.plan
    d_end = robot.model.createData()
    pin.forwardKinematics(robot.model, d_end, tr.qfull[-1], tr.v[-1])
    pin.updateFramePlacements(robot.model, d_end)
    ee_speed = pin.getFrameVelocity(robot.model, d_end, robot.ee_id, pin.LOCAL_WORLD_ALIGNED).linear[: robot.ee_dim]
    last1 = max(0, r.K - 1 - int(round(1.0 / r.ref.dt)))
    return {
        "final_ee_error_m": float(np.linalg.norm(r.ee[-1] - np.asarray(plan.ee[-1]))),
        "final_goal_error_m": float(np.linalg.norm(r.ee[-1] - r.target)),
        "final_attitude_error_rad": float(attitude_distance(robot, r.bases[-1], plan.base[-1])),
        "final_joint_error_rad": float(np.max(np.abs(r.qs[-1] - np.asarray(plan.q[-1])))),
        "final_speed": float(np.max(np.abs(r.qd[-1]))),
        "final_ee_speed": float(np.linalg.norm(ee_speed)),
        "ee_drift_last_1s_m": float(np.max(np.linalg.norm(r.ee[last1:] - r.ee[-1], axis=1))),
        "max_joint_limit_violation_rad": float(max(0.0, np.max(r.qs - robot.upper), np.max(robot.lower - r.qs))),
    }


def _tracking_metrics(r: _Run) -> dict:
    """Errors against the plan at the same times, over the plan's duration, and at its knots."""
    robot, plan, dt = r.robot, r.plan, r.ref.dt
    in_plan = r.trace.t <= r.T_plan + 1e-9
    ee_err = np.linalg.norm(r.ee - r.ref.ee[: r.K], axis=1)
    att_err = np.array([attitude_distance(robot, r.bases[i], r.ref.base[i]) for i in range(r.K)])
    knot_idx = [int(round((tk - plan.t[0]) / dt)) for tk in plan.t]
    knot_dev = [float(np.linalg.norm(r.ee[i] - np.asarray(plan.ee[k]))) for k, i in enumerate(knot_idx)
                if i < r.K]
    return {"max_ee_tracking_error_m": float(np.max(ee_err[in_plan])),
            "max_attitude_tracking_error_rad": float(np.max(att_err[in_plan])),
            "max_ee_dev_knots_m": float(max(knot_dev)) if knot_dev else None}


def _effort_metrics(r: _Run) -> dict:
    """Joint effort and jet fuel of the run against the plan's inverse dynamics and its claims."""
    tr, ref, dt, robot = r.trace, r.ref, r.ref.dt, r.robot
    n_plan = int(round(r.T_plan / dt))
    steps = slice(0, max(r.K - 1, 1))           # ZOH: torque i acts over [t_i, t_i + dt)
    nlin = 2 if robot.planar else 3
    claimed = r.plan.metrics if isinstance(r.plan.metrics, dict) else {}
    lim = robot.effort_limit
    sat_tau = np.any(np.abs(tr.tau_cmd) > lim * (1 + 1e-12), axis=1) if r.saturate else np.zeros(r.K, bool)
    sat_w = (np.any(np.abs(tr.wrench_cmd) > r.wrench_limit * (1 + 1e-12), axis=1)
             if r.wrench_limit is not None else np.zeros(r.K, bool))
    return {
        "effort_tau": float(np.sum(tr.tau[steps] ** 2) * dt),
        "plan_effort_tau": float(np.sum(ref.tau[:n_plan] ** 2) * dt),
        "effort_qdd": float(np.sum((np.diff(r.qd, axis=0) / dt) ** 2) * dt) if r.K > 1 else 0.0,
        "plan_effort_qdd": float(np.sum(ref.a[:n_plan, robot.nb:] ** 2) * dt),
        "plan_effort_claimed": _num(claimed.get("effort")),
        "max_abs_tau": float(np.max(np.abs(tr.tau))),
        "plan_max_abs_tau": float(np.max(np.abs(ref.tau))),
        "fuel": float(np.sum(np.abs(tr.wrench[steps])) * dt),
        "fuel_linear": float(np.sum(np.abs(tr.wrench[steps, :nlin])) * dt),
        "fuel_angular": float(np.sum(np.abs(tr.wrench[steps, nlin:])) * dt),
        "plan_fuel_id": float(np.sum(np.abs(ref.wrench[:n_plan])) * dt),
        "plan_fuel_claimed": _num(claimed.get("fuel")),
        "saturated_fraction": float(np.mean(sat_tau | sat_w)),
    }


def _metrics(r: _Run, wall: float) -> dict:
    return {**_end_metrics(r), **_tracking_metrics(r), **_effort_metrics(r),
            "diverged": bool(r.trace.diverged),
            "damped_fraction": float(getattr(r.ctrl, "damped_calls", 0) / max(r.K, 1)),
            "min_sigma_jz": float(getattr(r.ctrl, "min_sigma", float("nan"))),
            "simulated_s": float(r.trace.t[-1]),
            "wall_time_s": float(wall)}


def execute(plan: Plan, controller: str | None = None, *, model_error: float = 0.0, seed: int = 0,
            dt: float = DT, settle: float | None = None, saturate: bool = True,
            thrust_limit: float | None = None, jet_torque_limit: float | None = None,
            gains: dict | None = None, target=None, robot: Robot | None = None,
            initial_offset=None) -> ExecutionResult:
    """Fly ``plan`` with a controller on the torque-level dynamics.

    Args:
        plan: a solved plan (free-floating or free-flying).
        controller: one of :data:`ffplan.planner.sim.control.CONTROLLERS`; default
            ``computed-torque`` (free-floating plans) or ``coordinated`` (free-flying).
            ``transposed-jacobian`` *regulates* to ``target`` (default the goal's
            ee position) from the plan's start, as in the paper's Fig. 13; the
            others track the plan.  ``coordinated`` on a free-floating plan tracks
            its (moving) base with the jets.
        model_error: fraction by which the controller's masses and inertias are
            off (``0.05`` = 5 %), random signs from ``seed``.
        dt: integration and control step [s].
        settle: time simulated after the plan's end [s] (default 0; TJ_SETTLE_S
            for the transposed-Jacobian law).
        saturate: clip joint torques to the URDF effort limits.
        thrust_limit [N], jet_torque_limit [N m]: per-axis jet limits (None: unlimited).
        gains: controller keyword arguments (see :data:`GAINS`).
        initial_offset: optional (dq_full (nv,), dv (nv,)) added to the plan's start
            state (a disturbance; the plant starts off the plan).

    Returns:
        :class:`ExecutionResult` whose ``metrics`` hold: ``final_ee_error_m``
        (ee at the end of the run vs the plan's last ee), ``final_goal_error_m``
        (vs ``target``/goal), ``final_attitude_error_rad`` (base attitude vs the
        plan's last), ``final_joint_error_rad``, ``final_speed`` (|qd|_inf [rad/s]),
        ``final_ee_speed`` [m/s], ``ee_drift_last_1s_m`` (how far the ee moved in the
        last second: ~0 when it has come to rest), ``max_joint_limit_violation_rad``
        (the plant does not enforce the URDF position limits; this says by how much
        the motion left them),
        ``max_ee_tracking_error_m`` / ``max_attitude_tracking_error_rad`` (over the
        plan's duration, vs the plan at the same time), ``max_ee_dev_knots_m``
        (vs ``plan.ee`` at the knots), ``effort_tau`` = ∫|tau|² dt [N² m² s] and
        ``plan_effort_tau`` (the plan's own inverse dynamics), ``effort_qdd`` =
        ∫|qdd|² dt [rad² s⁻³] (from the executed joint rates; the planner's
        ``effort`` metric is this integral) with ``plan_effort_qdd`` (of the plan's
        Hermite trajectory) and ``plan_effort_claimed`` (plan.metrics.effort), ``max_abs_tau``,
        ``fuel`` = ∫|w|_1 dt and ``plan_fuel_id`` (the plan's inverse-dynamics
        wrench) and ``plan_fuel_claimed`` (plan.metrics.fuel), ``plan_effort_claimed``,
        ``saturated_fraction``, ``diverged``, ``wall_time_s``.
    """
    _check_plan(plan)
    true = robot or robot_for_plan(plan)
    name = controller or ("computed-torque" if plan.mode == "free-floating" else "coordinated")
    _check_options(plan, name, model_error, dt)
    if settle is None:
        settle = TJ_SETTLE_S if name == "transposed-jacobian" else 0.0
    duration = float(plan.t[-1] - plan.t[0]) + float(settle)

    wall = time.perf_counter()
    ref = PlanReference(true, plan, dt, duration)
    if model_error > 0:
        ctrl_robot, factors = perturbed_robot(true, model_error, np.random.default_rng(seed))
    else:
        ctrl_robot, factors = true, np.ones(true.model.njoints - 1)
    tgt = None
    if name == "transposed-jacobian":
        tgt = np.asarray(target, dtype=float) if target is not None else default_target(plan)
    ctrl = make_controller(name, ctrl_robot, ref, plan, gains, target=tgt)
    qf0, v0 = _start_state(true, ref, initial_offset)
    wlim = _jet_limits(true, thrust_limit, jet_torque_limit)
    tr = closed_loop(true, ctrl, qf0, v0, duration, dt, tau_limit=true.effort_limit if saturate else None,
                     wrench_limit=wlim)
    wall = time.perf_counter() - wall

    run = _Run(true, plan, ref, tr, ctrl, tgt if tgt is not None else default_target(plan), saturate, wlim)
    metrics = _metrics(run, wall)
    log.info("execute %s with %s: final ee error %.3g m, attitude %.3g rad", plan.problem, name,
             metrics["final_ee_error_m"], metrics["final_attitude_error_rad"])
    K = run.K
    return ExecutionResult(controller=name, mode=plan.mode, problem=plan.problem,
                           model_error=float(model_error), dt=float(dt), duration=float(duration),
                           t=tr.t, q=run.qs, qd=run.qd, base=run.bases, ee=run.ee, tau=tr.tau,
                           wrench=tr.wrench, ee_ref=ref.ee[:K], base_ref=ref.base[:K], tau_ref=ref.tau[:K],
                           task_error=tr.task_error, target=None if tgt is None else tgt.tolist(),
                           model_factors=list(factors), metrics=metrics)
