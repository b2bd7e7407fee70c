"""The figures of a plan: end-effector and attitude errors at the goal, effort, fuel,
singularity margin, obstacle clearance, peak joint torque and rate (``plan.metrics``, plan
JSON ``ffplan/plan@1``).

:func:`plan_metrics` gives the solver's figures of a solved NLP (its plan arrays and Gauss
quadrature); :func:`replayed_metrics` replaces the goal errors, attitude change, clearance and
fuel by the independent replay's (:func:`ffplan.planner.results.replay.replay`, base and end
effector re-integrated with pinocchio; :func:`ffplan.planner.results.dense_check.dense_check`
between the knots) and adds the peak torque and rate against the limits: what
:mod:`ffplan.planner.planning.verify` checks.  The solver's values stay in
``extra["solver_metrics"]``.
"""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from ffplan.planner.model.geometry import min_clearance
from ffplan.planner.model.robot import attitude_distance, normalize_base
from ffplan.planner.model.simulate import hermite
from ffplan.planner.planning.attempt import Outcome
from ffplan.planner.planning.trajectory import fuel_claim
from ffplan.planner.problem.spec import Problem
from ffplan.planner.results.dense_check import SAMPLES_PER_INTERVAL

__all__ = ["plan_metrics", "replayed_metrics", "apply_replay", "peak_metrics", "REPLAYED_KEYS",
           "goal_attitude_error", "ee_orientation_error", "clearance"]

# metrics that the replay measures (the solver's values move to extra["solver_metrics"])
REPLAYED_KEYS = ("ee_error_m", "base_attitude_change_rad", "base_attitude_goal_error_rad",
                 "ee_orientation_error_rad", "min_obstacle_clearance_m", "fuel", "fuel_linear",
                 "fuel_angular")


def goal_attitude_error(problem: Problem, robot, base) -> float:
    """Final base attitude's distance from ``goal.base_attitude`` [rad]."""
    gb = base[0].copy()
    if robot.planar:
        gb[2] = float(problem.goal.base_attitude)
    else:
        gb[3:7] = np.asarray(problem.goal.base_attitude, dtype=float)
    return float(attitude_distance(robot, base[-1], gb))


def ee_orientation_error(problem: Problem, robot, base, q) -> float:
    """Final end-effector rotation's angle from ``goal.ee_orientation`` [rad] (pinocchio)."""
    pin.framesForwardKinematics(robot.model, robot.data, robot.qfull(base[-1], q[-1]))
    Rg = pin.Quaternion(np.asarray(problem.goal.ee_orientation, dtype=float)).toRotationMatrix()
    Re = robot.data.oMf[robot.ee_id].rotation
    return float(np.linalg.norm(pin.log3(Rg.T @ Re)))


def clearance(problem: Problem, robot, t, q, qd, base) -> float:
    """Smallest arm-segment obstacle distance at the knots and interval midpoints [m]
    (inf without obstacles)."""
    obs = problem.obstacles
    if not obs:
        return math.inf
    best = min(min_clearance(obs, robot, base[k], q[k]) for k in range(len(t)))
    tm = 0.5 * (t[:-1] + t[1:])
    qm, _, _ = hermite(t, q, qd, tm)
    for k in range(len(tm)):
        b = normalize_base(robot, 0.5 * (base[k] + base[k + 1]))
        best = min(best, min_clearance(obs, robot, b, qm[k]))
    return float(best)


