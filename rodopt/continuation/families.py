"""The families of problems along λ: a fixed mesh, the cells of the mesh in T (and the carry over a cell
boundary), an integral constraint."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..diagnostics import escape_threshold
from ..kkt import cached_per_model, energy_derivatives, energy_parameter_derivatives
from ..mesh import Mesh, make_mesh, window_matrix
from ..models import PRESETS, ModelError, make_model
from ..transcribe import Problem, cell_energy
from .options import THRESHOLDS as TH
from .options import ContinuationOptions


# ---- the family of problems ------------------------------------------------------------

def growth_bound(model, ends) -> float:
    """The max ``|u|`` beyond which a(u) or b(u) exceeds :attr:`Thresholds.escape_growth` times its
    largest magnitude within 1 of the end values (inf if neither does, up to ``|u|`` = 1e6).

    Why: a branch that runs off to infinity (Bratu's upper branch, u ~ log(1/λ) as λ → 0) stays a
    KKT point of the discrete problem all the way, its values growing without bound; where the
    model's values have grown by this factor over those the end values see, no number it gives
    means anything.  For b = −λeᵘ with ends 0 that is ``|u|`` = 1 + ln(1e12) = 28.6, for any λ; for
    polynomial models ~1e3 and more."""
    lo, hi = min(ends) - 1.0, max(ends) + 1.0
    near = np.linspace(lo, hi, TH.model_samples)
    mag = np.geomspace(1.0, 1e6, 2000)
    out = math.inf
    with np.errstate(all="ignore"):
        for which in ("a", "b"):
            scale = float(np.nanmax(np.abs(model.evaluate(which, near))))
            if not (np.isfinite(scale) and scale > 0):
                continue
            for u in (hi + mag, lo - mag):
                bad = ~(np.abs(model.evaluate(which, u)) <= TH.escape_growth * scale)
                if bad.any():
                    out = min(out, float(np.abs(u[np.argmax(bad)])))
    return out


def parameter_family(problem: Problem, key: str) -> Callable[[float], Problem]:
    """``problem_at(λ)`` for a parameter of `problem`: ``'u_left'``, ``'u_right'``, ``'ends'`` (both
    end values), ``'T'`` (the domain length: a :class:`DomainFamily`, a new mesh for each T) or
    ``'model.params.NAME'`` of a preset model (a custom model's expressions are not kept in its
    :class:`~rodopt.models.Model`: build its ``problem_at`` from the expressions)."""
    if key == "T":
        return DomainFamily(problem)
    if key in ("u_left", "u_right"):
        return lambda lam: replace(problem, **{key: float(lam)})
    if key == "ends":
        return lambda lam: replace(problem, u_left=float(lam), u_right=float(lam))
    if key.startswith("model.params."):
        name, m = key.split(".", 2)[2], problem.model
        if m.name not in PRESETS:
            raise ValueError(f"{key}: model {m.name!r} is not a preset; pass problem_at built from its expressions")
        if name not in PRESETS[m.name][0]:
            raise ValueError(f"{key}: model {m.name!r} has no parameter {name!r}")
        return lambda lam: replace(problem, model=make_model(m.name, {**m.params, name: float(lam)}))
    raise ValueError(f"continuation parameter {key!r}: expected u_left, u_right, ends, T or model.params.NAME")


def refusal(p: Problem, integral: bool = False, in_T: bool = False) -> str | None:
    """Why continuation cannot follow `p` (None when it can): the one statement of what it supports.

    `integral`: a family carrying one length or shortening constraint's tension
    (:class:`IntegralFamily`); `in_T`: a :class:`DomainFamily` (a new mesh for each T).  Each
    reason names the configuration key behind it and its value, as the CLI reports it
    (:func:`rodopt.build.check_continuation_key` asks :func:`family_refusal`).
    """
    from ..constraints import IntegralConstraint
    if not isinstance(p, Problem):
        return f"problem_at must return a Problem, got {type(p).__name__}"
    for c in p.constraints:
        if c.name == "thickness":
            return (f"constraint.thickness: continuation does not handle a thick rod (got {c.d:g}); drop "
                    "constraint.thickness to continue")
        if c.name != "windows" and not isinstance(c, IntegralConstraint):
            return (f"continuation does not handle the constraint {c.name!r}: it follows the windows and, on a "
                    "fixed mesh, one length or shortening constraint")
    if p.integrals:
        con = p.integrals[0]
        key = f"constraint.{con.name} (got {con.value:g})"
        if in_T:
            return (f"{key}: continuation in domain.T does not handle a length or shortening constraint: its "
                    f"tension is carried on a fixed mesh only; use `rodopt sweep` with T, or drop "
                    f"constraint.{con.name}")
        if not integral:
            return (f"{key}: this continuation (two parameters, or a family without the constraint at its "
                    f"start) does not handle a length or shortening constraint; continue in one parameter, "
                    f"or drop constraint.{con.name}")
        if len(p.integrals) != 1:
            return (f"continuation with an integral constraint takes the windows and one length or shortening "
                    f"constraint, got {[c.name for c in p.constraints]}")
    elif integral:
        return "an integral family needs one length or shortening constraint, got none"
    if np.isfinite(p.bounds[0]) or np.isfinite(p.bounds[1]):
        return f"solver.bounds: continuation does not handle box bounds on u (got {[float(b) for b in p.bounds]})"
    if p.symmetric:
        return ("solver.symmetric: continuation does not handle the symmetric reduction (got true); a "
                "mirror-symmetric problem is detected and its bifurcations classified without it")
    if in_T and p.kind == "=":
        return f"constraint.kind: {EQUALITY_IN_T} (got '='); use kind '>=' or 'none', or `rodopt sweep`"
    return None


def family_refusal(problem: Problem, in_T: bool = False, two_parameter: bool = False) -> str | None:
    """Why the family continuation would follow `problem` in refuses it (None when it accepts it).

    The family is the one :func:`~rodopt.continuation.step.make_continuer` picks: a
    :class:`DomainFamily` in T (`in_T`), the plain fixed-mesh :class:`Family` of a two-parameter
    curve (`two_parameter`), an :class:`IntegralFamily` with a length or shortening constraint, a
    :class:`Family` otherwise; each one's ``accepts``.
    """
    if in_T:
        return DomainFamily.accepts(problem)
    if two_parameter:
        return Family.accepts(problem)
    return (IntegralFamily if isinstance(problem, Problem) and problem.integrals else Family).accepts(problem)


def check_problem(p: Problem, ref: Problem | None, integral: bool = False) -> None:
    """Raise the :func:`refusal` of `p` (TypeError for a non-Problem, ValueError otherwise), and refuse
    a `p` whose mesh, windows or kind differ from `ref`'s."""
    why = refusal(p, integral)
    if why is not None:
        raise (TypeError if not isinstance(p, Problem) else ValueError)(why)
    if ref is not None and integral and type(p.integrals[0]) is not type(ref.integrals[0]):
        raise ValueError("problem_at must keep the kind of integral constraint (length or shortening)")
    if ref is not None and (p.mesh.n != ref.mesh.n or not np.array_equal(p.mesh.x, ref.mesh.x)
                            or not np.array_equal(p.windows, ref.windows) or p.kind != ref.kind):
        raise ValueError("problem_at must keep the mesh and the windows (continuation is on a fixed mesh; in the "
                         "domain length, pass a DomainFamily)")


class Family:
    """problem_at with a cache, the fixed mesh data, and the KKT residual of an active set."""

    #: Unknowns of z between the multipliers f_A and λ (1 for the tension of :class:`IntegralFamily`).
    extra = 0

    @classmethod
    def accepts(cls, problem: Problem) -> str | None:
        """Why this family cannot carry `problem` (None when it can): :func:`refusal`."""
        return refusal(problem, integral=cls.extra > 0)

    def __init__(self, problem_at: Callable[[float], Problem], lam0: float, opts: ContinuationOptions):
        self.problem_at, self.opts = problem_at, opts
        self.cache: dict = {}
        self._rows: dict = {}
        p0 = problem_at(float(lam0))
        check_problem(p0, None, self.extra > 0)
        self.ref = p0
        mesh = p0.mesh
        self.mesh, self.x, self.N = mesh, mesh.x, mesh.n
        self.n = self.N - 2
        self.pairs = p0.windows
        self.M = self.pairs.shape[0]
        self.kind = p0.kind
        self.W = window_matrix(self.x, self.pairs).tocsr() if self.M else sp.csr_matrix((0, self.N))
        self.Wf = self.W[:, 1:-1].tocsr()
        h = mesh.cells
        m = np.zeros(self.N)
        m[:-1] += 0.5 * h
        m[1:] += 0.5 * h
        self.mass = m
        self.mf = m[1:-1]
        self.starts = self.x[self.pairs[:, 0]] if self.M else np.zeros(0)
        # the mirror image of each window (x -> T - x maps [s, s + w] onto [T - s - w, T - s]), or -1
        self.mirror = np.full(self.M, -1)
        if self.M and mesh.is_symmetric():
            image = mesh.T - mesh.window - self.starts
            k = np.clip(np.searchsorted(self.starts, image), 0, self.M - 1)
            for cand in (k, np.clip(k - 1, 0, self.M - 1)):
                hit = np.abs(self.starts[cand] - image) <= TH.mirror_start * max(1.0, mesh.T)
                self.mirror[hit] = cand[hit]
        self.u_max = opts.u_max if opts.u_max is not None else escape_threshold(p0.model)
        self._growth: dict = {}
        self._rates: dict = {}      # λ -> dp/dλ of the model's parameters, or False (:meth:`_exact_lam`)
        self._gp = None             # (λ, v, ∂∇F_h/∂p) of the last residual that computed it

    def escape_bound(self, lam: float, u_abs: float) -> float:
        """The max ``|u|`` past which a point at λ is an escape: :attr:`ContinuationOptions.u_max` when
        set; else the smaller of the model's escape threshold (a(u) has dropped by 1000,
        :func:`rodopt.diagnostics.escape_threshold`) and, once ``|u|`` is well off the end values, its
        growth bound at λ (:func:`growth_bound`)."""
        if self.opts.u_max is not None:
            return self.u_max
        p = self.problem(lam)
        ends = (p.u_left, p.u_right)
        if u_abs <= max(abs(e) for e in ends) + TH.escape_floor:
            return self.u_max
        key = float(lam)
        if key not in self._growth:
            if len(self._growth) > 64:
                self._growth.clear()
            self._growth[key] = growth_bound(p.model, ends)
        return min(self.u_max, self._growth[key])

    def problem(self, lam: float) -> Problem:
        key = float(lam)
        p = self.cache.get(key)
        if p is None:
            p = self.problem_at(key)
            check_problem(p, self.ref, self.extra > 0)
            if len(self.cache) > 64:
                self.cache.clear()
            self.cache[key] = p
        return p

    def full_u(self, v: np.ndarray, lam: float) -> np.ndarray:
        p = self.problem(lam)
        return np.concatenate([[p.u_left], v, [p.u_right]])

    def residual(self, v, f, lam, A):
        """(G, F_h, ∇F_h, Hessian, u) at (v, f, λ) for the active windows A (index array)."""
        p = self.problem(lam)
        u = self.full_u(v, lam)
        if self._exact_lam(lam) is not None:
            e, g, H, gp = energy_parameter_derivatives(p, u)
            self._gp = (float(lam), np.array(v, float), gp)
        else:
            e, g, H = energy_derivatives(p, u)
        WA, WfA, _ = self.rows(A, lam)
        r = np.concatenate([g[1:-1] - WfA.T @ f, WA @ u])
        return r, e, g, H, u

    def _exact_lam(self, lam: float) -> np.ndarray | None:
        """dp/dλ of the model's parameters where λ enters only through them, else None.

        Then G_λ = ∂∇F_h/∂p · dp/dλ on the free nodes (the window rows do not depend on λ): exact,
        from the cell functions' own derivative, where a difference quotient needs the residual
        at another λ (a new problem, every cell evaluated again: half the residuals of a
        Newton step).  It applies when the problems at λ ± d differ from the one at λ only in
        the values of one :class:`~rodopt.models.ModelFamily` (same mesh, ends, constraints,
        bounds) and the family's residual is this class's; dp/dλ is the central difference of
        the values, exact for parameters affine in λ (a model parameter as the key).
        """
        if type(self).residual is not Family.residual:
            return None
        key = float(lam)
        hit = self._rates.get(key)
        if hit is None:
            d = self.opts.fd_step * max(1.0, abs(lam))
            try:
                p, hi, lo = self.problem(key), self.problem(key + d), self.problem(key - d)
            except (ModelError, ValueError):      # λ ± d refused (a preset's range): the difference decides
                return None
            fam = p.model.family
            same = fam is not None and all(
                q.model.family is fam and q.mesh is p.mesh and q.u_left == p.u_left and q.u_right == p.u_right
                and q.constraints == p.constraints and q.bounds == p.bounds and q.symmetric == p.symmetric
                for q in (hi, lo))
            hit = (fam.values(hi.model) - fam.values(lo.model)) / (2 * d) if same else False
            if len(self._rates) > 256:
                self._rates.clear()
            self._rates[key] = hit
        return None if hit is False else hit

    def _exact_r_lam(self, v, f, lam, A) -> np.ndarray | None:
        rate = self._exact_lam(lam)
        if rate is None:
            return None
        hit = self._gp
        if hit is None or hit[0] != float(lam) or not np.array_equal(hit[1], v):
            self.residual(v, f, lam, A)
            hit = self._gp
        return np.concatenate([hit[2][1:-1] @ rate, np.zeros(len(A))])

    def rows(self, A, lam: float | None = None) -> tuple:
        """(W_A, W_A at the free nodes, W_A at the free nodes as COO), cached per active set.

        `lam` is for families whose windows move with λ (:class:`CellFamily`); here W is fixed."""
        key = np.asarray(A, np.int64).tobytes()
        hit = self._rows.get(key)
        if hit is None:
            if len(self._rows) > 256:
                self._rows.clear()
            WfA = self.Wf[A]
            hit = self._rows[key] = (self.W[A], WfA, WfA.tocoo())
        return hit

    # The geometry at λ.  On a fixed mesh it is the same for every λ; continuation in T
    # (:class:`CellFamily`) moves the nodes, and every use that depends on where the nodes are
    # goes through these, with the λ of the point it is about.
    def W_at(self, lam: float) -> sp.csr_matrix:
        return self.W

    def Wf_at(self, lam: float) -> sp.csr_matrix:
        return self.Wf

    def x_at(self, lam: float) -> np.ndarray:
        return self.x

    def starts_at(self, lam: float) -> np.ndarray:
        return self.starts

    def mesh_at(self, lam: float) -> Mesh:
        return self.mesh

    def dW(self, lam: float) -> sp.csr_matrix | None:
        """∂W/∂λ, or None where the windows do not move with λ."""
        return None

    def dends(self, lam: float) -> np.ndarray:
        """d(u_left, u_right)/dλ (a central difference: the end values are the caller's)."""
        d = self.opts.fd_step * max(1.0, abs(lam))
        hi, lo = self.problem(lam + d), self.problem(lam - d)
        return np.array([hi.u_left - lo.u_left, hi.u_right - lo.u_right]) / (2 * d)

    def admits(self, lam: float) -> bool:
        """Whether a corrector point at λ belongs to this family (always, on a fixed mesh)."""
        return True

    def polish_problem(self, lam: float, start) -> Problem | None:
        """The problem whose windows polish a start's multipliers (None: no polish)."""
        return self.problem(lam)

    def r_lam(self, v, f, lam, A) -> np.ndarray:
        """G_λ at (v, f, λ): exact where λ is a model parameter (:meth:`_exact_lam`), else a central
        difference."""
        exact = self._exact_r_lam(v, f, lam, A)
        if exact is not None:
            return exact
        d = self.opts.fd_step * max(1.0, abs(lam))
        return (self.residual(v, f, lam + d, A)[0] - self.residual(v, f, lam - d, A)[0]) / (2 * d)

    def r_lam_newton(self, v, f, lam, A, r) -> np.ndarray:
        """G_λ for a corrector's Newton step, given G = `r` at (v, f, λ): exact where λ is a model
        parameter (from the evaluation that gave `r`), else a forward difference (one residual,
        each a new problem at λ + d, instead of two; its O(d) error, 1e-6 relative, slows
        Newton's last step only — the tangent is the central difference's)."""
        exact = self._exact_r_lam(v, f, lam, A)
        if exact is not None:
            return exact
        d = self.opts.fd_step * max(1.0, abs(lam))
        return (self.residual(v, f, lam + d, A)[0] - r) / d

    def weights(self, m: int) -> np.ndarray:
        return np.concatenate([self.mf, np.ones(m), [1.0]])

    def jacobian(self, H, A, col=None, row=None, lam: float | None = None) -> sp.csc_matrix:
        """[[H_ff, −W_Aᵀ, col_u], [W_A, 0, col_w], [row]] (the λ column and the border when given;
        W_A at `lam` where the windows move with λ)."""
        n, m = self.n, len(A)
        hr, hc, hv = _free_block(H)
        Wc = self.rows(A, lam)[2]
        rows = [hr, Wc.col, n + Wc.row]
        cols = [hc, n + Wc.row, Wc.col]
        vals = [hv, -Wc.data, Wc.data]
        size = n + m
        if col is not None:
            rows.append(np.arange(n + m))
            cols.append(np.full(n + m, n + m))
            vals.append(col)
            size += 1
        if row is not None:
            rows.append(np.full(row.size, n + m))
            cols.append(np.arange(row.size))
            vals.append(row)
        return sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(size, size))


