"""Results kept per robot: the last few values of a pure function of a robot's model, under exact
keys, for the planner's memos (batched pinocchio passes, the start's sigma_min, goal IK).

:class:`RobotResults` holds, for every live robot (weak references: a robot that is gone is
forgotten), its last ``size`` values, the one asked for last kept longest.  The store is guarded
by a lock (the service validates requests on Zenoh callback threads and the client replays on a
verifier thread); :meth:`RobotResults.fetch` also holds it while it computes, so two threads never
run one robot's computation on its shared ``pin.Data`` through the same store.  A robot's model
is taken as fixed once loaded: one changed in place (its inertias, say) would be served its old
results.
"""
from __future__ import annotations

import threading
import weakref
from typing import Callable

__all__ = ["RobotResults"]


class RobotResults:
    """The last ``size`` (>= 1) values per robot under exact keys (module docstring)."""

    def __init__(self, size: int):
        if int(size) < 1:
            raise ValueError(f"RobotResults keeps at least one value per robot, not {size}")
        self.size = int(size)
        self._last: dict[int, tuple] = {}      # id(robot) -> (weak reference, [(key, value), ...])
        self._lock = threading.RLock()

    def get(self, robot, key):
        """The value kept for ``robot`` under ``key``, moved to the newest place; None when
        not kept."""
        with self._lock:
            last = self._last.get(id(robot))
            if last is None or last[0]() is not robot:
                return None
            entries = last[1]
            for i, (k, value) in enumerate(entries):
                if k == key:
                    entries.append(entries.pop(i))
                    return value
        return None

    def put(self, robot, key, value) -> None:
        """Keep ``value`` for ``robot`` under ``key`` (the oldest of a full list dropped)."""
        with self._lock:
            for k in [k for k, v in self._last.items() if v[0]() is None]:    # robots gone
                del self._last[k]
            last = self._last.get(id(robot))
            kept = [e for e in last[1] if e[0] != key] if last is not None and last[0]() is robot else []
            kept = kept[max(0, len(kept) - self.size + 1):]
            self._last[id(robot)] = (weakref.ref(robot), kept + [(key, value)])

    def items(self, robot) -> list:
        """The ``(key, value)`` pairs kept for ``robot``, oldest first (a snapshot)."""
        with self._lock:
            last = self._last.get(id(robot))
            return list(last[1]) if last is not None and last[0]() is robot else []

    def fetch(self, robot, key, compute: Callable[[], object]):
        """The value kept under ``key``, else ``compute()``'s, kept (under the lock)."""
        with self._lock:
            value = self.get(robot, key)
            if value is None:
                value = compute()
                self.put(robot, key, value)
            return value

    def __len__(self) -> int:
        """Values kept over all live robots."""
        with self._lock:
            return sum(len(v[1]) for v in self._last.values() if v[0]() is not None)
