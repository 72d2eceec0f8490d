"""The second variation of a KKT point on its critical cone, and the mirror class of a mode."""

from __future__ import annotations

import itertools
import math

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from ..kkt import energy_derivatives, nullspace_smallest
from ..mesh import primitive, window_matrix
from ..tolerances import Tolerances
from ..transcribe import Problem
from .options import DENSE_MAX, MIRROR_TOL, STRONG, ContinuationOptions
from .options import THRESHOLDS as TH
from .records import Stability
from .families import IntegralFamily


# ---- the second variation --------------------------------------------------------------

def spectrum(Hd: np.ndarray, m: np.ndarray, C: np.ndarray, vectors: bool = False, count: int | None = None):
    """Eigenvalues (and nodal eigenvectors, unit in the lumped-mass norm) of the pencil (H, diag m)
    on {C v = 0}: mass-scaled to a standard problem w = m^{1/2} v, with an orthonormal basis of
    the scaled null space; tridiagonal when nothing is held.  `count`: the smallest few only."""
    d = 1.0 / np.sqrt(m)
    Hs = d[:, None] * Hd * d[None, :]
    n = Hd.shape[0]
    sub = None if count is None or count >= n else [0, count - 1]
    if C.shape[0] == 0:
        # P1 elements couple neighbouring nodes only: Hs is tridiagonal, and LAPACK's tridiagonal
        # solvers cost O(n) per pair (a dense eigh of 400 nodes was the largest part of a Bratu
        # continuation's cost, benchmarks/continuation_floor.py)
        sel = {} if sub is None else {"select": "i", "select_range": tuple(sub)}
        if not vectors:
            return sla.eigvalsh_tridiagonal(np.diag(Hs).copy(), np.diag(Hs, 1).copy(), **sel), None
        mu, Y = sla.eigh_tridiagonal(np.diag(Hs).copy(), np.diag(Hs, 1).copy(), **sel)
        # a sign of each mode that does not depend on the LAPACK routine: its largest entry positive
        # (the branch switched onto first at a bifurcation is the half along +mode)
        if Y.size:
            Y = Y * np.where(Y[np.abs(Y).argmax(axis=0), np.arange(Y.shape[1])] < 0, -1.0, 1.0)
        return mu, d[:, None] * Y
    Z = sla.null_space(C * d[None, :])
    if Z.shape[1] == 0:
        return np.zeros(0), np.zeros((n, 0))
    if sub is not None and sub[1] >= Z.shape[1]:
        sub = None
    A = Z.T @ Hs @ Z
    if not vectors:
        return sla.eigh(A, eigvals_only=True, subset_by_index=sub), None
    mu, Y = sla.eigh(A, subset_by_index=sub)
    return mu, d[:, None] * (Z @ Y)


def lowest_spectrum(Hd: np.ndarray, m: np.ndarray, C: np.ndarray, vectors: bool, k: int):
    """The smallest eigenpairs of :func:`spectrum`, at least `k` and up to the first positive one.

    Every negative eigenvalue is then among them (the Morse index is exact), and so is the one
    nearest zero (the mode of a fold or a bifurcation), so the caller sees what the full
    spectrum would tell it; nothing held (tridiagonal), the subset costs O(n) per eigenvalue
    where the full spectrum and its vectors cost O(n²).
    """
    n = Hd.shape[0]
    while True:
        mu, V = spectrum(Hd, m, C, vectors, min(k, n))
        if k >= n or (mu.size and mu[-1] > 0):
            return mu, V
        k *= 2


def sparse_smallest(H: sp.csc_matrix, m: np.ndarray, C: sp.csr_matrix, k: int):
    """The k smallest eigenpairs of the pencil (H, diag m) on {C v = 0} (:func:`rodopt.kkt.nullspace_smallest`)."""
    return nullspace_smallest(H, m, C, min(k, H.shape[0] - C.shape[0] - 1), vectors=True)


