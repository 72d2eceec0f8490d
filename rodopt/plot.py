"""Figures of a solution (the paper's Figure `fig:fg`, the contact force per atom, the rod in 3D),
of a sweep folder (x0(T), the energy, the atom map) and of a continuation (the bifurcation diagram).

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

A thick rod (``constraint.thickness``, an analysis with ``an.thickness``) has no thin
atoms: its figures draw the pair forces of :mod:`rodopt.thickness` instead, each a
force between the points x and y of the rod, and the 3D figure draws the rod as a tube
of its real diameter d r (:func:`tube_surface`).
"""

from __future__ import annotations

import json
import math
import textwrap
from pathlib import Path

import numpy as np

from .analysis import Analysis
from .canvas import new_figure as _figure, number as _num, save_figure as _save
from .io import read_events, read_sweep_table
from .solution import Solution
from .thickness import pair_load, zeta_at
# the continuation figures live in plot_continuation; their names are rodopt.plot's too
from .plot_continuation import (BIFURCATION_MEASURES, BRANCH_DASHES, BRANCH_MARKERS, ERROR_BAND_VISIBLE,  # noqa: F401
                                MAX_EVENT_LABELS, REGION_COLOURS, SPECIAL_LABELS, default_measure, figure_bifurcation,
                                figure_curve, figure_phase, key_label, plot_bifurcation, plot_curve)

__all__ = ["atom_families", "figure_fg", "figure_forces", "figure_3d", "figures_sweep", "tube_surface",
           "plot_fg", "plot_forces", "plot_3d", "plot_all", "plot_sweep", "figure_bifurcation", "plot_bifurcation",
           "BIFURCATION_MEASURES", "key_label", "default_measure", "figure_curve", "plot_curve", "figure_phase"]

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
    """g on top, f as stems in the middle, u at the bottom (as Figure `fig:fg` of the paper).

    For a thick rod: the load of the pair rows (:func:`rodopt.thickness.pair_load`), the
    pair-force atoms (weight against x) and u.
    """
    if _thick(an) is not None:
        return _figure_fg_thick(sol, an)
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
    with the theorem's predicted atoms as hollow circles.

    For a thick rod: one bar per pair-force atom at its x (its weight), the pair rows
    it groups as grey stems.
    """
    if _thick(an) is not None:
        return _figure_forces_thick(sol, an)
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

    For a thick rod the rod is drawn at its real thickness, a tube of diameter d r
    around the centre line (:func:`tube_surface`), with nothing added to the height
    (`pitch` is not used), and each pair-force atom as a segment from X(x) to X(y),
    its line of action, with a width that grows with its weight.  Beside: the weight
    per atom.
    """
    if _thick(an) is not None:
        return _figure_3d_thick(sol, an, radius)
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
    _degenerate_banner(fig, an)
    return fig


def _degenerate_banner(fig, an) -> None:
    """Over a 3D view of a degenerate solution, in red: it is degenerate, why, and that the picture
    is not a rod resting on its cylinder (an escape draws as a near-vertical line)."""
    bad, reasons = _degenerate(an)
    if bad:
        fig.suptitle(textwrap.fill("DEGENERATE SOLUTION: " + (reasons[0] if reasons else "see the diagnostics")
                                   + " — this view is not a rod configuration", 120),
                     color="C3", fontsize=10, y=1.02)
        fig.texts[-1].set_gid("degenerate")


# ---------------------------------------------------------------------------
# thick rods: the pair forces and the rod at its real thickness
# ---------------------------------------------------------------------------

#: Colour of the pair-force atoms of a thick rod, and of the pair rows they group.
THICK_ATOM_COLOUR, THICK_ROW_COLOUR = "C3", "0.6"
#: Colour of the tube of a thick rod.
TUBE_COLOUR = "C0"


def _thick(an) -> dict | None:
    """The thick-rod block of an analysis (:func:`rodopt.thickness.analyze_thickness`), or None."""
    return getattr(an, "thickness", None)


def _thick_status(an) -> list[str]:
    """What a thick rod's figure must say: 'degenerate: …' and/or 'no contact'."""
    bad, reasons = _degenerate(an)
    out = [f"degenerate: {reasons[0]}" if reasons else "degenerate"] if bad else []
    if not _thick(an)["atoms"]:
        out.append("no contact")
    return out


