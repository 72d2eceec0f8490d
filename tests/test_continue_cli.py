"""``rodopt continue`` end to end: the files, their values against follow_branch and closed forms,
bad input, resume, interrupts, the bifurcation diagram and the gallery's double well.

Reference values: the Bratu fold λ* = 8/sinh² s with s tanh s = 1 (3.5138307…, derived in
tests/test_continuation.py) and its P1 offset of 2.9 h²; the simple model's contact onset in the
end values, λ_c = cosh(T/2)/(2 sinh ½) − 1; the double well's discrete thresholds
:func:`test_continuation.fem_alpha` and :func:`test_continuation.face_threshold`.
"""

import doctest
import json
import math
import runpy
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

import rodopt
import rodopt.api
import rodopt.runs
import rodopt.continuation
import rodopt.io
from rodopt import Problem, make_mesh, make_model
from rodopt.build import continuation_family, with_value
from rodopt.cli import main
from rodopt.config import Config, ConfigError
from rodopt.continuation import ContinuationOptions, follow_branch, mirror_class
from rodopt.io import BRANCH_COLUMNS, read_branches, read_continuation, read_special_points
from rodopt.plot import figure_bifurcation

from closed_forms import face_threshold, fem_alpha

ROOT = Path(__file__).resolve().parents[1]

BRATU = """model: {name: custom, params: {lam: 0.5}, a: "1", b: "-2*lam*exp(u)"}
domain: {T: 1, u_left: 0, u_right: 0}
constraint: {window: 0.5}
mesh: {per_turn: 20}
"""
BRATU_ARGS = ["--param", "model.params.lam", "--from", "0.5", "--to", "4", "--max-branches", "1", "--ds", "0.1"]

SIMPLE = "model: {name: simple}\ndomain: {T: 3}\nmesh: {per_turn: 20}\n"
SIMPLE_ARGS = ["--param", "domain.ends", "--from", "2", "--to", "1", "--ds", "0.1"]

REQUIRED = ("branch", "param", "energy", "stable", "morse_index", "case", "P", "x0")


