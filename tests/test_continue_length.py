"""Continuation with a length constraint: its tension as one more unknown, checked against solves."""

import csv
import json

import numpy as np
import pytest
import scipy.linalg as sla

from rodopt import Config, Length, build_problem, solve
from rodopt.build import continuation_family
from rodopt.cli import main
from rodopt.continuation import ContinuationOptions, follow_branch
from rodopt.kkt import energy_derivatives
from rodopt.mesh import window_matrix
from rodopt.solve import solve_problem

ROD = {"model": {"name": "rod", "params": {"r": 2.0, "alpha": 0.5}}, "domain": {"T": 4}, "mesh": {"per_turn": 30}}


@pytest.fixture(scope="module")
def L0():
    """1 % above the length of the free coil (τ ≈ 0.03): a contact interval, no event up to 51.9."""
    cfg = Config.from_dict(ROD)
    coil = solve(cfg)
    return 1.01 * float(Length(1.0, radius=2.0).cells(build_problem(cfg).mesh, coil.u).sum())


def _cfg(L):
    return Config.from_dict({**ROD, "constraint": {"length": L}})


def _check_against_solves(problem_at, branch, picks):
    for q in (branch.points[k] for k in picks):
        sol = solve_problem(problem_at(q.param), guess=q.u)
        assert sol.success and q.certified
        assert q.energy == pytest.approx(sol.energy, rel=1e-7)
        assert q.tension == pytest.approx(sol.constraints["length"]["tension"], abs=1e-6)
        assert q.constraints["length"]["achieved"] == pytest.approx(q.param if problem_at(q.param).integrals[0].value
                                                                    == q.param else q.constraints["length"]["value"],
                                                                    rel=1e-10)


