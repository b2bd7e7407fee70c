"""The classic baselines of the paper's fuel experiment (Sec. V, Figs. 7-8) as plans.

Two joint paths from the initial configuration ``q0`` to a configuration that puts the end
effector at the inertial point F, both timed with the paper's half-sine velocity profile
(:mod:`ffplan.planner.baselines.time_law`):

* :func:`edm_plan` — the Enhanced Disturbance Map path (:func:`ffplan.planner.baselines.edm_path.edm_path`):
  every joint rate in the null space of the attitude disturbance ``z2``;
* :func:`arbitrary_plan` — the straight joint-space line to an IK solution for F
  (:func:`ffplan.planner.baselines.straight_path.straight_path`).

Both are free-flying plans (base held at its start pose by the jets) whose metrics carry
the fuel of :mod:`ffplan.planner.results.fuel`; the task is a
:class:`~ffplan.planner.baselines.task.BaselineTask` (:func:`~ffplan.planner.baselines.task.task_from_problem`).
"""
from __future__ import annotations

import logging
import time

import numpy as np

from ffplan.planner.baselines.edm_path import edm_path
from ffplan.planner.baselines.geometric_path import GeometricPath
from ffplan.planner.baselines.straight_path import straight_path
from ffplan.planner.baselines.task import BaselineTask
from ffplan.planner.baselines.time_law import DEFAULT_KNOTS, half_sine, knot_fidelity
from ffplan.planner.model import momentum as mo
from ffplan.planner.results import fuel as fu
from ffplan.planner.results.plan import Plan
from ffplan.planner.results.replay import replay, verification_dict

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_KNOTS", "path_plan", "edm_plan", "arbitrary_plan"]


def path_plan(task: BaselineTask, path: GeometricPath, N: int = DEFAULT_KNOTS, compute_time_s: float = 0.0,
              verify: bool = True) -> Plan:
    """A free-flying :class:`Plan` (base held at ``task.base0``) of a geometric path timed by :func:`~ffplan.planner.baselines.time_law.half_sine`.

    metrics: ``ee_error_m``, ``base_attitude_change_rad`` (0: the base is held),
    ``fuel``, ``fuel_linear``, ``fuel_angular``, ``ff_attitude_change_rad``
    (what the same joint motion would do to a free-floating base),
    ``min_sigma_jstar``, ``solve_time_s``, ``max_rate_ratio`` (max |qd| /
    velocity limit).  verification: :func:`ffplan.planner.results.replay.replay`.
    """
    robot = task.robot
    t, q, qd = half_sine(path, task.T, N)
    base = np.repeat(task.base0[None, :], N + 1, axis=0)
    ee = np.array([robot.ee_position(task.base0, qk) for qk in q])
    rep = fu.fuel_report(robot, t, q, qd, task.base0, goal=task.goal)
    fid = knot_fidelity(robot, path, t, q, qd, task.T)
    vl = np.where(robot.velocity_limit > 0, robot.velocity_limit, np.inf)
    metrics = {
        "ee_error_m": rep.ee_error_m, "base_attitude_change_rad": 0.0,
        "fuel": rep.fuel, "fuel_linear": rep.fuel_linear, "fuel_angular": rep.fuel_angular,
        "ff_attitude_change_rad": rep.ff_attitude_change_rad,
        "ff_attitude_max_rad": rep.ff_attitude_max_rad,
        "effort": None,
        "min_sigma_jstar": float(min(mo.sigma_min(robot, qk) for qk in q[:: max(1, N // 50)])),
        "solve_time_s": float(compute_time_s), "ipopt_iterations": None, "ipopt_status": None,
        "max_rate_ratio": float(np.max(np.abs(qd) / vl)),
        "path_length_rad": path.length,
        "fuel_bound_this_end": fu.path_end_bound(robot, task.q0, q[-1], task.T),
    }
    extra = {"planner": path.kind, "time_law": "half-sine", "T_s": task.T, "knots": N,
             "knot_fidelity_ee_m": fid,
             **{k: v for k, v in path.info.items() if k != "q_final"}}
    plan = Plan(problem=task.problem, status="solved",
                robot={"urdf": robot.relpath(), "root": robot.root, "ee_frame": robot.ee_frame},
                mode="free-flying", goal=task.goal_dict, joint_names=list(robot.joint_names),
                t=t, q=q, qd=qd, base=base, ee=ee, metrics=metrics, verification={}, extra=extra)
    if verify:
        plan.verification = verification_dict(replay(plan))
    return plan


def edm_plan(task: BaselineTask, N: int = DEFAULT_KNOTS, **kw) -> Plan:
    """The EDM minimum-disturbance path (:func:`~ffplan.planner.baselines.edm_path.edm_path`) as a free-flying plan."""
    t0 = time.perf_counter()
    path = edm_path(task, **kw)
    return path_plan(task, path, N, compute_time_s=time.perf_counter() - t0)


def arbitrary_plan(task: BaselineTask, N: int = DEFAULT_KNOTS, q_final=None) -> Plan:
    """The straight joint-space path (:func:`~ffplan.planner.baselines.straight_path.straight_path`) as a free-flying plan."""
    t0 = time.perf_counter()
    path = straight_path(task, q_final)
    return path_plan(task, path, N, compute_time_s=time.perf_counter() - t0)
