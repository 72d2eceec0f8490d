"""Figures of a solution (the paper's Figure `fig:fg`, the contact force per atom, the rod in 3D)
and of a sweep folder (x0(T), the energy, the atom map).

Each figure is built by a ``figure_*`` function that returns a matplotlib
:class:`~matplotlib.figure.Figure` (Agg canvas, no pyplot state), and written as
PNG and PDF by the matching ``plot_*`` function.

The atoms of f are drawn per atom, coloured by the family of the structure theorem
they belong to (:func:`atom_families`): for a contact interval [x0, x1] with
L = x1 − x0, P = ⌈L⌉, p = L − (P − 1),

* X family, X_i = x0 + i, weights a_i = g1 (1 − i/P): decreasing from the left end;
* Y family, Y_i = x0 + p + i, weights b_i = g1 (i + 1)/P: increasing towards the right end;

(i = 0 … P − 1), P + 1 equal atoms at x0 + i when L is an integer, one atom for a
single contact point.  Summing the two families per turn would give equal bars
(a_i + b_i = g1 (1 + 1/P)) and hide that structure.
"""

from __future__ import annotations

import json
import math
import textwrap
from pathlib import Path

import numpy as np

from .analysis import Analysis
from .io import atomic_path, read_events, read_sweep_table
from .solution import Solution

__all__ = ["atom_families", "figure_fg", "figure_forces", "figure_3d", "figures_sweep",
           "plot_fg", "plot_forces", "plot_3d", "plot_all", "plot_sweep"]

#: Colour and legend text of each family of atoms.
FAMILY_STYLE = {
    "X": ("C0", "X family: x0 + i, a_i = g1(1 − i/P)"),
    "Y": ("C1", "Y family: x0 + p + i, b_i = g1(i + 1)/P"),
    "integer": ("C2", "integer L: x0 + i, P + 1 equal atoms"),
    "point": ("C4", "single contact point"),
    "other": ("0.5", "atoms (no prediction)"),
}
#: Colour of the support of g in the fg figure.
SHADE = "0.90"

SIMPLE_X0_LIMIT = math.log(2 + math.sqrt(3))                        # x0 as T → ∞ (u = 1 at the ends)
SIMPLE_F_LIMIT = 2 * math.sqrt(3) - math.log(2 + math.sqrt(3))      # F − T/2 as T → ∞


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------

