"""The dispatcher of :class:`ffplan.planner.pool.pool.WorkerPool`: its workers and tasks.

The dispatcher owns the pool's state (worker processes, queued tasks, counters) under one lock,
and runs the pool's thread (:meth:`Dispatcher.run`): it hands queued tasks to idle workers, reads
their answers, answers ``TIMEOUT`` for a task whose deadline passed, and replaces workers that die,
finish their recycling quota or never become ready.  A task whose deadline passes before it
starts never reaches a worker.  A worker is killed (SIGKILL: Ipopt cannot be interrupted) only
for its own task's overrun: at the task's run limit, or when it is still solving
``kill_grace_s`` (:data:`KILL_GRACE_S`) after the deadline was answered; a worker whose solve
stops at its budget comes back within the grace, its late result is dropped, and it serves on.
Workers that keep dying before they become ready make it *fatal*: it stops restarting them.
"""
from __future__ import annotations

import collections
import contextlib
import itertools
import logging
import os
import socket
import threading
import time
from multiprocessing.connection import wait as mp_wait

from ffplan.planner.pool.task import Task, TaskResult, WorkerHandle
from ffplan.planner.pool.worker import single_threaded_env, worker_main

log = logging.getLogger(__name__)

READY_TIMEOUT_S = 120.0      # [s] a worker that has not reported ready by then is killed and replaced
KILL_JOIN_S = 5.0            # [s] wait for a killed worker to be reaped
BUDGET_MARGIN_S = 0.25       # [s] the planner's own time budget ends this much before the hard deadline
MAX_FAST_FAILURES = 5        # consecutive workers dying before ready -> the pool stops restarting
KILL_GRACE_S = 3.0           # [s] after a deadline is answered, how long the worker may still return


