"""Verdicts a user can act on: a saddle is never certified, a right answer never fails, an escape is not a pass.

Each case runs as a user would (``rodopt solve`` / ``rodopt check`` through ``main``) on a coarse
mesh, and asserts the verdict and the documented exit code; the wider catalogue varies the model,
the parameter and the mesh.
"""

import json
import math

import numpy as np
import pytest

import rodopt
from rodopt.cli import EXIT_CHECK_FAILED, EXIT_DEGENERATE, EXIT_OK, EXIT_SADDLE, main
from rodopt.config import Config
from rodopt.build import build
from rodopt.exact import _make, continuum_checks, exact_simple, regime_thresholds
from rodopt.kkt import second_order
from rodopt.mesh import window_matrix

CONFIGS = __import__("pathlib").Path(__file__).resolve().parents[1] / "configs"
DW = str(CONFIGS / "double-well.yaml")


def _summary(folder):
    return json.loads((folder / "summary.json").read_text())


# ---- 1. second order as a verdict ---------------------------------------------------------

def test_the_equality_double_well_leaves_its_saddle_for_the_minimizer(tmp_path, capsys):
    # u ≡ 0 with ∫u = 0: second variation 2v'² − 4α v² on mean-zero v, lowest mode sin 2πx:
    # 8π² − 4α = −61.04 at α = 35, so a saddle; the minimizer below it has F ≈ 30.47
    out = tmp_path / "dw"
    code = main(["solve", DW, "--set", "constraint.kind==", "--set", "mesh.per_turn=50", "--out", str(out)])
    text = capsys.readouterr().out
    assert code == EXIT_OK
    s = _summary(out)
    sad = s["saddle"]
    assert sad["energy"] == pytest.approx(35.0, abs=1e-9) and sad["u_max_abs"] < 1e-12
    assert sad["min_eigenvalue"] == pytest.approx(8 * math.pi ** 2 - 140, rel=0.02)
    assert sad["morse_index"] == 1 and sad["escaped"] is True
    assert {t["sign"] for t in sad["trials"]} == {1.0, -1.0}
    assert s["energy"] == pytest.approx(30.47, abs=0.1) and s["energy"] < 35 - 1
    assert s["diagnostics"]["second_order"] == "minimizer"
    assert s["certificate"]["checks"]["second_order"]["passed"] is True
    assert "left a saddle" in text


def test_check_of_a_saddle_exits_6_and_says_saddle_first(tmp_path, capsys):
    cfg = Config.from_yaml(DW, ["constraint.kind==", "mesh.per_turn=40"])
    sol = rodopt.solve(cfg)
    assert float(np.abs(sol.u).max()) < 1e-12            # the solver stops at u ≡ 0
    rodopt.save(sol, tmp_path / "saddle.nc")
    assert main(["check", str(tmp_path / "saddle.nc")]) == EXIT_SADDLE
    out = capsys.readouterr().out
    assert out.splitlines()[0].startswith("SADDLE:")
    assert "second_order" in out and "FAIL" in out


@pytest.mark.parametrize("alpha, verdict", [(25.0, "saddle"), (35.0, "saddle"), (15.0, "minimizer")])
def test_the_trivial_state_of_the_double_well_by_alpha(alpha, verdict):
    # the sign of 8π² − 4α decides (threshold α = 2π² = 19.74); mesh-normalized eigenvalues
    cfg = Config.from_yaml(DW, ["constraint.kind==", "mesh.per_turn=40", f"model.params.alpha={alpha}"])
    problem = build(cfg).problem
    so = second_order(problem, np.zeros(problem.mesh.n), np.zeros(problem.windows.shape[0]))
    assert so.verdict == verdict
    assert so.min_eig == pytest.approx(8 * math.pi ** 2 - 4 * alpha, rel=0.03)


