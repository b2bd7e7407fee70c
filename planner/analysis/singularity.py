"""Dynamic singularities (paper Sec. VI-F): the singular set of a robot's J* or J_q.

A configuration ``q`` is *dynamically singular* when the generalized Jacobian
``J*(q)`` (eq. 20-21, :func:`ffplan.planner.model.momentum.generalized_jacobian`) loses
rank: ``sigma_min(J*) = 0`` (eq. 23).  Because ``J*`` contains the momentum map,
these configurations depend on the masses and inertias and differ from the
fixed-base singular set (``J_q`` rank loss; planar2: ``q2 = 0, pi``).

Rank loss is found as the common zeros of the *maximal minors* of the Jacobian
(:func:`ffplan.planner.analysis.jacobians.maximal_minors`); :func:`singular_set`
picks the search the robot's shape calls for:

* two joints and a square Jacobian (planar2): the determinant on a grid, roots on
  sign-changing edges, marching squares (:mod:`ffplan.planner.analysis.singular_grid`);
* a 2-row Jacobian otherwise (planar, 1-D singular curves): continuation
  (:mod:`ffplan.planner.analysis.singular_traced`);
* spatial robots: sampling, projection and a radius sweep
  (:mod:`ffplan.planner.analysis.singular_sampled`).

Every search keeps its singular points inside the joint box
(:func:`ffplan.planner.analysis.jacobians.joint_box`), so the PDW of
``joint_range="limits"`` holds only shells of configurations inside the URDF limits.
"""
from __future__ import annotations

from ffplan.planner.analysis.jacobians import check_rows_kind, jacobian_rows_count
from ffplan.planner.analysis.singular_grid import grid_singular_set
from ffplan.planner.analysis.singular_sampled import swept_singular_set
from ffplan.planner.analysis.singular_set import SingularSet, inside_box
from ffplan.planner.analysis.singular_traced import traced_singular_set
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import Robot

__all__ = ["use_grid", "singular_set"]


def use_grid(robot: Robot, rows: str) -> bool:
    """Whether the grid method applies: two joints and a square (2-row) Jacobian."""
    return robot.n == 2 and jacobian_rows_count(robot, rows) == 2


def singular_set(robot: Robot, kind: str = "dynamic", rows: str | None = None, *,
                 joint_range: str = "full", n_grid: int = 121, n_samples: int = 4000,
                 n_refine: int = 200, seed: int = 0, merge_gap: float = 0.05) -> SingularSet:
    """Find the singular set of ``J*`` (kind "dynamic") or ``J_q`` ("fixed-base").

    Args:
        rows: Jacobian rows ("position" | "full"), default
            :func:`ffplan.planner.model.momentum.singularity_rows`.
        joint_range: "full" | "limits", see :func:`ffplan.planner.analysis.jacobians.joint_box`.
        n_grid: grid size per joint for two-joint robots with a square Jacobian.
        n_samples, n_refine, seed: sampling method (other robots): random
            configurations, how many of the lowest-``sigma_min`` ones to project.
        merge_gap: spatial robots: radius step of the sweep [m]
            (:func:`ffplan.planner.analysis.singular_sampled.swept_singular_set`).
    """
    rows = rows or mo.singularity_rows(robot)
    check_rows_kind(rows, kind)
    if use_grid(robot, rows):
        S = grid_singular_set(robot, rows, kind, n_grid, joint_range)
    elif jacobian_rows_count(robot, rows) == 2:
        S = traced_singular_set(robot, rows, kind, n_samples, n_refine, seed, joint_range)
    else:
        S = swept_singular_set(robot, rows, kind, n_samples, n_refine, seed, joint_range,
                               dr=merge_gap)
    return inside_box(S, robot, joint_range)
