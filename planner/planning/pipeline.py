"""The plan pipeline: a problem in, a replayed plan out, as named steps.

1. **load / validate** — :func:`ffplan.planner.planning.request.load_request` (typed errors
   for bad input, nothing is built or solved);
2. **set up** — :func:`set_up`: the PIW analysis the seeds need (session's PIW cache),
   :func:`ffplan.planner.ocp.structure.first_ocp`, then the built NLP of its structure from the
   session's :class:`~ffplan.planner.planning.builds.BuildCache` (a second plan of the same
   shape does not rebuild).  This one-time work is outside the budget: the budget starts
   after it (``extra["setup_time_s"]``), so the first call of a process is an ordinary call;
3. **seed or warm start** and 4. **attempt** — :func:`ffplan.planner.planning.attempt.attempt`
   runs Ipopt from the library's nearest solution, the seed, the straight line in turn, then
   :func:`~ffplan.planner.planning.attempt.add_sigma_margin` re-solves with the singularity
   margin when the solution violates it, and
   :func:`~ffplan.planner.planning.torque_limits.add_torque_limits` with the URDF's torque
   limits when the solution needs them (then the singularity margin again when that re-solve
   ran), and last :func:`~ffplan.planner.planning.attempt.raise_sigma_margin` re-solves with the
   margin rows' eps raised where sigma_min sags between their points (then the torques are
   checked between the knots again); a margin from the spacecraft's body the problem keeps has
   its rows from the start;
5. **plan arrays** — :func:`ffplan.planner.planning.trajectory.trajectory` and
   :func:`ffplan.planner.planning.metrics.plan_metrics`;
6. **verify** — :func:`ffplan.planner.planning.verify.verify` (replay, goal, margin,
   clearance, body clearance);
7. **retry** — a plan that failed (its guesses, a re-solve or its checks) with budget left is
   planned once more from its seed with the cold solver that keeps Ipopt's filter line search
   (:meth:`~ffplan.planner.planning.builds.Built.filter_solver`; the first solves accept the
   second trial point, :data:`ffplan.planner.ocp.solve.ACCEPT_AFTER_MAX_STEPS`); the runs of both
   are in ``extra["attempts"]``; a solved retry names the first failure in
   ``extra["filter_retry"]``, a failed one returns the first failure with the retry's error there;
8. **diagnose** — an INFEASIBLE fixed duration, :func:`ffplan.planner.planning.diagnosis.diagnose`.

A solved plan's NLP point is added to the session's solution library.  :func:`run` takes the
session (:class:`ffplan.planner.planning.session.Planner`) whose caches it uses.
"""
from __future__ import annotations

import numpy as np

from ffplan.planner.analysis.piw import piw_band
from ffplan.planner.errors import FFPlanError
from ffplan.planner.ocp.structure import OCP, first_ocp
from ffplan.planner.planning.attempt import Outcome, add_sigma_margin, attempt, no_start_error, raise_sigma_margin
from ffplan.planner.planning.builds import Built
from ffplan.planner.planning.diagnosis import diagnose, needs_diagnosis
from ffplan.planner.planning.metrics import plan_metrics
from ffplan.planner.planning.request import Request, load_request
from ffplan.planner.planning.torque_limits import add_torque_limits, tighten_torque_rows
from ffplan.planner.planning.trajectory import final_time, trajectory
from ffplan.planner.planning.verify import mark_failed, verify
from ffplan.planner.planning.warmstart import SolutionLibrary, features
from ffplan.planner.results.plan import Plan

__all__ = ["RETRY_WITH_FILTER", "run", "set_up", "needs_piw", "build_info", "failed_plan",
           "solved_plan", "remember"]

RETRY_WITH_FILTER = True     # a failed plan is planned once more with the filter line search (step 7)


def build_info(ocp: OCP, built: Built, fresh: bool, budget_s: float) -> dict:
    """The plan's ``extra``: the NLP's structure and size, its build, the budget [s]."""
    s, tr = ocp.structure, built.transcription
    return {"planner": "ocp", "scheme": s.scheme, "nlpsol": s.nlpsol, "N": s.N, "nodes": s.nodes,
            "substeps": s.substeps, "base_rate": s.base_rate, "nx": tr.nx, "ng": tr.ng,
            "built_now": fresh, "build_time_s": built.total_time_s,
            "derivatives": tr.info.get("derivatives"), "time_budget_s": budget_s, "attempts": [],
            "objective": ocp.problem.to_dict()["objective"]}


