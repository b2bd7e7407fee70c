"""Warm starts from a library of solved plans (primal and dual).

For every NLP structure (:class:`~ffplan.planner.ocp.structure.OCPStructure`, the solver-cache
key) the library keeps the last :attr:`SolutionLibrary.max_per_key` solved
requests: their NLP solution ``x``, the multipliers ``lam_x`` and ``lam_g``
and the request's *features* — what distinguishes one request of that shape
from another: start joint angles [rad], start attitude, goal position [m],
goal attitude, duration [s], and the obstacles' centres and sizes [m] weighted by
:data:`OBSTACLE_WEIGHT` (a plan around an obstacle elsewhere is a poor start: from the
shipped planar3-obstacle plan, Ipopt converged with a link 0.048 m inside a disc moved onto
the arm's sweep, between the constraint nodes).  A new request starts from the entry whose
features are nearest (Euclidean, the units above mixed as they are: a rad and
a metre weigh alike, which suits arms of ~1-2 m).  The start knot is fixed by
bounds, so Ipopt moves it onto the new start itself.

Starting from the nearest solved plan (primal and dual) saves Ipopt iterations
over a seed, but only when the neighbour is near: a far one takes more iterations
than the seed itself, more so for spatial robots.  :func:`max_distance` is
therefore 0.1 for spatial and 0.3 for planar robots (feature units as above);
beyond it the request starts from its seed.  ``tests/bench/bench_plan.py``
measures the speed-up on goals whose library holds plans 0.03 m away: Ipopt iterations
from the initial guess halve against the OMPL seed on planar3-reach and spatial7-reach
(figures in docs/benchmarks.md).  The warm solver's options are
:func:`ffplan.planner.ocp.solve.ipopt_options` with ``warm=True``.

A library belongs to a planning session
(:class:`ffplan.planner.planning.session.Planner`; the service's workers each keep their
own); it is thread-safe.
"""
from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from ffplan.planner.ocp.structure import obstacle_parameters

__all__ = ["MAX_PER_KEY", "MAX_DISTANCE", "OBSTACLE_WEIGHT", "max_distance", "Entry", "features",
           "SolutionLibrary"]

log = logging.getLogger(__name__)

MAX_PER_KEY = 64
MAX_DISTANCE = {"planar": 0.3, "spatial": 0.1}
OBSTACLE_WEIGHT = 3.0          # an obstacle moved 0.1 m is as far as the planar MAX_DISTANCE [-]


def max_distance(planar: bool) -> float:
    """Largest feature distance at which a library solution is used (module docstring)."""
    return MAX_DISTANCE["planar" if planar else "spatial"]


@dataclass
class Entry:
    """One solved request: features (F,), NLP solution (nx,), multipliers (nx,), (ng,) or None."""

    features: np.ndarray
    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray | None
    meta: dict = field(default_factory=dict)


def features(problem) -> np.ndarray:
    """Request features of a problem (see the module docstring). Shape (F,)."""
    parts = [np.asarray(problem.start.q, dtype=float).ravel()]
    b = np.asarray(problem.start.base, dtype=float)
    parts.append(b[2:3] if len(b) == 3 else b[3:7])
    parts.append(np.asarray(problem.goal.ee_position, dtype=float).ravel())
    if problem.goal.base_attitude is not None:
        parts.append(np.atleast_1d(np.asarray(problem.goal.base_attitude, dtype=float)))
    parts.append([float(problem.horizon.duration)])
    for o in problem.obstacles:      # the NLP's own obstacle parameters: centre, size, margin
        parts.append(OBSTACLE_WEIGHT * obstacle_parameters(o, planar=len(o.center) == 2))
    return np.concatenate([np.ravel(p) for p in parts])


class SolutionLibrary:
    """Solved NLP points per structure key, nearest-neighbour lookup (thread-safe)."""

    def __init__(self, max_per_key: int = MAX_PER_KEY):
        self.max_per_key = int(max_per_key)
        self._data: dict = {}
        self._lock = threading.Lock()

    def add(self, key, feats, x, lam_x, lam_g=None, meta: dict | None = None) -> None:
        """Store a solution under ``key`` (oldest dropped beyond ``max_per_key``)."""
        e = Entry(np.asarray(feats, dtype=float).copy(), np.asarray(x, dtype=float).copy(),
                  np.asarray(lam_x, dtype=float).copy(),
                  None if lam_g is None else np.asarray(lam_g, dtype=float).copy(), dict(meta or {}))
        with self._lock:
            d = self._data.setdefault(key, OrderedDict())
            k = tuple(np.round(e.features, 12))
            d.pop(k, None)
            d[k] = e
            while len(d) > self.max_per_key:
                d.popitem(last=False)

    def nearest(self, key, feats) -> tuple[Entry, float] | None:
        """``(entry, distance)`` of the nearest stored request of ``key``, or None."""
        f = np.asarray(feats, dtype=float)
        with self._lock:
            d = self._data.get(key)
            if not d:
                return None
            best, bd = None, np.inf
            for e in d.values():
                if e.features.shape != f.shape:
                    continue
                dist = float(np.linalg.norm(e.features - f))
                if dist < bd:
                    best, bd = e, dist
        return None if best is None else (best, bd)

    def copy(self) -> "SolutionLibrary":
        """A new library with the same entries (the arrays shared: entries are never changed)."""
        out = SolutionLibrary(self.max_per_key)
        with self._lock:
            out._data = {k: OrderedDict(d) for k, d in self._data.items()}
        return out

    def size(self, key=None) -> int:
        """Number of stored solutions (of ``key``, or of every key)."""
        with self._lock:
            if key is not None:
                return len(self._data.get(key, ()))
            return sum(len(d) for d in self._data.values())

    def clear(self) -> None:
        """Forget every stored solution."""
        with self._lock:
            self._data.clear()

