"""The seed record and what every seed strategy shares: timing, replay and checks of its knots.

A :class:`Seed` is an initial guess for the OCP: knots ``(t, q, qd)`` whose base and end
effector are what a free-floating replay of the knots gives (free-flying: the base held).
Every seed, however its path was found, is

* timed over the horizon (:func:`time_joint_path`: the minimum-jerk law along a joint
  polyline; the workspace seed times its end-effector path itself),
* replayed (:func:`replay_knots`, with dense check samples between the knots), and
* checked on those samples (:func:`check_samples`): ``sigma_min >=`` :func:`seed_margin`,
  the joint limits, the PIW band when one is used, and every arm segment at least
  :data:`LINK_CLEARANCE_M` clear of the obstacles.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ffplan.planner.errors import FFPlanError
from ffplan.planner.model.base_motion import even_times, zero_momentum_motion
from ffplan.planner.model.batch import ee_positions, sigma_mins, sigma_mins_and_ee_cm
from ffplan.planner.model.geometry import min_clearance
from ffplan.planner.model.robot import Robot
from ffplan.planner.model.simulate import free_floating, hermite
from ffplan.planner.planning.path_timing import Polyline, minimum_jerk
from ffplan.planner.problem.spec import Problem

__all__ = ["EE_CLEARANCE_M", "LINK_CLEARANCE_M", "SIGMA_FLOOR", "CHECK_SAMPLES", "REPLAY_TOL", "SeedError", "Seed", "seed_margin",
           "KnotReplay", "replay_knots", "SeedCheck", "check_samples", "rate_ratio",
           "time_joint_path", "timed_joint_path"]

EE_CLEARANCE_M = 0.04      # end-effector clearance from obstacles along a workspace path [m]
LINK_CLEARANCE_M = 0.005   # arm-segment clearance required on the final seed [m]
SIGMA_FLOOR = 0.02         # seeds keep sigma_min >= max(sigma_margin, this) [m/rad]
CHECK_SAMPLES = 4          # check samples per knot interval
REPLAY_TOL = 5e-8          # error-estimate target of the knots' base motion [m, rad]
JOINT_TOL_RAD = 1e-9       # joint-limit tolerance of the checks [rad]


class SeedError(FFPlanError):
    """No seed path: OMPL found no valid path, or the path could not be turned into a trajectory."""

    code = "SOLVER_FAILED"


@dataclass
class Seed:
    """An initial guess for the OCP.

    Attributes:
        t: knot times [s]. Shape (N+1,).
        q, qd: joint angles [rad] and rates [rad/s] at the knots. Shape (N+1, n).
        base: base pose in W at the knots (planar [x, y, θ], spatial [x y z qx qy qz qw]),
            from a free-floating replay of the knots (free-flying: held). Shape (N+1, 3|7).
        ee: end-effector position in W at the knots [m]. Shape (N+1, 2|3).
        rng_seed: the OMPL RNG seed used (None for the straight seed).
        planner_name: "RRTConnect (workspace)", "RRTConnect (joint space) + reorientation", "straight".
        path_length: length of the geometric path [m] (workspace) or [rad] (joint space).
        status: "ok" (all checks passed), "unchecked" (straight seed with a failed check), "fallback".
        message: what was done and checked.
        path: the geometric path's waypoints. Shape (K, 2|3) in W or (K, n) in joint space.
        min_sigma: smallest sigma_min of the relevant Jacobian on the checked samples [m/rad].
        min_clearance: smallest arm-segment obstacle distance [m] (inf without obstacles).
        in_piw: all checked samples inside the PIW band (None when no band was used).
        piw_band: the PIW radius interval used [m], or None.
        plan_time_s: wall time to build the seed [s].
        checks: the numbers of :func:`check_samples` (and what the strategy adds).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    base: np.ndarray
    ee: np.ndarray
    rng_seed: int | None
    planner_name: str
    path_length: float
    status: str
    message: str
    path: np.ndarray | None = None
    min_sigma: float = float("nan")
    min_clearance: float = float("inf")
    in_piw: bool | None = None
    piw_band: tuple | None = None
    plan_time_s: float = 0.0
    checks: dict = field(default_factory=dict)

    def ee_error(self, goal) -> float:
        """Distance of the final end effector from ``goal`` [m]."""
        return float(np.linalg.norm(self.ee[-1] - np.asarray(goal, dtype=float)))

    def record(self, check: "SeedCheck", band=None) -> None:
        """Take the numbers of a :class:`SeedCheck` (status "ok" when it passed, else "unchecked")."""
        self.checks = check.checks
        self.min_sigma = check.checks["min_sigma"]
        self.min_clearance = check.checks["min_clearance_m"]
        self.in_piw = check.checks["in_piw"]
        self.piw_band = band
        self.status = "ok" if check.ok else "unchecked"


