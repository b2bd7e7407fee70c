"""ffplan.planner.batch.runner with the scripted solver of ``tests/svc_fake_solver.py`` (no Ipopt):
in-process, worker pool (crash, hang, typed error, cold retry, resume checks in the workers) and
remote through an injected fake client.  The real planner runs in test_batch.py.
"""
from __future__ import annotations

import json
import shutil
from concurrent.futures import Future
from types import SimpleNamespace

import pytest

import svc_fake_solver
from ffplan.planner.batch.cases import make_case
from ffplan.planner.batch.report import format_summary
from ffplan.planner.batch.runner import (BatchOptions, case_budget, plan_request, remote_problem, run_batch,
                                         run_batch_results)
from ffplan.planner.batch.settings import SETTINGS_NAME
from ffplan.planner.batch.store import ERROR_SCHEMA, error_path, plan_path
from ffplan.planner.errors import InfeasibleError, InvalidRequestError
from ffplan.planner.model.robot import PROBLEMS_DIR

FAKE = "svc_fake_solver:fake_plan"


def fake_case(i: int, **fake):
    return make_case("planar3-reach", {"fake": fake, "i": i} if fake else {"i": i})


def opts(out, **kw) -> BatchOptions:
    kw.setdefault("solver", FAKE)
    kw.setdefault("progress", False)
    return BatchOptions(out=out, **kw)


def test_bad_options(tmp_path):
    case = make_case("planar3-reach")
    with pytest.raises(InvalidRequestError):
        run_batch([case], BatchOptions(out=tmp_path, workers=-1))
    with pytest.raises(InvalidRequestError):
        run_batch([case], BatchOptions(out=tmp_path, timeout_s=0.0))
    with pytest.raises(InvalidRequestError) as ei:
        run_batch([case], BatchOptions(out=tmp_path, remote="tcp/127.0.0.1:9"))     # no client injected
    assert ei.value.field == "remote"
    for workers in (0, 1):
        with pytest.raises(InvalidRequestError) as ei:
            run_batch([case], opts(tmp_path, workers=workers, solver="no_such_module_xyz:plan"))
        assert ei.value.field == "solver"


def test_requests_carry_the_case_budget_and_warm_start():
    case = make_case("planar3-reach", {"a": 1}, timeout_s=3.0)
    o = BatchOptions(out="x", timeout_s=9.0, warm_start=False)
    assert case_budget(case, o) == 3.0 and case_budget(make_case("planar3-reach"), o) == 9.0
    req = plan_request(case, o)
    assert req["time_budget_s"] == 3.0 and req["warm_start"] is False and req["overrides"] == {"a": 1}
    assert plan_request(make_case("planar3-reach"), o)["overrides"] is None


def test_in_process(tmp_path):
    cases = [fake_case(0), fake_case(1, **{"raise": "INFEASIBLE"})]
    s, results = run_batch_results(cases, opts(tmp_path, workers=0, timeout_s=4.0, warm_start=False))
    assert s["counts"]["solved"] == 1 and s["counts"]["failed"] == 1 and s["errors"] == {"INFEASIBLE": 1}
    plan = json.loads(plan_path(tmp_path, cases[0].id).read_text())
    assert plan["extra"]["batch"]["case_id"] == cases[0].id
    assert plan["extra"]["time_budget_s"] == 4.0 and plan["extra"]["warm_start"] is False
    err = json.loads(error_path(tmp_path, cases[1].id).read_text())
    assert err["schema"] == ERROR_SCHEMA and err["error"]["code"] == "INFEASIBLE" and err["wall_s"] >= 0


def test_pool_crash_hang_error_and_cold_retry(tmp_path):
    ok, crash = fake_case(0), fake_case(1, crash=7)
    hang = make_case("planar3-reach", {"fake": {"hang": True}}, timeout_s=0.5)
    typed = fake_case(3, **{"raise": "INFEASIBLE"})
    cases = [crash, ok, hang, typed, fake_case(4)]
    s, results = run_batch_results(cases, opts(tmp_path, workers=2, kill_grace_s=0.5))
    by = {r.case.id: r for r in results}
    assert [r.case.id for r in results] == [c.id for c in cases]               # input order
    assert by[crash.id].error["code"] == "INTERNAL" and "died" in by[crash.id].error["message"]
    assert by[hang.id].error["code"] == "TIMEOUT" and "worker killed" in by[hang.id].error["message"]
    assert 1.5 - 0.05 <= by[hang.id].wall_s                                     # 2 x 0.5 s + 0.5 s grace
    assert by[typed.id].error["code"] == "INFEASIBLE"
    assert by[ok.id].status == by[cases[4].id].status == "solved"
    assert json.loads(plan_path(tmp_path, ok.id).read_text())["extra"]["omp_threads"] == "1"   # one BLAS thread
    c = s["counts"]
    assert (c["cases"], c["solved"], c["failed"], c["planned"]) == (5, 2, 3, 5)
    # a first plan that times out is tried again in the same (warm) worker
    cold = fake_case(5, raise_first="TIMEOUT")
    s, results = run_batch_results([cold], opts(tmp_path / "cold", workers=1))
    assert results[0].status == "solved"
    meta = json.loads(plan_path(tmp_path / "cold", cold.id).read_text())["extra"]["batch"]
    assert meta["cold_retry"]["first_wall_s"] >= 0