def _free_block(H) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rows, cols, values) of H[1:-1, 1:-1], the free nodes' block, as COO triplets (from a CSR
    H in NumPy: scipy's slicing and conversions cost more than the rest of a Jacobian)."""
    N = H.shape[0]
    if not sp.isspmatrix_csr(H):
        Hc = sp.csr_matrix(H)[1:-1, 1:-1].tocoo()
        return Hc.row, Hc.col, Hc.data
    row = np.repeat(np.arange(N), np.diff(H.indptr))
    col = H.indices
    keep = (row > 0) & (row < N - 1) & (col > 0) & (col < N - 1)
    return row[keep] - 1, col[keep] - 1, H.data[keep]


def lu_solve(J: sp.csc_matrix, rhs: np.ndarray) -> np.ndarray | None:
    try:
        out = spla.splu(J).solve(rhs)
    except RuntimeError:                      # exactly singular
        return None
    return out if np.all(np.isfinite(out)) else None


# ---- continuation in T: the cells of the shift-closed mesh ---------------------------------

#: In T the mesh changes: for T in a cell (c h, (c + 1) h) the nodes keep their order and move
#: affinely with T, at c h they coincide in pairs.  A step towards a boundary b ends CELL_EDGE·h
#: before it and the point is carried onto the next cell's mesh CELL_EDGE·h after it: the
#: branch is not followed over 2·CELL_EDGE·h around each boundary (what changes there is found
#: by comparing the two points: an event, a fold or a bifurcation located to that width).  Near
#: b the mesh has cells of length ε = |T − b|, and Newton stagnates at a residual of about
#: eps·a·|u|/ε (one ulp of u times the 2a/ε of H): measured on Bratu at 40 per turn (a = 1,
#: |u| ≤ 1), 3.9e-12 at ε = CELL_EDGE·h and 3.9e-11 at ε = CELL_EDGE·h / 10, against 3.5e-14 at
#: 0.3 h.  The floor grows with the nodes per unit length N as 1.5e-13·a|u|·N at the edges, where
#: the steps end, and 4 times that at CELL_EDGE·h / 4, closer than which corrector points are
#: refused: below the certificate's 1e-10 up to N ≈ 150 (a|u| ≈ 1) everywhere, up to 600 at the edges.
CELL_EDGE = 2e-3


