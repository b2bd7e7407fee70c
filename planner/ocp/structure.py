"""The optimal-control problem behind a planning problem, independent of the transcription.

A :class:`~ffplan.planner.problem.spec.Problem` says *what* to plan; this module turns it
into an OCP: which states, controls, parameters, constraints and cost terms
there are (:class:`OCPStructure`, hashable: it decides the NLP's shape and is
the key under which built solvers are cached), the time (:class:`TimeHorizon`)
and the numbers of one request (:class:`OCP`: parameter vector values, bounds).
The robot's symbolic building blocks are :mod:`ffplan.planner.ocp.blocks`; the
cost and constraint terms :mod:`ffplan.planner.ocp.terms`; a scheme
(:mod:`ffplan.planner.ocp.gauss`) decides how time is discretised.

The continuous OCP (paper Sec. II, VI):

* **States.** Joint angles ``q`` and rates ``qd``; for a free-floating robot
  also the base *attitude* (planar ``theta``; spatial a unit quaternion xyzw).
  The base position is not a state: with zero momentum the system CM stays at
  its start value ``c0`` (Sec. VI-D), so every point of the robot follows from
  the Virtual-Manipulator relation ``p_W = c0 + R(att) (p - c)_local(q)``.
* **Controls.** Joint accelerations ``qdd`` (piecewise constant).
* **Base rate.** ``omega = z2(q) qd`` (eq. 8, 19): the attitude rate depends
  on ``q, qd`` only, never on the attitude, so the attitude is a quadrature /
  Lie-group integral of a known function of the joint path.  The momentum
  map's expression dominates the NLP's cost, so it is written without a
  symbolic inverse of the base inertia (:class:`~ffplan.planner.ocp.blocks.Blocks`).
  ``OCPStructure.base_rate`` selects how the transcription uses it:
  ``closed`` (the default) substitutes omega at the base-rate nodes;
  ``algebraic`` makes the node base twists variables with the momentum
  equation as a constraint; ``explicit`` makes the node omegas variables
  (``node_vars``: also the node joint angles / rates).  The lifted forms have
  cheaper Hessians but need several times more Ipopt iterations: lifting the
  base rate makes Ipopt's filter line search reject the long Newton steps a
  nonholonomic attitude goal needs, so ``closed`` is faster and more robust.
* **Free-flying.** The base is held at ``base0``; the jets push the wrench
  ``w = rnea(q, [0; qd], [0; qdd])[:nb]``; fuel = ``int |w|_1 dt``.
* **Constraints.** End-effector goal in W (equality), optional base-attitude
  goal (equality), optional end-effector orientation (spatial), joint and rate
  limits (variable bounds), rest-to-rest boundary conditions, torque limits,
  singularity margin ``sigma_min(J*) >= eps``, PIW radius band, obstacles.
* **Cost terms** (weights are NLP parameters, names and defaults in
  :mod:`ffplan.planner.costs`): effort ``int |qdd|^2``, rate ``int |qd|^2``,
  attitude disturbance ``int |omega|^2``, fuel, time ``T``.

Obstacles (spheres / axis-aligned boxes in W) keep every whole link segment
outside by a clearance margin, with the exact segment-obstacle distance at the
Gauss nodes and end knot of every interval
(:class:`ffplan.planner.ocp.path_terms.ObstacleClearance`).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from ffplan.planner.analysis import piw as piw_analysis
from ffplan.planner.analysis.piw_cache import PIWCache
from ffplan.planner.costs import DEFAULT_WEIGHTS, WEIGHT_KEYS
from ffplan.planner.errors import ProblemError
from ffplan.planner.model.body import body_segments
from ffplan.planner.model.robot import Robot
from ffplan.planner.ocp.blocks import Blocks, get_blocks
from ffplan.planner.ocp.body_planes import PLANE_VALUES as BODY_PLANE_VALUES

__all__ = ["OCPStructure", "TimeHorizon", "OCP", "build_ocp", "first_ocp", "param_layout", "interval_param_size", "weights",
           "robot_key", "default_substeps", "piw_band", "obstacle_parameters", "WEIGHT_KEYS", "DEFAULT_WEIGHTS",
           "OBSTACLE_MARGIN_M", "OBSTACLE_PARAMS", "MAGNUS_STEP_S", "MIN_DURATION_S"]

log = logging.getLogger(__name__)

OBSTACLE_MARGIN_M = 0.03      # clearance the OCP keeps between link segments and obstacles [m]
OBSTACLE_PARAMS = 8           # NLP parameters per obstacle (:func:`obstacle_parameters`)
MAGNUS_STEP_S = 0.1           # longest Magnus step of a spatial attitude [s]
MIN_DURATION_S = 0.05         # lower bound on a free final time when the problem gives 0 [s]


@dataclass(frozen=True)
class TimeHorizon:
    """The OCP's time: ``N`` intervals of length ``h = T / N`` over the duration ``T`` [s].

    ``T`` is fixed (the NLP parameter ``T``) or free (the last decision variable,
    bounded by ``[lower, upper]``).  The structure's horizon (:attr:`OCPStructure.time`)
    has no numbers; a request's (:attr:`OCP.time`) carries the duration and bounds.
    Every term and the assembly read ``T`` through :meth:`final_time`.
    """

    N: int
    free: bool
    duration: float = math.nan      # fixed duration, or the initial guess of a free one [s]
    lower: float = math.nan         # bounds of T [s] (both = duration when fixed)
    upper: float = math.nan

    @property
    def n_vars(self) -> int:
        """Decision variables of the time: 1 when free, else 0."""
        return 1 if self.free else 0

    @property
    def bounds(self) -> tuple[float, float]:
        """``(T_min, T_max)`` [s]."""
        return (self.lower, self.upper)

    def final_time(self, x, p, layout: dict):
        """``T`` as an expression: the last entry of ``x`` (free) or ``p[layout["T"]]``."""
        return x[x.shape[0] - 1] if self.free else p[layout["T"]]


@dataclass(frozen=True)
class OCPStructure:
    """Everything that shapes the NLP (hashable; the solver-cache key).

    It is the problem's :meth:`~ffplan.planner.problem.spec.Problem.structure_key` made
    explicit for the transcription (without the weights' values, which are
    parameters here) plus the transcription's own choices (scheme, Gauss nodes,
    Magnus substeps) and the Ipopt options that are fixed when a solver is
    built (tolerance, iteration limit).
    """

    robot_key: tuple
    planar: bool
    n: int
    mode: str                   # "free-floating" | "free-flying"
    N: int                      # intervals
    free_time: bool
    fuel: bool                  # fuel slack variables (free-flying with a fuel weight > 0)
    attitude_goal: bool
    ee_orientation_goal: bool
    torque: bool
    piw: bool
    sigma: bool
    obstacles: tuple            # obstacle types in order
    body: int = 0               # arm-body clearance rows (limits.body_clearance_m): the number of
                                # body segments that keep clear, 0 without the rows
    scheme: str = "gauss"
    nodes: int = 3              # Gauss-Legendre nodes per interval (quadrature / Magnus points)
    substeps: int = 1           # Magnus steps per interval (spatial free-floating)
    base_rate: str = "closed"   # "closed" | "algebraic" | "explicit" (module docstring)
    node_vars: bool = False     # joint angles / rates at the base-rate nodes as variables
    tol: float = 1e-8
    max_iter: int = 3000          # solver.max_iter's default (problem.spec.SolverOptions)
    nlpsol: str = "ipopt"

    @property
    def free_floating(self) -> bool:
        return self.mode == "free-floating"

    @property
    def att_dim(self) -> int:
        """Attitude state size: 0 free-flying, 1 planar (theta), 4 spatial (quaternion xyzw)."""
        if not self.free_floating:
            return 0
        return 1 if self.planar else 4

    @property
    def nb(self) -> int:
        """Base velocity size: 3 planar, 6 spatial."""
        return 3 if self.planar else 6

    @property
    def ee_dim(self) -> int:
        """End-effector position size: 2 planar, 3 spatial."""
        return 2 if self.planar else 3

    @property
    def time(self) -> TimeHorizon:
        """The horizon's structure (N, fixed or free), without numbers."""
        return TimeHorizon(N=self.N, free=self.free_time)


