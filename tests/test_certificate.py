"""The certificate tells the truth: it judges the solution it is given, every theorem check states
when it applies, and no correct solution off the paper's cases gets a false verdict."""

import json
from dataclasses import replace

import numpy as np
import pytest

import rodopt
from rodopt.cli import main
from rodopt.exact import exact_simple
from rodopt.io import load, summary, write_solution
from rodopt.mesh import primitive, window_integrals

#: The table: name -> (config without mesh, reference).  Each is solved at the default 100
#: per turn and held against an independent reference (the exact solution, or the same
#: problem 4× finer) before its verdicts are trusted.
CASES = {
    "simple T=20": ({"domain": {"T": 20}}, "exact"),
    "simple T=3 point": ({"domain": {"T": 3}}, "exact"),
    "simple T=3.7": ({"domain": {"T": 3.7}}, "exact"),
    "unequal ends 1, 0.2": ({"domain": {"T": 6, "u_left": 1, "u_right": 0.2}}, "fine"),
    "unequal ends 1, 2": ({"domain": {"T": 9, "u_left": 1, "u_right": 2}}, "fine"),
    "window 0.5": ({"domain": {"T": 4}, "constraint": {"window": 0.5}}, "fine"),
    "window 1.5": ({"domain": {"T": 8}, "constraint": {"window": 1.5}}, "fine"),
    "window 2": ({"domain": {"T": 10}, "constraint": {"window": 2}}, "fine"),
    "custom convex": ({"model": {"name": "custom", "params": {"k": 2}, "a": "1/2", "b": "k*(u+1)^2/2"},
                       "domain": {"T": 10}}, "fine"),
    "custom nonconvex cubic": ({"model": {"name": "custom", "a": "1/2", "b": "(u+1)^2/2 - 0.3*u^3"},
                                "domain": {"T": 5}}, "fine"),
    "custom nonconvex coercive": ({"model": {"name": "custom", "a": "1/2 + 0.1*u^2",
                                             "b": "(u+1)^2/2 + 0.1*cos(3*u)"}, "domain": {"T": 8}}, "fine"),
    "rod coil": ({"model": {"name": "rod", "params": {"r": 2.0, "alpha": 0.5}}, "domain": {"T": 6}}, "fine"),
    "boundary contact": ({"domain": {"T": 4, "u_left": -0.5, "u_right": -0.5}}, "fine"),
    "simple T=100": ({"domain": {"T": 100}}, "exact"),
}


def solved(cfg, per_turn=100):
    sol = rodopt.solve({**cfg, "mesh": {"per_turn": per_turn}})
    assert sol.success, sol.status
    return sol, rodopt.analyze(sol)


#: The polish loses two atoms of this case at 100 per turn (diffuse mass 17 %), so its theorem
#: checks fail on a correct solve: the one false verdict left on the table, until the polish is
#: fixed (strict: this test fails the suite as soon as the case passes, to be moved back).
KNOWN_FALSE: dict[str, str] = {}


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.xfail(strict=True, reason=KNOWN_FALSE[n]))
                                  if n in KNOWN_FALSE else n for n in CASES])
def test_no_false_verdict_on_a_correct_solution(name):
    cfg, ref = CASES[name]
    sol, an = solved(cfg)
    h = 1.0 / 100
    # the solve is right: the reference agrees to the discretization error (O(h²) energies)
    if ref == "exact":
        ex = exact_simple(cfg["domain"]["T"])
        assert abs(sol.energy - ex.energy) <= h * h * max(1.0, abs(ex.energy)) and len(an.atoms) == len(ex.atoms)
    else:
        fine = rodopt.solve({**cfg, "mesh": {"per_turn": 400}})
        assert abs(sol.energy - fine.energy) <= h * h * max(1.0, abs(fine.energy))
        assert len(rodopt.analyze(fine, unconstrained=False).atoms) == len(an.atoms)
    # so no verdict may be a FAIL: the certificate passes, each theorem check passes or does not apply
    assert an.certificate.passed, {k: (c.error, c.tolerance) for k, c in an.certificate.checks.items() if not c.passed}
    assert an.theory_passed is not False, {k: (c.error, c.tolerance) for k, c in an.theory.items()
                                           if c.applicable and not c.passed}
    for c in an.theory.values():
        assert (c.passed is None) == (not c.applicable) and (c.reason is None) == c.applicable


def test_the_certificate_judges_the_solution_it_is_given(tmp_path, capsys):
    sol, an = solved({"domain": {"T": 7.3}}, 50)
    assert an.certificate.passed
    bump = 0.1 * np.exp(-((sol.x - 3.0) / 0.3) ** 2)              # inside the contact interval
    u = sol.u + bump
    zeta = primitive(sol.x, u)
    pairs = rodopt.build_problem(rodopt.Config.from_dict(sol.config)).windows
    bent = replace(sol, u=u, zeta=zeta, B=window_integrals(sol.x, u, pairs, zeta))
    write_solution(tmp_path / "bent.nc", bent)
    assert main(["check", str(tmp_path / "bent.nc")]) == 4
    out = capsys.readouterr().out
    assert "CERTIFICATE" not in out and "SOME CHECKS FAILED: the certificate" in out
    cert = rodopt.analyze(load(tmp_path / "bent.nc")).certificate
    assert not cert.checks["stationarity"].passed and cert.checks["stationarity"].error > 1.0
    assert not cert.checks["polish_distance"].passed


