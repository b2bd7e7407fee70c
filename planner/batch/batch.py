"""Batch planning: many cases, worker processes (or the service's nodes), resume, summary.

Layout of an output folder ``DIR``::

    DIR/<case id>.plan.json     one per solved case (plan JSON ffplan/plan@1, extra.batch names the case)
    DIR/<case id>.error.json    one per failed case (schema ffplan/batch-error@1)
    DIR/summary.csv             one row per case of the last run
    DIR/summary.json            the summary (also printed by ``ffplan batch --json``)
    DIR/.batch.lock             held (flock) while a batch writes to DIR

Every file is written atomically (temporary file in ``DIR``, fsync, rename), so a
reader — or a rerun after Ctrl-C or SIGKILL — never sees a partial file; stale
temporaries of a killed run are removed by the next run, which holds the lock.

**Resume.** A case is skipped when ``<id>.plan.json`` exists, parses, names the
case (``extra.batch.case_id``), is ``solved`` and passes :func:`ffplan.planner.results.replay.replay`.
Anything else (missing, unreadable, failed, not replaying, an earlier error)
is planned again.

**Workers.** ``workers`` processes of the ``spawn`` start method, each calling
the solve function (default :func:`ffplan.planner.planning.api.plan`) one case at a time, fed by
the parent through a pipe so the parent knows which case each worker holds.
A worker that dies (segfault, OOM kill) fails only its case and is replaced;
with a ``timeout_s`` a worker still busy ``timeout_s + kill_grace_s`` after it
started a case is killed (Ipopt cannot be interrupted) and the case fails with
``TIMEOUT`` (a case's own ``timeout_s`` wins over the batch's).  A worker's
first plan fills the process's caches (NLP builds, workspace analysis): when it
fails with ``TIMEOUT`` it is tried once more in the same, now warm, worker
(``extra.batch.cold_retry`` says so).  Workers ignore SIGINT (the parent handles Ctrl-C) and, on Linux,
die with their parent (``PR_SET_PDEATHSIG``), so a SIGKILLed batch leaves no
orphan writing into ``DIR``.  Only the parent writes files.

**Remote.** With ``remote=ENDPOINT`` the cases are sent to the planning service
(:class:`ffplan.service.client.PlanClient`: discovery, least-loaded node, fail-over) with
``workers`` requests in flight; problem files are sent inline.
"""
from __future__ import annotations

import csv
import ctypes
import fcntl
import importlib
import io
import json
import logging
import math
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
import traceback
from collections import Counter, deque
from dataclasses import dataclass, field
from multiprocessing.connection import wait as mp_wait
from pathlib import Path
from typing import Any, Callable, Iterable

from ffplan.planner.batch.cases import Case
from ffplan.planner.errors import FFPlanError, InvalidRequestError
from ffplan.planner.results.plan import SCHEMA as PLAN_SCHEMA
from ffplan.planner.results.plan import write_json_atomic, write_text_atomic  # noqa: F401  (write_text_atomic re-exported)

log = logging.getLogger(__name__)

DEFAULT_SOLVER = "ffplan.planner.planning.api:plan"
ERROR_SCHEMA = "ffplan/batch-error@1"
SUMMARY_SCHEMA = "ffplan/batch-summary@1"
PLAN_SUFFIX = ".plan.json"
ERROR_SUFFIX = ".error.json"
LOCK_NAME = ".batch.lock"
KILL_GRACE_S = 10.0          # [s] beyond timeout_s before a busy worker is killed
CSV_FIELDS = ("id", "problem", "label", "source", "status", "error_code", "resumed", "solve_time_s", "wall_s",
              "ipopt_iterations", "ee_error_m", "base_attitude_change_rad", "fuel", "effort",
              "min_sigma_jstar", "max_ee_dev_m", "file", "error_message", "overrides")
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


# --------------------------------------------------------------------------------------------------
# files
# --------------------------------------------------------------------------------------------------


def plan_path(out: Path, cid: str) -> Path:
    return out / f"{cid}{PLAN_SUFFIX}"


def error_path(out: Path, cid: str) -> Path:
    return out / f"{cid}{ERROR_SUFFIX}"


class DirLock:
    """Exclusive ``flock`` on ``DIR/.batch.lock`` (released by the kernel if the process dies)."""

    def __init__(self, out: Path):
        self.path = out / LOCK_NAME
        self.fd: int | None = None

    def __enter__(self):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as exc:
            os.close(self.fd)
            self.fd = None
            raise InvalidRequestError(f"another batch is writing to {self.path.parent}", field="out",
                                      value=str(self.path.parent), hint="wait for it or choose another --out") from exc
        os.ftruncate(self.fd, 0)
        os.write(self.fd, f"{os.getpid()}\n".encode())
        return self

    def __exit__(self, *exc):
        if self.fd is not None:
            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = None


def remove_stale_temporaries(out: Path) -> int:
    """Delete ``.*.tmp`` files left by a killed run (call only while holding :class:`DirLock`)."""
    n = 0
    for p in out.glob(".*.tmp"):
        try:
            p.unlink()
            n += 1
        except OSError:
            pass
    if n:
        log.info("removed %d stale temporary file(s) in %s", n, out)
    return n


