"""Figures: atoms drawn per atom and by family, status texts, sweep figures with their events."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

import rodopt
from rodopt.io import read_events
from rodopt.sweep import run_sweep
from rodopt.plot import (_degenerate, atom_families, figure_3d, figure_fg, figure_forces, figures_sweep,
                         plot_all, plot_sweep)


def _texts(fig) -> list[str]:
    from matplotlib.text import Text
    return [t.get_text() for t in fig.findobj(Text)]


def _event_lines(ax) -> list:
    return [ln for ln in ax.get_lines() if ln.get_gid() == "event"]


@pytest.fixture(scope="module")
def interval():
    sol = rodopt.solve({"domain": {"T": 8}, "mesh": {"per_turn": 50}})
    return sol, rodopt.check(sol)


@pytest.fixture(scope="module")
def no_contact():
    sol = rodopt.solve({"domain": {"T": 2}, "mesh": {"per_turn": 30}})
    return sol, rodopt.check(sol)


def test_families_follow_the_theorem(interval):
    _, an = interval
    pr = an.prediction
    assert pr.case == "interval" and pr.P == 5
    fam = atom_families(an)
    assert fam.shape == (an.atoms.shape[0],)
    x, w = an.atoms[:, 0], an.atoms[:, 1]
    X, Y = fam == "X", fam == "Y"
    assert X.sum() == pr.P and Y.sum() == pr.P               # P atoms in each family
    assert np.all(np.diff(w[X]) < 0)                          # a_i = g1(1 − i/P): decreasing
    assert np.all(np.diff(w[Y]) > 0)                          # b_i = g1(i + 1)/P: increasing
    assert np.allclose(x[X], pr.x0 + np.arange(pr.P), atol=0.05)
    assert np.allclose(x[Y], pr.x0 + pr.p + np.arange(pr.P), atol=0.05)


def test_families_do_not_depend_on_the_order_of_the_atoms(interval):
    """Dropping an atom (a light one lost, say) must not swap the families of the others."""
    _, an = interval
    fam = atom_families(an)
    keep = np.arange(an.atoms.shape[0]) != 1
    assert list(atom_families(replace(an, atoms=an.atoms[keep]))) == list(fam[keep])


def test_families_of_a_single_point_and_of_no_contact(no_contact):
    sol = rodopt.solve({"domain": {"T": 3}, "mesh": {"per_turn": 30}})
    an = rodopt.check(sol)
    assert an.prediction.case == "point" and list(atom_families(an)) == ["point"]
    assert atom_families(no_contact[1]).size == 0


def test_plot_all_writes_the_files(tmp_path, interval):
    sol, an = interval
    paths = plot_all(sol, an, tmp_path, three_d=True)
    for name in ("fg", "forces", "rod3d"):
        for ext in ("png", "pdf"):
            assert (tmp_path / f"{name}.{ext}") in paths and (tmp_path / f"{name}.{ext}").stat().st_size > 1000
    fig = figure_forces(sol, an)
    labels = [t for t in _texts(fig) if "family" in t]
    assert any(t.startswith("X family") and "(5)" in t for t in labels)
    assert any(t.startswith("Y family") and "(5)" in t for t in labels)
    assert any("support of g: [x0, x1 + 1]" in t for t in _texts(figure_fg(sol, an)))
    assert not any("no contact" in t or "degenerate" in t for t in _texts(fig))


def test_no_contact_is_said(tmp_path, no_contact):
    sol, an = no_contact
    assert an.atoms.shape[0] == 0
    for fig in (figure_fg(sol, an), figure_forces(sol, an), figure_3d(sol, an)):
        assert "no contact" in _texts(fig)
    plot_all(sol, an, tmp_path, three_d=True)
    assert (tmp_path / "fg.png").is_file() and (tmp_path / "forces.pdf").is_file()


@pytest.mark.parametrize("form", ["dict", "object"])
def test_degenerate_is_said(interval, form):
    sol, an = interval
    reasons = ["|u| = 4.2e+03 exceeds the escape threshold 3.87", "box bound active at 3 nodes"]
    diag = {"diagnostics": {"degenerate": True, "reasons": reasons}} if form == "dict" \
        else SimpleNamespace(degenerate=True, reasons=reasons)
    bad = replace(an, diagnostics=diag)
    assert _degenerate(bad) == (True, reasons)
    for fig in (figure_fg(sol, bad), figure_forces(sol, bad)):
        assert any(t.replace("\n", " ") == f"degenerate: {reasons[0]}" for t in _texts(fig))
    # the 3D view says so over the whole figure (an escape draws as a vertical line)
    (banner,) = [t for t in figure_3d(sol, bad).texts if t.get_gid() == "degenerate"]
    assert banner.get_text().replace("\n", " ").startswith(f"DEGENERATE SOLUTION: {reasons[0]}")
    assert not [t for t in figure_3d(sol, an).texts if t.get_gid() == "degenerate"]
    assert _degenerate(an) == (False, [])
    assert _degenerate(replace(an, diagnostics=None)) == (False, [])
    assert _degenerate(replace(an, diagnostics=SimpleNamespace(degenerate=False, reasons=None))) == (False, [])


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    run_sweep({"model": {"name": "simple"}, "mesh": {"per_turn": 20},
                            "sweep": {"T": [3, 3.5, 4, 4.5]}}, out, log=lambda *a: None)
    return out


def test_plot_sweep_draws_the_events(sweep_dir):
    events = read_events(sweep_dir)
    assert len(events) >= 1                      # single point → interval between 3.5 and 4
    paths = plot_sweep(sweep_dir)
    for name in ("x0T", "FvsT", "atom_map"):
        for ext in ("png", "pdf"):
            assert (sweep_dir / f"{name}.{ext}") in paths and (sweep_dir / f"{name}.{ext}").stat().st_size > 1000
    figs = figures_sweep(sweep_dir)
    for name in ("x0T", "FvsT", "atom_map"):
        ax = figs[name].axes[0]
        lines = _event_lines(ax)
        assert len(lines) == len(events), name
        assert sorted(ln.get_xdata()[0] for ln in lines) == pytest.approx(sorted(e["T"] for e in events))
        assert all(any(e["event"] in t for t in _texts(figs[name])) for e in events)
    # the simple model: F − T/2 with a zoom onto F − T/2 − (2√3 − ln(2+√3))
    top, zoom = figs["FvsT"].axes
    assert top.get_ylabel().startswith("F − T/2") and "2√3 − ln(2+√3)" in zoom.get_ylabel()
    # every axis says what it is; 4 samples per unit of T are sparse: each one a marker
    for name in ("x0T", "FvsT", "atom_map"):
        for ax in figs[name].axes[:2 if name == "FvsT" else 1]:
            assert ax.get_xlabel() == "T, length in turns (domain.T)"
            assert "(" in ax.get_ylabel() or "−" in ax.get_ylabel(), ax.get_ylabel()
    (marks,) = [ln for ln in zoom.get_lines() if ln.get_gid() == "samples"]
    assert marks.get_marker() == "o" and marks.get_linestyle() == "None"
    (marks,) = [ln for ln in figs["x0T"].axes[0].get_lines() if ln.get_gid() == "samples"]
    assert marks.get_marker() == "o" and len(marks.get_xdata()) == 4
    # the y range fitted to the data (the limit line drawn only where it is near them)
    lo, hi = top.get_ylim()
    F = [r["energy"] - r["T"] / 2 for r in rodopt.io.read_sweep_table(sweep_dir) if r["success"]]
    assert lo <= min(F) and max(F) <= hi and hi - lo < 3 * (max(F) - min(F)) + 1e-9


def test_many_events_are_lines_with_a_few_labels(sweep_dir, monkeypatch):
    """37 events (the shipped sweep's count): 37 dotted lines, at most MAX_EVENT_LABELS_SWEEP labels,
    none rotated, and the title says how many are labelled."""
    import rodopt.plot as plot
    many = [{"event": f"P {k} → {k + 1}", "T": 3 + 0.04 * k} for k in range(37)]
    monkeypatch.setattr(plot, "read_events", lambda out: many)
    ax = plot.figures_sweep(sweep_dir)["x0T"].axes[0]
    assert len(_event_lines(ax)) == 37
    top = [c for c in ax.child_axes]
    (sec,) = top
    labels = [t for t in sec.get_xticklabels() if t.get_text()]
    assert 2 <= len(labels) <= plot.MAX_EVENT_LABELS_SWEEP
    assert all(t.get_rotation() == 0 for t in labels)
    assert f"37 events of events.json, {len(labels)} labelled" in ax.get_title()


def test_plot_sweep_without_events_and_of_another_model(tmp_path):
    """No events.json: no event lines; a model other than the simple one: F(T), not F − T/2."""
    out = tmp_path / "rod"
    run_sweep({"model": {"name": "rod", "params": {"r": 2.0, "alpha": 0.5}}, "mesh": {"per_turn": 20},
                            "sweep": {"T": [3, 3.5]}}, out, events=False, log=lambda *a: None)
    figs = figures_sweep(out)
    assert len(figs["FvsT"].axes) == 1 and figs["FvsT"].axes[0].get_ylabel() == "energy F"
    assert all(not _event_lines(f.axes[0]) for f in figs.values())
    assert {p.name for p in plot_sweep(out)} >= {"x0T.png", "FvsT.png", "atom_map.png"}


# ---------------------------------------------------------------------------
# the bifurcation diagram: measures, labels, branches that lie on one another
# ---------------------------------------------------------------------------

def _run(rows, key="model.params.alpha", model="double-well", T=1.0, specials=()):
    return SimpleNamespace(rows=rows, special_points=list(specials), key=key,
                           record={"config": {"model": {"name": model}, "domain": {"T": T}}})


def _row(branch, point, param, energy, stable=True, s=None, **kw):
    row = {"branch": branch, "point": point, "param": param, "energy": energy, "stable": stable,
           "s": float(point) if s is None else s, "u_max_abs": abs(energy), "u_l2": 0.1 * energy, "x0": None,
           "x1": None, "u_mid": 0.0, "contact_mass": 0.0}
    row.update(kw)
    return row


def _branch_lines(ax, bid):
    return [ln for ln in ax.get_lines() if (ln.get_gid() or "").startswith(f"branch {bid} ")
            and not ln.get_gid().endswith("start")]


def test_overlapping_branches_stay_apart():
    """Branch 1 lies on branch 0 over its first half (as branch 3 of the double well on branch 0
    from 40.4 to 44.4): it is drawn on top, thinner, with another marker, its first point marked."""
    from rodopt.plot import BRANCH_MARKERS, figure_bifurcation
    xs = np.linspace(40, 50, 11)
    rows = [_row(0, k, x, x, stable=False) for k, x in enumerate(xs)]
    rows += [_row(1, k, x, x + (0 if x <= 45 else x - 45), stable=False) for k, x in enumerate(xs[:])]
    specials = [{"type": "bifurcation", "branch": 0, "point": 0, "param": 40.0}]
    ax = figure_bifurcation(_run(rows, specials=specials), "energy").axes[0]
    (l0,), (l1,) = _branch_lines(ax, 0), _branch_lines(ax, 1)
    assert l0.get_marker() != l1.get_marker() and {l0.get_marker(), l1.get_marker()} <= set(BRANCH_MARKERS)
    assert l1.get_zorder() > l0.get_zorder() and l1.get_linewidth() < l0.get_linewidth()
    assert l0.get_linestyle() == l1.get_linestyle() == "--"          # unstable, each its own dash pattern
    (start,) = [ln for ln in ax.get_lines() if ln.get_gid() == "branch 1 start"]
    assert tuple(start.get_xydata()[0]) == (40.0, 40.0) and start.get_zorder() > l1.get_zorder()
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert legend[:2] == ["branch 0", "branch 1"] and "stable" in legend and "unstable" in legend
    assert [t.get_text() for t in ax.texts] == ["BP"]


def test_measures_and_axis_labels():
    from rodopt.plot import figure_bifurcation
    rows = [_row(0, k, x, 2 * x, x0=0.5 + 0.1 * k, x1=1.5 + 0.3 * k, case="interval") for k, x in enumerate([1, 2, 3])]
    run = _run(rows)
    ax = figure_bifurcation(run).axes[0]                  # default: the L2 norm (AUTO's measure)
    assert ax.get_xlabel() == "α (model.params.alpha)" and ax.get_ylabel().startswith("‖u‖₂")
    np.testing.assert_allclose(_branch_lines(ax, 0)[0].get_ydata(), [0.2, 0.4, 0.6])
    ax = figure_bifurcation(run, "contact_length").axes[0]
    np.testing.assert_allclose(_branch_lines(ax, 0)[0].get_ydata(), [1.0, 1.2, 1.4])
    assert "contact length" in ax.get_ylabel()
    ax = figure_bifurcation(run, "max_u").axes[0]
    assert ax.get_ylabel() == "max |u|"
    np.testing.assert_allclose(_branch_lines(ax, 0)[0].get_ydata(), [2, 4, 6])
    # the simple model in T: F − T/2 by default, T read per point
    inT = _run([_row(0, k, T, T / 2 + 2.1 + 0.01 * k) for k, T in enumerate([3.0, 3.5, 4.0])], key="domain.T",
               model="simple")
    ax = figure_bifurcation(inT).axes[0]
    assert ax.get_xlabel() == "T, length in turns (domain.T)" and ax.get_ylabel().startswith("F − T/2")
    np.testing.assert_allclose(_branch_lines(ax, 0)[0].get_ydata(), [2.1, 2.11, 2.12])
    # a folder of an older rodopt has no u_l2: the default falls back to the energy, l2 is refused
    old = _run([{k: v for k, v in r.items() if k != "u_l2"} for r in rows])
    assert figure_bifurcation(old).axes[0].get_ylabel() == "energy F"
    with pytest.raises(ValueError, match="u_l2"):
        figure_bifurcation(old, "l2")


def test_plot_measure_option(tmp_path, capsys):
    """rodopt plot --measure on a continuation folder; on another folder a usage error (exit 2)."""
    from rodopt.cli import main
    cfg = tmp_path / "s.yaml"
    cfg.write_text("model: {name: simple}\ndomain: {T: 3}\nmesh: {per_turn: 20}\n")
    out = tmp_path / "c"
    assert main(["continue", str(cfg), "--param", "domain.ends", "--from", "2", "--to", "1.5", "--out", str(out)]) == 0
    assert main(["plot", str(out), "--measure", "x0"]) == 0 and (out / "bifurcation.png").is_file()
    assert main(["plot", str(out), "--measure", "nope"]) == 2
    assert "measure 'nope'" in capsys.readouterr().err
    assert main(["plot", str(tmp_path), "--measure", "l2"]) == 2
