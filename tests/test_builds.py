"""ffplan.planner.planning.builds: one built NLP per structure, reused by requests of that shape."""
from __future__ import annotations

import threading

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
    assert bt.solver is not bt.warm_solver and bt.total_time_s > 0
    assert bt.transcription.nx > 0 and bt.transcription.ng > 0
    cache.clear()
    assert len(cache) == 0 and cache.count == 1 and a.structure not in cache