def _figure(**kw):
    """A new Figure on an Agg canvas (no pyplot: nothing to close, safe in any thread)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(**kw)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, stem: Path) -> list[Path]:
    paths = []
    for ext in ("png", "pdf"):
        path = Path(stem).with_suffix(f".{ext}")
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=ext, dpi=150, bbox_inches="tight")
        paths.append(path)
    return paths


def _degenerate(an) -> tuple[bool, list[str]]:
    """(degenerate, reasons) of an analysis.

    ``an.diagnostics`` is either the ``{"diagnostics": {"degenerate": …, "reasons": […]}}``
    block of summary.json (or its inner dict), or an object with attributes
    ``degenerate`` and ``reasons``, or None.
    """
    d = getattr(an, "diagnostics", None)
    if d is None:
        return False, []
    if isinstance(d, dict):
        inner = d.get("diagnostics", d)
        if not isinstance(inner, dict):
            return False, []
        return bool(inner.get("degenerate", False)), [str(r) for r in (inner.get("reasons") or [])]
    return bool(getattr(d, "degenerate", False)), [str(r) for r in (getattr(d, "reasons", None) or [])]


def _status(an) -> list[str]:
    """What a figure of `an` must say: 'degenerate: <first reason>' and/or 'no contact'."""
    bad, reasons = _degenerate(an)
    out = [f"degenerate: {reasons[0]}" if reasons else "degenerate"] if bad else []
    if an.atoms.shape[0] == 0:
        out.append("no contact")
    return out


def _classify(x, x0, p, case, window: float = 1.0) -> np.ndarray:
    """Family of atoms at positions `x` for a contact starting at x0 with fraction p.

    Interval case: (x − x0) mod w nearest to 0 → 'X', nearest to p w → 'Y' (distances
    on the circle); 'point' and 'integer' as the case; 'other' without a usable case.
    """
    x = np.asarray(x, float).ravel()
    out = np.full(x.size, "other", dtype="<U7")
    if x.size == 0:
        return out
    if case in ("point", "integer"):
        out[:] = case
        return out
    if case != "interval" or x0 is None or p is None or not (np.isfinite(x0) and np.isfinite(p)):
        return out
    d = np.mod(x - x0, window) / window
    to_x = np.minimum(d, 1.0 - d)
    e = np.abs(d - p)
    to_y = np.minimum(e, 1.0 - e)
    out[:] = np.where(to_x <= to_y, "X", "Y")
    return out


def atom_families(an: Analysis) -> np.ndarray:
    """The family of each atom of ``an.atoms``: 'X', 'Y', 'integer' or 'point'.

    Classified by position against ``an.prediction`` (x0, p, case): an atom whose
    (x − x0) mod 1 is nearest to 0 is in the X family (X_i = x0 + i, weights decreasing
    from the left end), nearest to p in the Y family (Y_i = x0 + p + i, weights
    increasing towards the right end).  Both families span the whole contact interval,
    so the order of the atoms does not tell them apart.  With several pieces of the
    contact set each is classified against its own prediction.  Empty without atoms;
    'other' for atoms without a prediction.
    """
    pr = an.prediction
    if an.atoms.shape[0] == 0:
        return np.array([], dtype="<U7")
    pieces = getattr(an, "pieces", None) or []
    if len(pieces) > 1:
        out = np.full(an.atoms.shape[0], "other", dtype="<U7")
        for pc in pieces:
            sel = np.isin(an.atoms[:, 0], pc.atoms[:, 0])
            q = pc.prediction
            out[sel] = _classify(an.atoms[sel, 0], q.x0, q.p, q.case, q.window)
        return out
    if pr is None:
        return _classify(an.atoms[:, 0], None, None, None)
    return _classify(an.atoms[:, 0], pr.x0, pr.p, pr.case, pr.window)


def _draw_status(ax, an, fontsize: float = 11, width: int = 70) -> None:
    """Write 'degenerate: …' (red, at the top) and 'no contact' (centred) in `ax`, when so."""
    for text in _status(an):
        bad = text.startswith("degenerate")
        ax.text(0.5, 0.92 if bad else 0.5, textwrap.fill(text, width), transform=ax.transAxes, ha="center",
                va="top" if bad else "center", fontsize=fontsize, color="C3" if bad else "0.3", zorder=10,
                bbox={"boxstyle": "round", "fc": "white", "ec": "C3" if bad else "0.6", "alpha": 0.9})


def _draw_atoms(ax, an, stems: bool = False, theory: bool = True, lw: float = 2.5) -> list:
    """One stem (or bar-like line) per atom at its position, coloured by family.

    Returns the legend handles.  With `theory`, the predicted weights of the theorem
    are drawn as hollow black circles at the predicted positions.
    """
    from matplotlib.lines import Line2D
    if an.atoms.shape[0] == 0:
        return []
    fam = atom_families(an)
    x, w = an.atoms[:, 0], an.atoms[:, 1]
    handles = []
    for name, (colour, label) in FAMILY_STYLE.items():
        sel = fam == name
        if not sel.any():
            continue
        label = f"{label} ({int(sel.sum())})"
        ax.vlines(x[sel], 0, w[sel], color=colour, lw=1.2 if stems else lw)
        if stems:
            h, = ax.plot(x[sel], w[sel], "o", color=colour, ms=5, label=label)
        else:
            h = Line2D([], [], color=colour, lw=lw, label=label)
        handles.append(h)
    pr = an.prediction
    if theory and pr is not None and pr.atoms.size:
        h, = ax.plot(pr.atoms[:, 0], pr.atoms[:, 1], "o", mfc="none", mec="k", ms=5, mew=0.8,
                     label="theorem: predicted atoms", zorder=5)
        handles.append(h)
    ax.axhline(0, color="0.6", lw=0.6)
    return handles


def _title(sol, an) -> str:
    pr = an.prediction
    n = an.atoms.shape[0]
    head = f"T = {sol.T:g}"
    if pr is None:
        return f"{head}: no contact"
    if pr.case == "point":
        return f"{head}: one contact point at x0 = {an.x0:.4f}, force {an.force.sum():.4g}"
    where = f"contact [x0, x1] = [{an.x0:.4f}, {an.x1:.4f}]"
    if pr.case == "integer":
        return f"{head}: {where}, L integer, P = {pr.P}: {n} atoms, total {an.force.sum():.4g}"
    return f"{head}: {where}, P = {pr.P}, p = {pr.p:.4f}: {n} atoms, total {an.force.sum():.4g}"


# ---------------------------------------------------------------------------
# one solution
# ---------------------------------------------------------------------------

def figure_fg(sol: Solution, an: Analysis):
    """g on top, f as stems in the middle, u at the bottom (as Figure `fig:fg` of the paper)."""
    from matplotlib.patches import Patch
    fig = _figure(figsize=(9, 7.5), layout="constrained")
    ax_g, ax_f, ax_u = fig.subplots(3, 1, sharex=True)
    x = sol.x
    ax_g.stairs(an.g, x, color="k", lw=1.2, label="g(x) = f([x − 1, x])")
    pr = an.prediction
    if pr is not None and pr.case == "interval" and np.isfinite(pr.g1):
        for val, name in ((pr.g1, "g1"), (pr.g2, "g2")):
            ax_g.axhline(val, color="0.45", lw=0.7, ls=":")
            ax_g.annotate(f"{name} = {val:.4g}", (1.0, val), xycoords=("axes fraction", "data"),
                          xytext=(3, 0), textcoords="offset points", va="center", fontsize=7, color="0.3")
    ax_g.set_ylabel("g")
    hs = _draw_atoms(ax_f, an, stems=True, theory=False)
    ax_f.set_ylabel("f (atom weights)")
    ax_u.plot(x, sol.u, color="C2", lw=1.2)
    ax_u.axhline(0, color="0.7", lw=0.8)
    ax_u.set_ylabel("u")
    ax_u.set_xlabel("x (turns)")
    ax_u.set_xlim(0, sol.T)
    if np.isfinite(an.x0):
        for ax in (ax_g, ax_f, ax_u):
            ax.axvspan(an.x0, an.x1 + 1, color=SHADE, zorder=0, lw=0)
        hs.append(Patch(color=SHADE, label=f"support of g: [x0, x1 + 1] = [{an.x0:.3f}, {an.x1 + 1:.3f}]"))
    if not np.any(an.g):
        ax_g.set_ylim(-0.05, 1.05)
    if hs:
        fig.legend(handles=hs, fontsize=8, loc="outside lower center", ncol=2, frameon=False)
    _draw_status(ax_f, an)
    fig.suptitle(_title(sol, an), fontsize=10)
    return fig


def figure_forces(sol: Solution, an: Analysis):
    """The contact force per atom: one bar per atom at its position, coloured by family,
    with the theorem's predicted atoms as hollow circles."""
    fig = _figure(figsize=(8, 4.2), layout="constrained")
    ax = fig.subplots()
    hs = _draw_atoms(ax, an)
    if hs:
        fig.legend(handles=hs, fontsize=7, loc="outside lower center", ncol=2, frameon=False)
    ax.set_xlabel("contact position x (turns)")
    ax.set_ylabel("contact force (atom weight)")
    ax.set_xlim(0, sol.T)
    if an.atoms.shape[0]:
        ax.set_ylim(0, 1.12 * float(max(an.atoms[:, 1].max(),
                                        an.prediction.atoms[:, 1].max() if an.prediction is not None else 0)))
    else:
        ax.set_ylim(0, 1)
    _draw_status(ax, an)
    ax.set_title(_title(sol, an), fontsize=9)
    return fig


