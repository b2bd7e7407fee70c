"""ffplan.planner.pool.pool: worker processes, deadlines (kill + replace), bounded queue, shutdown.

Most tests drive the pool with the scripted solve function of
``tests/svc_fake_solver.py`` (hangs, crashes, typed errors on demand); the
last one runs a real plan through ``ffplan.planner.planning.session.plan`` in a worker.
"""
from __future__ import annotations

import collections
import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from ffplan.planner import errors
from ffplan.planner.pool import TaskResult, WorkerPool
from ffplan.planner.results.plan import Plan
from ffplan.planner.results.replay import replay
from zenoh_util import FAKE_TARGET, REPO, child_env, wait_until

DEADLINE_SLACK_S = 1.0     # [s] a TIMEOUT must arrive within the deadline plus this
GRACE_S = 0.5              # [s] kill grace of the pools that test it (the default is KILL_GRACE_S)
READY_S = 60.0             # [s] workers must be ready by then


class Collector:
    """on_done callbacks -> results by key, with an event per key and call counts."""

    def __init__(self):
        self.results: dict = {}
        self.times: dict = {}
        self.calls = collections.Counter()
        self.events: dict = collections.defaultdict(threading.Event)
        self.lock = threading.Lock()

    def cb(self, key):
        def done(res: TaskResult):
            with self.lock:
                self.calls[key] += 1
                self.results[key] = res
                self.times[key] = time.monotonic()
            self.events[key].set()
        return done

    def wait(self, key, timeout_s=20.0) -> TaskResult:
        assert self.events[key].wait(timeout_s), f"no result for {key!r} in {timeout_s} s"
        return self.results[key]


@pytest.fixture
def make_pool():
    pools = []

    def make(n=1, **kw):
        kw.setdefault("target", FAKE_TARGET)
        p = WorkerPool(n, **kw)
        pools.append(p)
        assert p.start(wait_ready_s=READY_S), p.stats()
        return p
    yield make
    for p in pools:
        p.shutdown(grace_s=0.0)


def submit(pool, col, key, overrides=None, timeout_s=10.0, problem="planar3-reach"):
    t0 = time.monotonic()
    pool.submit({"problem": problem, "overrides": overrides, "timeout_s": timeout_s}, t0 + timeout_s, col.cb(key))
    return t0


def pid_gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/status") as f:
            return any(line.startswith("State:") and "Z" in line.split()[1] for line in f)
    except FileNotFoundError:
        return True


def test_plans_typed_errors_and_internal(make_pool):
    pool, col = make_pool(1), Collector()
    t0 = submit(pool, col, "ok", timeout_s=8.0)
    r = col.wait("ok")
    assert r.ok and r.status == "solved" and r.error is None
    plan = json.loads(r.payload)
    assert plan["schema"] == "ffplan/plan@1" and plan["problem"] == "planar3-reach"
    # the planner got a time budget inside the request's deadline
    assert 0 < plan["extra"]["time_budget_s"] < 8.0
    assert plan["extra"]["pid"] == r.worker_pid != os.getpid()
    submit(pool, col, "inf", {"fake": {"raise": "INFEASIBLE"}})
    r = col.wait("inf")
    assert not r.ok and r.code == "INFEASIBLE" and r.error["field"] == "fake.raise"
    submit(pool, col, "boom", {"fake": {"boom": True}})
    r = col.wait("boom")
    assert r.code == "INTERNAL" and "ZeroDivisionError" in r.error["message"]
    assert pool.stats()["restarts"] == 0          # errors do not cost the worker
    assert time.monotonic() - t0 < 20


