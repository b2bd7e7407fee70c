"""The records of :class:`ffplan.planner.pool.pool.WorkerPool`: a task's result, a task, a worker."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable


@dataclass
class TaskResult:
    """Outcome of one task.

    Attributes:
        ok: True when the solve function returned a plan (or a call task returned).
        payload: the plan JSON (UTF-8 bytes) of a plan task when ``ok``.
        status: the plan's ``status`` ("solved" / "failed") when ``ok``.
        error: ``{"code", "message", "field"?, "traceback"?}`` when not ``ok``.
        value: what a call task's function returned, when ``ok``.
        worker_pid: pid of the worker that ran it (None if never started).
        killed: the worker was killed at the task's deadline (``error`` is ``TIMEOUT``).
        info: extra facts from the worker, e.g. ``{"cold_retry": {"first_wall_s": s}}``.
        queued_s: time waiting in the queue [s]; run_s: dispatch to result [s];
        worker_s: time inside the worker (solve + plan JSON encoding) [s].
    """

    ok: bool
    payload: bytes | None = None
    status: str | None = None
    error: dict | None = None
    value: Any = None
    worker_pid: int | None = None
    killed: bool = False
    info: dict = field(default_factory=dict)
    queued_s: float = 0.0
    run_s: float = 0.0
    worker_s: float | None = None

    @property
    def code(self) -> str | None:
        """The error code (None for a plan)."""
        return None if self.ok else (self.error or {}).get("code")


@dataclass
class Task:
    """One queued or running task (pool side).

    ``deadline`` is an absolute ``time.monotonic()`` (None: none); ``run_limit_s`` [s] bounds the
    time from dispatch (None: none); ``kill_at`` is the earlier of the two once it runs.
    """

    tid: int
    request: dict
    deadline: float | None
    on_done: Callable[[TaskResult], None]
    submitted: float
    run_limit_s: float | None = None
    started: float | None = None
    kill_at: float | None = None
    worker: "WorkerHandle | None" = None

    def start(self, now: float) -> None:
        """Mark the task running from ``now`` and fix when its worker is killed."""
        self.started = now
        limit = math.inf if self.run_limit_s is None else now + self.run_limit_s
        end = min(limit, math.inf if self.deadline is None else self.deadline)
        self.kill_at = None if end == math.inf else end

    def expired(self, now: float) -> bool:
        """A queued task whose deadline passed."""
        return self.deadline is not None and self.deadline <= now

    def overdue(self, now: float) -> bool:
        """A running task whose worker must be killed now."""
        return self.kill_at is not None and self.kill_at <= now


@dataclass
class WorkerHandle:
    """The pool's view of one worker process."""

    wid: int
    proc: Any
    conn: Any
    started: float
    ready: bool = False
    task: Task | None = None
    tasks_done: int = 0
    dead: bool = False

    @property
    def idle(self) -> bool:
        return self.ready and not self.dead and self.task is None
