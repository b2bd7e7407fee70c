"""The plan JSON Schema (docs/schema/plan.schema.json, ffplan.planner.results.schema).

Every shipped problem is planned at its own budget (problems/*.toml) and its plan JSON must
validate; so must a failed plan (a TIMEOUT and a diagnosed INFEASIBLE one), the file that
``ffplan plan -o`` writes, the plan and the error replies that a planning node sends over
Zenoh, and the EDM baseline plans that ``ffplan compare`` saves.  Plans with one bad field
fail validation, naming the field.
"""
from __future__ import annotations

import copy
import json

import jsonschema
import pytest
import zenoh

from ffplan.planner.baselines.compare import compare, write_plans
from ffplan.planner.cli.main import main
from ffplan.planner.errors import InvalidRequestError, PlanFileError, UnknownProblemError
from ffplan.planner.planning.session import plan
from ffplan.planner.problem.loading import list_problems
from ffplan.planner.results import schema as sc
from ffplan.planner.results.plan import METRIC_KEYS, REQUIRED, Plan
from ffplan.service import protocol as P
from ffplan.service.server import PlanNode
from zenoh_util import client_config, free_port, node_config, wait_until

SHIPPED = [name for name, _ in list_problems()]
# [s] a planar3-reach horizon too short for its rate limits (the reach needs about 0.53 s; 3x this
# is solved): INFEASIBLE, with a suggested duration
SHORT_S = 0.25
# [s] budget of the plans that must come back solved: a problem's own budget includes the first
# plan's PIW analysis, which took 28-46 s on the loaded 2-core test machine
LONG_BUDGET_S = 300.0
READY_S = 120.0           # [s] a node's worker must have imported the planner by then
REPLY_S = 60.0            # [s] a node's plan reply must arrive by then


@pytest.fixture(scope="module")
def shipped_plans() -> dict[str, dict]:
    """Every shipped problem planned once, at its own budget: ``{name: plan JSON}`` (solved or,
    on a loaded machine, failed: both must validate)."""
    out = {name: json.loads(plan(name).to_json()) for name in SHIPPED}
    print("\n" + "; ".join(f"{n}: {d['status']}{'' if d['status'] == 'solved' else ' ' + d['error']['code']}"
                           for n, d in out.items()))
    return out


@pytest.fixture(scope="module")
def solved_plans(shipped_plans) -> dict[str, dict]:
    """planar3-reach and spatial7-reach as solved plans (re-planned with a long budget if needed)."""
    out = {}
    for name in ("planar3-reach", "spatial7-reach"):
        d = shipped_plans[name]
        if d["status"] != "solved":
            d = json.loads(plan(name, time_budget_s=LONG_BUDGET_S).to_json())
        assert d["status"] == "solved", d.get("error")
        out[name] = d
    return out


def test_schema_is_draft_2020_12_and_shipped_with_the_package():
    schema = sc.load_schema()
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    jsonschema.Draft202012Validator.check_schema(schema)
    docs = sc.SCHEMA_FILE.resolve()
    assert docs.parts[-3:] == ("docs", "schema", "plan.schema.json"), "the package's copy is the docs' file"
    assert set(schema["required"]) == set(REQUIRED)
    assert set(schema["$defs"]["metrics"]["required"]) == set(METRIC_KEYS)
    assert set(schema["$defs"]["error_code"]["enum"]) == {*P.ERROR_CODES, "UNAVAILABLE"}


def test_every_shipped_problem_validates(shipped_plans):
    assert sorted(shipped_plans) == sorted(SHIPPED) and len(SHIPPED) >= 8
    bad = {name: sc.schema_errors(d) for name, d in shipped_plans.items() if sc.schema_errors(d)}
    assert not bad, bad
    for name, d in shipped_plans.items():
        sc.check_plan_json(d)
        assert Plan.from_dict(d).to_dict() == d, name


def test_failed_plans_validate():
    timeout = json.loads(plan("planar3-reach", time_budget_s=1e-3).to_json())
    assert timeout["status"] == "failed" and timeout["error"]["code"] == "TIMEOUT"
    short = json.loads(plan("planar3-reach", {"horizon": {"duration": SHORT_S}},
                            time_budget_s=LONG_BUDGET_S).to_json())
    assert short["status"] == "failed" and short["error"]["code"] == "INFEASIBLE", short.get("error")
    assert short["error"]["suggested_duration_s"] > SHORT_S, short["error"]
    for d in (timeout, short):
        assert sc.schema_errors(d) == [], d["error"]
        assert sc.schema_errors(d["error"], "error") == []


