"""A plan's trajectory at any times: the plan's own interpolant, its base motion and its torques.

A plan stores knots only (``t, q, qd``, the base pose and the end effector at the
knots).  Between knots the planner, the replay check and this module all use the
same joint trajectory: the cubic Hermite interpolant of ``(q, qd)``
(:func:`ffplan.planner.model.simulate.hermite`); ``qdd`` is its derivative, piecewise
linear and discontinuous at the knots (at a knot the interval that starts there is
used, at the last knot the last interval).

* Base pose, ``free-floating``: integrated from the plan's start pose along the
  interpolant under zero momentum with the replay's integrator
  (:func:`ffplan.planner.model.base_motion.zero_momentum_motion`, error-controlled RK4 to
  :data:`INTEGRATION_TOL`) on a grid of the knots refined by the requested times.
* Base pose, ``free-flying``: the jets hold the base at the plan's start pose.
* Joint torques: free-floating ``tau = H*(q) qdd + c*(q, qd)`` (the reduced
  dynamics, :func:`ffplan.planner.model.momentum.reduced_inertia` /
  :func:`~ffplan.planner.model.momentum.reduced_bias`: the base is unactuated, its
  acceleration the one that keeps the momentum zero); free-flying pinocchio's RNEA
  with the base at rest (its wrench is the jets').
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from ffplan.planner.errors import InvalidRequestError, PlanFileError
from ffplan.planner.model import simulate
from ffplan.planner.model.base_motion import zero_momentum_motion
from ffplan.planner.model.batch import coms, ee_positions, reduced_torques
from ffplan.planner.model.robot import DATA_ROOT, Robot, load_robot

if TYPE_CHECKING:   # Plan's methods call this module: importing plan.py here at run time would be a cycle
    from ffplan.planner.results.plan import Plan

MODES = ("free-floating", "free-flying")
SUBSTEPS = 1       # grid steps per knot interval to start from (then doubled while the error is above the tol)
INTEGRATION_TOL = 1e-7   # target of the base motion's error estimate [m, rad] (the replay's too)
# Requested times closer than this to a knot (relative to max(1, T) [s]) are taken at the knot.
SNAP_REL = 1e-9
# Requested times may lie this far outside the knot span (relative to max(1, T)) and are clipped.
SPAN_REL = 1e-9


@dataclass(frozen=True)
class PlanSamples:
    """A plan sampled at K times (:func:`sample_plan`).

    Attributes:
        t: sample times [s]. Shape (K,).
        q, qd, qdd: joint positions [rad], rates [rad/s], accelerations [rad/s^2]
            (metres for prismatic joints). Shape (K, n).
        tau: joint torques [N m] (forces [N] for prismatic joints). Shape (K, n).
        base: base pose in W, planar ``[x, y, theta]`` [m, m, rad] shape (K, 3), spatial
            ``[x, y, z, qx, qy, qz, qw]`` shape (K, 7).
        ee: end-effector position in W [m]. Shape (K, 2) planar or (K, 3).
        com: system centre of mass in W [m]. Shape (K, 3).
        joint_names: Shape (n,).
        mode: ``"free-floating"`` or ``"free-flying"``.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    base: np.ndarray
    ee: np.ndarray
    com: np.ndarray
    joint_names: list
    mode: str

    def __len__(self) -> int:
        return len(self.t)


_ROBOTS: dict[tuple, Robot] = {}
_DATA_ROOT = str(DATA_ROOT)


def plan_robot(plan: "Plan") -> Robot:
    """The robot a plan names (``plan.robot = {urdf, root, ee_frame}``, the URDF path relative to the
    data root unless absolute), loaded once per path, root, ee frame and file modification time.

    Raises PlanFileError (a missing or non-string field) or RobotError (subclasses; the robot does
    not load).
    """
    r = plan.robot
    if not isinstance(r, dict):
        raise PlanFileError("plan field robot must be an object {urdf, root, ee_frame}", field="robot", value=r)
    for k in ("urdf", "root", "ee_frame"):
        if not isinstance(r.get(k), str) or not r.get(k):
            raise PlanFileError(f"plan field robot.{k} is missing or not a string", field=f"robot.{k}",
                                value=r.get(k), allowed="a non-empty string")
    u = r["urdf"]
    path = u if os.path.isabs(u) else os.path.join(_DATA_ROOT, u)    # str: cheaper than pathlib per plan
    try:
        mtime = os.stat(path).st_mtime_ns
    except OSError:
        mtime = None            # load_robot raises URDFNotFoundError
    key = (path, r["root"], r["ee_frame"], mtime)
    robot = _ROBOTS.get(key)
    if robot is None:
        robot = _ROBOTS[key] = load_robot(Path(path), r["root"], r["ee_frame"])
    return robot


