"""The OMPL seed: a workspace path inside the PIW, turned into a joint trajectory.

1. **Workspace path**: the straight segment from the start to the goal when all of it is valid
   (:meth:`WorkspaceRegion.straight`, checked at OMPL's motion resolution in one numpy
   expression), else ``RRTConnect`` over the end-effector position in W
   (:func:`ffplan.planner.planning.ompl_planner.rrt_connect`).  A state ``x`` is valid
   (:class:`WorkspaceRegion`) when it is in the reachable shell about the centre
   (free-floating: the system CM ``c0``, fixed under zero momentum; free-flying: the arm
   mount), inside the *PIW interval* that holds the start and the goal
   (:func:`ffplan.planner.analysis.piw.piw_band`, Sec. VI-F), at least
   :data:`~ffplan.planner.planning.seed_trajectory.EE_CLEARANCE_M` from every obstacle, and
   outside the "forbidden balls" that step 3 adds.  Along a PIW path the resolved rate never
   meets a dynamic singularity.
2. **Resolved rate** (:func:`ffplan.planner.planning.rate_law.track`: one compiled call for
   the planar and spatial robots, :func:`ffplan.planner.planning.rate_law.supported`, else the
   reference :func:`ffplan.planner.planning.seed_tracking.track_path`): the path,
   timed with the minimum-jerk law over the horizon, is tracked through J* (free-flying: the
   fixed-base J_q) with the base from momentum; the knots are sampled from that motion and
   the seed's base and end effector come from a free-floating replay of the knots (to
   :data:`WORKSPACE_REPLAY_TOL`: reported, not used).
3. **Checks, lazily** (:func:`ffplan.planner.planning.seed_trajectory.check_samples`).  A
   violation adds a forbidden ball about the end effector where it happened and step 1 is
   repeated (at most :data:`MAX_REPLANS` times); a link that grazes an obstacle first gets a
   stronger null-space avoidance on the same path (redundant arms).

Goals outside the start's PIW interval of planar free-floating robots fall back to the
reorientation seed (:mod:`ffplan.planner.planning.reorientation_seed`).  Spatial robots
(whose full-row singular set covers almost every radius, so the PIW is a small ball about
the CM) are planned without the PIW band unless the problem asks for the PIW constraint
(``limits.piw``); the singularity margin is checked along the path instead.

The OMPL RNG is seeded from ``problem.solver.seed`` (OMPL refuses 0, which becomes 1); the
seed used is reported in :attr:`Seed.rng_seed`.
"""
from __future__ import annotations

import logging
import math
import time

import numpy as np

from ffplan.planner.analysis.piw import piw_band
from ffplan.planner.analysis.piw_cache import PIWCache
from ffplan.planner.model.geometry import mount_point
from ffplan.planner.model.robot import Robot
from ffplan.planner.planning.ompl_planner import rrt_connect, set_ompl_seed
from ffplan.planner.planning.path_timing import Polyline, smooth_polyline
from ffplan.planner.planning.reorientation_seed import reorientation_seed
from ffplan.planner.planning.rate_law import track
from ffplan.planner.planning.seed_tracking import PathTracking, knots_from_fine
from ffplan.planner.planning.seed_trajectory import (
    EE_CLEARANCE_M,
    KnotReplay,
    Seed,
    SeedCheck,
    SeedError,
    check_samples,
    rate_ratio,
    replay_knots,
    seed_margin,
)
from ffplan.planner.problem.reach import problem_reach_radii
from ffplan.planner.problem.spec import Problem

log = logging.getLogger(__name__)

__all__ = ["OMPL_TIME_S", "MAX_REPLANS", "RESOLUTION", "WORKSPACE_REPLAY_TOL", "WorkspaceRegion", "ompl_seed",
           "workspace_seed"]

OMPL_TIME_S = 2.0          # OMPL time limit per query [s]
PIW_EDGE_M = 0.01          # keep this far inside the PIW band [m]
SHELL_EDGE_M = 0.02        # keep this far inside the reachable shell [m]
FORBID_RADIUS_M = 0.06     # radius of a forbidden ball added after a failed check [m]
MAX_REPLANS = 5
RESOLUTION = 0.002         # validity-check step along motions, a fraction of the box's diagonal
MAX_OBSTACLE_GAIN = 16.0   # the null-space obstacle gain grows x4 per grazing attempt up to this
WORKSPACE_REPLAY_TOL = 1e-6  # error-estimate target of the seed's knot base [m, rad], looser than
                             # REPLAY_TOL: its base and end effector are reported (the final ee error
                             # of the seed's message), not used (the OCP starts from the joints, the
                             # checks read the joints and, with obstacles, place the links to far less
                             # than LINK_CLEARANCE_M; a forbidden ball's centre, a failed sample's end
                             # effector, moves far less than FORBID_RADIUS_M)
SPATIAL_NO_BAND = ("spatial arm: PIW not analysed for the seed (the full-row singular set "
                   "covers almost every radius)")


