"""ffplan.planner.batch.cases: the case, its stable id, overrides."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from ffplan.planner.batch.cases import (case_id, make_case, merge, nested, problem_slug, unique_cases,
                                       with_settings)
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model.robot import PROBLEMS_DIR
from ffplan.planner.problem.loading import load_problem


def test_case_id_is_stable_and_canonical():
    a = case_id("planar3-reach", {"goal": {"ee_position": [1, 0]}, "horizon": {"duration": 2}})
    b = case_id("planar3-reach", {"horizon": {"duration": 2.0}, "goal": {"ee_position": [1.0, 0.0]}})
    assert a == b                                # key order and int/float spelling do not matter
    assert a.startswith("planar3-reach-") and len(a.rsplit("-", 1)[1]) == 12
    assert case_id("planar3-reach", {"goal": {"ee_position": [1.0, 1e-9]}}) != a
    assert case_id("planar3-edm", {"goal": {"ee_position": [1, 0]}, "horizon": {"duration": 2}}) != a
    assert case_id("planar3-reach") == case_id("planar3-reach", {})
    # the hash is a pure function of the inputs: same value in another process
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
    assert case_id(str(p1)) == case_id(str(p2))
    p2.write_text(src.read_text().replace("intervals = 20", "intervals = 21"))
    assert case_id(str(p1)) != case_id(str(p2))
    assert case_id(str(p1)).startswith("mine-")
    with pytest.raises(InvalidRequestError) as ei:
        case_id(str(tmp_path / "missing.toml"))
    assert ei.value.field == "problem"


def test_inline_problem_id_and_slug():
    d = load_problem("planar3-reach").to_dict()
    assert case_id(d) == case_id(json.loads(json.dumps(d)))
    assert case_id(d).startswith("planar3-reach-")
    assert problem_slug({"robot": "planar3"}) == "inline"
    assert problem_slug("../x/../my problem!.toml") == "my_problem"


def test_nested_and_merge():
    assert nested("goal.ee_position", [1, 2]) == {"goal": {"ee_position": [1, 2]}}
    for bad in ("", "goal..x", ".a"):
        with pytest.raises(InvalidRequestError):
            nested(bad, 1)
    base = {"goal": {"ee_position": [1, 0], "x": 1}}
    assert merge(base, {"goal": {"ee_position": [2, 0]}}) == {"goal": {"ee_position": [2, 0], "x": 1}}
    assert base == {"goal": {"ee_position": [1, 0], "x": 1}}                     # inputs untouched


def test_make_case_checks_the_timeout_and_resolves_paths(tmp_path):
    p = tmp_path / "mine.toml"
    shutil.copy(PROBLEMS_DIR / "planar3-reach.toml", p)
    c = make_case(str(p), timeout_s=2)
    assert c.problem == str(p.resolve()) and c.timeout_s == 2.0 and c.problem_name == "mine"
    for bad in (0, -1, "5", True, float("inf")):
        with pytest.raises(InvalidRequestError) as ei:
            make_case("planar3-reach", timeout_s=bad)
        assert ei.value.field == "timeout_s"


def test_batch_overrides_keep_the_id_and_change_the_key():
    c = make_case("planar3-reach", {"goal": {"ee_position": [0.5, 0.3]}}, source="c.jsonl:1")
    s = with_settings(c, {"solver": {"time_budget_s": 60}})
    assert s.id == c.id and s.key != c.key
    assert s.key == case_id("planar3-reach", {"goal": {"ee_position": [0.5, 0.3]}, "solver": {"time_budget_s": 60}})
    assert s.overrides["solver"] == {"time_budget_s": 60} and "solver" not in c.overrides
    assert with_settings(c, None) is c
    u = with_settings(make_case("planar3-reach", id="mine"), {"a": 1})
    assert u.id == "mine" and u.custom_id


def test_repeated_ids_are_rejected_naming_both_and_identical_cases_merged():
    a = make_case("planar3-reach", {"x": 1}, source="c.jsonl:2")
    twin = make_case("planar3-reach", {"x": 1.0}, source="c.jsonl:9")       # the same case
    assert [c.source for c in unique_cases([a, twin])] == ["c.jsonl:2"]
    u1 = make_case("planar3-reach", {"x": 1}, source="c.jsonl:3", id="reach-1")
    for u2 in (make_case("planar3-reach", {"x": 2}, source="c.jsonl:7", id="reach-1"),
               make_case("planar3-reach", {"x": 1}, source="c.jsonl:7", id="reach-1")):
        with pytest.raises(InvalidRequestError) as ei:
            unique_cases([u1, a, u2])
        assert ei.value.field == "id" and ei.value.value == "reach-1"
        assert "c.jsonl:3" in str(ei.value) and "c.jsonl:7" in str(ei.value)
    clash = make_case("planar3-edm", source="argv:1", id=a.id)              # a user id equal to a computed one
    with pytest.raises(InvalidRequestError) as ei:
        unique_cases([a, clash])
    assert "c.jsonl:2" in str(ei.value) and "argv:1" in str(ei.value)
