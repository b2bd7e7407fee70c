"""Seeded obstacle placements on the arm's sweep, for the obstacle tests and benchmark.

The robot, start and goal are planar3-obstacle's.  A reference plan solves the same reach
without the obstacle; a placement puts one disc on a link of the arm at the reference's
mid-motion (a uniformly drawn link, a point 25..75 % along it, a lateral offset within half
the radius, a radius drawn from :data:`RADIUS_RANGE_M`), so the reference itself crosses it.
A placement is kept only when the start pose's links and the goal point are at least
:data:`START_GOAL_CLEAR_M` from the disc (rejection sampling, seeded).
"""
from __future__ import annotations

import functools

import numpy as np

from ffplan.planner.model.geometry import arm_segments, min_clearance
from ffplan.planner.planning.obstacle_seed import obstacle_seed
from ffplan.planner.planning.session import plan
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.problem.spec import Obstacle

PROBLEM = "planar3-obstacle"
RADIUS_RANGE_M = (0.05, 0.12)     # disc radii [m]
CAPSULE_RADIUS_RANGE_M = (0.03, 0.06)     # capsule radii [m]
CAPSULE_HALF_AXIS_RANGE_M = (0.04, 0.12)  # capsule half-axis lengths [m] (axis direction uniform)
START_GOAL_CLEAR_M = 0.06         # start links and goal point this far from the disc [m]
ALONG_RANGE = (0.25, 0.75)        # where along the link the disc centre's foot lies [-]
TIME_BUDGET_S = 180.0             # wall-time budget of one placement [s]: generous, the suite shares 2 cores


@functools.lru_cache(maxsize=1)
def reference_plan():
    """The reach of :data:`PROBLEM` without its obstacle (solved once per process)."""
    ref = plan(PROBLEM, {"obstacles": [], "solver": {"time_budget_s": TIME_BUDGET_S}})
    if not ref.solved:
        raise AssertionError(f"the reference plan failed: {ref.error}")
    return ref


def placements(ref, count: int, seed: int, kind: str = "sphere") -> list[dict]:
    """``count`` obstacles on the reference plan's links at mid-motion, start and goal clear
    (seeded): discs ``{"type": "sphere", "center", "radius"}`` or, with ``kind = "capsule"``,
    stadiums ``{"type": "capsule", "center", "half_axis", "radius"}`` whose axis has a uniform
    direction (the same centre rule, lateral offset within half the radius)."""
    pr = load_problem(PROBLEM)
    robot = pr.robot_model()
    k = len(ref.t) // 2
    segs = arm_segments(robot, np.asarray(ref.base[k]), np.asarray(ref.q[k]))
    goal = np.asarray(pr.goal.ee_position, dtype=float)
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        a, b = segs[rng.integers(len(segs))]
        r = float(rng.uniform(*(RADIUS_RANGE_M if kind == "sphere" else CAPSULE_RADIUS_RANGE_M)))
        d = (b - a) / np.linalg.norm(b - a)
        nrm = np.array([-d[1], d[0]])
        c = a + rng.uniform(*ALONG_RANGE) * (b - a) + rng.uniform(-0.5, 0.5) * r * nrm
        if kind == "capsule":
            th = rng.uniform(0, np.pi)
            ha = rng.uniform(*CAPSULE_HALF_AXIS_RANGE_M) * np.array([np.cos(th), np.sin(th)])
            o = Obstacle(type="capsule", center=c, radius=r, half_axis=ha)
        else:
            o = Obstacle(type="sphere", center=c, radius=r)
        if (min_clearance([o], robot, pr.start.base, pr.start.q) >= START_GOAL_CLEAR_M
                and o.distance(goal) >= START_GOAL_CLEAR_M):
            out.append(o.to_dict())
    return out


def solve_placement(ob: dict, link_seed: bool = True, diagnose: bool = True):
    """``(problem, plan)`` of :data:`PROBLEM` with its obstacle replaced by ``ob``; ``link_seed``:
    start from :func:`ffplan.planner.planning.obstacle_seed.obstacle_seed` (else the default
    seeds: the workspace OMPL seed, then the straight line)."""
    over = {"obstacles": [ob], "solver": {"time_budget_s": TIME_BUDGET_S}}
    problem = load_problem(PROBLEM, over)
    seed = obstacle_seed(problem) if link_seed else None
    return problem, plan(PROBLEM, over, seed=seed)
