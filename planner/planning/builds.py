"""Built NLPs, cached by structure: the "build" step of the plan pipeline.

Transcribing an OCP structure and building its CasADi solvers costs seconds; the
result depends only on the :class:`~ffplan.planner.ocp.structure.OCPStructure` (the
request's numbers are NLP parameters and bounds), so a :class:`BuildCache` keeps one
:class:`Built` per structure and a second request of the same shape reuses it.  The cache is
bounded (:data:`MAX_BUILDS` structures, least recently used out): a built NLP holds about 3 MB
on planar3 and more on the spatial robots, and a long-running worker sees many shapes.  Each
built NLP has three solvers: a cold one (Ipopt's own multiplier initialisation, for seeds),
a warm one (warm-start options, for library solutions with their multipliers) and a re-solve
one (a request's own solution with its multipliers, :func:`ffplan.planner.ocp.solve.ipopt_options`),
and a fourth, the filter-only cold solver, is built on first use (:meth:`Built.filter_solver`).  A
structure built while its compiled derivatives were compiled in the background
(:mod:`ffplan.planner.ocp.compiled`) is rebuilt with them by the first :meth:`BuildCache.get`
that finds them on disk.
"""
from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field

from ffplan.planner.ocp import gauss
from ffplan.planner.ocp import solve as solve_mod
from ffplan.planner.ocp.blocks import BlocksCache, get_blocks
from ffplan.planner.ocp.structure import OCP, OCPStructure

__all__ = ["SCHEMES", "MAX_BUILDS", "Built", "build_nlp", "with_compiled", "BuildCache"]

log = logging.getLogger(__name__)

SCHEMES = {gauss.NAME: gauss}
MAX_BUILDS = 16          # built NLPs a BuildCache keeps (least recently used dropped first)


@dataclass
class Built:
    """A transcribed and built NLP of one structure."""

    structure: OCPStructure
    transcription: gauss.Transcription
    solver: solve_mod.Solver          # cold: Ipopt's own multiplier initialisation (seeds)
    warm_solver: solve_mod.Solver     # warm-start options (library solutions, primal + dual)
    resolve_solver: solve_mod.Solver  # re-solves from the request's own solution (solve.ipopt_options)
    transcribe_time_s: float
    build_time_s: float
    _filter: list = field(default_factory=list, repr=False)        # the filter-only solver, once built
    _filter_lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def filter_solver(self) -> solve_mod.Solver:
        """A cold solver whose line search accepts only what its filter accepts
        (``solve.ipopt_options(filter_only=True)``), built on first use: the solver of the re-solves
        from a point that is not a solution and of the pipeline's retry of a failed plan
        (:func:`ffplan.planner.planning.attempt.resolve_with`, :mod:`ffplan.planner.planning.pipeline`)."""
        with self._filter_lock:
            if not self._filter:
                tr, s = self.transcription, self.structure
                self._filter.append(solve_mod.build(
                    tr.x, tr.p, tr.f, tr.g, plugin=s.nlpsol, tol=s.tol, max_iter=s.max_iter,
                    filter_only=True, equality=tr.equality_mask(), extra_options=tr.solver_options()))
            return self._filter[0]

    @property
    def total_time_s(self) -> float:
        """Transcription plus solver build time [s]."""
        return self.transcribe_time_s + self.build_time_s


def build_nlp(ocp: OCP, blocks: BlocksCache | None = None) -> Built:
    """Transcribe ``ocp.structure`` and build its cold, warm and re-solve solvers (``blocks``: the
    cache of the robot's symbolic blocks, default :data:`ffplan.planner.ocp.blocks.DEFAULT_BLOCKS_CACHE`)."""
    s = ocp.structure
    t0 = time.perf_counter()
    tr = SCHEMES[s.scheme].transcribe(s, get_blocks(ocp.robot, blocks))
    return _solvers(tr, time.perf_counter() - t0)


def _solvers(tr: gauss.Transcription, transcribe_time_s: float) -> Built:
    """The cold, warm and re-solve solvers of a transcription."""
    s, t1 = tr.structure, time.perf_counter()
    eq = tr.equality_mask()
    xo = tr.solver_options()
    common = dict(plugin=s.nlpsol, tol=s.tol, max_iter=s.max_iter, equality=eq, extra_options=xo)
    cold = solve_mod.build(tr.x, tr.p, tr.f, tr.g, **common)
    warm = solve_mod.build(tr.x, tr.p, tr.f, tr.g, warm=True, **common)
    resolve = solve_mod.build(tr.x, tr.p, tr.f, tr.g, warm=True, resolve=True, **common)
    return Built(s, tr, cold, warm, resolve, transcribe_time_s, time.perf_counter() - t1)


def with_compiled(built: Built) -> Built | None:
    """``built`` with the compiled derivatives its background compiles have put on disk
    (the transcription reassembled, the solvers rebuilt: a fraction of a second), or None
    while they are not ready (:func:`ffplan.planner.ocp.gauss.with_compiled`)."""
    t0 = time.perf_counter()
    tr = SCHEMES[built.structure.scheme].with_compiled(built.transcription)
    if tr is None:
        return None
    b = _solvers(tr, built.transcribe_time_s)
    log.info("built NLP %s: compiled derivatives swapped in (%.2f s)", built.structure.robot_key[0],
             time.perf_counter() - t0)
    return b


class BuildCache:
    """Built NLPs by structure (thread-safe; a build holds the lock, so one structure is
    never built twice while cached), at most ``maxsize`` of them, least recently used
    dropped first.  :attr:`count` counts the builds done, :attr:`evicted` the ones dropped."""

    def __init__(self, blocks: BlocksCache | None = None, maxsize: int = MAX_BUILDS):
        self.blocks = blocks
        self.maxsize = max(1, int(maxsize))
        self.count = 0
        self.evicted = 0
        self._built: OrderedDict[OCPStructure, Built] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, ocp: OCP) -> tuple[Built, bool]:
        """The built NLP of ``ocp.structure`` and whether it was built now."""
        s = ocp.structure
        with self._lock:
            b = self._built.get(s)
            if b is not None:
                if b.transcription.compile_parts is not None:
                    b = self._built[s] = with_compiled(b) or b
                self._built.move_to_end(s)
                return b, False
            b = build_nlp(ocp, self.blocks)
            self._built[s] = b
            self.count += 1
            while len(self._built) > self.maxsize:
                self._built.popitem(last=False)
                self.evicted += 1
        log.info("built NLP %s: nx %d, ng %d, %.2f s", s.robot_key[0], b.transcription.nx,
                 b.transcription.ng, b.total_time_s)
        return b, True

    def __contains__(self, structure: OCPStructure) -> bool:
        with self._lock:
            return structure in self._built

    def __len__(self) -> int:
        with self._lock:
            return len(self._built)

    def clear(self) -> None:
        """Forget the built solvers (the build count is kept)."""
        with self._lock:
            self._built.clear()
