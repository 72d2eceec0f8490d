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

import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.linalg as sla
import scipy.sparse.linalg as spla

from .contact import window_g
from .mesh import window_integrals, window_matrix
from .tolerances import Tolerances
from .transcribe import Problem, Transcription, cell_derivatives, transcribe

__all__ = ["KKTPoint", "SecondOrder", "energy_derivatives", "kkt_residual", "polish", "second_order"]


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


#: Mapped cell-derivative functions by (model, cells), each with a CasADi buffer bound to
#: NumPy arrays: building the map costs more than evaluating it (T = 100, 100 per turn:
#: 0.72 s of 6.1 s of a polish went into map()), and DM → NumPy conversion costs more than
#: the evaluation (T = 200: 0.036 s per call through DM, 0.009 s through the buffer).
_MAPPED: dict = {}


def _mapped_cells(model, n_cells: int):
    key = (id(model), n_cells)
    hit = _MAPPED.get(key)
    if hit is None or hit[0] is not model:
        if len(_MAPPED) > 16:
            _MAPPED.clear()
        fn = cell_derivatives(model).map(n_cells)
        buf, run = fn.buffer()
        ins = [np.empty(n_cells) for _ in range(fn.n_in())]
        outs = [np.empty(fn.size1_out(i) * fn.size2_out(i)) for i in range(fn.n_out())]
        for i, a in enumerate(ins):
            buf.set_arg(i, memoryview(a))
        for i, a in enumerate(outs):
            buf.set_res(i, memoryview(a))
        hit = _MAPPED[key] = (model, fn, buf, run, ins, outs)
    return hit


def _cells(problem: Problem, u: np.ndarray):
    n = problem.mesh.n - 1
    _, _, _, run, ins, outs = _mapped_cells(problem.model, n)
    for a, v in zip(ins, (u[:-1], u[1:], problem.mesh.cells)):
        np.copyto(a, v)
    run()
    # CasADi is column-major: a 2 × n output is n rows of 2 in the flat buffer
    return outs[0].copy(), outs[1].reshape(n, -1).T.copy(), outs[2].reshape(n, -1).T.copy()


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
    discrete Euler–Lagrange equation N_h(u) = g); ``primal``: max(−B_i, 0) (or ``|B_i|`` for
    equality windows); ``dual``: max(−f_i, 0) (inequality windows only);
    ``complementarity``: max ``|f_i B_i|``; ``max``: the largest of the four.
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
    rows_rec = np.arange(N)[tr.rows["zeta"]]
    rows_win = tr.window_rows.start + np.flatnonzero(active)
    A = tr.A[np.concatenate([rows_rec, rows_win])]
    fix_v = np.unique(tr.u_index[fixed])
    Efix = sp.csr_matrix((np.ones(fix_v.size + 1), (np.arange(fix_v.size + 1),
                                                    np.concatenate([fix_v, [n_v]]))), shape=(fix_v.size + 1, n_v + N))
    E = sp.vstack([A, Efix]).tocsr()
    w = tr.pack(u0)
    target = np.concatenate([np.zeros(A.shape[0]), w[fix_v], [0.0]])
    y = np.zeros(E.shape[0])
    perm = _banded_order(tr, active, fix_v, E.shape[0])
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
        sol = _solve_saddle(K, -np.concatenate([grad, E @ w - target]), perm)
        if sol is None or not np.all(np.isfinite(sol)):     # singular K: a dependent active set
            break
        w, y = w + sol[: w.size], sol[w.size:]
    u, _ = tr.split(w)
    return u, y[N - 1: A.shape[0]], it, converged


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


def _solve_saddle(K: sp.csc_matrix, rhs: np.ndarray, perm) -> np.ndarray | None:
    """K⁻¹ rhs: LU in the banded order when there is one, SuperLU's own order otherwise."""
    try:
        if perm is None:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", spla.MatrixRankWarning)
                return spla.spsolve(K, rhs)
        lu = spla.splu(K[perm][:, perm].tocsc(), permc_spec="NATURAL")
        out = np.empty_like(rhs)
        out[perm] = lu.solve(rhs[perm])
        return out
    except RuntimeError:                       # "Factor is exactly singular"
        return None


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


#: Up to this many free nodes the second-order check is dense (null-space basis + eigh).
DENSE_MAX = 1500

#: A window starts in the active set when its multiplier is at least this fraction of
#: the largest one (the interior-point tail is ~1e-4 of it, true atoms ≳ 1e-2).
START_FRACTION = 1e-2


def polish(problem: Problem, u: np.ndarray, force: np.ndarray, tolerances: Tolerances,
           transcription: Transcription | None = None, max_rounds: int = 100) -> KKTPoint:
    """Exact multipliers of the discrete problem near the interior-point solution (u, force).

    Parameters
    ----------
    problem : Problem
    u, force : ndarray
        IPOPT's solution and window multipliers.
    tolerances : Tolerances
        Only windows with B_i ≤ ``tolerances.contact`` and a multiplier of at least
        START_FRACTION of the largest start in the active set; windows violated by less
        than ``tolerances.polish_violation`` stay inactive.
    transcription : Transcription, optional
        Reused if given.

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
    active = (window_integrals(problem.mesh.x, u, pairs) <= tolerances.contact) & \
        (force >= START_FRACTION * max(float(force.max()), 0.0)) & (force > 0)
    fixed = ~_free_nodes(problem, u)
    # Tolerances of the active-set steps (why these: Tolerances.polish_violation): a window
    # enters only when violated beyond the solver's own tolerance, and the residual reports
    # what the sub-tolerance violations leave.
    eps_f = Tolerances.polish_multiplier(float(np.abs(force).max()))
    eps_b = tolerances.polish_violation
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


# ---- second-order check ------------------------------------------------------
# A KKT point is a strict local minimizer if the Hessian of the Lagrangian is
# positive definite on the critical cone.  The cone contains the null space of the
# strongly active constraints (windows with f > 0, the fixed nodes); checking on
# that null space is *sufficient*: local_min = True is a certificate, False means
# "not certified" (a direction may exist there that a weakly active window forbids).
# Eigenvalues are those of the pencil (H, M) with M the lumped mass (cell lengths),
# so they approximate the second variation's spectrum and do not scale with h.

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
    """

    min_eig: float
    local_min: bool
    n_active: int
    n_free: int


