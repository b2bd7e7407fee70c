"""The client's own check of a plan received from a node (``PlanClient(verify=True)``,
``ffplan query --verify``; docs/service.md, "Trust between nodes").

A node's plan is a claim.  :func:`verify_received_plan` checks it on the client side with the
tools of ``ffplan verify``, independently of the node that sent it:

1. the JSON Schema of ``ffplan/plan@1`` (:func:`ffplan.planner.results.schema.check_plan_json`);
2. the plan is for the problem that was asked for (a shipped name) and, given the request, for
   its goal, start and mode as the client itself loads them (problem and overrides);
3. its robot is a shipped robot (a URDF under ``problems/robots``: a remote plan must not make the
   client read other files);
4. a ``solved`` plan passes the independent pinocchio replay
   (:func:`ffplan.planner.results.replay.replay`, the default tolerances of ``ffplan verify``):
   the base motion and end-effector path it claims follow from its joint trajectory, and (given
   the request) the replayed end effector ends within the problem's ``goal.tolerance_m``.

A ``failed`` plan claims no trajectory, so only 1-3 apply.  Any failure raises
:class:`~ffplan.planner.errors.PlanVerificationError` (``VERIFICATION_FAILED``).
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ffplan.planner.errors import FFPlanError, PlanVerificationError
from ffplan.planner.model.robot import DATA_ROOT, ROBOTS_DIR
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.results.plan import Plan
from ffplan.planner.results.replay import replay
from ffplan.planner.results.schema import check_plan_json

log = logging.getLogger(__name__)


def _check_robot_path(plan: dict) -> None:
    urdf = (plan.get("robot") or {}).get("urdf") if isinstance(plan.get("robot"), dict) else None
    if not isinstance(urdf, str):
        raise PlanVerificationError("plan names no robot URDF", field="robot.urdf", value=urdf)
    p = Path(urdf)
    p = (p if p.is_absolute() else DATA_ROOT / p).resolve()
    if ROBOTS_DIR.resolve() not in p.parents or p.suffix != ".urdf" or not p.is_file():
        raise PlanVerificationError("plan names a robot that is not shipped", field="robot.urdf", value=urdf,
                                    allowed="problems/robots/<name>.urdf")


MATCH_TOL = 1e-9    # the plan's goal and start equal the request's to this [m, rad]


def _check_answers(p: Plan, request: dict):
    """The request's problem as the client loads it; the plan's goal, start and mode must be its."""
    try:
        pr = load_problem(request.get("problem"), request.get("overrides"))
    except FFPlanError:
        return None                      # the client cannot load it (a robot file of the node's): no match check
    goal = (p.goal or {}).get("ee_position") if isinstance(p.goal, dict) else None
    if goal is None or not np.allclose(goal, pr.goal.ee_position, atol=MATCH_TOL, rtol=0):
        raise PlanVerificationError("received plan is for another goal", field="goal.ee_position", value=goal,
                                    allowed=np.asarray(pr.goal.ee_position).tolist())
    if p.mode != pr.mode:
        raise PlanVerificationError("received plan is for another mode", field="mode", value=p.mode, allowed=pr.mode)
    if len(p.t) and not np.allclose(np.asarray(p.q)[0], pr.start.q, atol=MATCH_TOL, rtol=0):
        raise PlanVerificationError("received plan starts elsewhere", field="start.q",
                                    value=np.asarray(p.q)[0].tolist(), allowed=pr.start.q.tolist())
    return pr


def verify_received_plan(plan: dict, problem: str | None = None, request: dict | None = None) -> Plan:
    """Check a plan JSON received from a node; returns it as a :class:`Plan`.

    Args:
        plan: the decoded plan JSON.
        problem: the shipped problem name the request asked for (None: an inline problem, the
            name is not checked).
        request: the request payload (``{"problem", "overrides", ...}``): the plan must answer it
            (goal, start, mode; a solved plan's replayed end within ``goal.tolerance_m``).

    Raises:
        PlanVerificationError: the plan fails a check (the message says which).
    """
    try:
        check_plan_json(plan)
    except FFPlanError as exc:
        raise PlanVerificationError(f"received plan fails the schema: {exc.message}", field=exc.field) from None
    if problem is not None and plan.get("problem") != problem:
        raise PlanVerificationError("received plan is for another problem", field="problem",
                                    value=plan.get("problem"), allowed=problem)
    _check_robot_path(plan)
    p = Plan.from_dict(plan)
    pr = _check_answers(p, request) if isinstance(request, dict) else None
    if p.status != "solved":
        return p
    try:
        rep = replay(p)
    except FFPlanError as exc:
        raise PlanVerificationError(f"received plan cannot be replayed: {exc.message}", field=exc.field) from None
    if not rep.passed:
        raise PlanVerificationError("received plan fails the independent replay: " + "; ".join(rep.reasons),
                                    field="verification", hint="a forged or corrupted plan; try another node")
    if pr is not None and rep.ee_replayed is not None:
        miss = float(np.linalg.norm(np.asarray(rep.ee_replayed)[-1] - pr.goal.ee_position))
        if miss > pr.goal.tolerance_m:
            raise PlanVerificationError(f"received plan ends {miss:.3g} m from the goal (replayed)",
                                        field="goal.tolerance_m", value=miss, allowed=f"<= {pr.goal.tolerance_m:g} m")
    log.debug("plan of %s verified: ee dev %.3g m", p.problem, rep.max_ee_dev_m)
    return p
