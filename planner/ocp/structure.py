"""The optimal-control problem behind a planning problem, independent of the transcription.

A :class:`~ffplan.planner.problem.problem.Problem` says *what* to plan; this module turns it
into an OCP: which states, controls, parameters, constraints and cost terms
there are (:class:`OCPStructure`, hashable: it decides the NLP's shape and is
the key under which built solvers are cached), the numbers of one request
(:class:`OCP`: parameter vector values, bounds) and the symbolic building
blocks over the CasADi twin (:class:`Blocks`) that every transcription
scheme uses.  A scheme (:mod:`ffplan.planner.ocp`) only decides how time
is discretised.

The continuous OCP (DESIGN §2-3, paper Sec. II, VI):

* **States.** Joint angles ``q`` and rates ``qd``; for a free-floating robot
  also the base *attitude* (planar ``theta``; spatial a unit quaternion xyzw).
  The base position is not a state: with zero momentum the system CM stays at
  its start value ``c0`` (Sec. VI-D), so every point of the robot follows from
  the Virtual-Manipulator relation ``p_W = c0 + R(att) (p - c)_local(q)``.
* **Controls.** Joint accelerations ``qdd`` (piecewise constant).
* **Base rate.** ``omega = z2(q) qd`` (eq. 8, 19): the attitude rate depends
  on ``q, qd`` only, never on the attitude, so the attitude is a quadrature /
  Lie-group integral of a known function of the joint path.  The momentum
  map's expression is what dominates the NLP's cost (DESIGN §6), so it is
  written without a symbolic inverse of the 6x6 / 3x3 base inertia: planar
  robots use the angular momentum about the CM (one scalar division),
  spatial ones the composite inertia from the twin's O(n) RNEA and a written
  out 3x3 adjugate (:meth:`Blocks._omega_expr`).  ``OCPStructure.base_rate``
  selects how the transcription uses it; measured on spatial7-reach from the
  same OMPL seed (loaded 2-core machine):

  ==============  ============================  ==========  ==================
  base_rate       what                          iterations  Hessian / iteration
  ==============  ============================  ==========  ==================
  ``closed``      omega substituted at nodes    18          80 ms
  ``algebraic``   node base twists + momentum   97          12 ms
  ``explicit``    node omegas + node joints     82          44 ms
  ==============  ============================  ==========  ==================

  (Hessians here by CasADi's MX differentiation of the mapped interval function; the
  transcription now assembles them from per-interval SX blocks with the chain rule
  through omega at its nodes, :mod:`ffplan.planner.ocp.gauss`: ``closed`` 12.8 ms
  an evaluation instead of 53 ms in the same run.)
  ``closed`` (the default) wins on time and is the most robust: lifting the
  base rate makes Ipopt's filter line search reject the long Newton steps a
  nonholonomic attitude goal needs (planar3-reach: 21-69 iterations lifted,
  6-13 closed).  The base position needs no state: the CM relation gives it.
* **Free-flying.** The base is held at ``base0``; the jets push the wrench
  ``w = rnea(q, [0; qd], [0; qdd])[:nb]``; fuel = ``int |w|_1 dt``.
* **Constraints.** End-effector goal in W (equality), optional base-attitude
  goal (equality), optional end-effector orientation (spatial), joint and rate
  limits (variable bounds), rest-to-rest boundary conditions, torque limits,
  singularity margin ``sigma_min(J*) >= eps``, PIW radius band, obstacles.
* **Cost terms** (weights are NLP parameters): effort ``int |qdd|^2``, rate
  ``int |qd|^2``, attitude disturbance ``int |omega|^2``, fuel, time ``T``.

Singularity margin (eq. 23).  ``J*`` is taken in the VM form
``J*_pos = J_r - [r]x z2`` (``r = p_E - c`` in base axes, ``J_r = dr/dq``),
``J*_ang = J_w + z2``, which equals ``J_q + J_b Z`` (checked against
:func:`ffplan.planner.model.momentum.generalized_jacobian` in ``tests/test_ocp.py``) but
needs only ``z2``.  With ``S = J* J*^T - eps^2 I`` (m x m):

* m = 2 (planar position rows): ``det S >= 0`` and ``tr S >= 0`` together are
  *exactly* ``sigma_min >= eps``;
* m > 2 (spatial "full" rows, 6 x n): ``det S >= 0`` at every knot.  It is
  necessary, and sufficient as long as no two eigenvalues of ``J* J*^T``
  cross ``eps^2`` between two knots (the start satisfies the margin, and a
  single eigenvalue crossing makes ``det S`` change sign).  The plan reports
  the measured ``min_sigma_jstar`` (pinocchio) either way.

Obstacles (spheres / axis-aligned boxes in W) keep sampled points of the links
(joint origins, the end effector and points in between) outside, with a
clearance margin; a box is replaced by the circumscribing super-ellipsoid
``sum ((p - c)_i / a_i)^8 >= 1`` (smooth), ``a_i = (h_i + margin) d^(1/8)``.
"""
from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ffplan.planner.errors import ProblemError
from ffplan.planner.model.robot import Robot
from ffplan.planner.model.twin import Twin, get_twin, skew

