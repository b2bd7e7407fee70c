"""The registry of the OCP's terms: every cost, constraint and variable bound, by name.

This is the one place a term is added to the OCP.  A new **cost** needs its
name and default weights in :mod:`ffplan.planner.costs` (the dependency-free
table the problem layer validates ``objective.weights`` against) and its
builder here in :data:`COST_REGISTRY`; the two are checked against each other
when this module is imported.  A new **constraint** is a
:class:`~ffplan.planner.ocp.term.Constraint` in :data:`CONSTRAINT_REGISTRY`,
a new **bound** a :class:`~ffplan.planner.ocp.term.VariableBounds` in
:data:`BOUNDS_REGISTRY`; each says when a structure has it (``active``).

Order matters: interval constraint groups are stacked in registry order (the
rows of one interval's function), variable bounds are applied in registry
order (the start state overrides the joint limits at the first knot), and the
interval costs are the columns of the cost weights in registry order.
"""
from __future__ import annotations

from dataclasses import dataclass

from ffplan.planner.costs import DEFAULT_WEIGHTS, WEIGHT_KEYS
from ffplan.planner.errors import FFPlanError
from ffplan.planner.ocp import boundary_terms as bt
from ffplan.planner.ocp import cost_terms as ct
from ffplan.planner.ocp import dynamics_terms as dt
from ffplan.planner.ocp import limit_terms as lt
from ffplan.planner.ocp import path_terms as pt
from ffplan.planner.ocp.structure import OCPStructure
from ffplan.planner.ocp.term import (
    DURATION,
    INTERVAL,
    TERMINAL,
    Constraint,
    CostTerm,
    VariableBounds,
)

__all__ = ["COST_REGISTRY", "CONSTRAINT_REGISTRY", "BOUNDS_REGISTRY", "COST_TERMS",
           "WEIGHT_KEYS", "DEFAULT_WEIGHTS", "TermSet", "for_structure", "from_names",
           "default_weight"]


def _registry(*items) -> dict:
    return {t.name: t for t in items}


# cost terms by weight name (interval costs in the order of the interval cost vector)
COST_REGISTRY: dict[str, CostTerm] = _registry(
    ct.Effort(), ct.RateCost(), ct.AttitudeDisturbance(), ct.FuelCost(), ct.TimeCost())

# constraint groups by name: the interval ones in row order, then the terminal ones
CONSTRAINT_REGISTRY: dict[str, Constraint] = _registry(
    dt.JointContinuity(), dt.RateContinuity(), dt.MomentumResidual(), dt.NodeJoints(),
    dt.NodeOmega(), dt.AttitudeStep(), pt.FuelSlack(), pt.TorqueLimits(), pt.SigmaMargin(),
    pt.PIWBand(), pt.ObstacleClearance(), pt.BodyClearance(), lt.JointRangeBetweenKnots(),
    bt.GoalPosition(), bt.GoalAttitude(), bt.GoalOrientation())

# variable bounds, applied in this order
BOUNDS_REGISTRY: dict[str, VariableBounds] = _registry(
    bt.JointLimits(), bt.RateLimits(), bt.StartState(), bt.RestEnd(), bt.UnitQuaternionBox(),
    bt.SlackSign(), bt.DurationBounds())

# the interval cost terms, in the order of the interval cost vector
COST_TERMS = tuple(k for k, t in COST_REGISTRY.items() if t.stage == INTERVAL)


def _check_registry() -> None:
    """Every weight name has exactly one cost builder and every builder a weight name."""
    if set(COST_REGISTRY) != set(WEIGHT_KEYS):
        raise FFPlanError("the cost registry and ffplan.planner.costs.WEIGHT_KEYS disagree",
                          field="COST_REGISTRY", value=sorted(COST_REGISTRY),
                          allowed=sorted(WEIGHT_KEYS))
    unknown = {k for w in DEFAULT_WEIGHTS.values() for k in w} - set(WEIGHT_KEYS)
    if unknown:
        raise FFPlanError("DEFAULT_WEIGHTS names unknown cost terms", field="DEFAULT_WEIGHTS",
                          value=sorted(unknown), allowed=sorted(WEIGHT_KEYS))


_check_registry()


def default_weight(name: str, objective_type: str) -> float:
    """The default weight of cost ``name`` for an objective type (0 when it has none)."""
    return float(DEFAULT_WEIGHTS[objective_type].get(name, 0.0))


@dataclass(frozen=True)
class TermSet:
    """The terms of one NLP, in registry order.

    Attributes:
        costs: interval cost terms (the interval cost vector's entries).
        duration_costs: costs ``weight * T``.
        interval: interval constraint groups (rows of one interval).
        terminal: terminal constraint groups.
        bounds: variable bounds.
    """

    costs: tuple
    duration_costs: tuple
    interval: tuple
    terminal: tuple
    bounds: tuple

    @property
    def cost_names(self) -> tuple[str, ...]:
        """Names of the interval costs, in the order of the interval cost vector."""
        return tuple(t.name for t in self.costs)

    def constraint(self, name: str) -> Constraint:
        """The constraint group of a name."""
        for t in self.interval + self.terminal:
            if t.name == name:
                return t
        raise FFPlanError(f"no constraint group {name!r} in this NLP", field="constraint",
                          value=name, allowed=[t.name for t in self.interval + self.terminal])


def _pick(registry: dict, names, kind: str) -> list:
    names = list(names)
    unknown = [k for k in names if k not in registry]
    if unknown:
        raise FFPlanError(f"unknown OCP {kind} term", field=f"terms.{kind}", value=unknown,
                          allowed=list(registry))
    return [t for k, t in registry.items() if k in names]


def from_names(costs=(), constraints=(), bounds=()) -> TermSet:
    """A :class:`TermSet` of the named cost, constraint and bound terms (registry names; a
    cost and a constraint may share a name, e.g. ``fuel``), kept in registry order.

    Raises:
        FFPlanError: a name is not in its registry.
    """
    cs = _pick(COST_REGISTRY, costs, "cost")
    cons = _pick(CONSTRAINT_REGISTRY, constraints, "constraint")
    return TermSet(costs=tuple(t for t in cs if t.stage == INTERVAL),
                   duration_costs=tuple(t for t in cs if t.stage == DURATION),
                   interval=tuple(t for t in cons if t.stage == INTERVAL),
                   terminal=tuple(t for t in cons if t.stage == TERMINAL),
                   bounds=tuple(_pick(BOUNDS_REGISTRY, bounds, "bounds")))


def for_structure(s: OCPStructure) -> TermSet:
    """Every registered term active in a structure."""
    def active(reg):
        return [k for k, t in reg.items() if t.active(s)]

    return from_names(active(COST_REGISTRY), active(CONSTRAINT_REGISTRY), active(BOUNDS_REGISTRY))
