"""The OCP's symbolic building blocks: one robot's kinematics and dynamics as CasADi Functions.

:class:`Blocks` is the CasADi twin's (:mod:`ffplan.planner.model.twin`) use in the OCP:
the zero-momentum base rate and its derivatives, the momentum equation, the
Virtual-Manipulator form of J* and the singularity-margin constraint values,
joint torques, the jet wrench and sampled link points, all in base axes with the
base at the origin (the transcription places them in W through the CM relation).

Building them costs seconds for a spatial robot, so they are cached by robot
object in a :class:`BlocksCache`; :data:`DEFAULT_BLOCKS_CACHE` is the process's
default instance (:func:`get_blocks`), and a session may hold its own.

Singularity margin (eq. 23).  ``J*`` is taken in the VM form
``J*_pos = J_r - [r]x z2`` (``r = p_E - c`` in base axes, ``J_r = dr/dq``),
``J*_ang = J_w + z2``, which equals ``J_q + J_b Z`` (checked against
:func:`ffplan.planner.model.momentum.generalized_jacobian` in ``tests/test_blocks.py``) but
needs only ``z2``.  With ``S = J* J*^T - eps^2 I`` (m x m):

* m = 2 (planar position rows): ``det S >= 0`` and ``tr S >= 0`` together are
  *exactly* ``sigma_min >= eps``;
* m > 2 (spatial "full" rows, 6 x n): the m leading principal minors of ``S`` are >= 0
  (Sylvester's criterion: ``S`` positive semidefinite at its boundary, so ``sigma_min >=
  eps``).  ``det S >= 0`` alone also held with two eigenvalues of ``J* J*^T`` below
  ``eps^2``, and Ipopt found such knots (sigma_min 0.0012 for a 0.02 margin).  The plan
  reports the measured ``min_sigma_jstar`` (pinocchio) either way.
"""
from __future__ import annotations

import threading
from collections import OrderedDict

import casadi as ca
import numpy as np

from ffplan.planner.model.body import base_box, body_segments
from ffplan.planner.model.momentum import singularity_rows
from ffplan.planner.model.robot import Robot
from ffplan.planner.model.twin import Twin, get_twin, skew

__all__ = ["Blocks", "BlocksCache", "DEFAULT_BLOCKS_CACHE", "get_blocks", "POINTS_PER_LINK"]

POINTS_PER_LINK = 4           # sampled points per link segment (including its far end)


def _adjugate3(a):
    """``(adj(a), det(a))`` of a 3x3 SX matrix, written out (``a^-1 = adj / det``)."""
    adj = ca.vertcat(
        ca.horzcat(a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1], a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2],
                   a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]),
        ca.horzcat(a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2], a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0],
                   a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]),
        ca.horzcat(a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0], a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1],
                   a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]))
    return adj, a[0, 0] * adj[0, 0] + a[0, 1] * adj[1, 0] + a[0, 2] * adj[2, 0]


