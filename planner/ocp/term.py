"""The interface of the OCP's terms: constraints, costs and variable bounds.

A term is one named piece of the OCP (crocoddyl's cost / constraint models,
rockit's ``add_objective`` / ``subject_to``): it says when it is part of a
structure (:meth:`active`) and emits its expressions on the symbols of one
interval (or of the terminal knot) that the transcription scheme hands it.  The
scheme stacks the interval expressions of every active term into one SX
function of one interval, from which the assembled Hessian, Jacobian and
gradient of the NLP are built (:mod:`ffplan.planner.ocp.assembly`).

What a term reads from its context (:class:`ffplan.planner.ocp.gauss.Interval` /
:class:`ffplan.planner.ocp.gauss.Terminal`): the structure ``s``, the robot's
``blocks``, the parameter layout ``lay`` and symbols ``p``; the knot states
``q, qd, att`` (start) and ``q1, qd1, att1`` (end), the control ``u``, the
interval length ``h``, the interval's other variables (``node_vars``,
``lifted_rates``, ``slacks``; None when absent); and the scheme's
discretisation: ``at(tau)`` (the exact joint path), ``node_states`` /
``node_joints`` and the base-rate node omegas ``omegas``, the Gauss nodes /
weights, ``attitude_end()`` and ``omega_sq_integral()``.  A terminal context
has ``qN``, ``attN``, and every context ``c0``, ``base0``, ``base_rot0``.

The registry of every term is :mod:`ffplan.planner.ocp.terms`.
"""
from __future__ import annotations

import numpy as np

from ffplan.planner.ocp.structure import OCPStructure

__all__ = ["Constraint", "CostTerm", "VariableBounds", "INTERVAL", "TERMINAL", "DURATION"]

INTERVAL = "interval"       # evaluated on every interval (knots k, k+1, controls k)
TERMINAL = "terminal"       # evaluated on the final knot
DURATION = "duration"       # a cost linear in the final time T


class Constraint:
    """A group of constraint rows ``lb <= g <= ub``, named (the transcription's ``gidx`` key).

    Subclasses set :attr:`name`, :attr:`stage` and :attr:`equality`, and define
    :meth:`expr`; an inequality overrides :meth:`bounds` unless it is ``g >= 0``.
    """

    name = ""
    stage = INTERVAL
    equality = True

    def active(self, s: OCPStructure) -> bool:
        """Whether the structure has this constraint."""
        return True

    def expr(self, ctx):
        """The constraint rows (SX) on the context's symbols."""
        raise NotImplementedError(f"{type(self).__name__}.expr")

    def bounds(self, ocp, rows: int) -> tuple[np.ndarray, np.ndarray]:
        """``(lb, ub)`` of all rows of this group (``rows`` of them, every interval) for one
        request: 0 for an equality, ``[0, inf)`` for an inequality."""
        ub = np.zeros(rows) if self.equality else np.full(rows, np.inf)
        return np.zeros(rows), ub


class CostTerm:
    """A cost term, weighted by the NLP parameter of its :attr:`name` in
    :data:`ffplan.planner.costs.WEIGHT_KEYS`.

    An :data:`INTERVAL` term defines :meth:`expr`, its unweighted value on one interval
    (the objective sums them); a :data:`DURATION` term is ``weight * T``.
    """

    name = ""
    stage = INTERVAL

    def active(self, s: OCPStructure) -> bool:
        """Whether the structure has this cost."""
        return True

    def expr(self, ctx):
        """The unweighted cost of one interval (SX scalar)."""
        raise NotImplementedError(f"{type(self).__name__}.expr")


class VariableBounds:
    """Bounds on decision variables (limits, boundary conditions), applied in registry order
    (a later term overrides an earlier one on the same variables)."""

    name = ""

    def active(self, s: OCPStructure) -> bool:
        """Whether the structure has these bounds."""
        return True

    def apply(self, lbx: np.ndarray, ubx: np.ndarray, idx: dict, ocp) -> None:
        """Write the bounds into ``lbx`` / ``ubx`` (shape (nx,)) through the index maps."""
        raise NotImplementedError(f"{type(self).__name__}.apply")
