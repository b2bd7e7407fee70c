"""Test helper: coal's exact segment-box distance, the reference of the body-clearance tests."""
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
