"""ffplan.planner.planning.pipeline (through ``plan()``) and ``ffplan plan``: every shipped problem
solved and replayed from its JSON, the nonholonomic attitude restoration, random PIW goals, typed
errors, the budget, the CLI."""
from __future__ import annotations

import json
import math

import numpy as np
import pinocchio as pin
import pytest
from reach_goals_util import reachable_goals

from ffplan.planner.analysis.piw import planning_piw
from ffplan.planner.analysis.piw_cache import PIWCache
from ffplan.planner.cli.main import main as cli_main
from ffplan.planner.errors import InvalidRequestError, ProblemError, UnreachableGoalError
from ffplan.planner.model import momentum as mo
from ffplan.planner.model import simulate
from ffplan.planner.model.robot import attitude_distance, get_robot
from ffplan.planner.ocp import solve as solve_mod
from ffplan.planner.ocp.structure import first_ocp
from ffplan.planner.planning.session import Planner, plan
from ffplan.planner.problem.loading import list_problems, load_problem
from ffplan.planner.results.dense_check import RATE_TOL, TORQUE_REL_TOL
from ffplan.planner.results.plan import METRIC_KEYS, Plan
from ffplan.planner.results.replay import replay
from ffplan.planner.sim.execute import execute

REPLAY_TOL_M = 1e-5        # a solved plan's arrays vs its replay / re-integration, and its end vs
REPLAY_TOL_RAD = 1e-5      # the goal [m, rad]: measured <= 3e-8 on the shipped plans
ATT_TOL_RAD = 1e-3         # a base turn this large is a turn, not noise [rad]
BUDGET_S = 120.0           # generous wall-time budget: seeds take seconds on a loaded 2-core box
N_RANDOM = 50              # random PIW goals for planar3
SUCCESS_RATE = 0.95

SHIPPED = [name for name, _ in list_problems()]
SAME_REPLAY = 1e-12        # metrics vs a second replay of the saved JSON (the same computation) [m, rad, rel]


def _metrics_are_the_replays(p: Plan, problem, path) -> None:
    """The plan's goal errors, attitude change and fuel are what a replay of its saved JSON gives."""
    rep = replay(Plan.load(p.save(path)))
    robot, m = problem.robot_model(), p.metrics
    ee_err = float(np.linalg.norm(rep.ee_replayed[-1] - problem.goal.ee_position))
    assert m["ee_error_m"] == pytest.approx(ee_err, abs=SAME_REPLAY)
    turn = attitude_distance(robot, rep.base_replayed[-1], rep.base_replayed[0])
    assert m["base_attitude_change_rad"] == pytest.approx(turn, abs=SAME_REPLAY)
    if problem.goal.base_attitude is not None:
        goal = np.array(rep.base_replayed[0])
        if robot.planar:
            goal[2] = problem.goal.base_attitude
        else:
            goal[3:7] = problem.goal.base_attitude
        err = attitude_distance(robot, rep.base_replayed[-1], goal)
        assert m["base_attitude_goal_error_rad"] == pytest.approx(err, abs=SAME_REPLAY)
    if p.mode == "free-flying":
        assert m["fuel"] == pytest.approx(rep.fuel_replayed, rel=SAME_REPLAY)
    assert "solver_metrics" in p.extra


def _flies_to_its_goal(p: Plan, problem) -> dict:
    """``ffplan simulate``'s closed loop (computed torque, or coordinated control for a
    free-flying plan; exact model; joint torques clipped at the URDF effort limits) ends within
    the goal tolerance and never clips."""
    m = execute(p).metrics
    assert not m["diverged"]
    assert m["saturated_fraction"] == 0.0, m["max_abs_tau"]
    assert m["final_goal_error_m"] <= problem.goal.tolerance_m, m["final_goal_error_m"]
    return m


