"""Figures of a continuation: the bifurcation diagram (:func:`figure_bifurcation`), the curve of a
two-parameter continuation with its regions named (:func:`figure_curve`) and the phase diagram
(:func:`figure_phase`).  Every name here is also :mod:`rodopt.plot`'s.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .canvas import new_figure as _figure, number as _num, save_figure as _save

__all__ = ["figure_bifurcation", "plot_bifurcation", "BIFURCATION_MEASURES", "key_label", "default_measure",
           "figure_curve", "plot_curve", "figure_phase"]


# ---------------------------------------------------------------------------
# continuation: the bifurcation diagram
# ---------------------------------------------------------------------------

#: The measures of a point :func:`figure_bifurcation` can draw: name → axis label.  ``max_u`` is
#: ``u_max_abs`` and ``l2`` is ``u_l2`` of branches.csv under a short name (both names accepted).
BIFURCATION_MEASURES = {
    "energy": "energy F",
    "max_u": "max |u|",
    "l2": "‖u‖₂ = (∫ u² dx)^½",
    "x0": "x0, start of the contact (turns)",
    "contact_length": "contact length x1 − x0 (turns; 0 without contact)",
    "energy_minus_T/2": "F − T/2 (energy less the coil's T/2)",
    "u_max_abs": "max |u|",
    "u_mid": "u at mid-domain, u(T/2)",
    "contact_mass": "contact mass (sum of the window multipliers)",
}

#: The column of branches.csv each measure reads (the others are computed from the row).
_MEASURE_COLUMN = {"max_u": "u_max_abs", "l2": "u_l2", "energy": "energy", "x0": "x0", "u_max_abs": "u_max_abs",
                   "u_mid": "u_mid", "contact_mass": "contact_mass"}

#: AUTO's labels of special points, and their marker.
SPECIAL_LABELS = {"fold": ("LP", "s"), "bifurcation": ("BP", "o"), "event": ("EV", "^")}

#: Past this many contact events, events are marked but not labelled (a walk across the nodes
#: makes one per node).
MAX_EVENT_LABELS = 12

#: Each branch's marker (every few points) and dash pattern of its unstable runs, so that branches
#: that lie on one another (a branch switched onto at a face bifurcation follows its parent for a
#: while) stay apart: a later branch is drawn thinner, on top, with its own marker.
BRANCH_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*", "<", ">")
BRANCH_DASHES = ((5, 2), (2, 1.5), (6, 2, 1, 2), (1, 1), (8, 2), (3, 1, 1, 1))

#: Greek names of parameters, for the axis labels.
_GREEK = {"alpha": "α", "beta": "β", "gamma": "γ", "delta": "δ", "eps": "ε", "epsilon": "ε", "kappa": "κ",
          "lam": "λ", "lambda": "λ", "mu": "μ", "nu": "ν", "sigma": "σ", "tau": "τ", "omega": "ω"}

#: Meanings of the keys a continuation runs in.
_KEY_MEANING = {"domain.T": "T, length in turns", "domain.ends": "end values u(0) = u(T)",
                "domain.u_left": "left end value u(0)", "domain.u_right": "right end value u(T)",
                "constraint.length": "rod length L", "constraint.shortening": "shortening"}


def key_label(key: str) -> str:
    """An axis label saying what a configuration key means, the key in parentheses:
    ``'α (model.params.alpha)'``, ``'T, length in turns (domain.T)'``; a key without a known
    meaning as it is."""
    key = str(key)
    if key in _KEY_MEANING:
        return f"{_KEY_MEANING[key]} ({key})"
    if key.startswith("model.params."):
        name = key.rsplit(".", 1)[1]
        return f"{_GREEK.get(name, name)} ({key})"
    return key


def default_measure(key: str, model: str | None, rows: list[dict] | None = None) -> str:
    """The measure :func:`figure_bifurcation` draws by default: F − T/2 for the simple model in T
    (whose energy grows like T/2, all branches on one line otherwise), else the L2 norm of u (as
    AUTO does) when the rows have it, else the energy (a folder written before the ``u_l2`` column)."""
    if key == "domain.T" and model == "simple":
        return "energy_minus_T/2"
    if rows is None or all(r.get("u_l2") is not None for r in rows):
        return "l2"
    return "energy"


def _measure_values(rows: list[dict], measure: str, key: str, T: float | None) -> np.ndarray:
    """The y values of `measure` for `rows` (NaN where a row lacks it)."""
    if measure == "contact_length":
        return np.array([(_num(r.get("x1")) - _num(r.get("x0"))) if r.get("x0") is not None else 0.0
                         for r in rows])
    if measure == "energy_minus_T/2":
        Ts = [_num(r["param"]) if key == "domain.T" else (T if T is not None else np.nan) for r in rows]
        return np.array([_num(r["energy"]) - t / 2 for r, t in zip(rows, Ts)])
    col = _MEASURE_COLUMN[measure]
    return np.array([_num(r.get(col)) for r in rows])


def _rows_of_result(res) -> list[dict]:
    """branches.csv's columns that the diagram reads, from a ContinuationResult (no contact analysis)."""
    table = res.table()
    pts = [p for b in res.branches for p in b.points]
    mid = 0.5 * res.mesh.T
    rows = [{k: v[i] for k, v in table.items()} for i in range(len(pts))]
    for r, p in zip(rows, pts):
        r["u_mid"] = float(np.interp(mid, res.mesh.x, p.u))
    return rows