def test_overrun_is_answered_at_the_deadline_and_killed_after_the_grace(make_pool):
    pool, col = make_pool(1, kill_grace_s=GRACE_S), Collector()
    old = pool.worker_pids()
    timeout = 1.0
    t0 = submit(pool, col, "hang", {"fake": {"hang": True}}, timeout_s=timeout)
    r = col.wait("hang", 10)
    dt = col.times["hang"] - t0
    assert r.code == "TIMEOUT" and not r.killed and f"{GRACE_S:g} s later" in r.error["message"], r
    assert timeout - 0.05 <= dt <= timeout + DEADLINE_SLACK_S, dt
    assert r.worker_pid == old[0]
    wait_until(lambda: pid_gone(old[0]), 5, what="the killed worker to be gone")
    assert time.monotonic() - t0 >= timeout + GRACE_S - 0.05          # not before the grace ran out
    assert pool.wait_ready(READY_S)
    new = pool.worker_pids()
    assert len(new) == 1 and new[0] != old[0]
    st = pool.stats()
    assert st["timeouts"] == 1 and st["kills"] == 1 and st["restarts"] == 1 and col.calls["hang"] == 1
    submit(pool, col, "next")
    r = col.wait("next")
    assert r.ok and r.worker_pid == new[0]


def test_a_solve_back_within_the_grace_keeps_its_worker(make_pool):
    """A solve that stops a little after its deadline (as one that honours its budget does) is
    answered TIMEOUT at the deadline; its late result is dropped and its worker serves on."""
    pool, col = make_pool(1, kill_grace_s=3.0), Collector()
    old = pool.worker_pids()
    timeout = 0.5
    t0 = submit(pool, col, "late", {"fake": {"sleep_s": timeout + 0.4}}, timeout_s=timeout)
    submit(pool, col, "next", timeout_s=10.0)           # waits for the same worker
    r = col.wait("late", 10)
    assert r.code == "TIMEOUT" and not r.killed and col.times["late"] - t0 <= timeout + DEADLINE_SLACK_S
    nxt = col.wait("next", 10)
    assert nxt.ok and nxt.worker_pid == old[0] and pool.worker_pids() == old
    st = pool.stats()
    assert st["timeouts"] == 1 and st["late_results"] == 1 and st["kills"] == 0 and st["restarts"] == 0
    assert col.calls == {"late": 1, "next": 1}


def test_a_deadline_passed_before_the_start_never_reaches_a_worker(make_pool):
    """An idle worker and a deadline already gone (``timeout_s: 1e-9``, or one in the past):
    TIMEOUT at once, the worker untouched, however many such requests come (more than the queue)."""
    pool, col = make_pool(1), Collector()
    old = pool.worker_pids()
    for i in range(20):
        pool.submit({"problem": "p", "timeout_s": 1e-9}, time.monotonic() + (1e-9 if i % 2 else -1.0), col.cb(i))
    for i in range(20):
        r = col.wait(i, 5)
        assert r.code == "TIMEOUT" and "never started" in r.error["message"], r
        assert r.worker_pid is None and not r.killed
    submit(pool, col, "ok")
    assert col.wait("ok").worker_pid == old[0]
    st = pool.stats()
    assert st["timeouts"] == 20 and st["kills"] == 0 and st["restarts"] == 0 and pool.worker_pids() == old


def test_a_plan_failed_with_resource_limit_replaces_its_worker(make_pool):
    """Ipopt's own Insufficient_Memory comes back as a failed plan (RESOURCE_LIMIT), not a
    raised error: its worker is replaced all the same."""
    pool, col = make_pool(1), Collector()
    old = pool.worker_pids()
    submit(pool, col, "oom", {"fake": {"fail": "RESOURCE_LIMIT"}})
    r = col.wait("oom", 20)
    assert r.ok and json.loads(r.payload)["error"]["code"] == "RESOURCE_LIMIT" and r.worker_pid == old[0], r
    wait_until(lambda: pid_gone(old[0]), 10, what="the worker to exit after a RESOURCE_LIMIT plan")
    assert pool.wait_ready(READY_S)
    submit(pool, col, "infeasible", {"fake": {"fail": "INFEASIBLE"}})
    assert json.loads(col.wait("infeasible", 20).payload)["error"]["code"] == "INFEASIBLE"
    assert pool.stats()["restarts"] == 1                       # other failures keep the worker


