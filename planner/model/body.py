"""The spacecraft's body as a box in the base frame, and the arm's clearance from it.

* :func:`base_box` — from the URDF's collision (else visual) geometry of the root link when it
  has a box, cylinder or sphere; otherwise the box of uniform density with the base's mass and
  principal moments of inertia.
* :func:`body_segments` — which arm segments must keep clear of it: all but those attached at
  the mount (a segment whose start is the first joint's origin in every configuration).
* :func:`body_clearance` / :func:`body_clearances` — the smallest distance [m] of those
  segments to the box, at one configuration / many at once (exact, :func:`box_distances`).

The clearance is ``limits.body_clearance_m`` (docs/problems.md); the OCP keeps it by separating
planes (:mod:`ffplan.planner.ocp.body_planes`), the default margin too.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from xml.etree import ElementTree

import numpy as np
import pinocchio as pin

from ffplan.planner.model.batch import base_frame_points
from ffplan.planner.model.geometry import arm_segments
from ffplan.planner.model.robot import Robot

__all__ = ["BaseBox", "base_box", "body_segments", "body_clearance", "body_clearances", "body_segment_distances",
           "body_segment_ends", "body_distance_gradients", "box_distances", "closest_points", "segments_in_base", "MIN_BOX_SIDE_M", "MOUNT_TOL_M",
           "BOUND_SLACK_M"]

MIN_BOX_SIDE_M = 0.02     # a flat plate's inertia gives a zero-thickness box: at least this [m]
MOUNT_TOL_M = 1e-9        # a segment starting this close to the mount is attached at it [m]
BOUND_SLACK_M = 1e-9      # body_clearances: a segment whose lower bound is within this of the upper
                          # one is measured (the bounds' rounding, ~1e-16 m per metre, must not
                          # skip the nearest segment where a bound is tight: a link along a face normal) [m]


@dataclass(frozen=True)
class BaseBox:
    """The spacecraft's box in the base frame.

    Attributes:
        center: box centre in the base frame [m]. Shape (3,).
        rotation: box axes in the base frame (columns). Shape (3, 3).
        size: side lengths along those axes [m]. Shape (3,).
        source: ``"collision"``, ``"visual"`` (URDF geometry) or ``"inertia"``.
    """

    center: np.ndarray
    rotation: np.ndarray
    size: np.ndarray
    source: str

    def corners(self) -> np.ndarray:
        """The 8 corners in the base frame [m], bit i of the index = +/- along axis i. Shape (8, 3)."""
        signs = np.array([[(k >> i & 1) * 2 - 1 for i in range(3)] for k in range(8)], dtype=float)
        return self.center + (signs * self.size / 2) @ self.rotation.T

    def transform(self) -> np.ndarray:
        """Homogeneous transform of the box frame in the base frame. Shape (4, 4)."""
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.rotation, self.center
        return T


def _root_link(root: ElementTree.Element):
    children = {j.find("child").get("link") for j in root.iter("joint") if j.find("child") is not None}
    for link in root.iter("link"):
        if link.get("name") not in children:
            return link
    return None


def _geometry_box(link) -> BaseBox | None:
    """A box around the first box / cylinder / sphere of the link's collision, else visual, geometry."""
    for kind in ("collision", "visual"):
        for el in link.findall(kind):
            g = el.find("geometry")
            if g is None:
                continue
            if g.find("box") is not None:
                size = np.array([float(x) for x in g.find("box").get("size").split()])
            elif g.find("cylinder") is not None:
                c = g.find("cylinder")
                r, ln = float(c.get("radius")), float(c.get("length"))
                size = np.array([2 * r, 2 * r, ln])
            elif g.find("sphere") is not None:
                size = np.full(3, 2 * float(g.find("sphere").get("radius")))
            else:
                continue
            o = el.find("origin")
            xyz = np.array([float(x) for x in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()])
            rpy = np.array([float(x) for x in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()])
            return BaseBox(xyz, pin.rpy.rpyToMatrix(*rpy), size, kind)
    return None


