"""The arm-body clearance rows added to an OCP built without them, when a solution needs them.

Every plan keeps its arm ``limits.body_clearance_m`` from the spacecraft's body
(:mod:`ffplan.planner.model.body`; default
:data:`~ffplan.planner.problem.validation.DEFAULT_BODY_CLEARANCE_M`, ``false`` turns it off,
docs/problems.md).  A problem that keeps a margin, its own or the default, is solved with the
clearance rows (:class:`~ffplan.planner.ocp.path_terms.BodyClearance`) from the start
(:func:`ffplan.planner.ocp.structure.first_ocp`).  For an OCP built without them
(``build_ocp(problem)`` leaves the default margin's out, ``body=False`` any), as
:func:`~ffplan.planner.planning.torque_limits.add_torque_limits` does for the URDF's torque
limits, :func:`add_body_clearance` measures the converged solution's clearance along the
OCP's own joint path (:func:`path_clearances`, at the dense check's sample times) and
re-solves with the rows from the solution when it is below the margin: the rows' separating
planes are chosen around the solution, and where a link passes through the body, its plane is
the face it lies farthest beyond (:mod:`ffplan.planner.ocp.body_planes`); when that fails
(not by the budget), once more from the attempt's own start if it keeps the margin
(:func:`clear_start`, ``extra["body_resolve"]["from_attempt_start"]``).  A solution that
passes through the body is re-solved from that clear start first, then from itself
(:func:`resolve_starts`; ``extra["body_resolve"]["starts"]`` names the starts tried).  That re-solve keeps
the constraints the solution had (singularity margin, torque limits) and adds those its solution
then needs (:func:`keep_limits`); when it fails, its error names the margin (:func:`body_error`).  The dense check verifies the
clearance either way.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ffplan.planner.analysis.piw_cache import PIWCache
from ffplan.planner.errors import FFPlanError
from ffplan.planner.model.body import body_clearances
from ffplan.planner.ocp.structure import OCP
from ffplan.planner.planning.attempt import (
    BODY_SLACK_M,
    Outcome,
    add_sigma_margin,
    keeps_body_margin,
    path_joints,
    resolve_with,
)
from ffplan.planner.planning.builds import BuildCache
from ffplan.planner.planning.request import Request
from ffplan.planner.planning.torque_limits import add_torque_limits
from ffplan.planner.results.dense_check import SAMPLES_PER_INTERVAL

__all__ = ["THROUGH_M", "path_clearances", "add_body_clearance", "resolve_starts", "clear_start", "body_error",
           "keep_limits"]

THROUGH_M = 0.0           # a solution this close to the body [m] (0: touching or inside) passes through it



def path_clearances(ocp: OCP, sol: dict, per_interval: int = SAMPLES_PER_INTERVAL) -> np.ndarray:
    """Arm-body clearance [m] (:func:`ffplan.planner.model.body.body_clearances`) along the
    solution's joint path (:func:`~ffplan.planner.planning.attempt.path_joints`). Shape
    (N per_interval + 1,)."""
    return body_clearances(ocp.robot, path_joints(ocp, sol, per_interval))


def add_body_clearance(req: Request, out: Outcome, builds: BuildCache, extra: dict,
                       piw: PIWCache | None = None) -> Outcome:
    """Re-solve with the arm-body rows when the converged solution, solved without them, comes
    closer to the body than the margin (less :data:`BODY_SLACK_M`) (in place;
    ``extra["body_resolve"]`` records it; ``piw``: the PIW cache of the OCP's PIW band)."""
    r, margin = out.result, req.problem.limits.body_clearance_m
    if not (r.converged and margin is not None and not out.ocp.structure.body):
        return out
    c = float(path_clearances(out.ocp, out.transcription.unpack(r.x)).min())
    if c >= margin - BODY_SLACK_M:
        return out
    s, rec = out.ocp.structure, {"min_body_clearance_before_m": c, "from_attempt_start": False, "starts": []}
    extra["body_resolve"] = rec
    for k, (x0, name) in enumerate(resolve_starts(out, c, margin)):
        if k and out.result.status in ("TIMEOUT", "RESOURCE_LIMIT"):      # no time for another start
            break
        built = rec.get("built_now")
        rec["from_attempt_start"] = name == "attempt start"
        rec["starts"].append(name)
        out = resolve_with(req, out, builds, extra, rec, "body", "the body clearance",
                           piw, x0=x0, sigma=s.sigma, torque=s.torque, body=True)
        rec["built_now"] = rec["built_now"] if built is None else built    # the first run's build
        if out.result.converged:
            break
    if not out.result.converged:
        if out.result.error is not None:
            out.result = dataclasses.replace(out.result, error=body_error(out.result.error, c, margin))
        return out
    return keep_limits(req, out, builds, extra, piw)


def resolve_starts(out: Outcome, c: float, margin: float) -> list[tuple[np.ndarray, str]]:
    """The starts of the body re-solve in the order they are tried, ``(x0, name)``: the solution
    (``"solution"``) and the attempt's own start when it keeps the margin (:func:`clear_start`,
    ``"attempt start"``).  A solution whose least clearance ``c`` [m] is at most
    :data:`THROUGH_M` passes through the body: its links inside the box take the planes of
    faces they lie deep behind, and a re-solve from it mostly fails after hundreds of
    iterations (INFEASIBLE, max_iter; tests/bench/bench_duration_range.py), so the clear start
    goes first."""
    x, clear = out.result.x, clear_start(out, margin)
    if clear is None:
        return [(x, "solution")]
    if c <= THROUGH_M:
        return [(clear, "attempt start"), (x, "solution")]
    return [(x, "solution"), (clear, "attempt start")]


def clear_start(out: Outcome, margin: float) -> np.ndarray | None:
    """The last attempt's own start (the seed, or a library solution) when its joint path keeps
    ``margin`` [m] from the body, else None: where the re-solve from the solution fails (a link
    through the body leaves by faces that pull adjacent points apart), a re-solve from a start
    that keeps clear begins feasible (:mod:`ffplan.planner.ocp.body_planes`)."""
    if out.start is None or not keeps_body_margin(out.ocp, out.transcription.unpack(out.start), margin):
        return None
    return out.start


def body_error(err: FFPlanError, c: float, margin: float) -> FFPlanError:
    """``err`` (a failed body re-solve's, same type and code) saying that the default arm-body
    margin is what failed, how close the solution without it came, and how to turn it off."""
    close = "passed through the spacecraft body" if c <= 0.0 else f"came {c:.3g} m from the spacecraft body"
    return type(err)(f"{err.message}: the re-solve with the default arm-body margin of {margin:g} m "
                     f"failed (the solution without it {close})",
                     field="limits.body_clearance_m", value=margin,
                     hint="move the goal away from the spacecraft body, or set limits.body_clearance_m "
                          "= false to let the arm pass through it")


def keep_limits(req: Request, out: Outcome, builds: BuildCache, extra: dict,
                piw: PIWCache | None = None) -> Outcome:
    """After the body re-solve, with its rows kept: the URDF's torque limits when the new
    solution exceeds :data:`~ffplan.planner.planning.torque_limits.RESOLVE_RATIO` of them
    (``extra["body_resolve"]["torque_after"]``), then the singularity margin
    (:func:`~ffplan.planner.planning.attempt.add_sigma_margin`)."""
    out = add_torque_limits(req, out, builds, extra, piw, record_in=extra["body_resolve"], key="torque_after")
    return add_sigma_margin(req, out, builds, extra, piw)
