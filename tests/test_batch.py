"""Batch planning: worker processes with the real planner, resume after SIGKILL / Ctrl-C, bad lines,
atomic files, summary figures, progress bar.

Every planning test here runs planner.api.plan (the real CasADi/Ipopt planner) in at most 2 worker
processes; "replays" means planner.replay.replay (pinocchio) passes on the plan file alone.
Synchronisation with the batch subprocess is by polling the output folder with a deadline.
"""
from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from planner import batch as B
from planner import cases as C
from planner.errors import InvalidRequestError
from planner.plan import Plan
from planner.replay import replay

SEED = 11
N_MAIN = 50                 # the batch: 50 random planar3-reach cases
WORKERS = 2                 # the machine has 2 cores shared with others: never more
DEADLINE_S = 240.0          # [s] bound on any wait for a batch subprocess
POLL_S = 0.01               # [s] polling period of the output folder
FFPLAN = [sys.executable, "-m", "planner.cli"]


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


def _check_outputs(out: Path, cases: list[C.Case]) -> tuple[list[str], list[str]]:
    """Every case has exactly one output file, every JSON file parses, no temporaries remain."""
    plans = _ids(_files(out, B.PLAN_SUFFIX), B.PLAN_SUFFIX)
    errs = _ids(_files(out, B.ERROR_SUFFIX), B.ERROR_SUFFIX)
    assert not set(plans) & set(errs), "a case has both a plan and an error file"
    assert sorted(plans + errs) == sorted(c.id for c in cases)
    for p in out.glob("*.json"):
        json.loads(p.read_text())                     # no truncated file
    assert not list(out.glob(".*.tmp"))
    return plans, errs


# ------------------------------------------------------------------------------------------------
# pure parts: summary figures, progress, atomic files, lock
# ------------------------------------------------------------------------------------------------
def _result(i, status="solved", t=None, fuel=None, att=None, code=None):
    case = C.make_case("planar3-reach", {"goal": {"ee_position": [0.5, 0.01 * i]}})
    m = {"solve_time_s": t, "fuel": fuel, "base_attitude_change_rad": att}
    err = None if status == "solved" else {"code": code, "message": "x"}
    return B.CaseResult(case, status, error=err, metrics=m, wall_s=t)


def test_summary_figures_match_numpy():
    rng = np.random.default_rng(SEED)
    t = rng.uniform(0.01, 0.5, 37)
    fuel = rng.uniform(0.1, 2.0, 37)
    att = rng.uniform(0, 1e-3, 37)
    rs = [_result(i, t=t[i], fuel=fuel[i], att=att[i]) for i in range(37)]
    rs += [_result(100 + i, "failed", code=c) for i, c in enumerate(["INFEASIBLE", "TIMEOUT", "INFEASIBLE"])]
    rs[3].resumed = True
    s = B.summarize(rs, elapsed_s=2.0)
    assert s["counts"] == {"cases": 40, "solved": 37, "failed": 3, "resumed": 1, "planned": 39, "input_errors": 0}
    assert s["errors"] == {"INFEASIBLE": 2, "TIMEOUT": 1}
    for key, x in (("solve_time_s", t), ("fuel", fuel), ("base_attitude_change_rad", att)):
        assert s[key]["n"] == 37
        assert s[key]["median"] == pytest.approx(np.median(x), rel=1e-12)
        assert s[key]["p95"] == pytest.approx(np.percentile(x, 95), rel=1e-12)
        assert s[key]["max"] == pytest.approx(np.max(x), rel=1e-12)
    assert s["throughput_cases_per_s"] == pytest.approx(39 / 2.0)
    text = B.format_summary(s)
    assert "37 solved, 3 failed" in text and "INFEASIBLE 2" in text and "fuel" in text
    json.dumps(s, allow_nan=False)


def test_progress_bar_tty_and_plain():
    buf = io.StringIO()
    p = B.Progress(4, stream=buf, tty=True)
    p.update(resumed=1)
    p._last = 0.0
    p.update(solved=1)
    p._last = 0.0
    p.update(failed=1)
    assert "\r" in buf.getvalue()
    line = p.line()
    assert "3/4" in line and "solved 2" in line and "failed 1" in line and "resumed 1" in line and "ETA" in line
    eta = p.eta_s()
    assert eta is not None and eta >= 0
    p.close()
    assert buf.getvalue().endswith("\n") and "batch done: 3/4" in buf.getvalue()
    plain = io.StringIO()
    q = B.Progress(3, stream=plain, tty=False)
    for _ in range(3):
        q.update(solved=1)
    assert plain.getvalue() == ""                      # quiet when not a TTY ...
    q.close()
    assert plain.getvalue().count("\n") == 1 and "solved 3" in plain.getvalue()   # ... except a final line
    off = io.StringIO()
    B.Progress(1, stream=off, enabled=False).close()
    assert off.getvalue() == ""


def test_atomic_text_and_lock(tmp_path):
    B.write_text_atomic(tmp_path / "a.csv", "x,y\n")
    assert (tmp_path / "a.csv").read_text() == "x,y\n"
    assert not list(tmp_path.glob(".*.tmp"))
    (tmp_path / ".stale.json.abc.tmp").write_text("{")
    with B.DirLock(tmp_path):
        with pytest.raises(InvalidRequestError) as ei:
            with B.DirLock(tmp_path):
                pass
        assert ei.value.field == "out"
        assert B.remove_stale_temporaries(tmp_path) == 1
    with B.DirLock(tmp_path):                          # released
        pass


def test_bad_options(tmp_path):
    case = C.make_case("planar3-reach")
    with pytest.raises(InvalidRequestError):
        B.run_batch([case], B.BatchOptions(out=tmp_path, workers=-1))
    with pytest.raises(InvalidRequestError):
        B.run_batch([case], B.BatchOptions(out=tmp_path, timeout_s=0.0))
    with pytest.raises(InvalidRequestError):
        B.import_function("planner.api")
    with pytest.raises(InvalidRequestError):
        B.import_function("planner.nope:plan")
