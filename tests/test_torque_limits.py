"""ffplan.planner.planning.torque_limits: the URDF's torque limits, added when a solution needs them.

The knot torques are checked against RNEA with the base acceleration that zeroes the base rows
(free-floating) or with the base held (free-flying), computed here from pinocchio's full
inertia, not from the package's H*, c*, and so are the torques between the knots along the
interval's double integrator (written out here).  A planar3 copy whose URDF allows 1 N m
(planar3-edm's plan asks about 1.4 N m) shows the re-solve (free-flying: no PIW analysis of the
new robot); a generated spatial7 goal whose torques bulge past the limit between the knots with
the rows at the knots shows the tightened re-solve.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
from indep_util import base_twist
from reach_goals_util import reachable_goals

from ffplan.planner.model.robot import get_robot
from ffplan.planner.ocp import gauss
from ffplan.planner.ocp import solve as solve_mod
from ffplan.planner.ocp.blocks import get_blocks
from ffplan.planner.ocp.limit_terms import TORQUE_HEADROOM
from ffplan.planner.ocp.structure import build_ocp
from ffplan.planner.planning import attempt, pipeline, torque_limits
from ffplan.planner.planning.seed import straight_seed
from ffplan.planner.planning.session import Planner, plan
from ffplan.planner.planning.torque_limits import MIN_SCALE, knot_torques, lowered_scale, path_torques
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.results.dense_check import TORQUE_REL_TOL

TAU_TOL = 1e-9           # knot torques vs this test's RNEA [N m]
ROWS_TOL = 1e-9          # the NLP's torque rows (CasADi twin) vs the knot torques (pinocchio) [N m]
LOW_EFFORT_NM = 1.0      # the copy's URDF effort limit [N m]
BUDGET_S = 120.0         # planner budget on a loaded 2-core machine [s]
RESOLVE_GOAL_SEED = 0     # the joint perturbation of the spatial7 goal whose first solution exceeds the limit
RESOLVE_SLACK_ITERATIONS = 2   # the re-solve solver may take this many more iterations than the cold one
                               # (the warm solver's settings took 27 more on the planar3 copy)
BOUND_TOL = 1e-12        # the torque rows' bounds vs scale x limit x (1 - headroom) [N m]
BULGE_SEED, BULGE_GOAL = 2028, 5   # tests/reach_goals_util.py spatial7-reach goal (body margin 0.02 m) whose
                                   # torques exceed the limit by ~0.4 % between the knots of the torque re-solve
                                   # from the straight seed (found by a search over the first 12 goals of seeds
                                   # 2026-2028; 2027 #5, the goal before the cold solver's early restoration,
                                   # no longer bulges)


def _sol(robot, rng, N=4):
    q = robot.random_q(rng, margin=0.3)[None] + 0.1 * rng.normal(size=(N + 1, robot.n))
    return {"q": q, "qd": rng.normal(size=(N + 1, robot.n)), "u": rng.normal(size=(N, robot.n))}


def _tau_free_floating(robot, q, qd, u) -> np.ndarray:
    """Joint torques of the free-floating system: base twist of zero momentum, base
    acceleration from the base rows of M a + h = 0 (full crba / rnea)."""
    nb = robot.nb
    qf = robot.qfull(robot.identity_base(), q)
    v = np.concatenate([base_twist(robot, qf, qd), qd])
    M = pin.crba(robot.model, robot.data, qf)
    M = np.triu(M) + np.triu(M, 1).T
    h = pin.rnea(robot.model, robot.data, qf, v, np.zeros(robot.model.nv))
    ab = -np.linalg.solve(M[:nb, :nb], M[:nb, nb:] @ u + h[:nb])
    return (M @ np.concatenate([ab, u]) + h)[nb:]


@pytest.mark.parametrize("name", ["planar3-reach", "spatial7-reach", "planar3-edm"])
def test_knot_torques_are_the_dynamics(name):
    ocp = build_ocp(load_problem(name))
    robot = ocp.robot
    sol = _sol(robot, np.random.default_rng(5))
    tau = knot_torques(ocp, sol)
    assert tau.shape == (2 * len(sol["u"]), robot.n)
    for k in range(len(sol["u"])):
        for side, j in enumerate((k, k + 1)):
            if ocp.structure.free_floating:
                want = _tau_free_floating(robot, sol["q"][j], sol["qd"][j], sol["u"][k])
            else:
                z = np.zeros(robot.nb)
                want = pin.rnea(robot.model, robot.data, robot.qfull(robot.identity_base(), sol["q"][j]),
                                np.concatenate([z, sol["qd"][j]]), np.concatenate([z, sol["u"][k]]))[robot.nb:]
            assert np.allclose(tau[2 * k + side], want, atol=TAU_TOL, rtol=0), (k, side)


def test_default_limits_start_without_the_constraint_given_ones_with_it():
    assert not build_ocp(load_problem("planar3-reach")).structure.torque          # the URDF's
    assert build_ocp(load_problem("planar3-time")).structure.torque               # 5 N m given
    assert build_ocp(load_problem("planar3-reach"), torque=True).structure.torque
    assert not build_ocp(load_problem("planar3-reach", {"limits": {"ignore": ["effort"]}}),
                         torque=True).structure.torque                            # nothing to bound


def _weak_planar3(tmp_path) -> dict:
    """planar3 with every URDF effort limit LOW_EFFORT_NM, as a problem's robot table."""
    src = get_robot("planar3").urdf_path.read_text()
    assert src.count('effort="20"') == 3
    path = tmp_path / "planar3_weak.urdf"
    path.write_text(src.replace('effort="20"', f'effort="{LOW_EFFORT_NM:g}"'))
    return {"urdf": str(path), "root": "planar", "ee_frame": "ee"}


