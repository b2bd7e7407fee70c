"""Is the goal inside the reachable shell?  The problem layer's use of
:func:`ffplan.planner.analysis.reach.reachable_radii`.

A free-floating robot keeps its system CM fixed, so its end effector stays in the shell
``r_min <= |p_E - c0| <= r_max`` about the start CM ``c0`` (Sec. VI-F); a free-flying robot's
jets hold the base, so the shell is about the arm mount.  The radii are taken over the URDF
joint limits when the problem enforces them (``limits.joint``), else over the full circle.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from ffplan.planner.analysis.reach import reachable_radii
from ffplan.planner.errors import UnreachableGoalError
from ffplan.planner.model.robot import Robot

__all__ = ["REACH_TOL", "joint_range_of", "reach_radii", "problem_reach_radii", "reach_centre",
           "check_goal_reachable"]

REACH_TOL = 1e-6   # [m] slack on the reachable radius range


def joint_range_of(joint_limits: bool) -> str:
    """The joint box of a problem: "limits" when it enforces the URDF limits, else "full"."""
    return "limits" if joint_limits else "full"


def reach_radii(robot: Robot, about: str = "cm", joint_limits: bool = True) -> tuple[float, float]:
    """Reachable radius range ``(r_min, r_max)`` [m] of the end effector about the system CM
    (``about="cm"``) or the arm mount (``"mount"``), over the problem's joint box (cached)."""
    return reachable_radii(robot, joint_range_of(joint_limits), about=about)


def problem_reach_radii(problem, robot: Robot, about: str) -> tuple[float, float]:
    """:func:`reach_radii` [m] of ``robot`` over ``problem``'s joint box (a
    :class:`~ffplan.planner.problem.spec.Problem`), kept on the problem
    (:meth:`~ffplan.planner.problem.spec.Problem.memo`: the validation and the OMPL seed of one
    request both read them)."""
    return problem.memo(("reach_radii", about), robot,
                        lambda: reach_radii(robot, about, problem.limits.joint))


def reach_centre(problem, robot: Robot) -> tuple[str, np.ndarray, str]:
    """``(about, centre in W [m] shape (2|3,), description)`` of the problem's reachable shell."""
    k = robot.ee_dim
    if problem.mode == "free-floating":
        return ("cm", robot.com(problem.start.base, problem.start.q)[:k],
                "system CM (fixed under free-floating motion)")
    pin.framesForwardKinematics(robot.model, robot.data,
                                robot.qfull(problem.start.base, problem.start.q))
    return "mount", robot.data.oMi[2].translation[:k].copy(), "arm mount (base held by the jets)"


def check_goal_reachable(problem, robot: Robot) -> None:
    """Raise :class:`UnreachableGoalError` when ``goal.ee_position`` is outside the shell."""
    g = problem.goal.ee_position
    about, centre, what = reach_centre(problem, robot)
    rmin, rmax = problem_reach_radii(problem, robot, about)
    d = float(np.linalg.norm(g - centre))
    if not (rmin - REACH_TOL <= d <= rmax + REACH_TOL):
        raise UnreachableGoalError(
            f"goal is {d:.4f} m from the {what}; the arm reaches [{rmin:.4f}, {rmax:.4f}] m",
            field="goal.ee_position", value=g.tolist(),
            allowed=f"|goal - {about}| in [{rmin:.4f}, {rmax:.4f}] m, {about} at "
                    f"{np.round(centre, 4).tolist()}",
            hint="move the goal into the reachable shell")
