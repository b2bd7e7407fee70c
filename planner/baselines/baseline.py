"""The classic baselines of the paper's fuel experiment (Sec. V, Figs. 7-8).

Two joint paths from the initial configuration ``q0`` to a configuration that
puts the end effector at the inertial point F, both timed with the paper's
half-sine velocity profile (speed along the path's joint-space arc length
``ds/dt ∝ sin(π t / T)``, zero at both ends; the paper uses T = 2 s):

* :func:`edm_path` — the **Enhanced Disturbance Map** path.  ``z2(q)``
  (:func:`ffplan.planner.model.momentum.edm_matrix`, eq. 8) maps joint motion to the
  free-floating base attitude change, ``δΘ = z2 δq``.  For a redundant arm its
  null space has ``n - m`` dimensions (m = 1 planar, 3 spatial); motion inside
  it does not disturb the attitude at all.  The path integrates, in a path
  parameter σ ∈ [0, 1],

      dq/dσ = V (J V)⁺ [ (F - p_E(q0)) + k (p_ref(σ) - p_E(q)) ],
      p_ref(σ) = p_E(q0) + σ (F - p_E(q0)),

  where the columns of V span null(z2(q)) (orthonormal, from the SVD of z2;
  the product V (J V)⁺ does not depend on which basis) and J is the fixed-base
  end-effector Jacobian (the jets hold the base, so F is reached with the
  base at its start pose): the end effector is driven along the straight
  line to F by motions that are all in null(z2).  The end point is polished
  by Newton steps inside null(z2); it lies on the locus of configurations
  that reach F.  Note: the distribution q ↦ null(z2(q)) is in general not
  integrable (that is the nonholonomy of free-floating attitude), so the
  "minimum-disturbance surface" of the paper's Fig. 8 is the surface this
  family of in-null-space paths sweeps; what matters, and what is checked,
  is that the path's tangent lies in null(z2) everywhere, so the
  free-floating attitude change ∫ z2(q) q̇ dt is zero up to discretisation.

  **Non-redundant arm** (``n - m < d``, d = 2 planar or 3 spatial end-effector
  coordinates, e.g. planar2: n = 2, m = 1, d = 2): null(z2) has fewer
  dimensions than the end effector has directions to move, one DOF short, so
  no path can reach a general F while staying in it; the attitude change
  cannot be zero.  The least-disturbance path available is then the
  resolved-rate path whose rates minimise ``|z2 q̇|² + λ|q̇|²`` subject to
  ``J q̇ = ẋ`` (for a square J this is just ``J⁻¹ ẋ``: the end-effector line
  fixes the joint path completely).

* :func:`straight_path` — the "arbitrary" path: the straight joint-space line
  from ``q0`` to an inverse-kinematics solution for F (base fixed; damped
  least squares started at ``q0``).

:func:`half_sine` turns a geometric path into knots ``(t, q, qd)`` with ``qd``
equal to the path tangent times the path speed at every knot, so the cubic
Hermite interpolant that a :class:`~ffplan.planner.results.plan.Plan` replays is faithful
(use many knots; default :data:`DEFAULT_KNOTS`).  :func:`edm_plan` and
:func:`arbitrary_plan` return free-flying plans (base held at its start pose)
whose metrics carry the fuel of :mod:`ffplan.planner.results.fuel`.

Everything is computed in the base frame at its start pose: with the jets
holding the base, W and that frame differ by a constant rigid transform.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ffplan.planner.model import momentum as mo
from ffplan.planner.errors import InvalidRequestError, ProblemError, UnreachableGoalError
from ffplan.planner.results.plan import Plan
from ffplan.planner.model.robot import Robot

log = logging.getLogger(__name__)

PAPER_T = 2.0                 # the paper's manoeuvre time [s]
DEFAULT_KNOTS = 100           # N intervals (N + 1 knots)
PATH_STEPS = 800              # RK4 steps in the path parameter sigma
FEEDBACK_GAIN = 5.0           # k: pull back to the end-effector line [1/sigma]
GOAL_TOL_M = 1e-9             # Newton polish target [m]
SIGMA_MIN_JV = 1e-6           # J V below this is a singularity of the EDM path [m/rad]
DAMPING = 1e-3                # lambda of the least-disturbance / IK damping
LIMIT_TOL_RAD = 1e-7          # joint-limit tolerance of the checks [rad]
INTERIOR_TAUS = (0.5,)          # null(z2) is imposed at these points of every NLP segment too
NLP_SEGMENTS = {True: 40, False: 16}   # Hermite segments of the shortest path (planar / spatial)


# --------------------------------------------------------------------------- task
@dataclass
class BaselineTask:
    """What the baselines need: robot, start, goal point, duration.

    Attributes:
        robot: the robot.
        q0: initial joint angles [rad]. Shape (n,).
        goal: end-effector goal F in W [m]. Shape (2,) planar or (3,).
        T: manoeuvre time [s].
        base0: base pose held by the jets (W). Shape (3,) or (7,); default identity.
        problem: problem name (for the plan JSON).
        goal_dict: the problem's goal object (plan JSON ``goal``); default ``{"ee_position": goal}``.
        q_final: optional joint angles [rad] at the end of the arbitrary path (else IK from q0).
    """

    robot: Robot
    q0: np.ndarray
    goal: np.ndarray
    T: float = PAPER_T
    base0: np.ndarray | None = None
    problem: str = "custom"
    goal_dict: dict | None = None
    q_final: np.ndarray | None = None

    def __post_init__(self):
        r = self.robot
        self.q0 = np.asarray(self.q0, dtype=float).reshape(-1)
        self.goal = np.asarray(self.goal, dtype=float).reshape(-1)
        self.base0 = r.identity_base() if self.base0 is None else np.asarray(self.base0, dtype=float)
        if self.q0.shape != (r.n,):
            raise ProblemError("initial joint angles have the wrong size", field="start.q",
                               value=self.q0.tolist(), allowed=f"{r.n} numbers [rad]")
        if self.goal.shape != (r.ee_dim,):
            raise ProblemError("end-effector goal has the wrong size", field="goal.ee_position",
                               value=self.goal.tolist(), allowed=f"{r.ee_dim} numbers [m]")
        if self.base0.shape != (r.pose_dim,):
            raise ProblemError("base pose has the wrong size", field="start.base",
                               value=self.base0.tolist(), allowed=f"{r.pose_dim} numbers")
        if not (np.isfinite(self.T) and self.T > 0):
            raise ProblemError("manoeuvre time must be positive", field="T", value=self.T,
                               allowed="> 0 s")
        if self.q_final is not None:
            self.q_final = np.asarray(self.q_final, dtype=float).reshape(-1)
        if self.goal_dict is None:
            self.goal_dict = {"ee_position": self.goal.tolist()}

    # base-frame helpers ---------------------------------------------------
    @property
    def goal_local(self) -> np.ndarray:
        """F in the (held) base frame [m]. Shape (d,)."""
        r = self.robot
        R = r.base_rotation(self.base0)
        d = r.ee_dim
        t0 = np.zeros(3)
        t0[:d if r.planar else 3] = self.base0[:d if r.planar else 3]
        F = np.zeros(3)
        F[:d] = self.goal
        return (R.T @ (F - t0))[:d]


def task_from_problem(problem, overrides: dict | None = None) -> BaselineTask:
    """A :class:`BaselineTask` from a problem.

    Args:
        problem: a :class:`ffplan.planner.problem.problem.Problem`, or anything
            :func:`ffplan.planner.problem.problem.load_problem` accepts (name, path, dict),
            with ``overrides`` deep-merged.

    Uses the robot, ``start.q``, ``start.base``, ``goal.ee_position`` and
    ``horizon.duration``; raises :class:`ProblemError` naming a missing field.
    """
    from ffplan.planner.problem.problem import Problem, load_problem
    if not isinstance(problem, Problem):
        problem = load_problem(problem, overrides)
    elif overrides:
        problem = load_problem(problem.to_dict(), overrides)
    robot = problem.robot_model()
    if problem.goal.ee_position is None:
        raise ProblemError("the EDM / straight-line baselines need an end-effector goal",
                           field="goal.ee_position", allowed=f"{robot.ee_dim} numbers [m] in W")
    return BaselineTask(robot=robot, q0=np.array(problem.start.q, dtype=float),
                        goal=np.array(problem.goal.ee_position, dtype=float),
                        T=float(problem.horizon.duration), base0=np.array(problem.start.base, dtype=float),
                        problem=problem.name, goal_dict=problem.to_dict()["goal"])


# --------------------------------------------------------------------------- geometry
def ee_local(robot: Robot, q) -> np.ndarray:
    """End-effector position in the base frame [m]. Shape (d,)."""
    return robot.ee_position(robot.identity_base(), q)


def null_basis(z2: np.ndarray, tol: float = 1e-12) -> np.ndarray:
    """Orthonormal basis of null(z2) from its SVD. Shape (n, n - rank)."""
    _, s, vt = np.linalg.svd(z2)
    rank = int(np.sum(s > tol * max(1.0, s[0] if s.size else 1.0)))
    return vt[rank:].T


@dataclass
class GeometricPath:
    """A joint path parametrised by its joint-space arc length s ∈ [0, L] [rad].

    ``point(s)`` -> q (n,); ``tangent(s)`` -> unit dq/ds (n,).  ``samples`` are
    points along it for plotting. Shape (K, n).
    """

    kind: str
    length: float
    point: Callable[[float], np.ndarray]
    tangent: Callable[[float], np.ndarray]
    samples: np.ndarray
    info: dict = field(default_factory=dict)


def _check_limits(robot: Robot, Q: np.ndarray) -> dict:
    lo = float(np.min(Q - robot.lower))
    hi = float(np.min(robot.upper - Q))
    return {"joint_limits_ok": bool(min(lo, hi) >= -LIMIT_TOL_RAD), "joint_limit_margin_rad": min(lo, hi)}


def _rate_ratio(robot: Robot, Q: np.ndarray, D: np.ndarray, T: float) -> float:
    """Estimated max |qd_j| / limit_j of a Hermite path timed by :func:`half_sine` over T."""
    L = hermite_path("tmp", Q, D).length
    tang = np.abs(D) / np.maximum(np.linalg.norm(D, axis=1, keepdims=True), 1e-300)
    vl = np.where(robot.velocity_limit > 0, robot.velocity_limit, np.inf)
    return float(np.max(np.pi * L / (2 * T) * tang / vl))


def _dls(J, e, lam):
    return J.T @ np.linalg.solve(J @ J.T + lam ** 2 * np.eye(J.shape[0]), e)


def ik(robot: Robot, goal_local, q_init, tol: float = GOAL_TOL_M, max_iter: int = 300) -> np.ndarray:
    """Fixed-base inverse kinematics by damped least squares from ``q_init``.

    Args:
        goal_local: end-effector goal in the base frame [m]. Shape (d,).
        q_init: start of the iteration [rad]. Shape (n,).

    Raises:
        UnreachableGoalError: no convergence (goal out of reach or a singular pose).
    """
    q = np.asarray(q_init, dtype=float).copy()
    goal_local = np.asarray(goal_local, dtype=float)
    for _ in range(max_iter):
        e = goal_local - ee_local(robot, q)
        if np.linalg.norm(e) < tol:
            return q
        J = mo.fixed_base_jacobian(robot, q)
        en = np.linalg.norm(e)
        step = _dls(J, e * min(1.0, 0.3 / en), DAMPING if en > 1e-4 else 0.0)
        q = q + step
    e = float(np.linalg.norm(goal_local - ee_local(robot, q)))
    if e < 1e3 * tol:
        return q
    raise UnreachableGoalError("inverse kinematics for the end-effector goal did not converge "
                               f"(residual {e:.3g} m)", field="goal.ee_position",
                               value=[float(x) for x in goal_local],
                               hint="the goal may be outside the fixed-base workspace")


def straight_path(task: BaselineTask, q_final=None) -> GeometricPath:
    """The "arbitrary" path: straight joint-space line from q0 to an IK solution for F.

    ``q_final`` (or ``task.q_final``) fixes the end; otherwise it is the damped
    least-squares IK solution started at q0 (base fixed).
    """
    robot = task.robot
    qf = q_final if q_final is not None else task.q_final
    qf = ik(robot, task.goal_local, task.q0) if qf is None else np.asarray(qf, dtype=float)
    d = qf - task.q0
    L = float(np.linalg.norm(d))
    if L < 1e-12:
        raise InvalidRequestError("the start already puts the end effector at the goal", field="goal.ee_position",
                                  value=task.goal.tolist(), allowed="a goal away from the start")
    u = d / L
    q0 = task.q0.copy()
    samples = q0 + np.linspace(0, 1, 201)[:, None] * d
    info = {"q_final": qf.tolist(), **_check_limits(robot, samples)}
    return GeometricPath("arbitrary", L, lambda s: q0 + np.clip(s, 0, L) * u, lambda s: u.copy(), samples, info)


def _edm_rate(robot: Robot, q, xdot, redundant: bool):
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


def _hermite_p(p0, p1, m0, m1, h, s):
    s2, s3 = s * s, s * s * s
    return (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * h * m0 + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * h * m1


def _hermite_d(p0, p1, m0, m1, h, s):
    """d/dsigma of the Hermite segment."""
    s2 = s * s
    return ((6 * s2 - 6 * s) * p0 + (3 * s2 - 4 * s + 1) * h * m0 + (-6 * s2 + 6 * s) * p1
            + (3 * s2 - 2 * s) * h * m1) / h


_GL_X, _GL_W = np.polynomial.legendre.leggauss(6)
_GL_X = 0.5 * (_GL_X + 1)
_GL_W = 0.5 * _GL_W


def hermite_path(kind: str, Q: np.ndarray, D: np.ndarray, info: dict | None = None) -> GeometricPath:
    """A :class:`GeometricPath` from cubic Hermite data on a uniform grid of σ ∈ [0, 1].

    Args:
        Q: points [rad]. Shape (K+1, n).
        D: derivatives dq/dσ at the points [rad]. Shape (K+1, n).

    The arc length s(σ) is integrated with 6-point Gauss-Legendre inside each
    segment; ``point(s)`` inverts it by Newton and ``tangent(s)`` is the unit
    Hermite derivative, so the two are consistent to round-off.
    """
    Q = np.asarray(Q, dtype=float)
    D = np.asarray(D, dtype=float)
    K = len(Q) - 1
    h = 1.0 / K

    def speed(i, tau):
        return np.linalg.norm(_hermite_d(Q[i], Q[i + 1], D[i], D[i + 1], h, tau))

    def arc(i, tau):
        return h * tau * sum(w * speed(i, tau * x) for x, w in zip(_GL_X, _GL_W))

    seg = np.array([arc(i, 1.0) for i in range(K)])
    Sarc = np.concatenate([[0.0], np.cumsum(seg)])
    L = float(Sarc[-1])

    def locate(s):
        s = float(np.clip(s, 0.0, L))
        i = int(np.clip(np.searchsorted(Sarc, s, side="right") - 1, 0, K - 1))
        ds = seg[i]
        tau = 0.0 if ds <= 0 else (s - Sarc[i]) / ds
        for _ in range(20):
            g = speed(i, tau) * h
            if g <= 1e-300:
                break
            step = (s - Sarc[i] - arc(i, tau)) / g
            tau = float(np.clip(tau + step, 0.0, 1.0))
            if abs(step) < 1e-14:
                break
        return i, tau

    def point(s):
        i, tau = locate(s)
        return _hermite_p(Q[i], Q[i + 1], D[i], D[i + 1], h, tau)

    def tangent(s):
        i, tau = locate(s)
        v = _hermite_d(Q[i], Q[i + 1], D[i], D[i + 1], h, tau)
        nv = np.linalg.norm(v)
        if nv < 1e-300:
            v = Q[i + 1] - Q[i]
            nv = np.linalg.norm(v)
        return v / nv

    return GeometricPath(kind, L, point, tangent, Q.copy(), dict(info or {}))


def _resolved_rate(task: BaselineTask, steps: int, gain: float, redundant: bool):
    """RK4 of the EDM resolved-rate law in σ; returns ``(Q, D, info)`` (Hermite data) or raises."""
    robot = task.robot
    p0 = ee_local(robot, task.q0)
    F = task.goal_local
    dx = F - p0
    min_sv = [np.inf]

    def f(sig, q):
        pref = p0 + sig * dx
        xdot = dx + gain * (pref - ee_local(robot, q))
        qd, sv = _edm_rate(robot, q, xdot, redundant)
        min_sv[0] = min(min_sv[0], sv)
        if sv < SIGMA_MIN_JV:
            raise UnreachableGoalError(
                "the EDM resolved-rate path meets a singularity of the end-effector Jacobian restricted "
                f"to null(z2) at sigma = {sig:.3f} (smallest singular value {sv:.2g})",
                field="goal.ee_position", value=task.goal.tolist(),
                hint="use method='shortest' or another goal / start configuration")
        return qd

    h = 1.0 / steps
    S = np.linspace(0.0, 1.0, steps + 1)
    Q = np.empty((steps + 1, robot.n))
    D = np.empty((steps + 1, robot.n))
    Q[0] = task.q0
    D[0] = f(0.0, Q[0])
    for i in range(steps):
        s0, q = S[i], Q[i]
        k1 = D[i]
        k2 = f(s0 + h / 2, q + h / 2 * k1)
        k3 = f(s0 + h / 2, q + h / 2 * k2)
        k4 = f(s0 + h, q + h * k3)
        Q[i + 1] = q + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        D[i + 1] = f(S[i + 1], Q[i + 1])
    q_end = Q[-1].copy()
    err0 = float(np.linalg.norm(F - ee_local(robot, q_end)))
    for _ in range(20):           # Newton polish inside null(z2)
        e = F - ee_local(robot, q_end)
        if np.linalg.norm(e) < GOAL_TOL_M:
            break
        q_end = q_end + _edm_rate(robot, q_end, e, redundant)[0]
    polish = float(np.linalg.norm(q_end - Q[-1]))
    Q[-1] = q_end
    info = {"min_sigma_JV": float(min_sv[0]), "goal_error_before_polish_m": err0, "polish_step_rad": polish}
    return Q, D, info


def _resample(Q, D, K):
    """Hermite data (uniform σ) resampled to K segments."""
    Ks = len(Q) - 1
    hs = 1.0 / Ks
    sig = np.linspace(0, 1, K + 1)
    Qn, Dn = np.empty((K + 1, Q.shape[1])), np.empty((K + 1, Q.shape[1]))
    for j, sg in enumerate(sig):
        i = min(int(sg * Ks), Ks - 1)
        tau = (sg - i * hs) / hs
        Qn[j] = _hermite_p(Q[i], Q[i + 1], D[i], D[i + 1], hs, tau)
        Dn[j] = _hermite_d(Q[i], Q[i + 1], D[i], D[i + 1], hs, tau)
    return Qn, Dn


def _shortest_nlp(robot: Robot, K: int):
    """Cached Ipopt solver: the shortest (min-energy) Hermite path in null(z2) from q0 to the goal.

    null(z2) is imposed as ``K_q(q) q' = 0`` with the twin's angular-momentum
    map (base angular momentum about the CM ``K_w ω + K_q q̇``, z2 = -K_w⁻¹ K_q,
    K_w invertible): the same null space without a symbolic solve.
    """
    cache = robot.__dict__.setdefault("_edm_nlp", {})
    if K in cache:
        return cache[K]
    import casadi as ca
    from ffplan.planner.model.twin import get_twin
    tw = get_twin(robot)
    n, h = robot.n, 1.0 / K
    qs, dq = ca.SX.sym("q", n), ca.SX.sym("dq", n)
    _, Kq = tw.ang_momentum_map(qs)
    res = ca.Function("res", [qs, dq], [Kq @ dq])
    Q = ca.SX.sym("Q", n, K + 1)
    D = ca.SX.sym("D", n, K + 1)
    par = ca.SX.sym("p", n + robot.ee_dim)        # [q0; F_local]
    P0, P1, M0, M1 = Q[:, :-1], Q[:, 1:], D[:, :-1], D[:, 1:]

    def at(tau):        # Hermite point and derivative inside every segment
        return (_hermite_p(P0, P1, M0, M1, h, tau), _hermite_d(P0, P1, M0, M1, h, tau))

    g_knot = ca.vec(res.map(K + 1)(Q, D))
    g_int = []
    for tau in INTERIOR_TAUS:
        Qi, Di = at(tau)
        g_int.append(ca.vec(res.map(K)(Qi, Di)))
    Qm, Dm = at(0.5)
    g_end = tw.ee_pos(ca.DM(robot.identity_base()), Q[:, -1]) - par[n:]
    g_start = Q[:, 0] - par[:n]
    energy = h / 6 * (ca.sumsqr(D[:, :-1]) + 4 * ca.sumsqr(Dm) + ca.sumsqr(D[:, 1:]))
    g = ca.vertcat(g_start, g_end, g_knot, *g_int, ca.vec(Qm))
    x = ca.vertcat(ca.vec(Q), ca.vec(D))
    opts = {"print_time": 0, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
            "ipopt.constr_viol_tol": 1e-11, "ipopt.max_iter": 500, "ipopt.mumps_scaling": 0}
    solver = ca.nlpsol("edm_shortest", "ipopt", {"x": x, "p": par, "f": energy, "g": g}, opts)
    m = 1 if robot.planar else 3
    n_eq = n + robot.ee_dim + m * (K + 1 + len(INTERIOR_TAUS) * K)
    lo = np.concatenate([np.zeros(n_eq), np.tile(robot.lower, K)])
    hi = np.concatenate([np.zeros(n_eq), np.tile(robot.upper, K)])
    cache[K] = (solver, lo, hi)
    return cache[K]


def _shortest(task: BaselineTask, seeds, K: int):
    """Solve the shortest in-null-space path NLP from each seed ``(Q, D)``; the best converged one."""
    robot = task.robot
    solver, lbg, ubg = _shortest_nlp(robot, K)
    n = robot.n
    lbx = np.concatenate([np.tile(robot.lower, K + 1), np.full(n * (K + 1), -np.inf)])
    ubx = np.concatenate([np.tile(robot.upper, K + 1), np.full(n * (K + 1), np.inf)])
    par = np.concatenate([task.q0, task.goal_local])
    best = None
    tried = []
    for name, (Qs, Ds) in seeds:
        x0 = np.concatenate([Qs.T.ravel(order="F"), Ds.T.ravel(order="F")])
        sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, p=par)
        st = solver.stats()
        x = np.asarray(sol["x"]).ravel()
        Q = x[: n * (K + 1)].reshape(K + 1, n)
        D = x[n * (K + 1):].reshape(K + 1, n)
        ok = bool(st.get("success", False)) and np.linalg.norm(ee_local(robot, Q[-1]) - task.goal_local) < 1e-7
        tried.append({"seed": name, "status": st.get("return_status"), "energy": float(sol["f"]),
                      "iterations": int(st.get("iter_count", -1)), "ok": ok})
        if ok and (best is None or float(sol["f"]) < best[0]):
            best = (float(sol["f"]), Q, D, name)
    return best, tried


EDM_METHODS = ("auto", "resolved-rate", "shortest")


def edm_path(task: BaselineTask, method: str = "auto", steps: int = PATH_STEPS,
             gain: float = FEEDBACK_GAIN, segments: int | None = None) -> GeometricPath:
    """The EDM minimum-disturbance path (module docstring), or the least-disturbance one.

    Args:
        task: robot, q0, goal F.
        method: ``"resolved-rate"`` — the in-null-space resolved-rate path along
            the straight end-effector line to F (RK4 in σ with ``steps`` steps,
            feedback ``gain``); ``"shortest"`` (default) — the shortest
            joint path (minimum ∫|dq/dσ|² dσ, i.e. constant-speed) whose tangent
            lies in null(z2) at every point and that ends on the locus
            p_E(q) = F within the joint limits: a Hermite spline with
            ``segments`` segments, null(z2) imposed at the knots and segment
            midpoints (CasADi + Ipopt), seeded by the resolved-rate path when
            that exists and by straight joint lines to IK solutions;
            ``"auto"`` (default) — the resolved-rate path when it exists, stays
            inside the joint limits and within the rate limits at duration T;
            otherwise the shortest one.  (Shortest is not least fuel: on a
            planar3 reach the resolved-rate path was 0.1 % longer and 7 %
            cheaper.)  For a non-redundant arm only the resolved-rate
            (least-disturbance) law applies.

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
    m = 1 if robot.planar else 3
    d = robot.ee_dim
    null_dim = robot.n - m
    redundant = null_dim >= d
    if np.linalg.norm(task.goal_local - ee_local(robot, task.q0)) < 1e-12:
        raise InvalidRequestError("the start already puts the end effector at the goal", field="goal.ee_position",
                                  value=task.goal.tolist(), allowed="a goal away from the start")
    info = {"redundant": bool(redundant), "null_dim": int(null_dim), "task_dim": int(d),
            "note": ("redundant arm: every joint rate lies in null(z2), zero attitude disturbance"
                     if redundant else
                     f"non-redundant for this task: null(z2) has {null_dim} dimension(s) but the end "
                     f"effector needs {d}; one DOF short, so a general goal cannot be reached without "
                     "disturbing the attitude; this is the least-disturbance resolved-rate path "
                     "(min |z2 qd|^2 subject to J qd = xdot)")}
    rr, rr_err = None, None
    try:
        rr = _resolved_rate(task, steps, gain, redundant)
        rr_lim = _check_limits(robot, rr[0])
    except UnreachableGoalError as exc:
        rr_err = exc
    use_rr = method == "resolved-rate" or not redundant
    if method == "auto" and rr is not None:
        info["resolved_rate_rate_ratio"] = _rate_ratio(robot, rr[0], rr[1], task.T)
        use_rr = rr_lim["joint_limits_ok"] and info["resolved_rate_rate_ratio"] <= 1.0
        if not use_rr:
            info["fallback"] = ("resolved-rate path leaves the joint limits" if not rr_lim["joint_limits_ok"]
                                else "resolved-rate path exceeds the joint rate limits at this duration")
    elif method == "auto":
        info["fallback"] = str(rr_err.message)
    if use_rr:
        if rr is None:
            raise rr_err
        Q, D, rinfo = rr
        info.update(method="resolved-rate", **rinfo)
    else:
        seeds = []
        if rr is not None and rr_lim["joint_limits_ok"]:
            seeds.append(("resolved-rate", _resample(rr[0], rr[1], segments)))
        q_ik = []
        for q_init in [task.q0] + ([task.q_final] if task.q_final is not None else []):
            try:
                q_ik.append(ik(robot, task.goal_local, q_init))
            except UnreachableGoalError:
                pass
        for j, qf in enumerate(q_ik):
            sig = np.linspace(0, 1, segments + 1)[:, None]
            seeds.append((f"line-to-ik{j}", (task.q0 + sig * (qf - task.q0), np.repeat((qf - task.q0)[None], segments + 1, 0))))
        best, tried = _shortest(task, seeds, segments)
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
    info.update(q_final=Q[-1].tolist(), **_check_limits(robot, Q))
    return hermite_path("edm", Q, D, info)