def test_a_solution_over_the_urdf_limit_is_re_solved_within_it(tmp_path):
    base = load_problem("planar3-edm").to_dict()
    strong = plan(base, time_budget_s=BUDGET_S)
    assert strong.solved, strong.error
    weak = plan({**base, "robot": _weak_planar3(tmp_path)}, time_budget_s=BUDGET_S)
    assert weak.solved, weak.error
    before = weak.extra["torque_resolve"]["peak_torque_ratio_before"]
    m = weak.metrics
    print(f"\nplanar3-edm, URDF effort {LOW_EFFORT_NM:g} N m: first solution {before:.2f} x the limit; "
          f"re-solved peak {m['peak_torque_nm']:.3g} N m ({m['peak_torque_ratio']:.3f} of the limit), fuel "
          f"{m['fuel']:.4g} (with 20 N m: {strong.metrics['fuel']:.4g}, peak {strong.metrics['peak_torque_nm']:.3g} N m)")
    assert before > 1.0 and "torque_resolve" not in strong.extra
    assert strong.metrics["peak_torque_nm"] > LOW_EFFORT_NM
    assert m["peak_torque_ratio"] <= 1.0 - TORQUE_HEADROOM + TORQUE_REL_TOL
    assert m["fuel"] >= strong.metrics["fuel"]             # the limit costs fuel
    assert [a["kind"] for a in weak.extra["attempts"] if a.get("kind") == "torque"] == ["torque"]


def _torque_re_solves(problem, over, monkeypatch):
    """The torque re-solves of a plan from the re-solve solver and of one from the cold solver
    (attempt.solution_start patched), both from the same first solution."""
    runs = []
    for cold in (False, True):
        if cold:
            monkeypatch.setattr(attempt, "solution_start", lambda out, built: (built.solver, out.result.x, {}))
        p = plan(problem, over, time_budget_s=BUDGET_S, warm_start=False)
        assert p.solved, p.error
        runs.append([a for a in p.extra["attempts"] if a.get("kind") == "torque"])
    monkeypatch.undo()
    assert len(runs[0]) == len(runs[1]) == 1 and runs[0][0]["multipliers"] and not runs[1][0]["multipliers"]
    return runs[0][0]["iterations"], runs[1][0]["iterations"]


def test_the_re_solve_from_the_solution_starts_from_its_multipliers(tmp_path, monkeypatch):
    """The torque re-solve starts from the solution's multipliers with the re-solve solver
    (attempt.solution_start) and converges, on a generated spatial7 goal (the start's joints
    perturbed, seeded; 9 against 12 iterations when measured) and on the planar3 copy whose
    first solution asks 1.4 x the limit (25 against 24; the warm solver's small barrier took
    51), within RESOLVE_SLACK_ITERATIONS of the cold solver from the same point: the counts
    move with round-off (the compiled and the VM derivatives), a strict order would too."""
    weak = {**load_problem("planar3-edm").to_dict(), "robot": _weak_planar3(tmp_path)}
    p3 = _torque_re_solves(weak, None, monkeypatch)
    pr = load_problem("spatial7-reach")
    robot = pr.robot_model()
    q = np.clip(pr.start.q + np.random.default_rng(RESOLVE_GOAL_SEED).normal(scale=0.35, size=robot.n),
                robot.lower, robot.upper)
    s7 = _torque_re_solves("spatial7-reach", {"goal": {"ee_position": robot.ee_position(pr.start.base, q).tolist()}},
                           monkeypatch)
    print(f"\ntorque re-solve iterations from the solution, re-solve solver vs cold: planar3 copy {p3}, "
          f"spatial7 {s7}")
    assert p3[0] <= p3[1] + RESOLVE_SLACK_ITERATIONS
    assert s7[0] <= s7[1] + RESOLVE_SLACK_ITERATIONS


