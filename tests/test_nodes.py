"""ffplan.service.nodes: the client's view of live nodes, their load and the choice of one (no Zenoh)."""
from __future__ import annotations

import random
import threading
import time

from ffplan.service.nodes import DEFAULT_TIMEOUT_S, NodeView, clean_health


def view(strategy="least-loaded", seed=0) -> NodeView:
    return NodeView(threading.RLock(), strategy, random.Random(seed))


def test_join_leave_and_wait():
    v = view()
    t = threading.Timer(0.1, lambda: (v.cond.acquire(), v.join("b"), v.cond.release()))
    with v.cond:
        v.join("a")
    t.start()
    assert v.wait_for(2, time.monotonic() + 5, time.monotonic) == ["a", "b"]
    assert v.wait_for(3, time.monotonic() + 0.05, time.monotonic) == ["a", "b"]     # gives up at the end
    with v.cond:
        v.record_health({"a": {"workers": 2}}, 1.0)
        v.leave("a")
    assert v.live == {"b"} and "a" not in v.health and v.health_t == 1.0


def test_least_loaded_uses_health_and_own_outstanding():
    v = view()
    v.cond.acquire()                                              # the owner's lock, as the client holds it
    for n in ("a", "b", "c"):
        v.join(n)
    v.record_health({"a": {"workers": 2, "busy": 2, "queue": 2}, "b": {"workers": 4, "busy": 1, "queue": 0},
                     "c": {"workers": 1, "busy": 0, "queue": 0, "draining": True}}, 0.0)
    assert v.score("a") == 2.0 and v.score("b") == 0.25
    assert v.choose(set()) == "b"                                 # c drains, a is loaded
    for _ in range(3):
        v.take("b")                                               # this client's own requests count too
    assert v.score("b") == 0.75
    v.release("b")
    assert v.outstanding["b"] == 2
    assert v.choose({"b"}) == "a" and v.choose({"a", "b"}) is None
    assert v.choose(set(), pinned="c") == "c" and v.choose({"c"}, pinned="c") is None
    assert v.choose(set(), pinned="zz") is None
    assert v.score("unknown") == 0.5 and v.timeout_default("a") == DEFAULT_TIMEOUT_S
    v.record_health({"a": {"timeout_default_s": 7}}, 0.0)
    assert v.timeout_default("a") == 7.0


def test_p2c_picks_the_less_loaded_of_two_and_ties_are_seeded():
    v = view("p2c", seed=3)
    v.cond.acquire()
    for n in "abcdef":
        v.join(n)
    v.record_health({n: {"workers": 1, "busy": i} for i, n in enumerate("abcdef")}, 0.0)
    picks = [v.choose(set()) for _ in range(50)]
    assert "f" not in picks and len(set(picks)) > 1              # never the most loaded; not always the same
    w = view("p2c", seed=3)
    w.live, w.health = set(v.live), dict(v.health)
    assert [w.choose(set()) for _ in range(50)] == picks          # reproducible with the seed


def test_malformed_health_is_ignored_and_warned_once(caplog):
    v = view()
    v.cond.acquire()
    for n in ("a", "b"):
        v.join(n)
    with caplog.at_level("WARNING", logger="ffplan.service.nodes"):
        for _ in range(3):
            v.record_health({"a": {"workers": "many"}, "b": {"workers": 2, "busy": 1, "queue": 0}}, 0.0)
    assert "a" not in v.health and v.score("a") == 0.5 and v.score("b") == 0.5    # no figures: like unknown
    assert [r.getMessage().split(" sends")[0] for r in caplog.records] == ["node a"]
    for bad in ({"busy": -1}, {"queue": 1.5}, {"workers": 0}, {"workers": True}, {"timeout_default_s": "7"},
                {"timeout_default_s": float("inf")}, {"draining": "no"}, [1, 2], None):
        assert clean_health(bad) is not None, bad
    assert clean_health({"workers": 2, "busy": 0, "queue": 3, "timeout_default_s": 5, "draining": False}) is None


def test_unresponsive_nodes_are_chosen_last():
    v = view()
    v.cond.acquire()
    for n in ("a", "b"):
        v.join(n)
    v.record_health({"a": {"workers": 8}, "b": {"workers": 1, "busy": 1}}, 0.0)
    assert v.choose(set()) == "a"
    v.mark_unresponsive("a", 1.0)
    assert v.choose(set()) == "b"                       # more loaded, but it answers
    assert v.choose({"b"}) == "a"                        # the only one left is still tried
    v.record_one("a", {"workers": 8})                    # it answered again
    assert "a" not in v.unresponsive and v.choose(set()) == "a"
    v.mark_unresponsive("zz", 1.0)                       # not live: not recorded
    assert "zz" not in v.unresponsive
