"""The plan JSON (schema ffplan/plan@1): round trip, NaN handling, atomic save, validation."""
from __future__ import annotations

import copy
import json
import math
import os
import threading

import numpy as np
import pytest

from ffplan.planner.errors import PlanFileError
from ffplan.planner.results.plan import METRIC_KEYS, REQUIRED, SCHEMA, Plan, json_safe, write_json_atomic

SEED = 7
N, NJ = 12, 3             # knots - 1, joints


def _plan(rng=None, **kw) -> Plan:
    rng = rng or np.random.default_rng(SEED)
    t = np.linspace(0.0, 2.0, N + 1)
    d = dict(problem="p", status="solved",
             robot={"urdf": "problems/robots/planar3.urdf", "root": "planar", "ee_frame": "ee"},
             mode="free-floating", goal={"ee_position": [1.2, 0.4]}, joint_names=["j1", "j2", "j3"],
             t=t, q=rng.normal(size=(N + 1, NJ)), qd=rng.normal(size=(N + 1, NJ)),
             base=rng.normal(size=(N + 1, 3)), ee=rng.normal(size=(N + 1, 2)),
             metrics={"ee_error_m": 1e-9, "effort": np.float64(3.5), "ipopt_iterations": np.int64(12)},
             verification={"max_ee_dev_m": 1e-10, "passed": np.bool_(True)}, extra={"seed": SEED})
    d.update(kw)
    return Plan(**d)


def test_round_trip_is_exact(tmp_path):
    p = _plan()
    d = p.to_dict()
    assert d["schema"] == SCHEMA and set(REQUIRED) <= set(d)
    assert set(METRIC_KEYS) <= set(d["metrics"]), "every metric key is present (null when unknown)"
    text = json.dumps(d, allow_nan=False)          # plain JSON types only
    back = Plan.from_dict(json.loads(text))
    for k in ("t", "q", "qd", "base", "ee"):
        assert np.array_equal(getattr(back, k), getattr(p, k)), k   # repr of floats round-trips exactly
    assert back.robot == p.robot and back.goal == p.goal and back.joint_names == p.joint_names
    assert back.metrics["effort"] == 3.5 and back.metrics["ipopt_iterations"] == 12
    assert back.metrics["fuel"] is None
    assert back.verification == {"max_ee_dev_m": 1e-10, "passed": True}
    assert back.extra == {"seed": SEED} and back.error is None
    # and through a file
    path = p.save(tmp_path / "sub" / "plan.json")
    again = Plan.load(path)
    assert again.to_dict() == back.to_dict() == d


def test_nan_becomes_null():
    p = _plan(metrics={"fuel": float("nan"), "effort": np.inf, "min_sigma_jstar": np.float32("nan")})
    p.q[3, 1] = np.nan
    d = p.to_dict()
    assert d["metrics"]["fuel"] is None and d["metrics"]["effort"] is None
    assert d["metrics"]["min_sigma_jstar"] is None
    assert d["q"][3][1] is None and d["q"][3][0] == p.q[3, 0]
    json.loads(p.to_json())                        # allow_nan=False did not raise
    back = Plan.from_dict(json.loads(p.to_json()))
    assert math.isnan(back.q[3, 1])                # null reads back as nan in the numeric array


def test_failed_plan_round_trip():
    p = _plan(status="failed", t=np.zeros(0), q=np.zeros((0, NJ)), qd=np.zeros((0, NJ)),
              base=np.zeros((0, 3)), ee=np.zeros((0, 2)),
              error={"code": "INFEASIBLE", "message": "Ipopt: Infeasible_Problem_Detected"})
    back = Plan.from_dict(json.loads(p.to_json()))
    assert back.status == "failed" and not back.solved and back.error["code"] == "INFEASIBLE"


def test_save_is_atomic(tmp_path):
    p = _plan()
    target = tmp_path / "plan.json"
    for _ in range(3):
        p.save(target)
    assert sorted(os.listdir(tmp_path)) == ["plan.json"], "no temporary files left behind"
    # a write that fails half-way (an object json cannot serialise): the old file survives
    # intact and the temporary file is removed
    before = target.read_text()
    with pytest.raises(TypeError):
        write_json_atomic(target, {"x": object()})
    assert target.read_text() == before
    assert sorted(os.listdir(tmp_path)) == ["plan.json"]


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_save_follows_the_umask(tmp_path, umask):
    """A saved plan gets the mode ``open(path, "w")`` would give under the same umask
    (0644 with the usual 022), not the temporary file's private 0600."""
    old = os.umask(umask)
    try:
        path = _plan().save(tmp_path / f"plan-{umask:o}.json")
        with open(tmp_path / "plain.txt", "w") as f:
            f.write("x")
    finally:
        os.umask(old)
    mode = os.stat(path).st_mode & 0o777
    assert mode == 0o666 & ~umask
    assert mode == os.stat(tmp_path / "plain.txt").st_mode & 0o777


