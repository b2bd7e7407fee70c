"""``ffplan batch`` end to end (ffplan.planner.batch, ffplan.planner.cli.batch): worker processes with
the real planner, resume after SIGKILL / Ctrl-C, bad lines, crashing and hanging cases, ``--remote`` on
a service node.

Every planning test here runs ffplan.planner.planning.session.plan (the real CasADi/Ipopt planner) in at most 2 worker
processes; "replays" means ffplan.planner.results.replay.replay (pinocchio) passes on the plan file alone.
Synchronisation with the batch subprocess is by polling the output folder with a deadline.
"""
from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import svc_fake_solver
from ffplan.planner.batch.casefile import write_case_file
from ffplan.planner.batch.cases import Case, case_id, make_case, merge
from ffplan.planner.batch.generate import grid_cases, random_cases
from ffplan.planner.batch.resume import RETRY_CODES
from ffplan.planner.batch.runner import BatchOptions, run_batch_results
from ffplan.planner.batch.store import ERROR_SCHEMA, ERROR_SUFFIX, PLAN_SUFFIX, error_path, plan_path
from ffplan.planner.cli.batch import collect_cases
from ffplan.planner.cli.main import main as cli_main
from ffplan.planner.errors import InfeasibleError
from ffplan.planner.model.robot import PROBLEMS_DIR
from ffplan.planner.planning.session import plan as real_plan
from ffplan.planner.results.plan import Plan
from ffplan.planner.results.replay import replay

SEED = 11
N_MAIN = 24                 # random planar3-reach cases of the main batch.  An older issue asked for 50;
                            # 24 keep every assertion below (counts, files, replays, broken lines, the
                            # resume tests' >= 8 solved cases) at half the suite time, and
                            # tests/bench/bench_batch.py keeps the big run (60 cases by default).
KILL_CASES = 12             # solved cases of the SIGKILL / Ctrl-C / rerun test (>= 8 asserted)
WORKERS = 2                 # the machine has 2 cores shared with others: never more
DEADLINE_S = 240.0          # [s] bound on any wait for a batch subprocess
POLL_S = 0.01               # [s] polling period of the output folder
FFPLAN = [sys.executable, "-m", "ffplan"]


# ------------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------------
def _files(out: Path, suffix: str) -> list[Path]:
    return sorted(out.glob(f"*{suffix}"))


def _ids(paths, suffix) -> list[str]:
    return [p.name[: -len(suffix)] for p in paths]


def _children(pid: int) -> list[int]:
    """Process ids whose parent is ``pid`` (from /proc)."""
    kids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == pid:
            kids.append(int(d.name))
    return kids


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _wait_for(pred, what: str, deadline_s: float = DEADLINE_S, proc: subprocess.Popen | None = None):
    t_end = time.monotonic() + deadline_s
    while time.monotonic() < t_end:
        v = pred()
        if v:
            return v
        if proc is not None and proc.poll() is not None:
            return pred()
        time.sleep(POLL_S)
    raise AssertionError(f"timed out after {deadline_s} s waiting for {what}")


def _run_cli(args, timeout=DEADLINE_S, **kw):
    return subprocess.run(FFPLAN + args, capture_output=True, text=True, timeout=timeout, **kw)


def _check_outputs(out: Path, cases: list[Case]) -> tuple[list[str], list[str]]:
    """Every case has exactly one output file, every JSON file parses, no temporaries remain."""
    plans = _ids(_files(out, PLAN_SUFFIX), PLAN_SUFFIX)
    errs = _ids(_files(out, ERROR_SUFFIX), ERROR_SUFFIX)
    assert not set(plans) & set(errs), "a case has both a plan and an error file"
    assert sorted(plans + errs) == sorted(c.id for c in cases)
    for p in out.glob("*.json"):
        json.loads(p.read_text())                     # no truncated file
    assert not list(out.glob(".*.tmp"))
    return plans, errs


