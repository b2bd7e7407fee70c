"""The CasADi twin of pinocchio's recursions for ffplan's robots.

The pip ``pin`` wheel has no ``pinocchio.casadi``; the OCP needs the
free-floating quantities as CasADi expressions, so this module rebuilds them
over ``casadi.SX`` from a ``pin.Model``'s own ``parents``, ``jointPlacements``,
``inertias``, joint axes and frames:

* forward kinematics of the joints and of the end-effector frame,
* the system centre of mass and the centroidal momentum map A_g,
* the recursive Newton–Euler algorithm (Featherstone, body frames, pinocchio's
  ``[linear; angular]`` ordering) and from it the mass matrix (columns of RNEA
  with zero velocity),
* Z = -A⁻¹B (eq. 7-8), z2 from the angular momentum about the CM (eq. 19,
  closed form: a scalar division for planar robots, a 3x3 solve otherwise),
  J* = J_q + J_b Z (eq. 20-21), H* (eq. 22), the jet wrench.

Supported joints: the root ``planar`` / ``free-flyer`` and single-DOF
revolute / prismatic joints with any axis.  Base pose arguments follow
:mod:`ffplan.planner.model.robot` (planar ``[x, y, theta]`` with theta directly, spatial
``[x, y, z, qx, qy, qz, qw]``, the quaternion assumed of unit norm).

Every function is a ``casadi.Function`` built once per robot (:func:`get_twin`
caches) and can be called numerically or on SX/MX symbols.  Agreement with
pinocchio is tested in ``tests/test_twin.py``.
"""
from __future__ import annotations

import logging

import casadi as ca
import numpy as np

from ffplan.planner.errors import RobotError
from ffplan.planner.model.robot import Robot

log = logging.getLogger(__name__)


def _rodrigues(axis: np.ndarray, angle):
    """Rotation matrix about a unit ``axis`` by ``angle`` (SX). Shape (3, 3)."""
    a = np.asarray(axis, dtype=float)
    K = ca.SX(np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]]))
    c, s = ca.cos(angle), ca.sin(angle)
    return ca.SX.eye(3) + s * K + (1 - c) * (K @ K)


def _rot_z(angle):
    c, s = ca.cos(angle), ca.sin(angle)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def quat_to_rot(qv):
    """Rotation matrix from a unit quaternion ``[qx, qy, qz, qw]`` (SX/MX/DM). Shape (3, 3)."""
    x, y, z, w = qv[0], qv[1], qv[2], qv[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        ca.horzcat(2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        ca.horzcat(2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)))


def skew(v):
    """Skew-symmetric matrix of a 3-vector (SX/MX). Shape (3, 3)."""
    return ca.vertcat(ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]), ca.horzcat(-v[1], v[0], 0))


def _joint_axis(jm) -> tuple[str, np.ndarray]:
    """Kind (``"R"`` / ``"P"``) and unit axis of a 1-DOF pinocchio joint model."""
    if jm.nq != 1 or jm.nv != 1:
        raise RobotError(f"joint type {jm.shortname()} is not supported by the CasADi twin",
                         field="robot.urdf", allowed="revolute or prismatic joints with nq = nv = 1")
    jd = jm.createData()
    jm.calc(jd, np.zeros(1))
    S = np.asarray(jd.S, dtype=float).reshape(6)
    v, w = S[:3], S[3:]
    if np.linalg.norm(w) > 1e-12:
        return "R", w / np.linalg.norm(w)
    return "P", v / np.linalg.norm(v)


