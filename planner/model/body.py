"""The spacecraft's body as a box in the base frame, and the arm's clearance from it.

* :func:`base_box` — from the URDF's collision (else visual) geometry of the root link when it
  has a box, cylinder or sphere; otherwise the box of uniform density with the base's mass and
  principal moments of inertia.
* :func:`body_segments` — which arm segments must keep clear of it: all but those attached at
  the mount (a segment whose start is the first joint's origin in every configuration).
* :func:`body_clearance` — the smallest distance [m] of those segments to the box.

The clearance is opt-in (``limits.body_clearance_m``, docs/problems.md): its exact rows are
expensive, and planar robots' arms move in a plane above the base plate.
"""
from __future__ import annotations

from dataclasses import dataclass
from xml.etree import ElementTree

import numpy as np
import pinocchio as pin

from ffplan.planner.model.geometry import arm_segments
from ffplan.planner.model.robot import Robot

__all__ = ["BaseBox", "base_box", "body_segments", "body_clearance", "segments_in_base",
           "MIN_BOX_SIDE_M", "MOUNT_TOL_M"]

MIN_BOX_SIDE_M = 0.02     # a flat plate's inertia gives a zero-thickness box: at least this [m]
MOUNT_TOL_M = 1e-9        # a segment starting this close to the mount is attached at it [m]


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


def base_box(robot: Robot) -> BaseBox:
    """The spacecraft's box (see the module docstring)."""
    try:
        link = _root_link(ElementTree.parse(robot.urdf_path).getroot())
    except (OSError, ElementTree.ParseError):
        link = None
    box = _geometry_box(link) if link is not None else None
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
    in two configurations (zero and a fixed non-trivial one)."""
    out = []
    for q in (np.zeros(robot.n), np.linspace(0.3, 0.9, robot.n)):
        S = segments_in_base(robot, q)
        out.append({j for j in range(len(S)) if np.linalg.norm(S[j, 0] - S[0, 0]) > MOUNT_TOL_M})
    return tuple(sorted(out[0] | out[1]))


def _box_distance(box: BaseBox, a, b, steps: int = 64) -> float:
    """Distance [m] from segment ``[a, b]`` (base frame) to the box: exact by ternary search on
    the convex distance along the segment (0 when they meet)."""
    h = box.size / 2
    a_l, b_l = box.rotation.T @ (a - box.center), box.rotation.T @ (b - box.center)

    def f(t):
        return float(np.linalg.norm(np.maximum(np.abs(a_l + t * (b_l - a_l)) - h, 0.0)))

    lo, hi = 0.0, 1.0
    for _ in range(steps):
        m1, m2 = lo + (hi - lo) / 3, hi - (hi - lo) / 3
        if f(m1) <= f(m2):
            hi = m2
        else:
            lo = m1
    return min(f(0.0), f(1.0), f(0.5 * (lo + hi)))


def body_clearance(robot: Robot, q, box: BaseBox | None = None, segments=None) -> float:
    """Smallest distance [m] of the :func:`body_segments` to the body box at joints ``q``
    (0 when one touches or enters it; inf when no segment applies)."""
    box = base_box(robot) if box is None else box
    idx = body_segments(robot) if segments is None else segments
    S = segments_in_base(robot, q)
    return min((_box_distance(box, *S[j]) for j in idx), default=float("inf"))
