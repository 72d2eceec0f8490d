"""Direct transcription of Problem (A) into a sparse CasADi NLP.

Discretization: u is piecewise linear on the shift-closed mesh.  On a cell of
length h_k the energy is h_k a(ū_k) (Δu_k / h_k)^2 (midpoint rule; exact when a
is constant) plus two-point Gauss for b (exact for b quadratic, e.g. the simple
model).  The window constraint is *lifted*: ζ_0 = 0, ζ_{k+1} − ζ_k = h_k (u_k +
u_{k+1}) / 2 (exact for piecewise-linear u), and each window is the two-nonzero
row ζ_j − ζ_i ≥ 0.

Construction is vectorized: the energy is one SX function of a single cell,
mapped over all cells (CasADi differentiates the cell once, not N times), and
all constraints are linear, g = A w with a sparse constant matrix A.  At 8000
nodes this builds the solver in ~0.3 s where an SX expression over all nodes
takes ~3 s (measured, benchmarks/bench_core.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp

from .mesh import Mesh, primitive
from .models import Model

__all__ = ["Problem", "Transcription", "transcribe", "cell_energy", "cell_derivatives",
           "integral_density", "integral_cells", "integral_gradient"]

_GAUSS = 0.5 / np.sqrt(3.0)   # two-point Gauss nodes at the cell midpoint ± h/(2√3)


def _gauss(f, ul, ur, h):
    """∫ f(u) over a cell of length h with u linear from ul to ur: two-point Gauss.

    Elementwise on NumPy arrays and CasADi symbols alike; exact for f quadratic.
    """
    du, um = ur - ul, 0.5 * (ul + ur)
    return 0.5 * h * (f(um - _GAUSS * du) + f(um + _GAUSS * du))


@dataclass(frozen=True)
class Problem:
    """Problem (A) on a given mesh.

    Parameters
    ----------
    model : Model
    mesh : Mesh
    u_left, u_right : float
        End values u(0), u(T).
    kind : {'>=', '='}
        Windows as inequalities (Problem (A)) or as equalities.
    bounds : (float, float)
        Box lower/upper bounds on u (±inf for none).
    symmetric : bool
        Impose u(x) = u(T − x) (needs u_left == u_right).
    constrained : bool
        False drops the windows (the unconstrained problem of Corollary `cor:contact`).
    integral : (str, float) or None
        ``('length', L)``: 2πr ∫ √(1+u²) dx = L, or ``('shortening', σ)``:
        2πr ∫ (√(1+u²) − u) dx = σ — the paper's original loading.
    radius : float
        r in those integrals.
    """

    model: Model
    mesh: Mesh
    u_left: float = 1.0
    u_right: float = 1.0
    kind: str = ">="
    bounds: tuple[float, float] = (-np.inf, np.inf)
    symmetric: bool = False
    constrained: bool = True
    integral: tuple | None = None
    radius: float = 1.0

    def __post_init__(self):
        if self.kind not in (">=", "="):
            raise ValueError(f"constraint.kind: must be '>=' or '=', got {self.kind!r}")
        if self.symmetric and self.u_left != self.u_right:
            raise ValueError(f"solver.symmetric: needs u_left == u_right, got "
                             f"{self.u_left!r} and {self.u_right!r}")

    @property
    def convex(self) -> bool:
        """A convex program: convex model, and no (nonlinear) length constraint."""
        return self.model.convex and self.integral is None

    def effective(self, tension: float) -> "Problem":
        """Problem (A) whose KKT points are this problem's at multiplier `tension`.

        Stationarity of F − τ (I − value) is that of F with b replaced by b − τ q:
        the length or shortening constraint acts as a tension on b.
        """
        if self.integral is None:
            return self
        q = integral_density(self.integral[0], self.radius)
        m = self.model
        model = Model(f"{m.name}+tension", {**m.params, "tension": tension}, m.a,
                      lambda u: m.b(u) - tension * q(u))
        return Problem(model, self.mesh, self.u_left, self.u_right, self.kind, self.bounds,
                       self.symmetric, self.constrained)

    @property
    def windows(self) -> np.ndarray:
        """Window pairs actually constrained (empty when unconstrained)."""
        return self.mesh.pairs if self.constrained else np.zeros((0, 2), np.int64)


@dataclass(frozen=True)
class Transcription:
    """The NLP of a :class:`Problem` and the maps back to u, ζ and the window multipliers.

    Decision vector w = [v, ζ]; u = v[u_index] (u_index is the identity unless
    the symmetric reduction is on).  Constraint vector g = A w = [ζ recursion
    (N − 1 rows, = 0), windows (M rows)].
    """

    problem: Problem
    nlp: dict
    A: sp.csr_matrix
    u_index: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    n_v: int

    @property
    def window_rows(self) -> slice:
        """Rows of g that are windows."""
        n = self.problem.mesh.n
        return slice(n - 1, n - 1 + self.problem.windows.shape[0])

    def split(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nodal u and ζ from a decision vector."""
        w = np.asarray(w).ravel()
        return w[: self.n_v][self.u_index], w[self.n_v: self.n_v + self.problem.mesh.n]

    def pack(self, u: np.ndarray) -> np.ndarray:
        """Decision vector for nodal values u, with ζ consistent with u."""
        u = np.asarray(u, float).ravel()
        zeta = primitive(self.problem.mesh.x, u)
        v = np.empty(self.n_v)
        v[self.u_index] = u
        parts = [v, zeta]
        if self.problem.integral is not None:
            parts.append(np.concatenate([[0.0], np.cumsum(integral_cells(self.problem, u))]))
        return np.concatenate(parts)