def figure_3d(sol: Solution, an: Analysis, radius: float | None = None, pitch: float = 0.3):
    """The paper's Figure `fig:typical`: the centre line on its cylinder, front and back, and the forces.

    The centre line is (r cos 2πx, r sin 2πx, r ζ(x)) with ζ = 2π ∫_0^x u (u = dζ/dψ,
    ψ = 2πx).  Problem (A) measures heights relative to a rod thickness scaled out of
    the model, so turns in contact have equal ζ; ``pitch · r · x`` (the thickness per
    turn, default 0.3 r) is added to make them visible.  Each atom of f at x_a is a
    contact between the points x_a and x_a + 1 (one turn apart, at the same angle):
    both are marked, in the colour of the atom's family, and joined.  Beside: the
    contact force per atom.
    """
    from matplotlib.lines import Line2D
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the 3d projection)
    r = float(radius if radius is not None else sol.config.get("model", {}).get("params", {}).get("r", 1.0))

    def height(x):
        return r * 2 * np.pi * np.interp(x, sol.x, sol.zeta) + pitch * r * x

    x = np.linspace(0, sol.T, max(400, int(60 * sol.T)))
    z = height(x)
    X, Y = r * np.cos(2 * np.pi * x), r * np.sin(2 * np.pi * x)
    fig = _figure(figsize=(13, 5.2))
    gs = fig.add_gridspec(1, 3, width_ratios=(1, 1, 1.25), wspace=0.05)
    th, zz = np.meshgrid(np.linspace(0, 2 * np.pi, 60), np.linspace(z.min(), z.max(), 2))
    fam = atom_families(an)
    for k, azim in enumerate((-60, 120)):
        ax = fig.add_subplot(gs[0, k], projection="3d")
        ax.plot_surface(0.98 * r * np.cos(th), 0.98 * r * np.sin(th), zz, color="0.8", alpha=0.25, linewidth=0)
        ax.plot(X, Y, z, color="0.25", lw=1.1)
        for name, (colour, _) in FAMILY_STYLE.items():
            sel = fam == name
            if not sel.any():
                continue
            xa = an.atoms[sel, 0]
            ca, sa = r * np.cos(2 * np.pi * xa), r * np.sin(2 * np.pi * xa)
            za, zb = height(xa), height(xa + 1)
            # the segments x_a → x_a + 1 as one line broken by NaNs
            nan = np.full(xa.size, np.nan)
            ax.plot(np.c_[ca, ca, nan].ravel(), np.c_[sa, sa, nan].ravel(), np.c_[za, zb, nan].ravel(),
                    color=colour, lw=1.5)
            ax.scatter(ca, sa, za, color=colour, s=16, marker="o", depthshade=False)
            ax.scatter(ca, sa, zb, color=colour, s=22, marker="^", depthshade=False)
        ax.view_init(elev=12, azim=azim)
        ax.set_title(("front" if k == 0 else "back") + f" (thickness {pitch:g} r per turn added)", fontsize=9)
        ax.set_box_aspect((1, 1, max(1.0, (z.max() - z.min()) / (2 * r))))
        ax.set_axis_off()
    ax = fig.add_subplot(gs[0, 2])
    hs = _draw_atoms(ax, an)
    ax.set_xlim(0, sol.T)
    ax.set_xlabel("contact position x_a (turns)")
    ax.set_ylabel("contact force (atom weight)")
    if an.atoms.shape[0]:
        ax.set_ylim(0, 1.12 * float(an.atoms[:, 1].max()))
        hs += [Line2D([], [], color="0.25", lw=1.1, label="centre line"),
               Line2D([], [], color="0.3", marker="o", ls="-", ms=5,
                      label="contact: x_a (●) and x_a + 1 (▲) joined, in the colour of its family"),
               ]
        ax.legend(handles=hs, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=1, frameon=False)
    else:
        ax.set_ylim(0, 1)
    _draw_status(ax, an, fontsize=9, width=45)
    ax.set_title(textwrap.fill(_title(sol, an), 60), fontsize=8)
    return fig