def test_cli_plan_file_validates(tmp_path, capsys):
    out = tmp_path / "p.json"
    assert main(["plan", "planar3-reach", "-o", str(out), "--time-budget", str(LONG_BUDGET_S)]) == 0
    capsys.readouterr()
    d = json.loads(out.read_text())
    assert sc.schema_errors(d) == []
    assert Plan.load(out, validate=True).solved


def test_compare_plans_validate(tmp_path):
    """The arbitrary and EDM baseline plans (and the OCP's) as ``ffplan compare --out`` writes them."""
    paths = write_plans(compare("planar3-edm"), tmp_path)
    assert {"arbitrary", "edm"} <= set(paths), paths
    for name, path in paths.items():
        d = json.loads(open(path).read())
        assert sc.schema_errors(d) == [], name


def _get(session, key: str, payload: bytes) -> list[tuple[str, bytes]]:
    out = []
    for r in session.get(key, payload=payload, timeout=REPLY_S):
        out.append(("ok", r.ok.payload.to_bytes()) if r.ok is not None else ("err", r.err.payload.to_bytes()))
    return out


def test_service_replies_validate():
    """A real node (one worker, the real planner): its plan reply is a valid plan and its
    reply_err payloads are valid error replies."""
    port = free_port()
    node = PlanNode(node_config(port), node_id="schema", workers=1).start(ready_timeout_s=READY_S)
    try:
        with zenoh.open(client_config([port])) as s:
            key = P.node_plan_key("schema")
            wait_until(lambda: [r for r in s.liveliness().get(P.node_token_key("schema"), timeout=1) if r.ok],
                       10, what="the node's token")
            req = {"problem": "planar3-reach", "id": "r1", "timeout_s": LONG_BUDGET_S}
            [(kind, data)] = _get(s, key, json.dumps(req).encode())
            assert kind == "ok"
            d = json.loads(data)
            assert sc.schema_errors(d) == [] and d["status"] == "solved"
            for req, code in (({"problem": "no-such-problem", "id": "r2"}, "UNKNOWN_PROBLEM"),
                              ({"problem": "planar3-reach", "timeout_s": -1}, "INVALID_REQUEST"),
                              ({"problme": "planar3-reach"}, "INVALID_REQUEST")):
                [(kind, data)] = _get(s, key, json.dumps(req).encode())
                e = json.loads(data)
                assert kind == "err" and e["error"]["code"] == code, e
                assert sc.schema_errors(e, "error_reply") == [], e
    finally:
        node.close(grace_s=0.0)


def test_error_objects_validate():
    e = UnknownProblemError("unknown problem 'x'", field="problem", value="x", allowed="planar3-reach")
    assert sc.schema_errors(e.to_dict(), "error") == []
    assert sc.schema_errors(json.loads(P.error_payload(e, "id-1")), "error_reply") == []
    assert sc.schema_errors({"code": "INFEASIBLE", "message": "m", "suggested_duration_s": 2.8}, "error") == []
    assert sc.schema_errors({"code": "NOPE", "message": "m"}, "error")[0].startswith("code:")
    assert sc.schema_errors({"code": "BUSY"}, "error") == ["message: 'message' is a required property"]
    with pytest.raises(InvalidRequestError):
        sc.validator("plan")


