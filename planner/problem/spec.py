"""The problem's data: frozen dataclasses of a validated planning problem.

A :class:`Problem` says *what* to plan (robot, mode, start, goal, horizon, objective,
limits, obstacles, solver options); :mod:`ffplan.planner.problem.validation` builds it
from a problem table and :mod:`ffplan.planner.problem.loading` reads the tables (TOML
files, dicts, overrides).  Arrays are read-only numpy arrays.
"""
from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ffplan.planner.costs import OBJECTIVE_TYPES
from ffplan.planner.model.robot import Robot, get_robot, load_robot

__all__ = ["MODES", "OBJECTIVES", "INITIAL_GUESSES", "NLPSOLS", "OBSTACLE_TYPES", "LIMIT_KINDS",
           "GOAL_TOL_M", "GOAL_ATT_TOL_RAD", "Start", "Goal",
           "Horizon", "Objective", "Limits", "Obstacle", "SolverOptions", "Problem",
           "robot_from_spec", "readonly"]

MODES = ("free-floating", "free-flying")
OBJECTIVES = OBJECTIVE_TYPES                 # "effort", "fuel", "attitude", "time"
INITIAL_GUESSES = ("ompl", "straight")
NLPSOLS = ("ipopt",)                         # fatrop: refused by the validation (UNSUPPORTED_NLPSOLS)
OBSTACLE_TYPES = ("sphere", "box", "capsule")
LIMIT_KINDS = ("position", "velocity", "effort")   # the URDF limits a problem may ignore (limits.ignore)
GOAL_TOL_M = 1e-4          # default goal.tolerance_m: replayed end effector at the goal [m]
GOAL_ATT_TOL_RAD = 1e-4    # default goal.attitude_tolerance_rad: replayed base attitude / ee
                           # orientation at its goal [rad]


def readonly(a) -> np.ndarray:
    """A float copy of ``a`` that cannot be written (the dataclasses below are frozen)."""
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@functools.lru_cache(maxsize=32)
def _robot_table(urdf: str, root: str, ee_frame: str) -> Robot:
    return load_robot(urdf, root, ee_frame)


