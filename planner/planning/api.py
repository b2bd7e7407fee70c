"""``plan()``: a problem in, a replayed plan out (DESIGN §3-4).

Pipeline: :func:`ffplan.planner.problem.problem.load_problem` (typed errors for bad input)
→ :func:`ffplan.planner.ocp.structure.build_ocp` → built solver for the structure (cached in
the process: a second plan of the same shape does not rebuild) → initial
guess (the nearest solved plan of the library, :mod:`ffplan.planner.planning.warmstart`, else
the seed :func:`ffplan.planner.planning.seed.make_seed`: OMPL inside the PIW or the straight
line) → Ipopt (:mod:`ffplan.planner.ocp.solve`) within the wall-time budget → the plan
arrays (base pose from the CM relation, end effector by pinocchio) →
:func:`ffplan.planner.results.replay.replay` → :class:`~ffplan.planner.results.plan.Plan`.

A plan is ``"solved"`` only when Ipopt converged **and** the pinocchio replay
passed (1e-3 m end effector, 1e-3 rad attitude, fuel within 2 %) **and** the
plan meets its goal (end effector within :data:`GOAL_TOL_M`, base attitude
within :data:`ATT_GOAL_TOL_RAD`), its singularity margin at the knots and its
obstacle clearance; otherwise ``"failed"`` with ``plan.error = {code,
message}`` (INFEASIBLE, SOLVER_FAILED, TIMEOUT).

Diagnosis of an INFEASIBLE fixed duration (``solver.diagnose``, default true).
When a fixed-duration plan ends INFEASIBLE (most often the goal needs more time
than the horizon at the rate limits), :func:`_diagnose_infeasible` re-solves the
same request at 3x the duration and, when that is solved, with a free final
time from that solution; the plan stays failed, but ``error["message"]`` says
what would work, ``error["suggested_duration_s"]`` gives a duration and
``extra["diagnosis"]`` what was tried.  It runs within the request's budget
(not at all with less than :data:`DIAG_MIN_BUDGET_S` left).  Measured on
planar3-reach goals of ``random_cases(.., 50, seed=1)`` that fail at 2 s:
0.9-1.4 s extra; re-planning at the suggestion was solved (cases 4, 14, 15).

Singularity margin, lazily.  The margin constraint (``sigma_min(J*) >= eps``
at the knots, :mod:`ffplan.planner.ocp.structure`) is costly (spatial: a 6x6 determinant of J*
J*^T whose Hessian is larger than the dynamics'), and for most requests it is
inactive.  The OCP is therefore solved without it first; only when the
solution's ``sigma_min`` at some knot is below the margin is the structure
with the constraint built (once, cached) and solved from that solution.
"""
from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from ffplan.planner.ocp import solve as solve_mod
from ffplan.planner.errors import FFPlanError, InvalidRequestError, PlanTimeoutError, SolverFailedError
from ffplan.planner.ocp.structure import OCP, OCPStructure, build_ocp, get_blocks
from ffplan.planner.results.plan import Plan
from ffplan.planner.problem.problem import Problem, deep_merge, load_problem
from ffplan.planner.model.robot import attitude_distance
from ffplan.planner.ocp import gauss
from ffplan.planner.planning.warmstart import LIBRARY, features, max_distance

log = logging.getLogger(__name__)

GOAL_TOL_M = 1e-3          # end effector at the goal [m]
ATT_GOAL_TOL_RAD = 1e-3    # base attitude at its goal [rad]
SIGMA_SLACK = 1e-6         # sigma_min may undershoot the margin by this [m/rad]

SCHEMES = {gauss.NAME: gauss}


@dataclass
class Built:
    """A transcribed and built NLP of one structure."""

    structure: OCPStructure
    transcription: gauss.Transcription
    solver: solve_mod.Solver          # cold: Ipopt's own multiplier initialisation (seeds)
    warm_solver: solve_mod.Solver     # warm-start options (library solutions, primal + dual)
    transcribe_time_s: float
    build_time_s: float


_BUILT: dict[OCPStructure, Built] = {}
_BUILD_LOCK = threading.Lock()
BUILD_COUNT = {"n": 0}