@functools.lru_cache(maxsize=64)
def _urdf_box(path: str) -> BaseBox | None:
    """The box of the root link's geometry in the URDF at ``path``, None without one (parsed
    once per path, as the robots are loaded; its arrays read-only)."""
    try:
        link = _root_link(ElementTree.parse(path).getroot())
    except (OSError, ElementTree.ParseError):
        link = None
    box = _geometry_box(link) if link is not None else None
    for a in () if box is None else (box.center, box.rotation, box.size):
        a.flags.writeable = False
    return box


def _memo(robot: Robot, key: str, make):
    """``make(robot)`` kept on the robot (its kinematics and URDF do not change)."""
    memo = robot.__dict__.setdefault("_body_memo", {})
    if key not in memo:
        memo[key] = make(robot)
    return memo[key]


def base_box(robot: Robot) -> BaseBox:
    """The spacecraft's box (see the module docstring; computed once per robot)."""
    return _memo(robot, "box", _base_box)


def _base_box(robot: Robot) -> BaseBox:
    box = _urdf_box(str(robot.urdf_path))
    if box is not None:
        return box
    inert = robot.model.inertias[1]
    moments, axes = np.linalg.eigh(np.asarray(inert.inertia))
    # uniform box: I_a = m (b^2 + c^2) / 12  ->  a^2 = 6 (I_b + I_c - I_a) / m
    total = moments.sum()
    sq = 6.0 * (total - 2.0 * moments) / inert.mass
    size = np.maximum(np.sqrt(np.clip(sq, 0.0, None)), MIN_BOX_SIDE_M)
    return BaseBox(np.asarray(inert.lever, dtype=float).copy(), axes, size, "inertia")


def segments_in_base(robot: Robot, q) -> np.ndarray:
    """The arm's segments (:func:`ffplan.planner.model.geometry.arm_segments`) in the base frame,
    base at the origin [m]. Shape (n, 2, 3)."""
    return arm_segments(robot, robot.identity_base(), q, full=True)


def body_segments(robot: Robot) -> tuple[int, ...]:
    """Indices of the segments that keep clear of the body: those whose start is not the mount
    in two configurations (zero and a fixed non-trivial one; computed once per robot)."""
    return _memo(robot, "segments", _body_segments)


def _body_segments(robot: Robot) -> tuple[int, ...]:
    out = []
    for q in (np.zeros(robot.n), np.linspace(0.3, 0.9, robot.n)):
        S = segments_in_base(robot, q)
        out.append({j for j in range(len(S)) if np.linalg.norm(S[j, 0] - S[0, 0]) > MOUNT_TOL_M})
    return tuple(sorted(out[0] | out[1]))


def box_distances(box: BaseBox, a, b) -> np.ndarray:
    """Distances [m] from segments ``[a, b]`` (base frame, shapes (..., 3)) to the box, exact
    (0 when they meet; :func:`closest_points` in the box's axes). Shape (...)."""
    a = (np.asarray(a, dtype=float) - box.center) @ box.rotation       # box axes
    b = (np.asarray(b, dtype=float) - box.center) @ box.rotation
    x, y = closest_points(a, b, box.size / 2)
    return np.linalg.norm(x - y, axis=-1)


def closest_points(a, b, half) -> tuple[np.ndarray, np.ndarray]:
    """The closest points ``(x, y)`` [m] of segments ``[a, b]`` and the box of half extents
    ``half`` centred at 0 (all in the box's axes, ``a, b`` shapes (..., 3)): ``x`` on the
    segment, ``y`` in the box (``x = y`` where they meet).  Shapes (..., 3), (..., 3).

    Along a segment the squared distance to the box is a convex piecewise quadratic in its
    parameter ``t``, with pieces bounded by the ``t`` where a coordinate crosses a face plane:
    its minimum is the least of the pieces' minima (:func:`_piece_minimisers`)."""
    h = np.asarray(half, dtype=float)
    a = np.asarray(a, dtype=float)
    d = np.asarray(b, dtype=float) - a
    with np.errstate(divide="ignore", invalid="ignore"):
        planes = np.concatenate([(h - a) / d, (-h - a) / d], axis=-1)    # (..., 6)
    ends = np.broadcast_to([0.0, 1.0], a.shape[:-1] + (2,))
    T = np.sort(np.concatenate([ends, np.clip(np.nan_to_num(planes), 0.0, 1.0)], axis=-1), axis=-1)
    t = _piece_minimisers(a, d, h, T)                                   # (..., 7)
    x = a[..., None, :] + t[..., None] * d[..., None, :]
    sq = np.square(np.maximum(np.abs(x) - h, 0.0)).sum(axis=-1)
    best = np.argmin(sq, axis=-1)[..., None, None]
    xb = np.take_along_axis(x, best, axis=-2)[..., 0, :]
    return xb, np.clip(xb, -h, h)


