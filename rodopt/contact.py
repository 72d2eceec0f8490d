"""The contact set ω_c = {x : B(u)(x) = 0} from the window integrals."""

from __future__ import annotations

import numpy as np

__all__ = ["contact_tolerance", "contact_intervals"]


def contact_tolerance(tol: float, u_scale: float = 1.0) -> float:
    """Threshold on B(u) below which a window counts as in contact: √tol · max(1, u_scale).

    Why √tol.  On ω_c an interior-point solution keeps B_i λ_i ≈ μ ≤ tol.  Most
    windows of a contact interval are degenerate (active with multiplier ≈ 0), so
    both B_i and λ_i stay near √μ: the noise on B inside ω_c is bounded by about
    √tol (measured on the simple model, T = 20, tol = 1e-10: max B on ω_c is
    2.6e-6 at 50, 4.2e-7 at 100, 5.2e-7 at 200, 7.4e-7 at 400 per turn, all
    below √tol = 1e-5).  A smaller threshold splits a contact interval into
    pieces.  Off ω_c B grows like c d³ (B, B' = u(x+1) − u(x) and B'' vanish at an
    end of a contact interval), so an end is placed within (√tol / c)^{1/3} of
    its true position; the multipliers (the atoms of f) locate the ends better.
    """
    return float(np.sqrt(tol) * max(1.0, u_scale))


def contact_intervals(starts: np.ndarray, B: np.ndarray, h_max: float, tol: float) -> list[list[float]]:
    """Maximal runs of consecutive windows with B ≤ tol, as ``[first start, last start]`` in x."""
    idx = np.flatnonzero(np.asarray(B) <= tol)
    if idx.size == 0:
        return []
    s = np.asarray(starts)[idx]
    breaks = np.flatnonzero(np.diff(s) > 1.5 * h_max)
    first = np.concatenate([[0], breaks + 1])
    last = np.concatenate([breaks, [idx.size - 1]])
    return [[float(s[a]), float(s[b])] for a, b in zip(first, last)]
