"""The singular set of a robot's Jacobian as found in joint space, and its invariants.

A :class:`SingularSet` holds singular configurations ``q`` (``sigma_min < SINGULAR_TOL``
of J* or J_q), their reach ``R(q) = |p_E - c|`` (the VM radius, independent of the base
attitude: every singular configuration marks a shell about the CM) and a component label.
The union of the components' radius intervals is the PDW (paper Sec. VI-F).

The searches that fill it live in :mod:`ffplan.planner.analysis.singular_grid` (two joints),
:mod:`~ffplan.planner.analysis.singular_traced` (planar, continuation) and
:mod:`~ffplan.planner.analysis.singular_sampled` (spatial, sampling and radius sweep);
:func:`ffplan.planner.analysis.singularity.singular_set` picks one.  Every search keeps its
points inside the joint box; :func:`inside_box` is the last guard.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from ffplan.planner.analysis.intervals import merge_intervals
from ffplan.planner.analysis.jacobians import joint_box
from ffplan.planner.model.robot import Robot

log = logging.getLogger(__name__)

__all__ = ["SINGULAR_TOL", "BOX_TOL", "SingularSet", "inside_box", "radius_components"]

SINGULAR_TOL = 1e-6      # sigma_min(J*) below which a refined point counts as singular [m/rad]
BOX_TOL = 1e-12          # a singular point may exceed the joint box by this much [rad]


@dataclass
class SingularSet:
    """Singular configurations found in joint space.

    Attributes:
        robot_name, rows, kind: what was searched ("dynamic" = J*, "fixed-base" = J_q).
        method: "grid+root" (two joints), "continuation" (planar) or "radius-sweep" (spatial).
        q: singular configurations [rad]. Shape (K, n).
        radius: ``R(q)`` of each [m]. Shape (K,).
        component: connected-component label of each point (grid method; the
            sampling method labels by radius cluster). Shape (K,).
        segments: for the grid method, curve pieces in the joint plane as index
            pairs into ``q``. Shape (S, 2); empty otherwise.
        sigma_max: largest ``sigma_min`` at the returned points (a quality figure).
        resolution: grid size or sample counts used.
    """

    robot_name: str
    rows: str
    kind: str
    method: str
    q: np.ndarray
    radius: np.ndarray
    component: np.ndarray
    segments: np.ndarray
    sigma_max: float
    resolution: dict = field(default_factory=dict)

    def radius_intervals(self, merge_gap: float = 0.0) -> list[tuple[float, float]]:
        """Union of ``[R_min, R_max]`` over components, merged when closer than ``merge_gap`` [m]."""
        iv = []
        for c in np.unique(self.component):
            r = self.radius[self.component == c]
            iv.append((float(r.min()), float(r.max())))
        return merge_intervals(iv, merge_gap)

    def curves(self) -> list[np.ndarray]:
        """Joint-plane polylines (grid method): list of segment arrays, shape (S_c, 2, n) each."""
        out = []
        if len(self.segments) == 0:
            return out
        comp_of_seg = self.component[self.segments[:, 0]]
        for c in np.unique(comp_of_seg):
            s = self.segments[comp_of_seg == c]
            out.append(self.q[s])
        return out


def inside_box(S: SingularSet, robot: Robot, joint_range: str) -> SingularSet:
    """``S`` without the points outside :func:`joint_box` (by more than :data:`BOX_TOL`).

    The searches keep their iterates in the box; this is the last guard, so that a
    point outside it can never widen the PDW of that box.  Segments touching a dropped
    point are dropped; components are relabelled 0..C-1.
    """
    lo, hi = joint_box(robot, joint_range)
    lo = np.where(np.isclose(hi - lo, 2 * np.pi), -np.inf, lo)     # periodic: wrapped anyway
    hi = np.where(np.isinf(lo), np.inf, hi)
    keep = np.all((S.q >= lo - BOX_TOL) & (S.q <= hi + BOX_TOL), axis=1) if len(S.q) else \
        np.zeros(0, dtype=bool)
    if keep.all():
        return S
    log.debug("singular set of %s (%s): %d of %d points outside the %s joint box dropped",
              S.robot_name, S.kind, int((~keep).sum()), len(keep), joint_range)
    new_index = np.cumsum(keep) - 1
    segs = S.segments
    if len(segs):
        segs = new_index[segs[keep[segs].all(axis=1)]]
    comp = S.component[keep]
    comp = np.unique(comp, return_inverse=True)[1].reshape(-1).astype(int) if len(comp) else comp
    res = dict(S.resolution, dropped_outside_box=int((~keep).sum()))
    return SingularSet(robot_name=S.robot_name, rows=S.rows, kind=S.kind, method=S.method,
                       q=S.q[keep], radius=S.radius[keep], component=comp,
                       segments=np.asarray(segs, dtype=int).reshape(-1, 2), sigma_max=S.sigma_max,
                       resolution=res)


def radius_components(radius: np.ndarray, gap: float) -> np.ndarray:
    """Component labels of points clustered by radius: sorted radii more than ``gap`` [m]
    apart start a new component. Shape (K,) int, labels 0..C-1 in increasing radius."""
    comp = np.zeros(len(radius), dtype=int)
    if len(radius):
        o = np.argsort(radius)
        c = 0
        for a, b in zip(o[:-1], o[1:]):
            comp[a] = c
            if radius[b] - radius[a] > gap:
                c += 1
        comp[o[-1]] = c
    return comp