def test_resume_checks_run_in_the_workers_and_replan_what_does_not_replay(tmp_path):
    cases = [fake_case(0), fake_case(1)]
    run_batch(cases, opts(tmp_path, workers=0))
    assert all(plan_path(tmp_path, c.id).exists() for c in cases)
    (error_path(tmp_path, "stale")).write_text("{}")
    s = run_batch(cases, opts(tmp_path, workers=2))          # the canned plans do not replay: planned again
    assert s["counts"]["resumed"] == 0 and s["counts"]["not_replaying_replanned"] == 2
    assert s["counts"]["solved"] == 2
    s = run_batch(cases, opts(tmp_path, workers=2, resume=False))
    assert s["counts"]["not_replaying_replanned"] == 0 and s["counts"]["planned"] == 2


class FakeClient:
    """A service client: answers at once from the scripted solver, or with the scripted error."""

    def __init__(self):
        self.sent, self.closed = [], False

    def submit(self, problem, overrides=None, *, timeout_s=None, warm_start=True):
        self.sent.append((problem, overrides, timeout_s, warm_start))
        fut: Future = Future()
        if (overrides or {}).get("fail"):
            fut.set_exception(InfeasibleError("scripted", field="goal"))
        elif (overrides or {}).get("transport"):
            fut.set_exception(ConnectionError("link down"))
        else:
            plan = svc_fake_solver.fake_plan(problem if isinstance(problem, str) else problem["name"], overrides)
            fut.set_result(SimpleNamespace(plan=plan.to_dict(), node="n-1"))
        return fut

    def close(self):
        self.closed = True


def test_remote_with_an_injected_client(tmp_path):
    pf = tmp_path / "mine.toml"
    shutil.copy(PROBLEMS_DIR / "planar3-reach.toml", pf)
    cases = [make_case("planar3-reach", {"a": 1}), make_case(str(pf)), make_case("planar3-reach", {"fail": True}),
             make_case("planar3-reach", {"transport": True}, timeout_s=2.0)]
    client, calls = FakeClient(), []

    def connect(endpoint, discovery_timeout_s):
        calls.append((endpoint, discovery_timeout_s))
        return client
    s, results = run_batch_results(cases, opts(tmp_path / "out", remote="tcp/127.0.0.1:9", workers=2,
                                               discovery_timeout_s=0.7, timeout_s=5.0), connect=connect)
    assert calls == [("tcp/127.0.0.1:9", 0.7)] and client.closed
    assert s["remote"] == "tcp/127.0.0.1:9" and s["counts"]["solved"] == 2 and s["errors"] == {
        "INFEASIBLE": 1, "INTERNAL": 1}
    sent = {json.dumps(o, sort_keys=True): (p, t) for p, o, t, _ in client.sent}
    assert isinstance(sent["null"][0], dict) and sent["null"][0]["robot"] == "planar3"   # the file went inline
    assert sent['{"transport": true}'][1] == 2.0 and sent['{"a": 1}'][1] == 5.0
    by = {r.case.id: r for r in results}
    assert "ConnectionError" in by[cases[3].id].error["message"]


def test_remote_problem(tmp_path):
    assert remote_problem("planar3-reach") == "planar3-reach"
    nameless = tmp_path / "nameless.toml"
    nameless.write_text('robot = "planar3"\n')
    assert remote_problem(str(nameless)) == {"robot": "planar3", "name": "nameless"}     # the file stem
    assert remote_problem({"name": "x"}) == {"name": "x"}
    bad = tmp_path / "bad.toml"
    bad.write_text("not = [toml")
    with pytest.raises(InvalidRequestError):
        remote_problem(str(bad))


def _mtimes(out):
    return {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in out.glob("*.json")}