def get_built(ocp: OCP) -> tuple[Built, bool]:
    """The cached built NLP of ``ocp.structure`` and whether it was built now."""
    s = ocp.structure
    with _BUILD_LOCK:
        b = _BUILT.get(s)
        if b is not None:
            return b, False
        t0 = time.perf_counter()
        tr = SCHEMES[s.scheme].transcribe(s, get_blocks(ocp.robot))
        t1 = time.perf_counter()
        eq = tr.equality_mask()
        xo = tr.solver_options()
        sv = solve_mod.build(tr.x, tr.p, tr.f, tr.g, plugin=s.nlpsol, tol=s.tol,
                             max_iter=s.max_iter, equality=eq, extra_options=xo)
        sw = solve_mod.build(tr.x, tr.p, tr.f, tr.g, plugin=s.nlpsol, tol=s.tol,
                             max_iter=s.max_iter, warm=True, equality=eq, extra_options=xo)
        b = Built(s, tr, sv, sw, t1 - t0, time.perf_counter() - t1)
        _BUILT[s] = b
        BUILD_COUNT["n"] += 1
        log.info("built NLP %s: nx %d, ng %d, %.2f s", s.robot_key[0], tr.nx, tr.ng,
                 b.transcribe_time_s + b.build_time_s)
        return b, True


def clear_cache() -> None:
    """Forget built solvers (and nothing else)."""
    with _BUILD_LOCK:
        _BUILT.clear()


# ---------------------------------------------------------------------------------------------
# initial guesses
# ---------------------------------------------------------------------------------------------
def guess_from_trajectory(ocp: OCP, tr: gauss.Transcription, t, q, qd, T: float | None = None) -> dict:
    """NLP initial point from a joint trajectory at (any) knots.

    The trajectory is resampled to the OCP's knots (cubic Hermite), the
    controls are ``u_k = (qd_{k+1} - qd_k) / h``; the attitude, the node base
    twists and the fuel slacks follow from the transcription's own
    discretisation, so the guess is consistent except where the seed's
    joints are not an exact double integrator.
    """
    from ffplan.planner.model.simulate import hermite
    s = ocp.structure
    T = float(T if T is not None else ocp.duration)
    N = s.N
    h = T / N
    t = np.asarray(t, dtype=float)
    tk = np.linspace(0, T, N + 1)
    qq, qqd, _ = hermite(t * (T / t[-1]), q, np.asarray(qd, dtype=float) * (t[-1] / T), tk)
    qqd[0] = 0.0
    qqd[-1] = 0.0
    qq[0] = np.asarray(ocp.problem.start.q, dtype=float)
    u = np.diff(qqd, axis=0) / h
    guess = {"q": qq, "qd": qqd, "u": u, "T": [T]}
    if s.att_dim:
        att = [np.atleast_1d(np.asarray(ocp.att0, dtype=float))]
        for k in range(N):
            att.append(np.asarray(tr.step_att(qq[k], qqd[k], u[k], h, att[-1])).ravel())
        guess["att"] = np.array(att)
    if s.free_floating and s.node_vars:
        fr = gauss.node_fractions(s)
        qn = []
        for k in range(N):
            cols = [np.concatenate([qq[k] + qqd[k] * f * h + 0.5 * u[k] * (f * h) ** 2,
                                    qqd[k] + u[k] * f * h]) for f in fr]
            qn.append(np.concatenate(cols))
        guess["qn"] = np.array(qn)
    if s.fuel or (s.free_floating and s.base_rate in ("algebraic", "explicit")):
        vb, sl = [], []
        ang = slice(2, 3) if s.planar else slice(3, 6)
        for k in range(N):
            V, W = tr.node_values(qq[k], qqd[k], u[k], h)
            V = np.asarray(V)
            vb.append((V if s.base_rate == "algebraic" else V[ang]).T.ravel())
            sl.append(np.abs(np.asarray(W)).T.ravel())
        if s.fuel:
            guess["s"] = np.array(sl)
        if s.free_floating and s.base_rate in ("algebraic", "explicit"):
            guess["vb"] = np.array(vb)
    return guess


