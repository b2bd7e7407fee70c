"""Bad values in every field of every shipped problem: typed refusals, never INTERNAL.

Property-style and seeded: for each shipped problem (``ffplan.list_problems()``) every key its
TOML table has or its sections allow (:data:`ffplan.planner.problem.validation.SCHEMA`), every
element of its number lists and every obstacle key gets values drawn from two catalogues:

* ``ABSURD``: values no field accepts (NaN, infinities, 1e300, a 400-digit integer, None, junk
  tables, nested lists, nesting beyond the depth limit, plus ``True`` / a junk string where the
  field is not a boolean / free string).  Each must be refused with a typed
  :class:`~ffplan.planner.errors.FFPlanError` whose code is not INTERNAL and whose ``field`` is
  in the section that was changed;
* ``EDGE``: values some fields accept (5e-324, -1, 0, [], "", 2**63).  Each is accepted or
  refused with a typed error naming a field.

Only the validation runs (``load_problem``: nothing is built or solved).  A few of the same
values go through ``ffplan plan`` (exit 2, one line, no traceback) and through a real node.
"""
from __future__ import annotations

import copy
import math
import random
import subprocess
import sys
import time

import pytest

import ffplan
from ffplan.planner.errors import FFPlanError
from ffplan.planner.model.robot import PROBLEMS_DIR
from ffplan.planner.problem import validation as V
from ffplan.planner.problem.loading import MAX_TABLE_DEPTH, load_problem, read_toml
from ffplan.service import protocol as P
from test_server import ask_plan, real_node  # noqa: F401 - real_node is a fixture
from zenoh_util import REPO, child_env

SEED = 15
ABSURD_PER_FIELD = 5        # absurd values drawn per field (of len(ABSURD))
EDGE_PER_FIELD = 2          # edge values drawn per field
REFUSAL_BUDGET_S = 0.5      # [s] one refusal of an absurd size, in process (ms when the machine is idle)
CLI_TIMEOUT_S = 120.0       # [s] one `ffplan plan` child (imports included)


def deep(depth: int):
    """A list nested ``depth`` levels."""
    v: list = []
    for _ in range(depth):
        v = [v]
    return v


ABSURD = [math.nan, math.inf, -math.inf, 1e300, -1e300, 10**400, None,
          {"junk": [1, {"b": None}]}, [[["x"]]], ["x", math.nan], deep(MAX_TABLE_DEPTH + 8)]
EDGE = [5e-324, -1.0, 0, [], "", 2**63]
FREE_STRINGS = {"name", "description"}          # any string is valid there
BOOLEANS = {"horizon.free_time", "limits.joint", "limits.piw", "solver.warm_start", "solver.diagnose",
            "limits.body_clearance_m"}   # (a distance, or true / false)


def shipped() -> list[str]:
    return [n for n, _ in ffplan.list_problems()]


def raw_table(name: str) -> dict:
    raw = read_toml(PROBLEMS_DIR / f"{name}.toml")
    raw.setdefault("name", name)
    return raw


def fields(raw: dict) -> list[tuple]:
    """Every field of a problem table as a path of keys / indices."""
    out = [(k,) for k in V.SCHEMA]
    for sec, keys in V.SCHEMA.items():
        out += [(sec, k) for k in keys or ()]
    for sec, v in raw.items():
        for k, x in (v.items() if isinstance(v, dict) else ()):
            if isinstance(x, dict):
                out += [(sec, k, kk) for kk in (*x, *V.DURATION_RANGE_KEYS) if (sec, k, kk) not in out]
            if isinstance(x, list):
                out += [(sec, k, i) for i in range(len(x))]
    for i, o in enumerate(raw.get("obstacles", [])):
        out += [("obstacles", i)] + [("obstacles", i, k) for k in o]
        out += [("obstacles", i, k, j) for k, x in o.items() if isinstance(x, list) for j in range(len(x))]
    return list(dict.fromkeys(out))


def with_value(raw: dict, path: tuple, value) -> dict:
    """A copy of ``raw`` with ``path`` set to ``value`` (missing tables created)."""
    out = copy.deepcopy(raw)
    d = out
    for p in path[:-1]:
        if isinstance(d, dict) and not isinstance(d.get(p), (dict, list)):
            d[p] = {}
        d = d[p]
    d[path[-1]] = value
    return out


def dotted(path: tuple) -> str:
    return "".join(f"[{p}]" if isinstance(p, int) else (f".{p}" if i else p) for i, p in enumerate(path))


def absurd_for(path: tuple) -> list:
    name = dotted(path)
    extra = ([] if name in BOOLEANS else [True]) + ([] if name in FREE_STRINGS else ["zz\x00junk"])
    return ABSURD + extra


def outcome(raw: dict):
    """None when the table validates, else the exception it raised."""
    try:
        load_problem(raw)
    except Exception as exc:   # noqa: BLE001 - the test classifies every exception
        return exc
    return None


def check_typed(exc, where: str) -> FFPlanError:
    assert isinstance(exc, FFPlanError), f"{where}: {type(exc).__name__}: {exc}"
    assert exc.code != "INTERNAL", f"{where}: {exc}"
    assert isinstance(exc.field, str) and exc.field, f"{where}: no field in {exc}"
    return exc