def integral_density(kind: str, radius: float):
    """q(u) of the length (2πr√(1+u²)) or shortening (2πr(√(1+u²) − u)) integral."""
    from .models import _FUNCTIONS
    sqrt = _FUNCTIONS["sqrt"]
    c = 2 * np.pi * radius
    if kind == "length":
        return lambda u: c * sqrt(1 + u ** 2)
    if kind == "shortening":
        return lambda u: c * (sqrt(1 + u ** 2) - u)
    raise ValueError(f"constraint: unknown integral constraint {kind!r} (use 'length' or 'shortening')")


def integral_cells(problem: Problem, u: np.ndarray) -> np.ndarray:
    """Per-cell values of the length or shortening integral at nodal u (the NLP's quadrature)."""
    q = integral_density(problem.integral[0], problem.radius)
    return _gauss(q, u[:-1], u[1:], problem.mesh.cells)


def integral_gradient(problem: Problem, u: np.ndarray):
    """∇ of the length or shortening integral in the nodal u, as a 1 × N sparse row."""
    f = _cell_integral(integral_density(problem.integral[0], problem.radius))
    ul, ur, h = ca.SX.sym("ul"), ca.SX.sym("ur"), ca.SX.sym("h")
    grad = ca.Function("g", [ul, ur, h], [ca.gradient(f(ul, ur, h), ca.vertcat(ul, ur))])
    N = problem.mesh.n
    gr = np.asarray(grad.map(N - 1)(u[:-1].reshape(1, -1), u[1:].reshape(1, -1),
                                    problem.mesh.cells.reshape(1, -1)))
    row = np.zeros(N)
    np.add.at(row, np.arange(N - 1), gr[0])
    np.add.at(row, np.arange(1, N), gr[1])
    return sp.csr_matrix(row.reshape(1, -1))


def _cell_integral(q) -> ca.Function:
    """h ∫ q over one cell with two-point Gauss, like b."""
    ul, ur, h = ca.SX.sym("ul"), ca.SX.sym("ur"), ca.SX.sym("h")
    return ca.Function("cell_integral", [ul, ur, h], [_gauss(q, ul, ur, h)])


def cell_energy(model: Model) -> ca.Function:
    """Energy of one cell, e(u_k, u_{k+1}, h_k), as an SX function."""
    ul, ur, h = ca.SX.sym("ul"), ca.SX.sym("ur"), ca.SX.sym("h")
    du = ur - ul
    e = h * model.a(0.5 * (ul + ur)) * (du / h) ** 2 + _gauss(model.b, ul, ur, h)
    return ca.Function("cell_energy", [ul, ur, h], [e])


def cell_derivatives(model: Model) -> ca.Function:
    """Cell energy with its gradient and Hessian in (u_k, u_{k+1}): (ul, ur, h) -> (e, [2], [2x2])."""
    f = cell_energy(model)
    ul, ur, h = ca.SX.sym("ul"), ca.SX.sym("ur"), ca.SX.sym("h")
    uu = ca.vertcat(ul, ur)
    e = f(ul, ur, h)
    H, g = ca.hessian(e, uu)
    return ca.Function("cell_derivatives", [ul, ur, h], [e, g, ca.reshape(H, 4, 1)])


