"""ffplan.planner.problem.validation (and its field readers, ffplan.planner.problem.fields): every
problem table is checked with typed errors naming the dotted field, the value and what is allowed."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ffplan.planner.costs import WEIGHT_KEYS
from ffplan.planner.errors import FFPlanError, ProblemError, UnknownRobotError
from ffplan.planner.problem import fields
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.problem.spec import GOAL_ATT_TOL_RAD, GOAL_TOL_M, LIMIT_KINDS, SolverOptions
from ffplan.planner.problem.validation import SCHEMA, SOLVER_DEFAULTS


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

def test_wrong_vector_length():
    e = _expect(ProblemError, {"start": {"q": [0.1, 0.2]}}, "start.q")
    assert "3" in e.allowed
    _expect(ProblemError, {"goal": {"ee_position": [0.1, 0.2, 0.3]}}, "goal.ee_position")
    _expect(ProblemError, {"start": {"base": [0, 0, 0, 1]}}, "start.base")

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

def test_unknown_robot_mode_objective():
    _expect(UnknownRobotError, {"robot": "planar9"}, "robot")
    e = _expect(ProblemError, {"mode": "free-floatin"}, "mode")
    assert "free-floating" in (e.hint or "")
    _expect(ProblemError, {"objective": {"type": "energy"}}, "objective.type")
    _expect(ProblemError, {"objective": {"weights": {"efort": 1.0}}}, "objective.weights.efort")
    _expect(ProblemError, {"objective": {"weights": {"effort": -1.0}}}, "objective.weights.effort")

def test_mode_objective_consistency():
    _expect(ProblemError, {"objective": {"type": "fuel"}}, "objective.type")          # free-floating
    _expect(ProblemError, {"objective": {"type": "time"}, "horizon": {"duration": 2.0}},
            "horizon.free_time")
    _expect(ProblemError, {"goal": {"base_attitude": 0.0}}, "goal.base_attitude", name="planar3-edm")
    _expect(ProblemError, {"goal": {"ee_orientation": [0, 0, 0, 1]}}, "goal.ee_orientation")
    _expect(ProblemError, {"horizon": {"max_duration": 3.0}}, "horizon.max_duration")
    _expect(ProblemError, {"horizon": {"min_duration": 3.0, "max_duration": 2.0}},
            "horizon.min_duration", name="planar3-time")
    _expect(ProblemError, {"horizon": {"duration": 9.0}}, "horizon.duration", name="planar3-time")
    p = load_problem("planar3-time")
    assert p.horizon.free_time and p.horizon.min_duration == 0.2 and p.horizon.max_duration == 6.0

def test_duration_range_is_a_free_final_time_with_a_time_weight():
    from ffplan.planner.problem.validation import RANGE_TIME_WEIGHT
    rng = {"horizon": {"duration": {"min": 1.0, "max": 8.0}}}
    p = load_problem("planar3-reach", rng)
    hz = p.horizon
    assert hz.range and hz.free_time and (hz.min_duration, hz.max_duration) == (1.0, 8.0)
    assert hz.duration == pytest.approx(math.sqrt(8.0))           # default guess: geometric mean
    assert p.objective.weights["time"] == RANGE_TIME_WEIGHT
    q = load_problem(p.to_dict())                                   # round trip
    assert q.horizon == hz and q.objective == p.objective
    own = load_problem("planar3-reach", {"horizon": {"duration": {"min": 1.0, "max": 8.0, "guess": 2.0}},
                                         "objective": {"weights": {"time": 0.5}}})
    assert own.horizon.duration == 2.0 and own.objective.weights["time"] == 0.5
    fixed = load_problem("planar3-reach", {"horizon": {"duration": 2.0}})  # a number overrides the range
    assert not fixed.horizon.free_time and not fixed.horizon.range and "time" not in fixed.objective.weights
    for bad, field in [({"min": 2.0, "max": 1.0}, "horizon.duration.min"),
                       ({"min": 1.0}, "horizon.duration.max"),
                       ({"min": 0.0, "max": 1.0}, "horizon.duration.min"),
                       ({"min": 1.0, "max": 3.0, "guess": 5.0}, "horizon.duration.guess"),
                       ({"min": 1.0, "max": 3.0, "mx": 5.0}, "horizon.duration.mx"),
                       ({"min": "1", "max": 3.0}, "horizon.duration.min")]:
        _expect(ProblemError, {"horizon": {"duration": bad}}, field, name="planar3-edm")
    _expect(ProblemError, {"horizon": {"duration": {"min": 1.0, "max": 3.0}, "max_duration": 4.0}},
            "horizon.max_duration", name="planar3-edm")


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
    cap = {"type": "capsule", "center": [1.5, 1.5], "half_axis": [0.1, 0.0], "radius": 0.05}
    assert load_problem("planar3-reach", {"obstacles": [cap]}).obstacles[0].to_dict() == cap
    _expect(ProblemError, {"obstacles": [{**cap, "half_axis": [0.1]}]}, "obstacles[0].half_axis")
    _expect(ProblemError, {"obstacles": [{**cap, "radius": 0.0}]}, "obstacles[0].radius")
    _expect(ProblemError, {"obstacles": [{k: v for k, v in cap.items() if k != "half_axis"}]},
            "obstacles[0].half_axis")
    # the goal lies 0.02 m from the capsule's axis, inside its 0.05 m radius
    _expect(ProblemError, {"obstacles": [{**cap, "center": [g[0], g[1] + 0.02]}]}, "goal.ee_position")

def test_unit_quaternion_required():
    _expect(ProblemError, {"start": {"base": [0, 0, 0, 0, 0, 0, 2.0]}}, "start.base[3:7]",
            name="spatial7-reach")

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

def test_defaults_and_attitude_start():
    p = load_problem("planar3-reach")
    r = p.robot_model()
    assert np.allclose(p.limits.rate, r.velocity_limit)
    assert np.allclose(p.limits.torque, r.effort_limit) and p.limits.joint and p.limits.ignore == ()
    assert p.limits.torque_default and "torque" not in p.to_dict()["limits"]       # the URDF's
    assert not load_problem("planar3-reach", {"limits": {"torque": 5.0}}).limits.torque_default
    assert (p.goal.tolerance_m, p.goal.attitude_tolerance_rad) == (GOAL_TOL_M, GOAL_ATT_TOL_RAD)
    assert p.goal.base_attitude == pytest.approx(p.start.base[2])
    p = load_problem("spatial7-reach", {"start": {"base": [0, 0, 0, 0, 0, math.sin(0.2), math.cos(0.2)]}})
    assert np.allclose(p.goal.base_attitude, [0, 0, math.sin(0.2), math.cos(0.2)])

def test_scalar_and_list_limits():
    p = load_problem("planar3-reach", {"limits": {"rate": 1.5, "torque": [5, 6, 7]}})
    assert p.limits.rate.tolist() == [1.5, 1.5, 1.5] and p.limits.torque.tolist() == [5, 6, 7]
    _expect(ProblemError, {"limits": {"rate": 0.0}}, "limits.rate")
    _expect(ProblemError, {"limits": {"torque": [1, 2]}}, "limits.torque")


def test_urdf_limits_may_be_tightened_not_loosened():
    r = load_problem("planar3-reach").robot_model()
    for key, urdf, kind in (("rate", r.velocity_limit, "velocity"), ("torque", r.effort_limit, "effort")):
        over = [float(urdf[0]), 1.5 * float(urdf[1]), float(urdf[2])]
        e = _expect(ProblemError, {"limits": {key: over}}, f"limits.{key}")
        assert e.value == over[1] and f"ignore = [\"{kind}\"]" in e.hint and "URDF" in str(e)
        # the problem says so: the limit is dropped and recorded
        p = load_problem("planar3-reach", {"limits": {key: over, "ignore": [kind]}})
        assert getattr(p.limits, key).tolist() == over and p.limits.ignore == (kind,)


def test_ignored_limits_are_dropped_and_round_trip():
    p = load_problem("planar3-reach", {"limits": {"ignore": ["effort", "velocity"]}})
    assert p.limits.torque is None and np.all(np.isinf(p.limits.rate)) and p.limits.joint
    assert p.limits.ignore == ("velocity", "effort")                  # LIMIT_KINDS order
    d = p.to_dict()
    assert d["limits"]["ignore"] == ["velocity", "effort"] and "rate" not in d["limits"]
    back = load_problem(d)
    assert back.limits.ignore == p.limits.ignore and back.limits.torque is None
    # limits.joint = false is the older spelling of ignoring the position limits
    q = load_problem("planar3-reach", {"limits": {"joint": False}})
    assert q.limits.ignore == ("position",) and np.all(np.isinf(q.limits.upper))
    assert load_problem(q.to_dict()).limits.ignore == ("position",)
    _expect(ProblemError, {"limits": {"joint": True, "ignore": ["position"]}}, "limits.joint")
    _expect(ProblemError, {"limits": {"ignore": "effort"}}, "limits.ignore")
    e = _expect(ProblemError, {"limits": {"ignore": ["torque"]}}, "limits.ignore[0]")
    assert e.allowed == " | ".join(LIMIT_KINDS)


def test_goal_tolerances():
    p = load_problem("planar3-reach", {"goal": {"tolerance_m": 2e-3, "attitude_tolerance_rad": 3e-3}})
    assert (p.goal.tolerance_m, p.goal.attitude_tolerance_rad) == (2e-3, 3e-3)
    assert load_problem(p.to_dict()).goal.tolerance_m == 2e-3
    for key in ("tolerance_m", "attitude_tolerance_rad"):
        for bad in (0.0, -1e-4, "1e-4"):
            _expect(ProblemError, {"goal": {key: bad}}, f"goal.{key}")


def test_weight_keys_come_from_the_cost_table():
    e = _expect(ProblemError, {"objective": {"weights": {"jerk": 1.0}}}, "objective.weights.jerk")
    assert e.allowed == ", ".join(WEIGHT_KEYS)
    p = load_problem("planar3-reach", {"objective": {"weights": {k: 1.0 for k in WEIGHT_KEYS}}})
    assert set(p.objective.weights) == set(WEIGHT_KEYS)


def test_solver_defaults_are_the_dataclass_defaults():
    assert SOLVER_DEFAULTS == SolverOptions().__dict__
    assert SCHEMA["solver"] == tuple(SOLVER_DEFAULTS)
    assert load_problem("planar3-reach").solver == SolverOptions(
        **{**SOLVER_DEFAULTS, **{k: v for k, v in load_problem("planar3-reach").to_dict()["solver"].items()}})


def test_field_readers():
    assert fields.number(2, "x") == 2.0 and isinstance(fields.number(2, "x"), float)
    for bad in (True, "1", None, math.nan):
        with pytest.raises(ProblemError):
            fields.number(bad, "x")
    assert fields.scalar_or_vector(1.5, "r", 3).tolist() == [1.5, 1.5, 1.5]
    q = fields.unit_quaternion([0, 0, 0, 1.0005], "q")
    assert abs(np.linalg.norm(q) - 1.0) < 1e-12
    with pytest.raises(ProblemError) as ei:
        fields.string("free-floatin", "mode", ("free-floating", "free-flying"))
    assert "free-floating" in ei.value.hint


def test_start_sigma_is_computed_once_per_robot_and_start(monkeypatch):
    """The start's sigma_min (the margin check) is kept per robot and configuration: a second
    request with the same start reads it (equal to momentum's), another start computes its own,
    and a start inside the margin is refused every time."""
    from ffplan.planner.model import momentum as mo
    from ffplan.planner.problem import validation as val
    calls = []
    real = mo.sigma_min
    monkeypatch.setattr(mo, "sigma_min", lambda robot, q, **kw: calls.append(tuple(q)) or real(robot, q, **kw))
    start = [0.4321, -0.9876, 0.5555]          # a start no other test validates
    for _ in range(3):
        p = load_problem("planar3-reach", {"start": {"q": start}})
    assert len(calls) == 1
    assert val.start_sigma(p.robot_model(), p.start.q) == real(p.robot_model(), np.array(start))
    load_problem("planar3-reach", {"start": {"q": [start[0] + 0.01, start[1], start[2]]}})
    assert len(calls) == 2
    for _ in range(2):
        _expect(ProblemError, {"start": {"q": [0.0, 0.0, 0.0]}}, "start.q")
    assert calls.count((0.0, 0.0, 0.0)) <= 1
