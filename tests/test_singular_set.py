"""The singular-set record (ffplan.planner.analysis.singular_set): box guard and components."""
from __future__ import annotations

import numpy as np

from ffplan.planner.analysis.singular_set import SingularSet, inside_box, radius_components
from ffplan.planner.model.robot import get_robot


def _set(q, radius, component, segments):
    return SingularSet(robot_name="planar3", rows="position", kind="dynamic", method="test",
                       q=np.array(q, dtype=float), radius=np.array(radius, dtype=float),
                       component=np.array(component), segments=np.array(segments).reshape(-1, 2),
                       sigma_max=0.0)


def test_radius_intervals_components_and_inside_box():
    r = get_robot("planar3")
    lo, hi = r.lower, r.upper
    inside = (lo + hi) / 2
    outside = hi + 0.5
    S = _set([inside, outside, inside + 0.01, inside - 0.01], [0.5, 0.9, 0.52, 1.2],
             [0, 0, 0, 1], [(0, 1), (0, 2)])
    assert S.radius_intervals() == [(0.5, 0.9), (1.2, 1.2)]
    kept = inside_box(S, r, "limits")
    assert len(kept.q) == 3 and kept.segments.tolist() == [[0, 1]]
    assert kept.radius_intervals() == [(0.5, 0.52), (1.2, 1.2)]
    assert kept.resolution["dropped_outside_box"] == 1
    assert inside_box(kept, r, "limits") is kept
    assert len(inside_box(S, r, "full").q) == 4            # revolute joints over [-pi, pi]: all in
    assert radius_components(np.array([0.1, 0.5, 0.12, 0.55]), 0.1).tolist() == [0, 1, 0, 1]
    assert radius_components(np.zeros(0), 0.1).shape == (0,)
