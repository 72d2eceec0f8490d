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


#: A run of windows whose mass is below this fraction of the heaviest run is diffuse, not an
#: atom.  The lightest atoms of a long contact interval weigh g1/P (T = 1000, 100 per turn:
#: 1.0e-3 of the heaviest), and the discrete measure can carry such an atom as a light
#: shadow only (4.2e-4 of the heaviest, 12 h from the theorem's position; see SATELLITE_MOMENT).
ATOM_MIN_FRACTION = 1e-4


#: Windows of one atom are at most this many h apart.  The polished discrete measure
#: can put an atom on two windows 2h apart (T = 4.91635, 800 per turn: 8 "atoms" in
#: pairs with 1.5 h, the theorem's 4 with 2.5 h, positions within 2.9e-6).
ATOM_GAP = 2.5

#: A run of mass m joins the heavier of its nearest neighbours (mass ≥ m, d apart) when
#: m·d ≤ SATELLITE_MOMENT · h · (heaviest run's mass) and d ≤ SATELLITE_GAP · h: merging
#: it then moves that atom's mean by less than SATELLITE_MOMENT · h.  On long contact
#: intervals the exact discrete measure has a light "shadow" beside each atom of a family,
#: heavy near the family's light end (100 per turn: T = 500, 1.35e-3 of the heaviest run
#: 4–5 h away, m·d/h = 6.7e-3; T = 1000, 4.2e-4 at 11–12 h, 5.0e-3).  Two atoms of the
#: theorem are far from that: T = 9.75 at 50 per turn has X0 and Y0 (1/7 of it) 5.5 h apart,
#: m·d/h = 0.79 (the old rule, a quarter of the neighbour within 6 h, merged them and
#: lost both atoms to the diffuse mass); the lightest atom of a family at T = 1000 sits
#: p = 0.37 from its neighbour, 3.6e-2.  A light atom closer than SATELLITE_MOMENT / (its
#: relative weight) · h to another one is merged into it: at T = 1000 that is p < 0.1.
SATELLITE_MOMENT = 1e-2
SATELLITE_GAP = 25.0

#: An atom has a mass-weighted standard deviation of at most this many h over the run of
#: windows it grew from (before satellites join); a wider run is an unresolved spread, e.g.
#: interior-point multipliers when the polish did not converge.
ATOM_SPREAD = 3.0


def _merge_satellites(runs: list, starts: np.ndarray, force: np.ndarray, h: float) -> tuple[list, list]:
    """Join light runs to a heavier neighbour (SATELLITE_MOMENT), lightest first.

    Returns the merged runs and, for each, the index of the run it grew from (its core).
    """
    runs = list(runs)
    mass = [float(force[r].sum()) for r in runs]
    core = list(range(len(runs)))
    top = max(mass) if mass else 0.0
    alive = np.ones(len(runs), bool)
    for i in np.argsort(mass):
        if not alive[i]:
            continue
        best = None
        for j in (i - 1, i + 1):
            while 0 <= j < len(runs) and not alive[j]:   # the nearest surviving neighbour
                j += j - i
            if not 0 <= j < len(runs) or mass[j] < mass[i]:
                continue
            gap = starts[runs[max(i, j)][0]] - starts[runs[min(i, j)][-1]]
            if gap <= SATELLITE_GAP * h and max(mass[i], 0.0) * gap <= SATELLITE_MOMENT * h * top \
                    and (best is None or mass[j] > mass[best]):
                best = j
        if best is not None:
            runs[best] = np.sort(np.concatenate([runs[best], runs[i]]))
            mass[best] += mass[i]
            alive[i] = False
    keep = np.flatnonzero(alive)
    return [runs[i] for i in keep], [core[i] for i in keep]


#: Windows with force at most this fraction of the largest do not join two runs into one: they
#: attach to a run within ATOM_GAP h of them, else form runs of their own.  On a coarse mesh the
#: polished multipliers keep tails of 1e-8 of the largest between the X and Y atoms of a family
#: (the simple model at T = 20, 20 per turn: an unbroken run of windows from 5.25 to 5.75
#: joined the atoms at 5.31 and 5.69, and the middle of the interval, 53 % of the force, was
#: counted diffuse; 16 atoms were found for the theorem's 34).
BRIDGE_FRACTION = 1e-6


def _runs(starts: np.ndarray, force: np.ndarray, idx: np.ndarray, h: float) -> list:
    """The runs of the windows `idx`: starts at most ATOM_GAP h apart, light windows bridging none."""
    heavy = idx[force[idx] > BRIDGE_FRACTION * force.max()]
    light = np.setdiff1d(idx, heavy)
    if heavy.size == 0:
        return np.split(idx, np.flatnonzero(np.diff(starts[idx]) > ATOM_GAP * h) + 1)
    runs = [list(r) for r in np.split(heavy, np.flatnonzero(np.diff(starts[heavy]) > ATOM_GAP * h) + 1)]
    lo = np.array([starts[r[0]] for r in runs])
    hi = np.array([starts[r[-1]] for r in runs])
    alone = []
    for k in light:
        x = starts[k]
        dist = np.maximum(np.maximum(lo - x, x - hi), 0.0)
        j = int(np.argmin(dist))
        if dist[j] <= ATOM_GAP * h:
            runs[j].append(k)
        else:
            alone.append(k)
    out = [np.sort(np.array(r, int)) for r in runs]
    if alone:
        a = np.array(alone, int)
        out += np.split(a, np.flatnonzero(np.diff(starts[a]) > ATOM_GAP * h) + 1)
    return sorted(out, key=lambda r: starts[r[0]])


def find_atoms(starts: np.ndarray, force: np.ndarray, h: float, rel_zero: float = 1e-12):
    """Group a discrete measure into atoms by the gaps where it vanishes.

    A run is a maximal set of windows with force > rel_zero · max force whose starts
    follow each other at most ATOM_GAP · h apart (h the nominal spacing); windows lighter
    than BRIDGE_FRACTION of the largest join the run they are next to but never link two.  A Dirac between
    two nodes spreads over the two to four windows around it, and on a two-family mesh
    (T not a multiple of h) over windows of one family, h apart with a node of the other
    family between them: so the gap is measured in x, not in index.  A light run joins a
    heavier neighbour when merging it moves that atom by little (SATELLITE_MOMENT).  Each
    run of mass ≥ ATOM_MIN_FRACTION of the heaviest run whose core (the run before
    satellites joined) has a mass-weighted standard deviation of at most ATOM_SPREAD · h is
    an atom: position = the mass-weighted mean of its window starts, weight = its whole
    mass (satellites included), width = its extent.  What is left (runs below the fraction,
    wider runs, and negative weights) is the diffuse mass.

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
    runs = _runs(starts, force, idx, h)
    spread = [np.sqrt(max(np.average((starts[r] - np.average(starts[r], weights=force[r])) ** 2,
                                     weights=force[r]), 0.0)) if r.size > 1 else 0.0 for r in runs]
    runs, core = _merge_satellites(runs, starts, force, h)
    mass = np.array([force[r].sum() for r in runs])
    spread = np.array([spread[c] for c in core])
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