log = logging.getLogger(__name__)

WEIGHT_KEYS = ("effort", "fuel", "attitude", "time", "rate")
# Default cost weights by objective type; the problem's weights override them key by key.
DEFAULT_WEIGHTS = {
    "effort": {"effort": 1.0},
    "fuel": {"fuel": 1.0, "effort": 1e-4},
    "attitude": {"attitude": 1.0, "effort": 1e-3},
    "time": {"time": 1.0, "effort": 1e-3},
}
OBSTACLE_MARGIN_M = 0.03      # clearance kept between sampled link points and obstacles [m]
POINTS_PER_LINK = 4           # sampled points per link segment (including its far end)
MAGNUS_STEP_S = 0.1           # longest Magnus step of a spatial attitude [s]
MIN_DURATION_S = 0.05         # lower bound on a free final time when the problem gives 0 [s]


@dataclass(frozen=True)
class OCPStructure:
    """Everything that shapes the NLP (hashable; the solver-cache key).

    It is the problem's :meth:`~ffplan.planner.problem.problem.Problem.structure_key` made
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
    scheme: str = "gauss"
    nodes: int = 3              # Gauss-Legendre nodes per interval (quadrature / Magnus points)
    substeps: int = 1           # Magnus steps per interval (spatial free-floating)
    base_rate: str = "closed"   # "closed" (z2(q) qd) | "algebraic" (node base twists + momentum)
    node_vars: bool = False     # joint angles / rates at the base-rate nodes as variables
    tol: float = 1e-8
    max_iter: int = 500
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
        return 3 if self.planar else 6


# ---------------------------------------------------------------------------------------------
# quaternion helpers (xyzw), usable on SX / MX / DM
# ---------------------------------------------------------------------------------------------
def quat_mul(a, b):
    """Hamilton product ``a (x) b`` of quaternions xyzw. Shape (4,)."""
    av, aw = a[0:3], a[3]
    bv, bw = b[0:3], b[3]
    return ca.vertcat(aw * bv + bw * av + ca.cross(av, bv), aw * bw - ca.dot(av, bv))


def quat_conj(a):
    return ca.vertcat(-a[0], -a[1], -a[2], a[3])


def quat_exp(omega):
    """Unit quaternion of the rotation vector ``omega`` [rad] (exp map), smooth at 0.

    Uses the series of ``sin(t/2)/t`` and ``cos(t/2)`` in ``x = t^2`` up to
    ``x^5`` (t = |omega|): the truncation error is below 1e-16 for t <= 0.5 rad,
    and the function has no ``|omega|`` (whose derivative is undefined at 0).
    """
    x = ca.dot(omega, omega)
    s = 0.5 + x * (-1 / 48 + x * (1 / 3840 + x * (-1 / 645120 + x * (1 / 185794560
                                                                     - x / 81749606400))))
    c = 1 + x * (-1 / 8 + x * (1 / 384 + x * (-1 / 46080 + x * (1 / 10321920
                                                                - x / 3715891200))))
    return ca.vertcat(s * omega, c)


def gauss_legendre(m: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes in [0, 1] and weights (sum 1). Shapes (m,), (m,)."""
    x, w = np.polynomial.legendre.leggauss(m)
    return (x + 1) / 2, w / 2


