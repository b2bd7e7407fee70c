"""Problem files: loading, validation with typed errors, overrides, --set, round trip, reach radii.

Ground truth for the reach checks is pinocchio (forward kinematics and CM of the robots).
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ffplan.planner.cli import main as cli
from ffplan.planner.errors import (
    FFPlanError,
    ProblemError,
    UnknownProblemError,
    UnknownRobotError,
    UnreachableGoalError,
)
from ffplan.planner.problem.problem import (
    PROBLEMS_DIR,
    Problem,
    deep_merge,
    list_problems,
    load_problem,
    parse_set,
    reach_radii,
)

SHIPPED = ["planar2-pdw", "planar3-edm", "planar3-obstacle", "planar3-reach", "planar3-time",
           "spatial6-reach", "spatial7-fuel", "spatial7-reach"]
TOL_IK_M = 1e-8          # IK residual that counts as "the goal is reachable" [m]
TOL_REACH_SAMPLED_M = 0.02   # sampled max radius may fall short of reach_radii's by at most this [m]
TOL_REACH_OVER_M = 1e-9      # ... and may never exceed it


# ------------------------------------------------------------------------------ shipped
def test_list_problems_names_and_descriptions():
    items = list_problems()
    names = [n for n, _ in items]
    print("shipped problems:", names)
    for n in SHIPPED:
        assert n in names
    for n, d in items:
        assert d and "\n" not in d, f"{n}: one-line description expected"


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_problem_loads_and_round_trips(name):
    p = load_problem(name)
    assert isinstance(p, Problem) and p.name == name
    r = p.robot_model()
    assert p.start.q.shape == (r.n,) and p.start.base.shape == (r.pose_dim,)
    assert p.goal.ee_position.shape == (r.ee_dim,)
    d = p.to_dict()
    json.dumps(d)                                  # JSON-able
    p2 = load_problem(json.loads(json.dumps(d)))
    assert p2.to_dict() == d
    assert p2.structure_key() == p.structure_key()
    hash(p.structure_key())


def _fd_jac(f, x, h=1e-7):
    f0 = f(x)
    return np.array([(f(x + h * e) - f0) / h for e in np.eye(len(x))]).T


def _dls(f, x0, lo, hi, iters=300):
    x = np.array(x0, dtype=float)
    for _ in range(iters):
        e = f(x)
        if np.linalg.norm(e) < 1e-12:
            break
        J = _fd_jac(f, x)
        x = np.clip(x - J.T @ np.linalg.solve(J @ J.T + 1e-8 * np.eye(len(e)), e), lo, hi)
    return x, float(np.linalg.norm(f(x)))


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_goal_reachable_by_ik(name):
    """Sanity check of every shipped goal with an independent IK on the pinocchio model.

    free-flying: fixed-base IK with the base at its start pose.  free-floating: the
    Virtual-Manipulator relation with the CM fixed at its start value,
    ``c0 + R(att) (p_E(q) - c(q))_base = goal``; planar robots solve for the attitude too
    (planar2-pdw needs a rotated base), spatial ones keep the start attitude.
    """
    p = load_problem(name)
    r = p.robot_model()
    g = p.goal.ee_position
    d = r.ee_dim
    rng = np.random.default_rng(0)
    b0 = np.array(p.start.base)
    if p.mode == "free-flying":
        f = lambda q: r.ee_position(b0, q) - g                           # noqa: E731
        lo, hi, x0 = r.lower, r.upper, p.start.q
    elif r.planar:
        c0 = p.start_com()[:2]

        def f(x):
            b = np.array([0.0, 0.0, x[-1]])
            qq = x[:-1]
            return r.ee_position(b, qq) - r.com(b, qq)[:2] + c0 - g
        lo = np.append(r.lower, -10.0)
        hi = np.append(r.upper, 10.0)
        x0 = np.append(p.start.q, p.start.base[2])
    else:
        c0 = p.start_com()[:3]
        f = lambda q: r.ee_position(b0, q) - r.com(b0, q)[:3] + c0 - g   # noqa: E731
        lo, hi, x0 = r.lower, r.upper, p.start.q
    best = math.inf
    for k in range(10):
        start = x0 if k == 0 else rng.uniform(lo, hi)
        _, res = _dls(f, start, lo, hi)
        best = min(best, res)
        if best < TOL_IK_M:
            break
    print(f"{name}: IK residual {best:.2e} m (d = {d})")
    assert best < TOL_IK_M


@pytest.mark.parametrize("robot_name", ["planar2", "planar3", "spatial7"])
def test_reach_radii_bound_sampled_radii(robot_name, robots):
    """reach_radii's r_max is never exceeded by sampled configurations and is close to their max."""
    from ffplan.planner.model import momentum as mo
    r = robots[robot_name]
    rmin, rmax = reach_radii(r, "cm")
    rng = np.random.default_rng(7)
    R = np.array([mo.ee_cm_distance(r, rng.uniform(r.lower, r.upper)) for _ in range(1500)])
    print(f"{robot_name}: reach about the CM [{rmin:.4f}, {rmax:.4f}] m, sampled max {R.max():.4f}")
    assert R.max() <= rmax + TOL_REACH_OVER_M
    assert R.min() >= rmin - TOL_REACH_OVER_M
    assert rmax - R.max() < TOL_REACH_SAMPLED_M


