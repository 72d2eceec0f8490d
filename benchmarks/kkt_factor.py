"""One KKT factorization of the corrector, several ways: which one a round should take.

Run:  python benchmarks/kkt_factor.py [--T T ...] [--repeat R]

For each T (simple model, 100 per turn) the final active set of
:class:`rodopt.corrector.FromCoarse` gives the KKT matrix [[H_ff, W_fᵀ], [W_f, 0]] that a
round of the corrector factorizes.  Side by side in one process, best of ``--repeat``:

- ``along-x``: SuperLU in the order along x (each window row after its end node), partial
  pivoting: what :func:`rodopt.corrector._factor` does;
- ``along-x static``: the same order, SuperLU told to keep the diagonal pivots
  (``diag_pivot_thresh=0``, symmetric mode): a window row comes after every node of its window,
  so its pivot is the (nonzero) Schur complement −W H⁻¹ Wᵀ there;
- ``colamd`` / ``mmd_ata+a``: SuperLU's own fill-reducing column orders;
- ``banded LAPACK``: the along-x matrix as a band (``scipy.linalg.solve_banded``, one
  factorization and solve; its half-bandwidths are printed);
- ``assemble COO`` / ``assemble column``: building that matrix from the active windows, by
  :func:`rodopt.corrector._along_x` (every entry placed and sorted, any window order) and by
  :func:`rodopt.corrector._along_x_sorted` (windows sorted by end: the CSC arrays written
  directly), with whether the two give the same CSC arrays.

Per row: seconds, the factors' entries per unknown (SuperLU) and the residual of one solve.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from rodopt import Problem, SolverOptions, make_mesh, make_model
from rodopt.corrector import FromCoarse, _along_x, _along_x_sorted
from rodopt.mesh import window_matrix


def kkt(problem, active):
    """(K in the along-x order, perm) of the KKT matrix of `active` (as in rodopt.corrector._factor)."""
    from rodopt.kkt import energy_derivatives
    mesh = problem.mesh
    N = mesh.n
    pairs = problem.windows[active]
    _, _, H = energy_derivatives(problem, np.zeros(N))
    W = window_matrix(mesh.x, pairs).tocsr()
    n, m = N - 2, pairs.shape[0]
    key = np.concatenate([np.arange(1, N - 1, dtype=float), pairs[:, 1] + 0.25])
    perm = np.argsort(key, kind="stable")
    pos = np.empty_like(perm)
    pos[perm] = np.arange(perm.size)
    Hc = H.tocsr()[1:-1, 1:-1].tocoo()
    Wc = W[:, 1:-1].tocoo()
    rows = np.concatenate([Hc.row, n + Wc.row, Wc.col])
    cols = np.concatenate([Hc.col, Wc.col, n + Wc.row])
    vals = np.concatenate([Hc.data, Wc.data, Wc.data])
    return sp.csc_matrix((vals, (pos[rows], pos[cols])), shape=(n + m, n + m))


def best(fn, repeat):
    out, t = None, np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        t = min(t, time.perf_counter() - t0)
    return out, t


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--T", type=float, nargs="+", default=[100.0, 400.0, 800.0])
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    print(f"{'T':>6} {'unknowns':>9} {'method':<16} {'seconds':>8} {'fill/n':>7} {'residual':>9}")
    rng = np.random.default_rng(0)
    for T in a.T:
        p = Problem(make_model("simple"), make_mesh(T, 100))
        sol, _ = FromCoarse().solve_with_stats(p, SolverOptions())
        K = kkt(p, sol.force != 0)
        n = K.shape[0]
        b = rng.standard_normal(n)
        ways = {
            "along-x": lambda: spla.splu(K, permc_spec="NATURAL"),
            "along-x static": lambda: spla.splu(K, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                                                options={"SymmetricMode": True}),
            "colamd": lambda: spla.splu(K, permc_spec="COLAMD"),
            "mmd_ata+a": lambda: spla.splu(K, permc_spec="MMD_AT_PLUS_A"),
        }
        for name, fn in ways.items():
            try:
                lu, t = best(fn, a.repeat)
            except RuntimeError as exc:
                print(f"{T:>6g} {n:>9} {name:<16} failed: {exc}")
                continue
            r = float(np.abs(K @ lu.solve(b) - b).max())
            print(f"{T:>6g} {n:>9} {name:<16} {t:>8.3f} {(lu.L.nnz + lu.U.nnz) / n:>7.1f} {r:>9.1e}", flush=True)
        Kc = K.tocoo()
        kl = int((Kc.row - Kc.col).max())
        ku = int((Kc.col - Kc.row).max())
        ab = np.zeros((kl + ku + 1, n))
        ab[ku + Kc.row - Kc.col, Kc.col] = Kc.data
        x, t = best(lambda: sla.solve_banded((kl, ku), ab, b), 1)
        r = float(np.abs(K @ x - b).max())
        print(f"{T:>6g} {n:>9} {'banded LAPACK':<16} {t:>8.3f} {'kl=' + str(kl):>7} {r:>9.1e}  (ku={ku})", flush=True)
        from rodopt.kkt import energy_derivatives
        Hc = energy_derivatives(p, np.zeros(p.mesh.n))[2].tocsr()[1:-1, 1:-1].tocoo()
        pairs = p.windows[sol.force != 0]
        built = {}
        for name, fn in (("assemble COO", _along_x), ("assemble column", _along_x_sorted)):
            arg = (p.mesh.x, None) if fn is _along_x else p.mesh.x
            (K2, perm), t = best(lambda: fn(Hc, pairs, arg, p.mesh.n), a.repeat)
            K2.sum_duplicates()
            built[name] = (K2, perm)
            print(f"{T:>6g} {n:>9} {name:<16} {t:>8.3f}", flush=True)
        (Ka, pa), (Kb, pb) = built.values()
        same = all(np.array_equal(u, v) for u, v in ((Ka.indptr, Kb.indptr), (Ka.indices, Kb.indices),
                                                      (Ka.data, Kb.data), (pa, pb)))
        print(f"{T:>6g} {'':>9} the two assemblies give the same CSC arrays and order: {same}", flush=True)


if __name__ == "__main__":
    main()
