"""Smoke run of every benchmark in ``tests/bench`` with ``--quick``.

Speed is measured by the benchmarks, not here: this only checks that each one
runs to the end in a fresh process (exit code 0) and prints the figures it
promises (the labels below), so a broken benchmark is noticed in CI.  The
numbers themselves are not asserted: the machine is shared and noisy.
"""
import os
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent / "bench"
QUICK_TIMEOUT_S = 600   # per benchmark; the quick runs take 1-30 s here

# benchmark -> text its quick run must print
EXPECT = {
    "bench_twin.py": ["ratio twin/pinocchio"],
    "bench_peer.py": ["ffplan OCP", "crocoddyl FDDP", "replayed ee residual"],
    "bench_piw_cache.py": ["cold [s]", "cached, new process", "shipped [ms]", "first plan, fresh process"],
    "bench_analysis.py": ["in_piw", "analyze_workspace"],
    "bench_plan.py": ["planar3-reach", "cold: build", "warm start from the library", "outside the solve"],   # quick: planar3 only
    "bench_batch.py": ["1 worker", "2 workers", "speed-up 2 vs 1"],
    "bench_service.py": ["service overhead per request", "speed-up"],
    "bench_duration_range.py": ["planar3-reach:", "solved and replayed", "Ipopt iterations"],
    "bench_obstacle_sweep.py": ["/1 (", "plan wall time [s]"],
    "bench_body.py": ["dense check, body clearance", "planar3-edm, 2 seeded reachable goals"],
}


def test_every_benchmark_is_smoked():
    assert sorted(p.name for p in BENCH.glob("bench_*.py")) == sorted(EXPECT)


@pytest.mark.parametrize("name", sorted(EXPECT))
def test_benchmark_quick_run(name, tmp_path):
    env = dict(os.environ)
    env.setdefault("FFPLAN_CACHE_DIR", str(tmp_path / "cache"))
    env["FFPLAN_PEER_PYTHON"] = env.get("FFPLAN_PEER_PYTHON", str(tmp_path / "no-peer-python"))
    out = subprocess.run([sys.executable, str(BENCH / name), "--quick"], capture_output=True, text=True,
                         timeout=QUICK_TIMEOUT_S, cwd=BENCH.parents[1], env=env)
    text = out.stdout + out.stderr
    assert out.returncode == 0, f"{name} --quick exited {out.returncode}:\n{text[-3000:]}"
    for label in EXPECT[name]:
        assert label in text, f"{name} --quick did not print {label!r}:\n{text[-3000:]}"
    print(f"\n--- {name} --quick\n{out.stdout[-1500:]}")
