"""KKT residuals of the discrete problem and the polish that recovers its exact multipliers.

Why a polish.  IPOPT is an interior-point method: at its last iterate every
nearly active window keeps B_i λ_i ≈ μ.  On a contact interval the windows
between the atoms of f are nearly active (the exact discrete B_i there is zero to
rounding), so the iterate carries a spread-out tail of small multipliers with
B_i ≈ √μ, and on long intervals worse: the discrete problem barely tells one
multiplier pattern from another in the middle of an interval (T = 100, 100 per turn:
taking a window of weight 1.8e-3 out moves the multipliers by 3e-3 along the whole
interval and B by 1e-8), so IPOPT's atoms there are smeared over tens of h (T = 1000:
weights off by 1 %, peaks 4 h from the atoms, spurious peaks).  The exact discrete
active set is small: two or three windows per atom (a Dirac between two nodes splits
over the windows next to it), plus light "shadows" near the ends of long intervals.
Newton's method on "min F_h subject to the windows of 𝒜 closed" gives the exact
discrete minimizer and its multipliers if 𝒜 is right; active-set steps correct 𝒜
(:func:`polish`).  Because of the weakly determined modes the polish works to a
residual below the solver's (:attr:`Tolerances.polish_exact`): a looser one left the
lightest atoms of long intervals wrong.

The start copies the atoms of the first and last turn of each contact interval along
the shift chains (windows one window length apart, the same two nodes of each turn
on a shift-closed mesh), where IPOPT's atoms are sharp; the active-set steps add
windows along whole chains in one round, so the number of rounds stops growing with
the length of the interval (100 per turn: 0 up to T = 60, 3 at T = 100, 10–19 from T = 150
to 1000; 50 per turn: 5–22 for T = 50 … 500), each round one LU of a saddle system
banded one turn wide, O(N) (T = 1000: 0.18 s of 0.27 s per round).

Do not start from "all windows with B_i below a tolerance": closing every window
of a contact interval excites an alternating multiplier mode that only the ends
of the interval control, and the active-set steps then cycle (measured).

Lagrangian convention (CasADi's): L = F + yᵀ g with g = A w; the contact force of
a window ``ζ_j − ζ_i ≥ 0`` is f = −y ≥ 0.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.linalg as sla
import scipy.sparse.linalg as spla

from .contact import ATOM_GAP, contact_intervals, window_g
from .mesh import primitive, window_integrals, window_matrix
from .tolerances import Tolerances
from .transcribe import (Problem, Transcription, cell_derivatives, cell_derivatives_family,
                         cell_parameter_derivatives, transcribe)

__all__ = ["KKTPoint", "SecondOrder", "energy_derivatives", "energy_parameter_derivatives", "kkt_residual", "nullspace_smallest", "polish",
           "second_order"]


@dataclass(frozen=True)
class KKTPoint:
    """A polished KKT point.

    Attributes
    ----------
    u : ndarray (N,)
    force : ndarray (M,)
        Exact multipliers of the discrete problem on the final active set (0 elsewhere).
    active : ndarray of bool (M,)
    residual_before, residual_after : dict
        :func:`kkt_residual` of the input and of the polished point.
    converged : bool
    iterations : int
        Newton iterations in total (one per round for a quadratic energy).
    active_set_changes : list of (added, dropped)
        One entry per active-set round of the polish (its length is the number of rounds).
    """

    u: np.ndarray
    force: np.ndarray
    active: np.ndarray
    residual_before: dict
    residual_after: dict
    converged: bool
    iterations: int
    active_set_changes: list = field(default_factory=list)


#: Mapped cell-derivative functions by (model, cells), each with a CasADi buffer bound to
#: NumPy arrays: building the map costs more than evaluating it (T = 100, 100 per turn:
#: 0.72 s of 6.1 s of a polish went into map()), and DM → NumPy conversion costs more than
#: the evaluation (T = 200: 0.036 s per call through DM, 0.009 s through the buffer).
_MAPPED: dict = {}


def cached_per_model(cache: dict, model, n_cells: int, build):
    """``build()`` for (model, n_cells), kept in `cache` (at most 16 entries).

    The model is held with its value, so a new model that reuses a freed one's ``id`` is not
    taken for it.
    """
    key = (id(model), n_cells)
    hit = cache.get(key)
    if hit is None or hit[0] is not model:
        if len(cache) > 16:
            cache.clear()
        hit = cache[key] = (model, build())
    return hit[1]


def _buffered(fn, n_cells: int) -> tuple:
    """(fn, buf, run, ins, outs): `fn` evaluated in place on NumPy arrays through a CasADi buffer."""
    buf, run = fn.buffer()
    ins = [np.empty(fn.nnz_in(i)) for i in range(fn.n_in())]
    outs = [np.empty(fn.size1_out(i) * fn.size2_out(i)) for i in range(fn.n_out())]
    for i, a in enumerate(ins):
        buf.set_arg(i, memoryview(a))
    for i, a in enumerate(outs):
        buf.set_res(i, memoryview(a))
    return fn, buf, run, ins, outs


#: Mapped cell-derivative functions of a model family by (family, cells), the parameters an
#: input shared by all cells: a continuation in a parameter makes a model per value, and
#: building the functions per model cost more than all else in a step.
_MAPPED_FAMILY: dict = {}


def _family_cells(family, n_cells: int, with_p: bool = False) -> tuple:
    key = (family.key, n_cells, with_p)
    hit = _MAPPED_FAMILY.get(key)
    if hit is None:
        if len(_MAPPED_FAMILY) > 16:
            _MAPPED_FAMILY.clear()
        cell = _family_cell(family, with_p)
        hit = _MAPPED_FAMILY[key] = (family,) + _buffered(cell.map("cells", "serial", n_cells, [3], []), n_cells)
    return hit


#: The (unmapped) cell function of each family: a sweep or a continuation in T has a new number
#: of cells at every point, and only the map needs building for it.
_FAMILY_CELL: dict = {}


def _family_cell(family, with_p: bool):
    key = (family.key, with_p)
    fn = _FAMILY_CELL.get(key)
    if fn is None:
        if len(_FAMILY_CELL) > 64:
            _FAMILY_CELL.clear()
        fn = _FAMILY_CELL[key] = (cell_parameter_derivatives if with_p else cell_derivatives_family)(family)
    return fn


def _mapped_cells(model, n_cells: int, with_p: bool = False):
    if model.family is not None:
        return _family_cells(model.family, n_cells, with_p)
    return (model,) + cached_per_model(_MAPPED, model, n_cells,
                                       lambda: _buffered(cell_derivatives(model).map(n_cells), n_cells))


def _cells(problem: Problem, u: np.ndarray, with_p: bool = False):
    n = problem.mesh.n - 1
    model = problem.model
    _, _, _, run, ins, outs = _mapped_cells(model, n, with_p)
    for a, v in zip(ins, (u[:-1], u[1:], problem.mesh.cells)):
        np.copyto(a, v)
    if model.family is not None:
        ins[3][:] = model.family.values(model)
    run()
    # CasADi is column-major: a 2 × n output is n rows of 2 in the flat buffer
    return tuple([outs[0].copy()] + [o.reshape(n, -1).T.copy() for o in outs[1:]])


def energy_derivatives(problem: Problem, u: np.ndarray) -> tuple[float, np.ndarray, sp.csr_matrix]:
    """Discrete energy F_h(u), its gradient and (tridiagonal) Hessian in the nodal values."""
    u = np.asarray(u, float)
    # the last few results, for the same model, mesh and u: the analysis of one point asks for
    # them three or four times (its KKT residual, the certificate, the contact measures)
    key = (id(problem.model), id(problem.mesh), u.tobytes())
    hit = _LAST.get(key)
    if hit is not None and hit[0] is problem.model and hit[1] is problem.mesh:
        e, g, H = hit[2]
        return e, g.copy(), H.copy()
    out = _assemble(problem.mesh.n, _cells(problem, u))
    if len(_LAST) >= 4:
        _LAST.pop(next(iter(_LAST)))
    _LAST[key] = (problem.model, problem.mesh, (out[0], out[1].copy(), out[2].copy()))
    return out


_LAST: dict = {}


def energy_parameter_derivatives(problem: Problem, u: np.ndarray):
    """:func:`energy_derivatives` and the gradient's derivative in the model's parameters.

    Returns (F_h, ∇F_h, Hessian, ∂∇F_h/∂p) with the last an (N, k) array, column j the
    derivative in ``problem.model.family.names[j]``; it is None for a model without a
    :class:`~rodopt.models.ModelFamily` (the derivative is then the caller's, by differences).
    """
    u = np.asarray(u, float)
    if problem.model.family is None:
        return energy_derivatives(problem, u) + (None,)
    out = _cells(problem, u, True)
    N, k = problem.mesh.n, len(problem.model.family.names)
    gp = np.zeros((N, k))
    # per cell, column-major 2 × k: rows (u_k, u_{k+1}) of each parameter's column
    G = out[3].reshape(k, 2, -1) if k else np.zeros((0, 2, N - 1))
    gp[:-1] += G[:, 0].T
    gp[1:] += G[:, 1].T
    return _assemble(N, out[:3]) + (gp,)


def _assemble(N: int, cells: tuple):
    e, g, H = cells
    grad = np.zeros(N)
    grad[:-1] += g[0]
    grad[1:] += g[1]
    # the tridiagonal CSR filled in place (its pattern kept per N): assembling it through COO
    # cost more than evaluating the cells in a continuation step
    indices, indptr = _tridiagonal_pattern(N)
    data = np.empty((N, 3))
    data[1:, 0] = H[1]                      # (k + 1, k)
    data[:, 1] = 0.0
    data[:-1, 1] += H[0]                    # (k, k)
    data[1:, 1] += H[3]                     # (k + 1, k + 1)
    data[:-1, 2] = H[2]                     # (k, k + 1)
    hess = sp.csr_matrix((data.ravel()[1:-1], indices, indptr), shape=(N, N))
    return float(e.sum()), grad, hess


_PATTERNS: dict = {}


def _tridiagonal_pattern(N: int) -> tuple[np.ndarray, np.ndarray]:
    """(indices, indptr) of an N × N tridiagonal CSR matrix, rows in column order."""
    hit = _PATTERNS.get(N)
    if hit is None:
        if len(_PATTERNS) > 64:
            _PATTERNS.clear()
        cols = (np.arange(N)[:, None] + np.arange(-1, 2)[None, :]).ravel()[1:-1].astype(np.int32)
        indptr = np.concatenate([[0], np.arange(1, N + 1) * 3 - 1]).astype(np.int32)
        indptr[-1] = cols.size
        hit = _PATTERNS[N] = (cols, indptr)
        for a in hit:
            a.setflags(write=False)
    return hit


def _free_nodes(problem: Problem, u: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    lo, hi = problem.bounds
    free = np.ones(problem.mesh.n, bool)
    free[[0, -1]] = False
    free &= (u > lo + eps) & (u < hi - eps)
    return free


def kkt_residual(problem: Problem, u: np.ndarray, force: np.ndarray, grad: np.ndarray | None = None) -> dict:
    """Infinity norms of the KKT conditions of the discrete problem at (u, f).

    ``stationarity``: ∂F_h/∂u_k − (h_{k−1} g_{k−1} + h_k g_k)/2 at the free nodes (the
    discrete Euler–Lagrange equation N_h(u) = g); ``primal``: max(−B_i, 0) (or ``|B_i|`` for
    equality windows); ``dual``: max(−f_i, 0) (inequality windows only);
    ``complementarity``: max ``|f_i B_i|``; ``max``: the largest of the four.  `grad`, if
    given, is ∂F_h/∂u at `u` (else evaluated).
    """
    u = np.asarray(u, float)
    h = problem.mesh.cells
    if grad is None:
        _, grad, _ = energy_derivatives(problem, u)
    gc = window_g(problem.mesh.n, problem.windows, force)
    r = grad.copy()
    r[1:-1] -= 0.5 * (h[:-1] * gc[:-1] + h[1:] * gc[1:])
    free = _free_nodes(problem, u)
    B = window_integrals(problem.mesh.x, u, problem.windows)
    eq = problem.kind == "="
    out = {
        "stationarity": float(np.abs(r[free]).max()) if free.any() else 0.0,
        "primal": float((np.abs(B) if eq else np.maximum(-B, 0)).max()) if B.size else 0.0,
        "dual": 0.0 if eq or not B.size else float(np.maximum(-force, 0).max()),
        "complementarity": 0.0 if eq or not B.size else float(np.abs(force * B).max()),
    }
    # stationarity is a density (per unit x): compare it per cell, like the others
    out["stationarity"] /= float(h.mean()) if h.size else 1.0
    out["max"] = max(out.values())
    return out


class _Saddle:
    """The saddle systems of the polish: Newton on "min F_h s.t. the windows of an active set closed".

    Everything that does not depend on the active set is built once: the ζ recursion and
    fixed-node rows, and for a quadratic energy (:attr:`Model.quadratic`) the gradient and
    Hessian at the start, so that a round costs one assembly in the banded order and one
    LU (T = 200, 100 per turn: the CasADi cell derivatives had been 1.3 s of 8.4 s, the
    sparse reshuffles 0.7 s).
    """

    def __init__(self, tr: Transcription, u0: np.ndarray, fixed: np.ndarray):
        p = tr.problem
        self.tr, self.problem = tr, p
        N, n_v = p.mesh.n, tr.n_v
        self.N, self.n_v, self.n_w = N, n_v, n_v + N
        self.P = sp.csr_matrix((np.ones(N), (np.arange(N), tr.u_index)), shape=(N, n_v))   # u = P v
        self.rec = tr.A[np.arange(N)[tr.rows["zeta"]]][:, : self.n_w].tocoo()
        self.win = tr.A[tr.window_rows][:, : self.n_w].tocsr()
        self.fix_v = np.unique(tr.u_index[fixed])
        nf = self.fix_v.size + 1
        self.fix = sp.coo_matrix((np.ones(nf), (np.arange(nf), np.concatenate([self.fix_v, [n_v]]))),
                                 shape=(nf, self.n_w))
        self.u0 = np.asarray(u0, float)
        self.w0 = tr.pack(self.u0)[: self.n_w]
        self.quadratic = bool(getattr(p.model, "quadratic", False))
        if self.quadratic:
            _, self.g0, self.H0 = energy_derivatives(p, self.u0)
            self.Hw = self._hess_w(self.H0)

    def _hess_w(self, hess_u: sp.spmatrix) -> sp.coo_matrix:
        Hv = (self.P.T @ hess_u @ self.P).tocoo()
        return sp.coo_matrix((Hv.data, (Hv.row, Hv.col)), shape=(self.n_w, self.n_w))

    def grad_u(self, u: np.ndarray) -> np.ndarray:
        """∂F_h/∂u at `u` (exact from the start's derivatives for a quadratic energy)."""
        if self.quadratic:
            return self.g0 + self.H0 @ (np.asarray(u, float) - self.u0)
        return energy_derivatives(self.problem, u)[1]

    def solve(self, active: np.ndarray, u_start: np.ndarray, max_iter: int = 30, tol: float = 1e-13):
        """Newton from `u_start`: u, the window multipliers y (CasADi sign) on `active`, iterations, converged."""
        tr, p, N, n_w = self.tr, self.problem, self.N, self.n_w
        win = self.win[np.flatnonzero(active)].tocoo()
        n_rec, n_win = self.rec.shape[0], win.shape[0]
        E = sp.coo_matrix((np.concatenate([self.rec.data, win.data, self.fix.data]),
                           (np.concatenate([self.rec.row, win.row + n_rec, self.fix.row + n_rec + n_win]),
                            np.concatenate([self.rec.col, win.col, self.fix.col]))),
                          shape=(n_rec + n_win + self.fix.shape[0], n_w)).tocsr()
        w = self.w0.copy() if u_start is self.u0 else tr.pack(u_start)[:n_w]
        target = np.concatenate([np.zeros(n_rec + n_win), w[self.fix_v], [0.0]])
        y = np.zeros(E.shape[0])
        perm = _banded_order(tr, active, self.fix_v, E.shape[0])
        iperm = None
        if perm is not None:
            iperm = np.empty_like(perm)
            iperm[perm] = np.arange(perm.size)
        Ec = E.tocoo()
        converged, prev, it = False, np.inf, 0
        for it in range(1, max_iter + 1):
            u = w[: self.n_v][tr.u_index]
            if self.quadratic:
                grad_u, Hw = self.grad_u(u), self.Hw
            else:
                _, grad_u, hess_u = energy_derivatives(p, u)
                Hw = self._hess_w(hess_u)
            grad = np.concatenate([self.P.T @ grad_u, np.zeros(N)])
            if it > 1 or not self.quadratic:
                res = np.concatenate([grad + E.T @ y, E @ w - target])
                size = float(np.abs(res).max())
                # Converged when the KKT residual reaches rounding level, or stops shrinking
                # once small (a QP is solved by the first step; later steps are rounding noise).
                if it > 1 and (size <= tol * max(1.0, float(np.abs(grad).max())) or (size > 0.5 * prev and size < 1e-8)):
                    converged = True
                    break
                prev = size
            n = n_w + E.shape[0]
            r = np.concatenate([Hw.row, Ec.col, n_w + Ec.row])
            c = np.concatenate([Hw.col, n_w + Ec.row, Ec.col])
            v = np.concatenate([Hw.data, Ec.data, Ec.data])
            rhs = -np.concatenate([grad, E @ w - target])
            if iperm is not None:
                K = sp.csc_matrix((v, (iperm[r], iperm[c])), shape=(n, n))
                sol = _lu_solve(K, rhs[perm])
                if sol is not None:
                    sol = sol[iperm]
            else:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", spla.MatrixRankWarning)
                    sol = spla.spsolve(sp.csc_matrix((v, (r, c)), shape=(n, n)), rhs)
            if sol is None or not np.all(np.isfinite(sol)):     # singular K: a dependent active set
                break
            w, y = w + sol[:n_w], sol[n_w:]
            if self.quadratic:                  # the step solves the QP (up to rounding)
                converged = True
                break
        u = w[: self.n_v][tr.u_index]
        return u, y[n_rec: n_rec + n_win], it, converged


def _lu_solve(K: sp.csc_matrix, rhs: np.ndarray) -> np.ndarray | None:
    """K⁻¹ rhs by SuperLU in the given (banded) order; None if K is singular."""
    try:
        return spla.splu(K, permc_spec="NATURAL").solve(rhs)
    except RuntimeError:                       # "Factor is exactly singular"
        return None


def _banded_order(tr: Transcription, active: np.ndarray, fix_v: np.ndarray, n_rows: int):
    """A permutation of the saddle system that orders unknowns and equations along x.

    Each u_k, ζ_k, recursion row (k, k+1), window row (i, j) (placed at j) and fixed-node
    row sits at its node, so K is banded with bandwidth ~ one turn and an LU in that order
    fills O(N · per_turn).  SuperLU's COLAMD fills faster than N on this saddle system:
    T = 200 / 500 at 100 per turn, 0.60 s / 20.4 s per factorization against 0.11 s / 0.40 s
    in this order (same u to 1e-11, residual 3e-16).  None for a symmetric reduction (its
    variables pair x with T − x, so no order along x is banded).
    """
    p = tr.problem
    N, n_v = p.mesh.n, tr.n_v
    if n_v != N:
        return None
    key = np.concatenate([np.arange(N, dtype=float), np.arange(N, dtype=float),     # u_k, ζ_k
                          np.arange(N - 1) + 0.5,                                    # recursion rows
                          p.windows[active, 1] + 0.25,                               # closed windows
                          fix_v + 0.1, [0.1]])                                      # fixed nodes, ζ_0
    if key.size != 2 * N + n_rows:
        return None
    return np.argsort(key, kind="stable")


#: Up to this many free nodes the second-order check is dense (null-space basis + eigh).
DENSE_MAX = 1500

#: IPOPT's multipliers carry an interior-point tail of about 1e-4 of the largest one around
#: every atom (true atoms ≳ 1e-2): a window with at least this fraction of the largest
#: multiplier is taken as part of an atom (used by :mod:`rodopt.corrector`'s start).
START_FRACTION = 1e-2

#: A local maximum of IPOPT's multipliers seeds an atom of the polish's start when it is at
#: least this fraction of the largest multiplier.  No prominence test: the lightest atom of
#: a family can be a shoulder of the interior-point tail (T = 500, 100 per turn: 3.2e-5
#: between valleys of 1.5e-5 and 2.9e-5, for an atom of weight 2e-3); a spurious seed only
#: costs a re-bracketing round.
PEAK_FRACTION = 1e-6

#: Half-width (in windows) of the multiplier mass whose mean places a seed.
PEAK_HALF = 3

#: Two seeds of the first and last turn of a contact interval lie on one shift chain when
#: their positions agree to this many h modulo the window (an atom sits between the same
#: two nodes of every turn; the light end's seed is off by up to 3.3 h at T = 1000).
CHAIN_MATCH = 5.0

#: An atom moves only when the first moment of its multipliers is more than this many h
#: beyond its windows (see :func:`rebracket`).
MOVE_MIN = 0.25

#: A run of active windows whose multiplier mass is at least this fraction of the heaviest
#: run's is an established atom: a violated window next to it makes the atom grow (with
#: the same window on every turn of the chain), next to a lighter run it does not (a light
#: run grown that way walks: one window added beside it, itself dropped, every round).
ESTABLISHED = 1e-3

#: A run of violated windows whose nearer end lies within this many h of an established atom
#: (but not next to it) seeds a shadow: that end enters, copied along its chain.  A run
#: farther from the atoms only adds its most violated window, alone: copied along its
#: chain it is mostly wrong (T = 500: 1000–4000 windows in and out per round for 15 rounds,
#: 26 rounds in all; 14 with this rule).  Shadows sit 4–12 h from their atoms (T = 500–1000,
#: 100 per turn; :data:`rodopt.contact.SATELLITE_MOMENT`).
SHADOW_REACH = 12.0


def window_entries(x: np.ndarray, pairs: np.ndarray):
    """(row, free node − 1, weight) of the window matrix over the free nodes, one entry per node.

    The same trapezoid weights as :func:`rodopt.mesh.window_matrix` without its duplicate
    entries and CSR conversion (at 8·10⁴ nodes those were a third of a factorization's time).
    """
    h = np.diff(x)
    L = pairs[:, 1] - pairs[:, 0] + 1                   # nodes per window
    row = np.repeat(np.arange(len(pairs)), L)
    node = np.repeat(pairs[:, 0], L) + (np.arange(L.sum()) - np.repeat(np.cumsum(L) - L, L))
    first, last = node == np.repeat(pairs[:, 0], L), node == np.repeat(pairs[:, 1], L)
    val = 0.5 * (np.where(first, 0.0, h[np.maximum(node - 1, 0)]) + np.where(last, 0.0, h[np.minimum(node, h.size - 1)]))
    free = (node > 0) & (node < x.size - 1)
    return row[free], node[free] - 1, val[free]


def window_runs(starts: np.ndarray, idx: np.ndarray, gap: float) -> list[np.ndarray]:
    """Split the sorted window indices `idx` where their starts are more than `gap` apart."""
    if idx.size == 0:
        return []
    return np.split(idx, np.flatnonzero(np.diff(starts[idx]) > gap) + 1)


def _bracket(starts: np.ndarray, c: float) -> list[int]:
    """The windows whose starts bracket `c` (a Dirac between two nodes sits on both), or the one at `c`."""
    j = int(np.searchsorted(starts, c))
    for i in (j - 1, j):
        if 0 <= i < starts.size and abs(starts[i] - c) <= 1e-6 * (starts[-1] - starts[0]) / max(starts.size, 1):
            return [i]
    return [i for i in (j - 1, j) if 0 <= i < starts.size]


def turn_maps(pairs: np.ndarray, n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """For each window the window one turn later and one turn earlier (−1 if none).

    Window (i, j) is followed by the window that starts at node j: on a shift-closed
    mesh that is the same family's window one window length on, found by index.
    """
    start_of = np.full(n_nodes, -1)
    start_of[pairs[:, 0]] = np.arange(len(pairs))
    nxt = start_of[pairs[:, 1]]
    prv = np.full(len(pairs), -1)
    ok = nxt >= 0
    prv[nxt[ok]] = np.flatnonzero(ok)
    return nxt, prv


def _peaks(starts: np.ndarray, force: np.ndarray) -> np.ndarray:
    """Local maxima of IPOPT's multipliers as rows (position, mass around it)."""
    f = np.asarray(force, float)
    if f.size == 0 or f.max() <= 0:
        return np.zeros((0, 2))
    fm = np.concatenate([[-np.inf], f, [-np.inf]])
    pk = np.flatnonzero((f > fm[:-2]) & (f >= fm[2:]) & (f > PEAK_FRACTION * f.max()))
    out = []
    for k in pk:
        a, b = max(0, k - PEAK_HALF), min(f.size - 1, k + PEAK_HALF)
        w = np.maximum(f[a:b + 1], 0)
        out.append((float(np.dot(starts[a:b + 1], w) / w.sum()), float(w.sum())))
    return np.array(out).reshape(-1, 2)


def _start_active_set(problem: Problem, u: np.ndarray, force: np.ndarray, tolerances: Tolerances) -> np.ndarray:
    """The polish's first active set: two windows around each atom, copied along the shift chains.

    IPOPT's multipliers are sharp near the ends of a contact interval and smeared in its
    middle (T = 1000, 100 per turn: the mass around an atom centred up to 4.4 h off it,
    atoms of 1e-3 of the largest without a peak, spurious peaks), because there the
    discrete problem barely tells one multiplier pattern from another.  The discrete
    solution repeats with the window on a contact interval (every atom sits between the same
    two nodes of each turn: the mesh is shift-closed), so the seeds of the first and of the
    last turn are copied along the chains of windows one window length apart.  A seed of
    the first turn and one of the last on the same chain are one family: the heavier seed
    (the better resolved) is copied over the whole interval; a seed without a partner is
    copied to the middle.  This is a start only: the active-set steps correct it and the
    result is certified by its KKT residual.
    """
    mesh = problem.mesh
    pairs = problem.windows
    starts = mesh.x[pairs[:, 0]]
    h, w = mesh.h, mesh.window
    nxt, prv = turn_maps(pairs, mesh.n)
    active = np.zeros(pairs.shape[0], bool)
    if float(np.maximum(force, 0).sum()) <= tolerances.contact_mass:      # no contact
        return active
    B = window_integrals(mesh.x, u, pairs)
    pk = _peaks(starts, force)
    # seeds only where IPOPT's windows are nearly closed (a multiplier of μ/B elsewhere)
    pk = pk[[bool(np.all(B[_bracket(starts, c)] <= tolerances.contact)) for c in pk[:, 0]]] if pk.size else pk
    if pk.shape[0] == 0:
        return active
    intervals = contact_intervals(starts, B, tolerances.run_gap, tolerances.contact)

    def copy(c, step, lo, hi):
        for j in _bracket(starts, c):
            k = j
            while k >= 0 and lo <= starts[k] <= hi:
                active[k] = True
                k = step[k]

    inside_any = np.zeros(pk.shape[0], bool)
    for a, b in intervals:
        sel = (pk[:, 0] >= a - ATOM_GAP * h) & (pk[:, 0] <= b + ATOM_GAP * h)
        inside_any |= sel
        seeds = pk[sel]
        if b - a <= 2 * w:
            for c in seeds[:, 0]:
                active[_bracket(starts, c)] = True
            continue
        lo, hi = a - ATOM_GAP * h, b + ATOM_GAP * h
        first = seeds[seeds[:, 0] < a + w - ATOM_GAP * h]
        last = seeds[seeds[:, 0] > b - w + ATOM_GAP * h]
        used = np.zeros(len(last), bool)
        for cl, ml in first:
            d = np.abs((last[:, 0] - cl + 0.5 * w) % w - 0.5 * w) if len(last) else np.zeros(0)
            d[used] = np.inf
            q = int(np.argmin(d)) if d.size else -1
            if q >= 0 and d[q] <= CHAIN_MATCH * h:
                used[q] = True
                c = cl if ml >= last[q, 1] else last[q, 0]
                copy(c, nxt, lo, hi)
                copy(c, prv, lo, hi)
            else:
                copy(cl, nxt, lo, hi)
        for (cr, _), u_ in zip(last, used):
            if not u_:
                copy(cr, prv, lo, hi)
    for c in pk[~inside_any, 0]:                    # isolated points of contact
        active[_bracket(starts, c)] = True
    return active


def rebracket(starts: np.ndarray, f: np.ndarray, run: np.ndarray, eps_f: float, h: float,
               new: np.ndarray) -> bool:
    """Drop the negative windows of an atom; if its first moment left the run, move it there.

    The first moment of a run's multipliers (negative ones included) is where the Newton
    solution wants the atom: with weights (−a, b) on windows k, k + 1 it lies beyond k + 1,
    and the atom moves to the two windows around it.  A moment less than MOVE_MIN · h
    beyond the run is an atom on a node with a slightly negative neighbour: it only loses
    the negative window (moved, it would swing between the node's two sides).  Returns
    whether the atom moved.
    """
    new[run[f[run] < -eps_f]] = False
    m = float(f[run].sum())
    if m <= eps_f:
        return False
    c = float(np.dot(starts[run], f[run]) / m)
    if starts[run[0]] - MOVE_MIN * h <= c <= starts[run[-1]] + MOVE_MIN * h:
        return False
    for i in _bracket(starts, c):
        new[i] = True
    return True


def polish(problem: Problem, u: np.ndarray, force: np.ndarray, tolerances: Tolerances,
           transcription: Transcription | None = None, max_rounds: int = 60) -> KKTPoint:
    """Exact multipliers of the discrete problem near the interior-point solution (u, force).

    Parameters
    ----------
    problem : Problem
    u, force : ndarray
        IPOPT's solution and window multipliers.
    tolerances : Tolerances
        The polish accepts windows violated by at most ``tolerances.polish_exact`` and
        multipliers negative by at most ``tolerances.polish_exact_multiplier(max f)``, so
        its KKT residual ends below the solver's (0.1·tol against the interior point's μ).
    transcription : Transcription, optional
        Reused if given.
    max_rounds : int
        Active-set rounds (one Newton solve each) of the two phases together.

    Returns
    -------
    KKTPoint
        ``converged`` is False if Newton or the active-set iteration did not settle; the
        best polished point is returned if its KKT residual is below the input's, else the
        input unchanged with its residual.

    Notes
    -----
    The start (:func:`_start_active_set`) puts two windows around each atom and copies
    them along the shift chains of each contact interval.  Phase one only re-brackets
    atoms whose multipliers came out negative (:func:`rebracket`), until none is or an
    active set repeats.  Phase two also adds windows, so that the start's missing
    windows come in a few rounds: near a contact interval's ends the discrete solution
    has a third window beside many atoms and light "shadow" atoms 5–12 h from them
    (T = 500–1000 at 100 per turn), and in the middle of the interval its windows repeat
    turn by turn with weights linear along the chain, while B there is zero to rounding
    whatever the weights (from 10⁻⁷ in the first turn after a light atom to 10⁻¹⁴ three
    turns in), so a window added at an end must be copied along its chain in the same
    round, or the change crawls inward one turn per round (measured: 150 rounds at
    T = 1000).  Per round: windows with a negative multiplier leave (atoms re-bracketed);
    of each run of violated windows next to an established atom (:data:`ESTABLISHED`)
    the window next to it enters, at most one per atom and round, with the same window on
    every turn of the chain while that one is inactive, nearly closed (B below the
    tolerance) and next to an established atom on the same side; of each run of violated
    windows within :data:`SHADOW_REACH` of an atom the end nearest to it enters (a
    shadow), copied along its chain while nearly closed; of a run farther from the atoms
    only the most violated window.  Windows just outside a contact interval are never
    copied to (B > 0 there): closing one forces a negative multiplier that excites an
    alternating mode along the whole chain (T = 100: multipliers ±3).  For a quadratic
    energy each round is one Newton step from IPOPT's u, which solves the QP; otherwise
    Newton starts from the previous round's point.
    """
    u = np.asarray(u, float)
    force = np.asarray(force, float)
    before = kkt_residual(problem, u, force)
    M = problem.windows.shape[0]
    if M == 0 or problem.kind == "=":
        return KKTPoint(u, force, np.ones(M, bool), before, before, True, 0)
    tr = transcription or transcribe(problem)
    mesh, pairs = problem.mesh, problem.windows
    starts, h = mesh.x[pairs[:, 0]], mesh.h
    nxt, prv = turn_maps(pairs, mesh.n)
    saddle = _Saddle(tr, u, ~_free_nodes(problem, u))
    eps_b = tolerances.polish_exact
    eps_f = tolerances.polish_exact_multiplier(float(np.abs(force).max()))
    active = _start_active_set(problem, u, force, tolerances)
    total_it, changes, seen = 0, [], set()
    best = None                                  # (residual, u, f, active) of phase two
    phase, uu, fallback = 1, u, True
    dropped = np.zeros(M, bool)                  # left with a negative multiplier last round
    for _ in range(max_rounds):
        uu_new, y, it, ok = saddle.solve(active, u if saddle.quadratic else uu)
        total_it += it
        if not ok:
            if fallback and not changes:         # the chain start failed: two windows per peak
                fallback = False
                B0 = window_integrals(mesh.x, u, pairs)
                active = np.zeros(M, bool)
                for c in _peaks(starts, force)[:, 0]:
                    if np.all(B0[_bracket(starts, c)] <= tolerances.contact):
                        active[_bracket(starts, c)] = True
                continue
            break
        uu, fallback = uu_new, False
        f = np.zeros(M)
        f[active] = -y
        B = window_integrals(mesh.x, uu, pairs)
        neg = active & (f < -eps_f)
        new = active.copy()
        runs = window_runs(starts, np.flatnonzero(active), ATOM_GAP * h)
        for run in runs:
            if neg[run].any():
                rebracket(starts, f, run, eps_f, h, new)
        key = hash(np.packbits(new).tobytes())
        if phase == 1:
            if neg.any() and key not in seen:    # phase one: only signs, until settled or cycling
                seen.add(key)
                changes.append((int((new & ~active).sum()), int((active & ~new).sum())))
                active = new
                continue
            phase, seen = 2, set()
        add = chain_additions(starts, B, f, active, runs, eps_b, h, nxt, prv, dropped)
        dropped = neg
        new |= add
        res = kkt_residual(problem, uu, f, saddle.grad_u(uu))
        if best is None or res["max"] < best[0]["max"]:
            best = (res, uu, f, active)
        if not neg.any() and not add.any():
            return KKTPoint(uu, f, active, before, res, True, total_it, changes)
        key = hash(np.packbits(new).tobytes())
        if key in seen:                          # phase two repeats an active set
            break
        seen.add(key)
        changes.append((int((new & ~active).sum()), int((active & ~new).sum())))
        active = new
    if best is not None and best[0]["max"] < before["max"]:
        res, uu, f, active = best
        return KKTPoint(uu, f, active, before, res, False, total_it, changes)
    return KKTPoint(u, force, active, before, before, False, total_it, changes)


def _chain(j: int, blocked: np.ndarray, B: np.ndarray, eps_b: float, nxt: np.ndarray, prv: np.ndarray,
           add: np.ndarray) -> None:
    """Add the windows of `j`'s shift chain, both ways, while not `blocked` and nearly closed."""
    for step in (nxt, prv):
        k = step[j]
        while k >= 0 and not blocked[k] and B[k] < eps_b:
            add[k] = True
            k = step[k]


def chain_additions(starts, B, f, active, runs, eps_b, h, nxt, prv, dropped=None, reach=None) -> np.ndarray:
    """Windows that enter the active set in a round of phase two (see :func:`polish`).

    `dropped`: windows that left with a negative multiplier in the previous round;
    copying along a chain stops at them (else a chain's negative part comes back the
    next round: T = 250 cycled through the same 416 windows).
    """
    M = starts.size
    reach = SHADOW_REACH * h if reach is None else reach
    blocked = active if dropped is None else active | dropped
    add = np.zeros(M, bool)
    violated = ~active & (B < -eps_b)
    if not violated.any():
        return add
    run_of = np.full(M, -1)
    mass = np.array([f[r].sum() for r in runs]) if runs else np.zeros(0)
    for q, r in enumerate(runs):
        run_of[r] = q
    established = np.zeros(M, bool)
    if mass.size and mass.max() > 0:
        big = mass >= ESTABLISHED * mass.max()
        established[active] = big[run_of[active]]
    # a window that leaves this round (negative) is no atom to grow from: growing beside it
    # made a walker (T = 400, 50 per turn: X1 grew one window left per round, each dropped)
    established &= f >= 0
    atoms = np.flatnonzero(established)
    near = 1.5 * h
    beside = []                                   # (B, window, side of its atom)
    for run in window_runs(starts, np.flatnonzero(violated), near):
        a, b = run[0], run[-1]
        adjacent = False
        if a > 0 and established[a - 1] and starts[a] - starts[a - 1] <= near:
            beside.append((B[a], a, -1))
            adjacent = True
        if b < M - 1 and established[b + 1] and starts[b + 1] - starts[b] <= near:
            beside.append((B[b], b, +1))
            adjacent = True
        if adjacent:
            continue
        d, j = min((_near_atom(starts, atoms, a), a), (_near_atom(starts, atoms, b), b))
        if d <= reach:                            # a shadow of that atom, on its chain
            add[j] = True
            _chain(j, blocked, B, eps_b, nxt, prv, add)
        else:                                     # away from the atoms: the most violated, alone
            add[run[np.argmin(B[run])]] = True
    grown = np.zeros(len(runs), bool)            # one new window per atom and round
    for _, j, side in sorted(beside):
        if grown[run_of[j + side]]:
            continue
        chain = [j]
        for step in (nxt, prv):
            k = step[j]
            while (k >= 0 and 0 <= k + side < M and not blocked[k] and B[k] < eps_b
                   and established[k + side] and abs(starts[k + side] - starts[k]) <= near):
                chain.append(k)
                k = step[k]
        for k in chain:
            if not grown[run_of[k + side]]:
                add[k] = True
                grown[run_of[k + side]] = True
    return add


def _near_atom(starts: np.ndarray, atoms: np.ndarray, e: int) -> float:
    """Distance from window `e` to the nearest window of `atoms` (sorted indices; inf if none)."""
    if not atoms.size:
        return np.inf
    xs = starts[atoms]
    q = int(np.searchsorted(xs, starts[e]))
    return float(min(abs(xs[qq] - starts[e]) for qq in (q - 1, q) if 0 <= qq < xs.size))


# ---- second-order check ------------------------------------------------------
# A KKT point is a strict local minimizer if the Hessian of the Lagrangian is
# positive definite on the critical cone.  The cone contains the null space of the
# strongly active constraints (windows with f > 0, the fixed nodes); checking on
# that null space is *sufficient*: local_min = True is a certificate, False means
# "not certified" (a direction may exist there that a weakly active window forbids).
# Eigenvalues are those of the pencil (H, M) with M the lumped mass (cell lengths),
# so they approximate the second variation's spectrum and do not scale with h.

def nullspace_smallest(H: sp.spmatrix, m: np.ndarray, C: sp.spmatrix, k: int = 1, vectors: bool = False):
    """The `k` smallest eigenvalues (and vectors) of the pencil (H, diag m) on {C v = 0}, sparse.

    Shift-invert Lanczos (ARPACK mode 3) on (H − σM)^{-1} M in the M inner product, each
    application a solve of the saddle system [[H − σM, Cᵀ], [C, 0]], so that every Krylov
    vector stays in the null space and no basis is formed; σ lies below the spectrum (a
    Gershgorin bound of M^{-1/2} H M^{-1/2}), so the eigenvalues nearest σ are the smallest.

    Returns
    -------
    (ndarray, ndarray or None)
        The eigenvalues in increasing order, and the eigenvectors as columns if `vectors`.

    Raises
    ------
    RuntimeError
        The saddle system is singular (dependent rows of C).
    scipy.sparse.linalg.ArpackNoConvergence
    """
    n, c = H.shape[0], C.shape[0]
    Hs = (sp.diags(1 / np.sqrt(m)) @ H @ sp.diags(1 / np.sqrt(m))).tocsr()
    diag = Hs.diagonal()
    radius = np.asarray(abs(Hs).sum(axis=1)).ravel() - np.abs(diag)
    sigma = float((diag - radius).min()) - 1.0
    K = (H - sigma * sp.diags(m)).tocsc()
    if c:
        K = sp.bmat([[K, C.T], [C, None]], format="csc")
    lu = spla.splu(K)

    def solve(w):
        return lu.solve(np.concatenate([w, np.zeros(c)]))[:n]

    op = spla.LinearOperator((n, n), matvec=solve, dtype=float)
    out = spla.eigsh(H, k=k, M=sp.diags(m).tocsc(), sigma=sigma, which="LM", OPinv=op, tol=1e-10,
                     maxiter=20 * n, v0=solve(m), return_eigenvectors=vectors)
    if not vectors:
        return np.sort(out), None
    mu, V = out
    order = np.argsort(mu)
    return mu[order], V[:, order]


@dataclass(frozen=True)
class SecondOrder:
    """Result of :func:`second_order`.

    Attributes
    ----------
    min_eig : float
        Smallest eigenvalue of the reduced Hessian (mass-normalized).
    local_min : bool
        min_eig > `threshold` (strict local minimizer certified).
    n_active : int
        Strongly active windows in the null-space constraint.
    n_free : int
        Free nodal values.
    verdict : {'minimizer', 'saddle', 'inconclusive'}
        ``minimizer``: positive definite on P, the null space of the strongly active rows (it
        contains the critical cone).  ``saddle``: a direction of negative curvature that no
        inequality can block (in P with no weakly active window, on the opening side of every
        weakly active window, or in the face L of all active windows): F decreases along
        u + εv, which the windows allow since they are linear in u.  ``inconclusive``: see
        `reason`.
    reason : str
        The verdict in words, with its numbers and assumptions.
    direction : ndarray (N,) or None
        For a saddle: the direction v of negative curvature on all nodes (zero at fixed
        ones), max ``|v|`` = 1, signed so that the weakly active windows open along it.
    curvature : float
        The mass-normalized curvature of F along `direction` (NaN without one).
    morse_index : int
        Negative eigenvalues on P among the six smallest computed.
    n_weak : int
        Weakly active windows: B ≈ 0 with a multiplier at most the strong threshold.
    negative_tol : float
        An eigenvalue below −this is negative: :data:`EIG_TOL` · max(1, 2 max diag(M⁻¹H)).
    """

    min_eig: float
    local_min: bool
    n_active: int
    n_free: int
    verdict: str = "inconclusive"
    reason: str = ""
    direction: np.ndarray | None = None
    curvature: float = float("nan")
    morse_index: int = 0
    n_weak: int = 0
    negative_tol: float = 0.0


#: An eigenvalue below −EIG_TOL · max(1, 2 max diag(M⁻¹H)) is negative: the rule of the
#: continuation's stability, so that the two verdicts agree.
EIG_TOL = 1e-10


def _smallest(H, m, C, k: int):
    """The k smallest eigenpairs of (H, diag m) on {C v = 0} (dense up to DENSE_MAX, else sparse),
    the vectors as columns on the free nodes; empty when the null space is {0}."""
    n = H.shape[0]
    if n <= DENSE_MAX:
        Z = sla.null_space(C.toarray()) if C.shape[0] else np.eye(n)
        if Z.shape[1] == 0:
            return np.zeros(0), np.zeros((n, 0))
        k = min(k, Z.shape[1])
        lam, Y = sla.eigh(Z.T @ (H @ Z), Z.T @ (m[:, None] * Z), subset_by_index=[0, k - 1])
        return lam, Z @ Y
    return nullspace_smallest(H, m, C, min(k, max(n - C.shape[0] - 1, 1)), vectors=True)


def second_order(problem: Problem, u: np.ndarray, force: np.ndarray, strong: float = 1e-6,
                 threshold: float = 1e-8, extra_hessian: sp.spmatrix | None = None,
                 extra_rows: sp.spmatrix | None = None, tol: float = 1e-10, residual: float = 0.0) -> SecondOrder:
    """The second-order verdict of a KKT point: the Hessian of the Lagrangian on the active null space.

    Parameters
    ----------
    problem : Problem
    u, force : ndarray
        A KKT point (the polished one gives a clean strongly active set).
    strong : float
        A window is strongly active if its force exceeds ``strong · max(force)`` (and the
        multiplier-sign tolerance 10·tol·max(1, max f)).
    threshold : float
        local_min needs min_eig > threshold.
    extra_hessian, extra_rows : sparse, optional
        Multiplier-weighted Hessian and gradient rows (in u) of further equality
        constraints, e.g. a length constraint.
    tol : float
        The solver tolerance: a window with B ≤ max(10 tol, 1e-12) · max(1, max ``|ζ|``) and
        no strong multiplier is weakly active.
    residual : float
        The stationarity residual of (u, force) per unit x (``kkt_residual(...)['stationarity']``).
        A negative curvature λ along v proves a saddle only beyond the uncertainty the residual
        leaves: the exact KKT point may lie δ away along v, with λ δ + c₃ δ²/2 = r_v, and its
        curvature is λ + c₃ δ, so λ < −√(2 c₃ r_v) is required (c₃ the third derivative of F
        along v, by a difference of Hessians; r_v the residual's component along v).  At a
        fold located to a residual of 1e-12 (λ = −1.4e-6, √(2 c₃ r_v) ≈ 3e-6) this keeps the
        verdict inconclusive; 0 (the default) skips it.

    Returns
    -------
    SecondOrder

    Notes
    -----
    Up to DENSE_MAX free nodes: an orthonormal basis Z of {C v = 0} and the dense
    pencil (ZᵀHZ, ZᵀMZ).  Beyond: shift-invert Lanczos on (H, M) restricted to
    {C v = 0}, each application solving the saddle system [[H − σM, Cᵀ], [C, 0]] so
    no basis is formed; σ lies below the spectrum (a Gershgorin bound of
    M^{-1/2} H M^{-1/2}).  If Lanczos does not converge, min_eig is NaN and the verdict
    inconclusive.

    The windows are linear in u, so a direction v with C v = 0 on the strongly active rows and
    W v ≥ 0 on the weakly active ones keeps u + εv feasible for small ε > 0, and F changes by
    ε² vᵀHv / 2 there (the first-order term is Σ f_i W_i v = 0): negative curvature along such
    a direction proves that the point is not a local minimizer.  Only weakly active windows
    that close along v and along −v can block it; then the face L of all active windows is
    tried, and failing that the verdict is inconclusive, with the reason.
    """
    u = np.asarray(u, float)
    force = np.asarray(force, float)
    _, _, H = energy_derivatives(problem, u)
    if extra_hessian is not None:
        H = H + extra_hessian
    free = _free_nodes(problem, u)
    fmax = float(force.max()) if force.size else 0.0
    x = problem.mesh.x
    t = Tolerances.for_solution(tol, x, u, primitive(x, u), h=problem.mesh.h)
    eps_f = max(strong * fmax, t.multiplier_sign(fmax)) if fmax > 0 else 0.0
    W = window_matrix(x, problem.windows) if problem.windows.shape[0] else sp.csr_matrix((0, problem.mesh.n))
    if problem.kind == "=":                     # equality windows are all in the null-space constraint
        rows, weak = np.arange(problem.windows.shape[0]), np.zeros(0, int)
    elif problem.kind is None or not problem.windows.shape[0]:
        rows = weak = np.zeros(0, int)
    else:
        rows = np.flatnonzero(force > eps_f) if fmax > 0 else np.zeros(0, int)
        weak = np.flatnonzero((force <= eps_f) & (W @ u <= t.feasibility))
    C = W[rows]
    if extra_rows is not None:
        C = sp.vstack([C, extra_rows]).tocsr()
    Cw = W[weak][:, free].tocsr()
    C = C[:, free].tocsr()
    H = H[free][:, free].tocsc()
    n = H.shape[0]
    h = problem.mesh.cells
    m = np.zeros(problem.mesh.n)
    m[:-1] += 0.5 * h
    m[1:] += 0.5 * h
    m = m[free]
    diag = np.abs(H.diagonal() / m) if n else np.zeros(0)
    neg = EIG_TOL * max(1.0, 2.0 * float(diag.max()) if diag.size else 1.0)
    base = dict(n_active=int(rows.size), n_free=n, n_weak=int(weak.size), negative_tol=neg)
    try:
        lam, V = _smallest(H, m, C, 6)
    except (RuntimeError, spla.ArpackNoConvergence):     # dependent active rows, or no convergence
        return SecondOrder(float("nan"), False, verdict="inconclusive",
                           reason="the reduced Hessian's smallest eigenvalue was not computed (dependent active "
                                  "rows, or the sparse eigensolver did not converge)", **base)
    if lam.size == 0:
        return SecondOrder(np.inf, True, verdict="minimizer",
                           reason="no free direction: the active windows fix every free node", **base)
    lam0 = float(lam[0])
    morse = int((lam < -neg).sum())
    if lam0 > threshold:
        return SecondOrder(lam0, True, verdict="minimizer",
                           reason=f"min eigenvalue {lam0:.4g} > 0 on the null space of the strongly active windows "
                                  "(it contains the critical cone): a strict local minimizer", **base)
    if lam0 >= -neg:
        return SecondOrder(lam0, False, verdict="inconclusive",
                           reason=f"min eigenvalue {lam0:.3g} is zero to {neg:.1e} on the null space of the strongly "
                                  "active windows: second order decides nothing (a degenerate critical point)",
                           **base)
    morse_text = f"{'at least ' if morse == lam.size else ''}{morse}"

    def direction(vf):
        v = np.zeros(problem.mesh.n)
        v[free] = vf
        scale = float(np.abs(v).max())
        return v / scale if scale > 0 else v

    def uncertainty(v):
        """√(2 c₃ r_v): how far the curvature along v may move to the exact KKT point."""
        if not residual > 0:
            return 0.0
        vf = v[free]
        eps = 1e-4 * max(1.0, float(np.abs(u).max()))
        with np.errstate(all="ignore"):
            dH = energy_derivatives(problem, u + eps * v)[2] - energy_derivatives(problem, u - eps * v)[2]
        mv = float(m @ vf ** 2)
        c3 = abs(float(vf @ (dH[free][:, free] @ vf))) / (2 * eps * mv)
        rv = residual * float(m @ np.abs(vf)) / mv
        out = math.sqrt(2 * c3 * rv)
        return out if math.isfinite(out) else math.inf

    def proven(lam_v, v, verdict):
        """The saddle's verdict, or inconclusive when its curvature is within the KKT point's uncertainty."""
        du = uncertainty(v)
        if lam_v < -du:
            return verdict
        return SecondOrder(lam0, False, verdict="inconclusive", morse_index=morse, curvature=lam_v,
                           reason=f"min eigenvalue {lam_v:.4g} < 0 along a direction no window blocks, but within "
                                  f"the uncertainty {du:.2g} that the KKT residual {residual:.1e} leaves (a fold, or "
                                  "a critical point of the other index nearby): not proven a saddle", **base)

    v = V[:, 0]
    s = Cw @ v
    small = 1e-9 * float(np.abs(v).max()) * (float(abs(Cw).sum(axis=1).max()) if weak.size else 1.0)
    if weak.size == 0 or np.all(s >= -small) or np.all(s <= small):
        sign = 1.0 if weak.size == 0 or np.all(s >= -small) else -1.0
        why = (f"no weakly active window (B ≈ 0 with f ≈ 0) can block it: the rows are "
               f"{'equality windows' if problem.kind == '=' else 'strongly active windows' if rows.size else 'none'}"
               + (" and the other equality constraints" if extra_rows is not None else "")
               if weak.size == 0 else f"it opens or keeps all {weak.size} weakly active windows")
        d = direction(sign * v)
        return proven(lam0, d, SecondOrder(
            lam0, False, verdict="saddle", direction=d, curvature=lam0, morse_index=morse,
            reason=f"min eigenvalue {lam0:.4g} < 0 on the null space of the strongly active windows "
                   f"and {why}: a saddle (Morse index {morse_text}), F decreases along u ± εv", **base))
    try:
        lamL, VL = _smallest(H, m, sp.vstack([C, Cw]).tocsr(), 1)
    except (RuntimeError, spla.ArpackNoConvergence):
        lamL, VL = np.zeros(0), None
    if lamL.size and float(lamL[0]) < -neg:
        d = direction(VL[:, 0])
        return proven(float(lamL[0]), d, SecondOrder(
            lam0, False, verdict="saddle", direction=d, curvature=float(lamL[0]), morse_index=morse,
            reason=f"min eigenvalue {float(lamL[0]):.4g} < 0 on the face of all {rows.size + weak.size} "
                   "active windows (no window moves along it): a saddle", **base))
    faced = f"{float(lamL[0]):.4g}" if lamL.size else "not computed"
    return SecondOrder(lam0, False, verdict="inconclusive", morse_index=morse,
                       reason=f"min eigenvalue {lam0:.4g} < 0 on the null space of the strongly active windows, but "
                              f"{weak.size} weakly active windows (B ≈ 0, f ≈ 0) of the critical cone close along it "
                              f"in one sign or the other, and on the face of all active windows the min eigenvalue is "
                              f"{faced}: whether a feasible direction descends is not decided", **base)