# ---------------------------------------------------------------------------------------------
# parameter vector layout
# ---------------------------------------------------------------------------------------------
def interval_param_size(s: OCPStructure) -> int:
    """How many parameters each interval has of its own (the ``pk`` input of the interval
    function): with the arm-body rows, a plane (:data:`BODY_PLANE_VALUES`) per body segment at
    each Gauss node and the end knot; else 0."""
    return (s.nodes + 1) * s.body * BODY_PLANE_VALUES


def param_layout(s: OCPStructure) -> dict[str, slice]:
    """Names -> slices of the NLP parameter vector ``p`` for a structure.

    ``c0`` start CM in W (3); ``base0`` start base pose (3|7); ``goal`` ee
    position (2|3); ``goal_att`` (1|4); ``goal_eerot`` (4); ``T`` duration (1,
    unused when free); ``w`` cost weights in :data:`WEIGHT_KEYS` order (5); ``lever`` the
    fuel's lever arm [m] (1, with fuel slacks);
    ``eps`` singularity margin (1); per obstacle ``obs{i}`` (:func:`obstacle_parameters`) = centre (3) and
    size (3: radius or half extents) and clearance margin (1); ``planes`` the intervals' own
    parameters (:func:`interval_param_size` each, interval ``k`` the ``k``-th run of them).
    """
    sizes = [("c0", 3), ("base0", 3 if s.planar else 7), ("goal", s.ee_dim)]
    if s.attitude_goal:
        sizes.append(("goal_att", 1 if s.planar else 4))
    if s.ee_orientation_goal:
        sizes.append(("goal_eerot", 4))
    sizes += [("T", 1), ("w", len(WEIGHT_KEYS))]
    if s.fuel:
        sizes.append(("lever", 1))
    if s.sigma:
        sizes.append(("eps", 1))
    for i, _ in enumerate(s.obstacles):
        sizes.append((f"obs{i}", OBSTACLE_PARAMS))
    if s.body:
        sizes.append(("planes", s.N * interval_param_size(s)))
    out, k = {}, 0
    for name, m in sizes:
        out[name] = slice(k, k + m)
        k += m
    out["_size"] = slice(0, k)
    return out


