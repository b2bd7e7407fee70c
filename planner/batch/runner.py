"""Running a batch: many cases, resumable, in this process, in worker processes or on the service.

:func:`run_batch_results` locks the output folder (:mod:`ffplan.planner.batch.store`), checks and
records its settings (:mod:`ffplan.planner.batch.settings`: a rerun with other settings is refused
unless forced, and a forced one plans every case again), skips the cases already done and the
known failures (:mod:`ffplan.planner.batch.resume`), plans the others and writes one file per
case (:class:`ffplan.planner.batch.writer.Writer`) and the summary (:mod:`ffplan.planner.batch.report`).

**Workers.** ``workers`` processes of a :class:`ffplan.planner.pool.WorkerPool`, each calling the
solve function (default :func:`ffplan.planner.planning.session.plan`) one case at a time; the resume
checks (plan replays) run in the workers too.  A worker that dies (segfault, OOM kill) fails only
its case and is replaced; with a ``timeout_s`` a worker still busy ``2 timeout_s + kill_grace_s``
after it took a case is killed (Ipopt cannot be interrupted) and the case fails with ``TIMEOUT``
(a case's own ``timeout_s`` wins over the batch's).  A worker's first plan fills the process's
caches (NLP builds, workspace analysis): when it fails with ``TIMEOUT`` it is tried once more in
the same, now warm, worker (``extra.batch.cold_retry`` says so; hence the factor 2).  Workers
ignore SIGINT (this process handles Ctrl-C) and die with their parent, so a SIGKILLed batch
leaves no orphan writing into the folder.  Only this process writes files.

**Remote.** With ``remote=ENDPOINT`` the cases are sent to the planning service through a client
that the caller injects (``connect(endpoint, discovery_timeout_s)``, e.g. the CLI's
:func:`ffplan.planner.cli.batch.open_remote_client`), ``workers`` requests in flight; problem
files are sent inline (:func:`remote_problem`).
"""
from __future__ import annotations

import json
import logging
import math
import os
import queue
import signal
import threading
import time
import tomllib
from collections import deque
from concurrent.futures import FIRST_COMPLETED, Future
from concurrent.futures import wait as futures_wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Protocol

from ffplan.planner.batch.cases import Case, is_problem_path, unique_cases, with_settings
from ffplan.planner.batch.progress import Progress
from ffplan.planner.batch.report import CaseResult, summarize, write_summary
from ffplan.planner.batch.resume import VERIFY_CALL, check_done, check_failed
from ffplan.planner.batch.settings import check_settings, make_settings
from ffplan.planner.batch.store import DirLock, error_path, plan_path, remove_stale_temporaries
from ffplan.planner.batch.writer import Writer
from ffplan.planner.errors import FFPlanError, InvalidRequestError
from ffplan.planner.pool import DEFAULT_TARGET, TaskResult, WorkerPool, resolve_target
from ffplan.planner.pool.worker import plan_dict, solve

log = logging.getLogger(__name__)

DEFAULT_SOLVER = DEFAULT_TARGET
KILL_GRACE_S = 10.0          # [s] beyond the time budget before a busy worker is killed
WAIT_TICK_S = 0.5            # [s] how often the pool runner looks at the pool's health while waiting


class RemoteClient(Protocol):
    """What remote batches need of a service client (:class:`ffplan.service.client.PlanClient`)."""

    def submit(self, problem, overrides: dict | None = None, *, timeout_s: float | None = None,
               warm_start: bool = True) -> Future: ...

    def close(self) -> None: ...


Connect = Callable[[str, float], RemoteClient]


