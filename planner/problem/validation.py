"""Validation of a problem table into a :class:`~ffplan.planner.problem.spec.Problem`.

:func:`validate` checks the keys against :data:`SCHEMA`, then reads one table at a
time (:func:`validate_robot`, :func:`validate_limits`, :func:`validate_start`,
:func:`validate_goal`, :func:`validate_horizon`, :func:`validate_objective`,
:func:`validate_obstacles`, :func:`validate_solver`), in that order (the limits come
before the start, which is checked against them), and finally runs the checks that
need the robot model (:func:`check_physics`).  Every error is a typed
:class:`~ffplan.planner.errors.ProblemError` (or a subclass) naming the dotted field.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from ffplan.planner.costs import WEIGHT_KEYS
from ffplan.planner.errors import ProblemError
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.body import body_clearance
from ffplan.planner.model.kept import RobotResults
from ffplan.planner.model.robot import Robot, get_robot, robot_catalog
from ffplan.planner.problem import fields as F
from ffplan.planner.problem.reach import check_goal_reachable
from ffplan.planner.problem.spec import (
    GOAL_ATT_TOL_RAD,
    GOAL_TOL_M,
    INITIAL_GUESSES,
    LIMIT_KINDS,
    MODES,
    NLPSOLS,
    OBJECTIVES,
    OBSTACLE_TYPES,
    Goal,
    Horizon,
    Limits,
    Objective,
    Obstacle,
    Problem,
    SolverOptions,
    Start,
    readonly,
    robot_from_spec,
)

__all__ = ["SCHEMA", "ROBOT_TABLE_KEYS", "OBSTACLE_KEYS", "SOLVER_DEFAULTS", "FREE_TIME_MAX_FACTOR",
           "BODY_CLEARANCE_M", "DEFAULT_BODY_CLEARANCE_M", "MAX_BODY_CLEARANCE_M",
           "DURATION_RANGE_KEYS", "RANGE_TIME_WEIGHT", "MAX_INTERVALS", "MAX_OBSTACLES",
           "MAX_OBSTACLE_INTERVALS", "DURATION_RANGE_S", "TIME_BUDGET_RANGE_S", "MAX_ITER", "TOL_RANGE",
           "MAX_SEED", "UNSUPPORTED_NLPSOLS", "START_SIGMAS_KEPT", "start_sigma", "check_size", "check_counts",
           "validate", "validate_robot", "validate_limits", "validate_start", "validate_goal",
           "validate_horizon", "validate_objective", "validate_obstacles", "validate_solver",
           "check_physics"]

# The schema: section -> allowed keys (None = a leaf value at top level).
SCHEMA: dict[str, tuple[str, ...] | None] = {
    "name": None, "description": None, "robot": None, "mode": None,
    "start": ("q", "base"),
    "goal": ("ee_position", "base_attitude", "ee_orientation", "tolerance_m", "attitude_tolerance_rad"),
    "horizon": ("duration", "intervals", "free_time", "max_duration", "min_duration"),
    "objective": ("type", "weights", "lever_arm_m"),
    "limits": ("joint", "rate", "torque", "piw", "ignore", "body_clearance_m"),
    "obstacles": None,
    "solver": tuple(f.name for f in dataclasses.fields(SolverOptions)),
}
ROBOT_TABLE_KEYS = ("urdf", "root", "ee_frame")
OBSTACLE_KEYS = {"sphere": ("type", "center", "radius"), "box": ("type", "center", "half_extents"),
                 "capsule": ("type", "center", "half_axis", "radius")}
SOLVER_DEFAULTS = {f.name: f.default for f in dataclasses.fields(SolverOptions)}
FREE_TIME_MAX_FACTOR = 3.0   # default horizon.max_duration with a free final time, x duration
DURATION_RANGE_KEYS = ("min", "max", "guess")
BODY_CLEARANCE_M = 0.02       # limits.body_clearance_m = true means this [m]
# The margin of a problem without limits.body_clearance_m, by the robot's root [m] (None: off),
# its rows in the plan's first solve (ffplan.planner.ocp.structure.first_ocp).  Spatial
# robots (a free-flyer root): on.  Planar robots: off, as a planar model's base plate lies in the
# arm's plane while the arm of such a system moves in a plane above it (the paper's air-bearing
# set-ups), and the shipped planar3 starts fold the arm over the plate.  docs/problems.md "The
# spacecraft's own body", measured in docs/benchmarks.md (tests/bench/bench_body.py).
DEFAULT_BODY_CLEARANCE_M: dict[str, float | None] = {"free-flyer": BODY_CLEARANCE_M, "planar": None}
MAX_BODY_CLEARANCE_M = 1.0    # largest limits.body_clearance_m [m]
LEVER_ARM_RANGE_M = (1e-3, 1e3)   # objective.lever_arm_m [m]: torque / lever arm counts as force
RANGE_TIME_WEIGHT = 10.0     # default objective.weights.time of a duration range [cost unit / s]

# Size and range limits, checked before anything is built (docs/problems.md, "Limits").  The NLP
# grows with the intervals and with intervals x obstacles (set-up measured once by hand on a
# shared 2-core machine: planar3 N = 500 3.4 s, 160 MB peak RSS; spatial7 N = 200 58 s, 520 MB
# with a cold PIW cache; planar3 N = 20 with 64 obstacles 15.7k constraint rows, 31 s, 520 MB).
MAX_INTERVALS = 500               # horizon.intervals in [1, MAX_INTERVALS]
MAX_OBSTACLES = 32                # entries of [[obstacles]]
MAX_OBSTACLE_INTERVALS = 640      # horizon.intervals x number of obstacles
# [s] every duration: duration, its {min, max, guess}, max_duration.  The upper end bounds the
# OMPL seed's path tracking, whose step count grows with T (1e4 s with 1 interval: 232 s of seed)
DURATION_RANGE_S = (1e-3, 1e3)
TIME_BUDGET_RANGE_S = (1e-3, 3600.0)   # [s] solver.time_budget_s
MAX_ITER = 100_000                # solver.max_iter in [1, MAX_ITER]
TOL_RANGE = (1e-14, 1.0)          # solver.tol
MAX_SEED = 2**32 - 1              # solver.seed in [0, MAX_SEED] (the OMPL RNG seed is 32-bit)
# NLP plugins CasADi has but ffplan refuses, with the reason (the error's hint)
UNSUPPORTED_NLPSOLS = {
    "fatrop": "fatrop's structure detection cannot handle this transcription (the knot "
              "variables are not ordered stage by stage), so every fatrop build fails",
}


def validate(raw: dict, source: str | None = None, base_dir: Path | None = None) -> Problem:
    """A :class:`Problem` from a problem table (``source``: the file it came from; relative
    robot URDF paths are looked up in ``base_dir`` first)."""
    if not isinstance(raw, dict):
        raise ProblemError("a problem must be a table", field="problem", value=raw, allowed="a table")
    F.check_keys(raw, SCHEMA, "")
    for sec, keys in SCHEMA.items():
        if keys is not None and sec in raw:
            F.check_keys(F.table(raw, sec), keys, sec + ".")
    name = F.string(raw.get("name", "inline"), "name")
    desc = F.string(raw.get("description", ""), "description")
    rspec, robot = validate_robot(raw, base_dir)
    mode = F.string(raw.get("mode", "free-floating"), "mode", MODES)
    limits = validate_limits(F.table(raw, "limits"), robot)
    start = validate_start(F.table(raw, "start", required=True), robot, limits)
    goal = validate_goal(F.table(raw, "goal", required=True), robot, mode, start)
    horizon = validate_horizon(F.table(raw, "horizon", required=True))
    objective = validate_objective(F.table(raw, "objective"), mode, horizon)
    obstacles = validate_obstacles(raw.get("obstacles", []), robot)
    check_size(horizon, obstacles)
    solver = validate_solver(F.table(raw, "solver"))
    problem = Problem(name=name, description=desc, robot=rspec, mode=mode, start=start, goal=goal,
                      horizon=horizon, objective=objective, limits=limits, obstacles=obstacles,
                      solver=solver, source=source)
    check_physics(problem, robot)
    return problem


def _robot_catalog_allowed() -> str:
    return ", ".join(sorted(robot_catalog())) + " or {urdf, root, ee_frame}"


def validate_robot(raw: dict, base_dir: Path | None) -> tuple[object, Robot]:
    """``(robot spec as stored in the Problem, loaded Robot)`` of the ``robot`` entry."""
    if "robot" not in raw:
        raise ProblemError("missing key 'robot'", field="robot", allowed=_robot_catalog_allowed())
    rspec = raw["robot"]
    if isinstance(rspec, str):
        return rspec, get_robot(rspec)          # UnknownRobotError (field robot)
    if not isinstance(rspec, dict):
        raise ProblemError("robot must be a shipped robot name or a table", field="robot",
                           value=rspec, allowed=_robot_catalog_allowed())
    F.check_keys(rspec, ROBOT_TABLE_KEYS, "robot.")
    for k in ROBOT_TABLE_KEYS:
        if k not in rspec:
            raise ProblemError(f"missing key 'robot.{k}'", field=f"robot.{k}",
                               allowed="robot = {urdf, root, ee_frame}")
        F.string(rspec[k], f"robot.{k}")
    urdf = Path(rspec["urdf"])
    if not urdf.is_absolute() and base_dir is not None and (base_dir / urdf).exists():
        urdf = base_dir / urdf
    rspec = {"urdf": str(urdf), "root": rspec["root"], "ee_frame": rspec["ee_frame"]}
    return rspec, robot_from_spec(rspec)


def _ignored(lim: dict) -> tuple[str, ...]:
    """``limits.ignore``: the URDF limits the problem declares it does not enforce (a subset
    of :data:`LIMIT_KINDS`, in that order); ``limits.joint = false`` ignores ``"position"``."""
    raw = lim.get("ignore", [])
    if isinstance(raw, str) or not isinstance(raw, list):
        raise ProblemError("limits.ignore must be a list of limit names", field="limits.ignore",
                           value=raw, allowed="a list of " + " | ".join(LIMIT_KINDS))
    for i, k in enumerate(raw):
        F.string(k, f"limits.ignore[{i}]", LIMIT_KINDS)
    joint = F.boolean(lim.get("joint", "position" not in raw), "limits.joint")
    if joint and "position" in raw:
        raise ProblemError("limits.joint = true contradicts limits.ignore = [\"position\"]",
                           field="limits.joint", value=joint,
                           allowed="false (or leave it out) when position limits are ignored")
    names = set(raw) | (set() if joint else {"position"})
    return tuple(k for k in LIMIT_KINDS if k in names)


def _urdf_limit(values) -> np.ndarray:
    """A URDF velocity / effort limit vector with unset (<= 0) entries as inf."""
    v = np.asarray(values, dtype=float)
    return np.where(v > 0, v, np.inf)


def _within_urdf(given: np.ndarray, urdf: np.ndarray, fld: str, kind: str, unit: str,
                 robot: Robot) -> None:
    """A problem may tighten a URDF limit, not loosen it (unless ``limits.ignore`` names it)."""
    for i in range(robot.n):
        if given[i] > urdf[i]:
            raise ProblemError(f"{fld} = {given[i]:.6g} {unit} for joint {i} ({robot.joint_names[i]}) "
                               f"exceeds the URDF {kind} limit {urdf[i]:.6g} {unit}", field=fld,
                               value=float(given[i]), allowed=f"<= {urdf[i]:.6g} {unit} (the URDF's)",
                               hint=f"a problem may tighten the robot's limits; to drop one, say "
                                    f"limits.ignore = [\"{kind}\"]")


def validate_limits(lim: dict, robot: Robot) -> Limits:
    """The ``[limits]`` table: the URDF's position, velocity [rad/s] and effort [N m] limits,
    which ``rate`` / ``torque`` may tighten and ``ignore`` (:func:`_ignored`) may drop, and the
    PIW band."""
    n = robot.n
    ignore = _ignored(lim)
    joint = "position" not in ignore
    vmax, emax = _urdf_limit(robot.velocity_limit), _urdf_limit(robot.effort_limit)
    if "rate" in lim:
        rate = np.broadcast_to(F.scalar_or_vector(lim["rate"], "limits.rate", n), (n,)).copy()
        if "velocity" not in ignore:
            _within_urdf(rate, vmax, "limits.rate", "velocity", "rad/s", robot)
    else:
        rate = np.full(n, np.inf) if "velocity" in ignore else vmax
    if "torque" in lim:
        torque = np.broadcast_to(F.scalar_or_vector(lim["torque"], "limits.torque", n), (n,)).copy()
        if "effort" not in ignore:
            _within_urdf(torque, emax, "limits.torque", "effort", "N m", robot)
    else:
        torque = None if "effort" in ignore else emax
    piw = F.boolean(lim.get("piw", False), "limits.piw")
    body, body_default = _body_clearance(lim, robot)
    lower = robot.lower if joint else np.full(n, -np.inf)
    upper = robot.upper if joint else np.full(n, np.inf)
    return Limits(joint=joint, lower=readonly(lower), upper=readonly(upper), rate=readonly(rate),
                  torque=None if torque is None else readonly(torque), piw=piw, ignore=ignore,
                  torque_default=torque is not None and "torque" not in lim, body_clearance_m=body,
                  body_default=body_default)


def _body_clearance(lim: dict, robot: Robot) -> tuple[float | None, bool]:
    """``(margin [m] or None, default)`` of ``limits.body_clearance_m``, the arm's clearance
    from its spacecraft body (:mod:`ffplan.planner.model.body`): left out,
    :data:`DEFAULT_BODY_CLEARANCE_M` of the robot's root (``default`` true: kept as a given
    margin is, left out of the problem's ``to_dict``); ``true`` for :data:`BODY_CLEARANCE_M`;
    ``false`` for none."""
    if "body_clearance_m" not in lim:
        d = DEFAULT_BODY_CLEARANCE_M.get(robot.root)
        return d, d is not None
    v = lim["body_clearance_m"]
    if v is False:
        return None, False
    if v is True:
        return BODY_CLEARANCE_M, False
    allowed = f"> 0 .. {MAX_BODY_CLEARANCE_M:g} [m], true ({BODY_CLEARANCE_M:g} m) or false"
    x = F.number(v, "limits.body_clearance_m", allowed=allowed)
    if not 0.0 < x <= MAX_BODY_CLEARANCE_M:        # 0: a plan touching the body, refused by the dense check
        raise ProblemError("limits.body_clearance_m out of range", field="limits.body_clearance_m", value=x,
                           allowed=allowed)
    return x, False


def validate_start(st: dict, robot: Robot, limits: Limits) -> Start:
    """The ``[start]`` table: joint angles (inside the joint limits when enforced) and base pose."""
    n = robot.n
    if "q" not in st:
        raise ProblemError("missing key 'start.q'", field="start.q",
                           allowed=f"a list of {n} joint angles [rad]")
    q0 = F.vector(st["q"], "start.q", n, what=f" (robot {robot.name} has {n} joints)")
    if limits.joint:
        for i in range(n):
            if not (robot.lower[i] <= q0[i] <= robot.upper[i]):
                raise ProblemError(f"start.q[{i}] = {q0[i]:.6g} rad is outside the joint limits",
                                   field=f"start.q[{i}]", value=float(q0[i]),
                                   allowed=f"[{robot.lower[i]:.6g}, {robot.upper[i]:.6g}] rad "
                                           f"({robot.joint_names[i]})",
                                   hint="or set limits.joint = false")
    if "base" in st:
        b = F.vector(st["base"], "start.base", robot.pose_dim,
                     what=" (planar [x, y, theta])" if robot.planar else " ([x y z qx qy qz qw])")
        if not robot.planar:
            b[3:7] = F.unit_quaternion(list(b[3:7]), "start.base[3:7]")
    else:
        b = robot.identity_base()
    if limits.body_clearance_m is not None:
        _start_clear(robot, q0, limits)
    return Start(q=readonly(q0), base=readonly(b))


def _start_clear(robot: Robot, q0: np.ndarray, limits: Limits) -> None:
    """A start inside the arm-body margin is refused (the default margin too: it holds for
    every plan unless the problem says ``limits.body_clearance_m = false``)."""
    c = body_clearance(robot, q0)
    if c < limits.body_clearance_m:
        which = " (the default)" if limits.body_default else ""
        raise ProblemError(f"start.q puts the arm {c:.4g} m from the spacecraft body, inside "
                           f"limits.body_clearance_m = {limits.body_clearance_m:g} m{which}", field="start.q",
                           value=[float(x) for x in q0], allowed="a configuration clear of the body",
                           hint="or set limits.body_clearance_m = false (or smaller)")


def _base_attitude_goal(v, robot: Robot, mode: str, start: Start):
    if mode == "free-flying":
        raise ProblemError("goal.base_attitude is not used in free-flying mode: the jets hold "
                           "the base at its start pose", field="goal.base_attitude", value=v,
                           allowed="no base_attitude with mode = 'free-flying'",
                           hint="use mode = 'free-floating' or drop goal.base_attitude")
    if v == "start":
        att = robot.base_attitude(start.base)
        return att if robot.planar else readonly(att)
    if robot.planar:
        return F.number(v, "goal.base_attitude", allowed="theta [rad] or \"start\"")
    return readonly(F.unit_quaternion(v, "goal.base_attitude"))


def validate_goal(gl: dict, robot: Robot, mode: str, start: Start) -> Goal:
    """The ``[goal]`` table: end-effector position [m], base attitude, end-effector orientation."""
    if "ee_position" not in gl:
        raise ProblemError("missing key 'goal.ee_position'", field="goal.ee_position",
                           allowed=f"a list of {robot.ee_dim} numbers [m] in W")
    gpos = F.vector(gl["ee_position"], "goal.ee_position", robot.ee_dim, what=" [m] in W")
    battitude = None
    if "base_attitude" in gl:
        battitude = _base_attitude_goal(gl["base_attitude"], robot, mode, start)
    eori = None
    if "ee_orientation" in gl:
        if robot.planar:
            raise ProblemError("goal.ee_orientation is for spatial robots only",
                               field="goal.ee_orientation", value=gl["ee_orientation"],
                               allowed="spatial robots (quaternion xyzw)")
        eori = readonly(F.unit_quaternion(gl["ee_orientation"], "goal.ee_orientation"))
    tol = F.number(gl.get("tolerance_m", GOAL_TOL_M), "goal.tolerance_m", positive=True,
                   allowed="a distance > 0 m (the replayed end effector's, at T)")
    att_tol = F.number(gl.get("attitude_tolerance_rad", GOAL_ATT_TOL_RAD),
                       "goal.attitude_tolerance_rad", positive=True,
                       allowed="an angle > 0 rad (the replayed attitude's, at T)")
    return Goal(ee_position=readonly(gpos), base_attitude=battitude, ee_orientation=eori,
                tolerance_m=tol, attitude_tolerance_rad=att_tol)


def _duration(v, fld: str, *, nonneg: bool = False) -> float:
    """A duration [s] inside :data:`DURATION_RANGE_S` (``nonneg``: 0 is allowed too)."""
    lo, hi = DURATION_RANGE_S
    if nonneg and F.is_number(v) and v == 0:
        return 0.0
    return F.number(v, fld, positive=True, lo=lo, hi=hi, unit="s",
                    allowed=f"a duration in [{lo:g}, {hi:g}] s")


def _duration_range(d: dict, hz: dict, N: int) -> Horizon:
    """``horizon.duration = {min, max[, guess]}``: a free final time in ``[min, max]`` [s]
    (its initial guess ``guess``, default the geometric mean ``sqrt(min max)``)."""
    F.check_keys(d, DURATION_RANGE_KEYS, "horizon.duration.")
    for k in ("min", "max"):
        if k not in d:
            raise ProblemError(f"missing key 'horizon.duration.{k}'", field=f"horizon.duration.{k}",
                               allowed="horizon.duration = {min = .., max = ..} [s], 0 < min < max")
    tmin = _duration(d["min"], "horizon.duration.min")
    tmax = _duration(d["max"], "horizon.duration.max")
    if not tmin < tmax:
        raise ProblemError("horizon.duration.min must be below horizon.duration.max",
                           field="horizon.duration.min", value=tmin, allowed=f"< max = {tmax:g} s")
    for k in ("free_time", "max_duration", "min_duration"):
        if k in hz and not (k == "free_time" and hz[k] is True):
            raise ProblemError(f"horizon.{k} cannot be combined with a duration range",
                               field=f"horizon.{k}", value=hz[k],
                               allowed="either horizon.duration = {min, max} or a number with "
                                       "free_time / min_duration / max_duration")
    guess = math.sqrt(tmin * tmax)
    if "guess" in d:
        guess = _duration(d["guess"], "horizon.duration.guess")
        if not tmin <= guess <= tmax:
            raise ProblemError("horizon.duration.guess is outside [min, max]",
                               field="horizon.duration.guess", value=guess,
                               allowed=f"[{tmin:g}, {tmax:g}] s")
    return Horizon(duration=guess, intervals=N, free_time=True, max_duration=tmax,
                   min_duration=tmin, range=True)


def validate_horizon(hz: dict) -> Horizon:
    """The ``[horizon]`` table: duration [s] (a number, or a range ``{min, max}``: a free final
    time, :func:`_duration_range`), intervals, free final time and its bounds [s]."""
    for k in ("duration", "intervals"):
        if k not in hz:
            raise ProblemError(f"missing key 'horizon.{k}'", field=f"horizon.{k}",
                               allowed="duration [s] > 0 or {min, max}" if k == "duration"
                               else f"an integer in [1, {MAX_INTERVALS}]")
    N = F.integer(hz["intervals"], "horizon.intervals", minimum=1, maximum=MAX_INTERVALS)
    if isinstance(hz["duration"], dict):
        return _duration_range(hz["duration"], hz, N)
    if not F.is_number(hz["duration"]):
        raise ProblemError("horizon.duration must be a number or a range", field="horizon.duration",
                           value=hz["duration"], allowed="a duration [s], or a range {min = .., max = ..} [s]")
    T = _duration(hz["duration"], "horizon.duration")
    free_time = F.boolean(hz.get("free_time", False), "horizon.free_time")
    tmax = tmin = None
    if "max_duration" in hz:
        tmax = _duration(hz["max_duration"], "horizon.max_duration")
    if "min_duration" in hz:
        tmin = _duration(hz["min_duration"], "horizon.min_duration", nonneg=True)
    if (tmax is not None or tmin is not None) and not free_time:
        raise ProblemError("horizon.max_duration / min_duration need free_time = true",
                           field="horizon.max_duration" if tmax is not None else "horizon.min_duration",
                           value=tmax if tmax is not None else tmin,
                           allowed="only with horizon.free_time = true")
    if free_time:
        tmax = min(FREE_TIME_MAX_FACTOR * T, DURATION_RANGE_S[1]) if tmax is None else tmax
        tmin = 0.0 if tmin is None else tmin
        if not tmin < tmax:
            raise ProblemError("horizon.min_duration must be below horizon.max_duration",
                               field="horizon.min_duration", value=tmin,
                               allowed=f"< max_duration = {tmax:g} s")
        if not tmin <= T <= tmax:
            raise ProblemError("horizon.duration (the initial guess) is outside "
                               "[min_duration, max_duration]", field="horizon.duration", value=T,
                               allowed=f"[{tmin:g}, {tmax:g}] s")
    return Horizon(duration=T, intervals=N, free_time=free_time, max_duration=tmax,
                   min_duration=tmin)


def validate_objective(ob: dict, mode: str, horizon: Horizon) -> Objective:
    """The ``[objective]`` table: the type (consistent with the mode and horizon) and weights."""
    otype = F.string(ob.get("type", "effort"), "objective.type", OBJECTIVES)
    weights = {}
    if "weights" in ob:
        w = ob["weights"]
        if not isinstance(w, dict):
            raise ProblemError("objective.weights must be a table", field="objective.weights",
                               value=w, allowed="{" + ", ".join(WEIGHT_KEYS) + "} >= 0")
        F.check_keys(w, WEIGHT_KEYS, "objective.weights.")
        weights = {k: F.number(v, f"objective.weights.{k}", nonneg=True) for k, v in w.items()}
    if otype == "fuel" and mode != "free-flying":
        raise ProblemError("objective 'fuel' needs mode = 'free-flying' (a free-floating robot "
                           "uses no fuel)", field="objective.type", value=otype,
                           allowed="effort | attitude | time for free-floating")
    if otype == "attitude" and mode != "free-floating":
        raise ProblemError("objective 'attitude' needs mode = 'free-floating' (the jets hold the "
                           "base attitude in free-flying mode)", field="objective.type",
                           value=otype, allowed="effort | fuel | time for free-flying")
    if otype == "time" and not horizon.free_time:
        raise ProblemError("objective 'time' needs a free final time", field="horizon.free_time",
                           value=horizon.free_time, allowed="true with objective.type = 'time'",
                           hint="set horizon.free_time = true and horizon.max_duration")
    if horizon.range and otype != "time" and "time" not in weights:
        weights["time"] = RANGE_TIME_WEIGHT
    lo, hi = LEVER_ARM_RANGE_M
    lever = F.number(ob.get("lever_arm_m", 1.0), "objective.lever_arm_m", allowed=f"{lo:g} .. {hi:g} [m]")
    if not lo <= lever <= hi:
        raise ProblemError("objective.lever_arm_m out of range", field="objective.lever_arm_m", value=lever,
                           allowed=f"{lo:g} .. {hi:g} [m]")
    return Objective(type=otype, weights=weights, lever_arm_m=lever)


def _obstacle(o, i: int, dim: int) -> Obstacle:
    fld = f"obstacles[{i}]"
    if not isinstance(o, dict):
        raise ProblemError(f"{fld} must be a table", field=fld, value=o,
                           allowed="{type, center, radius | half_extents | half_axis and radius}")
    if "type" not in o:
        raise ProblemError(f"missing key '{fld}.type'", field=f"{fld}.type",
                           allowed=" | ".join(OBSTACLE_TYPES))
    ot = F.string(o["type"], f"{fld}.type", OBSTACLE_TYPES)
    F.check_keys(o, OBSTACLE_KEYS[ot], fld + ".")
    for key in OBSTACLE_KEYS[ot][1:]:
        if key not in o:
            raise ProblemError(f"missing key '{fld}.{key}'", field=f"{fld}.{key}",
                               allowed=", ".join(OBSTACLE_KEYS[ot]))
    c = F.vector(o["center"], f"{fld}.center", dim, what=" [m] in W")
    if ot == "sphere":
        return Obstacle("sphere", readonly(c), radius=F.number(o["radius"], f"{fld}.radius",
                                                               positive=True))
    if ot == "capsule":
        ha = F.vector(o["half_axis"], f"{fld}.half_axis", dim, what=" [m] (centre to one end of the axis)")
        r = F.number(o["radius"], f"{fld}.radius", positive=True)
        return Obstacle("capsule", readonly(c), radius=r, half_axis=readonly(ha))
    he = F.vector(o["half_extents"], f"{fld}.half_extents", dim, positive=True, what=" > 0 [m]")
    return Obstacle("box", readonly(c), half_extents=readonly(he))


def check_counts(raw) -> None:
    """The sizes that can be checked before a table is copied or merged: at most
    :data:`MAX_OBSTACLES` obstacles (``raw``: a problem table or overrides; anything else is
    left to :func:`validate`)."""
    obs = raw.get("obstacles") if isinstance(raw, dict) else None
    if isinstance(obs, list) and len(obs) > MAX_OBSTACLES:
        raise ProblemError(f"too many obstacles ({len(obs)})", field="obstacles",
                           value=len(obs), allowed=f"at most {MAX_OBSTACLES} [[obstacles]] entries")


def validate_obstacles(obs_raw, robot: Robot) -> tuple[Obstacle, ...]:
    """The ``[[obstacles]]`` array: spheres and axis-aligned boxes in W [m]."""
    if not isinstance(obs_raw, list):
        raise ProblemError("obstacles must be an array of tables", field="obstacles",
                           value=obs_raw, allowed="[[obstacles]] entries")
    check_counts({"obstacles": obs_raw})
    return tuple(_obstacle(o, i, robot.ee_dim) for i, o in enumerate(obs_raw))


def check_size(horizon: Horizon, obstacles: tuple) -> None:
    """The NLP's size: intervals x obstacles at most :data:`MAX_OBSTACLE_INTERVALS`."""
    n = horizon.intervals * len(obstacles)
    if n > MAX_OBSTACLE_INTERVALS:
        raise ProblemError(f"{horizon.intervals} intervals x {len(obstacles)} obstacles = {n} is too "
                           "large an NLP", field="obstacles", value=len(obstacles),
                           allowed=f"horizon.intervals x obstacles <= {MAX_OBSTACLE_INTERVALS}",
                           hint="fewer obstacles (merge them into boxes) or fewer intervals")


