"""Clearance geometry of the arm: its segments in W and their distance to obstacles.

The arm is modelled as the segments between consecutive joint origins and the
end effector (pinocchio frame placements).  Obstacles are any objects with
``type`` (``"sphere"`` or another shape), ``center`` and ``radius`` (spheres) and
a signed ``distance(point)`` [m] (the problem's obstacles,
:class:`ffplan.planner.problem.spec.Obstacle`).
"""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from ffplan.planner.model.robot import Robot

__all__ = ["mount_point", "arm_segments", "segment_distance", "segments_distance", "min_clearance"]


def mount_point(robot: Robot, base) -> np.ndarray:
    """Origin of the first arm joint (the arm mount) in W [m]. Shape (2|3,)."""
    pin.forwardKinematics(robot.model, robot.data, robot.qfull(base, np.zeros(robot.n)))
    return robot.data.oMi[2].translation[: robot.ee_dim].copy()


def arm_segments(robot: Robot, base, q, full: bool = False) -> np.ndarray:
    """The arm as segments between consecutive joint origins and the end effector, in W [m].
    Shape (n, 2, 2|3); ``full``: all three coordinates also for a planar robot, shape (n, 2, 3)."""
    pin.framesForwardKinematics(robot.model, robot.data, robot.qfull(base, q))
    d = 3 if full else robot.ee_dim
    P = [robot.data.oMi[j].translation[:d].copy() for j in range(2, robot.model.njoints)]
    P.append(robot.data.oMf[robot.ee_id].translation[:d].copy())
    return np.array([[a, b] for a, b in zip(P[:-1], P[1:])])


def segment_distance(obstacle, a, b, step: float = 0.005) -> float:
    """Signed distance from the segment [a, b] to an obstacle [m] (< 0: they intersect).

    Spheres: exact (closest point of the segment to the centre); capsules: exact
    (:func:`segments_distance` to the axis, less the radius).  Other shapes: the minimum
    over points of the segment ``step`` apart [m] of the obstacle's signed distance, exact to ``step``.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    ab = b - a
    L2 = float(ab @ ab)
    if obstacle.type == "sphere":
        s = 0.0 if L2 == 0 else min(1.0, max(0.0, float((obstacle.center - a) @ ab) / L2))
        return float(np.linalg.norm(a + s * ab - obstacle.center) - obstacle.radius)
    if obstacle.type == "capsule":
        return segments_distance(a, b, *obstacle.axis_ends()) - float(obstacle.radius)
    k = max(2, int(math.ceil(math.sqrt(L2) / step)) + 1)
    return float(min(obstacle.distance(a + s * ab) for s in np.linspace(0, 1, k)))


def _point_segment(p, a, b) -> float:
    ab = b - a
    L2 = float(ab @ ab)
    s = 0.0 if L2 == 0 else min(1.0, max(0.0, float((p - a) @ ab) / L2))
    return float(np.linalg.norm(a + s * ab - p))


def segments_distance(a, b, p, r) -> float:
    """Distance [m] between the segments ``[a, b]`` and ``[p, r]`` (shapes (2|3,)): the smaller of
    the four end-to-segment distances and, when the lines' closest pair is interior to both, its
    distance (exact: the minimum of a convex function over the parameter square)."""
    a, b, p, r = (np.asarray(x, dtype=float) for x in (a, b, p, r))
    best = min(_point_segment(a, p, r), _point_segment(b, p, r), _point_segment(p, a, b), _point_segment(r, a, b))
    d1, d2, w = b - a, r - p, a - p
    A, B, C, D, E = d1 @ d1, d1 @ d2, d2 @ d2, d1 @ w, d2 @ w
    den = A * C - B * B
    if den > 1e-15 * max(A * C, 1e-300):
        s, t = (B * E - C * D) / den, (A * E - B * D) / den
        if 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0:
            best = min(best, float(np.linalg.norm(a + s * d1 - p - t * d2)))
    return float(best)


def min_clearance(obstacles, robot: Robot, base, q) -> float:
    """Smallest signed distance of the arm's segments to ``obstacles`` [m] (inf without obstacles)."""
    if not obstacles:
        return float("inf")
    S = arm_segments(robot, base, q)
    return float(min(segment_distance(o, a, b) for o in obstacles for a, b in S))
