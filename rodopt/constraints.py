"""Constraints of Problem (A) as objects.

Each constraint supplies its rows of the NLP (and any lifted variables it needs),
reads its own multipliers back from the solver's output *by the name of its rows*,
reports them, and says what it adds to the effective problem that the contact
analysis works on.  The pattern is that of cvxpy's reductions: ``apply`` builds,
``invert`` maps back.  A new constraint is one new class here.

The transcription (:mod:`rodopt.transcribe`) owns the decision vector
w = [v, ζ, extra], with u = v[u_index] and ζ the lifted primitive; a constraint
sees it through a :class:`Layout`.

Sign convention (CasADi's): the Lagrangian is F + λᵀg, so λ < 0 at an active
lower bound; a window ``ζ_j − ζ_i ≥ 0`` has contact force f = −λ ≥ 0, and an
equality ``S_N = value`` has tension τ = −λ = dF*/d(value).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp

from .mesh import Mesh, gauss2

__all__ = ["Constraint", "Windows", "Length", "Shortening", "IntegralConstraint", "Layout", "Rows",
           "CONSTRAINTS"]


@dataclass(frozen=True)
class Layout:
    """Where things are in the decision vector w = [v, ζ, extra]: what a constraint needs to write rows.

    Attributes
    ----------
    mesh : Mesh
    u_index : ndarray of int
        u = v[u_index] (the identity unless the symmetric reduction is on).
    n_v : int
        Number of free nodal unknowns v.
    n_w : int
        Length of w, all lifted variables included.
    """

    mesh: Mesh
    u_index: np.ndarray
    n_v: int
    n_w: int

    def zeta(self, k) -> np.ndarray:
        """Columns of ζ_k in w."""
        return self.n_v + np.asarray(k)


@dataclass(frozen=True)
class Rows:
    """Rows a constraint adds to the NLP, under its name.

    ``A`` (sparse, linear in w) or ``g`` (a CasADi expression, nonlinear) with bounds
    ``lb ≤ rows ≤ ub``.  The transcription records the slice of g each name occupies.
    """

    name: str
    lb: np.ndarray
    ub: np.ndarray
    A: sp.csr_matrix | None = None
    g: object = None


class Constraint:
    """Base class: a constraint of Problem (A) beyond the fixed end values.

    Subclasses set :attr:`name` (the key of its multipliers in a :class:`~rodopt.solution.Solution`)
    and override what they need.  All methods have a do-nothing default.
    """

    #: Key of this constraint in ``Solution.constraints`` and ``summary.json``.
    name: str = "constraint"
    #: Rows linear in w (the Jacobian is constant; IPOPT is told so).
    linear: bool = True

    def n_vars(self, mesh: Mesh) -> int:
        """Number of lifted variables this constraint appends to w."""
        return 0

    def var_bounds(self, mesh: Mesh) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of its lifted variables."""
        n = self.n_vars(mesh)
        return np.full(n, -np.inf), np.full(n, np.inf)

    def apply(self, layout: Layout, offset: int, w, u) -> list[Rows]:
        """Its rows, given the layout, the first column of its own variables, and the symbols w and u."""
        return []

    def pack(self, mesh: Mesh, u: np.ndarray) -> np.ndarray:
        """Values of its lifted variables consistent with nodal u (for a start)."""
        return np.zeros(self.n_vars(mesh))

    def invert(self, mesh: Mesh, u: np.ndarray, lam: dict[str, np.ndarray]) -> dict:
        """Its report from the solution u and the multipliers of its rows (``lam[row name]``)."""
        return {}

    def feasible(self, mesh: Mesh, u: np.ndarray, report: dict, tol: float) -> bool:
        """Whether u meets the constraint within `tol` (recomputed from u, not trusted from IPOPT)."""
        return True

    def effective_b(self, report: dict):
        """A term t(u) added to b in the effective problem whose KKT points this problem's are, or None."""
        return None

    def gradient(self, mesh: Mesh, u: np.ndarray) -> sp.csr_matrix | None:
        """Gradient rows (in nodal u) of an equality kept in the second-order null space, or None."""
        return None

    def check(self, mesh: Mesh, radius: float) -> str | None:
        """A message when no u can meet this constraint on `mesh` (checked before solving), else None."""
        return None


@dataclass(frozen=True)
class Windows(Constraint):
    """The window constraint B(u)(x_i) = ζ_j − ζ_i ≥ 0 (``kind='>='``, Problem (A)) or = 0 (``'='``).

    The window length is the mesh's (:func:`rodopt.mesh.make_mesh`); the window pairs
    (i, j) with x_j = x_i + w are exact by construction.  Multipliers: the contact
    force f_i = −λ_i, ≥ 0 for ``'>='``, signed for ``'='``.
    """

    kind: str = ">="
    name = "windows"

    def __post_init__(self):
        if self.kind not in (">=", "="):
            raise ValueError(f"constraint.kind: must be '>=' or '=' for windows, got {self.kind!r}")

    def apply(self, layout, offset, w, u):
        pairs = layout.mesh.pairs
        M = pairs.shape[0]
        r = np.arange(M)
        A = sp.csr_matrix((np.concatenate([np.ones(M), -np.ones(M)]),
                           (np.concatenate([r, r]), np.concatenate([layout.zeta(pairs[:, 1]),
                                                                   layout.zeta(pairs[:, 0])]))),
                          shape=(M, layout.n_w))
        return [Rows("windows", np.zeros(M), np.full(M, 0.0 if self.kind == "=" else np.inf), A=A)]

    def invert(self, mesh, u, lam):
        return {"force": -lam["windows"]}


