"""Names and default weights of the OCP's cost terms (dependency-free).

The problem layer validates ``objective.weights`` against :data:`WEIGHT_KEYS`
and the OCP layer (:mod:`ffplan.planner.ocp.terms`) builds one term per name;
both read this table, so it imports nothing beyond the standard library and
sits below every other layer.

Adding a cost term: add its name to :data:`WEIGHT_KEYS` (at the end, since the
order is the layout of the weight parameter vector) and its builder to
:data:`ffplan.planner.ocp.terms.COST_REGISTRY`.
"""

__all__ = ["WEIGHT_KEYS", "DEFAULT_WEIGHTS", "OBJECTIVE_TYPES"]

# Cost weight names, in the order of the NLP's weight parameter vector.
WEIGHT_KEYS = ("effort", "fuel", "attitude", "time", "rate")

# Default cost weights by objective type; the problem's weights override them key by key.
DEFAULT_WEIGHTS = {
    "effort": {"effort": 1.0},
    "fuel": {"fuel": 1.0, "effort": 1e-4},
    "attitude": {"attitude": 1.0, "effort": 1e-3},
    "time": {"time": 1.0, "effort": 1e-3},
}

# Objective types (the keys of DEFAULT_WEIGHTS).
OBJECTIVE_TYPES = tuple(DEFAULT_WEIGHTS)
