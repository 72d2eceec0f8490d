"""The contact measure: polish, atoms, g, H and the theorem's certificate, against the exact solution."""

import json
from dataclasses import replace

import numpy as np
from scipy.integrate import trapezoid
import pytest
from scipy.optimize import brentq

from rodopt.exact import exact_simple
from rodopt import Direct, Problem, make_mesh, make_model, solve
from rodopt.analysis import compare_with_theorem
from rodopt.api import analyze
from rodopt.io import summary
from rodopt.cli import main
from rodopt.theory import predict, statement_weights

SIMPLE = make_model("simple")


def analysed(T, per_turn):
    # IPOPT's interior point on purpose (the default cold path of this convex QP is the exact
    # KKT point of FromCoarse): these tests are about the polish of interior-point multipliers
    p = Problem(SIMPLE, make_mesh(T, per_turn))
    s = solve(p, Direct())
    assert s.success
    return p, s, analyze(s, p, unconstrained=False)


@pytest.fixture(scope="module", params=[(20.0, 200), (4.91635, 200), (20.0, 100), (4.91635, 100)],
                ids=lambda v: f"T{v[0]}-{v[1]}")
def case(request):
    T, n = request.param
    return T, n, exact_simple(T), *analysed(T, n)


def test_atoms_match_the_exact_solution(case):
    T, n, ex, p, s, an = case
    h = 1.0 / n
    g1 = ex.atoms[:, 1].max()
    assert an.atoms.shape[0] == ex.atoms.shape[0]
    # 200 per turn: the bounds.  100 per turn: the errors are first order in h
    # (T = 20: 1.7e-4, 7.8e-5, 3.7e-5 for positions and 7.5e-5, 3.6e-5, 1.8e-5 for weights
    # at 100, 200, 400 per turn), so h/20 and h/50 · g1 hold with a margin of 2.5 or more.
    pos_tol, w_tol, x0_tol = (1e-3, 1e-3 * g1, 2e-3) if n == 200 else (h / 20, h / 50 * g1, h / 5)
    assert np.abs(an.atoms[:, 0] - ex.atoms[:, 0]).max() < pos_tol
    assert np.abs(an.atoms[:, 1] - ex.atoms[:, 1]).max() < w_tol
    assert abs(an.x0 - ex.x0) < x0_tol
    assert an.diffuse_mass <= 1e-3 * an.force.sum()
    assert an.passed, {k: v for k, v in an.theory.items() if not v.passed}


def test_polish_concentrates_the_measure(case):
    T, n, ex, p, s, an = case
    assert an.kkt.converged
    # IPOPT's multipliers spread over many windows; the polished ones sit on the atoms
    spread = np.count_nonzero(s.force > 1e-9 * s.force.max())
    assert np.count_nonzero(an.force) <= 3 * an.atoms.shape[0] < spread
    assert an.kkt.residual_after["stationarity"] < 1e-9 and an.kkt.residual_after["complementarity"] < 1e-12
    assert an.kkt.residual_after["primal"] <= 10 * s.tol * 1.0 + 1e-15
    assert an.force.sum() == pytest.approx(s.force.sum(), rel=1e-5)


def test_contact_interval_ends_from_B(case):
    # B vanishes to third order at the ends, so the threshold √tol misplaces them by
    # about (√tol / c)^(1/3): measured ≤ 0.031 here.
    T, n, ex, p, s, an = case
    (a, b), = s.contact_intervals()
    assert abs(a - ex.x0) < 0.04 and abs(b - (T - 1 - ex.x0)) < 0.04


def test_contact_set_from_the_polished_solution(case):
    # With the polished u, B is ±10·tol on ω_c and the threshold 100·tol finds the ends
    # to 7e-4 (T = 20) / 9e-4–2.3e-3 (T = 4.91635) at 100–200 per turn.
    T, n, ex, p, s, an = case
    a, b = summary(s, an)["contact"]["omega_c_hull"]
    assert abs(a - ex.x0) < 3e-3 and abs(b - (T - 1 - ex.x0)) < 3e-3


def test_single_contact_point_is_reported_as_a_point():
    s = solve(Problem(SIMPLE, make_mesh(3.3, 100)))
    c = summary(s)["contact"]
    assert c["intervals"] == [] and c["points"] == [pytest.approx(1.15, abs=0.011)]


