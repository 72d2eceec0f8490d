"""Continuation along a T-chain: an active-set corrector on the discrete KKT system, IPOPT as the fallback.

Why.  On the convex simple model IPOPT's interior point takes 15–20 iterations from any
start, a near-optimal one included, so continuation in T saved nothing (150 points: 2801
iterations continued against 2800 cold).  The discrete problem itself changes little from
one T to the next.  Measured on T = 4 … 43.5 in steps of 0.5 at 100 per turn (uniform
meshes), with each window indexed by (family, index) and X atoms mapped from the left end,
Y atoms from the right: from T = 19.5 on, every step kept the exact active set (2 windows
per atom), and every change of P only added the 4 windows of the two new atoms; below
T ≈ 19, x0 moves by 2–46·10⁻³ per step (up to 5 h), so the atoms cross nodes, and at T = 9
and 18 they sit on nodes (one window each, with satellites of 10⁻⁵–10⁻³ of the force).  The
KKT matrix, ordered along x with each window row at its end node, is banded one turn wide:
its LU fills 13.5 N entries (T = 43.5), one factorization costs O(N).

What.  :func:`correct` maps the previous point's atoms onto the new mesh, each by its anchor
(an X atom x0 + i keeps x, a Y atom x1 − i keeps T − x, a single contact point moves by
ΔT/2), extends or cuts the two trains when the interval's length passes a multiple of the
window (the structure theorem: that is where P changes), then runs Newton on the KKT system
of "min F_h subject to the active windows closed" (:func:`_kkt_solve`, one banded LU per
step; one step for a quadratic energy) inside an active-set loop (:data:`RULES`): first the KKT
polish's rules at its exact tolerances (atoms with a negative multiplier re-bracketed, all in
one round; then every violated window beside an atom copied along its shift chain), so the
rounds do not grow with the length; if they do not settle, the earlier rules (whole-atom
moves, accelerated walks, the most violated window of each run and its images, plain
primal–dual steps once an active set repeats, a second repeat ending them), then the exact
ones from that point.  A point is accepted only with a
certificate at the solver tolerance: feasibility, multiplier signs, complementarity,
stationarity per node ≤ tol, and, unless the problem is convex, the second-order check
(:func:`rodopt.kkt.second_order`).  It is the exact discrete KKT point: IPOPT's energy at
tol 1e-10 lies above it by its barrier error (up to 1.9e-9 relative at 100 per turn; at
tol 1e-12, 3e-11).

:class:`Corrector` is the method for a chain: the corrector, else IPOPT warm from the mapped
previous point (``"corrector→ipopt"``), else the cold solve (``"corrector→cold"``);
``Solution.method`` says which path produced the point and :meth:`Corrector.solve_with_stats`
also returns the cost (:class:`CorrectorStats`).  :class:`FromCoarse` is a cold solve in two
levels: IPOPT on a quarter of the nodes, then the corrector onto the fine mesh; a rod longer
than :data:`STRETCH_ABOVE` windows is solved that way at :data:`STRETCH_BASE` windows and its
active set stretched to the full length (:func:`stretch_active`), so the cost of the cold path
is the corrector's along the rod, not IPOPT's.

Scope: Problem (A) with ``>=`` windows and nothing else (no length or shortening, no
symmetric reduction, no finite box) and a previous solution with the same window length.
Anything else goes straight to the fallback (``reason`` says why).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .console import checkpoint
from .contact import ATOM_GAP
from .kkt import energy_derivatives, kkt_residual, second_order
from .kkt import chain_additions, rebracket, turn_maps, window_entries, window_runs
from .mesh import make_mesh, primitive, window_matrix
from .methods import Direct, Method, Warm
from .remap import Atoms, atoms_of, domain_length, map_active, map_guess, previous_active, stretch_active  # noqa: F401 (re-exported)
from .solution import Result, Solution, SolvePath
from .solve import SolverOptions, checked, solve_problem
from .tolerances import Tolerances
from .transcribe import Problem

# Atoms, atoms_of, map_active, map_guess, previous_active and stretch_active live in rodopt.remap
# and stay importable from here.
__all__ = ["Corrector", "FromCoarse", "default_method", "not_from_coarse", "refusal", "COARSE_MAX_NODES", "CorrectorStats",
           "correct", "coarse_per_turn", "STRETCH_ABOVE", "STRETCH_BASE", "RULES", "EXACT_ROUNDS",
           "EXACT_FIRST_ABOVE"]

#: Active-set rounds before the corrector gives up (T = 4 … 43.5 at 100 per turn: 0–2 at most
#: steps, 16–24 where the atoms land on nodes, at T = 9 and 18).
MAX_ROUNDS = 30

#: Rounds of :class:`FromCoarse` (the rules ``'walk'`` took 11 at T = 100, 24 at T = 200, 100 per turn).
MAX_ROUNDS_COARSE = 120

#: A quadratic energy's KKT solves border one factorization (:class:`_Bordered`): a new one when a
#: round brings more than BORDER_NEW columns or the border grows beyond BORDER_MAX.
BORDER_NEW, BORDER_MAX = 16, 96

#: From another resolution the corrector gives up when, after STALL_ROUNDS rounds, more than
#: STALL_FRACTION of the active windows still move: a whole train of atoms off by several windows
#: moves one window per round (T = 500 from 25 per turn: 640, 380, 350, 310, … of ~2000).
STALL_ROUNDS, STALL_FRACTION = 6, 0.1

#: An atom that walks the same way round after round moves 2, 4, 8, … cells (see :func:`_move_atoms`).
WALK_ACCELERATION = True

#: How far :func:`_images` may drift from a whole window per step on a stretched start, in
#: cells: the satellites of a long contact interval drift by 1–2 cells per turn.  Stretching
#: T = 100 at 100 per turn (linear solves for drift 0 / 1 / 2 / 3 / 5): to 400, 59 / 47 / 37 /
#: 37 / –; to 800, 100 / – / 49 / 45 / 50; to 1600, 104 / 51 / 50 / not settled in 120 rounds.
#: The T-chains keep exact images (T = 4.5 … 43.5 by 0.5: 122 linear solves, 140 with 3 cells).
IMAGE_DRIFT = 2

#: The active-set rules :func:`correct` tries, in order.  ``'exact'``: the KKT polish's
#: (:func:`rodopt.kkt.polish`) at its tolerances (:attr:`Tolerances.polish_exact`): signs first
#: (every atom with a negative multiplier re-bracketed, in one round), then every violated window
#: beside an atom, shadow or lone run, each copied along its shift chain while nearly closed.
#: ``'walk'``: the earlier rules (atoms moved whole, the most violated window of each run and its
#: images) to the certificate's tolerance, then the exact rules.  Why exact: the certificate's 1e-9
#: leaves the light multipliers of a long contact interval free at 1e-4 (T = 500, 1000 at 100 per
#: turn: a light atom split over windows 3–5 h apart, 995 and 1996 atoms for the theorem's 994 and
#: 1994).  Why chains: else a change crosses the interval one turn per round (32 rounds at T = 200).
RULES = ("exact", "walk")

#: Rules ``'walk'``: rounds of the exact rules after the loose point, past which it stands (T = 1600:
#: they end in a crawl, a window of B ≈ −1e-11 one turn further in per round, 56 rounds).
EXACT_ROUNDS = 30

#: :class:`FromCoarse` on a rod longer than this many windows keeps the ``'walk'`` rules' loose point
#: (T = 1600, 100 per turn: the exact rules did not settle in 120 rounds from the stretched start).
EXACT_FIRST_ABOVE = 1200.0

#: Newton steps per active set on a non-quadratic energy.
MAX_NEWTON = 25

@dataclass(frozen=True)
class CorrectorStats:
    """What one corrector step cost and how it ended.

    Attributes
    ----------
    path : str
        ``'corrector'`` (its own KKT point, certified), ``'corrector→ipopt'`` (IPOPT warm
        from the mapped previous point), ``'corrector→cold'`` (the cold method).
    linear_solves : int
        KKT systems the corrector solved (the fallback's not counted): one per Newton step,
        one per active-set round of a quadratic energy.
    factorizations : int
        Of those, the ones that took a new LU (the others bordered it, :class:`_Bordered`).
    rounds : int
        Active-set rounds after the first solve (0: the mapped set was right).
    changes : list of (added, dropped)
        Per round.
    mapped, active : int
        Windows in the mapped start set and in the final set.
    reason : str or None
        Why the corrector's point was not used (None when it was).
    residual : dict
        :func:`rodopt.kkt.kkt_residual` of the corrector's last point (empty if none).
    seconds : float
        Wall time of the corrector (mapping, solves, certificate).
    fallback_seconds : float
    ipopt_iterations : int
        Iterations of the fallback solves.
    stretched_from : float or None
        The length of the shorter rod :class:`FromCoarse` started from (None: the same T).
    """

    path: str
    linear_solves: int = 0
    factorizations: int = 0
    rounds: int = 0
    changes: list = field(default_factory=list)
    mapped: int = 0
    active: int = 0
    reason: str | None = None
    residual: dict = field(default_factory=dict)
    seconds: float = 0.0
    fallback_seconds: float = 0.0
    ipopt_iterations: int = 0
    stretched_from: float | None = None


# ---- Newton on the KKT system of a fixed active set ----------------------------------

class _Energy:
    """F_h, ∇F_h and the (tridiagonal) Hessian at u; for a quadratic energy evaluated once and then exact.

    A quadratic energy (:attr:`Model.quadratic`) is e₀ + g₀ᵀd + ½ dᵀH d in d = u − u₀ with a
    constant H, so the gradient at any u is one sparse product (at 10⁴ nodes the cell
    evaluation costs 8 ms, a third of a KKT solve).
    """

    def __init__(self, problem: Problem, u0: np.ndarray):
        self.problem, self.quadratic = problem, bool(problem.model.quadratic)
        self.u0 = np.asarray(u0, float).copy()
        self.e0, self.g0, self.H0 = energy_derivatives(problem, self.u0)
        self.H0 = self.H0.tocsr()

    def __call__(self, u: np.ndarray):
        if not self.quadratic:
            e, g, H = energy_derivatives(self.problem, u)
            return e, g, H.tocsr()
        d = u - self.u0
        Hd = self.H0 @ d
        return self.e0 + float(self.g0 @ d + 0.5 * d @ Hd), self.g0 + Hd, self.H0


def _factor(H: sp.csr_matrix, pairs: np.ndarray, W, N: int):
    """LU of the KKT matrix [[H_ff, W_fᵀ], [W_f, 0]] over the free nodes 1 … N−2, ordered along x.

    Each free node at its index, each window row just after its end node: the matrix is banded
    one turn wide and the factors fill O(N) (``benchmarks/kkt_factor.py``: 24–31 N entries at
    T = 100, 400, 100 per turn, against 35–39 N in SuperLU's COLAMD order).  `W` is the window
    matrix or ``(x, None)`` (its entries from the pairs, :func:`rodopt.kkt.window_entries`).
    Returns solve(rhs) for 1-D or 2-D right-hand sides, or None if the matrix is singular.
    """
    n, m = N - 2, pairs.shape[0]
    ends = pairs[:, 1]
    if isinstance(W, tuple) and (m < 2 or bool(np.all(ends[1:] >= ends[:-1]))):
        K, perm = _along_x_sorted(H, pairs, W[0], N)
    else:
        K, perm = _along_x(H, pairs, W, N)
    try:
        lu = spla.splu(K, permc_spec="NATURAL")
    except RuntimeError:                      # "Factor is exactly singular": a dependent active set
        return None

    def solve(rhs):
        out = np.empty_like(rhs)
        out[perm] = lu.solve(np.ascontiguousarray(rhs[perm]))
        return out
    return solve


def _along_x(H, pairs: np.ndarray, W, N: int):
    """(K in CSC, perm) for :func:`_factor`, any window order: every entry placed by its position along x."""
    n, m = N - 2, pairs.shape[0]
    # position of each unknown in the order along x: node k ↦ key k, window row ↦ its end + 0.25
    key = np.concatenate([np.arange(1, N - 1, dtype=float), pairs[:, 1] + 0.25])
    perm = np.argsort(key, kind="stable")
    pos = np.empty_like(perm)
    pos[perm] = np.arange(perm.size)
    Hc = H[1:-1, 1:-1].tocoo() if not isinstance(H, sp.coo_matrix) else H
    if isinstance(W, tuple):                  # (x, None): the entries straight from the pairs
        wr, wc, wv = window_entries(W[0], pairs)
    else:
        Wc = W[:, 1:-1].tocoo()
        wr, wc, wv = Wc.row, Wc.col, Wc.data
    rows = np.concatenate([Hc.row, n + wr, wc])
    cols = np.concatenate([Hc.col, wc, n + wr])
    vals = np.concatenate([Hc.data, wv, wv])
    return sp.csc_matrix((vals, (pos[rows], pos[cols])), shape=(n + m, n + m)), perm


def _along_x_sorted(H, pairs: np.ndarray, x: np.ndarray, N: int):
    """:func:`_along_x` for windows sorted by their end node: the same matrix, built column-wise.

    With the ends sorted the order along x needs no sort (window j sits after the free nodes up
    to its end and the j windows before it), and the window columns come out of
    :func:`rodopt.kkt.window_entries` row by row in that order, so their CSC arrays are written
    directly and the window rows are their transpose; the COO round trip of :func:`_along_x`
    (a sort of every entry) was a third of a factorization at 8·10⁴ nodes.
    """
    n, m = N - 2, pairs.shape[0]
    ends = pairs[:, 1]
    upto = np.cumsum(np.bincount(ends, minlength=N))          # windows ending at or before node k
    pos_node = np.arange(n) + upto[:n]                        # free node k + 1: k nodes and upto[k] windows before it
    pos_w = np.minimum(ends, n) + np.arange(m)
    perm = np.empty(n + m, dtype=np.intp)
    perm[pos_node] = np.arange(n)
    perm[pos_w] = n + np.arange(m)
    wr, wc, wv = window_entries(x, pairs)
    per_col = np.zeros(n + m, dtype=np.int64)
    per_col[pos_w] = np.bincount(wr, minlength=m)
    indptr = np.concatenate([[0], np.cumsum(per_col)])
    Wt = sp.csc_matrix((wv, pos_node[wc], indptr), shape=(n + m, n + m))      # the window columns
    Hc = H[1:-1, 1:-1].tocoo() if not isinstance(H, sp.coo_matrix) else H
    Hp = sp.csc_matrix((Hc.data, (pos_node[Hc.row], pos_node[Hc.col])), shape=(n + m, n + m))
    return (Hp + Wt + Wt.T.tocsc()).tocsc(), perm


def _kkt_solve(H: sp.csr_matrix, pairs: np.ndarray, W: sp.csr_matrix, N: int, rhs_u: np.ndarray,
               rhs_w: np.ndarray):
    """Solve [[H_ff, W_fᵀ], [W_f, 0]] [du; y] = [rhs_u; rhs_w] (:func:`_factor`); (du, y) or None."""
    solve = _factor(H, pairs, W, N)
    if solve is None:
        return None
    sol = solve(np.concatenate([rhs_u, rhs_w]))
    if not np.all(np.isfinite(sol)):
        return None
    return sol[: N - 2], sol[N - 2:]


class _Bordered:
    """The KKT solves of a quadratic energy on a sequence of active sets: one LU, the changes as a border.

    With H constant the KKT system of an active set A differs from that of a base set A₀
    only in the windows added (E, in A and not in A₀: rows [W_e, 0]) and dropped (D, in A₀ and not in A: the
    condition y_d = 0, which frees row d).  Bordering K₀ with those k columns C,

        [K₀  C] [v]   [b]
        [Cᵀ  0] [z] = [c],     S = Cᵀ K₀⁻¹ C,   S z = Cᵀ K₀⁻¹ b − c,   v = K₀⁻¹ (b − C z),

    costs one solve with K₀'s factors per new column and a k × k system, instead of a new
    LU (at 5·10⁴ nodes a factorization takes 0.26 s, a solve a few ms).  A new base is
    factorized when a round brings more than :data:`BORDER_NEW` columns or the border
    exceeds :data:`BORDER_MAX`, or when S is singular.
    """

    def __init__(self, problem: Problem, energy: "_Energy", u0: np.ndarray):
        self.problem, self.energy = problem, energy
        self.u0 = np.asarray(u0, float).copy()
        _, g0, self.H = energy(self.u0)
        self.rhs_u = -g0[1:-1]
        self.Hc = self.H[1:-1, 1:-1].tocoo()
        self.zeta0 = primitive(problem.mesh.x, self.u0)        # W u₀ = ζ₀(end) − ζ₀(start)
        self.N = problem.mesh.n
        self.base = None
        self.factorizations = 0

    def _rebase(self, active: np.ndarray) -> bool:
        mesh = self.problem.mesh
        pairs = self.problem.windows[active]
        solve = _factor(self.Hc, pairs, (mesh.x, None), self.N)
        self.factorizations += 1
        if solve is None:
            self.base = None
            return False
        idx = np.flatnonzero(active)
        row = np.full(active.size, -1)
        row[idx] = np.arange(idx.size)
        v0 = solve(np.concatenate([self.rhs_u, -(self.zeta0[pairs[:, 1]] - self.zeta0[pairs[:, 0]])]))
        self.base = dict(active=active.copy(), row=row, solve=solve, v0=v0, cols={})
        return bool(np.all(np.isfinite(v0)))

    def solve(self, active: np.ndarray):
        """(u, f on every window) for the KKT point of `active`, or None if its system is singular."""
        n = self.N - 2
        if self.base is None:
            if not self._rebase(active):
                return None
        b = self.base
        E = np.flatnonzero(active & ~b["active"])
        D = np.flatnonzero(b["active"] & ~active)
        new = [("e", j) for j in E if ("e", j) not in b["cols"]] + [("d", j) for j in D if ("d", j) not in b["cols"]]
        if len(new) > BORDER_NEW or E.size + D.size > BORDER_MAX:
            if not self._rebase(active):
                return None
            b, E, D, new = self.base, np.zeros(0, int), np.zeros(0, int), []
        mesh = self.problem.mesh
        if E.size:
            WEf = window_matrix(mesh.x, self.problem.windows[E]).tocsr()
            WE, WEb = WEf[:, 1:-1], WEf[:, [0, WEf.shape[1] - 1]]
        if new:
            C = np.zeros((b["v0"].size, len(new)))
            ce = [c for c, (kind, _) in enumerate(new) if kind == "e"]
            if ce:
                # the new windows' rows in one sparse matrix (one per column was a third of a round)
                w = window_matrix(mesh.x, self.problem.windows[[new[c][1] for c in ce]]).tocsr()[:, 1:-1].tocoo()
                C[w.col, np.asarray(ce)[w.row]] = w.data
            for c, (kind, j) in enumerate(new):
                if kind == "d":
                    C[n + b["row"][j], c] = 1.0
            Z = np.ascontiguousarray(b["solve"](C).T)          # one contiguous row per column
            for c, k in enumerate(new):
                b["cols"][k] = Z[c]
        v = b["v0"]
        z = np.zeros(0)
        if E.size + D.size:
            keys = [("e", j) for j in E] + [("d", j) for j in D]
            Z = [b["cols"][k] for k in keys]

            def Ct(X):                                   # Cᵀ X for a vector
                top = WE @ X[:n] if E.size else np.zeros(0)
                return np.concatenate([top, X[n + b["row"][D]]]) if D.size else top

            # column by column: stacking the border (up to BORDER_MAX columns of N) each round
            # cost a fifth of a long rod's corrector
            S = np.column_stack([Ct(zc) for zc in Z])
            c = np.concatenate([-(WE @ self.u0[1:-1] + WEb @ self.u0[[0, -1]]) if E.size
                                else np.zeros(0), np.zeros(D.size)])
            try:
                z = np.linalg.solve(S, Ct(v) - c)
            except np.linalg.LinAlgError:
                if not self._rebase(active):
                    return None
                return self.solve(active)
            v, tmp = v.copy(), np.empty_like(v)
            for zc, zk in zip(Z, z):
                v -= np.multiply(zc, zk, out=tmp)
        if not np.all(np.isfinite(v)):
            return None
        u = self.u0.copy()
        u[1:-1] += v[:n]
        f = np.zeros(active.size)
        keep = np.flatnonzero(b["active"] & active)
        f[keep] = -v[n + b["row"][keep]]
        f[E] = -z[:E.size]
        return u, f


def _newton(problem: Problem, energy: _Energy, u: np.ndarray, active: np.ndarray):
    """Newton on min F_h(u) s.t. the windows of `active` closed and the end values held.

    Returns (u, f on the active windows, solves, converged, F_h(u), ∇F_h(u)).  A quadratic
    energy takes one solve; otherwise Newton stops when the KKT residual reaches rounding
    level or stops shrinking once small.
    """
    mesh = problem.mesh
    N = mesh.n
    pairs = problem.windows[active]
    W = window_matrix(mesh.x, pairs).tocsr()
    f = np.zeros(pairs.shape[0])
    solves, prev = 0, np.inf
    e, g, H = energy(u)
    for it in range(MAX_NEWTON + 1):
        if solves:
            if energy.quadratic:
                return u, f, solves, True, e, g
            r = np.concatenate([(g - W.T @ f)[1:-1], W @ u])
            size = float(np.abs(r).max())
            scale = max(1.0, float(np.abs(g).max()))
            if size <= 1e-12 * scale or (size < 1e-8 * scale and size > 0.5 * prev):
                return u, f, solves, True, e, g
            if not np.isfinite(size) or size > 1e3 * prev:
                return u, f, solves, False, e, g
            prev = size
        if it == MAX_NEWTON:
            break
        out = _kkt_solve(H, pairs, W, N, -g[1:-1], -(W @ u))
        solves += 1
        if out is None:
            return u, f, solves, False, e, g
        du, y = out
        u = u.copy()
        u[1:-1] += du
        f = -y                                     # stationarity ∇F = Wᵀ f: f is the contact force
        e, g, H = energy(u)
    return u, f, solves, False, e, g


def _most_violated(starts: np.ndarray, B: np.ndarray, violated: np.ndarray, h: float,
                   active: np.ndarray | None = None) -> np.ndarray:
    """One window of each run of violated windows (runs split at gaps > 1.5 h).

    The end of the run next to an active window when there is one (the atom there needs
    one more window: just after a change of P an atom sits on three, and the most violated
    window lies between the atoms, where closing it forces negative multipliers — T = 20.75
    → 20.7 at 100 per turn cycled for 30 rounds that way), else the most violated window.
    Never whole runs: closing every violated window of a contact interval excites the
    alternating multiplier mode that only the ends of the interval control (rodopt.kkt).
    """
    idx = np.flatnonzero(violated)
    out = np.zeros_like(violated)
    M = violated.size
    if idx.size:
        for run in np.split(idx, np.flatnonzero(np.diff(starts[idx]) > 1.5 * h) + 1):
            a, b = run[0], run[-1]
            beside = []
            if active is not None:
                if a > 0 and active[a - 1] and starts[a] - starts[a - 1] <= 1.5 * h:
                    beside.append(a)
                if b < M - 1 and active[b + 1] and starts[b + 1] - starts[b] <= 1.5 * h:
                    beside.append(b)
            if beside:
                out[min(beside, key=lambda j: B[j])] = True
            else:
                out[run[np.argmin(B[run])]] = True
    return out


def _images(add: np.ndarray, active: np.ndarray, B: np.ndarray, starts: np.ndarray, w: float, h: float,
            drift: int = 0) -> np.ndarray:
    """The windows whole turns away (± `drift` cells) from each window in `add` whose B is negative, as far as it stays so.

    Closing a window inside a long contact interval pushes B below 0 one turn further on
    (the KKT system couples each turn to the next), so without this a front of violated
    windows of 1e-9 – 4e-9 crossed the interval one turn per round (T = 200, 100 per turn:
    47 solves from the coarse start, 25 with the images; T = 100: 17 and 12).
    """
    out = np.zeros_like(add)
    reach = (drift + 1e-6) * h
    for j in np.flatnonzero(add):
        for step in (w, -w):
            s = starts[j] + step
            while True:
                lo = int(np.searchsorted(starts, s - reach))
                hi = int(np.searchsorted(starts, s + reach, side="right"))
                if lo >= hi or active[lo:hi].any():
                    break
                k = lo + int(np.argmin(B[lo:hi]))
                if not B[k] < 0:
                    break
                out[k] = True
                s = starts[k] + step            # (the next image from this one: the chain drifts)
    return out & ~add


def _move_atoms(active: np.ndarray, f: np.ndarray, starts: np.ndarray, h: float, eps: float,
                previous: np.ndarray | None = None, streak=None, streak_dir=None):
    """Windows to drop and to add so that each atom with a negative multiplier sits where its multipliers put it.

    An atom (active windows at most 2.5 h apart) with a negative multiplier is a point mass
    at z = Σ s_i f_i / Σ f_i (the first moment of its multipliers, which the Newton solve
    gets right whatever windows carry it).  If z lies outside the span of its windows, the
    atom moves whole to the two windows around z, in one round (dropping the negative
    window alone leaves the atom on one window and the next round adds a window on *each*
    side, one of them wrong); if z lies inside, its negative windows just leave (an atom on
    a node is carried by one window).  An atom whose total multiplier is not positive
    leaves whole.  An atom that would move back to windows it left in the `previous` round
    keeps its windows and gains those.

    With `streak` and `streak_dir` (per window: how many consecutive rounds the atom now on
    it has moved, and which way; updated in place) an atom that moves the same way as in
    the round before goes 2ⁿ times as far after n such rounds: the first moment of an atom on
    the wrong windows lies only about one cell beyond them, so an atom several cells off
    walked one cell per round (T = 200 from 25 to 100 per turn: atoms walking 20–25 cells,
    64 linear solves in all; 33 with the doubling).  An overshoot comes back the same way.
    """
    drop = np.zeros_like(active)
    add = np.zeros_like(active)
    idx = np.flatnonzero(active)
    if idx.size == 0:
        if streak is not None:
            streak[:], streak_dir[:] = 0, 0.0
        return drop, add
    M = active.size
    if streak is not None:
        walked, walked_dir = np.zeros_like(streak), np.zeros_like(streak_dir)
    bounds = np.concatenate([[0], np.flatnonzero(np.diff(starts[idx]) > ATOM_GAP * h * (1 + 1e-9)) + 1, [idx.size]])
    group = np.cumsum(np.isin(np.arange(idx.size), bounds[1:-1]))
    # only the atoms with a negative multiplier (a long rod has thousands of atoms, a round moves a few)
    for a in np.unique(group[f[idx] < -eps]):
        g = idx[bounds[a]:bounds[a + 1]]
        neg = f[g] < -eps
        mass = float(f[g].sum())
        if mass <= eps:
            drop[g] = True
            continue
        z = float(starts[g] @ f[g]) / mass
        if starts[g[0]] - 1e-9 * h <= z <= starts[g[-1]] + 1e-9 * h:
            drop[g[neg]] = True
            continue
        c = float(starts[g].mean())
        n_walk = int(streak[g].max()) if streak is not None else 0
        if n_walk and np.sign(z - c) == streak_dir[g[np.argmax(streak[g])]]:
            # it moved this way last round too: a walk of one cell per round, accelerated
            z = c + (z - c) * 2.0 ** n_walk
        else:
            n_walk = 0
        k = int(np.clip(np.searchsorted(starts, z) - 1, 0, M - 2))      # starts[k] <= z < starts[k + 1]
        new = np.array([k, k + 1])
        if streak is not None:
            walked[new], walked_dir[new] = n_walk + 1, np.sign(z - c)
        if previous is not None and np.any(previous[new] & ~active[new]):
            # back to where it came from last round (an atom on a node, its moment on one side
            # and then the other): it keeps both, and the next round drops what is negative
            add[new[~active[new]]] = True
            continue
        drop[g] = True
        drop[new] = False
        add[new[~active[new]]] = True
    if streak is not None:
        # only consecutive moves count
        streak[:], streak_dir[:] = np.where(add, walked, 0), np.where(add, walked_dir, 0.0)
    return drop, add


def refusal(problem: Problem) -> str | None:
    """Why the corrector cannot solve `problem` from any previous point (None when it can):
    :meth:`Corrector.accepts`, the one statement of its scope."""
    if problem.kind != ">=" or len(problem.constraints) != 1:
        others = [c.name for c in problem.constraints if c.name != "windows"]
        return ("the corrector handles Problem (A) with '>=' windows and no other constraint (got "
                + (", ".join(others) if others else f"windows of kind {problem.kind!r}") + ")")
    if problem.symmetric:
        return "the corrector does not handle the symmetric reduction"
    if np.isfinite(problem.bounds[0]) or np.isfinite(problem.bounds[1]):
        return "the corrector does not handle box bounds on u"
    return None


def _applicable(problem: Problem, previous: Solution) -> str | None:
    """Why the corrector cannot take this step (None when it can): its :func:`refusal` of the problem,
    then what it needs of the previous point."""
    why = refusal(problem)
    if why is not None:
        return why
    if previous is None or not previous.success:
        return "no successful previous point"
    if previous.force.size != previous.window_start.size or previous.window_start.size == 0:
        return "the previous point has no window multipliers"
    if abs(float(previous.window_end[0] - previous.window_start[0]) - problem.mesh.window) > 1e-12:
        return "the previous point has another window length"
    return None


def _qp_step(qp: "_Bordered", energy: "_Energy", u: np.ndarray, active: np.ndarray):
    """:func:`_newton`'s record for a quadratic energy, from the bordered solver (one linear solve)."""
    out = qp.solve(active)
    if out is None:
        return u, np.zeros(int(active.sum())), 1, False, None, None
    un, f = out
    e, g, _ = energy(un)
    return un, f[active], 1, True, e, g


def _certificate(problem: Problem, u: np.ndarray, f: np.ndarray, zeta: np.ndarray, grad: np.ndarray, tol: float):
    """(kkt_residual, failed checks) of the KKT point (u, f) at the solver tolerance `tol`."""
    mesh = problem.mesh
    res = kkt_residual(problem, u, f)
    fmax = float(np.abs(f).max()) if f.size else 0.0
    t = Tolerances.for_solution(tol, mesh.x, u, zeta, h=mesh.h)
    per_node = res["stationarity"] * float(mesh.cells.mean())      # kkt_residual's is per unit x
    fails = [name for name, val, lim in (
        ("feasibility", res["primal"], t.feasibility),
        ("multiplier signs", res["dual"], t.multiplier_sign(fmax)),
        ("complementarity", res["complementarity"], t.complementarity(fmax)),
        ("stationarity", per_node, tol * max(1.0, fmax, float(np.abs(grad).max()))),
    ) if not val <= lim]
    return res, fails


def correct(problem: Problem, previous: Solution, options: SolverOptions | None = None,
            before: Solution | None = None, max_rounds: int = MAX_ROUNDS,
            start: np.ndarray | None = None, image_drift: int = 0, rules: str = "exact",
            exact_rounds: int = EXACT_ROUNDS) -> tuple[Solution | None, CorrectorStats]:
    """The KKT point of `problem` continued from `previous` (a solution at a nearby T), or None.

    Parameters
    ----------
    problem : Problem
    previous : Solution
        The last point of the chain (any method: its active windows by
        :func:`previous_active`), or a solution of the same T on a coarser mesh.
    options : SolverOptions, optional
        ``tol`` sets the certificate's tolerances.
    before : Solution, optional
        The point before `previous`: a secant for the atoms' drift and for the Newton start.
        Measured not to help on the simple model or the rod (fewer solves without it: 197
        against 202 on 64 steps of 0.25, 58 against 60 on the rod chain T = 3.5 … 8).
    max_rounds : int
    start : ndarray of bool, optional
        The start active set (one per window of `problem`), instead of :func:`map_active`'s
        (:func:`stretch_active` for a longer rod).
    image_drift : int
        Cells a chain of violated windows may drift per window (:func:`_images`;
        :data:`IMAGE_DRIFT` for a stretched start; rules ``'walk'`` only).
    rules : {'exact', 'walk'}
        The active-set rules (:data:`RULES`).
    exact_rounds : int
        Rules ``'walk'``: rounds of the exact rules after the loose point (:data:`EXACT_ROUNDS`;
        0: the loose point).

    Returns
    -------
    (Solution or None, CorrectorStats)
        The certified point (``method='corrector'``), or None with the reason in the stats.
    """
    options = options or SolverOptions()
    t0 = time.perf_counter()
    why = _applicable(problem, previous)
    if why is not None:
        return None, CorrectorStats("corrector", reason=why, seconds=time.perf_counter() - t0)
    mesh = problem.mesh
    x, pairs, tol = mesh.x, problem.windows, options.tol
    u = map_guess(previous, x, mesh.T)
    if before is not None and domain_length(before) != domain_length(previous) and not problem.model.quadratic:
        # secant predictor for the Newton start (a quadratic energy does not need one)
        u = u + (u - map_guess(before, x, mesh.T)) * (mesh.T - domain_length(previous)) / (domain_length(previous) - domain_length(before))
    u[0], u[-1] = problem.u_left, problem.u_right
    energy = _Energy(problem, u)
    qp = _Bordered(problem, energy, u) if energy.quadratic else None
    active = map_active(previous, problem, before) if start is None else np.asarray(start, bool).copy()
    mapped = int(active.sum())
    coarse = previous.per_turn != mesh.per_turn          # a start from another resolution
    starts = x[pairs[:, 0]]
    # Active-set rounds.  Signs first: while a multiplier is negative, the atoms move
    # (:func:`_move_atoms`) and nothing else enters — the violations beside an atom on the
    # wrong windows are that configuration's, and closing them adds windows that later rounds
    # remove one cell at a time (20–40 rounds at the P changes below T = 19, 100 per turn).
    # Once every sign is right, the most violated window of each run of violated windows
    # enters.  When an active set repeats, the rounds go on in 'plain' mode (negative windows
    # just leave); a repeat there ends the corrector.  Newton results are kept per active set.
    seen, cache, changes, solves, last = set(), {}, [], 0, None
    mode = "exact" if rules == "exact" else "move"
    walk = (np.zeros(pairs.shape[0], int), np.zeros(pairs.shape[0])) if WALK_ACCELERATION else (None, None)
    reason, f_all, B, zeta = None, np.zeros(pairs.shape[0]), None, None
    e = grad = None
    loose = None            # rules 'walk': the point settled at the certificate's tolerance
    nxt, prv = turn_maps(pairs, mesh.n)
    dropped = np.zeros(pairs.shape[0], bool)
    signs_first = True
    for rnd in range(max_rounds + 1):
        checkpoint()                        # a requested stop, between two rounds
        key = active.tobytes()
        if (mode, key) in seen:
            if mode == "exact":
                if loose is None:
                    reason = f"the active set cycled after {rnd} rounds"
                break                      # (else the loose point stands, below)
            if mode == "plain":
                reason = f"the active set cycled after {rnd} rounds"
                break
            mode = "plain"
        seen.add((mode, key))
        if key not in cache:
            cache[key] = _qp_step(qp, energy, u, active) if qp is not None else _newton(problem, energy, u, active)
            solves += cache[key][2]
        un, fa, _, ok, e, grad = cache[key]
        if not ok:
            reason = f"Newton did not converge on the active set of round {rnd}"
            break
        f_all = np.zeros(pairs.shape[0])
        f_all[active] = fa
        zeta = primitive(x, un)
        B = zeta[pairs[:, 1]] - zeta[pairs[:, 0]]
        t = Tolerances.for_solution(tol, x, un, zeta, h=mesh.h)
        u = un                  # (a non-quadratic energy: the next Newton starts here)
        if mode == "exact":
            if loose is not None and len(changes) - loose[6] >= exact_rounds:
                break                      # the loose point stands (see EXACT_ROUNDS)
            eps_f = t.polish_exact_multiplier(float(np.abs(fa).max()) if fa.size else 0.0)
            neg = active & (f_all < -eps_f)
            new = active.copy()
            runs = window_runs(starts, np.flatnonzero(active), ATOM_GAP * mesh.h)
            for run in runs:
                if neg[run].any():
                    rebracket(starts, f_all, run, eps_f, mesh.h, new)
            if signs_first and neg.any() and not np.array_equal(new, active) and ("exact", new.tobytes()) not in seen:
                changes.append((int((new & ~active).sum()), int((active & ~new).sum())))
                last, active = active, new
                continue
            signs_first = False
            new |= chain_additions(starts, B, f_all, active, runs, t.polish_exact, mesh.h, nxt, prv, dropped)
            dropped = neg
            if np.array_equal(new, active):
                loose = None
                break
            changes.append((int((new & ~active).sum()), int((active & ~new).sum())))
            last, active = active, new
            continue
        eps_f = t.multiplier_sign(float(np.abs(fa).max()) if fa.size else 0.0)
        if mode == "move":
            drop, moved = _move_atoms(active, f_all, starts, mesh.h, eps_f, last, *walk)
        else:
            drop, moved = active & (f_all < -eps_f), np.zeros_like(active)
        violated = ~active & ~moved & (B < -t.polish_violation) & (not drop.any())
        add = _most_violated(starts, B, violated, mesh.h, active)
        if add.any():
            add |= _images(add, active, B, starts, mesh.window, mesh.h, image_drift)
        add |= moved
        if not drop.any() and not add.any():
            # settled at the certificate's tolerance: on to the exact one
            loose = (active.copy(), un, f_all, zeta, B, grad, len(changes))
            mode = "exact"
            continue
        changes.append((int(add.sum()), int(drop.sum())))
        if coarse and rnd >= STALL_ROUNDS and int(moved.sum()) > STALL_FRACTION * max(1, int(active.sum())):
            reason = (f"{int(moved.sum())} windows still moving after {rnd} rounds (the start is too far "
                      "off: the atoms move one window per round)")
            break
        last, active = active, (active & ~drop) | add
    else:
        if loose is None:
            reason = f"no settled active set in {max_rounds} rounds"
    if loose is not None and reason is None:
        # the exact rules did not settle from the loose point: that point, certified as before
        active, u, f_all, zeta, B, grad, _ = loose
    stats = dict(linear_solves=solves, factorizations=qp.factorizations if qp is not None else solves,
                 rounds=len(changes), changes=changes, mapped=mapped, active=int(active.sum()))
    if reason is not None:
        return None, CorrectorStats("corrector", reason=reason, seconds=time.perf_counter() - t0, **stats)
    # ---- the certificate, at the solver tolerance -------------------------------------
    res, fails = _certificate(problem, u, f_all, zeta, grad, tol)
    if fails and qp is not None and (qp.base is None or not np.array_equal(qp.base["active"], active)):
        # the bordered solve was not accurate enough: the final active set factorized afresh
        qp._rebase(active)
        out = _qp_step(qp, energy, u, active)
        stats["linear_solves"] += 1
        stats["factorizations"] += 1
        if out[3]:
            u, f_all = out[0], np.zeros(pairs.shape[0])
            f_all[active] = out[1]
            zeta = primitive(x, u)
            B = zeta[pairs[:, 1]] - zeta[pairs[:, 0]]
            res, fails = _certificate(problem, u, f_all, zeta, out[5], tol)
    if not fails and not problem.convex:
        so = second_order(problem, u, f_all)
        if not so.local_min:
            fails.append(f"second order (min eigenvalue {so.min_eig:.3g})")
    if fails:
        return None, CorrectorStats("corrector", reason="certificate failed: " + ", ".join(fails), residual=res,
                                    seconds=time.perf_counter() - t0, **stats)
    energy_u = energy_derivatives(problem, u)[0]          # F_h itself, not the expansion
    seconds = time.perf_counter() - t0
    sol = Solution(x=x, u=u, zeta=zeta, window_start=starts, window_end=x[pairs[:, 1]], B=B, force=f_all,
                   energy=float(energy_u), result=Result.SUCCESS, status="Corrector_Succeeded",
                   iterations=stats["linear_solves"], build_seconds=0.0, solve_seconds=seconds, tol=tol,
                   per_turn=mesh.per_turn,
                   method="corrector", path=SolvePath.CORRECTOR, exact_multipliers=True)
    sol = checked(problem, sol)
    if not sol.success:                                  # (the certificate already checked the windows)
        return None, CorrectorStats("corrector", reason=f"re-check failed: {sol.result.value}", residual=res,
                                    seconds=seconds, **stats)
    return sol, CorrectorStats("corrector", residual=res, seconds=seconds, **stats)


# ---- the methods ---------------------------------------------------------------------

@dataclass(frozen=True)
class Corrector(Method):
    """Continue from `previous` (a solution at a nearby T): the active-set corrector, else IPOPT, else cold.

    The corrector (:func:`correct`) returns a certified KKT point of the discrete problem;
    when it cannot (an event it does not resolve in ``max_rounds``, a failed certificate,
    a problem it does not handle), IPOPT starts warm from `previous` mapped onto the new
    mesh (:class:`~rodopt.methods.Warm`), and if that fails too, `cold` solves from scratch.
    ``Solution.method`` is ``'corrector'``, ``'corrector→ipopt'`` or ``'corrector→cold'``;
    :meth:`solve_with_stats` also returns the cost (:class:`CorrectorStats`).

    Parameters
    ----------
    previous : Solution
    before : Solution, optional
        The point before `previous` (secant predictor; see :func:`correct`).
    cold : Method, optional
        The last resort (default :class:`~rodopt.methods.Direct`).
    max_rounds : int
    rules, exact_rounds : tuple of str, int
        The rules tried in turn (:data:`RULES`) and :func:`correct`'s `exact_rounds`.
    """

    previous: Solution
    before: Solution | None = None
    cold: Method | None = None
    max_rounds: int = MAX_ROUNDS
    rules: tuple = RULES
    exact_rounds: int = EXACT_ROUNDS
    name = "corrector"

    def accepts(self, problem):
        return refusal(problem)

    def solve(self, problem, options=None):
        return self.solve_with_stats(problem, options)[0]

    def solve_with_stats(self, problem: Problem, options: SolverOptions | None = None
                         ) -> tuple[Solution, CorrectorStats]:
        """The solution and what it cost (:class:`CorrectorStats`)."""
        options = options or SolverOptions()
        spent = [0, 0]
        for rules in self.rules:
            sol, st = correct(problem, self.previous, options, self.before, self.max_rounds, rules=rules,
                              exact_rounds=self.exact_rounds)
            st = replace(st, linear_solves=st.linear_solves + spent[0], factorizations=st.factorizations + spent[1])
            if sol is not None:
                return sol, st
            if _applicable(problem, self.previous) is not None:
                break
            spent = [st.linear_solves, st.factorizations]
        # a refusal (not a failed step) is reported on the solution the fallback gives
        why = self.accepts(problem)
        declined = {self.name: why} if why is not None else {}
        t1, its = time.perf_counter(), 0
        if self.previous is not None and self.previous.success:
            sol = Warm(map_guess(self.previous, problem.mesh.x, problem.mesh.T)).solve(problem, options)
            its += sol.iterations
            if sol.success:
                return replace(sol, method="corrector→ipopt", path=SolvePath.CORRECTOR_IPOPT, declined=declined), \
                    replace(st, path="corrector→ipopt", fallback_seconds=time.perf_counter() - t1, ipopt_iterations=its)
        sol = (self.cold or Direct()).solve(problem, options)
        its += sol.iterations
        return replace(sol, method="corrector→cold", path=SolvePath.COLD, declined=declined), \
            replace(st, path="corrector→cold", fallback_seconds=time.perf_counter() - t1, ipopt_iterations=its)


#: :class:`FromCoarse` on a rod longer than STRETCH_ABOVE windows first solves a rod of
#: STRETCH_BASE … STRETCH_BASE + 1 windows (T minus whole windows) and stretches its active set
#: (:func:`stretch_active`): the coarse solve of a long rod costs IPOPT's O(N^1.5) and its atoms
#: land on the wrong fine windows along the whole rod (T = 400 from 25 per turn: 500 windows
#: still moving after 120 rounds), while a stretched start is wrong only near the ends.
STRETCH_ABOVE, STRETCH_BASE = 200.0, 100.0

#: :class:`FromCoarse` is the default cold path of a convex quadratic Problem (A) up to this
#: many nodes (None: at every size).  Measured against IPOPT, same process, one solve each
#: (simple model, 100 per turn unless noted): 0.14–0.59× from 531 to 20 001 nodes (T = 20 at 400
#: and 800 per turn: 0.29×, 0.23×), 1.22× where the corrector falls back next to a change of P
#: (T = 19.64).  The cap of 25 000 nodes went with the exact rules (:data:`RULES`; at T = 500 and
#: 1000 the theorem's atom count failed), see ``benchmarks/scaling.py --large``.
COARSE_MAX_NODES = None


def default_method(problem: Problem) -> Method:
    """The cold path rodopt takes for `problem`: :class:`FromCoarse` or :class:`~rodopt.methods.Direct`.

    FromCoarse for a convex quadratic energy (found symbolically) with '>=' windows and no
    other constraint, no symmetric reduction, no box, at least 50 nodes per turn (the coarse
    level is a quarter of them, at least 25) and at most :data:`COARSE_MAX_NODES` nodes (None:
    no limit); IPOPT (Direct) otherwise.
    """
    return FromCoarse() if not_from_coarse(problem) is None else Direct()


def not_from_coarse(problem: Problem) -> str | None:
    """Why :func:`default_method` does not take :class:`FromCoarse` for `problem` (None when it does).

    The two-level path must accept the problem (:meth:`FromCoarse.accepts`: the corrector's scope)
    and be the faster one, which it is measured to be (``benchmarks/peers.py --goal``) for a
    convex quadratic energy on a mesh at least twice as fine as the coarse level, up to
    :data:`COARSE_MAX_NODES` nodes, with windows.
    """
    why = FromCoarse().accepts(problem)
    if why is not None:
        return why
    m = problem.mesh
    if not (bool(getattr(problem.model, "quadratic", False)) and problem.convex):
        return "the energy is not a convex quadratic"
    if m.per_turn < 2 * coarse_per_turn(m.per_turn):
        return (f"the mesh ({m.per_turn} per turn) is not twice as fine as the coarse level "
                f"({coarse_per_turn(m.per_turn)} per turn)")
    if COARSE_MAX_NODES is not None and m.n > COARSE_MAX_NODES:
        return f"{m.n} nodes, above COARSE_MAX_NODES = {COARSE_MAX_NODES}"
    if not m.pairs.size:
        return "the mesh has no windows"
    return None


def coarse_per_turn(per_turn: int) -> int:
    """The resolution :class:`FromCoarse` solves first: a quarter of `per_turn`, at least 25 (at 10 per turn the
    atoms of T = 20 were too far off for 60 rounds)."""
    return max(25, per_turn // 4)


@dataclass(frozen=True)
class FromCoarse(Method):
    """A cold solve in two levels: IPOPT on a coarser mesh of the same T, then the corrector onto the problem's mesh.

    The coarse solve costs a fraction of the fine one (a quarter of the nodes) and places
    every atom within a coarse cell; the corrector moves each atom to its fine windows in a
    few rounds and certifies the exact discrete KKT point.  If the corrector fails, IPOPT
    solves the fine problem warm from the coarse solution, then cold.  ``Solution.method``
    is ``'coarse→corrector'`` (or ``…→ipopt``, ``…→cold``).  The default cold path of a
    convex quadratic problem (:func:`default_method`); ``benchmarks/peers.py --goal``
    measures it against IPOPT and the peers.

    A rod longer than `stretch_above` windows is solved first on a rod of
    :data:`STRETCH_BASE` … STRETCH_BASE + 1 windows (T minus whole windows, the same mesh
    resolution, by this method), whose active set :func:`stretch_active` stretches to the
    full length for the corrector (``CorrectorStats.stretched_from`` is the short length);
    if that fails, IPOPT solves the rod cold (``'coarse→corrector→cold'``).

    Parameters
    ----------
    per_turn : int, optional
        The coarse resolution (default :func:`coarse_per_turn`).
    coarse_tol : float
        IPOPT's tolerance on the coarse mesh (its atoms only need to be in the right cells).
    max_rounds : int
        Active-set rounds of the corrector (:data:`MAX_ROUNDS_COARSE`).
    stretch_above : float or None
        Rods longer than this many windows start from a shorter one (default
        :data:`STRETCH_ABOVE`; None: never).
    rules, exact_rounds : tuple of str, int
        As for :class:`Corrector`; a rod longer than :data:`EXACT_FIRST_ABOVE` windows takes
        ``('walk',)`` with ``exact_rounds=0``.
    """

    per_turn: int | None = None
    coarse_tol: float = 1e-8
    max_rounds: int = MAX_ROUNDS_COARSE
    stretch_above: float | None = STRETCH_ABOVE
    rules: tuple = RULES
    exact_rounds: int = EXACT_ROUNDS
    name = "coarse→corrector"

    def accepts(self, problem):
        # beyond the corrector's scope the two levels would be IPOPT twice
        return refusal(problem)

    def solve(self, problem, options=None):
        return self.solve_with_stats(problem, options)[0]

    def solve_with_stats(self, problem: Problem, options: SolverOptions | None = None
                         ) -> tuple[Solution, CorrectorStats]:
        options = options or SolverOptions()
        t0 = time.perf_counter()
        mesh = problem.mesh
        w = mesh.window
        if self.stretch_above is not None and mesh.T > self.stretch_above * w and \
                (self.per_turn or coarse_per_turn(mesh.per_turn)) < mesh.per_turn:
            # a long rod: the same resolution on a rod shorter by whole windows, then stretched
            Ts = mesh.T - w * np.floor((mesh.T - STRETCH_BASE * w) / w)
            long = mesh.T > EXACT_FIRST_ABOVE * w
            rules, exact_rounds = (("walk",), 0) if long else (self.rules, self.exact_rounds)
            short, st0 = replace(self, stretch_above=None, rules=rules, exact_rounds=exact_rounds).solve_with_stats(
                replace(problem, mesh=make_mesh(Ts, mesh.per_turn, w)), options)
            if short.success:
                start = stretch_active(short, problem)
                spent = [st0.linear_solves, st0.factorizations]
                # (the walk rules once more without drift: see IMAGE_DRIFT)
                for rule, drift in [(r, IMAGE_DRIFT) for r in rules] + [("walk", 0)] * ("walk" in rules):
                    sol, st = correct(problem, short, options, max_rounds=self.max_rounds, start=start,
                                      image_drift=drift, rules=rule, exact_rounds=exact_rounds)
                    if sol is not None:
                        break
                    spent = [spent[0] + st.linear_solves, spent[1] + st.factorizations]
                if sol is not None:
                    seconds = time.perf_counter() - t0
                    st = replace(st, path="coarse→corrector", seconds=seconds, stretched_from=float(Ts),
                                 linear_solves=st.linear_solves + spent[0],
                                 factorizations=st.factorizations + spent[1],
                                 ipopt_iterations=st0.ipopt_iterations, fallback_seconds=st0.fallback_seconds)
                    return replace(sol, method="coarse→corrector", solve_seconds=seconds), st
                reason = st.reason
            else:
                reason = f"the rod of length {Ts:g} failed: {short.result.value}"
            # IPOPT on the whole rod, cold (a coarse solve of a long rod is IPOPT's cost again and
            # its atoms start too far off, see STRETCH_ABOVE)
            t1 = time.perf_counter()
            sol = Direct().solve(problem, options)
            return replace(sol, method="coarse→corrector→cold", path=SolvePath.COLD), CorrectorStats(
                "coarse→corrector→cold", reason=reason, seconds=time.perf_counter() - t0, stretched_from=float(Ts),
                fallback_seconds=time.perf_counter() - t1, ipopt_iterations=sol.iterations)
        n = self.per_turn or coarse_per_turn(mesh.per_turn)
        if n >= mesh.per_turn:
            sol = Direct().solve(problem, options)
            return sol, CorrectorStats("ipopt", reason="the mesh is not finer than the coarse level",
                                       ipopt_iterations=sol.iterations)
        coarse_problem = replace(problem, mesh=make_mesh(mesh.T, n, mesh.window))
        coarse = solve_problem(coarse_problem, replace(options, tol=max(options.tol, self.coarse_tol)))
        sol, st = Corrector(coarse, max_rounds=self.max_rounds, rules=self.rules,
                            exact_rounds=self.exact_rounds).solve_with_stats(problem, options)
        seconds = time.perf_counter() - t0
        path = "coarse→" + st.path
        sol = replace(sol, method=path, solve_seconds=seconds if st.path == "corrector" else sol.solve_seconds)
        return sol, replace(st, path=path, seconds=seconds, ipopt_iterations=st.ipopt_iterations + coarse.iterations)
