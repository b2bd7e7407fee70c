"""ffplan.planner.pool.task: when a task expires, when its worker is due to be killed, result codes."""
from __future__ import annotations

from ffplan.planner.pool.task import Task, TaskResult, WorkerHandle


def task(deadline=None, run_limit_s=None) -> Task:
    return Task(tid=1, request={}, deadline=deadline, on_done=lambda r: None, submitted=0.0, run_limit_s=run_limit_s)


def test_kill_time_is_the_earlier_of_deadline_and_run_limit():
    t = task(deadline=10.0, run_limit_s=3.0)
    t.start(5.0)
    assert t.kill_at == 8.0 and not t.overdue(7.9) and t.overdue(8.0)
    t = task(deadline=6.0, run_limit_s=3.0)
    t.start(5.0)
    assert t.kill_at == 6.0
    t = task()
    t.start(5.0)
    assert t.kill_at is None and not t.overdue(1e12)


def test_queued_expiry_needs_a_deadline():
    assert task(deadline=2.0).expired(2.0) and not task(deadline=2.0).expired(1.9)
    assert not task(run_limit_s=0.1).expired(1e12)


def test_result_code_and_idle_worker():
    assert TaskResult(ok=True).code is None
    assert TaskResult(ok=False, error={"code": "BUSY"}).code == "BUSY" and TaskResult(ok=False).code is None
    w = WorkerHandle(wid=1, proc=None, conn=None, started=0.0)
    assert not w.idle
    w.ready = True
    assert w.idle
    w.task = task()
    assert not w.idle


def test_a_deadline_is_answered_at_once_and_killed_only_after_the_grace():
    t = Task(tid=1, request={}, deadline=10.0, on_done=lambda r: None, submitted=0.0, kill_grace_s=2.0)
    t.start(5.0)
    assert t.answer_at == 10.0 and t.kill_at == 12.0
    assert not t.due(9.9) and t.due(10.0) and not t.overdue(11.9) and t.overdue(12.0)
    t.answered = True
    assert not t.due(11.0)                     # answered once
    t = Task(tid=2, request={}, deadline=10.0, on_done=lambda r: None, submitted=0.0, run_limit_s=1.0,
             kill_grace_s=2.0)
    t.start(5.0)
    assert t.answer_at == t.kill_at == 6.0     # a run limit is a hard kill, no grace
