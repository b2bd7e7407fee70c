"""The client's view of the planning nodes: who is live, how loaded, which one to ask.

* **discovery** -- :class:`NodeView` holds the ids whose liveliness token ``ffplan/nodes/<id>`` is
  present (fed by the client's liveliness subscriber) and lets callers wait for them;
* **load** -- the nodes' health figures (:func:`fetch_health`, ``ffplan/nodes/*/health``) and this
  client's own outstanding requests per node;
* **choice** -- ``"least-loaded"`` (smallest ``(busy + queue) / workers``, or this client's own
  outstanding requests when larger) or ``"p2c"`` (power of two choices: the less loaded of two
  random candidates); ties are broken at random (seeded).

* **trust in the figures** -- health from the network is checked (:func:`clean_health`): a node whose
  health is malformed (``{"workers": "many"}``) is treated as one without figures, and logged once;
* **stalls** -- a live node that did not answer a health query in time, or whose health probe timed
  out while it held a request, is *unresponsive* (:meth:`NodeView.mark_unresponsive`): it is chosen only
  when no responsive candidate is left, until it answers again.

A :class:`NodeView` shares its owner's lock: every method except :meth:`NodeView.wait_for` expects
the caller to hold it.
"""
from __future__ import annotations

import collections
import json
import logging
import math
import random
import threading

import zenoh

from ffplan.service import protocol

log = logging.getLogger(__name__)

STRATEGIES = ("least-loaded", "p2c")
DEFAULT_TIMEOUT_S = 60.0     # [s] assumed node default when the node's health is not known yet


def fetch_health(session: zenoh.Session, timeout_s: float = 1.0, *, expect=None, on_reply=None,
                 on_done=None) -> dict[str, dict]:
    """``{node id: health dict}`` of the nodes that answer ``ffplan/nodes/*/health``.

    Returns as soon as every node of ``expect`` (ids) answered, else after ``timeout_s`` [s]: a
    silent queryable on ``ffplan/**`` or a stopped node does not hold the others' answers back
    (no reply consolidation).  ``on_reply(node, health)`` is called for every answer, also for
    those after the return; ``on_done(answered ids)`` when the query ends (at the latest after
    ``timeout_s``).  Both run in a Zenoh thread.
    """
    out: dict[str, dict] = {}
    lock, ev, want = threading.Lock(), threading.Event(), set(expect or ())

    def cb(reply: zenoh.Reply) -> None:
        if reply.ok is None:
            return
        node = protocol.node_id_from_key(str(reply.ok.key_expr))
        try:
            h = json.loads(reply.ok.payload.to_bytes())
        except ValueError:
            h = None
        if node is None:
            return
        with lock:
            if isinstance(h, dict):
                out[node] = h
            if want and want <= out.keys():
                ev.set()
        if on_reply is not None:
            on_reply(node, h)

    def done() -> None:
        if on_done is not None:             # before the waiter wakes: it may choose a node next
            with lock:
                answered = set(out)
            on_done(answered)
        ev.set()

    session.get(f"{protocol.KEY_NODES}/*/health", zenoh.handlers.Callback(cb, done),
                target=zenoh.QueryTarget.ALL, consolidation=zenoh.ConsolidationMode.NONE, timeout=timeout_s)
    ev.wait(timeout_s + 1.0)
    with lock:
        return dict(out)


_COUNTS = ("busy", "queue")          # health fields that must be integers >= 0 when present


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def clean_health(h) -> str | None:
    """Why a health object cannot be used for the choice (None: it can).

    The fields the choice reads are checked when present: ``workers`` an integer >= 1,
    ``busy`` / ``queue`` integers >= 0, ``timeout_default_s`` a finite number > 0 [s],
    ``draining`` a boolean.
    """
    if not isinstance(h, dict):
        return f"not an object ({type(h).__name__})"
    if "workers" in h and not (_is_int(h["workers"]) and h["workers"] >= 1):
        return f"workers = {h['workers']!r:.40}"
    for k in _COUNTS:
        if k in h and not (_is_int(h[k]) and h[k] >= 0):
            return f"{k} = {h[k]!r:.40}"
    t = h.get("timeout_default_s")
    if t is not None and not (isinstance(t, (int, float)) and not isinstance(t, bool)
                              and math.isfinite(t) and t > 0):
        return f"timeout_default_s = {t!r:.40}"
    if "draining" in h and not isinstance(h["draining"], bool):
        return f"draining = {h['draining']!r:.40}"
    return None


