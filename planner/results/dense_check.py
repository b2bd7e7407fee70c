"""Dense check of a plan between its knots: obstacle and body clearance, joint limits, rates,
torques, singularity margin.

The OCP enforces its path constraints at a few points per interval; a plan claims
them for the whole trajectory.  :func:`dense_check` samples the plan's own
interpolant (:func:`ffplan.planner.results.sampling.sample_plan`: the cubic Hermite joints,
the model's torques, and the replay's base motion when there are obstacles) at :data:`SAMPLES_PER_INTERVAL`
evenly spaced times per knot interval and measures, independently of the OCP:

* **clearance**: the exact distance of every link segment (pinocchio placements
  of all samples, :func:`ffplan.planner.model.batch.joint_origins`) to every obstacle: spheres in closed form
  (the clamped projection of the centre), boxes by coal (the collision library pinocchio
  uses) with the link as a zero-radius capsule; signed (< 0: penetration).  Between two samples a point of a link moves at most as far as the
  farther-moving end of that link (rigid link, motion nearly linear over the short gap),
  so :attr:`DenseReport.clearance_bound_m` = min over gaps of ``min(c_i, c_i+1) - d_max / 2``
  is a lower bound on the clearance between the samples;
* **body clearance** (when the plan keeps a margin, ``limits.body_clearance_m`` or its
  default): the arm's exact distance from the spacecraft's body
  (:func:`ffplan.planner.model.body.body_clearances`); the OCP keeps the margin at its nodes,
  the check refuses contact;
* **joint limits** (when the problem enforces them), **rates** and **torques** (when the
  problem limits them) against the problem's limits, as the largest excursion beyond them;
* **singularity margin** (when ``solver.sigma_margin`` > 0): ``sigma_min`` of the mode's
  Jacobian (pinocchio's model, :func:`ffplan.planner.model.batch.sigma_mins`: J* free-floating,
  the fixed-base J free-flying; a planar arm's frame Jacobian in closed form) at every sample;
  the OCP keeps the margin at the interval midpoints and the knots
  (:class:`ffplan.planner.ocp.path_terms.SigmaMargin`), the check refuses a dip below it by more
  than :data:`DENSE_SIGMA_REL_TOL` of it between them.

A check passes when every excursion is within its named tolerance
(:data:`CLEARANCE_TOL_M`, :data:`JOINT_TOL_RAD`, :data:`RATE_TOL`, :data:`TORQUE_REL_TOL`,
:data:`DENSE_SIGMA_REL_TOL`).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, fields

import coal
import numpy as np

from ffplan.planner.model.batch import joint_origins, sigma_mins
from ffplan.planner.model.body import body_clearances
from ffplan.planner.model.robot import Robot
from ffplan.planner.results.sampling import sample_plan

__all__ = ["DenseReport", "dense_check", "dense_times", "segment_obstacle_distance",
           "SAMPLES_PER_INTERVAL", "CLEARANCE_TOL_M", "JOINT_TOL_RAD", "RATE_TOL", "TORQUE_REL_TOL",
           "PLANAR_BOX_DEPTH_M", "DENSE_SIGMA_REL_TOL"]

SAMPLES_PER_INTERVAL = 10    # evenly spaced samples per knot interval (plus the knots); the replay
                             # integrates through them (base_motion.refined_grid adds them to its grid)
CLEARANCE_TOL_M = 1e-6       # a link may touch an obstacle by this much [m]
JOINT_TOL_RAD = 1e-6         # joint position beyond its limit [rad] (m for prismatic joints)
RATE_TOL = 1e-6              # joint rate beyond its limit [rad/s]
TORQUE_REL_TOL = 1e-3        # joint torque beyond its limit, relative to the limit [-]
PLANAR_BOX_DEPTH_M = 1.0     # half depth (z) of a planar box obstacle [m]: a prism through the plane
DENSE_SIGMA_REL_TOL = 0.25   # sigma_min may sag below solver.sigma_margin between the OCP's points
                             # by this fraction of the margin [-]: a margin active at points h/2 apart
                             # sags between them (docs/benchmarks.md), a singular crossing dips to ~0


@dataclass
class DenseReport:
    """Outcome of :func:`dense_check` (``nan`` / ``inf`` where a check does not apply).

    Attributes:
        samples: number of sample times (knots included).
        min_clearance_m: smallest link-obstacle distance at the samples [m] (inf: no obstacles).
        min_clearance_t_s: its time [s].
        clearance_bound_m: lower bound on the clearance between the samples [m].
        joint_excursion_rad, rate_excursion, torque_excursion_rel: largest excursion beyond
            the limit (<= 0: inside) [rad], [rad/s], [-] (relative to the torque limit).
        peak_torque_ratio: max |tau| / limit over samples and joints [-] (limit: the problem's,
            else the URDF's effort limit); peak_rate_ratio likewise for |qd| [-].
        passed: every check within its tolerance; reasons: one sentence per failed check.
    """

    samples: int
    min_clearance_m: float = math.inf
    min_clearance_t_s: float = math.nan
    clearance_bound_m: float = math.inf
    joint_excursion_rad: float = -math.inf
    rate_excursion: float = -math.inf
    torque_excursion_rel: float = -math.inf
    peak_torque_ratio: float = math.nan
    peak_rate_ratio: float = math.nan
    peak_torque_nm: float = math.nan      # max |tau| over samples and joints [N m]
    peak_rate_rad_s: float = math.nan     # max |qd| over samples and joints [rad/s]
    min_body_clearance_m: float = math.inf   # arm-body distance over the samples [m] (limits.body_clearance_m)
    min_sigma: float = math.nan     # sigma_min of the mode's Jacobian over the samples [m/rad] (solver.sigma_margin)
    min_sigma_t_s: float = math.nan   # its time [s]
    passed: bool = True
    reasons: list = field(default_factory=list)

    def to_dict(self) -> dict:
        """The plan JSON ``verification`` entries: every field but ``reasons`` (which join the
        verification's own), keys prefixed ``dense_``, non-finite numbers as None."""
        out = {}
        for f in fields(self):              # the fields as they are: scalars, nothing to deep-copy
            k, v = f.name, getattr(self, f.name)
            if k == "reasons":
                continue
            if isinstance(v, float) and not math.isfinite(v):
                v = None
            out[f"dense_{k}"] = v
        return out


def dense_times(t_knots, per_interval: int = SAMPLES_PER_INTERVAL) -> np.ndarray:
    """The knots and ``per_interval - 1`` evenly spaced times inside each knot interval [s].
    Shape ((N) per_interval + 1,)."""
    t = np.asarray(t_knots, dtype=float)
    f = _fractions(int(per_interval))
    out = np.empty(len(f) * (len(t) - 1) + 1)
    np.add(t[:-1, None], f * (t[1:] - t[:-1])[:, None], out=out[:-1].reshape(len(t) - 1, len(f)))
    out[-1] = t[-1]
    return out


@functools.lru_cache(maxsize=8)
def _fractions(per_interval: int) -> np.ndarray:
    """``arange(per_interval) / per_interval``, kept per count (read-only). Shape (per_interval,)."""
    f = np.arange(per_interval) / per_interval
    f.flags.writeable = False
    return f


def _frame(a3: np.ndarray, b3: np.ndarray) -> coal.Transform3s:
    """The pose of a z-axis capsule from ``a3`` to ``b3`` (its centre, z along b - a)."""
    d = b3 - a3
    L = float(np.linalg.norm(d))
    z = d / L if L > 0 else np.array([0.0, 0.0, 1.0])
    x = np.cross(z, [1.0, 0.0, 0.0])
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z])
    return coal.Transform3s(R, 0.5 * (a3 + b3))


