"""Problem specifications: TOML files in ``problems/``, validation, overrides.

A problem says *what* to plan (robot, mode, start, goal, horizon, objective,
limits, obstacles, solver options); the transcription and the solver are
separate steps (:mod:`ffplan.planner.ocp.structure`, :mod:`ffplan.planner.ocp`).

Top-level keys of a problem (a TOML file or the same dict inline)::

    name, description
    robot       = "planar3"              # a shipped robot, or a table {urdf, root, ee_frame}
    mode        = "free-floating"        # | "free-flying"
    [start]     q (n) [rad]; base (3|7, default identity) planar [x, y, theta], spatial [x y z qx qy qz qw]
    [goal]      ee_position (2|3) [m] in W; base_attitude (planar theta [rad] | spatial quaternion xyzw
                | "start" = restore the start attitude); ee_orientation (spatial only, quaternion xyzw)
    [horizon]   duration [s]; intervals N; free_time (bool); max_duration [s]; min_duration [s]
    [objective] type = "effort" | "fuel" | "attitude" | "time"; weights = {effort, fuel, attitude, time, rate}
    [limits]    joint (bool: URDF position limits, default true); rate [rad/s] (scalar or n, default URDF);
                torque [N m] (scalar or n, optional: enforced via the torque constraint);
                piw (bool: PIW radius band constraint, default false)
    [[obstacles]] {type = "sphere", center, radius} | {type = "box", center, half_extents}   (in W)
    [solver]    time_budget_s, max_iter, tol, seed (RNG seed), initial_guess ("ompl" | "straight"),
                sigma_margin (sigma_min(J*) >= margin), nlpsol ("ipopt" | "fatrop"), warm_start (bool),
                diagnose (bool, default true: an INFEASIBLE fixed-duration plan is re-solved at 3x the
                duration and with a free final time to suggest a duration, :mod:`ffplan.planner.planning.api`)

Every error is typed (:class:`~ffplan.planner.errors.ProblemError` and friends) and
names the dotted field path, the value and what is allowed.

Public API: :func:`load_problem`, :func:`deep_merge`, :func:`parse_set`,
:func:`list_problems`, :func:`reach_radii`, :class:`Problem` (``to_dict``,
``structure_key``, ``robot_model``).
"""
from __future__ import annotations

import copy
import difflib
import functools
import json
import logging
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ffplan.planner.errors import ProblemError, UnknownProblemError, UnreachableGoalError
from ffplan.planner.model.robot import PROBLEMS_DIR, Robot, get_robot, load_robot, robot_catalog

log = logging.getLogger(__name__)

MODES = ("free-floating", "free-flying")
OBJECTIVES = ("effort", "fuel", "attitude", "time")
WEIGHT_KEYS = ("effort", "fuel", "attitude", "time", "rate")
INITIAL_GUESSES = ("ompl", "straight")
NLPSOLS = ("ipopt", "fatrop")
OBSTACLE_TYPES = ("sphere", "box")
REACH_TOL = 1e-6   # [m] slack on the reachable radius range

# The schema: section -> allowed keys (None = a leaf value at top level).
SCHEMA: dict[str, tuple[str, ...] | None] = {
    "name": None, "description": None, "robot": None, "mode": None,
    "start": ("q", "base"),
    "goal": ("ee_position", "base_attitude", "ee_orientation"),
    "horizon": ("duration", "intervals", "free_time", "max_duration", "min_duration"),
    "objective": ("type", "weights"),
    "limits": ("joint", "rate", "torque", "piw"),
    "obstacles": None,
    "solver": ("time_budget_s", "max_iter", "tol", "seed", "initial_guess", "sigma_margin",
               "nlpsol", "warm_start", "diagnose"),
}
ROBOT_TABLE_KEYS = ("urdf", "root", "ee_frame")
OBSTACLE_KEYS = {"sphere": ("type", "center", "radius"), "box": ("type", "center", "half_extents")}
SOLVER_DEFAULTS = {"time_budget_s": 10.0, "max_iter": 500, "tol": 1e-8, "seed": 0,
                   "initial_guess": "ompl", "sigma_margin": 0.02, "nlpsol": "ipopt",
                   "warm_start": True, "diagnose": True}