def robot_from_spec(spec) -> Robot:
    """The robot of a problem's ``robot`` entry: a shipped name (:func:`get_robot`) or a table
    ``{urdf, root, ee_frame}`` (:func:`load_robot`); both cached by their (stable) values."""
    if isinstance(spec, str):
        return get_robot(spec)
    return _robot_table(str(spec["urdf"]), str(spec["root"]), str(spec["ee_frame"]))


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
    spatial quaternion xyzw shape (4,) or None.  ``tolerance_m`` [m] and
    ``attitude_tolerance_rad`` [rad]: how far the *replayed* plan may end from them and be
    ``solved`` (:mod:`ffplan.planner.planning.verify`).
    """

    ee_position: np.ndarray
    base_attitude: Any = None
    ee_orientation: np.ndarray | None = None
    tolerance_m: float = GOAL_TOL_M
    attitude_tolerance_rad: float = GOAL_ATT_TOL_RAD


@dataclass(frozen=True)
class Horizon:
    """Time horizon. ``duration`` [s] (the initial guess when ``free_time``), ``intervals`` N.

    ``range``: the duration was given as bounds ``{min, max}`` (a free final time in
    ``[min_duration, max_duration]`` whose objective carries a time weight, docs/problems.md).
    """

    duration: float
    intervals: int
    free_time: bool = False
    max_duration: float | None = None
    min_duration: float | None = None
    range: bool = False

    @property
    def dt(self) -> float:
        """Interval length at the nominal duration [s]."""
        return self.duration / self.intervals


@dataclass(frozen=True)
class Objective:
    """Objective ``type`` (one of :data:`OBJECTIVES`), optional non-negative ``weights``
    (keys in :data:`ffplan.planner.costs.WEIGHT_KEYS`) and the fuel's ``lever_arm_m`` [m]:
    the fuel is ``int |f|_1 + |tau|_1 / lever_arm_m dt`` [N s] (default 1 m)."""

    type: str
    weights: dict = field(default_factory=dict)
    lever_arm_m: float = 1.0

    def weight(self, key: str, default: float = 0.0) -> float:
        """A weight by name, ``default`` if not given."""
        return float(self.weights.get(key, default))


@dataclass(frozen=True, eq=False)
class Limits:
    """Limits: the URDF's, tightened by the problem, never dropped unless ``ignore`` says so.

    ``joint``: enforce the URDF position limits (false iff ``"position"`` is ignored);
    ``lower``/``upper`` [rad] shape (n,) (the URDF's; ±inf when ignored); ``rate`` [rad/s]
    shape (n,) (the URDF velocity limits or tighter; inf where ignored); ``torque`` [N m]
    shape (n,) (the URDF effort limits or tighter; None when ``"effort"`` is ignored);
    ``piw``: PIW radius band constraint; ``ignore``: the URDF limits (of
    :data:`LIMIT_KINDS`) the problem declares it does not enforce; ``torque_default``: the
    torques are the URDF's (the problem sets no ``limits.torque``), so the OCP adds its torque
    constraint only when a solution needs it
    (:func:`ffplan.planner.planning.torque_limits.add_torque_limits`); ``body_clearance_m``: the
    arm's clearance from its spacecraft body [m] (None: off, ``limits.body_clearance_m =
    false``); ``body_default``: it is the default one (the problem does not set it, and
    :meth:`Problem.to_dict` leaves it out); the OCP keeps either with its rows from the start
    (:func:`ffplan.planner.ocp.structure.first_ocp`).
    """

    joint: bool
    lower: np.ndarray
    upper: np.ndarray
    rate: np.ndarray
    torque: np.ndarray | None
    piw: bool = False
    ignore: tuple = ()
    torque_default: bool = False
    body_clearance_m: float | None = None   # [m] arm-body clearance (ffplan.planner.model.body); None: off
    body_default: bool = False


@dataclass(frozen=True, eq=False)
class Obstacle:
    """An obstacle in W: a sphere (``radius`` [m]; a disc in the plane), an axis-aligned box
    (``half_extents`` [m], shape (2|3,)) or a capsule (the points within ``radius`` [m] of the
    segment ``center ± half_axis`` [m], shape (2|3,); a stadium in the plane)."""

    type: str
    center: np.ndarray
    radius: float | None = None
    half_extents: np.ndarray | None = None
    half_axis: np.ndarray | None = None

    def axis_ends(self) -> tuple[np.ndarray, np.ndarray]:
        """The capsule's axis segment ``(center - half_axis, center + half_axis)`` [m]."""
        return self.center - self.half_axis, self.center + self.half_axis

    def distance(self, p) -> float:
        """Signed distance from point ``p`` (shape (2|3,)) to the obstacle [m] (< 0 inside)."""
        p = np.asarray(p, dtype=float)
        if self.type == "sphere":
            return float(np.linalg.norm(p - self.center) - self.radius)
        if self.type == "capsule":
            a, b = self.axis_ends()
            ab = b - a
            s = min(1.0, max(0.0, float((p - a) @ ab) / max(float(ab @ ab), 1e-300)))
            return float(np.linalg.norm(a + s * ab - p) - self.radius)
        d = np.abs(p - self.center) - self.half_extents
        outside = np.linalg.norm(np.maximum(d, 0.0))
        inside = min(float(np.max(d)), 0.0)
        return float(outside + inside)

    def to_dict(self) -> dict:
        d = {"type": self.type, "center": self.center.tolist()}
        if self.type == "sphere":
            d["radius"] = self.radius
        elif self.type == "capsule":
            d["half_axis"] = self.half_axis.tolist()
            d["radius"] = self.radius
        else:
            d["half_extents"] = self.half_extents.tolist()
        return d