def test_spatial7_torque_rows_are_the_knot_torques():
    """The NLP's torque rows on spatial7 (``Blocks.torque_ff``, the base inertia inverted through
    the CM, no mass matrix) are pinocchio's knot torques of the same point, interval by interval
    (left and right knot)."""
    ocp = build_ocp(load_problem("spatial7-reach"), sigma=False, torque=True, body=False)
    tr = gauss.transcribe(ocp.structure, get_blocks(ocp.robot))
    rng = np.random.default_rng(12)
    sol = _sol(ocp.robot, rng, N=ocp.structure.N)
    x = tr.pack({**sol, "T": [2.5], "att": np.tile([0.0, 0.0, 0.0, 1.0], (ocp.structure.N + 1, 1))})
    g = np.asarray(ca.Function("g", [tr.x, tr.p], [tr.g])(x, ocp.p)).ravel()
    rows = g[tr.gidx["torque"]].reshape(2 * ocp.structure.N, ocp.robot.n)
    want = knot_torques(ocp, tr.unpack(x))
    assert np.abs(want).max() > 1.0
    assert np.allclose(rows, want, atol=ROWS_TOL, rtol=0), np.abs(rows - want).max()


@pytest.mark.parametrize("name", ["spatial7-reach", "planar3-edm"])
def test_path_torques_are_the_dynamics_between_the_knots(name):
    """Both ends of each interval are its knot torques; the inner samples are the dynamics at
    ``q + qd t + u t^2 / 2``, ``qd + u t`` (this test's RNEA)."""
    ocp = build_ocp(load_problem(name))
    robot, P = ocp.robot, 4
    sol = {**_sol(robot, np.random.default_rng(9)), "T": [2.0]}
    N = len(sol["u"])
    h = (sol["T"][0] if ocp.time.free else ocp.time.duration) / N
    for k in range(N):                           # knots on the double integrator, as a solution's
        sol["q"][k + 1] = sol["q"][k] + sol["qd"][k] * h + 0.5 * sol["u"][k] * h ** 2
        sol["qd"][k + 1] = sol["qd"][k] + sol["u"][k] * h
    tau = path_torques(ocp, sol, per_interval=P)
    assert tau.shape == (N, P + 1, robot.n)
    knots = knot_torques(ocp, sol).reshape(N, 2, robot.n)
    assert np.allclose(tau[:, [0, -1]], knots, atol=TAU_TOL, rtol=0)
    k, i = 2, 3
    t = i / P * h
    q = sol["q"][k] + sol["qd"][k] * t + 0.5 * sol["u"][k] * t ** 2
    qd = sol["qd"][k] + sol["u"][k] * t
    if ocp.structure.free_floating:
        want = _tau_free_floating(robot, q, qd, sol["u"][k])
    else:
        z = np.zeros(robot.nb)
        want = pin.rnea(robot.model, robot.data, robot.qfull(robot.identity_base(), q),
                        np.concatenate([z, qd]), np.concatenate([z, sol["u"][k]]))[robot.nb:]
    assert np.allclose(tau[k, i], want, atol=TAU_TOL, rtol=0)


def test_torque_scale_sets_each_intervals_bounds():
    """``OCP.torque_scale[k, j]`` scales joint j's bound at both knots of interval k."""
    ocp = build_ocp(load_problem("planar3-time"))
    tr = gauss.transcribe(ocp.structure, get_blocks(ocp.robot))
    N, n = ocp.structure.N, ocp.robot.n
    lim = np.broadcast_to(np.asarray(ocp.problem.limits.torque, dtype=float), (n,)) * (1 - TORQUE_HEADROOM)
    _, _, _, ub0 = tr.bounds(ocp)
    assert np.allclose(ub0[tr.gidx["torque"]].reshape(N, 2, n), lim, atol=BOUND_TOL, rtol=0)
    ocp.torque_scale = np.random.default_rng(3).uniform(0.5, 1.0, (N, n))
    lb, ub, lbg, ubg = tr.bounds(ocp)
    rows = ubg[tr.gidx["torque"]].reshape(N, 2, n)
    assert np.allclose(rows, ocp.torque_scale[:, None, :] * lim, atol=BOUND_TOL, rtol=0)
    assert np.array_equal(lbg[tr.gidx["torque"]], -ubg[tr.gidx["torque"]])
    other = np.setdiff1d(np.arange(len(ubg)), tr.gidx["torque"])
    assert np.array_equal(ubg[other], ub0[other])