def plot_fg(sol: Solution, an: Analysis, stem: Path):
    """Write ``stem.png/pdf``: :func:`figure_fg`."""
    return _save(figure_fg(sol, an), stem)


def plot_forces(sol: Solution, an: Analysis, stem: Path):
    """Write ``stem.png/pdf``: :func:`figure_forces`, one bar per atom coloured by family."""
    return _save(figure_forces(sol, an), stem)


def plot_3d(sol: Solution, an: Analysis, stem: Path, radius: float | None = None, pitch: float = 0.3):
    """Write ``stem.png/pdf``: :func:`figure_3d` (the rod on its cylinder, front and back, and the forces)."""
    return _save(figure_3d(sol, an, radius=radius, pitch=pitch), stem)


def plot_all(sol: Solution, an: Analysis, out_dir, three_d: bool = False) -> list[Path]:
    """Write ``fg.png/pdf``, ``forces.png/pdf`` (and with `three_d` ``rod3d.png/pdf``) into `out_dir`."""
    out = Path(out_dir)
    paths = plot_fg(sol, an, out / "fg") + plot_forces(sol, an, out / "forces")
    return paths + (plot_3d(sol, an, out / "rod3d") if three_d else [])


# ---------------------------------------------------------------------------
# sweeps
# ---------------------------------------------------------------------------

def _label(params, per_turn) -> str:
    p = json.loads(params) if params not in (None, "", "{}") else {}
    return ", ".join([f"{k} = {v:g}" for k, v in sorted(p.items())] + [f"{per_turn} per turn"])