def _seed_type():
    from ffplan.planner.planning.seed import Seed
    return Seed


def _seed_for(problem: Problem, seed):
    from ffplan.planner.planning import seed as seed_mod
    if isinstance(seed, seed_mod.Seed):
        return seed
    return seed_mod.make_seed(problem)


# ---------------------------------------------------------------------------------------------
# post-processing
# ---------------------------------------------------------------------------------------------
def trajectory(ocp: OCP, sol: dict, T: float):
    """Plan arrays ``(t, q, qd, base, ee)`` from an NLP solution (numeric, pinocchio)."""
    robot, s = ocp.robot, ocp.structure
    N = s.N
    t = np.linspace(0.0, T, N + 1)
    q, qd = sol["q"], sol["qd"]
    base0 = np.asarray(ocp.problem.start.base, dtype=float)
    base = np.repeat(base0[None], N + 1, axis=0)
    if s.free_floating:
        ident = robot.identity_base()
        for k in range(N + 1):
            c_loc = robot.com(ident, q[k])
            if robot.planar:
                th = float(sol["att"][k, 0])
                R = robot.base_rotation([0, 0, th])
                pos = ocp.c0 - R @ c_loc
                base[k] = [pos[0], pos[1], th]
            else:
                quat = sol["att"][k] / np.linalg.norm(sol["att"][k])
                R = robot.base_rotation(np.r_[0, 0, 0, quat])
                base[k, :3] = ocp.c0 - R @ c_loc
                base[k, 3:7] = quat
    ee = np.array([robot.ee_position(base[k], q[k]) for k in range(N + 1)])
    return t, q, qd, base, ee


def _sigma_knots(ocp: OCP, q) -> np.ndarray:
    from ffplan.planner.planning.seed import sigma_check
    ff = ocp.structure.free_floating
    return np.array([sigma_check(ocp.robot, qk, ff) for qk in q])


def _fuel_claim(ocp: OCP, tr: gauss.Transcription, sol: dict, T: float) -> dict:
    """Fuel ``int |w|_1 dt`` by the OCP's own Gauss quadrature of the twin's jet wrench."""
    s = ocp.structure
    N, h = s.N, T / s.N
    _, wq = gauss.gauss_legendre(s.nodes)
    nlin = 2 if s.planar else 3
    lin = ang = 0.0
    for k in range(N):
        _, W = tr.node_values(sol["q"][k], sol["qd"][k], sol["u"][k], h)
        W = np.abs(np.asarray(W))
        lin += h * float(np.dot(wq, W[:nlin].sum(axis=0)))
        ang += h * float(np.dot(wq, W[nlin:].sum(axis=0)))
    return {"fuel": lin + ang, "fuel_linear": lin, "fuel_angular": ang}


def _clearance(ocp: OCP, t, q, qd, base) -> float:
    """Smallest link-point obstacle distance at the knots and interval midpoints [m]."""
    pr = ocp.problem
    if not pr.obstacles:
        return math.inf
    from ffplan.planner.planning.seed import min_clearance
    from ffplan.planner.model.simulate import hermite
    robot = ocp.robot
    best = min(min_clearance(pr, robot, base[k], q[k]) for k in range(len(t)))
    tm = 0.5 * (t[:-1] + t[1:])
    qm, _, _ = hermite(t, q, qd, tm)
    for k in range(len(tm)):
        b = 0.5 * (base[k] + base[k + 1])
        if not robot.planar:
            b[3:7] /= np.linalg.norm(b[3:7])
        best = min(best, min_clearance(pr, robot, b, qm[k]))
    return float(best)


def _goal_dict(problem: Problem) -> dict:
    return problem.to_dict()["goal"]


def _robot_dict(robot) -> dict:
    return {"urdf": robot.relpath(), "root": robot.root, "ee_frame": robot.ee_frame}