def _piece_minimisers(a, d, h, T) -> np.ndarray:
    """Where the squared box distance is least on each piece ``[T_i, T_i+1]``: there it is the
    convex quadratic of the coordinates outside the box (sign ``s_i`` at the piece's middle),
    least at ``t = sum (s_i h_i - a_i) d_i / sum d_i^2`` clipped to the piece (anywhere when
    none is outside). Shape (..., 7)."""
    lo, hi = T[..., :-1], T[..., 1:]
    mid = 0.5 * (lo + hi)
    x = a[..., None, :] + mid[..., None] * d[..., None, :]              # (..., 7, 3)
    dd = np.where(np.abs(x) > h, d[..., None, :], 0.0)
    num = np.sum((np.sign(x) * h - a[..., None, :]) * dd, axis=-1)
    den = np.sum(dd * dd, axis=-1)
    t = np.divide(num, den, out=mid, where=den > 0)
    return np.clip(t, lo, hi)


def body_segment_ends(robot: Robot, Q, box: BaseBox | None = None, segments=None) -> np.ndarray:
    """The end points of the :func:`body_segments` (or ``segments``) in the body box's axes,
    centre at 0 [m], at each joint configuration of ``Q`` (shape (..., n)): batched forward
    kinematics (:func:`ffplan.planner.model.batch.base_frame_points`). Shape (..., S, 2, 3)."""
    box = base_box(robot) if box is None else box
    idx = list(body_segments(robot) if segments is None else segments)
    Q = np.asarray(Q, dtype=float)
    E = _ends_in_box(base_frame_points(robot, Q.reshape(-1, robot.n)), idx, box)   # (K, S, 2, 3)
    return E.reshape(Q.shape[:-1] + E.shape[1:])


def _ends_in_box(P: np.ndarray, idx: list, box: BaseBox) -> np.ndarray:
    """The ends of segments ``idx`` of the chain points ``P`` (base frame, shape (..., n + 1, 3))
    in the box's axes, centre at 0 [m]. Shape (..., S, 2, 3)."""
    E = np.stack([P[..., idx, :], P[..., [j + 1 for j in idx], :]], axis=-2)
    return (E - box.center) @ box.rotation


def body_segment_distances(robot: Robot, Q, box: BaseBox | None = None, segments=None) -> np.ndarray:
    """Distance [m] of each of the :func:`body_segments` to the body box at each joint
    configuration of ``Q`` (shape (K, n)): :func:`body_segment_ends` and :func:`closest_points`
    (0 when a segment touches or enters it). Shape (K, segments)."""
    box = base_box(robot) if box is None else box
    idx = list(body_segments(robot) if segments is None else segments)
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    if not idx:
        return np.zeros((len(Q), 0))
    E = body_segment_ends(robot, Q, box, idx)
    x, y = closest_points(E[..., 0, :], E[..., 1, :], box.size / 2)
    return np.linalg.norm(x - y, axis=-1)


