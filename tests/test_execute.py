"""Executing plans in closed loop (ffplan.planner.sim.execute, ffplan simulate).

What the issue asks to show, each with the numbers printed:

* computed torque (H*, c*) tracking a planar3-reach plan ends within 1e-3 m
  and 1e-3 rad of the plan's end with a perfect model; with 5 % mass error
  the error is reported and stays bounded;
* coordinated control (eq. 18) of a free-flying plan drives the end effector
  and the spacecraft to their desired poses together, exponentially, at the
  rate the gains predict (fit of log|e(t)|);
* the transposed-Jacobian law (eq. 24) stalls away from the planar2-pdw goal
  at a dynamic singularity (Fig. 13) while tracking the planner's plan
  reaches it.

Plans come from the planner (ffplan.planner.planning.session.plan); a failed solve fails the test.
Ground truth: pinocchio (aba, RK4) and ffplan.planner.model.simulate.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from ffplan.planner.sim import execute as ex
from ffplan.planner.sim.joint_plans import joint_plan, quintic_knots
from ffplan.planner.model import momentum as mo
from ffplan.planner.model import simulate as sim
from ffplan.planner.cli.main import main as cli_main
from ffplan.planner.errors import InvalidRequestError, PlanFileError
from ffplan.planner.results.plan import Plan
from ffplan.planner.model.robot import get_robot
from ffplan.planner.planning.session import plan as plan_problem
from ffplan.planner.problem.loading import load_problem

TOL_END_M = 1e-3          # computed torque, perfect model: final ee vs plan end [m]
TOL_END_RAD = 1e-3        # ... final base attitude vs plan end [rad]
BOUND_5PCT_M = 1e-2       # 5 % mass error: tracking error must stay below this [m]
RATE_REL_TOL = 0.03       # fitted exponential rate vs the gains' prediction (relative)
CURVE_REL_TOL = 0.05      # |e(t)|/|e0| vs the linear error dynamics' solution (relative)
STALL_MIN_ERR_M = 0.1     # transposed Jacobian: "stalled away from the goal" means at least this far
STALL_DRIFT_M = 5e-3      # ... and moving less than this in the last second [m]
STALL_SIGMA = 0.05        # ... at a near-singular configuration: sigma_min(J*) below this (start: 0.24)
REACH_M = 1e-3            # tracking the plan reaches the goal within this [m]
SEED = 11
PLAN_BUDGET_S = 120.0     # planner wall-time budget here (the machine is shared; the default is 10 s)
TJ_RUN_S = 25.0           # transposed Jacobian: simulated time from the start [s] ...
TJ_DT = 2e-3              # ... at this step [s] (regulation to rest, not precision tracking)


def _planned(name: str):
    """The planner's plan of a shipped problem; a plan that fails its solve fails the test."""
    p = plan_problem(name, seed=0, time_budget_s=PLAN_BUDGET_S)
    assert p.status == "solved", f"{name}: plan status {p.status}: {p.error}"
    return p


@pytest.fixture(scope="module")
def reach_plan():
    p = _planned("planar3-reach")
    print(f"\nplanar3-reach plan: T = {p.t[-1]:.3g} s, {len(p.t) - 1} intervals")
    return p


@pytest.fixture(scope="module")
def quintic_plan():
    robot = get_robot("planar3")
    t, q, qd = quintic_knots([0.3, 0.8, 0.6], [-0.4, 1.4, -0.5], 2.0, 20)
    return joint_plan(robot, t, q, qd)


