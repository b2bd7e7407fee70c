"""ffplan.planner.pool.worker: the solve call of a worker, target resolution, the thread environment.

In this process (no pool): the worker's process loop is exercised through the pool in test_pool.py.
"""
from __future__ import annotations

import os

import pytest

import svc_fake_solver
from ffplan.planner import errors
from ffplan.planner.pool import worker as W


def test_resolve_target():
    assert W.resolve_target("svc_fake_solver:fake_plan") is svc_fake_solver.fake_plan
    for bad in ("ffplan.planner.planning.session", "planner.nope:plan", ":plan", "svc_fake_solver:", 5,
                "svc_fake_solver:no_such_function"):
        with pytest.raises(errors.InvalidRequestError) as ei:
            W.resolve_target(bad, field="solver")
        assert ei.value.field == "solver"


def test_solve_wraps_plans_typed_errors_and_crashes():
    fn = svc_fake_solver.fake_plan
    plan, err = W.solve(fn, {"problem": "p", "overrides": None, "time_budget_s": 3.0, "seed": 4,
                             "warm_start": False})
    assert err is None and plan["schema"] == "ffplan/plan@1"
    assert plan["extra"]["time_budget_s"] == 3.0 and plan["extra"]["seed"] == 4 and plan["extra"]["warm_start"] is False
    assert W.outcome_code(plan, err) is None
    plan, err = W.solve(fn, {"problem": "p", "overrides": {"fake": {"raise": "INFEASIBLE"}}})
    assert plan is None and err["code"] == "INFEASIBLE" and W.outcome_code(plan, err) == "INFEASIBLE"
    plan, err = W.solve(fn, {"problem": "p", "overrides": {"fake": {"boom": True}}})
    assert err["code"] == "INTERNAL" and "ZeroDivisionError" in err["message"] and "Traceback" in err["traceback"]
    plan, err = W.solve(lambda *a, **k: 42, {"problem": "p"})
    assert err["code"] == "INTERNAL" and "not a Plan" in err["message"]
    failed = {"status": "failed", "error": {"code": "TIMEOUT"}}
    assert W.outcome_code(failed, None) == "TIMEOUT"


def test_out_of_memory_is_resource_limit_not_internal():
    """A MemoryError, and CasADi's std::bad_alloc (a RuntimeError), are RESOURCE_LIMIT."""
    def oom(*a, **k):
        raise MemoryError

    def bad_alloc(*a, **k):
        raise RuntimeError("Error calling SXFunction::init for 'hess_interval':\nstd::bad_alloc")

    def other(*a, **k):
        raise RuntimeError("something else")
    for fn, code in ((oom, "RESOURCE_LIMIT"), (bad_alloc, "RESOURCE_LIMIT"), (other, "INTERNAL")):
        plan, err = W.solve(fn, {"problem": "p"})
        assert plan is None and err["code"] == code, err


def test_single_threaded_env_sets_defaults_and_restores(monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    monkeypatch.setenv("MKL_NUM_THREADS", "3")
    with W.single_threaded_env():
        assert os.environ["OMP_NUM_THREADS"] == os.environ["OPENBLAS_NUM_THREADS"] == "1"
        assert os.environ["MKL_NUM_THREADS"] == "3"          # a user's choice is kept
    assert "OMP_NUM_THREADS" not in os.environ and "OPENBLAS_NUM_THREADS" not in os.environ
    assert os.environ["MKL_NUM_THREADS"] == "3"

