"""The default arm-body margin's machinery outside the OCP (ffplan.planner.planning.body_clearance,
the seed's body term in ffplan.planner.planning.seed_tracking): the seed's null-space push away
from the spacecraft's body, the start of the body re-solve, and its typed failure.  The seed's
clearances are measured independently here: pinocchio's segments (arm_segments) and coal's
segment-box distance over the seed's interpolated knots."""
from __future__ import annotations

import numpy as np
import pytest
from body_util import coal_box_distance
from reach_goals_util import reachable_goals

from ffplan.planner.errors import InfeasibleError, PlanTimeoutError
from ffplan.planner.model.body import base_box, body_segments
from ffplan.planner.model.geometry import arm_segments
from ffplan.planner.model.simulate import hermite
from ffplan.planner.planning import seed_tracking as ST
from ffplan.planner.planning import body_clearance as BC
from ffplan.planner.planning.body_clearance import body_error
from ffplan.planner.planning.seed import make_seed
from ffplan.planner.problem import validation as V
from ffplan.planner.problem.loading import load_problem

GOALS_SEED = 13           # seeded reachable spatial7-reach goals (tests/reach_goals_util.py, as bench_body)
PUSHED_GOAL = 8           # the one whose seed the body term moves off the body (measured: 0.002 -> 0.016 m)
GOALS_DRAWN = 20
SAMPLES = 10              # seed samples per knot interval
OLD_AT_MOST_M = 0.005     # without the body term that seed passes this close to the body [m] ...
GAIN_AT_LEAST_M = 0.01    # ... and the term adds at least this much clearance [m]


@pytest.fixture
def default_on(monkeypatch):
    """The spatial default arm-body margin on, whatever validation's current default (on in ffplan,
    docs/problems.md)."""
    monkeypatch.setitem(V.DEFAULT_BODY_CLEARANCE_M, "free-flyer", V.BODY_CLEARANCE_M)


def _seed_clearance(problem, seed) -> float:
    """The seed's smallest arm-body distance over its interpolated knots: pinocchio's segments and
    coal's distance [m]."""
    robot = problem.robot_model()
    box, idx = base_box(robot), body_segments(robot)
    t = np.linspace(seed.t[0], seed.t[-1], SAMPLES * (len(seed.t) - 1) + 1)
    Q = hermite(seed.t, seed.q, seed.qd, t)[0]
    return min(coal_box_distance(box, *arm_segments(robot, robot.identity_base(), q, full=True)[j])
               for q in Q for j in idx)


def test_the_seed_pushes_the_links_away_from_the_body(default_on, monkeypatch):
    g = reachable_goals("spatial7-reach", GOALS_DRAWN, GOALS_SEED)[PUSHED_GOAL]
    pr = load_problem("spatial7-reach", {"goal": {"ee_position": g}})
    assert ST.body_kept(pr, pr.robot_model())
    new = _seed_clearance(pr, make_seed(pr))
    monkeypatch.setattr(ST, "BODY_WEIGHT", 0.0)             # the seed as it was: no body term
    old = _seed_clearance(pr, make_seed(pr))
    assert old <= OLD_AT_MOST_M and new >= old + GAIN_AT_LEAST_M, (old, new)


def test_the_body_term_is_for_spatial_robots_with_a_margin(default_on):
    for name, kept in (("spatial7-reach", True), ("spatial6-reach", True), ("planar3-edm", False)):
        pr = load_problem(name, {"limits": {"body_clearance_m": 0.05}})
        assert ST.body_kept(pr, pr.robot_model()) is kept
    off = load_problem("spatial7-reach", {"limits": {"body_clearance_m": False}})
    assert not ST.body_kept(off, off.robot_model())


def test_the_body_cost_is_zero_far_from_the_body_and_grows_towards_it():
    robot = load_problem("spatial7-reach").robot_model()
    q0 = np.array(load_problem("spatial7-reach").start.q, dtype=float)   # 0.1 m from the box
    assert ST.body_cost(robot, q0[None], 0.05)[0] == 0.0
    near = ST.body_cost(robot, q0[None], 0.15)[0]
    assert near > 0.0 and ST.body_cost(robot, q0[None], 0.3)[0] > near


@pytest.mark.parametrize("cls", [PlanTimeoutError, InfeasibleError])
def test_a_failed_body_re_solve_says_the_margin_failed(cls):
    e = body_error(cls("Ipopt stopped", field="ipopt_status", value="x"), 0.0, 0.02)
    assert type(e) is cls and e.code == cls.code and e.field == "limits.body_clearance_m" and e.value == 0.02
    assert "0.02 m" in e.message and "passed through" in e.message and "limits.body_clearance_m = false" in e.hint
    assert "0.005 m from" in body_error(cls("Ipopt stopped"), 0.005, 0.02).message


class _Solved:
    """The parts of an Outcome that clear_start reads: the attempt's start and its unpacking."""

    def __init__(self, start):
        self.start = start
        self.ocp, self.transcription = None, type("T", (), {"unpack": staticmethod(lambda x: x)})()