# ---------------------------------------------------------------------------------------------
# the OCP of one request
# ---------------------------------------------------------------------------------------------
def robot_key(problem) -> tuple:
    """Hashable identity of the problem's robot: (name or URDF path, root joint, ee frame)."""
    r = problem.robot_model()
    return (r.name if isinstance(problem.robot, str) else str(r.urdf_path.resolve()), r.root,
            r.ee_frame)


def weights(problem) -> dict:
    """Cost weights: the objective type's defaults overridden by the problem's weights."""
    w = dict(DEFAULT_WEIGHTS[problem.objective.type])
    w.update({k: float(v) for k, v in problem.objective.weights.items()})
    return w


@dataclass
class OCP:
    """One request's OCP: the structure plus its numbers.

    Attributes:
        problem: the :class:`~ffplan.planner.problem.spec.Problem`.
        robot: the robot; structure: :class:`OCPStructure`.
        p: NLP parameter values. Shape (np,).
        c0: start CM in W [m], (3,); att0: start attitude (theta or quaternion xyzw).
        weights: cost weights by name.
        piw_band: ``(R_lo, R_hi)`` [m] when the PIW band is constrained.
        time: the :class:`TimeHorizon` with this request's duration and bounds [s].
        torque_scale: factors [-] of the torque rows' bounds per interval and joint
            (:class:`~ffplan.planner.ocp.path_terms.TorqueLimits`; None: all ones). Shape (N, n).
    """

    problem: object
    robot: Robot
    structure: OCPStructure
    p: np.ndarray
    c0: np.ndarray
    att0: object
    weights: dict
    time: TimeHorizon
    piw_band: tuple | None = None
    info: dict = field(default_factory=dict)
    torque_scale: np.ndarray | None = None

    @property
    def blocks(self) -> Blocks:
        return get_blocks(self.robot)

    @property
    def layout(self) -> dict:
        return param_layout(self.structure)

    @property
    def duration(self) -> float:
        return float(self.problem.horizon.duration)

    @property
    def T_bounds(self) -> tuple[float, float]:
        """``(T_min, T_max)`` [s] of the final time (both = duration when fixed)."""
        return self.time.bounds


