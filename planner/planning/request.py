"""A plan request: the "load / validate" step of the plan pipeline.

:func:`load_request` turns the arguments of ``plan()`` into a validated
:class:`Request`: the problem (overrides merged, an integer ``seed`` written into
``solver.seed``), the robot, the wall-time budget and its deadline.  Invalid input raises
a typed error here, before anything is built or solved.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model.robot import Robot
from ffplan.planner.planning.seed import Seed
from ffplan.planner.problem.loading import deep_merge, load_problem
from ffplan.planner.problem.spec import Problem

__all__ = ["Request", "budget_of", "load_request"]


@dataclass
class Request:
    """One validated ``plan()`` call.

    Attributes:
        spec, overrides: as given (the diagnosis re-plans variants of them).
        problem, robot: the validated problem and its robot.
        warm_start: the caller allows a library warm start.
        seed: None, an int (already in ``problem.solver.seed``) or a
            :class:`~ffplan.planner.planning.seed.Seed` used as the initial guess.
        budget_s: wall-time budget of the solving [s]; t_start, deadline: perf_counter [s].
        setup_s: one-time set-up the call did before its budget started [s]
            (:meth:`start_budget`).
    """

    spec: Any
    overrides: dict | None
    problem: Problem
    robot: Robot
    warm_start: bool
    seed: Any
    budget_s: float
    t_start: float
    deadline: float
    setup_s: float = 0.0

    def start_budget(self) -> None:
        """Start the budget now: the one-time set-up before this call (PIW analysis, NLP build)
        does not count against it, so a first call has the same budget as any other."""
        now = time.perf_counter()
        self.setup_s = now - self.t_start
        self.deadline = now + self.budget_s

    def extend_budget(self, setup_s: float) -> None:
        """Move the deadline by ``setup_s`` [s] of one-time set-up done during the call (e.g.
        the first build of the singularity-margin structure)."""
        self.setup_s += setup_s
        self.deadline += setup_s

    def remaining(self) -> float:
        """Budget left [s] (negative once the deadline has passed)."""
        return self.deadline - time.perf_counter()

    def elapsed(self) -> float:
        """Time since the call started [s]."""
        return time.perf_counter() - self.t_start

    @property
    def given_seed(self) -> Seed | None:
        """The caller's :class:`Seed`, if one was given."""
        return self.seed if isinstance(self.seed, Seed) else None


def budget_of(problem: Problem, time_budget_s) -> float:
    """The wall-time budget [s]: ``time_budget_s`` if given (finite, > 0), else the problem's."""
    if time_budget_s is None:
        return float(problem.solver.time_budget_s)
    if isinstance(time_budget_s, bool) or not isinstance(time_budget_s, (int, float)) \
            or not math.isfinite(time_budget_s) or time_budget_s <= 0:
        raise InvalidRequestError("time budget must be a finite number > 0 s", field="time_budget_s",
                                  value=time_budget_s, allowed="> 0 [s]")
    return float(time_budget_s)


def load_request(spec, overrides=None, *, time_budget_s=None, warm_start=True, seed=None) -> Request:
    """Validate a ``plan()`` call (arguments as :func:`ffplan.planner.planning.session.plan`)."""
    t_start = time.perf_counter()
    if seed is not None and isinstance(seed, int) and not isinstance(seed, bool):
        overrides = deep_merge(overrides or {}, {"solver": {"seed": int(seed)}})
    problem = load_problem(spec, overrides)
    budget = budget_of(problem, time_budget_s)
    return Request(spec=spec, overrides=overrides, problem=problem, robot=problem.robot_model(),
                   warm_start=bool(warm_start), seed=seed, budget_s=budget, t_start=t_start,
                   deadline=t_start + budget)