def test_memory_cap_gives_resource_limit_and_a_new_worker(make_pool):
    cap = 1024
    pool, col = make_pool(1, memory_limit_mb=cap), Collector()
    old = pool.worker_pids()
    submit(pool, col, "small", {"fake": {"alloc_mb": 64}})
    assert json.loads(col.wait("small").payload)["extra"]["alloc_mb"] == 64     # under the cap: fine
    submit(pool, col, "hog", {"fake": {"alloc_mb": 2 * cap}})
    r = col.wait("hog", 20)
    assert r.code == "RESOURCE_LIMIT" and f"{cap} MiB" in r.error["message"] and r.worker_pid == old[0], r
    wait_until(lambda: pid_gone(old[0]), 10, what="the worker to exit after RESOURCE_LIMIT")
    assert pool.wait_ready(READY_S)
    submit(pool, col, "next")
    nxt = col.wait("next", 20)
    assert nxt.ok and nxt.worker_pid != old[0] and pool.stats()["restarts"] == 1
    assert pool.stats()["memory_limit_mb"] == cap


def test_memory_cap_default_and_bad_values(monkeypatch):
    from ffplan.planner.pool import worker as W
    monkeypatch.delenv(W.MEMORY_LIMIT_ENV, raising=False)
    d = W.default_memory_limit_mb(2)
    assert W.DEFAULT_MEMORY_FLOOR_MB <= d <= W.DEFAULT_MEMORY_LIMIT_MB
    assert W.default_memory_limit_mb(10**6) == W.DEFAULT_MEMORY_FLOOR_MB  # many workers: the floor
    monkeypatch.setenv(W.MEMORY_LIMIT_ENV, "0")
    assert W.default_memory_limit_mb(2) == 0
    for bad in ("lots", "100"):
        monkeypatch.setenv(W.MEMORY_LIMIT_ENV, bad)
        with pytest.raises(errors.InvalidRequestError) as ei:
            W.default_memory_limit_mb(2)
        assert ei.value.field == W.MEMORY_LIMIT_ENV
    with pytest.raises(errors.InvalidRequestError):
        WorkerPool(1, target=FAKE_TARGET, memory_limit_mb=-5)


def test_crash_fails_the_task_and_the_worker_is_replaced(make_pool):
    pool, col = make_pool(1), Collector()
    old = pool.worker_pids()[0]
    submit(pool, col, "crash", {"fake": {"crash": 7}})
    r = col.wait("crash")
    assert r.code == "INTERNAL" and "exit code 7" in r.error["message"]
    assert pool.wait_ready(READY_S)
    assert pool.worker_pids()[0] != old
    submit(pool, col, "next")
    assert col.wait("next").ok
    assert pool.stats()["crashes"] == 1


def test_full_queue_answers_busy_at_once_and_shutdown_fails_the_rest(make_pool):
    pool, col = make_pool(1, queue_size=1), Collector()
    submit(pool, col, "running", {"fake": {"hang": True}}, timeout_s=30)
    wait_until(lambda: pool.stats()["busy"] == 1, 5, what="the first task to start")
    submit(pool, col, "waiting", timeout_s=30)
    assert pool.stats()["queue"] == 1
    t = time.monotonic()
    with pytest.raises(errors.BusyError) as ei:
        submit(pool, col, "third")
    assert time.monotonic() - t < 0.1          # at once, not after a wait
    assert ei.value.code == "BUSY" and ei.value.field == "queue"
    assert "third" not in col.results
    pool.shutdown(grace_s=0.0)
    for k in ("running", "waiting"):
        r = col.wait(k, 10)
        assert r.code == "BUSY" and "shut down" in r.error["message"]
    assert col.calls == {"running": 1, "waiting": 1}
    with pytest.raises(errors.BusyError):
        submit(pool, col, "late")


def test_a_task_that_waits_past_its_deadline_times_out_unstarted(make_pool):
    pool, col = make_pool(1, queue_size=2), Collector()
    submit(pool, col, "blocker", {"fake": {"hang": True}}, timeout_s=3.0)
    wait_until(lambda: pool.stats()["busy"] == 1, 5, what="the blocker to start")
    t0 = submit(pool, col, "starved", timeout_s=0.5)
    r = col.wait("starved", 5)
    assert r.code == "TIMEOUT" and "queue" in r.error["message"] and r.worker_pid is None and not r.killed
    assert col.times["starved"] - t0 <= 0.5 + DEADLINE_SLACK_S
    assert "blocker" not in col.results        # the running one is unaffected


