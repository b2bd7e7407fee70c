"""Test helpers: coal's exact segment-box distance, the reference of the body-clearance tests, and
a plan's joints at the dense check's sample times (the benches' measure of its body clearance)."""
from __future__ import annotations

import coal
import numpy as np


def coal_box_distance(box, a, b) -> float:
    """coal: the segment [a, b] as a zero-radius capsule against the box (both in the base frame)."""
    L = float(np.linalg.norm(b - a))
    z = (b - a) / L
    x = np.cross(z, [0.3, 0.5, 0.8])
    x /= np.linalg.norm(x)
    seg = coal.Transform3s(np.column_stack([x, np.cross(z, x), z]), 0.5 * (a + b))
    shape, tf = coal.Box(*box.size), coal.Transform3s(box.rotation, box.center)
    return max(0.0, float(coal.distance(coal.Capsule(0.0, L), seg, shape, tf, coal.DistanceRequest(),
                                        coal.DistanceResult())))


def dense_joints(p, per_interval: int = 10):
    """``(t, Q)``: a plan's joints interpolated linearly at ``per_interval`` samples a knot
    interval, as the dense check takes them. Shapes (K,), (K, n)."""
    t = np.linspace(p.t[0], p.t[-1], per_interval * (len(p.t) - 1) + 1)
    return t, np.array([np.interp(t, p.t, p.q[:, j]) for j in range(p.q.shape[1])]).T
