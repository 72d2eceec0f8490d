"""rodopt.exact: the semi-analytic simple-model minimizer satisfies what it claims."""

import numpy as np
import pytest

from rodopt.exact import exact_simple, regime_thresholds

LN = np.log(2 + np.sqrt(3))


@pytest.mark.parametrize("T, regime", [(0.7, "none"), (2.5, "none"), (3.3, "point"), (4.91635, "interval"),
                                       (20.0, "interval"), (40.0, "interval")])
def test_euler_lagrange_constraint_and_certificate(T, regime):
    ex = exact_simple(T)
    assert ex.regime == regime
    x = np.linspace(0, T, 20001)
    # −u'' + u + 1 = g away from the jumps of g (u'' by central differences of u')
    jumps = np.concatenate([[0, T], ex.atoms[:, 0], ex.atoms[:, 0] + 1]) if ex.atoms.size else np.array([0, T])
    far = np.min(np.abs(x[:, None] - jumps[None, :]), axis=1) > 1e-3
    d = 1e-5
    upp = (ex.du(x + d) - ex.du(x - d)) / (2 * d)
    assert np.abs(-upp + ex.u(x) + 1 - ex.g(x))[far].max() < 1e-8
    # C¹ across every break, end values, B ≥ 0, B = 0 at the atoms, f ≥ 0
    for z in jumps[(jumps > 0) & (jumps < T)]:
        assert abs(ex.u(z + 1e-12) - ex.u(z - 1e-12)) < 1e-10 and abs(ex.du(z + 1e-12) - ex.du(z - 1e-12)) < 1e-10
    assert ex.u(0.0) == pytest.approx(1.0, abs=1e-12) and ex.u(T) == pytest.approx(1.0, abs=1e-12)
    if T > 1:
        assert ex.B(np.linspace(0, T - 1, 5001)).min() > -1e-11
    if ex.atoms.size:
        assert np.abs(ex.B(ex.atoms[:, 0])).max() < 1e-11 and ex.atoms[:, 1].min() > 0


@pytest.mark.parametrize("T", [2.5, 3.3, 20.0])
def test_closed_form_energy_matches_quadrature(T):
    ex = exact_simple(T)
    x = np.linspace(0, T, 400001)
    q = np.trapezoid(0.5 * ex.du(x) ** 2 + 0.5 * (ex.u(x) + 1) ** 2, x)
    assert ex.energy == pytest.approx(q, abs=1e-8)   # trapezoid error at this spacing ≈ 3e-9


def test_no_contact_regime_is_the_closed_form():
    T = 2.5
    x = np.linspace(0, T, 101)
    assert np.abs(exact_simple(T).u(x) - (-1 + 2 * np.cosh(x - T / 2) / np.cosh(T / 2))).max() < 1e-14


def test_regime_thresholds():
    t1, tc = regime_thresholds()
    assert t1 == pytest.approx(2 * np.arccosh(4 * np.sinh(0.5)), abs=1e-10)   # 2.72872
    assert tc == pytest.approx(3.634, abs=5e-4)
    assert exact_simple(tc - 1e-3).regime == "point" and exact_simple(tc + 1e-3).regime == "interval"
    assert exact_simple(t1 - 1e-3).regime == "none" and exact_simple(t1 + 1e-3).regime == "point"


def test_long_domain_limits():
    # x0 → ln(2 + √3) and F − T/2 → 2√3 − ln(2 + √3) as T → ∞ (MATH.md), both from below here
    e20, e40 = exact_simple(20.0), exact_simple(40.0)
    assert abs(e40.x0 - LN) < abs(e20.x0 - LN) < 1e-2
    lim = 2 * np.sqrt(3) - LN
    assert abs(e40.energy - 20 - lim) < abs(e20.energy - 10 - lim) < 2e-4
    assert e40.G == pytest.approx(1.0, abs=1e-12)


def test_other_end_values_and_errors():
    ex = exact_simple(6.0, end=0.5)
    assert ex.u(0.0) == pytest.approx(0.5) and ex.B(np.linspace(0, 5, 2001)).min() > -1e-11
    with pytest.raises(ValueError, match="domain.T"):
        exact_simple(-1.0)
