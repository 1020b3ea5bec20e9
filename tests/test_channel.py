"""Steady body-force-driven flow between plates and in rectangular ducts against the analytic solution."""

import numpy as np
import pytest

from fluidbed_jax.cases.duct import duct, duct_reference


def test_duct_reference_series():
    # Shah & London (1978): f Re = 56.91 for the square duct, i.e. U 12 mu/(G H^2) = 0.42173.
    assert duct_reference(1.0) == pytest.approx(0.421731, abs=2e-6)
    assert duct_reference(0) == 1.0
    assert duct_reference(1e6) == pytest.approx(1.0, abs=1e-5)


@pytest.mark.parametrize("n", [8, 16])
def test_plane_poiseuille_exact_discrete_solution(n):
    """The ghost-cell wall scheme's steady solution is the parabola plus G h^2/(8 mu); the midpoint mean
    adds G h^2/(24 mu): ratio = 1 + 2 (h/H)^2 exactly (so O(h^2), and testable to the solver tolerance)."""
    r = duct(aspect=0, n=n)
    assert r["params"]["converged"]
    assert r["measured"]["mean_velocity_ratio"] == pytest.approx(1 + 2 / n**2, rel=1e-8)


def test_square_duct_second_order():
    ns = [8, 16, 32]
    errs = [duct(aspect=1.0, n=n)["error"]["mean_velocity_ratio_relative"] for n in ns]
    order = np.polyfit(np.log(ns), np.log(errs), 1)[0]
    assert -2.2 < order < -1.8, errs
    assert errs[-1] < 5e-3


def test_crank_nicolson_reaches_the_same_steady_state():
    a = duct(aspect=2.0, n=8, viscous="explicit")
    b = duct(aspect=2.0, n=8, viscous="crank-nicolson")
    assert b["measured"]["mean_velocity_ratio"] == pytest.approx(a["measured"]["mean_velocity_ratio"], rel=1e-7)
    assert b["params"]["steps"] < a["params"]["steps"]
