"""The Enhanced Disturbance Map baseline path (paper Sec. V, Figs. 7-8).

``z2(q)`` (:func:`ffplan.planner.model.momentum.edm_matrix`, eq. 8) maps joint motion to the
free-floating base attitude change, ``dTheta = z2 dq``.  For a redundant arm its null space
has ``n - m`` dimensions (m = 1 planar, 3 spatial); motion inside it does not disturb the
attitude at all.  The resolved-rate EDM path integrates, in a path parameter sigma in [0, 1],

    dq/dsigma = V (J V)^+ [ (F - p_E(q0)) + k (p_ref(sigma) - p_E(q)) ],
    p_ref(sigma) = p_E(q0) + sigma (F - p_E(q0)),

where the columns of V span null(z2(q)) (orthonormal, from the SVD of z2; the product
V (J V)^+ does not depend on which basis) and J is the fixed-base end-effector Jacobian (the
jets hold the base, so F is reached with the base at its start pose): the end effector is
driven along the straight line to F by motions that are all in null(z2).  The end point is
polished by Newton steps inside null(z2); it lies on the locus of configurations that reach
F.  The distribution q -> null(z2(q)) is in general not integrable (the nonholonomy of
free-floating attitude), so the "minimum-disturbance surface" of the paper's Fig. 8 is the
surface this family of in-null-space paths sweeps; what matters, and what is checked, is
that the path's tangent lies in null(z2) everywhere, so the free-floating attitude change
``int z2(q) qd dt`` is zero up to discretisation.  When that path leaves the joint or rate
limits, the shortest path in null(z2) (:mod:`ffplan.planner.baselines.edm_shortest`) is used.

**Non-redundant arm** (``n - m < d``, d = 2 planar or 3 spatial end-effector coordinates,
e.g. planar2: n = 2, m = 1, d = 2): null(z2) has fewer dimensions than the end effector has
directions to move, so no path can reach a general F while staying in it; the attitude
change cannot be zero.  The least-disturbance path available is then the resolved-rate path
whose rates minimise ``|z2 qd|^2 + lambda |qd|^2`` subject to ``J qd = xd`` (for a square J
this is just ``J^-1 xd``: the end-effector line fixes the joint path completely).
"""
from __future__ import annotations

import numpy as np

from ffplan.planner.baselines.edm_shortest import shortest_path
from ffplan.planner.baselines.geometric_path import (
    GeometricPath,
    check_limits,
    hermite_path,
    resample_hermite,
)
from ffplan.planner.baselines.straight_path import DAMPING, GOAL_TOL_M, ik
from ffplan.planner.baselines.task import BaselineTask
from ffplan.planner.baselines.time_law import half_sine_rate_ratio
from ffplan.planner.errors import InvalidRequestError, UnreachableGoalError
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.resolved_rate import integrate_rates
from ffplan.planner.model.robot import Robot

__all__ = ["PATH_STEPS", "FEEDBACK_GAIN", "SIGMA_MIN_JV", "NLP_SEGMENTS", "EDM_METHODS",
           "null_basis", "edm_rate", "resolved_rate_path", "edm_path"]

PATH_STEPS = 800              # RK4 steps in the path parameter sigma
FEEDBACK_GAIN = 5.0           # k: pull back to the end-effector line [1/sigma]
SIGMA_MIN_JV = 1e-6           # J V below this is a singularity of the EDM path [m/rad]
NLP_SEGMENTS = {True: 40, False: 16}   # Hermite segments of the shortest path (planar / spatial)
EDM_METHODS = ("auto", "resolved-rate", "shortest")


def null_basis(z2: np.ndarray, tol: float = 1e-12) -> np.ndarray:
    """Orthonormal basis of null(z2) from its SVD. Shape (n, n - rank)."""
    _, s, vt = np.linalg.svd(z2)
    rank = int(np.sum(s > tol * max(1.0, s[0] if s.size else 1.0)))
    return vt[rank:].T


