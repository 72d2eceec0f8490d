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

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.sparse as sp

from .constraints import Constraint, IntegralConstraint, Layout, Windows
from .mesh import Mesh, gauss2, primitive
from .models import Model

__all__ = ["Problem", "Transcription", "transcribe", "cell_energy", "cell_derivatives", "cell_derivatives_family",
           "cell_parameter_derivatives"]


@dataclass(frozen=True)
class Problem:
    """Problem (A) on a given mesh: data, validated once.

    Parameters
    ----------
    model : Model
    mesh : Mesh
    u_left, u_right : float
        End values u(0), u(T).
    constraints : tuple of Constraint
        Default ``(Windows(">="),)``: Problem (A).  ``()`` is the unconstrained
        problem; :class:`~rodopt.constraints.Length` or
        :class:`~rodopt.constraints.Shortening` add the paper's original loading.
    bounds : (float, float)
        Box lower/upper bounds on u (±inf for none).
    symmetric : bool
        Impose u(x) = u(T − x) (needs u_left == u_right).
    """

    model: Model
    mesh: Mesh
    u_left: float = 1.0
    u_right: float = 1.0
    constraints: tuple = field(default_factory=lambda: (Windows(),))
    bounds: tuple[float, float] = (-np.inf, np.inf)
    symmetric: bool = False

    def __post_init__(self):
        if self.symmetric and self.u_left != self.u_right:
            raise ValueError(f"solver.symmetric: needs u_left == u_right, got "
                             f"{self.u_left!r} and {self.u_right!r}")
        object.__setattr__(self, "constraints", tuple(self.constraints))
        for c in self.constraints:
            if not isinstance(c, Constraint):
                raise TypeError(f"Problem.constraints: expected Constraint objects, got {c!r}")
        names = [c.name for c in self.constraints]
        if len(set(names)) != len(names):
            raise ValueError(f"Problem.constraints: each constraint at most once, got {names}")

    def constraint(self, name: str) -> Constraint | None:
        """The constraint called `name` (``'windows'``, ``'length'``, …), or None."""
        return next((c for c in self.constraints if c.name == name), None)

    @property
    def window_constraint(self) -> Windows | None:
        """The window constraint, or None for the unconstrained problem."""
        return self.constraint("windows")

    @property
    def kind(self) -> str | None:
        """``'>='`` or ``'='`` for the window constraint, None without one."""
        w = self.window_constraint
        return w.kind if w is not None else None

    @property
    def constrained(self) -> bool:
        """Whether the windows are constrained."""
        return self.window_constraint is not None

    @property
    def windows(self) -> np.ndarray:
        """Window pairs actually constrained (empty when unconstrained)."""
        return self.mesh.pairs if self.constrained else np.zeros((0, 2), np.int64)

    @property
    def integrals(self) -> tuple[IntegralConstraint, ...]:
        """The integral (length, shortening) constraints."""
        return tuple(c for c in self.constraints if isinstance(c, IntegralConstraint))

    @property
    def linear(self) -> bool:
        """All constraints linear in the unknowns."""
        return all(c.linear for c in self.constraints)

    @property
    def convex(self) -> bool:
        """A convex program: a convex model and linear constraints (an integral equality is not)."""
        return bool(self.model.convex and self.linear)

    def unconstrained(self) -> "Problem":
        """The same problem without the windows (the other constraints kept)."""
        return Problem(self.model, self.mesh, self.u_left, self.u_right,
                       tuple(c for c in self.constraints if not isinstance(c, Windows)), self.bounds,
                       self.symmetric)

    def effective(self, reports: dict) -> "Problem":
        """Problem (A) whose KKT points this problem's are, given the constraints' reports.

        Each constraint with a term in b (:meth:`Constraint.effective_b`, e.g. the tension of a
        length constraint, b − τq) adds it and drops out; the linear constraints stay.
        """
        terms, kept, extra = [], [], {}
        for c in self.constraints:
            rep = reports.get(c.name, {})
            t = c.effective_b(rep)
            if t is None:
                kept.append(c)
                continue
            terms.append(t)
            extra.update({f"{c.name}.{k}": v for k, v in rep.items() if isinstance(v, float)})
        if not terms:
            return self
        m = self.model
        model = Model(f"{m.name}+effective", {**m.params, **extra}, m.a,
                      lambda u: m.b(u) + sum(t(u) for t in terms))
        return Problem(model, self.mesh, self.u_left, self.u_right, tuple(kept), self.bounds, self.symmetric)


