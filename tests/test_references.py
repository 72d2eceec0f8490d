"""The two references against the direct solver: solver.method exact and the structured BVP."""

import json

import numpy as np
import pytest

from rodopt import Config, Problem, make_mesh, make_model, solve
from rodopt.api import check, verify
from rodopt.bvp import solve_structured
from rodopt.cli import main
from rodopt.exact import exact_simple


@pytest.mark.parametrize("T", [2.5, 3.3, 4.91635, 8.0])
def test_direct_converges_to_exact_at_second_order_in_every_regime(T):
    # The shift-closed mesh is not uniform when T is not a multiple of h (two families of
    # nodes), so the error is fitted against the root-mean-square cell size, not 1/per_turn.
    e = exact_simple(T).energy
    hs, errs = [], []
    for n in (40, 80, 160):
        m = make_mesh(T, n)
        hs.append(np.sqrt(np.mean(m.cells ** 2)))
        errs.append(abs(solve(Problem(make_model("simple"), m)).energy - e))
    errs = np.array(errs)
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert 1.8 <= slope <= 2.2, (errs, slope)
    assert errs[-1] < 1e-4


def test_method_exact_in_config_and_cli(tmp_path):
    cfg = Config.from_dict({"domain": {"T": 20}, "mesh": {"per_turn": 50}, "solver": {"method": "exact"}})
    s = solve(cfg)
    assert s.success and s.energy == pytest.approx(12.147017714826, abs=1e-10)
    out = tmp_path / "o"
    c = tmp_path / "c.yaml"
    c.write_text("domain: {T: 4.91635}\nmesh: {per_turn: 40}\nsolver: {method: exact}\n")
    assert main(["solve", str(c), "--out", str(out), "--quiet"]) == 0
    summ = json.loads((out / "summary.json").read_text())
    ex = exact_simple(4.91635)
    assert summ["energy"] == pytest.approx(ex.energy, abs=1e-12)
    assert np.allclose(np.array(summ["contact"]["atoms"]), ex.atoms, atol=1e-12)
    assert summ["theory"]["passed"]


def test_method_exact_refuses_other_models(tmp_path, capsys):
    c = tmp_path / "c.yaml"
    c.write_text("model: {name: rod, params: {r: 2, alpha: 0.5}}\ndomain: {T: 6}\nsolver: {method: exact}\n")
    assert main(["solve", str(c), "--out", str(tmp_path / "o")]) == 2
    assert "solver.method: 'exact' is the simple model" in capsys.readouterr().err


def test_bvp_agrees_with_exact_to_solver_tolerance():
    T = 4.91635
    p = Problem(make_model("simple"), make_mesh(T, 50))
    s = solve(p)
    an = check(s, p)
    b = solve_structured(make_model("simple"), T, 1.0, 1.0, an.x0, an.G, s.x, an.kkt.u)
    ex = exact_simple(T)
    assert b.success
    assert abs(b.energy - ex.energy) < 1e-9 and abs(b.x0 - ex.x0) < 1e-9 and abs(b.G - 1) < 1e-9
    assert np.abs(b.u - ex.u(b.x)).max() < 1e-6        # at the BVP's own nodes
    # and the direct solution is within its O(h²) of both
    assert abs(s.energy - b.energy) < (1 / 50) ** 2 and abs(an.x0 - b.x0) < 1 / 500


def test_verify_rod_coil(root, tmp_path):
    out = tmp_path / "rod"
    assert main(["solve", str(root / "configs" / "rod.yaml"), "--out", str(out), "--quiet",
                 "--set", "mesh.per_turn=50"]) == 0
    assert main(["verify", str(out)]) == 0
    rep = json.loads((out / "verify.json").read_text())
    for k in ("max_abs_u_difference", "energy_difference", "x0_difference", "G_difference", "success"):
        assert k in rep
    assert rep["success"] and abs(rep["energy_difference"]) < 1e-4 and abs(rep["bvp"]["G"] - 0.4998) < 1e-3


def test_verify_needs_a_contact_interval(tmp_path, capsys):
    c = tmp_path / "c.yaml"
    c.write_text("domain: {T: 3.3}\nmesh: {per_turn: 40}\n")
    out = tmp_path / "o"
    main(["solve", str(c), "--out", str(out), "--quiet"])
    capsys.readouterr()
    assert main(["verify", str(out)]) == 6                 # not applicable: its own exit code
    got = capsys.readouterr()
    assert "not applicable" in got.err and "single contact point" in got.err
    assert "solving the structured BVP" not in got.out     # said before any BVP is started
    assert not (out / "verify.json").exists()
    # no contact at all: the same, with its own words
    c.write_text("domain: {T: 2}\nmesh: {per_turn: 20}\n")
    main(["solve", str(c), "--out", str(tmp_path / "n"), "--quiet"])
    assert main(["verify", str(tmp_path / "n")]) == 6
    assert "this solution has no contact" in capsys.readouterr().err
