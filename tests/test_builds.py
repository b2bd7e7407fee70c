"""ffplan.planner.planning.builds: one built NLP per structure, reused by requests of that shape."""
from __future__ import annotations

import threading
from types import SimpleNamespace

from ffplan.planner.ocp.blocks import BlocksCache
from ffplan.planner.ocp.structure import build_ocp
from ffplan.planner.planning.builds import BuildCache
from ffplan.planner.problem.loading import load_problem


def test_one_build_per_structure_and_thread_safe():
    cache = BuildCache(BlocksCache())
    a = build_ocp(load_problem("planar3-reach"), sigma=False)
    b = build_ocp(load_problem("planar3-reach", {"goal": {"ee_position": [0.4, 0.4]},
                                                 "horizon": {"duration": {"guess": 2.5}}}),
                  sigma=False)
    assert a.structure == b.structure and a.structure not in cache
    out = []
    th = [threading.Thread(target=lambda o=o: out.append(cache.get(o))) for o in (a, b, a)]
    for t in th:
        t.start()
    for t in th:
        t.join()
    built = {id(x[0]) for x in out}
    assert len(built) == 1 and sorted(x[1] for x in out) == [False, False, True]
    assert cache.count == 1 and len(cache) == 1 and a.structure in cache
    bt, fresh = cache.get(a)
    assert not fresh and bt.structure == a.structure
    assert len({id(bt.solver), id(bt.warm_solver), id(bt.resolve_solver)}) == 3 and bt.total_time_s > 0
    assert bt.resolve_solver.options["ipopt.warm_start_init_point"] == "yes"
    assert bt.transcription.nx > 0 and bt.transcription.ng > 0
    # the filter-only solver: built once on first use, from four threads; Ipopt's own line search
    fs = []
    th = [threading.Thread(target=lambda: fs.append(bt.filter_solver())) for _ in range(4)]
    for t in th:
        t.start()
    for t in th:
        t.join()
    assert len({id(f) for f in fs}) == 1 and fs[0] not in (bt.solver, bt.warm_solver, bt.resolve_solver)
    assert "ipopt.accept_after_max_steps" not in fs[0].options
    assert bt.solver.options["ipopt.accept_after_max_steps"] == 1
    assert fs[0].options["ipopt.expect_infeasible_problem"] == "yes"      # otherwise the cold solver's
    cache.clear()
    assert len(cache) == 0 and cache.count == 1 and a.structure not in cache


def test_the_cache_is_bounded_least_recently_used_first_out(monkeypatch):
    """Distinct structures beyond ``maxsize`` evict the least recently used one (the build
    itself is stubbed: only the bookkeeping is under test)."""
    from ffplan.planner.planning import builds
    def stub(ocp, blocks=None):
        return SimpleNamespace(structure=ocp.structure, transcription=SimpleNamespace(nx=1, ng=1, compile_parts=None),
                               total_time_s=0.0)
    monkeypatch.setattr(builds, "build_nlp", stub)
    cache = BuildCache(BlocksCache(), maxsize=2)
    ocps = [build_ocp(load_problem("planar3-reach", {"horizon": {"intervals": n}}), sigma=False)
            for n in (10, 11, 12)]
    s10, s11, s12 = (o.structure for o in ocps)
    assert cache.get(ocps[0])[1] and cache.get(ocps[1])[1]
    assert not cache.get(ocps[0])[1]                 # 10 is now the most recently used
    assert cache.get(ocps[2])[1]                     # evicts 11, not 10
    assert len(cache) == 2 and s10 in cache and s12 in cache and s11 not in cache
    assert cache.evicted == 1 and cache.count == 3
    assert cache.get(ocps[1])[1] and cache.count == 4   # rebuilt after its eviction
