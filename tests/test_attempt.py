"""ffplan.planner.planning.attempt: why no solve started, sigma_min at the knots and along the
joint path, and the lazy singularity margin (only a converged solution below the margin
somewhere along its path is re-solved, from the seed when the seed keeps the margin)."""
from __future__ import annotations

import time

import numpy as np
import pytest
from sigma_util import CROSSINGS, crossing_path

from ffplan.planner.errors import PlanTimeoutError, SolverFailedError
from ffplan.planner.model import momentum as mo
from ffplan.planner.ocp.solve import SolveResult
from ffplan.planner.ocp.structure import build_ocp
from ffplan.planner.planning.attempt import (
    CROSSING_FRACTION,
    MAX_EPS_FACTOR,
    SIGMA_SLACK,
    raised_eps,
    Outcome,
    add_sigma_margin,
    needs_margin,
    no_start_error,
    path_joints,
    path_sigmas,
    plan_joints,
    plan_sigmas,
    sigma_knots,
    sigma_start,
)
from ffplan.planner.planning.builds import BuildCache
from ffplan.planner.planning.pipeline import solved_plan
from ffplan.planner.planning.request import load_request
from ffplan.planner.planning.trajectory import final_time, trajectory
from ffplan.planner.results.dense_check import DENSE_SIGMA_REL_TOL, SAMPLES_PER_INTERVAL, dense_times
from ffplan.planner.results.sampling import sample_plan


def test_no_start_is_a_timeout_only_when_the_budget_is_gone():
    req = load_request("planar3-reach", time_budget_s=60.0)
    e = no_start_error(req, {"seed_errors": ["OMPL found nothing", "no IK"]})
    assert isinstance(e, SolverFailedError) and e.field == "solver.initial_guess"
    assert "OMPL found nothing; no IK" in str(e)
    req = load_request("planar3-reach", time_budget_s=1e-6)
    time.sleep(1e-3)
    e = no_start_error(req, {})
    assert isinstance(e, PlanTimeoutError) and e.code == "TIMEOUT" and e.field == "time_budget_s"


def test_sigma_knots_of_both_modes():
    for name in ("planar3-reach", "planar3-edm"):
        req = load_request(name)
        ocp = build_ocp(req.problem, sigma=False)
        q = np.array([req.problem.start.q, np.zeros(3) + 0.3])
        s = sigma_knots(ocp, q)
        ff = req.problem.mode == "free-floating"
        assert s.shape == (2,)
        assert np.allclose(s, [mo.sigma_min(req.robot, qk, free_floating=ff) for qk in q])


def test_margin_is_added_only_to_a_converged_solution_below_it():
    req = load_request("planar3-reach")
    ocp = build_ocp(req.problem, sigma=False)
    builds = BuildCache()
    failed = SolveResult(np.zeros(3), np.zeros(3), np.zeros(1), np.nan, np.zeros(1),
                         "Infeasible_Problem_Detected", "INFEASIBLE", 3, 0.1)
    out = Outcome(ocp=ocp, transcription=None, result=failed)
    extra: dict = {"attempts": []}
    assert add_sigma_margin(req, out, builds, extra) is out
    assert out.result is failed and "sigma_resolve" not in extra and builds.count == 0
    off = load_request("planar3-reach", {"solver": {"sigma_margin": 0.0}})
    ok = SolveResult(np.zeros(3), np.zeros(3), np.zeros(1), 0.0, np.zeros(1), "Solve_Succeeded",
                     "converged", 3, 0.1)
    out = Outcome(ocp=ocp, transcription=None, result=ok)
    assert add_sigma_margin(off, out, builds, extra).result is ok and builds.count == 0


def test_margin_re_solve_starts_from_the_attempt_start_when_that_keeps_the_margin():
    """The margin re-solve starts from the attempt's own start point (the seed) when that keeps
    the margin at every knot, else from the solution (``sigma_start``)."""
    req = load_request("planar3-reach")
    margin = req.problem.solver.sigma_margin
    ocp = build_ocp(req.problem, sigma=False)
    tr = BuildCache().get(ocp)[0].transcription
    N, q0 = ocp.structure.N, np.asarray(req.problem.start.q, dtype=float)
    clear = tr.pack({"q": np.tile(q0, (N + 1, 1))})
    near = tr.pack({"q": np.vstack([np.tile(q0, (N, 1)), np.zeros((1, 3))])})   # arm straight
    assert sigma_knots(ocp, tr.unpack(clear)["q"]).min() >= margin
    assert sigma_knots(ocp, tr.unpack(near)["q"]).min() < margin
    ok = SolveResult(near, np.zeros(tr.nx), np.zeros(tr.ng), 0.0, np.zeros(tr.ng),
                     "Solve_Succeeded", "converged", 3, 0.1)
    out = Outcome(ocp=ocp, transcription=tr, result=ok, start=clear)
    x0, how = sigma_start(out, margin)
    assert how == "attempt start" and x0 is clear
    out.start = near.copy()                     # a start below the margin: the solution
    x0, how = sigma_start(out, margin)
    assert how == "solution" and x0 is near
    out.start = None
    assert sigma_start(out, margin)[1] == "solution"


