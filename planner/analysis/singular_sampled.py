"""Singular sets by sampling: projections of low-``sigma_min`` samples, and the radius sweep.

* :func:`sampled_singular_set` — seeded random samples in the joint box, the
  ``n_refine`` with the smallest ``sigma_min`` projected onto the zero set of the
  maximal minors (bounded Levenberg-Marquardt,
  :func:`ffplan.planner.analysis.zero_set.project_to_zero_set`) and kept when
  ``sigma_min < SINGULAR_TOL`` there; components are clusters of radii.
* :func:`swept_singular_set` — spatial robots, whose singular set of the full-row
  J* spans a range of radii: for radii every ``dr`` over the reachable range, a
  singular configuration at that radius is looked for (minors and ``R(q) - R_j``
  together), first by the damped projection, then for the radii missed by the
  active-set minimum-norm Newton (:func:`~ffplan.planner.analysis.zero_set.newton_to_zero_set`),
  which does not stall where the damped steps do.  A sampled estimate: a radius
  with no singular configuration found may still have one.
"""
from __future__ import annotations

import numpy as np

from ffplan.planner.analysis.jacobians import jacobian, joint_box, maximal_minors
from ffplan.planner.analysis.reach import reachable_radii
from ffplan.planner.analysis.singular_set import SINGULAR_TOL, SingularSet, radius_components
from ffplan.planner.analysis.vm import VirtualManipulator
from ffplan.planner.analysis.zero_set import newton_to_zero_set, project_to_zero_set
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import Robot

__all__ = ["sampled_singular_set", "swept_singular_set"]


def _sigma(robot: Robot, q, rows: str, kind: str) -> float:
    return mo.sigma_min(robot, q, free_floating=kind == "dynamic", rows=rows)


def sampled_singular_set(robot: Robot, rows: str, kind: str, n_samples: int, n_refine: int,
                         seed: int, merge_gap: float, joint_range: str) -> SingularSet:
    """Projections of the lowest-``sigma_min`` samples (module docstring); components are radii
    clusters ``merge_gap`` [m] apart."""
    rng = np.random.default_rng(seed)
    lo, hi = joint_box(robot, joint_range)
    Q = rng.uniform(lo, hi, size=(n_samples, robot.n))
    s = np.array([_sigma(robot, qq, rows, kind) for qq in Q])
    order = np.argsort(s)[:n_refine]
    scale = max(float(np.median(s)), 1e-12)

    def res(x):
        return maximal_minors(jacobian(robot, x, rows, kind)) / scale

    found = []
    for k in order:
        x = project_to_zero_set(res, Q[k], lo, hi)
        sm = _sigma(robot, x, rows, kind)
        if sm < SINGULAR_TOL:
            found.append((x, sm))
    q = np.array([f[0] for f in found]).reshape(-1, robot.n)
    vm = VirtualManipulator.from_robot(robot)
    radius = vm.radius(q) if len(q) else np.zeros(0)
    return SingularSet(robot_name=robot.name, rows=rows, kind=kind, method="sampling+projection",
                       q=q, radius=radius, component=radius_components(radius, merge_gap),
                       segments=np.zeros((0, 2), dtype=int),
                       sigma_max=float(max((f[1] for f in found), default=0.0)),
                       resolution={"samples": int(n_samples), "refined": int(n_refine),
                                   "accepted": int(len(q)), "seed": int(seed),
                                   "joint_range": joint_range,
                                   "merge_gap_m": float(merge_gap)})


class _RadiusSearch:
    """Singular configurations at a prescribed radius, from the samples nearest to it."""

    def __init__(self, robot, rows, kind, joint_range, n_samples, seed, dr):
        self.robot, self.rows, self.kind, self.dr = robot, rows, kind, dr
        rng = np.random.default_rng(seed + 7)
        self.lo, self.hi = joint_box(robot, joint_range)
        self.vm = VirtualManipulator.from_robot(robot)
        self.Q = rng.uniform(self.lo, self.hi, size=(n_samples, robot.n))
        self.R = self.vm.radius(self.Q)
        self.s = np.array([_sigma(robot, qq, rows, kind) for qq in self.Q])
        self.scale = max(float(np.median(self.s)), 1e-12)

    def find(self, Rj: float, n_near: int, n_seeds: int, solver):
        """``(q, R(q))`` singular with ``|R(q) - Rj| < dr / 2`` from the ``n_seeds`` lowest-sigma
        of the ``n_near`` samples nearest in radius, or None."""
        robot, rows, kind, vm = self.robot, self.rows, self.kind, self.vm

        def res(x):
            return np.concatenate([maximal_minors(jacobian(robot, x, rows, kind)) / self.scale,
                                   [float(vm.radius(x)) - Rj]])

        near = np.argsort(np.abs(self.R - Rj))[:n_near]      # nearest radii, then lowest sigma
        for k in near[np.argsort(self.s[near])][:n_seeds]:
            x = solver(res, self.Q[k], self.lo, self.hi)
            if _sigma(robot, x, rows, kind) < SINGULAR_TOL and abs(float(vm.radius(x)) - Rj) < self.dr / 2:
                return x, float(vm.radius(x))
        return None


def swept_singular_set(robot: Robot, rows: str, kind: str, n_samples: int, n_refine: int,
                       seed: int, joint_range: str, dr: float = 0.05,
                       seeds_per_radius: int = 3) -> SingularSet:
    """The radius sweep (module docstring) plus :func:`sampled_singular_set`'s projections;
    consecutive radii found (closer than ``1.5 dr``) form one component."""
    base = sampled_singular_set(robot, rows, kind, n_samples, n_refine, seed, dr, joint_range)
    search = _RadiusSearch(robot, rows, kind, joint_range, n_samples, seed, dr)
    found = [(x, r) for x, r in zip(base.q, base.radius)]
    rlo, rhi = reachable_radii(robot, joint_range, n_samples=min(n_samples, 5000), seed=seed)
    radii = np.arange(rlo + dr / 2, rhi + dr / 2, dr)
    hit = np.zeros(len(radii), dtype=bool)
    for j, Rj in enumerate(radii):
        if any(abs(r - Rj) < dr / 2 for _, r in found):
            hit[j] = True
            continue
        got = search.find(Rj, 4 * seeds_per_radius, seeds_per_radius, project_to_zero_set)
        if got is not None:
            found.append(got)
            hit[j] = True
    second = 0                          # the radii missed: more seeds, the active-set Newton
    for j in np.flatnonzero(~hit):
        got = search.find(radii[j], 20 * seeds_per_radius, 8 * seeds_per_radius, newton_to_zero_set)
        if got is not None:
            found.append(got)
            hit[j] = True
            second += 1
    q = np.array([f[0] for f in found]).reshape(-1, robot.n)
    radius = np.array([f[1] for f in found])
    smax = max((_sigma(robot, x, rows, kind) for x in q), default=0.0)
    return SingularSet(robot_name=robot.name, rows=rows, kind=kind, method="radius-sweep",
                       q=q, radius=radius, component=radius_components(radius, 1.5 * dr),
                       segments=np.zeros((0, 2), dtype=int), sigma_max=float(smax),
                       resolution={"samples": int(n_samples), "seeds": int(n_refine), "dr_m": dr,
                                   "radii_tested": int(len(radii)), "radii_found": int(hit.sum()),
                                   "radii_found_second_pass": int(second),
                                   "seed": int(seed), "joint_range": joint_range})
