"""Shift-closed grids on [0, T]: every window [x_i, x_i + w] starts and ends on a node.

The grid is the union of {k h} and {T - k h} with h = w / n, n = round(per_turn * w).
Both families are closed under the shift by w = n h (index +n), so a window that
starts on a node ends on one, whatever T is; the union is also mirror symmetric
(x -> T - x maps one family onto the other).  Window pairs are found by index
arithmetic, never by comparing floats, so they are exact by construction.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

__all__ = ["Mesh", "make_mesh", "lattice_mesh", "lattice_arcs", "primitive", "window_integrals", "window_matrix", "gauss2", "MERGE_TOL"]

#: Nodes of the two families closer than MERGE_TOL * h are one node, placed midway.
#: This happens only for T within MERGE_TOL * h of a multiple of h, and there every
#: twin pair is offset by the same δ, so a window between two merged nodes stays exact;
#: only the windows that start at 0 or end at T are off, by at most δ ≤ MERGE_TOL * h
#: (``Mesh.window_slack``).  Keeping such a cell instead puts two window rows δ
#: apart, nearly dependent: IPOPT then stalls at its "acceptable" level for δ ≲ 1e-5 h.
MERGE_TOL = 1e-3


@dataclass(frozen=True)
class Mesh:
    """Nodes and window pairs.

    Attributes
    ----------
    x : ndarray, shape (N,)
        Strictly increasing nodes, x[0] = 0, x[-1] = T.
    pairs : ndarray of int, shape (M, 2)
        Window (i, j) with x[j] = x[i] + window, sorted by i.
    T, window, h : float
        Domain length, window length, nominal spacing.
    per_turn : int
        The requested nodes per unit of x.
    lattice : tuple or None
        Of a mesh built by :func:`lattice_mesh`: (special residues, cells per arc), from which
        ``lattice_mesh(T, per_turn, residues, window, counts)`` builds it again (a solution file
        stores them); None for the uniform mesh of :func:`make_mesh`.
    """

    x: np.ndarray
    pairs: np.ndarray
    T: float
    window: float
    h: float
    per_turn: int
    lattice: tuple | None = field(default=None, compare=False, repr=False)

    @property
    def n(self) -> int:
        """Number of nodes."""
        return self.x.size

    @property
    def cells(self) -> np.ndarray:
        """Cell lengths x[k+1] - x[k]."""
        return np.diff(self.x)

    @property
    def window_slack(self) -> float:
        """Largest ``abs(x[j] - x[i] - window)`` over the window pairs: 0 up to rounding, unless
        T lies within :data:`MERGE_TOL` · h of a multiple of h and twin nodes were merged."""
        if self.pairs.shape[0] == 0:
            return 0.0
        return float(np.abs(self.x[self.pairs[:, 1]] - self.x[self.pairs[:, 0]] - self.window).max())

    def is_symmetric(self, rtol: float = 1e-12) -> bool:
        """Whether x -> T - x maps the node set onto itself."""
        return bool(np.allclose(self.x + self.x[::-1], self.T, rtol=0, atol=rtol * max(1.0, self.T)))


def primitive(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """ζ(x_k) = ∫_0^{x_k} u for piecewise-linear u (the trapezoid rule is exact)."""
    return np.concatenate([[0.0], np.cumsum(np.diff(x) * 0.5 * (u[1:] + u[:-1]))])


def window_integrals(x: np.ndarray, u: np.ndarray, pairs: np.ndarray, zeta: np.ndarray | None = None) -> np.ndarray:
    """B(u)(x_i) = ζ_j − ζ_i for the window pairs (i, j); `zeta` if already known (else from u)."""
    zeta = primitive(x, u) if zeta is None else zeta
    return zeta[pairs[:, 1]] - zeta[pairs[:, 0]]


#: Two-point Gauss nodes sit at the cell midpoint ± h/(2√3).
_GAUSS = 0.5 / np.sqrt(3.0)


def gauss2(f, ul, ur, h):
    """∫ f(u) over a cell of length h with u linear from ul to ur, by two-point Gauss.

    Elementwise on NumPy arrays and CasADi symbols alike; exact for f quadratic.
    """
    du, um = ur - ul, 0.5 * (ul + ur)
    return 0.5 * h * (f(um - _GAUSS * du) + f(um + _GAUSS * du))


def window_matrix(x: np.ndarray, pairs: np.ndarray) -> sp.csr_matrix:
    """Sparse W with W u = B(u) for the window pairs (i, j): the trapezoid weights over [x_i, x_j]."""
    h = np.diff(x)
    lengths = pairs[:, 1] - pairs[:, 0]                 # cells per window
    row = np.repeat(np.arange(len(pairs)), lengths)
    cell = np.repeat(pairs[:, 0], lengths) + (np.arange(lengths.sum()) - np.repeat(np.cumsum(lengths) - lengths,
                                                                                 lengths))
    # each cell m of a window adds h_m/2 to nodes m and m + 1 (duplicates are summed)
    return sp.csr_matrix((np.tile(0.5 * h[cell], 2), (np.tile(row, 2), np.concatenate([cell, cell + 1]))),
                         shape=(len(pairs), x.size))


def make_mesh(T: float, per_turn: int, window: float = 1.0) -> Mesh:
    """Build the shift-closed grid.

    Parameters
    ----------
    T : float
        Domain length, > 0.  For T < window there are no windows.
    per_turn : int
        Nodes per unit of x (one turn of the cylinder is x -> x + 1), ≥ 2.
    window : float
        Window length (default 1, one turn).

    Returns
    -------
    Mesh

    Examples
    --------
    >>> m = make_mesh(4.91635, 100)
    >>> bool(np.all(np.abs(m.x[m.pairs[:, 1]] - m.x[m.pairs[:, 0]] - 1) < 1e-12))
    True
    """
    if not (np.isfinite(T) and T > 0):
        raise ValueError(f"domain.T: must be a finite number > 0, got {T!r}")
    if not (np.isfinite(window) and window > 0):
        raise ValueError(f"constraint.window: must be a finite number > 0, got {window!r}")
    if int(per_turn) != per_turn or per_turn < 2:
        raise ValueError(f"mesh.per_turn: must be an integer >= 2, got {per_turn!r}")
    n = max(1, int(round(per_turn * window)))
    h = window / n
    K = int(np.floor(T / h * (1 + 1e-14)))
    k = np.arange(K + 1)
    left = k * h                      # family A: k h
    right = T - k * h                 # family B: T - k h
    left = left[left <= T]
    right = right[right >= 0]
    # Label each node (family, k), sort all, merge twins.
    vals = np.concatenate([left, right])
    fam = np.concatenate([np.zeros(left.size, int), np.ones(right.size, int)])
    kk = np.concatenate([np.arange(left.size), np.arange(right.size)])
    order = np.argsort(vals, kind="stable")
    vals, fam, kk = vals[order], fam[order], kk[order]
    new = np.ones(vals.size, bool)
    new[1:] = np.diff(vals) > MERGE_TOL * h
    node_of = np.cumsum(new) - 1       # merged node id of each labelled point
    x = vals[new].copy()
    x[0], x[-1] = 0.0, T
    # The mirror partner of a B node is an A node: snap B values to T - (A value)
    # so the mesh is symmetric to the last bit.
    idA = np.full(left.size, -1)
    idB = np.full(right.size, -1)
    idA[kk[fam == 0]] = node_of[fam == 0]
    idB[kk[fam == 1]] = node_of[fam == 1]
    # Windows: A node k -> A node k + n; B node k -> B node k - n (T - kh + w = T - (k-n)h).
    pa = np.arange(left.size - n) if left.size > n else np.arange(0)
    pb = np.arange(n, right.size) if right.size > n else np.arange(0)
    pairs = np.concatenate([np.stack([idA[pa], idA[pa + n]], 1),
                            np.stack([idB[pb], idB[pb - n]], 1)]).reshape(-1, 2)
    # twins give the same window twice: drop repeats, rows sorted as np.unique(axis=0) sorts
    # them (a single int64 key per row: 20× faster than the row-wise unique)
    key = np.unique(pairs[:, 0].astype(np.int64) * (x.size + 1) + pairs[:, 1])
    pairs = np.stack([key // (x.size + 1), key % (x.size + 1)], 1)
    x = 0.5 * (x + (T - x[::-1]))     # exact mirror symmetry of the stored values
    return Mesh(x=x, pairs=pairs.astype(np.int64), T=float(T), window=float(window), h=h,
                per_turn=int(per_turn))


def lattice_arcs(T: float, residues, window: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The special residues of :func:`lattice_mesh` (sorted, from 0) and the arcs between them."""
    w = float(window)
    special = np.concatenate([[0.0, np.mod(T, w)], np.mod(np.asarray(residues, float), w)])
    special = np.where(special > w * (1 - 1e-15), 0.0, special)
    special = np.unique(special)
    special = special[np.concatenate([[True], np.diff(special) > 1e-13 * w])]
    return special, np.diff(np.concatenate([special, [w]]))


