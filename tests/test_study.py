"""The EDM comparison as a study over seeded goals (ffplan.planner.baselines.study).

One seeded 20-goal study on planar3-edm (module fixture, two worker processes) is checked
against what the rows claim: every path's plan file is replayed independently (Plan.load +
ffplan.planner.results.replay, pinocchio), the limits are re-checked from the files' knots
against the problem's limits, the OCP is compared with the EDM path wherever both exist, and the
summary's quartiles are recomputed from the rows.

The goals are drawn within start ± SPREAD_RAD so that the EDM path exists on some of them (over
the whole joint range it mostly breaks the rate limit: the README's study); the OCP gets a
time budget so that one slow goal cannot hold the suite.
"""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.baselines import study as st
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.results.plan import Plan
from ffplan.planner.results.replay import replay

PROBLEM = "planar3-edm"
GOALS = 20
SEED = 3
SPREAD_RAD = 1.0
TOL_FUEL_REPLAY = 0.02      # fuel replayed from the file vs the row (relative)
TOL_EE_M = 1e-3             # end-effector error at T of a path that exists [m]
TOL_RATE = st.RATE_TOL      # peak |qd| / limit above 1 that still counts as within it [-]


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    opts = st.StudyOptions(goals=GOALS, seed=SEED, knots=30, edm_steps=200, bound_starts=2, workers=2,
                           time_budget_s=15.0, spread_rad=SPREAD_RAD, out=str(out))
    return st.run_study(PROBLEM, opts)


@pytest.fixture(scope="module")
def limits():
    lim = load_problem(PROBLEM).limits
    return np.asarray(lim.lower), np.asarray(lim.upper), np.asarray(lim.rate)


def _all_paths(row):
    """Every planned path of a row: the arbitrary branches, the EDM path and the OCP."""
    return [("arbitrary", b) for b in row["arbitrary_branches"]] + [(k, row["paths"][k]) for k in ("edm", "ocp")]


def test_goals_are_seeded_stratified_and_reachable():
    a = st.draw_goals(PROBLEM, 6, SEED, spread_rad=SPREAD_RAD)
    b = st.draw_goals(PROBLEM, 6, SEED, spread_rad=SPREAD_RAD)
    c = st.draw_goals(PROBLEM, 6, SEED + 1, spread_rad=SPREAD_RAD)
    assert [g.goal for g in a] == [g.goal for g in b]
    assert [g.goal for g in a] != [g.goal for g in c]
    p = load_problem(PROBLEM)
    robot = p.robot_model()
    q0 = np.asarray(p.start.q)
    radii = [g.radius_m for g in a]
    assert radii == sorted(radii)                     # one goal per stratum, strata in order
    for g in a:
        assert g.stratum[0] - 1e-12 <= g.radius_m <= g.stratum[1] + 1e-12
        qd = np.asarray(g.q_drawn)
        assert np.all(np.abs(qd - q0) <= SPREAD_RAD + 1e-12)
        assert np.linalg.norm(robot.ee_position(np.asarray(p.start.base), qd) - g.goal) < 1e-12


def test_every_path_replays_from_its_file(study):
    n = 0
    for row in study["rows"]:
        for name, rec in _all_paths(row):
            if "plan_file" not in rec:
                assert rec["status"] in ("failed", "unavailable"), (row["index"], name, rec)
                continue
            plan = Plan.load(rec["plan_file"])
            rep = replay(plan)
            assert rep.passed, (row["index"], name, rep.reasons)
            assert abs(rep.fuel_replayed - (rec["fuel_linear"] + rec["fuel_angular"])) \
                <= TOL_FUEL_REPLAY * rep.fuel_replayed, (row["index"], name)
            n += 1
    assert n >= 2 * GOALS