class Blocks:
    """CasADi Functions of one robot that the transcriptions use (built once per robot).

    Attributes (``casadi.Function``):

    * ``omega(q, qd)`` -> base angular velocity in base axes (1,) planar / (3,) [rad/s],
      closed form ``-K_w(q)^-1 h(q, qd)`` (see :meth:`_omega_expr`); ``omega_derivs(q, qd, lam)``
      -> ``(W, H)``: its Jacobian in ``(q, qd)`` (1|3, 2n) and the Hessian of ``lam . omega``
      (2n, 2n), spatial robots through the implicit relation (:meth:`_implicit_omega_derivs`)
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
      base is held, so its singularities are the fixed-base ones); their derivatives in ``q``
      for the chain rule: :meth:`margin_derivs`
    * ``torque_ff(q, qd, qdd)`` -> joint torques of the free-floating system (H* qdd + c*) [N m]
    * ``torque_fixed(q, qd, qdd)`` -> joint torques with the base held (free-flying) [N m]
    * ``wrench(q, qd, qdd)`` -> jet wrench (nb,) [N, N m]
    * ``points_local(q)`` -> sampled link points in base axes (3, P) [m]
    * ``segments_local(q)`` -> the link segments' end points in base axes, columns
      ``[a_1, b_1, a_2, b_2, ...]`` (3, 2 L) [m]: each joint origin to its child joints' origins
      (and the end-effector frame), as :func:`ffplan.planner.model.geometry.arm_segments`
    * ``ee_rot_local(q)`` -> end-effector rotation in base axes (3, 3)
    * ``body_ends(q)`` -> the body segments' end points in the body box's axes [m] (6 S,) and
      ``body_end_derivs(q, lam)`` their derivatives (:mod:`ffplan.planner.ocp.body_planes`),
      built on first use
    """

    def __init__(self, robot: Robot, twin: Twin):
        self.robot = robot
        self.twin = twin
        n = robot.n
        q, qd, qdd = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("qdd", n)
        self._qdd_sym = (q, qd, qdd)
        self._torque_ff = None
        self._margin_derivs = {}
        self._body = None
        self.ang = slice(2, 3) if robot.planar else slice(3, 6)
        z2 = self._base_rate(q, qd)
        self._kinematics(q)
        self._singularity(q, z2)
        self._dynamics(q, qd, qdd)
        # sampled link points (joint origins -> next joint / ee frame)
        self.points_local = ca.Function("points_local", [q], [self._link_points(q)])
        self.n_points = int(self.points_local.size_out(0)[1])
        # link segments: end points [a_1, b_1, a_2, b_2, ...]
        self.segments_local = ca.Function("segments_local", [q],
                                          [ca.horzcat(*[c for ab in self._link_segments(q) for c in ab])])
        self.n_segments = int(self.segments_local.size_out(0)[1]) // 2

    def _base_rate(self, q, qd):
        """``omega``, its derivatives, ``z2``, the base momentum and twist; returns ``z2`` (SX)."""
        robot, twin, nb = self.robot, self.twin, self.robot.nb
        ident = ca.DM(robot.identity_base())
        om, implicit = self._omega_expr(q, qd)
        self.omega = ca.Function("omega", [q, qd], [om], ["q", "qd"], ["omega"])
        z2 = ca.jacobian(om, qd)                            # (1|3, n), omega is linear in qd
        lam = ca.SX.sym("lam", om.numel())
        y = ca.vertcat(q, qd)
        # omega's Jacobian in (q, qd) and the Hessian of lam . omega (the transcription's
        # chain-rule Hessian of the Lagrangian, ffplan.planner.ocp.assembly.closed_hessian)
        if implicit is None:
            W, H = ca.jacobian(om, y), ca.hessian(ca.dot(lam, om), y)[0]
        else:
            W, H = self._implicit_omega_derivs(y, lam, om, *implicit)
        self.omega_derivs = ca.Function("omega_derivs", [q, qd, lam], [W, H],
                                        ["q", "qd", "lam"], ["W", "H"])
        self.z2 = ca.Function("z2", [q], [z2])
        vb = ca.SX.sym("vb", nb)
        # base rows of the generalised momentum M v = rnea(q, 0, v): A vb + B qd (eq. 6-7)
        pib = twin.rnea(ident, q, ca.SX.zeros(robot.model.nv), ca.vertcat(vb, qd))[:nb]
        self.momentum_b = ca.Function("momentum_b", [q, vb, qd], [pib], ["q", "vb", "qd"], ["pi_b"])
        self.base_twist = ca.Function("base_twist", [q, qd], [twin.Z(q) @ qd])
        return z2

    def _kinematics(self, q):
        """``r_local``, ``c_local``, ``ee_rot_local``."""
        twin = self.twin
        self.r_local = ca.Function("r_local", [q], [twin.ee_rel_cm_local(q)[:self.robot.ee_dim]])
        self.c_local = ca.Function("c_local", [q], [twin.com_local(q)])
        self.ee_rot_local = ca.Function("ee_rot_local", [q],
                                        [twin.ee_rot(ca.DM(self.robot.identity_base()), q)])

    def _singularity(self, q, z2):
        """``jstar``, ``jstar_full``, ``sigma_con``, ``sigma_con_fixed`` (J* in VM form, see the
        module docstring)."""
        robot, twin, nb = self.robot, self.twin, self.robot.nb
        ident = ca.DM(robot.identity_base())
        eps = ca.SX.sym("eps")
        r3 = twin.ee_rel_cm_local(q)
        Jr = ca.jacobian(r3, q)
        if robot.planar:
            Jpos = Jr[:2, :] + ca.vertcat(-r3[1], r3[0]) @ z2
            Jfull = ca.vertcat(Jpos, twin.ee_jacobian(ident, q)[5, nb:] + z2)
        else:
            Jpos = Jr - skew(r3) @ z2
            Jw = twin.ee_jacobian(ident, q)[3:6, nb:]
            Jfull = ca.vertcat(Jpos, Jw + z2)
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

    def _dynamics(self, q, qd, qdd):
        """``torque_fixed`` (base held) and ``wrench`` (jets)."""
        twin, nb = self.twin, self.robot.nb
        ident = ca.DM(self.robot.identity_base())
        zero_b = ca.SX.zeros(nb)
        self.torque_fixed = ca.Function(
            "torque_fixed", [q, qd, qdd],
            [twin.rnea(ident, q, ca.vertcat(zero_b, qd), ca.vertcat(zero_b, qdd))[nb:]])
        self.wrench = ca.Function("wrench", [q, qd, qdd], [twin.jet_wrench(q, qd, qdd)])

    def margin_derivs(self, fixed: bool = False) -> ca.Function:
        """``(q, eps, lam) -> (W, H)``: the Jacobian in ``q`` of ``sigma_con`` (``fixed``:
        ``sigma_con_fixed``) (m', n) and the Hessian of ``lam . sigma_con`` in ``q`` (n, n), for
        the chain rule through a margin inside an interval
        (:meth:`ffplan.planner.ocp.gauss.Interval.closed`); built on first use."""
        if fixed not in self._margin_derivs:
            sig = self.sigma_con_fixed if fixed else self.sigma_con
            q, eps = ca.SX.sym("q", self.robot.n), ca.SX.sym("eps")
            lam = ca.SX.sym("lam", sig.size1_out(0))
            v = sig(q, eps)
            self._margin_derivs[fixed] = ca.Function(
                "margin_derivs", [q, eps, lam], [ca.jacobian(v, q), ca.hessian(ca.dot(lam, v), q)[0]],
                ["q", "eps", "lam"], ["W", "H"])
        return self._margin_derivs[fixed]

    def _body_functions(self) -> tuple[ca.Function, ca.Function]:
        """``body_ends`` and ``body_end_derivs`` (built on first use, as the robot's body box and
        its segments are needed only with the arm-body rows)."""
        if self._body is None:
            box, idx = base_box(self.robot), body_segments(self.robot)
            q = ca.SX.sym("q", self.robot.n)
            P = self.segments_local(q)
            Rt, c = ca.DM(box.rotation.T), ca.DM(box.center)
            e = ca.vertcat(*[Rt @ (P[:, k] - c) for j in idx for k in (2 * j, 2 * j + 1)])   # (6 S,)
            lam = ca.SX.sym("lam", e.numel())
            ends = ca.Function("body_ends", [q], [e], ["q"], ["ends"])
            derivs = ca.Function("body_end_derivs", [q, lam],
                                 [ca.jacobian(e, q), ca.hessian(ca.dot(lam, e), q)[0]],
                                 ["q", "lam"], ["W", "H"])
            self._body = (ends, derivs)
        return self._body

    def body_ends(self, q):
        """The end points of the :func:`~ffplan.planner.model.body.body_segments` at joints ``q``
        in the body box's axes, centre at 0 [m], as rows (segment, end ``a`` then ``b``,
        coordinate): what :mod:`ffplan.planner.ocp.body_planes` keeps beyond its planes. Shape (6 S,)."""
        return self._body_functions()[0](q)

    def body_end_derivs(self, q, lam):
        """``(W, H)``: the Jacobian in ``q`` of :meth:`body_ends` (6 S, n) and the Hessian of
        ``lam . body_ends`` in ``q`` (n, n), for the chain rule
        (:meth:`ffplan.planner.ocp.gauss.Interval.closed`)."""
        return self._body_functions()[1](q, lam)

    @staticmethod
    def _margin(J, eps):
        """Constraint values >= 0 for ``sigma_min(J) >= eps`` (module docstring)."""
        m = J.shape[0]
        S = J @ J.T - eps ** 2 * ca.SX.eye(m)
        if m == 2:
            return ca.vertcat(S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0], S[0, 0] + S[1, 1])
        return ca.vertcat(*[ca.det(S[:k, :k]) for k in range(1, m + 1)])

    def _omega_expr(self, q, qd):
        """Base angular velocity under zero momentum, closed form, in base axes [rad/s], and
        what its derivatives need: ``(omega, None)`` planar, ``(omega, (w, F, adj, det))`` spatial.

        Planar robots: the twin's ``z2(q) qd`` (angular momentum about the CM,
        one scalar division).  Spatial robots: ``F(q, qd, w) = K_w(q) w + h(q, qd)``,
        :meth:`_cm_momentum` (one pass of the twin's O(n) recursion, ``w`` an SX (3,) symbol
        for the base angular velocity), vanishes under zero momentum, so ``omega = -K_w^-1 h``
        with ``K_w = dF/dw`` (3, 3), ``h = F(q, qd, 0)`` and the 3x3 inverse written out as
        ``adj / det`` (:func:`_adjugate3`).  Its derivatives are taken through this implicit
        relation (:meth:`_implicit_omega_derivs`), not through the adjugate.
        """
        robot, tw = self.robot, self.twin
        if robot.planar:
            return tw.z2(q) @ qd, None
        w = ca.SX.sym("w", 3)
        F = self._cm_momentum(q, qd, w)
        adj, det = _adjugate3(ca.jacobian(F, w))
        om = -(adj @ ca.substitute(F, w, ca.SX.zeros(3))) / det
        return om, (w, F, adj, det)

    def _cm_momentum(self, q, qd, w):
        """Angular momentum about the system CM in base axes [kg m^2/s] of the motion with the base
        twist ``(0, w)`` (``w`` [rad/s], base axes) and joint rates ``qd`` [rad/s], base at the
        origin: from the generalised momentum ``M v = rnea(q, 0, v)``, ``v = [0; w; qd]``, its
        angular base rows less ``c x`` its linear ones (``c`` the CM in base axes).  Linear in
        ``(w, qd)``: ``K_w(q) w + h(q, qd)`` with ``K_w = I_o - m [c]x^T [c]x`` the locked
        system's inertia about the CM. Shape (3,)."""
        robot, tw = self.robot, self.twin
        nb = robot.nb
        pi = tw.rnea(ca.DM(robot.identity_base()), q, ca.SX.zeros(nb + robot.n),
                     ca.vertcat(ca.SX.zeros(3), w, qd))[:nb]
        return pi[3:6] - ca.cross(tw.com_local(q), pi[0:3])

    @staticmethod
    def _implicit_omega_derivs(y, lam, om, w, F, adj, det):
        """``(W, H)`` of the spatial base rate by the implicit function theorem on
        ``F(y, omega(y)) = 0`` (:meth:`_omega_expr`), ``y = (q, qd)`` (2n,):
        ``W = d omega / dy = -K_w^-1 F_y`` (3, 2n) and the Hessian of ``lam . omega``
        ``H = G_yy + G_yw W + W^T G_wy`` (2n, 2n), with ``G(y, w) = mu . F(y, w)`` for the
        fixed ``mu = -K_w^-T lam`` (3,), evaluated at ``w = omega`` (``G_ww = 0``: ``F`` is
        linear in ``w``).  ``G_yy`` is the Hessian of one scalar pass of the recursion, which
        costs a fraction of the adjugate quotient's (instruction counts in docs/benchmarks.md)."""
        mu = ca.SX.sym("mu", 3)
        Gyy, Gy = ca.hessian(ca.dot(mu, F), y)
        Gyw = ca.jacobian(Gy, w)                            # (2n, 3), depends on q and mu only
        W = -(adj @ ca.jacobian(F, y)) / det
        GW = Gyw @ W
        H = Gyy + GW + GW.T
        W, H = ca.substitute([W, H], [w, mu], [om, -(adj.T @ lam) / det])
        return W, H

    @property
    def torque_ff(self) -> ca.Function:
        """Free-floating joint torques ``tau = H* qdd + c*`` (eq. 22), built on first use.

        Exact form without H*: with the base twist of zero momentum ``vb = -A^-1 B qd`` and the
        base acceleration ``ab = -A^-1 (B qdd + h_b)`` the base rows of RNEA vanish, and its
        joint rows are the torques, ``rnea(q, v, [0; qdd])_q + B^T ab``.  ``B qd`` and ``B^T ab``
        are rows of RNEA at zero velocity, and ``A^-1`` is :meth:`_locked_inverse`: no mass
        matrix is formed, which makes the torque rows' derivatives, the dearest part of an NLP
        with torque limits, several times cheaper (docs/benchmarks.md).
        """
        if self._torque_ff is None:
            tw, nb, n = self.twin, self.robot.nb, self.robot.n
            q, qd, qdd = self._qdd_sym
            ident = ca.DM(self.robot.identity_base())
            zb, zv = ca.SX.zeros(nb), ca.SX.zeros(nb + n)
            a_inv = self._locked_inverse(q)
            v = ca.vertcat(-a_inv(tw.rnea(ident, q, zv, ca.vertcat(zb, qd))[:nb]), qd)
            r = tw.rnea(ident, q, v, ca.vertcat(zb, qdd))
            ab = -a_inv(r[:nb])
            tau = r[nb:] + tw.rnea(ident, q, zv, ca.vertcat(ab, ca.SX.zeros(n)))[nb:]
            self._torque_ff = ca.Function("torque_ff", [q, qd, qdd], [tau])
        return self._torque_ff

    def _locked_inverse(self, q):
        """``f -> A(q)^-1 f``: the inverse of the locked system's inertia at the base (the base
        block of the mass matrix), as a map of SX base wrenches (nb,).  Spatial robots through
        the system CM ``c`` in base axes, ``A (v, w) = (m (v - c x w), I_c w + c x m (v - c x w))``:
        ``w = I_c^-1 (n - c x f)``, ``v = f / m + c x w`` with the 3x3 inertia ``I_c`` about the
        CM (one adjugate); planar robots a solve with the 3x3 ``A``."""
        tw, robot = self.twin, self.robot
        if robot.planar:
            A = tw.A(q)
            return lambda f: ca.solve(A, f)
        oM = tw.joint_placements(ca.DM(robot.identity_base()), q)
        m, model = robot.total_mass, robot.model
        pcs = {j: oM[j][1] + oM[j][0] @ ca.SX(model.inertias[j].lever) for j in range(1, model.njoints)}
        c = sum((model.inertias[j].mass * pc for j, pc in pcs.items()), ca.SX.zeros(3)) / m
        Ic = ca.SX.zeros(3, 3)
        for j, pc in pcs.items():
            In, R, d = model.inertias[j], oM[j][0], pc - c
            Ic += R @ ca.SX(In.inertia) @ R.T + In.mass * (ca.dot(d, d) * ca.SX.eye(3) - d @ d.T)
        adj, det = _adjugate3(Ic)

        def apply(f):
            w = adj @ (f[3:6] - ca.cross(c, f[:3])) / det
            return ca.vertcat(f[:3] / m + ca.cross(c, w), w)
        return apply

    def _link_segments(self, q) -> list:
        """``[(a, b), ...]``: every link as the segment from its joint origin to each child joint
        origin (and the end effector), in base axes, base at the origin (SX (3,) each)."""
        robot, tw = self.robot, self.twin
        model = robot.model
        oM = tw.joint_placements(ca.DM(robot.identity_base()), q)
        fr = model.frames[robot.ee_id]
        Re, pe = oM[fr.parentJoint]
        p_ee = pe + Re @ ca.SX(fr.placement.translation)
        children = {j: [] for j in range(1, model.njoints)}
        for j in range(2, model.njoints):
            children[model.parents[j]].append(j)
        segs = []
        for j in range(2, model.njoints):
            ends = [oM[c][1] for c in children[j]] + ([p_ee] if fr.parentJoint == j else [])
            segs += [(oM[j][1], b) for b in ends]
        return segs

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