def _roundtrip(p: Plan) -> Plan:
    return Plan.from_dict(json.loads(p.to_json()))


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_problem_is_solved_and_replays_from_json(name, tmp_path):
    """... and its metrics are the replay's, its peaks within the robot's limits, and it flies
    to its goal in closed loop without saturating (one plan per problem for all of these)."""
    p = plan(name, time_budget_s=BUDGET_S)
    problem = load_problem(name)
    m = p.metrics
    print(f"{name}: {p.status}, {m['ipopt_iterations']} it, solve {m['solve_time_s']:.3f} s, "
          f"plan {m['plan_time_s']:.2f} s, ee err {m['ee_error_m']:.2e} m, "
          f"attitude change {m['base_attitude_change_rad']:.4f} rad, fuel {m.get('fuel')}, "
          f"replay ee {p.verification['max_ee_dev_m']:.2e} m att {p.verification['max_attitude_dev_rad']:.2e} rad")
    assert p.solved, p.error
    for k in METRIC_KEYS:
        if k == "fuel" and p.mode == "free-floating":
            assert m[k] is None
        else:
            assert m[k] is not None, k
    assert m["ee_error_m"] <= problem.goal.tolerance_m
    assert m["peak_torque_ratio"] <= 1.0 + TORQUE_REL_TOL and m["peak_rate_ratio"] <= 1.0 + RATE_TOL
    assert m["limits_ignored"] == [] and np.all(problem.limits.torque <= problem.robot_model().effort_limit)
    _metrics_are_the_replays(p, problem, tmp_path / "plan.json")
    flown = _flies_to_its_goal(p, problem)
    print(f"  peak torque {m['peak_torque_nm']:.4g} N m ({m['peak_torque_ratio']:.3f} of the limit), rate "
          f"{m['peak_rate_rad_s']:.4g} rad/s ({m['peak_rate_ratio']:.3f}); flown: {flown['final_goal_error_m']:.2e} m "
          f"from the goal, max |tau| {flown['max_abs_tau']:.4g} N m")
    d = p.to_dict()
    for k in ("schema", "problem", "status", "robot", "mode", "goal", "joint_names", "t", "q", "qd",
              "base", "ee", "metrics", "verification"):
        assert k in d, k
    # independent replay from the JSON alone (URDF path inside it)
    rep = replay(_roundtrip(p))
    assert rep.passed, rep.reasons
    assert rep.max_ee_dev_m <= REPLAY_TOL_M and rep.max_attitude_dev_rad <= REPLAY_TOL_RAD
    if p.mode == "free-flying":
        assert rep.fuel_rel_dev <= 0.02


def test_planar3_reach_restores_the_attitude_and_without_the_goal_it_does_not():
    pr = load_problem("planar3-reach")
    p = plan("planar3-reach", time_budget_s=BUDGET_S)
    assert p.solved, p.error
    robot = pr.robot_model()
    # pinocchio re-integration of the plan's joints (not the plan's own base column)
    sim = simulate.free_floating(robot, p.t, p.q, p.qd, pr.start.base)
    att_end = attitude_distance(robot, sim.base[-1], pr.start.base)
    ee_err = float(np.linalg.norm(sim.ee[-1] - pr.goal.ee_position))
    print(f"planar3-reach: replayed final attitude {att_end:.2e} rad from the start, ee {ee_err:.2e} m")
    assert att_end <= REPLAY_TOL_RAD and ee_err <= REPLAY_TOL_M

    d = pr.to_dict()
    del d["goal"]["base_attitude"]
    free = plan(d, time_budget_s=BUDGET_S)
    assert free.solved, free.error
    sim2 = simulate.free_floating(robot, free.t, free.q, free.qd, pr.start.base)
    change = attitude_distance(robot, sim2.base[-1], pr.start.base)
    print(f"planar3-reach without the attitude goal: base attitude changes by {change:.4f} rad "
          f"(plan reports {free.metrics['base_attitude_change_rad']:.4f} rad); effort "
          f"{free.metrics['effort']:.3f} vs {p.metrics['effort']:.3f} with the goal")
    assert change > 10 * ATT_TOL_RAD
    assert abs(change - free.metrics["base_attitude_change_rad"]) <= REPLAY_TOL_RAD
    # restoring the attitude costs effort: the free reach is cheaper
    assert free.metrics["effort"] <= p.metrics["effort"] + 1e-9


def test_planar2_pdw_goal_is_reached():
    p = plan("planar2-pdw", time_budget_s=BUDGET_S)
    assert p.solved, p.error
    print(f"planar2-pdw: plan ends at {np.round(p.ee[-1], 5).tolist()} m, goal {p.goal['ee_position']}")
    assert p.metrics["ee_error_m"] <= REPLAY_TOL_M


