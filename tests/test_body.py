"""ffplan.planner.model.body: the spacecraft body box, which segments keep clear of it, their distance
to it (against brute force), and the OCP's ``limits.body_clearance_m`` rows keeping a plan clear."""
from __future__ import annotations

import numpy as np
import pytest

from ffplan import plan
from ffplan.planner.errors import ProblemError
from ffplan.planner.model.body import base_box, body_clearance, body_segments, segments_in_base
from ffplan.planner.model.geometry import arm_segments
from ffplan.planner.model.robot import get_robot
from ffplan.planner.problem.loading import load_problem
from ffplan.planner.results.dense_check import dense_check

BRUTE_POINTS = 2001       # points per segment of the brute-force distance
BRUTE_TOL_M = 1e-3        # its resolution on segments up to ~1 m [m]
NODE_GAP_TOL_M = 0.01     # the OCP keeps the margin at Gauss nodes and knots; between them it may dip this much [m]
CROSSING_GOAL = [0.9, -0.3]   # planar3-edm: the plan without the rows passes through the body here
MARGIN_M = 0.05


def _brute(box, a, b) -> float:
    P = a + np.linspace(0, 1, BRUTE_POINTS)[:, None] * (b - a)
    L = (P - box.center) @ box.rotation
    return float(np.min(np.linalg.norm(np.maximum(np.abs(L) - box.size / 2, 0.0), axis=1)))


@pytest.mark.parametrize("name", ["planar3", "spatial6", "spatial7"])
def test_segments_attached_at_the_mount_are_exempt(name):
    r = get_robot(name)
    idx = body_segments(r)
    S = segments_in_base(r, np.linspace(-0.5, 0.5, r.n))
    assert 0 not in idx and len(idx) >= r.n - 2
    assert all(np.linalg.norm(S[j, 0] - S[0, 0]) > 1e-6 for j in idx)
    W = arm_segments(r, r.identity_base(), np.linspace(-0.5, 0.5, r.n))     # the same segments in W
    assert np.allclose(W, S[..., : r.ee_dim], atol=1e-12)


@pytest.mark.parametrize("name", ["planar3", "spatial7"])
def test_body_clearance_equals_brute_force(name):
    r = get_robot(name)
    box, idx = base_box(r), body_segments(r)
    rng = np.random.default_rng(5)
    seen_zero = seen_positive = False
    for _ in range(12):
        q = rng.uniform(r.lower, r.upper)
        S = segments_in_base(r, q)
        want = min(_brute(box, *S[j]) for j in idx)
        got = body_clearance(r, q)
        assert got <= want + 1e-12 and got >= want - BRUTE_TOL_M, (q, got, want)
        seen_zero |= got == 0.0
        seen_positive |= got > 0.05
    assert seen_positive


def test_a_start_inside_the_margin_is_refused():
    with pytest.raises(ProblemError) as e:
        load_problem("planar3-reach", {"limits": {"body_clearance_m": 0.02}})   # folded over the base
    assert e.value.field == "start.q"
    for bad in (2.0, 0.0, -0.1):        # 0 would ask for plans the dense check refuses (touching)
        with pytest.raises(ProblemError) as e:
            load_problem("spatial7-reach", {"limits": {"body_clearance_m": bad}})
        assert e.value.field == "limits.body_clearance_m"
    assert load_problem("spatial7-reach", {"limits": {"body_clearance_m": True}}).limits.body_clearance_m > 0
    assert load_problem("spatial7-reach").limits.body_clearance_m is None                 # off by default


def test_the_rows_keep_a_plan_out_of_the_body_and_the_dense_check_catches_one_that_is_not():
    r = get_robot("planar3")
    out, plans = {}, {}
    for lim in (False, MARGIN_M):
        over = {"goal": {"ee_position": CROSSING_GOAL}, "limits": {"body_clearance_m": lim}}
        p = plan("planar3-edm", over)
        assert p.status == "solved", p.error
        S = p.sample(np.linspace(0, p.t[-1], 40 * (len(p.t) - 1) + 1))     # another spacing than the check's
        out[lim], plans[lim] = min(body_clearance(r, q) for q in S.q), p
    assert out[False] == 0.0                                   # without the rows it passes through
    assert out[MARGIN_M] >= MARGIN_M - NODE_GAP_TOL_M, out
    v = plans[MARGIN_M].verification
    assert v["dense_passed"] and v["dense_min_body_clearance_m"] >= MARGIN_M - NODE_GAP_TOL_M
    assert plans[False].verification["dense_min_body_clearance_m"] is None      # off: not checked
    strict = load_problem("planar3-edm", {"goal": {"ee_position": CROSSING_GOAL},
                                          "limits": {"body_clearance_m": MARGIN_M}})
    rep = dense_check(plans[False], strict)                    # the crossing plan, checked with the rows on
    assert not rep.passed and rep.min_body_clearance_m == 0.0 and "body" in " ".join(rep.reasons)
