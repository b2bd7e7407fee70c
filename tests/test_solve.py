"""ffplan.planner.ocp.solve: Ipopt options, status mapping, typed errors, wall-time budget (small
NLPs), and the early restoration on a generated spatial7 goal whose seed misses it."""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from reach_goals_util import reachable_goals

from ffplan.planner.errors import InfeasibleError, PlanTimeoutError, ResourceLimitError, SolverFailedError
from ffplan.planner.ocp import solve
from ffplan.planner.planning.session import plan

# Every ApplicationReturnStatus of Ipopt 3.14 as CasADi reports it, plus CasADi's fallback.
IPOPT_STATUSES = [
    "Solve_Succeeded", "Solved_To_Acceptable_Level", "Infeasible_Problem_Detected",
    "Search_Direction_Becomes_Too_Small", "Diverging_Iterates", "User_Requested_Stop",
    "Feasible_Point_Found", "Maximum_Iterations_Exceeded", "Restoration_Failed",
    "Error_In_Step_Computation", "Maximum_CpuTime_Exceeded", "Maximum_WallTime_Exceeded",
    "Not_Enough_Degrees_Of_Freedom", "Invalid_Problem_Definition", "Invalid_Option",
    "Invalid_Number_Detected", "Unrecoverable_Exception", "NonIpopt_Exception_Thrown",
    "Insufficient_Memory", "Internal_Error", "Unknown",
]
CODES = {"INFEASIBLE": InfeasibleError, "SOLVER_FAILED": SolverFailedError, "TIMEOUT": PlanTimeoutError,
         "RESOURCE_LIMIT": ResourceLimitError}
TOL_SAME_X = 1e-9       # the same solve but for round-off in the search directions
FAR_SEED_GOAL = (2027, 28)     # (seed, index) of a generated spatial7 goal whose straight seed misses
                              # it far (docs/benchmarks.md, the duration-range section)
FAR_SEED_ITERS = 150           # the seed solve converges within this many iterations
TOL_X = 1e-4            # Rosenbrock is flat at its optimum: tol 1e-8 on f leaves ~2e-5 in x


def test_every_status_is_mapped_explicitly():
    for st in IPOPT_STATUSES:
        assert st in solve.STATUS_MAP, st
        out = solve.map_status(st, deadline_hit=True)
        assert out == solve.CONVERGED or out in CODES, (st, out)
    assert set(solve.STATUS_MAP) == set(IPOPT_STATUSES)


def test_status_meaning():
    assert solve.map_status("Solve_Succeeded") == solve.CONVERGED
    assert solve.map_status("Infeasible_Problem_Detected") == "INFEASIBLE"
    assert solve.map_status("Maximum_WallTime_Exceeded") == "TIMEOUT"
    assert solve.map_status("Maximum_Iterations_Exceeded") == "SOLVER_FAILED"
    # Ipopt's own failed allocation: the worker's memory cap (the pool replaces the worker)
    assert solve.map_status("Insufficient_Memory") == "RESOURCE_LIMIT"
    assert isinstance(solve.error_for("RESOURCE_LIMIT", "Insufficient_Memory"), ResourceLimitError)
    # a stop we did not ask for is a failure, our deadline is a timeout
    assert solve.map_status("User_Requested_Stop", deadline_hit=False) == "SOLVER_FAILED"
    assert solve.map_status("User_Requested_Stop", deadline_hit=True) == "TIMEOUT"
    assert solve.map_status("Some_New_Status") == "SOLVER_FAILED"
    assert solve.map_status("Unknown (fatrop 1)") == "SOLVER_FAILED"


@pytest.mark.parametrize("code", sorted(CODES))
def test_error_for_is_typed(code):
    st = next(s for s in IPOPT_STATUSES if solve.STATUS_MAP[s] == code)
    err = solve.error_for(code, st)
    assert isinstance(err, CODES[code])
    assert err.code == code
    assert err.to_dict()["code"] == code and st in str(err)