def cone_minimum(muP, muL, VP, Hd, mf, Wf, S, Wk, o: ContinuationOptions, tol: float) -> tuple[float, bool]:
    """(minimum of the Rayleigh quotient on the cone {v ∈ P : W_weak v ≥ 0}, whether it is exact).

    The minimum is an eigenvalue of one of the cone's faces {v ∈ P : W_F v = 0} (F ⊂ weak)
    whose eigenvector, or its negative, satisfies the other weak rows: exact when P's own
    minimizer does (always so for one weak window: v or −v lies in a half-space), or by
    enumerating the 2^k faces (dense, k ≤ ``cone_enumerate``).  Otherwise the bounds
    min over P ≤ cone minimum ≤ min over L decide the sign when they can; the value returned
    is then the bound that decides it (or the lower one), with exact False.
    """
    if Wk.size == 0 or muP.size == 0:
        return (float(muP[0]) if muP.size else math.inf), True
    if Wk.size == 1:
        return float(muP[0]), True
    Wd = Wf[Wk]

    def admissible(val):
        return bool(np.all(val >= -TH.cone_sign) or np.all(val <= TH.cone_sign))
    v0 = VP[:, 0] if VP is not None and VP.shape[1] else None
    if v0 is None and Hd is not None:
        v0 = spectrum(Hd, mf, Wf[S].toarray(), True, 1)[1][:, 0]
    if v0 is not None and admissible(Wd @ v0):
        return float(muP[0]), True
    if Hd is not None and Wk.size <= o.cone_enumerate:
        Cs, Wdd = Wf[S].toarray(), Wd.toarray()
        cone = float(muL[0]) if muL.size else math.inf          # the face F = every weak window
        for r in range(Wk.size):
            for F in itertools.combinations(range(Wk.size), r):
                rest = [j for j in range(Wk.size) if j not in F]
                mu, V = spectrum(Hd, mf, np.vstack([Cs, Wdd[list(F)]]) if F else Cs, True)
                for j in range(mu.size):
                    if mu[j] >= cone:
                        break
                    if admissible(Wdd[rest] @ V[:, j]):
                        cone = float(mu[j])
                        break
        return cone, True
    lo, hi = float(muP[0]), (float(muL[0]) if muL.size else math.inf)
    return (hi if lo < -tol and hi < -tol else lo), False


def second_variation(H, Wf, mf, f, B, active, kind, t: Tolerances, o: ContinuationOptions, vectors=False,
                     face: bool = True):
    """(Stability, spectra) of the KKT point with Hessian H (all nodes), window rows Wf (free nodes'
    columns), multipliers f, window integrals B and the active set; the spectra dict has the
    strong and weak window indices and, with `vectors`, the eigenpairs on P and L.  Without
    `face` the spectrum on L is not computed (:func:`stability`)."""
    n = H.shape[0] - 2
    M = Wf.shape[0]
    Hf = H[1:-1, 1:-1].tocsc()
    fmax = float(np.abs(f).max()) if f.size else 0.0
    if kind == "=":
        strong, weak = np.ones(M, bool), np.zeros(M, bool)
    elif M:
        eps_f = max(t.multiplier_sign(fmax), STRONG * fmax)
        strong = active & (f > eps_f)
        weak = ~strong & ((active & (np.abs(f) <= eps_f)) | (~active & (np.abs(B) <= t.feasibility)))
    else:
        strong = weak = np.zeros(0, bool)
    S, Wk = np.flatnonzero(strong), np.flatnonzero(weak)
    # without the face, only the few smallest eigenvalues on P are needed: the sparse path's
    # shift-invert (the dense one forms P's basis and every eigenvalue: 2× the time at 50 per turn)
    dense = n <= DENSE_MAX and face
    diag = np.abs(Hf.diagonal() / mf) if n else np.zeros(0)
    tol = o.eig_tol * max(1.0, 2.0 * float(diag.max()) if diag.size else 1.0)
    morse_exact = True
    if dense:
        Hd = Hf.toarray()
        Cs = Wf[S].toarray()
        Cl = np.vstack([Cs, Wf[Wk].toarray()]) if Wk.size and face else Cs
        muP, VP = lowest_spectrum(Hd, mf, Cs, vectors, max(o.n_eigs, 2)) if Cs.shape[0] == 0 else \
            spectrum(Hd, mf, Cs, vectors)
        muL, VL = spectrum(Hd, mf, Cl, vectors) if Wk.size and face else (muP, VP)
    else:
        k = max(o.n_eigs, 2)
        while True:
            muP, VP = sparse_smallest(Hf, mf, Wf[S], k)
            if muP.size == 0 or muP[-1] >= -tol or k >= 64:
                morse_exact = bool(muP.size == 0 or muP[-1] >= -tol)
                break
            k *= 2
        muL, VL = sparse_smallest(Hf, mf, Wf[np.concatenate([S, Wk])], max(o.n_eigs, 2)) if Wk.size and face \
            else (muP, VP)
    morse = int((muP < -tol).sum())
    if not face and Wk.size:
        # L ⊂ P: its index is at most P's, and the cone's minimum at least P's (a lower bound)
        muL, VL = np.zeros(0), None
        cone, cone_exact = (float(muP[0]) if muP.size else math.inf), Wk.size == 1
        face = morse
    else:
        face = int((muL < -tol).sum())
        cone, cone_exact = cone_minimum(muP, muL, VP, Hd if dense else None, mf, Wf, S, Wk, o, tol)
    stable = bool(cone >= -tol) if cone_exact else bool(muP.size == 0 or muP[0] >= -tol)
    k = o.n_eigs
    stab = Stability(eigenvalues=np.asarray(muP[:k], float), morse_index=morse,
                     face_eigenvalues=np.asarray(muL[:k], float), face_index=face, cone_min=float(cone),
                     cone_exact=bool(cone_exact), n_strong=int(S.size), n_weak=int(Wk.size), stable=stable,
                     morse_exact=morse_exact)
    spec = {"strong": S, "weak": Wk, "muP": muP, "muL": muL}
    if vectors:
        spec.update(P=(muP, VP), L=(muL, VL))
    return stab, spec


