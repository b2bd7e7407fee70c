"""Solving: the "attempt" step of the plan pipeline.

:func:`attempt` runs Ipopt from each initial guess in turn
(:func:`ffplan.planner.planning.guess.candidates`) within the request's wall-time budget and
stops at the first that converges (or times out); with ``filter_only`` (the pipeline's retry of
a failed plan) it runs the first seed or straight line with the solver whose line search keeps
Ipopt's filter safeguard (:meth:`~ffplan.planner.planning.builds.Built.filter_solver`; the first
solves from a seed accept the second trial point, :data:`ffplan.planner.ocp.solve.ACCEPT_AFTER_MAX_STEPS`;
re-solves keep the filter: from a first solution, accepting it made a margin re-solve wander for
2000 iterations).  :func:`add_sigma_margin` then applies the
singularity margin lazily: the margin constraint (``sigma_min(J*) >= eps`` at the interval
midpoints and the knots, :class:`ffplan.planner.ocp.path_terms.SigmaMargin`) is costly (spatial:
the leading minors of ``J* J*^T - eps^2 I``, whose Hessian is larger than the dynamics'), and
for most requests it is inactive.  The OCP is therefore solved without it first; only when the
solution's ``sigma_min`` along its plan (:func:`plan_sigmas`: the plan's interpolant at the
dense check's samples, the knots and the times between them) is below the margin is the
structure with the constraint built (once, cached; a first build is set-up, not charged to
the request's budget) and solved.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ffplan.planner.analysis.piw_cache import PIWCache
from ffplan.planner.errors import FFPlanError, PlanTimeoutError, SolverFailedError
from ffplan.planner.model.batch import sigma_mins
from ffplan.planner.model.body import body_clearances
from ffplan.planner.model.simulate import hermite
from ffplan.planner.ocp import gauss
from ffplan.planner.ocp import solve as solve_mod
from ffplan.planner.ocp.path_terms import SIGMA_FRACTIONS
from ffplan.planner.ocp.structure import OCP, build_ocp
from ffplan.planner.planning.body_rows import set_body_planes
from ffplan.planner.planning.builds import BuildCache, Built
from ffplan.planner.planning.guess import candidates, start_point
from ffplan.planner.planning.request import Request
from ffplan.planner.planning.trajectory import final_time, interval_states, knot_times
from ffplan.planner.planning.warmstart import SolutionLibrary
from ffplan.planner.results.dense_check import DENSE_SIGMA_REL_TOL, SAMPLES_PER_INTERVAL, dense_times

__all__ = ["SIGMA_SLACK", "BODY_SLACK_M", "keeps_body_margin", "body_clear", "Outcome", "attempt", "no_start_error", "sigma_knots",
           "add_sigma_margin", "timed_out", "resolve_with", "solution_start", "start_bounds", "sigma_start", "path_joints",
           "path_sigmas", "plan_joints", "plan_sigmas", "needs_margin", "MAX_SIGMA_RAISES", "MAX_EPS_FACTOR",
           "CROSSING_FRACTION", "raised_eps", "raise_sigma_margin"]

SIGMA_SLACK = 1e-6         # sigma_min may undershoot the margin by this [m/rad]
MAX_SIGMA_RAISES = 2       # re-solves with a raised margin row when sigma_min sags between its points [-]
MAX_EPS_FACTOR = 2.0       # the margin rows' eps is raised to this x solver.sigma_margin at most [-]
CROSSING_FRACTION = 0.1    # sigma_min below this x the margin between the rows' points is a crossing of
                           # the singular set, not a sag: no raised margin lifts it [-] (seen: crossings
                           # 3e-4 and 6e-4, sags 0.004 and 0.009 for a 0.02 margin; docs/benchmarks.md)
BODY_SLACK_M = 1e-6        # a path may come this much inside the arm-body margin [m]


@dataclass
class Outcome:
    """What the solves gave: the last Ipopt ``result`` (None: none was run), the guess it
    started from, the OCP / transcription it belongs to, and the totals over all attempts
    (Ipopt iterations, solve time [s])."""

    ocp: OCP
    transcription: gauss.Transcription
    result: solve_mod.SolveResult | None = None
    guess: str | None = None
    iterations: int = 0
    solve_time_s: float = 0.0
    sigma_resolved: bool = False
    start: np.ndarray | None = None     # the NLP point the last attempt started from (nx,)
    _sigmas: tuple | None = field(default=None, init=False, repr=False)   # (result, ocp, its plan_sigmas)

    def record(self, r: solve_mod.SolveResult, extra: dict, info: dict) -> None:
        """Count one Ipopt run and log it in ``extra["attempts"]``."""
        self.iterations += r.iterations
        self.solve_time_s += r.solve_time_s
        info.update(status=r.return_status, iterations=r.iterations, time_s=r.solve_time_s,
                    cpu_s=r.cpu_s)
        extra["attempts"].append(info)
        self.result = r

    def result_sigmas(self) -> np.ndarray:
        """:func:`plan_sigmas` of the last result's solution [m/rad], computed once per result
        and OCP (the margin trigger and the plan's metrics ask for it). Shape (N P + 1,)."""
        memo = self._sigmas
        if memo is None or memo[0] is not self.result or memo[1] is not self.ocp:
            sig = plan_sigmas(self.ocp, self.transcription.unpack(self.result.x))
            sig.flags.writeable = False
            self._sigmas = memo = (self.result, self.ocp, sig)
        return memo[2]

    def solver_metrics(self) -> dict:
        """The solver figures of the plan's metrics."""
        return {"solve_time_s": self.solve_time_s, "ipopt_iterations": self.iterations,
                "ipopt_status": None if self.result is None else self.result.return_status,
                "guess": self.guess}


def attempt(req: Request, ocp: OCP, built: Built, library: SolutionLibrary, feats,
            extra: dict, piw: PIWCache | None = None, filter_only: bool = False) -> Outcome:
    """Ipopt from each initial guess until one converges or times out (module docstring;
    ``piw``: the PIW cache of the seeds, default the process's); ``filter_only``: from the first
    seed or straight line only, with the solver that keeps Ipopt's filter line search
    (:meth:`~ffplan.planner.planning.builds.Built.filter_solver`, the pipeline's retry)."""
    tr = built.transcription
    out = Outcome(ocp=ocp, transcription=tr)
    seeds: list = []
    for c in candidates(req, ocp.structure, feats, library, extra, piw):
        if req.remaining() <= 0:
            break
        if filter_only and c.kind == "warm":
            continue
        sp = start_point(c, req, ocp, tr, extra, seeds, piw)
        if sp is None:
            continue
        if filter_only:
            sv, info = _filter_solver(req, built), dict(sp.info, line_search="filter")
        else:
            sv, info = (built.warm_solver if c.kind == "warm" else built.solver), sp.info
        remaining = req.remaining()
        if remaining <= 0:
            break
        bounds = start_bounds(ocp, tr, sp.x0)          # with the arm-body rows, sets their planes in ocp.p
        r = solve_mod.run(sv, sp.x0, ocp.p, *bounds, lam_x0=sp.lam_x0, lam_g0=sp.lam_g0,
                          time_budget_s=remaining)
        out.record(r, extra, info)
        out.guess, out.start = c.kind, sp.x0
        if filter_only or r.converged or r.status in ("TIMEOUT", "RESOURCE_LIMIT"):
            break                                    # no other guess helps
    return out


def _filter_solver(req: Request, built: Built) -> solve_mod.Solver:
    """:meth:`Built.filter_solver`; its first build is set-up, not charged to the budget."""
    t_build = time.perf_counter()
    sv = built.filter_solver()
    req.extend_budget(time.perf_counter() - t_build)
    return sv


def no_start_error(req: Request, extra: dict) -> FFPlanError:
    """Why no Ipopt run started: the budget ran out, or no initial guess could be made."""
    if req.remaining() <= 0:
        return PlanTimeoutError(f"the wall-time budget of {req.budget_s:g} s ran out before Ipopt "
                                "started", field="time_budget_s", value=req.budget_s)
    return SolverFailedError(f"no initial guess: {'; '.join(extra.get('seed_errors', ['?']))}",
                             field="solver.initial_guess", value=req.problem.solver.initial_guess)


def sigma_knots(ocp: OCP, q) -> np.ndarray:
    """``sigma_min`` of the motion mode's Jacobian at each knot [m/rad]. Shape (N+1,)."""
    return sigma_mins(ocp.robot, q, free_floating=ocp.structure.free_floating)


def path_joints(ocp: OCP, sol: dict, per_interval: int = SAMPLES_PER_INTERVAL) -> np.ndarray:
    """The joints [rad] along an NLP point's joint path (``sol``: its unpacked ``q, qd, u`` and
    duration): every interval's exact double integrator at ``per_interval`` evenly spaced times
    (the dense check's, :func:`ffplan.planner.results.dense_check.dense_times`), and the last
    knot. Shape (N per_interval + 1, n)."""
    Q, _ = interval_states(ocp, sol, np.arange(per_interval) / per_interval)    # (N, P, n)
    return np.concatenate([Q.reshape(-1, Q.shape[-1]), np.asarray(sol["q"], dtype=float)[-1:]])


def path_sigmas(ocp: OCP, sol: dict, per_interval: int = SAMPLES_PER_INTERVAL) -> np.ndarray:
    """``sigma_min`` of the motion mode's Jacobian along the joint path of :func:`path_joints`
    [m/rad]: what the dense check measures on the plan. Shape (N per_interval + 1,)."""
    return sigma_knots(ocp, path_joints(ocp, sol, per_interval))


def plan_joints(ocp: OCP, sol: dict, per_interval: int = SAMPLES_PER_INTERVAL) -> np.ndarray:
    """The joints [rad] of the plan of a solution (``sol``: its unpacked ``q, qd`` and
    duration) at the dense check's times, sampled as the check samples the plan: its cubic
    Hermite interpolant (:func:`ffplan.planner.model.simulate.hermite`) at
    :func:`~ffplan.planner.results.dense_check.dense_times` of the knot times
    (:func:`~ffplan.planner.planning.trajectory.knot_times`; the sampling's snapping of times
    onto nearby knots leaves these as they are).  For a converged solution (its knots
    integrator-consistent) the same path as :func:`path_joints` to rounding; a seed's knots
    need :func:`path_joints`. Shape (N per_interval + 1, n)."""
    t = knot_times(ocp, final_time(ocp, sol))
    return hermite(t, sol["q"], sol["qd"], dense_times(t, per_interval))[0]


def plan_sigmas(ocp: OCP, sol: dict, per_interval: int = SAMPLES_PER_INTERVAL) -> np.ndarray:
    """``sigma_min`` of the motion mode's Jacobian along :func:`plan_joints` [m/rad]: the dense
    check's samples of the plan, whose ``sigma_mins`` it then finds computed
    (:func:`ffplan.planner.model.batch.sigma_mins` keeps the last results); every
    ``per_interval``-th sample is a knot. Shape (N per_interval + 1,)."""
    return sigma_knots(ocp, plan_joints(ocp, sol, per_interval))


def needs_margin(sig, margin: float, per_interval: int = SAMPLES_PER_INTERVAL) -> bool:
    """Whether a solution without the margin rows needs them, from ``sig`` (its ``sigma_min``
    along the path, :func:`plan_sigmas` or :func:`path_sigmas`, shape (N per_interval + 1,)): below the margin (less :data:`SIGMA_SLACK`) where the rows
    would hold (:data:`~ffplan.planner.ocp.path_terms.SIGMA_FRACTIONS` of each interval, the
    sample nearest each), or below what the dense check accepts between them
    ((1 - :data:`~ffplan.planner.results.dense_check.DENSE_SIGMA_REL_TOL`) x the margin).  A
    sag between the points that the check accepts does not ask for a re-solve whose rows would
    hold at those same points."""
    sig = np.asarray(sig, dtype=float)
    if sig.min() < (1.0 - DENSE_SIGMA_REL_TOL) * margin:
        return True
    N = (len(sig) - 1) // per_interval
    at = np.add.outer(np.arange(N) * per_interval, [round(f * per_interval) for f in SIGMA_FRACTIONS])
    return bool(sig[at.ravel()].min() < margin - SIGMA_SLACK)


def start_bounds(ocp: OCP, tr: gauss.Transcription, x0) -> tuple:
    """``(lbx, ubx, lbg, ubg)`` of a solve from the NLP point ``x0``; with the arm-body rows,
    their planes are chosen from ``x0`` first (in ``ocp.p``,
    :func:`~ffplan.planner.planning.body_rows.set_body_planes`)."""
    if ocp.structure.body:
        set_body_planes(ocp, tr.unpack(x0))
    return tr.bounds(ocp)


def timed_out(r: solve_mod.SolveResult, what: str = "the singularity margin") -> solve_mod.SolveResult:
    """``r`` marked TIMEOUT: no time was left to add ``what`` (a constraint it violates)."""
    return solve_mod.SolveResult(
        r.x, r.lam_x, r.lam_g, r.f, r.g, "Maximum_WallTime_Exceeded", "TIMEOUT", r.iterations,
        r.solve_time_s, solve_mod.error_for("TIMEOUT", "Maximum_WallTime_Exceeded",
                                            f"no time left to add {what}"))


def resolve_with(req: Request, out: Outcome, builds: BuildCache, extra: dict, record: dict,
                 kind: str, what: str, piw: PIWCache | None = None, x0=None, ocp: OCP | None = None,
                 **constraints) -> Outcome:
    """Re-solve from ``x0`` (default the converged solution) with ``ocp`` (default the OCP of
    ``build_ocp(problem, **constraints)``, keeping the tightened torque rows of the solution's,
    ``OCP.torque_scale``; built once, cached; its set-up, a first build or a compiled level swapped
    in, is not charged to the budget), in place: ``record`` (the ``extra`` entry of this re-solve) gets ``built_now``,
    ``extra["attempts"]`` the run as ``kind``; no time left: ``out.result`` is
    :func:`timed_out` for ``what``.  From the solution (``x0`` None) the re-solve solver starts
    from its multipliers too (:func:`solution_start`); from another point the filter-only cold
    solver (:meth:`~ffplan.planner.planning.builds.Built.filter_solver`)."""
    r = out.result
    t_build = time.perf_counter()
    ocp2 = ocp if ocp is not None else build_ocp(req.problem, piw_cache=piw, **constraints)
    if ocp2 is not out.ocp and ocp2.structure.torque and ocp2.structure.N == out.ocp.structure.N:
        ocp2.torque_scale = out.ocp.torque_scale
    b2, fresh2 = builds.get(ocp2)
    req.extend_budget(time.perf_counter() - t_build)     # set-up (a build, or a compiled level swapped in)
    if x0 is None:
        sv, x0, lam = solution_start(out, b2)
    else:                           # a cold start: the filter line search (module docstring)
        sv, lam = _filter_solver(req, b2), {}
    bounds = start_bounds(ocp2, b2.transcription, x0)
    record["built_now"] = fresh2
    remaining = req.remaining()
    if remaining <= 0:
        out.result = timed_out(r, what)
        return out
    r2 = solve_mod.run(sv, x0, ocp2.p, *bounds, time_budget_s=remaining, **lam)
    out.record(r2, extra, {"kind": kind, "multipliers": bool(lam)})
    out.ocp, out.transcription = ocp2, b2.transcription
    return out


def solution_start(out: Outcome, built: Built) -> tuple:
    """``(solver, x0, multipliers)`` of a re-solve from the last result's solution in the NLP
    of ``built``: its re-solve solver (:func:`ffplan.planner.ocp.solve.ipopt_options`,
    ``resolve``) from the solution's ``x`` and multipliers (``lam_x``, and ``lam_g`` of the
    constraint groups both NLPs have,
    :meth:`~ffplan.planner.ocp.transcription.Transcription.carried_multipliers`; new rows from
    0).  Raises :class:`~ffplan.planner.errors.SolverFailedError` when the NLPs' variables are
    laid out differently (structures of one problem share them)."""
    r, tr = out.result, built.transcription
    old = out.transcription
    if tr.nx != old.nx or any(not np.array_equal(ii, old.idx.get(k)) for k, ii in tr.idx.items()):
        raise SolverFailedError("a re-solve's NLP lays out its variables unlike the solution's",
                                field="structure", value=str(built.structure),
                                allowed="structures of one problem (the same variables)")
    lam = {"lam_x0": r.lam_x, "lam_g0": tr.carried_multipliers(old, r.lam_g)}
    return built.resolve_solver, r.x, lam


def sigma_start(out: Outcome, margin: float) -> tuple[np.ndarray, str]:
    """The start of the margin re-solve and its name: the last attempt's own start point (a
    seed, or a library solution) when it keeps the margin along its joint path
    (:func:`path_sigmas`, ``"attempt start"``), else the solution (``"solution"``).  A solution
    below the margin has often crossed a singular set (the spatial arm's elbow straight) between
    two knots; from there the margin rows of the two knots pull against each other and Ipopt
    crawls in tiny steps, while the seed keeps the margin all along (docs/benchmarks.md).  With the
    arm-body rows the start must also keep the body margin: a seed may pass through the body,
    which the rows kept the solution out of."""
    if out.start is not None:
        sol = out.transcription.unpack(out.start)
        if path_sigmas(out.ocp, sol).min() >= margin - SIGMA_SLACK and body_clear(out.ocp, sol):
            return out.start, "attempt start"
    return out.result.x, "solution"


def keeps_body_margin(ocp: OCP, sol: dict, margin: float) -> bool:
    """Whether an NLP point's joint path (:func:`path_joints`) keeps ``margin`` [m] from the
    spacecraft body (less :data:`BODY_SLACK_M`)."""
    return bool(body_clearances(ocp.robot, path_joints(ocp, sol)).min() >= margin - BODY_SLACK_M)


def body_clear(ocp: OCP, sol: dict) -> bool:
    """Whether an NLP point's joint path keeps the arm-body margin (:func:`keeps_body_margin`),
    when the OCP has the arm-body rows (else True)."""
    return not ocp.structure.body or keeps_body_margin(ocp, sol, ocp.problem.limits.body_clearance_m)


def add_sigma_margin(req: Request, out: Outcome, builds: BuildCache, extra: dict,
                     piw: PIWCache | None = None) -> Outcome:
    """Re-solve with the margin constraint when the converged solution, solved without it,
    violates it anywhere along its plan (:func:`plan_sigmas`; in place; keeps the torque
    and body constraints the solution had; ``piw``: the PIW cache of the OCP's PIW band,
    default the process's).  ``extra["sigma_resolve"]`` records the least ``sigma_min`` along
    the path and at the knots before it [m/rad].  A solution of the structure with the margin
    rows is not re-solved (the same rows again); the dense check gates it."""
    margin = req.problem.solver.sigma_margin
    r = out.result
    if not (r.converged and margin > 0) or out.ocp.structure.sigma:
        return out
    sig = out.result_sigmas()
    if not needs_margin(sig, margin):
        return out
    s = out.ocp.structure
    x0, start = sigma_start(out, margin)
    extra["sigma_resolve"] = {"min_sigma_before": float(sig.min()), "start": start,      # knots: every
                              "min_sigma_knots_before": float(sig[::SAMPLES_PER_INTERVAL].min())}   # P-th sample
    out = resolve_with(req, out, builds, extra, extra["sigma_resolve"], "sigma", "the singularity margin",
                       piw, x0=x0, sigma=True, torque=s.torque, body=s.body)
    out.sigma_resolved = out.ocp.structure.sigma
    return out


def raised_eps(eps: float, sig_min: float, margin: float) -> float | None:
    """The margin rows' ``eps`` [m/rad] for a re-solve whose path ``sigma_min`` (``sig_min``)
    sagged below what the dense check accepts, ``(1 - DENSE_SIGMA_REL_TOL) x margin``, between
    the rows' points: raised by the shortfall, at most :data:`MAX_EPS_FACTOR` x ``margin``
    (None: no sag, a crossing (:data:`CROSSING_FRACTION`), or eps already at the cap)."""
    floor = (1.0 - DENSE_SIGMA_REL_TOL) * margin
    if sig_min >= floor or sig_min < CROSSING_FRACTION * margin or eps >= MAX_EPS_FACTOR * margin:
        return None
    return min(eps + (floor - sig_min) + SIGMA_SLACK, MAX_EPS_FACTOR * margin)


def raise_sigma_margin(req: Request, out: Outcome, builds: BuildCache, extra: dict) -> Outcome:
    """Re-solve a converged solution of the margin rows whose ``sigma_min`` sags between the
    rows' points below what the dense check accepts (:meth:`Outcome.result_sigmas`) with the
    rows' ``eps`` raised by :func:`raised_eps` (the NLP parameter: the same NLP, nothing
    built), from the solution, at most :data:`MAX_SIGMA_RAISES` times (in place;
    ``extra["sigma_raised"]`` records the least ``sigma_min`` before each round and the eps
    used [m/rad]).  A round that does not converge leaves the solution before it."""
    margin = req.problem.solver.sigma_margin
    for _ in range(MAX_SIGMA_RAISES):
        r, ocp = out.result, out.ocp
        if not (r.converged and margin > 0 and ocp.structure.sigma):
            return out
        i = ocp.layout["eps"].start
        sig_min = float(out.result_sigmas().min())
        eps = raised_eps(float(ocp.p[i]), sig_min, margin)
        if eps is None:
            return out
        rec = extra.setdefault("sigma_raised", {"min_sigma_before": [], "eps": []})
        rec["min_sigma_before"].append(sig_min)
        rec["eps"].append(eps)
        before = float(ocp.p[i])
        ocp.p[i] = eps
        out = resolve_with(req, out, builds, extra, rec, "sigma-raise", "the singularity margin",
                           ocp=ocp)
        if not out.result.converged:           # the solution before it, for the verify step to judge
            out.result, ocp.p[i] = r, before
            return out
    return out
