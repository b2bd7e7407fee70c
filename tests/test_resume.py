"""ffplan.planner.batch.resume: a plan on disk counts as done only when it names the case, is solved
and replays (pinocchio, the real planner's plan); an error file is a known failure only when it names
the case and is the planner's answer."""
from __future__ import annotations

import io
import json

import pytest

from ffplan.planner.batch.cases import make_case
from ffplan.planner.batch.progress import Progress
from ffplan.planner.batch.resume import check_done, check_failed, verify_request
from ffplan.planner.batch.store import error_path, plan_path
from ffplan.planner.batch.writer import Writer
from ffplan.planner.planning.session import plan


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    out = tmp_path_factory.mktemp("resume")
    case = make_case("planar3-reach")
    p = plan(case.problem, time_budget_s=120.0)            # a loaded machine must not make it time out
    assert p.solved, p.error
    Writer(out, Progress(1, stream=io.StringIO(), enabled=False)).record(case, {"plan": p.to_dict(), "wall_s": 3.0})
    return out, case


def test_a_replaying_plan_is_done(solved):
    out, case = solved
    r, why = check_done(out, case)
    assert why == "" and r.resumed and r.status == "solved" and r.wall_s == 3.0
    assert r.verification["max_ee_dev_m"] < 1e-3
    v = verify_request({"out": str(out), "case": case})
    assert v["result"].case.id == case.id and v["reason"] == ""


def test_everything_else_is_planned_again(solved, tmp_path):
    out, case = solved
    assert check_done(tmp_path, case) == (None, "")                            # no file
    d = json.loads(plan_path(out, case.id).read_text())
    other = make_case("planar3-reach", {"horizon": {"duration": 2.5}})
    plan_path(tmp_path, other.id).write_text(json.dumps(d))
    assert "names case" in check_done(tmp_path, other)[1]
    for edit, words in ((lambda x: x.update(status="failed"), "status"),
                        (lambda x: x["q"][len(x["q"]) // 2].__setitem__(0, x["q"][len(x["q"]) // 2][0] + 0.05),
                         "replay failed")):
        bad = json.loads(json.dumps(d))
        edit(bad)
        plan_path(tmp_path, case.id).write_text(json.dumps(bad))
        r, why = check_done(tmp_path, case)
        assert r is None and words in why, why
    plan_path(tmp_path, case.id).write_text('{"schema": "ffplan/plan@1", "status": "sol')
    assert "unreadable" in check_done(tmp_path, case)[1]
    v = verify_request({"out": str(tmp_path), "case": "not a case"})
    assert v["result"] is None and v["reason"].startswith("check failed")


def test_a_plan_of_other_content_under_the_same_id_is_planned_again(solved, tmp_path):
    out, case = solved
    plan_path(tmp_path, case.id).write_bytes(plan_path(out, case.id).read_bytes())
    assert check_done(tmp_path, case)[0] is not None
    edited = make_case("planar3-reach", {"horizon": {"duration": 2.5}}, id=case.id)   # a hand-edited line
    r, why = check_done(tmp_path, edited)
    assert r is None and "another problem or other overrides" in why


def test_known_failures_are_the_planners_answers(tmp_path):
    w = Writer(tmp_path, Progress(4, stream=io.StringIO(), enabled=False))
    known = make_case("planar3-reach", {"i": 1})
    crashed = make_case("planar3-reach", {"i": 2})
    w.record(known, {"error": {"code": "INFEASIBLE", "message": "no plan"}, "wall_s": 2.0})
    w.record(crashed, {"error": {"code": "INTERNAL", "message": "worker died"}, "wall_s": 1.0})
    r, why = check_failed(tmp_path, known)
    assert why == "" and r.resumed and r.status == "failed" and r.error["code"] == "INFEASIBLE" and r.wall_s == 2.0
    assert r.file == error_path(tmp_path, known.id).name
    r, why = check_failed(tmp_path, crashed)
    assert r is None and "INTERNAL" in why
    assert check_failed(tmp_path, make_case("planar3-reach", {"i": 3})) == (None, "")     # no file
    edited = make_case("planar3-reach", {"i": 4}, id=known.id)
    assert "another problem or other overrides" in check_failed(tmp_path, edited)[1]
    doc = json.loads(error_path(tmp_path, known.id).read_text())
    for bad, words in (({**doc, "schema": "x"}, "is not"), ({**doc, "case_id": "other"}, "names case"),
                       ({**doc, "error": "INFEASIBLE"}, "is not")):
        error_path(tmp_path, known.id).write_text(json.dumps(bad))
        r, why = check_failed(tmp_path, known)
        assert r is None and words in why, why
    error_path(tmp_path, known.id).write_text('{"schema": ')
    assert "unreadable" in check_failed(tmp_path, known)[1]