def edm_rate(robot: Robot, q, xdot, redundant: bool):
    """Joint rate along the EDM path for an end-effector rate ``xdot`` (base frame).

    Returns ``(qdot, sigma_min)`` with sigma_min the smallest singular value of
    J V (redundant) or J (least-disturbance law).
    """
    z2 = mo.edm_matrix(robot, q)
    J = mo.fixed_base_jacobian(robot, q)
    if redundant:
        V = null_basis(z2)
        JV = J @ V
        sv = np.linalg.svd(JV, compute_uv=False)
        return V @ np.linalg.lstsq(JV, xdot, rcond=None)[0], float(sv[-1])
    W = z2.T @ z2 + DAMPING * np.eye(robot.n)
    Wi = np.linalg.inv(W)
    sv = np.linalg.svd(J, compute_uv=False)
    return Wi @ J.T @ np.linalg.solve(J @ Wi @ J.T, xdot), float(sv[-1])


def resolved_rate_path(task: BaselineTask, steps: int, gain: float, redundant: bool):
    """RK4 of the EDM resolved-rate law in sigma, the end polished onto F.

    Returns ``(Q, D, info)``: Hermite data on the sigma grid (shapes (steps+1, n)) and the
    smallest singular value met, the goal error before the polish and the polish step.

    Raises:
        UnreachableGoalError: the law meets a singularity of J V (or J).
    """
    robot = task.robot
    p0 = robot.ee_local(task.q0)
    F = task.goal_local
    dx = F - p0
    min_sv = [np.inf]

    def rate(sig, q, _base):
        xdot = dx + gain * (p0 + sig * dx - robot.ee_local(q))
        qd, sv = edm_rate(robot, q, xdot, redundant)
        min_sv[0] = min(min_sv[0], sv)
        if sv < SIGMA_MIN_JV:
            raise UnreachableGoalError(
                "the EDM resolved-rate path meets a singularity of the end-effector Jacobian restricted "
                f"to null(z2) at sigma = {sig:.3f} (smallest singular value {sv:.2g})",
                field="goal.ee_position", value=task.goal.tolist(),
                hint="use method='shortest' or another goal / start configuration")
        return qd

    tr = integrate_rates(robot, rate, task.q0, 1.0, steps, scheme="rk4")
    Q, D = tr.q, tr.qd
    q_end = Q[-1].copy()
    err0 = float(np.linalg.norm(F - robot.ee_local(q_end)))
    for _ in range(20):           # Newton polish inside null(z2)
        e = F - robot.ee_local(q_end)
        if np.linalg.norm(e) < GOAL_TOL_M:
            break
        q_end = q_end + edm_rate(robot, q_end, e, redundant)[0]
    polish = float(np.linalg.norm(q_end - Q[-1]))
    Q[-1] = q_end
    info = {"min_sigma_JV": float(min_sv[0]), "goal_error_before_polish_m": err0, "polish_step_rad": polish}
    return Q, D, info


def _redundancy_info(robot: Robot) -> dict:
    m = 1 if robot.planar else 3
    d = robot.ee_dim
    null_dim = robot.n - m
    redundant = null_dim >= d
    return {"redundant": bool(redundant), "null_dim": int(null_dim), "task_dim": int(d),
            "note": ("redundant arm: every joint rate lies in null(z2), zero attitude disturbance"
                     if redundant else
                     f"non-redundant for this task: null(z2) has {null_dim} dimension(s) but the end "
                     f"effector needs {d}; one DOF short, so a general goal cannot be reached without "
                     "disturbing the attitude; this is the least-disturbance resolved-rate path "
                     "(min |z2 qd|^2 subject to J qd = xdot)")}


def _shortest_seeds(task: BaselineTask, rr, rr_ok: bool, segments: int) -> list:
    """Seeds of the shortest-path NLP: the resolved-rate path (when inside the limits) and
    straight joint lines to IK solutions from q0 (and from ``task.q_final``)."""
    seeds = []
    if rr is not None and rr_ok:
        seeds.append(("resolved-rate", resample_hermite(rr[0], rr[1], segments)))
    q_ik = []
    for q_init in [task.q0] + ([task.q_final] if task.q_final is not None else []):
        try:
            q_ik.append(ik(task.robot, task.goal_local, q_init))
        except UnreachableGoalError:
            pass
    sig = np.linspace(0, 1, segments + 1)[:, None]
    for j, qf in enumerate(q_ik):
        seeds.append((f"line-to-ik{j}", (task.q0 + sig * (qf - task.q0),
                                         np.repeat((qf - task.q0)[None], segments + 1, 0))))
    return seeds