def test_an_open_window_does_not_block_the_descent_of_the_inequality_double_well():
    # '>=' windows at u ≡ 0: the one window is weakly active (B = 0, f = 0); the lowest mode of the
    # free problem, sin πx, opens it, so nothing blocks: a saddle, with the direction's sign chosen
    cfg = Config.from_yaml(DW, ["mesh.per_turn=40"])
    problem = build(cfg).problem
    so = second_order(problem, np.zeros(problem.mesh.n), np.zeros(problem.windows.shape[0]))
    assert so.verdict == "saddle" and so.n_weak == problem.windows.shape[0] >= 1
    assert so.min_eig == pytest.approx(2 * math.pi ** 2 - 140, rel=0.03)
    W = window_matrix(problem.mesh.x, problem.windows)
    assert (W @ so.direction).min() >= 0 and np.abs(so.direction).max() == pytest.approx(1.0)


def test_a_direction_the_weak_windows_can_block_is_inconclusive_with_the_reason():
    # one strongly active window at x = 0.5 on [0, 2] (α = 10, u ≡ 0, the others weakly active):
    # the negative mode of its null space, about sin πx (2π² − 40 < 0), closes the windows on one
    # side in either sign, and on the face of all windows (1-periodic v) the curvature is
    # 8π² − 40 > 0: nothing is proven
    cfg = Config.from_yaml(DW, ["mesh.per_turn=20", "domain.T=2", "model.params.alpha=10"])
    problem = build(cfg).problem
    starts = problem.mesh.x[problem.windows[:, 0]]
    f = np.zeros(starts.size)
    f[np.argmin(np.abs(starts - 0.5))] = 1.0
    so = second_order(problem, np.zeros(problem.mesh.n), f)
    assert so.verdict == "inconclusive" and so.direction is None and not so.local_min
    assert so.min_eig == pytest.approx(2 * math.pi ** 2 - 40, rel=0.05)
    assert so.n_weak == starts.size - 1 and "weakly active" in so.reason and "face" in so.reason


def test_no_windows_the_saddle_is_left_too(tmp_path):
    out = tmp_path / "free"
    code = main(["solve", DW, "--set", "constraint.kind=none", "--set", "mesh.per_turn=40", "--out", str(out),
                 "--quiet"])
    s = _summary(out)
    assert code == EXIT_OK and s["saddle"]["escaped"] and s["saddle"]["morse_index"] >= 2
    assert s["energy"] < s["saddle"]["energy"] - 1


def test_a_convex_minimizer_is_certified_and_has_no_saddle_record(tmp_path):
    out = tmp_path / "s"
    assert main(["solve", str(CONFIGS / "simple.yaml"), "--set", "domain.T=6", "--set", "mesh.per_turn=20",
                 "--out", str(out), "--quiet"]) == EXIT_OK
    s = _summary(out)
    assert "saddle" not in s and s["diagnostics"]["second_order"] == "minimizer"


def test_the_verdict_agrees_with_the_continuation_stability():
    from rodopt.continuation import stability
    for sets in (["constraint.kind==", "model.params.alpha=25"], ["constraint.kind==", "model.params.alpha=15"],
                 ["constraint.kind=none"]):
        cfg = Config.from_yaml(DW, sets + ["mesh.per_turn=40"])
        problem = build(cfg).problem
        sol = rodopt.solve(cfg)
        an = rodopt.analyze(sol, problem, unconstrained=False)
        st = stability(problem, sol)
        d = an.diagnostics
        assert (d.second_order == "saddle") == (not st.stable)
        assert d.min_reduced_hessian_eig == pytest.approx(st.min_eig, rel=1e-6, abs=1e-8)
        if d.second_order == "saddle":
            assert d.morse_index == st.morse_index


