"""The numbers of docs/paper.md, checked against references (not against themselves)."""

import importlib.util

import numpy as np
from scipy.integrate import trapezoid
import pytest

from rodopt import Problem, make_mesh, make_model, solve
from rodopt.exact import exact_simple


@pytest.fixture(scope="module")
def paper(root):
    spec = importlib.util.spec_from_file_location("paper", root / "benchmarks" / "paper.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_compare_direct_within_its_discretization_error(paper):
    c = paper.compare(per_turn=50)
    assert abs(c["E_direct"] - c["E_exact"]) < 5e-5 and c["u_max_diff"] < 5e-5
    assert np.abs(c["atoms_direct"] - c["atoms_exact"]).max() < 1e-3


def test_x0_and_limits(paper):
    rows, spots = paper.x0_and_energy_vs_T([40.0], direct_Ts=[20.0], per_turn=50)
    assert rows[0][1] == pytest.approx(exact_simple(40.0).x0)
    # direct x0 against the exact one, and both approach ln(2 + √3)
    assert spots[0][1] == pytest.approx(exact_simple(20.0).x0, abs=2e-3)   # h/10 at 50 per turn
    assert abs(rows[0][1] - paper.LN) < 3e-3 and abs(rows[0][2] - paper.LIMIT) < 1e-4
    assert paper.LIMIT == pytest.approx(2.147144, abs=1e-6)


def test_misprint_table_uses_measured_weights(paper):
    mp = paper.misprint(per_turn=50)
    assert abs(mp["G"] - 1) > 0.4
    assert np.abs(mp["measured"][:, 1] - mp["proof"]).max() < 1e-3 < np.abs(mp["measured"][:, 1] - mp["statement"]).max()


def test_poincare_constant(paper):
    pc = paper.poincare()
    assert pc["c"] == pytest.approx(0.0495, abs=1e-4) and pc["c_fe"] == pytest.approx(pc["c"], rel=1e-3)
    assert pc["a"] == pytest.approx(0.22, abs=5e-3) and pc["b"] == pytest.approx(4.49, abs=5e-3)
    # the optimizer v = a + cos(b(1 − x)) has v(0) = 0 and ∫v = 0
    x = np.linspace(0, 1, 200001)
    v = pc["a"] + np.cos(pc["b"] * (1 - x))
    assert abs(v[0]) < 1e-12 and abs(trapezoid(v, x)) < 1e-9


def test_double_well_example_2(paper):
    alpha = 35.0
    # F(sin 2πx) = 2π² + 3α/8, by quadrature of the functional itself
    x = np.linspace(0, 1, 200001)
    w = np.sin(2 * np.pi * x)
    F = trapezoid((2 * np.pi * np.cos(2 * np.pi * x)) ** 2 + alpha * (1 - w ** 2) ** 2, x)
    assert F == pytest.approx(2 * np.pi ** 2 + 3 * alpha / 8, rel=1e-9)
    (_, free_eq, _, sym_eq, _, f_sin), = paper.double_well([alpha], "=", per_turn=100)
    (_, free_ge, _, sym_ge, _, _), = paper.double_well([alpha], ">=", per_turn=100)
    # equality reading: free ≤ F(sin 2πx) < α = min over symmetric u (u ≡ 0, Poincaré with d = 1/2)
    assert free_eq < f_sin < alpha and sym_eq == pytest.approx(alpha, abs=1e-9)
    # printed reading: the minimizer is a positive bump, symmetric, so the claim fails
    assert free_ge == pytest.approx(sym_ge, abs=1e-8)
    direct = solve(Problem(make_model("double-well", {"alpha": alpha}), make_mesh(1.0, 100), u_left=0, u_right=0))
    assert direct.energy >= free_ge - 1e-9
