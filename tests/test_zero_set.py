"""Zero-set numerics (ffplan.planner.analysis.zero_set) on problems with known answers."""
from __future__ import annotations

import numpy as np
import pytest

from ffplan.planner.analysis.zero_set import (
    bounded_extremum,
    central_gradient,
    find_root,
    newton_to_zero_set,
    project_to_zero_set,
    slide_extreme,
)

TOL = 1e-9


def test_find_root():
    assert find_root(np.cos, 0.0, 3.0) == pytest.approx(np.pi / 2, abs=1e-13)
    assert find_root(lambda x: x ** 3 - 2, 0.0, 2.0) == pytest.approx(2 ** (1 / 3), abs=1e-13)
    assert find_root(lambda x: x, 0.0, 1.0) == 0.0
    with pytest.raises(ValueError):
        find_root(lambda x: x * x + 1, -1.0, 1.0)


def test_projections_onto_a_circle_in_a_box():
    def res(x):                                         # the unit circle
        return np.array([x @ x - 1.0])

    lo, hi = np.array([-2.0, -2.0]), np.array([2.0, 2.0])
    for solver in (project_to_zero_set, newton_to_zero_set):
        x = solver(res, np.array([1.5, 0.3]), lo, hi)
        assert abs(res(x)[0]) < TOL
    box = np.array([0.9, -2.0]), np.array([2.0, 2.0])   # x1 >= 0.9: the arc |x2| <= 0.436
    x = newton_to_zero_set(res, np.array([1.5, 1.5]), *box)
    assert abs(res(x)[0]) < TOL and x[0] >= 0.9


def test_extrema():
    def f(x):
        return float((x[0] - 0.3) ** 2 + (x[1] + 0.2) ** 2)

    x, fx = bounded_extremum(f, np.zeros(2), -np.ones(2), np.ones(2))
    assert np.allclose(x, [0.3, -0.2], atol=1e-4) and fx < 1e-8
    x, fx = bounded_extremum(f, np.zeros(2), -np.ones(2), np.ones(2), sign=-1.0)   # the far corner
    assert np.allclose(x, [-1, 1]) and fx == pytest.approx(f(np.array([-1.0, 1.0])))
    assert np.allclose(central_gradient(f, np.array([1.0, 1.0])), [1.4, 2.4], atol=1e-7)
    # along the unit circle to the point of largest x1 + 2 x2: (1, 2) / sqrt(5)
    q = slide_extreme(lambda x: float(x[0] + 2 * x[1]), lambda x: float(x @ x - 1.0),
                      np.array([1.0, 0.0]), 1.0, -2 * np.ones(2), 2 * np.ones(2))
    assert np.allclose(q, np.array([1.0, 2.0]) / np.sqrt(5), atol=1e-5)