def _knots(plan: "Plan", robot: Robot):
    """The plan's knot arrays, checked against its robot; raises PlanFileError naming the field."""
    if plan.mode not in MODES:
        raise PlanFileError(f"unknown plan mode {plan.mode!r}", field="mode", value=plan.mode,
                            allowed=" | ".join(MODES))
    t = np.asarray(plan.t, dtype=float)
    if t.ndim != 1 or len(t) < 2:
        raise PlanFileError(f"plan has no trajectory to sample ({t.size} knots, status {plan.status!r})",
                            field="t", allowed="at least 2 knots (a solved plan)")
    q = np.asarray(plan.q, dtype=float)
    qd = np.asarray(plan.qd, dtype=float)
    base = np.asarray(plan.base, dtype=float)
    for k, a, shape in (("q", q, (len(t), robot.n)), ("qd", qd, (len(t), robot.n)),
                        ("base", base, (len(t), robot.pose_dim))):
        if a.shape != shape:
            raise PlanFileError(f"plan field {k} has shape {a.shape} for robot with n = {robot.n}",
                                field=k, value=list(a.shape), allowed=str(shape))
        if not np.isfinite(a).all():
            raise PlanFileError(f"plan field {k} has a non-finite entry", field=k, allowed="finite numbers")
    if not (t[1:] > t[:-1]).all():
        raise PlanFileError("plan knot times are not strictly increasing", field="t")
    return t, q, qd, base


def _times(t_knots: np.ndarray, t) -> np.ndarray:
    """Requested times as shape (K,), clipped into the knot span, snapped onto nearby knots."""
    ts = np.atleast_1d(np.asarray(t, dtype=float))
    if ts.ndim != 1 or ts.size == 0 or not np.all(np.isfinite(ts)):
        raise InvalidRequestError("sample times must be a non-empty 1-D array of finite numbers",
                                  field="t", value=np.shape(ts), allowed="shape (K,), K >= 1")
    t0, T = float(t_knots[0]), float(t_knots[-1])
    eps = SPAN_REL * max(1.0, abs(T))
    if ts.min() < t0 - eps or ts.max() > T + eps:
        raise InvalidRequestError("sample time outside the plan", field="t",
                                  value=[float(ts.min()), float(ts.max())], allowed=f"[{t0:g}, {T:g}] s")
    ts = np.minimum(np.maximum(ts, t0), T)
    k = np.minimum(np.maximum(np.searchsorted(t_knots, ts), 1), len(t_knots) - 1)
    lo, hi = t_knots.take(k - 1), t_knots.take(k)
    near = np.where(ts - lo < hi - ts, lo, hi)
    snap = np.abs(ts - near) < SNAP_REL * max(1.0, abs(T))
    return np.where(snap, near, ts)


def base_path(robot: Robot, mode: str, t_knots, q, qd, base0, t, substeps: int = SUBSTEPS):
    """Base pose at times ``t`` along the plan's joint interpolant.

    Args:
        robot: the robot.
        mode: ``"free-floating"`` (zero-momentum base motion) or ``"free-flying"`` (base held).
        t_knots: knot times [s]. Shape (N+1,).
        q, qd: joint knots [rad], [rad/s]. Shape (N+1, n).
        base0: base pose at ``t_knots[0]``. Shape (3,) or (7,).
        t: times inside the knot span [s], each a knot or not. Shape (K,).
        substeps: grid steps per knot interval to start from (the grid is refined by ``t``;
            error-controlled to :data:`INTEGRATION_TOL`).

    Returns:
        base poses. Shape (K, 3|7).
    """
    t = np.asarray(t, dtype=float)
    base0 = np.asarray(base0, dtype=float)
    if mode == "free-flying":
        return np.repeat(base0[None], len(t), axis=0)
    bm = zero_momentum_motion(robot, t_knots, q, qd, base0, t_out=t, tol=INTEGRATION_TOL,
                              substeps=substeps)
    return bm.at(t)


