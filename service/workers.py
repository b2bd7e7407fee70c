"""A pool of planner worker *processes* with deadlines (DESIGN §4, zenoh facts).

Ipopt cannot be interrupted and holds its thread, so every solve runs in a
worker process that can be killed.  The pool:

* starts ``n`` workers (``multiprocessing`` *spawn* context: a fresh
  interpreter, no inherited Zenoh threads); each imports the solve function
  (``"module:function"``, default ``ffplan.planner.planning.api:plan``) once and reports ready;
* feeds them from a bounded queue: :meth:`WorkerPool.submit` never blocks; it
  raises :class:`~ffplan.planner.errors.BusyError` at once when the queue is full;
* gives every task an absolute deadline (``time.monotonic()``): a task still
  queued at its deadline fails with ``TIMEOUT``; a worker still solving at the
  deadline is killed (SIGKILL), replaced by a fresh one, and the task fails
  with ``TIMEOUT``; a worker that dies fails its task with ``INTERNAL`` and is
  replaced;
* calls each task's ``on_done(TaskResult)`` exactly once, from its dispatcher
  thread (never from the caller's thread).

The solve function is called as ``fn(problem, overrides, time_budget_s=...,
warm_start=..., seed=...)`` and returns a :class:`ffplan.planner.results.plan.Plan` (or a
plan dict).  Typed errors (:class:`~ffplan.planner.errors.FFPlanError`) become error
results with their code; any other exception becomes ``INTERNAL``.

Workers die with the pool's process (``PR_SET_PDEATHSIG`` on Linux, plus a
check of the parent pid between tasks), so a killed server does not leave
solvers behind.
"""
from __future__ import annotations

import collections
import ctypes
import importlib
import importlib.util
import itertools
import json
import logging
import multiprocessing as mp
import os
import signal
import socket
import threading
import time
import traceback
from dataclasses import dataclass, field
from multiprocessing.connection import wait as mp_wait
from typing import Any, Callable

from ffplan.planner.errors import BusyError, FFPlanError, InvalidRequestError

log = logging.getLogger(__name__)

DEFAULT_TARGET = "ffplan.planner.planning.api:plan"
READY_TIMEOUT_S = 120.0      # [s] a worker that has not reported ready by then is killed and replaced
KILL_JOIN_S = 5.0            # [s] wait for a killed worker to be reaped
BUDGET_MARGIN_S = 0.25       # [s] the planner's own time budget ends this much before the hard deadline
MAX_FAST_FAILURES = 5        # consecutive workers dying before ready -> the pool stops restarting


@dataclass
class TaskResult:
    """Outcome of one task.

    Attributes:
        ok: True when the solve function returned a plan.
        payload: the plan JSON (UTF-8 bytes) when ``ok``.
        status: the plan's ``status`` ("solved" / "failed") when ``ok``.
        error: ``{"code", "message", "field"?}`` when not ``ok``.
        worker_pid: pid of the worker that ran it (None if never started).
        queued_s: time waiting in the queue [s]; run_s: dispatch to result [s];
        worker_s: time inside the worker (solve + plan JSON encoding) [s].
    """

    ok: bool
    payload: bytes | None = None
    status: str | None = None
    error: dict | None = None
    worker_pid: int | None = None
    queued_s: float = 0.0
    run_s: float = 0.0
    worker_s: float | None = None

    @property
    def code(self) -> str | None:
        """The error code (None for a plan)."""
        return None if self.ok else (self.error or {}).get("code")


@dataclass
class _Task:
    tid: int
    request: dict
    deadline: float
    on_done: Callable[[TaskResult], None]
    submitted: float
    started: float | None = None
    worker: "_Worker | None" = None


@dataclass
class _Worker:
    wid: int
    proc: Any
    conn: Any
    started: float
    ready: bool = False
    task: _Task | None = None
    tasks_done: int = 0
    dead: bool = False