#: Why equality windows are not continued in T.
EQUALITY_IN_T = ("continuation in T does not handle equality windows: at each cell boundary of the mesh the "
                 "windows starting at k h and T − j h come together in pairs, and held both as equalities their "
                 "multipliers grow like ±1/|T − c h| (the simple model at 20 per turn: 4.5e4 at 1e-3 from a "
                 "boundary), so the branch has no finite arclength across a boundary")


class OutsideCell(RuntimeError):
    """A T outside the cell of a :class:`CellFamily` (the corrector takes it as a failed step)."""


class DomainFamily:
    """``problem_at(T)`` for continuation in the domain length: `problem` on the shift-closed mesh of T.

    The model, the end values, the constraints, the nodes per turn and the window length are
    those of `problem`; only the mesh changes with T (:func:`rodopt.mesh.make_mesh`).
    :func:`follow_branch` recognizes it and follows the branch one cell (c h, (c + 1) h) of the
    mesh at a time, h the mesh spacing (window / nodes per window; module notes, "Continuation in
    T").  Equality windows are refused (:data:`EQUALITY_IN_T`).

    Parameters
    ----------
    problem : Problem
        Problem (A) at any T (its mesh gives ``per_turn`` and the window).

    Examples
    --------
    >>> from rodopt import Problem, make_mesh, make_model
    >>> fam = DomainFamily(Problem(make_model("simple"), make_mesh(3.0, 20)))
    >>> fam(3.02).mesh.n, fam(3.0).mesh.n          # 2 nodes per h inside a cell, 1 at its boundary
    (122, 61)
    """

    @staticmethod
    def accepts(problem: Problem) -> str | None:
        """Why continuation in T cannot follow `problem` (None when it can): :func:`refusal` in T."""
        return refusal(problem, in_T=True)

    def __init__(self, problem: Problem):
        why = self.accepts(problem)
        if why is not None:
            raise (TypeError if not isinstance(problem, Problem) else ValueError)(why)
        self.problem = problem
        mesh = problem.mesh
        self.per_turn, self.window, self.h = mesh.per_turn, mesh.window, mesh.h
        self._cache: dict = {}

    def __call__(self, T: float) -> Problem:
        T = float(T)
        p = self._cache.get(T)
        if p is None:
            if len(self._cache) > 256:
                self._cache.clear()
            p = self._cache[T] = replace(self.problem, mesh=make_mesh(T, self.per_turn, self.window))
        return p