def _draw_thick_status(ax, an, fontsize: float = 11, width: int = 70) -> None:
    for text in _thick_status(an):
        bad = text.startswith("degenerate")
        ax.text(0.5, 0.92 if bad else 0.5, textwrap.fill(text, width), transform=ax.transAxes, ha="center",
                va="top" if bad else "center", fontsize=fontsize, color="C3" if bad else "0.3", zorder=10,
                bbox={"boxstyle": "round", "fc": "white", "ec": "C3" if bad else "0.6", "alpha": 0.9})


def _thick_title(sol, t: dict) -> str:
    return (f"T = {sol.T:g}, thick rod d = {t['d']:g} r ({t['model']}): {t['atom_count']} contacts x → y, "
            f"total weight {t['total_weight']:.4g}, force {t['total_force']:.4g}; "
            f"min distance {t['min_distance']:.6g} r")


def _draw_thick_atoms(ax, t: dict, lw: float = 2.5) -> list:
    """The pair rows as grey stems and the atoms as bars (weight against x); the legend handles."""
    from matplotlib.lines import Line2D
    rows, atoms = t["contacts"], t["atoms"]
    if rows:
        ax.vlines([c["x"] for c in rows], 0, [c["weight"] for c in rows], color=THICK_ROW_COLOUR, lw=0.8,
                  gid="pair rows")
    if atoms:
        ax.vlines([a["x"] for a in atoms], 0, [a["weight"] for a in atoms], color=THICK_ATOM_COLOUR, lw=lw,
                  gid="atoms")
    ax.axhline(0, color="0.6", lw=0.6)
    if not atoms:
        return []
    return [Line2D([], [], color=THICK_ATOM_COLOUR, lw=lw,
                   label=f"atoms of the pair force ({len(atoms)}): weight at x, partner y one turn on"),
            Line2D([], [], color=THICK_ROW_COLOUR, lw=0.8, label=f"pair rows ({len(rows)}) with their weights")]


def _figure_fg_thick(sol: Solution, an: Analysis):
    from matplotlib.patches import Patch
    t = _thick(an)
    fig = _figure(figsize=(9, 7.5), layout="constrained")
    ax_g, ax_f, ax_u = fig.subplots(3, 1, sharex=True)
    x = sol.x
    rows = t["contacts"]
    g = pair_load(x, [c["x"] for c in rows], [c["y"] for c in rows], [c["weight"] for c in rows])
    ax_g.stairs(g, x, color="k", lw=1.2, label="g(s): weight of the pairs [x, y] covering s")
    ax_g.set_ylabel("g (pair load)")
    hs = _draw_thick_atoms(ax_f, t)
    ax_f.set_ylabel("pair weights")
    ax_u.plot(x, sol.u, color="C2", lw=1.2)
    ax_u.axhline(0, color="0.7", lw=0.8)
    ax_u.set_ylabel("u")
    ax_u.set_xlabel("x (turns)")
    ax_u.set_xlim(0, sol.T)
    cs = t["contact_intervals"]
    if cs:
        for ax in (ax_g, ax_f, ax_u):
            for a, b in cs:
                ax.axvspan(a, b, color=SHADE, zorder=0, lw=0)
        hs.append(Patch(color=SHADE, label="turns touching (within the contact gap): "
                        + ", ".join(f"[{a:.3f}, {b:.3f}]" for a, b in cs[:3]) + (" …" if len(cs) > 3 else "")))
    if not np.any(g):
        ax_g.set_ylim(-0.05, 1.05)
    if hs:
        fig.legend(handles=hs, fontsize=8, loc="outside lower center", ncol=1, frameon=False)
    _draw_thick_status(ax_f, an)
    fig.suptitle(_thick_title(sol, t), fontsize=10)
    return fig


def _figure_forces_thick(sol: Solution, an: Analysis):
    t = _thick(an)
    fig = _figure(figsize=(8, 4.2), layout="constrained")
    ax = fig.subplots()
    hs = _draw_thick_atoms(ax, t)
    if hs:
        fig.legend(handles=hs, fontsize=7, loc="outside lower center", ncol=1, frameon=False)
    ax.set_xlabel("contact position x (turns)")
    ax.set_ylabel("pair force (atom weight)")
    ax.set_xlim(0, sol.T)
    ax.set_ylim(0, 1.12 * max([a["weight"] for a in t["atoms"]], default=1 / 1.12))
    _draw_thick_status(ax, an)
    ax.set_title(textwrap.fill(_thick_title(sol, t), 90), fontsize=9)
    return fig


