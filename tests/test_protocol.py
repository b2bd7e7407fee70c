"""ffplan.service.protocol: request checks, error payloads, keys (no Zenoh here)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from ffplan.planner import errors
from ffplan.service import protocol as P
from zenoh_util import malformed_requests

PROBLEMS = frozenset({"planar3-reach", "spatial7-reach"})
TIMEOUT_MAX = 30.0          # [s] the timeout_s ceiling used in these checks
N_MALFORMED = 200
SEED = 20240613


def code_of(payload, **kw) -> str:
    try:
        P.parse_plan_request(payload, problems=PROBLEMS, timeout_max=TIMEOUT_MAX, **kw)
    except errors.FFPlanError as exc:
        return exc.code
    return "OK"


# --- requests ---------------------------------------------------------------------------------
def test_valid_request_round_trip():
    payload = P.encode_request("planar3-reach", {"goal": {"ee_position": [1.0, 0.5]}}, timeout_s=4.5,
                               request_id="abc-1", seed=7, warm_start=False)
    req = P.parse_plan_request(payload, problems=PROBLEMS, timeout_max=TIMEOUT_MAX)
    assert req == P.PlanRequest(problem="planar3-reach", overrides={"goal": {"ee_position": [1.0, 0.5]}},
                                timeout_s=4.5, id="abc-1", seed=7, warm_start=False)
    inline = {"robot": "planar3", "start": {"q": [0.1, 0.2, 0.3]}}
    req = P.parse_plan_request(P.encode_request(inline), problems=PROBLEMS)
    assert req.problem == inline and req.timeout_s is None and req.warm_start is True


def test_encode_refuses_nan():
    with pytest.raises(ValueError):
        P.encode_request("planar3-reach", {"horizon": {"duration": float("nan")}})


@pytest.mark.parametrize("payload, field", [
    ({"problem": 3}, "problem"),
    ({"problem": "planar3-reach", "overrides": [1]}, "overrides"),
    ({"problem": "planar3-reach", "timeout_s": "5"}, "timeout_s"),
    ({"problem": "planar3-reach", "timeout_s": True}, "timeout_s"),
    ({"problem": "planar3-reach", "timeout_s": 0}, "timeout_s"),
    ({"problem": "planar3-reach", "timeout_s": TIMEOUT_MAX + 1}, "timeout_s"),
    ({"problem": "planar3-reach", "seed": False}, "seed"),
    ({"problem": "planar3-reach", "id": "a b"}, "id"),
    ({"problem": "planar3-reach", "warm_start": 0}, "warm_start"),
    ({"problem": "planar3-reach", "colour": "red"}, "colour"),
    ({"overrides": {}}, "problem"),
    ({"problem": "../planar3-reach"}, "problem"),
    ({"problem": "planar3-reach", "overrides": {"robot": {"urdf": "/x.urdf", "root": "planar", "ee_frame": "e"}}},
     "overrides.robot"),
    ({"problem": {"robot": {"urdf": "/x.urdf", "root": "planar", "ee_frame": "e"}}}, "problem.robot"),
])
def test_each_bad_field_is_named(payload, field):
    with pytest.raises(errors.InvalidRequestError) as ei:
        P.parse_plan_request(json.dumps(payload).encode(), problems=PROBLEMS, timeout_max=TIMEOUT_MAX)
    assert ei.value.field == field
    assert ei.value.to_dict()["code"] == "INVALID_REQUEST"


def test_unknown_problem_lists_the_known_ones():
    with pytest.raises(errors.UnknownProblemError) as ei:
        P.parse_plan_request(b'{"problem": "planar9-reach"}', problems=PROBLEMS)
    assert ei.value.code == "UNKNOWN_PROBLEM"
    assert "planar3-reach" in ei.value.allowed and "spatial7-reach" in ei.value.allowed


def test_robot_tables_only_when_allowed():
    body = json.dumps({"problem": "planar3-reach", "overrides": {
        "robot": {"urdf": "r.urdf", "root": "planar", "ee_frame": "ee"}}}).encode()
    assert code_of(body) == "INVALID_REQUEST"
    assert code_of(body, allow_robot_files=True) == "OK"
    assert code_of(json.dumps({"problem": "planar3-reach", "overrides": {"robot": "planar2"}}).encode()) == "OK"


def test_200_malformed_requests_get_their_codes():
    rng = np.random.default_rng(SEED)
    cases = malformed_requests(rng, N_MALFORMED, max_bytes=P.MAX_REQUEST_BYTES, timeout_max=TIMEOUT_MAX)
    assert len(cases) == N_MALFORMED
    wrong = [(label, code, code_of(payload)) for label, payload, code in cases if code_of(payload) != code]
    assert not wrong, wrong[:5]
    # every category occurs and both codes are exercised
    assert len({c[0] for c in cases}) >= 25
    assert {c[2] for c in cases} == {"INVALID_REQUEST", "UNKNOWN_PROBLEM"}


# --- errors -----------------------------------------------------------------------------------
def test_error_payload_round_trip_and_typed_exceptions():
    exc = errors.UnknownProblemError("unknown problem 'x'", field="problem", value="x")
    d = json.loads(P.error_payload(exc, request_id="r1"))
    assert d == {"error": {"code": "UNKNOWN_PROBLEM", "message": str(exc), "field": "problem"}, "id": "r1"}
    back = P.parse_error_payload(P.error_payload(exc, request_id="r1"))
    assert back["id"] == "r1"
    e2 = P.exception_from_error(back)
    assert isinstance(e2, errors.UnknownProblemError) and e2.field == "problem" and str(e2) == str(exc)
    for code in P.ERROR_CODES:
        e = P.exception_from_error({"code": code, "message": "m"})
        assert e.code == code
    assert isinstance(P.exception_from_error({"code": "BUSY", "message": ""}), errors.BusyError)
    assert isinstance(P.exception_from_error({"code": "TIMEOUT", "message": ""}), errors.PlanTimeoutError)


def test_non_ffplan_exceptions_are_internal_and_malformed_replies_are_reported():
    assert P.error_object(ZeroDivisionError("x"))["code"] == "INTERNAL"
    for junk in (b"not json", b'{"error": 3}', b"[]", b'{"error": {"message": "no code"}}'):
        e = P.parse_error_payload(junk)
        assert e["code"] == "INTERNAL" and "malformed" in e["message"]


def test_node_keys():
    assert P.node_plan_key("n1") == "ffplan/nodes/n1/plan"
    assert P.node_health_key("n1") == "ffplan/nodes/n1/health"
    assert P.node_token_key("n1") == "ffplan/nodes/n1"
    assert P.node_id_from_key("ffplan/nodes/n1/health") == "n1"
    assert P.node_id_from_key("ffplan/nodes/n1") == "n1"
    assert P.node_id_from_key("ffplan/plan") is None
    assert P.node_id_from_key("other/nodes/n1") is None