def lattice_mesh(T: float, per_turn: int, residues, window: float = 1.0,
                 counts: tuple | None = None) -> tuple[Mesh, tuple]:
    """A shift-closed grid through given shift chains: the mesh of the structure-fitted discretization.

    Every node lies on a chain r + j·w (j = 0, 1, …) with a residue r ∈ [0, w).  The
    residues are the *special* ones, 0 (node 0), T mod w (node T) and the given `residues`
    (the atoms' lattices), and between each two consecutive special residues on the circle
    [0, w) the arc is divided evenly into ``counts[k]`` cells (default: the nearest integer to
    arc / h, at least 1).  Window pairs link (r, j) to (r, j + 1), so every window is exact by
    construction, and with the counts held fixed the nodes depend smoothly (piecewise
    linearly) on T and on the residues, with no node appearing or vanishing.

    Parameters
    ----------
    T : float
    per_turn : int
        Nominal nodes per unit of x.
    residues : sequence of float
        Chains that must be in the mesh (taken mod w).
    window : float
    counts : tuple of int, optional
        Cells per arc, in the order of the sorted special residues starting at 0 (as returned).

    Returns
    -------
    (Mesh, counts)
        ``Mesh.h`` is the nominal w / n (cells lie within a factor of about 1.5 of it unless two
        special residues are closer than h); `counts` as used.
    """
    w = float(window)
    n = max(1, int(round(per_turn * w)))
    h = w / n
    special, arcs = lattice_arcs(T, residues, w)
    if counts is None:
        counts = tuple(int(max(1, round(a / h))) for a in arcs)
    if len(counts) != arcs.size:
        raise ValueError(f"lattice_mesh: {len(counts)} counts for {arcs.size} arcs")
    res = np.concatenate([s + a * np.arange(m) / m for s, a, m in zip(special, arcs, counts)])
    # nodes r + j w in [0, T]; T itself is the chain of residue T mod w
    jmax = np.floor((T - res) / w + 1e-12).astype(int)
    rid = np.repeat(np.arange(res.size), jmax + 1)
    j = np.concatenate([np.arange(m + 1) for m in jmax])
    x = res[rid] + j * w
    order = np.argsort(x, kind="stable")
    x, rid, j = x[order], rid[order], j[order]
    x[0], x[-1] = 0.0, float(T)
    if not np.all(np.diff(x) > 0):
        raise ValueError("lattice_mesh: two chains coincide (special residues closer than rounding)")
    # pair (r, j) -> (r, j + 1): the node ids of each chain are consecutive in j
    key = rid.astype(np.int64) * (int(jmax.max()) + 2) + j
    pos = np.argsort(key)
    k_sorted = key[pos]
    nxt = np.searchsorted(k_sorted, key + 1)
    ok = (nxt < k_sorted.size) & (k_sorted[np.minimum(nxt, k_sorted.size - 1)] == key + 1)
    i = np.flatnonzero(ok)
    pairs = np.stack([i, pos[nxt[ok]]], 1)
    pairs = pairs[np.argsort(pairs[:, 0])]
    lattice = (tuple(float(r) for r in special), tuple(int(m) for m in counts))
    return Mesh(x=x, pairs=pairs.astype(np.int64), T=float(T), window=w, h=h, per_turn=int(per_turn),
                lattice=lattice), tuple(counts)
