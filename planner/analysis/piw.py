"""The PIW analysis of a robot and the PIW that planning uses (paper Sec. VI-F).

* :func:`compute_piw` — reachable radii (:func:`ffplan.planner.analysis.reach.reachable_radii`),
  the dynamic singular set (:func:`ffplan.planner.analysis.singularity.singular_set`), PDW and PIW.
* :func:`analyze_workspace` — the same through a :class:`~ffplan.planner.analysis.piw_cache.PIWCache`
  (memo and disk; the process default unless one is passed).
* :func:`planning_piw` — the one PIW the planner, the seeds and the case generator use.
* :func:`piw_band` — the PIW interval holding a problem's start and goal (the seeds' band and
  the OCP's PIW constraint).

The PIW guarantee: along a path whose end-effector radius about the CM stays in one PIW
interval, no configuration the motion visits inside the searched joint box is dynamically
singular.
"""
from __future__ import annotations

import logging
import math

import numpy as np

from ffplan.planner.analysis.intervals import subtract_intervals
from ffplan.planner.analysis.jacobians import check_rows_kind, jacobian_grid, joint_box
from ffplan.planner.analysis.piw_cache import PIWCache, default_cache
from ffplan.planner.analysis.piw_result import PIWResult
from ffplan.planner.analysis.reach import reachable_radii
from ffplan.planner.analysis.singular_grid import grid_singular_set
from ffplan.planner.analysis.singular_set import inside_box
from ffplan.planner.analysis.singularity import singular_set, use_grid
from ffplan.planner.analysis.vm import VirtualManipulator
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import Robot

log = logging.getLogger(__name__)

__all__ = ["PLANNING_MARGIN_M", "compute_piw", "analyze_workspace", "workspace_args", "planning_args",
           "planning_piw", "piw_band"]

PLANNING_MARGIN_M = 0.05  # PDW widening of the planning PIW [m] (see planning_piw)


def analyze_workspace(robot: Robot, margin: float = 0.05, *, rows: str | None = None,
                      joint_range: str = "full", n_grid: int = 121, n_samples: int = 4000,
                      n_refine: int = 200, seed: int = 0, disk_cache: bool = True,
                      cache: PIWCache | None = None) -> PIWResult:
    """Reachable radii, PDW and PIW of ``robot``.

    Kept by ``cache`` (default :func:`ffplan.planner.analysis.piw_cache.default_cache`): in the
    process and on disk, keyed by the robot model and every argument below (see
    :mod:`ffplan.planner.analysis.piw_cache`).

    Args:
        margin: PDW widening before subtraction [m] (>= 0).
        rows: Jacobian rows ("position" | "full"); default
            :func:`ffplan.planner.model.momentum.singularity_rows`.
        joint_range: "full" (revolute joints over [-pi, pi], the default: the
            PIW guarantee then holds for motions that leave the URDF limits too)
            or "limits" (URDF limits only), see
            :func:`~ffplan.planner.analysis.jacobians.joint_box`.  For planning use
            :func:`planning_piw`.
        n_grid: joint grid per axis (two-joint robots); n_samples, n_refine,
            seed: sampling (others), see :func:`~ffplan.planner.analysis.singularity.singular_set`.
        disk_cache: read / write the on-disk cache (the in-process memo is always used).
        cache: the :class:`~ffplan.planner.analysis.piw_cache.PIWCache` to use.
    """
    if not (isinstance(margin, (int, float)) and margin >= 0 and math.isfinite(margin)):
        raise InvalidRequestError("margin must be a finite number >= 0", field="margin",
                                  value=margin, allowed=">= 0 [m]")
    args = workspace_args(robot, margin, rows=rows, joint_range=joint_range, n_grid=n_grid,
                          n_samples=n_samples, n_refine=n_refine, seed=seed)
    rows = args["rows"]
    cache = cache if cache is not None else default_cache()
    return cache.get(robot, args, lambda: compute_piw(robot, float(margin), rows, joint_range, n_grid,
                                                      n_samples, n_refine, seed),
                     disk=disk_cache)


def workspace_args(robot: Robot, margin: float = 0.05, *, rows: str | None = None,
                   joint_range: str = "full", n_grid: int = 121, n_samples: int = 4000,
                   n_refine: int = 200, seed: int = 0) -> dict:
    """The arguments of :func:`analyze_workspace` as its cache keys them (validated; ``rows``
    defaulted)."""
    rows = rows or mo.singularity_rows(robot)
    check_rows_kind(rows, "dynamic")
    joint_box(robot, joint_range)                       # validates joint_range
    return {"margin": float(margin), "rows": rows, "joint_range": joint_range, "n_grid": int(n_grid),
            "n_samples": int(n_samples), "n_refine": int(n_refine), "seed": int(seed)}


def planning_args(robot: Robot, problem_limits: bool = True) -> dict:
    """The cache arguments of :func:`planning_piw`."""
    return workspace_args(robot, PLANNING_MARGIN_M, joint_range="limits" if problem_limits else "full")