def test_burst_every_task_answered_exactly_once(make_pool):
    pool, col = make_pool(2, queue_size=64), Collector()
    n = 40
    for i in range(n):
        submit(pool, col, i, {"fake": {"sleep_s": 0.01}})
    for i in range(n):
        assert col.wait(i, 30).ok
    assert col.calls == {i: 1 for i in range(n)}
    pids = {col.results[i].worker_pid for i in range(n)}
    assert pids == set(pool.worker_pids()) and len(pids) == 2     # both workers took work
    assert pool.stats()["completed"] == n


def test_workers_are_recycled_after_max_tasks(make_pool):
    pool, col = make_pool(1, max_tasks_per_worker=2), Collector()
    pids = []
    for i in range(5):
        assert pool.wait_ready(READY_S)
        submit(pool, col, i)
        pids.append(col.wait(i).worker_pid)
    assert pids[0] == pids[1] != pids[2] == pids[3] != pids[4]
    assert pool.stats()["restarts"] == 2


def test_graceful_shutdown_lets_the_running_solve_finish(make_pool):
    pool, col = make_pool(1), Collector()
    pids = pool.worker_pids()
    submit(pool, col, "slow", {"fake": {"sleep_s": 0.6}})
    wait_until(lambda: pool.stats()["busy"] == 1, 5, what="the solve to start")
    pool.shutdown(grace_s=10.0)
    r = col.results.get("slow")
    assert r is not None and r.ok                 # answered before shutdown returned
    assert all(pid_gone(p) for p in pids)


def test_workers_die_with_their_parent(tmp_path):
    """SIGKILL of the pool's process must not leave a solver running (PR_SET_PDEATHSIG)."""
    script = tmp_path / "parent.py"
    script.write_text(
        "import sys, time, threading\n"
        "from ffplan.planner.pool import WorkerPool\n"
        "if __name__ == '__main__':\n"
        f"    p = WorkerPool(1, target={FAKE_TARGET!r})\n"
        "    assert p.start(wait_ready_s=60)\n"
        "    p.submit({'problem': 'x', 'overrides': {'fake': {'hang': True}}}, time.monotonic() + 600, lambda r: None)\n"
        "    print(p.worker_pids()[0], flush=True)\n"
        "    threading.Event().wait(600)\n")
    proc = subprocess.Popen([sys.executable, str(script)], cwd=str(REPO), env=child_env(),
                            stdout=subprocess.PIPE, text=True, start_new_session=True)
    try:
        line = proc.stdout.readline()
        worker = int(line)
        assert not pid_gone(worker)
        proc.kill()
        proc.wait(10)
        wait_until(lambda: pid_gone(worker), 10, what="the orphaned worker to die")
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(10)


def test_bad_targets():
    with pytest.raises(errors.InvalidRequestError):
        WorkerPool(1, target="no_such_module_xyz:plan")
    with pytest.raises(errors.InvalidRequestError):
        WorkerPool(1, target="svc_fake_solver")           # no ':function'
    with pytest.raises(errors.InvalidRequestError):
        WorkerPool(0, target=FAKE_TARGET)
    pool = WorkerPool(1, target="svc_fake_solver:no_such_function")
    try:
        assert not pool.start(wait_ready_s=30)
        assert pool.fatal and "no_such_function" in pool.fatal
        with pytest.raises(errors.FFPlanError):
            pool.submit({"problem": "x"}, time.monotonic() + 5, lambda r: None)
    finally:
        pool.shutdown(grace_s=0.0)


def test_real_plan_in_a_worker(make_pool):
    pool, col = make_pool(1, target="ffplan.planner.planning.session:plan"), Collector()
    submit(pool, col, "real", timeout_s=120.0)
    r = col.wait("real", 130)
    assert r.ok, r.error
    plan = Plan.from_dict(json.loads(r.payload))
    assert plan.problem == "planar3-reach" and plan.status == "solved"
    assert replay(plan).passed


