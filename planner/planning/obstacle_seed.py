"""The link-clearance seed: a joint-space path that keeps every whole link clear of the
obstacles and of the spacecraft's own body.

The workspace seed (:mod:`ffplan.planner.planning.ompl_seed`) plans the end effector's path
and keeps the links away with null-space motion; an obstacle on a link's sweep (a disc the
elbow has to pass) can need the arm to change its homotopy class, which one degree of
redundancy cannot find, and it ignores the spacecraft's body, which a goal beside the body
can ask the arm to go around.  This seed plans in joint space instead:

1. goal configurations: inverse kinematics (:func:`ffplan.planner.planning.seed.ik_goal`)
   from seeded random starts, the distinct solutions whose links clear the obstacles,
   nearest to the start first (:func:`goal_configurations`);
2. an OMPL ``RRTConnect`` path from ``q0`` to each of the first :data:`PATHS` of them (the
   first whose replay keeps the links clear wins, else the clearest) through states within the limits,
   above the singularity margin, with every link segment at least
   :data:`SEED_CLEARANCE_M` from every obstacle and, when the problem keeps an arm-body margin
   (``limits.body_clearance_m``), the arm :data:`BODY_SEED_FACTOR` x the margin from the body
   (:func:`ffplan.planner.model.body.body_clearance`; less when the start is closer).  The base pose of a state is the one that
   keeps the CM at ``c0`` with the start attitude: the attitude drifts along the path
   (free-floating), which the clearance above the OCP's margin absorbs;
3. minimum-jerk timing over the horizon and the shared replay and checks
   (:func:`~ffplan.planner.planning.seed_trajectory.check_samples`);
4. the base turns along the path, so the goal configuration is solved again at the replayed
   final attitude and the path planned again (:data:`REFINE` times at most).

Its end effector ends near, not on, the goal; the OCP closes the gap.
"""
from __future__ import annotations

import dataclasses
import logging
import math
import time

import numpy as np

from ffplan.planner.model import momentum as mo
from ffplan.planner.model.body import body_clearance
from ffplan.planner.model.geometry import min_clearance
from ffplan.planner.planning.ompl_planner import rrt_connect, set_ompl_seed
from ffplan.planner.planning.seed import ik_goal
from ffplan.planner.planning.seed_trajectory import (
    Seed,
    SeedError,
    check_samples,
    rate_ratio,
    seed_margin,
    timed_joint_path,
)
from ffplan.planner.problem.spec import Problem

__all__ = ["SEED_CLEARANCE_M", "BODY_SEED_FACTOR", "GOAL_TRIES", "body_seed_clearance", "DISTINCT_RAD", "PLAN_TIME_S", "PATHS", "REFINE",
           "REFINE_TOL_M", "CHECK_RESOLUTION", "state_base",
           "goal_configurations", "obstacle_seed"]

log = logging.getLogger(__name__)

SEED_CLEARANCE_M = 0.06   # link-obstacle clearance of the seed's states [m] (2x the OCP margin)
BODY_SEED_FACTOR = 1.5    # the seed's states keep this x limits.body_clearance_m from the body [-]
GOAL_TRIES = 16           # random IK starts for goal configurations (8 found none clear of the
                          # body for some goals beside it, tests/test_obstacle_seed.py)
DISTINCT_RAD = 0.3        # goal configurations closer than this (max-norm) [rad] are the same
PLAN_TIME_S = 1.0         # OMPL time per goal configuration [s]
CHECK_RESOLUTION = 0.01   # OMPL motion-check resolution, a fraction of the joint box's extent
PATHS = 2                 # joint paths tried; the first whose replay is clear wins, else the clearest
REFINE = 2                # re-solves of a goal configuration at the replayed final attitude
REFINE_TOL_M = 0.02       # a seed's end effector this close to the goal needs no re-solve [m]


def state_base(problem: Problem, robot, q) -> np.ndarray:
    """The base pose that keeps the CM at the start's with the start attitude. Shape (3|7,)."""
    base = np.array(problem.start.base, dtype=float)
    k = 2 if robot.planar else 3
    origin = base.copy()
    origin[:k] = 0.0
    base[:k] = problem.start_com()[:k] - robot.com(origin, q)[:k]
    return base


def body_seed_clearance(problem: Problem, robot) -> float | None:
    """The arm-body clearance [m] of the seed's states: :data:`BODY_SEED_FACTOR` x
    ``limits.body_clearance_m``, or the start's own clearance when that is less (None: the
    problem keeps no margin)."""
    m = problem.limits.body_clearance_m
    if m is None:
        return None
    return min(BODY_SEED_FACTOR * m, body_clearance(robot, np.array(problem.start.q, dtype=float)))


def _valid(problem: Problem, robot, clearance_m: float):
    """The RRT's state test: within the limits, every link ``clearance_m`` from every obstacle
    (at :func:`state_base`), the arm :func:`body_seed_clearance` from the body, ``sigma_min >=``
    the seed margin."""
    lo, hi = problem.limits.lower, problem.limits.upper
    margin = seed_margin(problem)
    ff = problem.free_floating
    body = body_seed_clearance(problem, robot)

    def valid(q) -> bool:
        if np.any(q < lo) or np.any(q > hi):
            return False
        if body is not None and body_clearance(robot, q) < body:
            return False
        if problem.obstacles:
            base = state_base(problem, robot, q) if ff else np.array(problem.start.base, dtype=float)
            if min_clearance(problem.obstacles, robot, base, q) < clearance_m:
                return False
        return mo.sigma_min(robot, q, free_floating=ff) >= margin

    return valid