def test_length_continuation_agrees_with_solves_and_its_tension_is_dF_dL(L0):
    problem_at = continuation_family(_cfg(L0), "constraint.length")
    res = follow_branch(problem_at, L0, L0, L0 + 0.25, None, direction=+1, options=ContinuationOptions(tol=1e-10))
    b = res.branches[0]
    assert b.ends[1] == "end of range" or b.points[-1].param == pytest.approx(L0 + 0.25)
    assert len(b.points) >= 4 and all(p.certified and p.morse_index == 0 for p in b.points)
    _check_against_solves(problem_at, b, [0, len(b.points) // 2, -1])
    # the envelope theorem: dF*/dL = τ; the central difference of consecutive points is O(ΔL²)
    L, F, tau = b.param, b.energy, np.array([p.tension for p in b.points])
    fd = np.diff(F) / np.diff(L)
    mid = 0.5 * (tau[1:] + tau[:-1])
    dL = np.diff(L)
    assert np.all(np.abs(fd - mid) <= 0.5 * dL ** 2 + 1e-9)


def test_model_parameter_continuation_with_a_length_constraint(L0):
    cfg = _cfg(L0)
    problem_at = continuation_family(cfg, "model.params.alpha")
    res = follow_branch(problem_at, 0.5, 0.5, 0.525, None, direction=+1, options=ContinuationOptions(tol=1e-10))
    b = res.branches[0]
    assert b.param[-1] == pytest.approx(0.525) and all(p.certified for p in b.points)
    _check_against_solves(problem_at, b, [len(b.points) // 2, -1])
    # the length is held along the branch
    assert all(p.constraints["length"]["achieved"] == pytest.approx(L0, rel=1e-10) for p in b.points)


def _hand_morse(problem, p, with_length: bool) -> int:
    """Negative eigenvalues of H − τ∇²Q on the null space of [strong windows; ∇Q] (dense, by hand)."""
    mesh = problem.mesh
    con = problem.integrals[0]
    _, _, H = energy_derivatives(problem, p.u)
    eff = problem.effective({"length": {"tension": p.tension}})
    _, _, HL = energy_derivatives(eff, p.u)           # ∇²F − τ∇²Q: b − τq in the energy
    h = mesh.cells
    m = np.zeros(mesh.n)
    m[:-1] += 0.5 * h
    m[1:] += 0.5 * h
    W = window_matrix(mesh.x, problem.windows).toarray()[:, 1:-1]
    strong = p.force > 1e-6 * p.force.max()
    rows = [W[strong]]
    if with_length:
        # ∇Q_h by central differences of the NLP's own quadrature
        gq = np.zeros(mesh.n)
        for k in range(mesh.n):
            e = np.zeros(mesh.n)
            e[k] = 1e-6
            gq[k] = (con.cells(mesh, p.u + e).sum() - con.cells(mesh, p.u - e).sum()) / 2e-6
        rows.append(gq[1:-1][None, :])
    d = 1 / np.sqrt(m[1:-1])
    Z = sla.null_space(np.vstack(rows) * d[None, :])
    Hs = d[:, None] * HL.toarray()[1:-1, 1:-1] * d[None, :]
    mu = np.linalg.eigvalsh(Z.T @ Hs @ Z)
    return int((mu < -1e-8 * np.abs(mu).max()).sum()), mu


def test_morse_index_is_that_of_the_length_constrained_problem(L0):
    """The second variation is held on the null space of [strong windows; ∇Q]: the continued
    spectrum and Morse index are the hand-built ones with the length row, not those without it."""
    problem_at = continuation_family(_cfg(L0), "constraint.length")
    res = follow_branch(problem_at, L0, L0, L0 + 0.1, None, direction=+1, options=ContinuationOptions(tol=1e-10))
    for p in res.branches[0].points[::2]:
        prob = problem_at(p.param)
        (k_with, mu_with), (k_without, mu_without) = _hand_morse(prob, p, True), _hand_morse(prob, p, False)
        assert p.morse_index == k_with
        ev = p.stability.eigenvalues[:3]
        np.testing.assert_allclose(ev, mu_with[:3], rtol=1e-6)
        # without the row the reduced space is one larger and its lowest mode lower (interlacing)
        assert mu_without[0] < ev[0] - 1e-3 and mu_without.size == mu_with.size + 1


def test_cli_continue_in_the_length(tmp_path, L0, capsys):
    cfg = tmp_path / "rod.yaml"
    cfg.write_text(json.dumps({**ROD, "constraint": {"length": L0}}))
    out = tmp_path / "out"
    assert main(["continue", str(cfg), "--param", "constraint.length", "--from", str(L0), "--to", str(L0 + 0.15),
                 "--out", str(out), "--max-branches", "1"]) == 0
    rows = list(csv.DictReader(open(out / "branches.csv")))
    assert rows and "tension" in rows[0] and all(float(r["tension"]) > 0 for r in rows)
    assert list(rows[0])[:6] == ["branch", "point", "param", "energy", "stable", "morse_index"]
    assert (out / "special_points.json").is_file()
    capsys.readouterr()
    assert main(["continue", str(cfg), "--param", "constraint.length", "--from", str(L0), "--to", "45",
                 "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert "constraint.length" in err and "45" in err
    assert main(["continue", str(cfg), "--param", "domain.T", "--from", "4", "--to", "4.5"]) == 2
    assert "constraint.length" in capsys.readouterr().err


def test_the_public_stability_of_a_length_constrained_solution_is_the_continuations(L0):
    # rodopt.continuation.stability on a solve with the length held: the Lagrangian's curvature on
    # the constraint's tangent space, the same spectrum as the branch point's; a solution without
    # its tension is refused, not judged as another problem
    from dataclasses import replace
    from rodopt.continuation import stability
    problem_at = continuation_family(_cfg(L0), "constraint.length")
    res = follow_branch(problem_at, L0, L0, L0 + 0.02, None, direction=+1, options=ContinuationOptions(tol=1e-10))
    p = res.branches[0].points[-1]
    sol = res.solution(p)
    st = stability(problem_at(p.param), sol)
    np.testing.assert_allclose(st.eigenvalues[:3], p.stability.eigenvalues[:3], rtol=1e-8)
    assert st.morse_index == p.morse_index == 0
    with pytest.raises(ValueError, match="reports no tension"):
        stability(problem_at(p.param), replace(sol, constraints={}))