_DGDH: dict = {}


def cell_dgdh(model, n_cells: int):
    """∂/∂h of each cell's ∇e(u_k, u_{k+1}, h) (CasADi, mapped over the cells; cached per model)."""
    def build():
        ul, ur, h = ca.SX.sym("ul"), ca.SX.sym("ur"), ca.SX.sym("h")
        g = ca.gradient(cell_energy(model)(ul, ur, h), ca.vertcat(ul, ur))
        return ca.Function("cell_dgdh", [ul, ur, h], [ca.jacobian(g, h)]).map(n_cells)
    return cached_per_model(_DGDH, model, n_cells, build)


def round_floor(fam: Family, H, u, f, A, lam, cells: np.ndarray | None = None) -> np.ndarray:
    """What rounding leaves of the KKT residual at (u, f, T): eps·(|H| |u| + |W_Aᵀ| |f| + |T| |∂G/∂T|)
    at the nodes and eps·|W_A| |u| at the windows.

    A cell of length ε contributes 2a/ε to H: one ulp of u moves ∇F_h by eps·2a|u|/ε, which
    Newton cannot undo, and near a cell boundary ε is small.  With T an unknown (`cells` given)
    its ulp moves ε by eps·T, and ∇F_h by eps·T·2a|Δu|/ε² (on the simple model at 20 per turn,
    ε = 1e-4 h: 2e-12 where the tolerance is 1e-12).  Converged is below this (plus the relative
    tolerance): :meth:`TContinuer.converged`."""
    WA, WfA, _ = fam.rows(A, lam)
    au = np.abs(u)
    fu = (abs(H) @ au)[1:-1]
    if len(A):
        fu = fu + abs(WfA).T @ np.abs(f)
    if cells is not None:
        c = np.abs(H.diagonal(1)) * np.abs(np.diff(u)) / cells      # |∂∇e/∂ε| of each cell's 1/ε part
        fT = np.zeros(u.size)
        fT[:-1] += c
        fT[1:] += c
        fu = fu + abs(lam) * fT[1:-1]
    # Newton stagnates at about 0.2 of eps·|H| |u| (Bratu at 40 per turn, ε = 2e-3 h … 0.3 h)
    return 2 * np.finfo(float).eps * np.concatenate([fu, abs(WA) @ au])