# ------------------------------------------------------------------------------ bad input
def _base(name="planar3-reach"):
    return load_problem(name).to_dict()


def _expect(exc_type, overrides, field, name="planar3-reach"):
    with pytest.raises(exc_type) as ei:
        load_problem(name, overrides)
    e = ei.value
    assert isinstance(e, FFPlanError)
    assert e.field == field, f"field {e.field!r}, expected {field!r}: {e}"
    d = e.to_dict()
    assert d["field"] == field and d["code"] == exc_type.code
    return e


def test_unknown_key_top_level_suggests():
    e = _expect(ProblemError, {"horizn": {"duration": 1.0}}, "horizn")
    assert "horizon" in (e.hint or "")


def test_unknown_nested_key_suggests_closest():
    e = _expect(ProblemError, {"horizon": {"intervalz": 30}}, "horizon.intervalz")
    assert e.hint and "horizon.intervals" in e.hint
    assert "intervals" in e.allowed


def test_bad_override_path():
    e = _expect(ProblemError, parse_set(["goal.ee_postion=[0.4,0.3]"]), "goal.ee_postion")
    assert "goal.ee_position" in (e.hint or "")


@pytest.mark.parametrize("over, field", [
    ({"horizon": {"intervals": "ten"}}, "horizon.intervals"),
    ({"horizon": {"intervals": 20.5}}, "horizon.intervals"),
    ({"horizon": {"duration": "2 s"}}, "horizon.duration"),
    ({"horizon": {"duration": True}}, "horizon.duration"),
    ({"start": {"q": "1.2, 1.6, 1.4"}}, "start.q"),
    ({"start": {"q": [1.2, "a", 1.4]}}, "start.q[1]"),
    ({"limits": {"joint": "yes"}}, "limits.joint"),
    ({"mode": 3}, "mode"),
    ({"goal": 5}, "goal"),
    ({"obstacles": {"type": "sphere"}}, "obstacles"),
])
def test_wrong_type(over, field):
    _expect(ProblemError, over, field)


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -float("inf")])
def test_nan_and_inf(value):
    _expect(ProblemError, {"goal": {"ee_position": [value, 0.3]}}, "goal.ee_position[0]")
    _expect(ProblemError, {"horizon": {"duration": value}}, "horizon.duration")


def test_nan_from_toml_set():
    over = parse_set(["start.q=[1.2, nan, 1.4]"])
    assert math.isnan(over["start"]["q"][1])
    _expect(ProblemError, over, "start.q[1]")


def test_wrong_vector_length():
    e = _expect(ProblemError, {"start": {"q": [0.1, 0.2]}}, "start.q")
    assert "3" in e.allowed
    _expect(ProblemError, {"goal": {"ee_position": [0.1, 0.2, 0.3]}}, "goal.ee_position")
    _expect(ProblemError, {"start": {"base": [0, 0, 0, 1]}}, "start.base")