# --------------------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------------------
@dataclass
class CaseResult:
    """What the summary knows of one case."""

    case: Case
    status: str                      # "solved" | "failed"
    error: dict | None = None        # {"code", "message", "field"?}
    metrics: dict = field(default_factory=dict)
    verification: dict = field(default_factory=dict)
    wall_s: float | None = None      # [s] in the worker, from request to answer
    resumed: bool = False
    file: str | None = None
    finished_s: float | None = None  # [s] since the batch started planning, when the answer was recorded

    def row(self) -> dict:
        m = self.metrics or {}
        e = self.error or {}
        return {"id": self.case.id, "problem": self.case.problem_name, "label": self.case.label or "",
                "source": self.case.source, "status": self.status, "error_code": e.get("code", ""),
                "resumed": int(self.resumed), "solve_time_s": m.get("solve_time_s"), "wall_s": self.wall_s,
                "ipopt_iterations": m.get("ipopt_iterations"), "ee_error_m": m.get("ee_error_m"),
                "base_attitude_change_rad": m.get("base_attitude_change_rad"), "fuel": m.get("fuel"),
                "effort": m.get("effort"), "min_sigma_jstar": m.get("min_sigma_jstar"),
                "max_ee_dev_m": (self.verification or {}).get("max_ee_dev_m"), "file": self.file or "",
                "error_message": e.get("message", ""),
                "overrides": json.dumps(self.case.overrides, sort_keys=True)}


def _num(x) -> float | None:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return None
    return float(x) if math.isfinite(x) else None


def _percentile(xs: list[float], p: float) -> float | None:
    """Linear-interpolated percentile (numpy's default) of a list; None when empty."""
    if not xs:
        return None
    s = sorted(xs)
    k = (len(s) - 1) * p / 100.0
    lo, hi = int(math.floor(k)), int(math.ceil(k))
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


def _stats(xs: list[float]) -> dict:
    return {"n": len(xs), "median": _percentile(xs, 50), "p95": _percentile(xs, 95),
            "max": max(xs) if xs else None}


def summarize(results: list[CaseResult], *, input_errors: list | None = None, out: Path | None = None,
              elapsed_s: float | None = None, workers: int | None = None, remote: str | None = None,
              interrupted: bool = False) -> dict:
    """The batch summary (schema ``ffplan/batch-summary@1``).

    ``counts``: cases, solved, failed, resumed (skipped because a replaying plan was on disk),
    planned (run now), input_errors; ``errors``: failed cases by error code; ``solve_time_s``,
    ``wall_s``, ``fuel``, ``base_attitude_change_rad``, ``ee_error_m``, ``max_ee_dev_m``,
    ``ipopt_iterations``: ``{n, median, p95, max}`` over the solved cases; ``by_problem``: counts and
    median solve time per problem; ``throughput_cases_per_s`` over the cases planned in this run.
    """
    solved = [r for r in results if r.status == "solved"]
    failed = [r for r in results if r.status != "solved"]
    planned = [r for r in results if not r.resumed]

    def col(rs, key, src="metrics"):
        return [v for v in (_num((getattr(r, src) or {}).get(key)) for r in rs) if v is not None]

    by_problem: dict[str, dict] = {}
    for r in results:
        b = by_problem.setdefault(r.case.problem_name, {"cases": 0, "solved": 0, "failed": 0, "_t": []})
        b["cases"] += 1
        b["solved" if r.status == "solved" else "failed"] += 1
        t = _num((r.metrics or {}).get("solve_time_s"))
        if r.status == "solved" and t is not None:
            b["_t"].append(t)
    for b in by_problem.values():
        b["median_solve_time_s"] = _percentile(b.pop("_t"), 50)
    wall_planned = [r.wall_s for r in planned if r.wall_s is not None]
    return {
        "schema": SUMMARY_SCHEMA,
        "out": str(out) if out is not None else None,
        "interrupted": interrupted,
        "workers": workers,
        "remote": remote,
        "elapsed_s": elapsed_s,
        "counts": {"cases": len(results), "solved": len(solved), "failed": len(failed),
                   "resumed": sum(r.resumed for r in results), "planned": len(planned),
                   "input_errors": len(input_errors or [])},
        "errors": dict(sorted(Counter((r.error or {}).get("code", "UNKNOWN") for r in failed).items())),
        "solve_time_s": _stats(col(solved, "solve_time_s")),
        "wall_s": _stats([r.wall_s for r in solved if r.wall_s is not None]),
        "ipopt_iterations": _stats(col(solved, "ipopt_iterations")),
        "fuel": _stats(col(solved, "fuel")),
        "base_attitude_change_rad": _stats(col(solved, "base_attitude_change_rad")),
        "ee_error_m": _stats(col(solved, "ee_error_m")),
        "max_ee_dev_m": _stats(col(solved, "max_ee_dev_m", "verification")),
        "throughput_cases_per_s": (len(planned) / elapsed_s if elapsed_s and planned else None),
        "sum_wall_planned_s": sum(wall_planned) if wall_planned else None,
        "by_problem": by_problem,
        "input_error_lines": [e.to_dict() if hasattr(e, "to_dict") else e for e in (input_errors or [])],
        "failed_cases": [{"id": r.case.id, "source": r.case.source, **(r.error or {})} for r in failed],
    }