class NodeView:
    """Live nodes, their load, and the choice of one (see the module docstring).

    Args:
        lock: the owner's lock (guards this view together with the owner's request state).
        strategy: ``"least-loaded"`` or ``"p2c"``.
        rng: random source of the tie-breaks and of ``p2c``.
    """

    def __init__(self, lock: threading.RLock, strategy: str, rng: random.Random):
        self.cond = threading.Condition(lock)
        self.strategy = strategy
        self.rng = rng
        self.live: set[str] = set()
        self.health: dict[str, dict] = {}
        self.health_t = -float("inf")          # time.monotonic() of the last health refresh
        self.outstanding: collections.Counter = collections.Counter()
        self.unresponsive: dict[str, float] = {}   # node -> time it last failed to answer in time
        self.warned: set[str] = set()              # nodes whose malformed health was logged

    def join(self, node: str) -> None:
        """A node's liveliness token appeared."""
        self.live.add(node)
        self.cond.notify_all()

    def leave(self, node: str) -> None:
        """A node's liveliness token disappeared."""
        self.live.discard(node)
        self.health.pop(node, None)
        self.unresponsive.pop(node, None)
        self.cond.notify_all()

    def wait_for(self, n: int, end: float, clock) -> list[str]:
        """Block (taking the lock) until at least ``n`` nodes are live or ``clock() >= end``."""
        with self.cond:
            while len(self.live) < n:
                left = end - clock()
                if left <= 0:
                    break
                self.cond.wait(left)
            return sorted(self.live)

    def record_health(self, health: dict[str, dict], now: float) -> None:
        """Take the health figures of the nodes that answered (malformed ones: no figures)."""
        for node, h in health.items():
            self.record_one(node, h)
        self.health_t = now

    def record_one(self, node: str, h) -> bool:
        """One node's health answer: it is responsive again; its figures are kept when well-formed."""
        self.unresponsive.pop(node, None)
        why = clean_health(h)
        if why is None:
            self.health[node] = h
            return True
        self.health.pop(node, None)
        if node not in self.warned:
            self.warned.add(node)
            log.warning("node %s sends malformed health (%s): ignoring its figures", node, why)
        return False

    def mark_unresponsive(self, node: str, now: float) -> None:
        """``node`` did not answer in time: chosen only when no responsive candidate is left."""
        if node in self.live:
            self.unresponsive[node] = now

    def take(self, node: str) -> None:
        """One more request of this client outstanding on ``node``."""
        self.outstanding[node] += 1

    def release(self, node: str) -> None:
        self.outstanding[node] -= 1
        if self.outstanding[node] <= 0:
            del self.outstanding[node]

    def timeout_default(self, node: str) -> float:
        """The node's default ``timeout_s`` [s] from its health (``DEFAULT_TIMEOUT_S`` if unknown)."""
        return float((self.health.get(node) or {}).get("timeout_default_s", DEFAULT_TIMEOUT_S))

    def score(self, node: str) -> float:
        """Load of ``node``: requests per worker (lower is better)."""
        h = self.health.get(node)
        local = self.outstanding.get(node, 0)
        if not h:
            return local + 0.5
        workers = h.get("workers") or 1
        return max(h.get("busy", 0) + h.get("queue", 0), local) / workers

    def choose(self, excluded: set, pinned: str | None = None) -> str | None:
        """The node to ask next (None: no candidate): ``pinned`` if live, else by the strategy."""
        if pinned is not None:
            return pinned if pinned in self.live and pinned not in excluded else None
        cands = [n for n in sorted(self.live) if n not in excluded
                 and not (self.health.get(n) or {}).get("draining")]
        if not cands:
            return None
        cands = [n for n in cands if n not in self.unresponsive] or cands
        if self.strategy == "p2c" and len(cands) > 2:
            cands = self.rng.sample(cands, 2)
        scores = {n: self.score(n) for n in cands}
        best = min(scores.values())
        return self.rng.choice([n for n in cands if scores[n] == best])