def test_equality_windows_are_not_contact_and_the_theorem_does_not_apply(tmp_path, capsys):
    cfg = tmp_path / "eq.yaml"
    cfg.write_text("domain: {T: 5}\nconstraint: {kind: '='}\nmesh: {per_turn: 40}\n")
    assert main(["solve", str(cfg), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["contact"]["total_mass"] is None and s["contact"]["multiplier_sum"] < 0        # signed
    assert s["theory"]["applicable"] is False and s["theory"]["passed"] is None
    assert any("equalities" in r for r in s["theory"]["reasons"])
    assert all(c["applicable"] is False for k, c in s["theory"].items() if isinstance(c, dict))
    assert s["certificate"]["passed"] is True and s["certificate"]["checks"]["multiplier_signs"]["applicable"] is False
    assert main(["check", str(tmp_path / "o")]) == 0
    assert "the theorem does not apply" in capsys.readouterr().out


def test_no_windows_passes_nothing_trivially():
    sol, an = solved({"domain": {"T": 6}, "constraint": {"kind": "none"}}, 30)
    assert an.theory_passed is None and not an.theory["no_contact"].applicable
    assert an.certificate.passed


def test_boundary_contact_has_three_pieces_and_says_why_the_theorem_does_not_apply():
    sol, an = solved({"domain": {"T": 4, "u_left": -0.5, "u_right": -0.5}})
    assert len(an.pieces) == 3
    assert [pc.prediction.case for pc in an.pieces] == ["point", "interval", "point"]
    assert an.pieces[0].x0 == pytest.approx(0, abs=0.01) and an.pieces[-1].x0 == pytest.approx(3, abs=0.01)
    reasons = " ".join(an.theory_reasons)
    assert "touches the end" in reasons and "within one window of its ends" in reasons
    for k in ("atom_count", "atom_weights", "g_values", "equal_u", "slope_at_jumps"):
        assert not an.theory[k].applicable and an.theory[k].passed is None
    assert an.certificate.passed and an.theory_passed is True          # what applies (the mirror) passes
    s = summary(sol, an)
    assert len(s["contact"]["pieces"]) == 3 and s["theory"]["reasons"]
    assert [p["theorem_applies"] for p in s["contact"]["pieces"]] == [False, False, False]


@pytest.mark.parametrize("window", [0.5, 1.5, 2.0])
def test_the_window_length_scales_the_theorem(window):
    sol, an = solved({"domain": {"T": 4 * window + 2}, "constraint": {"window": window}}, 50)
    (pc,) = an.pieces
    pr = pc.prediction
    assert an.theory["atom_count"].passed and an.theory["atom_positions"].passed
    assert np.allclose(np.diff(pr.atoms[::2, 0]), window) or pr.case == "point"    # X_i = x0 + i w
    assert an.theory_passed is True


def test_planted_errors_still_fail():
    sol, an = solved({"domain": {"T": 4.91635}}, 100)
    p = rodopt.build_problem(rodopt.Config.from_dict(sol.config))
    from rodopt.analysis import certify, compare_with_theorem
    moved = an.atoms.copy()
    moved[1, 0] += 0.05
    assert not compare_with_theorem(p, replace(an, atoms=moved))["atom_positions"].passed
    heavier = an.atoms.copy()
    heavier[0, 1] *= 1.1
    assert not compare_with_theorem(p, replace(an, atoms=heavier))["atom_weights"].passed
    noisy = replace(an, g=an.g * (1 + 0.05 * np.cos(40 * np.arange(an.g.size))))
    assert not compare_with_theorem(p, noisy)["g_values"].passed
    # a perturbed u, and a violated window, are caught by the certificate of the given solution
    u = sol.u + 1e-3 * np.sin(np.pi * sol.x / sol.T)
    zeta = primitive(sol.x, u)
    perturbed = replace(sol, u=u, zeta=zeta, B=window_integrals(sol.x, u, p.windows, zeta))
    assert not certify(p, perturbed, an).checks["stationarity"].passed
    u = sol.u.copy()
    u[200:205] -= 0.5
    zeta = primitive(sol.x, u)
    dented = replace(sol, u=u, zeta=zeta, B=window_integrals(sol.x, u, p.windows, zeta))
    assert not certify(p, dented, an).checks["feasibility"].passed


def test_one_contact_set_from_the_analysis():
    sol, an = solved({"domain": {"T": 20}})
    ex = exact_simple(20.0)
    s = summary(sol, an)
    (a, b), = s["contact"]["intervals"]
    assert abs(a - ex.x0) <= 2e-2 and abs(b - (20 - 1 - ex.x0)) <= 2e-2           # 2h
    assert abs(a - ex.x0) < 1e-3                                                   # measured 1.3e-5
    (ra, rb), = s["contact"]["raw_intervals"]                                      # IPOPT's √tol set
    assert abs(ra - ex.x0) > abs(a - ex.x0)