def test_random_piw_goals_planar3():
    """50 seeded random goals in the PIW interval of the start (Sec. VI-F: every path inside it
    is free of dynamic singularities), with planar3-reach's attitude restoration, T and limits.

    Goals in the *other* PIW shells (about 1.3-1.44 m from the CM, the arm almost stretched)
    need base rotations of ~2 rad to undo; a few of them are tried and reported, not asserted
    (test_reachable_goals_are_solved_with_a_duration_range covers goals anywhere in reach).
    """
    pr = load_problem("planar3-reach")
    robot = pr.robot_model()
    res = planning_piw(robot, pr.limits.joint)
    c0 = pr.start_com()
    k0 = res.piw_component(mo.ee_cm_distance(robot, pr.start.q))
    assert k0 >= 0, "the start of planar3-reach must be in the PIW"
    rng = np.random.default_rng(20240607)
    lo, hi = res.reachable

    def sample(n, same):
        out = []
        while len(out) < n:
            R = rng.uniform(lo, hi)
            phi = rng.uniform(-np.pi, np.pi)
            g = c0[:2] + R * np.array([np.cos(phi), np.sin(phi)])
            if res.in_piw(g, com=c0) and (res.piw_component(res.radius_of(g, c0)) == k0) == same:
                out.append(g)
        return out

    def run(goals):
        ok, fails, iters, times = 0, [], [], []
        for g in goals:
            p = plan("planar3-reach", {"goal": {"ee_position": g.tolist()}}, time_budget_s=BUDGET_S)
            if p.solved and replay(_roundtrip(p)).passed:
                ok += 1
                iters.append(p.metrics["ipopt_iterations"])
                times.append(p.metrics["solve_time_s"])
            else:
                fails.append((np.round(g, 3).tolist(), (p.error or {}).get("code")))
        return ok, fails, iters, times

    ok, fails, iters, times = run(sample(N_RANDOM, True))
    print(f"random goals in the start's PIW interval {np.round(res.piw_intervals[k0], 3).tolist()} m: "
          f"{ok}/{N_RANDOM} solved and replayed; median {np.median(iters):.0f} iterations, median "
          f"solve {np.median(times) * 1e3:.1f} ms; failures {fails}")
    if len(res.piw_intervals) > 1:
        ok2, fails2, _, _ = run(sample(4, False))
        print(f"goals in the other PIW intervals: {ok2}/4 solved; failures {fails2}")
    assert ok >= SUCCESS_RATE * N_RANDOM


# seeded reachable goals per problem: (goals, at least this many solved, budget [s] or None:
# the problem's own).  All of them (tests/bench/bench_duration_range.py, seed 2026, problems'
# own budgets: planar3 50/50, spatial7 30/30); spatial7 here with a longer budget than its own
# 30 s (its solves took up to 21 s at load 2, and the suite shares the 2 cores).
RANGE_CASES = {"planar3-reach": (12, 12, BUDGET_S), "spatial7-reach": (3, 3, 120.0)}
RANGE_SEED = 12


@pytest.mark.parametrize("name", sorted(RANGE_CASES))
def test_reachable_goals_are_solved_with_a_duration_range(name):
    """Goals anywhere in reach (tests/reach_goals_util.py: end points of zero-momentum motions
    to joint angles uniform in the joint limits, attitude restored), only ``goal.ee_position``
    overridden: with the shipped duration range the goals are solved (RANGE_CASES), replay
    from their JSON within the tolerances and have durations inside the bounds."""
    n, need, budget = RANGE_CASES[name]
    pr = load_problem(name)
    assert pr.horizon.range
    tmin, tmax = pr.horizon.min_duration, pr.horizon.max_duration
    rows, fails = [], []
    for g in reachable_goals(name, n, RANGE_SEED):
        p = plan(name, {"goal": {"ee_position": g}}, time_budget_s=budget)
        rep = replay(_roundtrip(p)) if p.solved else None
        if rep is not None and rep.passed:
            rows.append((p.metrics["duration_s"], p.metrics["ipopt_iterations"], p.metrics["plan_time_s"]))
            assert tmin - 1e-9 <= p.metrics["duration_s"] <= tmax + 1e-9
            assert rep.max_ee_dev_m <= REPLAY_TOL_M and rep.max_attitude_dev_rad <= REPLAY_TOL_RAD
        else:
            fails.append((np.round(g, 3).tolist(), (p.error or {}).get("code"),
                          (p.error or {}).get("message", "")[:160]))
    d = np.array(rows) if rows else np.zeros((0, 3))
    print(f"{name}: {len(rows)}/{n} solved and replayed; durations "
          f"{np.round(d[:, 0], 2).tolist()} s, iterations {d[:, 1].astype(int).tolist()}, "
          f"median call {np.median(d[:, 2]) if len(d) else float('nan'):.2f} s; failures {fails}")
    assert len(rows) >= need, fails


