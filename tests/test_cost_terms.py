"""ffplan.planner.ocp.cost_terms: the fuel's lever arm (``objective.lever_arm_m``) is what the OCP minimises.

Two plans of planar3-edm, one with a short and one with a long lever arm, are each accounted
independently (:func:`ffplan.planner.results.fuel.fuel_report_plan`, Simpson on the knots) with
both lever arms: each plan must be no worse than the other under its own weighting (optimality,
within a tolerance for the two local optima), and the short lever arm, which makes torque dearer,
must use less torque fuel.
"""
from __future__ import annotations

import pytest

from ffplan import plan
from ffplan.planner.results.fuel import fuel_report_plan

SHORT_M, LONG_M = 0.25, 4.0
OPT_REL_TOL = 0.02      # a plan may be this much worse than the other under its own weighting [-]
INTERVALS = 20


def _accounted(p, lever: float) -> float:
    rep = fuel_report_plan(p)
    return rep.fuel_linear + rep.fuel_angular / lever


@pytest.fixture(scope="module")
def plans():
    over = {"horizon": {"intervals": INTERVALS}}
    out = {}
    for lever in (SHORT_M, LONG_M):
        p = plan("planar3-edm", {**over, "objective": {"lever_arm_m": lever}}, seed=0)
        assert p.status == "solved", p.error
        assert p.extra["objective"]["lever_arm_m"] == lever      # the plan records it
        out[lever] = p
    return out


def test_each_plan_is_optimal_under_its_own_lever_arm(plans):
    for own, other in ((SHORT_M, LONG_M), (LONG_M, SHORT_M)):
        mine, theirs = _accounted(plans[own], own), _accounted(plans[other], own)
        assert mine <= theirs * (1 + OPT_REL_TOL), (own, mine, theirs)


def test_a_short_lever_arm_spends_less_torque(plans):
    short, long_ = fuel_report_plan(plans[SHORT_M]), fuel_report_plan(plans[LONG_M])
    assert short.fuel_angular < long_.fuel_angular
    assert short.fuel_linear >= long_.fuel_linear * (1 - OPT_REL_TOL)