def test_atom_positions_converge_first_order():
    ex = exact_simple(20.0)
    ns = np.array([100, 200, 400])
    errs = []
    for n in ns:
        _, _, an = analysed(20.0, n)
        errs.append([np.abs(an.atoms[:, 0] - ex.atoms[:, 0]).max(), np.abs(an.atoms[:, 1] - ex.atoms[:, 1]).max()])
    errs = np.array(errs)
    slopes = -np.polyfit(np.log(ns), np.log(errs), 1)[0]
    assert np.all((0.8 <= slopes) & (slopes <= 1.3)), (errs, slopes)
    assert errs[-1, 0] < 5e-5 and errs[-1, 1] < 3e-5


def _T_integer(P):
    """T at which the contact interval of the simple model has length exactly P − 1 + 1 = P."""
    return brentq(lambda T: T - 1 - 2 * exact_simple(T).x0 - P, P + 3.3, P + 3.9, xtol=1e-12)


def test_integer_case():
    T = _T_integer(3)
    ex = exact_simple(T)
    assert len(ex.atoms) == 4          # P + 1 atoms of weight G = 1
    p, s, an = analysed(T, 100)
    assert an.prediction.case == "integer" and an.prediction.P == 3
    assert an.atoms.shape[0] == 4      # P + 1 atoms of weight G each
    assert np.allclose(an.atoms[:, 1], an.G, rtol=2e-3)
    assert an.passed, {k: v for k, v in an.theory.items() if not v.passed}


def test_single_point_case():
    p, s, an = analysed(3.3, 100)
    ex = exact_simple(3.3)
    assert an.prediction.case == "point" and an.atoms.shape[0] == 1
    assert an.atoms[0, 0] == pytest.approx(1.15, abs=1e-12)
    assert an.atoms[0, 1] == pytest.approx(ex.atoms[0, 1], rel=1e-3)
    assert an.G == pytest.approx(an.atoms[0, 1], rel=1e-6)     # g = m on [x0, x0 + 1]
    assert an.passed


def test_no_contact_case():
    p, s, an = analysed(2.5, 50)
    assert an.prediction is None and an.atoms.shape[0] == 0 and an.passed


def test_planted_failures_are_caught():
    p, s, an = analysed(4.91635, 100)
    moved = an.atoms.copy()
    moved[1, 0] += 0.05                                      # shift one atom
    assert not compare_with_theorem(p, replace(an, atoms=moved))["atom_positions"].passed
    heavier = an.atoms.copy()
    heavier[0, 1] *= 1.1                                      # wrong weight
    assert not compare_with_theorem(p, replace(an, atoms=heavier))["atom_weights"].passed
    bent = replace(an.kkt, u=an.kkt.u + 0.01 * np.sin(np.pi * p.mesh.x / p.mesh.T) * (p.mesh.x < 2))
    assert not compare_with_theorem(p, replace(an, kkt=bent))["mirror_symmetry"].passed
    noisy = replace(an, g=an.g * (1 + 0.05 * np.cos(40 * np.arange(an.g.size))))
    assert not compare_with_theorem(p, noisy)["g_values"].passed


def test_prediction_formulas():
    pr = predict(1.0, 3.4, 0.7)                  # L = 2.4: P = 3, p = 0.4
    assert pr.case == "interval" and pr.P == 3 and pr.p == pytest.approx(0.4)
    assert pr.g1 == pytest.approx(0.7 * 3 / 3.6) and pr.g2 == pytest.approx(4 * pr.g1 / 3)
    assert pr.atoms[:, 1].sum() == pytest.approx((pr.P + 1) * pr.g1)
    assert pr.p * pr.g1 + (1 - pr.p) * pr.g2 == pytest.approx(0.7)
    # g(x) integrates to G over any window on the contact interval
    xs = np.linspace(1.0, 3.4, 7)
    for x in xs:
        t = np.linspace(x, x + 1, 200001)
        assert trapezoid(pr.g(t), t) == pytest.approx(0.7, abs=1e-4)
    # the statement's misprinted weights differ unless G = 1
    assert not np.allclose(statement_weights(pr), pr.atoms[:, 1])
    assert np.allclose(statement_weights(predict(1.0, 3.4, 1.0)), predict(1.0, 3.4, 1.0).atoms[:, 1])


