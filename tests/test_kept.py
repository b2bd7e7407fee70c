"""ffplan.planner.model.kept: results kept per robot, bounded, newest kept longest, forgotten
with their robot, computed once under the lock."""
from __future__ import annotations

import gc
import threading

import pytest

from ffplan.planner.model.kept import RobotResults


class _Robot:            # any weak-referenceable object stands for a robot
    pass


def test_a_store_keeps_the_last_values_per_robot():
    r1, r2 = _Robot(), _Robot()
    k = RobotResults(2)
    for i in range(3):
        k.put(r1, i, f"v{i}")
    assert k.get(r1, 0) is None and k.get(r1, 1) == "v1" and k.get(r1, 2) == "v2"
    k.get(r1, 1)                                   # asked for last: kept longest
    k.put(r1, 3, "v3")
    assert k.get(r1, 1) == "v1" and k.get(r1, 2) is None
    assert k.get(r2, 1) is None                    # per robot
    k.put(r1, 1, "new")                            # a key put again replaces its value
    assert k.get(r1, 1) == "new" and len(k) == 2


def test_a_one_value_store_stays_at_one():
    r = _Robot()
    k = RobotResults(1)
    for i in range(5):
        k.put(r, i, i)
    assert len(k) == 1 and k.get(r, 4) == 4 and k.get(r, 3) is None


def test_robots_that_are_gone_are_forgotten():
    k = RobotResults(4)
    r = _Robot()
    k.put(r, "a", 1)
    del r
    gc.collect()
    r2 = _Robot()
    k.put(r2, "b", 2)                              # a put drops the dead robots' entries
    assert len(k._last) == 1 and k.get(r2, "b") == 2


def test_fetch_computes_once_per_key_across_threads():
    r, k, calls = _Robot(), RobotResults(4), []
    barrier = threading.Barrier(4)

    def compute():
        calls.append(1)
        return len(calls)

    def worker(out):
        barrier.wait()
        out.append(k.fetch(r, "x", compute))

    out: list = []
    threads = [threading.Thread(target=worker, args=(out,)) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert calls == [1] and out == [1, 1, 1, 1]


def test_a_store_keeps_at_least_one_value():
    with pytest.raises(ValueError):
        RobotResults(0)


def test_items_lists_a_robots_values_oldest_first_as_a_snapshot():
    r1, r2 = _Robot(), _Robot()
    k = RobotResults(3)
    for i in range(4):
        k.put(r1, i, f"v{i}")
    k.get(r1, 1)                                   # asked for: now the newest
    items = k.items(r1)
    assert items == [(2, "v2"), (3, "v3"), (1, "v1")] and k.items(r2) == []
    items.clear()                                  # a copy: the store keeps its values
    assert len(k) == 3
