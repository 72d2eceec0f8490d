"""The rod model in earnest: the coil, escapes, multistart, second order, length constraint, 3D figure."""

import math

import numpy as np
import pytest

from rodopt import Config, make_mesh, make_model
from rodopt import Length, build, build_problem, solve
from rodopt.api import analyze
from rodopt.cli import main
from rodopt.diagnostics import diagnose, escape_threshold
from rodopt.kkt import second_order
from rodopt.solve import solve_problem
from rodopt.theory import coil_stability
from rodopt.transcribe import Problem

ROD = {"model": {"name": "rod", "params": {"r": 2.0, "alpha": 0.5}}, "domain": {"T": 6}}


def rod_config(per_turn, **solver):
    return Config.from_dict({**ROD, "mesh": {"per_turn": per_turn}, "solver": solver})


def escape_start(problem):
    """u ≡ −1 inside, the ends at 1: the planted start that escapes to |u| in the thousands."""
    x = problem.mesh.x
    return np.where((x > 0.5) & (x < problem.mesh.T - 0.5), -1.0, 1.0)


def solved(cfg):
    """(problem, solution) of a configuration, through its configured method."""
    return build(cfg).problem, solve(cfg)


def test_coil_from_the_default_start_is_a_certified_local_minimizer():
    energies = {}
    for n in (25, 50, 100):
        p, sol = solved(rod_config(n))
        assert sol.success
        energies[n] = sol.energy
        if n == 50:
            an = analyze(sol, p)
            d = an.diagnostics
            assert np.abs(sol.u).max() <= 1.5
            assert an.passed, {k: v for k, v in an.theory.items() if not v.passed}
            assert d.degenerate is False and d.reasons == []
            assert d.local_min is True and d.min_reduced_hessian_eig > 0.5   # 0.899 at 50 per turn
    # O(h²): successive differences shrink by 4
    order = math.log2((energies[25] - energies[50]) / (energies[50] - energies[100]))
    assert 1.7 <= order <= 2.3, order


def test_multistart_finds_the_coil_and_flags_the_escapes():
    p, sol = solved(rod_config(30, multistart=5, seed=0))
    minima = sol.multistart.minima
    coils = [m for m in minima if m.success and not m.degenerate]
    escapes = [m for m in minima if m.degenerate]
    assert coils and escapes
    assert all(m.u_max_abs <= 1.5 for m in coils)
    assert all(m.u_max_abs > escape_threshold(p.model) and "escape" in m.reasons[0] for m in escapes)
    # the returned solution is the best non-degenerate one, though escapes go lower
    assert sol.energy == pytest.approx(min(m.energy for m in coils))
    assert np.abs(sol.u).max() <= 1.5


def test_multistart_is_given_its_diagnosis_and_without_one_says_so():
    """The diagnosis is passed in (the methods stand below the analysis): with it the escapes are
    flagged, without it nothing is called degenerate and every record says it was not diagnosed."""
    from dataclasses import replace
    from rodopt.methods import NOT_ASSESSED, Multistart
    setup = build(rod_config(20, multistart=2, seed=0))
    assert isinstance(setup.method, Multistart) and setup.method.assess is not None
    judged = setup.method.solve(setup.problem, setup.options).multistart.minima
    bare = replace(setup.method, assess=None).solve(setup.problem, setup.options).multistart.minima
    assert any(m.degenerate for m in judged) and all(m.atoms is not None for m in judged if m.success)
    assert not any(m.degenerate for m in bare) and all(m.reasons == [NOT_ASSESSED] for m in bare)
    assert all(m.atoms is None and m.local_min is None for m in bare)
    # the same end states, told apart by energy: the lowest energies agree
    assert min(m.energy for m in bare) == pytest.approx(min(m.energy for m in judged), rel=1e-9)


def test_planted_escape_is_degenerate_and_the_refinement_disagrees():
    p = build_problem(rod_config(30))          # (at 40 per turn this start happens to find the coil)
    sol = solve_problem(p, guess=escape_start(p))
    d = diagnose(p, sol, None, refine=True)
    assert d.degenerate and d.u_max_abs > 100
    assert any("escape" in r for r in d.reasons)
    assert any("refine" in r for r in d.reasons)        # the energy or the solve changes with h


