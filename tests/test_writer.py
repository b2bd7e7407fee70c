"""ffplan.planner.batch.writer: answers become exactly one file per case (no planner here)."""
from __future__ import annotations

import io
import json

import svc_fake_solver
from ffplan.planner.batch.cases import make_case
from ffplan.planner.batch.progress import Progress
from ffplan.planner.batch.report import CaseResult
from ffplan.planner.batch.store import ERROR_SCHEMA, error_path, plan_path
from ffplan.planner.batch.writer import Writer


def writer(out) -> Writer:
    return Writer(out, Progress(3, stream=io.StringIO(), enabled=False))


def test_plan_error_and_failed_plan_each_replace_the_other_file(tmp_path):
    w = writer(tmp_path)
    case = make_case("planar3-reach", {"goal": {"ee_position": [0.5, 0.3]}}, source="c.jsonl:1", label="L")
    error_path(tmp_path, case.id).write_text("{}")                 # an earlier failure of the case
    plan = svc_fake_solver.fake_plan("planar3-reach").to_dict()
    r = w.record(case, {"plan": plan, "wall_s": 1.5, "cold_retry": {"first_wall_s": 9.0}})
    assert r.status == "solved" and r.file == plan_path(tmp_path, case.id).name and r.wall_s == 1.5
    assert not error_path(tmp_path, case.id).exists()
    meta = json.loads(plan_path(tmp_path, case.id).read_text())["extra"]["batch"]
    assert meta == {"case_id": case.id, "case_key": case.key, "source": "c.jsonl:1", "overrides": case.overrides,
                    "label": "L", "wall_s": 1.5, "cold_retry": {"first_wall_s": 9.0}}
    failed = dict(plan, status="failed", error={"code": "INFEASIBLE", "message": "no"})
    r = w.record(case, {"plan": failed, "wall_s": 2.0})
    assert r.status == "failed" and r.error["code"] == "INFEASIBLE" and not plan_path(tmp_path, case.id).exists()
    doc = json.loads(error_path(tmp_path, case.id).read_text())
    assert doc["schema"] == ERROR_SCHEMA and doc["case_id"] == case.id and doc["wall_s"] == 2.0
    assert doc["case_key"] == case.key
    r = w.record(case, {"error": {"code": "TIMEOUT", "message": "killed"}, "wall_s": float("nan")})
    assert r.error["code"] == "TIMEOUT" and r.wall_s is None
    assert w.progress.solved == 1 and w.progress.failed == 2 and list(w.results) == [case.id]


def test_resume_outcomes_are_counted(tmp_path):
    w = writer(tmp_path)
    case = make_case("planar3-reach")
    assert w.resumed(case, CaseResult(case, "solved", resumed=True), "")
    assert not w.resumed(case, None, "replay failed") and w.not_replaying == 1
    assert not w.resumed(case, None, "") and w.not_replaying == 1          # no plan on disk: not counted
    assert w.progress.resumed == 1


def test_known_failures_are_counted(tmp_path):
    w = writer(tmp_path)
    case = make_case("planar3-reach")
    r = CaseResult(case, "failed", error={"code": "INFEASIBLE", "message": "m"}, resumed=True)
    assert w.known_failure(case, r, "") and w.results[case.id] is r
    assert not w.known_failure(make_case("planar3-edm"), None, "earlier failure INTERNAL")
    assert (w.progress.failed, w.progress.resumed, w.progress.solved) == (1, 1, 0)