class CellFamily(Family):
    """The problems of one cell (c h, (c + 1) h) of a :class:`DomainFamily`: a smooth family in T.

    Inside the cell the mesh keeps its nodes, their order and its windows; the nodes k h stay
    and the nodes T − k h move with T, so the cells, W and F_h are smooth in T.  The mesh data of
    :class:`Family` are those at the middle of the cell (the index data — pairs, mirror images,
    the lumped mass h/2 of every free node — are the same throughout); where the position of the
    nodes matters, ``W_at`` & co. give it at T.  G_λ is exact (:meth:`r_lam`), not a difference
    quotient, which would have to stay inside the cell and lose its digits to the small cells near
    its ends.
    """

    def __init__(self, dom: DomainFamily, cell: int, opts: ContinuationOptions):
        h = dom.h
        self.dom, self.cell, self.lo, self.hi = dom, int(cell), cell * h, (cell + 1) * h
        self.edge = CELL_EDGE * h
        self.key = ("cell", int(cell))
        self.T_mid = (cell + 0.5) * h
        self._geom: dict = {}
        self._rows_at: dict = {}
        self._rows_aff: dict = {}
        self._aff = None
        self._floor_args = None
        super().__init__(dom, self.T_mid, opts)
        if self.n < 1:
            raise ValueError(f"continuation in T: the mesh of T in ({self.lo:g}, {self.hi:g}) has no free node")
        # dx/dT of each node: 0 for k h, 1 for T − k h (read off the meshes at two T of the cell)
        x2 = self.problem((cell + 0.75) * h).mesh.x
        rate = (x2 - self.x) / (0.25 * h)
        self.dxdT = np.rint(rate)
        if np.abs(rate - self.dxdT).max() > TH.node_rate or not np.isin(self.dxdT, (0.0, 1.0)).all():
            raise RuntimeError("continuation in T: the nodes of a cell do not move as k h and T − k h")
        self.dcell = np.diff(self.dxdT)
        self.x_mid = self.x

    @property
    def floor(self):
        """The rounding floor of the last residual (:func:`round_floor`), computed when asked for."""
        return None if self._floor_args is None else round_floor(self, *self._floor_args)

    def _affine(self) -> tuple:
        """(W, W at the free nodes) at the middle of the cell and their T-derivatives, same sparsity.

        W is affine in T inside the cell, so W(T) is one axpy on the data (window_matrix per T was a
        sixth of the time of a branch of the simple model at 20 per turn)."""
        if self._aff is None:
            if self.M:
                Wm = window_matrix(self.x_mid, self.pairs).tocsr()
                # window_matrix uses the differences of its x only: with the rates dx/dT it is ∂W/∂T, exactly
                dW = window_matrix(self.dxdT, self.pairs).tocsr()
                if not (np.array_equal(Wm.indptr, dW.indptr) and np.array_equal(Wm.indices, dW.indices)):
                    raise RuntimeError("continuation in T: W and ∂W/∂T of a cell differ in sparsity")
                self._aff = (Wm, dW, Wm[:, 1:-1].tocsr(), dW[:, 1:-1].tocsr())
            else:
                e = sp.csr_matrix((0, self.N))
                self._aff = (e, e, sp.csr_matrix((0, self.n)), sp.csr_matrix((0, self.n)))
        return self._aff

    @staticmethod
    def _at(M0: sp.csr_matrix, dM: sp.csr_matrix, s: float) -> sp.csr_matrix:
        return sp.csr_matrix((M0.data + s * dM.data, M0.indices, M0.indptr), shape=M0.shape)

    def problem(self, lam: float) -> Problem:
        lam = float(lam)
        if not self.lo < lam < self.hi:
            raise OutsideCell(f"T = {lam!r} is outside the cell ({self.lo!r}, {self.hi!r})")
        p = self.cache.get(lam)
        if p is None:
            p = self.dom(lam)
            if p.mesh.n != self.N or not np.array_equal(p.windows, self.pairs):
                raise OutsideCell(f"T = {lam!r}: the mesh is not that of the cell ({self.lo!r}, {self.hi!r})")
            if len(self.cache) > 64:
                self.cache.clear()
            self.cache[lam] = p
        return p

    def _geo(self, lam: float) -> tuple:
        lam = float(lam)
        g = self._geom.get(lam)
        if g is None:
            x = self.problem(lam).mesh.x
            Wm, dW, Wfm, dWf = self._affine()
            s = lam - self.T_mid
            if len(self._geom) > 64:
                self._geom.clear()
            g = self._geom[lam] = (x, self._at(Wm, dW, s), self._at(Wfm, dWf, s),
                                   x[self.pairs[:, 0]] if self.M else np.zeros(0))
        return g

    def W_at(self, lam):
        return self._geo(lam)[1]

    def Wf_at(self, lam):
        return self._geo(lam)[2]

    def x_at(self, lam):
        return self._geo(lam)[0]

    def starts_at(self, lam):
        return self._geo(lam)[3]

    def mesh_at(self, lam):
        return self.problem(lam).mesh

    def dW(self, lam):
        return self._affine()[1]

    def dends(self, lam):
        return np.zeros(2)              # the end values do not depend on T

    def admits(self, lam):
        return self.lo + TH.boundary_zone * self.edge <= lam <= self.hi - TH.boundary_zone * self.edge

    def rows(self, A, lam=None):
        if lam is None:
            return super().rows(A)
        ak = np.asarray(A, np.int64).tobytes()
        key = (ak, float(lam))
        hit = self._rows_at.get(key)
        if hit is None:
            aff = self._rows_aff.get(ak)
            if aff is None:             # the rows of A at the middle of the cell and their T-derivatives
                if len(self._rows_aff) > 256:
                    self._rows_aff.clear()
                Wm, dW, Wfm, dWf = self._affine()
                WfA = Wfm[A]
                coo = WfA.tocoo()
                aff = self._rows_aff[ak] = (Wm[A], dW[A], WfA, dWf[A], coo.row, coo.col)
            WA0, dWA, WfA0, dWfA, row, col = aff
            s = float(lam) - self.T_mid
            WfA = self._at(WfA0, dWfA, s)
            if len(self._rows_at) > 256:
                self._rows_at.clear()
            hit = self._rows_at[key] = (self._at(WA0, dWA, s), WfA,
                                        sp.coo_matrix((WfA.data, (row, col)), shape=WfA.shape))
        return hit

    def residual(self, v, f, lam, A):
        out = super().residual(v, f, lam, A)
        self._floor_args = (out[3], out[4], f, A, lam, self.problem(lam).mesh.cells)
        return out

    def r_lam_newton(self, v, f, lam, A, r) -> np.ndarray:
        return self.r_lam(v, f, lam, A)                 # exact here

    def r_lam(self, v, f, lam, A) -> np.ndarray:
        """∂G/∂T: the cells' lengths move at dℓ/dT = ±1 or 0, the windows' weights with them."""
        p = self.problem(lam)
        u = self.full_u(v, lam)
        cells = p.mesh.cells
        dgdh = np.asarray(cell_dgdh(p.model, cells.size)(u[None, :-1], u[None, 1:], cells[None, :]))
        dg = np.zeros(self.N)
        dg[:-1] += dgdh[0] * self.dcell
        dg[1:] += dgdh[1] * self.dcell
        dWA = self.dW(lam)[A]
        return np.concatenate([dg[1:-1] - dWA[:, 1:-1].T @ f, dWA @ u])

    def clear(self) -> None:
        """Drop the caches (the branch has left the cell; a record rebuilds what it needs)."""
        self.cache.clear()
        self._geom.clear()
        self._rows_at.clear()
        self._rows_aff.clear()
        self._rows.clear()
        self._floor_args = None
        # the window matrices are rebuilt when the branch comes back: at 4000 nodes they are megabytes
        # per cell, and a branch crosses hundreds of cells (W and Wf of Family are not used in T: W_at is)
        self._aff = None
        self.W = self.Wf = None


