"""The canvas of rodopt's figures: a Figure without pyplot state, written as PNG and PDF atomically.

Shared by :mod:`rodopt.plot` (solutions, sweeps) and :mod:`rodopt.plot_continuation`
(bifurcation diagrams, two-parameter curves).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .io import atomic_path

__all__ = ["new_figure", "save_figure", "number"]


def new_figure(**kw):
    """A new Figure on an Agg canvas (no pyplot: nothing to close, safe in any thread); `kw` go
    to :class:`matplotlib.figure.Figure`."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(**kw)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig, stem: Path) -> list[Path]:
    """Write `fig` as ``stem.png`` and ``stem.pdf`` (150 dpi, tight), each atomically; the paths."""
    paths = []
    for ext in ("png", "pdf"):
        path = Path(stem).with_suffix(f".{ext}")
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=ext, dpi=150, bbox_inches="tight")
        paths.append(path)
    return paths


def number(v) -> float:
    """A table cell as a float, NaN for an empty one (None)."""
    return float(v) if v is not None else np.nan