def joint_torques(robot: Robot, mode: str, base, q, qd, qdd) -> np.ndarray:
    """Joint torques that produce ``qdd`` [N m]. Shapes (K, .) in, (K, n) out.

    free-floating: ``tau = H* qdd + c*`` (base unactuated, zero momentum); free-flying:
    RNEA with the base at rest (base twist and acceleration zero).
    """
    if mode == "free-floating":
        return reduced_torques(robot, q, qd, qdd)
    tau = np.empty_like(np.asarray(qdd, dtype=float))
    z = np.zeros(robot.nb)
    for k in range(len(tau)):
        v = np.concatenate([z, qd[k]])
        a = np.concatenate([z, qdd[k]])
        tau[k] = pin.rnea(robot.model, robot.data, robot.qfull(base[k], q[k]), v, a)[robot.nb:]
    return tau


def sample_plan(plan: "Plan", t, substeps: int = SUBSTEPS, *, kinematics: bool = True,
                robot: Robot | None = None) -> PlanSamples:
    """Sample a plan at times ``t`` [s] (shape (K,) or a scalar) inside its knot span.

    See the module docstring for the interpolant, the base motion and the torques.
    ``kinematics=False``: the joints and torques only (which need no base motion); ``base``,
    ``ee`` and ``com`` are then NaN.  ``robot``: the plan's robot when the caller has it
    loaded (the dense check: its problem's, whose crba passes at the same samples
    :mod:`ffplan.planner.model.batch` keeps per robot); default :func:`plan_robot`.  The caller
    guarantees it is the plan's robot (its URDF, root and end-effector frame): only the arrays'
    shapes are checked against it.

    Raises:
        PlanFileError: the plan has no trajectory or does not fit its robot (the field is named).
        InvalidRequestError: a time outside the plan's span, or not finite.
        RobotError (subclasses): the plan's robot cannot be loaded.
    """
    robot = plan_robot(plan) if robot is None else robot
    tk, q, qd, base = _knots(plan, robot)
    ts = _times(tk, t)
    qs, qds, qdds = simulate.hermite(tk, q, qd, ts)
    if kinematics:
        bs = base_path(robot, plan.mode, tk, q, qd, base[0], ts, substeps=substeps)
        ee, com = ee_positions(robot, bs, qs), coms(robot, bs, qs)
    else:
        bs = np.full((len(ts), robot.pose_dim), np.nan)
        ee, com = np.full((len(ts), robot.ee_dim), np.nan), np.full((len(ts), 3), np.nan)
    # free-floating torques do not depend on the base pose; free-flying: the base is held
    tb = bs if kinematics else np.repeat(base[:1], len(ts), axis=0)
    tau = joint_torques(robot, plan.mode, tb, qs, qds, qdds)
    return PlanSamples(t=ts, q=qs, qd=qds, qdd=qdds, tau=tau, base=bs, ee=ee, com=com,
                       joint_names=list(plan.joint_names), mode=plan.mode)


def uniform_times(t0: float, t_end: float, rate_hz: float) -> np.ndarray:
    """Times from ``t0`` every ``1 / rate_hz`` [s], the last exactly ``t_end``. Shape (K,).

    A last step shorter than 1e-6 of a period is merged into the one before it.
    """
    span = float(t_end) - float(t0)
    steps = int(np.floor(span * rate_hz * (1 + 1e-12)))
    ts = float(t0) + np.arange(steps + 1) / float(rate_hz)
    if t_end - ts[-1] > 1e-6 / rate_hz:
        ts = np.append(ts, t_end)
    else:
        ts[-1] = t_end
    return ts