def test_goal_beyond_reach():
    e = _expect(UnreachableGoalError, {"goal": {"ee_position": [5.0, 0.0]}}, "goal.ee_position")
    print("beyond reach:", e)
    assert e.code == "UNREACHABLE_GOAL"


def test_goal_beyond_reach_free_flying_uses_mount():
    # 2.2 m from the mount at (0.5, 0): beyond the 2.1 m of arm, although < r_max about the CM
    _expect(UnreachableGoalError, {"goal": {"ee_position": [2.7, 0.0]}}, "goal.ee_position",
            name="planar3-edm")


def test_start_outside_joint_limits():
    e = _expect(ProblemError, {"start": {"q": [1.2, 3.1, 1.4]}}, "start.q[1]")
    assert "2.96706" in e.allowed
    # allowed with limits.joint = false (and then the goal check uses the full circle)
    p = load_problem("planar3-reach", {"start": {"q": [1.2, 3.1, 1.4]}, "limits": {"joint": False},
                                       "solver": {"sigma_margin": 0.0}})
    assert not p.limits.joint and np.isinf(p.limits.upper).all()


@pytest.mark.parametrize("duration", [0.0, -1.0])
def test_zero_or_negative_duration(duration):
    _expect(ProblemError, {"horizon": {"duration": duration}}, "horizon.duration")


@pytest.mark.parametrize("n", [0, -5])
def test_zero_or_negative_intervals(n):
    _expect(ProblemError, {"horizon": {"intervals": n}}, "horizon.intervals")


def test_unknown_problem_name_lists_known():
    with pytest.raises(UnknownProblemError) as ei:
        load_problem("planar3-rech")
    e = ei.value
    assert e.field == "problem" and e.code == "UNKNOWN_PROBLEM"
    for n in SHIPPED:
        assert n in e.allowed
    assert "planar3-reach" in (e.hint or "")
    with pytest.raises(UnknownProblemError):
        load_problem("no/such/file.toml")


def test_unknown_robot_mode_objective():
    _expect(UnknownRobotError, {"robot": "planar9"}, "robot")
    e = _expect(ProblemError, {"mode": "free-floatin"}, "mode")
    assert "free-floating" in (e.hint or "")
    _expect(ProblemError, {"objective": {"type": "energy"}}, "objective.type")
    _expect(ProblemError, {"objective": {"weights": {"efort": 1.0}}}, "objective.weights.efort")
    _expect(ProblemError, {"objective": {"weights": {"effort": -1.0}}}, "objective.weights.effort")


def test_mode_objective_consistency():
    _expect(ProblemError, {"objective": {"type": "fuel"}}, "objective.type")          # free-floating
    _expect(ProblemError, {"objective": {"type": "time"}}, "horizon.free_time")
    _expect(ProblemError, {"goal": {"base_attitude": 0.0}}, "goal.base_attitude", name="planar3-edm")
    _expect(ProblemError, {"goal": {"ee_orientation": [0, 0, 0, 1]}}, "goal.ee_orientation")
    _expect(ProblemError, {"horizon": {"max_duration": 3.0}}, "horizon.max_duration")
    _expect(ProblemError, {"horizon": {"min_duration": 3.0, "max_duration": 2.0}},
            "horizon.min_duration", name="planar3-time")
    _expect(ProblemError, {"horizon": {"duration": 9.0}}, "horizon.duration", name="planar3-time")
    p = load_problem("planar3-time")
    assert p.horizon.free_time and p.horizon.min_duration == 0.2 and p.horizon.max_duration == 6.0


def test_start_inside_singularity_margin():
    # q = 0 (arm stretched) is a dynamic singularity: sigma_min(J*) = 0
    e = _expect(ProblemError, {"start": {"q": [0.0, 0.0, 0.0]}}, "start.q")
    assert "sigma" in str(e)


def test_obstacle_errors():
    _expect(ProblemError, {"obstacles": [{"type": "cone", "center": [0, 0], "radius": 1}]},
            "obstacles[0].type")
    _expect(ProblemError, {"obstacles": [{"type": "sphere", "center": [0, 0, 0], "radius": 0.1}]},
            "obstacles[0].center")
    _expect(ProblemError, {"obstacles": [{"type": "sphere", "center": [1, 1], "radius": -0.1}]},
            "obstacles[0].radius")
    _expect(ProblemError, {"obstacles": [{"type": "box", "center": [1, 1], "radius": 0.1}]},
            "obstacles[0].radius")
    g = load_problem("planar3-reach").goal.ee_position.tolist()
    _expect(ProblemError, {"obstacles": [{"type": "box", "center": g, "half_extents": [0.05, 0.05]}]},
            "goal.ee_position")