def plan_metrics(problem: Problem, out: Outcome, sol: dict, T: float, arrays) -> dict:
    """``plan.metrics`` of a solved NLP: ``out`` the solves, ``sol`` the unpacked solution,
    ``T`` its duration [s] (:func:`~ffplan.planner.planning.trajectory.final_time`), ``arrays``
    the plan's ``(t, q, qd, base, ee)``."""
    ocp, robot = out.ocp, out.ocp.robot
    t, q, qd, base, ee = arrays
    m = out.solver_metrics()
    m.update(
        ee_error_m=float(np.linalg.norm(ee[-1] - np.asarray(problem.goal.ee_position, dtype=float))),
        base_attitude_change_rad=float(attitude_distance(robot, base[-1], base[0])),
        effort=float(np.sum(sol["u"] ** 2) * (T / ocp.structure.N)),
        duration_s=T,
        objective=float(out.result.f),
        warm_started=out.guess == "warm",
    )
    if not ocp.structure.free_floating:
        m.update(fuel_claim(ocp, out.transcription, sol, T))
    else:
        m["fuel"] = None
    # at the knots: every P-th of the dense check's samples of the plan (the knots themselves,
    # bitwise), whose sigma_mins the margin trigger has computed or the dense check will ask for
    m["min_sigma_jstar"] = float(out.result_sigmas()[::SAMPLES_PER_INTERVAL].min())
    m["min_sigma_kind"] = "J*" if ocp.structure.free_floating else "fixed-base J"
    if problem.goal.base_attitude is not None:
        m["base_attitude_goal_error_rad"] = goal_attitude_error(problem, robot, base)
    if problem.goal.ee_orientation is not None:
        m["ee_orientation_error_rad"] = ee_orientation_error(problem, robot, base, q)
    if problem.obstacles:
        m["min_obstacle_clearance_m"] = clearance(problem, robot, t, q, qd, base)
    if ocp.piw_band is not None:
        m["piw_band_m"] = list(ocp.piw_band)
    return m


def _replayed_fuel(rep) -> dict:
    """The replay's fuel [N s + N m s] and its parts (free-flying; nothing when not replayed)."""
    if not math.isfinite(rep.fuel_replayed):
        return {}
    return {"fuel": float(rep.fuel_replayed), "fuel_linear": float(rep.fuel_linear_replayed),
            "fuel_angular": float(rep.fuel_angular_replayed)}


def peak_metrics(problem: Problem, dense) -> dict:
    """Peak joint torque [N m] and rate [rad/s] over the dense samples, each also as a ratio to
    the problem's limit (the URDF's unless tightened; an ignored effort limit: the URDF's), the
    URDF limits the problem ignores (``limits.ignore``) and the arm-body margin it keeps [m]
    (``limits.body_clearance_m``, None when off)."""
    return {"peak_torque_nm": dense.peak_torque_nm, "peak_torque_ratio": dense.peak_torque_ratio,
            "peak_rate_rad_s": dense.peak_rate_rad_s, "peak_rate_ratio": dense.peak_rate_ratio,
            "limits_ignored": list(problem.limits.ignore),
            "limits_body_clearance_m": problem.limits.body_clearance_m}


def replayed_metrics(problem: Problem, q, rep, dense) -> dict:
    """The plan's figures from the replay ``rep`` (a
    :class:`~ffplan.planner.results.replay.ReplayReport` with its replayed arrays) and the dense
    check ``dense`` (:class:`~ffplan.planner.results.dense_check.DenseReport`); ``q`` the plan's
    joint knots [rad] shape (N+1, n)."""
    robot = problem.robot_model()
    base, ee = np.asarray(rep.base_replayed), np.asarray(rep.ee_replayed)
    goal = np.asarray(problem.goal.ee_position, dtype=float)
    m = {"ee_error_m": float(np.linalg.norm(ee[-1] - goal)),
         "base_attitude_change_rad": float(attitude_distance(robot, base[-1], base[0]))}
    if problem.goal.base_attitude is not None:
        m["base_attitude_goal_error_rad"] = goal_attitude_error(problem, robot, base)
    if problem.goal.ee_orientation is not None:
        m["ee_orientation_error_rad"] = ee_orientation_error(problem, robot, base, np.asarray(q))
    if problem.obstacles:
        m["min_obstacle_clearance_m"] = float(dense.min_clearance_m)
    m.update(_replayed_fuel(rep))
    m.update(peak_metrics(problem, dense))
    return m


def apply_replay(plan, problem: Problem, rep, dense) -> None:
    """Put :func:`replayed_metrics` into ``plan.metrics`` (in place); the solver's values of
    :data:`REPLAYED_KEYS` go to ``plan.extra["solver_metrics"]``."""
    if rep.base_replayed is None:       # nothing replayed (no trajectory)
        return
    new = replayed_metrics(problem, plan.q, rep, dense)
    plan.extra["solver_metrics"] = {k: plan.metrics[k] for k in REPLAYED_KEYS if k in plan.metrics}
    plan.metrics.update(new)