# --------------------------------------------------------------------------- time law
def half_sine(path: GeometricPath, T: float = PAPER_T, N: int = DEFAULT_KNOTS):
    """Time a path with the paper's half-sine speed profile.

    s(t) = L (1 - cos(π t / T)) / 2, ṡ(t) = (π L / 2T) sin(π t / T): speed zero
    at both ends, peak π L / (2T) at T/2.

    Returns:
        ``(t, q, qd)``: knot times [s] shape (N+1,), joint angles [rad] and
        rates [rad/s] shape (N+1, n), with ``qd = tangent(s) ṡ`` at every knot.
    """
    if not (isinstance(N, (int, np.integer)) and N >= 2):
        raise InvalidRequestError("number of knot intervals must be an integer >= 2", field="knots",
                                  value=N, allowed=">= 2")
    t = np.linspace(0.0, T, N + 1)
    s = path.length * (1 - np.cos(np.pi * t / T)) / 2
    sd = path.length * np.pi / (2 * T) * np.sin(np.pi * t / T)
    sd[0] = sd[-1] = 0.0
    q = np.array([path.point(si) for si in s])
    qd = np.array([path.tangent(si) * sdi for si, sdi in zip(s, sd)])
    return t, q, qd


def knot_fidelity(robot: Robot, path: GeometricPath, t, q, qd, T: float) -> float:
    """Largest end-effector distance [m] between the plan's Hermite interpolant and the timed path.

    Checked at the midpoints of the knot intervals.
    """
    from ffplan.planner.model.simulate import hermite
    tm = 0.5 * (t[:-1] + t[1:])
    qh, _, _ = hermite(t, q, qd, tm)
    s = path.length * (1 - np.cos(np.pi * tm / T)) / 2
    return float(max(np.linalg.norm(ee_local(robot, qh[i]) - ee_local(robot, path.point(si)))
                     for i, si in enumerate(s)))