@pytest.mark.parametrize("name", shipped())
def test_generated_bad_values_in_every_field_are_typed_refusals(name):
    rng = random.Random(f"{SEED}-{name}")
    raw = raw_table(name)
    load_problem(raw)                                  # the shipped table itself is valid
    paths = fields(raw)
    assert len(paths) > len(V.SCHEMA) + 20             # the sections' keys and the list elements
    refused_edges = 0
    for path in paths:
        root = str(path[0])
        for value in rng.sample(absurd_for(path), ABSURD_PER_FIELD):
            where = f"{name}: {dotted(path)} = {str(value)[:40]}"
            exc = outcome(with_value(raw, path, value))
            assert exc is not None, f"{where} was accepted"
            exc = check_typed(exc, where)
            assert exc.field.split(".")[0].split("[")[0] in (root, "problem", "overrides"), (where, exc.field)
        for value in rng.sample(EDGE, EDGE_PER_FIELD):
            exc = outcome(with_value(raw, path, value))
            if exc is not None:
                check_typed(exc, f"{name}: {dotted(path)} = {value!r}")
                refused_edges += 1
    assert refused_edges > 0


@pytest.mark.parametrize("name", shipped())
def test_unknown_keys_in_every_table_name_the_key(name):
    raw = raw_table(name)
    for sec in [None, *[s for s, keys in V.SCHEMA.items() if keys]]:
        bad = with_value(raw, (sec, "bogus_key") if sec else ("bogus_key",), 1)
        exc = check_typed(outcome(bad), f"{name}: {sec}.bogus_key")
        assert exc.field == (f"{sec}.bogus_key" if sec else "bogus_key")


@pytest.mark.parametrize("overrides, field", [
    ({"horizon": {"intervals": 10_000_000}}, "horizon.intervals"),
    ({"horizon": {"duration": 1e300}}, "horizon.duration"),
    ({"horizon": {"duration": 5e-324}}, "horizon.duration"),
    ({"horizon": {"duration": {"min": 1.0, "max": 1e308}}}, "horizon.duration.max"),
    ({"obstacles": [{"type": "sphere", "center": [5.0 + 0.01 * i, 5.0], "radius": 0.001}
                    for i in range(3500)]}, "obstacles"),
    ({"obstacles": [{"type": "sphere", "center": [5.0 + 0.1 * i, 5.0], "radius": 0.01}
                    for i in range(V.MAX_OBSTACLES)], "horizon": {"intervals": 40}}, "obstacles"),
    ({"solver": {"max_iter": 10**12}}, "solver.max_iter"),
    ({"solver": {"time_budget_s": 1e9}}, "solver.time_budget_s"),
    ({"solver": {"nlpsol": "fatrop"}}, "solver.nlpsol"),
    ({"start": deep(10_000)}, "overrides"),
])
def test_absurd_sizes_are_refused_at_once_with_the_allowed_range(overrides, field):
    t0 = time.perf_counter()
    with pytest.raises(FFPlanError) as ei:
        load_problem("planar3-reach", overrides)
    dt = time.perf_counter() - t0
    exc = ei.value
    assert exc.code == "INVALID_PROBLEM" and exc.field == field and exc.allowed, exc
    assert dt < REFUSAL_BUDGET_S, (field, dt)
    print(f"refused {field} in {dt * 1e3:.2f} ms: {exc.allowed}")


def test_the_limits_allow_the_shipped_sizes_and_their_edges():
    """The limits refuse only beyond them: the largest allowed sizes still validate."""
    p = load_problem("planar3-reach", {"horizon": {"intervals": V.MAX_INTERVALS,
                                                   "duration": {"min": V.DURATION_RANGE_S[0],
                                                                "max": V.DURATION_RANGE_S[1]}}})
    assert p.horizon.intervals == V.MAX_INTERVALS and p.horizon.max_duration == V.DURATION_RANGE_S[1]
    n = V.MAX_OBSTACLE_INTERVALS // 20
    p = load_problem("planar3-obstacle", {"obstacles": [
        {"type": "sphere", "center": [5.0 + 0.1 * i, 5.0], "radius": 0.01} for i in range(n)]})
    assert len(p.obstacles) == n and p.horizon.intervals * n == V.MAX_OBSTACLE_INTERVALS
    with pytest.raises(FFPlanError) as ei:
        load_problem("planar3-reach", {"horizon": {"intervals": V.MAX_INTERVALS + 1}})
    assert ei.value.allowed == f"an integer in [1, {V.MAX_INTERVALS}]"


# --- the same through the command line ------------------------------------------------------------
@pytest.mark.parametrize("sets", [
    ["horizon.duration=1e300"],
    ["solver.nlpsol=fatrop"],
    ["start.q=" + "[" * 5000 + "]" * 5000],
])
def test_cli_bad_values_one_line_exit_2(sets):
    args = [sys.executable, "-m", "ffplan.planner.cli.main", "plan", "planar3-reach"]
    for s in sets:
        args += ["--set", s]
    r = subprocess.run(args, capture_output=True, text=True, timeout=CLI_TIMEOUT_S, env=child_env(),
                       cwd=str(REPO))
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "error INVALID_PROBLEM" in lines[0], r.stderr[-2000:]


# --- and through a real node ------------------------------------------------------------------------
def test_service_answers_absurd_values_with_typed_errors(real_node):  # noqa: F811 - the fixture
    for ov, field in [({"horizon": {"duration": 1e300}}, "horizon.duration"),
                      ({"horizon": {"intervals": 10_000_000}}, "horizon.intervals"),
                      ({"solver": {"nlpsol": "fatrop"}}, "solver.nlpsol")]:
        replies, dt = ask_plan(real_node.session, "t-real", {"problem": "planar3-reach", "overrides": ov},
                               timeout=60)
        assert len(replies) == 1 and replies[0][0] == "err", replies
        err = P.parse_error_payload(replies[0][1])
        assert err["code"] == "INVALID_PROBLEM" and err["field"] == field, err
        print(f"service refused {field} in {dt * 1e3:.1f} ms")
    assert real_node.health()["restarts"] == 0
