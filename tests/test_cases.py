"""Case sets: stable ids, random reachable goals, grids, JSON Lines with per-line errors.

Ground truth for "reachable": pinocchio, through ffplan.planner.model.simulate.free_floating (zero-momentum
base motion, RK4) — the sampled goal must be where the arm's end effector is, relative to the
fixed system CM, once the base attitude is back at its start value.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from ffplan.planner.batch import cases as C
from ffplan.planner.model import simulate
from ffplan.planner.cli.main import main as cli_main
from ffplan.planner.errors import FFPlanError, InvalidRequestError, ProblemError
from ffplan.planner.problem.problem import PROBLEMS_DIR, load_problem
from ffplan.planner.model.robot import get_robot

TOL_SIM = 1e-6      # [m] RK4 free-floating replay vs the VM/CM relation
TOL_FK = 1e-12      # [m] pure kinematics (same formula, other frame)
SEED = 7


# ------------------------------------------------------------------------------------------------
# ids
# ------------------------------------------------------------------------------------------------
def test_case_id_is_stable_and_canonical():
    a = C.case_id("planar3-reach", {"goal": {"ee_position": [1, 0]}, "horizon": {"duration": 2}})
    b = C.case_id("planar3-reach", {"horizon": {"duration": 2.0}, "goal": {"ee_position": [1.0, 0.0]}})
    assert a == b                                # key order and int/float spelling do not matter
    assert a.startswith("planar3-reach-") and len(a.rsplit("-", 1)[1]) == 12
    assert C.case_id("planar3-reach", {"goal": {"ee_position": [1.0, 1e-9]}}) != a
    assert C.case_id("planar3-edm", {"goal": {"ee_position": [1, 0]}, "horizon": {"duration": 2}}) != a
    assert C.case_id("planar3-reach") == C.case_id("planar3-reach", {})
    # the hash is a pure function of the inputs: same value in another process
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-c", "from ffplan.planner.batch.cases import case_id; print(case_id("
                          "'planar3-reach', {'goal': {'ee_position': [1, 0]}, 'horizon': {'duration': 2}}))"],
                         capture_output=True, text=True, check=True).stdout.strip()
    assert out == a


def test_case_id_of_problem_file_follows_content_not_location(tmp_path):
    src = PROBLEMS_DIR / "planar3-reach.toml"
    p1 = tmp_path / "a" / "mine.toml"
    p2 = tmp_path / "b" / "mine.toml"
    p1.parent.mkdir()
    p2.parent.mkdir()
    shutil.copy(src, p1)
    shutil.copy(src, p2)
    assert C.case_id(str(p1)) == C.case_id(str(p2))
    p2.write_text(src.read_text().replace("duration = 2.0", "duration = 2.5"))
    assert C.case_id(str(p1)) != C.case_id(str(p2))
    assert C.case_id(str(p1)).startswith("mine-")
    with pytest.raises(InvalidRequestError) as ei:
        C.case_id(str(tmp_path / "missing.toml"))
    assert ei.value.field == "problem"


def test_inline_problem_id_and_slug():
    d = load_problem("planar3-reach").to_dict()
    assert C.case_id(d) == C.case_id(json.loads(json.dumps(d)))
    assert C.case_id(d).startswith("planar3-reach-")
    assert C.problem_slug({"robot": "planar3"}) == "inline"
    assert C.problem_slug("../x/../my problem!.toml") == "my_problem"


# ------------------------------------------------------------------------------------------------
# random cases
# ------------------------------------------------------------------------------------------------
def _final_state(robot, base0, q0, q1, T=2.0, N=20):
    """Free-floating straight joint motion q0 -> q1 (half-sine rate), replayed with pinocchio."""
    t = np.linspace(0.0, T, N + 1)
    s = 0.5 - 0.5 * np.cos(np.pi * t / T)
    sd = 0.5 * np.pi / T * np.sin(np.pi * t / T)
    q = q0 + np.outer(s, q1 - q0)
    qd = np.outer(sd, q1 - q0)
    sim = simulate.free_floating(robot, t, q, qd, base0, substeps=40)
    return sim.base[-1], sim.ee[-1], sim.com[-1]


def test_random_goals_are_reached_with_the_base_attitude_restored_planar():
    prob = load_problem("planar3-reach")
    robot = prob.robot_model()
    base0, q0 = np.asarray(prob.start.base), np.asarray(prob.start.q)
    c0 = robot.com(base0, q0)[:2]
    cases = C.random_cases("planar3-reach", 6, SEED)
    assert len(cases) == 6 and len({c.id for c in cases}) == 6
    for c in cases:
        goal = np.asarray(c.overrides["goal"]["ee_position"])
        q1 = np.asarray(c.meta["q_sample"])
        assert np.all(q1 >= robot.lower) and np.all(q1 <= robot.upper)
        baseT, eeT, comT = _final_state(robot, base0, q0, q1)
        assert np.linalg.norm(comT[:2] - c0) < TOL_SIM             # momentum conservation: CM fixed
        dth = base0[2] - baseT[2]                                  # rotate the base back to theta0
        Rm = np.array([[np.cos(dth), -np.sin(dth)], [np.sin(dth), np.cos(dth)]])
        assert np.linalg.norm(c0 + Rm @ (eeT - c0) - goal) < TOL_SIM
        assert abs(np.linalg.norm(goal - c0) - c.meta["radius_m"]) < TOL_FK
        load_problem("planar3-reach", c.overrides)                  # every goal validates


def test_random_goals_spatial_free_floating():
    prob = load_problem("spatial6-reach")
    robot = prob.robot_model()
    base0, q0 = np.asarray(prob.start.base), np.asarray(prob.start.q)
    c0 = robot.com(base0, q0)
    cases = C.random_cases("spatial6-reach", 2, SEED)
    for c in cases:
        goal = np.asarray(c.overrides["goal"]["ee_position"])
        assert goal.shape == (3,)
        baseT, eeT, comT = _final_state(robot, base0, q0, np.asarray(c.meta["q_sample"]))
        assert np.linalg.norm(comT - c0) < TOL_SIM
        R0, RT = robot.base_rotation(base0), robot.base_rotation(baseT)
        assert np.linalg.norm(c0 + R0 @ RT.T @ (eeT - c0) - goal) < TOL_SIM


def test_random_goals_free_flying_hold_the_base():
    prob = load_problem("planar3-edm")
    assert prob.mode == "free-flying"
    robot = prob.robot_model()
    base0 = np.asarray(prob.start.base)
    for c in C.random_cases("planar3-edm", 4, SEED):
        goal = np.asarray(c.overrides["goal"]["ee_position"])
        assert np.linalg.norm(robot.ee_position(base0, np.asarray(c.meta["q_sample"])) - goal) < TOL_FK


def test_random_cases_seeded_and_min_distance():
    a = C.random_cases("planar3-reach", 8, 1)
    b = C.random_cases("planar3-reach", 8, 1)
    c = C.random_cases("planar3-reach", 8, 2)
    assert [x.id for x in a] == [x.id for x in b]
    assert not set(x.id for x in a) & set(x.id for x in c)
    prob = load_problem("planar3-reach")
    robot = prob.robot_model()
    p0 = robot.ee_position(prob.start.base, prob.start.q)
    far = C.random_cases("planar3-reach", 10, 3, min_distance=0.8)
    assert all(np.linalg.norm(np.asarray(x.overrides["goal"]["ee_position"]) - p0) >= 0.8 for x in far)
    for bad in (0, -3, 2.5, True):
        with pytest.raises(InvalidRequestError):
            C.random_cases("planar3-reach", bad, 1)
    with pytest.raises(FFPlanError) as ei:
        C.random_cases("planar3-nope", 2, 1)
    assert ei.value.code == "UNKNOWN_PROBLEM"


def test_random_cases_in_piw():
    from ffplan.planner.analysis import singularity
    prob = load_problem("planar3-reach")
    robot = prob.robot_model()
    c0 = robot.com(prob.start.base, prob.start.q)
    if hasattr(singularity, "planning_piw"):
        ws = singularity.planning_piw(robot, prob.limits.joint)   # the PIW the seeds and the OCP use
    else:
        ws = singularity.analyze_workspace(robot)
    inside = C.random_cases("planar3-reach", 10, SEED, in_piw=True)
    for c in inside:
        R = np.linalg.norm(np.asarray(c.overrides["goal"]["ee_position"]) - c0[:2])
        assert any(lo <= R <= hi for lo, hi in ws.piw_intervals), R      # radius in a PIW interval
        assert c.meta["in_piw"] is True
    plain = C.random_cases("planar3-reach", 30, SEED)
    outside = [c for c in plain if not ws.in_piw(c.overrides["goal"]["ee_position"], com=c0)]
    assert outside, "the PIW filter must reject some of the unfiltered goals"


# ------------------------------------------------------------------------------------------------
# grids
# ------------------------------------------------------------------------------------------------
def test_grid_product_and_errors():
    cs = C.grid_cases("planar3-reach", ["goal.ee_position", "horizon.duration"],
                      [[[0.5, 0.3], [0.6, 0.3], [0.6, 0.4]], [2.0, 3.0]])
    assert len(cs) == 6 and len({c.id for c in cs}) == 6
    assert cs[0].overrides == {"goal": {"ee_position": [0.5, 0.3]}, "horizon": {"duration": 2.0}}
    assert cs[1].overrides == {"goal": {"ee_position": [0.5, 0.3]}, "horizon": {"duration": 3.0}}
    assert cs[5].overrides["goal"]["ee_position"] == [0.6, 0.4]
    one = C.grid_cases("planar3-reach", "goal.ee_position", [[0.5, 0.3]], base_overrides={"horizon": {"intervals": 30}})
    assert one[0].overrides == {"horizon": {"intervals": 30}, "goal": {"ee_position": [0.5, 0.3]}}
    with pytest.raises(ProblemError) as ei:
        C.grid_cases("planar3-reach", "goal.ee_position", [[0.5, 0.3], [0.5, 0.3, 0.1]])
    assert ei.value.field == "goal.ee_position" and "grid value" in str(ei.value)
    with pytest.raises(InvalidRequestError):
        C.grid_cases("planar3-reach", "goal.ee_position", [])
    with pytest.raises(InvalidRequestError):
        C.grid_cases("planar3-reach", "goal..x", [1])
    with pytest.raises(InvalidRequestError):
        C.grid_cases("planar3-reach", ["a.b", "c.d"], [[1]])


# ------------------------------------------------------------------------------------------------
# JSON Lines
# ------------------------------------------------------------------------------------------------
def _bad_lines_file(tmp_path: Path) -> tuple[Path, dict, list]:
    good = C.random_cases("planar3-reach", 3, SEED)
    (tmp_path / "sub").mkdir()
    shutil.copy(PROBLEMS_DIR / "planar3-reach.toml", tmp_path / "sub" / "local.toml")
    lines = [
        json.dumps(good[0].to_line()),                                         # 1 good
        "not json at all",                                                     # 2
        "",                                                                    # 3 blank (skipped)
        "# a comment",                                                         # 4 skipped
        json.dumps([1, 2]),                                                    # 5 not an object
        json.dumps({"problem": "planar3-reach", "overides": {}}),              # 6 unknown key
        json.dumps({"overrides": {}}),                                         # 7 no problem
        json.dumps({"problem": "planar3-nope"}),                               # 8 unknown problem
        json.dumps({"problem": "planar3-reach", "overrides": {"goal": {"ee_position": [1, 2, 3]}}}),  # 9
        '{"problem": "planar3-reach", "overrides": {"goal": {"ee_position": [NaN, 0]}}}',             # 10
        json.dumps({"problem": "planar3-reach", "overrides": [1]}),            # 11 overrides not an object
        json.dumps({**good[1].to_line(), "id": "planar3-reach-000000000000"}),  # 12 id mismatch
        json.dumps(good[1].to_line()),                                         # 13 good
        json.dumps({"problem": "sub/local.toml", "overrides": good[2].overrides}),  # 14 good, relative path
        json.dumps({"problem": "missing/x.toml"}),                             # 15 file not found
        '{"problem": "planar3-reach", "overrides": {"goal": ',                 # 16 truncated
    ]
    raw = ("\n".join(lines) + "\n").encode() + b'{"problem": "\xff"}\n'       # 17 not UTF-8
    raw += ("[" * 100000 + "]" * 100000 + "\n").encode()                       # 18 hostile nesting
    p = tmp_path / "cases.jsonl"
    p.write_bytes(raw)
    expect = {2: "INVALID_REQUEST", 5: "INVALID_REQUEST", 6: "INVALID_REQUEST", 7: "INVALID_REQUEST",
              8: "UNKNOWN_PROBLEM", 9: "INVALID_PROBLEM", 10: "INVALID_REQUEST", 11: "INVALID_REQUEST",
              12: "INVALID_REQUEST", 15: "INVALID_REQUEST", 16: "INVALID_REQUEST", 17: "INVALID_REQUEST",
              18: "INVALID_REQUEST"}
    return p, expect, good


def _validate(case):
    try:
        load_problem(case.problem, case.overrides)
    except FFPlanError as exc:
        if exc.code in ("INVALID_PROBLEM", "UNKNOWN_PROBLEM", "INVALID_REQUEST"):
            raise


def test_read_case_file_reports_each_bad_line_and_keeps_the_rest(tmp_path):
    p, expect, good = _bad_lines_file(tmp_path)
    cases, errors = C.read_case_file(p, validate=_validate)
    assert {e.line: e.code for e in errors} == expect
    why = {e.line: e.reason for e in errors}
    assert "not JSON" in why[2] and "object" in why[5] and "overides" in why[6] and "no problem" in why[7]
    assert "planar3-nope" in why[8] and "goal.ee_position" in why[9] and "non-finite" in why[10]
    assert "id does not match" in why[12] and "not found" in why[15] and "UTF-8" in why[17]
    assert "nested too deeply" in why[18]
    assert [c.source for c in cases] == ["cases.jsonl:1", "cases.jsonl:13", "cases.jsonl:14"]
    assert cases[0].id == good[0].id and cases[1].id == good[1].id
    assert cases[2].problem == str((tmp_path / "sub" / "local.toml").resolve())
    assert all(str(e).startswith(f"{p}:{e.line}: ") for e in errors)


def test_case_file_round_trip(tmp_path):
    cs = C.random_cases("planar3-reach", 5, SEED) + C.grid_cases("planar3-reach", "horizon.duration", [2.0, 2.5])
    p = tmp_path / "rt.jsonl"
    text = C.write_case_file(p, cs)
    assert p.read_text() == text and len(text.splitlines()) == 7
    back, errs = C.read_case_file(p, validate=_validate)
    assert not errs
    assert [c.id for c in back] == [c.id for c in cs]
    assert [c.overrides for c in back] == [c.overrides for c in cs]
    assert back[0].meta["q_sample"] == cs[0].meta["q_sample"]
    assert not list(tmp_path.glob(".*.tmp"))
    with pytest.raises(InvalidRequestError):
        C.read_case_file(tmp_path / "nope.jsonl")


# ------------------------------------------------------------------------------------------------
# CLI
# ------------------------------------------------------------------------------------------------
def test_cli_cases_random_and_grid(tmp_path, capsys):
    out = tmp_path / "r.jsonl"
    assert cli_main(["cases", "random", "--problem", "planar3-reach", "--n", "4", "--seed", "3", "-o", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert len(lines) == 4
    assert [json.loads(x)["id"] for x in lines] == [c.id for c in C.random_cases("planar3-reach", 4, 3)]
    assert cli_main(["cases", "grid", "--problem", "planar3-reach", "--key", "goal.ee_position",
                     "--values", "[[0.5,0.3],[0.6,0.3]]", "--set", "horizon.intervals=30"]) == 0
    got = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [g["overrides"] for g in got] == [{"horizon": {"intervals": 30}, "goal": {"ee_position": [0.5, 0.3]}},
                                              {"horizon": {"intervals": 30}, "goal": {"ee_position": [0.6, 0.3]}}]
    assert cli_main(["cases", "grid", "--problem", "planar3-reach", "--key", "goal.ee_position",
                     "--values", "[[0.5,0.3"]) == 2
    err = capsys.readouterr().err
    assert "INVALID_REQUEST" in err and "not JSON" in err
    assert cli_main(["cases", "random", "--problem", "planar3-reach", "--n", "0"]) == 2
    assert cli_main(["cases", "random", "--problem", "nope", "--n", "2"]) == 2
    assert "UNKNOWN_PROBLEM" in capsys.readouterr().err


def test_get_robot_matches_problem_robot():
    # random_cases uses the problem's robot; the shipped planar3 robot is that robot
    assert load_problem("planar3-reach").robot_model() is get_robot("planar3")


def test_case_timeout_is_carried_and_checked_but_not_hashed():
    line = json.dumps({"problem": "planar3-reach", "timeout_s": 5})
    c = C.parse_case_line(line)
    assert c.timeout_s == 5.0 and c.id == C.case_id("planar3-reach")
    assert c.request()["timeout_s"] == 5.0 and C.parse_case_line(json.dumps(c.to_line())).timeout_s == 5.0
    for bad in (0, -1, "5", True, 1e400):
        with pytest.raises(InvalidRequestError) as ei:
            C.parse_case_line(json.dumps({"problem": "planar3-reach", "timeout_s": bad}) if bad != 1e400
                              else '{"problem": "planar3-reach", "timeout_s": 1e400}')
        assert ei.value.field == "timeout_s"