def _nlpsol(v) -> str:
    """``solver.nlpsol``: one of :data:`NLPSOLS`; the refused plugins say why."""
    if isinstance(v, str) and v in UNSUPPORTED_NLPSOLS:
        raise ProblemError(f"solver.nlpsol {v!r} is not supported", field="solver.nlpsol", value=v,
                           allowed=" | ".join(NLPSOLS), hint=UNSUPPORTED_NLPSOLS[v])
    return F.string(v, "solver.nlpsol", NLPSOLS)


def validate_solver(sv: dict) -> SolverOptions:
    """The ``[solver]`` table over :data:`SOLVER_DEFAULTS` (ranges: :data:`TIME_BUDGET_RANGE_S`,
    :data:`MAX_ITER`, :data:`TOL_RANGE`, :data:`MAX_SEED`)."""
    sv = {**SOLVER_DEFAULTS, **sv}
    return SolverOptions(
        time_budget_s=F.number(sv["time_budget_s"], "solver.time_budget_s", positive=True,
                               lo=TIME_BUDGET_RANGE_S[0], hi=TIME_BUDGET_RANGE_S[1], unit="s"),
        max_iter=F.integer(sv["max_iter"], "solver.max_iter", minimum=1, maximum=MAX_ITER),
        tol=F.number(sv["tol"], "solver.tol", positive=True, lo=TOL_RANGE[0], hi=TOL_RANGE[1]),
        seed=F.integer(sv["seed"], "solver.seed", minimum=0, maximum=MAX_SEED),
        initial_guess=F.string(sv["initial_guess"], "solver.initial_guess", INITIAL_GUESSES),
        sigma_margin=F.number(sv["sigma_margin"], "solver.sigma_margin", nonneg=True),
        nlpsol=_nlpsol(sv["nlpsol"]),
        warm_start=F.boolean(sv["warm_start"], "solver.warm_start"),
        diagnose=F.boolean(sv["diagnose"], "solver.diagnose"),
    )


