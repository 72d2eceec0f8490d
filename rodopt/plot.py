"""Figures: the paper's Figure `fig:fg` (g, f, u on one x axis) and the contact forces per turn."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .analysis import Analysis
from .io import atomic_path
from .solution import Solution

__all__ = ["plot_fg", "plot_forces", "plot_3d", "plot_all"]


def _save(fig, stem: Path) -> list[Path]:
    paths = []
    for ext in ("png", "pdf"):
        path = stem.with_suffix(f".{ext}")
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=ext, dpi=150, bbox_inches="tight")
        paths.append(path)
    return paths


def plot_fg(sol: Solution, an: Analysis, stem: Path):
    """g on top, f as stems in the middle, u at the bottom (as Figure `fig:fg` of the paper)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax_g, ax_f, ax_u) = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    x = sol.x
    ax_g.stairs(an.g, x, color="C0")
    ax_g.set_ylabel("g")
    if an.atoms.size:
        ax_f.stem(an.atoms[:, 0], an.atoms[:, 1], basefmt=" ")
    ax_f.set_ylabel("f (atom weights)")
    ax_u.plot(x, sol.u, color="C2")
    ax_u.axhline(0, color="0.7", lw=0.8)
    ax_u.set_ylabel("u")
    ax_u.set_xlabel("x (turns)")
    for ax in (ax_g, ax_f, ax_u):
        if np.isfinite(an.x0):
            ax.axvspan(an.x0, an.x1 + 1, color="0.93", zorder=0)
    ax_g.set_title(f"T = {sol.T:g}: {an.atoms.shape[0]} atoms, total mass {an.force.sum():.6g}")
    paths = _save(fig, stem)
    plt.close(fig)
    return paths


def plot_forces(sol: Solution, an: Analysis, stem: Path):
    """Bar chart of the contact force per turn: the atom weights, one bar per atom."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 3.5))
    if an.atoms.size:
        # the atoms alternate between the two families of the theorem: X_i = x0 + i (from
        # the left end) and Y_i = x1 − (P − i) (from the right end)
        odd = np.arange(an.atoms.shape[0]) % 2 == 1
        for sel, colour, label in ((~odd, "C0", "atoms 1, 3, 5, … (X family)"),
                                   (odd, "C1", "atoms 2, 4, 6, … (Y family)")):
            if sel.any():
                ax.bar(an.atoms[sel, 0], an.atoms[sel, 1], width=0.06, color=colour, label=label)
        ax.legend(fontsize=7)
    ax.set_xlabel("contact position x (turns)")
    ax.set_ylabel("contact force (atom weight)")
    ax.set_xlim(0, sol.T)
    paths = _save(fig, stem)
    plt.close(fig)
    return paths


def plot_3d(sol: Solution, an: Analysis, stem: Path, radius: float | None = None, pitch: float = 0.3):
    """The paper's Figure `fig:typical`: the centre line on its cylinder, front and back, and the forces.

    The centre line is (r cos 2πx, r sin 2πx, r ζ(x)) with ζ = 2π ∫_0^x u (u = dζ/dψ,
    ψ = 2πx).  Problem (A) measures heights relative to a rod thickness scaled out of
    the model, so turns in contact have equal ζ; ``pitch · r · x`` (the thickness per
    turn, default 0.3 r) is added to make them visible.  Each atom of f at x_a is a
    contact between the points x_a and x_a + 1 (one turn apart); both are marked.
    Beside: the contact force per turn.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    r = float(radius if radius is not None else sol.config.get("model", {}).get("params", {}).get("r", 1.0))
    def height(x):
        return r * 2 * np.pi * np.interp(x, sol.x, sol.zeta) + pitch * r * x

    x = np.linspace(0, sol.T, max(400, int(60 * sol.T)))
    z = height(x)
    X, Y = r * np.cos(2 * np.pi * x), r * np.sin(2 * np.pi * x)
    fig = plt.figure(figsize=(12, 5))
    th, zz = np.meshgrid(np.linspace(0, 2 * np.pi, 60), np.linspace(z.min(), z.max(), 2))
    for k, azim in enumerate((-60, 120)):
        ax = fig.add_subplot(1, 3, k + 1, projection="3d")
        ax.plot_surface(0.98 * r * np.cos(th), 0.98 * r * np.sin(th), zz, color="0.8", alpha=0.25, linewidth=0)
        ax.plot(X, Y, z, color="C0", lw=1.2)
        if an.atoms.size:
            for off, colour in ((0.0, "C3"), (1.0, "C1")):
                xa = an.atoms[:, 0] + off
                ax.scatter(r * np.cos(2 * np.pi * xa), r * np.sin(2 * np.pi * xa), height(xa), color=colour, s=12,
                           depthshade=False)
        ax.view_init(elev=12, azim=azim)
        ax.set_title(("front" if k == 0 else "back") + f" (thickness {pitch:g} r per turn added)", fontsize=9)
        ax.set_box_aspect((1, 1, max(1.0, (z.max() - z.min()) / (2 * r))))
        ax.set_axis_off()
    ax = fig.add_subplot(1, 3, 3)
    if an.atoms.size:
        turns = np.floor(an.atoms[:, 0]).astype(int)
        per = np.bincount(turns - turns.min(), weights=an.atoms[:, 1])
        ax.bar(np.arange(turns.min(), turns.max() + 1), per, color="C0")
    ax.set_xlabel("turn (⌊x⌋ of the contact)")
    ax.set_ylabel("contact force in the turn")
    ax.set_title(f"{an.atoms.shape[0]} contacts, total {an.force.sum():.4g}")
    paths = _save(fig, stem)
    plt.close(fig)
    return paths