def _failed_plan(problem: Problem, robot, err: FFPlanError, metrics: dict, extra: dict,
                 arrays=None) -> Plan:
    if arrays is None:
        z = np.zeros((0, robot.n))
        arrays = (np.zeros(0), z, z, np.zeros((0, robot.pose_dim)), np.zeros((0, robot.ee_dim)))
    t, q, qd, base, ee = arrays
    return Plan(problem=problem.name, status="failed", robot=_robot_dict(robot), mode=problem.mode,
                goal=_goal_dict(problem), joint_names=list(robot.joint_names), t=t, q=q, qd=qd,
                base=base, ee=ee, metrics=metrics,
                verification={"passed": False, "max_ee_dev_m": None, "max_attitude_dev_rad": None,
                              "reasons": [f"not replayed: {err.code}"]},
                error={"code": err.code, "message": str(err)}, extra=extra)


# ---------------------------------------------------------------------------------------------
# diagnosis of an INFEASIBLE fixed-duration plan
# ---------------------------------------------------------------------------------------------
DIAG_FACTOR = 3.0            # the diagnosis re-solves at this multiple of the duration
DIAG_MIN_BUDGET_S = 2.0      # no diagnosis with less budget left than this [s]
DIAG_MIN_STEP_S = 0.5        # no free-final-time step with less budget left than this [s]
DIAG_MARGIN = 1.10           # suggested duration >= this x the minimum time found
DIAG_ROUND_S = 0.1           # the suggestion is rounded up to a multiple of this [s]
DIAG_MIN_DURATION_FRACTION = 0.1   # free-time lower bound, as a fraction of the duration


def _as_seed(p: Plan, name: str):
    """A solved plan as a :class:`ffplan.planner.planning.seed.Seed` (its knots)."""
    from ffplan.planner.planning.seed import Seed
    return Seed(t=np.asarray(p.t), q=np.asarray(p.q), qd=np.asarray(p.qd), base=np.asarray(p.base),
                ee=np.asarray(p.ee), rng_seed=None, planner_name=name, path_length=0.0, status="ok",
                message=f"initial guess from the {name}")