def default_substeps(problem) -> int:
    """Magnus steps per interval for a spatial free-floating robot.

    Chosen so that one step spans at most :data:`MAGNUS_STEP_S`: with the
    4th-order two-point Gauss Magnus step that keeps spatial7-reach's replayed
    attitude error within ``tests/test_gauss.py``'s tolerance; every node
    costs a Hessian of the base rate, so no finer than needed.
    """
    h = problem.horizon.duration / problem.horizon.intervals
    if problem.horizon.free_time and problem.horizon.max_duration:
        h = problem.horizon.max_duration / problem.horizon.intervals
    return max(1, int(math.ceil(h / MAGNUS_STEP_S - 1e-9)))


def piw_band(problem, cache: PIWCache | None = None) -> tuple[float, float]:
    """The PIW radius interval [m] holding the start and the goal
    (:func:`ffplan.planner.analysis.piw.piw_band`; ``cache``: the PIW cache to use, default
    the process's).

    Raises:
        ProblemError: ``limits.piw`` is set but there is no such band.
    """
    band, why = piw_analysis.piw_band(problem, cache)
    if band is None:
        raise ProblemError(f"limits.piw = true but there is no PIW band for this problem: {why}",
                           field="limits.piw", value=True,
                           allowed="a start and goal in one PIW interval, or limits.piw = false")
    return band


def _torque_on(problem) -> bool:
    """Whether the OCP starts with the torque constraint: when the problem sets torque limits
    (the URDF's default ones are added when a solution needs them)."""
    L = problem.limits
    return L.torque is not None and not L.torque_default


def _body_on(problem, body: bool | None) -> int:
    """The number of body segments with arm-body clearance rows (0: none): whenever the problem
    keeps a clearance, its own ``limits.body_clearance_m`` or the default, unless ``body`` is
    false."""
    on = problem.limits.body_clearance_m is not None and (body is None or bool(body))
    return len(body_segments(problem.robot_model())) if on else 0


def first_ocp(problem, *, piw_cache: PIWCache | None = None) -> OCP:
    """The OCP a plan is first solved with: without the singularity-margin rows and the URDF's
    default torque limits (added when a solution needs them), with the arm-body rows whenever
    the problem keeps a margin, its own or the default (a first solution through the body
    makes a poor start for a re-solve around it: docs/benchmarks.md, "Duration-range goals
    with the body kept")."""
    return build_ocp(problem, sigma=False, piw_cache=piw_cache)


def structure_of(problem, *, scheme: str = "gauss", nodes: int | None = None,
                 substeps: int | None = None, sigma: bool | None = None,
                 base_rate: str | None = None, node_vars: bool | None = None,
                 torque: bool | None = None, body: bool | int | None = None) -> OCPStructure:
    """The :class:`OCPStructure` of a validated problem (arguments as :func:`build_ocp`)."""
    robot = problem.robot_model()
    ff = problem.mode == "free-floating"
    if substeps is None:
        substeps = 1 if (robot.planar or not ff) else default_substeps(problem)
    return OCPStructure(
        robot_key=robot_key(problem), planar=robot.planar, n=robot.n, mode=problem.mode,
        N=int(problem.horizon.intervals), free_time=bool(problem.horizon.free_time),
        fuel=(not ff) and weights(problem).get("fuel", 0.0) > 0,
        attitude_goal=ff and problem.goal.base_attitude is not None,
        ee_orientation_goal=problem.goal.ee_orientation is not None,
        torque=(_torque_on(problem) if torque is None
                else bool(torque) and problem.limits.torque is not None),
        piw=bool(problem.limits.piw),
        sigma=(problem.solver.sigma_margin > 0) if sigma is None else bool(sigma),
        obstacles=tuple(o.type for o in problem.obstacles),
        body=_body_on(problem, body),
        scheme=scheme, nodes=3 if nodes is None else int(nodes), substeps=int(substeps),
        base_rate=base_rate or "closed",
        node_vars=False if node_vars is None else bool(node_vars), tol=float(problem.solver.tol),
        max_iter=int(problem.solver.max_iter), nlpsol=problem.solver.nlpsol)


