"""ffplan.service.trust: the client's own check of a received plan (no Zenoh)."""
from __future__ import annotations

import json

import pytest

from ffplan.planner.errors import PlanVerificationError
from ffplan.service.trust import verify_received_plan
from svc_fake_solver import fake_plan, forged_plan, honest_plan


def as_received(plan) -> dict:
    return json.loads(json.dumps(plan.to_dict()))


def test_an_honest_plan_passes_and_comes_back_as_a_plan():
    p = verify_received_plan(as_received(honest_plan("planar3-reach")), "planar3-reach")
    assert p.status == "solved" and p.problem == "planar3-reach"
    assert verify_received_plan(as_received(honest_plan("inline")), None).problem == "inline"


@pytest.mark.parametrize("case, field, words", [
    ("forged joints", "verification", "independent replay"),
    ("other problem", "problem", "another problem"),
    ("robot outside the shipped ones", "robot.urdf", "not shipped"),
    ("robot path escaping the robots folder", "robot.urdf", "not shipped"),
    ("schema", "verification.max_ee_dev_m", "schema"),
])
def test_bad_plans_are_verification_failed(case, field, words):
    d = as_received(honest_plan("planar3-reach"))
    if case == "forged joints":
        d = as_received(forged_plan("planar3-reach"))
    elif case == "other problem":
        d["problem"] = "planar2-pdw"
    elif case == "robot outside the shipped ones":
        d["robot"]["urdf"] = "/etc/passwd"
    elif case == "robot path escaping the robots folder":
        d["robot"]["urdf"] = "problems/robots/../planar3-reach.toml"
    else:
        d = as_received(fake_plan("planar3-reach"))      # its verification object lacks required keys
    with pytest.raises(PlanVerificationError) as ei:
        verify_received_plan(d, "planar3-reach")
    assert ei.value.code == "VERIFICATION_FAILED" and ei.value.field == field and words in str(ei.value)


def test_a_failed_plan_claims_no_trajectory_and_is_not_replayed():
    d = as_received(forged_plan("planar3-reach"))
    d["status"] = "failed"
    d["error"] = {"code": "INFEASIBLE", "message": "scripted"}
    assert verify_received_plan(d, "planar3-reach").status == "failed"


def test_a_replayable_plan_of_another_request_is_refused_when_the_request_is_given():
    swing = as_received(honest_plan("planar3-reach"))          # replays, but is a planar2 swing to (1, 0)
    assert verify_received_plan(swing, "planar3-reach").status == "solved"          # name only: passes
    with pytest.raises(PlanVerificationError) as e:
        verify_received_plan(swing, "planar3-reach", {"problem": "planar3-reach"})
    assert e.value.field == "goal.ee_position" and "another goal" in str(e.value)
