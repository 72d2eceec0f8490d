"""KKT residuals of the discrete problem and the polish that recovers its exact multipliers.

Why a polish.  IPOPT is an interior-point method: at its last iterate every
nearly active window keeps B_i λ_i ≈ μ.  On a contact interval the windows
between the atoms of f are nearly active (the exact discrete B_i there is tiny,
~1e-10 for the simple model at 50 per turn, but positive), so the iterate carries
a spread-out tail of small multipliers with B_i ≈ √μ.  The exact discrete active
set is small: one or two windows per atom (a Dirac between two nodes splits over
the two windows next to it).  Starting from the windows that carry a sizeable
multiplier, Newton's method on "min F_h subject to the windows of 𝒜 closed"
gives the exact discrete minimizer and its (unique) multipliers if 𝒜 is right,
and primal-dual active-set steps correct 𝒜 (drop windows whose multiplier is
negative, add windows that the new iterate violates) until nothing changes.

Do not start from "all windows with B_i below a tolerance": closing every window
of a contact interval excites an alternating multiplier mode that only the ends
of the interval control, and the active-set steps then cycle (measured).

Lagrangian convention (CasADi's): L = F + yᵀ g with g = A w; the contact force of
a window ``ζ_j − ζ_i ≥ 0`` is f = −y ≥ 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .contact import window_g
from .mesh import window_integrals
from .transcribe import Problem, Transcription, cell_derivatives, transcribe

__all__ = ["KKTPoint", "energy_derivatives", "kkt_residual", "polish"]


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
        Newton solves in total.
    active_set_changes : list of (added, dropped)
    """

    u: np.ndarray
    force: np.ndarray
    active: np.ndarray
    residual_before: dict
    residual_after: dict
    converged: bool
    iterations: int
    active_set_changes: list = field(default_factory=list)


def _cells(problem: Problem, u: np.ndarray):
    fn = cell_derivatives(problem.model).map(problem.mesh.n - 1)
    e, g, H = fn(u[:-1].reshape(1, -1), u[1:].reshape(1, -1), problem.mesh.cells.reshape(1, -1))
    return np.asarray(e).ravel(), np.asarray(g), np.asarray(H)


def energy_derivatives(problem: Problem, u: np.ndarray) -> tuple[float, np.ndarray, sp.csr_matrix]:
    """Discrete energy F_h(u), its gradient and (tridiagonal) Hessian in the nodal values."""
    N = problem.mesh.n
    e, g, H = _cells(problem, np.asarray(u, float))
    grad = np.zeros(N)
    np.add.at(grad, np.arange(N - 1), g[0])
    np.add.at(grad, np.arange(1, N), g[1])
    k = np.arange(N - 1)
    rows = np.concatenate([k, k, k + 1, k + 1])
    cols = np.concatenate([k, k + 1, k, k + 1])
    hess = sp.coo_matrix((np.concatenate([H[0], H[2], H[1], H[3]]), (rows, cols)), shape=(N, N)).tocsr()
    return float(e.sum()), grad, hess