# --- a plan with one bad field fails, naming the field ------------------------------------------
def _mutations():
    def setter(path, value):
        def fn(d):
            x = d
            for k in path[:-1]:
                x = x[k]
            x[path[-1]] = value
        return fn

    def deleter(path):
        def fn(d):
            x = d
            for k in path[:-1]:
                x = x[k]
            del x[path[-1]]
        return fn

    return [
        ("schema", setter(["schema"], "ffplan/plan@2")),
        ("status", setter(["status"], "done")),
        ("mode", setter(["mode"], "hover")),
        ("robot.root", setter(["robot", "root"], 7)),                              # a string; names are the loader's check
        ("robot.ee_frame", deleter(["robot", "ee_frame"])),
        ("goal.ee_position", setter(["goal", "ee_position"], [1.0, 2.0, 3.0])),     # planar: 2 numbers
        ("joint_names[0]", setter(["joint_names", 0], 7)),
        ("t[2]", setter(["t", 2], "0.2")),
        ("q[3][1]", setter(["q", 3, 1], None)),                                    # a solved plan: numbers only
        ("base[1]", setter(["base", 1], [0.0, 0.0])),                             # planar base: 3 numbers
        ("ee[0]", setter(["ee", 0], [0.0, 0.0, 0.0])),
        ("metrics.fuel", deleter(["metrics", "fuel"])),
        ("metrics.ipopt_iterations", setter(["metrics", "ipopt_iterations"], 2.5)),
        ("metrics.ee_error_m", setter(["metrics", "ee_error_m"], -1.0)),
        ("verification.passed", setter(["verification", "passed"], "yes")),
        ("error", setter(["error"], {"code": "INFEASIBLE", "message": "a solved plan has no error"})),
        ("(top level)", setter(["unexpected"], 1)),
    ]


@pytest.mark.parametrize("field, mutate", _mutations(), ids=[m[0] for m in _mutations()])
def test_a_bad_field_fails_naming_it(solved_plans, field, mutate):
    good = solved_plans["planar3-reach"]
    assert sc.schema_errors(good) == []
    d = copy.deepcopy(good)
    mutate(d)
    errs = sc.schema_errors(d)
    assert errs and any(e.startswith(f"{field}:") for e in errs), errs
    with pytest.raises(PlanFileError) as ei:
        sc.check_plan_json(d)
    assert ei.value.code == "INVALID_REQUEST" and "ffplan/plan@1" in str(ei.value)
    assert len(str(ei.value).splitlines()) == 1


def test_failed_plan_needs_its_error(solved_plans):
    d = copy.deepcopy(solved_plans["planar3-reach"])
    d["status"] = "failed"
    assert any(e.startswith("error:") for e in sc.schema_errors(d))
    d["error"] = {"code": "SOLVER_FAILED", "message": "m"}
    d["q"][0][0] = None                     # a failed plan's iterate may hold non-finite numbers
    assert sc.schema_errors(d) == []


def test_spatial_widths(solved_plans):
    d = copy.deepcopy(solved_plans["spatial7-reach"])
    assert sc.schema_errors(d) == []
    d["base"][0] = d["base"][0][:3]
    d["goal"]["base_attitude"] = 0.5        # spatial: a quaternion
    errs = sc.schema_errors(d)
    assert any(e.startswith("base[0]:") for e in errs) and any(e.startswith("goal.base_attitude:") for e in errs)


def test_verify_checks_the_schema(solved_plans, tmp_path, capsys):
    d = copy.deepcopy(solved_plans["planar3-reach"])
    d["metrics"]["ipopt_status"] = 3
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    code = main(["verify", str(p)])
    _, err = capsys.readouterr()
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "field: metrics.ipopt_status" in err and "ffplan/plan@1" in err
    good = tmp_path / "good.json"
    good.write_text(json.dumps(solved_plans["planar3-reach"]))
    assert main(["verify", str(good)]) == 0


def test_docs_name_every_field_key_and_code():
    """docs/plan-format.md names every field and metric key; docs/service.md every key and code."""
    docs = sc.SCHEMA_FILE.resolve().parents[1]
    fmt = (docs / "plan-format.md").read_text()
    svc = (docs / "service.md").read_text()
    schema = sc.load_schema()
    for name in [*schema["properties"], *schema["$defs"]["metrics"]["properties"],
                 *schema["$defs"]["verification"]["properties"], *schema["$defs"]["error"]["properties"],
                 *schema["$defs"]["robot"]["properties"], *schema["$defs"]["goal"]["properties"]]:
        assert f"`{name}`" in fmt, name
    for code in schema["$defs"]["error_code"]["enum"]:
        assert f"`{code}`" in fmt and f"`{code}`" in svc, code
    for key in (P.KEY_PLAN, P.KEY_PROBLEMS, P.KEY_HEALTH, P.node_plan_key("<id>"), P.node_health_key("<id>"),
                P.node_token_key("<id>"), *P.REQUEST_KEYS):
        assert f"`{key}`" in svc, key
