"""ffplan.planner.costs: the dependency-free table of cost names and default weights."""
from __future__ import annotations

import ast
import inspect
import sys

from ffplan.planner import costs


def test_table_is_consistent():
    assert costs.WEIGHT_KEYS == ("effort", "fuel", "attitude", "time", "rate")   # the p layout
    assert costs.OBJECTIVE_TYPES == tuple(costs.DEFAULT_WEIGHTS)
    for otype, w in costs.DEFAULT_WEIGHTS.items():
        assert set(w) <= set(costs.WEIGHT_KEYS) and all(v >= 0 for v in w.values()), otype
        assert w[otype] == 1.0              # each objective type weights its own term


def test_imports_only_the_standard_library():
    tree = ast.parse(inspect.getsource(costs))
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    names += [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level == 0]
    assert all(m.split(".")[0] in sys.stdlib_module_names or m == "__future__" for m in names), names
