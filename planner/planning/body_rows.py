"""The planes the arm-body rows keep each segment beyond, chosen from the path a solve starts from.

The OCP's arm-body rows (:class:`~ffplan.planner.ocp.path_terms.BodyClearance`) keep both ends
of each body segment beyond a separating plane of the body box at every row point (the
interval's Gauss nodes and its end knot, :mod:`ffplan.planner.ocp.body_planes`).
:func:`set_body_planes` chooses those planes from the joint path of the NLP point Ipopt starts
from (:func:`row_joints`) and writes them into the request's parameters.  Every solve of a
structure with the rows calls it with its start
(:func:`ffplan.planner.planning.attempt.start_bounds`), so a re-solve from a solution chooses
the planes again around that solution.
"""
from __future__ import annotations

import numpy as np

from ffplan.planner.model.body import base_box, body_segment_ends
from ffplan.planner.ocp.body_planes import plane_faces, separating_planes
from ffplan.planner.ocp.gauss import gauss_legendre
from ffplan.planner.ocp.structure import OCP
from ffplan.planner.planning.trajectory import interval_states

__all__ = ["row_joints", "set_body_planes"]


def row_joints(ocp: OCP, sol: dict) -> np.ndarray:
    """The joints [rad] at the arm-body rows' points of every interval of an NLP point (``sol``:
    its unpacked ``q, qd, u`` and duration): the Gauss nodes (the interval's exact double
    integrator) and the end knot. Shape (N, nodes + 1, n)."""
    Q, _ = interval_states(ocp, sol, gauss_legendre(ocp.structure.nodes)[0])   # (N, nodes, n)
    return np.concatenate([Q, np.asarray(sol["q"], dtype=float)[1:, None]], axis=1)


def set_body_planes(ocp: OCP, sol: dict) -> None:
    """The arm-body rows' planes in ``ocp.p`` (``planes``, in place) from the NLP point ``sol``
    (unpacked): at each row point one per body segment
    (:func:`~ffplan.planner.ocp.body_planes.separating_planes`, with the problem's
    ``limits.body_clearance_m``; a segment in the box leaves by a face the arm can move beyond,
    :func:`~ffplan.planner.ocp.body_planes.plane_faces`)."""
    robot = ocp.robot
    box = base_box(robot)
    E = body_segment_ends(robot, row_joints(ocp, sol), box)                      # (N, P, S, 2, 3)
    planes = separating_planes(E, box.size / 2, ocp.problem.limits.body_clearance_m,
                               plane_faces(box.rotation, robot.planar))
    ocp.p[ocp.layout["planes"]] = planes.ravel()