def _constraint_matrix(mesh: Mesh, pairs: np.ndarray, u_index: np.ndarray, n_v: int) -> sp.csr_matrix:
    """Sparse A with rows [ζ_{k+1} − ζ_k − h_k(u_k + u_{k+1})/2 ; ζ_j − ζ_i] over w = [v, ζ]."""
    N, h = mesh.n, mesh.cells
    k = np.arange(N - 1)
    M = pairs.shape[0]
    w_rows = N - 1 + np.arange(M)
    rows = np.concatenate([k, k, k, k, w_rows, w_rows])
    cols = np.concatenate([n_v + k + 1, n_v + k, u_index[k], u_index[k + 1],
                           n_v + pairs[:, 1], n_v + pairs[:, 0]])
    vals = np.concatenate([np.ones(N - 1), -np.ones(N - 1), -0.5 * h, -0.5 * h,
                           np.ones(M), -np.ones(M)])
    # Symmetric reduction can put u_k and u_{k+1} on one column: coo → csr sums duplicates.
    return sp.coo_matrix((vals, (rows, cols)), shape=(N - 1 + M, n_v + N)).tocsr()


def _casadi_sparse(A: sp.spmatrix) -> ca.DM:
    A = sp.csc_matrix(A)
    A.sort_indices()
    return ca.DM(ca.Sparsity(A.shape[0], A.shape[1], A.indptr.tolist(), A.indices.tolist()), A.data)


def transcribe(problem: Problem) -> Transcription:
    """Build the sparse NLP ``{x, f, g}`` and its bounds for `problem`."""
    mesh, model = problem.mesh, problem.model
    N = mesh.n

    # ---- variables: w = [v, ζ], u = v[u_index] -----------------------------
    idx = np.arange(N)
    u_index = np.minimum(idx, N - 1 - idx) if problem.symmetric else idx
    n_v = int(u_index.max()) + 1
    n_s = N if problem.integral is not None else 0     # lifted running integral S
    w = ca.MX.sym("w", n_v + N + n_s)
    v = w[:n_v]
    u = v[u_index.tolist()] if problem.symmetric else v

    # ---- objective: one cell function mapped over all cells ----------------
    energy = cell_energy(model).map(N - 1, "serial")
    J = ca.sum2(energy(u[: N - 1].T, u[1:].T, ca.DM(mesh.cells).T))

    # ---- constraints: ζ recursion and windows, all linear ------------------
    pairs = problem.windows
    A = _constraint_matrix(mesh, pairs, u_index, n_v)
    M = pairs.shape[0]
    lbg = np.zeros(N - 1 + M)
    ubg = np.concatenate([np.zeros(N - 1), np.full(M, 0.0 if problem.kind == "=" else np.inf)])
    if n_s:
        A = sp.hstack([A, sp.csr_matrix((A.shape[0], n_s))]).tocsr()
    g = ca.mtimes(_casadi_sparse(A), w)

    # ---- length or shortening: lifted like ζ, S_{k+1} − S_k = h_k q̄_k, S_N = value
    if n_s:
        S = w[n_v + N:]
        qcell = _cell_integral(integral_density(problem.integral[0], problem.radius)).map(N - 1, "serial")
        rec = S[1:] - S[:-1] - qcell(u[: N - 1].T, u[1:].T, ca.DM(mesh.cells).T).T
        g = ca.vertcat(g, rec)
        lbg = np.concatenate([lbg, np.zeros(N - 1)])
        ubg = np.concatenate([ubg, np.zeros(N - 1)])

    # ---- bounds: box on u, fixed ends, ζ_0 = 0 -----------------------------
    lo, hi = problem.bounds
    lbx = np.concatenate([np.full(n_v, lo, float), np.full(N + n_s, -np.inf)])
    ubx = np.concatenate([np.full(n_v, hi, float), np.full(N + n_s, np.inf)])
    lbx[u_index[0]] = ubx[u_index[0]] = problem.u_left
    lbx[u_index[-1]] = ubx[u_index[-1]] = problem.u_right
    lbx[n_v] = ubx[n_v] = 0.0
    if n_s:
        lbx[n_v + N] = ubx[n_v + N] = 0.0
        lbx[-1] = ubx[-1] = float(problem.integral[1])

    return Transcription(problem, {"x": w, "f": J, "g": g}, A, u_index, lbx, ubx, lbg, ubg, n_v)
