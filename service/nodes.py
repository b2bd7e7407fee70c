"""The client's view of the planning nodes: who is live, how loaded, which one to ask.

* **discovery** -- :class:`NodeView` holds the ids whose liveliness token ``ffplan/nodes/<id>`` is
  present (fed by the client's liveliness subscriber) and lets callers wait for them;
* **load** -- the nodes' health figures (:func:`fetch_health`, ``ffplan/nodes/*/health``) and this
  client's own outstanding requests per node;
* **choice** -- ``"least-loaded"`` (smallest ``(busy + queue) / workers``, or this client's own
  outstanding requests when larger) or ``"p2c"`` (power of two choices: the less loaded of two
  random candidates); ties are broken at random (seeded).

A :class:`NodeView` shares its owner's lock: every method except :meth:`NodeView.wait_for` expects
the caller to hold it.
"""
from __future__ import annotations

import collections
import json
import random
import threading

import zenoh

from ffplan.service import protocol

STRATEGIES = ("least-loaded", "p2c")
DEFAULT_TIMEOUT_S = 60.0     # [s] assumed node default when the node's health is not known yet


def fetch_health(session: zenoh.Session, timeout_s: float = 1.0) -> dict[str, dict]:
    """``{node id: health dict}`` of every node that answers ``ffplan/nodes/*/health``."""
    out: dict[str, dict] = {}
    replies = session.get(f"{protocol.KEY_NODES}/*/health", target=zenoh.QueryTarget.ALL,
                          consolidation=zenoh.ConsolidationMode.NONE, timeout=timeout_s)
    for r in replies:
        if r.ok is None:
            continue
        node = protocol.node_id_from_key(str(r.ok.key_expr))
        try:
            h = json.loads(r.ok.payload.to_bytes())
        except ValueError:
            continue
        if node and isinstance(h, dict):
            out[node] = h
    return out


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

    def join(self, node: str) -> None:
        """A node's liveliness token appeared."""
        self.live.add(node)
        self.cond.notify_all()

    def leave(self, node: str) -> None:
        """A node's liveliness token disappeared."""
        self.live.discard(node)
        self.health.pop(node, None)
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
        self.health.update(health)
        self.health_t = now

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
        workers = max(1, int(h.get("workers") or 1))
        return max(int(h.get("busy", 0)) + int(h.get("queue", 0)), local) / workers

    def choose(self, excluded: set, pinned: str | None = None) -> str | None:
        """The node to ask next (None: no candidate): ``pinned`` if live, else by the strategy."""
        if pinned is not None:
            return pinned if pinned in self.live and pinned not in excluded else None
        cands = [n for n in sorted(self.live) if n not in excluded
                 and not (self.health.get(n) or {}).get("draining")]
        if not cands:
            return None
        if self.strategy == "p2c" and len(cands) > 2:
            cands = self.rng.sample(cands, 2)
        scores = {n: self.score(n) for n in cands}
        best = min(scores.values())
        return self.rng.choice([n for n in cands if scores[n] == best])