def test_a_continuation_point_with_morse_index_1_is_a_saddle_for_check(tmp_path, capsys):
    out = tmp_path / "c"
    assert main(["continue", DW, "--param", "model.params.alpha", "--from", "15", "--to", "23", "--set",
                 "mesh.per_turn=30", "--set", "constraint.kind==", "--max-branches", "1", "--out", str(out)]) == 0
    rows = (out / "branches.csv").read_text().splitlines()
    head = rows[0].split(",")
    last = dict(zip(head, rows[-1].split(",")))
    first = dict(zip(head, rows[1].split(",")))
    assert last["stable"] == "False" and last["morse_index"] == "1"
    assert first["stable"] == "True"
    capsys.readouterr()
    assert main(["check", str(out / last["file"])]) == EXIT_SADDLE
    assert main(["check", str(out / first["file"])]) == EXIT_OK


# ---- 2. the exact method's own certificate --------------------------------------------------

@pytest.mark.parametrize("T, case", [(3.0, "point"), (3.7, "interval"), (7.3, "interval"), (20.0, "interval"),
                                     (3.6341, "interval"), (2.0, "none")])
def test_the_exact_answer_passes_its_own_certificate(tmp_path, T, case):
    out = tmp_path / "e"
    code = main(["solve", str(CONFIGS / "simple.yaml"), "--set", "solver.method=exact", "--set", f"domain.T={T}",
                 "--set", "mesh.per_turn=20", "--out", str(out), "--quiet"])
    s = _summary(out)
    checks = s["certificate"]["checks"]
    assert code == EXIT_OK and s["certificate"]["passed"] is True
    for k in ("feasibility", "stationarity", "complementarity"):
        assert checks[k]["applicable"] is False and "not a discrete solution" in checks[k]["reason"]
    for k in ("ode_residual", "c1_joins", "B_nonnegative", "first_integral", "energy"):
        assert checks[k]["applicable"] and checks[k]["passed"]
    assert s["contact"]["case"] == case
    ex = exact_simple(T, 1.0)
    if case == "interval":
        # the intervals from the structure, however short (T = 3.6341: 3.1e-4, below h = 0.05)
        assert s["contact"]["points"] == []
        (x0, x1), = s["contact"]["intervals"]
        assert x0 == pytest.approx(ex.x0, abs=1e-12) and x1 == pytest.approx(T - 1 - ex.x0, abs=1e-12)
        assert x1 > x0
    if case == "point":
        assert s["contact"]["points"] == [pytest.approx((T - 1) / 2, abs=1e-12)]


def test_the_exact_structure_just_past_the_point_is_an_interval():
    tc = regime_thresholds(1.0)[1]
    ex = exact_simple(tc + 2e-4)
    assert ex.regime == "interval" and 0 < ex.L < 1e-3


def test_the_continuum_checks_fail_a_wrong_structure():
    ex = exact_simple(7.3)
    good = continuum_checks(ex)
    assert all(c["error"] <= c["tolerance"] for c in good.values())
    # weights 1 % too heavy: u still solves its ODE piecewise, but B is not 0 at the atoms and g is off
    bad = _make(ex.T, ex.end, ex.regime, ex.atoms * [1.0, 1.01], ex.x0, ex.G)
    c = continuum_checks(bad)
    assert c["ode_residual"]["error"] <= c["ode_residual"]["tolerance"]
    assert c["B_zero_set"]["error"] > c["B_zero_set"]["tolerance"]
    assert c["g_values"]["error"] > c["g_values"]["tolerance"]


# ---- 3. checks gated on what they are about ---------------------------------------------------

@pytest.mark.parametrize("T, per_turn", [(2.0, 20), (2.0, 100), (2.5, 40)])
def test_no_contact_is_no_atom_and_passes(tmp_path, T, per_turn):
    out = tmp_path / "n"
    assert main(["solve", str(CONFIGS / "simple.yaml"), "--set", f"domain.T={T}", "--set",
                 f"mesh.per_turn={per_turn}", "--out", str(out), "--quiet"]) == EXIT_OK
    assert main(["check", str(out)]) == EXIT_OK
    s = _summary(out)
    assert s["contact"]["atoms"] == []
    assert "unconstrained_self_intersects" not in s["theory"]
    assert s["theory"]["no_contact"]["passed"] is True