def test_unit_quaternion_required():
    _expect(ProblemError, {"start": {"base": [0, 0, 0, 0, 0, 0, 2.0]}}, "start.base[3:7]",
            name="spatial7-reach")


def test_toml_syntax_error(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text('name = "x"\nrobot = planar3\n')
    with pytest.raises(ProblemError) as ei:
        load_problem(f)
    assert ei.value.field == "file"


def test_missing_sections():
    d = _base()
    del d["goal"]
    with pytest.raises(ProblemError) as ei:
        load_problem(d)
    assert ei.value.field == "goal"
    d = _base()
    del d["horizon"]["duration"]
    with pytest.raises(ProblemError) as ei:
        load_problem(d)
    assert ei.value.field == "horizon.duration"


# ------------------------------------------------------------------------------ good input
def test_path_and_robot_table(tmp_path):
    text = (PROBLEMS_DIR / "planar3-reach.toml").read_text()
    text = text.replace('robot = "planar3"', 'robot = { urdf = "problems/robots/planar3.urdf", '
                                             'root = "planar", ee_frame = "ee" }')
    f = tmp_path / "mine.toml"
    f.write_text(text.replace('name = "planar3-reach"\n', ""))
    p = load_problem(str(f))
    assert p.name == "mine" and isinstance(p.robot, dict) and p.source == str(f)
    ref = load_problem("planar3-reach")
    assert np.allclose(p.goal.ee_position, ref.goal.ee_position)
    assert p.robot_model().n == 3
    d = p.to_dict()
    assert d["robot"]["urdf"] == "problems/robots/planar3.urdf"
    assert load_problem(d).to_dict() == d
    # the table's key differs from the shipped name's but is stable
    assert p.structure_key() == load_problem(d).structure_key()


def test_defaults_and_attitude_start():
    p = load_problem("planar3-reach")
    r = p.robot_model()
    assert np.allclose(p.limits.rate, r.velocity_limit)
    assert p.limits.torque is None and p.limits.joint
    assert p.goal.base_attitude == pytest.approx(p.start.base[2])
    p = load_problem("spatial7-reach", {"start": {"base": [0, 0, 0, 0, 0, math.sin(0.2), math.cos(0.2)]}})
    assert np.allclose(p.goal.base_attitude, [0, 0, math.sin(0.2), math.cos(0.2)])


def test_scalar_and_list_limits():
    p = load_problem("planar3-reach", {"limits": {"rate": 1.5, "torque": [5, 6, 7]}})
    assert p.limits.rate.tolist() == [1.5, 1.5, 1.5] and p.limits.torque.tolist() == [5, 6, 7]
    _expect(ProblemError, {"limits": {"rate": 0.0}}, "limits.rate")
    _expect(ProblemError, {"limits": {"torque": [1, 2]}}, "limits.torque")


def test_structure_key_separates_shape_from_values():
    p = load_problem("planar3-reach")
    same = load_problem("planar3-reach", {"goal": {"ee_position": [0.3, 0.4]},
                                          "start": {"q": [1.1, 1.7, 1.3]}})
    assert same.structure_key() == p.structure_key()
    for over in ({"horizon": {"intervals": 30}}, {"objective": {"type": "attitude"}},
                 {"limits": {"torque": 5.0}},
                 {"obstacles": [{"type": "sphere", "center": [1.5, 1.5], "radius": 0.1}]}):
        assert load_problem("planar3-reach", over).structure_key() != p.structure_key(), over


def test_deep_merge_semantics():
    base = {"a": {"b": 1, "c": [1, 2]}, "d": 1}
    over = {"a": {"c": [3]}, "e": {"f": 2}}
    out = deep_merge(base, over)
    assert out == {"a": {"b": 1, "c": [3]}, "d": 1, "e": {"f": 2}}
    assert base == {"a": {"b": 1, "c": [1, 2]}, "d": 1}          # inputs untouched
    assert deep_merge(base, None) == base
    with pytest.raises(ProblemError):
        deep_merge(base, [1, 2])


def test_parse_set_values():
    d = parse_set(["goal.ee_position=[1.2,0.4]", "horizon.intervals=30", "horizon.duration=2.5",
                   "limits.joint=false", "name=my problem", "solver.initial_guess='straight'",
                   "objective.weights={effort = 1.0, rate = 0.5}", "horizon.free_time=true"])
    assert d == {"goal": {"ee_position": [1.2, 0.4]},
                 "horizon": {"intervals": 30, "duration": 2.5, "free_time": True},
                 "limits": {"joint": False}, "name": "my problem",
                 "solver": {"initial_guess": "straight"},
                 "objective": {"weights": {"effort": 1.0, "rate": 0.5}}}
    assert isinstance(d["horizon"]["intervals"], int)
    for bad in (["goal.ee_position"], ["=3"], ["a..b=1"], [""]):
        with pytest.raises(ProblemError) as ei:
            parse_set(bad)
        assert ei.value.field == "--set"
    with pytest.raises(ProblemError):
        parse_set(["horizon=3", "horizon.intervals=4"])


def test_set_overrides_apply():
    p = load_problem("planar3-reach", parse_set(["goal.ee_position=[0.3,0.4]", "horizon.intervals=30"]))
    assert p.goal.ee_position.tolist() == [0.3, 0.4] and p.horizon.intervals == 30


def test_cli_problems(capsys):
    assert cli.main(["problems", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [e["name"] for e in out] == sorted(e["name"] for e in out)
    assert set(SHIPPED) <= {e["name"] for e in out}
    assert all(e["description"] and e["mode"] in ("free-floating", "free-flying") for e in out)
    assert cli.main(["problems"]) == 0
    assert "planar3-reach" in capsys.readouterr().out
    assert cli.main(["problems", "--show", "planar3-reach", "--set", "goal.ee_postion=[1,2]"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "INVALID_PROBLEM" in err[0] and "goal.ee_postion" in err[0]


def test_planar2_pdw_goal_in_pdw_and_missed_by_transposed_jacobian():
    """The shipped planar2-pdw goal lies in the PDW (ffplan.planner.analysis.singularity) and the transposed
    generalized-Jacobian controller of eq. 24, simulated with pinocchio (torque level, 20 s),
    stalls at a dynamic singularity away from it (paper Fig. 13)."""
    from ffplan.planner.model import momentum as mo
    from ffplan.planner.sim.control import TransposedJacobian
    from ffplan.planner.model.simulate import torque_driven
    from ffplan.planner.analysis.singularity import analyze_workspace
    p = load_problem("planar2-pdw")
    r = p.robot_model()
    c0 = p.start_com()[:2]
    ws = analyze_workspace(r, joint_range="limits")
    Rg = float(np.linalg.norm(p.goal.ee_position - c0))
    assert any(a <= Rg <= b for a, b in ws.pdw_intervals), (Rg, ws.pdw_intervals)
    assert ws.in_piw(robot_ee := r.ee_position(p.start.base, p.start.q), com=p.start_com())
    ctrl = TransposedJacobian(r, p.goal.ee_position, kp=50.0, kd=20.0)
    res = torque_driven(r, r.qfull(p.start.base, p.start.q), np.zeros(r.model.nv), ctrl, 20.0, dt=4e-3)
    b, q = r.split(res.qfull[-1])
    ee = r.ee_position(b, q)
    miss = float(np.linalg.norm(ee - p.goal.ee_position))
    sig = mo.sigma_min_jstar(r, q)
    print(f"planar2-pdw: start ee {np.round(robot_ee, 3)}, goal {p.goal.ee_position} (R = {Rg:.3f} m, "
          f"PDW {ws.pdw_intervals}); transposed Jacobian ends at {np.round(ee, 3)}, "
          f"{miss:.3f} m away, sigma_min(J*) = {sig:.2e}, |v| = {np.linalg.norm(res.v[-1]):.2e}")
    assert miss > 0.2 and sig < 0.01