def _plan(req: Request, status: str, arrays, metrics: dict, extra: dict) -> Plan:
    problem, robot = req.problem, req.robot
    t, q, qd, base, ee = arrays
    return Plan(problem=problem.name, status=status,
                robot={"urdf": robot.relpath(), "root": robot.root, "ee_frame": robot.ee_frame},
                mode=problem.mode, goal=problem.to_dict()["goal"], joint_names=list(robot.joint_names),
                t=t, q=q, qd=qd, base=base, ee=ee, metrics=metrics, verification={}, extra=extra)


def failed_plan(req: Request, err: FFPlanError, metrics: dict, extra: dict, arrays=None) -> Plan:
    """A failed plan with error ``{code, message}`` (empty arrays when there is no solution)."""
    robot = req.robot
    if arrays is None:
        z = np.zeros((0, robot.n))
        arrays = (np.zeros(0), z, z, np.zeros((0, robot.pose_dim)), np.zeros((0, robot.ee_dim)))
    p = _plan(req, "failed", arrays, metrics, extra)
    p.verification = {"passed": False, "max_ee_dev_m": None, "max_attitude_dev_rad": None,
                      "reasons": [f"not replayed: {err.code}"]}
    p.error = {"code": err.code, "message": str(err)}
    return p


def solved_plan(req: Request, arrays, metrics: dict, extra: dict) -> Plan:
    """A converged plan, before :func:`~ffplan.planner.planning.verify.verify` decides."""
    return _plan(req, "solved", arrays, metrics, extra)


def remember(library: SolutionLibrary, key, feats, out: Outcome) -> None:
    """Add a solved request to the library under the structure without the margin (``key``);
    a solution of the margin structure has other multipliers, so only its primal is kept."""
    r = out.result
    if out.ocp.structure == key:
        library.add(key, feats, r.x, r.lam_x, r.lam_g)
    else:
        library.add(key, feats, r.x, np.zeros(len(r.x)), None)


def _unsolved(req: Request, out: Outcome, metrics: dict, extra: dict, arrays) -> Plan:
    """The failed plan of an NLP that did not converge (diagnosed later, :func:`_diagnosed`)."""
    metrics["plan_time_s"] = req.elapsed()
    return failed_plan(req, out.result.error, metrics, extra, arrays)


def _diagnosed(planner, req: Request, p: Plan) -> Plan:
    """``p``, diagnosed when it failed INFEASIBLE (:func:`ffplan.planner.planning.diagnosis.diagnose`)."""
    if not p.solved and needs_diagnosis(p, req.problem):
        diagnose(planner, p, req)
        p.metrics["plan_time_s"] = req.elapsed()
    return p


def needs_piw(problem) -> bool:
    """Whether the seeds or the OCP of ``problem`` may read the planning PIW (every
    free-floating problem: the OMPL seed's band, the straight seed's check, ``limits.piw``):
    then its analysis is part of the one-time set-up."""
    return bool(problem.free_floating)


def set_up(planner, req: Request) -> tuple[OCP, Built, bool]:
    """The one-time set-up of a request: the PIW analysis its seeds need and the built NLP of
    its structure (both cached in the session); then the request's budget starts
    (:meth:`~ffplan.planner.planning.request.Request.start_budget`)."""
    if needs_piw(req.problem):
        piw_band(req.problem, cache=planner.piw)
    ocp = first_ocp(req.problem, piw_cache=planner.piw)
    built, fresh = planner.builds.get(ocp)
    req.start_budget()
    return ocp, built, fresh


