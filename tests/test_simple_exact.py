"""The direct solver on the simple model against its exact solution (rodopt.exact)."""

import numpy as np
import pytest

from rodopt.exact import exact_simple
from rodopt import Problem, SolverOptions, make_mesh, make_model, solve

SIMPLE = make_model("simple")


def direct(T, per_turn, **opts):
    sol = solve(Problem(SIMPLE, make_mesh(T, per_turn)), SolverOptions(**opts))
    assert sol.success, sol.status
    return sol


@pytest.fixture(scope="module")
def t20():
    ex = exact_simple(20.0)
    sols = {n: direct(20.0, n) for n in (50, 100, 200)}
    return ex, sols


def test_reference_regimes():
    assert exact_simple(2.5).regime == "none"
    assert exact_simple(3.3).regime == "point"
    ex = exact_simple(20.0)
    assert ex.regime == "interval" and ex.G == pytest.approx(1.0, abs=1e-10)
    # x0 → ln(2 + √3) as T → ∞; at T = 20 it is already within 1e-2
    assert abs(ex.x0 - np.log(2 + np.sqrt(3))) < 1e-2


def test_energy_T20_within_5e_6_at_200_per_turn(t20):
    ex, sols = t20
    err = sols[200].energy - ex.energy
    assert abs(err) < 5e-6


def test_energy_error_is_second_order(t20):
    ex, sols = t20
    n = np.array(sorted(sols))
    err = np.array([abs(sols[k].energy - ex.energy) for k in n])
    slope = -np.polyfit(np.log(n), np.log(err), 1)[0]
    assert 1.8 <= slope <= 2.2, (err, slope)


def test_solution_converges_pointwise_and_mass_matches_theorem(t20):
    ex, sols = t20
    s = sols[200]
    assert np.abs(s.u - ex.u(s.x)).max() < 5e-4
    assert s.force.min() > -1e-8                      # a measure: non-negative weights
    assert s.force.sum() == pytest.approx(ex.atoms[:, 1].sum(), rel=1e-4)
    (a, b), = s.contact_intervals()                   # one contact interval ≈ [x0, x1]
    assert abs(a - ex.x0) < 0.05 and abs(b - (20 - 1 - ex.x0)) < 0.05


def test_no_contact_regime_matches_closed_form():
    T = 2.5
    e = exact_simple(T).energy
    errs = [direct(T, n).energy - e for n in (50, 100)]
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.05)   # O(h²), from above (no contact)
    s = direct(T, 100)
    closed = -1 + 2 * np.cosh(s.x - T / 2) / np.cosh(T / 2)
    assert np.abs(s.u - closed).max() < 1e-4
    assert 0 < errs[1] < 3e-5
    assert s.force.max() < 1e-8 and s.B.min() > 1e-3
    assert s.contact_intervals() == []


def test_single_contact_point_regime():
    T = 3.3
    ex = exact_simple(T)
    s = direct(T, 100)
    assert abs(s.energy - ex.energy) < 2e-5
    x0, m = ex.atoms[0]
    assert x0 == pytest.approx((T - 1) / 2)
    # the whole mass sits on the windows next to x0
    near = np.abs(s.window_start - x0) <= 0.011
    assert s.force[near].sum() == pytest.approx(m, rel=1e-3)
    assert s.force[~near].sum() < 1e-3 * m
