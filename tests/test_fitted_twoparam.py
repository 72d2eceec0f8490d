"""Two-parameter curves with domain.T as a key, on the structure-fitted system, against closed forms.

The family: a = ½, b = (u + c)²/2, u(0) = u(T) = 1, windows of length 1.

Closed forms.  With u = c v the energy is c² ∫ [v'²/2 + (v + 1)²/2] and the windows ∫ v ≥ 0 are
the same, so the family is the simple model (b = (v + 1)²/2) with end value 1/c, scaled: every
structure change happens at the simple model's T for the end value 1/c (which
:mod:`rodopt.exact` computes independently, as roots of its analytic conditions; the tests
check the closed forms against it).

- Onset.  The unconstrained minimizer is u = −c + (1 + c) cosh(x − T/2)/cosh(T/2); its window
  integrals are convex and symmetric in the window start, so contact sets in where the middle
  window's vanishes: ∫_{(T−1)/2}^{(T+1)/2} u = −c + 2(1 + c) sinh(½)/cosh(T/2) = 0, i.e.
  T_onset(c) = 2 arccosh(2 (1 + c) sinh(½) / c).
- P 1 → 2.  At an integer contact length L = 1 the two atoms x0, x0 + 1 and the Euler–Lagrange
  equation −u'' + u + c = g (g = ∫_{x−1}^{x} f) with B'(x0) = u(x0 + 1) − u(x0) = 0 force u ≡ 0 on
  the contact set [x0, x0 + 2] (there g = c); to its left u solves −u'' + u + c = 0 with
  u(x0) = u'(x0) = 0 (u is C¹), so u = c (cosh(x − x0) − 1), and u(0) = 1 gives
  cosh x0 = 1 + 1/c; by symmetry T = 2 x0 + 2:
  T_P(c) = 2 + 2 arccosh(1 + 1/c)   (for c = 1, 2 + 2 ln(2 + √3) = T_c + 1).
  The point → interval change is the same with L = 0: T_c(c) = 1 + 2 arccosh(1 + 1/c).
"""

from __future__ import annotations

import numpy as np
import pytest

from rodopt import Problem, make_mesh, make_model
from rodopt.api import trace_event
from rodopt.config import ConfigError
from rodopt.exact import p_change_thresholds, regime_thresholds
from rodopt.io import read_curve, read_curve_table
from rodopt.fitted_curves import trace_fitted_event


def onset(c):
    return 2 * np.arccosh(2 * (1 + c) * np.sinh(0.5) / c)


def p_change(c):
    return 2 + 2 * np.arccosh(1 + 1 / c)


def split(c):
    return 1 + 2 * np.arccosh(1 + 1 / c)


CLOSED = {"onset": onset, "p-change": p_change, "interval": split}


def family(n):
    return lambda c, T: Problem(make_model("custom", {"c": c}, a="1/2", b="(u+c)^2/2"), make_mesh(T, n), 1.0, 1.0)


def test_the_closed_forms_are_the_exact_solutions():
    """The closed forms above against rodopt.exact's roots for the end value 1/c (independent)."""
    for c in (0.5, 0.8, 1.0, 1.7, 2.0):
        t1, tc = regime_thresholds(1 / c)
        assert t1 == pytest.approx(onset(c), abs=1e-12)
        assert tc == pytest.approx(split(c), abs=1e-12)
        assert p_change_thresholds(1, 1 / c)[0] == pytest.approx(p_change(c), abs=1e-11)


@pytest.mark.parametrize("event", ["onset", "p-change"])
def test_fitted_curves_in_c_T_are_within_1e_4_of_the_closed_forms_and_converge_like_h2(event):
    """The onset curve and the P 1 → 2 curve over c ∈ [0.5, 2], at 50 and 100 per turn: within
    1e-4 of the closed form everywhere, covering the whole range; the error estimate (half the
    resolution) honest (the error at most 1.5 times it); Richardson's value better; the error's
    order in h, fitted between the two resolutions at the common c = 0.5, 1, 2, near 2."""
    errs = {}
    for n in (50, 100):
        cu = trace_fitted_event(family(n), event, (0.5, 2.0), (1.5, 8.0), 1.0, 1.5, 8.0, key2="c")
        assert cu.method == "fitted" and cu.key == "domain.T"
        assert cu.mu.min() == 0.5 and cu.mu.max() == 2.0 and len(cu) >= 8
        err = cu.lam - CLOSED[event](cu.mu)
        assert np.abs(err).max() < 1e-4
        assert np.all(np.abs(err) <= 1.5 * cu.error)
        rich = cu.extra["T_richardson"] - CLOSED[event](cu.mu)
        assert np.abs(rich).max() < 0.3 * np.abs(err).max()
        assert np.all(np.diff(cu.mu) > 0)
        errs[n] = {m: e for m, e in zip(cu.mu, err) if m in (0.5, 1.0, 2.0)}
    for m in (0.5, 2.0):
        order = np.log2(abs(errs[50][m]) / abs(errs[100][m]))
        assert 1.7 < order < 2.3, (m, order)


