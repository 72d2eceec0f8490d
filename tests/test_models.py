import numpy as np
import pytest

from rodopt.models import ModelError, make_model

U = np.linspace(-3, 3, 41)


def test_rod_preset_matches_the_formula():
    r, alpha = 2.0, 0.5
    m = make_model("rod", {"r": r, "alpha": alpha})
    s = np.sqrt(1 + U ** 2)
    assert np.allclose(m.evaluate("a", U), 1 / (4 * np.pi ** 2 * s ** 5), rtol=1e-14)
    assert np.allclose(m.evaluate("b", U), 1 / (r ** 2 * s ** 3) - alpha * (s - U) / s, rtol=1e-13)


def test_derivatives_by_ad_match_finite_differences():
    m = make_model("rod", {"r": 1.5, "alpha": 0.3})
    eps = 1e-6
    for f, df in (("a", "da"), ("b", "db"), ("db", "ddb")):
        fd = (m.evaluate(f, U + eps) - m.evaluate(f, U - eps)) / (2 * eps)
        assert np.allclose(m.evaluate(df, U), fd, rtol=1e-6, atol=1e-8)


def test_rod_second_derivative_at_zero_is_minus_three_over_r_squared():
    for r in (1.0, 2.0, 3.0):
        m = make_model("rod", {"r": r, "alpha": 0.7})
        assert m.evaluate("ddb", np.array([0.0]))[0] == pytest.approx(-3 / r ** 2, rel=1e-12)


def test_custom_expression_agrees_with_preset():
    c = make_model("custom", {"alpha": 35.0}, a="1", b="alpha*(1 - u^2)^2")
    d = make_model("double-well", {"alpha": 35.0})
    assert np.allclose(c.evaluate("b", U), d.evaluate("b", U))
    assert np.allclose(c.evaluate("db", U), d.evaluate("db", U))


@pytest.mark.parametrize("expr, value", [
    ("-u^2", -4.0), ("2^-1", 0.5), ("2^3^2", 512.0), ("(u+1)*(u-1)/3", 1.0), ("sqrt(u)*exp(0)", np.sqrt(2)),
    ("abs(-u) + log(exp(u)) + tanh(0) + sin(pi/2) + cos(0)", 6.0), ("1e-1*u", 0.2), ("u**2", 4.0),
])
def test_parser_precedence_and_functions(expr, value):
    m = make_model("custom", {}, a="1", b=expr)
    assert m.evaluate("b", np.array([2.0]))[0] == pytest.approx(value, rel=1e-14)


@pytest.mark.parametrize("expr, fragment", [
    ("u*q", "unknown name 'q'"), ("foo(u)", "unknown function 'foo'"), ("u+", "unexpected end of input"),
    ("2*(u", "expected ')'"), ("u $ 2", "unexpected character '$'"), ("__import__(u)", "unknown function '__import__'"), ("'os'", "unexpected character"),
    ("u u", "unexpected 'u'"), ("", "non-empty"),
])
def test_parser_rejects_with_a_message(expr, fragment):
    with pytest.raises(ModelError) as e:
        make_model("custom", {}, a="1", b=expr)
    assert str(e.value).startswith("model.b:")
    assert fragment in str(e.value)


def test_nonpositive_a_is_a_model_error():
    m = make_model("custom", {}, a="1 - u^2", b="u^2")
    with pytest.raises(ModelError, match=r"model\.a: a\(u\) must be positive"):
        m.check(-3, 3)
    make_model("custom", {}, a="1 + u^2", b="u^2").check(-3, 3)


def test_nonfinite_b_is_a_model_error():
    with pytest.raises(ModelError, match=r"model\.b: b\(u\) is not finite"):
        make_model("custom", {}, a="1", b="log(u)").check(-1, 1)


@pytest.mark.parametrize("name, params, fragment", [
    ("rod", {"r": -1.0, "alpha": 0.5}, "model.params.r: the cylinder radius must be > 0 (got -1.0)"),
    ("rod", {"alpha": 0.5}, "model.params.r: required"),
    ("simple", {"k": 1.0}, "model.params.k: unknown parameter"),
    ("rood", {}, "unknown model 'rood'; valid: simple, rod, double-well, custom"),
    ("rod", {"r": float("inf"), "alpha": 0.5}, "model.params.r: must be finite"),
])
def test_preset_parameter_errors(name, params, fragment):
    with pytest.raises(ModelError) as e:
        make_model(name, params)
    assert fragment in str(e.value)


def test_numbers_are_constant_expressions():
    m = make_model("custom", {}, a=1, b=0.25)
    assert np.array_equal(m.evaluate("a", U), np.ones_like(U)) and np.all(m.evaluate("b", U) == 0.25)
    for bad, fragment in ((True, "got True"), (float("inf"), "finite"), (10 ** 400, "integer of 401 digits"),
                          ([1], "got [1]")):
        with pytest.raises(ModelError, match=r"^model\.a: ") as e:
            make_model("custom", {}, a=bad, b="u^2")
        assert fragment in str(e.value)


def test_derivative_functions_are_built_once_per_model():
    m = make_model("rod", {"r": 2.0, "alpha": 0.5})
    assert m.derivatives()["ddb"] is m.derivatives()["ddb"]
    assert m.evaluate("a", np.zeros((2, 3))).shape == (2, 3) and m.evaluate("b", np.zeros(0)).shape == (0,)
    assert m.evaluate("a", np.float64(0.0)).shape == ()


@pytest.mark.parametrize("name, params, a, b, convex", [
    ("simple", {}, None, None, True),
    ("rod", {"r": 2.0, "alpha": 0.5}, None, None, False),
    ("double-well", {"alpha": 35.0}, None, None, False),
    ("custom", {}, "1/2", "(u+1)^2/2", True),
    ("custom", {"k": 2.0}, "1/2", "k*(u+1)^2/2", True),
    ("custom", {}, 1, "u", True),                          # b'' = 0: convex (linear)
    ("custom", {}, "1/2", "-u^2", False),                  # b'' < 0
    ("custom", {}, "1 + u^2", "u^2", False),               # a not constant: not known
    ("custom", {}, "1/2", "u^4", False),                   # convex, but not recognised (b not quadratic)
    ("custom", {}, "0/0", "u^2", False),                   # a = nan
    ("custom", {}, "1/2", "u^2 - 3*abs(u)", False),        # b'' = 2 off the kinks, yet not convex
])
def test_convexity_is_decided_symbolically(name, params, a, b, convex):
    assert make_model(name, params, a, b).convex is convex


@pytest.mark.parametrize("a, b, quadratic", [
    ("1/2", "(u+1)^2/2", True), (1, "u", True), ("1/2", "-u^2", True), ("1/2", "u^4", False),
    ("1 + u^2", "u^2", False),
    ("1/2", "u^2 - 3*abs(u)", False),                     # b'' = 2 wherever it exists: still not quadratic
    ("1/2", "(u+1)^2/2 + abs(u - 0.5)", False),
])
def test_a_quadratic_energy_is_found_symbolically_and_a_kink_is_not_one(a, b, quadratic):
    assert make_model("custom", {}, a, b).quadratic is quadratic


def test_blend_convexity_follows_the_blended_expressions():
    s, r = make_model("simple"), make_model("rod", {"r": 2.0, "alpha": 0.5})
    stiff = make_model("custom", {}, a=1, b="2*u^2")
    assert s.blend(r, 0.0).convex and not s.blend(r, 0.25).convex and not r.blend(s, 0.0).convex
    assert s.blend(stiff, 0.5).convex and r.blend(s, 1.0).convex
