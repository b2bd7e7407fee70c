"""The task of the baseline planners: robot, start, end-effector goal F, manoeuvre time.

Everything the baselines compute is in the base frame at its start pose: with the jets
holding the base, W and that frame differ by a constant rigid transform
(:attr:`BaselineTask.goal_local`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ffplan.planner.errors import ProblemError
from ffplan.planner.model.robot import Robot
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.problem.spec import Problem

__all__ = ["PAPER_T", "BaselineTask", "task_from_problem"]

PAPER_T = 2.0                 # the paper's manoeuvre time [s]


@dataclass
class BaselineTask:
    """What the baselines need: robot, start, goal point, duration.

    Attributes:
        robot: the robot.
        q0: initial joint angles [rad]. Shape (n,).
        goal: end-effector goal F in W [m]. Shape (2,) planar or (3,).
        T: manoeuvre time [s].
        base0: base pose held by the jets (W). Shape (3,) or (7,); default identity.
        problem: problem name (for the plan JSON).
        goal_dict: the problem's goal object (plan JSON ``goal``); default ``{"ee_position": goal}``.
        q_final: optional joint angles [rad] at the end of the arbitrary path (else IK from q0).
    """

    robot: Robot
    q0: np.ndarray
    goal: np.ndarray
    T: float = PAPER_T
    base0: np.ndarray | None = None
    problem: str = "custom"
    goal_dict: dict | None = None
    q_final: np.ndarray | None = None

    def __post_init__(self):
        r = self.robot
        self.q0 = np.asarray(self.q0, dtype=float).reshape(-1)
        self.goal = np.asarray(self.goal, dtype=float).reshape(-1)
        self.base0 = r.identity_base() if self.base0 is None else np.asarray(self.base0, dtype=float)
        if self.q0.shape != (r.n,):
            raise ProblemError("initial joint angles have the wrong size", field="start.q",
                               value=self.q0.tolist(), allowed=f"{r.n} numbers [rad]")
        if self.goal.shape != (r.ee_dim,):
            raise ProblemError("end-effector goal has the wrong size", field="goal.ee_position",
                               value=self.goal.tolist(), allowed=f"{r.ee_dim} numbers [m]")
        if self.base0.shape != (r.pose_dim,):
            raise ProblemError("base pose has the wrong size", field="start.base",
                               value=self.base0.tolist(), allowed=f"{r.pose_dim} numbers")
        if not (np.isfinite(self.T) and self.T > 0):
            raise ProblemError("manoeuvre time must be positive", field="T", value=self.T,
                               allowed="> 0 s")
        if self.q_final is not None:
            self.q_final = np.asarray(self.q_final, dtype=float).reshape(-1)
        if self.goal_dict is None:
            self.goal_dict = {"ee_position": self.goal.tolist()}

    # base-frame helpers ---------------------------------------------------
    @property
    def goal_local(self) -> np.ndarray:
        """F in the (held) base frame [m]. Shape (d,)."""
        r = self.robot
        R = r.base_rotation(self.base0)
        d = r.ee_dim
        t0 = np.zeros(3)
        t0[:d if r.planar else 3] = self.base0[:d if r.planar else 3]
        F = np.zeros(3)
        F[:d] = self.goal
        return (R.T @ (F - t0))[:d]


def task_from_problem(problem, overrides: dict | None = None) -> BaselineTask:
    """A :class:`BaselineTask` from a problem.

    Args:
        problem: a :class:`ffplan.planner.problem.spec.Problem`, or anything
            :func:`ffplan.planner.problem.loading.load_problem` accepts (name, path, dict),
            with ``overrides`` deep-merged.

    Uses the robot, ``start.q``, ``start.base``, ``goal.ee_position`` and
    ``horizon.duration``; raises :class:`ProblemError` naming a missing field.
    """
    if not isinstance(problem, Problem):
        problem = load_problem(problem, overrides)
    elif overrides:
        problem = load_problem(problem.to_dict(), overrides)
    robot = problem.robot_model()
    if problem.goal.ee_position is None:
        raise ProblemError("the EDM / straight-line baselines need an end-effector goal",
                           field="goal.ee_position", allowed=f"{robot.ee_dim} numbers [m] in W")
    return BaselineTask(robot=robot, q0=np.array(problem.start.q, dtype=float),
                        goal=np.array(problem.goal.ee_position, dtype=float),
                        T=float(problem.horizon.duration), base0=np.array(problem.start.base, dtype=float),
                        problem=problem.name, goal_dict=problem.to_dict()["goal"])