def run(planner, spec, overrides=None, *, time_budget_s=None, warm_start=True, seed=None) -> Plan:
    """Plan a problem with the caches of session ``planner`` (arguments as
    :func:`ffplan.planner.planning.session.plan`)."""
    req = load_request(spec, overrides, time_budget_s=time_budget_s, warm_start=warm_start, seed=seed)
    ocp, built, fresh = set_up(planner, req)
    extra = build_info(ocp, built, fresh, req.budget_s)
    extra["setup_time_s"] = req.setup_s
    key, feats = ocp.structure, features(req.problem)
    out = attempt(req, ocp, built, planner.library, feats, extra, piw=planner.piw)
    if out.result is None:
        metrics = out.solver_metrics()
        metrics["plan_time_s"] = req.elapsed()
        return failed_plan(req, no_start_error(req, extra), metrics, extra)
    p = _solved_or_failed(planner, req, out, key, feats, extra)
    if p.solved or not _filter_retry_due(req, ocp):
        return _diagnosed(planner, req, p)
    extra2 = build_info(ocp, built, False, req.budget_s)
    extra2["attempts"] = list(extra["attempts"])
    extra2["filter_retry"] = {"first_failure": dict(p.error or {})}
    out2 = attempt(req, ocp, built, planner.library, feats, extra2, piw=planner.piw,
                   filter_only=True)
    if out2.result is None:
        return _diagnosed(planner, req, p)
    n_first = len(extra["attempts"])
    out2.iterations += sum(a["iterations"] for a in extra["attempts"])     # the user waited for both
    out2.solve_time_s += sum(a["time_s"] for a in extra["attempts"])
    p2 = _solved_or_failed(planner, req, out2, key, feats, extra2)
    if p2.solved:
        return p2
    return _diagnosed(planner, req, _with_retry(req, p, p2, extra2["attempts"][n_first:]))


def _with_retry(req: Request, p: Plan, p2: Plan, runs: list) -> Plan:
    """The first failure ``p`` with the failed retry's Ipopt ``runs`` and error (``p2``) added:
    the first plan got as far or further (the retry starts from the same seed)."""
    p.extra["attempts"] = p.extra["attempts"] + runs
    p.extra["filter_retry"] = {"failure": dict(p2.error or {})}
    p.metrics["ipopt_iterations"] += sum(a["iterations"] for a in runs)
    p.metrics["solve_time_s"] += sum(a["time_s"] for a in runs)
    p.metrics["plan_time_s"] = req.elapsed()
    return p


def _filter_retry_due(req: Request, ocp: OCP) -> bool:
    """Whether a failed plan is tried once more from its seed with the filter-only solver
    (:meth:`~ffplan.planner.planning.builds.Built.filter_solver`): Ipopt plans with budget left,
    while :data:`RETRY_WITH_FILTER`."""
    return RETRY_WITH_FILTER and ocp.structure.nlpsol == "ipopt" and req.remaining() > 0


def _solved_or_failed(planner, req: Request, out: Outcome, key, feats, extra: dict) -> Plan:
    """The plan of a first solve's outcome (``key``, ``feats``: the first OCP's structure and the
    request's features, the library's):
    the margin and torque re-solves, the plan arrays and metrics, the verification; a solved
    plan's NLP point goes to the library."""
    out = add_sigma_margin(req, out, planner.builds, extra, piw=planner.piw)
    out = add_torque_limits(req, out, planner.builds, extra, piw=planner.piw)
    if "torque_resolve" in extra or "torque_resolve_tightened" in extra:   # may move a knot into the margin
        out = add_sigma_margin(req, out, planner.builds, extra, piw=planner.piw)
        out = tighten_torque_rows(req, out, planner.builds, extra)        # and that a torque past its limit
    out = raise_sigma_margin(req, out, planner.builds, extra)
    if "sigma_raised" in extra:                  # the raised margin may push a torque past its limit
        out = tighten_torque_rows(req, out, planner.builds, extra)
    extra["setup_time_s"] = req.setup_s          # with a first build of the margin structure
    sol = out.transcription.unpack(out.result.x)
    T = final_time(out.ocp, sol)
    arrays = trajectory(out.ocp, sol, T)
    metrics = plan_metrics(req.problem, out, sol, T, arrays)
    if not out.result.converged:
        return _unsolved(req, out, metrics, extra, arrays)
    p = solved_plan(req, arrays, metrics, extra)
    reasons = verify(p, req.problem)
    metrics["plan_time_s"] = req.elapsed()
    if reasons:
        mark_failed(p, reasons)
        return p
    remember(planner.library, key, feats, out)
    return p
