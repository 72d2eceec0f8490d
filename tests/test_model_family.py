"""Model families: cell functions with the parameters as an input, shared by every value.

A continuation in a model parameter builds a model per λ; the family's functions serve them all.
These tests check that the values really reach the shared functions (a stale parameter would give
the first model's energy for every λ), that the parameter derivative is the derivative, that the
continuation's exact G_λ agrees with the difference quotient it replaces, and that the lowest part
of the spectrum tells the stability what the whole spectrum does.
"""

import math

import numpy as np
import pytest

import rodopt
from rodopt import Problem, make_mesh, make_model
from rodopt.continuation.families import Family
from rodopt.continuation.options import ContinuationOptions
from rodopt.continuation.stability import lowest_spectrum, spectrum
from rodopt.kkt import energy_derivatives, energy_parameter_derivatives
from rodopt.mesh import gauss2

MODELS = [("custom", {"lam": 0.7}, "1", "-2*lam*exp(u)"),
          ("custom", {"k": 2.0, "c": 0.3}, "1/2 + k*u^2/10", "k*(u + c)^2/2"),
          ("rod", {"r": 2.0, "alpha": 0.5}, None, None),
          ("double-well", {"alpha": 3.0}, None, None),
          ("simple", {}, None, None)]


def _energy_by_numpy(model, x, u):
    """F_h summed cell by cell in NumPy (midpoint rule for a, two-point Gauss for b)."""
    h, ul, ur = np.diff(x), u[:-1], u[1:]
    return float(np.sum(h * model.a(0.5 * (ul + ur)) * ((ur - ul) / h) ** 2 + gauss2(model.b, ul, ur, h)))


@pytest.mark.parametrize("name, params, a, b", MODELS)
def test_models_of_one_family_share_it_and_each_gets_its_own_values(name, params, a, b):
    mesh = make_mesh(3.0, 20)
    u = np.random.default_rng(0).uniform(-0.5, 1.0, mesh.n)
    models = [make_model(name, {k: v * s for k, v in params.items()}, a, b) for s in (1.0, 1.5, 0.25)]
    assert all(m.family is models[0].family for m in models)
    energies = []
    for m in models:
        e, g, H = energy_derivatives(Problem(m, mesh), u)
        ref = rodopt.Model(m.name, m.params, m.a, m.b)          # no family: functions of its own
        e0, g0, H0 = energy_derivatives(Problem(ref, mesh), u)
        assert e == pytest.approx(_energy_by_numpy(m, mesh.x, u), rel=1e-12, abs=1e-12)
        assert e == pytest.approx(e0, rel=1e-13, abs=1e-13)
        np.testing.assert_allclose(g, g0, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(g0).max()))
        assert abs(H - H0).max() <= 1e-12 * max(1.0, abs(H0).max())
        for which in ("a", "da", "dda", "b", "db", "ddb"):
            np.testing.assert_allclose(m.evaluate(which, u), ref.evaluate(which, u), rtol=1e-13, atol=1e-13)
        energies.append(e)
    if params:                                   # the values reach the shared functions
        assert len({round(e, 10) for e in energies}) == 3


def test_a_different_expression_or_parameter_name_is_another_family():
    m1 = make_model("custom", {"lam": 1.0}, "1", "-2*lam*exp(u)")
    assert make_model("custom", {"lam": 1.0}, "1", "-lam*exp(u)").family is not m1.family
    assert make_model("custom", {"mu": 1.0}, "1", "-2*mu*exp(u)").family is not m1.family
    assert make_model("custom", {"lam": 1.0, "c": 0.0}, "1", "-2*lam*exp(u)").family is not m1.family
    assert make_model("rod", {"r": 2.0, "alpha": 0.5}).family is not make_model("double-well", {"alpha": 0.5}).family


@pytest.mark.parametrize("name, params, a, b", MODELS[:4])
def test_the_parameter_derivative_of_the_gradient_is_the_central_difference(name, params, a, b):
    mesh = make_mesh(3.0, 20)
    u = np.random.default_rng(1).uniform(0.1, 1.0, mesh.n)
    m = make_model(name, params, a, b)
    e, g, H, gp = energy_parameter_derivatives(Problem(m, mesh), u)
    assert gp.shape == (mesh.n, len(params))
    for j, k in enumerate(m.family.names):
        d = 1e-5 * max(1.0, abs(params[k]))
        hi = energy_derivatives(Problem(make_model(name, {**params, k: params[k] + d}, a, b), mesh), u)[1]
        lo = energy_derivatives(Problem(make_model(name, {**params, k: params[k] - d}, a, b), mesh), u)[1]
        np.testing.assert_allclose(gp[:, j], (hi - lo) / (2 * d), rtol=1e-6, atol=1e-7 * np.abs(gp[:, j]).max())