def second_order(problem: Problem, u: np.ndarray, force: np.ndarray, strong: float = 1e-6,
                 threshold: float = 1e-8, extra_hessian: sp.spmatrix | None = None,
                 extra_rows: sp.spmatrix | None = None) -> SecondOrder:
    """Smallest eigenvalue of the Hessian of the Lagrangian on the active null space.

    Parameters
    ----------
    problem : Problem
    u, force : ndarray
        A KKT point (the polished one gives a clean strongly active set).
    strong : float
        A window is strongly active if its force exceeds ``strong · max(force)``.
    threshold : float
        local_min needs min_eig > threshold.
    extra_hessian, extra_rows : sparse, optional
        Multiplier-weighted Hessian and gradient rows (in u) of further equality
        constraints, e.g. a length constraint.

    Returns
    -------
    SecondOrder

    Notes
    -----
    Up to DENSE_MAX free nodes: an orthonormal basis Z of {C v = 0} and the dense
    pencil (ZᵀHZ, ZᵀMZ).  Beyond: shift-invert Lanczos on (H, M) restricted to
    {C v = 0}, each application solving the saddle system [[H − σM, Cᵀ], [C, 0]] so
    no basis is formed; σ lies below the spectrum (a Gershgorin bound of
    M^{-1/2} H M^{-1/2}).  If Lanczos does not converge, min_eig is NaN and
    local_min False.
    """
    u = np.asarray(u, float)
    force = np.asarray(force, float)
    _, _, H = energy_derivatives(problem, u)
    if extra_hessian is not None:
        H = H + extra_hessian
    free = _free_nodes(problem, u)
    fmax = float(force.max()) if force.size else 0.0
    rows = np.flatnonzero(force > strong * fmax) if fmax > 0 else np.zeros(0, int)
    if problem.kind == "=":                     # equality windows are all in the null-space constraint
        rows = np.arange(problem.windows.shape[0])
    C = window_matrix(problem.mesh.x, problem.windows[rows])
    if extra_rows is not None:
        C = sp.vstack([C, extra_rows]).tocsr()
    C = C[:, free]
    H = H[free][:, free].tocsc()
    n = H.shape[0]
    h = problem.mesh.cells
    m = np.zeros(problem.mesh.n)
    m[:-1] += 0.5 * h
    m[1:] += 0.5 * h
    m = m[free]
    if n <= DENSE_MAX:
        # small: an orthonormal null-space basis and a dense generalized eigenproblem
        # (robust when the spectrum is clustered, as for an escaped state where a ≈ 0)
        Z = sla.null_space(C.toarray()) if C.shape[0] else np.eye(n)
        if Z.shape[1] == 0:
            return SecondOrder(np.inf, True, int(rows.size), n)
        lam = float(sla.eigh(Z.T @ (H @ Z), Z.T @ (m[:, None] * Z), eigvals_only=True,
                             subset_by_index=[0, 0])[0])
        return SecondOrder(lam, bool(lam > threshold), int(rows.size), n)
    k = C.shape[0]
    Hs = (sp.diags(1 / np.sqrt(m)) @ H @ sp.diags(1 / np.sqrt(m))).tocsr()
    diag = Hs.diagonal()
    radius = np.asarray(abs(Hs).sum(axis=1)).ravel() - np.abs(diag)
    sigma = float((diag - radius).min()) - 1.0
    K = (H - sigma * sp.diags(m)).tocsc()
    if k:
        K = sp.bmat([[K, C.T], [C, None]], format="csc")
    try:
        lu = spla.splu(K)
    except RuntimeError:                   # dependent active rows: no certificate
        return SecondOrder(float("nan"), False, int(rows.size), n)

    def solve_saddle(w):
        return lu.solve(np.concatenate([w, np.zeros(k)]))[:n]

    # ARPACK mode 3: Lanczos on (H − σM)^{-1} M in the M inner product; the constrained
    # solve keeps every Krylov vector in the null space.  σ is below the spectrum, so the
    # eigenvalue nearest σ is the smallest.
    Minv = spla.LinearOperator((n, n), matvec=solve_saddle, dtype=float)
    try:
        lam = float(spla.eigsh(H, k=1, M=sp.diags(m).tocsc(), sigma=sigma, which="LM", OPinv=Minv,
                               tol=1e-10, maxiter=20 * n, v0=solve_saddle(m), return_eigenvectors=False)[0])
    except spla.ArpackNoConvergence:
        return SecondOrder(float("nan"), False, int(rows.size), n)
    return SecondOrder(lam, bool(lam > threshold), int(rows.size), n)
