"""Singularity Jacobians and the joint box (ffplan.planner.analysis.jacobians)."""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.analysis.jacobians import (
    check_rows_kind,
    jacobian,
    jacobian_grid,
    jacobian_rows_count,
    joint_box,
    maximal_minors,
)
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.model import momentum as mo
from ffplan.planner.model.robot import get_robot


def test_joint_box_and_row_counts():
    r = get_robot("planar3")
    lo, hi = joint_box(r, "full")
    assert np.allclose(lo, -np.pi) and np.allclose(hi, np.pi)
    lo, hi = joint_box(r, "limits")
    assert np.array_equal(lo, r.lower) and np.array_equal(hi, r.upper)
    with pytest.raises(InvalidRequestError):
        joint_box(r, "some")
    assert jacobian_rows_count(r, "position") == 2 and jacobian_rows_count(get_robot("spatial6"), "full") == 6
    with pytest.raises(InvalidRequestError):
        check_rows_kind("diagonal", "dynamic")
    with pytest.raises(InvalidRequestError):
        check_rows_kind("full", "static")


def test_minors_vanish_together_with_the_rank():
    rng = np.random.default_rng(0)
    J = rng.normal(size=(2, 3))
    m = maximal_minors(J)
    assert m.shape == (3,) and np.min(np.abs(m)) > 0
    J[1] = 2 * J[0]                                      # rank 1
    assert np.abs(maximal_minors(J)).max() < 1e-12
    assert maximal_minors(np.eye(3))[0] == 1.0 and maximal_minors(J.T).shape == (3,)


def test_jacobian_and_grid_planar2():
    r = get_robot("planar2")
    q = np.array([0.4, 1.1])
    assert np.array_equal(jacobian(r, q, "position"), mo.generalized_jacobian(r, q))
    assert np.array_equal(jacobian(r, q, "position", "fixed-base"), mo.fixed_base_jacobian(r, q))
    g = jacobian_grid(r, n_grid=10)
    assert g.det.shape == (10, 10) and g.periodic == (True, True)
    assert g.sigma[3, 4] == pytest.approx(mo.sigma_min(r, (g.q1[3], g.q2[4])), rel=1e-12)
    assert g.det[3, 4] == pytest.approx(np.linalg.det(mo.generalized_jacobian(r, (g.q1[3], g.q2[4]))))
    with pytest.raises(InvalidRequestError):
        jacobian_grid(get_robot("planar3"))
    with pytest.raises(InvalidRequestError):
        jacobian_grid(r, n_grid=3)