def test_contact_keeps_the_corollary_check(tmp_path):
    # in contact (T = 6) the unconstrained minimizer must cross a window: the check applies and passes
    out = tmp_path / "c"
    assert main(["solve", str(CONFIGS / "simple.yaml"), "--set", "domain.T=6", "--set", "mesh.per_turn=20",
                 "--out", str(out), "--quiet"]) == EXIT_OK
    c = _summary(out)["theory"]["unconstrained_self_intersects"]
    assert c["applicable"] and c["passed"] and c["measured"] < 0


@pytest.mark.parametrize("per_turn", [50, 100, 200, pytest.param(400, marks=pytest.mark.slow)])
def test_the_r3_coil_is_one_interval_and_passes_every_applicable_check(tmp_path, per_turn):
    out = tmp_path / "r3"
    code = main(["solve", str(CONFIGS / "rod.yaml"), "--set", "model.params.r=3", "--set",
                 f"mesh.per_turn={per_turn}", "--out", str(out), "--quiet"])
    s = _summary(out)
    assert code == EXIT_OK
    (x0, x1), = s["contact"]["intervals"]
    assert x0 == pytest.approx(0.394, abs=0.01) and x1 == pytest.approx(4.606, abs=0.01)
    assert len(s["contact"]["pieces"]) == 1 and s["contact"]["pieces"][0]["theorem_applies"]
    slope = s["theory"]["slope_at_jumps"]
    assert slope["applicable"] and slope["passed"]
    for name in ("atom_count", "atom_positions", "atom_weights", "g_values", "equal_u", "periodicity"):
        assert s["theory"][name]["applicable"] and s["theory"][name]["passed"], name


def test_the_slope_tolerance_is_2h_for_the_simple_model(tmp_path):
    sol = rodopt.solve({"domain": {"T": 7.3}, "mesh": {"per_turn": 50}})
    c = rodopt.analyze(sol, unconstrained=False).theory["slope_at_jumps"]
    assert c.passed and c.tolerance == pytest.approx(2 / 50, rel=0.05)


# ---- 6a. an escape is not a pass --------------------------------------------------------------

@pytest.mark.parametrize("sets", [["mesh.per_turn=30"], ["domain.T=4", "mesh.per_turn=30"]])
def test_the_paper_rod_escape_exits_5_in_solve_and_check(tmp_path, capsys, sets):
    out = tmp_path / "p"
    args = ["solve", str(CONFIGS / "paper-rod.yaml"), "--out", str(out)]
    for s in sets:
        args += ["--set", s]
    assert main(args) == EXIT_DEGENERATE
    text = capsys.readouterr().out
    assert "DEGENERATE" in text and "exit 5" in text
    s = _summary(out)
    assert s["diagnostics"]["degenerate"] and s["u_max_abs"] > 10
    assert main(["check", str(out)]) == EXIT_DEGENERATE
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("DEGENERATE") and lines[-1].startswith("NOT A ROD STATE")


def test_another_escape_the_rod_at_large_alpha(tmp_path):
    out = tmp_path / "a"
    assert main(["solve", str(CONFIGS / "rod.yaml"), "--set", "model.params.alpha=2", "--set", "mesh.per_turn=30",
                 "--out", str(out), "--quiet"]) == EXIT_DEGENERATE
    assert _summary(out)["u_max_abs"] > 100


# ---- 8. exit codes ----------------------------------------------------------------------------

def test_exit_codes_are_distinct_and_documented():
    from pathlib import Path
    codes = {EXIT_OK, EXIT_CHECK_FAILED, EXIT_DEGENERATE, EXIT_SADDLE, 1, 2, 3}
    assert len(codes) == 7
    root = Path(__file__).resolve().parents[1]
    for doc in (root / "README.md", root / "docs" / "user_guide" / "commands.rst",
                root / "docs" / "user_guide" / "outputs.rst"):
        text = doc.read_text(encoding="utf-8")
        for code in (EXIT_CHECK_FAILED, EXIT_DEGENERATE, EXIT_SADDLE):
            assert f"{code}" in text, (doc.name, code)
        assert "saddle" in text and "degenerate" in text, doc.name


