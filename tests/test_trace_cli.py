"""``rodopt continue --event`` end to end: curve.csv and curve.json against trace_special_point and
the closed form, bad keys, resume, the figures and the gallery's phase diagram.

Reference: a = 1/2, b = k(u + 1)²/2 on T = 3 with u(0) = u(T) = c.  Without contact
u = −1 + (c + 1) cosh(√k (x − T/2))/cosh(√k T/2), and the centre window closes at
c*(k) = √k cosh(√k T/2)/(2 sinh(√k/2)) − 1 (derived in tests/test_twoparam.py::onset); with
contact on [x0, T − x0] of length L, c = cosh(√k (T − 1 − L)/2) − 1 (L = 0: point → interval,
L = 1: P from 1 to 2).
"""

import functools
import json
import math
import runpy
import shutil
from pathlib import Path

import numpy as np
import pytest

from rodopt import Problem, make_mesh, make_model
from rodopt.api import trace_event
from rodopt.build import continuation_family2
from rodopt.cli import main
from rodopt.config import Config, ConfigError
from rodopt.io import read_curve, read_curve_record, read_curve_table
from rodopt.plot import figure_curve, figure_phase
from rodopt.twoparam import trace_special_point

ROOT = Path(__file__).resolve().parents[1]
T = 3.0

K_MODEL = """model: {name: custom, params: {k: 1}, a: "1/2", b: "k*(u+1)^2/2"}
domain: {T: 3, u_left: 4, u_right: 4}
mesh: {per_turn: 10}
"""
ARGS = ["--event", "onset", "--param", "domain.ends", "--param2", "model.params.k", "--to", "0",
        "--from2", "0.5", "--to2", "2"]


def onset(k: float) -> float:
    r = math.sqrt(k)
    return r * math.cosh(r * T / 2) / (2 * math.sinh(r / 2)) - 1


def structure(k: float, length: int) -> float:
    return math.cosh(math.sqrt(k) * (T - 1 - length) / 2) - 1


@functools.lru_cache(maxsize=None)
def k_model(k: float):
    return make_model("custom", {"k": k}, a="1/2", b="k*(u+1)^2/2")


def _files(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}


def _exit(args) -> int:
    try:
        return main(args)
    except SystemExit as exc:
        return exc.code


@pytest.fixture(scope="module")
def onset_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("trace")
    cfg = tmp / "k.yaml"
    cfg.write_text(K_MODEL)
    out = tmp / "out"
    code = main(["continue", str(cfg), *ARGS, "--out", str(out)])
    return cfg, out, code


def test_the_command_writes_the_curve_of_trace_special_point(onset_run, capsys):
    """curve.csv's columns are the keys (KEY2 first) and its values those of trace_special_point
    called directly on the same family; the onset is the closed form's up to O(h²)."""
    cfg_path, out, code = onset_run
    assert code == 0
    assert sorted(p.name for p in out.iterdir()) == [".rodopt-run.json", "curve.csv", "curve.json"]
    header = (out / "curve.csv").read_text().splitlines()[0]
    assert header == "model.params.k,domain.ends,error,energy"
    table = read_curve_table(out)
    mesh = make_mesh(T, 10)
    direct = trace_special_point(lambda lam, mu: Problem(k_model(float(mu)), mesh, lam, lam), "onset", (0.0, 4.0),
                                 (0.5, 2.0), lam0=4.0, mu0=1.0, direction=-1, key="domain.ends",
                                 key2="model.params.k")
    ref = direct.table()
    assert list(table) == list(ref)
    for col in ("model.params.k", "domain.ends"):
        np.testing.assert_allclose(table[col], ref[col], rtol=0, atol=1e-10)
    np.testing.assert_allclose(table["energy"], ref["energy"], rtol=1e-9)
    assert np.all(table["error"] <= 1e-9)
    assert table["model.params.k"][0] == pytest.approx(0.5, abs=1e-12)
    assert table["model.params.k"][-1] == pytest.approx(2.0, abs=1e-12)
    h = mesh.h
    e = table["domain.ends"] - np.array([onset(k) for k in table["model.params.k"]])
    assert np.all(e < 0) and np.all(np.abs(e) < 0.1 * h ** 2)        # the discrete onset, C h² below
    rec = read_curve_record(out)
    assert rec["complete"] and rec["event"] == "onset" and rec["key"] == "domain.ends"
    assert rec["key2"] == "model.params.k" and rec["range"] == [4.0, 0.0] and rec["range2"] == [0.5, 2.0]
    assert rec["summary"]["method"] == "extended" and rec["summary"]["points"] == len(table["error"])
    assert rec["summary"]["tolerance"] <= 1e-9 and rec["summary"]["cost_total"] == sum(rec["summary"]["cost"])
    assert rec["config"]["model"]["b"] == "k*(u+1)^2/2" and "rodopt" in rec["versions"]
    curve = read_curve(out)
    assert curve.kind == "onset" and curve.key2 == "model.params.k"
    assert curve.lam_at(1.0) == pytest.approx(direct.lam_at(1.0), abs=1e-10)