class BlocksCache:
    """Built :class:`Blocks` by robot object (thread-safe, least recently used first out).

    The key is the robot object itself: an entry holds a reference to its robot, so
    the same object always finds its blocks and another robot (even one of the
    same name) builds its own.
    """

    def __init__(self, maxsize: int = 16):
        self.maxsize = int(maxsize)
        self._items: OrderedDict[int, tuple[Robot, Blocks]] = OrderedDict()
        self._lock = threading.RLock()

    def get(self, robot: Robot) -> Blocks:
        """The blocks of ``robot``, built on first use."""
        with self._lock:
            entry = self._items.get(id(robot))
            if entry is not None and entry[0] is robot:
                self._items.move_to_end(id(robot))
                return entry[1]
            blocks = Blocks(robot, get_twin(robot))
            self._items[id(robot)] = (robot, blocks)
            while len(self._items) > self.maxsize:
                self._items.popitem(last=False)
            return blocks

    def clear(self) -> None:
        """Forget every built entry."""
        with self._lock:
            self._items.clear()

    def __len__(self) -> int:
        return len(self._items)


DEFAULT_BLOCKS_CACHE = BlocksCache()


def get_blocks(robot: Robot, cache: BlocksCache | None = None) -> Blocks:
    """The cached :class:`Blocks` of a robot (``cache`` or :data:`DEFAULT_BLOCKS_CACHE`)."""
    return (DEFAULT_BLOCKS_CACHE if cache is None else cache).get(robot)