def test_solved_but_not_certified_exits_4(tmp_path, monkeypatch, capsys):
    # a planted failure of one theory check: the solve is fine, the verdict is not
    import rodopt.analysis as analysis
    real = analysis.compare_with_theorem

    def planted(*a, **k):
        out = real(*a, **k)
        out["equal_u"] = analysis.Check.of(None, None, 1.0, 1e-3, "planted")
        return out

    monkeypatch.setattr("rodopt.api.compare_with_theorem", planted)
    out = tmp_path / "f"
    assert main(["solve", str(CONFIGS / "simple.yaml"), "--set", "domain.T=6", "--set", "mesh.per_turn=20",
                 "--out", str(out)]) == EXIT_CHECK_FAILED
    assert "exit 4" in capsys.readouterr().out
    assert main(["check", str(out)]) == EXIT_CHECK_FAILED


# ---- 7. thick rods ------------------------------------------------------------------------------

def test_the_distance_is_measured_between_facing_turns():
    # a uniform helix u ≡ c: the facing turn's closest point is helix_closest(c); points of the same
    # turn 0.3 apart are 2 sin(0.3π) = 1.62 r away, below d = 1.99 r, and are no pair of the check
    from rodopt.thickness import helix_closest, min_distance
    x = np.linspace(0.0, 4.0, 121)
    for c in (0.35, 0.4):
        _, D = helix_closest(c)
        md = min_distance(x, np.full(x.size, c), 1.99)
        same_turn = math.hypot(2 * math.sin(0.3 * math.pi), 2 * math.pi * c * 0.3)
        assert D > same_turn + 0.2               # the facing turns are farther apart than that pair
        assert md["turns_apart"] == 1
        assert md["min_distance"] == pytest.approx(D, rel=1e-6)


def test_no_feasible_beside_a_deficit_beyond_tolerance():
    from rodopt.thickness import distance_verdict
    bad = distance_verdict(1.99, 1.71, 0.0055, True)
    assert bad["feasible"] is False and bad["feasible_at_nodes"] is True and bad["feasible_between_nodes"] is False
    assert "BEYOND" in bad["verdict"]
    ok = distance_verdict(1.99, 1.9898, 0.0055, True)
    assert ok["feasible"] and ok["between_nodes_check"]["passed"]
    na = distance_verdict(1e-9, 1.4e-9, 1.1e7, True)
    assert na["between_nodes_check"]["applicable"] is False and na["feasible_between_nodes"] is None
    assert "cannot fail" in na["between_nodes_check"]["reason"]


def test_the_d_199_rod_touches_at_its_diameter_and_passes(tmp_path, capsys):
    out = tmp_path / "t"
    assert main(["solve", str(CONFIGS / "thick-rod.yaml"), "--set", "constraint.thickness=1.99", "--set",
                 "mesh.per_turn=30", "--set", "domain.T=3", "--out", str(out), "--quiet"]) == EXIT_OK
    t = _summary(out)["thickness"]
    assert t["min_distance"] == pytest.approx(1.99, abs=t["distance_tolerance"])
    assert t["min_distance_turns_apart"] == 1
    assert t["feasible"] and t["between_nodes_check"]["applicable"] and t["between_nodes_check"]["passed"]
    assert main(["check", str(out)]) == EXIT_OK
    assert capsys.readouterr().out.splitlines()[-1] == "all checks passed"


BRATU_T = """model: {name: custom, params: {lam: 0.1}, a: "1", b: "-2*lam*exp(u)"}
domain: {T: 5.6, u_left: 0, u_right: 0}
constraint: {window: 1}
mesh: {per_turn: 20}
"""