def _shortest(task: BaselineTask, rr, rr_ok: bool, segments: int, info: dict):
    """The shortest path's Hermite data ``(Q, D)``; ``info`` gets its NLP records."""
    best, tried = shortest_path(task, _shortest_seeds(task, rr, rr_ok, segments), segments)
    info["nlp"] = tried
    if best is None:
        raise UnreachableGoalError("no path in the null space of z2 from the start to the goal was found "
                                   f"(seeds: {', '.join(t['seed'] + ': ' + str(t['status']) for t in tried)})",
                                   field="goal.ee_position", value=task.goal.tolist(),
                                   hint="try method='resolved-rate' or another start / goal")
    _, Q, D, seed_name = best
    info.update(method="shortest", seed=seed_name, segments=segments)
    if rr is not None:
        info["resolved_rate_length_rad"] = float(hermite_path("rr", *rr[:2]).length)
    return Q, D


def edm_path(task: BaselineTask, method: str = "auto", steps: int = PATH_STEPS,
             gain: float = FEEDBACK_GAIN, segments: int | None = None) -> GeometricPath:
    """The EDM minimum-disturbance path (module docstring), or the least-disturbance one.

    Args:
        task: robot, q0, goal F.
        method: ``"resolved-rate"`` — the in-null-space resolved-rate path along
            the straight end-effector line to F (RK4 in sigma with ``steps`` steps,
            feedback ``gain``); ``"shortest"`` — the shortest joint path (minimum
            ``int |dq/dsigma|^2 dsigma``, i.e. constant-speed) whose tangent lies in null(z2)
            at every point and that ends on the locus p_E(q) = F within the joint limits:
            a Hermite spline with ``segments`` segments (:mod:`ffplan.planner.baselines.edm_shortest`),
            seeded by the resolved-rate path when that exists and by straight joint lines to
            IK solutions; ``"auto"`` (default) — the resolved-rate path when it exists, stays
            inside the joint limits and within the rate limits at duration T; otherwise the
            shortest one (shortest is not least fuel).  For a non-redundant arm only the
            resolved-rate (least-disturbance) law applies.

    Returns:
        :class:`GeometricPath` with ``info`` holding ``redundant``, ``null_dim``,
        ``method``, ``note`` (why the disturbance cannot be zero when not
        redundant), ``q_final`` and the joint-limit check.

    Raises:
        UnreachableGoalError: no in-null-space path was found.
    """
    robot = task.robot
    segments = segments or NLP_SEGMENTS[robot.planar]
    if method not in EDM_METHODS:
        raise InvalidRequestError("unknown EDM path method", field="edm.method", value=method,
                                  allowed=" | ".join(EDM_METHODS))
    if np.linalg.norm(task.goal_local - robot.ee_local(task.q0)) < 1e-12:
        raise InvalidRequestError("the start already puts the end effector at the goal", field="goal.ee_position",
                                  value=task.goal.tolist(), allowed="a goal away from the start")
    info = _redundancy_info(robot)
    redundant = info["redundant"]
    rr, rr_err, rr_ok = None, None, False
    try:
        rr = resolved_rate_path(task, steps, gain, redundant)
        rr_ok = check_limits(robot, rr[0])["joint_limits_ok"]
    except UnreachableGoalError as exc:
        rr_err = exc
    use_rr = method == "resolved-rate" or not redundant
    if method == "auto" and rr is not None:
        info["resolved_rate_rate_ratio"] = half_sine_rate_ratio(robot, rr[0], rr[1], task.T)
        use_rr = rr_ok and info["resolved_rate_rate_ratio"] <= 1.0
        if not use_rr:
            info["fallback"] = ("resolved-rate path leaves the joint limits" if not rr_ok
                                else "resolved-rate path exceeds the joint rate limits at this duration")
    elif method == "auto":
        info["fallback"] = str(rr_err.message)
    if use_rr:
        if rr is None:
            raise rr_err
        Q, D, rinfo = rr
        info.update(method="resolved-rate", **rinfo)
    else:
        Q, D = _shortest(task, rr, rr_ok, segments, info)
    info.update(q_final=Q[-1].tolist(), **check_limits(robot, Q))
    return hermite_path("edm", Q, D, info)
