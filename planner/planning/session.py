"""A planning session: the process caches of the planner held by one object.

A :class:`Planner` holds what planning keeps between requests:

* ``builds`` — the built NLPs by structure (:class:`~ffplan.planner.planning.builds.BuildCache`;
  ``builds.count`` counts the builds);
* ``blocks`` — the robots' symbolic kinematics the transcription uses
  (:class:`~ffplan.planner.ocp.blocks.BlocksCache`);
* ``library`` — the warm-start solution library
  (:class:`~ffplan.planner.planning.warmstart.SolutionLibrary`);
* ``piw`` — the PIW analyses (:class:`~ffplan.planner.analysis.piw_cache.PIWCache`) the seeds
  and the OCP's PIW band use.

:meth:`Planner.plan` runs the plan pipeline (:mod:`ffplan.planner.planning.pipeline`) with
these caches.  The module-level :func:`plan` uses the process's default session
(:meth:`Planner.default`); ``Planner()`` is an isolated session whose caches start empty.
Robots and their reachable radii are cached by their (stable) specs and model numbers in the
problem and analysis layers, shared by every session.
"""
from __future__ import annotations

import threading

from ffplan.planner.analysis.piw_cache import PIWCache, default_cache
from ffplan.planner.ocp.blocks import DEFAULT_BLOCKS_CACHE, BlocksCache
from ffplan.planner.planning import pipeline
from ffplan.planner.planning.builds import BuildCache
from ffplan.planner.planning.warmstart import SolutionLibrary
from ffplan.planner.results.plan import Plan

__all__ = ["Planner", "plan"]

_DEFAULT: list = []
_DEFAULT_LOCK = threading.Lock()


class Planner:
    """A planning session (module docstring).  Every argument defaults to a new, empty cache."""

    def __init__(self, *, library: SolutionLibrary | None = None, blocks: BlocksCache | None = None,
                 builds: BuildCache | None = None, piw: PIWCache | None = None):
        self.library = SolutionLibrary() if library is None else library
        self.blocks = BlocksCache() if blocks is None else blocks
        self.builds = BuildCache(self.blocks) if builds is None else builds
        self.piw = PIWCache() if piw is None else piw

    @classmethod
    def default(cls) -> "Planner":
        """The process's default session (created on first use; it shares the default blocks
        and PIW caches of the OCP and analysis layers)."""
        with _DEFAULT_LOCK:
            if not _DEFAULT:
                _DEFAULT.append(cls(blocks=DEFAULT_BLOCKS_CACHE, piw=default_cache()))
            return _DEFAULT[0]

    def plan(self, spec, overrides=None, *, time_budget_s=None, warm_start=True, seed=None) -> Plan:
        """Plan a problem in this session (arguments as :func:`plan`)."""
        return pipeline.run(self, spec, overrides, time_budget_s=time_budget_s,
                            warm_start=warm_start, seed=seed)

    def clear(self) -> None:
        """Empty the session's own caches: built NLPs, solution library, blocks, PIW memo."""
        self.builds.clear()
        self.library.clear()
        self.blocks.clear()
        self.piw.clear()


def plan(spec, overrides=None, *, time_budget_s=None, warm_start=True, seed=None) -> Plan:
    """Plan a problem: a replayed :class:`~ffplan.planner.results.plan.Plan`, in the default session.

    A plan is ``"solved"`` only when Ipopt converged and the plan passed its checks
    (:mod:`ffplan.planner.planning.verify`); otherwise ``"failed"`` with ``plan.error =
    {code, message}`` (INFEASIBLE, SOLVER_FAILED, TIMEOUT; an INFEASIBLE fixed duration is
    diagnosed, :mod:`ffplan.planner.planning.diagnosis`).

    Args:
        spec: a shipped problem name, a path to a TOML file, or an inline problem dict.
        overrides: a partial problem deep-merged over ``spec``.
        time_budget_s: wall-time budget [s] of the call's solving (default the problem's
            ``solver.time_budget_s``); when it runs out the plan fails with TIMEOUT.  It starts
            after the one-time set-up (the PIW analysis and the NLP build, cached in the
            session; ``plan.extra["setup_time_s"]``), so a first call is not failed by it.
        warm_start: start from the nearest solved plan of the same structure when the
            library has one (and the problem's ``solver.warm_start`` is true).
        seed: an int overrides the OMPL RNG seed (``solver.seed``); a
            :class:`ffplan.planner.planning.seed.Seed` is used as the initial guess as it is.

    Raises:
        ProblemError, UnknownProblemError, UnreachableGoalError, RobotError,
        InvalidRequestError: invalid input (nothing is solved).
    """
    return Planner.default().plan(spec, overrides, time_budget_s=time_budget_s,
                                  warm_start=warm_start, seed=seed)