# ----------------------------------------------------------------------------- computed torque
def test_computed_torque_perfect_model_ends_at_plan_end(reach_plan):
    res = ex.execute(reach_plan, "computed-torque")
    m = res.metrics
    print(f"\ncomputed torque, perfect model, planar3-reach: final ee error {m['final_ee_error_m']:.3e} m, "
          f"attitude {m['final_attitude_error_rad']:.3e} rad, max tracking {m['max_ee_tracking_error_m']:.3e} m; "
          f"int |tau|^2 {m['effort_tau']:.4g} vs plan {m['plan_effort_tau']:.4g}; int |qdd|^2 {m['effort_qdd']:.4g} vs "
          f"plan {m['plan_effort_qdd']:.4g} (claimed {m['plan_effort_claimed']})")
    assert not m["diverged"]
    assert m["final_ee_error_m"] < TOL_END_M
    assert m["final_attitude_error_rad"] < TOL_END_RAD
    assert m["effort_tau"] == pytest.approx(m["plan_effort_tau"], rel=0.01)
    assert m["effort_qdd"] == pytest.approx(m["plan_effort_qdd"], rel=0.01)
    if m["plan_effort_claimed"] is not None:               # the planner's effort is int |qdd|^2 dt
        assert m["plan_effort_qdd"] == pytest.approx(m["plan_effort_claimed"], rel=0.01)


def test_computed_torque_with_5pct_mass_error_stays_bounded(reach_plan):
    perfect = ex.execute(reach_plan, "computed-torque").metrics
    runs = [ex.execute(reach_plan, "computed-torque", model_error=0.05, seed=s) for s in range(3)]
    for s, r in enumerate(runs):
        m = r.metrics
        print(f"\ncomputed torque, 5 % mass error (signs {np.round(r.model_factors, 2).tolist()}, seed {s}): "
              f"final ee error {m['final_ee_error_m']:.3e} m, attitude {m['final_attitude_error_rad']:.3e} rad, "
              f"max tracking {m['max_ee_tracking_error_m']:.3e} m / {m['max_attitude_tracking_error_rad']:.3e} rad")
        assert not m["diverged"]
        assert m["max_ee_tracking_error_m"] < BOUND_5PCT_M
    # the error comes from the model: it is larger than with the perfect model
    assert max(r.metrics["max_ee_tracking_error_m"] for r in runs) > 2 * perfect["max_ee_tracking_error_m"]
    again = ex.execute(reach_plan, "computed-torque", model_error=0.05, seed=0)
    assert again.metrics["final_ee_error_m"] == runs[0].metrics["final_ee_error_m"]     # seeded


def test_endpoint_controllers_track_the_plan(quintic_plan):
    """Resolved rate / acceleration through J* track the inertial ee path of the plan."""
    for name in ("resolved-rate", "resolved-acceleration"):
        m = ex.execute(quintic_plan, name).metrics
        print(f"\n{name}: final ee error {m['final_ee_error_m']:.2e} m, attitude {m['final_attitude_error_rad']:.2e} rad")
        assert m["final_ee_error_m"] < TOL_END_M and m["max_ee_tracking_error_m"] < TOL_END_M


def test_coordinated_on_free_floating_plan_needs_no_jets(quintic_plan):
    """Tracking a dynamically consistent free-floating plan with eq. 18, the jets stay (nearly) idle."""
    res = ex.execute(quintic_plan, "coordinated")
    m = res.metrics
    print(f"\ncoordinated on a free-floating plan: fuel {m['fuel']:.2e} (the plan needs "
          f"{m['plan_fuel_id']:.1e}); joint effort {m['effort_tau']:.4g} vs {m['plan_effort_tau']:.4g}")
    assert m["final_ee_error_m"] < 1e-4
    assert m["fuel"] < 1e-2 * m["effort_tau"]


