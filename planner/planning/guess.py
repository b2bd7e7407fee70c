"""Initial guesses of the NLP: the "seed or warm start" step of the plan pipeline.

The guesses are tried in order (:func:`candidates`) until Ipopt converges:

1. ``"warm"`` — the nearest solved request of the same structure in the solution
   library (primal and dual, :mod:`ffplan.planner.planning.warmstart`), when it is
   within :func:`~ffplan.planner.planning.warmstart.max_distance`;
2. ``"seed"`` — the caller's :class:`~ffplan.planner.planning.seed.Seed`, else
   :func:`~ffplan.planner.planning.seed.make_seed` (OMPL inside the PIW or the straight line);
   the joint-space link-clearance seed
   (:func:`~ffplan.planner.planning.obstacle_seed.obstacle_seed`) replaces it when the OMPL seed
   fails on a problem with obstacles or an arm-body margin, or when it passes the spacecraft's
   body closer than the margin (:func:`needs_clearance_seed`);
3. ``"straight"`` — the straight joint line, a second chance from another guess (unless the
   caller gave the seed, the problem asks for the straight line, or the seed was it); it is
   tried before the seed when the seed could only be the costly reorientation seed
   (:func:`straight_first`).

A joint trajectory becomes an NLP point by :func:`guess_from_trajectory`.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ffplan.planner.analysis.piw import piw_band
from ffplan.planner.analysis.piw_cache import PIWCache
from ffplan.planner.errors import FFPlanError
from ffplan.planner.model.body import body_clearances
from ffplan.planner.model.simulate import hermite
from ffplan.planner.ocp import gauss
from ffplan.planner.ocp.structure import OCP
from ffplan.planner.planning.obstacle_seed import obstacle_seed
from ffplan.planner.planning.request import Request
from ffplan.planner.planning.seed import Seed, make_seed, straight_seed
from ffplan.planner.planning.seed_trajectory import SeedError
from ffplan.planner.planning.warmstart import Entry, SolutionLibrary, max_distance
from ffplan.planner.results.plan import Plan

__all__ = ["Candidate", "StartPoint", "straight_first", "needs_clearance_seed", "candidates", "start_point",
           "guess_from_trajectory", "seed_from_plan"]

log = logging.getLogger(__name__)


@dataclass
class Candidate:
    """One initial guess to try: ``kind`` "warm" (with its library ``entry`` and feature
    ``distance``), "seed" or "straight"."""

    kind: str
    entry: Entry | None = None
    distance: float | None = None


@dataclass
class StartPoint:
    """An NLP start: primal ``x0`` (nx,), multipliers (None: Ipopt's own) and the attempt info."""

    x0: np.ndarray
    lam_x0: np.ndarray | None
    lam_g0: np.ndarray | None
    info: dict


def straight_first(req: Request, piw: PIWCache | None = None) -> bool:
    """Whether the straight line is tried before the OMPL seed: a planar free-floating goal
    outside the start's PIW interval (no obstacles), where the OMPL seed can only fall back to
    the reorientation seed, whose joint-space search costs seconds; the straight line costs an
    IK solve, so it goes first and the reorientation seed stays the second chance."""
    pr = req.problem
    if (req.given_seed is not None or pr.solver.initial_guess != "ompl" or pr.obstacles
            or not (pr.free_floating and req.robot.planar)):
        return False
    return piw_band(pr, cache=piw)[0] is None


def candidates(req: Request, key, feats, library: SolutionLibrary, extra: dict,
               piw: PIWCache | None = None) -> list[Candidate]:
    """The guesses to try for ``req``, in order (module docstring; :func:`straight_first`
    swaps the seed and the straight line).  A library neighbour too far to be used is
    reported in ``extra["library_nearest_distance"]``."""
    out = []
    if req.warm_start and req.problem.solver.warm_start:
        hit = library.nearest(key, feats)
        if hit is not None and hit[1] <= max_distance(req.robot.planar):
            out.append(Candidate("warm", *hit))
        elif hit is not None:
            extra["library_nearest_distance"] = hit[1]
    rest = [Candidate("seed")]
    if req.given_seed is None and req.problem.solver.initial_guess != "straight":
        rest.append(Candidate("straight"))
        if straight_first(req, piw):
            rest.reverse()
    return out + rest


def needs_clearance_seed(problem, s: Seed) -> bool:
    """Whether the joint-space link-clearance seed
    (:func:`~ffplan.planner.planning.obstacle_seed.obstacle_seed`) replaces seed ``s``: the OMPL
    seed fell back to the straight line and there are obstacles or an arm-body margin, or the
    seed's knots come closer to the spacecraft's body than the margin (the workspace seed and
    the straight line do not see the body).  On a fallback whose straight line keeps clear of
    the body it is a choice, not a need: on seeded spatial7 goals it turned a TIMEOUT into a
    solve and made another solve slower (docs/benchmarks.md, "Duration-range goals with the body
    kept")."""
    m = problem.limits.body_clearance_m
    if s.status == "fallback" and (problem.obstacles or m is not None):
        return True
    return m is not None and bool(body_clearances(problem.robot_model(), s.q).min() < m)


def _seed_for(kind: str, req: Request, previous: Seed | None, piw: PIWCache | None) -> Seed | None:
    """The seed of a "seed" / "straight" candidate (None: the straight line was the seed)."""
    if kind == "seed":
        if req.given_seed is not None:
            return req.given_seed
        s = make_seed(req.problem, piw_cache=piw)
        if needs_clearance_seed(req.problem, s) and req.remaining() > 0:
            try:
                return obstacle_seed(req.problem, deadline=req.deadline)
            except SeedError as exc:
                log.warning("no link-clearance seed (%s); using the %s seed", exc, s.planner_name)
        return s
    if previous is not None and previous.planner_name == "straight":
        return None
    return straight_seed(req.problem, piw_cache=piw)


def start_point(c: Candidate, req: Request, ocp: OCP, tr: gauss.Transcription, extra: dict,
                seeds: list, piw: PIWCache | None = None) -> StartPoint | None:
    """The NLP start of candidate ``c``, or None when it has none (a seed that failed, logged in
    ``extra["seed_errors"]``, or a straight line already tried).  ``seeds``: the seeds made so
    far in this request (appended to; each is reported in ``extra["seeds"]``); ``piw``: the PIW
    cache the seeds use (default the process's)."""
    if c.kind == "warm":
        e = c.entry
        return StartPoint(e.x, e.lam_x, e.lam_g, {"kind": "warm", "distance": c.distance})
    try:
        s = _seed_for(c.kind, req, seeds[-1] if seeds else None, piw)
    except FFPlanError as exc:
        log.warning("no %s seed: %s", c.kind, exc)
        extra.setdefault("seed_errors", []).append(str(exc))
        return None
    if s is None:
        return None
    seeds.append(s)
    extra.setdefault("seeds", []).append(
        {"planner": s.planner_name, "status": s.status, "rng_seed": s.rng_seed,
         "message": s.message, "time_s": s.plan_time_s})
    extra["seed"] = extra["seeds"][-1]
    x0 = tr.pack(guess_from_trajectory(ocp, tr, s.t, s.q, s.qd))
    return StartPoint(x0, None, None, {"kind": c.kind})


def _node_guess(s, tr, qq, qqd, u, h) -> np.ndarray:
    """Joint states at the Gauss nodes of each interval (double integrator). Shape (N, ...)."""
    fr = gauss.node_fractions(s)
    qn = []
    for k in range(s.N):
        cols = [np.concatenate([qq[k] + qqd[k] * f * h + 0.5 * u[k] * (f * h) ** 2,
                                qqd[k] + u[k] * f * h]) for f in fr]
        qn.append(np.concatenate(cols))
    return np.array(qn)


def _twist_guess(s, tr, qq, qqd, u, h) -> tuple[np.ndarray, np.ndarray]:
    """Node base twists and jet-wrench slacks from the transcription's own node values (all
    intervals in one mapped call). Shapes (N, ...)."""
    N = s.N
    V, W = _mapped(tr, "node_values", N)(_interval_inputs(qq, qqd, u, h))
    V, W = np.asarray(V), np.abs(np.asarray(W))
    ang = slice(2, 3) if s.planar else slice(3, 6)
    if s.base_rate != "algebraic":
        V = V[ang]
    # column blocks per interval -> rows of the per-interval (rows, cols).T.ravel()
    vb = V.reshape(V.shape[0], N, -1).transpose(1, 2, 0).reshape(N, -1)
    sl = W.reshape(W.shape[0], N, -1).transpose(1, 2, 0).reshape(N, -1)
    return vb, sl


def _mapped(tr: gauss.Transcription, name: str, N: int):
    """``tr``'s per-interval helper ``name`` over all ``N`` intervals in one call (cached on
    ``tr``): ``step_att`` accumulates the attitude (``mapaccum``), ``node_values`` is mapped.
    Its per-interval inputs ``(q, qd, u, h)`` come as one matrix, :func:`_interval_inputs`
    (each numpy argument of a CasADi call costs a conversion); ``step_att``'s start
    attitude follows."""
    cache = tr.mapped
    key = (name, N, "stacked")
    F = cache.get(key)
    if F is None:
        f = getattr(tr, name)
        M = f.mapaccum(f"{name}_all", N, [4], [0]) if name == "step_att" else f.map(N)
        sizes = [f.size1_in(i) for i in range(4)]
        Z = ca.MX.sym("z", sum(sizes), N)
        rest = [ca.MX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(4, f.n_in())]
        parts = ca.vertsplit(Z, np.concatenate([[0], np.cumsum(sizes)]).astype(int).tolist())
        F = cache[key] = ca.Function(f"{name}_stacked", [Z, *rest], M.call(parts + rest))
    return F


def _interval_inputs(qq, qqd, u, h: float) -> np.ndarray:
    """The stacked per-interval inputs of :func:`_mapped`: ``[q; qd; u; h]`` at the start of
    each interval. Shape (3n+1, N)."""
    N = len(u)
    return np.vstack([qq[:-1].T, qqd[:-1].T, u.T, np.full((1, N), h)])


def guess_from_trajectory(ocp: OCP, tr: gauss.Transcription, t, q, qd, T: float | None = None) -> dict:
    """NLP initial point from a joint trajectory at (any) knots.

    The trajectory ``t`` [s] shape (K,), ``q`` [rad], ``qd`` [rad/s] shape (K, n) is
    resampled to the OCP's N+1 knots over ``T`` [s] (default the duration; cubic Hermite),
    the controls are ``u_k = (qd_{k+1} - qd_k) / h``; the attitude, the node base twists and
    the fuel slacks follow from the transcription's own discretisation, so the guess is
    consistent except where the trajectory's joints are not an exact double integrator.
    Returns the variables by name (``tr.pack`` makes the NLP vector).
    """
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
        att0 = np.atleast_1d(np.asarray(ocp.att0, dtype=float))
        A = _mapped(tr, "step_att", N)(_interval_inputs(qq, qqd, u, h), att0)
        guess["att"] = np.vstack([att0, np.asarray(A).T])
    if s.free_floating and s.node_vars:
        guess["qn"] = _node_guess(s, tr, qq, qqd, u, h)
    explicit_twists = s.free_floating and s.base_rate in ("algebraic", "explicit")
    if s.fuel or explicit_twists:
        vb, sl = _twist_guess(s, tr, qq, qqd, u, h)
        if s.fuel:
            guess["s"] = sl
        if explicit_twists:
            guess["vb"] = vb
    return guess


def seed_from_plan(p: Plan, name: str) -> Seed:
    """A solved plan's knots as a :class:`Seed` (the initial guess of another request)."""
    return Seed(t=np.asarray(p.t), q=np.asarray(p.q), qd=np.asarray(p.qd), base=np.asarray(p.base),
                ee=np.asarray(p.ee), rng_seed=None, planner_name=name, path_length=0.0, status="ok",
                message=f"initial guess from the {name}")
