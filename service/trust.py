"""The client's own check of a plan received from a node (``PlanClient(verify=True)``,
``ffplan query --verify``; docs/service.md, "Trust between nodes").

A node's plan is a claim.  :func:`verify_received_plan` checks it on the client side with the
tools of ``ffplan verify``, independently of the node that sent it:

1. the JSON Schema of ``ffplan/plan@1`` (:func:`ffplan.planner.results.schema.check_plan_json`);
2. the plan is for the problem that was asked for (a shipped name);
3. its robot is a shipped robot (a URDF under ``problems/robots``: a remote plan must not make the
   client read other files);
4. a ``solved`` plan passes the independent pinocchio replay
   (:func:`ffplan.planner.results.replay.replay`, the default tolerances of ``ffplan verify``):
   the base motion and end-effector path it claims follow from its joint trajectory.

A ``failed`` plan claims no trajectory, so only 1-3 apply.  Any failure raises
:class:`~ffplan.planner.errors.PlanVerificationError` (``VERIFICATION_FAILED``).
"""
from __future__ import annotations

import logging
from pathlib import Path

from ffplan.planner.errors import FFPlanError, PlanVerificationError
from ffplan.planner.model.robot import DATA_ROOT, ROBOTS_DIR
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


def verify_received_plan(plan: dict, problem: str | None = None) -> Plan:
    """Check a plan JSON received from a node; returns it as a :class:`Plan`.

    Args:
        plan: the decoded plan JSON.
        problem: the shipped problem name the request asked for (None: an inline problem, the
            name is not checked).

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
    if p.status != "solved":
        return p
    try:
        rep = replay(p)
    except FFPlanError as exc:
        raise PlanVerificationError(f"received plan cannot be replayed: {exc.message}", field=exc.field) from None
    if not rep.passed:
        raise PlanVerificationError("received plan fails the independent replay: " + "; ".join(rep.reasons),
                                    field="verification", hint="a forged or corrupted plan; try another node")
    log.debug("plan of %s verified: ee dev %.3g m", p.problem, rep.max_ee_dev_m)
    return p