class WorkspaceRegion:
    """The valid end-effector positions of a workspace path (module docstring, step 1)."""

    def __init__(self, problem: Problem, robot: Robot, band):
        d = robot.ee_dim
        self.problem, self.band = problem, band
        if problem.free_floating:
            self.centre = problem.start_com()[:d]
            self.rmin, self.rmax = problem_reach_radii(problem, robot, "cm")
        else:
            self.centre = mount_point(robot, problem.start.base)
            self.rmin, self.rmax = problem_reach_radii(problem, robot, "mount")
        self.x0 = robot.ee_position(problem.start.base, problem.start.q)
        self.xg = np.asarray(problem.goal.ee_position, dtype=float)
        self.lo_r, self.hi_r = self.rmin + SHELL_EDGE_M, self.rmax - SHELL_EDGE_M
        if band is not None:
            self.lo_r = max(self.lo_r, band[0] + PIW_EDGE_M)
            self.hi_r = min(self.hi_r, band[1] - PIW_EDGE_M)
        self.forbidden: list[tuple[np.ndarray, float]] = []
        self._centre = tuple(float(c) for c in self.centre)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The box OMPL samples in [m]."""
        return self.centre - self.rmax, self.centre + self.rmax

    def valid(self, x, strict: bool = True) -> bool:
        """In the shell / band (``strict``), clear of the obstacles and the forbidden balls.
        ``x``: a point (any sequence of d floats; OMPL's checker passes a tuple)."""
        if strict and not (self.lo_r <= math.dist(x, self._centre) <= self.hi_r):
            return False
        for c, rad in self.forbidden:
            if math.dist(x, c) < rad:
                return False
        if self.problem.obstacles:
            xa = np.asarray(x, dtype=float)
            return all(o.distance(xa) >= EE_CLEARANCE_M for o in self.problem.obstacles)
        return True

    def straight(self, resolution: float = RESOLUTION) -> np.ndarray | None:
        """The segment from the start to the goal (waypoints, shape (2, d)) when each of its
        points ``resolution`` x the box's diagonal apart is :meth:`valid` (OMPL's motion check),
        else None."""
        lo, hi = self.bounds
        step = resolution * float(np.linalg.norm(hi - lo))
        n = int(math.ceil(float(np.linalg.norm(self.xg - self.x0)) / step)) + 1
        X = self.x0 + np.linspace(0.0, 1.0, max(n, 2))[:, None] * (self.xg - self.x0)
        r = np.linalg.norm(X - self.centre, axis=1)
        if not np.all((r >= self.lo_r) & (r <= self.hi_r)):
            return None
        if (self.forbidden or self.problem.obstacles) and not all(
                self.valid(tuple(x), strict=False) for x in X):
            return None
        return np.array([self.x0, self.xg])

    def admit_ends(self) -> None:
        """Check the start and goal; an end point near the band / shell edge widens the band just
        enough to include it. Raises :class:`SeedError` for an end outside the band or too near
        an obstacle."""
        for name, x in (("start", self.x0), ("goal", self.xg)):
            fld = "goal.ee_position" if name == "goal" else "start.q"
            r = float(np.linalg.norm(x - self.centre))
            band = self.band
            if band is not None and not (band[0] <= r <= band[1]):
                raise SeedError(f"the {name} end effector is outside the PIW band {band}", field=fld,
                                value=x.tolist(), allowed=f"|x - CM| in {band} m")
            self.lo_r, self.hi_r = min(self.lo_r, r - 1e-6), max(self.hi_r, r + 1e-6)
            if not self.valid(x, strict=False):
                raise SeedError(f"the {name} end effector is within {EE_CLEARANCE_M} m of an obstacle",
                                field=fld, value=x.tolist(), allowed=f"clearance >= {EE_CLEARANCE_M} m")

    def forbid(self, x) -> bool:
        """Forbid a ball about ``x``; False (nothing added) when it would cover the start or goal."""
        if np.linalg.norm(x - self.x0) < FORBID_RADIUS_M + 1e-3 or \
                np.linalg.norm(x - self.xg) < FORBID_RADIUS_M + 1e-3:
            return False
        self.forbidden.append((tuple(float(v) for v in x), FORBID_RADIUS_M))
        return True

    def smoothed(self, P) -> Polyline:
        """The OMPL path with its corners cut, unless that leaves the valid region."""
        Ps = smooth_polyline(P)
        if not all(self.valid(p) or np.allclose(p, self.x0) or np.allclose(p, self.xg) for p in Ps):
            Ps = P
        return Polyline(Ps)


def _knot_seed(problem: Problem, robot: Robot, tracking: PathTracking, band, margin: float,
               used_seed: int, planner: str = "RRTConnect") -> tuple[Seed, SeedCheck, KnotReplay]:
    """The knots of a completed tracking, replayed and checked: ``(seed, check, replay)``."""
    t, q, qd = knots_from_fine(problem, tracking)
    rep = replay_knots(problem, robot, t, q, qd, tol=WORKSPACE_REPLAY_TOL)
    check = check_samples(problem, robot, rep, band, margin)
    check.checks["max_rate_ratio"] = rate_ratio(problem, qd)
    seed = Seed(t=t, q=q, qd=qd, base=rep.knot_base, ee=rep.knot_ee, rng_seed=used_seed,
                planner_name=f"{planner} (workspace)", path_length=0.0, status="", message="")
    seed.record(check, band)
    return seed, check, rep


def _ok_message(problem: Problem, seed: Seed, path: Polyline, P, band, band_msg, margin,
                planner: str) -> str:
    msg = (f"workspace {planner} path ({path.length:.3f} m, {len(P)} waypoints), "
           f"resolved rate over {problem.horizon.duration:g} s; {band_msg}; "
           f"min sigma {seed.min_sigma:.4f} >= {margin:.4f}; "
           f"final ee error {seed.ee_error(problem.goal.ee_position):.2e} m")
    if band is None and problem.free_floating:
        msg += "; PIW band not applied (singularity margin checked along the path)"
    return msg


def workspace_seed(problem: Problem, robot: Robot, used_seed: int, time_limit_s: float,
                   band, band_msg: str) -> Seed:
    """Steps 1-3 of the module docstring. Raises :class:`SeedError` (no path, or no valid seed)."""
    region = WorkspaceRegion(problem, robot, band)
    region.admit_ends()
    margin = seed_margin(problem)
    last_reason, obs_gain, P, planner = "no attempt", 1.0, None, "RRTConnect"
    max_attempts = MAX_REPLANS + 1 if (band is not None or not (problem.free_floating and robot.planar)) else 2
    for attempt in range(max_attempts):
        if P is None:
            P, planner = region.straight(), "straight segment"
        if P is None:
            P, planner = rrt_connect(robot.ee_dim, *region.bounds, region.valid, region.x0, region.xg,
                                     time_limit_s, range_frac=0.05, resolution=RESOLUTION,
                                     as_tuple=True), "RRTConnect"
        if P is None:
            raise SeedError(f"OMPL RRTConnect found no workspace path in {time_limit_s:g} s "
                            f"({band_msg}; {len(region.forbidden)} forbidden balls; last: {last_reason})",
                            field="goal.ee_position", value=region.xg.tolist(),
                            allowed="a goal connected to the start inside the valid region")
        path = region.smoothed(P)
        tracking = track(problem, robot, path, margin, obs_gain)
        if tracking.aborted:
            last_reason = (f"t = {tracking.t_end:.3f} s: the resolved rate left the joint limits or "
                           f"the singularity margin")
            if not region.forbid(tracking.x_end):
                break
            P = None
            log.info("seed attempt %d aborted (%s): forbidding a ball at %s", attempt + 1,
                     last_reason, tracking.x_end)
            continue
        seed, check, rep = _knot_seed(problem, robot, tracking, band, margin, used_seed, planner)
        check.checks["attempts"] = attempt + 1
        if check.ok:
            seed.path, seed.path_length = P, path.length
            seed.message = _ok_message(problem, seed, path, P, band, band_msg, margin, planner)
            return seed
        last_reason = check.reason
        if ("obstacle clearance" in check.reason and obs_gain < MAX_OBSTACLE_GAIN and robot.n > robot.ee_dim
                and check.checks["min_clearance_m"] > -EE_CLEARANCE_M):
            obs_gain *= 4.0           # a link grazes an obstacle: same path, stronger avoidance
            log.info("seed attempt %d failed (%s): obstacle gain -> %g", attempt + 1, check.reason,
                     obs_gain)
            continue
        x_bad = robot.ee_position(rep.base[check.index], rep.q[check.index])
        if not region.forbid(x_bad):
            break
        P = None
        log.info("seed attempt %d failed (%s): forbidding a ball at %s", attempt + 1, check.reason, x_bad)
    raise SeedError(f"no valid seed after {attempt + 1} attempts: {last_reason}",
                    field="goal.ee_position", value=region.xg.tolist(),
                    allowed="a goal reachable inside the PIW, clear of obstacles",
                    hint="lower solver.sigma_margin or move the obstacles / goal")


def ompl_seed(problem: Problem, *, time_limit_s: float = OMPL_TIME_S,
              piw_cache: PIWCache | None = None) -> Seed:
    """OMPL seed path turned into a joint trajectory (module docstring).

    ``piw_cache``: the PIW cache of the planning PIW (default: the process' cache).

    Raises:
        SeedError: no valid path (message says which check failed and where).
    """
    t_start = time.perf_counter()
    robot = problem.robot_model()
    used_seed = set_ompl_seed(problem.solver.seed)
    if robot.planar or problem.limits.piw or not problem.free_floating:
        band, band_msg = piw_band(problem, cache=piw_cache)
    else:
        band, band_msg = None, SPATIAL_NO_BAND
    try:
        seed = workspace_seed(problem, robot, used_seed, time_limit_s, band, band_msg)
    except SeedError as exc:
        if band is not None or not (problem.free_floating and robot.planar):
            raise
        log.info("workspace seed failed (%s); trying a reorientation seed", exc)
        seed = reorientation_seed(problem, robot, used_seed, time_limit_s,
                                  f"{band_msg}; workspace seed failed ({exc.message})")
    seed.plan_time_s = time.perf_counter() - t_start
    return seed