def test_lowered_scale_lowers_only_the_bulging_rows_by_their_bulge():
    ocp = build_ocp(load_problem("planar3-time"))
    N, n, P = ocp.structure.N, ocp.robot.n, 10
    lim = np.broadcast_to(np.asarray(ocp.problem.limits.torque, dtype=float), (n,))
    row = lim * (1 - TORQUE_HEADROOM)
    T = np.tile(0.5 * lim, (N, P + 1, 1))
    assert lowered_scale(ocp, T) is None
    T[2, :, 1] = row[1]                          # at the bound at both knots ...
    T[2, 5, 1] = 1.03 * lim[1]                   # ... and 3 % past the limit between them
    T[4, 3, 0] = -0.99 * lim[0]                  # past the rows' bound, inside the limit: kept
    scale = lowered_scale(ocp, T)
    want = np.ones((N, n))
    want[2, 1] = (row[1] - (1.03 * lim[1] - row[1])) / row[1]
    assert np.allclose(scale, want, atol=BOUND_TOL, rtol=0)
    ocp.torque_scale = scale
    T[2, 5, 1] = 3.0 * lim[1]                    # a huge bulge stops at MIN_SCALE of the rows' bound
    assert lowered_scale(ocp, T)[2, 1] == pytest.approx(MIN_SCALE, abs=BOUND_TOL)
    T[2, 5, 1] = (1.0 + 0.5 * TORQUE_REL_TOL) * lim[1]    # past the limit by what the dense check accepts
    assert lowered_scale(ocp, T) is None


def test_a_bulge_between_the_knots_is_re_solved_with_lowered_bounds(monkeypatch):
    """The generated goal's torque re-solve keeps the rows at the knots but exceeds the limit
    between them; without tightening the dense check refuses the plan, with it the plan keeps
    the limit along the path (and replays)."""
    goal = reachable_goals("spatial7-reach", BULGE_GOAL + 1, BULGE_SEED, body_margin=0.02)[BULGE_GOAL]
    over = {"goal": {"ee_position": goal}}
    seed = straight_seed(load_problem("spatial7-reach", over))     # the start the bulge was found from
    # ... with Ipopt's filter line search on the cold solver (-1: its default; the second trial
    # point accepted finds a plan that keeps the limit between the knots from this start)
    monkeypatch.setattr(solve_mod, "ACCEPT_AFTER_MAX_STEPS", -1)
    planner = Planner()                                            # its solvers built with that
    rounds = torque_limits.MAX_TIGHTENINGS
    monkeypatch.setattr(torque_limits, "MAX_TIGHTENINGS", 0)
    monkeypatch.setattr(pipeline, "RETRY_WITH_FILTER", False)
    loose = planner.plan("spatial7-reach", over, time_budget_s=BUDGET_S, warm_start=False, seed=seed)
    monkeypatch.setattr(torque_limits, "MAX_TIGHTENINGS", rounds)
    tight = planner.plan("spatial7-reach", over, time_budget_s=BUDGET_S, warm_start=False, seed=seed)
    print(f"\nspatial7 goal {np.round(goal, 3).tolist()}: rows at the knots only: "
          f"{loose.status}, peak {loose.metrics['peak_torque_ratio']:.4f}; tightened: {tight.status}, "
          f"peak {tight.metrics['peak_torque_ratio']:.4f}, {tight.extra.get('torque_resolve_tightened')}")
    assert "torque_resolve" in loose.extra
    assert loose.metrics["peak_torque_ratio"] > 1.0 + TORQUE_REL_TOL and not loose.solved
    assert tight.solved, tight.error
    assert tight.extra["torque_resolve_tightened"]["peak_torque_ratio_before"][0] > 1.0 + TORQUE_REL_TOL
    assert tight.metrics["peak_torque_ratio"] <= 1.0 + TORQUE_REL_TOL
    assert tight.verification["passed"]