def test_known_failures_are_kept_on_resume_unless_retry_failed(tmp_path):
    infeasible, ok = fake_case(1, **{"raise": "INFEASIBLE"}), fake_case(0)
    boom = fake_case(2, boom=True)                                   # INTERNAL: the machinery, planned again
    cases = [ok, infeasible, boom]
    s = run_batch(cases, opts(tmp_path, workers=0))
    assert s["counts"]["failed"] == 2 and s["errors"] == {"INFEASIBLE": 1, "INTERNAL": 1}
    before = json.loads(error_path(tmp_path, infeasible.id).read_bytes())
    kept = error_path(tmp_path, infeasible.id).stat().st_mtime_ns
    s, results = run_batch_results(cases, opts(tmp_path, workers=0))
    by = {r.case.id: r for r in results}
    assert s["counts"]["known_failed"] == 1 and s["counts"]["planned"] == 2 and s["counts"]["failed"] == 2
    assert by[infeasible.id].resumed and by[infeasible.id].error == before["error"]
    assert not by[boom.id].resumed
    assert error_path(tmp_path, infeasible.id).stat().st_mtime_ns == kept     # not planned, not rewritten
    assert "known failures kept" in format_summary(s)
    s, results = run_batch_results(cases, opts(tmp_path, workers=0, retry_failed=True))
    assert s["counts"]["known_failed"] == 0 and s["counts"]["planned"] == 3
    assert not {r.case.id: r for r in results}[infeasible.id].resumed
    # the same id with other content (a hand-edited line) is not a known failure of the new case
    edited = make_case("planar3-reach", {"fake": {"raise": "TIMEOUT"}, "i": 9}, id=infeasible.id)
    s, results = run_batch_results([edited], opts(tmp_path, workers=0))
    assert s["counts"]["known_failed"] == 0 and results[0].error["code"] == "TIMEOUT"


def test_other_settings_are_refused_then_forced_with_the_same_ids(tmp_path):
    cases = [fake_case(0), fake_case(1, **{"raise": "INFEASIBLE"})]
    run_batch(cases, opts(tmp_path, workers=0, timeout_s=5.0))
    rec = json.loads((tmp_path / SETTINGS_NAME).read_text())
    assert rec["timeout_s"] == 5.0 and rec["set"] == {} and rec["solver"] == FAKE
    files = _mtimes(tmp_path)
    for kw, word in (({"set_overrides": {"solver": {"time_budget_s": 60}}}, "set: solver.time_budget_s: unset -> 60"),
                     ({"timeout_s": 60.0}, "timeout_s: 5.0 -> 60.0"), ({"warm_start": False}, "warm_start")):
        with pytest.raises(InvalidRequestError) as ei:
            run_batch(cases, opts(tmp_path, workers=0, **{"timeout_s": 5.0, **kw}))
        assert ei.value.field == "settings" and word in str(ei.value), str(ei.value)
        assert _mtimes(tmp_path) == files                                     # nothing planned or rewritten
    new = {"solver": {"time_budget_s": 60}}
    s, results = run_batch_results(cases, opts(tmp_path, workers=0, timeout_s=5.0, set_overrides=new, force=True))
    assert s["counts"]["planned"] == 2 and s["counts"]["known_failed"] == 0       # every case planned again
    assert [r.case.id for r in results] == [c.id for c in cases]                  # ... under the same ids
    case_files = sorted(p.name for p in tmp_path.glob("planar3-reach-*"))
    assert len(case_files) == 2 and case_files == sorted(n for n in files if n.startswith("planar3-reach-"))
    plan = json.loads(plan_path(tmp_path, cases[0].id).read_text())
    assert plan["extra"]["overrides"]["solver"] == {"time_budget_s": 60}         # the setting reached the solver
    assert plan["extra"]["batch"]["case_key"] != cases[0].key
    assert json.loads((tmp_path / SETTINGS_NAME).read_text())["set"] == {"solver": {"time_budget_s": 60.0}}
    s = run_batch(cases, opts(tmp_path, workers=0, timeout_s=5.0, set_overrides=new))   # now these are the settings
    assert s["counts"]["known_failed"] == 1


def test_user_ids_name_the_files_and_repeats_are_refused(tmp_path):
    a = make_case("planar3-reach", {"i": 1}, id="reach-a", source="c.jsonl:1")
    b = make_case("planar3-reach", {"i": 2}, id="reach-b", source="c.jsonl:2")
    run_batch([a, b], opts(tmp_path / "ok", workers=0))
    assert plan_path(tmp_path / "ok", "reach-a").exists() and plan_path(tmp_path / "ok", "reach-b").exists()
    dup = make_case("planar3-reach", {"i": 3}, id="reach-a", source="c.jsonl:5")
    with pytest.raises(InvalidRequestError) as ei:
        run_batch([a, b, dup], opts(tmp_path / "dup", workers=0))
    assert ei.value.field == "id" and "c.jsonl:1 and c.jsonl:5" in str(ei.value)
    assert not (tmp_path / "dup").exists()                                        # refused before any file