@pytest.mark.parametrize("start_clearance, kept", [(0.5, True), (0.01, False)])
def test_the_fallback_start_is_the_attempt_start_only_when_it_keeps_the_margin(monkeypatch, start_clearance, kept):
    """clear_start with the start's clearance along its path given (keeps_body_margin replaced),
    margin 0.02 m."""
    monkeypatch.setattr(BC, "keeps_body_margin", lambda ocp, sol, m: min(0.3, start_clearance) >= m)
    out = _Solved(np.array([2.0]))
    assert (BC.clear_start(out, 0.02) is out.start) if kept else BC.clear_start(out, 0.02) is None
    assert BC.clear_start(_Solved(None), 0.02) is None                 # no start to go back to


class _Run:
    """A stand-in Ipopt result: converged or failed with ``status``."""

    def __init__(self, converged: bool, status: str = "converged"):
        self.converged, self.status, self.x, self.error = converged, status, np.array([1.0]), None


class _Req:
    problem = type("P", (), {"limits": type("L", (), {"body_clearance_m": 0.02})()})()


def _fake_resolves(monkeypatch, first: str, second_converges: bool = True) -> list:
    """Replace the re-solves of add_body_clearance: the first ends ``first`` (converged or a failed
    status), the second converges when ``second_converges``; returns the list of their starts."""
    calls = []

    def resolve(req, out, builds, extra, rec, kind, what, piw, x0=None, **constraints):
        calls.append(x0)
        rec["built_now"] = len(calls) == 1                  # the first builds, the second hits the cache
        ok = (first == "converged") if len(calls) == 1 else second_converges
        out.result = _Run(True) if ok else _Run(False, first if len(calls) == 1 else "INFEASIBLE")
        out.ocp = type("O", (), {"structure": type("S", (), {"body": 6})()})()
        return out

    monkeypatch.setattr(BC, "resolve_with", resolve)
    monkeypatch.setattr(BC, "keep_limits", lambda req, out, builds, extra, piw=None: out)
    return calls


def _solved(start, clearance: float, monkeypatch) -> _Solved:
    """An outcome whose converged solution comes ``clearance`` [m] from the body, with a clear
    attempt start ``start``."""
    monkeypatch.setattr(BC, "path_clearances", lambda ocp, sol: np.array([0.3, clearance]))
    monkeypatch.setattr(BC, "clear_start", lambda out, margin: start)
    out = _Solved(start)
    out.result = _Run(True)
    out.ocp = type("O", (), {"structure": type("S", (), {"body": 0, "sigma": False, "torque": True})()})()
    return out


@pytest.mark.parametrize("first, tried_again", [("INFEASIBLE", True), ("TIMEOUT", False), ("RESOURCE_LIMIT", False)])
def test_a_failed_body_re_solve_is_tried_once_more_from_a_clear_start(monkeypatch, first, tried_again):
    """add_body_clearance with the re-solves replaced, a solution 0.005 m from the body (inside the
    0.02 m margin, outside the body): a re-solve from the solution that fails (not by the budget)
    is followed by one from the attempt's start that keeps the margin, recorded in
    ``extra["body_resolve"]`` with the first build's ``built_now``."""
    calls = _fake_resolves(monkeypatch, first)
    start = np.array([2.0])
    out = _solved(start, 0.005, monkeypatch)
    sol = out.result.x
    extra: dict = {}
    BC.add_body_clearance(_Req(), out, None, extra)
    rec = extra["body_resolve"]
    assert [id(x) for x in calls] == [id(x) for x in ([sol, start] if tried_again else [sol])]
    assert rec["from_attempt_start"] is tried_again and rec["built_now"] is True
    assert rec["min_body_clearance_before_m"] == 0.005
    assert rec["starts"] == (["solution", "attempt start"] if tried_again else ["solution"])


@pytest.mark.parametrize("first, want", [("converged", ["attempt start"]),
                                         ("INFEASIBLE", ["attempt start", "solution"]),
                                         ("TIMEOUT", ["attempt start"])])
def test_a_solution_through_the_body_is_re_solved_from_the_clear_start_first(monkeypatch, first, want):
    """A solution that touches or enters the body (clearance 0) starts its body re-solve from the
    attempt's clear start; from the solution only when that fails, not by the budget."""
    calls = _fake_resolves(monkeypatch, first)
    start = np.array([2.0])
    out = _solved(start, 0.0, monkeypatch)
    sol = out.result.x
    extra: dict = {}
    res = BC.add_body_clearance(_Req(), out, None, extra)
    rec = extra["body_resolve"]
    assert rec["starts"] == want and [id(x) for x in calls] == [id({"attempt start": start, "solution": sol}[w])
                                                                for w in want]
    assert rec["built_now"] is True and rec["from_attempt_start"] is (want[-1] == "attempt start")
    assert res.result.converged is (first != "TIMEOUT")


def test_without_a_clear_start_the_body_re_solve_starts_from_the_solution(monkeypatch):
    calls = _fake_resolves(monkeypatch, "INFEASIBLE")
    out = _solved(None, 0.0, monkeypatch)
    sol = out.result.x
    extra: dict = {}
    res = BC.add_body_clearance(_Req(), out, None, extra)
    assert len(calls) == 1 and calls[0] is sol
    assert extra["body_resolve"]["starts"] == ["solution"] and not res.result.converged