# --------------------------------------------------------------------------------------------
# dataclasses
# --------------------------------------------------------------------------------------------
def _ro(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Start:
    """Start state (at rest). ``q`` [rad] shape (n,); ``base`` pose in W, shape (3,) or (7,)."""

    q: np.ndarray
    base: np.ndarray


@dataclass(frozen=True, eq=False)
class Goal:
    """Goal in W.

    ``ee_position`` [m] shape (2,) or (3,); ``base_attitude``: planar theta [rad]
    (float), spatial quaternion xyzw shape (4,), or None; ``ee_orientation``:
    spatial quaternion xyzw shape (4,) or None.
    """

    ee_position: np.ndarray
    base_attitude: Any = None
    ee_orientation: np.ndarray | None = None


@dataclass(frozen=True)
class Horizon:
    """Time horizon. ``duration`` [s] (the initial guess when ``free_time``), ``intervals`` N."""

    duration: float
    intervals: int
    free_time: bool = False
    max_duration: float | None = None
    min_duration: float | None = None

    @property
    def dt(self) -> float:
        """Interval length at the nominal duration [s]."""
        return self.duration / self.intervals


@dataclass(frozen=True)
class Objective:
    """Objective ``type`` and optional non-negative ``weights`` (keys in WEIGHT_KEYS)."""

    type: str
    weights: dict = field(default_factory=dict)

    def weight(self, key: str, default: float = 0.0) -> float:
        """A weight by name, ``default`` if not given."""
        return float(self.weights.get(key, default))


@dataclass(frozen=True, eq=False)
class Limits:
    """Limits. ``joint``: enforce URDF position limits; ``lower``/``upper`` [rad] shape (n,)
    (the URDF's; ±inf when ``joint`` is false); ``rate`` [rad/s] shape (n,);
    ``torque`` [N m] shape (n,) or None; ``piw``: PIW radius band constraint."""

    joint: bool
    lower: np.ndarray
    upper: np.ndarray
    rate: np.ndarray
    torque: np.ndarray | None
    piw: bool = False


@dataclass(frozen=True, eq=False)
class Obstacle:
    """A sphere (``radius`` [m]) or an axis-aligned box (``half_extents`` [m], shape (2|3,)) in W."""

    type: str
    center: np.ndarray
    radius: float | None = None
    half_extents: np.ndarray | None = None

    def distance(self, p) -> float:
        """Signed distance from point ``p`` (shape (2|3,)) to the obstacle [m] (< 0 inside)."""
        p = np.asarray(p, dtype=float)
        if self.type == "sphere":
            return float(np.linalg.norm(p - self.center) - self.radius)
        d = np.abs(p - self.center) - self.half_extents
        outside = np.linalg.norm(np.maximum(d, 0.0))
        inside = min(float(np.max(d)), 0.0)
        return float(outside + inside)

    def to_dict(self) -> dict:
        d = {"type": self.type, "center": self.center.tolist()}
        if self.type == "sphere":
            d["radius"] = self.radius
        else:
            d["half_extents"] = self.half_extents.tolist()
        return d


@dataclass(frozen=True)
class SolverOptions:
    """Solver options: wall-time budget [s], Ipopt max_iter and tol, RNG seed, initial guess,
    singularity margin for sigma_min(J*) [m/rad], NLP solver plugin, warm start, and whether an
    INFEASIBLE fixed-duration plan is diagnosed (re-solved at a longer duration, ffplan.planner.planning.api)."""

    time_budget_s: float = 10.0
    max_iter: int = 500
    tol: float = 1e-8
    seed: int = 0
    initial_guess: str = "ompl"
    sigma_margin: float = 0.02
    nlpsol: str = "ipopt"
    warm_start: bool = True
    diagnose: bool = True


@dataclass(frozen=True, eq=False)
class Problem:
    """A validated planning problem (see the module docstring for the keys).

    ``robot`` is the spec as given (a shipped name or a dict {urdf, root,
    ee_frame}); :meth:`robot_model` returns the loaded :class:`Robot`.
    """

    name: str
    description: str
    robot: Any
    mode: str
    start: Start
    goal: Goal
    horizon: Horizon
    objective: Objective
    limits: Limits
    obstacles: tuple
    solver: SolverOptions
    source: str | None = None   # file the problem came from (not part of to_dict)

    # --- convenience --------------------------------------------------------------------
    def robot_model(self) -> Robot:
        """The robot (cached get_robot / load_robot)."""
        return _robot_from_spec(self.robot)

    @property
    def free_floating(self) -> bool:
        return self.mode == "free-floating"

    @property
    def planar(self) -> bool:
        return self.robot_model().planar

    @property
    def n(self) -> int:
        return self.robot_model().n

    def t_knots(self, duration: float | None = None) -> np.ndarray:
        """Uniform knot times [s] over the (nominal) duration. Shape (N+1,)."""
        T = self.horizon.duration if duration is None else duration
        return np.linspace(0.0, T, self.horizon.intervals + 1)

    def start_com(self) -> np.ndarray:
        """System CM at the start in W [m]. Shape (3,) (fixed under free-floating motion)."""
        return self.robot_model().com(self.start.base, self.start.q)

    # --- serialisation ------------------------------------------------------------------
    def to_dict(self) -> dict:
        """A JSON-able dict that :func:`load_problem` accepts back (round trip)."""
        r = self.robot_model()
        robot = self.robot if isinstance(self.robot, str) else {
            "urdf": r.relpath(), "root": r.root, "ee_frame": r.ee_frame}
        goal: dict = {"ee_position": self.goal.ee_position.tolist()}
        if self.goal.base_attitude is not None:
            ba = self.goal.base_attitude
            goal["base_attitude"] = float(ba) if np.ndim(ba) == 0 else np.asarray(ba).tolist()
        if self.goal.ee_orientation is not None:
            goal["ee_orientation"] = self.goal.ee_orientation.tolist()
        hz: dict = {"duration": self.horizon.duration, "intervals": self.horizon.intervals}
        if self.horizon.free_time:
            hz["free_time"] = True
        if self.horizon.max_duration is not None:
            hz["max_duration"] = self.horizon.max_duration
        if self.horizon.min_duration is not None:
            hz["min_duration"] = self.horizon.min_duration
        lim: dict = {"joint": self.limits.joint, "rate": self.limits.rate.tolist(),
                     "piw": self.limits.piw}
        if self.limits.torque is not None:
            lim["torque"] = self.limits.torque.tolist()
        obj: dict = {"type": self.objective.type}
        if self.objective.weights:
            obj["weights"] = {k: float(v) for k, v in self.objective.weights.items()}
        s = self.solver
        return {
            "name": self.name, "description": self.description, "robot": robot, "mode": self.mode,
            "start": {"q": self.start.q.tolist(), "base": self.start.base.tolist()},
            "goal": goal, "horizon": hz, "objective": obj, "limits": lim,
            "obstacles": [o.to_dict() for o in self.obstacles],
            "solver": {"time_budget_s": s.time_budget_s, "max_iter": s.max_iter, "tol": s.tol,
                       "seed": s.seed, "initial_guess": s.initial_guess,
                       "sigma_margin": s.sigma_margin, "nlpsol": s.nlpsol,
                       "warm_start": s.warm_start, "diagnose": s.diagnose},
        }

    def structure_key(self) -> tuple:
        """What determines the NLP's shape (hashable), so built NLPs can be cached.

        Includes the robot, mode, N, free final time, the objective type and
        weights, which constraints are present (attitude goal, ee orientation
        goal, joint / torque limits, PIW band, sigma margin > 0) and the
        number and types of obstacles.  Start, goal values, duration, rate and
        torque values, obstacle geometry and the margin's value are *not* in
        the key: a transcription that is cached by this key must take them as
        parameters (or variable bounds).
        """
        r = self.robot_model()
        robot_key = self.robot if isinstance(self.robot, str) else (
            str(r.urdf_path.resolve()), r.root, r.ee_frame)
        return (
            robot_key, self.mode, self.horizon.intervals, self.horizon.free_time,
            self.objective.type, tuple(sorted((k, float(v)) for k, v in self.objective.weights.items())),
            self.goal.base_attitude is not None, self.goal.ee_orientation is not None,
            self.limits.joint, self.limits.torque is not None, self.limits.piw,
            self.solver.sigma_margin > 0, tuple(o.type for o in self.obstacles),
        )


# --------------------------------------------------------------------------------------------
# robots
# --------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=32)
def _robot_table(urdf: str, root: str, ee_frame: str) -> Robot:
    return load_robot(urdf, root, ee_frame)


def _robot_from_spec(spec) -> Robot:
    if isinstance(spec, str):
        return get_robot(spec)
    return _robot_table(str(spec["urdf"]), str(spec["root"]), str(spec["ee_frame"]))


def _sample_radii(robot: Robot, lower, upper, about: str, n_samples: int, rng):
    """R(q) for random q: |p_E - c| (about="cm") or |p_E - p_mount| (about="mount")."""
    import pinocchio as pin
    model, data = robot.model, robot.data
    base = robot.identity_base()
    k = robot.ee_dim

    def radius(q):
        qf = robot.qfull(base, q)
        pin.framesForwardKinematics(model, data, qf)
        p = data.oMf[robot.ee_id].translation[:k]
        if about == "cm":
            c = pin.centerOfMass(model, data, qf, False)[:k]
        else:
            c = data.oMi[2].translation[:k]
        return float(np.linalg.norm(p - c))

    Q = rng.uniform(lower, upper, size=(n_samples, robot.n))
    R = np.array([radius(q) for q in Q])
    return Q, R, radius


def _polish_min(f, q0, lower, upper, iters: int = 60, h: float = 1e-6):
    """Projected gradient descent with finite-difference gradients and backtracking (box bounds)."""
    q = np.clip(np.asarray(q0, dtype=float), lower, upper)
    fq = f(q)
    step = 0.2
    for _ in range(iters):
        g = np.array([(f(np.clip(q + h * e, lower, upper)) - f(np.clip(q - h * e, lower, upper)))
                      / (2 * h) for e in np.eye(len(q))])
        gn = float(np.linalg.norm(g))
        if gn < 1e-10:
            break
        while step > 1e-8:
            qn = np.clip(q - step * g / gn, lower, upper)
            fn = f(qn)
            if fn < fq:
                q, fq = qn, fn
                step *= 1.5
                break
            step *= 0.5
        else:
            break
    return q, fq


@functools.lru_cache(maxsize=64)
def _reach_radii_cached(robot_id: int, about: str, joint_limits: bool):
    robot = _ROBOT_REGISTRY[robot_id]
    lower = robot.lower if joint_limits else -np.pi * np.ones(robot.n)
    upper = robot.upper if joint_limits else np.pi * np.ones(robot.n)
    rng = np.random.default_rng(12345)
    Q, R, radius = _sample_radii(robot, lower, upper, about, 3000, rng)
    out = []
    for sign in (1.0, -1.0):     # min then max
        best = float(np.min(sign * R))
        for i in np.argsort(sign * R)[:3]:
            _, fq = _polish_min(lambda q: sign * radius(q), Q[i], lower, upper)
            best = min(best, float(fq))
        out.append(sign * best)
    return max(out[0], 0.0), out[1]


_ROBOT_REGISTRY: dict[int, Robot] = {}


def reach_radii(robot: Robot, about: str = "cm", joint_limits: bool = True) -> tuple[float, float]:
    """Reachable radius range ``(r_min, r_max)`` [m] of the end effector.

    ``about="cm"``: R(q) = |p_E - c| about the system CM (free-floating, Sec.
    VI-F; base-attitude independent); ``about="mount"``: |p_E - p_joint1|
    with the base fixed (free-flying).  Planar robots use the in-plane
    distance.  Found by sampling 3000 configurations inside the joint limits
    and polishing the best three by projected gradient descent (cached per robot).
    """
    _ROBOT_REGISTRY[id(robot)] = robot
    return _reach_radii_cached(id(robot), about, joint_limits)


# --------------------------------------------------------------------------------------------
# overrides and --set
# --------------------------------------------------------------------------------------------
def deep_merge(base: dict, overrides: dict | None) -> dict:
    """Recursive merge of ``overrides`` over ``base`` (new dict; inputs untouched).

    Tables merge key by key; any other value (scalars, lists — also the
    ``obstacles`` array) replaces the base value.  Unknown keys are kept and
    rejected later by the validation.  Raises :class:`ProblemError` when the
    overrides are not a table.
    """
    out = copy.deepcopy(base)
    if overrides is None:
        return out
    if not isinstance(overrides, dict):
        raise ProblemError("overrides must be a table (dict)", field="overrides",
                           value=overrides, allowed="a partial problem with the same keys")

    def rec(dst, src, path):
        for k, v in src.items():
            if isinstance(v, dict) and isinstance(dst.get(k), dict):
                rec(dst[k], v, f"{path}{k}.")
            else:
                dst[k] = copy.deepcopy(v)
    rec(out, overrides, "")
    return out


def _parse_value(text: str):
    try:
        return json.loads(text)
    except ValueError:
        pass
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_set(items) -> dict:
    """``["goal.ee_position=[1.2,0.4]", "horizon.intervals=30"]`` -> nested override dict.

    Values are parsed as JSON, else as a TOML value (``nan``, ``true``,
    ``'str'``, inline tables), else kept as a string.  Raises
    :class:`ProblemError` (field ``--set``) for an item without ``=`` or with
    an empty path component, or when one item sets a key inside another
    item's scalar.
    """
    out: dict = {}
    for item in items or ():
        if not isinstance(item, str) or "=" not in item:
            raise ProblemError("--set needs KEY=VALUE", field="--set", value=item,
                               allowed="dotted.key=value, e.g. goal.ee_position=[1.2,0.4]")
        key, text = item.split("=", 1)
        parts = [p.strip() for p in key.strip().split(".")]
        if not parts or any(not p for p in parts):
            raise ProblemError("--set key has an empty component", field="--set", value=item,
                               allowed="dotted.key=value, e.g. horizon.intervals=30")
        d = out
        for i, p in enumerate(parts[:-1]):
            nxt = d.setdefault(p, {})
            if not isinstance(nxt, dict):
                raise ProblemError("--set assigns inside a value that is not a table",
                                   field=".".join(parts[: i + 1]), value=item,
                                   allowed="keys of a table")
            d = nxt
        d[parts[-1]] = _parse_value(text.strip())
    return out


# --------------------------------------------------------------------------------------------
# loading
# --------------------------------------------------------------------------------------------
def list_problems() -> list[tuple[str, str]]:
    """The shipped problems: ``[(name, one-line description), ...]`` sorted by name."""
    out = []
    for p in sorted(PROBLEMS_DIR.glob("*.toml")):
        try:
            with open(p, "rb") as f:
                d = tomllib.load(f)
            desc = str(d.get("description", "")).strip().splitlines()
            out.append((p.stem, desc[0] if desc else ""))
        except (OSError, tomllib.TOMLDecodeError) as exc:
            log.warning("cannot read problem file %s: %s", p, exc)
    return out


def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(f"problem file {path} is not valid TOML: {exc}", field="file",
                           value=str(path), allowed="TOML") from exc
    except OSError as exc:
        raise ProblemError(f"cannot read problem file {path}: {exc}", field="file",
                           value=str(path)) from exc


def load_problem(spec, overrides: dict | None = None) -> Problem:
    """Load and validate a problem.

    Args:
        spec: a shipped problem name (``problems/<name>.toml``), a path to a
            TOML file, a dict (inline problem, e.g. from the service) or a
            :class:`Problem` (re-validated from its ``to_dict``).
        overrides: a partial problem deep-merged over the spec (:func:`deep_merge`).

    Raises:
        UnknownProblemError: unknown name (the known ones are listed).
        ProblemError: invalid field (``field`` is the dotted path).
        UnreachableGoalError: the goal lies outside the reachable radius range.
        RobotError: the robot cannot be loaded (unknown name, bad URDF, ...).
    """
    source = None
    base_dir = None
    if isinstance(spec, Problem):
        raw, source = spec.to_dict(), spec.source
    elif isinstance(spec, dict):
        raw = copy.deepcopy(spec)
    elif isinstance(spec, (str, Path)):
        s = str(spec)
        p = Path(s)
        looks_like_path = isinstance(spec, Path) or s.endswith(".toml") or "/" in s or p.is_file()
        if looks_like_path:
            if not p.is_file():
                raise UnknownProblemError(f"problem file not found: {s}", field="problem", value=s,
                                          allowed="a problem name or an existing .toml file",
                                          hint=f"known problems: {', '.join(n for n, _ in list_problems())}")
            raw = _read_toml(p)
            source, base_dir = str(p), p.resolve().parent
            raw.setdefault("name", p.stem)
        else:
            p = PROBLEMS_DIR / f"{s}.toml"
            if not p.is_file():
                names = [n for n, _ in list_problems()]
                close = difflib.get_close_matches(s, names, n=1)
                raise UnknownProblemError(f"unknown problem {s!r}", field="problem", value=s,
                                          allowed=", ".join(names),
                                          hint=f"did you mean {close[0]!r}?" if close else
                                          "or give a path to a .toml file")
            raw = _read_toml(p)
            source, base_dir = str(p), p.parent
            raw.setdefault("name", s)
    else:
        raise ProblemError("a problem is a name, a path or a table", field="problem",
                           value=type(spec).__name__, allowed="str | path | dict")
    raw = deep_merge(raw, overrides)
    return _validate(raw, source=source, base_dir=base_dir)


# --------------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------------
def _unknown(key: str, path: str, allowed) -> ProblemError:
    allowed = list(allowed)
    close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.5)
    hint = f"did you mean {(path + close[0])!r}?" if close else None
    return ProblemError(f"unknown key {path + key!r}", field=path + key, value=key,
                        allowed=", ".join(allowed), hint=hint)