CFG = {"model": {"name": "custom", "params": {"c": 1.0}, "a": "1/2", "b": "(u+c)^2/2"},
       "domain": {"T": 2.0, "u_left": 1, "u_right": 1}, "mesh": {"per_turn": 50}}


def test_trace_event_with_T_as_key_writes_the_curve_with_its_added_columns(tmp_path):
    """rodopt.api.trace_event (``rodopt continue --event onset --param domain.T``) routes to the
    fitted system: curve.csv keeps KEY2, KEY, error, energy first and adds the fitted columns; it
    reads back whole; a second call finds the finished run and solves nothing."""
    run = trace_event(CFG, "onset", "domain.T", "model.params.c", (0.5, 2.0), (2.0, 6.0), tmp_path / "on")
    assert list(run.table)[:4] == ["model.params.c", "domain.T", "error", "energy"]
    assert {"x0", "T_coarse", "per_turn_coarse", "T_richardson", "error_T"} <= set(run.table)
    assert run.record["summary"]["method"] == "fitted"
    assert np.abs(run.curve.lam - onset(run.curve.mu)).max() < 1e-4
    table = read_curve_table(tmp_path / "on")
    assert list(table) == list(run.table)
    for k in run.table:
        np.testing.assert_allclose(table[k], run.table[k], rtol=1e-15)
    back = read_curve(tmp_path / "on")
    np.testing.assert_allclose(back.extra["T_richardson"], run.curve.extra["T_richardson"], rtol=1e-15)
    again = trace_event(CFG, "onset", "domain.T", "model.params.c", (0.5, 2.0), (2.0, 6.0), tmp_path / "on")
    assert not again.solved and len(again.curve) == len(run.curve)


def test_trace_event_with_T_as_key2_traces_the_parameter_over_T():
    """domain.T as KEY2: the P 1 → 2 curve as c*(T), c = 1 / (cosh(T/2 − 1) − 1) from the closed
    form, within its stated error (the T estimate times |dc/dT|) and 1e-4 · |dc/dT|, while T
    stays in [--from2, --to2]."""
    cfg = {**CFG, "domain": {"T": 4.0, "u_left": 1, "u_right": 1}}
    run = trace_event(cfg, "p-change", "model.params.c", "domain.T", (3.0, 6.0), (0.5, 2.0))
    cu = run.curve
    assert cu.key == "model.params.c" and cu.key2 == "domain.T"
    c_exact = 1 / (np.cosh(cu.mu / 2 - 1) - 1)
    slope = np.abs(np.gradient(cu.lam, cu.mu))
    assert np.all(np.abs(cu.lam - c_exact) <= 1e-4 * slope)
    assert np.all(np.abs(cu.lam - c_exact) <= 1.5 * cu.error)
    assert cu.lam.min() == 0.5 and cu.lam.max() == 2.0


@pytest.mark.parametrize("event, method, words", [("fold", "auto", "--event fold"),
                                                   ("onset", "extended", "--method extended")])
def test_what_the_fitted_system_does_not_trace_is_refused_by_name(event, method, words):
    with pytest.raises(ConfigError, match=words):
        trace_event(CFG, event, "domain.T", "model.params.c", (0.5, 2.0), (2.0, 6.0), method=method)


@pytest.mark.slow
def test_the_rod_s_change_of_P_is_followed_in_alpha_when_asked():
    """A nonconvex problem, on request (convex_only=False): the rod r = 2, P 2 → 3, at 50 per turn,
    located along T from 3 at α = ½ and followed over α ∈ [0.46, 0.5].  At α = ½ it is the sweep
    locator's k + 0.8693406 (another path to the same discrete event: within 3e-5, where the
    error estimate is 2.1e-4 and the uniform mesh's bisection was 1.1e-2 off); each point is the
    fitted event of an independent solve at its α (from a cold uniform solve there), within 3e-5;
    T falls with α and every atom's weight is positive."""
    at = lambda a, T: Problem(make_model("rod", {"r": 2.0, "alpha": a}), make_mesh(T, 50))     # noqa: E731
    from rodopt import solve
    from rodopt.fitted import fit_event
    from rodopt.twoparam import CurveOptions
    cu = trace_fitted_event(at, "p-change", (0.46, 0.5), (3.0, 10.0), 0.5, 3.0, 4.2, key2="alpha",
                            name="P 2 → 3", convex_only=False, options=CurveOptions(ds=0.5, ds_max=0.5))
    assert cu.mu.min() == 0.46 and cu.mu.max() == 0.5 and len(cu) >= 2
    assert cu.lam[cu.mu == 0.5][0] == pytest.approx(3.8693406, abs=3e-5)
    assert np.all(np.diff(cu.lam) < 0) and np.all(np.diff(cu.mu) > 0)
    assert all(fd.min_weight > 0 for fd in cu.fitted)
    assert np.all(cu.error < 5e-4)
    a, T, x0 = cu.mu[0], cu.lam[0], cu.extra["x0"][0]
    p = at(a, T)
    s = solve(p)
    assert fit_event(p, "p_change", x0, 2, T, (s.x, s.u)).T == pytest.approx(T, abs=3e-5)