def _fmt(x, unit="", digits=3) -> str:
    if x is None:
        return "-"
    if unit == "ms":
        return f"{1e3 * x:.1f} ms"
    return f"{x:.{digits}g}{(' ' + unit) if unit else ''}"


def format_summary(s: dict) -> str:
    """Human table of a :func:`summarize` result."""
    c = s["counts"]
    lines = []
    head = (f"batch {'(interrupted) ' if s.get('interrupted') else ''}{s.get('out') or ''}: {c['cases']} cases: "
            f"{c['solved']} solved, {c['failed']} failed; {c['resumed']} resumed from disk, {c['planned']} planned"
            + (f", {c['input_errors']} bad input lines" if c["input_errors"] else ""))
    lines.append(head)
    if s.get("elapsed_s") is not None:
        tp = s.get("throughput_cases_per_s")
        lines.append(f"  elapsed {s['elapsed_s']:.2f} s with {s.get('remote') or str(s.get('workers')) + ' worker(s)'}"
                     + (f", {tp:.2f} cases/s" if tp else ""))
    if s["errors"]:
        lines.append("  failures: " + ", ".join(f"{k} {v}" for k, v in s["errors"].items()))
    lines.append(f"  {'figure (solved cases)':<28}{'n':>5}{'median':>14}{'p95':>14}{'max':>14}")
    rows = [("solve time", "solve_time_s", "ms"), ("wall per case", "wall_s", "ms"),
            ("Ipopt iterations", "ipopt_iterations", ""), ("end-effector error [m]", "ee_error_m", ""),
            ("base attitude change [rad]", "base_attitude_change_rad", ""), ("fuel [N s + N m s]", "fuel", ""),
            ("replay ee deviation [m]", "max_ee_dev_m", "")]
    for title, key, unit in rows:
        st = s[key]
        if not st["n"]:
            continue
        lines.append(f"  {title:<28}{st['n']:>5}{_fmt(st['median'], unit):>14}{_fmt(st['p95'], unit):>14}"
                     f"{_fmt(st['max'], unit):>14}")
    if len(s["by_problem"]) > 1:
        lines.append(f"  {'problem':<28}{'cases':>7}{'solved':>8}{'failed':>8}{'median solve':>14}")
        for name, b in s["by_problem"].items():
            lines.append(f"  {name:<28}{b['cases']:>7}{b['solved']:>8}{b['failed']:>8}"
                         f"{_fmt(b['median_solve_time_s'], 'ms'):>14}")
    for f in s["failed_cases"][:10]:
        lines.append(f"  failed {f['id']} ({f.get('source', '')}): {f.get('code')}: "
                     f"{str(f.get('message', ''))[:100]}")
    if len(s["failed_cases"]) > 10:
        lines.append(f"  ... and {len(s['failed_cases']) - 10} more failed cases (see summary.csv)")
    return "\n".join(lines)


def write_summary(out: Path, results: list[CaseResult], summary: dict) -> None:
    """``summary.csv`` (one row per case) and ``summary.json``, both atomically."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS)
    w.writeheader()
    for r in results:
        w.writerow({k: ("" if v is None else v) for k, v in r.row().items()})
    write_text_atomic(out / "summary.csv", buf.getvalue())
    write_json_atomic(out / "summary.json", summary, indent=1)


# --------------------------------------------------------------------------------------------------
# resume
# --------------------------------------------------------------------------------------------------
def check_done(out: Path, case: Case) -> tuple[CaseResult | None, str]:
    """A :class:`CaseResult` when ``case`` has a plan on disk that names it, is solved and replays.

    Returns ``(result, "")`` or ``(None, reason)`` (reason empty when there is no plan file).
    """
    from ffplan.planner.results.plan import Plan
    from ffplan.planner.results.replay import replay
    p = plan_path(out, case.id)
    if not p.exists():
        return None, ""
    try:
        plan = Plan.load(p)
    except FFPlanError as exc:
        return None, f"unreadable plan file: {exc}"
    meta = (plan.extra or {}).get("batch", {}) if isinstance(plan.extra, dict) else {}
    if meta.get("case_id") != case.id:
        return None, f"plan file names case {meta.get('case_id')!r}"
    if plan.status != "solved":
        return None, f"plan status {plan.status!r}"
    try:
        rep = replay(plan)
    except FFPlanError as exc:
        return None, f"replay error: {exc}"
    if not rep.passed:
        return None, "replay failed: " + "; ".join(rep.reasons)
    ver = dict(plan.verification or {})
    ver["max_ee_dev_m"] = rep.max_ee_dev_m
    return CaseResult(case, "solved", metrics=dict(plan.metrics or {}), verification=ver,
                      wall_s=_num(meta.get("wall_s")), resumed=True, file=p.name), ""


# --------------------------------------------------------------------------------------------------
# the worker side
# --------------------------------------------------------------------------------------------------
def import_function(path: str) -> Callable:
    """``"package.module:function"`` -> the function.

    Raises:
        InvalidRequestError: bad format, module or attribute not found.
    """
    if not isinstance(path, str) or ":" not in path:
        raise InvalidRequestError("solver must be 'module:function'", field="solver", value=path)
    mod, _, name = path.partition(":")
    try:
        m = importlib.import_module(mod)
    except ImportError as exc:
        raise InvalidRequestError(f"cannot import solver module {mod}: {exc}", field="solver", value=path) from exc
    fn = getattr(m, name, None)
    if not callable(fn):
        raise InvalidRequestError(f"{mod} has no function {name}", field="solver", value=path)
    return fn


def _set_pdeathsig() -> None:
    """Linux: ask the kernel to SIGKILL this process when its parent dies."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)    # PR_SET_PDEATHSIG = 1
    except OSError:
        log.debug("prctl(PR_SET_PDEATHSIG) not available")