# ------------------------------------------------------------------------------------------------
# the real planner
# ------------------------------------------------------------------------------------------------
def flaky_plan(problem, overrides=None, **kw):
    """The real planner, except for cases marked ``{"_test": "crash" | "hang"}`` (robustness tests).

    ``crash`` kills the worker process mid-case (like a segfault); ``hang`` never returns (like an
    Ipopt call that ignores its budget).  Everything else goes to ffplan.planner.planning.session.plan unchanged.
    """
    o = dict(overrides or {})
    mark = o.pop("_test", None)
    if mark == "crash":
        os._exit(7)
    if mark == "hang":
        while True:
            time.sleep(1.0)
    return real_plan(problem, o or None, **kw)


BROKEN = {  # line number in the main case file (N_MAIN + 5 lines) -> (line text, expected code, words)
    3: ("{not json", "INVALID_REQUEST", "not JSON"),
    8: (json.dumps({"problem": "planar3-reach", "overrides": {"goal": {"ee_position": "far"}}}),
         "INVALID_PROBLEM", "goal.ee_position"),
    14: (json.dumps({"problem": "no-such-problem"}), "UNKNOWN_PROBLEM", "no-such-problem"),
    21: (json.dumps({"problem": "planar3-reach", "extra": 1}), "INVALID_REQUEST", "extra"),
    27: (json.dumps({"problem": "planar3-reach", "overrides": {"goal": {"ee_position": [0.1, 0.2, 0.3]}}}),
         "INVALID_PROBLEM", "length 3"),
}


@pytest.fixture(scope="module")
def main_batch(tmp_path_factory):
    """The main batch: N_MAIN random planar3-reach goals, 2 workers, via the CLI (``--json``), in a case
    file that also holds the broken lines of :data:`BROKEN`."""
    root = tmp_path_factory.mktemp("main")
    cases = random_cases("planar3-reach", N_MAIN, SEED)
    good = iter(json.dumps(c.to_line()) for c in cases)
    lines = []
    while len(lines) < N_MAIN + len(BROKEN):
        k = len(lines) + 1
        lines.append(BROKEN[k][0] if k in BROKEN else next(good))
    cf = root / "cases.jsonl"
    cf.write_text("\n".join(lines) + "\n")
    out = root / "out"
    t0 = time.perf_counter()
    r = _run_cli(["batch", str(cf), "--out", str(out), "--workers", str(WORKERS), "--json"])
    wall = time.perf_counter() - t0
    assert r.returncode in (0, 1), r.stderr
    summary = json.loads(r.stdout)
    print(f"\nmain batch: {N_MAIN} cases + {len(BROKEN)} broken lines, {WORKERS} workers, {wall:.1f} s: "
          f"counts {summary['counts']}, errors {summary['errors']}, solve time median "
          f"{summary['solve_time_s']['median']} p95 {summary['solve_time_s']['p95']} s")
    return {"cases": cases, "cf": cf, "out": out, "summary": summary, "rc": r.returncode, "stderr": r.stderr}


def test_main_batch_counts_match_files_and_every_plan_replays(main_batch):
    out, cases, s = main_batch["out"], main_batch["cases"], main_batch["summary"]
    plans, errs = _check_outputs(out, cases)
    c = s["counts"]
    assert c["cases"] == N_MAIN and c["planned"] == N_MAIN and c["resumed"] == 0
    assert c["solved"] == len(plans) and c["failed"] == len(errs) and c["solved"] + c["failed"] == N_MAIN
    assert sum(s["errors"].values()) == len(errs)
    assert c["solved"] >= 1
    worst = 0.0
    for p in _files(out, PLAN_SUFFIX):
        plan = Plan.load(p)
        cid = p.name[: -len(PLAN_SUFFIX)]
        assert plan.status == "solved" and plan.extra["batch"]["case_id"] == cid
        rep = replay(plan)                                             # pinocchio, from the file alone
        assert rep.passed, (p.name, rep.reasons)
        worst = max(worst, rep.max_ee_dev_m)
        goal = next(x for x in cases if x.id == cid).overrides["goal"]["ee_position"]
        assert np.linalg.norm(np.asarray(plan.ee)[-1] - goal) < 1e-3   # the plan reaches its case's goal
    print(f"replayed {len(plans)} plans, worst end-effector deviation {worst:.2e} m; failed {len(errs)}: "
          f"{s['errors']}")
    for p in _files(out, ERROR_SUFFIX):
        e = json.loads(p.read_text())
        assert e["schema"] == ERROR_SCHEMA and e["status"] == "failed" and e["error"]["code"]
    # summary files agree with the printed JSON and with the folder
    assert json.loads((out / "summary.json").read_text())["counts"] == c
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert len(rows) == N_MAIN
    assert sorted(r["id"] for r in rows if r["status"] == "solved") == sorted(plans)
    assert sorted(r["id"] for r in rows if r["status"] == "failed") == sorted(errs)
    st = [float(r["solve_time_s"]) for r in rows if r["status"] == "solved"]
    assert s["solve_time_s"]["median"] == pytest.approx(np.median(st))
    assert s["solve_time_s"]["p95"] == pytest.approx(np.percentile(st, 95))


