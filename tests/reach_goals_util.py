"""Seeded reachable goals for the duration-range tests and benchmark.

A goal is the end point of a zero-momentum motion from the problem's start to joint angles
drawn uniformly inside the URDF joint limits, with the base back at its start attitude: the
Virtual-Manipulator end point ``c0 + R(att0) (p_E(q) - c(q))``
(:func:`ffplan.planner.batch.generate.reachable_goal`).  So every goal is reachable inside the
joint limits by a motion that restores the base attitude (the arm's redundancy / the
nonholonomic freedom make such a joint path exist); goals closer than ``min_distance`` [m] to
the start end effector are redrawn, and with ``body_margin`` [m] so are joint targets whose arm
comes closer than that to the spacecraft's body box (:func:`ffplan.planner.model.body.body_clearance`):
a plan that keeps the arm-body margin can end there.
"""
from __future__ import annotations

import numpy as np

from ffplan.planner.batch.generate import reachable_goal
from ffplan.planner.model.body import body_clearance
from ffplan.planner.problem.loading import load_problem

MIN_DISTANCE_M = 0.05      # goals closer than this to the start end effector are redrawn [m]
MAX_DRAWS_PER_GOAL = 100   # joint targets drawn per goal asked for, at most


def reachable_goals(problem: str, n: int, seed: int, min_distance: float = MIN_DISTANCE_M,
                    body_margin: float | None = None) -> list:
    """``n`` goals (lists of floats, shape (2|3,)) of ``problem`` from ``default_rng(seed)``
    (``body_margin``: see the module docstring; None draws the same goals as before it)."""
    pr = load_problem(problem)
    robot = pr.robot_model()
    base0, q0 = np.asarray(pr.start.base, dtype=float), np.asarray(pr.start.q, dtype=float)
    p0 = robot.ee_position(base0, q0)
    rng = np.random.default_rng(seed)
    goals = []
    for _ in range(MAX_DRAWS_PER_GOAL * n):
        if len(goals) == n:
            break
        q = rng.uniform(robot.lower, robot.upper)
        g = reachable_goal(robot, base0, q0, q, pr.mode)
        if body_margin is not None and body_clearance(robot, q) < body_margin:
            continue
        if np.linalg.norm(g - p0) >= min_distance:
            goals.append([float(x) for x in g])
    if len(goals) < n:
        raise ValueError(f"reachable_goals({problem!r}): {len(goals)} of {n} goals in "
                         f"{MAX_DRAWS_PER_GOAL * n} draws (min_distance {min_distance}, body_margin {body_margin})")
    return goals