# --------------------------------------------------------------------------------------------
# the worker process
# --------------------------------------------------------------------------------------------
def _set_pdeathsig() -> None:
    """Ask Linux to SIGKILL this process when its parent dies (no-op elsewhere)."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)     # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass


def resolve_target(target: str) -> Callable:
    """``"package.module:function"`` -> the function (imports the module)."""
    mod, sep, fn = str(target).partition(":")
    if not sep or not mod or not fn:
        raise InvalidRequestError("worker target must be 'module:function'", field="target", value=target,
                                  allowed="e.g. ffplan.planner.planning.api:plan")
    f = getattr(importlib.import_module(mod), fn, None)
    if not callable(f):
        raise InvalidRequestError(f"{mod} has no function {fn}", field="target", value=target)
    return f


def _run_one(fn: Callable, req: dict) -> tuple:
    """Run one request in the worker: ``(ok, payload_bytes | error_dict, status)``."""
    try:
        plan = fn(req["problem"], req.get("overrides"), time_budget_s=req.get("time_budget_s"),
                  warm_start=req.get("warm_start", True), seed=req.get("seed"))
        d = plan if isinstance(plan, dict) else plan.to_dict()
        return True, json.dumps(d, allow_nan=False).encode(), str(d.get("status"))
    except FFPlanError as exc:
        return False, exc.to_dict(), None
    except Exception as exc:   # noqa: BLE001 - the worker must survive and report anything the solver raises
        log.error("solve raised %s\n%s", type(exc).__name__, traceback.format_exc())
        return False, {"code": "INTERNAL", "message": f"{type(exc).__name__}: {exc}"}, None


def _worker_main(conn, target: str, parent_pid: int, log_level: int) -> None:
    """Entry point of a worker process (module level: picklable for spawn)."""
    _set_pdeathsig()
    if os.getppid() != parent_pid:
        os._exit(0)
    signal.signal(signal.SIGINT, signal.SIG_IGN)      # Ctrl-C is the server's to handle
    logging.basicConfig(level=log_level, format=f"%(levelname)s worker[{os.getpid()}] %(name)s: %(message)s")
    try:
        fn = resolve_target(target)
    except (ImportError, FFPlanError) as exc:
        conn.send(("fatal", f"cannot load worker target {target!r}: {exc}"))
        return
    conn.send(("ready", os.getpid()))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None or os.getppid() != parent_pid:
            return
        tid, req = msg
        t0 = time.monotonic()
        ok, out, status = _run_one(fn, req)
        try:
            conn.send(("result", tid, ok, out, status, time.monotonic() - t0))
        except (BrokenPipeError, OSError):
            return


# --------------------------------------------------------------------------------------------
# the pool
# --------------------------------------------------------------------------------------------
class WorkerPool:
    """Worker processes fed from a bounded queue, with per-task deadlines.

    Args:
        n_workers: number of worker processes (>= 1).
        target: solve function ``"module:function"``.
        queue_size: maximum number of tasks *waiting* (running ones not
            counted); a submit beyond it raises :class:`BusyError`.
        start_method: ``"spawn"`` (default) or ``"forkserver"``.
        max_tasks_per_worker: recycle a worker after this many tasks (None: never).
        log_level: logging level inside workers.
    """

    def __init__(self, n_workers: int, *, target: str = DEFAULT_TARGET, queue_size: int = 16,
                 start_method: str = "spawn", max_tasks_per_worker: int | None = None,
                 log_level: int = logging.WARNING):
        if not isinstance(n_workers, int) or n_workers < 1:
            raise InvalidRequestError("workers must be a positive integer", field="workers", value=n_workers,
                                      allowed=">= 1")
        if not isinstance(queue_size, int) or queue_size < 0:
            raise InvalidRequestError("queue must be a non-negative integer", field="queue", value=queue_size,
                                      allowed=">= 0")
        mod = str(target).partition(":")[0]
        if ":" not in str(target) or importlib.util.find_spec(mod) is None:
            raise InvalidRequestError("worker target not found", field="target", value=target,
                                      allowed="an importable 'module:function'")
        self.n_workers = n_workers
        self.target = target
        self.queue_size = queue_size
        self.max_tasks_per_worker = max_tasks_per_worker
        self.log_level = log_level
        self._ctx = mp.get_context(start_method)
        self._lock = threading.Lock()
        self._pending: collections.deque[_Task] = collections.deque()
        self._workers: list[_Worker] = []
        self._ids = itertools.count(1)
        self._wids = itertools.count(1)
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._closing = False
        self._close_deadline: float | None = None
        self._thread: threading.Thread | None = None
        self._ready_event = threading.Event()
        self._fatal: str | None = None
        self._fast_failures = 0
        self.stats_counters = collections.Counter()

    # --- public -------------------------------------------------------------------------
    def start(self, wait_ready_s: float | None = None) -> bool:
        """Spawn the workers and the dispatcher; optionally wait until all are ready.

        Returns True when all workers are ready (or not waited for).
        """
        with self._lock:
            if self._thread is not None:
                return self.ready_count() == self.n_workers
            for _ in range(self.n_workers):
                self._spawn()
            self._thread = threading.Thread(target=self._loop, name="ffplan-dispatcher", daemon=True)
            self._thread.start()
        if wait_ready_s is None:
            return True
        return self.wait_ready(wait_ready_s)

    def wait_ready(self, timeout_s: float) -> bool:
        """Block until every worker has reported ready (or the pool failed); True if all ready."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self._fatal is not None:
                return False
            if self.ready_count() >= self.n_workers:
                return True
            self._ready_event.wait(min(0.1, max(0.0, end - time.monotonic())))
            self._ready_event.clear()
        return self.ready_count() >= self.n_workers

    def ready_count(self) -> int:
        return sum(1 for w in self._workers if w.ready and not w.dead)

    @property
    def fatal(self) -> str | None:
        """Why the pool stopped restarting workers (None while healthy)."""
        return self._fatal

    def submit(self, request: dict, deadline: float, on_done: Callable[[TaskResult], None]) -> int:
        """Queue one task; returns its id.  Never blocks.

        Args:
            request: ``{"problem", "overrides"?, "seed"?, "warm_start"?, "timeout_s"?,
                "budget_from_deadline"?}``.  The solve function gets ``time_budget_s`` =
                the time left to the deadline (minus a small margin) when it starts,
                or None (its own default) when ``budget_from_deadline`` is false; the
                deadline is enforced by killing the worker either way.
            deadline: absolute ``time.monotonic()`` by which the result is due.
            on_done: called once, from the dispatcher thread, with the :class:`TaskResult`.

        Raises:
            BusyError: the queue is full, or the pool is shutting down.
        """
        with self._lock:
            if self._closing:
                self.stats_counters["rejected"] += 1
                raise BusyError("node is shutting down", hint="send the request to another node")
            if self._fatal is not None:
                raise FFPlanError(f"worker pool is broken: {self._fatal}")
            idle = sum(1 for w in self._workers if w.ready and not w.dead and w.task is None)
            waiting = max(0, len(self._pending) - idle)
            if waiting >= self.queue_size:
                self.stats_counters["rejected"] += 1
                raise BusyError(f"queue full ({waiting} waiting, {self.n_workers} workers busy)", field="queue",
                                value=waiting, allowed=f"at most {self.queue_size} waiting",
                                hint="retry later or on another node")
            task = _Task(tid=next(self._ids), request=dict(request), deadline=float(deadline),
                         on_done=on_done, submitted=time.monotonic())
            if idle and not self._pending:
                # fast path: hand it to an idle worker from this thread (no dispatcher wake-up on the way)
                w = next(w for w in self._workers if w.ready and not w.dead and w.task is None)
                if not self._start_locked(w, task, task.submitted):
                    self._pending.append(task)
            else:
                self._pending.append(task)
        self._wake()          # the dispatcher re-computes its deadlines
        return task.tid

    def stats(self) -> dict:
        """Load figures: workers, ready, busy, queue (waiting), queue_max, timeouts, restarts, ..."""
        with self._lock:
            live = [w for w in self._workers if not w.dead]
            return {
                "workers": self.n_workers,
                "ready": sum(1 for w in live if w.ready),
                "busy": sum(1 for w in live if w.task is not None),
                "queue": len(self._pending),
                "queue_max": self.queue_size,
                "completed": self.stats_counters["completed"],
                "timeouts": self.stats_counters["timeouts"],
                "restarts": self.stats_counters["restarts"],
                "crashes": self.stats_counters["crashes"],
                "rejected": self.stats_counters["rejected"],
                "worker_pids": [w.proc.pid for w in live],
                "closing": self._closing,
                "fatal": self._fatal,
            }

    def worker_pids(self) -> list[int]:
        with self._lock:
            return [w.proc.pid for w in self._workers if not w.dead and w.proc.pid is not None]

    def shutdown(self, grace_s: float = 10.0) -> None:
        """Stop taking work; let queued and running tasks finish for up to ``grace_s``;
        fail whatever is left with ``BUSY`` ("node shut down"); stop the workers."""
        with self._lock:
            if not self._closing:
                self._closing = True
                self._close_deadline = time.monotonic() + max(0.0, grace_s)
            else:
                self._close_deadline = min(self._close_deadline or 0.0, time.monotonic() + max(0.0, grace_s))
            thread = self._thread
        self._wake()
        if thread is not None:
            thread.join(max(0.0, grace_s) + KILL_JOIN_S + 5.0)
        else:
            self._stop_workers()
        for s in (self._wake_r, self._wake_w):
            try:
                s.close()
            except OSError:
                pass

    def hurry(self) -> None:
        """During :meth:`shutdown`: end the grace period now (safe to call from a signal handler)."""
        if self._closing:
            self._close_deadline = time.monotonic()
            self._wake()

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.shutdown(grace_s=0.0)

    # --- internals ----------------------------------------------------------------------
    def _wake(self) -> None:
        try:
            self._wake_w.send(b"x")
        except (BlockingIOError, OSError):
            pass

    def _spawn(self) -> _Worker:
        """Start one worker (caller holds the lock or is the dispatcher)."""
        parent, child = self._ctx.Pipe(duplex=True)
        proc = self._ctx.Process(target=_worker_main, name="ffplan-worker",
                                 args=(child, self.target, os.getpid(), self.log_level), daemon=True)
        proc.start()
        child.close()
        w = _Worker(wid=next(self._wids), proc=proc, conn=parent, started=time.monotonic())
        self._workers.append(w)
        log.debug("started worker %d (pid %s)", w.wid, proc.pid)
        return w

    def _kill(self, w: _Worker) -> None:
        w.dead = True
        try:
            w.proc.kill()
        except (OSError, ValueError):
            pass
        w.proc.join(KILL_JOIN_S)
        try:
            w.conn.close()
        except OSError:
            pass
        with self._lock:
            if w in self._workers:
                self._workers.remove(w)
        try:
            w.proc.close()
        except ValueError:
            pass

    def _replace(self, w: _Worker, reason: str) -> None:
        """Kill ``w`` (if alive) and start a fresh worker unless closing / broken."""
        ready_before = w.ready
        self._kill(w)
        self._respawn(ready_before, reason)

    def _respawn(self, ready_before: bool, reason: str) -> None:
        with self._lock:
            if self._closing:
                return
            if not ready_before:
                self._fast_failures += 1
                if self._fast_failures >= MAX_FAST_FAILURES and self._fatal is None:
                    self._fatal = f"{self._fast_failures} workers died before becoming ready ({reason})"
                    log.error("worker pool broken: %s", self._fatal)
                    self._ready_event.set()
                    return
            self.stats_counters["restarts"] += 1
            self._spawn()
        log.info("replaced worker (%s)", reason)

    def _finish(self, task: _Task, result: TaskResult) -> None:
        now = time.monotonic()
        if task.started is not None:
            result.queued_s = task.started - task.submitted
            result.run_s = now - task.started
        else:
            result.queued_s = now - task.submitted
        with self._lock:
            self.stats_counters["completed"] += 1
        try:
            task.on_done(result)
        except Exception:   # noqa: BLE001 - a failing callback must not stop the dispatcher
            log.exception("on_done callback of task %d raised", task.tid)

    def _timeout_result(self, task: _Task, started: bool) -> TaskResult:
        timeout = task.request.get("timeout_s")
        t = f" of {timeout:g} s" if isinstance(timeout, (int, float)) else ""
        msg = (f"solve exceeded its timeout{t}; the worker was stopped" if started
               else f"request waited in the queue past its timeout{t}")
        return TaskResult(ok=False, error={"code": "TIMEOUT", "message": msg, "field": "timeout_s"})

    def _start_locked(self, w: _Worker, task: _Task, now: float) -> bool:
        """Send ``task`` to the idle worker ``w`` (caller holds the lock). False if the pipe is broken."""
        req = dict(task.request)
        if req.pop("budget_from_deadline", True):
            remaining = task.deadline - now
            budget = remaining - min(BUDGET_MARGIN_S, 0.2 * remaining)
            req["time_budget_s"] = max(0.01, budget)
        else:
            req["time_budget_s"] = None       # the solve function's own default budget
        # mark first: the worker may answer before send() returns to this thread
        task.started = time.monotonic()
        task.worker = w
        w.task = task
        try:
            w.conn.send((task.tid, req))
        except (BrokenPipeError, OSError, ValueError):
            task.started = task.worker = w.task = None
            return False
        return True

    def _assign(self) -> None:
        """Give pending tasks to idle ready workers; fail expired pending tasks."""
        now = time.monotonic()
        expired, broken = [], []
        with self._lock:
            idle = [w for w in self._workers if w.ready and not w.dead and w.task is None]
            while self._pending:
                task = self._pending[0]
                if task.deadline <= now:
                    expired.append(self._pending.popleft())
                    continue
                if not idle:
                    break
                w = idle.pop(0)
                self._pending.popleft()
                if not self._start_locked(w, task, now):
                    self._pending.appendleft(task)
                    broken.append(w)
        for task in expired:
            self.stats_counters["timeouts"] += 1
            self._finish(task, self._timeout_result(task, started=False))
        for w in broken:
            self._replace(w, "pipe broken at dispatch")
        if broken:
            self._assign()

    def _on_message(self, w: _Worker) -> None:
        try:
            msg = w.conn.recv()
        except (EOFError, OSError):
            self._on_death(w)
            return
        kind = msg[0]
        if kind == "ready":
            w.ready = True
            with self._lock:
                self._fast_failures = 0
            self._ready_event.set()
        elif kind == "fatal":
            with self._lock:
                self._fatal = str(msg[1])
            log.error("worker cannot start: %s", msg[1])
            self._ready_event.set()
            self._on_death(w, restart=False)
        elif kind == "result":
            _, tid, ok, out, status, worker_s = msg
            with self._lock:
                task = w.task
                if task is None or task.tid != tid:
                    log.warning("worker %d sent a result for task %s it does not hold", w.wid, tid)
                    return
                w.task = None
                w.tasks_done += 1
            if ok:
                res = TaskResult(ok=True, payload=out, status=status, worker_pid=w.proc.pid, worker_s=worker_s)
            else:
                res = TaskResult(ok=False, error=out, worker_pid=w.proc.pid, worker_s=worker_s)
            self._finish(task, res)
            if self.max_tasks_per_worker and w.tasks_done >= self.max_tasks_per_worker and not self._closing:
                with self._lock:
                    w.dead = True                      # retire it before submit() can pick it
                try:
                    w.conn.send(None)
                except OSError:
                    pass
                self._replace(w, f"recycled after {w.tasks_done} tasks")

    def _on_death(self, w: _Worker, restart: bool = True) -> None:
        if w.dead:
            return
        task = w.task
        w.task = None
        try:
            w.proc.join(0.5)
            code = w.proc.exitcode
        except (ValueError, AssertionError):
            code = None
        if task is not None:
            with self._lock:
                self.stats_counters["crashes"] += 1
            self._finish(task, TaskResult(ok=False, worker_pid=w.proc.pid, error={
                "code": "INTERNAL", "message": f"the worker process died during the solve (exit code {code})"}))
        if restart:
            self._replace(w, f"worker died (exit code {code})")
        else:
            self._kill(w)

    def _stop_workers(self) -> None:
        with self._lock:
            workers = list(self._workers)
        for w in workers:
            try:
                w.conn.send(None)
            except OSError:
                pass
        end = time.monotonic() + 2.0
        for w in workers:
            w.proc.join(max(0.0, end - time.monotonic()))
            self._kill(w)

    def _loop(self) -> None:
        try:
            self._loop_inner()
        except Exception:   # noqa: BLE001 - log, then fail everything rather than hang callers
            log.exception("dispatcher crashed")
            with self._lock:
                self._fatal = "dispatcher crashed"
            self._fail_all("INTERNAL", "the node's dispatcher crashed")
        finally:
            self._stop_workers()

    def _fail_all(self, code: str, message: str) -> None:
        with self._lock:
            pending = list(self._pending)
            self._pending.clear()
            running = [w for w in self._workers if w.task is not None]
        for t in pending:
            self._finish(t, TaskResult(ok=False, error={"code": code, "message": message}))
        for w in running:
            t, w.task = w.task, None
            pid = w.proc.pid
            self._kill(w)                      # abandoned mid-solve: nothing to wait for
            self._finish(t, TaskResult(ok=False, worker_pid=pid, error={"code": code, "message": message}))

    def _loop_inner(self) -> None:
        while True:
            self._assign()
            now = time.monotonic()
            with self._lock:
                workers = [w for w in self._workers if not w.dead]
                deadlines = [w.task.deadline for w in workers if w.task is not None]
                deadlines += [t.deadline for t in self._pending]
                deadlines += [w.started + READY_TIMEOUT_S for w in workers if not w.ready]
                closing, close_deadline = self._closing, self._close_deadline
                idle_all = not self._pending and all(w.task is None for w in workers)
            if closing and idle_all:
                return
            if closing and close_deadline is not None:
                if now >= close_deadline:
                    self._fail_all("BUSY", "the node shut down before the solve finished")
                    return
                deadlines.append(close_deadline)
            timeout = max(0.0, min(deadlines) - now) if deadlines else 1.0
            objs = [self._wake_r] + [w.conn for w in workers] + [w.proc.sentinel for w in workers]
            ready = mp_wait(objs, timeout=min(timeout, 1.0))
            if self._wake_r in ready:
                try:
                    while self._wake_r.recv(4096):
                        pass
                except (BlockingIOError, OSError):
                    pass
            for w in workers:
                if w.dead:
                    continue
                if w.conn in ready:
                    # drain every message the worker has sent (ready + result may both be waiting)
                    while not w.dead:
                        try:
                            has = w.conn.poll()
                        except (OSError, EOFError):
                            has = True
                        if not has:
                            break
                        self._on_message(w)
                if not w.dead and w.proc.sentinel in ready:
                    try:
                        pending_msg = w.conn.poll()
                    except (OSError, EOFError):
                        pending_msg = False
                    if pending_msg:
                        self._on_message(w)
                    if not w.dead:
                        self._on_death(w)
            now = time.monotonic()
            for w in workers:
                if w.dead:
                    continue
                with self._lock:
                    task = w.task if (w.task is not None and w.task.deadline <= now) else None
                    if task is not None:
                        w.task = None
                        w.dead = True                  # no submit() may pick it in the meantime
                        self.stats_counters["timeouts"] += 1
                if task is not None:
                    log.warning("task %d passed its deadline: killing worker pid %s", task.tid, w.proc.pid)
                    pid, ready_before = w.proc.pid, w.ready
                    self._kill(w)                      # SIGKILL: Ipopt cannot be interrupted
                    res = self._timeout_result(task, started=True)
                    res.worker_pid = pid
                    self._finish(task, res)            # answer first, then pay for the new process
                    self._respawn(ready_before, "deadline passed")
                elif not w.ready and now - w.started > READY_TIMEOUT_S:
                    self._replace(w, "not ready in time")
