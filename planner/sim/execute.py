"""Executing plans in simulation: controllers closing the loop on torque-level dynamics.

:func:`execute` runs a :class:`~ffplan.planner.results.plan.Plan` through one of the
controllers of :mod:`ffplan.planner.sim.control` on the full rigid-body dynamics

    M(qfull) dv + h(qfull, v) = [w_base; tau]

integrated by :func:`ffplan.planner.model.simulate.torque_driven` (``pin.aba``, classical
RK4 in tangent coordinates of the configuration manifold) at a fixed step ``dt``;
the controller is sampled at the start of every step and its output held over
the step (zero-order hold, as a digital controller).  The base is unactuated
(``w_base = 0``) for free-floating controllers; the coordinated controller
drives it with jets.

Options: model error (the controller's model has every body's mass and
inertia off by a fraction, :func:`ffplan.planner.sim.control.perturbed_robot`; the plant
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

from ffplan.planner.sim import control as ctl
from ffplan.planner.model import momentum as mo
from ffplan.planner.errors import InvalidRequestError, PlanFileError
from ffplan.planner.results.plan import Plan
from ffplan.planner.results.replay import robot_for_plan
from ffplan.planner.model.robot import Robot, attitude_distance
from ffplan.planner.model import simulate as sim
from ffplan.planner.model.simulate import base_pose_rate, free_floating, hermite

log = logging.getLogger(__name__)

DT = 1e-3                    # default integration / control step [s]
DIVERGE_SPEED = 1e3          # |v|_inf above this [rad/s, m/s] stops the run as diverged
TJ_SETTLE_S = 15.0           # extra time after the plan for the (regulating) transposed-Jacobian law [s]
FREE_FLOATING_CONTROLLERS = ("computed-torque", "resolved-rate", "resolved-acceleration",
                             "transposed-jacobian")



# ----------------------------------------------------------------------------- test plans
def joint_plan(robot: Robot, t, q, qd, *, mode: str = "free-floating", base0=None,
               problem: str = "joint-trajectory", goal: dict | None = None) -> Plan:
    """A :class:`Plan` from a joint trajectory (for tests and demos, not an optimal plan).

    Base and end effector come from :func:`ffplan.planner.model.simulate.free_floating`
    (free-floating) or from the held base (free-flying).

    Args:
        t: knot times [s], shape (N+1,); q, qd: joint knots [rad], [rad/s], shape (N+1, n).
        base0: start base pose (default the identity).
    """
    t, q, qd = (np.asarray(a, dtype=float) for a in (t, q, qd))
    base0 = robot.identity_base() if base0 is None else np.asarray(base0, dtype=float)
    if mode == "free-floating":
        ff = free_floating(robot, t, q, qd, base0, substeps=40)
        base, ee = ff.base, ff.ee
    else:
        base = np.repeat(base0[None], len(t), axis=0)
        ee = np.array([robot.ee_position(base0, qk) for qk in q])
    goal = goal if goal is not None else {"ee_position": ee[-1].tolist()}
    return Plan(problem=problem, status="solved",
                robot={"urdf": robot.relpath(), "root": robot.root, "ee_frame": robot.ee_frame},
                mode=mode, goal=goal, joint_names=list(robot.joint_names), t=t, q=q, qd=qd,
                base=base, ee=ee, metrics={}, verification={"passed": True},
                extra={"ffplan.planner": "execute.joint_plan"})


def quintic_knots(q0, q1, T: float, N: int):
    """Rest-to-rest quintic joint trajectory from ``q0`` to ``q1`` in ``T`` [s], N intervals.

    Returns ``(t (N+1,), q (N+1, n), qd (N+1, n))``.
    """
    q0, q1 = np.asarray(q0, dtype=float), np.asarray(q1, dtype=float)
    t = np.linspace(0.0, T, N + 1)
    s = t / T
    p = 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5
    dp = (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / T
    return t, q0 + p[:, None] * (q1 - q0), dp[:, None] * (q1 - q0)


# ----------------------------------------------------------------------------- reference
class PlanReference:
    """The plan's desired full state on the control grid: ``ref(t) -> (qfull_d, v_d, a_d)``.

    Joints: the plan's cubic Hermite interpolant (held at the last knot, at
    rest, after the plan ends).  Base: free-floating — the zero-momentum base
    motion, ``v_b = Z(q) qd`` integrated with RK4 at step ``dt`` from
    ``plan.base[0]``, ``dv_b = -A^-1 (B qdd + h_b)``; free-flying — held at
    ``plan.base[0]`` (``v_b = dv_b = 0``).  Computed with the true robot.

    Attributes (grid ``t_i = i dt``, i = 0..K-1): ``t`` (K,), ``qfull`` (K, nq),
    ``v`` (K, nv), ``a`` (K, nv), ``base`` (K, 3|7), ``ee`` (K, 2|3),
    ``tau`` (K, n) and ``wrench`` (K, nb): the inverse dynamics
    ``M a + h = [wrench; tau]`` of the reference (for free-floating plans the
    wrench is ~0: the plan is dynamically consistent).
    """

    def __init__(self, robot: Robot, plan: Plan, dt: float, duration: float):
        self.robot, self.dt = robot, float(dt)
        tk = np.asarray(plan.t, dtype=float)
        Q, Qd = np.asarray(plan.q, dtype=float), np.asarray(plan.qd, dtype=float)
        K = int(round(duration / dt)) + 1
        self.t = np.arange(K) * dt
        self.T_plan = float(tk[-1] - tk[0])
        n, nb = robot.n, robot.nb
        tt = self.t + tk[0]

        def joints(times):
            q, qd, qdd = hermite(tk, Q, Qd, times)
            after = times > tk[-1] + 1e-12
            qd[after] = 0.0
            qdd[after] = 0.0
            return q, qd, qdd

        q, qd, qdd = joints(tt)
        base0 = np.asarray(plan.base[0], dtype=float)
        base = np.empty((K, robot.pose_dim))
        vb = np.zeros((K, nb))
        ab = np.zeros((K, nb))
        if plan.mode == "free-floating":
            qm, qdm, _ = joints(tt + dt / 2)
            Zq = np.array([mo.base_rate_map(robot, q[i]) @ qd[i] for i in range(K)])
            Zqm = np.array([mo.base_rate_map(robot, qm[i]) @ qdm[i] for i in range(K)])
            b = base0.copy()
            base[0] = b
            for i in range(K - 1):
                k1 = base_pose_rate(robot, b, Zq[i])
                k2 = base_pose_rate(robot, _norm(robot, b + dt / 2 * k1), Zqm[i])
                k3 = base_pose_rate(robot, _norm(robot, b + dt / 2 * k2), Zqm[i])
                k4 = base_pose_rate(robot, _norm(robot, b + dt * k3), Zq[i + 1])
                b = _norm(robot, b + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
                base[i + 1] = b
            vb = Zq
        else:
            base[:] = base0
        self.base = base
        self.qfull = np.array([robot.qfull(base[i], q[i]) for i in range(K)])
        self.v = np.hstack([vb, qd])
        data = robot.model.createData()
        tau = np.empty((K, n))
        wrench = np.empty((K, nb))
        for i in range(K):
            M = pin.crba(robot.model, data, self.qfull[i])
            M = np.triu(M) + np.triu(M, 1).T
            h = pin.rnea(robot.model, data, self.qfull[i], self.v[i], np.zeros(robot.model.nv))
            if plan.mode == "free-floating":
                ab[i] = -np.linalg.solve(M[:nb, :nb], M[:nb, nb:] @ qdd[i] + h[:nb])
            a = np.concatenate([ab[i], qdd[i]])
            u = M @ a + h
            tau[i], wrench[i] = u[nb:], u[:nb]
        self.a = np.hstack([ab, qdd])
        self.tau, self.wrench = tau, wrench
        self.ee = np.array([robot.ee_position(base[i], q[i]) for i in range(K)])

    def index(self, t: float) -> int:
        return int(min(max(round(t / self.dt), 0), len(self.t) - 1))

    def __call__(self, t: float):
        i = self.index(t)
        if abs(t - self.t[i]) > 1e-9 and 0 < t < self.t[-1]:
            # between grid points: linear interpolation (controllers here run on the grid)
            j = min(int(t // self.dt), len(self.t) - 2)
            s = (t - self.t[j]) / self.dt
            qf = pin.interpolate(self.robot.model, self.qfull[j], self.qfull[j + 1], s)
            return qf, (1 - s) * self.v[j] + s * self.v[j + 1], (1 - s) * self.a[j] + s * self.a[j + 1]
        return self.qfull[i], self.v[i], self.a[i]


def _norm(robot, b):
    if not robot.planar:
        b = b.copy()
        b[3:7] /= np.linalg.norm(b[3:7])
    return b


# ----------------------------------------------------------------------------- closed loop
@dataclass
class LoopTrace:
    """Raw closed-loop trajectory of :func:`closed_loop` (grid ``t_i = i dt``, K samples)."""

    t: np.ndarray          # (K,) [s]
    qfull: np.ndarray      # (K, nq)
    v: np.ndarray          # (K, nv)
    tau: np.ndarray        # (K, n) applied (saturated) joint torques [N m], held over [t_i, t_i+dt)
    wrench: np.ndarray     # (K, nb) applied base wrench, base frame [N, N m]
    tau_cmd: np.ndarray    # (K, n) commanded (before saturation)
    wrench_cmd: np.ndarray  # (K, nb)
    task_error: np.ndarray | None   # (K, m) controller's error, when it reports one (coordinated)
    diverged: bool
    steps: int


class _Diverged(Exception):
    pass


def closed_loop(robot: Robot, controller, qfull0, v0, T: float, dt: float = DT,
                tau_limit=None, wrench_limit=None) -> LoopTrace:
    """Integrate the plant ``robot`` under ``controller``: :func:`ffplan.planner.model.simulate.torque_driven`.

    The integrator is the foundation's (``pin.aba``, RK4 in tangent
    coordinates, zero-order hold over each step); this wraps the controller,
    saturates its output and records what was commanded and applied.

    Args:
        robot: the plant (true model).
        controller: free-floating ``ctrl(t, qfull, v) -> tau`` or free-flying
            (``controller.free_flying``) ``-> (tau, wrench)``.
        qfull0, v0: initial state, shapes (nq,), (nv,).
        T: duration [s]; dt: step [s].
        tau_limit: joint torque limits [N m], shape (n,) (None: no saturation).
        wrench_limit: per-axis base wrench limits, shape (nb,) (None: no saturation).

    Stops early (``diverged = True``) when the state or the command becomes
    non-finite, ``|v|_inf > DIVERGE_SPEED`` or the controller raises
    ``LinAlgError``; the trace then ends at the last good state.
    """
    nb, n = robot.nb, robot.n
    flying = getattr(controller, "free_flying", False)
    has_err = hasattr(controller, "last_error")
    rec = {"q": [], "v": [], "tau": [], "w": [], "tau_c": [], "w_c": [], "e": []}
    pending = {}

    def control(t, qf, v):
        if not (np.all(np.isfinite(qf)) and np.all(np.isfinite(v))) or np.max(np.abs(v)) > DIVERGE_SPEED:
            log.warning("simulation diverged at t = %.4g s", t)
            raise _Diverged
        try:
            out = controller(t, qf, v)
        except np.linalg.LinAlgError as exc:       # an inverse-Jacobian law at a singularity
            log.warning("controller failed at t = %.4g s: %s", t, exc)
            raise _Diverged from exc
        if flying:
            tau_c, w_c = (np.asarray(x, dtype=float) for x in out)
        else:
            tau_c, w_c = np.asarray(out, dtype=float), np.zeros(nb)
        if not (np.all(np.isfinite(tau_c)) and np.all(np.isfinite(w_c))):
            log.warning("controller output not finite at t = %.4g s", t)
            raise _Diverged
        tau = tau_c if tau_limit is None else np.clip(tau_c, -tau_limit, tau_limit)
        w = w_c if wrench_limit is None else np.clip(w_c, -wrench_limit, wrench_limit)
        for k, x in (("q", qf), ("v", v), ("tau", tau), ("w", w), ("tau_c", tau_c), ("w_c", w_c)):
            rec[k].append(np.array(x, dtype=float))
        if has_err:
            rec["e"].append(np.array(controller.last_error, dtype=float))
        return tau, w

    def tau_fn(t, qf, v):
        tau, w = control(t, qf, v)
        pending["w"] = w
        return tau

    def wrench_fn(t, qf, v):
        return pending["w"]

    diverged = False
    try:
        res = sim.torque_driven(robot, qfull0, v0, tau_fn, T, dt, base_wrench_fn=wrench_fn, model=robot.model)
        try:                                       # the command at the final state (for the record)
            control(res.t[-1], res.qfull[-1], res.v[-1])
        except _Diverged:
            diverged = True
    except _Diverged:
        diverged = True
    K = len(rec["q"])
    if K == 0:                                     # diverged before the first command
        rec["q"], rec["v"] = [np.asarray(qfull0, dtype=float)], [np.asarray(v0, dtype=float)]
        for k, m in (("tau", n), ("w", nb), ("tau_c", n), ("w_c", nb)):
            rec[k] = [np.zeros(m)]
        K = 1
    E = np.array(rec["e"][:K]) if has_err and rec["e"] else None
    return LoopTrace(t=np.arange(K) * dt, qfull=np.array(rec["q"]), v=np.array(rec["v"]),
                     tau=np.array(rec["tau"]), wrench=np.array(rec["w"]), tau_cmd=np.array(rec["tau_c"]),
                     wrench_cmd=np.array(rec["w_c"]), task_error=E, diverged=diverged, steps=K - 1)


# ----------------------------------------------------------------------------- execution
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
    if plan.status != "solved":
        raise PlanFileError(f"plan status is {plan.status!r}: nothing to execute", field="status",
                            value=plan.status, allowed="solved")
    if plan.mode not in ("free-floating", "free-flying"):
        raise PlanFileError(f"unknown plan mode {plan.mode!r}", field="mode", value=plan.mode,
                            allowed="free-floating | free-flying")
    if len(plan.t) < 2:
        raise PlanFileError("plan has fewer than two knots", field="t", value=len(plan.t))
    true = robot or robot_for_plan(plan)
    name = controller or ("computed-torque" if plan.mode == "free-floating" else "coordinated")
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
    if settle is None:
        settle = TJ_SETTLE_S if name == "transposed-jacobian" else 0.0
    T_plan = float(plan.t[-1] - plan.t[0])
    duration = T_plan + float(settle)

    wall = time.perf_counter()
    ref = PlanReference(true, plan, dt, duration)
    if model_error > 0:
        ctrl_robot, factors = ctl.perturbed_robot(true, model_error, np.random.default_rng(seed))
    else:
        ctrl_robot, factors = true, np.ones(true.model.njoints - 1)
    tgt = None
    if name == "transposed-jacobian":
        tgt = np.asarray(target, dtype=float) if target is not None else default_target(plan)
    ctrl = make_controller(name, ctrl_robot, ref, plan, gains, target=tgt)

    qf0, v0 = ref.qfull[0].copy(), ref.v[0].copy()
    if initial_offset is not None:
        dq, dv = (np.asarray(x, dtype=float) for x in initial_offset)
        qf0 = pin.integrate(true.model, qf0, dq)
        v0 = v0 + dv
    tau_lim = true.effort_limit if saturate else None
    wlim = None
    if thrust_limit is not None or jet_torque_limit is not None:
        nlin = 2 if true.planar else 3
        f = np.inf if thrust_limit is None else float(thrust_limit)
        m = np.inf if jet_torque_limit is None else float(jet_torque_limit)
        wlim = np.array([f] * nlin + [m] * (true.nb - nlin))
    tr = closed_loop(true, ctrl, qf0, v0, duration, dt, tau_limit=tau_lim, wrench_limit=wlim)
    wall = time.perf_counter() - wall

    K = len(tr.t)
    bases, qs = zip(*(true.split(x) for x in tr.qfull))
    bases, qs = np.array(bases), np.array(qs)
    ee = np.array([true.ee_position(bases[i], qs[i]) for i in range(K)])
    qd = tr.v[:, true.nb:]
    ee_ref, base_ref = ref.ee[:K], ref.base[:K]
    in_plan = tr.t <= T_plan + 1e-9
    ee_err = np.linalg.norm(ee - ee_ref, axis=1)
    att_err = np.array([attitude_distance(true, bases[i], base_ref[i]) for i in range(K)])
    knot_idx = [int(round((tk - plan.t[0]) / dt)) for tk in plan.t]
    knot_dev = [float(np.linalg.norm(ee[i] - np.asarray(plan.ee[k]))) for k, i in enumerate(knot_idx) if i < K]
    target_x = tgt if tgt is not None else default_target(plan)
    lim = true.effort_limit
    sat_tau = np.any(np.abs(tr.tau_cmd) > lim * (1 + 1e-12), axis=1) if saturate else np.zeros(K, bool)
    sat_w = (np.any(np.abs(tr.wrench_cmd) > wlim * (1 + 1e-12), axis=1) if wlim is not None
             else np.zeros(K, bool))
    steps = slice(0, max(K - 1, 1))           # ZOH: torque i acts over [t_i, t_i + dt)
    nlin = 2 if true.planar else 3
    claimed = plan.metrics if isinstance(plan.metrics, dict) else {}

    def _num(x):
        return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) else None

    d_end = true.model.createData()
    pin.forwardKinematics(true.model, d_end, tr.qfull[-1], tr.v[-1])
    pin.updateFramePlacements(true.model, d_end)
    ee_speed = pin.getFrameVelocity(true.model, d_end, true.ee_id, pin.LOCAL_WORLD_ALIGNED).linear[: true.ee_dim]
    last1 = max(0, K - 1 - int(round(1.0 / dt)))
    metrics = {
        "final_ee_error_m": float(np.linalg.norm(ee[-1] - np.asarray(plan.ee[-1]))),
        "final_goal_error_m": float(np.linalg.norm(ee[-1] - target_x)),
        "final_attitude_error_rad": float(attitude_distance(true, bases[-1], plan.base[-1])),
        "final_joint_error_rad": float(np.max(np.abs(qs[-1] - np.asarray(plan.q[-1])))),
        "final_speed": float(np.max(np.abs(qd[-1]))),
        "final_ee_speed": float(np.linalg.norm(ee_speed)),
        "ee_drift_last_1s_m": float(np.max(np.linalg.norm(ee[last1:] - ee[-1], axis=1))),
        "max_joint_limit_violation_rad": float(max(0.0, np.max(qs - true.upper), np.max(true.lower - qs))),
        "max_ee_tracking_error_m": float(np.max(ee_err[in_plan])),
        "max_attitude_tracking_error_rad": float(np.max(att_err[in_plan])),
        "max_ee_dev_knots_m": float(max(knot_dev)) if knot_dev else None,
        "effort_tau": float(np.sum(tr.tau[steps] ** 2) * dt),
        "plan_effort_tau": float(np.sum(ref.tau[: int(round(T_plan / dt))] ** 2) * dt),
        "effort_qdd": float(np.sum((np.diff(qd, axis=0) / dt) ** 2) * dt) if K > 1 else 0.0,
        "plan_effort_qdd": float(np.sum(ref.a[: int(round(T_plan / dt)), true.nb:] ** 2) * dt),
        "plan_effort_claimed": _num(claimed.get("effort")),
        "max_abs_tau": float(np.max(np.abs(tr.tau))),
        "plan_max_abs_tau": float(np.max(np.abs(ref.tau))),
        "fuel": float(np.sum(np.abs(tr.wrench[steps])) * dt),
        "fuel_linear": float(np.sum(np.abs(tr.wrench[steps, :nlin])) * dt),
        "fuel_angular": float(np.sum(np.abs(tr.wrench[steps, nlin:])) * dt),
        "plan_fuel_id": float(np.sum(np.abs(ref.wrench[: int(round(T_plan / dt))])) * dt),
        "plan_fuel_claimed": _num(claimed.get("fuel")),
        "saturated_fraction": float(np.mean(sat_tau | sat_w)),
        "diverged": bool(tr.diverged),
        "damped_fraction": float(getattr(ctrl, "damped_calls", 0) / max(K, 1)),
        "min_sigma_jz": float(getattr(ctrl, "min_sigma", float("nan"))),
        "simulated_s": float(tr.t[-1]),
        "wall_time_s": float(wall),
    }
    log.info("execute %s with %s: final ee error %.3g m, attitude %.3g rad", plan.problem, name,
             metrics["final_ee_error_m"], metrics["final_attitude_error_rad"])
    return ExecutionResult(controller=name, mode=plan.mode, problem=plan.problem,
                           model_error=float(model_error), dt=float(dt), duration=float(duration),
                           t=tr.t, q=qs, qd=qd, base=bases, ee=ee, tau=tr.tau, wrench=tr.wrench,
                           ee_ref=ee_ref, base_ref=base_ref, tau_ref=ref.tau[:K], task_error=tr.task_error,
                           target=None if tgt is None else tgt.tolist(), model_factors=list(factors),
                           metrics=metrics)