@pytest.mark.parametrize("shipped", [True, False])
def test_first_call_with_an_empty_cache_is_an_ordinary_call(tmp_path, shipped):
    """An empty PIW cache folder: the robot's planning analysis comes from the analyses shipped
    with ffplan (``shipped``) or, without them, is computed as one-time set-up outside the
    problem's own budget, as the NLP build is; the first plan is solved (not TIMEOUT) and says
    what the set-up cost; the second call of the session has none."""
    planner = Planner(piw=PIWCache(tmp_path / "piw", shipped=shipped))
    p = planner.plan("planar3-reach")
    print(f"first call (shipped analyses {shipped}): {p.status}, set-up {p.extra['setup_time_s']:.2f} s, "
          f"whole call {p.metrics['plan_time_s']:.2f} s, budget {p.extra['time_budget_s']:g} s")
    st = dict(planner.piw.stats)
    assert (st["shipped"], st["computed"]) == ((1, 0) if shipped else (0, 1))
    assert any((tmp_path / "piw").glob("*.json")) != shipped      # a computed analysis is kept
    assert p.solved, p.error
    assert p.extra["built_now"] and p.extra["setup_time_s"] >= p.extra["build_time_s"]
    assert p.metrics["plan_time_s"] >= p.extra["setup_time_s"]
    q = planner.plan("planar3-reach", {"goal": {"ee_position": [0.30, 0.33]}})
    after = planner.piw.stats
    assert q.solved and not q.extra["built_now"] and (after["shipped"], after["computed"]) == (st["shipped"], st["computed"])
    assert q.extra["setup_time_s"] < p.extra["setup_time_s"]


def test_tiny_budget_is_timeout():
    p = plan("planar3-reach", {"goal": {"ee_position": [0.41, 0.37]}}, time_budget_s=1e-4,
                 warm_start=False)
    assert p.status == "failed"
    assert p.error["code"] == "TIMEOUT"
    d = json.loads(p.to_json())
    assert d["status"] == "failed" and d["error"]["code"] == "TIMEOUT"


BAD = [
    ("unknown key", {"goal": {"ee_positon": [0.4, 0.4]}}, ProblemError),
    ("wrong type", {"horizon": {"intervals": "ten"}}, ProblemError),
    ("NaN", {"goal": {"ee_position": [float("nan"), 0.4]}}, ProblemError),
    ("goal beyond reach", {"goal": {"ee_position": [5.0, 5.0]}}, UnreachableGoalError),
    ("start outside joint limits", {"start": {"q": [3.5, 0.0, 0.0]}}, ProblemError),
    ("zero duration", {"horizon": {"duration": 0.0}}, ProblemError),
    ("negative intervals", {"horizon": {"intervals": -4}}, ProblemError),
]


@pytest.mark.parametrize("what,override,exc", BAD, ids=[b[0] for b in BAD])
def test_bad_problems_raise_typed_errors(what, override, exc):
    with pytest.raises(exc) as ei:
        plan("planar3-reach", override)
    assert ei.value.field is not None
    assert ei.value.to_dict()["code"] in ("INVALID_PROBLEM", "UNREACHABLE_GOAL")


@pytest.mark.parametrize("item", ["goal.ee_positon=[0.4,0.4]", "horizon.intervals='ten'",
                                  "goal.ee_position=[nan,0.4]", "goal.ee_position=[5,5]",
                                  "start.q=[3.5,0,0]", "horizon.duration=0", "horizon.intervals=-4"])
def test_cli_bad_problem_prints_one_line(item, capsys):
    rc = cli_main(["plan", "planar3-reach", "--set", item])
    out, err = capsys.readouterr()
    assert rc == 2
    assert "Traceback" not in err and "Traceback" not in out
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("ffplan plan: error "), err


def test_cli_plan_writes_json_and_plot(tmp_path, capsys):
    out_json = tmp_path / "plan.json"
    out_png = tmp_path / "plan.png"
    rc = cli_main(["plan", "planar3-reach", "-o", str(out_json), "--plot", str(out_png),
                   "--set", "goal.ee_position=[0.43,0.36]", "--time-budget", str(BUDGET_S)])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "SOLVED" in out and "replay passed" in out
    summary = out
    p = Plan.load(out_json)
    assert p.solved and np.allclose(p.goal["ee_position"], [0.43, 0.36])
    assert out_png.stat().st_size > 10_000
    rc = cli_main(["plan", "planar3-reach", "--json", "--time-budget", str(BUDGET_S)])
    out, _ = capsys.readouterr()
    assert rc == 0
    d = json.loads(out)
    assert d["schema"] == "ffplan/plan@1" and d["status"] == "solved"
    with capsys.disabled():
        print("\n" + summary)