# ---------------------------------------------------------------------------------------------
# symbolic building blocks over the twin
# ---------------------------------------------------------------------------------------------
class Blocks:
    """CasADi Functions of one robot that the transcriptions use (built once per robot).

    Attributes (``casadi.Function``):

    * ``omega(q, qd)`` -> base angular velocity in base axes (1,) planar / (3,) [rad/s],
      closed form ``-K_w(q)^-1 h(q, qd)`` (see :meth:`_omega_expr`)
    * ``momentum_b(q, vb, qd)`` -> base rows of the generalised momentum ``A vb + B qd``
      (zero under free floating), as ``rnea(q, 0, [vb; qd])[:nb]`` (the algebraic
      alternative, ``OCPStructure.base_rate = "algebraic"``)
    * ``base_twist(q, qd)`` -> ``Z(q) qd`` (nb,) (numeric initial guesses)
    * ``r_local(q)`` -> ``p_E - c`` in base axes (2|3,) [m]
    * ``c_local(q)`` -> CM in base axes (3,) [m]
    * ``jstar(q)`` -> J* rows for the singularity test (2 x n planar position,
      6 x n spatial full, as :func:`ffplan.planner.model.momentum.singularity_rows`)
    * ``sigma_con(q, eps)`` -> constraint values >= 0 for ``sigma_min(J*) >= eps``;
      ``sigma_con_fixed(q, eps)`` the same for the fixed-base Jacobian (free-flying: the
      base is held, so its singularities are the fixed-base ones)
    * ``torque_ff(q, qd, qdd)`` -> joint torques of the free-floating system (H* qdd + c*) [N m]
    * ``torque_fixed(q, qd, qdd)`` -> joint torques with the base held (free-flying) [N m]
    * ``wrench(q, qd, qdd)`` -> jet wrench (nb,) [N, N m]
    * ``points_local(q)`` -> sampled link points in base axes (3, P) [m]
    * ``ee_rot_local(q)`` -> end-effector rotation in base axes (3, 3)
    """

    def __init__(self, robot: Robot, twin: Twin):
        self.robot = robot
        self.twin = twin
        n, nb = robot.n, robot.nb
        q = ca.SX.sym("q", n)
        qd = ca.SX.sym("qd", n)
        qdd = ca.SX.sym("qdd", n)
        eps = ca.SX.sym("eps")
        ident = ca.DM(robot.identity_base())
        om = self._omega_expr(q, qd)
        self.omega = ca.Function("omega", [q, qd], [om], ["q", "qd"], ["omega"])
        z2 = ca.jacobian(om, qd)                            # (1|3, n), omega is linear in qd
        lam = ca.SX.sym("lam", om.numel())
        y = ca.vertcat(q, qd)
        # omega's Jacobian in (q, qd) and the Hessian of lam . omega (the transcription's
        # chain-rule Hessian of the Lagrangian, ffplan.planner.ocp.gauss._closed_hessian)
        self.omega_derivs = ca.Function(
            "omega_derivs", [q, qd, lam],
            [ca.jacobian(om, y), ca.hessian(ca.dot(lam, om), y)[0]], ["q", "qd", "lam"], ["W", "H"])
        self.z2 = ca.Function("z2", [q], [z2])
        vb = ca.SX.sym("vb", nb)
        # base rows of the generalised momentum M v = rnea(q, 0, v): A vb + B qd (eq. 6-7)
        pib = twin.rnea(ident, q, ca.SX.zeros(robot.model.nv), ca.vertcat(vb, qd))[:nb]
        self.momentum_b = ca.Function("momentum_b", [q, vb, qd], [pib], ["q", "vb", "qd"], ["pi_b"])
        self.base_twist = ca.Function("base_twist", [q, qd], [twin.Z(q) @ qd])
        self.ang = slice(2, 3) if robot.planar else slice(3, 6)
        r3 = twin.ee_rel_cm_local(q)
        edim = robot.ee_dim
        self.r_local = ca.Function("r_local", [q], [r3[:edim]])
        self.c_local = ca.Function("c_local", [q], [twin.com_local(q)])
        self.ee_rot_local = ca.Function("ee_rot_local", [q], [twin.ee_rot(ident, q)])
        # J* in VM form (see module docstring)
        Jr = ca.jacobian(r3, q)
        if robot.planar:
            Jpos = Jr[:2, :] + ca.vertcat(-r3[1], r3[0]) @ z2
            Jfull = ca.vertcat(Jpos, twin.ee_jacobian(ident, q)[5, nb:] + z2)
        else:
            Jpos = Jr - skew(r3) @ z2
            Jw = twin.ee_jacobian(ident, q)[3:6, nb:]
            Jfull = ca.vertcat(Jpos, Jw + z2)
        from ffplan.planner.model.momentum import singularity_rows
        self.rows = singularity_rows(robot)
        Js = Jpos if self.rows == "position" else Jfull
        self.jstar = ca.Function("jstar", [q], [Js])
        self.jstar_full = ca.Function("jstar_full", [q], [Jfull])
        Jq = twin.ee_jacobian(ident, q)[:, nb:]
        if robot.planar:
            Jfix = Jq[[0, 1], :] if self.rows == "position" else Jq[[0, 1, 5], :]
        else:
            Jfix = Jq[:3, :] if self.rows == "position" else Jq
        self.sigma_con = ca.Function("sigma_con", [q, eps], [self._margin(Js, eps)])
        self.sigma_con_fixed = ca.Function("sigma_con_fixed", [q, eps], [self._margin(Jfix, eps)])
        # torques
        zero_b = ca.SX.zeros(nb)
        self.torque_fixed = ca.Function(
            "torque_fixed", [q, qd, qdd],
            [twin.rnea(ident, q, ca.vertcat(zero_b, qd), ca.vertcat(zero_b, qdd))[nb:]])
        self.wrench = ca.Function("wrench", [q, qd, qdd], [twin.jet_wrench(q, qd, qdd)])
        self._qdd_sym = (q, qd, qdd)
        self._torque_ff = None
        # sampled link points (joint origins -> next joint / ee frame)
        self.points_local = ca.Function("points_local", [q], [self._link_points(q)])
        self.n_points = int(self.points_local.size_out(0)[1])

    @staticmethod
    def _margin(J, eps):
        """Constraint values >= 0 for ``sigma_min(J) >= eps`` (module docstring)."""
        m = J.shape[0]
        S = J @ J.T - eps ** 2 * ca.SX.eye(m)
        if m == 2:
            return ca.vertcat(S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0], S[0, 0] + S[1, 1])
        return ca.det(S)

    def _omega_expr(self, q, qd):
        """Base angular velocity under zero momentum, closed form, in base axes.

        Planar robots: the twin's ``z2(q) qd`` (angular momentum about the CM,
        one scalar division).  Spatial robots: from the generalised momentum
        ``M v = rnea(q, 0, v)`` of the twin's O(n) recursion: with ``B qd`` its base
        rows at ``vb = 0`` and ``I_o`` the locked system's inertia about the
        base origin (its columns for unit base angular velocities), the angular
        momentum about the CM is ``K_w omega + h`` with ``K_w = I_o - m [c]x^T [c]x``
        (parallel axes) and ``h = (B qd)_ang - c x (B qd)_lin``; ``omega = -K_w^-1 h``
        with the 3x3 inverse written out (adjugate / determinant).  Its Hessian is
        1.7x smaller than that of the twin's centroidal-map ``z2`` (spatial7: 97 k
        against 163 k instructions a quadrature node), which dominates the NLP.
        """
        robot, tw = self.robot, self.twin
        if robot.planar:
            return tw.z2(q) @ qd
        n, nb = robot.n, robot.nb
        nv = nb + n
        ident = ca.DM(robot.identity_base())
        zero = ca.SX.zeros(nv)
        Bqd = tw.rnea(ident, q, zero, ca.vertcat(ca.SX.zeros(nb), qd))[:nb]
        cols = [tw.rnea(ident, q, zero, ca.vertcat(ca.SX.zeros(3), ca.DM(np.eye(3)[:, i]),
                                                   ca.SX.zeros(n)))[3:6] for i in range(3)]
        Io = ca.horzcat(*cols)
        c = tw.com_local(q)
        a = Io - robot.total_mass * (ca.dot(c, c) * ca.SX.eye(3) - c @ c.T)
        h = Bqd[3:6] - ca.cross(c, Bqd[0:3])
        adj = ca.vertcat(
            ca.horzcat(a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1], a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2],
                       a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]),
            ca.horzcat(a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2], a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0],
                       a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]),
            ca.horzcat(a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0], a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1],
                       a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]))
        det = a[0, 0] * adj[0, 0] + a[0, 1] * adj[1, 0] + a[0, 2] * adj[2, 0]
        return -(adj @ h) / det

    @property
    def torque_ff(self) -> ca.Function:
        """Free-floating joint torques ``tau = H* qdd + c*`` (eq. 22), built on first use.

        Exact form without H*: the base twist ``vb = Z qd`` and base acceleration
        ``ab = -A^-1 (B qdd + h_b)`` make the base rows of RNEA zero; the joint
        rows are then the torques.
        """
        if self._torque_ff is None:
            tw, nb = self.twin, self.robot.nb
            q, qd, qdd = self._qdd_sym
            ident = ca.DM(self.robot.identity_base())
            vb = tw.Z(q) @ qd
            v = ca.vertcat(vb, qd)
            hb = tw.rnea(ident, q, v, ca.vertcat(ca.SX.zeros(nb), ca.SX.zeros(self.robot.n)))[:nb]
            ab = -ca.solve(tw.A(q), tw.B(q) @ qdd + hb)
            tau = tw.rnea(ident, q, v, ca.vertcat(ab, qdd))[nb:]
            self._torque_ff = ca.Function("torque_ff", [q, qd, qdd], [tau])
        return self._torque_ff

    def _link_points(self, q):
        """Points along every link segment in base axes, base at the origin. Shape (3, P)."""
        robot, tw = self.robot, self.twin
        model = robot.model
        oM = tw.joint_placements(ca.DM(robot.identity_base()), q)   # the twin's forward kinematics
        fr = model.frames[robot.ee_id]
        Re, pe = oM[fr.parentJoint]
        p_ee = pe + Re @ ca.SX(fr.placement.translation)
        children = {j: [] for j in range(1, model.njoints)}
        for j in range(2, model.njoints):
            children[model.parents[j]].append(j)
        pts = []
        for j in range(2, model.njoints):
            a = oM[j][1]
            ends = [oM[c][1] for c in children[j]]
            if fr.parentJoint == j:
                ends.append(p_ee)
            if not ends:
                pts.append(a)
            for b in ends:
                for s in np.linspace(0, 1, POINTS_PER_LINK + 1)[1:]:
                    pts.append(a + s * (b - a))
        pts.append(oM[2][1])
        return ca.horzcat(*pts)