def _geometry(o):
    """``(coal shape, pose)`` of an obstacle (a sphere, a capsule or an axis-aligned box; planar
    boxes are prisms :data:`PLANAR_BOX_DEPTH_M` deep on each side of the plane)."""
    c = np.zeros(3)
    c[: len(o.center)] = o.center
    tf = coal.Transform3s(np.eye(3), c)
    if o.type == "sphere":
        return coal.Sphere(float(o.radius)), tf
    if o.type == "capsule":
        a3, b3 = np.zeros(3), np.zeros(3)
        for x3, x in zip((a3, b3), o.axis_ends()):
            x3[: len(x)] = x
        return coal.Capsule(float(o.radius), float(np.linalg.norm(b3 - a3))), _frame(a3, b3)
    h = np.full(3, PLANAR_BOX_DEPTH_M)
    h[: len(o.half_extents)] = o.half_extents
    return coal.Box(*(2.0 * h)), tf


def segment_obstacle_distance(o, a, b) -> float:
    """Signed distance [m] from segment ``[a, b]`` (shape (2|3,) each) to obstacle ``o``
    (coal; < 0: penetration depth)."""
    a3, b3 = np.zeros(3), np.zeros(3)
    a3[: len(a)], b3[: len(b)] = a, b
    shape, tf = _geometry(o)
    link = coal.Capsule(0.0, float(np.linalg.norm(b3 - a3)))
    res = coal.DistanceResult()
    return float(coal.distance(link, _frame(a3, b3), shape, tf, coal.DistanceRequest(), res))