def _bifurcation_data(source):
    """(rows, special points, parameter key, model name, T) of a continuation folder, a ContinuationRun
    or a ContinuationResult."""
    from .io import read_branches, read_continuation, read_special_points
    if isinstance(source, (str, Path)):
        rows, sps = read_branches(source), read_special_points(source)
        try:
            rec = read_continuation(source)
        except ValueError:
            rec = {}
        cfg = rec.get("config") or {}
        return (rows, sps, rec.get("key") or "parameter", (cfg.get("model") or {}).get("name"),
                (cfg.get("domain") or {}).get("T"))
    if hasattr(source, "rows") and hasattr(source, "special_points"):          # rodopt.api.ContinuationRun
        cfg = (getattr(source, "record", None) or {}).get("config") or {}
        return (list(source.rows), list(source.special_points), source.key, (cfg.get("model") or {}).get("name"),
                (cfg.get("domain") or {}).get("T"))
    if hasattr(source, "branches") and hasattr(source, "table"):               # ContinuationResult
        return _rows_of_result(source), [s.to_dict() for s in source.special_points], "λ", None, source.mesh.T
    raise TypeError(f"figure_bifurcation: expected a continuation folder, a ContinuationRun or a "
                    f"ContinuationResult, got {type(source).__name__}")


def figure_bifurcation(source, measure: str | None = None, ax=None):
    """The bifurcation diagram of a continuation in the AUTO convention.

    The parameter on x (labelled by its meaning, the key in parentheses: ``'α
    (model.params.alpha)'``) and a measure of the solution on y; one colour per branch, stable
    points joined by solid lines and unstable ones by dashed lines (a run of points of one
    stability is drawn through the first point of the next run, so the curve has no gap).
    Branches that lie on one another stay apart: each has its own marker every few points
    (:data:`BRANCH_MARKERS`), its own dash pattern, and a later branch is drawn thinner on top;
    a switched branch's first point (where it leaves its parent) is marked.  Special points are
    marked and labelled ``LP`` (fold, limit point), ``BP`` (bifurcation point) and ``EV``
    (contact event; past :data:`MAX_EVENT_LABELS` events they are only marked).  Each half of a
    branch is drawn outwards from its start (the point with s = 0).  Lines carry the gid
    ``'branch <id> stable'`` or ``'branch <id> unstable'``, special-point markers and labels the
    gid ``'special'``.

    Parameters
    ----------
    source : path, ContinuationRun or ContinuationResult
        A folder written by ``rodopt continue`` (``branches.csv``, ``special_points.json``),
        the return value of :func:`rodopt.api.continue_branch`, or of
        :func:`rodopt.continuation.follow_branch`.
    measure : str, optional
        The y axis, one of :data:`BIFURCATION_MEASURES`: ``'energy'``, ``'max_u'`` (max ``|u|``),
        ``'l2'`` (the L2 norm of u), ``'x0'`` (the start of the contact), ``'contact_length'``
        (x1 − x0), ``'energy_minus_T/2'``, ``'u_mid'`` (u at x = T/2), ``'contact_mass'``.
        Default: :func:`default_measure` (F − T/2 for the simple model in T, else the L2 norm).
    ax : matplotlib Axes, optional
        Draw into it (e.g. a pyplot subplot); default a new Figure on an Agg canvas.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.lines import Line2D
    rows, sps, key, model, T = _bifurcation_data(source)
    if measure is None:
        measure = default_measure(key, model, rows)
    if measure not in BIFURCATION_MEASURES:
        raise ValueError(f"figure_bifurcation: measure {measure!r}; valid: {', '.join(BIFURCATION_MEASURES)}")
    col = _MEASURE_COLUMN.get(measure)
    if col == "u_l2" and rows and all(r.get(col) is None for r in rows):
        raise ValueError(f"figure_bifurcation: measure {measure!r} needs the column {col!r}, which this "
                         f"continuation's branches.csv does not have (written by an older rodopt); choose another "
                         f"measure")
    if ax is None:
        fig = _figure(figsize=(7.5, 4.8))
        ax = fig.subplots()
    fig = ax.figure
    branches: dict = {}
    for r in rows:
        branches.setdefault(int(r["branch"]), []).append(r)
    ys = {}
    for bid, rs in sorted(branches.items()):
        rs.sort(key=lambda r: int(r["point"]))
        ys[bid] = _measure_values(rs, measure, key, T)
    by_point = {}
    for bid, rs in branches.items():
        for r, y in zip(rs, ys[bid]):
            by_point[(bid, int(r["point"]))] = (r, y)
    order = sorted(branches)
    if ys and all(np.all(np.isnan(y)) for y in ys.values()):
        ax.text(0.5, 0.5, f"{measure}: undefined at every point (no contact)" if measure == "x0" else
                f"{measure}: no values", transform=ax.transAxes, ha="center", va="center", color="0.3", gid="status")
    for rank, bid in enumerate(order):
        rs = branches[bid]
        colour = f"C{bid % 10}"
        marker = BRANCH_MARKERS[bid % len(BRANCH_MARKERS)]
        dashes = BRANCH_DASHES[bid % len(BRANCH_DASHES)]
        lw = max(0.8, 2.2 - 0.35 * rank)
        every = max(1, len(rs) // 12)
        # each half drawn outwards from the branch's start (s = 0): the halves ±u of a pitchfork
        # then coincide dash for dash instead of filling each other's gaps
        k0 = int(np.argmin([abs(_num(r["s"])) if r.get("s") is not None else math.inf for r in rs]))
        allx = np.array([_num(r["param"]) for r in rs])
        for sel in (np.arange(k0, -1, -1), np.arange(k0, len(rs))):
            if sel.size < 2:
                continue
            x, y = allx[sel], ys[bid][sel]
            stable = np.array([bool(rs[i]["stable"]) for i in sel])
            cuts = np.flatnonzero(np.diff(stable.astype(int))) + 1
            for i, j in zip(np.concatenate([[0], cuts]), np.concatenate([cuts, [len(sel)]])):
                idx = np.arange(i, min(j + 1, len(sel)))      # through the next run's first point
                st = bool(stable[i])
                ln, = ax.plot(x[idx], y[idx], ls="-" if st else "--", color=colour, lw=lw if st else 0.8 * lw,
                              marker=marker, ms=3.5, markevery=every, mfc="white", mec=colour, zorder=2 + rank,
                              gid=f"branch {bid} {'stable' if st else 'unstable'}")
                if not st:
                    ln.set_dashes(dashes)
                    ln.set_linestyle("--")        # the style the gid promises (the dash pattern is its own)
        if rank and rs:
            ax.plot([allx[k0]], [ys[bid][k0]], ls="", marker=marker, ms=5, mfc=colour, mec="k", zorder=7 + len(order),
                    gid=f"branch {bid} start")
    n_events = sum(s["type"] == "event" for s in sps)
    for s in sps:
        got = by_point.get((int(s["branch"]), int(s["point"]))) if s.get("point") is not None else None
        if got is None:
            continue
        text, marker = SPECIAL_LABELS.get(s["type"], ("?", "x"))
        px, py = _num(s["param"]), float(got[1])
        ax.plot([px], [py], ls="", marker=marker, ms=6, mfc="white", mec="k", mew=1.0, zorder=5 + len(order),
                gid="special")
        if s["type"] != "event" or n_events <= MAX_EVENT_LABELS:
            ax.annotate(text, (px, py), xytext=(4, 5), textcoords="offset points", fontsize=8, zorder=6 + len(order),
                        gid="special")
    counts = ", ".join(f"{sum(s['type'] == t for s in sps)} {lab}" for t, (lab, _) in SPECIAL_LABELS.items()
                       if any(s["type"] == t for s in sps))
    ax.set_xlabel(key_label(key))
    ax.set_ylabel(BIFURCATION_MEASURES[measure])
    ax.set_title(f"{len(branches)} branch{'es' if len(branches) != 1 else ''}"
                 + (f"; {counts}" if counts else "; no special points") + "; solid stable, dashed unstable",
                 fontsize=9)
    handles = [Line2D([], [], color=f"C{bid % 10}", lw=2.0, marker=BRANCH_MARKERS[bid % len(BRANCH_MARKERS)],
                      mfc="white", label=f"branch {bid}") for bid in order]
    if len(order) > 1:
        handles.append(Line2D([], [], ls="", marker="o", ms=7, mfc="0.5", mec="k",
                              label="filled: a switched branch's first point"))
    handles += [Line2D([], [], color="0.3", ls="-", label="stable"), Line2D([], [], color="0.3", ls="--",
                                                                              label="unstable")]
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    return fig


def plot_bifurcation(out_dir, measure: str | None = None) -> list[Path]:
    """Write ``bifurcation.png/pdf`` into a continuation folder: :func:`figure_bifurcation` (`measure`
    default: :func:`default_measure`)."""
    out = Path(out_dir)
    return _save(figure_bifurcation(out, measure), out / "bifurcation")


# ---------------------------------------------------------------------------
# two-parameter continuation: the curve and the phase diagram
# ---------------------------------------------------------------------------

#: The error band of :func:`figure_curve` is drawn when the largest stated error exceeds this
#: fraction of the curve's extent in KEY (below it the band is thinner than the line).
ERROR_BAND_VISIBLE = 1e-3


def _as_curve(source):
    """An EventCurve from a curve folder (or its curve.csv), a TraceRun or an EventCurve."""
    from .io import read_curve
    from .twoparam import EventCurve
    if isinstance(source, EventCurve):
        return source
    if isinstance(source, (str, Path)):
        return read_curve(source)
    if isinstance(getattr(source, "curve", None), EventCurve):                 # rodopt.api.TraceRun
        return source.curve
    raise TypeError(f"expected a curve folder, a TraceRun or an EventCurve, got {type(source).__name__}")


def _curve_sides(source) -> dict | None:
    """The ``sides`` block of a curve's record (the contact structure on each side), or None."""
    rec = getattr(source, "record", None)
    if rec is None and isinstance(source, (str, Path)):
        from .io import read_curve_record
        try:
            rec = read_curve_record(source)
        except ValueError:
            return None
    return ((rec or {}).get("summary") or {}).get("sides")


