"""The public face, ``ffplan``: what ``from ffplan import ...`` gives, and one plan through it."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import ffplan
from ffplan import FFPlanError, Plan, Problem, load_problem, plan, replay

PROBLEM = "planar3-reach"        # the cheap shipped problem
TOL_EE_M = 1e-3                  # [m] the planner's own goal tolerance (GOAL_TOL_M)
# [s] the first plan of a process pays the PIW analysis inside its budget (28-46 s on the loaded
# 2-core test machine, beyond planar3-reach's own 10 s): these tests are about the face, not speed
BUDGET_S = 300.0


def test_all_names_resolve():
    assert ffplan.__version__ == "0.1.0"
    for name in ffplan.__all__:
        assert getattr(ffplan, name) is not None, name
    assert set(ffplan.__all__) <= set(dir(ffplan))
    with pytest.raises(AttributeError):
        ffplan.no_such_name      # noqa: B018
    from ffplan.planner.errors import PlanFileError, ProblemError
    assert ffplan.PlanFileError is PlanFileError and issubclass(ProblemError, FFPlanError)
    for name in ("InvalidRequestError", "ProblemError", "UnknownProblemError", "RobotError",
                 "UnreachableGoalError", "InfeasibleError", "SolverFailedError", "PlanTimeoutError",
                 "BusyError", "PlanFileError", "ServiceUnavailableError"):
        assert issubclass(getattr(ffplan, name), FFPlanError), name


def test_import_is_cheap():
    """``import ffplan`` (and the errors module) loads none of the numeric stack."""
    code = ("import sys, ffplan, ffplan.planner.errors; "
            "print(sorted(m for m in ('casadi', 'pinocchio', 'ompl', 'zenoh', 'numpy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_list_problems():
    names = dict(ffplan.list_problems())
    assert PROBLEM in names and all(isinstance(d, str) for d in names.values())


def test_plan_save_load_replay(tmp_path):
    problem = load_problem(PROBLEM)
    assert isinstance(problem, Problem)
    p = plan(problem, time_budget_s=BUDGET_S)
    assert isinstance(p, Plan) and p.solved, p.error
    assert p.metrics["ee_error_m"] < TOL_EE_M
    path = p.save(tmp_path / "out" / "plan.json")
    assert sorted(x.name for x in path.parent.iterdir()) == ["plan.json"], "atomic: no temporary file left"
    q = Plan.load(path, validate=True)
    assert q.to_dict() == p.to_dict()
    for k in ("t", "q", "qd", "base", "ee"):
        assert np.array_equal(getattr(q, k), getattr(p, k)), k
    rep = replay(q)
    assert isinstance(rep, ffplan.ReplayReport) and rep.passed, rep.reasons
    assert ffplan.schema_errors(json.loads(path.read_text())) == []
    ffplan.check_plan_json(json.loads(path.read_text()))


def test_plan_by_name_with_overrides():
    p = plan(PROBLEM, {"goal": {"ee_position": [0.3, 0.3]}}, time_budget_s=BUDGET_S)
    assert p.solved and p.goal["ee_position"] == [0.3, 0.3]
    assert np.linalg.norm(p.ee[-1] - [0.3, 0.3]) < TOL_EE_M


def test_planner_session():
    """``Planner()`` is a session with its own caches; ``plan`` uses the default one."""
    session = ffplan.Planner()
    p = session.plan(PROBLEM, time_budget_s=BUDGET_S)
    assert p.solved and session.builds.count == 1
    assert ffplan.Planner.default() is ffplan.Planner.default() is not session


def test_errors_are_typed(tmp_path):
    with pytest.raises(ffplan.UnknownProblemError) as ei:
        load_problem("no-such-problem")
    assert ei.value.code == "UNKNOWN_PROBLEM"
    with pytest.raises(ffplan.PlanFileError) as ei:
        Plan.load(tmp_path / "missing.json")
    assert ei.value.field == "path"
    with pytest.raises(FFPlanError):
        plan(PROBLEM, {"horizon": {"duration": -1.0}})