def _check_keys(d: dict, allowed, path: str):
    for k in d:
        if k not in allowed:
            raise _unknown(str(k), path, allowed)


def _table(raw: dict, key: str, required: bool = False) -> dict:
    if key not in raw:
        if required:
            raise ProblemError(f"missing table [{key}]", field=key, allowed="a table")
        return {}
    v = raw[key]
    if not isinstance(v, dict):
        raise ProblemError(f"{key} must be a table", field=key, value=v, allowed="a table")
    return v


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _float(v, fld: str, *, positive=False, nonneg=False, allowed=None) -> float:
    if not _is_num(v):
        raise ProblemError(f"{fld} must be a number", field=fld, value=v,
                           allowed=allowed or "a finite number")
    x = float(v)
    if not math.isfinite(x):
        raise ProblemError(f"{fld} must be finite", field=fld, value=v,
                           allowed=allowed or "a finite number")
    if positive and not x > 0:
        raise ProblemError(f"{fld} must be positive", field=fld, value=v, allowed=allowed or "> 0")
    if nonneg and x < 0:
        raise ProblemError(f"{fld} must be non-negative", field=fld, value=v,
                           allowed=allowed or ">= 0")
    return x


def _int(v, fld: str, *, minimum: int | None = None) -> int:
    if not isinstance(v, int) or isinstance(v, bool):
        raise ProblemError(f"{fld} must be an integer", field=fld, value=v,
                           allowed="an integer" + (f" >= {minimum}" if minimum is not None else ""))
    if minimum is not None and v < minimum:
        raise ProblemError(f"{fld} must be >= {minimum}", field=fld, value=v,
                           allowed=f"an integer >= {minimum}")
    return int(v)