def _sweep_config(out: Path, rows: list[dict]) -> dict:
    """The resolved config stored in the first point of a sweep ({} without points)."""
    import xarray as xr
    if not rows:
        return {}
    with xr.open_dataset(out / "points" / f"{rows[0]['id']}.nc", engine="h5netcdf") as ds:
        return json.loads(ds.attrs.get("config", "{}"))


def _num(v) -> float:
    return float(v) if v is not None else np.nan


#: Event labels closer than this fraction of the axis width to the previous one are merged into it.
EVENT_LABEL_GAP = 0.02


def _draw_events(ax, events: list[dict], colours: dict, label_text: bool = True) -> None:
    """A vertical dotted line at each event's T (gid 'event'), labelled by its name on a top axis.

    Call it after the data are drawn: events closer than :data:`EVENT_LABEL_GAP` of the
    final x range share one label ("P 6 → 7 / P 5 → 7").
    """
    for e in events:
        colour = colours.get((e.get("params"), e.get("per_turn")), "0.35")
        ax.axvline(e["T"], color=colour, ls=":", lw=1.0, gid="event", zorder=1)
    if not (label_text and events):
        return
    lo, hi = ax.get_xlim()
    ticks, names, last = [], [], -math.inf
    for e in sorted(events, key=lambda e: e["T"]):
        at = (e["T"] - lo) / (hi - lo) if hi > lo else 0.5
        if at - last >= EVENT_LABEL_GAP:
            ticks.append(e["T"])
            names.append(e["event"])
            last = at
        elif e["event"] not in names[-1].split(" / "):
            names[-1] += f" / {e['event']}"          # too close to label apart: one label for both
    top = ax.secondary_xaxis("top")
    top.set_xticks(ticks, names, rotation=90, fontsize=6, color="0.25")
    top.tick_params(length=3, pad=1, color="0.5")


