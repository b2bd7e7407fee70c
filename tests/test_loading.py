"""ffplan.planner.problem.loading: the shipped problems, paths and inline tables, overrides
(deep_merge, --set), TOML errors, the ``ffplan problems`` command, and the shipped planar2-pdw
goal (in the PDW, Fig. 13).

Ground truth for the physics check is pinocchio (the torque-level simulation of the robot).
"""
from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest

from ffplan.planner.analysis.piw import analyze_workspace
from ffplan.planner.cli import main as cli
from ffplan.planner.errors import ProblemError, UnknownProblemError
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import PROBLEMS_DIR
from ffplan.planner.model.simulate import torque_driven
from ffplan.planner.problem.loading import deep_merge, list_problems, load_problem, parse_set, read_toml
from ffplan.planner.problem.spec import Problem
from ffplan.planner.sim.control import TransposedJacobian

SHIPPED = ["planar2-pdw", "planar3-edm", "planar3-obstacle", "planar3-reach", "planar3-time",
           "spatial6-reach", "spatial7-fuel", "spatial7-reach"]
PDW_MISS_M = 0.2          # the transposed-Jacobian controller stalls at least this far from the goal [m]
PDW_SIGMA = 0.01          # ... at a configuration with sigma_min(J*) below this [m/rad]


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

def test_toml_syntax_error(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text('name = "x"\nrobot = planar3\n')
    with pytest.raises(ProblemError) as ei:
        load_problem(f)
    assert ei.value.field == "file"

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


def test_bad_override_path():
    with pytest.raises(ProblemError) as ei:
        load_problem("planar3-reach", parse_set(["goal.ee_postion=[0.4,0.3]"]))
    assert ei.value.field == "goal.ee_postion" and "goal.ee_position" in (ei.value.hint or "")


def test_nan_from_toml_set():
    over = parse_set(["start.q=[1.2, nan, 1.4]"])
    assert math.isnan(over["start"]["q"][1])
    with pytest.raises(ProblemError) as ei:
        load_problem("planar3-reach", over)
    assert ei.value.field == "start.q[1]"


def test_problem_spec_is_revalidated():
    p = load_problem("planar3-reach")
    again = load_problem(p, {"horizon": {"intervals": 12}})
    assert again.horizon.intervals == 12 and again.source == p.source
    with pytest.raises(ProblemError) as ei:
        load_problem(3.5)
    assert ei.value.field == "problem"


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
    sig = mo.sigma_min(r, q)
    print(f"planar2-pdw: start ee {np.round(robot_ee, 3)}, goal {p.goal.ee_position} (R = {Rg:.3f} m, "
          f"PDW {ws.pdw_intervals}); transposed Jacobian ends at {np.round(ee, 3)}, "
          f"{miss:.3f} m away, sigma_min(J*) = {sig:.2e}, |v| = {np.linalg.norm(res.v[-1]):.2e}")
    assert miss > PDW_MISS_M and sig < PDW_SIGMA


def test_parsed_file_memo_is_not_changed_by_requests():
    """A shipped problem's parsed table is kept between requests (read_toml's memo) but never
    changed by them: after overrides, and after a caller changes the table read_toml returned,
    a load equals the file parsed independently (tomllib) and validated."""
    path = PROBLEMS_DIR / "planar3-reach.toml"
    with open(path, "rb") as f:
        ref = tomllib.load(f)
    first = load_problem("planar3-reach").to_dict()
    load_problem("planar3-reach", {"goal": {"ee_position": [1.1, 0.2]}, "solver": {"seed": 7},
                                   "horizon": {"intervals": 12}, "name": "other"})
    mine = read_toml(path)
    assert mine == ref
    mine["goal"]["ee_position"][0] = 99.0
    mine["horizon"]["intervals"] = 3
    mine.pop("solver", None)
    assert read_toml(path) == ref
    again = load_problem("planar3-reach")
    assert again.to_dict() == first and again.name == ref.get("name", "planar3-reach")
    assert again.goal.ee_position.tolist() == ref["goal"]["ee_position"]