def stability(problem: Problem, solution, options: ContinuationOptions | None = None, *,
              face: bool = True) -> Stability:
    """The second variation of a KKT point of `problem` on its critical cone (see :class:`Stability`).

    Parameters
    ----------
    problem : Problem
    solution : Solution or BranchPoint
        Its ``u`` and ``force`` (exact multipliers: a polished or corrector point, or a branch
        point; an interior-point solution's multiplier tail would blur strong and weak).
    options : ContinuationOptions, optional
        ``eig_tol``, ``n_eigs``, ``cone_enumerate`` and ``tol`` (the tolerances of "B ≈ 0").
    face : bool
        Compute the spectrum on L (the null space of the strongly and weakly active windows).
        False skips it (the sparse path's costliest part where many windows are weakly active,
        as between the atoms of a contact interval): ``face_eigenvalues`` is then empty,
        ``face_index`` is ``morse_index`` (an upper bound: L ⊂ P) and ``cone_min`` the minimum
        on P (a lower bound, ``cone_exact`` False with more than one weak window), so that
        ``stable`` is proven exactly when the Morse index on P is 0.

    Returns
    -------
    Stability

    Raises
    ------
    ValueError
        A problem with a length or shortening constraint whose solution does not report its
        tension (``solution.constraints[name]["tension"]``, as solves and branch points do).

    Notes
    -----
    With a length or shortening constraint Q_h(u) = L the second variation is that of the
    Lagrangian, ∇²F_h − τ ∇²Q_h (τ the reported tension), on the tangent space of the
    constraint as well: ∇Q_h is one more strongly active row, as in the continuation's own
    stability.
    """
    o = options or ContinuationOptions(tol=getattr(solution, "tol", ContinuationOptions.tol))
    u = np.asarray(solution.u, float)
    f = np.asarray(solution.force, float)
    mesh, pairs = problem.mesh, problem.windows
    W = window_matrix(mesh.x, pairs).tocsr() if pairs.shape[0] else sp.csr_matrix((0, mesh.n))
    _, _, H = energy_derivatives(problem, u)
    h = mesh.cells
    m = np.zeros(mesh.n)
    m[:-1] += 0.5 * h
    m[1:] += 0.5 * h
    active = np.asarray(getattr(solution, "active", f > 0), bool) if f.size else np.zeros(0, bool)
    t = Tolerances.for_solution(o.tol, mesh.x, u, primitive(mesh.x, u), h=mesh.h)
    Wf, B = W[:, 1:-1].tocsr(), W @ u
    for con in problem.integrals:
        # Why: without the row and the tension's curvature the verdict is that of another problem
        # (the rod with its length held: the smallest eigenvalue 0.109 without the row, 0.433 with it)
        rep = (getattr(solution, "constraints", None) or {}).get(con.name) or {}
        if rep.get("tension") is None:
            raise ValueError(f"stability: the problem has a {con.name} constraint and the solution reports no "
                             f"tension for it (solution.constraints[{con.name!r}]['tension'])")
        _, gQ, HQ = IntegralFamily.integral_of(con, mesh, u)
        H = (H - float(rep["tension"]) * HQ).tocsr()
        fmax = float(np.abs(f).max()) if f.size else 0.0
        Wf = sp.vstack([Wf, sp.csr_matrix(gQ[1:-1].reshape(1, -1))]).tocsr()
        f = np.append(f, max(fmax, 2.0 * max(t.multiplier_sign(fmax), STRONG * fmax), 1.0))
        B, active = np.append(B, 0.0), np.append(active, True)
    return second_variation(H, Wf, m[1:-1], f, B, active, problem.kind, t, o, face=face)[0]


def mirror_class(x: np.ndarray, u: np.ndarray, mode: np.ndarray, mass: np.ndarray | None = None,
                 tol: float = MIRROR_TOL) -> str | None:
    """``'symmetric'`` or ``'antisymmetric'`` for a mode φ with φ(T − x) = ±φ(x), or None.

    None also when the mesh or the base point u is not mirror symmetric (then the reflection
    does not map the linearization onto itself and the class means nothing).
    """
    x, u, mode = (np.asarray(a, float) for a in (x, u, mode))
    T = float(x[-1])
    if not np.allclose(x + x[::-1], T, rtol=0, atol=TH.mirror_mesh * max(1.0, T)):
        return None
    if float(np.abs(u - u[::-1]).max()) > tol * max(1.0, float(np.abs(u).max())):
        return None
    m = np.ones_like(x) if mass is None else np.asarray(mass, float)
    norm = math.sqrt(float(m @ mode ** 2))
    if norm == 0:
        return None
    if math.sqrt(float(m @ (mode - mode[::-1]) ** 2)) <= tol * norm:
        return "symmetric"
    if math.sqrt(float(m @ (mode + mode[::-1]) ** 2)) <= tol * norm:
        return "antisymmetric"
    return None


def nodal_mode(v: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], v, [0.0]])