@dataclass(frozen=True)
class Transcription:
    """The NLP of a :class:`Problem` and the maps back to u, ζ and each constraint's multipliers.

    Decision vector w = [v, ζ, lifted variables of the constraints]; u = v[u_index]
    (the identity unless the symmetric reduction is on).  Constraint vector
    g = [A w ; nonlinear rows]; ``rows[name]`` is the slice of g that the rows called
    `name` occupy (``'zeta'`` the ζ recursion, ``'windows'``, ``'length.value'``, …).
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
    rows: dict = field(default_factory=dict)
    offsets: dict = field(default_factory=dict)

    @property
    def window_rows(self) -> slice:
        """Rows of g that are windows (an empty slice without windows)."""
        return self.rows.get("windows", slice(0, 0))

    def multipliers(self, lam_g: np.ndarray) -> dict[str, np.ndarray]:
        """The solver's constraint multipliers split by row name."""
        lam_g = np.asarray(lam_g, float).ravel()
        return {name: lam_g[sl] for name, sl in self.rows.items()}

    def split(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nodal u and ζ from a decision vector."""
        w = np.asarray(w).ravel()
        return w[: self.n_v][self.u_index], w[self.n_v: self.n_v + self.problem.mesh.n]

    def pack(self, u: np.ndarray) -> np.ndarray:
        """Decision vector for nodal values u, with ζ and the lifted variables consistent with u."""
        u = np.asarray(u, float).ravel()
        mesh = self.problem.mesh
        v = np.empty(self.n_v)
        v[self.u_index] = u
        return np.concatenate([v, primitive(mesh.x, u)] + [c.pack(mesh, u) for c in self.problem.constraints])


def _cell_expression(a, b, ul, ur, h):
    return h * a(0.5 * (ul + ur)) * ((ur - ul) / h) ** 2 + gauss2(b, ul, ur, h)


def cell_energy(model: Model) -> ca.Function:
    """Energy of one cell, e(u_k, u_{k+1}, h_k), as an SX function."""
    ul, ur, h = ca.SX.sym("ul"), ca.SX.sym("ur"), ca.SX.sym("h")
    return ca.Function("cell_energy", [ul, ur, h], [_cell_expression(model.a, model.b, ul, ur, h)])


def cell_derivatives(model: Model) -> ca.Function:
    """Cell energy with its gradient and Hessian in (u_k, u_{k+1}): (ul, ur, h) -> (e, [2], [2x2])."""
    f = cell_energy(model)
    ul, ur, h = ca.SX.sym("ul"), ca.SX.sym("ur"), ca.SX.sym("h")
    uu = ca.vertcat(ul, ur)
    e = f(ul, ur, h)
    H, g = ca.hessian(e, uu)
    return ca.Function("cell_derivatives", [ul, ur, h], [e, g, ca.reshape(H, 4, 1)])


def cell_derivatives_family(family) -> ca.Function:
    """:func:`cell_derivatives` of a whole :class:`~rodopt.models.ModelFamily`: the parameters are
    an input, (ul, ur, h, p) -> (e, [2], [2x2]) with p the values in the order of
    ``family.names``, so one compiled function serves every parameter value."""
    ul, ur, h = ca.SX.sym("ul"), ca.SX.sym("ur"), ca.SX.sym("h")
    p = ca.SX.sym("p", len(family.names))
    a, b = family.densities({k: p[i] for i, k in enumerate(family.names)})
    H, g = ca.hessian(_cell_expression(a, b, ul, ur, h), ca.vertcat(ul, ur))
    # dense outputs: the buffers they are read through hold every entry (a parameter that does
    # not appear, or a structurally zero entry, would otherwise shift the others)
    return ca.Function("cell_derivatives_family", [ul, ur, h, p],
                       [ca.densify(x) for x in (_cell_expression(a, b, ul, ur, h), g, ca.reshape(H, 4, 1))])


def cell_parameter_derivatives(family) -> ca.Function:
    """:func:`cell_derivatives_family` with one more output, the cell gradient's derivative in the
    parameters: (ul, ur, h, p) -> (e, [2], [2x2], [2 x len(p)])."""
    ul, ur, h = ca.SX.sym("ul"), ca.SX.sym("ur"), ca.SX.sym("h")
    p = ca.SX.sym("p", len(family.names))
    a, b = family.densities({k: p[i] for i, k in enumerate(family.names)})
    e = _cell_expression(a, b, ul, ur, h)
    H, g = ca.hessian(e, ca.vertcat(ul, ur))
    return ca.Function("cell_parameter_derivatives", [ul, ur, h, p],
                       [ca.densify(x) for x in (e, g, ca.reshape(H, 4, 1),
                                                ca.reshape(ca.jacobian(g, p), 2 * len(family.names), 1))])


def _recursion_matrix(layout: Layout) -> sp.csr_matrix:
    """Rows ζ_{k+1} − ζ_k − h_k(u_k + u_{k+1})/2 = 0 over w (exact for piecewise-linear u)."""
    mesh, u_index, n_v = layout.mesh, layout.u_index, layout.n_v
    N, h = mesh.n, mesh.cells
    k = np.arange(N - 1)
    rows = np.concatenate([k, k, k, k])
    cols = np.concatenate([n_v + k + 1, n_v + k, u_index[k], u_index[k + 1]])
    vals = np.concatenate([np.ones(N - 1), -np.ones(N - 1), -0.5 * h, -0.5 * h])
    # Symmetric reduction can put u_k and u_{k+1} on one column: coo → csr sums duplicates.
    return sp.coo_matrix((vals, (rows, cols)), shape=(N - 1, layout.n_w)).tocsr()


def _casadi_sparse(A: sp.spmatrix) -> ca.DM:
    A = sp.csc_matrix(A)
    A.sort_indices()
    return ca.DM(ca.Sparsity(A.shape[0], A.shape[1], A.indptr.tolist(), A.indices.tolist()), A.data)


def transcribe(problem: Problem) -> Transcription:
    """Build the sparse NLP ``{x, f, g}``, its bounds and the row names for `problem`."""
    mesh, model = problem.mesh, problem.model
    N = mesh.n

    # ---- variables: w = [v, ζ, lifted], u = v[u_index] ----------------------
    idx = np.arange(N)
    u_index = np.minimum(idx, N - 1 - idx) if problem.symmetric else idx
    n_v = int(u_index.max()) + 1
    offsets, n_w = {}, n_v + N
    for c in problem.constraints:
        offsets[c.name] = n_w
        n_w += c.n_vars(mesh)
    layout = Layout(mesh, u_index, n_v, n_w)
    w = ca.MX.sym("w", n_w)
    v = w[:n_v]
    u = v[u_index.tolist()] if problem.symmetric else v

    # ---- objective: one cell function mapped over all cells ----------------
    energy = cell_energy(model).map(N - 1, "serial")
    J = ca.sum2(energy(u[: N - 1].T, u[1:].T, ca.DM(mesh.cells).T))

    # ---- constraint rows: the ζ recursion, then each constraint's, linear first
    parts = [c.apply(layout, offsets[c.name], w, u) for c in problem.constraints]
    linear = [r for p in parts for r in p if r.A is not None]
    nonlinear = [r for p in parts for r in p if r.A is None]
    A = sp.vstack([_recursion_matrix(layout)] + [r.A for r in linear]).tocsr()
    rows, start = {"zeta": slice(0, N - 1)}, N - 1
    for r in linear + nonlinear:
        rows[r.name] = slice(start, start + r.lb.size)
        start += r.lb.size
    g = ca.vertcat(ca.mtimes(_casadi_sparse(A), w), *[r.g for r in nonlinear])
    lbg = np.concatenate([np.zeros(N - 1)] + [r.lb for r in linear + nonlinear])
    ubg = np.concatenate([np.zeros(N - 1)] + [r.ub for r in linear + nonlinear])

    # ---- bounds: box on u, fixed ends, ζ_0 = 0, the constraints' own -------
    lo, hi = problem.bounds
    bounds = [c.var_bounds(mesh) for c in problem.constraints]
    lbx = np.concatenate([np.full(n_v, lo, float), np.full(N, -np.inf)] + [b[0] for b in bounds])
    ubx = np.concatenate([np.full(n_v, hi, float), np.full(N, np.inf)] + [b[1] for b in bounds])
    lbx[u_index[0]] = ubx[u_index[0]] = problem.u_left
    lbx[u_index[-1]] = ubx[u_index[-1]] = problem.u_right
    lbx[n_v] = ubx[n_v] = 0.0

    return Transcription(problem, {"x": w, "f": J, "g": g}, A, u_index, lbx, ubx, lbg, ubg, n_v, rows, offsets)