def body_clearances(robot: Robot, Q, box: BaseBox | None = None, segments=None) -> np.ndarray:
    """Smallest distance [m] of the :func:`body_segments` to the body box at each joint
    configuration of ``Q`` (the least of :func:`body_segment_distances`; inf when no segment
    applies). Shape (K,).

    Only the segments that can be the nearest get the exact :func:`closest_points`: a segment's
    distance is at least its midpoint's distance from the box less its half length, and the
    nearest segment is at most as far as the nearest segment end; a segment whose lower bound
    exceeds that by more than :data:`BOUND_SLACK_M` is skipped (the same least distances, to
    the bit: both bounds are tight for a segment along a box face's normal, a straight arm at
    its home configuration, where their rounding alone would skip every segment)."""
    box = base_box(robot) if box is None else box
    idx = list(body_segments(robot) if segments is None else segments)
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    if not idx:
        return np.full(len(Q), np.inf)
    E = body_segment_ends(robot, Q, box, idx)                            # (K, S, 2, 3)
    half = box.size / 2
    ends = np.linalg.norm(np.maximum(np.abs(E) - half, 0.0), axis=-1)    # (K, S, 2): exact
    upper = ends.min(axis=(1, 2))                                        # (K,)
    mid = 0.5 * (E[..., 0, :] + E[..., 1, :])
    reach = 0.5 * np.linalg.norm(E[..., 1, :] - E[..., 0, :], axis=-1)
    lower = np.linalg.norm(np.maximum(np.abs(mid) - half, 0.0), axis=-1) - reach   # (K, S)
    k, j = np.nonzero(lower <= upper[:, None] + BOUND_SLACK_M)
    x, y = closest_points(E[k, j, 0], E[k, j, 1], half)
    out = np.full(len(Q), np.inf)
    np.minimum.at(out, k, np.linalg.norm(x - y, axis=-1))
    return out


def body_clearance(robot: Robot, q, box: BaseBox | None = None, segments=None) -> float:
    """Smallest distance [m] of the :func:`body_segments` to the body box at joints ``q``
    (:func:`body_clearances` of one configuration)."""
    return float(body_clearances(robot, np.asarray(q, dtype=float)[None], box, segments)[0])


def body_distance_gradients(robot: Robot, q, box: BaseBox | None = None,
                            segments=None) -> tuple[np.ndarray, np.ndarray]:
    """The distances ``d`` [m] of the :func:`body_segments` (or ``segments``) to the body box at
    one joint configuration ``q`` (n,) and their gradients ``dd/dq`` [m/rad], analytic: the
    segment's closest point ``x`` is fixed on its link (the frame of the segment's first
    joint), and ``dd/dq = n . dx/dq`` with ``n`` the unit vector from the box's closest point
    (witness points unique; 0 where a segment touches or enters the box, where ``d`` is flat).
    One pinocchio pass (joint placements and Jacobians, base at the origin).  The arm is a
    serial chain (segment ``j`` from arm joint ``j``'s origin to the next one's, or to the end
    effector, on joint ``j``'s link), as :func:`body_segment_ends` takes it. Shapes (S,), (S, n)."""
    box = base_box(robot) if box is None else box
    idx = list(body_segments(robot) if segments is None else segments)
    if not idx:
        return np.zeros(0), np.zeros((0, robot.n))
    model, data, nb = robot.model, robot.data, robot.nb
    pin.computeJointJacobians(model, data, robot.qfull(robot.identity_base(), np.asarray(q, dtype=float)))
    P = np.array([data.oMi[j].translation for j in range(2, model.njoints)]
                 + [pin.updateFramePlacement(model, data, robot.ee_id).translation])   # (n + 1, 3)
    ends = _ends_in_box(P, idx, box)
    x, y = closest_points(ends[:, 0], ends[:, 1], box.size / 2)           # box axes
    diff = x - y
    d = np.linalg.norm(diff, axis=-1)
    n = np.divide(diff, d[:, None], out=np.zeros_like(diff), where=d[:, None] > 0) @ box.rotation.T
    r = x @ box.rotation.T + box.center - P[idx]                         # from the link's joint
    J = np.stack([pin.getJointJacobian(model, data, j + 2, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:, nb:]
                  for j in idx])                                          # (S, 6, n)
    lin, w = J[:, :3], J[:, 3:]
    wxr = np.stack([w[:, 1] * r[:, 2, None] - w[:, 2] * r[:, 1, None],
                    w[:, 2] * r[:, 0, None] - w[:, 0] * r[:, 2, None],
                    w[:, 0] * r[:, 1, None] - w[:, 1] * r[:, 0, None]], axis=1)
    return d, np.einsum("sin,si->sn", lin + wxr, n)