def _bool(v, fld: str) -> bool:
    if not isinstance(v, bool):
        raise ProblemError(f"{fld} must be true or false", field=fld, value=v, allowed="true | false")
    return v


def _str(v, fld: str, choices=None) -> str:
    if not isinstance(v, str):
        raise ProblemError(f"{fld} must be a string", field=fld, value=v,
                           allowed=" | ".join(choices) if choices else "a string")
    if choices is not None and v not in choices:
        close = difflib.get_close_matches(v, list(choices), n=1)
        raise ProblemError(f"{fld} {v!r} is not one of {', '.join(choices)}", field=fld, value=v,
                           allowed=" | ".join(choices),
                           hint=f"did you mean {close[0]!r}?" if close else None)
    return v


def _vec(v, fld: str, lengths, *, positive=False, what="") -> np.ndarray:
    lengths = (lengths,) if isinstance(lengths, int) else tuple(lengths)
    allowed = f"a list of {' or '.join(map(str, lengths))} finite numbers{what}"
    if not isinstance(v, (list, tuple)):
        raise ProblemError(f"{fld} must be a list", field=fld, value=v, allowed=allowed)
    if len(v) not in lengths:
        raise ProblemError(f"{fld} has length {len(v)}", field=fld, value=v, allowed=allowed)
    out = [_float(x, f"{fld}[{i}]", positive=positive, allowed=allowed) for i, x in enumerate(v)]
    return np.array(out, dtype=float)


