"""The PIW analysis result: reachable, Path Dependent and Path Independent Workspaces (Sec. VI-F).

``R(q) = |p_E - c|`` does not depend on the base attitude, so every singular
configuration marks a shell ``R = R(q_s)`` about the CM.  PDW = union of the
radius intervals of the singular set's components; PIW = reachable radii minus the
PDW widened by a margin.  :meth:`PIWResult.in_piw` is a pure interval test for
end-effector points (for a robot whose CM is known).
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np

from ffplan.planner.analysis.singular_set import SingularSet

__all__ = ["PIWResult"]


@dataclass
class PIWResult:
    """Reachable, Path Dependent and Path Independent Workspaces as radius intervals about the CM.

    Attributes:
        robot_name, rows, margin: robot, Jacobian rows, PDW widening [m].
        joint_range: joint box searched ("full" | "limits", :func:`ffplan.planner.analysis.jacobians.joint_box`).
        reachable: ``(R_min, R_max)`` over that box [m].
        pdw_intervals: radius intervals of the singular configurations [m] (not widened).
        piw_intervals: reachable minus the PDW widened by ``margin`` [m].
        com0: default CM for :meth:`in_piw`: the system CM in W for the base at
            the origin of W (W = base frame at t = 0) and ``q = 0`` clipped to the
            limits [m]. Shape (3,).  Pass ``com=robot.com(base0, q0)`` for another start.
        planar: planar robots measure distances in the xy plane.
        singular: the dynamic singular set used; fixed_singular: the fixed-base one.
        sigma_min_piw: smallest ``sigma_min(J*)`` seen on the analysis samples whose R is in the PIW.
    """

    robot_name: str
    rows: str
    margin: float
    reachable: tuple
    pdw_intervals: list
    piw_intervals: list
    com0: np.ndarray
    planar: bool
    joint_range: str
    singular: SingularSet = field(repr=False)
    fixed_singular: SingularSet | None = field(repr=False, default=None)
    sigma_min_piw: float = float("nan")

    def __post_init__(self):
        self._lo = [float(a) for a, _ in self.piw_intervals]
        self._hi = [float(b) for _, b in self.piw_intervals]
        c = np.asarray(self.com0, dtype=float)
        self._c = (float(c[0]), float(c[1]), float(c[2]))

    def radius_in_piw(self, R: float) -> bool:
        """True when the radius ``R`` [m] lies in a PIW interval (closed). Pure interval check."""
        k = bisect.bisect_right(self._lo, R) - 1
        return k >= 0 and R <= self._hi[k]

    def piw_component(self, R: float) -> int:
        """Index of the PIW interval containing ``R`` [m], or -1."""
        k = bisect.bisect_right(self._lo, R) - 1
        return k if k >= 0 and R <= self._hi[k] else -1

    def radius_of(self, point, com=None) -> float:
        """Distance of ``point`` (in W) from the CM [m]; xy only for planar robots."""
        cx, cy, cz = self._c if com is None else (float(com[0]), float(com[1]),
                                                   float(com[2]) if len(com) > 2 else 0.0)
        dx = float(point[0]) - cx
        dy = float(point[1]) - cy
        if self.planar:
            return math.sqrt(dx * dx + dy * dy)
        dz = float(point[2]) - cz
        return math.sqrt(dx * dx + dy * dy + dz * dz)

    def in_piw(self, point, com=None) -> bool:
        """Is the W point ``point`` in the PIW of a robot whose CM is ``com``?

        Args:
            point: position in W [m]: (2,) or (3,) for planar (z ignored), (3,) spatial.
            com: system CM in W [m] (fixed under free floating); default ``self.com0``
                (base at the origin of W, q = 0 clipped). Use ``robot.com(base0, q0)``.
        """
        return self.radius_in_piw(self.radius_of(point, com))

    def in_piw_many(self, points, com=None) -> np.ndarray:
        """Vectorised :meth:`in_piw` for points of shape (K, 2|3). Returns (K,) bool."""
        P = np.atleast_2d(np.asarray(points, dtype=float))
        c = np.asarray(self._c if com is None else com, dtype=float)
        d = P[:, :2] - c[:2] if self.planar else P[:, :3] - c[:3]
        R = np.linalg.norm(d, axis=1)
        ok = np.zeros(len(R), dtype=bool)
        for lo, hi in self.piw_intervals:
            ok |= (R >= lo) & (R <= hi)
        return ok

    def to_dict(self) -> dict:
        """JSON-able summary: intervals [m], widths, the singular sets' sizes."""
        def width(iv):
            return float(sum(b - a for a, b in iv))
        d = {"robot": self.robot_name, "rows": self.rows, "margin_m": self.margin,
             "joint_range": self.joint_range,
             "reachable_m": [float(x) for x in self.reachable],
             "pdw_intervals_m": [[float(a), float(b)] for a, b in self.pdw_intervals],
             "piw_intervals_m": [[float(a), float(b)] for a, b in self.piw_intervals],
             "piw_width_m": width(self.piw_intervals), "pdw_width_m": width(self.pdw_intervals),
             "com0_m": [float(x) for x in self.com0],
             "sigma_min_piw": float(self.sigma_min_piw),
             "singular": {"method": self.singular.method, "points": int(len(self.singular.q)),
                          "components": int(len(np.unique(self.singular.component))),
                          "max_sigma_at_points": self.singular.sigma_max,
                          "resolution": self.singular.resolution}}
        if self.fixed_singular is not None:
            d["fixed_base_singular"] = {
                "points": int(len(self.fixed_singular.q)),
                "radius_intervals_m": [[float(a), float(b)]
                                       for a, b in self.fixed_singular.radius_intervals()]}
        return d