class FrozenFamily(Family):
    """The one problem at a T at (or within CELL_EDGE·h/4 of) a cell boundary: a start or an end
    there.  λ does not enter it (G_λ = 0: its tangent is ±e_λ); the branch leaves it for the
    cell its tangent points into (:meth:`TContinuer.hop`)."""

    def __init__(self, dom: DomainFamily, T: float, opts: ContinuationOptions):
        self.T0 = float(T)
        self.key = ("at", self.T0)
        self._floor_args = None
        p = dom(self.T0)
        super().__init__(lambda lam: p, self.T0, opts)

    @property
    def floor(self):
        return None if self._floor_args is None else round_floor(self, *self._floor_args)

    def dends(self, lam):
        return np.zeros(2)

    def admits(self, lam):
        return lam == self.T0

    def residual(self, v, f, lam, A):
        out = super().residual(v, f, lam, A)
        self._floor_args = (out[3], out[4], f, A, lam)
        return out


def node_labels(x: np.ndarray, T: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(k, j) of each node: x = k h (else −1) and x = T − j h (else −1); both at a merged node."""
    k = np.rint(x / h)
    j = np.rint((T - x) / h)
    tol = TH.node_label * h
    return (np.where(np.abs(x - k * h) <= tol, k, -1).astype(int),
            np.where(np.abs(T - x - j * h) <= tol, j, -1).astype(int))


class Carry:
    """The map of a point of one mesh onto the mesh of another T (a cell boundary between them).

    Nodes by their label: the node k h, and the node T − j h, keeps its index k (j) on the new
    mesh — its position moves continuously with T, and so does u there; a node the new mesh
    has and the old one has not (born at an end of the domain) is interpolated.  Windows by
    their cluster: at a boundary the windows starting at k h and at T − j h ≈ k h come together
    in pairs, and the force of the pair stays with the one on the same side of the pair: the
    pair's two windows swap families as the moving one passes the fixed one (measured on the
    simple model, T = 4 ± 1e-4 at 20 per turn: the atom on the windows at 1.2 and 1.2499 goes to
    those at 1.2001 and 1.25, with the same forces to 3 digits).  A merged window (a mesh at the
    boundary itself) shares its force between the two of its pair, and the active-set rounds
    after the map sort them.
    """

    def __init__(self, h: float, x0, T0, pairs0, x1, T1, pairs1):
        L0, R0 = node_labels(x0, T0, h)
        L1, R1 = node_labels(x1, T1, h)
        self.N1 = x1.size
        # node i of the new mesh <- node src[i] of the old one (-1: born, interpolated)
        src = np.full(x1.size, -1)
        for lab0, lab1 in ((L0, L1), (R0, R1)):
            pos = {int(k): i for i, k in enumerate(lab0) if k >= 0}
            for i in np.flatnonzero((lab1 >= 0) & (src < 0)):
                src[i] = pos.get(int(lab1[i]), -1)
        self.src, self.x1 = src, x1
        # windows: cluster = the nearest multiple of h of the start; family of the start node
        self.w_targets: list = []
        if len(pairs0) and len(pairs1):
            s0, s1 = x0[pairs0[:, 0]], x1[pairs1[:, 0]]
            c0, c1 = np.rint(s0 / h).astype(int), np.rint(s1 / h).astype(int)
            isL0, isR0 = L0[pairs0[:, 0]] >= 0, R0[pairs0[:, 0]] >= 0
            isL1, isR1 = L1[pairs1[:, 0]] >= 0, R1[pairs1[:, 0]] >= 0
            by = {}
            for j, cl in enumerate(c1):
                by.setdefault(int(cl), []).append(j)
            for i in range(len(pairs0)):
                cands = by.get(int(c0[i]), [])
                if isL0[i] and isR0[i]:
                    tg = cands
                else:
                    other = [j for j in cands if (isR1[j] if isL0[i] else isL1[j])]
                    tg = other[:1] or cands[:1]
                self.w_targets.append(list(tg))
        self.M1 = len(pairs1)

    def nodal(self, v: np.ndarray, ends: tuple | None) -> np.ndarray:
        """A nodal vector onto the new nodes: the labelled ones copied, the born ones interpolated
        (`ends` the new end values; None for a rate, whose born nodes get 0)."""
        out = np.zeros(self.N1)
        have = self.src >= 0
        out[have] = v[self.src[have]]
        if ends is not None:
            out[0], out[-1] = ends
            have[[0, -1]] = True
            out[~have] = np.interp(self.x1[~have], self.x1[have], out[have])
        return out

    def windows(self, f: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(force, active) on the new windows."""
        f1, a1 = np.zeros(self.M1), np.zeros(self.M1, bool)
        for i, tg in enumerate(self.w_targets):
            if tg and (active[i] or f[i] != 0):
                f1[tg] += f[i] / len(tg)
                a1[tg] = True
        return f1, a1