def seed_margin(problem: Problem) -> float:
    """The singularity margin every seed keeps: ``max(solver.sigma_margin, SIGMA_FLOOR)`` [m/rad]."""
    return max(problem.solver.sigma_margin, SIGMA_FLOOR)


@dataclass
class KnotReplay:
    """Result of :func:`replay_knots`.

    Attributes:
        knot_base, knot_ee: base pose and end effector at the knots. Shapes (N+1, 3|7), (N+1, 2|3).
        t, q, base: the dense check samples (``samples`` per knot interval). Shapes (K,), (K, n),
            (K, 3|7).
    """

    knot_base: np.ndarray
    knot_ee: np.ndarray
    t: np.ndarray
    q: np.ndarray
    base: np.ndarray


def replay_knots(problem: Problem, robot: Robot, t, q, qd, samples: int = CHECK_SAMPLES,
                 tol: float = REPLAY_TOL) -> KnotReplay:
    """Base and ee at the knots, and the dense check samples of the knot trajectory (its cubic
    Hermite interpolant; free-floating: the base by
    :func:`ffplan.planner.model.base_motion.zero_momentum_motion` to ``tol`` [m, rad], default
    :data:`REPLAY_TOL`).

    The samples' base poses are integrated too when the problem has obstacles (the clearance
    check places the links with them); otherwise only the forbidden ball of a failed check
    reads them, and they are interpolated between the knots (linearly, quaternion renormalised).
    """
    base0 = np.array(problem.start.base, dtype=float)
    N = len(t) - 1
    tt = even_times(t, samples)            # the replay's stage times: its states and pinocchio pass reused
    qs, qds, _ = hermite(t, q, qd, tt)
    if problem.free_floating:
        exact = bool(problem.obstacles)
        bm = zero_momentum_motion(robot, t, q, qd, base0, t_out=tt if exact else None,
                                  tol=tol, substeps=1, states=(tt, qs, qds))
        kb = bm.at(t)
        bs = bm.at(tt) if exact else _interpolated(robot, t, kb, tt)
        return KnotReplay(kb, ee_positions(robot, kb, q), tt, qs, bs)
    kb = np.tile(base0, (N + 1, 1))
    return KnotReplay(kb, ee_positions(robot, kb, q), tt, qs, np.tile(base0, (len(tt), 1)))


def _interpolated(robot: Robot, t, kb, tt) -> np.ndarray:
    """Base poses at ``tt`` linearly between the knot poses ``kb`` (quaternions renormalised)."""
    B = np.column_stack([np.interp(tt, t, kb[:, j]) for j in range(kb.shape[1])])
    if not robot.planar:
        B[:, 3:7] /= np.linalg.norm(B[:, 3:7], axis=1, keepdims=True)
    return B


@dataclass
class SeedCheck:
    """Result of :func:`check_samples`: ``ok``, the numbers (``checks``), the first failing
    sample (``index``, None when ok) and why (``reason``, empty when ok)."""

    ok: bool
    checks: dict
    index: int | None = None
    reason: str = ""