def compute_piw(robot: Robot, margin: float, rows: str, joint_range: str, n_grid: int,
                n_samples: int, n_refine: int, seed: int) -> PIWResult:
    """Reachable radii, PDW and PIW of ``robot``, computed (no cache; see :func:`analyze_workspace`
    for the arguments)."""
    if use_grid(robot, rows):
        grid = jacobian_grid(robot, n_grid, rows, "dynamic", joint_range)
        sing = inside_box(grid_singular_set(robot, rows, "dynamic", n_grid, joint_range, grid),
                          robot, joint_range)
        fixed = inside_box(grid_singular_set(robot, rows, "fixed-base", n_grid, joint_range),
                           robot, joint_range)
        Qs = np.stack(np.meshgrid(grid.q1, grid.q2, indexing="ij"), -1).reshape(-1, 2)
        sig = grid.sigma.reshape(-1)
    else:
        sing = singular_set(robot, "dynamic", rows, joint_range=joint_range, n_samples=n_samples,
                            n_refine=n_refine, seed=seed, merge_gap=max(margin, 0.02))
        fixed = None
        rng = np.random.default_rng(seed + 1)
        blo, bhi = joint_box(robot, joint_range)
        Qs = rng.uniform(blo, bhi, size=(min(n_samples, 2000), robot.n))
        sig = np.array([mo.sigma_min(robot, qq, rows=rows) for qq in Qs])
    reach = reachable_radii(robot, joint_range, seed=seed)
    pdw = sing.radius_intervals()
    piw = subtract_intervals(reach, pdw, margin)
    vm = VirtualManipulator.from_robot(robot)
    Rs = vm.radius(Qs)
    inside = np.zeros(len(Rs), dtype=bool)
    for a, b in piw:
        inside |= (Rs >= a) & (Rs <= b)
    smin = float(sig[inside].min()) if inside.any() else float("nan")
    res = PIWResult(robot_name=robot.name, rows=rows, margin=float(margin), reachable=reach,
                    pdw_intervals=pdw, piw_intervals=piw, com0=vm.vg.copy(), planar=robot.planar,
                    joint_range=joint_range,
                    singular=sing, fixed_singular=fixed, sigma_min_piw=smin)
    log.info("PIW of %s (%s joint range): reachable %s, PDW %s, PIW %s", robot.name, joint_range,
             reach, pdw, piw)
    return res


def planning_piw(robot: Robot, problem_limits: bool = True, cache: PIWCache | None = None) -> PIWResult:
    """The PIW that planning uses (seeds, the OCP's PIW band, ``ffplan batch --in-piw`` cases).

    * Joint range: ``"limits"`` when the problem enforces the URDF joint limits
      (``problem_limits``, i.e. ``limits.joint``, the default): every state of a
      plan, a seed and a sampled goal configuration is then inside the limits, so
      the singular configurations that matter are the ones inside them.  Searching
      the full [-pi, pi] range instead would add shells of singular configurations
      no plan can reach, and shrink the PIW.  Without joint limits: ``"full"``.
    * Margin :data:`PLANNING_MARGIN_M` = 0.05 m: the PDW shells are widened by it
      before they are subtracted.  It covers the resolution of the singular set
      (continuation step 0.02 rad, radius-sweep step 0.05 m for spatial robots)
      and lets the band constraint, enforced at the knots, hold between them; the
      distance to a singularity is further enforced by the ``sigma_min`` margin.
    * Analysis resolution: :func:`analyze_workspace`'s defaults, through ``cache``
      (default: the process' :func:`~ffplan.planner.analysis.piw_cache.default_cache`;
      every process after the first pays a file read).
    """
    return analyze_workspace(robot, PLANNING_MARGIN_M,
                             joint_range="limits" if problem_limits else "full", cache=cache)


def piw_band(problem, cache: PIWCache | None = None):
    """``(band, reason)``: the planning PIW radius interval [m] containing both the start and the
    goal radius about the CM, or ``None`` and why not (free-flying, start outside the PIW, goal in
    another component / the PDW).

    ``problem``: a :class:`ffplan.planner.problem.spec.Problem` (its robot, mode, joint-limit
    switch, start and goal are read).  With joint limits the singular set is searched inside the
    URDF limits (every state of a plan and a seed is inside them), otherwise over [-pi, pi].

    Kept on the problem per cache (:meth:`~ffplan.planner.problem.spec.Problem.memo`: a request
    asks for its band in the set-up, the seed order and the seeds).
    """
    c = cache if cache is not None else default_cache()
    return problem.memo("piw_band", c, lambda: _piw_band(problem, cache))


def _piw_band(problem, cache: PIWCache | None):
    if not problem.free_floating:
        return None, "free-flying: the base is held, no dynamic singularities (PIW not used)"
    robot = problem.robot_model()
    res = planning_piw(robot, problem.limits.joint, cache=cache)
    c0 = problem.start_com()
    R0 = mo.ee_cm_distance(robot, problem.start.q)
    Rg = res.radius_of(problem.goal.ee_position, c0)
    k0, kg = res.piw_component(R0), res.piw_component(Rg)
    if k0 < 0:
        return None, f"the start radius R(q0) = {R0:.3f} m is not in the PIW {res.piw_intervals}"
    if kg != k0:
        return None, (f"the goal radius {Rg:.3f} m is not in the start's PIW interval "
                      f"{tuple(round(x, 3) for x in res.piw_intervals[k0])} m")
    return tuple(float(x) for x in res.piw_intervals[k0]), f"PIW band {res.piw_intervals[k0]}"