def test_case_file_with_broken_lines_reports_each_and_plans_the_rest(main_batch):
    s, stderr = main_batch["summary"], main_batch["stderr"]
    assert main_batch["rc"] == 1                                      # bad lines -> exit code 1
    bad = {e["line"]: e for e in s["input_error_lines"]}
    assert sorted(bad) == sorted(BROKEN)
    for k, (_, code, words) in BROKEN.items():
        assert bad[k]["code"] == code and words in bad[k]["reason"], bad[k]
        assert f"cases.jsonl:{k}: {code}" in stderr                    # each reported on stderr
    assert s["counts"]["input_errors"] == len(BROKEN)
    assert s["counts"]["cases"] == N_MAIN                             # ... and every good line planned
    sources = {int(r["source"].rsplit(":", 1)[1]) for r in s["failed_cases"]}
    assert not sources & set(BROKEN)


def _outputs(out: Path) -> int:
    return len(list(out.glob("*" + PLAN_SUFFIX))) + len(list(out.glob("*" + ERROR_SUFFIX)))


def test_sigkill_then_ctrl_c_then_rerun_finishes_each_case_once(main_batch, tmp_path):
    """SIGKILL half-way, rerun and Ctrl-C it, corrupt two plan files, rerun: every case exactly once."""
    solved = [c for c in main_batch["cases"] if plan_path(main_batch["out"], c.id).exists()]
    cases = solved[:KILL_CASES]                                        # cases the planner solves
    n = len(cases)
    assert n >= 8
    cf = tmp_path / "kill.jsonl"
    write_case_file(cf, cases)
    out = tmp_path / "out"
    cmd = FFPLAN + ["batch", str(cf), "--out", str(out), "--workers", str(WORKERS), "--json"]

    # 1. SIGKILL half-way
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(lambda: _outputs(out) >= n // 2, "half of the cases written", proc=proc)
        workers = _children(proc.pid)
        proc.kill()
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)
    assert proc.returncode == -signal.SIGKILL
    assert workers, "the batch had worker processes"
    _wait_for(lambda: not any(_alive(p) for p in workers), "orphaned workers to die", deadline_s=30)
    k1 = _outputs(out)
    assert n // 2 <= k1 < n, "the kill must land half-way"
    for p in out.glob("*.json"):
        json.loads(p.read_text())                                      # nothing truncated
    assert not (out / "summary.json").exists()                        # it never got that far

    # 2. rerun, Ctrl-C it once it has written something new
    plans1 = {p.name: p.read_bytes() for p in _files(out, PLAN_SUFFIX)}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(lambda: _outputs(out) > k1, "a new case written", proc=proc)
        workers = _children(proc.pid)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)
    s2 = json.loads(stdout)
    print(f"\nSIGKILL after {k1} of {n}; rerun interrupted (rc {proc.returncode}): {s2['counts']}")
    assert s2["counts"]["resumed"] == len(plans1)                     # it skipped what was done
    if proc.returncode == 0:
        assert s2["counts"]["remaining"] == 0                         # finished before SIGINT landed
    else:
        assert proc.returncode == 130, stderr
        assert s2["interrupted"] and "rerun the same command" in stderr
    _wait_for(lambda: not any(_alive(p) for p in workers), "workers to stop", deadline_s=30)
    for p in out.glob("*.json"):
        json.loads(p.read_text())

    # 3. corrupt two finished plans: they must be planned again, the others skipped untouched
    done = _files(out, PLAN_SUFFIX)
    done[0].write_text('{"schema": "ffplan/plan@1", "status": "sol')   # as a non-atomic writer would leave it
    d = json.loads(done[1].read_text())
    d["q"][len(d["q"]) // 2][0] += 0.05                               # the replay no longer matches
    done[1].write_text(json.dumps(d))
    keep = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in done[2:]}
    kept_failures = [p for p in _files(out, ERROR_SUFFIX)
                     if json.loads(p.read_text())["error"]["code"] not in RETRY_CODES]
    r = _run_cli(["batch", str(cf), "--out", str(out), "--workers", str(WORKERS), "--json", "--no-progress"])
    s3 = json.loads(r.stdout)
    print(f"final rerun: {s3['counts']}")
    assert s3["counts"]["resumed"] == len(keep) and s3["counts"]["not_replaying_replanned"] == 2
    known = s3["counts"]["known_failed"]                               # earlier failures are kept, not planned
    assert known == len(kept_failures)
    assert s3["counts"]["planned"] == n - len(keep) - known and s3["counts"]["remaining"] == 0
    plans, errs = _check_outputs(out, cases)                           # each case exactly once, all parse
    assert s3["counts"]["solved"] == len(plans) and s3["counts"]["failed"] == len(errs)
    for name, v in keep.items():
        assert ((out / name).stat().st_mtime_ns, (out / name).read_bytes()) == v   # skipped, not rewritten
    for p in done[:2]:
        if p.exists():
            assert replay(Plan.load(p)).passed