# ----------------------------------------------------------------------------- coordinated (eq. 18)
def test_coordinated_converges_exponentially_at_the_gains_rate():
    """From an offset start, e = z_des - z obeys e'' + kd e' + kp e = 0: fit log|e(t)| and compare.

    The plan is our own free-flying joint trajectory that stays clear of the
    arm's kinematic singularity (q2 = 0, where J_z with theta_E loses rank and
    eq. 18 does not exist); the planner's planar3-edm plan crosses q2 = 0 and
    is flown in the next test.
    """
    robot = get_robot("planar3")
    t, q, qd = quintic_knots([0.6, 1.2, 0.9], [0.2, 0.9, 0.4], 2.0, 20)
    plan = joint_plan(robot, t, q, qd, mode="free-flying", problem="planar3-free-flying-quintic")
    kp, kd = 16.0, 10.0
    lam1 = (kd - np.sqrt(kd ** 2 - 4 * kp)) / 2          # slow root of s^2 + kd s + kp: 2 /s
    lam2 = (kd + np.sqrt(kd ** 2 - 4 * kp)) / 2          # fast root: 8 /s
    # start off the plan: spacecraft displaced and rotated, joints off (at rest, as the plan)
    dq = np.array([0.05, -0.04, 0.06, 0.08, -0.06, 0.05])
    res = ex.execute(plan, "coordinated", gains={"kp": kp, "kd": kd}, initial_offset=(dq, np.zeros(6)),
                     settle=2.0)
    E = res.task_error                                    # z_des - z, z = [x_E, y_E, th_E, x_S, y_S, th_S]
    e = np.linalg.norm(E, axis=1)
    t = res.t
    w = (t >= 0.5) & (t <= 3.0)
    slope = np.polyfit(t[w], np.log(e[w]), 1)[0]
    # e-dot(0) = 0, so every coordinate follows f(t) = (l2 e^{-l1 t} - l1 e^{-l2 t}) / (l2 - l1)
    f = (lam2 * np.exp(-lam1 * t) - lam1 * np.exp(-lam2 * t)) / (lam2 - lam1)
    curve = np.max(np.abs(e[t <= 3] / e[0] - f[t <= 3]) / f[t <= 3])
    i2 = int(round(2.0 / res.dt))
    dev2 = np.max(np.abs(E[i2] - f[i2] * E[0])) / (f[i2] * e[0])
    m = res.metrics
    print(f"\ncoordinated control (eq. 18), planar3 free-flying: e(0) = {np.round(E[0], 3).tolist()}; fitted "
          f"rate {-slope:.4f} /s (log|e| on t in [0.5, 3] s) vs predicted {lam1:.4f} /s (kp {kp:g}, kd {kd:g}); "
          f"max |e/e0 - f| / f = {curve:.3g}; at t = 2 s e_j = {np.round(E[i2], 5).tolist()} vs f(2) e_j(0) "
          f"(max deviation {dev2:.3g} of f(2)|e0|); end: ee {m['final_ee_error_m']:.2e} m, spacecraft attitude "
          f"{m['final_attitude_error_rad']:.2e} rad, |e| {e[-1]:.2e}")
    assert m["saturated_fraction"] == 0.0 and not m["diverged"]
    assert abs(-slope - lam1) < RATE_REL_TOL * lam1
    assert curve < CURVE_REL_TOL
    assert dev2 < CURVE_REL_TOL            # together: ee and spacecraft coordinates decay alike
    assert e[-1] < 1e-3 * e[0]
    assert m["final_ee_error_m"] < 1e-4 and m["final_attitude_error_rad"] < 1e-4


def test_coordinated_flies_the_planners_free_flying_plan():
    """planar3-edm (minimum fuel): eq. 18 tracks the plan, the jets spend what the plan says."""
    plan = _planned("planar3-edm")
    assert plan.mode == "free-flying"
    res = ex.execute(plan, "coordinated")
    m = res.metrics
    claimed = m["plan_fuel_claimed"]
    print(f"\ncoordinated on planar3-edm: final ee error {m['final_ee_error_m']:.2e} m, spacecraft "
          f"attitude {m['final_attitude_error_rad']:.2e} rad; fuel {m['fuel']:.4g} vs the plan's inverse "
          f"dynamics {m['plan_fuel_id']:.4g} (claimed {claimed}); max |tau| {m['max_abs_tau']:.3g} N m "
          f"(plan {m['plan_max_abs_tau']:.3g}); damped (near-singular J_z) steps: "
          f"{100 * m['damped_fraction']:.2g} %, min sigma(J_z) {m['min_sigma_jz']:.3g}")
    assert not m["diverged"]
    assert m["final_ee_error_m"] < TOL_END_M and m["final_attitude_error_rad"] < TOL_END_RAD
    assert m["fuel"] == pytest.approx(m["plan_fuel_id"], rel=0.03)
    if claimed is not None:
        assert m["fuel"] == pytest.approx(claimed, rel=0.03)