def tube_surface(s: np.ndarray, zeta: np.ndarray, u: np.ndarray, radius: float, diameter: float,
                 around: int = 16):
    """The surface of a rod of diameter `diameter` around the centre line X(s) = r (cos 2πs, sin 2πs, 2πζ(s)).

    Each circle of the tube lies in the plane normal to the centre line at X(s), spanned
    by the radial unit vector e = (cos 2πs, sin 2πs, 0) (normal to X' for every u) and
    b = t × e, t the unit tangent, ∝ (−sin 2πs, cos 2πs, u).

    Parameters
    ----------
    s, zeta, u : ndarray
        Points along the rod (turns), ζ and u there.
    radius : float
        The cylinder radius r.
    diameter : float
        The rod's diameter, a length (d r for ``constraint.thickness`` d).
    around : int
        Points around each circle (the first is repeated at the end).

    Returns
    -------
    X, Y, Z : ndarray of shape (len(s), around + 1)
        The surface, for ``plot_surface``.
    """
    s, zeta, u = (np.asarray(a, float) for a in (s, zeta, u))
    ang = 2 * np.pi * s
    centre = radius * np.stack([np.cos(ang), np.sin(ang), 2 * np.pi * zeta], -1)
    e = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(s)], -1)
    tan = np.stack([-np.sin(ang), np.cos(ang), u], -1)
    tan /= np.linalg.norm(tan, axis=-1, keepdims=True)
    b = np.cross(tan, e)
    phi = np.linspace(0, 2 * np.pi, around + 1)
    ring = np.cos(phi)[None, :, None] * e[:, None, :] + np.sin(phi)[None, :, None] * b[:, None, :]
    P = centre[:, None, :] + 0.5 * diameter * ring
    return P[..., 0], P[..., 1], P[..., 2]


def _figure_3d_thick(sol: Solution, an: Analysis, radius: float | None = None):
    from matplotlib.lines import Line2D
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the 3d projection)
    t = _thick(an)
    r = float(radius if radius is not None else t.get("radius", 1.0))
    dia = t["d"] * r
    s = np.linspace(0, sol.T, max(300, int(60 * sol.T)))
    zs = zeta_at(sol.x, sol.u, sol.zeta, s)
    us = np.interp(s, sol.x, sol.u)
    TX, TY, TZ = tube_surface(s, zs, us, r, dia)
    atoms = t["atoms"]
    wmax = max([a["weight"] for a in atoms], default=1.0)

    def point(q):
        q = np.asarray(q, float)
        return r * np.cos(2 * np.pi * q), r * np.sin(2 * np.pi * q), r * 2 * np.pi * zeta_at(sol.x, sol.u, sol.zeta, q)

    fig = _figure(figsize=(13, 5.2))
    gs = fig.add_gridspec(1, 3, width_ratios=(1, 1, 1.25), wspace=0.05)
    lo, hi = float(TZ.min()), float(TZ.max())
    th, zz = np.meshgrid(np.linspace(0, 2 * np.pi, 60), np.linspace(lo, hi, 2))
    for k, azim in enumerate((-60, 120)):
        ax = fig.add_subplot(gs[0, k], projection="3d")
        ax.computed_zorder = False              # the forces on top of the tube that holds them
        rc = r - 0.5 * dia                      # the cylinder the rod lies on
        ax.plot_surface(rc * np.cos(th), rc * np.sin(th), zz, color="0.8", alpha=0.2, linewidth=0)
        tube = ax.plot_surface(TX, TY, TZ, color=TUBE_COLOUR, alpha=0.55, linewidth=0, shade=True,
                               rstride=1, cstride=1, antialiased=False)
        tube.set_gid("tube")
        tube.set_rasterized(True)               # thousands of facets: a bitmap in the PDF
        if atoms:
            xa, ya, za = point([a["x"] for a in atoms])
            xb, yb, zb = point([a["y"] for a in atoms])
            for n, a in enumerate(atoms):      # one segment X(x) → X(y) per atom, its line of action
                ax.plot([xa[n], xb[n]], [ya[n], yb[n]], [za[n], zb[n]], color=THICK_ATOM_COLOUR,
                        lw=1.0 + 3.0 * a["weight"] / wmax, solid_capstyle="round", gid="force")
            ax.scatter(np.r_[xa, xb], np.r_[ya, yb], np.r_[za, zb], color=THICK_ATOM_COLOUR, s=8,
                       depthshade=False)
        ax.view_init(elev=12, azim=azim)
        ax.set_title(("front" if k == 0 else "back") + f" (the rod at its real diameter {dia:.3g} = {t['d']:g} r)",
                     fontsize=9)
        ax.set_box_aspect((2 * r + dia, 2 * r + dia, max(hi - lo, 1e-9)))   # to scale: one unit on all axes
        ax.set_axis_off()
    ax = fig.add_subplot(gs[0, 2])
    hs = _draw_thick_atoms(ax, t)
    ax.set_xlim(0, sol.T)
    ax.set_xlabel("contact position x (turns)")
    ax.set_ylabel("pair force (atom weight)")
    ax.set_ylim(0, 1.12 * wmax)
    if atoms:
        hs += [Line2D([], [], color=TUBE_COLOUR, lw=6, alpha=0.55,
                      label=f"the rod, a tube of diameter d r = {dia:.3g}"),
               Line2D([], [], color=THICK_ATOM_COLOUR, lw=2.5, marker="o", ms=3,
                      label="pair force: segment X(x) → X(y), width growing with the weight")]
        ax.legend(handles=hs, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=1, frameon=False)
    _draw_thick_status(ax, an, fontsize=9, width=45)
    ax.set_title(textwrap.fill(_thick_title(sol, t), 60), fontsize=8)
    _degenerate_banner(fig, an)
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


