"""`rodopt solve`'s fitted refit (summary.json ``contact.fitted``): atoms O(h²) in positions and weights."""

from __future__ import annotations

import json

import numpy as np

import rodopt
from rodopt.api import run
from rodopt.cli import main
from rodopt.config import Config
from rodopt.exact import exact_simple
from rodopt.fitted_report import fitted_contact


def _slope(h, e):
    return float(np.polyfit(np.log(h), np.log(e), 1)[0])


def test_simple_model_fitted_atoms_from_run_converge_like_h2_against_the_exact_solution(tmp_path):
    """The simple model at T = 7.3 (an interval, P = 4, 8 atoms) through api.run at 25, 50, 100 per
    turn: summary.json's contact.fitted atoms against the exact ones; the fitted slope of the
    largest position and weight errors in h is 2 (± 0.3), and the stated estimate (half the
    resolution) is within a factor 2 of the true error at 50 and 100 per turn."""
    ex = exact_simple(7.3).atoms
    h, ep, ew = [], [], []
    for n in (25, 50, 100):
        cfg = Config.from_dict({"domain": {"T": 7.3}, "mesh": {"per_turn": n}})
        sol, an = run(cfg, tmp_path / str(n))
        rec = json.loads((tmp_path / str(n) / "summary.json").read_text())["contact"]["fitted"]
        assert rec["applies"] and rec["used"] and rec == json.loads(json.dumps(an.fitted))
        a = np.array(rec["atoms"])
        assert a.shape == ex.shape and [p["P"] for p in rec["pieces"]] == [4]
        h.append(1 / n)
        ep.append(np.abs(a[:, 0] - ex[:, 0]).max())
        ew.append(np.abs(a[:, 1] - ex[:, 1]).max())
        if n > 25:
            assert 0.5 < ep[-1] / rec["error"]["positions"] < 2
            assert 0.5 < ew[-1] / rec["error"]["weights"] < 2
    assert 1.7 < _slope(h, ep) < 2.3 and 1.7 < _slope(h, ew) < 2.3


def test_rod_fitted_atoms_converge_like_h2_by_their_differences():
    """The rod r = 2, α = ½ at T = 6 (P = 5, 10 atoms) at 25, 50, 100 per turn: the differences of
    successive refits fall like h² (positions and weights: order log2 of their ratio in
    [1.6, 2.4]); the refit's own estimate at 100 per turn is that difference / 3."""
    atoms, recs = {}, {}
    for n in (25, 50, 100):
        p = rodopt.Problem(rodopt.make_model("rod", {"r": 2.0, "alpha": 0.5}), rodopt.make_mesh(6.0, n))
        rec = fitted_contact(p, rodopt.solve(p))
        assert rec["used"] and [pc["P"] for pc in rec["pieces"]] == [5]
        atoms[n], recs[n] = np.array(rec["atoms"]), rec
    d1 = np.abs(atoms[50] - atoms[25]).max(axis=0)
    d2 = np.abs(atoms[100] - atoms[50]).max(axis=0)
    order = np.log2(d1 / d2)
    assert np.all((1.6 < order) & (order < 2.4)), order
    assert abs(recs[100]["error"]["positions"] * 3 - d2[0]) < 0.05 * d2[0]


def test_solve_prints_the_fitted_line_or_why_it_does_not_apply(tmp_path, capsys):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("domain: {T: 7.3}\nmesh: {per_turn: 50}\n")
    assert main(["solve", str(cfg), "--out", str(tmp_path / "a")]) == 0
    line = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("  fitted")]
    assert len(line) == 1 and "P 4, 8 atoms" in line[0] and "the solve" in line[0]
    cfg.write_text("domain: {T: 2}\nmesh: {per_turn: 50}\n")         # before the onset: no contact
    assert main(["solve", str(cfg), "--out", str(tmp_path / "b")]) == 0
    line = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("  fitted")]
    assert line == ["  fitted refit: does not apply (no contact)"]
    rec = json.loads((tmp_path / "b" / "summary.json").read_text())["contact"]["fitted"]
    assert rec == {"applies": False, "used": False, "reason": "no contact"}