def test_coordinated_respects_jet_limits():
    robot = get_robot("planar3")
    t, q, qd = quintic_knots([0.6, 1.2, 0.9], [0.2, 0.9, 0.4], 2.0, 20)
    plan = joint_plan(robot, t, q, qd, mode="free-flying")
    free = ex.execute(plan, "coordinated").metrics
    res = ex.execute(plan, "coordinated", thrust_limit=1.0, jet_torque_limit=1.0)
    assert np.all(np.abs(res.wrench) <= 1.0 + 1e-15)
    assert res.metrics["saturated_fraction"] > 0
    assert res.metrics["max_ee_tracking_error_m"] > free["max_ee_tracking_error_m"]


# ----------------------------------------------------------------------------- Fig. 13
def test_transposed_jacobian_stalls_on_planar2_pdw_while_the_plan_reaches_the_goal():
    prob = load_problem("planar2-pdw")
    robot = get_robot("planar2")
    goal = np.asarray(prob.goal.ee_position, dtype=float)
    q0 = np.asarray(prob.start.q, dtype=float)
    plan = _planned("planar2-pdw")
    assert np.allclose(plan.q[0], q0)
    tj = ex.execute(plan, "transposed-jacobian", settle=TJ_RUN_S - plan.t[-1], dt=TJ_DT)
    ct = ex.execute(plan, "computed-torque")
    mt, mc = tj.metrics, ct.metrics
    s_end = mo.sigma_min(robot, tj.q[-1])
    print(f"\nplanar2-pdw goal {goal.tolist()} (start ee {np.round(plan.ee[0], 4).tolist()}, "
          f"sigma_min(J*) {mo.sigma_min(robot, q0):.3f})")
    print(f"  transposed Jacobian (eq. 24, kp 50, kd 20): ends at {np.round(tj.ee[-1], 4).tolist()}, "
          f"{mt['final_goal_error_m']:.3f} m from the goal, moved {mt['ee_drift_last_1s_m']:.2e} m in the "
          f"last 1 s, q = {np.round(tj.q[-1], 3).tolist()}, sigma_min(J*) = {s_end:.2e}, base theta "
          f"{tj.base[-1][2]:.3f} rad; joint-limit excursion {mt['max_joint_limit_violation_rad']:.3f} rad")
    print(f"  computed torque tracking the plan: ends at {np.round(ct.ee[-1], 4).tolist()}, "
          f"{mc['final_goal_error_m']:.2e} m from the goal (plan's own end {np.linalg.norm(plan.ee[-1] - goal):.2e} m),"
          f" base theta {ct.base[-1][2]:.3f} rad")
    assert mt["final_goal_error_m"] > STALL_MIN_ERR_M
    assert mt["ee_drift_last_1s_m"] < STALL_DRIFT_M
    assert s_end < STALL_SIGMA
    assert mc["final_goal_error_m"] < REACH_M
    assert mc["saturated_fraction"] == 0.0