def test_a_parameter_that_no_expression_uses_has_a_zero_derivative_and_moves_nothing_else():
    mesh = make_mesh(3.0, 20)
    u = np.random.default_rng(2).uniform(0.1, 1.0, mesh.n)
    m = make_model("custom", {"unused": 5.0, "k": 2.0}, "1", "k*(u + 1)^2/2")
    e, g, H, gp = energy_parameter_derivatives(Problem(m, mesh), u)
    ref = make_model("custom", {"k": 2.0}, "1", "k*(u + 1)^2/2")
    e0, g0, H0, gp0 = energy_parameter_derivatives(Problem(ref, mesh), u)
    assert e == pytest.approx(e0, rel=1e-14)
    np.testing.assert_allclose(g, g0, rtol=1e-13, atol=1e-13)
    assert not gp[:, 0].any()
    np.testing.assert_allclose(gp[:, 1], gp0[:, 0], rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(m.evaluate("da", u), 0.0)


def test_a_preset_whose_code_needs_numbers_gets_no_family_and_still_works(monkeypatch):
    import math as _math
    from rodopt import models
    monkeypatch.setitem(models.PRESETS, "sqrt-k", ({"k": (lambda v: v > 0, "")},
                        lambda p: ((lambda u: 1.0 + 0.0 * u), (lambda u: _math.sqrt(p["k"]) * u ** 2))))
    m = make_model("sqrt-k", {"k": 4.0})
    assert m.family is None
    mesh = make_mesh(2.0, 10)
    u = np.linspace(0.0, 1.0, mesh.n)
    assert energy_derivatives(Problem(m, mesh), u)[0] == pytest.approx(_energy_by_numpy(m, mesh.x, u), rel=1e-12)


def test_a_model_without_family_has_no_parameter_derivative():
    m = make_model("custom", {"lam": 0.7}, "1", "-2*lam*exp(u)")
    p = Problem(rodopt.Model(m.name, m.params, m.a, m.b), make_mesh(1.0, 10), 0.0, 0.0, ())
    assert energy_parameter_derivatives(p, np.zeros(p.mesh.n))[3] is None


def _bratu_family(scale=1.0, ends=False):
    mesh = make_mesh(1.0, 41)

    def at(lam):
        return Problem(make_model("custom", {"lam": scale * lam}, "1", "-2*lam*exp(u)"), mesh,
                       0.1 * lam if ends else 0.0, 0.0, ())
    return Family(at, 1.0, ContinuationOptions())


@pytest.mark.parametrize("scale", [1.0, 2.5])
def test_the_exact_G_lambda_agrees_with_the_difference_quotient(scale):
    fam = _bratu_family(scale)
    lam = 1.3
    v = 0.2 * np.sin(np.pi * fam.x[1:-1])
    A = np.zeros(0, int)
    exact = fam.r_lam(v, np.zeros(0), lam, A)
    assert fam._exact_lam(lam) == pytest.approx([scale], rel=1e-8)
    d = 1e-5
    fd = (fam.residual(v, np.zeros(0), lam + d, A)[0] - fam.residual(v, np.zeros(0), lam - d, A)[0]) / (2 * d)
    np.testing.assert_allclose(exact, fd, rtol=1e-7, atol=1e-9 * np.abs(fd).max())
    assert np.abs(exact).max() > 0                     # λ does enter G


def test_the_exact_route_is_not_taken_when_the_ends_move_with_lambda():
    fam = _bratu_family(ends=True)
    assert fam._exact_lam(1.3) is None
    v = 0.2 * np.sin(np.pi * fam.x[1:-1])
    col = fam.r_lam(v, np.zeros(0), 1.3, np.zeros(0, int))
    # the end value 0.1 λ enters the first free node's gradient: the quotient sees it
    lam, d = 1.3, 1e-5
    fd = (fam.residual(v, np.zeros(0), lam + d, np.zeros(0, int))[0]
          - fam.residual(v, np.zeros(0), lam - d, np.zeros(0, int))[0]) / (2 * d)
    np.testing.assert_allclose(col, fd, rtol=1e-8, atol=1e-10 * np.abs(fd).max())


def _tridiagonal(n, shift, seed):
    rng = np.random.default_rng(seed)
    main = 2.0 + 0.3 * rng.standard_normal(n) - shift
    off = -1.0 + 0.1 * rng.standard_normal(n - 1)
    return np.diag(main) + np.diag(off, 1) + np.diag(off, -1)


@pytest.mark.parametrize("shift, seed", [(0.0, 0), (0.5, 1), (1.0, 2), (3.0, 3), (4.5, 4)])
def test_the_lowest_eigenpairs_give_the_morse_index_and_the_mode_nearest_zero(shift, seed):
    n = 60
    H = _tridiagonal(n, shift, seed)
    m = np.random.default_rng(seed + 10).uniform(0.5, 1.5, n)
    C = np.zeros((0, n))
    mu_all, V_all = spectrum(H, m, C, True)
    mu, V = lowest_spectrum(H, m, C, True, 2)
    assert mu.size >= 2
    assert int((mu < 0).sum()) == int((mu_all < 0).sum())
    np.testing.assert_allclose(mu, mu_all[:mu.size], rtol=1e-10, atol=1e-10 * np.abs(mu_all).max())
    j, j_all = int(np.argmin(np.abs(mu))), int(np.argmin(np.abs(mu_all)))
    assert mu[j] == pytest.approx(mu_all[j_all], rel=1e-10, abs=1e-12)
    # the same mode up to sign (both signed by their largest entry), unit in the mass norm
    assert math.sqrt(float(m @ V[:, j] ** 2)) == pytest.approx(1.0, rel=1e-10)
    assert abs(float(m @ (V[:, j] * V_all[:, j_all]))) == pytest.approx(1.0, rel=1e-8)
