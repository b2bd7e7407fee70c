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
        killed: the worker was killed when the answer was sent (``error`` is ``TIMEOUT``): at the
            run limit.  At a deadline the answer comes first and the worker is killed only if it
            is still solving ``kill_grace_s`` later (:class:`Task`).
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
    time from dispatch (None: none).  Once it runs, ``answer_at`` is the earlier of the two: then
    the task is answered ``TIMEOUT`` (``answered``); ``kill_at`` is the earlier of the run limit
    and ``deadline + kill_grace_s`` [s]: then its worker is killed if it is still solving.  A
    worker whose solve honours its time budget returns within the grace and lives on (its late
    result is dropped).
    """

    tid: int
    request: dict
    deadline: float | None
    on_done: Callable[[TaskResult], None]
    submitted: float
    run_limit_s: float | None = None
    kill_grace_s: float = 0.0
    started: float | None = None
    answer_at: float | None = None
    kill_at: float | None = None
    answered: bool = False
    worker: "WorkerHandle | None" = None

    def start(self, now: float) -> None:
        """Mark the task running from ``now`` and fix when it is answered and its worker killed."""
        self.started = now
        limit = math.inf if self.run_limit_s is None else now + self.run_limit_s
        deadline = math.inf if self.deadline is None else self.deadline
        answer, kill = min(limit, deadline), min(limit, deadline + self.kill_grace_s)
        self.answer_at = None if answer == math.inf else answer
        self.kill_at = None if kill == math.inf else kill

    def due(self, now: float) -> bool:
        """A running task that must be answered ``TIMEOUT`` now (not answered yet)."""
        return not self.answered and self.answer_at is not None and self.answer_at <= now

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