def test_limits_are_respected_or_flagged(study, limits):
    lower, upper, rate = limits
    for row in study["rows"]:
        for name, rec in _all_paths(row):
            if "plan_file" not in rec:
                continue
            plan = Plan.load(rec["plan_file"])
            peak = float(np.max(np.abs(np.asarray(plan.qd)) / rate))
            q = np.asarray(plan.q)
            inside = bool(np.all(q >= lower - st.LIMIT_TOL_RAD) and np.all(q <= upper + st.LIMIT_TOL_RAD))
            within = peak <= 1 + TOL_RATE and inside
            assert rec["peak_rate_over_limit"] == pytest.approx(peak, rel=1e-9)
            if within:
                assert rec["status"] == "ok", (row["index"], name, rec["status"])
                assert rec["ee_error_m"] < TOL_EE_M
            else:
                assert rec["status"] == "limits" and rec["reason"], (row["index"], name)
        for k in st.PATHS:                      # the row's fuel exists exactly for the paths within limits
            assert (row["fuel"][k] is None) == (row["status"][k] != "ok")
            if row["fuel"][k] is None:
                assert row["reason"][k]


def test_arbitrary_is_the_cheapest_admissible_branch(study):
    for row in study["rows"]:
        ok = [b["fuel"] for b in row["arbitrary_branches"] if b["status"] == "ok"]
        assert row["fuel"]["arbitrary"] == (min(ok) if ok else None)


def test_ocp_no_worse_than_edm(study):
    both = [r for r in study["rows"] if r["fuel"]["edm"] is not None and r["fuel"]["ocp"] is not None]
    print(f"\nOCP vs EDM on {len(both)} of {GOALS} goals: OCP / EDM = "
          f"{[round(r['fuel']['ocp'] / r['fuel']['edm'], 3) for r in both]}")
    assert len(both) >= 3
    for r in both:
        assert r["fuel"]["ocp"] <= r["fuel"]["edm"], r["index"]


def test_summary_recomputed_from_rows(study):
    rows = study["rows"]
    assert [r["index"] for r in rows] == list(range(GOALS))
    s = study["summary"]
    print("\n" + st.format_study(study))
    for key, num, den, part in (("edm_over_arbitrary", "edm", "arbitrary", "fuel"),
                                ("ocp_over_edm", "ocp", "edm", "fuel")):
        v = [r[part][num] / r[part][den] for r in rows if r[part][num] is not None and r[part][den] is not None]
        assert s[key]["n"] == len(v)
        if v:
            assert s[key]["median"] == pytest.approx(float(np.median(v)), rel=1e-12)
            assert s[key]["q1"] == pytest.approx(float(np.percentile(v, 25)), rel=1e-12)
            assert s[key]["q3"] == pytest.approx(float(np.percentile(v, 75)), rel=1e-12)
    ob = [r["fuel_linear"]["ocp"] / r["lower_bound"] for r in rows
          if r["fuel_linear"]["ocp"] is not None and r["lower_bound"]]
    assert s["ocp_over_bound"]["median"] == pytest.approx(float(np.median(ob)), rel=1e-12)
    assert min(ob) >= 1.0                       # the bound is below every OCP's linear fuel
    both = [r for r in rows if r["fuel"]["edm"] is not None and r["fuel"]["arbitrary"] is not None]
    assert s["edm_beats_arbitrary"] == pytest.approx(
        np.mean([r["fuel"]["edm"] < r["fuel"]["arbitrary"] for r in both]))


def test_options_are_checked():
    with pytest.raises(InvalidRequestError) as e:
        st.run_study(PROBLEM, st.StudyOptions(goals=0))
    assert e.value.field == "goals"
    with pytest.raises(InvalidRequestError) as e:
        st.StudyOptions(lever_arm_m=-1.0).check()
    assert e.value.field == "lever_arm_m"


def test_wrap_into_limits():
    lo, hi = np.full(3, -3.0), np.full(3, 3.0)
    q = np.array([4.0, -3.5, 2.0])
    w = st.wrap_into_limits(q, lo, hi)
    assert np.allclose(w, [4.0 - 2 * np.pi, -3.5 + 2 * np.pi, 2.0])
    narrow = st.wrap_into_limits(np.array([1.5]), np.array([-1.0]), np.array([1.0]))
    assert narrow[0] == 1.5                     # no shift fits: left as it is (flagged later)