def test_options_follow_design():
    o = solve.ipopt_options()
    assert o["print_time"] == 0 and o["ipopt.print_level"] == 0 and o["ipopt.sb"] == "yes"
    assert o["ipopt.mumps_scaling"] == 0 and o["ipopt.min_refinement_steps"] == 0
    assert o["ipopt.max_wall_time"] > 0
    assert "ipopt.warm_start_init_point" not in o
    assert o["ipopt.expect_infeasible_problem"] == "yes"      # the cold solver only
    w = solve.ipopt_options(warm=True)
    assert w["ipopt.warm_start_init_point"] == "yes" and w["ipopt.mumps_scaling"] == 0
    assert "ipopt.expect_infeasible_problem" not in w
    r = solve.ipopt_options(warm=True, resolve=True)       # the re-solve: multipliers, the cold barrier
    assert r["ipopt.warm_start_init_point"] == "yes" and r["ipopt.mu_init"] == o["ipopt.mu_init"]
    pushes = [k for k in r if k.startswith("ipopt.warm_start_") and k != "ipopt.warm_start_init_point"]
    assert len(pushes) == 5 and all(r[k] == solve.RESOLVE_PUSH for k in pushes)
    assert all(w[k] < solve.RESOLVE_PUSH for k in pushes)
    assert o["ipopt.accept_after_max_steps"] == solve.ACCEPT_AFTER_MAX_STEPS == 1    # the cold solver only
    assert "ipopt.accept_after_max_steps" not in w and "ipopt.accept_after_max_steps" not in r
    f = solve.ipopt_options(filter_only=True)           # the cold solver with Ipopt's own line search
    assert "ipopt.accept_after_max_steps" not in f and f == {k: v for k, v in o.items() if k != "ipopt.accept_after_max_steps"}


def _rosenbrock(extra_g=None):
    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("p", 1)
    f = (1 - x[0]) ** 2 + 100 * (x[1] - x[0] ** 2) ** 2
    g = ca.vertcat(x[0] + x[1] - p[0]) if extra_g is None else extra_g(x, p)
    return x, p, f, g


def test_converges_and_reports():
    x, p, f, g = _rosenbrock()
    S = solve.build(x, p, f, g)
    r = solve.run(S, [0.0, 0.0], [2.0], [-10, -10], [10, 10], [-math.inf], [0.0])
    assert r.converged and r.status == solve.CONVERGED and r.error is None
    assert np.allclose(r.x, [1.0, 1.0], atol=TOL_X)
    assert r.iterations > 0 and r.solve_time_s > 0
    # the same built solver serves a new parameter value
    r2 = solve.run(S, r.x, [1.0], [-10, -10], [10, 10], [0.0], [0.0])
    assert r2.converged and abs(r2.x[0] + r2.x[1] - 1.0) < TOL_X
    assert S.solves == 2


def test_no_forced_refinement_keeps_the_iterates():
    # min_refinement_steps 0 skips a refinement step Ipopt's residual test does not ask for:
    # the same iterations and the same solution as with Ipopt's default of one step
    x, p, f, g = _rosenbrock(lambda x, p: ca.vertcat(x[0] ** 2 + x[1] ** 2 - p[0], x[0] - x[1] ** 3))
    runs = {}
    for steps in (0, 1):
        S = solve.build(x, p, f, g, extra_options={"ipopt.min_refinement_steps": steps})
        runs[steps] = solve.run(S, [-1.2, 1.0], [1.5], [-10, -10], [10, 10], [-math.inf, -0.5],
                                [0.0, math.inf])
    assert runs[0].converged and runs[1].converged
    assert runs[0].iterations == runs[1].iterations
    np.testing.assert_allclose(runs[0].x, runs[1].x, rtol=0, atol=TOL_SAME_X)