def plot_all(sol: Solution, an: Analysis, out_dir, three_d: bool = False) -> list[Path]:
    """Write ``fg.png/pdf``, ``forces.png/pdf`` (and with `three_d` ``rod3d.png/pdf``) into `out_dir`."""
    out = Path(out_dir)
    paths = plot_fg(sol, an, out / "fg") + plot_forces(sol, an, out / "forces")
    return paths + (plot_3d(sol, an, out / "rod3d") if three_d else [])


def _label(params: str, per_turn: str) -> str:
    import json
    p = json.loads(params) if params not in ("", "{}") else {}
    return ", ".join([f"{k} = {v:g}" for k, v in sorted(p.items())] + [f"{per_turn} per turn"])


def _model_name(out: Path, rows: list[dict]) -> str:
    """The model of a sweep, from the config stored in its first point."""
    import json

    import xarray as xr
    if not rows:
        return ""
    with xr.open_dataset(out / "points" / f"{rows[0]['id']}.nc", engine="h5netcdf") as ds:
        return json.loads(ds.attrs.get("config", "{}")).get("model", {}).get("name", "")


def plot_sweep(out_dir) -> list[Path]:
    """Figures of a sweep folder: x0(T) with ln(2+√3) (fig:x0t), F − T/2 (fig:FvsT), an atom map.

    One curve per chain (params, per_turn); the atom map puts every atom at (T, position) with
    marker area proportional to its weight.
    """
    import csv

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import xarray as xr
    out = Path(out_dir)
    with open(out / "sweep.csv") as fh:
        rows = [r for r in csv.DictReader(fh) if r["success"] == "True"]
    chains: dict = {}
    for r in rows:
        chains.setdefault((r["params"], r["per_turn"]), []).append(r)

    def num(v):
        return float(v) if v not in ("", "None") else np.nan

    figs = {}
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    for (params, pt), rs in chains.items():
        ax.plot([num(r["T"]) for r in rs], [num(r["x0"]) for r in rs], ".-", label=_label(params, pt))
    simple = _model_name(out, rows) == "simple"       # the limits below are the simple model's
    if simple:
        ax.axhline(np.log(2 + np.sqrt(3)), color="0.5", ls=":", label="ln(2+√3)")
    ax.set_xlabel("T"), ax.set_ylabel("x0"), ax.legend(fontsize=7)
    figs["x0T"] = fig
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    for (params, pt), rs in chains.items():
        ax.plot([num(r["T"]) for r in rs], [num(r["energy"]) - num(r["T"]) / 2 for r in rs], ".-",
                label=_label(params, pt))
    if simple:
        ax.axhline(2 * np.sqrt(3) - np.log(2 + np.sqrt(3)), color="0.5", ls=":", label="2√3 − ln(2+√3)")
    ax.set_xlabel("T"), ax.set_ylabel("F − T/2"), ax.legend(fontsize=7)
    figs["FvsT"] = fig
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    atoms = []
    for r in rows:
        path = out / "points" / f"{r['id']}.nc"
        with xr.open_dataset(path, engine="h5netcdf") as ds:
            if "atom_position" in ds:
                atoms.append((num(r["T"]), ds["atom_position"].values, ds["atom_weight"].values))
    if atoms:
        # one weight scale for the whole map; markers no wider than the spacing in T
        wmax = max(float(w.max()) for _, _, w in atoms if w.size) if any(w.size for _, _, w in atoms) else 1.0
        smax = float(np.clip((400 / len({T for T, _, _ in atoms})) ** 2, 1, 40))
        for T, z, w in atoms:
            ax.scatter(np.full(z.size, T), z, s=smax * w / wmax, color="C0", linewidths=0)
    ax.set_xlabel("T"), ax.set_ylabel("atom position x"), ax.set_title("atoms of f (area ∝ weight)")
    figs["atom_map"] = fig
    paths = []
    for name, f in figs.items():
        paths += _save(f, out / name)
        plt.close(f)
    return paths