def test_inverse_jacobian_laws_suffer_at_a_dynamic_singularity():
    """Sec. VI-G: laws built on the inverse of J* break down at a dynamic singularity; joint space does not.

    A planar2 joint path that crosses the singular curve (det J* = 0 near
    q2 = 0.3 rad at q1 = 1 rad): plain-inverse resolved acceleration and
    resolved rate ask for torque spikes (clipped at the URDF limit) and leave
    the path; computed torque with H* (which is never singular) tracks it.
    """
    robot = get_robot("planar2")
    t, q, qd = quintic_knots([1.0, 0.9], [1.0, -0.2], 2.0, 20)
    plan = joint_plan(robot, t, q, qd)
    qq = sim.hermite(t, q, qd, np.linspace(0, 2, 401))[0]
    smin = min(mo.sigma_min(robot, x) for x in qq)
    ct = ex.execute(plan, "computed-torque").metrics
    ra = ex.execute(plan, "resolved-acceleration", gains={"damping": 0.0}).metrics
    rr = ex.execute(plan, "resolved-rate", gains={"damping": 0.0}).metrics
    print(f"\nthrough a dynamic singularity (min sigma_min(J*) on the path {smin:.1e}): computed torque max "
          f"tracking {ct['max_ee_tracking_error_m']:.2e} m, max |tau| {ct['max_abs_tau']:.3g} N m; resolved "
          f"acceleration (plain J*^-1) {ra['max_ee_tracking_error_m']:.2e} m, {ra['max_abs_tau']:.3g} N m, saturated "
          f"{100 * ra['saturated_fraction']:.2g} %; resolved rate {rr['max_ee_tracking_error_m']:.2e} m, "
          f"{rr['max_abs_tau']:.3g} N m, saturated {100 * rr['saturated_fraction']:.2g} %")
    assert smin < 1e-3
    assert ct["saturated_fraction"] == 0.0 and ct["max_ee_tracking_error_m"] < 1e-4
    for m in (ra, rr):
        assert m["saturated_fraction"] > 0 and m["max_abs_tau"] == pytest.approx(robot.effort_limit.max())
        assert m["max_ee_tracking_error_m"] > 10 * ct["max_ee_tracking_error_m"]


# ----------------------------------------------------------------------------- errors and CLI
def test_execute_rejects_bad_requests(quintic_plan):
    with pytest.raises(InvalidRequestError) as e:
        ex.execute(quintic_plan, "pid")
    assert e.value.field == "controller"
    with pytest.raises(InvalidRequestError) as e:
        ex.execute(quintic_plan, model_error=1.5)
    assert e.value.field == "model_error"
    with pytest.raises(InvalidRequestError) as e:
        ex.execute(quintic_plan, gains={"kq": 1.0})
    assert e.value.field == "gains"
    ff = joint_plan(get_robot("planar3"), quintic_plan.t, quintic_plan.q, quintic_plan.qd, mode="free-flying")
    with pytest.raises(InvalidRequestError) as e:
        ex.execute(ff, "computed-torque")
    assert e.value.allowed == "coordinated"
    failed = Plan.from_dict({**quintic_plan.to_dict(), "status": "failed", "error": {"code": "INFEASIBLE"}})
    with pytest.raises(PlanFileError) as e:
        ex.execute(failed)
    assert e.value.field == "status"


def test_cli_simulate_json_plot_and_errors(tmp_path, capsys):
    robot = get_robot("planar2")
    t, q, qd = quintic_knots([0.3, 1.0], [0.9, 0.5], 1.0, 10)
    path = tmp_path / "p.json"
    joint_plan(robot, t, q, qd).save(path)
    png = tmp_path / "run.png"
    out = tmp_path / "run.json"
    rc = cli_main(["simulate", str(path), "--model-error", "0.05", "--json", "--plot", str(png),
                   "-o", str(out), "--gain", "kp=64", "--gain", "kd=16"])
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    assert d["controller"] == "computed-torque" and d["model_error"] == 0.05
    assert 0 < d["metrics"]["final_ee_error_m"] < 1e-2
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    full = json.loads(out.read_text())
    assert len(full["t"]) == 1001 and len(full["tau"][0]) == 2
    rc = cli_main(["simulate", str(path), "--controller", "transposed-jacobian", "--settle", "0.5"])
    text = capsys.readouterr().out
    assert rc == 0 and "transposed-jacobian" in text and "target" in text
    assert cli_main(["simulate", str(path), "--model-error", "2"]) == 2
    assert "model-error" in capsys.readouterr().err
    assert cli_main(["simulate", str(tmp_path / "missing.json")]) == 2
    assert cli_main(["simulate", str(path), "--gain", "kp"]) == 2
