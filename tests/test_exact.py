"""rodopt.exact: the semi-analytic simple-model minimizer satisfies what it claims."""

import numpy as np
from scipy.integrate import trapezoid
import pytest

from rodopt.exact import _point, exact_simple, p_change_thresholds, regime_thresholds

LN = np.log(2 + np.sqrt(3))
LIMIT = 2 * np.sqrt(3) - LN
TC = 1 + 2 * LN      # the single point at m = 1: u ≡ 0 on its window, u = −1 + cosh(x − x0), cosh x0 = 2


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
    q = trapezoid(0.5 * ex.du(x) ** 2 + 0.5 * (ex.u(x) + 1) ** 2, x)
    assert ex.energy == pytest.approx(q, abs=1e-8)   # trapezoid error at this spacing ≈ 3e-9


def test_no_contact_regime_is_the_closed_form():
    T = 2.5
    x = np.linspace(0, T, 101)
    assert np.abs(exact_simple(T).u(x) - (-1 + 2 * np.cosh(x - T / 2) / np.cosh(T / 2))).max() < 1e-14


def test_regime_thresholds():
    t1, tc = regime_thresholds()
    assert abs(t1 - 2 * np.arccosh(4 * np.sinh(0.5))) <= 1e-12                 # 2.7287202630
    assert abs(tc - TC) <= 1e-12                                                # 3.6339157938
    assert exact_simple(tc - 1e-3).regime == "point" and exact_simple(tc + 1e-3).regime == "interval"
    assert exact_simple(t1 - 1e-3).regime == "none" and exact_simple(t1 + 1e-3).regime == "point"
    assert exact_simple(t1 - 1e-9).regime == "none" and exact_simple(t1 + 1e-9).regime == "point"


def test_onset_is_the_centre_window_of_the_free_minimizer():
    # cosh(t1/2) = 2(c + 1) sinh ½; t1 = 1 when the centre window is already negative at T = 1
    for c in [0.09, 0.2, 0.5, 2.0, 5.0]:
        t1 = regime_thresholds(c)[0]
        assert abs(t1 - 2 * np.arccosh(2 * (c + 1) * np.sinh(0.5))) <= 1e-12
        free = exact_simple(t1 - 1e-9, c)
        assert free.regime == "none" and abs(free.B(0.5 * (t1 - 1))) <= 1e-9
    assert 2 * 1.05 * np.sinh(0.5) < np.cosh(0.5) and regime_thresholds(0.05)[0] == 1.0
    assert exact_simple(1.01, 0.05).regime == "point"


def test_single_point_ends_where_its_curvature_changes_sign():
    t1, tc = regime_thresholds()
    at = _point(tc, 1.0)
    assert abs(at.d2B(at.x0)) <= 1e-9 and at.G == pytest.approx(1.0, abs=1e-12)
    below = exact_simple(tc - 1e-6)
    assert below.regime == "point" and below.d2B(below.x0) > 0
    above = exact_simple(tc + 1e-6)
    assert above.regime == "interval" and above.L > 0 and above.G == 1.0
    tiny = exact_simple(tc + 1e-9)
    assert tiny.regime == "interval" and tiny.L > 0
    # the old 3.634 (and 3.634182) lie above T_c: the point solution there has B''(x0) < 0,
    # so B < 0 beside x0 (by ~1e-13), and the minimizer is an interval
    for T in (3.634, 3.634182):
        assert T > tc and exact_simple(T).regime == "interval"
        p = _point(T, 1.0)
        h = np.linspace(-3, 3, 601) * abs(p.d2B(p.x0)) / p.G
        assert p.d2B(p.x0) < 0 and p.B(p.x0 + h).min() < 0
    assert _point(3.634, 1.0).d2B(1.317) == pytest.approx(-7.080e-5, rel=1e-3)