# --- what batch uses: no deadline, a run limit from dispatch, call tasks, cold retry, one thread ---------
def test_run_limit_counts_from_dispatch_not_from_submit(make_pool):
    """A task without a deadline waits in the queue as long as needed; its run limit starts when it runs."""
    pool, col = make_pool(1, queue_size=4), Collector()
    pool.submit({"problem": "p", "overrides": {"fake": {"sleep_s": 1.0}}}, None, col.cb("first"))
    t0 = time.monotonic()
    pool.submit({"problem": "p", "overrides": {"fake": {"hang": True}}, "time_budget_s": 0.3}, None,
                col.cb("hang"), run_limit_s=0.5)
    assert col.wait("first").ok
    r = col.wait("hang", 10)
    assert r.code == "TIMEOUT" and r.killed and r.queued_s >= 0.8
    assert 0.5 - 0.05 <= r.run_s <= 0.5 + DEADLINE_SLACK_S
    assert col.times["hang"] - t0 >= 1.4                  # queued ~1 s, then 0.5 s of run limit
    submit(pool, col, "next")
    r = col.wait("next")
    assert r.ok
    assert json.loads(r.payload)["extra"]["time_budget_s"] < 10.0      # from the deadline
    pool.submit({"problem": "p", "time_budget_s": 2.5}, None, col.cb("given"))
    assert json.loads(col.wait("given").payload)["extra"]["time_budget_s"] == 2.5   # as given
    pool.submit({"problem": "p"}, None, col.cb("none"))
    assert json.loads(col.wait("none").payload)["extra"]["time_budget_s"] is None  # no deadline: own default


def test_call_tasks_run_a_function_in_the_worker(make_pool):
    pool, col = make_pool(1), Collector()
    pool.submit({"call": "svc_fake_solver:echo", "args": {"x": [1, 2]}}, None, col.cb("echo"))
    r = col.wait("echo")
    assert r.ok and r.value == {"args": {"x": [1, 2]}, "pid": r.worker_pid} and r.payload is None
    pool.submit({"call": "svc_fake_solver:echo", "args": {"boom": True}}, None, col.cb("boom"))
    r = col.wait("boom")
    assert r.code == "INTERNAL" and "ZeroDivisionError" in r.error["message"] and "traceback" in r.error
    pool.submit({"call": "svc_fake_solver:nope"}, None, col.cb("nope"))
    r = col.wait("nope")
    assert r.code == "INVALID_REQUEST" and r.error["field"] == "call"
    assert pool.stats()["restarts"] == 0


@pytest.mark.parametrize("retry", [True, False])
def test_first_plan_timeout_is_retried_warm_only_when_asked(make_pool, retry):
    pool, col = make_pool(1, retry_cold_timeout=retry), Collector()
    ov = {"fake": {"raise_first": "TIMEOUT"}}
    submit(pool, col, "first", ov)
    r = col.wait("first")
    if retry:
        assert r.ok and json.loads(r.payload)["extra"]["calls"] == 2
        assert r.info["cold_retry"]["first_wall_s"] >= 0
    else:
        assert r.code == "TIMEOUT" and not r.killed and "cold_retry" not in r.info
    submit(pool, col, "second", {"fake": {"raise": "TIMEOUT"}})
    r = col.wait("second")
    assert r.code == "TIMEOUT" and "cold_retry" not in r.info       # only the process's first plan


def test_single_threaded_workers(make_pool, monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    col = Collector()
    pool = make_pool(1, single_threaded=True)
    submit(pool, col, "one")
    assert json.loads(col.wait("one").payload)["extra"]["omp_threads"] == "1"
    assert "OMP_NUM_THREADS" not in os.environ                      # the parent's environment is restored
    pool = make_pool(1)
    submit(pool, col, "default")
    assert json.loads(col.wait("default").payload)["extra"]["omp_threads"] is None