def test_concurrent_reader_never_sees_partial_file(tmp_path):
    """Readers racing a writer always parse a complete plan (old or new)."""
    target = tmp_path / "plan.json"
    big = _plan(t=np.linspace(0, 1, 2001), q=np.zeros((2001, NJ)), qd=np.zeros((2001, NJ)),
                base=np.zeros((2001, 3)), ee=np.zeros((2001, 2)))
    big.save(target)
    stop = threading.Event()
    bad = []

    def reader():
        while not stop.is_set():
            try:
                json.loads(target.read_text())
            except json.JSONDecodeError as exc:      # a torn read
                bad.append(str(exc))

    th = threading.Thread(target=reader)
    th.start()
    try:
        for _ in range(20):
            big.save(target)
    finally:
        stop.set()
        th.join()
    assert not bad
    assert sorted(os.listdir(tmp_path)) == ["plan.json"]


def _good() -> dict:
    return json.loads(_plan().to_json())


def _expect(d, field):
    with pytest.raises(PlanFileError) as ei:
        Plan.from_dict(d)
    assert ei.value.field == field, str(ei.value)
    assert ei.value.to_dict()["code"] == "INVALID_REQUEST"
    return ei.value


def test_rejects_wrong_schema():
    d = _good()
    d["schema"] = "ffplan/plan@0"
    e = _expect(d, "schema")
    assert "ffplan/plan@1" in str(e)
    with pytest.raises(PlanFileError):
        Plan.from_dict([1, 2, 3])


@pytest.mark.parametrize("key", REQUIRED[1:])
def test_rejects_missing_field(key):
    d = _good()
    del d[key]
    e = _expect(d, key)
    assert key in str(e)


def test_rejects_bad_status():
    d = _good()
    d["status"] = "done"
    _expect(d, "status")


@pytest.mark.parametrize("key, bad", [
    ("q", lambda d: [row[:2] for row in d["q"]]),              # wrong number of joints
    ("qd", lambda d: d["qd"][:-1]),                            # one knot short
    ("q", lambda d: [[1, 2, 3], [1, 2]] + d["q"][2:]),          # ragged
    ("t", lambda d: [[x] for x in d["t"]]),                    # 2-D time
    ("base", lambda d: [row[:2] for row in d["base"]]),        # base pose of size 2
    ("base", lambda d: d["base"][:-1]),                        # one knot short
    ("ee", lambda d: [row + [0, 0] for row in d["ee"]]),        # ee of size 4
    ("t", lambda d: "abc"),                                    # not numeric
    ("joint_names", lambda d: 3),                              # not a list
])
def test_rejects_bad_shapes(key, bad):
    d = _good()
    d[key] = bad(copy.deepcopy(d))
    _expect(d, key)


@pytest.mark.parametrize("key, value", [("metrics", [1, 2]), ("verification", "yes"), ("robot", "planar3")])
def test_rejects_non_object_fields(key, value):
    d = _good()
    d[key] = value
    _expect(d, key)


def test_load_errors(tmp_path):
    with pytest.raises(PlanFileError) as ei:
        Plan.load(tmp_path / "none.json")
    assert ei.value.field == "path"
    p = tmp_path / "junk.json"
    p.write_text("{not json")
    with pytest.raises(PlanFileError) as ei:
        Plan.load(p)
    assert ei.value.field == "path" and "not JSON" in str(ei.value)


def test_load_validate_checks_the_schema(tmp_path):
    """``Plan.load(path, validate=True)`` adds the JSON Schema to from_dict's checks."""
    d = _good()
    d["verification"] = {"max_ee_dev_m": 1e-10, "max_attitude_dev_rad": 1e-10, "passed": True}
    p = tmp_path / "p.json"
    p.write_text(json.dumps(d))
    assert Plan.load(p, validate=True).solved
    d["metrics"]["ipopt_status"] = 3                       # from_dict does not look at metric types
    p.write_text(json.dumps(d))
    assert Plan.load(p).metrics["ipopt_status"] == 3
    with pytest.raises(PlanFileError) as ei:
        Plan.load(p, validate=True)
    assert ei.value.field == "metrics.ipopt_status" and "ffplan/plan@1" in str(ei.value)


def test_load_rejects_non_utf8(tmp_path):
    p = tmp_path / "bin.json"
    p.write_bytes(b"\xff\xfe{}")
    with pytest.raises(PlanFileError) as ei:
        Plan.load(p)
    assert ei.value.field == "path" and "UTF-8" in str(ei.value)


def test_json_safe():
    x = json_safe({"a": np.arange(3), 1: np.float32(np.inf), "b": (np.int64(2), np.bool_(False))})
    assert x == {"a": [0, 1, 2], "1": None, "b": [2, False]}
    json.dumps(x, allow_nan=False)