def _scalar_or_vec(v, fld: str, n: int) -> np.ndarray:
    if _is_num(v):
        return np.full(n, _float(v, fld, positive=True, allowed=f"a number > 0 or a list of {n}"))
    return _vec(v, fld, n, positive=True, what=" > 0")


def _quat(v, fld: str) -> np.ndarray:
    qv = _vec(v, fld, 4, what=" (quaternion x y z w)")
    nrm = float(np.linalg.norm(qv))
    if abs(nrm - 1.0) > 1e-3:
        raise ProblemError(f"{fld} is not a unit quaternion (norm {nrm:.6g})", field=fld,
                           value=list(v), allowed="a unit quaternion [x, y, z, w]",
                           hint="normalise it")
    return qv / nrm


# --------------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------------
def _validate(raw: dict, source: str | None = None, base_dir: Path | None = None) -> Problem:
    if not isinstance(raw, dict):
        raise ProblemError("a problem must be a table", field="problem", value=raw, allowed="a table")
    _check_keys(raw, SCHEMA, "")
    for sec, keys in SCHEMA.items():
        if keys is not None and sec in raw:
            _check_keys(_table(raw, sec), keys, sec + ".")

    name = raw.get("name", "inline")
    name = _str(name, "name")
    desc = _str(raw.get("description", ""), "description")

    # --- robot ------------------------------------------------------------------------
    if "robot" not in raw:
        raise ProblemError("missing key 'robot'", field="robot",
                           allowed=", ".join(sorted(robot_catalog())) + " or {urdf, root, ee_frame}")
    rspec = raw["robot"]
    if isinstance(rspec, str):
        robot = get_robot(rspec)          # UnknownRobotError (field robot)
    elif isinstance(rspec, dict):
        _check_keys(rspec, ROBOT_TABLE_KEYS, "robot.")
        for k in ROBOT_TABLE_KEYS:
            if k not in rspec:
                raise ProblemError(f"missing key 'robot.{k}'", field=f"robot.{k}",
                                   allowed="robot = {urdf, root, ee_frame}")
            _str(rspec[k], f"robot.{k}")
        urdf = Path(rspec["urdf"])
        if not urdf.is_absolute() and base_dir is not None and (base_dir / urdf).exists():
            urdf = base_dir / urdf
        rspec = {"urdf": str(urdf), "root": rspec["root"], "ee_frame": rspec["ee_frame"]}
        robot = _robot_from_spec(rspec)
    else:
        raise ProblemError("robot must be a shipped robot name or a table", field="robot",
                           value=rspec, allowed=", ".join(sorted(robot_catalog()))
                           + " or {urdf, root, ee_frame}")
    n, planar = robot.n, robot.planar

    mode = _str(raw.get("mode", "free-floating"), "mode", MODES)

    # --- limits (needed for the start check) ------------------------------------------
    lim = _table(raw, "limits")
    joint = _bool(lim.get("joint", True), "limits.joint")
    rate = (_scalar_or_vec(lim["rate"], "limits.rate", n) if "rate" in lim
            else np.array(robot.velocity_limit, dtype=float))
    torque = _scalar_or_vec(lim["torque"], "limits.torque", n) if "torque" in lim else None
    piw = _bool(lim.get("piw", False), "limits.piw")
    lower = robot.lower if joint else np.full(n, -np.inf)
    upper = robot.upper if joint else np.full(n, np.inf)
    limits = Limits(joint=joint, lower=_ro(lower), upper=_ro(upper), rate=_ro(rate),
                    torque=None if torque is None else _ro(torque), piw=piw)

    # --- start --------------------------------------------------------------------------
    st = _table(raw, "start", required=True)
    if "q" not in st:
        raise ProblemError("missing key 'start.q'", field="start.q",
                           allowed=f"a list of {n} joint angles [rad]")
    q0 = _vec(st["q"], "start.q", n, what=f" (robot {robot.name} has {n} joints)")
    if joint:
        for i in range(n):
            if not (robot.lower[i] <= q0[i] <= robot.upper[i]):
                raise ProblemError(f"start.q[{i}] = {q0[i]:.6g} rad is outside the joint limits",
                                   field=f"start.q[{i}]", value=float(q0[i]),
                                   allowed=f"[{robot.lower[i]:.6g}, {robot.upper[i]:.6g}] rad "
                                           f"({robot.joint_names[i]})",
                                   hint="or set limits.joint = false")
    if "base" in st:
        b = _vec(st["base"], "start.base", robot.pose_dim,
                 what=" (planar [x, y, theta])" if planar else " ([x y z qx qy qz qw])")
        if not planar:
            b[3:7] = _quat(list(b[3:7]), "start.base[3:7]")
    else:
        b = robot.identity_base()
    start = Start(q=_ro(q0), base=_ro(b))

    # --- goal ---------------------------------------------------------------------------
    gl = _table(raw, "goal", required=True)
    if "ee_position" not in gl:
        raise ProblemError("missing key 'goal.ee_position'", field="goal.ee_position",
                           allowed=f"a list of {robot.ee_dim} numbers [m] in W")
    gpos = _vec(gl["ee_position"], "goal.ee_position", robot.ee_dim, what=" [m] in W")
    battitude = None
    if "base_attitude" in gl:
        v = gl["base_attitude"]
        if mode == "free-flying":
            raise ProblemError("goal.base_attitude is not used in free-flying mode: the jets hold "
                               "the base at its start pose", field="goal.base_attitude", value=v,
                               allowed="no base_attitude with mode = 'free-flying'",
                               hint="use mode = 'free-floating' or drop goal.base_attitude")
        if v == "start":
            battitude = robot.base_attitude(b)
            if not planar:
                battitude = _ro(battitude)
        elif planar:
            battitude = _float(v, "goal.base_attitude", allowed="theta [rad] or \"start\"")
        else:
            battitude = _ro(_quat(v, "goal.base_attitude"))
    eori = None
    if "ee_orientation" in gl:
        if planar:
            raise ProblemError("goal.ee_orientation is for spatial robots only",
                               field="goal.ee_orientation", value=gl["ee_orientation"],
                               allowed="spatial robots (quaternion xyzw)")
        eori = _ro(_quat(gl["ee_orientation"], "goal.ee_orientation"))
    goal = Goal(ee_position=_ro(gpos), base_attitude=battitude, ee_orientation=eori)

    # --- horizon ------------------------------------------------------------------------
    hz = _table(raw, "horizon", required=True)
    for k in ("duration", "intervals"):
        if k not in hz:
            raise ProblemError(f"missing key 'horizon.{k}'", field=f"horizon.{k}",
                               allowed="duration [s] > 0" if k == "duration" else "an integer >= 1")
    T = _float(hz["duration"], "horizon.duration", positive=True, allowed="a duration > 0 s")
    N = _int(hz["intervals"], "horizon.intervals", minimum=1)
    free_time = _bool(hz.get("free_time", False), "horizon.free_time")
    tmax = tmin = None
    if "max_duration" in hz:
        tmax = _float(hz["max_duration"], "horizon.max_duration", positive=True)
    if "min_duration" in hz:
        tmin = _float(hz["min_duration"], "horizon.min_duration", nonneg=True)
    if (tmax is not None or tmin is not None) and not free_time:
        raise ProblemError("horizon.max_duration / min_duration need free_time = true",
                           field="horizon.max_duration" if tmax is not None else "horizon.min_duration",
                           value=tmax if tmax is not None else tmin,
                           allowed="only with horizon.free_time = true")
    if free_time:
        if tmax is None:
            tmax = 3.0 * T
        if tmin is None:
            tmin = 0.0
        if not tmin < tmax:
            raise ProblemError("horizon.min_duration must be below horizon.max_duration",
                               field="horizon.min_duration", value=tmin,
                               allowed=f"< max_duration = {tmax:g} s")
        if not tmin <= T <= tmax:
            raise ProblemError("horizon.duration (the initial guess) is outside "
                               "[min_duration, max_duration]", field="horizon.duration", value=T,
                               allowed=f"[{tmin:g}, {tmax:g}] s")
    horizon = Horizon(duration=T, intervals=N, free_time=free_time, max_duration=tmax,
                      min_duration=tmin)

    # --- objective ----------------------------------------------------------------------
    ob = _table(raw, "objective")
    otype = _str(ob.get("type", "effort"), "objective.type", OBJECTIVES)
    weights = {}
    if "weights" in ob:
        w = ob["weights"]
        if not isinstance(w, dict):
            raise ProblemError("objective.weights must be a table", field="objective.weights",
                               value=w, allowed="{" + ", ".join(WEIGHT_KEYS) + "} >= 0")
        _check_keys(w, WEIGHT_KEYS, "objective.weights.")
        weights = {k: _float(v, f"objective.weights.{k}", nonneg=True) for k, v in w.items()}
    if otype == "fuel" and mode != "free-flying":
        raise ProblemError("objective 'fuel' needs mode = 'free-flying' (a free-floating robot "
                           "uses no fuel)", field="objective.type", value=otype,
                           allowed="effort | attitude | time for free-floating")
    if otype == "attitude" and mode != "free-floating":
        raise ProblemError("objective 'attitude' needs mode = 'free-floating' (the jets hold the "
                           "base attitude in free-flying mode)", field="objective.type",
                           value=otype, allowed="effort | fuel | time for free-flying")
    if otype == "time" and not free_time:
        raise ProblemError("objective 'time' needs a free final time", field="horizon.free_time",
                           value=free_time, allowed="true with objective.type = 'time'",
                           hint="set horizon.free_time = true and horizon.max_duration")
    objective = Objective(type=otype, weights=weights)

    # --- obstacles ----------------------------------------------------------------------
    obs_raw = raw.get("obstacles", [])
    if not isinstance(obs_raw, list):
        raise ProblemError("obstacles must be an array of tables", field="obstacles",
                           value=obs_raw, allowed="[[obstacles]] entries")
    obstacles = []
    k = robot.ee_dim
    for i, o in enumerate(obs_raw):
        fld = f"obstacles[{i}]"
        if not isinstance(o, dict):
            raise ProblemError(f"{fld} must be a table", field=fld, value=o,
                               allowed="{type, center, radius | half_extents}")
        if "type" not in o:
            raise ProblemError(f"missing key '{fld}.type'", field=f"{fld}.type",
                               allowed=" | ".join(OBSTACLE_TYPES))
        ot = _str(o["type"], f"{fld}.type", OBSTACLE_TYPES)
        _check_keys(o, OBSTACLE_KEYS[ot], fld + ".")
        for key in OBSTACLE_KEYS[ot][1:]:
            if key not in o:
                raise ProblemError(f"missing key '{fld}.{key}'", field=f"{fld}.{key}",
                                   allowed=", ".join(OBSTACLE_KEYS[ot]))
        c = _vec(o["center"], f"{fld}.center", k, what=" [m] in W")
        if ot == "sphere":
            obstacles.append(Obstacle("sphere", _ro(c),
                                      radius=_float(o["radius"], f"{fld}.radius", positive=True)))
        else:
            he = _vec(o["half_extents"], f"{fld}.half_extents", k, positive=True, what=" > 0 [m]")
            obstacles.append(Obstacle("box", _ro(c), half_extents=_ro(he)))

    # --- solver -------------------------------------------------------------------------
    sv = {**SOLVER_DEFAULTS, **_table(raw, "solver")}
    solver = SolverOptions(
        time_budget_s=_float(sv["time_budget_s"], "solver.time_budget_s", positive=True),
        max_iter=_int(sv["max_iter"], "solver.max_iter", minimum=1),
        tol=_float(sv["tol"], "solver.tol", positive=True),
        seed=_int(sv["seed"], "solver.seed", minimum=0),
        initial_guess=_str(sv["initial_guess"], "solver.initial_guess", INITIAL_GUESSES),
        sigma_margin=_float(sv["sigma_margin"], "solver.sigma_margin", nonneg=True),
        nlpsol=_str(sv["nlpsol"], "solver.nlpsol", NLPSOLS),
        warm_start=_bool(sv["warm_start"], "solver.warm_start"),
        diagnose=_bool(sv["diagnose"], "solver.diagnose"),
    )

    problem = Problem(name=name, description=desc, robot=rspec, mode=mode, start=start, goal=goal,
                      horizon=horizon, objective=objective, limits=limits,
                      obstacles=tuple(obstacles), solver=solver, source=source)
    _check_physics(problem, robot)
    return problem