def test_rod_coil_has_the_proof_weights_not_the_statement_ones(root):
    from rodopt import Config
    cfg = Config.from_yaml(root / "configs" / "rod.yaml", ["mesh.per_turn=50"])
    s = solve(cfg)
    an = analyze(s)
    assert an.passed and abs(an.G - 1) > 0.4                 # G ≈ 0.5 ≠ 1
    pr = an.prediction
    assert np.abs(an.atoms[:, 1] - pr.atoms[:, 1]).max() < 1e-3
    assert np.abs(an.atoms[:, 1] - statement_weights(pr)).max() > 0.1


def test_cli_solve_check_plot(tmp_path, capsys):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("domain: {T: 4.91635}\nmesh: {per_turn: 50}\n")
    out = tmp_path / "o"
    assert main(["solve", str(cfg), "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    c = s["contact"]
    for key in ("atoms", "diffuse_mass", "x0", "x1", "G", "g1", "g2", "P", "p"):
        assert key in c
    assert len(c["atoms"]) == 4 and c["P"] == 2 and s["theory"]["passed"] is True
    assert s["kkt"]["residual_before"] > 0 and "residual_after" in s["kkt"]
    import xarray as xr
    with xr.open_dataset(out / "solution.nc", engine="h5netcdf") as ds:
        assert {"f", "g", "H", "atom_position", "atom_weight"} <= set(ds.variables)
    assert main(["check", str(out)]) == 0
    assert "all checks passed" in capsys.readouterr().out
    assert main(["plot", str(out)]) == 0
    for name in ("fg.png", "fg.pdf", "forces.png", "forces.pdf"):
        assert (out / name).stat().st_size > 1000
    assert main(["check", str(tmp_path / "nowhere")]) == 2


def test_check_exit_4_when_a_check_fails(tmp_path, capsys, monkeypatch):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("domain: {T: 4.91635}\nmesh: {per_turn: 50}\n")
    out = tmp_path / "o"
    main(["solve", str(cfg), "--out", str(out), "--quiet"])
    import rodopt.analysis as A
    real = A.predict
    monkeypatch.setattr(A, "predict", lambda x0, x1, G, **kw: real(x0, x1, 1.3 * G, **kw))
    assert main(["check", str(out)]) == 4
    assert "FAIL" in capsys.readouterr().out


@pytest.mark.slow
def test_fine_mesh_atoms_split_over_two_windows_are_one_atom():
    # at 800 per turn the polished measure puts some atoms on two windows 2h apart; they
    # are one atom each (with a 1.5 h gap this gave 8 atoms instead of the theorem's 4)
    from rodopt import Problem, SolverOptions, make_mesh, make_model
    from rodopt.exact import exact_simple
    from rodopt.solve import solve_problem
    T = 4.91635
    p = Problem(make_model("simple"), make_mesh(T, 800))
    an = analyze(solve_problem(p, SolverOptions()), p, unconstrained=False)
    ex = exact_simple(T)
    assert an.atoms.shape[0] == len(ex.atoms) == 4
    assert np.abs(an.atoms[:, 0] - ex.atoms[:, 0]).max() < 1e-4


@pytest.mark.parametrize("T, per_turn", [(80.0, 100), pytest.param(20.0, 800, marks=pytest.mark.slow)])
def test_long_domains_and_fine_meshes_keep_the_atoms_of_the_exact_solution(T, per_turn):
    # T = 80: the light atoms where a family's weights run out are spread over ~7 h with
    # satellites of a few % (146 + 6 runs before the satellite merge); 800 per turn: the
    # exact B_i between the atoms are ~h³ = 2e-9, below the polish's old tolerance 1e-9
    # (24 atoms too many).  Both counts and positions now match the exact solution.
    p, s, an = analysed(T, per_turn)
    ex = exact_simple(T)
    assert an.kkt.converged and an.atoms.shape[0] == ex.atoms.shape[0]
    assert an.diffuse_mass <= 1e-3 * an.force.sum()
    heavy = ex.atoms[:, 1] >= 0.05 * ex.atoms[:, 1].max()
    assert np.abs(an.atoms[heavy, 0] - ex.atoms[heavy, 0]).max() < 1.0 / per_turn
    assert an.passed, {k: v.error for k, v in an.theory.items() if not v.passed}
