"""ffplan.planner.results.summary: the plan summary printed by ``ffplan plan`` and ``ffplan query``."""
from __future__ import annotations

import numpy as np

from ffplan.planner.results.plan import Plan
from ffplan.planner.results.summary import plan_summary


def make_plan(status="solved", error=None, metrics=None, verification=None, n=3) -> Plan:
    t = np.linspace(0.0, 2.0, n)
    q = np.zeros((n, 2))
    ee = np.tile([1.2, 0.4], (n, 1))
    return Plan(problem="planar3-reach", status=status,
                robot={"urdf": "problems/robots/planar2.urdf", "root": "planar", "ee_frame": "ee"},
                mode="free-floating", goal={"ee_position": [1.2, 0.4]}, joint_names=["j1", "j2"],
                t=t, q=q, qd=q.copy(), base=np.zeros((n, 3)), ee=ee, error=error,
                metrics=metrics or {}, verification=verification or {})


def test_solved_plan_lines():
    m = {"ipopt_status": "Solve_Succeeded", "ipopt_iterations": 17, "solve_time_s": 0.0412, "guess": "warm",
         "plan_time_s": 0.05, "ee_error_m": 1.5e-9, "base_attitude_change_rad": 2e-7, "effort": 3.25,
         "fuel": 0.5, "min_sigma_jstar": 0.12}
    v = {"passed": True, "max_ee_dev_m": 3e-6, "max_attitude_dev_rad": 1e-7, "fuel_replayed": 0.49}
    lines = plan_summary(make_plan(metrics=m, verification=v)).splitlines()
    assert lines[0] == "planar3-reach: SOLVED (free-floating, 3 knots, T = 2 s)"
    assert lines[1] == "  Ipopt Solve_Succeeded in 17 iterations, 0.0412 s (guess: warm; plan 0.05 s)"
    assert lines[2] == "  end effector [1.2, 0.4] m, goal [1.2, 0.4] m, error 1.5e-09 m"
    assert lines[3] == "  base attitude change 2e-07 rad"
    assert lines[4] == "  effort 3.25, fuel 0.5 (replayed 0.49), min sigma 0.12"
    assert lines[5] == "  replay passed: ee dev 3e-06 m, attitude dev 1e-07 rad"
    assert len(lines) == 6


def test_failed_plan_shows_the_error_and_missing_figures_as_dashes():
    p = make_plan(status="failed", error={"code": "INFEASIBLE", "message": "goal outside the PIW"},
                  metrics={"ee_error_m": float("nan"), "base_attitude_goal_error_rad": 0.1,
                           "min_obstacle_clearance_m": 0.02})
    text = plan_summary(p)
    assert text.startswith("planar3-reach: FAILED (")
    assert "  error INFEASIBLE: goal outside the PIW" in text
    assert "m, error -\n" in text and "(goal error 0.1 rad)" in text and "obstacle clearance 0.02 m" in text
    assert "replay" not in text                      # no replay figures: no replay line


def test_noise_is_zero_and_a_skipped_ipopt_says_so():
    """An attitude change at numerical noise prints as 0; a plan whose budget ran out before
    Ipopt started says "Ipopt not run" rather than "Ipopt None in 0 iterations"."""
    m = {"base_attitude_change_rad": 1.33e-31, "plan_time_s": 3.5}
    text = plan_summary(make_plan(metrics=m))
    assert "  base attitude change 0 rad" in text.splitlines()
    timeout = make_plan(status="failed", n=0, metrics={"ipopt_status": None, "ipopt_iterations": 0},
                        error={"code": "TIMEOUT", "message": "the budget ran out before Ipopt started"})
    lines = plan_summary(timeout).splitlines()
    assert "None" not in "\n".join(lines)
    assert any(ln.startswith("  Ipopt not run") for ln in lines)
    hint = [ln for ln in lines if ln.startswith("  hint:")]
    assert len(hint) == 1 and "--time-budget" in hint[0] and "solver.time_budget_s" in hint[0]


def test_skipped_diagnosis_is_reported():
    p = make_plan(status="failed", error={"code": "INFEASIBLE", "message": "local infeasibility"})
    assert "diagnosis" not in plan_summary(p)
    p.extra["diagnosis"] = {"skipped": "0.40 s of budget left < 2 s"}
    line = [ln for ln in plan_summary(p).splitlines() if "diagnosis skipped" in ln]
    assert len(line) == 1 and "0.40 s of budget left" in line[0] and "--time-budget" in line[0]