#: Colour of the region of the (KEY2, KEY) plane with contact, and of the one without.
REGION_COLOURS = {"contact": "C1", "no contact": "C0"}


def figure_curve(source, ax=None):
    """The curve of a two-parameter continuation: KEY2 on x, KEY on y, its two sides named.

    The points joined in arclength order (gid ``'curve'``), the point located first marked
    (gid ``'start'``), and the stated error as a band ``lam ± error`` (gid ``'error band'``) when
    it is visible: larger than :data:`ERROR_BAND_VISIBLE` of the curve's extent in KEY.  The
    stated error is that of the event's location in the discrete problem (the mesh's), not a
    distance to the continuum's curve: the title says so.  When the record has the contact
    structure on each side (``summary.sides`` of curve.json: ``rodopt continue --event`` solves
    once past the curve), each side is shaded and named (text gid ``'region'``: ``'no contact'``,
    ``'contact, P = 2'``, ...).  The axes are labelled by meaning, the key in parentheses.

    Parameters
    ----------
    source : path, TraceRun or EventCurve
        A folder written by ``rodopt continue --event`` (``curve.csv``, ``curve.json``), the
        return value of :func:`rodopt.api.trace_event`, or of
        :func:`rodopt.twoparam.trace_special_point` (no sides: the regions are not named).
    ax : matplotlib Axes, optional
        Draw into it; default a new Figure on an Agg canvas.

    Returns
    -------
    matplotlib.figure.Figure
    """
    c = _as_curve(source)
    sides = _curve_sides(source)
    if ax is None:
        fig = _figure(figsize=(6.5, 4.5))
        ax = fig.subplots()
    fig = ax.figure
    err = np.nan_to_num(np.asarray(c.error, float))
    extent = float(np.ptp(c.lam)) if len(c) > 1 else max(1.0, abs(float(c.lam[0])) if len(c) else 1.0)
    if len(c) and err.max(initial=0.0) > ERROR_BAND_VISIBLE * max(extent, 1e-300):
        ax.fill_between(c.mu, c.lam - err, c.lam + err, color="C0", alpha=0.25, lw=0, gid="error band",
                        label="stated error (of the discrete location)")
    ax.plot(c.mu, c.lam, "-", color="k", lw=1.6, marker="o" if len(c) <= 40 else None, ms=3, gid="curve",
            label=f"{c.kind} curve")
    if len(c):
        ax.plot([c.mu[c.start]], [c.lam[c.start]], ls="", marker="s", ms=6, mfc="white", mec="k", zorder=5,
                gid="start", label="located first")
    if len(c) and sides:
        pad = 0.4 * max(extent, 1e-3 * max(1.0, abs(float(np.mean(c.lam)))))
        lo, hi = float(c.lam.min()) - pad, float(c.lam.max()) + pad
        ax.set_ylim(lo, hi)
        order = np.argsort(c.mu)
        lam_c = float(np.interp(sides["key2"], c.mu[order], c.lam[order]))
        start_above = sides["start"]["key"] > lam_c
        above, below = (sides["start"], sides["past"]) if start_above else (sides["past"], sides["start"])
        mid = 0.5 * (float(c.mu.min()) + float(c.mu.max()))
        for side, y_edge, y_text in ((above, hi, 0.5 * (float(c.lam.max()) + hi)),
                                     (below, lo, 0.5 * (float(c.lam.min()) + lo))):
            colour = REGION_COLOURS["no contact" if side["case"] == "none" else "contact"]
            ax.fill_between(c.mu[order], c.lam[order], y_edge, color=colour, alpha=0.12, lw=0, gid="region fill")
            ax.text(mid, y_text, side["name"], ha="center", va="center", fontsize=10, color=colour, gid="region",
                    bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": colour, "alpha": 0.85})
    ax.set_xlabel(key_label(c.key2))
    ax.set_ylabel(key_label(c.key))
    ends = " / ".join(e for e in c.ends if e)
    ax.set_title(f"{c.kind} ({c.method}): {len(c)} points\ndiscrete location error ≤ {err.max(initial=0.0):.0e} "
                 f"(of the mesh problem's event, not of the continuum)" + (f"\nends: {ends}" if ends else ""),
                 fontsize=8)
    ax.legend(fontsize=7, loc="best")
    return fig


def plot_curve(out_dir) -> list[Path]:
    """Write ``curve.png/pdf`` into a curve folder: :func:`figure_curve`."""
    out = Path(out_dir)
    return _save(figure_curve(out), out / "curve")


def _problem_at2_of(source):
    """problem_at2 of a TraceRun or of a curve folder's recorded configuration, else None."""
    if getattr(source, "problem_at2", None) is not None:
        return source.problem_at2
    if isinstance(source, (str, Path)):
        from .build import continuation_family2
        from .config import Config
        from .io import read_curve_record
        rec = read_curve_record(source)
        return continuation_family2(Config.from_dict(rec["config"]), rec["key"], rec["key2"])
    return None


def figure_phase(source, problem_at2=None, *, lam_range=None, mu_range=None, n_lam: int = 13, n_mu: int = 9,
                 ax=None, **kw):
    """A phase diagram of the (KEY2, KEY) plane labelled by contact structure, with the curves over it.

    Parameters
    ----------
    source : PhaseDiagram, or a sequence of curve folders, TraceRuns or EventCurves
        A diagram (:func:`rodopt.twoparam.phase_diagram`) is drawn as it is.  From curves the
        diagram is computed first on an `n_lam` × `n_mu` grid of `lam_range` × `mu_range`
        (default: the curves' extent, widened by a fifth), with `problem_at2` (default: that of
        the first TraceRun, or the one built from the first curve folder's configuration by
        :func:`rodopt.build.continuation_family2`); `kw` goes to ``phase_diagram``.
    ax : matplotlib Axes, optional
        Draw into it; default a new Figure on an Agg canvas.

    The grid's cells are coloured by label (``'none'``, ``'point'``, ``'interval P=k'``,
    ``'pieces (k)'``, ``'failed'``), each region labelled with its name at its central cell (text
    gid ``'region'``), the curves drawn over it (gid ``'curve'``).

    Returns
    -------
    matplotlib.figure.Figure
        With the diagram as ``fig.phase_diagram``.
    """
    from .twoparam import PhaseDiagram, phase_diagram, plot_phase_diagram
    if isinstance(source, PhaseDiagram):
        diagram = source
    else:
        items = list(source)
        if not items:
            raise ValueError("figure_phase: no curves")
        curves = [_as_curve(s) for s in items]
        if problem_at2 is None:
            problem_at2 = next((p for p in map(_problem_at2_of, items) if p is not None), None)
        if problem_at2 is None:
            raise ValueError("figure_phase: give problem_at2 (the curves carry no configuration)")
        diagram = phase_diagram(curves, problem_at2, lam_range, mu_range, n_lam=n_lam, n_mu=n_mu,
                                key=curves[0].key, key2=curves[0].key2, **kw)
    if ax is None:
        fig = _figure(figsize=(6.5, 4.8))
        ax = fig.subplots()
    fig = ax.figure
    before = len(ax.lines)
    plot_phase_diagram(diagram, ax=ax)
    for line in ax.lines[before:]:
        line.set_gid("curve")
    mm, ll = np.meshgrid(diagram.mu, diagram.lam)
    for lab in diagram.regions:
        mask = diagram.labels == lab
        cm, cl = mm[mask].mean(), ll[mask].mean()
        i = int(np.argmin(np.where(mask, (mm - cm) ** 2 / max(np.ptp(diagram.mu), 1e-300) ** 2
                                   + (ll - cl) ** 2 / max(np.ptp(diagram.lam), 1e-300) ** 2, np.inf)))
        ax.text(mm.flat[i], ll.flat[i], lab, ha="center", va="center", fontsize=8, gid="region",
                bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none", "alpha": 0.7})
    ax.set_xlabel(key_label(diagram.key2))
    ax.set_ylabel(key_label(diagram.key))
    ax.set_title(f"contact structure on a {diagram.lam.size} × {diagram.mu.size} grid ({diagram.solves} solves)",
                 fontsize=9)
    fig.phase_diagram = diagram
    return fig
