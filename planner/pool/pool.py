"""A pool of killable planner worker processes with deadlines (used by batch and the service).

The pool:

* starts ``n`` workers (``multiprocessing`` *spawn* context: a fresh interpreter, no inherited
  Zenoh threads), each running :func:`ffplan.planner.pool.worker.worker_main`;
* feeds them from a bounded queue: :meth:`WorkerPool.submit` never blocks; it raises
  :class:`~ffplan.planner.errors.BusyError` at once when the queue is full;
* gives every task an optional absolute deadline (``time.monotonic()``) and an optional run limit
  [s] from dispatch: a task whose deadline passes before it starts fails with ``TIMEOUT`` and
  never reaches a worker; a task still solving at its deadline is answered ``TIMEOUT`` then, and
  its worker is killed and replaced only if it is still solving ``kill_grace_s`` later; at the
  run limit the worker is killed at once (``TaskResult.killed``); a worker that dies fails its
  task with ``INTERNAL`` and is replaced (:mod:`ffplan.planner.pool.dispatcher`);
* caps each worker's address space (``memory_limit_mb``, :func:`~ffplan.planner.pool.worker.set_memory_limit`):
  a solve that runs out of it fails with ``RESOURCE_LIMIT`` and its worker is replaced;
* calls each task's ``on_done(TaskResult)`` exactly once, from its dispatcher thread (a task
  refused by :meth:`WorkerPool.submit` raises instead).

Workers die with the pool's process (``PR_SET_PDEATHSIG``), so a killed parent leaves no solver
behind.
"""
from __future__ import annotations

import importlib.util
import itertools
import logging
import multiprocessing as mp
import threading
import time
from typing import Callable

from ffplan.planner.errors import BusyError, FFPlanError, InvalidRequestError
from ffplan.planner.pool.dispatcher import KILL_GRACE_S, KILL_JOIN_S, Dispatcher
from ffplan.planner.pool.task import Task, TaskResult
from ffplan.planner.pool.worker import DEFAULT_TARGET, check_memory_limit, default_memory_limit_mb

log = logging.getLogger(__name__)


def _importable(target) -> bool:
    """Whether ``target`` is ``module:function`` with a module that can be found (not imported)."""
    mod, sep, name = str(target).partition(":")
    if not sep or not mod or not name:
        return False
    try:
        return importlib.util.find_spec(mod) is not None
    except (ImportError, ValueError):       # a parent package that does not exist
        return False


