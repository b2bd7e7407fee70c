"""ffplan.planner.planning.request: the "load / validate" step of plan() (typed errors, budget,
seed, deadline)."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

from ffplan.planner.errors import InvalidRequestError, ProblemError
from ffplan.planner.planning.request import budget_of, load_request
from ffplan.planner.planning.seed import Seed
from ffplan.planner.problem.loading import load_problem


def test_budget_is_the_problems_unless_given():
    pr = load_problem("planar3-reach")
    assert budget_of(pr, None) == pr.solver.time_budget_s
    assert budget_of(pr, 3) == 3.0 and isinstance(budget_of(pr, 3), float)
    for bad in (0, -1.0, math.nan, math.inf, True, "1"):
        with pytest.raises(InvalidRequestError) as ei:
            budget_of(pr, bad)
        assert ei.value.field == "time_budget_s" and ei.value.code == "INVALID_REQUEST"


def test_request_carries_problem_seed_and_deadline():
    t0 = time.perf_counter()
    req = load_request("planar3-reach", {"goal": {"ee_position": [0.4, 0.3]}}, time_budget_s=5.0, seed=7)
    assert req.problem.solver.seed == 7 and req.overrides["solver"]["seed"] == 7
    assert req.problem.goal.ee_position.tolist() == [0.4, 0.3]
    assert req.robot is req.problem.robot_model() and req.given_seed is None
    assert t0 <= req.t_start and req.deadline == pytest.approx(req.t_start + 5.0)
    assert 0 < req.remaining() <= 5.0 and req.elapsed() >= 0
    s = Seed(t=np.zeros(2), q=np.zeros((2, 3)), qd=np.zeros((2, 3)), base=np.zeros((2, 3)),
             ee=np.zeros((2, 2)), rng_seed=None, planner_name="given", path_length=0.0, status="ok",
             message="")
    req = load_request("planar3-reach", seed=s, warm_start=False)
    assert req.given_seed is s and req.problem.solver.seed == load_problem("planar3-reach").solver.seed
    assert req.warm_start is False


def test_bad_input_raises_before_anything_runs():
    with pytest.raises(ProblemError) as ei:
        load_request("planar3-reach", {"horizon": {"intervals": 0}})
    assert ei.value.field == "horizon.intervals"
    with pytest.raises(InvalidRequestError):
        load_request("planar3-reach", time_budget_s=-2)


def test_budget_starts_after_the_set_up():
    """``start_budget`` moves the deadline to now + budget and records the set-up time; the
    elapsed time of the call still counts from its start."""
    req = load_request("planar3-reach", time_budget_s=5.0)
    time.sleep(0.05)
    before = req.deadline
    req.start_budget()
    assert req.setup_s >= 0.05 and req.deadline >= before + 0.05
    assert req.remaining() == pytest.approx(5.0, abs=0.05) and req.elapsed() >= 0.05
    setup, deadline = req.setup_s, req.deadline
    req.extend_budget(2.0)                 # set-up done later in the call (a first build)
    assert req.setup_s == pytest.approx(setup + 2.0) and req.deadline == pytest.approx(deadline + 2.0)
