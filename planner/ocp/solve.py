"""Ipopt on a transcribed OCP: solver construction (cached), wall-time budget, status mapping.

Options (chosen on these NLPs):

* ``ipopt.mumps_scaling = 0``: with MUMPS' default scaling the inertia
  correction fails in most factorisations of these NLPs, and the solve is
  many times slower.
* ``ipopt.min_refinement_steps = 0``: no iterative refinement of a search direction whose
  residual is already small (Ipopt still refines one that is not, ``residual_ratio_max``):
  one backsolve and one KKT product less an iteration, the same iterates to round-off.
* ``ipopt.expect_infeasible_problem = yes`` (the cold solver): the filter line search calls
  the feasibility restoration sooner and leaves it after a larger cut of the violation (while
  the violation is above ``expect_infeasible_problem_ctol``).  From a seed far from the goal
  (the free-floating base turns the arm away from it) the line search otherwise takes many
  tiny steps while the multipliers grow before restoration helps (docs/benchmarks.md, the
  duration-range section: the generated goals it was measured on, and its cost on near
  goals).  The warm solver starts near a solution and keeps Ipopt's default.
* ``ipopt.accept_after_max_steps = 1`` (the cold solver): a trial point is accepted after one
  backtracking step even when the filter would reject it.  From a seed the first iterations
  otherwise backtrack 5-11 times to steps of 1e-3 and fall into the restoration phase; the
  filter's safeguard costs more than it saves here (docs/benchmarks.md, "Accepting the second
  trial point": the generated goals it was measured on).  Every other solve keeps the filter:
  the warm and re-solve solvers start near a solution, and a re-solve from a point that is not
  one runs on a cold solver without the option (``filter_only``; with it a straight-line start's
  margin re-solve wandered for 1876 iterations).  On a few goals the safeguard is what finds the
  plan: a plan that fails with budget left is planned once more from its seed on that solver
  (:mod:`ffplan.planner.planning.pipeline`).
* exact Hessian (L-BFGS needs about twice the iterations); ``print_time 0``,
  ``ipopt.print_level 0``, ``ipopt.sb yes`` (silent).
* Three solvers per structure, built together: a *cold* one (Ipopt's own
  initial multipliers: bound multipliers 1, constraint multipliers by least
  squares) for a seed, and a *warm* one (``ipopt.warm_start_init_point =
  yes``, tiny bound pushes) that starts from the multipliers of the nearest
  solved plan (:mod:`ffplan.planner.planning.warmstart`).  Options are fixed when CasADi
  builds a solver, and one solver cannot do both well: warm-start options
  with zero multipliers need about twice the iterations of Ipopt's own
  initialisation from a seed.
* A third, *re-solve* solver (``resolve``) starts from a solution of the plan's own request
  with its multipliers (``warm_start_init_point``) but the cold solver's barrier ``mu_init``
  1e-3 and pushes of :data:`RESOLVE_PUSH`: a re-solve adds rows or lowers bounds the solution
  violates, which the warm solver's small barrier handles badly and Ipopt's own initialisation
  forgets (docs/benchmarks.md, "Re-solves from the solution").
* A fourth, the *filter-only* cold solver (``filter_only``: the cold options without
  ``accept_after_max_steps``), is built on first use
  (:meth:`ffplan.planner.planning.builds.Built.filter_solver`).
* fatrop (in the casadi wheel, ``casadi.has_nlpsol('fatrop')``, cheaper
  iterations of its own than Ipopt's) can be built here (structure detection
  "auto" with the transcription's equality mask; its integer status is mapped
  through ``stats()["success"]``), but its structure detection rejects the
  current transcription (the knot variables are not ordered stage by stage)
  and it does not take the assembled ``grad_f`` / ``jac_g`` / ``hess_lag``, so
  the problem validation refuses ``solver.nlpsol = "fatrop"`` with that reason
  (``UNSUPPORTED_NLPSOLS``).  Here the function evaluations, not the solver,
  dominate, so fatrop was no faster when it ran.

Wall-time budget.  CasADi fixes Ipopt's options when a solver is built, but
the budget is per request, so the deadline is enforced by an iteration
callback that asks Ipopt to stop (``User_Requested_Stop``) once the request's
deadline has passed; ``ipopt.max_wall_time`` is additionally set to a
generous ceiling (:data:`WALL_TIME_CEILING_S`).  Either way the outcome is
``TIMEOUT``.  Ipopt cannot be interrupted inside an iteration: a budget is
honoured to within one iteration (the service kills workers for a hard
deadline).

Every Ipopt ``return_status`` is mapped explicitly (:data:`STATUS_MAP`).
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ffplan.planner.errors import (
    FFPlanError,
    InfeasibleError,
    PlanTimeoutError,
    ResourceLimitError,
    SolverFailedError,
)

__all__ = ["Solver", "SolveResult", "DeadlineCallback", "build", "run", "ipopt_options",
           "map_status", "error_for", "STATUS_MAP", "CONVERGED", "WALL_TIME_CEILING_S", "RESOLVE_PUSH",
           "COLD_MU_INIT"]

log = logging.getLogger(__name__)

WALL_TIME_CEILING_S = 600.0
RESOLVE_PUSH = 1e-3      # the re-solve solver's warm-start bound and multiplier pushes (the warm
                         # solver's: 1e-9)
COLD_MU_INIT = 1e-3      # the cold and the re-solve solvers' initial barrier parameter (Ipopt's own: 0.1)
ACCEPT_AFTER_MAX_STEPS = 1  # backtracking steps after which Ipopt takes the trial point (its own: -1, never)
CONVERGED = "converged"

# Ipopt return_status -> outcome: "converged" or an error code (docs/plan-format.md).
STATUS_MAP: dict[str, str] = {
    "Solve_Succeeded": CONVERGED,
    "Solved_To_Acceptable_Level": CONVERGED,      # Ipopt's acceptable tolerances; the replay decides
    "Feasible_Point_Found": "SOLVER_FAILED",       # square-problem mode only: not an optimum
    "Infeasible_Problem_Detected": "INFEASIBLE",
    "Not_Enough_Degrees_Of_Freedom": "INFEASIBLE",  # more equality constraints than variables
    "Restoration_Failed": "SOLVER_FAILED",
    "Search_Direction_Becomes_Too_Small": "SOLVER_FAILED",
    "Diverging_Iterates": "SOLVER_FAILED",
    "User_Requested_Stop": "TIMEOUT",              # our deadline callback (see module docstring)
    "Maximum_Iterations_Exceeded": "SOLVER_FAILED",
    "Maximum_CpuTime_Exceeded": "TIMEOUT",
    "Maximum_WallTime_Exceeded": "TIMEOUT",
    "Error_In_Step_Computation": "SOLVER_FAILED",
    "Invalid_Problem_Definition": "SOLVER_FAILED",
    "Invalid_Option": "SOLVER_FAILED",
    "Invalid_Number_Detected": "SOLVER_FAILED",
    "Unrecoverable_Exception": "SOLVER_FAILED",
    "NonIpopt_Exception_Thrown": "SOLVER_FAILED",
    "Insufficient_Memory": "RESOURCE_LIMIT",     # Ipopt caught a failed allocation (a worker's cap)
    "Internal_Error": "SOLVER_FAILED",
    "Unknown": "SOLVER_FAILED",
}
ERROR_TYPES = {"INFEASIBLE": InfeasibleError, "SOLVER_FAILED": SolverFailedError,
               "TIMEOUT": PlanTimeoutError, "RESOURCE_LIMIT": ResourceLimitError}
MESSAGES = {
    "Infeasible_Problem_Detected": "Ipopt converged to a point of local infeasibility: the "
                                   "constraints (goal, limits, margins, obstacles) cannot all hold "
                                   "from this initial guess",
    "Not_Enough_Degrees_Of_Freedom": "the OCP has more equality constraints than free variables",
    "Maximum_Iterations_Exceeded": "Ipopt reached its iteration limit (solver.max_iter)",
    "User_Requested_Stop": "the wall-time budget ran out",
    "Maximum_WallTime_Exceeded": "the wall-time budget ran out",
    "Maximum_CpuTime_Exceeded": "the CPU-time budget ran out",
    "Insufficient_Memory": "Ipopt ran out of memory (in the service: the worker's memory cap)",
    "Restoration_Failed": "Ipopt's feasibility restoration failed (a hard, possibly infeasible "
                          "problem from this initial guess)",
}


def map_status(return_status: str, deadline_hit: bool = False) -> str:  # noqa: D401
    """``"converged"`` or an error code for an Ipopt ``return_status``.

    ``User_Requested_Stop`` is ``TIMEOUT`` only when our deadline callback
    stopped Ipopt (``deadline_hit``), else ``SOLVER_FAILED``; an unknown
    status string is ``SOLVER_FAILED``.
    """
    if return_status == "User_Requested_Stop" and not deadline_hit:
        return "SOLVER_FAILED"
    return STATUS_MAP.get(return_status.split(" (")[0], "SOLVER_FAILED")


def error_for(code: str, return_status: str, detail: str = "") -> FFPlanError:
    """The typed error of a failed solve."""
    msg = MESSAGES.get(return_status, f"Ipopt stopped with {return_status}")
    if detail:
        msg = f"{msg} ({detail})"
    return ERROR_TYPES.get(code, SolverFailedError)(msg, field="ipopt_status", value=return_status)


class DeadlineCallback(ca.Callback):
    """Ipopt iteration callback: returns 1 (stop) once ``time.perf_counter() > deadline``."""

    def __init__(self, nx: int, ng: int, np_: int):
        ca.Callback.__init__(self)
        self.nx, self.ng, self.np_ = nx, ng, np_
        self.deadline = math.inf
        self.hit = False
        self.iterations = 0
        self.construct("deadline", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity.dense(self.np_)

    def eval(self, arg):
        self.iterations += 1
        if time.perf_counter() > self.deadline:
            self.hit = True
            return [1]
        return [0]


@dataclass
class Solver:
    """A built NLP solver for one structure (reusable for every request of that shape)."""

    nlpsol: ca.Function
    callback: DeadlineCallback
    nx: int
    ng: int
    np: int
    plugin: str
    build_time_s: float
    options: dict = field(default_factory=dict)
    solves: int = 0


@dataclass
class SolveResult:
    """Outcome of :func:`run`.

    ``status`` is ``"converged"`` or an error code (INFEASIBLE, SOLVER_FAILED,
    TIMEOUT); ``error`` the typed error when not converged.
    """

    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    f: float
    g: np.ndarray
    return_status: str
    status: str
    iterations: int
    solve_time_s: float
    error: FFPlanError | None = None
    stats: dict = field(default_factory=dict)
    cpu_s: float = math.nan          # process CPU time of the solve [s] (wall time grows with load)

    @property
    def converged(self) -> bool:
        return self.status == CONVERGED


def ipopt_options(tol: float = 1e-8, max_iter: int = 500, warm: bool = False,
                  resolve: bool = False, filter_only: bool = False) -> dict:
    """The Ipopt options ffplan uses (see the module docstring); ``warm``: warm-start options;
    ``resolve``: the re-solve's warm start (implies ``warm``), the cold solver's barrier
    :data:`COLD_MU_INIT` and pushes :data:`RESOLVE_PUSH`; ``filter_only``: a cold solver whose
    line search accepts only what its filter accepts (Ipopt's own ``accept_after_max_steps``)."""
    o = {
        "print_time": 0,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.mumps_scaling": 0,
        "ipopt.min_refinement_steps": 0,
        "ipopt.tol": tol,
        "ipopt.acceptable_tol": max(tol * 100, 1e-6),
        "ipopt.acceptable_iter": 10,
        "ipopt.max_iter": max_iter,
        "ipopt.max_wall_time": WALL_TIME_CEILING_S,
        "ipopt.mu_init": COLD_MU_INIT,
        "ipopt.bound_relax_factor": 1e-10,
    }
    if not (warm or resolve):
        o["ipopt.expect_infeasible_problem"] = "yes"      # restoration sooner from a far seed
        if not filter_only:
            o["ipopt.accept_after_max_steps"] = ACCEPT_AFTER_MAX_STEPS
        return o
    o.update({
        "ipopt.warm_start_init_point": "yes",
        "ipopt.warm_start_bound_push": 1e-9,
        "ipopt.warm_start_bound_frac": 1e-9,
        "ipopt.warm_start_slack_bound_frac": 1e-9,
        "ipopt.warm_start_slack_bound_push": 1e-9,
        "ipopt.warm_start_mult_bound_push": 1e-9,
        "ipopt.mu_init": 1e-6,       # the start is (nearly) optimal: a small barrier
    })
    if resolve:                      # a solution of other rows or bounds: the cold solver's barrier
        o.update({k: RESOLVE_PUSH for k in o if k.startswith("ipopt.warm_start_") and k != "ipopt.warm_start_init_point"})
        o["ipopt.mu_init"] = COLD_MU_INIT
    return o


def build(x, p, f, g, *, plugin: str = "ipopt", tol: float = 1e-8, max_iter: int = 500,
          warm: bool = False, resolve: bool = False, filter_only: bool = False,
          equality: list | None = None, extra_options: dict | None = None) -> Solver:
    """Construct an ``nlpsol`` for an NLP (SX expressions in ``x``, ``p``); ``warm``,
    ``resolve``, ``filter_only``: :func:`ipopt_options`'."""
    t0 = time.perf_counter()
    nx, ng, np_ = int(x.numel()), int(g.numel()), int(p.numel())
    cb = DeadlineCallback(nx, ng, np_)
    if plugin == "ipopt":
        opts = ipopt_options(tol, max_iter, warm, resolve, filter_only)
    elif plugin == "fatrop":
        opts = {"print_time": 0, "fatrop.print_level": 0, "structure_detection": "auto",
                "fatrop.tol": tol, "fatrop.max_iter": max_iter,
                "equality": list(equality) if equality is not None else [True] * ng}
    else:
        raise SolverFailedError(f"unknown NLP solver plugin {plugin!r}", field="solver.nlpsol",
                                value=plugin, allowed="ipopt | fatrop")
    opts["iteration_callback"] = cb
    if extra_options:
        opts.update(extra_options)
    S = ca.nlpsol("ocp", plugin, {"x": x, "p": p, "f": f, "g": g}, opts)
    bt = time.perf_counter() - t0
    log.debug("built %s solver: nx %d, ng %d in %.3f s", plugin, nx, ng, bt)
    return Solver(nlpsol=S, callback=cb, nx=nx, ng=ng, np=np_, plugin=plugin, build_time_s=bt,
                  options=opts)


def _call(solver: Solver, args: dict):
    """``(result or None, stats, return_status, detail)`` of one nlpsol call."""
    try:
        r = solver.nlpsol(**args)
    except RuntimeError as exc:          # e.g. a NaN in a function evaluation
        detail = str(exc).splitlines()[0][:200] if str(exc) else ""
        return None, {}, "NonIpopt_Exception_Thrown", detail
    stats = solver.nlpsol.stats()
    rs = str(stats.get("return_status", "Unknown"))
    if solver.plugin != "ipopt":          # fatrop reports an integer code: map through success
        rs = "Solve_Succeeded" if stats.get("success") else f"Unknown ({solver.plugin} {rs})"
    return r, stats, rs, ""


def _arrays(solver: Solver, x0, r) -> tuple:
    """``(x, lam_x, lam_g, f, g)`` of a result (the start and NaNs when the call failed)."""
    if r is None:
        return (np.asarray(x0, dtype=float), np.zeros(solver.nx), np.zeros(solver.ng), math.nan,
                np.full(solver.ng, math.nan))
    return (np.asarray(r["x"]).ravel(), np.asarray(r["lam_x"]).ravel(),
            np.asarray(r["lam_g"]).ravel(), float(r["f"]), np.asarray(r["g"]).ravel())


def run(solver: Solver, x0, p, lbx, ubx, lbg, ubg, *, lam_x0=None, lam_g0=None,
        time_budget_s: float | None = None) -> SolveResult:
    """Solve once from ``x0`` (and multipliers), honouring a wall-time budget [s]."""
    cb = solver.callback
    cb.hit = False
    cb.iterations = 0
    t0, c0 = time.perf_counter(), time.process_time()
    cb.deadline = t0 + time_budget_s if time_budget_s is not None else math.inf
    args = dict(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg,
                lam_x0=np.zeros(solver.nx) if lam_x0 is None else lam_x0,
                lam_g0=np.zeros(solver.ng) if lam_g0 is None else lam_g0)
    r, stats, rs, detail = _call(solver, args)
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    solver.solves += 1
    status = "TIMEOUT" if cb.hit else map_status(rs, deadline_hit=False)
    if status != CONVERGED and time_budget_s is not None and dt > time_budget_s and status != "TIMEOUT":
        # Ipopt failed *and* the budget is gone: report the more useful of the two
        detail = detail or f"after {dt:.3g} s of a {time_budget_s:.3g} s budget"
    x, lx, lg, fv, gv = _arrays(solver, x0, r)
    iters = int(stats.get("iter_count", cb.iterations))
    err = None
    if status != CONVERGED:
        if status == "TIMEOUT":
            detail = detail or f"{dt:.3g} s elapsed, budget {time_budget_s} s, {iters} iterations"
        err = error_for(status, rs, detail)
    return SolveResult(x=x, lam_x=lx, lam_g=lg, f=fv, g=gv, return_status=rs, status=status,
                       iterations=iters, solve_time_s=dt, error=err, cpu_s=cpu,
                       stats={k: v for k, v in stats.items() if isinstance(v, (int, float, str, bool))})
