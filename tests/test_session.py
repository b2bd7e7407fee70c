"""ffplan.planner.planning.session: the Planner holds the process caches; the default session
serves ``plan()``, and two sessions share no built NLP, no library solution, no PIW memo."""
from __future__ import annotations

from ffplan.planner.analysis.piw_cache import default_cache
from ffplan.planner.ocp.blocks import DEFAULT_BLOCKS_CACHE
from ffplan.planner.planning.session import Planner, plan

BUDGET_S = 120.0           # generous wall-time budget: seeds take seconds on a loaded 2-core box
GOAL_A = [0.42, 0.33]      # planar3-reach goals in the start's PIW interval [m]
GOAL_B = [0.40, 0.40]


def test_default_session_serves_plan_and_shares_the_layer_caches():
    d = Planner.default()
    assert Planner.default() is d
    assert d.blocks is DEFAULT_BLOCKS_CACHE and d.piw is default_cache()
    fresh = Planner()
    assert fresh.blocks is not d.blocks and fresh.piw is not d.piw
    assert fresh.builds.blocks is fresh.blocks


def test_second_plan_of_the_same_shape_does_not_rebuild():
    d = Planner.default()
    plan("planar3-reach", time_budget_s=BUDGET_S)
    n = d.builds.count
    p = plan("planar3-reach", {"goal": {"ee_position": GOAL_B}}, time_budget_s=BUDGET_S)
    assert d.builds.count == n
    assert p.extra["built_now"] is False
    # another shape builds once, then is cached too
    q = plan("planar3-reach", {"horizon": {"intervals": 16}}, time_budget_s=BUDGET_S)
    assert q.extra["built_now"] is True and d.builds.count == n + 1
    q2 = plan("planar3-reach", {"horizon": {"intervals": 16}, "goal": {"ee_position": GOAL_B}},
              time_budget_s=BUDGET_S)
    assert q2.extra["built_now"] is False and d.builds.count == n + 1


def test_two_sessions_do_not_share_caches():
    a, b = Planner(), Planner()
    pa = a.plan("planar3-reach", {"goal": {"ee_position": GOAL_A}}, time_budget_s=BUDGET_S)
    assert pa.solved, pa.error
    assert pa.extra["built_now"] is True and a.builds.count == 1 and a.library.size() == 1
    assert b.builds.count == 0 and len(b.builds) == 0 and b.library.size() == 0
    assert a.piw.memo and not b.piw.memo                # the seed's PIW analysis, in a's cache
    # the same request in b builds its own NLP and finds no library solution to start from
    pb = b.plan("planar3-reach", {"goal": {"ee_position": GOAL_B}}, time_budget_s=BUDGET_S)
    assert pb.solved, pb.error
    assert pb.extra["built_now"] is True and pb.metrics["guess"] != "warm"
    # while a, which has one, warm-starts from it and builds nothing
    pa2 = a.plan("planar3-reach", {"goal": {"ee_position": GOAL_B}}, time_budget_s=BUDGET_S)
    assert pa2.extra["built_now"] is False and pa2.metrics["guess"] == "warm"
    assert a.builds.count == 1 and b.builds.count == 1
    a.clear()
    assert len(a.builds) == 0 and a.library.size() == 0 and b.library.size() == 1