@dataclass(frozen=True)
class SolverOptions:
    """Solver options: wall-time budget [s], Ipopt max_iter and tol, RNG seed, initial guess,
    singularity margin for sigma_min(J*) [m/rad], NLP solver plugin, warm start, and whether an
    INFEASIBLE fixed-duration plan is diagnosed (re-solved at a longer duration,
    :mod:`ffplan.planner.planning.diagnosis`).  The defaults here are the problem file's defaults."""

    time_budget_s: float = 10.0
    max_iter: int = 3000      # the wall-time budget is what bounds a solve: at 500 a margin re-solve
                              # still converging stopped with half its budget left (docs/benchmarks.md)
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
    def memo(self, name, owner, compute: Callable[[], Any]) -> Any:
        """``compute()`` kept on this problem under ``name`` for ``owner``, the object the result
        also depends on (a cache, a robot): a problem is frozen and each request validates its
        own, so what a request asks for several times is computed once and lives as long as the
        request.  The entry holds ``owner``, so its ``id`` is not reused while kept."""
        memo = self.__dict__.setdefault("_memo", {})
        hit = memo.get((name, id(owner)))
        if hit is None or hit[0] is not owner:
            hit = memo[(name, id(owner))] = (owner, compute())
        return hit[1]

    def __getstate__(self) -> dict:
        """The fields without :meth:`memo`'s entries (they hold caches with locks): a pickled or
        copied problem computes them again."""
        state = dict(self.__dict__)
        state.pop("_memo", None)
        return state

    def robot_model(self) -> Robot:
        """The robot (cached get_robot / load_robot)."""
        return robot_from_spec(self.robot)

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
        goal["tolerance_m"] = self.goal.tolerance_m
        goal["attitude_tolerance_rad"] = self.goal.attitude_tolerance_rad
        hz: dict = {"duration": self.horizon.duration, "intervals": self.horizon.intervals}
        if self.horizon.range:
            hz["duration"] = {"min": self.horizon.min_duration, "max": self.horizon.max_duration,
                              "guess": self.horizon.duration}
        elif self.horizon.free_time:
            hz["free_time"] = True
            if self.horizon.max_duration is not None:
                hz["max_duration"] = self.horizon.max_duration
            if self.horizon.min_duration is not None:
                hz["min_duration"] = self.horizon.min_duration
        lim = self.limits_dict()
        obj: dict = {"type": self.objective.type}
        if self.objective.weights:
            obj["weights"] = {k: float(v) for k, v in self.objective.weights.items()}
        if self.objective.lever_arm_m != 1.0:
            obj["lever_arm_m"] = float(self.objective.lever_arm_m)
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

    def limits_dict(self) -> dict:
        """The ``limits`` table of :meth:`to_dict` (non-finite rates / torques left out: they
        are the URDF's, or ignored, and load back so)."""
        L = self.limits
        lim: dict = {"joint": L.joint, "piw": L.piw}
        if np.all(np.isfinite(L.rate)):
            lim["rate"] = L.rate.tolist()
        if L.torque is not None and not L.torque_default and np.all(np.isfinite(L.torque)):
            lim["torque"] = L.torque.tolist()
        if L.ignore:
            lim["ignore"] = list(L.ignore)
        if not L.body_default:          # the default margin is left out and loads back so
            lim["body_clearance_m"] = False if L.body_clearance_m is None else float(L.body_clearance_m)
        return lim

    def structure_key(self) -> tuple:
        """What determines the NLP's shape (hashable), so built NLPs can be cached.

        Includes the robot, mode, N, free final time, the objective type and
        weights, which constraints are present (attitude goal, ee orientation
        goal, joint / torque limits, PIW band, a body clearance kept (the default too),
        sigma margin > 0) and the number and types of obstacles.  Start, goal
        values, duration, rate and torque values, obstacle geometry and the
        margins' values are *not* in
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
            self.limits.joint, self.limits.torque is not None and not self.limits.torque_default,
            self.limits.piw, self.limits.body_clearance_m is not None,
            self.solver.sigma_margin > 0, tuple(o.type for o in self.obstacles),
        )