def test_past_the_fold_a_saddle_at_the_fold_only_what_the_residual_proves(tmp_path, capsys):
    # the Bratu branch in T folds at 5.9278: beyond it the points have Morse index 1 (saddles, exit 6);
    # at the located fold λ ≈ −1e-6 is within √(2 c₃ r) of zero, so second order proves nothing there
    from rodopt.api import _problem_of
    from rodopt.io import read_branches
    from rodopt.kkt import kkt_residual
    cfg = tmp_path / "b.yaml"
    cfg.write_text(BRATU_T)
    out = tmp_path / "o"
    assert main(["continue", str(cfg), "--param", "domain.T", "--from", "5.6", "--to", "6.2", "--out", str(out),
                 "--max-branches", "1"]) == 0
    rows = read_branches(out)
    k = next(i for i, r in enumerate(rows) if r["kind"] == "fold")
    past = next(r for r in rows[k + 1:] if r["min_eig"] < -1e-3)
    assert past["morse_index"] == 1 and not past["stable"]
    capsys.readouterr()
    assert main(["check", str(out / past["file"])]) == EXIT_SADDLE
    fold = rodopt.load(out / rows[k]["file"])
    problem = _problem_of(fold, None)
    r = kkt_residual(problem, fold.u, fold.force)["stationarity"]
    assert r > 0
    lam = second_order(problem, fold.u, fold.force).min_eig
    assert abs(lam) < 1e-4
    if lam < 0:      # on the unstable side, by a hair: proven only without the residual's uncertainty
        assert second_order(problem, fold.u, fold.force).verdict == "saddle"
        assert second_order(problem, fold.u, fold.force, residual=100 * r).verdict == "inconclusive"
    assert second_order(problem, fold.u, fold.force, residual=100 * r).verdict != "saddle"


def test_a_saddle_that_cannot_be_left_exits_6_and_is_reported_as_such(tmp_path, monkeypatch, capsys):
    # every trial start ends back at the saddle (a method that ignores its start): nothing below it
    from dataclasses import dataclass

    import rodopt.api as api

    @dataclass(frozen=True)
    class Stuck(rodopt.Method):
        sol: object = None
        name = "stuck"

        def solve(self, problem, options=None):
            return self.sol

    saddle = rodopt.solve(Config.from_yaml(DW, ["constraint.kind==", "mesh.per_turn=30"]))
    monkeypatch.setattr(api, "_with_guess", lambda method, guess: Stuck(saddle))
    out = tmp_path / "s"
    code = main(["solve", DW, "--set", "constraint.kind==", "--set", "mesh.per_turn=30", "--out", str(out)])
    assert code == EXIT_SADDLE
    text = capsys.readouterr().out
    assert "NOT escaped" in text and "exit 6" in text
    s = _summary(out)
    assert s["saddle"]["escaped"] is False and s["saddle"]["saddles_left"] == 0
    assert s["diagnostics"]["second_order"] == "saddle" and s["energy"] == pytest.approx(35.0)


@pytest.mark.parametrize("per_turn", [10, 20, 50])
def test_a_long_interval_on_a_coarse_mesh_is_not_failed(tmp_path, per_turn):
    # T = 20: 34 atoms, X and Y 0.34 apart. At 20 per turn (6.7 h apart) the polished tails of 1e-8
    # no longer link them (all 34 found, no diffuse mass); at 10 per turn (3.4 h) they share runs
    # of windows, so the atom checks and the diffuse mass do not apply, with the reason
    out = tmp_path / "c"
    assert main(["solve", str(CONFIGS / "simple.yaml"), "--set", f"mesh.per_turn={per_turn}",
                 "--out", str(out), "--quiet"]) == EXIT_OK
    assert main(["check", str(out)]) == EXIT_OK
    th = _summary(out)["theory"]
    if per_turn >= 20:
        assert th["atom_count"]["passed"] and th["atom_count"]["measured"] == [34]
        assert th["diffuse_mass"]["passed"] and th["diffuse_mass"]["error"] < 1e-3
    else:
        assert not th["diffuse_mass"]["applicable"] and "refine the mesh" in th["diffuse_mass"]["reason"]