@dataclass
class BatchOptions:
    """Options of :func:`run_batch`.

    Attributes:
        out: output folder.
        workers: worker processes (or concurrent remote requests); default ``os.cpu_count()``;
            0 plans in this process (no timeout enforcement).
        timeout_s: per-case time budget [s] passed to the planner; a worker still busy
            ``2 timeout_s + kill_grace_s`` after taking a case is killed (case: TIMEOUT).
        remote: Zenoh endpoint of the planning service (``tcp/127.0.0.1:7447``); None plans locally.
        solver: ``"module:function"`` with the signature of :func:`ffplan.planner.planning.session.plan`.
        resume: skip cases with a replaying plan on disk, and known failures (see ``retry_failed``).
        retry_failed: plan again the cases whose error file on disk is a known failure.
        force: plan in a folder whose recorded settings differ (every case is planned again and
            the new settings are recorded); without it such a run raises InvalidRequestError.
        set_overrides: overrides deep-merged over every case's own (a setting: recorded in the
            folder, not part of the case ids; :func:`ffplan.planner.batch.cases.with_settings`).
        kill_grace_s: see ``timeout_s`` [s].
        progress: show the progress bar (stderr); progress_stream: where (default stderr).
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
    retry_failed: bool = False
    force: bool = False
    set_overrides: dict | None = None
    kill_grace_s: float = KILL_GRACE_S
    progress: bool = True
    progress_stream: Any = None
    discovery_timeout_s: float = 5.0
    warm_start: bool = True


def case_budget(case: Case, opts: BatchOptions) -> float | None:
    """The planner's time budget of ``case`` [s]: its own ``timeout_s``, else the batch's (or None)."""
    return case.timeout_s if case.timeout_s is not None else opts.timeout_s


def plan_request(case: Case, opts: BatchOptions) -> dict:
    """The plan task of ``case`` (:mod:`ffplan.planner.pool.worker`)."""
    return {"problem": case.problem, "overrides": case.overrides or None, "time_budget_s": case_budget(case, opts),
            "warm_start": opts.warm_start, "id": case.id}


def remote_problem(problem):
    """What a service request carries for a case's problem: names as they are, problem files inline.

    A node only knows its shipped problems by name, so a problem file is read here and sent as an
    inline problem (its ``name`` defaulting to the file stem, as
    :func:`ffplan.planner.problem.loading.load_problem` does).

    Raises:
        InvalidRequestError: the file cannot be read or is not TOML.
    """
    if isinstance(problem, str) and is_problem_path(problem):
        p = Path(problem)
        try:
            with open(p, "rb") as f:
                d = tomllib.load(f)
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise InvalidRequestError(f"cannot read problem file {p}: {exc}", field="problem", value=str(p)) from exc
        d.setdefault("name", p.stem)
        return d
    return problem


# --------------------------------------------------------------------------------------------------
# the three ways to plan the cases
# --------------------------------------------------------------------------------------------------
def _run_inprocess(todo: list[Case], opts: BatchOptions, writer: Writer) -> None:
    fn = resolve_target(opts.solver, field="solver")
    for case in todo:
        t0 = time.perf_counter()
        plan, err = solve(fn, plan_request(case, opts))
        res = {"plan": plan} if plan is not None else {"error": err}
        res["wall_s"] = time.perf_counter() - t0
        writer.record(case, res)


def _answer(res: TaskResult, limit_s: float | None, opts: BatchOptions) -> dict:
    """A pool result as the writer's answer ``{"plan" | "error", "wall_s", "cold_retry"?}``."""
    wall = res.worker_s if res.worker_s is not None else res.run_s
    if res.ok:
        out = {"plan": json.loads(res.payload)}
    elif res.killed:
        out = {"error": {"code": "TIMEOUT", "message": f"no answer within {limit_s:.3g} s (budget + "
                                                       f"{opts.kill_grace_s:g} s grace); worker killed"}}
    else:
        out = {"error": res.error}
    out["wall_s"] = wall
    out.update(res.info)
    return out


def _run_pool(verify: list[Case], todo: list[Case], opts: BatchOptions, writer: Writer, nworkers: int) -> None:
    """Worker processes: first the resume checks of ``verify`` (replay of the plans on disk), then
    the plans of ``todo`` and of every ``verify`` case whose check failed."""
    tasks = [("verify", c) for c in verify] + [("plan", c) for c in todo]
    try:
        pool = WorkerPool(min(nworkers, len(tasks)), target=opts.solver, queue_size=2 * len(tasks) + 1,
                          retry_cold_timeout=True, single_threaded=True, name="ffplan-batch")
    except InvalidRequestError as exc:
        raise InvalidRequestError(f"solver not found: {exc.message}", field="solver", value=opts.solver,
                                  allowed="an importable 'module:function'") from exc
    answers: queue.SimpleQueue = queue.SimpleQueue()
    out = str(opts.out)
    outstanding = 0

    def submit(kind: str, case: Case) -> None:
        nonlocal outstanding
        t = case_budget(case, opts)
        limit = None if t is None else (2 * t if kind == "plan" else t) + opts.kill_grace_s
        req = plan_request(case, opts) if kind == "plan" else {"call": VERIFY_CALL, "args": {"out": out, "case": case}}
        pool.submit(req, None, lambda res: answers.put((kind, case, limit, res)), run_limit_s=limit)
        outstanding += 1

    pool.start()
    try:
        for kind, case in tasks:
            submit(kind, case)
        while outstanding:
            try:
                kind, case, limit, res = answers.get(timeout=WAIT_TICK_S)
            except queue.Empty:
                if pool.fatal:
                    raise InvalidRequestError(f"worker processes cannot start: {pool.fatal}", field="solver",
                                              value=opts.solver, hint="run with -v and check one case with ffplan plan")
                continue
            outstanding -= 1
            if kind == "plan":
                writer.record(case, _answer(res, limit, opts))
                continue
            r, why = (res.value["result"], res.value["reason"]) if res.ok else \
                (None, f"resume check lost: {(res.error or {}).get('message')}")
            if not writer.resumed(case, r, why):
                submit("plan", case)
    finally:
        pool.shutdown(grace_s=0.0)


