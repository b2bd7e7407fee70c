"""ffplan.planner.ocp.terms: the registry of cost / constraint / bound terms, its agreement with
ffplan.planner.costs, the selection by structure and by name, and a transcription from named terms."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from ffplan.planner import costs
from ffplan.planner.errors import FFPlanError
from ffplan.planner.ocp import gauss, terms
from ffplan.planner.ocp.blocks import get_blocks
from ffplan.planner.ocp.structure import build_ocp
from ffplan.planner.ocp.term import DURATION, INTERVAL, TERMINAL
from ffplan.planner.problem.loading import load_problem


def test_registry_matches_the_weight_table():
    assert set(terms.COST_REGISTRY) == set(costs.WEIGHT_KEYS)
    assert terms.WEIGHT_KEYS is costs.WEIGHT_KEYS and terms.DEFAULT_WEIGHTS is costs.DEFAULT_WEIGHTS
    assert terms.COST_TERMS == ("effort", "rate", "attitude", "fuel")
    assert terms.COST_REGISTRY["time"].stage == DURATION
    assert all(t.stage == INTERVAL for k, t in terms.COST_REGISTRY.items() if k != "time")
    assert terms.default_weight("effort", "time") == costs.DEFAULT_WEIGHTS["time"]["effort"]
    assert terms.default_weight("fuel", "effort") == 0.0
    names = {t.name for t in terms.CONSTRAINT_REGISTRY.values()}
    assert len(names) == len(terms.CONSTRAINT_REGISTRY)          # one name, one group
    assert {k for k, t in terms.CONSTRAINT_REGISTRY.items() if t.stage == TERMINAL} == \
        {"goal_ee", "goal_att", "goal_eerot"}


FF = ("effort", "rate", "attitude")
DYN = {"dyn_q", "dyn_qd", "goal_ee"}


@pytest.mark.parametrize("name,cost,cons", [
    ("planar3-reach", FF, DYN | {"attitude", "goal_att"}),
    ("planar3-edm", ("effort", "rate", "fuel"), DYN | {"fuel"}),
    ("planar3-time", FF, DYN | {"attitude", "torque"}),
    ("planar3-obstacle", FF, DYN | {"attitude", "obstacles"}),
])
def test_for_structure_selects_the_active_terms(name, cost, cons):
    s = build_ocp(load_problem(name), sigma=False).structure
    ts = terms.for_structure(s)
    assert ts.cost_names == cost
    got = {t.name for t in ts.interval + ts.terminal}
    assert cons <= got and "sigma" not in got
    assert ("time" in {t.name for t in ts.duration_costs}) == s.free_time
    assert {"joint_limits", "rate_limits", "start", "rest_end"} <= {b.name for b in ts.bounds}
    assert terms.for_structure(build_ocp(load_problem(name), sigma=True).structure).constraint("sigma")


def test_unknown_names_are_typed_errors():
    with pytest.raises(FFPlanError) as ei:
        terms.from_names(costs=["effort", "jerk"])
    assert ei.value.field == "terms.cost" and ei.value.value == ["jerk"]
    with pytest.raises(FFPlanError) as ei:
        terms.from_names(constraints=["dyn_q"]).constraint("goal_ee")
    assert ei.value.field == "constraint"


def test_a_transcription_from_named_terms():
    """Dropping cost terms by name drops them from the objective and nothing else."""
    ocp = build_ocp(load_problem("planar3-reach", {"horizon": {"duration": 2.0}}), sigma=False)
    s, blocks = ocp.structure, get_blocks(ocp.robot)
    full = terms.for_structure(s)
    only = terms.from_names(costs=["effort"],
                            constraints=[t.name for t in full.interval + full.terminal],
                            bounds=[b.name for b in full.bounds])
    a, b = gauss.transcribe(s, blocks), gauss.transcribe(s, blocks, only)
    assert (a.nx, a.ng) == (b.nx, b.ng) and b.cost_names == ("effort",)
    x = np.random.default_rng(2).normal(scale=0.3, size=a.nx)
    fa = float(ca.Function("f", [a.x, a.p], [a.f])(x, ocp.p))
    fb = float(ca.Function("f", [b.x, b.p], [b.f])(x, ocp.p))
    w = dict(zip(costs.WEIGHT_KEYS, ocp.p[ocp.layout["w"]]))
    ca_ = np.asarray(a.cost_terms(x, ocp.p)).ravel()
    assert abs(fb - w["effort"] * ca_[0]) < 1e-12 and abs(fa - fb - w["rate"] * ca_[1]
                                                         - w["attitude"] * ca_[2]) < 1e-12
    # the assembled gradient of the reduced NLP is its own
    _, gb = b.grad_f(x, ocp.p)
    ref = ca.Function("g", [b.x, b.p], [ca.gradient(b.f, b.x)])(x, ocp.p)
    assert np.abs(np.asarray(gb - ref)).max() < 1e-12