def _config(tmp, text, name):
    path = Path(tmp) / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def bratu(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bratu")
    cfg = _config(tmp, BRATU, "bratu.yaml")
    out = tmp / "out"
    code = main(["continue", str(cfg), *BRATU_ARGS, "--out", str(out)])
    return cfg, out, code


def _exit(args) -> int:
    """main's exit code, also for argparse's own usage errors (SystemExit 2)."""
    try:
        return main(args)
    except SystemExit as exc:
        return exc.code


def _files(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}


def test_the_command_writes_every_file_and_agrees_with_follow_branch(bratu):
    """The Bratu problem −u'' = λeᵘ (a = 1, b = −2λeᵘ, half-turn windows that stay open) from
    λ = 0.5 over the classical fold: the files, and the same run through the library."""
    cfg_path, out, code = bratu
    assert code == 0
    files = _files(out)
    rows = read_branches(out)
    assert {"branches.csv", "special_points.json", "continuation.json"} <= set(files)
    assert sorted(f for f in files if f.startswith("points/")) == sorted(r["file"] for r in rows)
    assert not [f for f in files if f.endswith(".tmp") or f.endswith(".lock")]
    header = (out / "branches.csv").read_text().splitlines()[0].split(",")
    assert header == list(BRANCH_COLUMNS) and set(REQUIRED) <= set(header)
    # the library on the same configuration: the start solved as the command does, then follow_branch
    cfg = with_value(Config.from_yaml(cfg_path), "model.params.lam", 0.5)
    start = rodopt.solve(cfg)
    res = follow_branch(continuation_family(cfg, "model.params.lam"), 0.5, 0.5, 4.0, start, direction=+1,
                        options=ContinuationOptions(ds=0.1), max_branches=1)
    table = res.table()
    assert len(rows) == len(table["param"]) and {r["branch"] for r in rows} == {0}
    for col in ("param", "energy", "min_eig", "s", "u_max_abs"):
        assert np.allclose([r[col] for r in rows], table[col], rtol=0, atol=1e-12), col
    for col in ("stable", "morse_index", "n_active", "kind", "certified"):
        assert [r[col] for r in rows] == list(table[col]), col
    # one fold, located to its stated bound, its offset from λ* the P1 error 2.9 h² (h = 1/20)
    (sp,) = read_special_points(out)
    assert sp["type"] == "fold" and sp["branch"] == 0 and sp["error"] <= sp["tolerance"] == 1e-9
    assert sp["param"] == pytest.approx(res.folds[0].param, abs=1e-12)
    s = brentq(lambda s: s * math.tanh(s) - 1.0, 0.5, 2.0)
    lam_star, h = 8.0 / math.sinh(s) ** 2, 1 / 20
    assert 2.7 * h ** 2 < sp["param"] - lam_star < 3.0 * h ** 2
    assert rows[sp["point"]]["kind"] == "fold" and rows[sp["point"]]["special"] == 0
    # every field is a key but the arrays and the event record (whose words are "detail", whose windows,
    # bracket and passage are keys of their own)
    assert set(rodopt.continuation.SpecialPoint.__dataclass_fields__) - {"mode", "u", "event"} <= set(sp)
    # the family built from the config is the hand-built one: the same fold
    mesh = make_mesh(1.0, 20, window=0.5)
    hand = follow_branch(lambda lam: Problem(make_model("custom", {"lam": lam}, a="1", b="-2*lam*exp(u)"),
                                             mesh, 0.0, 0.0), 0.5, 0.5, 4.0, np.zeros(mesh.n), direction=+1,
                         options=ContinuationOptions(ds=0.1))
    assert hand.folds[0].param == pytest.approx(sp["param"], abs=1e-8)
    # lower branch stable, upper a saddle of index 1; the windows stay open: no contact
    k = sp["point"]
    assert all(r["stable"] and r["morse_index"] == 0 for r in rows[:k])
    assert all(not r["stable"] and r["morse_index"] == 1 for r in rows[k + 1:])
    assert all(r["case"] == "none" and r["P"] is None and r["x0"] is None and r["atoms"] == 0 for r in rows)
    assert rows[-1]["param"] == pytest.approx(0.5) and rows[-1]["u_max_abs"] > 2 > rows[0]["u_max_abs"]
    # continuation.json: the run
    rec = read_continuation(out)
    assert rec["complete"] is True and rec["key"] == "model.params.lam" and rec["range"] == [0.5, 4.0]
    assert rec["config"]["model"]["params"] == {"lam": 0.5} and rec["options"]["ds"] == 0.1
    assert rec["options"]["max_branches"] == 1 and rec["versions"]["rodopt"] == rodopt.__version__
    assert rec["summary"]["points"] == len(rows) and rec["summary"]["special_points"] == {
        "fold": 1, "bifurcation": 0, "event": 0}
    assert len(rec["run_key"]) == 16 and rec["summary"]["branch_ends"][0]["ends"][1] == "reached λ = 0.5"
    # each point file is that point as a solution, with the configuration at its value
    for r in (rows[0], rows[k], rows[-1]):
        sol = rodopt.load(out / r["file"])
        assert sol.energy == r["energy"] and sol.method == "continuation" and sol.success
        assert sol.config["model"]["params"]["lam"] == pytest.approx(r["param"], abs=1e-15)
        assert np.abs(sol.u).max() == pytest.approx(r["u_max_abs"], abs=1e-15)


def test_the_contact_structure_columns_are_those_of_an_independent_solve(tmp_path):
    """The simple model on T = 3 with both end values λ from 2 down to 1: the window at x = 1
    closes at λ_c = cosh(T/2)/(2 sinh ½) − 1 (P1: O(h²) off), and below it the contact is the single
    point x0 = 1 that rodopt.analyze finds on a cold solve."""
    cfg = _config(tmp_path, SIMPLE, "s.yaml")
    out = tmp_path / "o"
    assert main(["continue", str(cfg), *SIMPLE_ARGS, "--out", str(out)]) == 0
    rows = read_branches(out)
    (ev,) = read_special_points(out)
    lam_c = math.cosh(1.5) / (2 * math.sinh(0.5)) - 1
    assert ev["type"] == "event" and ev["window_starts"] == [pytest.approx(1.0)] and "closes" in ev["detail"]
    assert abs(ev["param"] - lam_c) < 5e-4 and ev["error"] <= 1e-9 and ev["symmetry"] is None
    res = follow_branch(rodopt.continuation.parameter_family(Problem(make_model("simple"), make_mesh(3.0, 20)), "ends"),
                        2.0, 1.0, 2.0, direction=-1, options=ContinuationOptions(ds=0.1))
    assert ev["param"] == pytest.approx(res.events[0].param, abs=1e-8)
    assert all(r["stable"] and r["certified"] for r in rows)
    end = min(rows, key=lambda r: r["param"])
    assert end["param"] == pytest.approx(1.0) and end["kind"] == "end"
    an = rodopt.analyze(rodopt.solve({"domain": {"T": 3, "u_left": 1, "u_right": 1}, "mesh": {"per_turn": 20}}))
    pr = an.prediction
    assert (end["case"], end["P"], end["atoms"]) == (pr.case, pr.P, an.atoms.shape[0]) == ("point", 0, 1)
    assert end["x0"] == pytest.approx(an.x0, abs=1e-9) and end["G"] == pytest.approx(an.G, rel=1e-6)
    assert all(r["case"] == "none" for r in rows if r["param"] > ev["param"] + 1e-9)
    # a point file is a solution the other commands take
    assert main(["check", str(out / end["file"])]) == 0


@pytest.mark.parametrize("args, words", [
    (["--param", "domain.T", "--from", "0.01", "--to", "2"], ["--from/--to", "domain.T", "h = 0.05", "0.01"]),
    (["--param", "domain.T", "--from", "1", "--to", "0"], ["domain.T", "greater than 0", "--to 0"]),
    (["--param", "mesh.per_turn", "--from", "20", "--to", "40"], ["mesh.per_turn", "not supported", "rodopt sweep"]),
    (["--param", "constraint.window", "--from", "0.5", "--to", "1"], ["constraint.window", "not supported"]),
    (["--param", "model.params.nope", "--from", "1", "--to", "2"], ["model.params.nope", "no parameter 'nope'",
                                                                    "model.params.lam"]),
    (["--param", "model.name", "--from", "1", "--to", "2"], ["model.name", "not a scalar"]),
    (["--param", "constraint.length", "--from", "1", "--to", "2"], ["constraint.length", "not supported"]),
    (["--param", "model.params.lam", "--from", "abc", "--to", "2"], ["--from", "abc"]),
    (["--param", "model.params.lam", "--from", "nan", "--to", "2"], ["--from", "nan"]),
    (["--param", "model.params.lam", "--from", "1", "--to", "1"], ["--from/--to", "empty"]),
    (["--param", "model.params.lam", "--from", "1", "--to", "2", "--max-branches", "0"], ["--max-branches", "0"]),
    (["--param", "model.params.lam", "--from", "1", "--to", "2", "--ds", "-1"], ["--ds", "-1"]),
])
def test_bad_input_exits_2_naming_the_key_and_writes_nothing(tmp_path, capsys, args, words):
    cfg = _config(tmp_path, BRATU, "b.yaml")
    out = tmp_path / "never"
    assert _exit(["continue", str(cfg), *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err
    assert "Traceback" not in err and "internal error" not in err
    assert not out.exists()


def test_a_failed_start_solve_exits_1_with_one_clear_line_and_writes_nothing(tmp_path, capsys):
    """Past the fold (λ = 4 > 3.52) the Bratu problem has no solution: IPOPT runs away."""
    cfg = _config(tmp_path, BRATU, "b.yaml")
    out = tmp_path / "o"
    assert main(["continue", str(cfg), "--param", "model.params.lam", "--from", "4", "--to", "5",
                 "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the start solve at model.params.lam = 4 failed" in err[0]
    assert "internal error" not in err[0] and not out.exists()


def test_a_rerun_solves_nothing_and_another_run_is_refused(tmp_path, capsys, monkeypatch):
    cfg = _config(tmp_path, SIMPLE, "s.yaml")
    out = tmp_path / "o"
    assert main(["continue", str(cfg), *SIMPLE_ARGS, "--out", str(out)]) == 0
    before = _files(out)
    capsys.readouterr()

    def never(*a, **k):
        raise AssertionError("solved again")

    monkeypatch.setattr(rodopt.continuation, "follow_branch", never)
    monkeypatch.setattr(rodopt.runs, "solve_config", never)
    assert main(["continue", str(cfg), *SIMPLE_ARGS, "--out", str(out)]) == 0
    assert "nothing solved" in capsys.readouterr().out
    assert _files(out) == before                                   # not one file rewritten
    run = rodopt.api.continue_branch(Config.from_yaml(cfg), "domain.ends", 2, 1, out, ds=0.1)
    assert not run.solved and run.result is None and run.rows == read_branches(out)
    # another range on the same folder: refused, the finished run untouched
    assert main(["continue", str(cfg), "--param", "domain.ends", "--from", "2", "--to", "0.9",
                 "--out", str(out)]) == 2
    assert "holds the finished continuation of another run" in capsys.readouterr().err
    assert _files(out) == before


def test_an_interrupted_run_leaves_no_half_written_file_and_restarts(tmp_path, capsys, monkeypatch):
    cfg = _config(tmp_path, SIMPLE, "s.yaml")
    out = tmp_path / "o"
    real = rodopt.io.write_solution
    calls = []

    def interrupted(*a, **k):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(rodopt.io, "write_solution", interrupted)
    assert main(["continue", str(cfg), *SIMPLE_ARGS, "--out", str(out)]) == 130
    files = _files(out)
    assert len([f for f in files if f.startswith("points/")]) == 2         # the two written before
    assert not {"branches.csv", "special_points.json", "continuation.json"} & set(files)
    assert not [f for f in files if ".tmp" in f or f.endswith(".lock")]
    monkeypatch.setattr(rodopt.io, "write_solution", real)
    assert main(["continue", str(cfg), *SIMPLE_ARGS, "--out", str(out)]) == 0      # restarts, completes
    rows = read_branches(out)
    assert read_continuation(out)["complete"] and all((out / r["file"]).is_file() for r in rows)
    assert not (out / "progress").exists()                                     # removed once finished
    # interrupted while following the branch: only the progress (the start solve), no result file
    fresh = tmp_path / "fresh"

    def stop(*a, **k):
        raise KeyboardInterrupt

    follow = rodopt.continuation.follow_branch
    monkeypatch.setattr(rodopt.continuation, "follow_branch", stop)
    assert main(["continue", str(cfg), *SIMPLE_ARGS, "--out", str(fresh)]) == 130
    assert sorted(_files(fresh)) == [".rodopt-run.json", "progress/journal.json", "progress/start.npz"]   # the kind first
    # the rerun takes the stored start: no second start solve
    monkeypatch.setattr(rodopt.continuation, "follow_branch", follow)
    monkeypatch.setattr(rodopt.runs, "solve_config", lambda *a, **k: pytest.fail("the start solved again"))
    assert main(["continue", str(cfg), *SIMPLE_ARGS, "--out", str(fresh)]) == 0
    assert read_branches(fresh) == rows


def _segments(fig):
    ax = fig.axes[0]
    return [(ln.get_gid(), ln.get_linestyle(), ln.get_xydata()) for ln in ax.get_lines()
            if (ln.get_gid() or "").startswith("branch")]


def test_the_bifurcation_diagram_draws_stable_solid_unstable_dashed_and_labels_the_fold(bratu):
    _, out, code = bratu
    assert code == 0
    rows = read_branches(out)
    fig = figure_bifurcation(out, "energy")
    segs = _segments(fig)
    assert {ls for _, ls, _ in segs} == {"-", "--"}
    seen = set()
    for gid, ls, xy in segs:
        stable = gid.endswith(" stable")
        assert ls == ("-" if stable else "--")
        for x, y in xy[:-1]:                       # the last vertex joins the next run
            (r,) = [r for r in rows if r["param"] == x and r["energy"] == y]
            assert r["stable"] is stable
            seen.add(r["point"])
    assert len(seen) >= len(rows) - 2              # every point drawn (ends of runs aside)
    labels = [t.get_text() for t in fig.axes[0].texts]
    assert labels == ["LP"]
    assert fig.axes[0].get_xlabel() == "λ (model.params.lam)"
    assert fig.axes[0].get_ylabel() == "energy F"
    with pytest.raises(ValueError, match="measure"):
        figure_bifurcation(out, "nope")
    # rodopt plot recognizes the folder
    assert main(["plot", str(out)]) == 0 and (out / "bifurcation.png").stat().st_size > 1000


@pytest.fixture(scope="module")
def gallery():
    return runpy.run_path(str(ROOT / "docs" / "examples" / "plot_06_double_well_bifurcation.py"))


@pytest.mark.slow          # the docs build runs the example too
def test_the_gallery_double_well_matches_the_discrete_closed_forms(gallery):
    """The example's two readings at h = 1/40: each bifurcation at its discrete threshold, in its
    symmetry class, and the minimizer at α = 60 (≥: the symmetric bump; =: the antisymmetric branch)."""
    runs = gallery["runs"]
    h = 1 / 40
    ge, eq = runs[">="], runs["="]
    assert [(s["type"], s["space"], s["symmetry"]) for s in ge.special_points] == [
        ("bifurcation", "P", "symmetric"), ("bifurcation", "P", "antisymmetric"),
        ("bifurcation", "face", "symmetric"), ("bifurcation", "P", "symmetric")]
    expected = [fem_alpha(1, h), fem_alpha(2, h), face_threshold(h), fem_alpha(3, h)]
    assert [s["param"] for s in ge.special_points] == pytest.approx(expected, abs=1e-7)
    assert [s["symmetry"] for s in eq.special_points] == ["antisymmetric", "symmetric"]
    assert [s["param"] for s in eq.special_points] == pytest.approx([fem_alpha(2, h), face_threshold(h)], abs=1e-7)
    assert all(s["error"] <= s["tolerance"] for run in runs.values() for s in run.special_points)
    assert [s["switched"] for s in ge.special_points] == [[1], [2], [3], [4]]
    for run, winner, cls in ((ge, 1, "symmetric"), (eq, 1, "antisymmetric")):
        res = run.result
        ends = {b.id: b.points[-1] for b in res.branches}
        assert all(p.param == pytest.approx(60.0) for p in ends.values())
        best = min(ends, key=lambda b: ends[b].energy)
        assert best == winner and ends[best].stable
        assert [b for b, p in ends.items() if p.stable] == [winner]        # the only stable end
        assert mirror_class(res.mesh.x, np.zeros(res.mesh.n), ends[best].u) == cls
    # the '=' reading: u ≡ 0 stable exactly below α₂; the '≥' reading: unstable past α₁
    for run, alpha in ((eq, fem_alpha(2, h)), (ge, fem_alpha(1, h))):
        trivial = [r for r in run.rows if r["branch"] == 0 and r["kind"] != "bifurcation"]
        assert all(r["stable"] == (r["param"] < alpha) for r in trivial)
    assert {r["case"] for r in eq.rows} == {"equality"}
    # the example's figure: one BP label per bifurcation in each panel
    fig = figure_bifurcation(ge, "u_max_abs")
    assert [t.get_text() for t in fig.axes[0].texts] == ["BP"] * 4
    assert gallery["fig"].axes[0].get_ylabel() == "max |u|"
    # the default measure is the L2 norm (AUTO's), and it separates the branches the energy puts on one line
    fig = figure_bifurcation(ge)
    assert fig.axes[0].get_ylabel().startswith("‖u‖₂")


def test_continuation_family_rebuilds_custom_models_and_checks_the_configuration():
    cfg = Config.from_dict({"model": {"name": "custom", "params": {"k": 2, "c": 1}, "a": "1/2", "b": "k*(u+c)^2/2"},
                            "domain": {"T": 3}, "mesh": {"per_turn": 10}})
    fam = continuation_family(cfg, "model.params.k")
    p = fam(5.0)
    assert p.model.params == {"k": 5.0, "c": 1.0} and float(p.model.b(1.0)) == pytest.approx(10.0)
    assert p.mesh is fam(1.0).mesh and p.u_left == 1.0
    ends = continuation_family(cfg, "domain.ends")(0.25)
    assert (ends.u_left, ends.u_right) == (0.25, 0.25)
    for key, data, word in (("model.params.k", {"constraint": {"thickness": 0.1}}, "constraint.thickness"),
                            ("domain.T", {"constraint": {"length": 60}}, "constraint.length"),
                            ("model.params.k", {"solver": {"bounds": [-2, 2]}}, "solver.bounds"),
                            ("domain.u_lft", {}, "did you mean 'domain.u_left'")):
        bad = Config.from_dict({**cfg.to_dict(), **data})
        with pytest.raises(ConfigError, match=word):
            continuation_family(bad, key)
    with pytest.raises(ConfigError, match="model.params.r"):
        with_value(Config.from_dict({"model": {"name": "rod", "params": {"r": 2, "alpha": 0.5}},
                                     "domain": {"T": 3}}), "model.params.r", 0.0)


@pytest.mark.parametrize("obj", [rodopt.api.continue_branch, continuation_family])
def test_the_documented_examples_run(obj):
    runner = doctest.DocTestRunner()
    for test in doctest.DocTestFinder().find(obj, globs=vars(sys.modules[obj.__module__])):
        runner.run(test)
    assert runner.summarize(verbose=False).failed == 0 and runner.summarize(verbose=False).attempted > 0


def test_special_points_json_is_a_list_of_plain_objects(bratu):
    _, out, _ = bratu
    data = json.loads((out / "special_points.json").read_text())
    assert isinstance(data, list) and all({"type", "param", "branch", "symmetry", "file"} <= set(d) for d in data)


K_ENDS = """model: {name: custom, params: {k: 2}, a: "1/2", b: "k*(u+1)^2/2"}
domain: {T: 4}
mesh: {per_turn: 30}
"""


def test_a_run_stopped_by_the_point_limit_says_so_first_and_exits_5(tmp_path, capsys):
    """The issue's case (b = k(u+1)²/2, T = 4, 30 per turn, domain.ends from 1 towards −3) with a
    point limit of 40: the run is written, its first summary line says it stopped short and why, it
    exits 5, and continuation.json records reached false with the reason per branch."""
    cfg = _config(tmp_path, K_ENDS, "k.yaml")
    out = tmp_path / "short"
    code = main(["continue", str(cfg), "--param", "domain.ends", "--from", "1", "--to", "-3", "--max-points", "40",
                 "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 5
    summary = [ln for ln in text.splitlines() if ln.startswith("continue: ") and "solving the start" not in ln]
    assert summary[0].startswith("continue: STOPPED SHORT of domain.ends = -3: branch 0")
    assert "40 steps (the point limit" in summary[0] and "--max-points" in summary[0]
    rec = read_continuation(out)
    assert rec["summary"]["reached"] is False
    (end,) = rec["summary"]["branch_ends"]
    assert end["reached"] is False and end["reason"].startswith("40 steps (the point limit")
    assert end["ends"][1] == "start" and end["param_min"] > -3        # the half towards --to, short of it
    assert len(read_branches(out)) >= 41                              # the points it did follow are written


def test_a_run_that_reaches_its_range_records_reached_true(tmp_path, capsys):
    cfg = _config(tmp_path, SIMPLE, "simple.yaml")
    out = tmp_path / "full"
    assert main(["continue", str(cfg), *SIMPLE_ARGS, "--out", str(out)]) == 0
    assert "STOPPED SHORT" not in capsys.readouterr().out
    rec = read_continuation(out)
    assert rec["summary"]["reached"] is True
    assert all(e["reached"] and e["reason"] is None for e in rec["summary"]["branch_ends"])
    assert rodopt.api.ContinuationRun("domain.ends", (2, 1), [], [], rec).reached


@pytest.mark.parametrize("reason, reached", [
    ("reached λ = 4", True), ("start", True), ("λ₀ is the end of the range", True),
    ("400 steps (the point limit, max_steps) at λ = 0.05", False),
    ("the step fell below ds_min = 1e-06 at λ = 0.1", False), ("escape at λ = 0.2: the branch runs to ...", False),
    ("reached λ = 2.3e-07; the range is clipped where the model stops being valid", False),
    ("more than 200 contact events", False), ("", False)])
def test_which_end_reasons_reach_the_range(reason, reached):
    from rodopt.continuation import reached_end
    assert reached_end(reason) is reached


def test_the_summary_lists_ten_events_in_short_lines_and_verbose_lists_all(tmp_path, capsys):
    """Past 10 contact events the summary counts the others (all in special_points.json), each line
    at most 120 characters; --verbose lists every one in full."""
    cfg = _config(tmp_path, K_ENDS, "k.yaml")
    args = ["continue", str(cfg), "--param", "domain.ends", "--from", "1", "--to", "-3", "--max-points", "60"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 5
    short = capsys.readouterr().out.splitlines()
    events = read_special_points(tmp_path / "a")
    n = sum(s["type"] == "event" for s in events)
    assert n > 10
    listed = [ln for ln in short if ln.startswith("  event ")]
    assert len(listed) == 10 and all(len(ln) <= 120 for ln in listed)
    assert f"  … and {n - 10} more contact events, every one in {tmp_path / 'a' / 'special_points.json'}" \
        in "\n".join(short)
    assert main([*args, "--out", str(tmp_path / "b"), "--verbose"]) == 5
    full = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("  event ")]
    assert len(full) == n and max(map(len, full)) > 120
    assert main([*args[:2], "--event", "onset", "--param", "domain.ends", "--to", "0", "--param2",
                 "model.params.k", "--from2", "1", "--to2", "3", "--verbose"]) == 2