def figures_sweep(out_dir) -> dict:
    """The figures of a sweep folder, by file stem: ``x0T``, ``FvsT``, ``atom_map``.

    One curve per chain (params, per_turn).  The events of ``events.json`` are dotted
    vertical lines labelled by their name.  ``FvsT`` is F − T/2 for the simple model
    (whose energy grows like T/2), with a second panel zooming onto
    F − T/2 − (2√3 − ln(2+√3)) over the later half of T, where its oscillation of
    period ≈ 1 in T shows; for other models it is F(T).  The atom map puts every atom
    at (T, position), area ∝ weight, coloured by family.
    """
    import xarray as xr
    from matplotlib.lines import Line2D
    out = Path(out_dir)
    rows = [r for r in read_sweep_table(out) if r["success"]]
    events = read_events(out)
    chains: dict = {}
    for r in sorted(rows, key=lambda r: r["T"]):
        chains.setdefault((r["params"], r["per_turn"]), []).append(r)
    colours = {key: f"C{k % 10}" for k, key in enumerate(chains)}
    # event lines in the colour of their chain when there are several, else grey
    ev_colours = colours if len(chains) > 1 else {}
    cfg = _sweep_config(out, rows)
    dom = cfg.get("domain", {})
    simple = cfg.get("model", {}).get("name") == "simple"
    unit_ends = dom.get("u_left", 1.0) == 1.0 and dom.get("u_right", 1.0) == 1.0
    ev_note = f"dotted: {len(events)} event(s) of events.json" if events else "no events located"
    figs = {}

    # x0(T)
    fig = _figure(figsize=(7, 4))
    ax = fig.subplots()
    for key, rs in chains.items():
        ax.plot([r["T"] for r in rs], [_num(r["x0"]) for r in rs], ".-", color=colours[key], label=_label(*key))
    if simple and unit_ends:
        ax.axhline(SIMPLE_X0_LIMIT, color="0.5", ls="--", lw=0.8, label=f"ln(2+√3) = {SIMPLE_X0_LIMIT:.4f}")
    _draw_events(ax, events, ev_colours)
    ax.set_xlabel("T"), ax.set_ylabel("x0 (first contact)")
    ax.set_title(f"start of the contact set; {ev_note}", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    figs["x0T"] = fig

    # energy
    if simple:
        fig = _figure(figsize=(7, 6.5))
        ax, zoom = fig.subplots(2, 1)
        for key, rs in chains.items():
            T = np.array([r["T"] for r in rs])
            F = np.array([_num(r["energy"]) for r in rs]) - T / 2
            ax.plot(T, F, ".-", color=colours[key], label=_label(*key))
            ref = SIMPLE_F_LIMIT if unit_ends else float(np.nanmedian(F[T >= np.median(T)])) if T.size else 0.0
            late = T >= (T.min() + T.max()) / 2 if T.size > 3 else np.ones(T.size, bool)
            zoom.plot(T[late], F[late] - ref, ".-", color=colours[key], label=_label(*key))
        if unit_ends:
            ax.axhline(SIMPLE_F_LIMIT, color="0.5", ls="--", lw=0.8, label=f"2√3 − ln(2+√3) = {SIMPLE_F_LIMIT:.6f}")
            zoom.axhline(0, color="0.5", ls="--", lw=0.8)
            zoom.set_ylabel("F − T/2 − (2√3 − ln(2+√3))")
            zoom.set_title("zoom on the later T: the oscillation of period ≈ 1 in T (P changes at the events)",
                           fontsize=9)
        else:
            zoom.set_ylabel("F − T/2 − median (late T)")
            zoom.set_title("zoom on the later T", fontsize=9)
        zoom.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
        ax.set_ylabel("F − T/2")
        ax.set_title(f"energy minus T/2 (the coil's energy per turn is 1/2); {ev_note}", fontsize=9)
        lo_T, hi_T = zoom.get_xlim()
        _draw_events(ax, events, ev_colours)
        _draw_events(zoom, [e for e in events if lo_T <= e["T"] <= hi_T], ev_colours, label_text=False)
        zoom.set_xlim(lo_T, hi_T)
        ax.legend(fontsize=7, loc="lower right")
        zoom.set_xlabel("T")
        fig.subplots_adjust(hspace=0.35)
    else:
        fig = _figure(figsize=(7, 4))
        ax = fig.subplots()
        for key, rs in chains.items():
            ax.plot([r["T"] for r in rs], [_num(r["energy"]) for r in rs], ".-", color=colours[key],
                    label=_label(*key))
        _draw_events(ax, events, ev_colours)
        ax.set_xlabel("T"), ax.set_ylabel("F (energy)")
        ax.set_title(f"energy of the computed minimizers; {ev_note}", fontsize=9)
        ax.legend(fontsize=7)
    figs["FvsT"] = fig

    # atom map
    fig = _figure(figsize=(7, 5))
    ax = fig.subplots()
    atoms = []
    for r in rows:
        with xr.open_dataset(out / "points" / f"{r['id']}.nc", engine="h5netcdf") as ds:
            if "atom_position" in ds:
                z, w = ds["atom_position"].values, ds["atom_weight"].values
                atoms.append((r["T"], z, w, _classify(z, r["x0"], r["p"], r["case"])))
    used = set()
    if any(w.size for _, _, w, _ in atoms):
        # one weight scale for the whole map; markers no wider than the spacing in T
        wmax = max(float(w.max()) for _, _, w, _ in atoms if w.size)
        smax = float(np.clip((400 / len({T for T, _, _, _ in atoms})) ** 2, 1, 40))
        for T, z, w, fam in atoms:
            for name, (colour, _) in FAMILY_STYLE.items():
                sel = fam == name
                if sel.any():
                    used.add(name)
                    ax.scatter(np.full(sel.sum(), T), z[sel], s=smax * w[sel] / wmax, color=colour, linewidths=0)
    else:
        ax.text(0.5, 0.5, "no contact at any T", transform=ax.transAxes, ha="center", va="center",
                fontsize=11, color="0.3")
    _draw_events(ax, events, ev_colours)
    ax.set_xlabel("T"), ax.set_ylabel("atom position x")
    ax.set_title(f"atoms of f (area ∝ weight); {ev_note}", fontsize=9)
    hs = [Line2D([], [], ls="", marker="o", color=FAMILY_STYLE[n][0], label=FAMILY_STYLE[n][1])
          for n in FAMILY_STYLE if n in used]
    if hs:
        ax.legend(handles=hs, fontsize=7, loc="upper left")
    figs["atom_map"] = fig
    return figs


def plot_sweep(out_dir) -> list[Path]:
    """Figures of a sweep folder: ``x0T`` (fig:x0t), ``FvsT`` (fig:FvsT), ``atom_map`` (PNG and PDF).

    See :func:`figures_sweep`.
    """
    out = Path(out_dir)
    paths = []
    for name, fig in figures_sweep(out).items():
        paths += _save(fig, out / name)
    return paths