def test_cli_timeout_is_exit_1(capsys):
    rc = cli_main(["plan", "planar3-reach", "--time-budget", "1e-4", "--no-warm-start"])
    out, err = capsys.readouterr()
    assert rc == 1
    assert "TIMEOUT" in out and "Traceback" not in err


def test_cli_rejects_bad_budget(capsys):
    rc = cli_main(["plan", "planar3-reach", "--time-budget", "-1"])
    _, err = capsys.readouterr()
    assert rc == 2 and "INVALID_REQUEST" in err
    with pytest.raises(InvalidRequestError) as ei:
        plan("planar3-reach", time_budget_s=math.nan)
    assert ei.value.code == "INVALID_REQUEST" and ei.value.field == "time_budget_s"


def test_spatial_ee_orientation_goal():
    r = get_robot("spatial6")
    q = np.array([-0.4, 0.8, 0.9, 0.2, 0.6, 0.3])
    pin.framesForwardKinematics(r.model, r.data, r.qfull(r.identity_base(), q))
    quat = pin.Quaternion(r.data.oMf[r.ee_id].rotation).coeffs().tolist()
    p = plan("spatial6-reach", {"goal": {"ee_orientation": quat}}, time_budget_s=BUDGET_S,
                 warm_start=False)
    assert p.solved, p.error
    # independent check of the final end-effector rotation with pinocchio from the plan arrays
    pin.framesForwardKinematics(r.model, r.data, r.qfull(p.base[-1], p.q[-1]))
    err = np.linalg.norm(pin.log3(pin.Quaternion(np.array(quat)).toRotationMatrix().T
                                  @ r.data.oMf[r.ee_id].rotation))
    print(f"spatial6 ee orientation goal: rotation error {err:.1e} rad, position error "
          f"{p.metrics['ee_error_m']:.1e} m")
    assert err <= REPLAY_TOL_RAD and p.metrics["ee_error_m"] <= REPLAY_TOL_M


def test_plan_json_names_the_planner_and_its_steps():
    p = plan("planar3-reach", {"goal": {"ee_position": [0.42, 0.33]}}, time_budget_s=BUDGET_S)
    assert p.solved, p.error
    d = json.loads(p.to_json())
    ex = d["extra"]
    assert ex["planner"] == "ocp" and ex["scheme"] == "gauss" and ex["N"] == 20
    assert ex["attempts"] and all({"kind", "status", "iterations", "time_s"} <= set(a)
                                  for a in ex["attempts"])
    assert ex["time_budget_s"] == BUDGET_S and ex["build_time_s"] > 0
    assert d["verification"]["passed"] and d["metrics"]["replay_time_s"] > 0
    assert d["metrics"]["guess"] in ("warm", "seed", "straight")


def test_a_failed_plan_is_planned_again_with_the_filter_line_search():
    """The first solves' solver (accepting the second trial point) is swapped for one that stops
    after 2 iterations: every guess fails, and the pipeline's retry from the seed with the
    filter-only solver (its own iteration limit) is the run that solves the plan."""
    planner = Planner()
    ocp = first_ocp(load_problem("planar3-reach"), piw_cache=planner.piw)
    built, _ = planner.builds.get(ocp)
    tr, s = built.transcription, ocp.structure
    built.solver = solve_mod.build(tr.x, tr.p, tr.f, tr.g, tol=s.tol, max_iter=2,
                                   equality=tr.equality_mask(), extra_options=tr.solver_options())
    p = planner.plan("planar3-reach", warm_start=False)
    runs = p.extra["attempts"]
    first = [a for a in runs if "line_search" not in a and a["kind"] in ("seed", "straight")]
    retry = [a for a in runs if a.get("line_search") == "filter"]
    print([(a["kind"], a["status"], a["iterations"], a.get("line_search")) for a in runs])
    assert p.solved, p.error
    assert first and all(a["status"] == "Maximum_Iterations_Exceeded" for a in first)
    assert len(retry) == 1 and retry[0]["status"] == "Solve_Succeeded" and retry[0]["iterations"] > 2
    assert p.extra["filter_retry"]["first_failure"]["code"] == "SOLVER_FAILED"
    assert p.metrics["ipopt_iterations"] == sum(a["iterations"] for a in runs)   # both plans' runs
    assert p.metrics["solve_time_s"] == pytest.approx(sum(a["time_s"] for a in runs), rel=1e-12)
    assert replay(p).passed