def test_one_crashing_and_one_hanging_case_do_not_stop_the_batch(main_batch, tmp_path):
    solved = [c for c in main_batch["cases"] if plan_path(main_batch["out"], c.id).exists()]
    good = solved[-3:]
    crash = make_case("planar3-reach", {**good[0].overrides, "_test": "crash"})
    hang = make_case("planar3-reach", {**good[1].overrides, "_test": "hang"}, timeout_s=1.0)
    cases = [crash, good[0], hang, good[1], good[2]]
    opts = BatchOptions(out=tmp_path, workers=WORKERS, solver=f"{__name__}:flaky_plan", kill_grace_s=0.5,
                          progress=False, warm_start=False)
    t0 = time.perf_counter()
    s, results = run_batch_results(cases, opts)
    print(f"\ncrash + hang batch: {time.perf_counter() - t0:.1f} s, {s['counts']}, {s['errors']}")
    by = {r.case.id: r for r in results}
    assert by[crash.id].status == "failed" and by[crash.id].error["code"] == "INTERNAL"
    assert "died" in by[crash.id].error["message"]
    assert by[hang.id].status == "failed" and by[hang.id].error["code"] == "TIMEOUT"
    for g in good:
        assert by[g.id].status == "solved", by[g.id].error
        assert by[g.id].metrics.get("guess") != "warm"                 # warm_start=False reached the planner
        assert replay(Plan.load(plan_path(tmp_path, g.id))).passed
    _check_outputs(tmp_path, cases)


def _cli_in_process(args, capsys) -> tuple[int, str]:
    """``ffplan`` in this process (no planning here, so a subprocess would add only its imports): the
    exit code (argparse's SystemExit code included) and stderr.  An exception escaping main fails the test."""
    rc, _, err = _cli_outputs(args, capsys)
    return rc, err