@functools.lru_cache(maxsize=16)
def _blocks_for(robot_id: int) -> Blocks:
    robot = _ROBOTS[robot_id]
    return Blocks(robot, get_twin(robot))


_ROBOTS: dict[int, Robot] = {}


def get_blocks(robot: Robot) -> Blocks:
    """The cached :class:`Blocks` of a robot."""
    _ROBOTS[id(robot)] = robot
    return _blocks_for(id(robot))


# ---------------------------------------------------------------------------------------------
# parameter vector layout
# ---------------------------------------------------------------------------------------------
def param_layout(s: OCPStructure) -> dict[str, slice]:
    """Names -> slices of the NLP parameter vector ``p`` for a structure.

    ``c0`` start CM in W (3); ``base0`` start base pose (3|7); ``goal`` ee
    position (2|3); ``goal_att`` (1|4); ``goal_eerot`` (4); ``T`` duration (1,
    unused when free); ``w`` cost weights in :data:`WEIGHT_KEYS` order (5);
    ``eps`` singularity margin (1); per obstacle ``obs{i}`` = centre (3) and
    size (3: radius or half extents) and clearance margin (1).
    """
    edim = 2 if s.planar else 3
    sizes = [("c0", 3), ("base0", 3 if s.planar else 7), ("goal", edim)]
    if s.attitude_goal:
        sizes.append(("goal_att", 1 if s.planar else 4))
    if s.ee_orientation_goal:
        sizes.append(("goal_eerot", 4))
    sizes += [("T", 1), ("w", len(WEIGHT_KEYS))]
    if s.sigma:
        sizes.append(("eps", 1))
    for i, _ in enumerate(s.obstacles):
        sizes.append((f"obs{i}", 7))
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
        problem: the :class:`~ffplan.planner.problem.problem.Problem`.
        robot: the robot; structure: :class:`OCPStructure`.
        p: NLP parameter values. Shape (np,).
        c0: start CM in W [m], (3,); att0: start attitude (theta or quaternion xyzw).
        weights: cost weights by name.
        piw_band: ``(R_lo, R_hi)`` [m] when the PIW band is constrained.
        T_bounds: ``(T_min, T_max)`` [s] of a free final time (else both = duration).
    """

    problem: object
    robot: Robot
    structure: OCPStructure
    p: np.ndarray
    c0: np.ndarray
    att0: object
    weights: dict
    piw_band: tuple | None = None
    T_bounds: tuple = (0.0, 0.0)
    info: dict = field(default_factory=dict)

    @property
    def blocks(self) -> Blocks:
        return get_blocks(self.robot)

    @property
    def layout(self) -> dict:
        return param_layout(self.structure)

    @property
    def duration(self) -> float:
        return float(self.problem.horizon.duration)


def default_substeps(problem) -> int:
    """Magnus steps per interval for a spatial free-floating robot.

    Chosen so that one step spans at most :data:`MAGNUS_STEP_S`: with the
    4th-order two-point Gauss Magnus step spatial7-reach (N = 30, T = 3 s,
    one step of 0.1 s) replays to ~2e-7 rad (measured in
    ``tests/test_transcription.py``); every node costs a Hessian of the base
    rate, so no finer than needed.
    """
    h = problem.horizon.duration / problem.horizon.intervals
    if problem.horizon.free_time and problem.horizon.max_duration:
        h = problem.horizon.max_duration / problem.horizon.intervals
    return max(1, int(math.ceil(h / MAGNUS_STEP_S - 1e-9)))


def piw_band(problem) -> tuple[float, float]:
    """The PIW radius interval [m] holding the start and the goal (:func:`ffplan.planner.planning.seed.piw_band`)."""
    from ffplan.planner.planning.seed import piw_band as _band
    band, why = _band(problem)
    if band is None:
        raise ProblemError(f"limits.piw = true but there is no PIW band for this problem: {why}",
                           field="limits.piw", value=True,
                           allowed="a start and goal in one PIW interval, or limits.piw = false")
    return band


def build_ocp(problem, *, scheme: str = "gauss", nodes: int | None = None,
              substeps: int | None = None, sigma: bool | None = None,
              base_rate: str | None = None, node_vars: bool | None = None) -> OCP:
    """The OCP of a validated problem (structure + parameter values).

    ``sigma``: include the singularity-margin constraint (default: when the
    problem's ``solver.sigma_margin > 0``); :mod:`ffplan.planner.planning.api` first solves
    without it and adds it only when the solution violates the margin.
    """
    robot = problem.robot_model()
    w = weights(problem)
    ff = problem.mode == "free-floating"
    fuel = (not ff) and w.get("fuel", 0.0) > 0
    if nodes is None:
        nodes = 3
    if substeps is None:
        substeps = 1 if (robot.planar or not ff) else default_substeps(problem)
    s = OCPStructure(
        robot_key=robot_key(problem), planar=robot.planar, n=robot.n, mode=problem.mode,
        N=int(problem.horizon.intervals), free_time=bool(problem.horizon.free_time), fuel=fuel,
        attitude_goal=ff and problem.goal.base_attitude is not None,
        ee_orientation_goal=problem.goal.ee_orientation is not None,
        torque=problem.limits.torque is not None, piw=bool(problem.limits.piw),
        sigma=(problem.solver.sigma_margin > 0) if sigma is None else bool(sigma),
        obstacles=tuple(o.type for o in problem.obstacles),
        scheme=scheme, nodes=int(nodes), substeps=int(substeps),
        base_rate=base_rate or "closed",
        node_vars=False if node_vars is None else bool(node_vars), tol=float(problem.solver.tol),
        max_iter=int(problem.solver.max_iter), nlpsol=problem.solver.nlpsol)
    lay = param_layout(s)
    p = np.zeros(lay["_size"].stop)
    base0 = np.asarray(problem.start.base, dtype=float)
    q0 = np.asarray(problem.start.q, dtype=float)
    c0 = robot.com(base0, q0)
    p[lay["c0"]] = c0
    p[lay["base0"]] = base0
    p[lay["goal"]] = problem.goal.ee_position
    if s.attitude_goal:
        p[lay["goal_att"]] = np.atleast_1d(np.asarray(problem.goal.base_attitude, dtype=float))
    if s.ee_orientation_goal:
        p[lay["goal_eerot"]] = problem.goal.ee_orientation
    p[lay["T"]] = problem.horizon.duration
    p[lay["w"]] = [w.get(k, 0.0) for k in WEIGHT_KEYS]
    if s.sigma:
        p[lay["eps"]] = problem.solver.sigma_margin
    for i, o in enumerate(problem.obstacles):
        c = np.zeros(3)
        c[: len(o.center)] = o.center
        size = np.zeros(3)
        if o.type == "sphere":
            size[0] = o.radius
        else:
            size[: len(o.half_extents)] = o.half_extents
            if robot.planar:
                size[2] = 1.0           # unused third axis (z = 0 for planar robots)
        p[lay[f"obs{i}"]] = np.concatenate([c, size, [OBSTACLE_MARGIN_M]])
    att0 = float(base0[2]) if robot.planar else base0[3:7].copy()
    band = piw_band(problem) if s.piw else None
    hz = problem.horizon
    if s.free_time:
        Tb = (max(float(hz.min_duration or 0.0), MIN_DURATION_S), float(hz.max_duration))
    else:
        Tb = (float(hz.duration), float(hz.duration))
    return OCP(problem=problem, robot=robot, structure=s, p=p, c0=c0, att0=att0, weights=w,
               piw_band=band, T_bounds=Tb)