class Dispatcher:
    """Worker processes and tasks of one pool (see the module docstring).

    Args:
        ctx: the ``multiprocessing`` context workers are started from.
        target, log_level, retry_cold_timeout: passed to each worker
            (:func:`ffplan.planner.pool.worker.worker_main`).
        single_threaded: start workers with one BLAS / OpenMP thread each.
        name: process name of the workers.
        max_tasks_per_worker: recycle a worker after this many tasks (None: never).
        kill_grace_s: [s] a worker still solving this long after its task's deadline is killed.
        memory_limit_mb: each worker's address-space cap [MiB] (None: no cap,
            :func:`ffplan.planner.pool.worker.set_memory_limit`).

    ``lock`` guards ``workers``, ``pending``, ``expired`` (tasks whose deadline had passed when
    they were submitted: answered ``TIMEOUT``, never queued) and ``counters``; ``closing`` / ``close_deadline``
    are set by the pool's shutdown, ``fatal`` says why the dispatcher stopped restarting workers.
    """

    def __init__(self, ctx, *, target: str, log_level: int, retry_cold_timeout: bool, single_threaded: bool,
                 name: str, max_tasks_per_worker: int | None, kill_grace_s: float = KILL_GRACE_S,
                 memory_limit_mb: int | None = None):
        self.ctx = ctx
        self.target = target
        self.log_level = log_level
        self.retry_cold_timeout = retry_cold_timeout
        self.single_threaded = single_threaded
        self.name = name
        self.max_tasks_per_worker = max_tasks_per_worker
        self.kill_grace_s = float(kill_grace_s)
        self.memory_limit_mb = memory_limit_mb
        self.lock = threading.Lock()
        self.pending: collections.deque[Task] = collections.deque()
        self.expired: collections.deque[Task] = collections.deque()     # expired when submitted
        self.workers: list[WorkerHandle] = []
        self.counters: collections.Counter = collections.Counter()
        self.closing = False
        self.close_deadline: float | None = None
        self.fatal: str | None = None
        self.ready_event = threading.Event()
        self._fast_failures = 0
        self._wids = itertools.count(1)
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)

    def close_sockets(self) -> None:
        """Close the wake-up socket pair (after the thread ended)."""
        for s in (self._wake_r, self._wake_w):
            try:
                s.close()
            except OSError:
                pass

    # --- workers --------------------------------------------------------------------------
    def wake(self) -> None:
        """Wake the dispatcher thread: it re-reads the queue, the workers and the deadlines."""
        try:
            self._wake_w.send(b"x")
        except (BlockingIOError, OSError):
            pass

    def spawn(self) -> WorkerHandle:
        """Start one worker (caller holds the lock or is the dispatcher)."""
        parent, child = self.ctx.Pipe(duplex=True)
        proc = self.ctx.Process(target=worker_main, name=self.name, daemon=True,
                                 args=(child, self.target, os.getpid(), self.log_level, self.retry_cold_timeout,
                                       self.memory_limit_mb))
        with single_threaded_env() if self.single_threaded else contextlib.nullcontext():
            proc.start()
        child.close()
        w = WorkerHandle(wid=next(self._wids), proc=proc, conn=parent, started=time.monotonic())
        self.workers.append(w)
        log.debug("started worker %d (pid %s)", w.wid, proc.pid)
        return w

    def _kill(self, w: WorkerHandle) -> None:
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
        with self.lock:
            if w in self.workers:
                self.workers.remove(w)
        try:
            w.proc.close()
        except ValueError:
            pass

    def _replace(self, w: WorkerHandle, reason: str) -> None:
        """Kill ``w`` (if alive) and start a fresh worker unless closing / broken."""
        ready_before = w.ready
        self._kill(w)
        self._respawn(ready_before, reason)

    def _respawn(self, ready_before: bool, reason: str) -> None:
        with self.lock:
            if self.closing:
                return
            if not ready_before:
                self._fast_failures += 1
                if self._fast_failures >= MAX_FAST_FAILURES and self.fatal is None:
                    self.fatal = f"{self._fast_failures} workers died before becoming ready ({reason})"
                    log.error("worker pool broken: %s", self.fatal)
                    self.ready_event.set()
                    return
            self.counters["restarts"] += 1
            self.spawn()
        log.info("replaced worker (%s)", reason)

    def stop_workers(self) -> None:
        with self.lock:
            workers = list(self.workers)
        for w in workers:
            try:
                w.conn.send(None)
            except OSError:
                pass
        end = time.monotonic() + 2.0
        for w in workers:
            w.proc.join(max(0.0, end - time.monotonic()))
            self._kill(w)

    # --- tasks ----------------------------------------------------------------------------
    def _finish(self, task: Task, result: TaskResult) -> None:
        now = time.monotonic()
        if task.started is not None:
            result.queued_s = task.started - task.submitted
            result.run_s = now - task.started
        else:
            result.queued_s = now - task.submitted
        with self.lock:
            self.counters["completed"] += 1
        try:
            task.on_done(result)
        except Exception:   # noqa: BLE001 - a failing callback must not stop the dispatcher
            log.exception("on_done callback of task %d raised", task.tid)

    def _timeout_result(self, task: Task, started: bool, killed: bool = False) -> TaskResult:
        timeout = task.request.get("timeout_s")
        t = f" of {timeout:g} s" if isinstance(timeout, (int, float)) else ""
        if killed:
            msg = f"solve exceeded its timeout{t}; the worker was stopped"
        elif started:
            msg = (f"solve exceeded its timeout{t}; its worker is stopped if it has not returned "
                   f"{self.kill_grace_s:g} s later")
        else:
            msg = f"request waited in the queue past its timeout{t} (never started)"
        return TaskResult(ok=False, killed=killed,
                          error={"code": "TIMEOUT", "message": msg, "field": "timeout_s"})

    def start_task(self, w: WorkerHandle, task: Task, now: float) -> bool:
        """Send ``task`` to the idle worker ``w`` (caller holds the lock). False if the pipe is broken
        (callers check :meth:`Task.expired` first: an expired task is never sent)."""
        req = dict(task.request)
        from_deadline = req.pop("budget_from_deadline", True)
        if "call" not in req and "time_budget_s" not in req:
            if from_deadline and task.deadline is not None:
                remaining = task.deadline - now
                req["time_budget_s"] = max(0.01, remaining - min(BUDGET_MARGIN_S, 0.2 * remaining))
            else:
                req["time_budget_s"] = None       # the solve function's own default budget
        # mark first: the worker may answer before send() returns to this thread
        task.start(time.monotonic())
        task.worker = w
        w.task = task
        try:
            w.conn.send((task.tid, req))
        except (BrokenPipeError, OSError, ValueError):
            task.started = task.answer_at = task.kill_at = task.worker = w.task = None
            return False
        return True

    def _assign(self) -> None:
        """Give pending tasks to idle ready workers; fail expired pending tasks."""
        now = time.monotonic()
        broken = []
        with self.lock:
            expired = list(self.expired)
            self.expired.clear()
            idle = [w for w in self.workers if w.idle]
            while self.pending:
                task = self.pending[0]
                if task.expired(now):
                    expired.append(self.pending.popleft())
                    continue
                if not idle:
                    break
                w = idle.pop(0)
                self.pending.popleft()
                if not self.start_task(w, task, now):
                    self.pending.appendleft(task)
                    broken.append(w)
        for task in expired:
            self.counters["timeouts"] += 1
            self._finish(task, self._timeout_result(task, started=False))
        for w in broken:
            self._replace(w, "pipe broken at dispatch")
        if broken:
            self._assign()

    def _on_message(self, w: WorkerHandle) -> None:
        try:
            msg = w.conn.recv()
        except (EOFError, OSError):
            self._on_death(w)
            return
        kind = msg[0]
        if kind == "ready":
            w.ready = True
            with self.lock:
                self._fast_failures = 0
            self.ready_event.set()
        elif kind == "fatal":
            with self.lock:
                self.fatal = str(msg[1])
            log.error("worker cannot start: %s", msg[1])
            self.ready_event.set()
            self._on_death(w, restart=False)
        elif kind in ("result", "value"):
            self._on_result(w, msg)

    def _on_result(self, w: WorkerHandle, msg: tuple) -> None:
        tid = msg[1]
        with self.lock:
            task = w.task
            if task is None or task.tid != tid:
                log.warning("worker %d sent a result for task %s it does not hold", w.wid, tid)
                return
            w.task = None
            w.tasks_done += 1
            if task.answered:
                self.counters["late_results"] += 1
        pid = w.proc.pid
        if task.answered:           # TIMEOUT was sent at the deadline; the worker came back in the grace
            log.info("task %d returned %.3f s after its deadline: result dropped, worker kept", task.tid,
                     time.monotonic() - (task.answer_at or time.monotonic()))
        elif msg[0] == "value":
            res = TaskResult(ok=True, value=msg[2], worker_pid=pid, worker_s=msg[3])
        else:
            _, _, ok, out, status, worker_s, info = msg
            res = (TaskResult(ok=True, payload=out, status=status, worker_pid=pid, worker_s=worker_s, info=info)
                   if ok else TaskResult(ok=False, error=out, worker_pid=pid, worker_s=worker_s, info=info))
        if not task.answered:
            self._finish(task, res)
        if self.max_tasks_per_worker and w.tasks_done >= self.max_tasks_per_worker and not self.closing:
            with self.lock:
                w.dead = True                      # retire it before submit() can pick it
            try:
                w.conn.send(None)
            except OSError:
                pass
            self._replace(w, f"recycled after {w.tasks_done} tasks")

    def _on_death(self, w: WorkerHandle, restart: bool = True) -> None:
        if w.dead:
            return
        task = w.task
        w.task = None
        try:
            w.proc.join(0.5)
            code = w.proc.exitcode
        except (ValueError, AssertionError):
            code = None
        if task is not None and not task.answered:
            with self.lock:
                self.counters["crashes"] += 1
            self._finish(task, TaskResult(ok=False, worker_pid=w.proc.pid, error={
                "code": "INTERNAL", "message": f"the worker process died during the solve (exit code {code})"}))
        if restart:
            self._replace(w, f"worker died (exit code {code})")
        else:
            self._kill(w)

    def _kill_overdue(self, w: WorkerHandle, now: float) -> None:
        """Answer ``TIMEOUT`` for ``w``'s task at its deadline; kill ``w`` only when its task
        overran (:meth:`Task.overdue`: the run limit, or the deadline plus the grace)."""
        with self.lock:
            task = w.task
            if task is None:
                return
            answer, kill = task.due(now), task.overdue(now)
            if not (answer or kill):
                return
            if answer:
                task.answered = True
                self.counters["timeouts"] += 1
            if kill:
                w.task = None
                w.dead = True                  # no submit() may pick it in the meantime
                self.counters["kills"] += 1
        pid, ready_before = w.proc.pid, w.ready
        if answer:                             # answer first, then pay for the new process
            res = self._timeout_result(task, started=True, killed=kill)
            res.worker_pid = pid
            self._finish(task, res)
        if kill:
            log.warning("task %d overran its deadline: killing worker pid %s", task.tid, pid)
            self._kill(w)
            self._respawn(ready_before, "task overran its deadline")

    def fail_all(self, code: str, message: str) -> None:
        with self.lock:
            pending = list(self.expired) + list(self.pending)
            self.pending.clear()
            self.expired.clear()
            running = [w for w in self.workers if w.task is not None]
        for t in pending:
            self._finish(t, TaskResult(ok=False, error={"code": code, "message": message}))
        for w in running:
            t, w.task = w.task, None
            pid = w.proc.pid
            self._kill(w)                      # abandoned mid-solve: nothing to wait for
            if t.answered:
                continue
            self._finish(t, TaskResult(ok=False, worker_pid=pid, error={"code": code, "message": message}))

    # --- the dispatcher thread ------------------------------------------------------------
    def run(self) -> None:
        try:
            self._loop_inner()
        except Exception:   # noqa: BLE001 - log, then fail everything rather than hang callers
            log.exception("dispatcher crashed")
            with self.lock:
                self.fatal = "dispatcher crashed"
            self.fail_all("INTERNAL", "the node's dispatcher crashed")
        finally:
            self.stop_workers()

    def _next_wake(self, workers: list[WorkerHandle]) -> list[float]:
        """The times at which the dispatcher must look again (caller holds the lock)."""
        running = [w.task for w in workers if w.task is not None]
        times = [t.kill_at for t in running if t.kill_at is not None]
        times += [t.answer_at for t in running if t.answer_at is not None and not t.answered]
        times += [t.deadline for t in self.pending if t.deadline is not None]
        times += [w.started + READY_TIMEOUT_S for w in workers if not w.ready]
        return times

    def _loop_inner(self) -> None:
        while True:
            self._assign()
            now = time.monotonic()
            with self.lock:
                workers = [w for w in self.workers if not w.dead]
                wake_at = self._next_wake(workers)
                closing, close_deadline = self.closing, self.close_deadline
                idle_all = not self.pending and not self.expired and all(w.task is None for w in workers)
            if closing and idle_all:
                return
            if closing and close_deadline is not None:
                if now >= close_deadline:
                    self.fail_all("BUSY", "the node shut down before the solve finished")
                    return
                wake_at.append(close_deadline)
            timeout = max(0.0, min(wake_at) - now) if wake_at else 1.0
            objs = [self._wake_r] + [w.conn for w in workers] + [w.proc.sentinel for w in workers]
            ready = mp_wait(objs, timeout=min(timeout, 1.0))
            if self._wake_r in ready:
                try:
                    while self._wake_r.recv(4096):
                        pass
                except (BlockingIOError, OSError):
                    pass
            for w in workers:
                self._serve(w, ready)
            now = time.monotonic()
            for w in workers:
                if w.dead:
                    continue
                self._kill_overdue(w, now)
                if not w.dead and not w.ready and now - w.started > READY_TIMEOUT_S:
                    self._replace(w, "not ready in time")

    def _serve(self, w: WorkerHandle, ready: list) -> None:
        """Handle what ``w`` sent (every waiting message) and its exit."""
        if w.dead:
            return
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