def test_length_constraint_removes_the_escape_and_its_multiplier_is_the_tension():
    p, coil = solved(rod_config(30))
    L = float(Length(1.0, radius=2.0).cells(p.mesh, coil.u).sum())
    cfg = Config.from_dict({**ROD, "mesh": {"per_turn": 30}, "constraint": {"length": L}})
    q = build_problem(cfg)
    sol = solve_problem(q, guess=escape_start(q), config=cfg.to_dict())
    assert sol.success and np.abs(sol.u).max() <= 1.5                     # the coil, not an escape
    assert sol.energy == pytest.approx(coil.energy, abs=1e-7)
    assert abs(sol.constraints["length"]["tension"]) < 1e-5         # the coil has this length freely
    # a 1 % longer rod, continued from the coil: the multiplier is dF/dL
    sols = {}
    for dl in (-1e-3, 0.0, 1e-3):
        c = Config.from_dict({**ROD, "mesh": {"per_turn": 30}, "constraint": {"length": 1.01 * L + dl}})
        r = build_problem(c)
        sols[dl] = solve_problem(r, guess=coil.u, config=c.to_dict())
        assert sols[dl].success and np.abs(sols[dl].u).max() <= 1.5
    tension = sols[0.0].constraints["length"]["tension"]
    fd = (sols[1e-3].energy - sols[-1e-3].energy) / 2e-3
    assert tension > 0.01 and fd == pytest.approx(tension, rel=1e-3)
    an = analyze(sols[0.0])
    assert an.diagnostics.local_min is True


def test_second_order_check_convex_and_saddle():
    p, sol = solved(Config.from_dict({"domain": {"T": 6}, "mesh": {"per_turn": 50}}))
    an = analyze(sol, p)
    assert an.diagnostics.local_min is True                 # convex: always
    # u ≡ 0 for the double well b = α(1 − u²)²: f = 0, the windows only weakly active;
    # for α = 35 the hump of b at 0 beats the stiffness: a saddle
    for alpha, local in ((1.0, True), (35.0, False)):
        q = Problem(make_model("double-well", {"alpha": alpha}), make_mesh(1.0, 100), u_left=0, u_right=0)
        so = second_order(q, np.zeros(q.mesh.n), np.zeros(len(q.windows)))
        assert so.local_min is local
        # smallest eigenvalue of 2v'' ... : 2π² − 4α (mode sin πx)
        assert so.min_eig == pytest.approx(2 * math.pi ** 2 - 4 * alpha, rel=1e-3)


@pytest.mark.parametrize("r", [1.1, 1.3, 2.0])
def test_coil_stability_criterion_matches_the_second_order_check(r, monkeypatch):
    import rodopt.kkt as kkt
    model = make_model("rod", {"r": r, "alpha": 0.5})
    kappa = coil_stability(model)
    assert kappa["kappa"] == pytest.approx(2 - 3 / r ** 2)
    assert kappa["stable"] is (r * r > 1.5)
    # the uniform coil u ≡ 0 with two contacts per turn (p = 1/2): the null space holds sin 2πx
    p = Problem(model, make_mesh(6.0, 80), u_left=0, u_right=0)
    starts = p.mesh.x[p.windows[:, 0]]
    f = np.where(np.abs(2 * starts - np.round(2 * starts)) < 1e-9, 1.0, 0.0)
    so = second_order(p, np.zeros(p.mesh.n), f)
    assert so.local_min is kappa["stable"]
    assert so.min_eig == pytest.approx(kappa["kappa"], abs=0.01)
    monkeypatch.setattr(kkt, "DENSE_MAX", 0)                             # the sparse Lanczos path
    assert second_order(p, np.zeros(p.mesh.n), f).min_eig == pytest.approx(so.min_eig, abs=1e-8)


def test_homotopy_start_reports_where_contact_is_lost():
    cfg = Config.from_dict({"model": {"name": "rod", "params": {"r": 1.0, "alpha": 1 / (2 * math.pi)}},
                            "domain": {"T": 6}, "mesh": {"per_turn": 30},
                            "solver": {"initial_guess": "homotopy", "homotopy_steps": 10}})
    p, sol = solved(cfg)
    path = sol.start.path
    assert [q.s for q in path] == pytest.approx(np.linspace(0, 1, 11))
    assert path[0].contact and not path[-1].contact
    assert 0.5 <= sol.start.contact_lost_at <= 0.9              # measured before: near 0.7
    assert sol.iterations == sum(q.iterations for q in path)


def test_simple_start_and_the_summary_blocks(tmp_path):
    import json
    cfg = tmp_path / "c.yaml"
    cfg.write_text("model: {name: rod, params: {r: 2.0, alpha: 0.5}}\ndomain: {T: 4}\nmesh: {per_turn: 30}\n"
                   "solver: {initial_guess: simple, multistart: 2}\n")
    out = tmp_path / "o"
    assert main(["solve", str(cfg), "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert {"degenerate", "reasons", "min_reduced_hessian_eig", "local_min", "coil"} <= set(s["diagnostics"])
    assert s["multistart"]["starts"] == 3 and s["multistart"]["minima"][0]["starts"]
    assert main(["plot", str(out), "--3d"]) == 0
    assert (out / "rod3d.png").stat().st_size > 10_000 and (out / "rod3d.pdf").is_file()


def test_escape_threshold_of_the_presets():
    assert escape_threshold(make_model("simple")) == math.inf
    # rod: (1 + u²)^{5/2} = 1000
    assert escape_threshold(make_model("rod", {"r": 2, "alpha": 0.5})) == pytest.approx(
        math.sqrt(10 ** 1.2 - 1), rel=1e-2)
