"""Generated case sets: random reachable end-effector goals and grids of override values.

* :func:`random_cases` samples goals the robot can reach: random joint angles
  inside the joint limits, forward kinematics, and -- for a free-floating
  robot -- the Virtual-Manipulator relation with the system centre of mass
  (CM) fixed at its start value ``c0`` (docs/physics.md, eqs. 1-5):
  ``p_E = c0 + R_base (p_E(q) - c(q))`` with the base attitude at its start
  value, so the goal is reachable with the base attitude restored (the
  constrained-attitude workspace, a subset of the free-floating reachable
  set).  A free-flying robot holds its base: ``p_E = FK(base0, q)``.
  ``in_piw=True`` keeps only goals inside the Path-Independent Workspace
  (:mod:`ffplan.planner.analysis.piw`).
* :func:`grid_cases` is the cartesian product of values of dotted override
  keys (``goal.ee_position``).
"""
from __future__ import annotations

import itertools
import logging
from pathlib import Path

import numpy as np

from ffplan.planner.analysis.piw import planning_piw
from ffplan.planner.batch.cases import Case, is_problem_path, make_case, merge, nested
from ffplan.planner.errors import InvalidRequestError, ProblemError
from ffplan.planner.problem.loading import load_problem

log = logging.getLogger(__name__)

GOAL_KEY = "goal.ee_position"


def grid_cases(problem, key: str | list[str], values, *, base_overrides: dict | None = None,
               validate: bool = True) -> list[Case]:
    """Cases over a grid of override values.

    Args:
        problem: problem name, path or inline dict.
        key: dotted override key (``"goal.ee_position"``) or a list of keys.
        values: list of values for one key, or (with a list of keys) one list of values per key;
            the cases are their cartesian product, first key slowest.
        base_overrides: merged under every grid point.
        validate: load each case's problem (typed error naming the key and value when invalid).

    Raises:
        InvalidRequestError: keys/values of the wrong shape; ProblemError (and subclasses) from
            :func:`ffplan.planner.problem.loading.load_problem` when ``validate``.
    """
    keys = [key] if isinstance(key, str) else list(key)
    vals = [values] if isinstance(key, str) else list(values)
    if not keys or len(keys) != len(vals):
        raise InvalidRequestError("one list of values per key", field="values", value=len(vals),
                                  allowed=f"{len(keys)} lists")
    for k, v in zip(keys, vals):
        if not isinstance(v, (list, tuple)) or len(v) == 0:
            raise InvalidRequestError(f"values for {k} must be a non-empty JSON list", field="values",
                                      value=v, allowed="[v1, v2, ...]")
    if isinstance(problem, str) and is_problem_path(problem):
        problem = str(Path(problem).resolve())
    cases = []
    for combo in itertools.product(*vals):
        over = dict(base_overrides or {})
        for k, v in zip(keys, combo):
            over = merge(over, nested(k, v))
        if validate:
            try:
                load_problem(problem, over)
            except ProblemError as exc:
                raise type(exc)(f"grid value {list(combo)!r} is invalid: {exc.message}", field=exc.field,
                                value=exc.value, allowed=exc.allowed, hint=exc.hint) from exc
        cases.append(make_case(problem, over, source=f"grid:{len(cases) + 1}"))
    return cases


def _problem_start(prob):
    """``(robot, base0, q0, mode)`` of a loaded :class:`ffplan.planner.problem.spec.Problem`."""
    robot = prob.robot_model()
    return robot, np.asarray(prob.start.base, dtype=float), np.asarray(prob.start.q, dtype=float), prob.mode


def reachable_goal(robot, base0, q0, q, mode: str = "free-floating"):
    """End-effector position in W [m] reached at joint angles ``q`` with the base attitude of ``base0``.

    Free-floating: the CM stays at ``c0 = com(base0, q0)`` (zero momentum) and, by the
    Virtual-Manipulator relation, ``p_E = c0 + R(base0) (p_E(q) - c(q))`` — computed as
    ``FK(base0, q) - com(base0, q) + c0``.  Free-flying: ``FK(base0, q)``.  Shape (2,) or (3,).
    """
    if mode == "free-flying":
        return robot.ee_position(base0, q)
    d = robot.ee_dim
    c0 = robot.com(base0, q0)[:d]
    return robot.ee_position(base0, q) - robot.com(base0, q)[:d] + c0


def _piw_test(robot, base0, q0, joint_limits: bool = True):
    """A function ``point -> bool``: is the W point in the planning PIW about the start CM
    (:func:`ffplan.planner.analysis.piw.planning_piw`, the one the seeds and the OCP use; joint range of
    the problem's ``limits.joint``)."""
    ws = planning_piw(robot, joint_limits)
    c0 = robot.com(base0, q0)
    return lambda p: bool(ws.in_piw(p, com=c0))


def random_cases(problem, n: int, seed: int, in_piw: bool = False, *, margin: float = 0.1,
                 min_distance: float = 0.05, max_tries: int = 200) -> list[Case]:
    """``n`` cases with random reachable end-effector goals (override ``goal.ee_position``).

    Joint angles are drawn uniformly inside the limits shrunk by ``margin`` [rad]
    (``np.random.default_rng(seed)``); the goal is :func:`reachable_goal`.  Goals closer than
    ``min_distance`` [m] to the start end effector are redrawn; with ``in_piw`` so are goals outside
    the PIW.  The sampled joint angles and radius about the CM are kept in ``case.meta``.

    Raises:
        InvalidRequestError: ``n < 1``, or fewer than ``n`` goals found in ``max_tries * n`` draws.
        ProblemError / UnknownProblemError: from loading the problem.
    """
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise InvalidRequestError("number of cases must be a positive integer", field="n", value=n, allowed=">= 1")
    if isinstance(problem, str) and is_problem_path(problem):
        problem = str(Path(problem).resolve())
    prob = load_problem(problem)
    robot, base0, q0, mode = _problem_start(prob)
    rng = np.random.default_rng(seed)
    test = _piw_test(robot, base0, q0, prob.limits.joint) if in_piw else None
    d = robot.ee_dim
    c0 = robot.com(base0, q0)[:d]
    p_start = robot.ee_position(base0, q0)
    cases: list[Case] = []
    tries = 0
    while len(cases) < n:
        tries += 1
        if tries > max_tries * n:
            raise InvalidRequestError(f"found only {len(cases)} of {n} reachable goals in {tries - 1} draws",
                                      field="n", value=n, hint="drop --in-piw or ask for fewer cases")
        q = robot.random_q(rng, margin)
        p = reachable_goal(robot, base0, q0, q, mode)
        if np.linalg.norm(p - p_start) < min_distance:
            continue
        if test is not None and not test(p):
            continue
        goal = [round(float(x), 12) for x in p]
        meta = {"generator": "random", "seed": seed, "index": len(cases), "q_sample": [float(x) for x in q],
                "radius_m": float(np.linalg.norm(p - c0)), "in_piw": bool(in_piw)}
        cases.append(make_case(problem, nested(GOAL_KEY, goal), source=f"random:{len(cases) + 1}", meta=meta))
    log.info("random_cases: %d goals in %d draws (seed %d, in_piw %s)", n, tries, seed, in_piw)
    return cases
