"""ffplan.planner.batch.casefile: JSON Lines case files with per-line errors."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from ffplan.planner.batch.casefile import parse_case_line, read_case_file, write_case_file
from ffplan.planner.batch.cases import case_id
from ffplan.planner.batch.generate import grid_cases, random_cases
from ffplan.planner.errors import FFPlanError, InvalidRequestError
from ffplan.planner.model.robot import PROBLEMS_DIR
from ffplan.planner.problem.loading import load_problem

SEED = 7


def _bad_lines_file(tmp_path: Path) -> tuple[Path, dict, list]:
    good = random_cases("planar3-reach", 3, SEED)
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
        json.dumps({**good[1].to_line(), "id": "../evil"}),                    # 12 id not a file-name word
        json.dumps({**good[1].to_line(), "id": "my-case.1"}),                  # 13 good, user-given id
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
    cases, errors = read_case_file(p, validate=_validate)
    assert {e.line: e.code for e in errors} == expect
    why = {e.line: e.reason for e in errors}
    assert "not JSON" in why[2] and "object" in why[5] and "overides" in why[6] and "no problem" in why[7]
    assert "planar3-nope" in why[8] and "goal.ee_position" in why[9] and "non-finite" in why[10]
    assert "bad case id" in why[12] and "not found" in why[15] and "UTF-8" in why[17]
    assert "nested too deeply" in why[18]
    assert [c.source for c in cases] == ["cases.jsonl:1", "cases.jsonl:13", "cases.jsonl:14"]
    assert cases[0].id == good[0].id and not cases[0].custom_id          # the id `ffplan cases` wrote
    assert cases[1].id == "my-case.1" and cases[1].custom_id and cases[1].key == good[1].id
    assert cases[2].problem == str((tmp_path / "sub" / "local.toml").resolve())
    assert all(str(e).startswith(f"{p}:{e.line}: ") for e in errors)


def test_case_file_round_trip(tmp_path):
    cs = random_cases("planar3-reach", 5, SEED) + grid_cases("planar3-reach", "horizon.duration", [2.0, 2.5])
    p = tmp_path / "rt.jsonl"
    text = write_case_file(p, cs)
    assert p.read_text() == text and len(text.splitlines()) == 7
    back, errs = read_case_file(p, validate=_validate)
    assert not errs
    assert [c.id for c in back] == [c.id for c in cs]
    assert [c.overrides for c in back] == [c.overrides for c in cs]
    assert back[0].meta["q_sample"] == cs[0].meta["q_sample"]
    assert not list(tmp_path.glob(".*.tmp"))
    with pytest.raises(InvalidRequestError):
        read_case_file(tmp_path / "nope.jsonl")


def test_case_timeout_is_carried_and_checked_but_not_hashed():
    line = json.dumps({"problem": "planar3-reach", "timeout_s": 5})
    c = parse_case_line(line)
    assert c.timeout_s == 5.0 and c.id == case_id("planar3-reach")
    assert parse_case_line(json.dumps(c.to_line())).timeout_s == 5.0
    for bad in (0, -1, "5", True, 1e400):
        with pytest.raises(InvalidRequestError) as ei:
            parse_case_line(json.dumps({"problem": "planar3-reach", "timeout_s": bad}) if bad != 1e400
                              else '{"problem": "planar3-reach", "timeout_s": 1e400}')
        assert ei.value.field == "timeout_s"


def test_user_given_ids_follow_the_documented_pattern():
    ok = ["a", "reach-01", "R_2.b-c", "9" * 100]
    for cid in ok:
        c = parse_case_line(json.dumps({"problem": "planar3-reach", "id": cid}))
        assert c.id == cid and c.custom_id and c.key == case_id("planar3-reach")
    for bad in ("", ".hidden", "-x", "a/b", "a b", "é", "9" * 101, 7, None):
        with pytest.raises(InvalidRequestError) as ei:
            parse_case_line(json.dumps({"problem": "planar3-reach", "id": bad}))
        assert ei.value.field == "id" and "letter or digit" in ei.value.allowed
    same = parse_case_line(json.dumps({"problem": "planar3-reach", "id": case_id("planar3-reach")}))
    assert not same.custom_id                                               # the computed id, written back