def _run_remote(todo: list[Case], opts: BatchOptions, writer: Writer, inflight: int, connect: Connect) -> None:
    """Send the cases to the planning service, ``inflight`` requests at a time (the client balances nodes)."""
    client = connect(opts.remote, opts.discovery_timeout_s)
    pending = deque(todo)
    futs: dict = {}

    def submit(case: Case) -> None:
        try:
            fut = client.submit(remote_problem(case.problem), case.overrides or None,
                                timeout_s=case_budget(case, opts), warm_start=opts.warm_start)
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
            done, _ = futures_wait(list(futs), timeout=1.0, return_when=FIRST_COMPLETED)
            for f in done:
                case, t0 = futs.pop(f)
                wall = time.perf_counter() - t0
                try:
                    reply = f.result()
                    res = {"plan": plan_dict(getattr(reply, "plan", reply)), "wall_s": wall,
                           "node": getattr(reply, "node", None)}
                except FFPlanError as exc:
                    res = {"error": exc.to_dict(), "wall_s": wall}
                except Exception as exc:  # noqa: BLE001 -- a transport failure fails this case only
                    res = {"error": {"code": "INTERNAL", "message": f"{type(exc).__name__}: {exc}"}, "wall_s": wall}
                writer.record(case, res)
    finally:
        client.close()


# --------------------------------------------------------------------------------------------------
# the batch
# --------------------------------------------------------------------------------------------------
def run_batch(cases: list[Case], opts: BatchOptions, *, input_errors: list | None = None,
              connect: Connect | None = None) -> dict:
    """:func:`run_batch_results` without the per-case results: the summary."""
    return run_batch_results(cases, opts, input_errors=input_errors, connect=connect)[0]


def _check_options(opts: BatchOptions, connect: Connect | None) -> int:
    """The number of workers of ``opts`` (validated)."""
    if opts.workers is not None and (not isinstance(opts.workers, int) or opts.workers < 0):
        raise InvalidRequestError("bad number of workers", field="workers", value=opts.workers, allowed=">= 0")
    if opts.timeout_s is not None and not (opts.timeout_s > 0 and math.isfinite(opts.timeout_s)):
        raise InvalidRequestError("bad timeout", field="timeout", value=opts.timeout_s, allowed="> 0 s")
    if opts.remote and connect is None:
        raise InvalidRequestError("a remote batch needs a service client", field="remote", value=opts.remote,
                                  hint="pass connect=ffplan.planner.cli.batch.open_remote_client")
    return (os.cpu_count() or 1) if opts.workers is None else opts.workers


def _known_failure(out: Path, case: Case, writer: Writer) -> bool:
    """True when ``case`` has a known failure on disk (recorded by ``writer``; not planned again)."""
    return error_path(out, case.id).exists() and writer.known_failure(case, *check_failed(out, case))


def run_batch_results(cases: list[Case], opts: BatchOptions, *, input_errors: list | None = None,
                      connect: Connect | None = None) -> tuple[dict, list[CaseResult]]:
    """Plan every case (resuming from ``opts.out``), write the files and the summary.

    ``connect(endpoint, discovery_timeout_s)`` opens the service client of a remote batch
    (``opts.remote``); it is called only when some case is left to plan.

    Returns ``(summary, results)``: :func:`ffplan.planner.batch.report.summarize` of the run and one
    :class:`CaseResult` per case answered (resumed ones included), in input order.

    Identical cases (same computed id) are planned once; an id given twice otherwise is an error.
    On Ctrl-C (KeyboardInterrupt) the workers are killed, and the summary of what is done is
    written and returned with ``interrupted: true``.

    Raises:
        InvalidRequestError: bad options, a repeated case id (field ``id``), the output folder is
            locked by another batch, or it was planned with other settings and not ``opts.force``
            (field ``settings``).
    """
    out = Path(opts.out)
    nworkers = _check_options(opts, connect)
    n_in = len(cases)
    cases = unique_cases([with_settings(c, opts.set_overrides) for c in cases])
    if len(cases) < n_in:
        log.info("%d duplicate case(s) merged", n_in - len(cases))
    settings = make_settings(cases, solver=opts.solver, timeout_s=opts.timeout_s, warm_start=opts.warm_start,
                             set_overrides=opts.set_overrides,
                             info={"remote": opts.remote, "workers": nworkers})
    t0 = time.monotonic()
    with DirLock(out):
        remove_stale_temporaries(out)
        resume = opts.resume and not check_settings(out, settings, force=opts.force)
        progress = Progress(len(cases), stream=opts.progress_stream, enabled=opts.progress)
        writer = Writer(out, progress)
        verify = [c for c in cases if resume and plan_path(out, c.id).exists()]
        todo = [c for c in cases if not (resume and plan_path(out, c.id).exists())]
        if resume and not opts.retry_failed:
            todo = [c for c in todo if not _known_failure(out, c, writer)]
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
                    _run_remote(todo, opts, writer, max(1, nworkers), connect)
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