class WorkerPool:
    """Worker processes fed from a bounded queue, with per-task deadlines.

    Args:
        n_workers: number of worker processes (>= 1).
        target: solve function ``"module:function"``.
        queue_size: maximum number of tasks *waiting* (running ones not counted); a submit beyond
            it raises :class:`BusyError`.
        start_method: ``"spawn"`` (default) or ``"forkserver"``.
        max_tasks_per_worker: recycle a worker after this many tasks (None: never).
        log_level: logging level inside workers.
        retry_cold_timeout: a worker's first plan that ends in ``TIMEOUT`` is tried once more in
            the same, now warm, worker (its result says so in ``info["cold_retry"]``).
        single_threaded: start workers with one BLAS / OpenMP thread each
            (:func:`~ffplan.planner.pool.worker.single_threaded_env`).
        name: process name of the workers.
        kill_grace_s: [s] a worker still solving this long after its task's deadline (answered
            ``TIMEOUT`` at the deadline) is killed and replaced.
        memory_limit_mb: each worker's address-space cap [MiB]; None: the default
            (:func:`~ffplan.planner.pool.worker.default_memory_limit_mb`, or ``$FFPLAN_WORKER_MEMORY_MB``);
            0: no cap.
    """

    def __init__(self, n_workers: int, *, target: str = DEFAULT_TARGET, queue_size: int = 16,
                 start_method: str = "spawn", max_tasks_per_worker: int | None = None,
                 log_level: int = logging.WARNING, retry_cold_timeout: bool = False,
                 single_threaded: bool = False, name: str = "ffplan-worker",
                 kill_grace_s: float = KILL_GRACE_S, memory_limit_mb: int | None = None):
        if not isinstance(n_workers, int) or n_workers < 1:
            raise InvalidRequestError("workers must be a positive integer", field="workers", value=n_workers,
                                      allowed=">= 1")
        if not isinstance(queue_size, int) or queue_size < 0:
            raise InvalidRequestError("queue must be a non-negative integer", field="queue", value=queue_size,
                                      allowed=">= 0")
        if not _importable(target):
            raise InvalidRequestError("worker target not found", field="target", value=target,
                                      allowed="an importable 'module:function'")
        if not (isinstance(kill_grace_s, (int, float)) and 0 <= kill_grace_s < float("inf")):
            raise InvalidRequestError("kill grace must be a finite number of seconds >= 0", field="kill_grace_s",
                                      value=kill_grace_s, allowed=">= 0 s")
        mem = default_memory_limit_mb(n_workers) if memory_limit_mb is None else memory_limit_mb
        self.memory_limit_mb = check_memory_limit(mem, "memory_limit_mb") or None
        self.n_workers = n_workers
        self.target = target
        self.queue_size = queue_size
        self._d = Dispatcher(mp.get_context(start_method), target=target, log_level=log_level,
                             retry_cold_timeout=retry_cold_timeout, single_threaded=single_threaded, name=name,
                             max_tasks_per_worker=max_tasks_per_worker, kill_grace_s=kill_grace_s,
                             memory_limit_mb=self.memory_limit_mb)
        self._ids = itertools.count(1)
        self._thread: threading.Thread | None = None

    # --- public -------------------------------------------------------------------------
    def start(self, wait_ready_s: float | None = None) -> bool:
        """Spawn the workers and the dispatcher; optionally wait until all are ready.

        Returns True when all workers are ready (or not waited for).
        """
        with self._d.lock:
            if self._thread is not None:
                return self.ready_count() == self.n_workers
            for _ in range(self.n_workers):
                self._d.spawn()
            self._thread = threading.Thread(target=self._d.run, name="ffplan-dispatcher", daemon=True)
            self._thread.start()
        if wait_ready_s is None:
            return True
        return self.wait_ready(wait_ready_s)

    def wait_ready(self, timeout_s: float) -> bool:
        """Block until every worker has reported ready (or the pool failed); True if all ready."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self._d.fatal is not None:
                return False
            if self.ready_count() >= self.n_workers:
                return True
            self._d.ready_event.wait(min(0.1, max(0.0, end - time.monotonic())))
            self._d.ready_event.clear()
        return self.ready_count() >= self.n_workers

    def ready_count(self) -> int:
        return sum(1 for w in self._d.workers if w.ready and not w.dead)

    @property
    def fatal(self) -> str | None:
        """Why the pool stopped restarting workers (None while healthy)."""
        return self._d.fatal

    def submit(self, request: dict, deadline: float | None, on_done: Callable[[TaskResult], None], *,
               run_limit_s: float | None = None) -> int:
        """Queue one task; returns its id.  Never blocks.

        Args:
            request: a plan task ``{"problem", "overrides"?, "seed"?, "warm_start"?, "timeout_s"?,
                "time_budget_s"?, "budget_from_deadline"?}`` or a call task ``{"call", "args"}``
                (:mod:`ffplan.planner.pool.worker`).  Without ``time_budget_s`` the solve function gets
                the time left to the deadline (minus a small margin) when it starts, or None (its own
                default) when ``budget_from_deadline`` is false or there is no deadline; the
                deadline is enforced by killing the worker either way.
            deadline: absolute ``time.monotonic()`` by which the result is due (None: no deadline).
            on_done: called once, from the dispatcher thread, with the :class:`TaskResult`.
            run_limit_s: kill the worker this long [s] after it took the task (None: no limit).

        Raises:
            BusyError: the queue is full, or the pool is shutting down.
            FFPlanError: the pool is broken (:attr:`fatal`).
        """
        d = self._d
        with d.lock:
            if d.closing:
                d.counters["rejected"] += 1
                raise BusyError("node is shutting down", hint="send the request to another node")
            if d.fatal is not None:
                raise FFPlanError(f"worker pool is broken: {d.fatal}")
            idle = [w for w in d.workers if w.idle]
            waiting = max(0, len(d.pending) - len(idle))
            if waiting >= self.queue_size:
                d.counters["rejected"] += 1
                raise BusyError(f"queue full ({waiting} waiting, {self.n_workers} workers busy)", field="queue",
                                value=waiting, allowed=f"at most {self.queue_size} waiting",
                                hint="retry later or on another node")
            task = Task(tid=next(self._ids), request=dict(request),
                        deadline=None if deadline is None else float(deadline), on_done=on_done,
                        submitted=time.monotonic(), run_limit_s=run_limit_s, kill_grace_s=d.kill_grace_s)
            if task.expired(task.submitted):
                d.expired.append(task)     # answered TIMEOUT by the dispatcher; not a queue place
            elif idle and not d.pending:
                # fast path: hand it to an idle worker from this thread (no dispatcher wake-up on the way)
                if not d.start_task(idle[0], task, task.submitted):
                    d.pending.append(task)
            else:
                d.pending.append(task)
        d.wake()              # the dispatcher re-computes its deadlines
        return task.tid

    def stats(self) -> dict:
        """Load figures: workers, ready, busy, queue (waiting), queue_max, timeouts (answered
        ``TIMEOUT``), kills (workers killed for an overrun), late_results (dropped results of
        answered tasks), restarts, ..."""
        d = self._d
        with d.lock:
            live = [w for w in d.workers if not w.dead]
            c = d.counters
            return {
                "workers": self.n_workers,
                "ready": sum(1 for w in live if w.ready),
                "busy": sum(1 for w in live if w.task is not None),
                "queue": len(d.pending),
                "queue_max": self.queue_size,
                "completed": c["completed"], "timeouts": c["timeouts"], "restarts": c["restarts"],
                "crashes": c["crashes"], "rejected": c["rejected"], "kills": c["kills"],
                "late_results": c["late_results"], "memory_limit_mb": self.memory_limit_mb,
                "worker_pids": [w.proc.pid for w in live],
                "closing": d.closing,
                "fatal": d.fatal,
            }

    def worker_pids(self) -> list[int]:
        with self._d.lock:
            return [w.proc.pid for w in self._d.workers if not w.dead and w.proc.pid is not None]

    def shutdown(self, grace_s: float = 10.0) -> None:
        """Stop taking work; let queued and running tasks finish for up to ``grace_s``;
        fail whatever is left with ``BUSY`` ("node shut down"); stop the workers."""
        d = self._d
        with d.lock:
            if not d.closing:
                d.closing = True
                d.close_deadline = time.monotonic() + max(0.0, grace_s)
            else:
                d.close_deadline = min(d.close_deadline or 0.0, time.monotonic() + max(0.0, grace_s))
            thread = self._thread
        d.wake()
        if thread is not None:
            thread.join(max(0.0, grace_s) + KILL_JOIN_S + 5.0)
        else:
            d.stop_workers()
        d.close_sockets()

    def hurry(self) -> None:
        """During :meth:`shutdown`: end the grace period now (safe to call from a signal handler)."""
        if self._d.closing:
            self._d.close_deadline = time.monotonic()
            self._d.wake()

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.shutdown(grace_s=0.0)