def goal_configurations(problem: Problem, valid, rng: np.random.Generator) -> list[np.ndarray]:
    """Distinct valid IK solutions of the goal, nearest to the start first."""
    robot = problem.robot_model()
    q0 = np.array(problem.start.q, dtype=float)
    lo, hi = np.maximum(robot.lower, -np.pi), np.minimum(robot.upper, np.pi)
    out = []
    for r in range(GOAL_TRIES):
        try:
            q, _ = ik_goal(problem, q_init=q0 if r == 0 else rng.uniform(lo, hi), rng=rng, restarts=0)
        except SeedError:
            continue
        if valid(q) and all(np.max(np.abs(q - o)) > DISTINCT_RAD for o in out):
            out.append(q)
    return sorted(out, key=lambda q: float(np.linalg.norm(q - q0)))


def _path_to(problem: Problem, robot, valid, q0, qg, time_limit_s: float, deadline: float):
    """``(seed, check, waypoints)`` of a joint path to goal configuration ``qg``, or None.

    The base turns along the path (free-floating), so the end effector ends off the goal:
    up to :data:`REFINE` times the goal configuration is solved again at the replayed final
    attitude (inverse kinematics from the last one) and the path planned again."""
    found = None
    for _ in range(REFINE + 1):
        if time.perf_counter() >= deadline:
            return found
        path = rrt_connect(robot.n, problem.limits.lower, problem.limits.upper, valid, q0, qg,
                           time_limit_s, resolution=CHECK_RESOLUTION)
        if path is None:
            return found
        seed, rep = timed_joint_path(problem, robot, path)
        check = check_samples(problem, robot, rep, None, seed_margin(problem))
        found = (seed, check, len(path))
        if not problem.free_floating or seed.ee_error(problem.goal.ee_position) < REFINE_TOL_M:
            return found
        att = float(seed.base[-1][2]) if robot.planar else seed.base[-1][3:7].tolist()
        at_end = dataclasses.replace(problem, goal=dataclasses.replace(problem.goal, base_attitude=att))
        try:
            qn, _ = ik_goal(at_end, q_init=qg, restarts=0)
        except SeedError:
            return found
        if not valid(qn):
            return found
        qg = qn
    return found


def obstacle_seed(problem: Problem, *, clearance_m: float = SEED_CLEARANCE_M,
                  time_limit_s: float = PLAN_TIME_S, deadline: float = math.inf) -> Seed:
    """A joint-space seed around the obstacles and the body (module docstring).  ``time_limit_s``: OMPL's
    time per path; ``deadline``: ``time.perf_counter()`` [s] after which no further path or
    re-solve is started (the request's budget).

    Raises:
        SeedError: no valid goal configuration, or no path to any within ``time_limit_s`` each
            (or before the deadline).
    """
    t0 = time.perf_counter()
    robot = problem.robot_model()
    rng = np.random.default_rng(problem.solver.seed)
    set_ompl_seed(int(problem.solver.seed))
    valid = _valid(problem, robot, clearance_m)
    q0 = np.array(problem.start.q, dtype=float)
    if not valid(q0):
        raise SeedError("the start configuration is not valid for the seed (outside the limits, "
                        "below the singularity margin or not clear of the obstacles by the seed's "
                        "clearance)", field="start.q", value=q0.tolist(),
                        allowed=f"links >= {clearance_m} m from every obstacle, sigma_min >= "
                                f"{seed_margin(problem):g}")
    goals = goal_configurations(problem, valid, rng)
    best = None
    for k, qg in enumerate(goals[:PATHS]):
        found = _path_to(problem, robot, valid, q0, qg, time_limit_s, deadline)
        if found is None:
            continue
        seed, check, npath = found
        if best is None or check.checks["min_clearance_m"] > best[1].checks["min_clearance_m"]:
            best = (seed, check, k, npath)
        if check.ok:
            break
        log.info("link-clearance seed path %d failed its check (%s)", k + 1, check.reason)
    if best is None:
        raise SeedError(f"no joint path clear of the obstacles and the body to {len(goals)} goal "
                        "configurations", field="goal.ee_position",
                        value=list(map(float, problem.goal.ee_position)),
                        allowed="a goal reachable with the links clear of the obstacles and the body")
    seed, check, k, npath = best
    check.checks["max_rate_ratio"] = rate_ratio(problem, seed.qd)
    seed.record(check)
    seed.planner_name = "RRTConnect (joint space, link clearance)"
    body = body_seed_clearance(problem, robot)
    seed.rng_seed = int(problem.solver.seed)
    seed.message = (f"joint-space RRTConnect path of {npath} waypoints to goal configuration "
                    f"{k + 1} of {len(goals)}, links >= {clearance_m} m from the obstacles at the start "
                    f"attitude" + ("" if body is None else f", the arm >= {body:.3g} m from the body")
                    + f"; final ee error {seed.ee_error(problem.goal.ee_position):.3e} m"
                    + ("" if check.ok else f"; check failed at {check.reason}"))
    seed.plan_time_s = time.perf_counter() - t0
    return seed