def _check_physics(p: Problem, robot: Robot) -> None:
    """Checks that need the model: start clear of obstacles and singularities, goal reachable."""
    from ffplan.planner.model import momentum as mo
    k = robot.ee_dim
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
    margin = p.solver.sigma_margin
    if margin > 0:
        s0 = mo.sigma_min_jstar(robot, p.start.q)
        if s0 < margin:
            raise ProblemError(f"the start configuration is within the singularity margin: "
                               f"sigma_min(J*) = {s0:.4g} < solver.sigma_margin = {margin:.4g}",
                               field="start.q", value=p.start.q.tolist(),
                               allowed=f"configurations with sigma_min(J*) >= {margin:.4g}",
                               hint="move the start away from the dynamic singularity or lower "
                                    "solver.sigma_margin")
    g = p.goal.ee_position
    if p.mode == "free-floating":
        about, centre = "cm", robot.com(p.start.base, p.start.q)[:k]
        what = "system CM (fixed under free-floating motion)"
    else:
        import pinocchio as pin
        pin.framesForwardKinematics(robot.model, robot.data, robot.qfull(p.start.base, p.start.q))
        about, centre = "mount", robot.data.oMi[2].translation[:k].copy()
        what = "arm mount (base held by the jets)"
    rmin, rmax = reach_radii(robot, about, p.limits.joint)
    d = float(np.linalg.norm(g - centre))
    if not (rmin - REACH_TOL <= d <= rmax + REACH_TOL):
        raise UnreachableGoalError(
            f"goal is {d:.4f} m from the {what}; the arm reaches [{rmin:.4f}, {rmax:.4f}] m",
            field="goal.ee_position", value=g.tolist(),
            allowed=f"|goal - {about}| in [{rmin:.4f}, {rmax:.4f}] m, {about} at "
                    f"{np.round(centre, 4).tolist()}",
            hint="move the goal into the reachable shell")
