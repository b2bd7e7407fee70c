"""The Jacobians whose rank loss is a singularity, and the joint-space box they are searched in.

* :func:`jacobian` — ``J*(q)`` (kind ``"dynamic"``, eq. 20-21) or the fixed-base
  ``J_q`` (``"fixed-base"``), rows ``"position"`` or ``"full"``
  (:func:`ffplan.planner.model.momentum.task_jacobian`); its smallest singular value is
  :func:`ffplan.planner.model.momentum.sigma_min`.
* :func:`maximal_minors` — all maximal minors, zero together exactly where the rank drops.
* :func:`joint_box` — the box searched: the URDF limits or every revolute joint over [-pi, pi].
* :func:`jacobian_grid` — ``det`` and ``sigma_min`` over a joint-plane grid (two-joint robots).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import Robot

__all__ = ["ROWS", "KINDS", "JOINT_RANGES", "joint_box", "check_rows_kind", "jacobian",
           "jacobian_rows_count", "maximal_minors", "JacobianGrid", "jacobian_grid"]

ROWS = ("position", "full")
KINDS = ("dynamic", "fixed-base")
JOINT_RANGES = ("full", "limits")


def joint_box(robot: Robot, joint_range: str = "full") -> tuple[np.ndarray, np.ndarray]:
    """The joint-space box searched: ``(lower, upper)``, each shape (n,).

    ``"limits"``: the URDF limits.  ``"full"``: every revolute joint over
    ``[-pi, pi]`` (prismatic joints keep their limits).  The PIW guarantee
    (no dynamic singularity along a path in the PIW) holds for any motion only
    if every configuration that motion can visit was searched; free-floating
    resolved-rate motion is not confined to the joint limits, hence the
    default "full".
    """
    if joint_range not in JOINT_RANGES:
        raise InvalidRequestError(f"unknown joint range {joint_range!r}", field="joint_range",
                                  value=joint_range, allowed=" | ".join(JOINT_RANGES))
    lo, hi = robot.lower.copy(), robot.upper.copy()
    if joint_range == "full":
        m = robot.model
        for i in range(robot.n):
            if m.joints[i + 2].shortname().startswith(("JointModelR", "JointModelRevolute")):
                lo[i], hi[i] = -np.pi, np.pi
    return lo, hi


def jacobian(robot: Robot, q, rows: str, kind: str = "dynamic") -> np.ndarray:
    """``J*(q)`` (kind "dynamic") or the fixed-base ``J_q`` ("fixed-base"), base frame rows."""
    return mo.task_jacobian(robot, q, free_floating=kind == "dynamic", rows=rows)


def check_rows_kind(rows: str, kind: str) -> None:
    """Raise :class:`InvalidRequestError` for rows not in :data:`ROWS` or a kind not in :data:`KINDS`."""
    if rows not in ROWS:
        raise InvalidRequestError(f"unknown Jacobian rows {rows!r}", field="rows", value=rows,
                                  allowed=" | ".join(ROWS))
    if kind not in KINDS:
        raise InvalidRequestError(f"unknown singularity kind {kind!r}", field="kind", value=kind,
                                  allowed=" | ".join(KINDS))


def jacobian_rows_count(robot: Robot, rows: str) -> int:
    """Number of rows of J* for ``rows`` ("position": 2 planar / 3 spatial; "full": 3 / 6)."""
    return {(True, "position"): 2, (True, "full"): 3,
            (False, "position"): 3, (False, "full"): 6}[(robot.planar, rows)]


def maximal_minors(J: np.ndarray) -> np.ndarray:
    """All k x k minors of J with k = min(J.shape): zero together iff rank(J) < k. Shape (C,)."""
    m, n = J.shape
    if m == n:
        return np.array([np.linalg.det(J)])
    if m < n:
        return np.array([np.linalg.det(J[:, list(c)]) for c in itertools.combinations(range(n), m)])
    return np.array([np.linalg.det(J[list(c), :]) for c in itertools.combinations(range(m), n)])


@dataclass
class JacobianGrid:
    """``det`` and ``sigma_min`` of a Jacobian over a 2-D joint grid (two-joint robots).

    ``det[i, j]`` and ``sigma[i, j]`` at ``(q1[i], q2[j])``; shapes (n1, n2).
    ``periodic[k]``: axis k spans a full turn; its nodes are then offset by half
    a step from ``-pi`` (so that no node sits on ``q = 0`` or ``q = pi``) and
    the last node neighbours the first.
    """

    q1: np.ndarray
    q2: np.ndarray
    det: np.ndarray
    sigma: np.ndarray
    rows: str
    kind: str
    joint_range: str = "full"
    periodic: tuple = (False, False)


def _axis(lo, hi, n):
    if np.isclose(hi - lo, 2 * np.pi):
        h = 2 * np.pi / n
        return lo + h * (np.arange(n) + 0.5), True
    return np.linspace(lo, hi, n), False


def jacobian_grid(robot: Robot, n_grid: int = 121, rows: str | None = None,
                  kind: str = "dynamic", joint_range: str = "full") -> JacobianGrid:
    """Evaluate the Jacobian of a two-joint robot on an ``n_grid`` x ``n_grid`` grid over
    :func:`joint_box`. ``det`` is the determinant for a square Jacobian, else ``sigma_min``."""
    rows = rows or mo.singularity_rows(robot)
    check_rows_kind(rows, kind)
    if robot.n != 2:
        raise InvalidRequestError("a joint-plane grid needs a robot with 2 joints", field="robot",
                                  value=robot.name, allowed="robots with n = 2 (planar2)")
    if not (isinstance(n_grid, (int, np.integer)) and n_grid >= 8):
        raise InvalidRequestError("grid size too small", field="n_grid", value=n_grid,
                                  allowed="integer >= 8")
    lo, hi = joint_box(robot, joint_range)
    q1, p1 = _axis(lo[0], hi[0], n_grid)
    q2, p2 = _axis(lo[1], hi[1], n_grid)
    det = np.empty((n_grid, n_grid))
    sig = np.empty((n_grid, n_grid))
    for i, a in enumerate(q1):
        for j, b in enumerate(q2):
            J = jacobian(robot, (a, b), rows, kind)
            s = np.linalg.svd(J, compute_uv=False)
            sig[i, j] = s[-1]
            det[i, j] = maximal_minors(J)[0] if J.shape[0] == J.shape[1] else s[-1]
    return JacobianGrid(q1=q1, q2=q2, det=det, sigma=sig, rows=rows, kind=kind,
                        joint_range=joint_range, periodic=(p1, p2))