def test_a_rerun_solves_nothing(onset_run, capsys, monkeypatch):
    cfg_path, out, code = onset_run
    before = _files(out)
    import rodopt.twoparam

    def boom(*a, **k):
        raise AssertionError("solved again")
    monkeypatch.setattr(rodopt.twoparam, "trace_special_point", boom)
    capsys.readouterr()
    assert main(["continue", str(cfg_path), *ARGS, "--out", str(out)]) == 0
    assert "nothing solved" in capsys.readouterr().out
    assert _files(out) == before
    # another range is another run: the folder is refused (exit 2), nothing changed
    other = [*ARGS[:-1], "1.5"]
    assert main(["continue", str(cfg_path), *other, "--out", str(out)]) == 2
    assert "another run" in capsys.readouterr().err
    assert _files(out) == before


@pytest.mark.parametrize("change, words", [
    # domain.T is a key of the fitted curves (tests/test_fitted_twoparam.py): its range is checked
    (["--param2", "domain.T"], ["--param2 domain.T", "outside"]),
    (["--param2", "model.params.nope"], ["--param2 model.params.nope", "no parameter 'nope'"]),
    (["--param2", "domain.ends"], ["--param2 domain.ends", "same key"]),
    (["--param2", "domain.u_left"], ["--param2 domain.u_left", "domain.ends"]),
    (["--param", "mesh.per_turn"], ["--param mesh.per_turn", "not supported"]),
    (["--param", "model.params.q"], ["--param model.params.q", "no parameter 'q'"]),
    (["--event", "nope"], ["--event nope", "onset", "p-change"]),
    (["--to2", "0.5"], ["--from2/--to2", "empty"]),
    (["--from2", "1.5"], ["--param2 model.params.k", "outside", "1.5"]),
    (["--to", None], ["--to"]),
    (["--param2", None], ["--param2"]),
])
def test_bad_requests_exit_2_naming_the_key_and_write_nothing(tmp_path, capsys, change, words):
    cfg = tmp_path / "k.yaml"
    cfg.write_text(K_MODEL)
    args = list(ARGS)
    i = args.index(change[0])
    if change[1] is None:
        del args[i:i + 2]
    else:
        args[i + 1] = change[1]
    out = tmp_path / "out"
    assert _exit(["continue", str(cfg), *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    for w in words:
        assert w in err, (w, err)
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k.yaml"]


def test_no_event_in_the_range_exits_1_and_writes_nothing(tmp_path, capsys):
    """From c = 4 upwards there is no onset (the rod leaves contact further only)."""
    cfg = tmp_path / "k.yaml"
    cfg.write_text(K_MODEL)
    args = list(ARGS)
    args[args.index("--to") + 1] = "6"
    out = tmp_path / "out"
    assert _exit(["continue", str(cfg), *args, "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "no onset" in err and "domain.ends" in err
    assert not out.exists()


def test_two_key_family_keys_and_values():
    cfg = Config.from_dict({"model": {"name": "custom", "params": {"k": 1}, "a": "1/2", "b": "k*(u+1)^2/2"},
                            "domain": {"T": 3}, "mesh": {"per_turn": 10}})
    at2 = continuation_family2(cfg, "model.params.k", "domain.u_right")
    p = at2(0.7, -0.25)
    assert p.model.params == {"k": 0.7} and p.u_right == -0.25 and p.u_left == cfg.domain.u_left
    assert at2(0.7, 0.0).model is p.model                       # one Model per value of k
    with pytest.raises(ConfigError, match="--param2 model.params.k: the same key"):
        continuation_family2(cfg, "model.params.k", "model.params.k")
    with pytest.raises(ConfigError, match="--param2 constraint.window"):
        continuation_family2(cfg, "domain.ends", "constraint.window")


def test_plot_command_and_the_curve_figure(onset_run, capsys, tmp_path):
    cfg_path, run, code = onset_run
    out = tmp_path / "out"             # a copy: the other tests of the run see only what `continue` wrote
    shutil.copytree(run, out)
    assert main(["plot", str(out)]) == 0
    assert (out / "curve.png").stat().st_size > 0 and (out / "curve.pdf").stat().st_size > 0
    fig = figure_curve(out)
    ax = fig.axes[0]
    curve = read_curve(out)
    (line,) = [ln for ln in ax.lines if ln.get_gid() == "curve"]
    np.testing.assert_array_equal(line.get_xdata(), curve.mu)
    np.testing.assert_array_equal(line.get_ydata(), curve.lam)
    assert ax.get_xlabel() == "k (model.params.k)" and ax.get_ylabel() == "end values u(0) = u(T) (domain.ends)"
    assert "discrete location error" in ax.get_title() and "not of the continuum" in ax.get_title()
    # the sides named from the record's two solves: no contact at the start (ends = 4, above the onset),
    # contact just below the curve (the closed form's onset at k = 1 is 0.99)
    sides = json.loads((out / "curve.json").read_text())["summary"]["sides"]
    assert sides["start"]["case"] == "none" and sides["past"]["case"] != "none"
    assert sides["past"]["key"] < onset(1.0) < sides["start"]["key"]
    regions = {t.get_text(): t.get_position()[1] for t in ax.texts if t.get_gid() == "region"}
    assert set(regions) == {"no contact", sides["past"]["name"]} and sides["past"]["name"].startswith("contact")
    assert regions["no contact"] > curve.lam.max() and regions[sides["past"]["name"]] < curve.lam.min()
    # errors of 1e-14: no visible band
    assert not [c for c in ax.collections if c.get_gid() == "error band"]
    # a curve with errors of 5 % of its extent gets one
    from dataclasses import replace
    wide = replace(curve, error=np.full(len(curve), 0.05 * np.ptp(curve.lam)))
    assert [c for c in figure_curve(wide).axes[0].collections if c.get_gid() == "error band"]


@pytest.fixture(scope="module")
def gallery():
    import matplotlib
    matplotlib.use("Agg")
    return runpy.run_path(str(ROOT / "docs" / "examples" / "plot_07_phase_diagram.py"))


def test_the_gallery_phase_diagram_matches_the_closed_forms(gallery):
    """The example's curves against the closed forms (onset O(h²), the structure curves O(h)),
    its probe labels, and the figure's artists."""
    runs, h = gallery["runs"], 0.1
    on = runs["onset"].curve
    assert on.method == "extended" and on.ends[0].startswith("reached") and on.ends[1].startswith("reached")
    for k in (0.5, 1.0, 2.0):
        e = on.lam_at(k) - onset(k)
        assert -0.1 * h ** 2 < e < 0, (k, e)
    for name, length in (("interval", 0), ("p-change", 1)):
        c = runs[name].curve
        assert c.method == "relocate" and c.mu.min() == pytest.approx(0.5) and c.mu.max() == pytest.approx(2.0)
        e = c.lam - np.array([structure(k, length) for k in c.mu])
        assert np.all(e < 0) and np.all(np.abs(e) < 4 * h), (name, e)
    # the gallery prints these numbers
    for name, k, traced, exact in gallery["rows"]:
        assert traced == pytest.approx(runs[name].curve.lam_at(k)) and exact == pytest.approx(
            gallery["reference"][name](k))
    d = gallery["diagram"]
    assert set(d.regions) == {"none", "point", "interval P=1", "interval P=2"}
    assert gallery["probes"] == {(1.0, 3.0): "none", (1.0, 1.0): "point", (1.0, 0.25): "interval P=1",
                                 (1.0, 0.0): "interval P=2"}
    # every grid point clear of the curves carries the label the closed forms give
    checked = 0
    for j, k in enumerate(d.mu):
        bounds = [on.lam_at(k), runs["interval"].curve.lam_at(k), runs["p-change"].curve.lam_at(k)]
        for i, c in enumerate(d.lam):
            if min(abs(c - b) for b in bounds) < 0.02:
                continue
            expected = ("none" if c > bounds[0] else "point" if c > bounds[1] else
                        "interval P=1" if c > bounds[2] else "interval P=2")
            assert d.labels[i, j] == expected, (k, c)
            checked += 1
    assert checked > 0.8 * d.labels.size
    ax = gallery["ax"]
    assert len([ln for ln in ax.lines if ln.get_gid() == "curve"]) == 3
    (closed,) = [ln for ln in ax.lines if ln.get_gid() == "closed form"]
    np.testing.assert_allclose(closed.get_ydata(), [onset(k) for k in closed.get_xdata()])
    assert sorted(t.get_text() for t in ax.texts if t.get_gid() == "region") == sorted(d.regions)
    assert ax.get_xlabel() == "k (model.params.k)" and ax.get_ylabel() == "end values u(0) = u(T) (domain.ends)"


def test_figure_phase_from_curve_folders_builds_the_family(onset_run):
    """From a curve folder alone, figure_phase rebuilds problem_at2 from curve.json's configuration."""
    cfg_path, out, code = onset_run
    fig = figure_phase([out], lam_range=(0.5, 3.5), mu_range=(0.5, 2.0), n_lam=5, n_mu=3)
    d = fig.phase_diagram
    assert d.labels.shape == (5, 3) and d.key == "domain.ends" and d.key2 == "model.params.k"
    curve = read_curve(out)
    for j, k in enumerate(d.mu):
        for i, c in enumerate(d.lam):
            if abs(c - curve.lam_at(k)) > 0.05:
                assert (d.labels[i, j] == "none") == (c > curve.lam_at(k)), (k, c, d.labels[i, j])
    with pytest.raises(ValueError, match="problem_at2"):
        figure_phase([curve])


def test_no_event_because_of_the_point_limit_gives_that_reason():
    """The --event form's 'no onset' message repeats the branch's true end reason: a point limit of
    2 steps of 0.01 ends the search at 3.986, far above the onset, and the message says the limit."""
    from rodopt.continuation import ContinuationOptions
    mesh = make_mesh(T, 10)
    words = r"no onset .*the branch ends: 2 steps \(the point limit, max_steps\) at λ = 3\.98"
    with pytest.raises(RuntimeError, match=words):
        trace_special_point(lambda lam, mu: Problem(k_model(float(mu)), mesh, lam, lam), "onset", (0.0, 4.0),
                            (0.5, 2.0), lam0=4.0, mu0=1.0, direction=-1,
                            continuation=ContinuationOptions(max_steps=2, ds=0.01, ds_max=0.01))