#: Event labels closer than this fraction of the axis width to the previous one are merged into it.
EVENT_LABEL_GAP = 0.02
#: At most this many events of a sweep figure are labelled (horizontally, over the axes); the
#: others are dotted lines only, all of them in events.json.
MAX_EVENT_LABELS_SWEEP = 6
#: A chain with fewer samples per unit of T than this is drawn as markers joined by a faint line:
#: between sparse samples a line would invent values (the sawtooth of F − T/2 drops between them).
SPARSE_PER_UNIT = 12
#: The axes of the sweep figures, by meaning.
T_LABEL = "T, length in turns (domain.T)"


def _samples(ax, T, y, colour, label, zoom: bool = False) -> None:
    """One chain of a sweep: markers on every sample where they are sparse (or in a zoom), joined by a
    faint line; a plain line with small dots where they are dense."""
    T, y = np.asarray(T, float), np.asarray(y, float)
    span = float(np.ptp(T)) if T.size > 1 else 1.0
    sparse = zoom or T.size < SPARSE_PER_UNIT * max(span, 1e-12)
    if sparse:
        ax.plot(T, y, "-", color=colour, lw=0.6, alpha=0.45, gid="samples line")
        ax.plot(T, y, "o", color=colour, ms=3.5, ls="", label=label, gid="samples")
    else:
        ax.plot(T, y, ".-", color=colour, ms=2.5, lw=1.0, label=label, gid="samples")


def _fit_y(ax, values, also=(), pad: float = 0.08) -> None:
    """The y range of the data (finite values), widened by `pad`; reference values in `also` only
    when they lie within half a data range of it (a far limit would empty the axes)."""
    v = np.asarray([x for x in np.ravel(values) if x is not None and np.isfinite(x)], float)
    if v.size == 0:
        return
    lo, hi = float(v.min()), float(v.max())
    span = hi - lo or max(abs(hi), 1.0) * 1e-3
    for a in also:
        if lo - 0.5 * span <= a <= hi + 0.5 * span:
            lo, hi = min(lo, a), max(hi, a)
    span = hi - lo or span
    ax.set_ylim(lo - pad * span, hi + pad * span)


def _draw_events(ax, events: list[dict], colours: dict, label_text: bool = True) -> int:
    """A vertical dotted line at each event's T (gid 'event'); at most :data:`MAX_EVENT_LABELS_SWEEP`
    of them labelled by their name, horizontally on a top axis, spread over the range.  Returns the
    number labelled.

    Call it after the data are drawn: events closer than :data:`EVENT_LABEL_GAP` of the
    final x range share one label ("P 6 → 7 / P 5 → 7").
    """
    for e in events:
        colour = colours.get((e.get("params"), e.get("per_turn")), "0.35")
        ax.axvline(e["T"], color=colour, ls=":", lw=1.0, gid="event", zorder=1)
    if not (label_text and events):
        return 0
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
    if len(ticks) > MAX_EVENT_LABELS_SWEEP:
        keep = np.unique(np.round(np.linspace(0, len(ticks) - 1, MAX_EVENT_LABELS_SWEEP)).astype(int))
        ticks, names = [ticks[k] for k in keep], [names[k] for k in keep]
    top = ax.secondary_xaxis("top")
    top.set_xticks(ticks, [textwrap.shorten(n, 28, placeholder="…") for n in names], fontsize=6, color="0.25")
    top.tick_params(length=3, pad=1, color="0.5")
    return len(ticks)


