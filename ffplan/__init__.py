"""ffplan: optimal-control motion planning for free-floating and free-flying space robots.

The physics follows Dubowsky & Papadopoulos (1993), "The Kinematics, Dynamics,
and Control of Free-Flying and Free-Floating Space Robotic Systems".

The public face::

    from ffplan import Plan, Planner, load_problem, plan, replay

    p = plan("planar3-reach")                 # a shipped problem name, a .toml path or a Problem
    print(p.status, p.metrics["ee_error_m"])  # "solved" only when the pinocchio replay agreed
    p.save("plan.json")                       # the plan JSON, ffplan/plan@1 (docs/plan-format.md)
    q = Plan.load("plan.json", validate=True) # read back, checked against the JSON Schema
    report = replay(q)                        # re-integrate it independently: a ReplayReport

    problem = load_problem("planar3-reach", {"goal": {"ee_position": [0.3, 0.3]}})
    p2 = plan(problem)

    session = Planner()                       # its own caches (built NLPs, warm starts, PIW)
    p3 = session.plan("planar3-reach")        # plan() uses Planner.default()

Errors are typed: every error ffplan raises on purpose is an :class:`FFPlanError`
with a machine-readable ``code`` (the service's error codes), the ``field``, the
``value`` and what is ``allowed``.

The names are imported on first use (PEP 562 ``__getattr__``): ``import ffplan`` and
``import ffplan.planner.errors`` stay cheap, and ``from ffplan import plan`` imports the
planner.

The implementation lives in :mod:`ffplan.planner` (the planning core),
:mod:`ffplan.service` (the Zenoh front end) and :mod:`ffplan.problems` (the
shipped problems and robots, as data).
"""
__version__ = "0.1.0"

import importlib
from typing import TYPE_CHECKING

# public name -> the module that defines it
_HOMES = {
    # planning
    "plan": "ffplan.planner.planning.session",
    "Planner": "ffplan.planner.planning.session",
    "load_problem": "ffplan.planner.problem.loading",
    "list_problems": "ffplan.planner.problem.loading",
    "Problem": "ffplan.planner.problem.spec",
    # the result and its file format
    "Plan": "ffplan.planner.results.plan",
    "replay": "ffplan.planner.results.replay",
    "ReplayReport": "ffplan.planner.results.replay",
    "check_plan_json": "ffplan.planner.results.schema",
    "schema_errors": "ffplan.planner.results.schema",
    # errors
    **{name: "ffplan.planner.errors" for name in (
        "FFPlanError", "InvalidRequestError", "ProblemError", "UnknownProblemError", "RobotError",
        "UnreachableGoalError", "InfeasibleError", "SolverFailedError", "PlanTimeoutError", "BusyError",
        "PlanFileError", "ServiceUnavailableError", "PlanVerificationError", "AddressInUseError",
        "ResourceLimitError")},
}

__all__ = ["__version__", *_HOMES]

if TYPE_CHECKING:     # what static tools see; at run time __getattr__ imports on demand
    from ffplan.planner.errors import (
        AddressInUseError,
        BusyError,
        FFPlanError,
        InfeasibleError,
        InvalidRequestError,
        PlanFileError,
        PlanTimeoutError,
        PlanVerificationError,
        ProblemError,
        ResourceLimitError,
        RobotError,
        ServiceUnavailableError,
        SolverFailedError,
        UnknownProblemError,
        UnreachableGoalError,
    )
    from ffplan.planner.planning.session import Planner, plan
    from ffplan.planner.problem.loading import list_problems, load_problem
    from ffplan.planner.problem.spec import Problem
    from ffplan.planner.results.plan import Plan
    from ffplan.planner.results.replay import ReplayReport, replay
    from ffplan.planner.results.schema import check_plan_json, schema_errors


def __getattr__(name: str):
    """Import a public name from its module on first use (then it is a plain module global)."""
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'ffplan' has no attribute {name!r}")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