# --- checks that need the robot model -------------------------------------------------------
def check_obstacles_clear(p: Problem, robot: Robot) -> None:
    """The start end effector and the goal lie outside every obstacle."""
    ee0 = robot.ee_position(p.start.base, p.start.q)
    for i, o in enumerate(p.obstacles):
        if o.distance(ee0) < 0:
            raise ProblemError(f"the start end-effector position is inside obstacle {i}",
                               field=f"obstacles[{i}]", value=o.to_dict(),
                               allowed="obstacles clear of the start end effector")
        if o.distance(p.goal.ee_position) < 0:
            raise ProblemError(f"the goal is inside obstacle {i}", field="goal.ee_position",
                               value=p.goal.ee_position.tolist(),
                               allowed=f"points outside obstacles[{i}]")


START_SIGMAS_KEPT = 64    # start configurations whose sigma_min a robot keeps (the requests of a
                          # problem file share their start; the oldest is dropped past this)
_START_SIGMAS = RobotResults(START_SIGMAS_KEPT)


def start_sigma(robot: Robot, q) -> float:
    """``sigma_min(J*)`` at ``q`` [m/rad] (:func:`ffplan.planner.model.momentum.sigma_min`),
    kept per robot and configuration (its exact bytes,
    :class:`~ffplan.planner.model.kept.RobotResults`): every request of a problem file
    validates the same start."""
    q = np.ascontiguousarray(q, dtype=float)
    return _START_SIGMAS.fetch(robot, (q.shape, q.tobytes()), lambda: mo.sigma_min(robot, q))


def check_start_margin(p: Problem, robot: Robot) -> None:
    """The start keeps ``sigma_min(J*) >= solver.sigma_margin`` [m/rad] (when the margin is > 0)."""
    margin = p.solver.sigma_margin
    if margin <= 0:
        return
    s0 = start_sigma(robot, p.start.q)
    if s0 < margin:
        raise ProblemError(f"the start configuration is within the singularity margin: "
                           f"sigma_min(J*) = {s0:.4g} < solver.sigma_margin = {margin:.4g}",
                           field="start.q", value=p.start.q.tolist(),
                           allowed=f"configurations with sigma_min(J*) >= {margin:.4g}",
                           hint="move the start away from the dynamic singularity or lower "
                                "solver.sigma_margin")


def check_physics(p: Problem, robot: Robot) -> None:
    """Start clear of obstacles and singularities, goal inside the reachable shell."""
    check_obstacles_clear(p, robot)
    check_start_margin(p, robot)
    check_goal_reachable(p, robot)