# ---- an integral constraint (length, shortening): its tension as one more unknown ------------

#: CasADi cell functions of an integral's density (value, gradient, Hessian in (u_k, u_{k+1})), by
#: (constraint class, radius, cells): built once, as the energy's are (:func:`rodopt.kkt.energy_derivatives`).
_INTEGRAL_CELLS: dict = {}


def integral_cells(con, n_cells: int):
    key = (type(con), float(con.radius), n_cells)
    fn = _INTEGRAL_CELLS.get(key)
    if fn is None:
        from ..mesh import gauss2
        if len(_INTEGRAL_CELLS) > 16:
            _INTEGRAL_CELLS.clear()
        ul, ur, h = ca.SX.sym("ul"), ca.SX.sym("ur"), ca.SX.sym("h")
        e = gauss2(con.density(), ul, ur, h)          # the NLP's own quadrature (IntegralConstraint.cells)
        Hq, gq = ca.hessian(e, ca.vertcat(ul, ur))
        fn = _INTEGRAL_CELLS[key] = ca.Function("integral_cells", [ul, ur, h],
                                                [e, gq, ca.reshape(Hq, 4, 1)]).map(n_cells)
    return fn


class IntegralFamily(Family):
    """A fixed-mesh family with one integral constraint Q_h(u) = L (length or shortening).

    Its tension τ (the constraint's multiplier, τ = dF*/dL) is one more unknown, stored in z
    between the window multipliers and λ: z = [v, f_A, τ, λ].  The KKT system is that of the
    Lagrangian F_h − τ (Q_h − L):

        G = [ ∇F_h − τ ∇Q_h at the free nodes − W_𝒜ᵀ f ;  W_𝒜 u ;  Q_h(u) − L ],

    Q_h by the two-point Gauss rule per cell exactly as the NLP computes it.  The Hessian a point
    carries (``Pt.H``) is that of the Lagrangian, ∇²F_h − τ ∇²Q_h, with ∇Q_h and Q_h attached to it
    (``H.gQ``, ``H.Q``): :meth:`jacobian` borders the system with them at the same u.  Callers
    that pass the multipliers without τ (the event code, a journal read back) get the
    least-squares τ of the stationarity rows at (v, f, λ), exact at a KKT point.
    """

    extra = 1

    def constraint(self, lam: float):
        return self.problem(lam).integrals[0]

    def polish_problem(self, lam: float, start) -> Problem | None:
        # the windows polish on the effective problem b − τq at the start's tension (the rows of
        # Problem (A) alone would pull u off the length); without a reported tension, no polish
        rep = (getattr(start, "constraints", None) or {}).get(self.constraint(lam).name)
        return self.problem(lam).effective({self.constraint(lam).name: rep}) if rep else None

    def integral(self, lam: float, u: np.ndarray) -> tuple:
        """(Q_h(u), ∇Q_h, ∇²Q_h) at λ (all nodes)."""
        return self.integral_of(self.constraint(lam), self.mesh, u)

    @staticmethod
    def integral_of(con, mesh, u: np.ndarray) -> tuple:
        """(Q_h(u), ∇Q_h, ∇²Q_h) of the integral constraint `con` on `mesh` (all nodes)."""
        N = u.size
        e, g, H = (np.asarray(a) for a in integral_cells(con, N - 1)(u[:-1].reshape(1, -1),
                                                                      u[1:].reshape(1, -1),
                                                                      mesh.cells.reshape(1, -1)))
        grad = np.zeros(N)
        np.add.at(grad, np.arange(N - 1), g[0])
        np.add.at(grad, np.arange(1, N), g[1])
        k = np.arange(N - 1)
        hess = sp.coo_matrix((np.concatenate([H[0], H[2], H[1], H[3]]),
                              (np.concatenate([k, k, k + 1, k + 1]), np.concatenate([k, k + 1, k, k + 1]))),
                             shape=(N, N)).tocsr()
        return float(e.sum()), grad, hess

    def _tau_ls(self, g, gQ, f, A, lam) -> float:
        """τ minimizing the stationarity residual ∇F − W_Aᵀ f − τ ∇Q in the inverse lumped mass."""
        r = g[1:-1] - self.rows(A, lam)[1].T @ f
        q = gQ[1:-1]
        den = float(q @ (q / self.mf))
        return float(q @ (r / self.mf)) / den if den > 0 else 0.0

    def tension(self, v, f, lam, A) -> float:
        p = self.problem(lam)
        u = self.full_u(v, lam)
        _, g, _ = energy_derivatives(p, u)
        return self._tau_ls(g, self.integral(lam, u)[1], np.asarray(f, float), A, lam)

    def residual(self, v, f, lam, A):
        """(G, F_h, ∇ of the Lagrangian, its Hessian with ∇Q_h attached, u); `f` is f_A with τ last, or f_A."""
        p = self.problem(lam)
        u = self.full_u(v, lam)
        e, g, H = energy_derivatives(p, u)
        Q, gQ, HQ = self.integral(lam, u)
        WA, WfA, _ = self.rows(A, lam)
        f = np.asarray(f, float)
        if f.size == len(A) + 1:
            tau, f = float(f[-1]), f[:-1]
        else:
            tau = self._tau_ls(g, gQ, f, A, lam)
        gL = g - tau * gQ
        HL = (H - tau * HQ).tocsr()
        HL.gQ, HL.Q, HL.tau = gQ, Q, tau    # the border of the Jacobian at this u (read by jacobian)
        r = np.concatenate([gL[1:-1] - WfA.T @ f, WA @ u, [Q - self.constraint(lam).value]])
        return r, e, gL, HL, u

    def r_lam_newton(self, v, f, lam, A, r) -> np.ndarray:
        return self.r_lam(v, f, lam, A)                 # the tension's system: the central difference

    def r_lam(self, v, f, lam, A) -> np.ndarray:
        f = np.asarray(f, float)
        if f.size == len(A):            # one τ for both sides of the difference
            f = np.append(f, self.tension(v, f, lam, A))
        return super().r_lam(v, f, lam, A)

    def weights(self, m: int) -> np.ndarray:
        return np.concatenate([self.mf, np.ones(m), [1.0, 1.0]])       # τ weighted as a multiplier

    def jacobian(self, H, A, col=None, row=None, lam: float | None = None) -> sp.csc_matrix:
        """[[H_ff, −W_Aᵀ, −∇Q, col_u], [W_A, 0, 0, col_w], [∇Qᵀ, 0, 0, col_Q], [row]]."""
        n, m = self.n, len(A)
        Hc = H[1:-1, 1:-1].tocoo()
        Wc = self.rows(A, lam)[2]
        q, k = H.gQ[1:-1], np.arange(n)
        rows = [Hc.row, Wc.col, n + Wc.row, k, np.full(n, n + m)]
        cols = [Hc.col, n + Wc.row, Wc.col, np.full(n, n + m), k]
        vals = [Hc.data, -Wc.data, Wc.data, -q, q]
        size = n + m + 1
        if col is not None:
            rows.append(np.arange(size))
            cols.append(np.full(size, size))
            vals.append(col)
            size += 1
        if row is not None:
            rows.append(np.full(row.size, size - 1))
            cols.append(np.arange(row.size))
            vals.append(row)
        return sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(size, size))