class IntegralConstraint(Constraint):
    """An integral ∫₀ᵀ q(u) dx = value, lifted like ζ: S_0 = 0, S_{k+1} − S_k = ∫_cell q, S_N = value.

    Subclasses give :meth:`density`.  The report is ``{value, achieved, tension}`` with
    the tension τ = dF*/d(value), the multiplier of the row ``S_N = value``.  The
    effective problem has b − τ q: stationarity of F − τ(∫q − value) is that of the
    energy with that b.
    """

    linear = False
    value: float
    radius: float

    def density(self):
        raise NotImplementedError

    def cells(self, mesh: Mesh, u: np.ndarray) -> np.ndarray:
        """∫ q over each cell at nodal u (the NLP's own quadrature, two-point Gauss)."""
        return gauss2(self.density(), u[:-1], u[1:], mesh.cells)

    def n_vars(self, mesh):
        return mesh.n

    def var_bounds(self, mesh):
        lo, hi = np.full(mesh.n, -np.inf), np.full(mesh.n, np.inf)
        lo[0] = hi[0] = 0.0
        return lo, hi

    def pack(self, mesh, u):
        return np.concatenate([[0.0], np.cumsum(self.cells(mesh, u))])

    def apply(self, layout, offset, w, u):
        mesh = layout.mesh
        N = mesh.n
        S = w[offset: offset + N]
        ul, ur, h = ca.SX.sym("ul"), ca.SX.sym("ur"), ca.SX.sym("h")
        cell = ca.Function("cell_integral", [ul, ur, h], [gauss2(self.density(), ul, ur, h)]).map(N - 1, "serial")
        rec = S[1:] - S[:-1] - cell(u[: N - 1].T, u[1:].T, ca.DM(mesh.cells).T).T
        end = sp.csr_matrix(([1.0], ([0], [offset + N - 1])), shape=(1, layout.n_w))
        return [Rows(f"{self.name}.value", np.array([self.value]), np.array([self.value]), A=end),
                Rows(f"{self.name}.recursion", np.zeros(N - 1), np.zeros(N - 1), g=rec)]

    def invert(self, mesh, u, lam):
        return {"value": float(self.value), "achieved": float(self.cells(mesh, u).sum()),
                "tension": -float(lam[f"{self.name}.value"][0])}

    def feasible(self, mesh, u, report, tol):
        return abs(report["achieved"] - self.value) <= max(10 * tol, 1e-12) * max(1.0, abs(self.value))

    def effective_b(self, report):
        q, tension = self.density(), report["tension"]
        return lambda u: -tension * q(u)

    def gradient(self, mesh, u):
        ul, ur, h = ca.SX.sym("ul"), ca.SX.sym("ur"), ca.SX.sym("h")
        e = gauss2(self.density(), ul, ur, h)
        grad = ca.Function("g", [ul, ur, h], [ca.gradient(e, ca.vertcat(ul, ur))])
        N = mesh.n
        gr = np.asarray(grad.map(N - 1)(u[:-1].reshape(1, -1), u[1:].reshape(1, -1), mesh.cells.reshape(1, -1)))
        row = np.zeros(N)
        np.add.at(row, np.arange(N - 1), gr[0])
        np.add.at(row, np.arange(1, N), gr[1])
        return sp.csr_matrix(row.reshape(1, -1))


def _sqrt(x):
    return ca.sqrt(x) if isinstance(x, (ca.SX, ca.MX, ca.DM)) else np.sqrt(x)


@dataclass(frozen=True)
class Length(IntegralConstraint):
    """The rod's length 2πr ∫₀ᵀ √(1 + u²) dx = value (the paper's original loading)."""

    value: float
    radius: float = 1.0
    name = "length"

    def density(self):
        c = 2 * np.pi * self.radius
        return lambda u: c * _sqrt(1 + u ** 2)

    def check(self, mesh, radius):
        least = 2 * np.pi * self.radius * mesh.T
        if self.value <= least:
            return (f"constraint.length: a rod over T = {mesh.T:g} turns of radius {self.radius:g} is longer "
                    f"than 2πrT = {least:.6g} (u = 0); got {self.value!r}")
        return None


@dataclass(frozen=True)
class Shortening(IntegralConstraint):
    """The end shortening 2πr ∫₀ᵀ (√(1 + u²) − u) dx = value."""

    value: float
    radius: float = 1.0
    name = "shortening"

    def density(self):
        c = 2 * np.pi * self.radius
        return lambda u: c * (_sqrt(1 + u ** 2) - u)


#: Constraint classes by their configuration key (``constraint.length``, …).
CONSTRAINTS = {"length": Length, "shortening": Shortening}