def test_infeasible_is_infeasible():
    x, p, f, g = _rosenbrock(lambda x, p: ca.vertcat(x[0] ** 2 + x[1] ** 2 + p[0]))
    S = solve.build(x, p, f, g)
    r = solve.run(S, [0.5, 0.5], [1.0], [-10, -10], [10, 10], [0.0], [0.0])
    assert r.return_status == "Infeasible_Problem_Detected"
    assert r.status == "INFEASIBLE" and isinstance(r.error, InfeasibleError)


def test_iteration_limit_is_solver_failed():
    x, p, f, g = _rosenbrock()
    S = solve.build(x, p, f, g, max_iter=2)
    r = solve.run(S, [-1.5, 2.0], [2.0], [-10, -10], [10, 10], [-math.inf], [0.0])
    assert r.return_status == "Maximum_Iterations_Exceeded"
    assert r.status == "SOLVER_FAILED" and isinstance(r.error, SolverFailedError)


def test_tiny_budget_is_timeout():
    x, p, f, g = _rosenbrock()
    S = solve.build(x, p, f, g)
    r = solve.run(S, [-1.5, 2.0], [2.0], [-10, -10], [10, 10], [-math.inf], [0.0], time_budget_s=1e-9)
    assert r.return_status == "User_Requested_Stop"
    assert r.status == "TIMEOUT" and isinstance(r.error, PlanTimeoutError)
    # the deadline is per call: the next call with no budget converges
    r2 = solve.run(S, [-1.5, 2.0], [2.0], [-10, -10], [10, 10], [-math.inf], [0.0])
    assert r2.converged


def test_nan_evaluation_is_solver_failed():
    x = ca.SX.sym("x", 1)
    p = ca.SX.sym("p", 1)
    S = solve.build(x, p, ca.sqrt(x[0] - p[0]) + x[0] ** 2, ca.vertcat(x[0]))
    r = solve.run(S, [0.0], [1.0], [-10], [10], [-10], [10])
    assert not r.converged
    assert r.status == "SOLVER_FAILED" and isinstance(r.error, SolverFailedError)


def test_warm_start_multipliers_cut_iterations():
    x, p, f, g = _rosenbrock(lambda x, p: ca.vertcat(x[0] ** 2 + x[1] ** 2 - p[0]))
    S = solve.build(x, p, f, g)
    W = solve.build(x, p, f, g, warm=True)
    cold = solve.run(S, [0.0, 0.0], [0.5], [-10, -10], [10, 10], [-math.inf], [0.0])
    warm = solve.run(W, cold.x, [0.5], [-10, -10], [10, 10], [-math.inf], [0.0],
                     lam_x0=cold.lam_x, lam_g0=cold.lam_g)
    assert cold.converged and warm.converged
    print(f"cold {cold.iterations} iterations, warm (primal + dual) {warm.iterations}")
    assert warm.iterations < cold.iterations


def test_a_seed_far_from_the_goal_converges_with_early_restoration():
    """The straight seed of a generated spatial7 goal misses it far (the base turns the arm
    away); without ``expect_infeasible_problem`` Ipopt's filter line search takes more than
    FAR_SEED_ITERS tiny steps, with it the restoration phase comes early (module docstring)."""
    seed, i = FAR_SEED_GOAL
    goal = reachable_goals("spatial7-reach", i + 1, seed, body_margin=0.02)[i]
    p = plan("spatial7-reach", {"goal": {"ee_position": goal},
                                # no re-solves after it: no margin, no torque limit (the same first NLP)
                                "solver": {"initial_guess": "straight", "max_iter": FAR_SEED_ITERS,
                                           "sigma_margin": 0.0}, "limits": {"ignore": ["effort"]}},
             time_budget_s=300.0, warm_start=False)
    first = p.extra["attempts"][0]
    print(f"\nseed solve of spatial7 goal {seed}#{i}: {first['status']}, {first['iterations']} iterations")
    assert first["kind"] == "seed" and first["status"] == "Solve_Succeeded"
    assert first["iterations"] < FAR_SEED_ITERS
