"""A previous solution carried onto a new mesh: its guess, its active set, its atoms.

The corrector (:mod:`rodopt.corrector`) starts from here: the windows that carried the previous
point's contact force, grouped into atoms and moved with the domain (each atom's two ends along
their own shift chains), or a short rod's active set stretched whole turns onto a long one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .contact import ATOM_GAP, contact_intervals
from .kkt import START_FRACTION
from .solution import Solution
from .transcribe import Problem

__all__ = ["Atoms", "atoms_of", "domain_length", "map_active", "map_guess", "previous_active", "stretch_active"]

def domain_length(sol: Solution) -> float:
    """T of a solution: its last node."""
    return float(sol.x[-1])


def map_guess(previous: Solution, x: np.ndarray, T: float) -> np.ndarray:
    """Previous u onto the nodes x of domain length T, each half measured from its own end."""
    Tp = domain_length(previous)
    left = np.interp(np.minimum(x, 0.5 * Tp), previous.x, previous.u)
    right = np.interp(Tp - (T - np.maximum(x, T - 0.5 * Tp)), previous.x, previous.u)
    return np.where(x <= 0.5 * T, left, right)


def _exact_multipliers(sol: Solution) -> bool:
    """Whether `sol`'s window multipliers are an exact KKT point's (zero off the active set)."""
    f = np.asarray(sol.force, float)
    return bool(f.size and np.mean(f == 0.0) > 0.5)


def previous_active(previous: Solution) -> np.ndarray:
    """The windows of `previous` that carry its contact force (bool, one per window).

    Exact multipliers (the corrector's own points, :class:`~rodopt.methods.Exact`: zero off
    the active set) count above 10⁻⁶ of the largest.  Interior-point multipliers keep a
    tail (B_i f_i ≈ μ on every nearly closed window), so there, as in the polish's start,
    a window counts when its multiplier is at least :data:`rodopt.kkt.START_FRACTION` of
    the largest and B_i ≤ :attr:`Tolerances.contact`.
    """
    f = np.asarray(previous.force, float)
    if f.size == 0 or not np.any(f > 0):
        return np.zeros(f.size, bool)
    fmax = float(f.max())
    if _exact_multipliers(previous):
        return f > 1e-6 * fmax
    return (f >= START_FRACTION * fmax) & (previous.B <= previous.tolerances.contact)


@dataclass(frozen=True)
class Atoms:
    """The atoms of a point's active windows: what :func:`map_active` moves.

    Attributes
    ----------
    windows : list of ndarray
        Window indices of each atom, in increasing x.
    position : ndarray
        Mass-weighted window start of each atom.
    anchor : ndarray
        0 for an atom fixed from the left end (an X atom x0 + i of a contact interval),
        1 for one fixed from the right end (a Y atom x1 − i), ½ for a single contact point
        (it moves with the midpoint).
    piece : ndarray of int
        The piece of the contact set each atom belongs to.
    """

    windows: list
    position: np.ndarray
    anchor: np.ndarray
    piece: np.ndarray


def atoms_of(sol: Solution, active: np.ndarray) -> Atoms:
    """Group the active windows of `sol` into atoms, pieces and anchors (:class:`Atoms`).

    Windows at most 2.5 h apart are one atom; atoms joined by a run of windows with
    B ≤ max(:attr:`Tolerances.piece_join`, :attr:`Tolerances.contact`) are one piece (B
    between the atoms of an interval is O(h³), not 0).  In a piece of several atoms an
    atom is X when its distance to the piece's first atom is nearer an integer number of
    windows than its distance to the last one; the first is X and the last Y.
    """
    idx = np.flatnonzero(active)
    if idx.size == 0:
        return Atoms([], np.zeros(0), np.zeros(0), np.zeros(0, int))
    w = float(sol.window_end[0] - sol.window_start[0])
    h = w / max(1, int(round(sol.per_turn * w))) if sol.per_turn else float(np.diff(sol.x).max())
    s = sol.window_start
    groups = np.split(idx, np.flatnonzero(np.diff(s[idx]) > ATOM_GAP * h * (1 + 1e-9)) + 1)
    f = np.abs(np.asarray(sol.force, float))
    pos = np.array([float(s[g] @ f[g] / f[g].sum()) if f[g].sum() > 0 else float(s[g].mean()) for g in groups])
    t = sol.tolerances
    runs = contact_intervals(s, sol.B, t.run_gap, max(t.piece_join, t.contact))
    piece = np.full(pos.size, -1)
    for k, (a, b) in enumerate(runs):
        piece[(pos >= a - ATOM_GAP * h) & (pos <= b + ATOM_GAP * h)] = k
    # atoms outside every run (should not happen) are their own pieces
    lone = piece < 0
    piece[lone] = len(runs) + np.arange(int(lone.sum()))
    anchor = np.zeros(pos.size)
    for k in np.unique(piece):
        sel = np.flatnonzero(piece == k)
        z = pos[sel]
        if z.size == 1:
            anchor[sel] = 0.5
            continue
        x0, x1 = z[0], z[-1]
        dx = np.abs((z - x0) / w - np.rint((z - x0) / w))
        dy = np.abs((x1 - z) / w - np.rint((x1 - z) / w))
        a = (dy < dx).astype(float)
        a[0], a[-1] = 0.0, 1.0
        anchor[sel] = a
    return Atoms(list(groups), pos, anchor, piece)


def _moved(at: Atoms, sol: Solution, dT: float, w: float, h: float,
           exact: bool = False) -> list[tuple[np.ndarray, float]]:
    """(window starts, position) of each atom at T + dT: moved with its anchor, each interval's trains extended or cut.

    On an interval [x0, x1] the X train is x0 + i w and the Y train x1 − i w, each as far
    as the other end (the structure theorem); when x1 − x0 grows past a multiple of w
    (P grows) each train gains an atom one window beyond its last, with that atom's
    windows shifted by w (on the shift-closed mesh x + w is a node of the same family),
    and when it shrinks the atoms past the other end are dropped.  With `exact`
    multipliers (the source is an exact KKT point), an atom within 2.5 h of a position of
    both trains is an X and a Y atom closer than the mesh separates (just after a change
    of P they share one run of windows): it moves both ways, its windows kept as they
    are and shifted by dT.  Why: one anchor moved half of the pair to the wrong place, and
    the corrector did not settle in 30 rounds from a point just past a change of P to the
    same point one turn later (T = 20.64022 → 21.64022 at 100 per turn); with both, 11
    linear solves.  Not from an interior-point solution: its thresholded windows of such a
    pair are not the pair's (T = 38.625 from IPOPT's point: the corrector settled from the
    trains' windows, not from those).
    """
    s = sol.window_start
    out = []
    gap = ATOM_GAP * h
    for k in np.unique(at.piece):
        sel = np.flatnonzero(at.piece == k)
        if sel.size == 1:
            i = sel[0]
            out.append((s[at.windows[i]] + at.anchor[i] * dT, float(at.position[i] + at.anchor[i] * dT)))
            continue
        z0 = at.position[sel]
        dx = np.abs((z0 - z0[0]) / w - np.rint((z0 - z0[0]) / w)) * w
        dy = np.abs((z0[-1] - z0) / w - np.rint((z0[-1] - z0) / w)) * w
        both = (dx <= gap) & (dy <= gap) & exact
        is_x = (at.anchor[sel] == 0.0) | both
        is_y = (at.anchor[sel] == 1.0) | both
        # (windows, position, anchor) of every moved copy
        items = [(s[at.windows[i]] + a * dT, float(z0[j] + a * dT), a)
                 for j, i in enumerate(sel) for a, on in ((0.0, is_x[j]), (1.0, is_y[j])) if on]
        X = [it for it in items if it[2] == 0.0]
        Y = [it for it in items if it[2] == 1.0]
        # the ends: the first X atom and the last Y atom (a Y atom can pass x0 when T shrinks)
        x0 = min(it[1] for it in X) if X else min(it[1] for it in items)
        x1 = max(it[1] for it in Y) if Y else max(it[1] for it in items)
        out += [(st, z) for st, z, a in items
                if not (a == 0.0 and z > x1 + gap) and not (a == 1.0 and z < x0 - gap)]
        if X:
            st, z, _ = max(X, key=lambda it: it[1])
            n = 1
            while z + n * w < x1 - gap:
                out.append((st + n * w, z + n * w))
                n += 1
        if Y:
            st, z, _ = min(Y, key=lambda it: it[1])
            n = 1
            while z - n * w > x0 + gap:
                out.append((st - n * w, z - n * w))
                n += 1
    return out


def map_active(previous: Solution, problem: Problem, before: Solution | None = None) -> np.ndarray:
    """The previous active windows on the new mesh (bool, one per window of `problem`).

    Each atom of `previous` (:func:`atoms_of`) moves with its anchor: an X atom's windows
    keep their start x (on the shift-closed mesh the same node k h of family A), a Y
    atom's keep T − x (family B, same index), a single point's move by ΔT/2; an interval
    whose length passes a multiple of the window gains or loses atoms at the ends of its
    trains (:func:`_moved`); each start lands on the nearest window start of the new mesh.
    With `before` (the point before `previous`), when neither step changes the number of
    atoms, each atom's drift beyond its anchor's motion over the last step is
    extrapolated (a secant).
    """
    mesh = problem.mesh
    M = problem.windows.shape[0]
    out = np.zeros(M, bool)
    at = atoms_of(previous, previous_active(previous))
    if not at.windows or M == 0:
        return out
    T, Tp = mesh.T, domain_length(previous)
    moved = _moved(at, previous, T - Tp, mesh.window, mesh.h, exact=_exact_multipliers(previous))
    if before is not None and domain_length(before) != Tp and len(moved) == len(at.windows):
        bt = atoms_of(before, previous_active(before))
        if len(bt.windows) == len(at.windows):
            drift = (at.position - at.anchor * (Tp - domain_length(before))) - bt.position
            if np.all(np.abs(drift) < 0.1):
                r = (T - Tp) / (Tp - domain_length(before))
                moved = [(m + d * r, z + d * r) for (m, z), d in zip(moved, drift)]
    return _place(moved, problem, coarse=previous.per_turn != mesh.per_turn)


def _place(moved: list, problem: Problem, coarse: bool = False) -> np.ndarray:
    """The windows of `problem` nearest each moved atom's window starts (bool, one per window).

    `moved` holds (window starts, position) per atom; from another resolution (`coarse`) each
    atom goes to the two windows around its position.
    """
    mesh = problem.mesh
    M = problem.windows.shape[0]
    out = np.zeros(M, bool)
    starts = mesh.x[problem.windows[:, 0]]
    for target, z in moved:
        # each old window onto the nearest new one
        j = np.clip(np.searchsorted(starts, target), 1, max(M - 1, 1))
        j = np.where(np.abs(starts[j - 1] - target) <= np.abs(starts[np.minimum(j, M - 1)] - target), j - 1, j)
        j = np.unique(j[(target >= starts[0] - mesh.h) & (target <= starts[-1] + mesh.h)])
        if j.size == 1 or coarse or (j.size and not starts[j].min() <= z <= starts[j].max()):
            # one window, or windows that do not bracket the atom (two old windows landed on one
            # new one, from a mesh whose node families interleave differently): the two around it
            k = int(np.clip(np.searchsorted(starts, z) - 1, 0, M - 2))
            j = np.array([k, k + 1])
        out[j] = True
    return out


def stretch_active(previous: Solution, problem: Problem) -> np.ndarray:
    """The active windows of `previous` on a rod longer by whole windows (bool, one per window of `problem`).

    The left half of the previous rod keeps x, the right half keeps T − x, and the gap
    between them is filled with copies, whole windows apart, of the atoms of the central
    window: inside a long contact interval the active set is periodic (an X atom at
    x0 + i, a Y atom at x1 − i), while near each end it depends on the distance to that
    end.  Why not :func:`map_active`: it extends each train by copies of its last atom,
    which sits next to the other end and carries that end's offsets (T = 200 → 400 at 100
    per turn: every atom of the new middle on one wrong window, 76 linear solves; 52 from
    this start, the remaining changes all within 30 turns of the ends).

    Raises
    ------
    ValueError
        When the lengths differ by something else than a positive whole number of windows.
    """
    mesh = problem.mesh
    w, Tp = mesh.window, domain_length(previous)
    dT = mesh.T - Tp
    m = int(round(dT / w))
    if m < 1 or abs(dT - m * w) > 1e-9 * max(1.0, mesh.T):
        raise ValueError(f"stretch_active: the rod must grow by whole windows, got T = {Tp!r} → {mesh.T!r}")
    at = atoms_of(previous, previous_active(previous))
    s = previous.window_start
    mid = 0.5 * Tp
    moved = []
    for g, z in zip(at.windows, at.position):
        shift = 0.0 if z <= mid else dT
        moved.append((s[g] + shift, float(z + shift)))
        if mid - w < z <= mid:
            moved += [(s[g] + k * w, float(z + k * w)) for k in range(1, m + 1)]
    return _place(moved, problem)