@pytest.mark.parametrize("T", [2.8, 3.0, 3.3, 3.6])
def test_point_curvature_identity_and_local_expansion(T):
    # B''(x0) = 1 − m (B'' = B + 1 − ∫g); it is two-sided since u is C¹.  The one-sided
    # B'''(x0±) = ±m give B(x0 + h) = ½B''(x0)h² + m|h|³/6 + O(h⁴) on both sides.
    p = _point(T, 1.0)
    x0, m, b2 = p.x0, p.G, float(p.d2B(p.x0))
    assert b2 == pytest.approx(1 - m, abs=1e-13)
    for z in (x0, x0 + 1):
        assert abs(p.du(z + 1e-9) - p.du(z - 1e-9)) < 1e-8
    for h in (-1e-2, 1e-2):
        assert abs(p.B(x0 + h) - (0.5 * b2 * h * h + m * abs(h) ** 3 / 6)) < h ** 4 / 20    # ≈ B''(x0) h⁴/24


def test_no_other_window_goes_negative_in_the_point_regime():
    # B'' − B = 1 − ∫g ≥ 1 − m ≥ 0 with B(x0) = B'(x0) = 0, so B ≥ 0 on [0, T − 1] up to T_c
    t1, tc = regime_thresholds()
    for T in np.linspace(t1, tc, 41):
        p = _point(T, 1.0)
        x = np.linspace(0, T - 1, 20001)
        b = p.B(x)
        assert b.min() > -1e-15 and b[np.abs(x - p.x0) > 0.05].min() > 0


def test_other_end_values_thresholds_closed_form():
    for c in [0.05, 0.5, 2.0]:
        t1, tc = regime_thresholds(c)
        assert abs(tc - (1 + 2 * np.arccosh(c + 1))) <= 1e-12
        assert abs(_point(tc, c).d2B(0.5 * (tc - 1))) <= 1e-9
        assert exact_simple(tc - 1e-6, c).regime == "point" and exact_simple(tc + 1e-6, c).regime == "interval"
        assert np.abs(p_change_thresholds(3, c) - (tc + np.arange(1, 4))).max() <= 1e-10
    with pytest.raises(ValueError, match="no single-point regime"):
        regime_thresholds(0.0)


def test_p_changes_where_the_contact_length_is_an_integer():
    # L = k ≥ 1: k + 1 unit atoms one apart, u ≡ 0 on (x0, T − x0), so cosh x0 = 2 exactly
    Tk = p_change_thresholds(6)
    k = np.arange(1, 7)
    assert np.abs(Tk - (TC + k)).max() <= 1e-10
    for kk, T in zip(k, Tk):
        ex = exact_simple(T)
        assert ex.regime == "interval" and abs(ex.L - kk) <= 1e-10
        assert abs(ex.x0 - LN) <= 1e-10 and ex.G == 1.0
        assert abs(ex.energy - T / 2 - LIMIT) <= 1e-10
        assert len(ex.atoms) == kk + 1 and np.allclose(ex.atoms[:, 1], 1.0, atol=1e-10)
    assert p_change_thresholds(0).size == 0


def test_long_domain_limits():
    # x0 → ln(2 + √3) and F − T/2 → 2√3 − ln(2 + √3) as T → ∞ (boundary layer −1 + cosh(x − x0)
    # with cosh x0 = 2, u ≡ 0 beyond), both from below, and reached exactly at each T_c + k
    e20, e40 = exact_simple(20.0), exact_simple(40.0)
    assert abs(e40.x0 - LN) < abs(e20.x0 - LN) < 1e-2
    assert abs(e40.energy - 20 - LIMIT) < abs(e20.energy - 10 - LIMIT) < 2e-4
    assert e40.G == 1.0
    for T in np.linspace(TC + 1e-3, 30, 60):
        ex = exact_simple(T)
        assert ex.x0 <= LN + 1e-12 and ex.energy - T / 2 <= LIMIT + 1e-12
        assert abs(ex.dB(ex.x0)) < 1e-12 and abs(ex.B(ex.x0)) < 1e-12


def test_other_end_values_and_errors():
    ex = exact_simple(6.0, end=0.5)
    assert ex.u(0.0) == pytest.approx(0.5) and ex.B(np.linspace(0, 5, 2001)).min() > -1e-11
    with pytest.raises(ValueError, match="domain.T"):
        exact_simple(-1.0)