# --------------------------------------------------------------------------- plans
def path_plan(task: BaselineTask, path: GeometricPath, N: int = DEFAULT_KNOTS, compute_time_s: float = 0.0,
              verify: bool = True) -> Plan:
    """A free-flying :class:`Plan` (base held at ``task.base0``) of a geometric path timed by :func:`half_sine`.

    metrics: ``ee_error_m``, ``base_attitude_change_rad`` (0: the base is held),
    ``fuel``, ``fuel_linear``, ``fuel_angular``, ``ff_attitude_change_rad``
    (what the same joint motion would do to a free-floating base),
    ``min_sigma_jstar``, ``solve_time_s``, ``max_rate_ratio`` (max |qd| /
    velocity limit).  verification: :func:`ffplan.planner.results.replay.replay`.
    """
    from ffplan.planner.results import fuel as fu
    robot = task.robot
    t, q, qd = half_sine(path, task.T, N)
    base = np.repeat(task.base0[None, :], N + 1, axis=0)
    ee = np.array([robot.ee_position(task.base0, qk) for qk in q])
    rep = fu.fuel_report(robot, t, q, qd, task.base0, goal=task.goal)
    fid = knot_fidelity(robot, path, t, q, qd, task.T)
    vl = np.where(robot.velocity_limit > 0, robot.velocity_limit, np.inf)
    metrics = {
        "ee_error_m": rep.ee_error_m, "base_attitude_change_rad": 0.0,
        "fuel": rep.fuel, "fuel_linear": rep.fuel_linear, "fuel_angular": rep.fuel_angular,
        "ff_attitude_change_rad": rep.ff_attitude_change_rad,
        "ff_attitude_max_rad": rep.ff_attitude_max_rad,
        "effort": None,
        "min_sigma_jstar": float(min(mo.sigma_min_jstar(robot, qk) for qk in q[:: max(1, N // 50)])),
        "solve_time_s": float(compute_time_s), "ipopt_iterations": None, "ipopt_status": None,
        "max_rate_ratio": float(np.max(np.abs(qd) / vl)),
        "path_length_rad": path.length,
        "fuel_bound_this_end": fu.path_end_bound(robot, task.q0, q[-1], task.T),
    }
    extra = {"ffplan.planner": path.kind, "time_law": "half-sine", "T_s": task.T, "knots": N,
             "knot_fidelity_ee_m": fid,
             **{k: v for k, v in path.info.items() if k != "q_final"}}
    plan = Plan(problem=task.problem, status="solved",
                robot={"urdf": robot.relpath(), "root": robot.root, "ee_frame": robot.ee_frame},
                mode="free-flying", goal=task.goal_dict, joint_names=list(robot.joint_names),
                t=t, q=q, qd=qd, base=base, ee=ee, metrics=metrics, verification={}, extra=extra)
    if verify:
        from ffplan.planner.results.replay import replay, verification_dict
        plan.verification = verification_dict(replay(plan))
    return plan


def edm_plan(task: BaselineTask, N: int = DEFAULT_KNOTS, **kw) -> Plan:
    """The EDM minimum-disturbance path (:func:`edm_path`) as a free-flying plan."""
    t0 = time.perf_counter()
    path = edm_path(task, **kw)
    return path_plan(task, path, N, compute_time_s=time.perf_counter() - t0)


def arbitrary_plan(task: BaselineTask, N: int = DEFAULT_KNOTS, q_final=None) -> Plan:
    """The straight joint-space path (:func:`straight_path`) as a free-flying plan."""
    t0 = time.perf_counter()
    path = straight_path(task, q_final)
    return path_plan(task, path, N, compute_time_s=time.perf_counter() - t0)