def _diagnose_infeasible(failed: Plan, problem: Problem, spec, overrides, *, seed, warm_start,
                         deadline: float) -> None:
    """Explain an INFEASIBLE fixed-duration plan: which duration would work (in place).

    Re-solves the same request (same spec and overrides, same seed pipeline, with
    ``solver.diagnose = false``) at ``DIAG_FACTOR x T``; when that is solved (and
    replayed), re-solves with a free final time (objective ``"time"``, ``max_duration =
    3T``, ``min_duration = 0.1 T``) from that solution to estimate the minimum duration
    ``T_min`` [s].  The plan stays ``"failed"`` / INFEASIBLE: only ``error["message"]``
    is extended, ``error["suggested_duration_s"]`` set (a duration that was solved, or
    ``ceil(1.1 T_min)`` to 0.1 s when that is above T and below 3T) and
    ``extra["diagnosis"]`` records the durations tried, their statuses and ``T_min``.
    Every re-solve gets the budget left before ``deadline`` (perf_counter [s]); nothing
    is run with less than :data:`DIAG_MIN_BUDGET_S` left.  ``T_min`` is a local optimum
    of Ipopt: an estimate, not a bound.
    """
    t0 = time.perf_counter()
    T = float(problem.horizon.duration)
    T3 = DIAG_FACTOR * T
    diag = {"tried": [], "T_min_s": None, "suggested_duration_s": None}
    failed.extra["diagnosis"] = diag
    remaining = deadline - t0
    if remaining < DIAG_MIN_BUDGET_S:
        diag["skipped"] = f"{remaining:.2f} s of budget left < {DIAG_MIN_BUDGET_S:g} s"
        return
    base_over = deep_merge(overrides or {}, {"solver": {"diagnose": False}})
    try:
        p3 = plan(spec, deep_merge(base_over, {"horizon": {"duration": T3}}), time_budget_s=remaining,
                  warm_start=warm_start, seed=seed)
    except FFPlanError as exc:
        diag["skipped"] = f"the {T3:g} s variant is not a valid request: {exc}"
        return
    diag["tried"].append({"duration_s": T3, "free_time": False, "status": p3.status,
                          "code": (p3.error or {}).get("code"),
                          "plan_time_s": p3.metrics.get("plan_time_s")})
    msg = failed.error["message"]
    if not p3.solved:
        code = (p3.error or {}).get("code")
        if code == "TIMEOUT":
            msg += (f"; diagnosis: the budget ran out while re-solving with duration {T3:g} s "
                    f"({DIAG_FACTOR:g}x {T:g} s)")
        else:
            hint = ("try removing goal.base_attitude or check" if problem.goal.base_attitude is not None
                    else "check")
            msg += (f"; diagnosis: with duration {T3:g} s ({DIAG_FACTOR:g}x {T:g} s) it fails too "
                    f"({code}): the goal may not be reachable within {T3:g} s under the problem's "
                    f"constraints; {hint} the limits (limits.rate, limits.joint) and obstacles")
        failed.error["message"] = msg
        diag["time_s"] = time.perf_counter() - t0
        return
    suggestion = T3
    remaining = deadline - time.perf_counter()
    w = {k: 0.0 for k in problem.objective.weights}
    w.update(_time_weights())
    tlo = DIAG_MIN_DURATION_FRACTION * T
    ft = deep_merge(base_over, {"horizon": {"duration": T3, "free_time": True, "max_duration": T3,
                                            "min_duration": tlo},
                                "objective": {"type": "time", "weights": w}})
    need = DIAG_MIN_STEP_S
    try:
        if build_ocp(load_problem(spec, ft), sigma=False).structure not in _BUILT:
            need += float(failed.extra.get("build_time_s") or 0.0)   # a new NLP to build: as long again
    except FFPlanError as exc:                  # the free-time variant is not a valid problem
        diag["free_time_error"] = str(exc)
        need = math.inf
    if remaining >= need:
        pt = plan(spec, ft, time_budget_s=remaining, warm_start=False,
                  seed=_as_seed(p3, f"{T3:g} s solution"))
        diag["tried"].append({"duration_s": pt.metrics.get("duration_s"), "free_time": True,
                              "bounds_s": [tlo, T3], "status": pt.status,
                              "code": (pt.error or {}).get("code"),
                              "plan_time_s": pt.metrics.get("plan_time_s")})
        if pt.solved:
            tmin = float(pt.metrics["duration_s"])
            diag["T_min_s"] = tmin
            z = math.ceil(DIAG_MARGIN * tmin / DIAG_ROUND_S - 1e-9) * DIAG_ROUND_S
            z = round(z, 6)
            if T < z < T3:
                suggestion = z
    else:
        diag["free_time_skipped"] = f"{remaining:.2f} s of budget left < {need:.2f} s"
    diag["suggested_duration_s"] = suggestion
    tmin = diag["T_min_s"]
    if tmin is None:
        msg += (f"; diagnosis: with duration {T3:g} s ({DIAG_FACTOR:g}x {T:g} s) it is solved; "
                f"try --set horizon.duration={suggestion:g}")
    elif tmin > T:
        msg += (f"; diagnosis: the goal needs about {tmin:.2f} s under the problem's limits (solved with "
                f"duration {DIAG_FACTOR:g}T = {T3:g} s, then a free final time); "
                f"try --set horizon.duration={suggestion:g}")
    else:
        msg += (f"; diagnosis: a free final time reaches the goal in {tmin:.2f} s <= {T:g} s, so the "
                f"failure at {T:g} s comes from the initial guesses; duration {T3:g} s "
                f"({DIAG_FACTOR:g}x) is solved: try --set horizon.duration={suggestion:g}")
    failed.error["message"] = msg
    failed.error["suggested_duration_s"] = suggestion
    diag["time_s"] = time.perf_counter() - t0


def _time_weights() -> dict:
    """The OCP's default weights of the ``"time"`` objective."""
    from ffplan.planner.ocp.structure import DEFAULT_WEIGHTS
    return dict(DEFAULT_WEIGHTS["time"])