def _event_note(events: list[dict], labelled: int) -> str:
    if not events:
        return "no events located"
    if labelled >= len(events):
        return f"dotted: {len(events)} event(s) of events.json"
    return f"dotted: {len(events)} events of events.json, {labelled} labelled"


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
    figs = {}

    # x0(T)
    fig = _figure(figsize=(7, 4))
    ax = fig.subplots()
    x0s = []
    for key, rs in chains.items():
        x0s += [_num(r["x0"]) for r in rs]
        _samples(ax, [r["T"] for r in rs], [_num(r["x0"]) for r in rs], colours[key], _label(*key))
    also = ()
    if simple and unit_ends:
        ax.axhline(SIMPLE_X0_LIMIT, color="0.5", ls="--", lw=0.8, label=f"limit ln(2+√3) = {SIMPLE_X0_LIMIT:.4f}")
        also = (SIMPLE_X0_LIMIT,)
    _fit_y(ax, x0s, also)
    n_lab = _draw_events(ax, events, ev_colours)
    ax.set_xlabel(T_LABEL), ax.set_ylabel("x0, start of the contact (turns)")
    if not np.isfinite(np.asarray(x0s, float)).any():
        ax.text(0.5, 0.5, "no contact at any T", transform=ax.transAxes, ha="center", va="center", color="0.3")
    ax.set_title(f"start of the contact set; {_event_note(events, n_lab)}", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    figs["x0T"] = fig

    # energy
    if simple:
        fig = _figure(figsize=(7, 6.5))
        ax, zoom = fig.subplots(2, 1)
        tops, lows = [], []
        for key, rs in chains.items():
            T = np.array([r["T"] for r in rs])
            F = np.array([_num(r["energy"]) for r in rs]) - T / 2
            _samples(ax, T, F, colours[key], _label(*key))
            ref = SIMPLE_F_LIMIT if unit_ends else float(np.nanmedian(F[T >= np.median(T)])) if T.size else 0.0
            late = T >= (T.min() + T.max()) / 2 if T.size > 3 else np.ones(T.size, bool)
            _samples(zoom, T[late], F[late] - ref, colours[key], _label(*key), zoom=True)
            tops += list(F)
            lows += list(F[late] - ref)
        if unit_ends:
            ax.axhline(SIMPLE_F_LIMIT, color="0.5", ls="--", lw=0.8,
                       label=f"limit 2√3 − ln(2+√3) = {SIMPLE_F_LIMIT:.6f}")
            zoom.axhline(0, color="0.5", ls="--", lw=0.8)
            zoom.set_ylabel("F − T/2 − (2√3 − ln(2+√3))")
            zoom.set_title("zoom on the later T: each sample marked (P changes at the events, between samples)",
                           fontsize=9)
        else:
            zoom.set_ylabel("F − T/2 − median (late T)")
            zoom.set_title("zoom on the later T: each sample marked", fontsize=9)
        _fit_y(ax, tops, (SIMPLE_F_LIMIT,) if unit_ends else ())
        _fit_y(zoom, lows, (0.0,))
        zoom.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
        ax.set_ylabel("F − T/2 (energy less the coil's T/2)")
        lo_T, hi_T = zoom.get_xlim()
        n_lab = _draw_events(ax, events, ev_colours)
        ax.set_title(f"energy minus T/2 (the coil's energy per turn is 1/2); {_event_note(events, n_lab)}", fontsize=9)
        _draw_events(zoom, [e for e in events if lo_T <= e["T"] <= hi_T], ev_colours, label_text=False)
        zoom.set_xlim(lo_T, hi_T)
        ax.legend(fontsize=7, loc="lower right")
        ax.set_xlabel(T_LABEL)
        zoom.set_xlabel(T_LABEL)
        fig.subplots_adjust(hspace=0.45)
    else:
        fig = _figure(figsize=(7, 4))
        ax = fig.subplots()
        Fs = []
        for key, rs in chains.items():
            Fs += [_num(r["energy"]) for r in rs]
            _samples(ax, [r["T"] for r in rs], [_num(r["energy"]) for r in rs], colours[key], _label(*key))
        _fit_y(ax, Fs)
        n_lab = _draw_events(ax, events, ev_colours)
        ax.set_xlabel(T_LABEL), ax.set_ylabel("energy F")
        ax.set_title(f"energy of the computed minimizers; {_event_note(events, n_lab)}", fontsize=9)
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
    n_lab = _draw_events(ax, events, ev_colours)
    ax.set_xlabel(T_LABEL), ax.set_ylabel("atom position x (turns)")
    ax.set_title(f"atoms of f (area ∝ weight); {_event_note(events, n_lab)}", fontsize=9)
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
