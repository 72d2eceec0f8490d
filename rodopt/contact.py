"""The contact set ω_c = {x : B(u)(x) = 0} from the window integrals."""

from __future__ import annotations

import numpy as np

__all__ = ["contact_intervals", "window_g", "find_atoms", "first_integral"]


def contact_intervals(starts: np.ndarray, B: np.ndarray, gap: float, tol: float) -> list[list[float]]:
    """Maximal runs of windows with B ≤ tol, starts at most `gap` apart, as ``[first start, last start]``."""
    idx = np.flatnonzero(np.asarray(B) <= tol)
    if idx.size == 0:
        return []
    s = np.asarray(starts)[idx]
    breaks = np.flatnonzero(np.diff(s) > gap)
    first = np.concatenate([[0], breaks + 1])
    last = np.concatenate([breaks, [idx.size - 1]])
    return [[float(s[a]), float(s[b])] for a, b in zip(first, last)]


def window_g(n_nodes: int, pairs: np.ndarray, force: np.ndarray) -> np.ndarray:
    """g on the cells: g_k = Σ of the forces of the windows covering cell k, the discrete ∫_{x−1}^x f."""
    d = np.zeros(n_nodes)
    np.add.at(d, pairs[:, 0], force)
    np.add.at(d, pairs[:, 1], -force)
    return np.cumsum(d)[: n_nodes - 1]


#: A run of windows whose mass is below this fraction of the heaviest run is diffuse, not an atom.
ATOM_MIN_FRACTION = 1e-3


#: Windows of one atom are at most this many h apart.  The polished discrete measure
#: can put an atom on two windows 2h apart (T = 4.91635, 800 per turn: 8 "atoms" in
#: pairs with 1.5 h, the theorem's 4 with 2.5 h, positions within 2.9e-6).
ATOM_GAP = 2.5

#: A run lighter than SATELLITE_FRACTION of a neighbouring run at most SATELLITE_GAP · h
#: away belongs to that run's atom.  At long T the atoms of small weight are spread by the
#: discretization, with satellites beside them (100 per turn: T = 200, 1–3 % of the mass
#: 4–5 h away, 398 "atoms" for the theorem's 394 without the merge; T = 80, 10 % 3 h away).
SATELLITE_FRACTION = 0.25
SATELLITE_GAP = 6.0

#: An atom (after the merge) has a mass-weighted standard deviation of at most this many
#: h; a wider run is an unresolved spread, e.g. interior-point multipliers when the polish
#: did not converge.  (The extent is no measure: satellites of 0.1 % of the mass 7 h out.)
ATOM_SPREAD = 3.0


def _merge_satellites(runs: list, starts: np.ndarray, force: np.ndarray, h: float) -> list:
    """Join each light run to the heavier of its neighbours when that one is close (one pass, lightest first)."""
    runs = list(runs)
    mass = [float(force[r].sum()) for r in runs]
    alive = np.ones(len(runs), bool)
    for i in np.argsort(mass):
        if not alive[i]:
            continue
        best = None
        for j in (i - 1, i + 1):
            while 0 <= j < len(runs) and not alive[j]:   # the nearest surviving neighbour
                j += j - i
            if not 0 <= j < len(runs):
                continue
            gap = starts[runs[max(i, j)][0]] - starts[runs[min(i, j)][-1]]
            if gap <= SATELLITE_GAP * h and mass[i] < SATELLITE_FRACTION * mass[j] \
                    and (best is None or mass[j] > mass[best]):
                best = j
        if best is not None:
            runs[best] = np.sort(np.concatenate([runs[best], runs[i]]))
            mass[best] += mass[i]
            alive[i] = False
    return [r for r, a in zip(runs, alive) if a]


def find_atoms(starts: np.ndarray, force: np.ndarray, h: float, rel_zero: float = 1e-12):
    """Group a discrete measure into atoms by the gaps where it vanishes.

    A run is a maximal set of windows with force > rel_zero · max force whose starts
    follow each other at most ATOM_GAP · h apart (h the nominal spacing).  A Dirac between
    two nodes spreads over the two or three windows around it, and on a two-family
    mesh (T not a multiple of h) over windows of one family, h apart with a node of
    the other family between them: so the gap is measured in x, not in index.  A run
    lighter than SATELLITE_FRACTION of a neighbour within SATELLITE_GAP · h joins it.
    Each run of mass ≥ ATOM_MIN_FRACTION of the heaviest run and a mass-weighted standard
    deviation of at most ATOM_SPREAD · h is an atom: position = the mass-weighted mean of its window starts, weight = its
    mass, width = its extent.  What is left (runs below the fraction, wider runs, and
    negative weights) is the diffuse mass.

    Returns
    -------
    atoms : ndarray (n, 3)
        Rows (position, weight, width), sorted by position.
    diffuse : float
    """
    force = np.asarray(force, float)
    if force.size == 0 or force.max() <= 0:
        return np.zeros((0, 3)), float(np.abs(force).sum())
    idx = np.flatnonzero(force > rel_zero * force.max())
    runs = np.split(idx, np.flatnonzero(np.diff(starts[idx]) > ATOM_GAP * h) + 1)
    runs = _merge_satellites(runs, starts, force, h)
    mass = np.array([force[r].sum() for r in runs])
    spread = np.array([np.sqrt(np.cov(starts[r], aweights=np.abs(force[r]))) if r.size > 1 else 0.0
                       for r in runs])
    keep = (mass >= ATOM_MIN_FRACTION * mass.max()) & (spread <= ATOM_SPREAD * h)
    rows = [(float(np.dot(starts[r], force[r]) / m), float(m), float(starts[r[-1]] - starts[r[0]]))
            for r, m, k in zip(runs, mass, keep) if k]
    diffuse = float(mass[~keep].sum() + np.abs(force[force < 0]).sum())
    return np.array(rows).reshape(-1, 3), diffuse


def first_integral(model, x: np.ndarray, u: np.ndarray, g_cells: np.ndarray) -> np.ndarray:
    """H = −a(u)u'² + b(u) − g u at the cell midpoints (constant where g is, since H' = −g'u)."""
    um = 0.5 * (u[1:] + u[:-1])
    du = np.diff(u) / np.diff(x)
    return -model.evaluate("a", um) * du ** 2 + model.evaluate("b", um) - g_cells * um