# ---------------------------------------------------------------------------------------------
# plan()
# ---------------------------------------------------------------------------------------------
def _budget(problem: Problem, time_budget_s) -> float:
    if time_budget_s is None:
        return float(problem.solver.time_budget_s)
    if isinstance(time_budget_s, bool) or not isinstance(time_budget_s, (int, float)) \
            or not math.isfinite(time_budget_s) or time_budget_s <= 0:
        raise InvalidRequestError("time budget must be a finite number > 0 s", field="time_budget_s",
                                  value=time_budget_s, allowed="> 0 [s]")
    return float(time_budget_s)


def plan(spec, overrides=None, *, time_budget_s=None, warm_start=True, seed=None) -> Plan:
    """Plan a problem: returns a replayed :class:`~ffplan.planner.results.plan.Plan` (module docstring).

    Args:
        spec: a shipped problem name, a path to a TOML file, or an inline problem dict.
        overrides: a partial problem deep-merged over ``spec``.
        time_budget_s: wall-time budget of the whole call [s] (default the problem's
            ``solver.time_budget_s``); when it runs out the plan fails with TIMEOUT.
        warm_start: start from the nearest solved plan of the same structure when the
            library has one (and the problem's ``solver.warm_start`` is true).
        seed: an int overrides the OMPL RNG seed (``solver.seed``); a
            :class:`ffplan.planner.planning.seed.Seed` is used as the initial guess as it is.

    Raises:
        ProblemError, UnknownProblemError, UnreachableGoalError, RobotError,
        InvalidRequestError: invalid input (nothing is solved).
    """
    t_start = time.perf_counter()
    if seed is not None and isinstance(seed, int) and not isinstance(seed, bool):
        overrides = deep_merge(overrides or {}, {"solver": {"seed": int(seed)}})
    problem = load_problem(spec, overrides)
    budget = _budget(problem, time_budget_s)
    deadline = t_start + budget
    robot = problem.robot_model()
    ocp = build_ocp(problem, sigma=False)
    built, fresh = get_built(ocp)
    tr = built.transcription
    lbx, ubx, lbg, ubg = tr.bounds(ocp)
    extra = {"ffplan.planner": "ocp", "scheme": ocp.structure.scheme, "nlpsol": ocp.structure.nlpsol,
             "N": ocp.structure.N, "nodes": ocp.structure.nodes, "substeps": ocp.structure.substeps,
             "base_rate": ocp.structure.base_rate, "nx": tr.nx, "ng": tr.ng,
             "built_now": fresh, "build_time_s": built.transcribe_time_s + built.build_time_s,
             "derivatives": tr.info.get("derivatives"),
             "time_budget_s": budget, "attempts": []}
    feats = features(problem)
    key = ocp.structure

    attempts = []
    if warm_start and problem.solver.warm_start:
        hit = LIBRARY.nearest(key, feats)
        if hit is not None and hit[1] <= max_distance(robot.planar):
            attempts.append(("warm",) + hit)
        elif hit is not None:
            extra["library_nearest_distance"] = hit[1]
    attempts.append(("seed", None, None))
    if not isinstance(seed, _seed_type()) and problem.solver.initial_guess != "straight":
        attempts.append(("straight", None, None))      # a second chance from another guess

    result, guess_kind, seed_obj, total_iters, total_solve = None, None, None, 0, 0.0
    for kind, entry, dist in attempts:
        if time.perf_counter() >= deadline:
            break
        if kind == "warm":
            x0, lam_x0, lam_g0 = entry.x, entry.lam_x, entry.lam_g
            info = {"kind": "warm", "distance": dist}
        else:
            try:
                if kind == "seed":
                    seed_obj = _seed_for(problem, seed)
                else:
                    if seed_obj is not None and seed_obj.planner_name == "straight":
                        continue                         # the seed already was the straight line
                    from ffplan.planner.planning.seed import straight_seed
                    seed_obj = straight_seed(problem)
            except FFPlanError as exc:
                log.warning("no %s seed: %s", kind, exc)
                extra.setdefault("seed_errors", []).append(str(exc))
                continue
            extra.setdefault("seeds", []).append(
                {"ffplan.planner": seed_obj.planner_name, "status": seed_obj.status,
                 "rng_seed": seed_obj.rng_seed, "message": seed_obj.message,
                 "time_s": seed_obj.plan_time_s})
            extra["seed"] = extra["seeds"][-1]
            x0 = tr.pack(guess_from_trajectory(ocp, tr, seed_obj.t, seed_obj.q, seed_obj.qd))
            lam_x0 = lam_g0 = None
            info = {"kind": kind}
        remaining = deadline - time.perf_counter()
        if remaining <= 0:
            break
        sv = built.warm_solver if kind == "warm" else built.solver
        r = solve_mod.run(sv, x0, ocp.p, lbx, ubx, lbg, ubg, lam_x0=lam_x0,
                          lam_g0=lam_g0, time_budget_s=remaining)
        total_iters += r.iterations
        total_solve += r.solve_time_s
        info.update(status=r.return_status, iterations=r.iterations, time_s=r.solve_time_s)
        extra["attempts"].append(info)
        result, guess_kind = r, kind
        if r.converged or r.status == "TIMEOUT":
            break

    metrics = {"solve_time_s": total_solve, "ipopt_iterations": total_iters,
               "ipopt_status": None if result is None else result.return_status,
               "guess": guess_kind}
    if result is None:
        err = (PlanTimeoutError(f"the wall-time budget of {budget:g} s ran out before Ipopt started",
                                field="time_budget_s", value=budget)
               if time.perf_counter() >= deadline else
               SolverFailedError(f"no initial guess: {'; '.join(extra.get('seed_errors', ['?']))}",
                                 field="solver.initial_guess", value=problem.solver.initial_guess))
        metrics["plan_time_s"] = time.perf_counter() - t_start
        return _failed_plan(problem, robot, err, metrics, extra)

    # lazy singularity margin
    sol = tr.unpack(result.x)
    margin = problem.solver.sigma_margin
    if result.converged and margin > 0:
        sig = _sigma_knots(ocp, sol["q"])
        if sig.min() < margin - SIGMA_SLACK:
            ocp2 = build_ocp(problem, sigma=True)
            b2, fresh2 = get_built(ocp2)
            l2 = b2.transcription.bounds(ocp2)
            remaining = deadline - time.perf_counter()
            extra["sigma_resolve"] = {"min_sigma_before": float(sig.min()), "built_now": fresh2}
            if remaining > 0:
                r2 = solve_mod.run(b2.solver, result.x, ocp2.p, *l2, time_budget_s=remaining)
                total_iters += r2.iterations
                total_solve += r2.solve_time_s
                extra["attempts"].append({"kind": "sigma", "status": r2.return_status,
                                          "iterations": r2.iterations, "time_s": r2.solve_time_s})
                result = r2
                ocp, tr = ocp2, b2.transcription
                sol = tr.unpack(result.x)
            else:
                result = solve_mod.SolveResult(
                    result.x, result.lam_x, result.lam_g, result.f, result.g, "Maximum_WallTime_Exceeded",
                    "TIMEOUT", result.iterations, result.solve_time_s,
                    solve_mod.error_for("TIMEOUT", "Maximum_WallTime_Exceeded",
                                        "no time left to add the singularity margin"))
    metrics.update(solve_time_s=total_solve, ipopt_iterations=total_iters,
                   ipopt_status=result.return_status)

    T = float(sol["T"][0]) if ocp.structure.free_time else ocp.duration
    arrays = trajectory(ocp, sol, T)
    t, q, qd, base, ee = arrays
    u = sol["u"]
    goal = np.asarray(problem.goal.ee_position, dtype=float)
    metrics.update(
        ee_error_m=float(np.linalg.norm(ee[-1] - goal)),
        base_attitude_change_rad=float(attitude_distance(robot, base[-1], base[0])),
        effort=float(np.sum(u ** 2) * (T / ocp.structure.N)),
        duration_s=T,
        objective=float(result.f),
        warm_started=guess_kind == "warm",
    )
    if not ocp.structure.free_floating:
        metrics.update(_fuel_claim(ocp, tr, sol, T))
    else:
        metrics["fuel"] = None
    sig = _sigma_knots(ocp, q)
    metrics["min_sigma_jstar"] = float(sig.min())
    metrics["min_sigma_kind"] = "J*" if ocp.structure.free_floating else "fixed-base J"
    if problem.goal.base_attitude is not None:
        gb = base[0].copy()
        if robot.planar:
            gb[2] = float(problem.goal.base_attitude)
        else:
            gb[3:7] = np.asarray(problem.goal.base_attitude, dtype=float)
        metrics["base_attitude_goal_error_rad"] = float(attitude_distance(robot, base[-1], gb))
    if problem.goal.ee_orientation is not None:
        import pinocchio as pin
        pin.framesForwardKinematics(robot.model, robot.data, robot.qfull(base[-1], q[-1]))
        Rg = pin.Quaternion(np.asarray(problem.goal.ee_orientation, dtype=float)).toRotationMatrix()
        Re = robot.data.oMf[robot.ee_id].rotation
        metrics["ee_orientation_error_rad"] = float(np.linalg.norm(pin.log3(Rg.T @ Re)))
    if problem.obstacles:
        metrics["min_obstacle_clearance_m"] = _clearance(ocp, t, q, qd, base)
    if ocp.piw_band is not None:
        metrics["piw_band_m"] = list(ocp.piw_band)

    if not result.converged:
        metrics["plan_time_s"] = time.perf_counter() - t_start
        failed = _failed_plan(problem, robot, result.error, metrics, extra, arrays)
        if (failed.error["code"] == "INFEASIBLE" and problem.solver.diagnose
                and not problem.horizon.free_time):
            _diagnose_infeasible(failed, problem, spec, overrides, seed=seed, warm_start=warm_start,
                                 deadline=deadline)
            metrics["plan_time_s"] = time.perf_counter() - t_start
        return failed

    p = Plan(problem=problem.name, status="solved", robot=_robot_dict(robot), mode=problem.mode,
             goal=_goal_dict(problem), joint_names=list(robot.joint_names), t=t, q=q, qd=qd,
             base=base, ee=ee, metrics=metrics, verification={}, extra=extra)
    from ffplan.planner.results.replay import replay, verification_dict
    t_rep = time.perf_counter()
    rep = replay(p)
    p.verification = verification_dict(rep)
    metrics["replay_time_s"] = time.perf_counter() - t_rep
    reasons = list(rep.reasons)
    if metrics["ee_error_m"] > GOAL_TOL_M:
        reasons.append(f"end effector {metrics['ee_error_m']:.3g} m from the goal > {GOAL_TOL_M:g} m")
    if metrics.get("base_attitude_goal_error_rad", 0.0) > ATT_GOAL_TOL_RAD:
        reasons.append(f"base attitude {metrics['base_attitude_goal_error_rad']:.3g} rad from its "
                       f"goal > {ATT_GOAL_TOL_RAD:g} rad")
    if metrics.get("ee_orientation_error_rad", 0.0) > ATT_GOAL_TOL_RAD:
        reasons.append(f"end-effector orientation {metrics['ee_orientation_error_rad']:.3g} rad from "
                       f"its goal > {ATT_GOAL_TOL_RAD:g} rad")
    if margin > 0 and metrics["min_sigma_jstar"] < margin - SIGMA_SLACK:
        reasons.append(f"sigma_min {metrics['min_sigma_jstar']:.3g} below the margin {margin:g}")
    if metrics.get("min_obstacle_clearance_m", math.inf) < 0:
        reasons.append(f"a link point is {-metrics['min_obstacle_clearance_m']:.3g} m inside an obstacle")
    metrics["plan_time_s"] = time.perf_counter() - t_start
    if reasons:
        p.status = "failed"
        err = SolverFailedError("Ipopt converged but the plan failed its checks: " + "; ".join(reasons),
                                field="verification", value=reasons[0])
        p.error = {"code": err.code, "message": str(err)}
        return p
    if ocp.structure == key:
        LIBRARY.add(key, feats, result.x, result.lam_x, result.lam_g)
    else:
        LIBRARY.add(key, feats, result.x, np.zeros(len(result.x)), None)
    return p