def obstacle_parameters(o, planar: bool) -> np.ndarray:
    """The :data:`OBSTACLE_PARAMS` parameters of one obstacle: centre (3) [m], size (3: radius,
    half extents or a capsule's half axis) [m], clearance margin [m], capsule radius [m]."""
    c = np.zeros(3)
    c[: len(o.center)] = o.center
    size = np.zeros(3)
    if o.type == "sphere":
        size[0] = o.radius
    elif o.type == "capsule":
        size[: len(o.half_axis)] = o.half_axis
        return np.concatenate([c, size, [OBSTACLE_MARGIN_M, o.radius]])
    else:
        size[: len(o.half_extents)] = o.half_extents
        if planar:
            size[2] = 1.0           # unused third axis (z = 0 for planar robots)
    return np.concatenate([c, size, [OBSTACLE_MARGIN_M, 0.0]])


def parameter_values(s: OCPStructure, problem, w: dict) -> np.ndarray:
    """The NLP parameter vector of a problem (:func:`param_layout`). Shape (np,)."""
    robot = problem.robot_model()
    lay = param_layout(s)
    p = np.zeros(lay["_size"].stop)
    base0 = np.asarray(problem.start.base, dtype=float)
    p[lay["c0"]] = robot.com(base0, np.asarray(problem.start.q, dtype=float))
    p[lay["base0"]] = base0
    p[lay["goal"]] = problem.goal.ee_position
    if s.attitude_goal:
        p[lay["goal_att"]] = np.atleast_1d(np.asarray(problem.goal.base_attitude, dtype=float))
    if s.ee_orientation_goal:
        p[lay["goal_eerot"]] = problem.goal.ee_orientation
    p[lay["T"]] = problem.horizon.duration
    p[lay["w"]] = [w.get(k, 0.0) for k in WEIGHT_KEYS]
    if s.fuel:
        p[lay["lever"]] = problem.objective.lever_arm_m
    if s.sigma:
        p[lay["eps"]] = problem.solver.sigma_margin
    for i, o in enumerate(problem.obstacles):
        p[lay[f"obs{i}"]] = obstacle_parameters(o, robot.planar)
    if s.body:
        p[lay["planes"]] = np.nan     # set from each solve's start (planning.body_rows)
    return p


def time_of(s: OCPStructure, problem) -> TimeHorizon:
    """The request's :class:`TimeHorizon`: its duration and the bounds of a free final time."""
    hz = problem.horizon
    T = float(hz.duration)
    if s.free_time:
        return TimeHorizon(N=s.N, free=True, duration=T,
                           lower=max(float(hz.min_duration or 0.0), MIN_DURATION_S),
                           upper=float(hz.max_duration))
    return TimeHorizon(N=s.N, free=False, duration=T, lower=T, upper=T)


def build_ocp(problem, *, scheme: str = "gauss", nodes: int | None = None,
              substeps: int | None = None, sigma: bool | None = None,
              base_rate: str | None = None, node_vars: bool | None = None,
              piw_cache: PIWCache | None = None, torque: bool | None = None,
              body: bool | int | None = None) -> OCP:
    """The OCP of a validated problem (structure + parameter values).

    ``sigma``: include the singularity-margin constraint (default: when the
    problem's ``solver.sigma_margin > 0``); :mod:`ffplan.planner.planning.attempt` first solves
    without it and adds it only when the solution violates the margin.
    ``piw_cache``: the PIW cache of the PIW band (default: the process's).
    ``torque``: include the torque constraint (default: when the problem sets ``limits.torque``;
    :mod:`ffplan.planner.planning.torque_limits` adds the URDF's when a solution needs them).
    ``body``: include the arm-body clearance rows (default: whenever the problem keeps a margin,
    its own ``limits.body_clearance_m`` or the default; ``False``: without them, an OCP that
    does not keep the margin, for tests of the other rows).
    """
    robot = problem.robot_model()
    w = weights(problem)
    s = structure_of(problem, scheme=scheme, nodes=nodes, substeps=substeps, sigma=sigma,
                     base_rate=base_rate, node_vars=node_vars, torque=torque, body=body)
    p = parameter_values(s, problem, w)
    base0 = np.asarray(problem.start.base, dtype=float)
    att0 = float(base0[2]) if robot.planar else base0[3:7].copy()
    return OCP(problem=problem, robot=robot, structure=s, p=p,
               c0=p[param_layout(s)["c0"]].copy(), att0=att0, weights=w,
               time=time_of(s, problem),
               piw_band=piw_band(problem, piw_cache) if s.piw else None)