def _cli_outputs(args, capsys) -> tuple[int, str, str]:
    """``ffplan`` in this process: ``(exit code, stdout, stderr)``."""
    capsys.readouterr()
    try:
        rc = cli_main(args)
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def test_inputs_names_files_case_files_and_set(tmp_path, capsys):
    """What cases a command line makes (no planning): names, files, case files, --set, duplicates."""
    pf = tmp_path / "mine.toml"
    shutil.copy(PROBLEMS_DIR / "planar3-reach.toml", pf)
    cf = tmp_path / "c.jsonl"
    grid = grid_cases("planar3-reach", "goal.ee_position", [[0.5, 0.3], [0.6, 0.3]])
    write_case_file(cf, grid)
    over = {"horizon": {"duration": 2.5}}
    cases, errors = collect_cases(["planar3-reach", str(pf), str(cf)], over)
    assert not errors
    # --set is a batch setting (recorded in the folder): the ids are those of the cases without it
    assert [c.id for c in cases] == [case_id("planar3-reach"), case_id(str(pf))] + [g.id for g in grid]
    assert [c.key for c in cases] == [case_id("planar3-reach", over), case_id(str(pf), over)] + [
        case_id("planar3-reach", merge(g.overrides, over)) for g in grid]
    assert all(c.overrides["horizon"] == {"duration": 2.5} for c in cases)
    assert cases[1].problem == str(pf.resolve())
    rc, err = _cli_in_process(["batch", "planar3-nope", "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and "UNKNOWN_PROBLEM" in err and "Traceback" not in err
    rc, err = _cli_in_process(["batch", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and "input not found" in err and "Traceback" not in err
    bad = tmp_path / "bad.jsonl"
    bad.write_text("nope\n")
    rc, err = _cli_in_process(["batch", str(bad), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and "bad.jsonl:1: INVALID_REQUEST" in err and "no case to plan" in err
    rc, err = _cli_in_process(["batch", "planar3-reach", "--out", str(tmp_path / "o"), "--workers", "-1"], capsys)
    assert rc == 2 and "Traceback" not in err
    assert not (tmp_path / "o").exists()                               # nothing planned, no folder


INFEASIBLE_INTERVALS = 11     # scripted_plan fails the cases with this many intervals


def scripted_plan(problem, overrides=None, **kw):
    """No Ipopt: the canned plan of tests/svc_fake_solver.py, or INFEASIBLE for the cases with
    ``horizon.intervals`` = :data:`INFEASIBLE_INTERVALS` (a key the case files may carry)."""
    if (overrides or {}).get("horizon", {}).get("intervals") == INFEASIBLE_INTERVALS:
        raise InfeasibleError("scripted: no plan " + "within the limits and obstacles " * 8, field="goal")
    return svc_fake_solver.fake_plan(problem, overrides, **kw)


def test_cli_settings_user_ids_and_known_failures(tmp_path, capsys):
    """``ffplan batch`` reruns (scripted solver, in this process): user ids, known failures kept,
    other settings refused (exit 2) unless --force, repeated ids refused naming both lines."""
    cf = tmp_path / "c.jsonl"
    cf.write_text(json.dumps({"problem": "planar3-reach", "id": "ok-1"}) + "\n"
                  + json.dumps({"problem": "planar3-reach", "id": "bad-1",
                                "overrides": {"horizon": {"intervals": INFEASIBLE_INTERVALS}}}) + "\n")
    out = tmp_path / "out"
    base = ["batch", str(cf), "--out", str(out), "--workers", "0", "--no-progress", "--json",
            "--solver", f"{__name__}:scripted_plan"]

    def run(*more):
        rc = cli_main(base + list(more))
        o, e = capsys.readouterr()
        return rc, (json.loads(o) if rc != 2 else None), e

    rc, s, _ = run()
    assert rc == 1 and s["counts"]["failed"] == 1 and s["counts"]["known_failed"] == 0
    assert sorted(p.name for p in out.glob("*-1.*.json")) == ["bad-1.error.json", "ok-1.plan.json"]
    rows = {r["id"]: r for r in csv.DictReader((out / "summary.csv").open(newline=""))}
    assert rows["bad-1"]["error_message"].count("obstacles") == 8 and rows["bad-1"]["error_message"].endswith(
        "field: goal")                                                   # the whole message
    err_file = out / "bad-1.error.json"
    kept = (err_file.stat().st_mtime_ns, err_file.read_bytes())
    rc, s, _ = run()
    assert rc == 1 and s["counts"]["known_failed"] == 1 and s["counts"]["planned"] == 1
    assert (err_file.stat().st_mtime_ns, err_file.read_bytes()) == kept   # not solved again
    rc, s, _ = run("--retry-failed")
    assert rc == 1 and s["counts"]["known_failed"] == 0 and s["counts"]["planned"] == 2
    files = sorted(p.name for p in out.iterdir())
    rc, _, err = run("--set", "solver.time_budget_s=60")
    assert rc == 2 and "INVALID_REQUEST" in err and "other settings" in err and "--force" in err
    assert "set: solver.time_budget_s: unset -> 60" in err and "Traceback" not in err
    assert sorted(p.name for p in out.iterdir()) == files
    rc, s, _ = run("--set", "solver.time_budget_s=60", "--force")
    assert rc == 1 and s["counts"]["planned"] == 2 and sorted(p.name for p in out.iterdir()) == files
    assert json.loads((out / "ok-1.plan.json").read_text())["extra"]["overrides"]["solver"] == {"time_budget_s": 60}
    rc, s, _ = run("--set", "solver.time_budget_s=60")                    # the recorded settings now
    assert rc == 1 and s["counts"]["known_failed"] == 1
    dup = tmp_path / "d.jsonl"
    dup.write_text(cf.read_text().replace('"bad-1"', '"ok-1"'))
    rc = cli_main(["batch", str(dup), "--out", str(tmp_path / "dup"), "--workers", "0", "--no-progress",
                   "--solver", f"{__name__}:scripted_plan"])
    err = capsys.readouterr().err
    assert rc == 2 and "'ok-1' is given twice: d.jsonl:1 and d.jsonl:2" in err and not (tmp_path / "dup").exists()


def test_cli_cases_random_and_grid(tmp_path, capsys):
    out = tmp_path / "r.jsonl"
    assert cli_main(["cases", "random", "--problem", "planar3-reach", "--n", "4", "--seed", "3", "-o", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert len(lines) == 4
    assert [json.loads(x)["id"] for x in lines] == [c.id for c in random_cases("planar3-reach", 4, 3)]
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


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_remote_batch_on_a_service_node(main_batch, tmp_path, capsys):
    """``--remote``: the same cases planned by an ``ffplan serve`` node (1 worker, its own process) over
    Zenoh; the ``ffplan batch --remote`` clients run in this process (the planning is the node's)."""
    solved = [c for c in main_batch["cases"] if plan_path(main_batch["out"], c.id).exists()]
    failed = [c for c in main_batch["cases"] if error_path(main_batch["out"], c.id).exists()]
    cases = solved[:3] + failed[:1]
    cf = tmp_path / "remote.jsonl"
    write_case_file(cf, cases)
    ep = f"tcp/127.0.0.1:{_free_port()}"
    rc, _, err = _cli_outputs(["batch", str(cf), "--out", str(tmp_path / "none"), "--remote", ep,
                               "--discovery-timeout", "0.5"], capsys)
    assert rc == 2 and "UNAVAILABLE" in err and "Traceback" not in err
    log = open(tmp_path / "serve.log", "w")
    srv = subprocess.Popen(FFPLAN + ["serve", "--listen", ep, "--workers", "1"], stdout=log, stderr=subprocess.STDOUT)
    try:
        _wait_for(lambda: "ready" in (tmp_path / "serve.log").read_text(), "the node to be ready", 60, proc=srv)
        assert srv.poll() is None, (tmp_path / "serve.log").read_text()
        out = tmp_path / "out"
        rc, stdout, _ = _cli_outputs(["batch", str(cf), "--out", str(out), "--remote", ep, "--workers", "2",
                                      "--json"], capsys)
        assert rc in (0, 1)
        s = json.loads(stdout)
        print(f"\nremote batch: {s['counts']} {s['errors']} in {s['elapsed_s']:.1f} s")
        plans, errs = _check_outputs(out, cases)
        assert s["remote"] == ep and s["counts"]["solved"] == len(plans) and s["counts"]["failed"] == len(errs)
        assert {c.id for c in solved[:3]} <= set(plans)          # what solved locally solves on the node
        for p in _files(out, PLAN_SUFFIX):
            assert replay(Plan.load(p)).passed
        rc, stdout, _ = _cli_outputs(["batch", str(cf), "--out", str(out), "--remote", ep, "--json"], capsys)
        c2 = json.loads(stdout)["counts"]
        known = [e for e in errs if json.loads(error_path(out, e).read_text())["error"]["code"] not in RETRY_CODES]
        assert c2["resumed"] == len(plans) and c2["known_failed"] == len(known)
        assert c2["planned"] == len(errs) - len(known)                  # failures of the machinery only
    finally:
        srv.send_signal(signal.SIGTERM)
        try:
            srv.wait(30)
        except subprocess.TimeoutExpired:
            srv.kill()
            srv.wait(10)
        log.close()