def _free_nodes(problem: Problem, u: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    lo, hi = problem.bounds
    free = np.ones(problem.mesh.n, bool)
    free[[0, -1]] = False
    free &= (u > lo + eps) & (u < hi - eps)
    return free


def kkt_residual(problem: Problem, u: np.ndarray, force: np.ndarray) -> dict:
    """Infinity norms of the KKT conditions of the discrete problem at (u, f).

    ``stationarity``: ∂F_h/∂u_k − (h_{k−1} g_{k−1} + h_k g_k)/2 at the free nodes (the
    discrete Euler–Lagrange equation N_h(u) = g); ``primal``: max(−B_i, 0) (or |B_i| for
    equality windows); ``dual``: max(−f_i, 0) (inequality windows only);
    ``complementarity``: max |f_i B_i|; ``max``: the largest of the four.
    """
    u = np.asarray(u, float)
    h = problem.mesh.cells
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


def _newton(tr: Transcription, u0: np.ndarray, active: np.ndarray, fixed: np.ndarray,
            max_iter: int = 30, tol: float = 1e-13):
    """Newton on min F_h(u) s.t. recursion, windows of `active` closed, `fixed` nodes held.

    Returns u, the window multipliers y (CasADi sign) on `active`, iterations, converged.
    """
    p = tr.problem
    N, n_v = p.mesh.n, tr.n_v
    P = sp.csr_matrix((np.ones(N), (np.arange(N), tr.u_index)), shape=(N, n_v))   # u = P v
    rows_rec = np.arange(N - 1)
    rows_win = N - 1 + np.flatnonzero(active)
    A = tr.A[np.concatenate([rows_rec, rows_win])]
    fix_v = np.unique(tr.u_index[fixed])
    Efix = sp.csr_matrix((np.ones(fix_v.size + 1), (np.arange(fix_v.size + 1),
                                                    np.concatenate([fix_v, [n_v]]))), shape=(fix_v.size + 1, n_v + N))
    E = sp.vstack([A, Efix]).tocsr()
    w = tr.pack(u0)
    target = np.concatenate([np.zeros(A.shape[0]), w[fix_v], [0.0]])
    y = np.zeros(E.shape[0])
    converged, prev = False, np.inf
    for it in range(1, max_iter + 1):
        u, _ = tr.split(w)
        _, grad_u, hess_u = energy_derivatives(p, u)
        grad = np.concatenate([P.T @ grad_u, np.zeros(N)])
        res = np.concatenate([grad + E.T @ y, E @ w - target])
        size = float(np.abs(res).max())
        # Converged when the KKT residual reaches rounding level, or stops shrinking
        # once small (a QP is solved by the first step; later steps are rounding noise).
        if it > 1 and (size <= tol * max(1.0, float(np.abs(grad).max())) or (size > 0.5 * prev and size < 1e-8)):
            converged = True
            break
        prev = size
        H = sp.block_diag([(P.T @ hess_u @ P), sp.csr_matrix((N, N))]).tocsr()
        K = sp.bmat([[H, E.T], [E, None]], format="csc")
        sol = spla.spsolve(K, -np.concatenate([grad, E @ w - target]))
        if not np.all(np.isfinite(sol)):
            break
        w, y = w + sol[: w.size], sol[w.size:]
    u, _ = tr.split(w)
    return u, y[N - 1: A.shape[0]], it, converged


def _most_violated(starts: np.ndarray, B: np.ndarray, violated: np.ndarray, h: float) -> np.ndarray:
    """The most violated window of each run of violated windows (runs split at gaps > 1.5 h).

    Adding every violated window at once closes whole runs of nearly degenerate windows
    and makes the active-set steps cycle; one per run lets the next Newton solve decide
    whether its neighbours are still violated.
    """
    idx = np.flatnonzero(violated)
    out = np.zeros_like(violated)
    if idx.size:
        for run in np.split(idx, np.flatnonzero(np.diff(starts[idx]) > 1.5 * h) + 1):
            out[run[np.argmin(B[run])]] = True
    return out


#: A window starts in the active set when its multiplier is at least this fraction of
#: the largest one (the interior-point tail is ~1e-4 of it, true atoms ≳ 1e-2).
START_FRACTION = 1e-2


def polish(problem: Problem, u: np.ndarray, force: np.ndarray, active_tol: float,
           transcription: Transcription | None = None, max_rounds: int = 100,
           tol: float = 1e-10) -> KKTPoint:
    """Exact multipliers of the discrete problem near the interior-point solution (u, force).

    Parameters
    ----------
    problem : Problem
    u, force : ndarray
        IPOPT's solution and window multipliers.
    active_tol : float
        Only windows with B_i ≤ active_tol (the contact tolerance) and a multiplier of at
        least START_FRACTION of the largest start in the active set.
    transcription : Transcription, optional
        Reused if given.
    tol : float
        The solver tolerance: windows violated by less than 10·tol stay inactive.

    Returns
    -------
    KKTPoint
        ``converged`` is False if Newton or the active-set iteration did not settle; the
        input is then returned unchanged with its residual.
    """
    u = np.asarray(u, float)
    force = np.asarray(force, float)
    before = kkt_residual(problem, u, force)
    M = problem.windows.shape[0]
    if M == 0 or problem.kind == "=":
        return KKTPoint(u, force, np.ones(M, bool), before, before, True, 0)
    tr = transcription or transcribe(problem)
    pairs = problem.windows
    active = (window_integrals(problem.mesh.x, u, pairs) <= active_tol) & \
        (force >= START_FRACTION * max(float(force.max()), 0.0)) & (force > 0)
    fixed = ~_free_nodes(problem, u)
    scale = max(1.0, float(np.abs(force).max()))
    # Tolerances of the active-set steps.  Between the atoms the exact discrete B_i is
    # ±1e-10-small (the discrete trace of B ≡ 0 on ω_c); demanding B_i ≥ 0 to rounding
    # there closes runs of degenerate windows and the steps cycle.  So a window is added
    # only when it is violated by more than the solver's own tolerance, and the residual
    # reports what is left.
    eps_f = 1e-8 * scale
    eps_b = 10 * tol * max(1.0, float(np.abs(u).max()))
    total_it, changes = 0, []
    uu, f = u, force
    for _ in range(max_rounds):
        uu, y, it, ok = _newton(tr, u, active, fixed)
        total_it += it
        if not ok:
            return KKTPoint(u, force, active, before, before, False, total_it, changes)
        f = np.zeros(M)
        f[active] = -y
        B = window_integrals(problem.mesh.x, uu, pairs)
        drop = active & (f < -eps_f)
        add = _most_violated(problem.mesh.x[pairs[:, 0]], B, ~active & (B < -eps_b), problem.mesh.h)
        if not drop.any() and not add.any():
            after = kkt_residual(problem, uu, f)
            return KKTPoint(uu, f, active, before, after, True, total_it, changes)
        changes.append((int(add.sum()), int(drop.sum())))
        active = (active & ~drop) | add
    return KKTPoint(u, force, active, before, before, False, total_it, changes)