def _sphere_distances(o, segs: np.ndarray) -> np.ndarray:
    """Signed distances [m] of segments ``segs`` (shape (..., 2, d)) to a sphere, closed form
    (the clamped projection of the centre). Shape (...)."""
    a, b = segs[..., 0, :], segs[..., 1, :]
    ab = b - a
    L2 = np.einsum("...i,...i", ab, ab)
    s = np.clip(np.einsum("...i,...i", o.center - a, ab) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
    return np.linalg.norm(a + s[..., None] * ab - o.center, axis=-1) - o.radius


def _obstacle_distances(o, segs: np.ndarray) -> np.ndarray:
    """Signed distances [m] of segments (shape (K, L, 2, d)) to an obstacle: spheres in closed
    form, boxes by coal. Shape (K, L)."""
    if o.type == "sphere":
        return _sphere_distances(o, segs)
    return np.array([[segment_obstacle_distance(o, a, b) for a, b in S] for S in segs])


def _clearance(obstacles, robot: Robot, base, q, t, rep: DenseReport) -> None:
    """Clearance at the samples and the bound between them (into ``rep``)."""
    P = joint_origins(robot, base, q)                                         # (K, L + 1, d)
    segs = np.stack([P[:, :-1], P[:, 1:]], axis=2)                            # (K, L, 2, d)
    c = np.min([_obstacle_distances(o, segs).min(axis=1) for o in obstacles], axis=0)   # (K,)
    k = int(np.argmin(c))
    rep.min_clearance_m, rep.min_clearance_t_s = float(c[k]), float(t[k])
    move = np.linalg.norm(np.diff(segs, axis=0), axis=-1).max(axis=(1, 2))     # (K-1,)
    rep.clearance_bound_m = float(np.min(np.minimum(c[:-1], c[1:]) - 0.5 * move))
    if rep.min_clearance_m < -CLEARANCE_TOL_M:
        rep.reasons.append(f"a link is {-rep.min_clearance_m:.3g} m inside an obstacle at "
                           f"t = {rep.min_clearance_t_s:.4g} s (dense check, {rep.samples} samples)")


def _limits(limits, robot: Robot, S, rep: DenseReport) -> None:
    """Joint, rate and torque excursions at the samples (into ``rep``)."""
    if limits.joint:
        rep.joint_excursion_rad = float(np.maximum(limits.lower - S.q, S.q - limits.upper).max())
        if rep.joint_excursion_rad > JOINT_TOL_RAD:
            rep.reasons.append(f"a joint is {rep.joint_excursion_rad:.3g} rad beyond its limit "
                               f"between knots > {JOINT_TOL_RAD:g}")
    rate = np.asarray(limits.rate, dtype=float)
    aqd, atau = np.abs(S.qd), np.abs(S.tau)
    rep.rate_excursion = float((aqd - rate).max())
    rep.peak_rate_ratio = float((aqd / rate).max())
    rep.peak_rate_rad_s = float(aqd.max())
    rep.peak_torque_nm = float(atau.max())
    if rep.rate_excursion > RATE_TOL:
        rep.reasons.append(f"a joint rate is {rep.rate_excursion:.3g} rad/s beyond its limit "
                           f"between knots > {RATE_TOL:g}")
    tmax = robot.effort_limit if limits.torque is None else np.asarray(limits.torque, dtype=float)
    rep.peak_torque_ratio = float((atau / tmax).max())       # tmax: a float or shape (n,)
    if limits.torque is not None:
        rep.torque_excursion_rel = rep.peak_torque_ratio - 1.0
        if rep.torque_excursion_rel > TORQUE_REL_TOL:
            rep.reasons.append(f"a joint torque is {rep.torque_excursion_rel:.3g} x its limit beyond "
                               f"it between knots > {TORQUE_REL_TOL:g}")


def _body(robot: Robot, q, t, rep: DenseReport) -> None:
    """The arm's distance from the spacecraft body at the samples (into ``rep``); the OCP keeps
    the margin at its nodes, the check asks for no contact between them."""
    c = body_clearances(robot, q)
    k = int(np.argmin(c))
    rep.min_body_clearance_m = float(c[k])
    if c[k] <= CLEARANCE_TOL_M:
        rep.reasons.append(f"the arm touches the spacecraft body at t = {t[k]:.4g} s "
                           f"(limits.body_clearance_m; dense check, {rep.samples} samples)")


def _sigma(robot: Robot, problem, q, t, rep: DenseReport) -> None:
    """The least ``sigma_min`` of the mode's Jacobian at the samples (into ``rep``); below
    ``solver.sigma_margin`` by more than :data:`DENSE_SIGMA_REL_TOL` of it: a reason."""
    sig = sigma_mins(robot, q, free_floating=problem.free_floating)
    k = int(np.argmin(sig))
    rep.min_sigma, rep.min_sigma_t_s = float(sig[k]), float(t[k])
    margin = problem.solver.sigma_margin
    if margin > 0 and rep.min_sigma < (1.0 - DENSE_SIGMA_REL_TOL) * margin:
        rep.reasons.append(f"sigma_min {rep.min_sigma:.3g} m/rad at t = {rep.min_sigma_t_s:.4g} s below "
                           f"solver.sigma_margin = {margin:g} by more than {DENSE_SIGMA_REL_TOL:g} of it "
                           f"(dense check, {rep.samples} samples)")


def dense_check(plan, problem, per_interval: int = SAMPLES_PER_INTERVAL) -> DenseReport:
    """Sample ``plan`` densely and check it against ``problem``'s obstacles, limits and
    singularity margin.

    ``plan``: a :class:`~ffplan.planner.results.plan.Plan` with a trajectory; ``problem``: the
    :class:`~ffplan.planner.problem.spec.Problem` it solves (its obstacles and limits).
    """
    robot = problem.robot_model()
    t = dense_times(plan.t, per_interval)
    # the base: for the clearance only; the problem's robot, whose crba passes at these samples the
    # singularity-margin trigger (ffplan.planner.planning.attempt.plan_sigmas) may have left
    S = sample_plan(plan, t, kinematics=bool(problem.obstacles), robot=robot)
    rep = DenseReport(samples=len(t))
    if problem.obstacles:
        _clearance(problem.obstacles, robot, S.base, S.q, S.t, rep)
    _limits(problem.limits, robot, S, rep)
    if problem.limits.body_clearance_m is not None:
        _body(robot, S.q, S.t, rep)
    _sigma(robot, problem, S.q, S.t, rep)
    rep.passed = not rep.reasons
    return rep