class Twin:
    """CasADi twin of one robot. Attributes are ``casadi.Function`` objects.

    Functions (inputs → outputs; ``nb`` base dofs, ``n`` joints, ``nv = nb + n``):

    * ``ee_pos(base, q)`` → ee position in W, shape (2,) planar / (3,)
    * ``ee_rot(base, q)`` → ee rotation in W, (3, 3)
    * ``ee_jacobian(base, q)`` → (6, nv) LOCAL_WORLD_ALIGNED frame Jacobian
    * ``com(base, q)`` → (3,);  ``com_local(q)`` → CM in the base frame (3,)
    * ``ee_rel_cm_local(q)`` → p_E − c in the base frame (3,) (the VM's reach vector)
    * ``centroidal_map(base, q)`` → A_g (6, nv), world axes, about the CM
    * ``rnea(base, q, v, a)`` → generalised forces (nv,)
    * ``M(q)`` (nv, nv), ``A(q)`` (nb, nb), ``B(q)`` (nb, n), ``Z(q)`` (nb, n)
    * ``z2(q)`` → angular rows of Z, (1, n) planar / (3, n)
    * ``ang_momentum_map(q)`` → ``(K_w, K_q)``: base-frame angular momentum about
      the CM is ``K_w ω + K_q qd`` (the base's linear velocity does not enter)
    * ``jstar(base, q)`` → J* position rows (2|3, n); ``jstar_full(base, q)`` (3|6, n)
    * ``joint_origins(base, q)`` → world positions of the arm's joint origins (3, n), in
      pinocchio joint order; :meth:`joint_placements` gives every joint frame symbolically
    * ``hstar(q)`` → H* (n, n);  ``jet_wrench(q, qd, qdd)`` → base wrench (nb,)
    """

    def __init__(self, robot: Robot):
        self.robot = robot
        model = robot.model
        self.planar = robot.planar
        self.nb, self.n, self.nv = robot.nb, robot.n, model.nv
        self._joints = []
        for j in range(2, model.njoints):
            kind, axis = _joint_axis(model.joints[j])
            self._joints.append((j, kind, axis))
        self._build()

    # ---------------------------------------------------------------- kinematics
    def _base_placement(self, base):
        if self.planar:
            return _rot_z(base[2]), ca.vertcat(base[0], base[1], 0)
        return quat_to_rot(base[3:7]), base[0:3]

    def _fk(self, base, q):
        """World placements (R, p) of every joint frame, indexed by pinocchio joint id."""
        model = self.robot.model
        oM = {1: self._base_placement(base)}
        for k, (j, kind, axis) in enumerate(self._joints):
            Rp, pp = oM[model.parents[j]]
            X = model.jointPlacements[j]
            R0 = Rp @ ca.SX(X.rotation)
            p0 = pp + Rp @ ca.SX(X.translation)
            if kind == "R":
                oM[j] = (R0 @ _rodrigues(axis, q[k]), p0)
            else:
                oM[j] = (R0, p0 + R0 @ ca.SX(axis) * q[k])
        return oM

    def joint_placements(self, base, q) -> dict:
        """World placements of every joint frame: ``{pinocchio joint id: (R (3, 3), p (3,))}``.

        The twin's forward kinematics (id 1 is the base); ``base`` and ``q`` may be
        SX / MX / DM / numpy (base pose as in :mod:`ffplan.planner.model.robot`).  The public face of
        what the OCP's link points are built from; numerically see :attr:`joint_origins`.
        """
        numeric = not isinstance(base, (ca.SX, ca.MX)) and not isinstance(q, (ca.SX, ca.MX))
        if numeric:
            base = ca.DM(np.asarray(base, dtype=float))
            q = ca.DM(np.asarray(q, dtype=float))
        oM = self._fk(base, q)
        if numeric:                       # constant SX expressions -> numbers
            oM = {j: (ca.evalf(R), ca.evalf(p)) for j, (R, p) in oM.items()}
        return oM

    def _ancestors(self, j):
        model = self.robot.model
        out = []
        while j > 1:
            out.append(j)
            j = model.parents[j]
        return out

    def _point_jacobian(self, oM, joint_id, p):
        """6 x nv Jacobian [v_point; omega] (world axes) of a point ``p`` fixed on ``joint_id``'s body."""
        Rb, pb = oM[1]
        cols = []
        if self.planar:
            ez = Rb[:, 2]
            cols += [ca.vertcat(Rb[:, 0], ca.SX.zeros(3)), ca.vertcat(Rb[:, 1], ca.SX.zeros(3)),
                     ca.vertcat(ca.cross(ez, p - pb), ez)]
        else:
            for k in range(3):
                cols.append(ca.vertcat(Rb[:, k], ca.SX.zeros(3)))
            for k in range(3):
                cols.append(ca.vertcat(ca.cross(Rb[:, k], p - pb), Rb[:, k]))
        anc = set(self._ancestors(joint_id))
        for (j, kind, axis) in self._joints:
            if j not in anc:
                cols.append(ca.SX.zeros(6))
                continue
            Rj, pj = oM[j]
            a = Rj @ ca.SX(axis)
            cols.append(ca.vertcat(ca.cross(a, p - pj), a) if kind == "R" else ca.vertcat(a, ca.SX.zeros(3)))
        return ca.horzcat(*cols)

    def _com(self, oM):
        model = self.robot.model
        mtot = 0.0
        c = ca.SX.zeros(3)
        for j in range(1, model.njoints):
            I = model.inertias[j]
            R, p = oM[j]
            c += I.mass * (p + R @ ca.SX(I.lever))
            mtot += I.mass
        return c / mtot

    def _centroidal_map(self, oM):
        model = self.robot.model
        c = self._com(oM)
        Ag = ca.SX.zeros(6, self.nv)
        for j in range(1, model.njoints):
            I = model.inertias[j]
            R, p = oM[j]
            pc = p + R @ ca.SX(I.lever)
            J = self._point_jacobian(oM, j, pc)
            Jv, Jw = J[:3, :], J[3:, :]
            Iw = R @ ca.SX(I.inertia) @ R.T
            Ag[:3, :] += I.mass * Jv
            Ag[3:, :] += I.mass * (skew(pc - c) @ Jv) + Iw @ Jw
        return Ag

    # ---------------------------------------------------------------- dynamics
    def _rnea(self, base, q, v, a):
        """Featherstone RNEA in body frames. Returns generalised forces (nv,)."""
        model = self.robot.model
        nb = self.nb
        # root
        if self.planar:
            S0 = np.zeros((6, 3))
            S0[0, 0] = S0[1, 1] = S0[5, 2] = 1.0
        else:
            S0 = np.eye(6)
        S0 = ca.SX(S0)
        vel = {1: S0 @ v[:nb]}
        acc = {1: S0 @ a[:nb]}      # c_J = 0 and v x S qd = v x v = 0 for the root
        Xs = {}
        Ss = {1: S0}
        for k, (j, kind, axis) in enumerate(self._joints):
            X = model.jointPlacements[j]
            if kind == "R":
                Rj = ca.SX(X.rotation) @ _rodrigues(axis, q[k])
                pj = ca.SX(X.translation)
                S = ca.vertcat(ca.SX.zeros(3), ca.SX(axis))
            else:
                Rj = ca.SX(X.rotation)
                pj = ca.SX(X.translation) + ca.SX(X.rotation) @ ca.SX(axis) * q[k]
                S = ca.vertcat(ca.SX(axis), ca.SX.zeros(3))
            Xs[j] = (Rj, pj)
            Ss[j] = S
            vp, ap = vel[model.parents[j]], acc[model.parents[j]]
            vj = self._motion_to_child(Rj, pj, vp) + S * v[nb + k]
            aj = self._motion_to_child(Rj, pj, ap) + S * a[nb + k] + self._mcross(vj, S * v[nb + k])
            vel[j], acc[j] = vj, aj
        f = {}
        for j in range(1, model.njoints):
            I = model.inertias[j]
            f[j] = self._inertia_mul(I, acc[j]) + self._fcross(vel[j], self._inertia_mul(I, vel[j]))
        tau = [None] * self.nv
        for k in reversed(range(len(self._joints))):
            j = self._joints[k][0]
            tau[nb + k] = ca.dot(Ss[j], f[j])
            Rj, pj = Xs[j]
            par = model.parents[j]
            f[par] = f[par] + self._force_to_parent(Rj, pj, f[j])
        ftau0 = S0.T @ f[1]
        for i in range(nb):
            tau[i] = ftau0[i]
        return ca.vertcat(*tau)

    @staticmethod
    def _motion_to_child(R, p, m):
        lin, ang = m[:3], m[3:]
        return ca.vertcat(R.T @ (lin + ca.cross(ang, p)), R.T @ ang)

    @staticmethod
    def _force_to_parent(R, p, f):
        fl = R @ f[:3]
        return ca.vertcat(fl, R @ f[3:] + ca.cross(p, fl))

    @staticmethod
    def _mcross(v, m):
        vl, w = v[:3], v[3:]
        return ca.vertcat(ca.cross(w, m[:3]) + ca.cross(vl, m[3:]), ca.cross(w, m[3:]))

    @staticmethod
    def _fcross(v, f):
        vl, w = v[:3], v[3:]
        return ca.vertcat(ca.cross(w, f[:3]), ca.cross(w, f[3:]) + ca.cross(vl, f[:3]))

    @staticmethod
    def _inertia_mul(I, m):
        c = ca.SX(I.lever)
        lin = I.mass * (m[:3] - ca.cross(c, m[3:]))
        return ca.vertcat(lin, ca.SX(I.inertia) @ m[3:] + ca.cross(c, lin))

    def z_centroidal(self, q):
        """``Z(q)`` (nb, n) as an SX expression of ``q`` from the centroidal momentum map (the
        angular rows about the CM) with the base at the origin of W, where its base-linear
        block is ``m I`` (zero momentum: ``A_g [v_b; qd] = 0``), block-triangular since the
        base's linear velocity moves no angular momentum about the CM: ``z2 = -K_w^-1 K_q``
        (:attr:`z2`), then the linear rows from the linear momentum ``m v + A_lin,w z2 qd +
        A_lin,q qd = 0``.  The same map as :attr:`Z` (``-A^-1 B`` from the mass matrix's RNEA
        columns) in about half its operations, and half its reverse derivative's."""
        nb = self.nb
        model = self.robot.model
        Ag = self._centroidal_map(self._fk(ca.DM(self.robot.identity_base()), q))
        m = sum(model.inertias[j].mass for j in range(1, model.njoints))
        if self.planar:
            z2 = -Ag[5, nb:] / Ag[5, 2]
            return ca.vertcat(-(Ag[0:2, nb:] + Ag[0:2, 2] @ z2) / m, z2)
        z2 = -ca.solve(Ag[3:, 3:6], Ag[3:, nb:])
        return ca.vertcat(-(Ag[0:3, nb:] + Ag[0:3, 3:6] @ z2) / m, z2)

    # ---------------------------------------------------------------- build
    def _build(self):
        nb, n, nv = self.nb, self.n, self.nv
        pdim = 3 if self.planar else 7
        base = ca.SX.sym("base", pdim)
        q = ca.SX.sym("q", n)
        v = ca.SX.sym("v", nv)
        a = ca.SX.sym("a", nv)
        qd = ca.SX.sym("qd", n)
        qdd = ca.SX.sym("qdd", n)
        ident = ca.DM(self.robot.identity_base())
        model = self.robot.model
        fr = model.frames[self.robot.ee_id]
        ee_joint = fr.parentJoint

        def ee_placement(oM):
            R, p = oM[ee_joint]
            return R @ ca.SX(fr.placement.rotation), p + R @ ca.SX(fr.placement.translation)

        oM = self._fk(base, q)
        Re, pe = ee_placement(oM)
        edim = 2 if self.planar else 3
        self.ee_pos = ca.Function("ee_pos", [base, q], [pe[:edim]], ["base", "q"], ["p"])
        self.ee_rot = ca.Function("ee_rot", [base, q], [Re], ["base", "q"], ["R"])
        self.joint_origins = ca.Function(
            "joint_origins", [base, q], [ca.horzcat(*[oM[j][1] for j in range(2, model.njoints)])],
            ["base", "q"], ["p"])
        Jee = self._point_jacobian(oM, ee_joint, pe)
        self.ee_jacobian = ca.Function("ee_jacobian", [base, q], [Jee], ["base", "q"], ["J"])
        c = self._com(oM)
        self.com = ca.Function("com", [base, q], [c], ["base", "q"], ["c"])
        Ag = self._centroidal_map(oM)
        self.centroidal_map = ca.Function("centroidal_map", [base, q], [Ag], ["base", "q"], ["Ag"])
        self.rnea = ca.Function("rnea", [base, q, v, a], [self._rnea(base, q, v, a)],
                                ["base", "q", "v", "a"], ["tau"])

        # base at the origin of W: quantities of the configuration only
        oM0 = self._fk(ident, q)
        c0 = self._com(oM0)
        _, pe0 = ee_placement(oM0)
        self.com_local = ca.Function("com_local", [q], [c0], ["q"], ["c"])
        self.ee_rel_cm_local = ca.Function("ee_rel_cm_local", [q], [pe0 - c0], ["q"], ["r"])
        zero = ca.SX.zeros(nv)
        cols = [self._rnea(ident, q, zero, ca.SX(np.eye(nv)[:, i])) for i in range(nv)]
        M = ca.horzcat(*cols)
        M = 0.5 * (M + M.T)
        self.M = ca.Function("M", [q], [M], ["q"], ["M"])
        A, B = M[:nb, :nb], M[:nb, nb:]
        self.A = ca.Function("A", [q], [A], ["q"], ["A"])
        self.B = ca.Function("B", [q], [B], ["q"], ["B"])
        Z = -ca.solve(A, B)
        self.Z = ca.Function("Z", [q], [Z], ["q"], ["Z"])
        # angular momentum about the CM in base axes: rows 3:6 of A_g (world = base axes here)
        Ag0 = self._centroidal_map(oM0)
        if self.planar:
            Kw, Kq = Ag0[5, 2], Ag0[5, nb:]
            z2 = -Kq / Kw
        else:
            Kw, Kq = Ag0[3:, 3:6], Ag0[3:, nb:]
            z2 = -ca.solve(Kw, Kq)
        self.ang_momentum_map = ca.Function("ang_momentum_map", [q], [Kw, Kq], ["q"], ["Kw", "Kq"])
        self.z2 = ca.Function("z2", [q], [z2], ["q"], ["z2"])
        Js_full = Jee[:, nb:] + Jee[:, :nb] @ Z
        rows_full = [0, 1, 5] if self.planar else list(range(6))
        rows_pos = [0, 1] if self.planar else [0, 1, 2]
        self.jstar = ca.Function("jstar", [base, q], [Js_full[rows_pos, :]], ["base", "q"], ["Jstar"])
        self.jstar_full = ca.Function("jstar_full", [base, q], [Js_full[rows_full, :]], ["base", "q"], ["Jstar"])
        H = M[nb:, nb:] + B.T @ Z
        self.hstar = ca.Function("hstar", [q], [0.5 * (H + H.T)], ["q"], ["Hstar"])
        w = self._rnea(ident, q, ca.vertcat(ca.SX.zeros(nb), qd), ca.vertcat(ca.SX.zeros(nb), qdd))[:nb]
        self.jet_wrench = ca.Function("jet_wrench", [q, qd, qdd], [w], ["q", "qd", "qdd"], ["w"])


def get_twin(robot: Robot) -> Twin:
    """The (cached) :class:`Twin` of ``robot``; built once per Robot object (kept on it)."""
    tw = robot.__dict__.get("_twin")
    if tw is None:
        log.debug("building CasADi twin of %s", robot.name)
        tw = Twin(robot)
        robot.__dict__["_twin"] = tw
    return tw