class _Asked(Exception):
    """Raised by :class:`_StopAtBuild` when the re-solve asks for its structure."""


class _StopAtBuild:
    """A build cache that records the OCP a re-solve asks for and stops the re-solve there."""

    def __init__(self):
        self.asked = None

    def get(self, ocp):
        self.asked = ocp
        raise _Asked


def test_margin_is_added_when_the_path_dips_below_it_between_the_knots():
    """A converged solution whose every knot keeps the margin but whose joint path straightens
    the arm between two knots is re-solved with the margin rows: path_sigmas is pinocchio's
    sigma_min(J*) along the interval's own double integrator at the dense check's times."""
    req = load_request("planar3-reach")
    margin, robot = req.problem.solver.sigma_margin, req.robot
    ocp = build_ocp(req.problem, sigma=False)
    tr = BuildCache().get(ocp)[0].transcription
    N, T = ocp.structure.N, req.problem.horizon.duration
    h = T / N
    _, q, qd, u = crossing_path(*CROSSINGS["planar3-reach"], N, N // 2, h)
    x = tr.pack({"q": q, "qd": qd, "u": u, "T": T})
    sol = tr.unpack(x)
    assert sigma_knots(ocp, sol["q"]).min() >= margin               # a knot check keeps it
    taus = np.arange(SAMPLES_PER_INTERVAL) / SAMPLES_PER_INTERVAL * h
    pts = [q[i] + qd[i] * tau + 0.5 * u[i] * tau ** 2 for i in range(N) for tau in taus] + [q[-1]]
    ref = np.array([mo.sigma_min(robot, qq, free_floating=True) for qq in pts])
    got = path_sigmas(ocp, sol)
    assert got == pytest.approx(ref, rel=1e-9, abs=1e-12)
    assert got.min() < 0.5 * margin
    ok = SolveResult(x, np.zeros(tr.nx), np.zeros(tr.ng), 0.0, np.zeros(tr.ng), "Solve_Succeeded",
                     "converged", 3, 0.1)
    out, extra, builds = Outcome(ocp=ocp, transcription=tr, result=ok), {"attempts": []}, _StopAtBuild()
    with pytest.raises(_Asked):
        add_sigma_margin(req, out, builds, extra)
    assert builds.asked.structure.sigma                            # the structure with the rows
    rec = extra["sigma_resolve"]
    assert rec["min_sigma_before"] == pytest.approx(ref.min(), rel=1e-9, abs=1e-12)
    assert rec["min_sigma_knots_before"] >= margin and rec["start"] == "solution"
    rest = tr.pack({"q": np.tile(q[0], (N + 1, 1)), "T": T})      # at rest, clear of the margin
    out = Outcome(ocp=ocp, transcription=tr, result=SolveResult(
        rest, np.zeros(tr.nx), np.zeros(tr.ng), 0.0, np.zeros(tr.ng), "Solve_Succeeded", "converged", 3, 0.1))
    extra, builds = {"attempts": []}, _StopAtBuild()
    assert add_sigma_margin(req, out, builds, extra) is out
    assert builds.asked is None and "sigma_resolve" not in extra


PATH_TOL = 1e-12   # the plan's cubic Hermite vs the interval's double integrator at the same times [rad]


def test_the_trigger_samples_the_plan_as_the_dense_check_does():
    """plan_joints is the dense check's sampling of the solution's plan (sample_plan on the
    plan's arrays, to the bit), for an integrator-consistent solution the double integrator of
    path_joints to rounding; every P-th value of plan_sigmas is sigma_min at a knot, to the bit;
    Outcome.result_sigmas is computed once per result."""
    req = load_request("planar3-reach")
    ocp = build_ocp(req.problem, sigma=False)
    tr = BuildCache().get(ocp)[0].transcription
    N, T = ocp.structure.N, req.problem.horizon.duration
    _, q, qd, u = crossing_path(*CROSSINGS["planar3-reach"], N, N // 2, T / N)
    x = tr.pack({"q": q, "qd": qd, "u": u, "T": T})
    sol = tr.unpack(x)
    plan = solved_plan(req, trajectory(ocp, sol, final_time(ocp, sol)), {}, {})
    got = plan_joints(ocp, sol)
    np.testing.assert_array_equal(got, sample_plan(plan, dense_times(plan.t), kinematics=False).q)
    np.testing.assert_allclose(got, path_joints(ocp, sol), rtol=0, atol=PATH_TOL)
    sig = plan_sigmas(ocp, sol)
    np.testing.assert_array_equal(sig[::SAMPLES_PER_INTERVAL], sigma_knots(ocp, sol["q"]))
    ok = SolveResult(x, np.zeros(tr.nx), np.zeros(tr.ng), 0.0, np.zeros(tr.ng), "Solve_Succeeded",
                     "converged", 3, 0.1)
    out = Outcome(ocp=ocp, transcription=tr, result=ok)
    first = out.result_sigmas()
    np.testing.assert_array_equal(first, sig)
    assert out.result_sigmas() is first and not first.flags.writeable
    rest = tr.pack({"q": np.tile(q[0], (N + 1, 1)), "T": T})
    out.result = SolveResult(rest, np.zeros(tr.nx), np.zeros(tr.ng), 0.0, np.zeros(tr.ng),
                             "Solve_Succeeded", "converged", 3, 0.1)
    np.testing.assert_array_equal(out.result_sigmas(), plan_sigmas(ocp, tr.unpack(rest)))
    assert out.result_sigmas().min() > first.min()


def test_the_re_solve_rule_asks_where_the_rows_would_hold_or_the_check_would_refuse():
    """needs_margin on synthetic path sigmas (10 samples an interval, 3 intervals, margin 0.05):
    below the margin at a midpoint or a knot, or below (1 - DENSE_SIGMA_REL_TOL) x margin
    anywhere, asks for the rows; a sag between the points that the dense check accepts does not."""
    m, P = 0.05, 10
    ok = np.full(3 * P + 1, 2 * m)
    assert not needs_margin(ok, m, P)
    for idx, value, asks in [(5, 0.9 * m, True),        # the midpoint of interval 0 (a row's point)
                             (20, 0.9 * m, True),       # a knot
                             (3, 0.9 * m, False),       # between the points, accepted by the check
                             (28, (1 - DENSE_SIGMA_REL_TOL) * m * 0.99, True)]:   # refused by the check
        sig = ok.copy()
        sig[idx] = value
        assert needs_margin(sig, m, P) is asks, (idx, value)


def test_raised_eps_lifts_a_sag_by_its_shortfall_up_to_a_cap():
    margin = 0.02
    floor = (1.0 - DENSE_SIGMA_REL_TOL) * margin
    assert raised_eps(margin, floor, margin) is None                 # what the dense check accepts
    assert raised_eps(margin, floor + 1e-3, margin) is None
    e = raised_eps(margin, 0.009, margin)
    assert e == pytest.approx(margin + (floor - 0.009) + SIGMA_SLACK, abs=1e-15) and e > margin
    low = CROSSING_FRACTION * margin                                  # the deepest sag it lifts
    assert raised_eps(margin, low, margin) == pytest.approx(margin + floor - low + SIGMA_SLACK, abs=1e-15)
    assert raised_eps(margin, 0.5 * low, margin) is None             # a crossing: no raise
    assert raised_eps(MAX_EPS_FACTOR * margin, low, margin) is None   # already at the cap
    assert raised_eps(1.9 * margin, low, margin) == MAX_EPS_FACTOR * margin


def test_a_re_solve_in_another_variable_layout_is_refused():
    """solution_start hands the solution's x and multipliers to a re-solve only in an NLP with
    the same variables; another layout is a typed error, not a CasADi size error."""
    from types import SimpleNamespace

    from ffplan.planner.errors import SolverFailedError
    from ffplan.planner.planning.attempt import solution_start
    lay = {"q": np.arange(4).reshape(2, 2), "T": np.array([4])}
    res = SimpleNamespace(x=np.ones(5), lam_x=np.zeros(5), lam_g=np.zeros(3))
    same = SimpleNamespace(idx=dict(lay), gidx={"a": np.arange(3)}, ng=3, nx=5,
                           carried_multipliers=lambda other, lam: np.asarray(lam))
    out = SimpleNamespace(result=res, transcription=same)
    built = SimpleNamespace(transcription=same, solver="cold", resolve_solver="resolve", structure="s")
    sv, x0, lam = solution_start(out, built)
    assert sv == "resolve" and x0 is res.x and set(lam) == {"lam_x0", "lam_g0"}
    other = SimpleNamespace(**{**vars(same), "idx": {**lay, "T": np.array([3])}})
    with pytest.raises(SolverFailedError, match="lays out its variables"):
        solution_start(out, SimpleNamespace(**{**vars(built), "transcription": other}))