def _plan_to_dict(plan) -> dict:
    if hasattr(plan, "to_dict"):
        return plan.to_dict()
    if isinstance(plan, dict):
        return plan
    raise TypeError(f"solver returned {type(plan).__name__}, not a Plan")


def _code(res: dict) -> str | None:
    if "plan" in res:
        return (res["plan"].get("error") or {}).get("code") if res["plan"].get("status") != "solved" else None
    return (res.get("error") or {}).get("code")


def solve_request(fn: Callable, req: dict, timeout_s: float | None, warm_start: bool = True) -> dict:
    """Run one case through ``fn`` and wrap the outcome: ``{"plan": dict}`` or ``{"error": {...}}``.

    ``req["timeout_s"]`` (the case's own budget) wins over ``timeout_s``; ``warm_start=False`` is
    passed on to the planner (each case then starts from its own seed, independent of the order in
    which a worker met the cases).  Every exception of the
    case is caught here on purpose: one bad case must not stop the batch.
    """
    if req.get("timeout_s") is not None:
        timeout_s = req["timeout_s"]
    t0 = time.perf_counter()
    try:
        kw = {} if warm_start else {"warm_start": False}
        plan = fn(req["problem"], req["overrides"] or None, time_budget_s=timeout_s, **kw)
        res = {"plan": _plan_to_dict(plan)}
    except FFPlanError as exc:
        res = {"error": exc.to_dict()}
    except Exception as exc:  # noqa: BLE001 -- a crash in one case becomes that case's INTERNAL error
        res = {"error": {"code": "INTERNAL", "message": f"{type(exc).__name__}: {exc}",
                         "traceback": traceback.format_exc(limit=20)}}
    res["wall_s"] = time.perf_counter() - t0
    return res


def verify_request(req: dict) -> dict:
    """Worker side of the resume check: ``{"result": CaseResult | None, "reason": str}``."""
    try:
        r, why = check_done(Path(req["out"]), req["case"])
    except Exception as exc:  # noqa: BLE001 -- an unexpected failure only means "plan it again"
        r, why = None, f"check failed: {type(exc).__name__}: {exc}"
    return {"result": r, "reason": why}