def check_samples(problem: Problem, robot: Robot, rep: KnotReplay, band, margin: float) -> SeedCheck:
    """Check the dense samples of a replay: sigma_min, joint limits, clearance, PIW band."""
    qs, bases = rep.q, rep.base
    ff = problem.free_floating
    if band is not None:            # sigma_min and R(q) from one pinocchio pass
        sig, v = sigma_mins_and_ee_cm(robot, qs, free_floating=ff)
        R = np.linalg.norm(v, axis=1)
        piw = (R >= band[0]) & (R <= band[1])
    else:
        sig = sigma_mins(robot, qs, free_floating=ff)
        R = None
        piw = np.ones(len(qs), dtype=bool)
    lim = problem.limits
    within = np.all((qs >= lim.lower - JOINT_TOL_RAD) & (qs <= lim.upper + JOINT_TOL_RAD), axis=1)
    clear = (np.array([min_clearance(problem.obstacles, robot, b, qq) for b, qq in zip(bases, qs)])
             if problem.obstacles else np.full(len(qs), np.inf))
    checks = {"min_sigma": float(sig.min()), "sigma_required": float(margin),
              "joint_limits_ok": bool(within.all()), "min_clearance_m": float(clear.min()),
              "in_piw": None if band is None else bool(piw.all()), "samples": int(len(qs)),
              "max_rate_ratio": None}
    bad = (sig < margin) | ~within | (clear < LINK_CLEARANCE_M) | ~piw
    if not bad.any():
        return SeedCheck(True, checks)
    i = int(np.argmax(bad))
    why = []
    if sig[i] < margin:
        why.append(f"sigma_min {sig[i]:.4f} < {margin:.4f}")
    if not within[i]:
        why.append("joint limit")
    if clear[i] < LINK_CLEARANCE_M:
        why.append(f"obstacle clearance {clear[i]:.4f} m")
    if not piw[i]:
        why.append(f"R = {R[i]:.4f} m outside the PIW band")
    return SeedCheck(False, checks, i, f"t = {rep.t[i]:.3f} s: " + ", ".join(why))


def rate_ratio(problem: Problem, qd) -> float:
    """``max |qd_j| / rate limit_j`` over the knots [-]."""
    return float(np.max(np.abs(qd) / problem.limits.rate))


def time_joint_path(problem: Problem, robot: Robot, Qpath, substeps: int | None = None) -> Seed:
    """Minimum-jerk timing of a joint polyline over the horizon; knots, replayed base and ee.

    ``substeps``: RK4 steps per interval of a quick free-floating replay (the reorientation
    seed's tuning loop); None: the replay of :func:`replay_knots` (:func:`timed_joint_path`
    also returns it, for the checks).  The seed's status, name and message are left for the
    caller.
    """
    if substeps is None:
        return timed_joint_path(problem, robot, Qpath)[0]
    Ps, t, q, qd = _minimum_jerk_knots(problem, robot, Qpath)
    if problem.free_floating:
        res = free_floating(robot, t, q, qd, np.array(problem.start.base, dtype=float),
                            substeps=substeps)
        kb, kee = res.base, res.ee
    else:
        rep = replay_knots(problem, robot, t, q, qd)
        kb, kee = rep.knot_base, rep.knot_ee
    return _joint_seed(t, q, qd, kb, kee, Ps, Qpath)


def timed_joint_path(problem: Problem, robot: Robot, Qpath) -> tuple[Seed, KnotReplay]:
    """:func:`time_joint_path`'s seed (its base and ee from :func:`replay_knots`) and that
    replay, whose dense samples :func:`check_samples` checks (one replay of the knots)."""
    Ps, t, q, qd = _minimum_jerk_knots(problem, robot, Qpath)
    rep = replay_knots(problem, robot, t, q, qd)
    return _joint_seed(t, q, qd, rep.knot_base, rep.knot_ee, Ps, Qpath), rep


def _minimum_jerk_knots(problem: Problem, robot: Robot, Qpath):
    """``(polyline, t, q, qd)``: the knots of the minimum-jerk timing of a joint polyline."""
    Ps = Polyline(Qpath)
    t = problem.t_knots()
    T = problem.horizon.duration
    q = np.empty((len(t), robot.n))
    qd = np.empty_like(q)
    for i, ti in enumerate(t):
        s, ds, _ = minimum_jerk(ti / T)
        p, tan = Ps.at(Ps.length * s)
        q[i], qd[i] = p, tan * Ps.length * ds / T
    qd[0] = qd[-1] = 0.0
    return Ps, t, q, qd


def _joint_seed(t, q, qd, kb, kee, Ps: Polyline, Qpath) -> Seed:
    return Seed(t=t, q=q, qd=qd, base=kb, ee=kee, rng_seed=None, planner_name="",
                path_length=Ps.length, status="", message="", path=np.asarray(Qpath))
