"""ffplan.planner.pool.dispatcher without processes: what a worker is sent (time budgets), queue
expiry, shutdown failures.  Worker processes, kills and replacements are in test_pool.py."""
from __future__ import annotations

import multiprocessing as mp
import time

import pytest

from ffplan.planner.pool.dispatcher import BUDGET_MARGIN_S, Dispatcher
from ffplan.planner.pool.task import Task, WorkerHandle


class Conn:
    def __init__(self, broken=False):
        self.sent, self.broken = [], broken

    def send(self, msg):
        if self.broken:
            raise BrokenPipeError
        self.sent.append(msg)


@pytest.fixture
def d():
    disp = Dispatcher(mp.get_context("spawn"), target="svc_fake_solver:fake_plan", log_level=0,
                      retry_cold_timeout=False, single_threaded=False, name="t", max_tasks_per_worker=None)
    yield disp
    disp.close_sockets()


def worker(conn) -> WorkerHandle:
    return WorkerHandle(wid=1, proc=None, conn=conn, started=0.0, ready=True)


def task(request, deadline=None, run_limit_s=None, results=None) -> Task:
    return Task(tid=7, request=request, deadline=deadline, run_limit_s=run_limit_s, submitted=time.monotonic(),
                on_done=(results.append if results is not None else (lambda r: None)))


@pytest.mark.parametrize("request_, deadline_in, budget", [
    ({"problem": "p", "timeout_s": 4.0}, 4.0, "from deadline"),
    ({"problem": "p", "budget_from_deadline": False}, 4.0, None),
    ({"problem": "p", "time_budget_s": 2.5}, 4.0, 2.5),
    ({"problem": "p"}, None, None),
])
def test_the_time_budget_a_worker_gets(d, request_, deadline_in, budget):
    conn = Conn()
    w = worker(conn)
    now = time.monotonic()
    t = task(request_, None if deadline_in is None else now + deadline_in)
    assert d.start_task(w, t, now)
    tid, sent = conn.sent[0]
    assert tid == 7 and "budget_from_deadline" not in sent and w.task is t and t.started is not None
    if budget == "from deadline":
        assert sent["time_budget_s"] == pytest.approx(4.0 - BUDGET_MARGIN_S)
    else:
        assert sent["time_budget_s"] == budget


def test_call_tasks_get_no_budget_and_a_broken_pipe_leaves_the_task_unstarted(d):
    conn = Conn()
    assert d.start_task(worker(conn), task({"call": "m:f", "args": 1}), time.monotonic())
    assert conn.sent[0][1] == {"call": "m:f", "args": 1}
    w = worker(Conn(broken=True))
    t = task({"problem": "p"}, run_limit_s=1.0)
    assert not d.start_task(w, t, time.monotonic())
    assert t.started is None and t.kill_at is None and w.task is None


def test_fail_all_answers_every_queued_task(d):
    results = []
    d.pending.extend([task({"problem": "p"}, results=results), task({"problem": "q"}, results=results)])
    d.fail_all("BUSY", "the node shut down")
    assert [r.code for r in results] == ["BUSY", "BUSY"] and not d.pending
    assert d.counters["completed"] == 2