def _worker_main(conn, solver: str, timeout_s: float | None, warm_start: bool = True) -> None:
    """Worker process loop: receive a request, answer it, until ``None`` or the pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _set_pdeathsig()
    if os.getppid() == 1:          # parent died before prctl took effect
        return
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s[worker]: %(message)s")
    try:
        fn = import_function(solver)
    except FFPlanError as exc:
        conn.send({"fatal": exc.to_dict()})
        return
    conn.send({"ready": os.getpid()})
    first = True
    while True:
        try:
            req = conn.recv()
        except (EOFError, OSError):
            return
        if req is None:
            return
        if req.get("kind") == "verify":
            res = verify_request(req)
        else:
            res = solve_request(fn, req, timeout_s, warm_start)
            if first and _code(res) == "TIMEOUT":
                # The first plan of a process fills its caches (NLP build, workspace analysis); a
                # budget that ran out on that alone says nothing of the case: try it once more, warm.
                cold = res["wall_s"]
                res = solve_request(fn, req, timeout_s, warm_start)
                res["cold_retry"] = {"first_wall_s": cold}
            first = False
        res["id"] = req["id"]
        try:
            conn.send(res)
        except (BrokenPipeError, OSError):
            return


class _Worker:
    def __init__(self, ctx, index: int, solver: str, timeout_s: float | None, warm_start: bool = True):
        self.index = index
        parent, child = ctx.Pipe(duplex=True)
        self.conn = parent
        saved = {k: os.environ.get(k) for k in THREAD_ENV}
        for k in THREAD_ENV:                           # one BLAS thread per worker process
            os.environ.setdefault(k, "1")
        try:
            self.proc = ctx.Process(target=_worker_main, args=(child, solver, timeout_s, warm_start),
                                    name=f"ffplan-batch-{index}", daemon=True)
            self.proc.start()
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        child.close()
        self.case: Case | None = None
        self.kind = "plan"
        self.started = 0.0
        self.deadline: float | None = None
        self.ready = False

    def send(self, kind: str, case: Case, out: Path, deadline_s: float | None = None) -> None:
        """Hand ``case`` to the worker; ``deadline_s`` [s] from now it is killed if still busy."""
        self.case, self.kind = case, kind
        self.started = time.monotonic()
        self.deadline = None if deadline_s is None else self.started + deadline_s
        if kind == "verify":
            self.conn.send({"kind": "verify", "id": case.id, "case": case, "out": str(out)})
        else:
            self.conn.send({"kind": "plan", **case.request()})

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(5)
        self.conn.close()

    def stop(self) -> None:
        try:
            self.conn.send(None)
        except (BrokenPipeError, OSError):
            pass
        self.proc.join(2)
        if self.proc.is_alive():
            self.kill()
        else:
            self.conn.close()


# --------------------------------------------------------------------------------------------------
# progress
# --------------------------------------------------------------------------------------------------
class Progress:
    """A one-line progress bar on ``stream`` (stderr): done / total, solved, failed, rate and ETA.

    Redraws in place (at most 10 times a second) when ``stream`` is a TTY; otherwise prints only the
    final line (:meth:`close`).  ``enabled=False`` prints nothing at all.
    """

    def __init__(self, total: int, *, stream=None, enabled: bool = True, tty: bool | None = None, width: int = 24):
        self.stream = stream if stream is not None else sys.stderr
        self.total = total
        self.enabled = enabled
        self.tty = (self.stream.isatty() if hasattr(self.stream, "isatty") else False) if tty is None else tty
        self.width = width
        self.solved = self.failed = self.resumed = 0
        self.t0 = time.monotonic()
        self._last = 0.0
        self._planned_done = 0

    def update(self, *, solved: int = 0, failed: int = 0, resumed: int = 0) -> None:
        """Count answers: ``solved`` / ``failed`` cases planned now, ``resumed`` cases found done on disk."""
        self.solved += solved + resumed
        self.failed += failed
        self.resumed += resumed
        self._planned_done += solved + failed
        now = time.monotonic()
        if self.enabled and self.tty and (now - self._last > 0.1 or self.done >= self.total):
            self._last = now
            self.stream.write("\r" + self.line() + "\x1b[K")
            self.stream.flush()

    @property
    def done(self) -> int:
        return self.solved + self.failed

    def eta_s(self) -> float | None:
        """Remaining time [s] from the rate of the cases planned so far (None before the first)."""
        el = time.monotonic() - self.t0
        if self._planned_done == 0 or el <= 0:
            return None
        return (self.total - self.done) * el / self._planned_done

    def line(self) -> str:
        frac = self.done / self.total if self.total else 1.0
        fill = int(round(frac * self.width))
        eta = self.eta_s()
        el = time.monotonic() - self.t0
        eta_s = "-" if eta is None else f"{int(eta) // 60}:{int(eta) % 60:02d}"
        rate = self._planned_done / el if el > 0 else 0.0
        return (f"batch [{'#' * fill}{'.' * (self.width - fill)}] {self.done}/{self.total}  solved {self.solved}"
                f"  failed {self.failed}" + (f"  resumed {self.resumed}" if self.resumed else "")
                + f"  {rate:.2f}/s  ETA {eta_s}")

    def close(self, note: str = "") -> None:
        if not self.enabled:
            return
        el = time.monotonic() - self.t0
        end = (f"batch done: {self.done}/{self.total}  solved {self.solved}  failed {self.failed}"
               f"  resumed {self.resumed}  in {el:.1f} s{note}")
        self.stream.write(("\r" + end + "\x1b[K\n") if self.tty else end + "\n")
        self.stream.flush()


# --------------------------------------------------------------------------------------------------
# the runner
# --------------------------------------------------------------------------------------------------
@dataclass
class BatchOptions:
    """Options of :func:`run_batch`.

    Attributes:
        out: output folder.
        workers: worker processes (or concurrent remote requests); default ``os.cpu_count()``;
            0 plans in this process (no timeout enforcement).
        timeout_s: per-case time budget [s] passed to the planner; a worker still busy
            ``timeout_s + kill_grace_s`` after taking a case is killed (case: TIMEOUT).
        remote: Zenoh endpoint of the planning service (``tcp/127.0.0.1:7447``); None plans locally.
        solver: ``"module:function"`` with the signature of :func:`ffplan.planner.planning.api.plan`.
        resume: skip cases with a replaying plan on disk.
        progress: show the progress bar (stderr).
        discovery_timeout_s: with ``remote``, how long to wait for a first live node [s].
        warm_start: let the planner start from the nearest plan it solved before (per worker
            process; faster, but a case's outcome can depend on what its worker solved earlier).
    """

    out: Path
    workers: int | None = None
    timeout_s: float | None = None
    remote: str | None = None
    solver: str = DEFAULT_SOLVER
    resume: bool = True
    kill_grace_s: float = KILL_GRACE_S
    progress: bool = True
    progress_stream: Any = None
    discovery_timeout_s: float = 5.0
    warm_start: bool = True


class _Writer:
    """Turns answers into files and :class:`CaseResult` (parent side; the only writer)."""

    def __init__(self, out: Path, progress: Progress):
        self.out = out
        self.progress = progress
        self.results: dict[str, CaseResult] = {}
        self.t0 = time.monotonic()
        self.not_replaying = 0

    def resumed(self, case: Case, r: CaseResult | None, why: str) -> bool:
        """Record the resume check of ``case``; True when it is done (a replaying plan on disk)."""
        if r is not None:
            self.results[case.id] = r
            self.progress.update(resumed=1)
            return True
        if why:
            self.not_replaying += 1
            log.warning("case %s: planning again (%s)", case.id, why)
        return False

    def record(self, case: Case, res: dict) -> CaseResult:
        wall = _num(res.get("wall_s"))
        batch_meta = {"case_id": case.id, "source": case.source, "overrides": case.overrides,
                      "label": case.label, "wall_s": wall}
        if res.get("cold_retry"):
            batch_meta["cold_retry"] = res["cold_retry"]
        pp, ep = plan_path(self.out, case.id), error_path(self.out, case.id)
        plan = res.get("plan")
        if plan is not None and plan.get("schema") == PLAN_SCHEMA and plan.get("status") == "solved":
            plan = dict(plan)
            extra = dict(plan.get("extra") or {})
            extra["batch"] = batch_meta
            plan["extra"] = extra
            write_json_atomic(pp, plan)
            _unlink(ep)
            r = CaseResult(case, "solved", metrics=dict(plan.get("metrics") or {}),
                           verification=dict(plan.get("verification") or {}), wall_s=wall, file=pp.name)
        else:
            if plan is not None:
                err = plan.get("error") or {"code": "SOLVER_FAILED", "message": f"plan status {plan.get('status')!r}"}
                metrics = dict(plan.get("metrics") or {})
                ver = dict(plan.get("verification") or {})
            else:
                err = res.get("error") or {"code": "INTERNAL", "message": "no answer"}
                metrics, ver = {}, {}
            doc = {"schema": ERROR_SCHEMA, "case_id": case.id, "problem": case.problem, "overrides": case.overrides,
                   "source": case.source, "label": case.label, "status": "failed", "error": err,
                   "metrics": metrics, "verification": ver, "wall_s": wall}
            if res.get("cold_retry"):
                doc["cold_retry"] = res["cold_retry"]
            write_json_atomic(ep, doc, indent=1)
            _unlink(pp)
            r = CaseResult(case, "failed", error=err, metrics=metrics, verification=ver, wall_s=wall, file=ep.name)
        r.finished_s = time.monotonic() - self.t0
        self.results[case.id] = r
        self.progress.update(solved=int(r.status == "solved"), failed=int(r.status != "solved"))
        log.debug("case %s: %s", case.id, r.status if r.error is None else r.error.get("code"))
        return r


def _unlink(p: Path) -> None:
    try:
        p.unlink()
    except FileNotFoundError:
        pass


def _run_inprocess(todo: Iterable[Case], opts: BatchOptions, writer: _Writer) -> None:
    fn = import_function(opts.solver)
    for case in todo:
        writer.record(case, solve_request(fn, case.request(), opts.timeout_s, opts.warm_start))


def _run_pool(verify: list[Case], todo: list[Case], opts: BatchOptions, writer: _Writer, nworkers: int) -> None:
    """Worker processes: first the resume checks of ``verify`` (replay of the plans on disk), then
    the plans of ``todo`` and of every ``verify`` case whose check failed."""
    ctx = mp.get_context("spawn")
    tasks = deque([("verify", c) for c in verify] + [("plan", c) for c in todo])
    workers: list[_Worker] = []
    restarts = 0
    max_restarts = 4 * nworkers + len(tasks)

    def deadline_for(kind: str, case: Case) -> float | None:
        t = case.timeout_s if case.timeout_s is not None else opts.timeout_s
        if t is None:
            return None
        # a cold first plan may be retried once in the worker (see _worker_main): allow for both
        return (2 * t if kind == "plan" else t) + opts.kill_grace_s
    out = Path(opts.out)

    def spawn(i):
        w = _Worker(ctx, i, opts.solver, opts.timeout_s, opts.warm_start)
        workers.append(w)
        return w

    def fail_worker(w: _Worker, err: dict):
        nonlocal restarts
        case, kind = w.case, w.kind
        w.kill()
        workers.remove(w)
        if case is not None:
            if kind == "verify":
                writer.resumed(case, None, f"resume check lost: {err['message']}")
                tasks.append(("plan", case))
            else:
                writer.record(case, {"error": err, "wall_s": time.monotonic() - w.started})
        if tasks:
            restarts += 1
            if restarts > max_restarts:
                raise InvalidRequestError("worker processes keep dying; giving up", field="workers",
                                          value=nworkers, hint="run with -v and check one case with ffplan plan")
            spawn(w.index)

    def drain(w: _Worker) -> None:
        """Handle every message waiting on ``w``'s pipe (EOF is left to the sentinel)."""
        while True:
            try:
                if not w.conn.poll(0):
                    return
                msg = w.conn.recv()
            except (EOFError, OSError):
                return
            if "ready" in msg:
                w.ready = True
            elif "fatal" in msg:
                raise InvalidRequestError(msg["fatal"]["message"], field="solver", value=opts.solver)
            else:
                case, kind, w.case = w.case, w.kind, None
                if case is None or msg.get("id") != case.id:
                    continue
                if kind == "verify":
                    if not writer.resumed(case, msg.get("result"), msg.get("reason", "")):
                        tasks.append(("plan", case))
                else:
                    writer.record(case, msg)

    try:
        for i in range(min(nworkers, len(tasks))):
            spawn(i)
        while tasks or any(w.case is not None for w in workers):
            for w in workers:
                if w.ready and w.case is None and tasks:
                    kind, case = tasks.popleft()
                    w.send(kind, case, out, deadline_for(kind, case))
            if not workers:
                break
            conns = {w.conn: w for w in workers}
            sentinels = {w.proc.sentinel: w for w in workers}
            timeout = 1.0
            dls = [w.deadline for w in workers if w.case is not None and w.deadline is not None]
            if dls:
                timeout = min(1.0, max(0.0, min(dls) - time.monotonic()))
            ready = mp_wait(list(conns) + list(sentinels), timeout=timeout)
            for obj in ready:
                w = conns.get(obj)
                if w is not None and w in workers:
                    drain(w)
            for obj in ready:
                w = sentinels.get(obj)
                if w is None or w not in workers:
                    continue
                drain(w)                              # an answer sent just before exiting
                w.proc.join(1)
                code = w.proc.exitcode
                why = f"signal {-code}" if code is not None and code < 0 else f"exit code {code}"
                log.warning("worker %d died (%s) on case %s", w.index, why, w.case.id if w.case else "-")
                fail_worker(w, {"code": "INTERNAL", "message": f"worker process died ({why})"})
            now = time.monotonic()
            for w in list(workers):
                if w.case is not None and w.deadline is not None and now > w.deadline:
                    lim = w.deadline - w.started
                    log.warning("case %s exceeded %.1f s; killing worker %d", w.case.id, lim, w.index)
                    fail_worker(w, {"code": "TIMEOUT", "message": f"no answer within {lim:.3g} s (budget "
                                    f"+ {opts.kill_grace_s:g} s grace); worker killed"})
    finally:
        for w in workers:
            if w.case is not None:
                w.kill()
            else:
                w.stop()


def remote_problem(problem):
    """What a service request carries for a case's problem: names as they are, problem files inline.

    A node only knows its shipped problems by name, so a problem file is read here and sent as an
    inline problem (its ``name`` defaulting to the file stem, as :func:`ffplan.planner.problem.problem.load_problem`
    does).

    Raises:
        InvalidRequestError: the file cannot be read or is not TOML.
    """
    from ffplan.planner.batch.cases import is_problem_path
    if isinstance(problem, str) and is_problem_path(problem):
        import tomllib
        p = Path(problem)
        try:
            with open(p, "rb") as f:
                d = tomllib.load(f)
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise InvalidRequestError(f"cannot read problem file {p}: {exc}", field="problem", value=str(p)) from exc
        d.setdefault("name", p.stem)
        return d
    return problem


def open_remote_client(endpoint: str, discovery_timeout_s: float = 5.0):
    """A :class:`ffplan.service.client.PlanClient` connected to ``endpoint`` with at least one live node.

    Raises:
        InvalidRequestError: the service package is not installed.
        ServiceUnavailableError: no planning node is live at ``endpoint`` within the discovery time.
    """
    try:
        from ffplan.service.client import PlanClient
    except ImportError as exc:
        raise InvalidRequestError("--remote needs ffplan.service.client, which is not installed", field="remote",
                                  value=endpoint) from exc
    from ffplan.planner.errors import ServiceUnavailableError
    client = PlanClient(connect=endpoint, discovery_timeout_s=discovery_timeout_s)
    if not client.wait_for_nodes(1, timeout_s=discovery_timeout_s):
        client.close()
        raise ServiceUnavailableError(f"no ffplan node is live at {endpoint}", field="remote", value=endpoint,
                                      hint="start one with `ffplan serve --listen ENDPOINT`")
    return client


def _run_remote(todo: list[Case], opts: BatchOptions, writer: _Writer, inflight: int) -> None:
    """Send the cases to the planning service, ``inflight`` requests at a time (the client balances nodes)."""
    from concurrent.futures import FIRST_COMPLETED
    from concurrent.futures import wait as fwait
    client = open_remote_client(opts.remote, opts.discovery_timeout_s)
    pending = deque(todo)
    futs: dict = {}

    def submit(case: Case) -> None:
        try:
            t = case.timeout_s if case.timeout_s is not None else opts.timeout_s
            fut = client.submit(remote_problem(case.problem), case.overrides or None, timeout_s=t,
                                warm_start=opts.warm_start)
        except FFPlanError as exc:
            writer.record(case, {"error": exc.to_dict(), "wall_s": 0.0})
            return
        futs[fut] = (case, time.perf_counter())

    try:
        while pending or futs:
            while pending and len(futs) < inflight:
                submit(pending.popleft())
            if not futs:
                continue
            done, _ = fwait(list(futs), timeout=1.0, return_when=FIRST_COMPLETED)
            for f in done:
                case, t0 = futs.pop(f)
                wall = time.perf_counter() - t0
                try:
                    reply = f.result()
                    res = {"plan": _plan_to_dict(getattr(reply, "plan", reply)), "wall_s": wall,
                           "node": getattr(reply, "node", None)}
                except FFPlanError as exc:
                    res = {"error": exc.to_dict(), "wall_s": wall}
                except Exception as exc:  # noqa: BLE001 -- a transport failure fails this case only
                    res = {"error": {"code": "INTERNAL", "message": f"{type(exc).__name__}: {exc}"}, "wall_s": wall}
                writer.record(case, res)
    finally:
        client.close()


def run_batch(cases: list[Case], opts: BatchOptions, *, input_errors: list | None = None) -> dict:
    """:func:`run_batch_results` without the per-case results: the summary."""
    return run_batch_results(cases, opts, input_errors=input_errors)[0]


def run_batch_results(cases: list[Case], opts: BatchOptions, *, input_errors: list | None = None
                      ) -> tuple[dict, list[CaseResult]]:
    """Plan every case (resuming from ``opts.out``), write the files and the summary.

    Returns ``(summary, results)``: :func:`summarize` of the run and one :class:`CaseResult` per case
    answered (resumed ones included), in input order.

    Duplicate cases (same id) are planned once.  On Ctrl-C (KeyboardInterrupt) the workers are
    killed, and the summary of what is done is written and returned with ``interrupted: true``.

    Raises:
        InvalidRequestError: bad options, the output folder is locked by another batch.
    """
    out = Path(opts.out)
    if opts.workers is not None and (not isinstance(opts.workers, int) or opts.workers < 0):
        raise InvalidRequestError("bad number of workers", field="workers", value=opts.workers, allowed=">= 0")
    if opts.timeout_s is not None and not (opts.timeout_s > 0 and math.isfinite(opts.timeout_s)):
        raise InvalidRequestError("bad timeout", field="timeout", value=opts.timeout_s, allowed="> 0 s")
    nworkers = (os.cpu_count() or 1) if opts.workers is None else opts.workers
    uniq: dict[str, Case] = {}
    for c in cases:
        uniq.setdefault(c.id, c)
    if len(uniq) < len(cases):
        log.info("%d duplicate case(s) merged", len(cases) - len(uniq))
    cases = list(uniq.values())
    t0 = time.monotonic()
    with DirLock(out):
        remove_stale_temporaries(out)
        progress = Progress(len(cases), stream=opts.progress_stream, enabled=opts.progress)
        writer = _Writer(out, progress)
        verify = [c for c in cases if opts.resume and plan_path(out, c.id).exists()]
        todo = [c for c in cases if not (opts.resume and plan_path(out, c.id).exists())]
        progress.t0 = writer.t0 = time.monotonic()
        progress.update()                             # draw 0/N at once (TTY only)
        interrupted = False
        try:
            if opts.remote or nworkers == 0:
                for c in verify:                      # resume checks here (no worker pool needed)
                    if not writer.resumed(c, *check_done(out, c)):
                        todo.append(c)
                verify = []
            if todo or verify:
                if opts.remote:
                    _run_remote(todo, opts, writer, max(1, nworkers))
                elif nworkers == 0:
                    _run_inprocess(todo, opts, writer)
                else:
                    _run_pool(verify, todo, opts, writer, nworkers)
        except KeyboardInterrupt:
            interrupted = True
        old_int = None
        if threading.current_thread() is threading.main_thread():
            old_int = signal.signal(signal.SIGINT, signal.SIG_IGN)   # a second Ctrl-C: let the summary finish
        try:
            return _finish(cases, writer, progress, out, t0, input_errors, nworkers, opts, interrupted)
        finally:
            if old_int is not None:
                signal.signal(signal.SIGINT, old_int)


def _finish(cases, writer, progress, out, t0, input_errors, nworkers, opts, interrupted):
    """Summary of a run (written to ``out``) and the results in input order."""
    results = [writer.results[c.id] for c in cases if c.id in writer.results]
    elapsed = time.monotonic() - t0
    summary = summarize(results, input_errors=input_errors, out=out, elapsed_s=elapsed,
                        workers=nworkers, remote=opts.remote, interrupted=interrupted)
    summary["counts"]["remaining"] = len(cases) - len(results)
    summary["counts"]["not_replaying_replanned"] = writer.not_replaying
    write_summary(out, results, summary)
    progress.close(" (interrupted; rerun the same command to finish)" if interrupted else "")
    return summary, results
