"""Pseudo-arclength continuation of the discrete KKT points in a scalar parameter, with exact windows.

What.  :func:`follow_branch` follows the KKT points of the discrete Problem (A) — nodal u on a
fixed shift-closed mesh, the multipliers f of the closed windows, and a scalar parameter λ that
enters the model or the end values through a caller's ``problem_at(λ) -> Problem``, or the
domain length T with a mesh for each T (:class:`DomainFamily`, cell by cell of the mesh) — through
folds, bifurcation points and contact events, and switches onto the branches that bifurcate.
Nothing is smoothed: on a piece of branch where the set 𝒜 of closed windows is fixed, the KKT
conditions

    G(v, f, λ) = [ ∂F_h/∂u (u) at the free nodes − W_𝒜ᵀ f ;  W_𝒜 u ] = 0,     u = (u_L(λ), v, u_R(λ)),

are a smooth square system (W is :func:`rodopt.mesh.window_matrix`, W u = B(u) exactly), and
the branch is its solution curve; the inequalities only decide where 𝒜 changes.

How.

- Predictor: the tangent t of the curve, from the bordered Jacobian [[G_z, G_λ], [⟨t_prev, ·⟩]]
  (whose solution has ⟨t_prev, t⟩ = 1, so the orientation follows the previous tangent).  G_z
  is the Hessian of F_h (CasADi, :func:`rodopt.kkt.energy_derivatives`) bordered by the window
  rows, G_λ a central difference in λ (problems are rebuilt by ``problem_at``).  The inner
  product weights u by the lumped mass (an L² norm that does not change with h), f and λ by 1.
- Corrector: Newton on [G; ⟨t, z − z₀⟩ − Δs] = 0.  The step grows by
  :attr:`ContinuationOptions.grow` after a quick convergence, halves after a failure or a turn of
  the tangent sharper than :attr:`ContinuationOptions.min_cos`, between ``ds_min`` and ``ds_max``.
- Contact events: a multiplier of 𝒜 crossing below zero (the window opens) or a window outside
  𝒜 whose B crosses below zero (it closes).  The first crossing is located by the Illinois
  secant on that function of the arclength (each trial a corrector solve from the last point).
  Which windows change there is decided by the rates: with dλ = ±1, (du, df) solve the
  linearized KKT system in which every window at zero is a complementarity pair (B-rate ≥ 0,
  f-rate ≥ 0, one of them 0), a small LCP solved by a primal active-set loop (one linear solve
  per round), so that degenerate events — mirror images crossing together, the whole interior
  of a contact interval closing at once, several crossings at one point — get the one
  admissible set of a convex problem; subsets of the candidates are the fallback.  The new
  tangent is oriented by complementarity (a window that closed takes force, one that opened
  opens), not by the old tangent, whose multiplier part jumps.  A point where weakly active
  windows go the wrong way at once is an event at that point, resolved the same way.  Steps
  whose event point or new point violates anything are halved, never accepted.
- Non-regular events (no active set lets every changing window go the right way): away from a
  fold (``|dλ/ds|`` > :data:`NATURAL_SLOPE` in the norm of (u, λ)) a natural-parameter step
  crosses them (:func:`_natural_pass`): the certified KKT point at λ_e + δ, λ fixed, from the
  tangent's predictor (active-set rounds, the sweeps' corrector as the fallback; in T on the
  cell's mesh or carried onto the next one), accepted when it is near the predictor in u and
  energy with the old Morse index; its tangent keeps the sign of dλ/ds.  δ is halved
  :data:`NATURAL_HALVINGS` times before the branch ends.  The record is an event with
  ``passage`` ``'natural'`` and ``bracket`` (λ_e, λ_e + δ); where the branch has no continuation
  (the point stays away as δ shrinks), :attr:`ContinuationOptions.max_jump` may let it go on on
  that point (``passage`` ``'jump'``).
- Each accepted point is certified as the corrector's points are: feasibility, multiplier signs,
  complementarity and stationarity at :attr:`ContinuationOptions.tol`, with the thresholds of
  :class:`~rodopt.tolerances.Tolerances`.
- Stability (:func:`stability`): the second variation on the critical cone.  Windows with
  f > threshold are strongly active (their rows are held), windows with f ≈ 0 and B ≈ 0 weakly
  active (inequalities).  On P = null space of the strong rows: the smallest eigenvalues of the
  reduced Hessian in the lumped-mass pencil (dense up to :data:`DENSE_MAX` free nodes, else
  ARPACK shift-invert on the saddle system) and the Morse index; on L = null space of strong and
  weak rows (the cone's lineality space) the same; the minimum of the Rayleigh quotient on the
  cone {v ∈ P : W_weak v ≥ 0} by enumerating its faces when there are at most
  :attr:`ContinuationOptions.cone_enumerate` weak windows (exact up to repeated eigenvalues),
  otherwise bounded (``cone_exact`` False).  ``stable``: no direction of negative curvature in
  the cone — the Morse index is 0, or, with weakly active windows, the cone excludes every
  negative direction.
- Folds: dλ/ds changes sign along a piece with a fixed active set; located by the Illinois
  secant on dλ/ds in arclength, with the error bound max ``|dλ/ds|`` × bracket.
- Bifurcation points: the number of negative eigenvalues on P (or on L: a bifurcation in the face
  where the weak windows stay closed) changes while dλ/ds keeps its sign; located by the secant
  on that eigenvalue, with the bracket in λ as the error.  The critical mode is classified under
  x → T − x when the problem and the point are mirror symmetric (``'symmetric'``,
  ``'antisymmetric'``, None otherwise).
- Branch switching (``max_branches`` > 1): from the located point z*, the predictor z* ± ε d with
  d the critical mode (and its multipliers) made orthogonal to the old tangent, the corrector
  with the arclength row ⟨d, z − z*⟩ = ± ε, then each half followed away from z*; a half that
  violates a window or a multiplier sign is no KKT point of the problem and is dropped (a
  one-sided bifurcation at a weakly active window).  Bifurcations found on new branches are
  switched in turn while the number of branches stays below ``max_branches``.

- Continuation in T (``problem_at`` a :class:`DomainFamily`): the mesh is that of T.  For T in a
  cell (c h, (c + 1) h) of the shift-closed mesh its nodes (k h fixed, T − k h moving with T)
  keep their order and the windows their indices, so each cell is a smooth family of fixed size
  (:class:`_CellFamily`, with ∂G/∂T exact from the cells' rates ±1) on which everything above
  runs unchanged.  A step towards a boundary ends at CELL_EDGE·h from it, T held there; the
  point is then carried onto the next cell's mesh (:class:`_Carry`: u node by node, each node
  keeping its index; the forces pair by pair, the two windows that come together at the boundary
  swapping families) and corrected there along the carried tangent, CELL_EDGE·h beyond the
  boundary, its tangent oriented by the old one's u- and T-parts (:meth:`_TContinuer.hop`).
  Windows left violated go in or out at that T (an event across the boundary), and dT/ds or the
  Morse index changing between the two points is a fold or a bifurcation there, each located to
  the width of the gap.  Each point is analysed, certified and recorded on its own mesh
  (:attr:`BranchPoint.mesh`); a T at a boundary (a start, an end of the range) is solved on its
  own mesh (the merged one) and left into the cell the tangent points to.  Near a boundary the
  small cells limit the residual's precision: Newton stops at a floor of the rounding
  (:func:`_round_floor`).

- A length or shortening constraint (:class:`_IntegralFamily`): its tension τ is one more unknown
  (z = [v, f, τ, λ]) and Q_h(u) − L one more equation, the Hessian that of the Lagrangian
  ∇²F_h − τ∇²Q_h, and ∇Q_h one more strongly active row of the second variation (the Morse index
  of the constrained problem).  On a fixed mesh only.

Scope: Problem (A) with ``'>='`` or ``'='`` windows or none, at most one length or shortening
constraint (not in T), no finite box, no symmetric reduction; ``problem_at`` keeps the mesh, or is a
:class:`DomainFamily` (continuation in T; there without equality windows, whose multipliers grow
without bound at each cell boundary).  A start is a :class:`~rodopt.solution.Solution`, a nodal
array (Newton from it) or None (IPOPT at λ₀).
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import casadi as ca
import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .corrector import previous_active
from .diagnostics import escape_threshold
from .kkt import cached_per_model, energy_derivatives, kkt_residual, nullspace_smallest, polish
from .mesh import Mesh, make_mesh, primitive, window_matrix
from .models import PRESETS, ModelError, make_model
from .solution import Result, Solution
from .solve import SolverOptions, solve_problem
from .tolerances import Tolerances
from .transcribe import Problem, cell_energy

__all__ = ["ContinuationOptions", "Stability", "BranchPoint", "Branch", "SpecialPoint", "ContinuationResult",
           "follow_branch", "stability", "parameter_family", "mirror_class", "DENSE_MAX", "DomainFamily",
           "switch_task"]

#: Up to this many free nodes the second variation is dense (a null-space basis and ``eigh``).
DENSE_MAX = 800

#: A window of the active set is strongly active when f > STRONG · max f (and above the sign
#: tolerance): the rule of :func:`rodopt.kkt.second_order`.
STRONG = 1e-6

#: A mode is symmetric (antisymmetric) when ``‖φ ∓ Rφ‖ ≤ MIRROR_TOL ‖φ‖`` in the lumped-mass norm,
#: R the reflection x → T − x; the base point must be symmetric to MIRROR_TOL · max(1, max ``|u|``).
MIRROR_TOL = 1e-6

#: Trials of one location (events, folds, bifurcations, the end of the range).
MAX_LOCATE = 40


@dataclass(frozen=True)
class ContinuationOptions:
    """Controls of :func:`follow_branch`.

    Parameters
    ----------
    ds, ds_min, ds_max : float
        First, smallest and largest arclength step.  The arclength measures u in the
        lumped-mass (L²) norm, the multipliers and λ as they are.
    grow : float
        Step factor after a corrector that converged in at most `fast` Newton iterations.
    fast : int
    max_newton : int
        Newton iterations per corrector solve.
    max_steps : int
        Accepted steps per direction of a branch.
    max_events : int
        Contact events per direction of a branch (an atom crossing the nodes makes one per node).
    min_cos : float
        A step whose new tangent makes an angle with the old one of cosine below this is
        retried with half the step (keeps the corrector from jumping between branches).
    tol : float
        The certificate's tolerance (as :attr:`rodopt.solve.SolverOptions.tol`).
    newton_tol : float
        Newton stops when the residual is below this, relative to max(1, ``|∇F_h|``).
    locate_tol : float
        Special points are located until the error bound on λ is below this.
    fd_step : float
        Relative step of the central difference in λ.
    n_eigs : int
        Smallest eigenvalues kept per point (all are computed on the dense path).
    eig_tol : float
        An eigenvalue below −eig_tol · max(1, spectral radius) is negative.
    cone_enumerate : int
        Up to this many weakly active windows the cone test enumerates the faces (2^k dense
        eigenproblems); beyond, it is bounded and marked approximate.
    switch_step : float
        The distance ε of a branch switch's first point from the bifurcation point.
    u_max : float or None
        A branch stops when max ``|u|`` exceeds this (default: the model's escape threshold,
        :func:`rodopt.diagnostics.escape_threshold`).
    max_jump : float
        At a contact event no active set resolves, the natural-parameter step (see the module
        docstring) must land on the continuation of the branch.  Where the branch has none (it
        ends there, and the KKT point at λ_e + δ is another one, at a distance that does not
        shrink with δ: the rod in T at 50 per turn, T = 3.0999, energy +4.7e-6), a positive
        value lets the step go on on that point when it is certified, has the Morse index of the
        old one and an energy within max_jump · max(1, ``|F|``) of the predictor's — a jump, as a
        sweep makes it, recorded as such (:attr:`SpecialPoint.passage` ``'jump'``).  0: never.
    """

    ds: float = 0.05
    ds_min: float = 1e-6
    ds_max: float = 0.5
    grow: float = 1.5
    fast: int = 3
    max_newton: int = 12
    max_steps: int = 400
    max_events: int = 200
    min_cos: float = 0.8
    tol: float = 1e-10
    newton_tol: float = 1e-12
    locate_tol: float = 1e-9
    fd_step: float = 1e-6
    n_eigs: int = 6
    eig_tol: float = 1e-10
    cone_enumerate: int = 6
    switch_step: float = 0.05
    u_max: float | None = None
    max_jump: float = 0.0


@dataclass(frozen=True)
class Stability:
    """The second variation of a KKT point on its critical cone.

    Attributes
    ----------
    eigenvalues : ndarray
        The smallest eigenvalues of the reduced Hessian on P, the null space of the strongly
        active windows (mass-normalized: they approximate the spectrum of the second variation
        and do not scale with h).
    morse_index : int
        Negative eigenvalues on P.
    face_eigenvalues : ndarray
        The same on L, the null space of the strongly and weakly active windows (equal to
        `eigenvalues` without weakly active windows).
    face_index : int
        Negative eigenvalues on L.
    cone_min : float
        Minimum of the Rayleigh quotient on the critical cone {v ∈ P : W_weak v ≥ 0}.
    cone_exact : bool
        Whether `cone_min` was computed (face enumeration or a single weak window) rather than
        bounded; with False, `stable` is only claimed when the bound proves it.
    n_strong, n_weak : int
        Strongly and weakly active windows.
    stable : bool
        No direction of negative curvature in the cone (cone_min ≥ −tolerance): with no weakly
        active window, morse_index == 0.
    morse_exact : bool
        False when the sparse path found only negative eigenvalues among those it computed
        (the Morse index is then a lower bound).
    """

    eigenvalues: np.ndarray
    morse_index: int
    face_eigenvalues: np.ndarray
    face_index: int
    cone_min: float
    cone_exact: bool
    n_strong: int
    n_weak: int
    stable: bool
    morse_exact: bool = True

    @property
    def min_eig(self) -> float:
        """The smallest eigenvalue on P (inf without free directions)."""
        return float(self.eigenvalues[0]) if self.eigenvalues.size else math.inf


@dataclass(frozen=True, eq=False)
class BranchPoint:
    """One certified KKT point of a branch.

    Attributes
    ----------
    param : float
        λ.
    s : float
        Arclength from the branch's start (negative on the part followed backwards).
    u : ndarray (N,)
        Nodal values, the end values included.
    force : ndarray (M,)
        Window multipliers (the contact force), zero off the active set.
    B : ndarray (M,)
        Window integrals.
    active : ndarray of bool (M,)
        The windows held closed on this piece of the branch.
    energy : float
        F_h(u).
    dparam_ds : float
        λ-component of the unit tangent, oriented along the branch.
    stability : Stability
    certified : bool
        The KKT certificate passed (``failed`` lists what did not).
    failed : tuple of str
    residual : dict
        :func:`rodopt.kkt.kkt_residual`.
    newton_iterations : int
    kind : str
        ``'start'``, ``'regular'``, ``'fold'``, ``'bifurcation'``, ``'event'``, ``'end'``.
    special : int or None
        Index of its :class:`SpecialPoint` in :attr:`ContinuationResult.special_points`.
    mesh : Mesh or None
        The point's own mesh in a continuation in T (each T has its mesh); None on a fixed mesh
        (:attr:`ContinuationResult.mesh`).
    windows : ndarray (M, 2) or None
        The window pairs its `force`, `B` and `active` refer to, with `mesh`.
    constraints : dict
        With a length or shortening constraint, its report as a solve gives it
        (``{'length': {'value', 'achieved', 'tension'}}``, :attr:`Solution.constraints
        <rodopt.solution.Solution.constraints>`); else empty.
    """

    param: float
    s: float
    u: np.ndarray
    force: np.ndarray
    B: np.ndarray
    active: np.ndarray
    energy: float
    dparam_ds: float
    stability: Stability
    certified: bool
    failed: tuple = ()
    residual: dict = field(default_factory=dict)
    newton_iterations: int = 0
    kind: str = "regular"
    special: int | None = None
    mesh: Mesh | None = field(default=None, repr=False)
    windows: np.ndarray | None = field(default=None, repr=False)
    constraints: dict = field(default_factory=dict, repr=False)

    @property
    def tension(self) -> float | None:
        """τ = dF*/d(value) of the length or shortening constraint, or None without one."""
        rep = next(iter(self.constraints.values()), None)
        return None if rep is None else float(rep["tension"])

    @property
    def stable(self) -> bool:
        return self.stability.stable

    @property
    def morse_index(self) -> int:
        return self.stability.morse_index

    @property
    def n_active(self) -> int:
        return int(self.active.sum())


@dataclass(frozen=True, eq=False)
class Branch:
    """A solution curve: its points in arclength order.

    Attributes
    ----------
    id : int
    points : list of BranchPoint
        Ordered along the curve; the start point has s = 0.
    parent : int or None
        The branch it was switched from.
    origin : int or None
        The special point (a bifurcation) it was switched at.
    ends : tuple of (str, str)
        Why the curve stops at its first and at its last point.
    """

    id: int
    points: list
    parent: int | None = None
    origin: int | None = None
    ends: tuple = ("", "")

    def _col(self, f, dtype=float) -> np.ndarray:
        return np.array([f(p) for p in self.points], dtype=dtype)

    @property
    def param(self) -> np.ndarray:
        return self._col(lambda p: p.param)

    @property
    def s(self) -> np.ndarray:
        return self._col(lambda p: p.s)

    @property
    def energy(self) -> np.ndarray:
        return self._col(lambda p: p.energy)

    @property
    def stable(self) -> np.ndarray:
        return self._col(lambda p: p.stable, bool)

    @property
    def morse_index(self) -> np.ndarray:
        return self._col(lambda p: p.morse_index, int)

    @property
    def n_active(self) -> np.ndarray:
        return self._col(lambda p: p.n_active, int)

    @property
    def u(self) -> np.ndarray:
        """Nodal values of every point, shape (points, N) (on one mesh; in T each point has its own:
        read ``point.u`` on ``point.mesh``)."""
        if self.points and len({p.u.size for p in self.points}) > 1:
            raise ValueError("Branch.u: the points lie on different meshes (continuation in T); read point.u "
                             "and point.mesh of each")
        return np.stack([p.u for p in self.points]) if self.points else np.zeros((0, 0))


@dataclass(frozen=True, eq=False)
class SpecialPoint:
    """A fold, a bifurcation point or a contact event, located on a branch.

    Attributes
    ----------
    type : str
        ``'fold'``, ``'bifurcation'`` or ``'event'``.
    param : float
        λ at the located point.
    branch : int
        The branch it lies on; `point` indexes ``branch.points``.
    point : int
    s : float
    energy : float
    error : float
        Bound on ``|param − λ*|`` when the location stopped: the bracket in λ for events and
        bifurcations (λ is monotone across them), max ``|dλ/ds|`` × bracket in s for a fold.
    tolerance : float
        The requested bound (:attr:`ContinuationOptions.locate_tol`).
    symmetry : str or None
        Of the critical mode under x → T − x: ``'symmetric'``, ``'antisymmetric'``, or None
        (the problem or the point is not mirror symmetric, or the mode is neither).
    eigenvalue : float or None
        The critical eigenvalue at the located point (bifurcation, fold).
    space : str or None
        Where the critical mode lives: ``'P'`` (null space of the strongly active windows) or
        ``'face'`` (the weakly active windows held closed as well).
    mode : ndarray or None
        The critical mode, nodal (zero at the ends), unit lumped-mass norm.
    u : ndarray
    windows : tuple of int
        The windows of an event.
    window_starts : tuple of float
    bracket : tuple of float
        For an event passed by a natural-parameter step (`passage` ``'natural'``): (λ_e, λ_e + δ),
        the located point where no active set lets every changing window go the right way and
        the point the step reached; the event lies between them (`error` is δ).  Empty otherwise.
    passage : str
        ``'natural'`` for such an event, ``'jump'`` when the branch had no continuation there and the
        step went on on another KKT point (:attr:`ContinuationOptions.max_jump`), else empty.
    detail : str
        In words: ``'window 12 (x = 1.1) closes'``, ``'index 1 → 2 on P'``, …
    switched : tuple of int
        Branches switched onto from here.
    """

    type: str
    param: float
    branch: int
    point: int
    s: float
    energy: float
    error: float
    tolerance: float
    symmetry: str | None = None
    eigenvalue: float | None = None
    space: str | None = None
    mode: np.ndarray | None = field(default=None, repr=False)
    u: np.ndarray | None = field(default=None, repr=False)
    windows: tuple = ()
    window_starts: tuple = ()
    detail: str = ""
    switched: tuple = ()
    bracket: tuple = ()
    passage: str = ""

    def to_dict(self) -> dict:
        """The record without its arrays (for ``special_points.json``)."""
        return {"type": self.type, "param": self.param, "branch": self.branch, "point": self.point, "s": self.s,
                "energy": self.energy, "error": self.error, "tolerance": self.tolerance, "symmetry": self.symmetry,
                "eigenvalue": self.eigenvalue, "space": self.space, "windows": list(self.windows),
                "window_starts": list(self.window_starts), "detail": self.detail, "switched": list(self.switched),
                "bracket": [float(b) for b in self.bracket], "passage": self.passage}


@dataclass(frozen=True, eq=False)
class ContinuationResult:
    """Branches and special points of :func:`follow_branch`.

    Attributes
    ----------
    branches : list of Branch
    special_points : list of SpecialPoint
    mesh : Mesh
        The mesh of the points; in a continuation in T, the start's (each point carries its
        own, :attr:`BranchPoint.mesh`).
    windows : ndarray (M, 2)
        The window pairs (node indices) the multipliers refer to (in T: the start's, as `mesh`).
    param_range : (float, float)
    options : ContinuationOptions
    seconds : float
    resumed : int
        Points read back from the `journal` of :func:`follow_branch` (accepted by an earlier,
        interrupted run) rather than solved.
    """

    branches: list
    special_points: list
    mesh: Mesh
    windows: np.ndarray
    param_range: tuple
    options: ContinuationOptions
    seconds: float = 0.0
    resumed: int = 0

    def _of(self, kind: str) -> list:
        return [p for p in self.special_points if p.type == kind]

    @property
    def folds(self) -> list:
        return self._of("fold")

    @property
    def bifurcations(self) -> list:
        return self._of("bifurcation")

    @property
    def events(self) -> list:
        return self._of("event")

    def table(self) -> dict:
        """One entry per point of every branch, as arrays (``branches.csv``'s columns)."""
        rows = [(b.id, k, p) for b in self.branches for k, p in enumerate(b.points)]
        col = (lambda f, dt=float: np.array([f(b, k, p) for b, k, p in rows], dtype=dt))
        return {"branch": col(lambda b, k, p: b, int), "point": col(lambda b, k, p: k, int),
                "s": col(lambda b, k, p: p.s), "param": col(lambda b, k, p: p.param),
                "energy": col(lambda b, k, p: p.energy), "stable": col(lambda b, k, p: p.stable, bool),
                "morse_index": col(lambda b, k, p: p.morse_index, int),
                "face_index": col(lambda b, k, p: p.stability.face_index, int),
                "min_eig": col(lambda b, k, p: p.stability.min_eig),
                "cone_min": col(lambda b, k, p: p.stability.cone_min),
                "n_active": col(lambda b, k, p: p.n_active, int),
                "n_weak": col(lambda b, k, p: p.stability.n_weak, int),
                "contact_mass": col(lambda b, k, p: float(p.force.sum())),
                "u_max_abs": col(lambda b, k, p: float(np.abs(p.u).max())),
                "certified": col(lambda b, k, p: p.certified, bool),
                "kind": col(lambda b, k, p: p.kind, object),
                # NaN without a length or shortening constraint (written as an empty cell)
                "tension": col(lambda b, k, p: math.nan if p.tension is None else p.tension)}

    def solution(self, point: BranchPoint) -> Solution:
        """A point as a :class:`~rodopt.solution.Solution` (to analyse or write it like any solve)."""
        mesh = point.mesh if point.mesh is not None else self.mesh           # in T each point has its own
        x, pairs = mesh.x, (point.windows if point.windows is not None else self.windows)
        return Solution(x=x, u=point.u, zeta=primitive(x, point.u), window_start=x[pairs[:, 0]],
                        window_end=x[pairs[:, 1]], B=point.B, force=point.force, energy=point.energy,
                        result=Result.SUCCESS if point.certified else Result.ERROR,
                        status="Continuation_Point" if point.certified else "Continuation_Uncertified",
                        iterations=point.newton_iterations, build_seconds=0.0, solve_seconds=0.0,
                        tol=self.options.tol, per_turn=mesh.per_turn, method="continuation",
                        constraints={k: dict(v) for k, v in point.constraints.items()})


# ---- the family of problems ------------------------------------------------------------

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


def _check_problem(p: Problem, ref: Problem | None, integral: bool = False) -> None:
    if not isinstance(p, Problem):
        raise TypeError(f"problem_at must return a Problem, got {type(p).__name__}")
    if integral:
        _check_integral(p, ref)
    elif any(c.name != "windows" for c in p.constraints):
        raise ValueError("continuation handles the window constraint only (no length or shortening)")
    if np.isfinite(p.bounds[0]) or np.isfinite(p.bounds[1]):
        raise ValueError("continuation does not handle box bounds on u")
    if p.symmetric:
        raise ValueError("continuation does not handle the symmetric reduction")
    if ref is not None and (p.mesh.n != ref.mesh.n or not np.array_equal(p.mesh.x, ref.mesh.x)
                            or not np.array_equal(p.windows, ref.windows) or p.kind != ref.kind):
        raise ValueError("problem_at must keep the mesh and the windows (continuation is on a fixed mesh; in the "
                         "domain length, pass a DomainFamily)")


class _Family:
    """problem_at with a cache, the fixed mesh data, and the KKT residual of an active set."""

    #: Unknowns of z between the multipliers f_A and λ (1 for the tension of :class:`_IntegralFamily`).
    extra = 0

    def __init__(self, problem_at: Callable[[float], Problem], lam0: float, opts: ContinuationOptions):
        self.problem_at, self.opts = problem_at, opts
        self.cache: dict = {}
        self._rows: dict = {}
        p0 = problem_at(float(lam0))
        _check_problem(p0, None, self.extra > 0)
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
                hit = np.abs(self.starts[cand] - image) <= 1e-9 * max(1.0, mesh.T)
                self.mirror[hit] = cand[hit]
        self.u_max = opts.u_max if opts.u_max is not None else escape_threshold(p0.model)

    def problem(self, lam: float) -> Problem:
        key = float(lam)
        p = self.cache.get(key)
        if p is None:
            p = self.problem_at(key)
            _check_problem(p, self.ref, self.extra > 0)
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
        e, g, H = energy_derivatives(p, u)
        WA, WfA, _ = self.rows(A, lam)
        r = np.concatenate([g[1:-1] - WfA.T @ f, WA @ u])
        return r, e, g, H, u

    def rows(self, A, lam: float | None = None) -> tuple:
        """(W_A, W_A at the free nodes, W_A at the free nodes as COO), cached per active set.

        `lam` is for families whose windows move with λ (:class:`_CellFamily`); here W is fixed."""
        key = np.asarray(A, np.int64).tobytes()
        hit = self._rows.get(key)
        if hit is None:
            if len(self._rows) > 256:
                self._rows.clear()
            WfA = self.Wf[A]
            hit = self._rows[key] = (self.W[A], WfA, WfA.tocoo())
        return hit

    # The geometry at λ.  On a fixed mesh it is the same for every λ; continuation in T
    # (:class:`_CellFamily`) moves the nodes, and every use that depends on where the nodes are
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
        d = self.opts.fd_step * max(1.0, abs(lam))
        return (self.residual(v, f, lam + d, A)[0] - self.residual(v, f, lam - d, A)[0]) / (2 * d)

    def weights(self, m: int) -> np.ndarray:
        return np.concatenate([self.mf, np.ones(m), [1.0]])

    def jacobian(self, H, A, col=None, row=None, lam: float | None = None) -> sp.csc_matrix:
        """[[H_ff, −W_Aᵀ, col_u], [W_A, 0, col_w], [row]] (the λ column and the border when given;
        W_A at `lam` where the windows move with λ)."""
        n, m = self.n, len(A)
        Hc = H[1:-1, 1:-1].tocoo()
        Wc = self.rows(A, lam)[2]
        rows = [Hc.row, Wc.col, n + Wc.row]
        cols = [Hc.col, n + Wc.row, Wc.col]
        vals = [Hc.data, -Wc.data, Wc.data]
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


def _solve(J: sp.csc_matrix, rhs: np.ndarray) -> np.ndarray | None:
    try:
        out = spla.splu(J).solve(rhs)
    except RuntimeError:                      # exactly singular
        return None
    return out if np.all(np.isfinite(out)) else None


# ---- a point under construction ----------------------------------------------------------

@dataclass
class _Pt:
    """z = [v, f_A, λ] with its active set, and what was evaluated there."""

    z: np.ndarray
    A: np.ndarray                   # sorted window indices
    e: float
    g: np.ndarray
    H: sp.csr_matrix
    u: np.ndarray
    its: int = 0
    t: np.ndarray | None = None     # unit tangent in the weighted norm
    stab: Stability | None = None
    spec: dict | None = None        # spectra with vectors (P and L)
    s: float = 0.0
    fam: "_Family | None" = None    # the family z belongs to (in T, the cell of the mesh); None: the continuer's

    @property
    def lam(self) -> float:
        return float(self.z[-1])

    def f_all(self, M: int) -> np.ndarray:
        f = np.zeros(M)
        # z = [v, f_A, (τ of an integral constraint), λ]: the family says how many unknowns follow f_A
        n = self.z.size - 1 - self.A.size - getattr(self.fam, "extra", 0)
        f[self.A] = self.z[n:n + self.A.size]
        return f


class _Continuer:
    """The predictor, corrector, tangent, events and location on one family."""

    def __init__(self, fam: _Family):
        self.fam, self.o = fam, fam.opts
        self.escaped = 0.0          # max |u| of the last corrector point refused as an escape
        self.progress = None        # follow_branch's progress callback, or None
        self.done = [0, {}]         # points and special points (by type) of the halves finished
        self.branch = 0             # the branch being followed

    # -- the family of a point.  On a fixed mesh there is one; continuation in T (:class:`_TContinuer`)
    # has one per cell of the mesh, and each point is analysed, certified and recorded on its own.
    def fam_of(self, p: _Pt) -> _Family:
        return p.fam if p.fam is not None else self.fam

    def enter(self, p: _Pt) -> None:
        """Make p's family the one the next steps are taken on (nothing to do on a fixed mesh)."""

    def starts(self, p: _Pt) -> np.ndarray:
        """The window starts at p."""
        return self.fam_of(p).starts_at(p.lam)

    def hop(self, p0: _Pt, ds: float, lam_lo: float, lam_hi: float):
        """What a step from p0 does about a cell boundary of the mesh: None on a fixed mesh (see
        :meth:`_TContinuer.hop`)."""
        return None

    def family_key(self, p: _Pt):
        """What identifies p's family in the journal (None: the one family)."""
        return None

    def family_for(self, key) -> _Family:
        return self.fam

    def result_family(self) -> _Family:
        """The family whose mesh the result reports (the start's)."""
        return self.fam

    def report(self, pts: list, specials: list, lam: float) -> None:
        """Call the progress callback with the counts so far (nothing without one)."""
        if self.progress is None:
            return
        types = dict(self.done[1])
        for s in specials:
            types[s.type] = types.get(s.type, 0) + 1
        self.progress({"points": self.done[0] + len(pts), "special_points": sum(types.values()),
                       "types": types, "param": float(lam), "branch": self.branch})

    # -- pieces of z
    def split(self, z, A):
        n = self.fam.n
        return z[:n], z[n:n + len(A)], float(z[-1])

    def converged(self, r, g, n):
        scale = max(1.0, float(np.abs(g).max()) if g.size else 1.0)
        return float(np.abs(r).max()) <= self.o.newton_tol * scale if r.size else True

    def correct(self, z0, t0, ds, A, lam_fixed: bool = False) -> _Pt | None:
        """Newton from z0 + ds t0 on [G; ⟨t0, z − z0⟩ − ds] (or on G with λ fixed)."""
        fam = self.fam
        n = fam.n
        z = z0 + ds * t0 if t0 is not None else z0.copy()
        wt = fam.weights(len(A)) * t0 if t0 is not None else None
        prev = np.inf
        for it in range(self.o.max_newton + 1):
            v, f, lam = self.split(z, A)
            try:
                r, e, g, H, u = fam.residual(v, f, lam, A)
            except (ModelError, RuntimeError, FloatingPointError):     # the model refuses λ, or CasADi fails
                return None
            arc = np.array([]) if lam_fixed else np.array([wt @ (z - z0) - ds])
            full = np.concatenate([r, arc])
            size = float(np.abs(full).max()) if full.size else 0.0
            if not np.isfinite(size) or size > 1e8 * max(prev, 1.0):
                return None
            if self.converged(full, g, n) and (it > 0 or size == 0.0):
                if np.abs(u).max() > fam.u_max:
                    self.escaped = float(np.abs(u).max())
                    return None
                if not fam.admits(lam):         # in T: beyond the part of the cell this family serves
                    return None
                return _Pt(z, A, e, g, H, u, its=it, fam=fam)
            if it == self.o.max_newton:
                return None
            prev = min(prev, size)
            if lam_fixed:
                dz = _solve(fam.jacobian(H, A, lam=lam), -r)
                if dz is None:
                    return None
                z = z.copy()
                z[:-1] += dz
            else:
                col = fam.r_lam(v, f, lam, A)
                dz = _solve(fam.jacobian(H, A, col, wt, lam=lam), -full)
                if dz is None:
                    return None
                z = z + dz
        return None

    def tangent(self, p: _Pt, t_prev: np.ndarray) -> np.ndarray | None:
        """The unit tangent at p with ⟨t_prev, t⟩ > 0."""
        fam = self.fam_of(p)
        v, f, lam = p.z[:fam.n], p.z[fam.n:fam.n + len(p.A)], float(p.z[-1])
        w = fam.weights(len(p.A))
        col = fam.r_lam(v, f, lam, p.A)
        rhs = np.zeros(p.z.size)
        rhs[-1] = 1.0
        t = _solve(fam.jacobian(p.H, p.A, col, w * t_prev, lam=lam), rhs)
        if t is None:
            return None
        return t / math.sqrt(float(t @ (w * t)))

    def event_rates(self, q: _Pt, closed, opened) -> np.ndarray:
        """d f_j/ds of the windows that closed and dB_i/ds of those that opened, along q's tangent."""
        fam = self.fam_of(q)
        n = fam.n
        pos = {int(w): k for k, w in enumerate(q.A)}
        lam = q.lam
        dends = fam.dends(lam)
        tu = np.concatenate([[dends[0] * q.t[-1]], q.t[:n], [dends[1] * q.t[-1]]])
        df = [q.t[n + pos[int(j)]] for j in closed]
        W, dW = fam.W_at(lam), fam.dW(lam)
        # dB/ds = W du/ds, plus (∂W/∂λ) u dλ/ds where the windows move with λ (in T)
        dB = [float((W[int(i)] @ tu)[0]) + (float((dW[int(i)] @ q.u)[0]) * q.t[-1] if dW is not None else 0.0)
              for i in opened]
        out = np.array(df + dB, float)
        scale = max(1.0, float(np.abs(q.t).max()))
        out[np.abs(out) <= 1e-9 * scale] = 0.0
        return out

    def dot(self, a, b, A) -> float:
        return float(a @ (self.fam.weights(len(A)) * b))

    def remap(self, z: np.ndarray, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """z (or a tangent) from active set A to B: multipliers by window, new ones zero."""
        fam = self.fam
        n = fam.n
        full = np.zeros(fam.M)
        full[A] = z[n:n + len(A)]
        return np.concatenate([z[:n], full[B], z[-1:]])

    # -- the analysis of a point
    def tols(self, p: _Pt) -> Tolerances:
        fam = self.fam_of(p)
        x = fam.x_at(p.lam)
        return Tolerances.for_solution(self.o.tol, x, p.u, primitive(x, p.u), h=fam.mesh.h)

    def B(self, p: _Pt) -> np.ndarray:
        return self.fam_of(p).W_at(p.lam) @ p.u

    def analyse(self, p: _Pt, vectors: bool = False) -> Stability:
        fam = self.fam_of(p)
        f = p.f_all(fam.M)
        active = np.zeros(fam.M, bool)
        active[p.A] = True
        if p.stab is not None and (not vectors or (p.spec is not None and "P" in p.spec)):
            return p.stab
        stab, spec = _second_variation(p.H, fam.Wf_at(p.lam), fam.mf, f, self.B(p), active, fam.kind, self.tols(p),
                                       self.o, vectors=vectors)
        p.stab, p.spec = stab, spec
        return stab

    def certify(self, p: _Pt) -> tuple[bool, tuple, dict]:
        fam = self.fam_of(p)
        prob = fam.problem(p.lam)
        f = p.f_all(fam.M)
        res = kkt_residual(prob, p.u, f, p.g)
        t = self.tols(p)
        fmax = float(np.abs(f).max()) if f.size else 0.0
        per_node = res["stationarity"] * float(prob.mesh.cells.mean())
        checks = [("feasibility", res["primal"], t.feasibility),
                  ("stationarity", per_node, self.o.tol * max(1.0, fmax, float(np.abs(p.g).max())))]
        if fam.kind == ">=":
            checks += [("multiplier signs", res["dual"], t.multiplier_sign(fmax)),
                       ("complementarity", res["complementarity"], t.complementarity(fmax))]
        fails = tuple(name for name, val, lim in checks if not val <= lim)
        return not fails, fails, res

    def record(self, p: _Pt, kind: str = "regular") -> BranchPoint:
        fam = self.fam_of(p)
        if p.stab is None:
            self.analyse(p)
        ok, fails, res = self.certify(p)
        active = np.zeros(fam.M, bool)
        active[p.A] = True
        return BranchPoint(param=p.lam, s=p.s, u=p.u.copy(), force=p.f_all(fam.M), B=self.B(p), active=active,
                           energy=float(p.e), dparam_ds=float(p.t[-1]) if p.t is not None else math.nan,
                           stability=p.stab, certified=ok, failed=fails, residual=res, newton_iterations=p.its,
                           kind=kind)

    # -- event functions
    def violations(self, p: _Pt) -> tuple[np.ndarray, np.ndarray]:
        """(windows of A with a negative multiplier, windows outside A with negative B)."""
        fam = self.fam_of(p)
        if fam.kind != ">=" or fam.M == 0:
            return np.zeros(0, int), np.zeros(0, int)
        t = self.tols(p)
        f = p.f_all(fam.M)
        B = self.B(p)
        inA = np.zeros(fam.M, bool)
        inA[p.A] = True
        drop = np.flatnonzero(inA & (f < -t.multiplier_sign(float(np.abs(f).max()))))
        enter = np.flatnonzero(~inA & (B < -t.feasibility))
        return drop, enter

    def step_to(self, p0: _Pt, sigma: float, tangent: bool = False, stab: bool = False) -> _Pt | None:
        """The point at pseudo-arclength sigma from p0 along its tangent, with its tangent and stability."""
        q = self.correct(p0.z, p0.t, sigma, p0.A)
        return None if q is None else self.finish(q, p0, sigma, tangent, stab)

    def finish(self, q: _Pt, p0: _Pt, sigma: float, tangent: bool, stab: bool) -> _Pt | None:
        """q, corrected at arclength sigma from p0: its s, its tangent (oriented by p0's) and stability."""
        q.s = p0.s + sigma
        if tangent or stab:
            q.t = self.tangent(q, p0.t)
            if q.t is None:
                return None
        if stab:
            self.analyse(q)
        return q

    def locate(self, p0: _Pt, p1: _Pt, ds: float, phi, tangent=False, stab=False, kind="root", prefer="best"):
        """Illinois in σ ∈ (0, ds) for phi(point) = 0 (phi(p0), phi(p1) of opposite signs).

        Returns (point, error bound on λ, (pa, pb)) with [pa, pb] the final bracket.  For kind
        ``'fold'`` the bound is max ``|dλ/ds|`` × bracket in s, else the bracket in λ.  `prefer`
        ``'before'`` returns the bracket end on p0's side (an event point that is still a KKT point
        of the old active set), ``'best'`` the end with the smaller ``|phi|``.
        """
        a, b, pa, pb = 0.0, ds, p0, p1
        va, vb = phi(p0), phi(p1)
        fa, fb = va, vb                         # Illinois-weighted copies

        def bound():
            if kind == "fold":
                return max(abs(va), abs(vb)) * (b - a)
            return abs(pb.lam - pa.lam)
        side = 0
        for _ in range(MAX_LOCATE):
            if bound() <= self.o.locate_tol or b - a <= 1e-14 * max(1.0, ds):
                break
            c = b - fb * (b - a) / (fb - fa) if fb != fa else 0.5 * (a + b)
            c = min(max(c, a + 1e-3 * (b - a)), b - 1e-3 * (b - a))
            q = self.step_to(p0, c, tangent, stab)
            if q is None:
                c = 0.5 * (a + b)
                q = self.step_to(p0, c, tangent, stab)
                if q is None:
                    break
            vc = phi(q)
            if vc == 0.0:
                a = b = c
                pa = pb = q
                va = vb = 0.0
                break
            if np.sign(vc) == np.sign(va):
                a, pa, va, fa = c, q, vc, vc
                if side == -1:
                    fb *= 0.5
                side = -1
            else:
                b, pb, vb, fb = c, q, vc, vc
                if side == +1:
                    fa *= 0.5
                side = +1
        err = float(bound())
        if prefer == "before":
            best = pa if pa is not p0 else pb
        else:
            best = pa if (abs(va) <= abs(vb) and pa is not p0) else pb
        return best, err, (pa, pb)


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


class _OutsideCell(RuntimeError):
    """A T outside the cell of a :class:`_CellFamily` (the corrector takes it as a failed step)."""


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

    def __init__(self, problem: Problem):
        _check_problem(problem, None)
        if problem.kind == "=":
            raise ValueError(EQUALITY_IN_T)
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


def _cell_dgdh(model, n_cells: int):
    """∂/∂h of each cell's ∇e(u_k, u_{k+1}, h) (CasADi, mapped over the cells; cached per model)."""
    def build():
        ul, ur, h = ca.SX.sym("ul"), ca.SX.sym("ur"), ca.SX.sym("h")
        g = ca.gradient(cell_energy(model)(ul, ur, h), ca.vertcat(ul, ur))
        return ca.Function("cell_dgdh", [ul, ur, h], [ca.jacobian(g, h)]).map(n_cells)
    return cached_per_model(_DGDH, model, n_cells, build)


def _round_floor(fam: _Family, H, u, f, A, lam, cells: np.ndarray | None = None) -> np.ndarray:
    """What rounding leaves of the KKT residual at (u, f, T): eps·(|H| |u| + |W_Aᵀ| |f| + |T| |∂G/∂T|)
    at the nodes and eps·|W_A| |u| at the windows.

    A cell of length ε contributes 2a/ε to H: one ulp of u moves ∇F_h by eps·2a|u|/ε, which
    Newton cannot undo, and near a cell boundary ε is small.  With T an unknown (`cells` given)
    its ulp moves ε by eps·T, and ∇F_h by eps·T·2a|Δu|/ε² (on the simple model at 20 per turn,
    ε = 1e-4 h: 2e-12 where the tolerance is 1e-12).  Converged is below this (plus the relative
    tolerance): :meth:`_TContinuer.converged`."""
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


class _CellFamily(_Family):
    """The problems of one cell (c h, (c + 1) h) of a :class:`DomainFamily`: a smooth family in T.

    Inside the cell the mesh keeps its nodes, their order and its windows; the nodes k h stay
    and the nodes T − k h move with T, so the cells, W and F_h are smooth in T.  The mesh data of
    :class:`_Family` are those at the middle of the cell (the index data — pairs, mirror images,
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
        if np.abs(rate - self.dxdT).max() > 1e-6 or not np.isin(self.dxdT, (0.0, 1.0)).all():
            raise RuntimeError("continuation in T: the nodes of a cell do not move as k h and T − k h")
        self.dcell = np.diff(self.dxdT)
        self.x_mid = self.x

    @property
    def floor(self):
        """The rounding floor of the last residual (:func:`_round_floor`), computed when asked for."""
        return None if self._floor_args is None else _round_floor(self, *self._floor_args)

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
            raise _OutsideCell(f"T = {lam!r} is outside the cell ({self.lo!r}, {self.hi!r})")
        p = self.cache.get(lam)
        if p is None:
            p = self.dom(lam)
            if p.mesh.n != self.N or not np.array_equal(p.windows, self.pairs):
                raise _OutsideCell(f"T = {lam!r}: the mesh is not that of the cell ({self.lo!r}, {self.hi!r})")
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
        return self.lo + 0.25 * self.edge <= lam <= self.hi - 0.25 * self.edge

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

    def r_lam(self, v, f, lam, A) -> np.ndarray:
        """∂G/∂T: the cells' lengths move at dℓ/dT = ±1 or 0, the windows' weights with them."""
        p = self.problem(lam)
        u = self.full_u(v, lam)
        cells = p.mesh.cells
        dgdh = np.asarray(_cell_dgdh(p.model, cells.size)(u[None, :-1], u[None, 1:], cells[None, :]))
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
        # per cell, and a branch crosses hundreds of cells (W and Wf of _Family are not used in T: W_at is)
        self._aff = None
        self.W = self.Wf = None


class _FrozenFamily(_Family):
    """The one problem at a T at (or within CELL_EDGE·h/4 of) a cell boundary: a start or an end
    there.  λ does not enter it (G_λ = 0: its tangent is ±e_λ); the branch leaves it for the
    cell its tangent points into (:meth:`_TContinuer.hop`)."""

    def __init__(self, dom: DomainFamily, T: float, opts: ContinuationOptions):
        self.T0 = float(T)
        self.key = ("at", self.T0)
        self._floor_args = None
        p = dom(self.T0)
        super().__init__(lambda lam: p, self.T0, opts)

    @property
    def floor(self):
        return None if self._floor_args is None else _round_floor(self, *self._floor_args)

    def dends(self, lam):
        return np.zeros(2)

    def admits(self, lam):
        return lam == self.T0

    def residual(self, v, f, lam, A):
        out = super().residual(v, f, lam, A)
        self._floor_args = (out[3], out[4], f, A, lam)
        return out


def _labels(x: np.ndarray, T: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(k, j) of each node: x = k h (else −1) and x = T − j h (else −1); both at a merged node."""
    k = np.rint(x / h)
    j = np.rint((T - x) / h)
    tol = 1e-7 * h
    return (np.where(np.abs(x - k * h) <= tol, k, -1).astype(int),
            np.where(np.abs(T - x - j * h) <= tol, j, -1).astype(int))


class _Carry:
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
        L0, R0 = _labels(x0, T0, h)
        L1, R1 = _labels(x1, T1, h)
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


class _TContinuer(_Continuer):
    """Continuation in T: a :class:`_CellFamily` per cell of the mesh, steps that stop at the edge
    of a cell, and the point carried over each boundary onto the next cell's mesh (:meth:`hop`)."""

    def __init__(self, dom: DomainFamily, lam0: float, opts: ContinuationOptions):
        self.dom, self._opts = dom, opts
        self.families: dict = {}
        self.aim = None             # (p0, σ): the step from p0 that ends at the edge of its cell
        self.no_cross = None        # a point whose crossing failed once
        self.predicted = None       # the last _land's predictor on the new cell (fam, T1, z, A)
        if lam0 <= dom.h * (1 + CELL_EDGE):
            raise ValueError(f"continuation in T: T = {lam0!r} must be above h = {dom.h:g} (the mesh of T < h "
                             "has no free node)")
        fam = self.family_at(lam0)
        super().__init__(fam)
        self.lam0 = float(lam0)

    # -- families
    def family_at(self, T: float) -> _Family:
        h = self.dom.h
        k = round(T / h)
        if abs(T - k * h) < 0.25 * CELL_EDGE * h:
            return self.family_for(("at", float(T)))
        return self.family_for(("cell", int(math.floor(T / h))))

    def family_for(self, key) -> _Family:
        if key is None:
            return self.fam
        key = (str(key[0]), int(key[1]) if key[0] == "cell" else float(key[1]))
        fam = self.families.get(key)
        if fam is None:
            fam = (_CellFamily(self.dom, key[1], self._opts) if key[0] == "cell" else
                   _FrozenFamily(self.dom, key[1], self._opts))
            self.families[key] = fam
        return fam

    def family_key(self, p: _Pt):
        return list(self.fam_of(p).key)

    def enter(self, p: _Pt) -> None:
        if p.fam is None:
            p.fam = self.fam
        self.fam = p.fam

    def result_family(self) -> _Family:
        # the mesh of the start's own T (a cell family's data are those at the middle of its cell)
        return self.family_for(("at", self.lam0))

    # -- the corrector
    def converged(self, r, g, n):
        if super().converged(r, g, n):
            return True
        if not r.size or float(np.abs(r).max()) > 1e-6:     # far above any rounding floor
            return False
        fl = self.fam.floor
        if fl is None or fl.size > r.size:
            return False
        lim = self.o.newton_tol * max(1.0, float(np.abs(g).max()) if g.size else 1.0)
        return bool(np.all(np.abs(r[:fl.size]) <= lim + fl) and np.all(np.abs(r[fl.size:]) <= lim))

    def correct(self, z0, t0, ds, A, lam_fixed: bool = False) -> _Pt | None:
        q = super().correct(z0, t0, ds, A, lam_fixed)
        if q is None or lam_fixed or self._met(q):
            return q
        # Converged only to the rounding of T (the floor): T now fixed, one Newton step more takes the
        # residual down to that of u, which the certificate asks for
        return super().correct(q.z, None, 0.0, A, lam_fixed=True) or q

    def _met(self, q: _Pt) -> bool:
        """Whether the corrector's point meets the plain tolerance (without the rounding floor)."""
        v, f, lam = self.split(q.z, q.A)
        return _Continuer.converged(self, self.fam.residual(v, f, lam, q.A)[0], q.g, self.fam.n)

    def step_to(self, p0: _Pt, sigma: float, tangent: bool = False, stab: bool = False) -> _Pt | None:
        if self.aim is None or self.aim[0] is not p0 or sigma != self.aim[1]:
            return super().step_to(p0, sigma, tangent, stab)
        # the step to the edge of the cell: T fixed there, from the tangent's predictor
        q = self.correct(p0.z, p0.t, sigma, p0.A, lam_fixed=True)
        if q is None:
            return None
        dz = q.z - (p0.z + sigma * p0.t)
        if self.dot(dz, dz, p0.A) > (0.5 * sigma) ** 2:
            # far off the predictor: with T fixed the corrector skips what the branch does in between
            # (simple model, T = 4.25 → 4.2999 at 20 per turn: a multiplier at 0.7 came back at −22,
            # past the event where it crossed 0, which the arclength steps then find)
            return None
        return self.finish(q, p0, sigma, True, stab)

    def record(self, p: _Pt, kind: str = "regular") -> BranchPoint:
        fam = self.fam_of(p)
        return replace(super().record(p, kind), mesh=fam.mesh_at(p.lam), windows=fam.pairs)

    # -- the cell boundaries
    def hop(self, p0: _Pt, ds: float, lam_lo: float, lam_hi: float):
        """What the step from p0 does about the boundary of its cell, as ``(what, value)`` or None.

        ``('ds', σ)``: the step σ that ends at the edge of the cell (T fixed there: ``step_to``);
        ``('crossed', (q, special or None, next step))``: p0 was at the edge, q is the point
        carried onto the next cell's mesh; ``('end', q)``: the range ends between the two edges,
        q is its end point; ``('stop', reason)``; None: a step inside the cell.
        """
        self.aim = None
        fam = self.fam_of(p0)
        if p0.t is None or p0.t[-1] == 0.0:
            return None
        tT, T0 = float(p0.t[-1]), p0.lam
        d = 1 if tT > 0 else -1
        bound = lam_hi if d > 0 else lam_lo
        h = self.dom.h
        if isinstance(fam, _FrozenFamily):
            return self._leave(p0, d, h * round(T0 / h), bound, ds)
        b = fam.hi if d > 0 else fam.lo
        dist, edge = d * (b - T0), fam.edge
        if d * (bound - b) <= -edge:
            return None                 # the range ends inside this cell: the regular end of the range
        if dist <= 1.5 * edge:
            return self._leave(p0, d, b, bound, ds)
        if d * tT * ds > dist - edge:
            sigma = (dist - edge) / abs(tT)
            self.aim = (p0, sigma)
            return ("ds", sigma)
        return None

    def _leave(self, p0: _Pt, d: int, b: float, bound: float, ds: float):
        """p0 at the edge of its cell (or on a frozen mesh at b): the point beyond b, or the end."""
        h = self.dom.h
        edge = CELL_EDGE * h
        target = b + d * edge
        if d * (bound - target) < 0:            # the range ends between the edges: its end point
            got = self._land(p0, self.family_at(bound), bound)
            if got is None:
                return ("stop", f"no KKT point at the end of the range, λ = {bound:.10g}, from λ = {p0.lam:.10g} "
                                f"(next to the cell boundary T = {b:.10g} of the mesh)")
            return ("end", got[0])
        cell = int(round(b / h)) + (0 if d > 0 else -1)
        if cell < 1:
            return ("stop", f"reached the first cell of the mesh (T = {b:.10g} = h): below it there is no free node")
        if self.no_cross is p0:
            # the crossing failed from here: regular steps go on in the cell (a fold just before its
            # edge is found so), until they too come to nothing
            if ds < 4 * self.o.ds_min:
                return ("stop", f"the branch does not cross the cell boundary T = {b:.10g} of the mesh at "
                                f"λ = {p0.lam:.10g} (it may turn within {2 * edge:.2g} of it)")
            return None
        got = self._land(p0, self.family_for(("cell", cell)), target)
        if got is None:
            self.no_cross = p0
            return None
        q, sp_ = got
        # the next step: what crosses two cells at q's slope (cut at the next edge anyway).  Not the
        # step before the edge cut it: from q alone, a resumed run (the journal restarts at q) takes the
        # same steps; and across the boundary the tangent can turn (a contact interval's forces move
        # fast near a cell's ends), so the step before is no better a guess
        ds_next = min(self.o.ds_max, max(2 * h / max(abs(float(q.t[-1])), 1e-12), 4 * self.o.ds_min))
        old = self.fam_of(p0)
        if isinstance(old, _CellFamily) and old is not q.fam:
            old.clear()
        return ("crossed", (q, sp_, ds_next))

    def _land(self, p0: _Pt, fam1: _Family, T1: float):
        """The KKT point of fam1 at (about) T1 next to p0, with its tangent oriented along p0's, and the
        special point of the boundary (an event, a fold, a bifurcation between p0 and it), or None.

        p0 is carried onto fam1's mesh (:class:`_Carry`) and corrected there from its tangent's
        predictor: at T1 fixed, or near a fold (|dT/ds| < 1/4 in the unit tangent) with the arclength
        row along the carried tangent, which still finds the branch where T hardly moves.  Windows
        that the carried forces leave violated go in or out in active-set rounds at the point's T
        (:func:`_settle`): an event between p0 and the point when a pair of windows changes."""
        fam0 = self.fam_of(p0)
        n0 = fam0.n
        T0 = p0.lam
        t0 = p0.t
        tT = float(t0[-1])
        if fam1 is fam0:                        # the end of the range inside p0's own cell
            self.fam = fam0
            q = self.correct(p0.z, t0, (T1 - T0) / tT, p0.A, lam_fixed=True)
            if q is None:
                return None
            q.t = self.tangent(q, t0)
            if q.t is None:
                return None
            q.s = p0.s + abs(T1 - T0) / max(abs(tT), 1e-12)
            self.analyse(q)
            return q, None
        x0 = fam0.x_at(T0)
        p1 = fam1.problem(T1)
        carry = _Carry(self.dom.h, x0, T0, fam0.pairs, fam1.x_at(T1), T1, fam1.pairs)
        u1 = carry.nodal(p0.u, (p1.u_left, p1.u_right))
        tu1 = carry.nodal(np.concatenate([[0.0], t0[:n0], [0.0]]), None)
        f0 = p0.f_all(fam0.M)
        active0 = np.zeros(fam0.M, bool)
        active0[p0.A] = True
        f1, a1 = carry.windows(f0, active0)
        A1 = np.flatnonzero(a1)
        self.fam = fam1
        # the old tangent on the new mesh, its multiplier part (which jumps: the pairs swap) left out
        t1 = np.concatenate([tu1[1:-1], np.zeros(A1.size), [tT]])
        t1 = t1 / math.sqrt(self.dot(t1, t1, A1))
        z1 = np.concatenate([u1[1:-1], f1[A1], [T0]])
        if isinstance(fam1, _CellFamily):       # the predictor at T1 on fam1's mesh (a natural step checks it)
            zp = z1 + (T1 - T0) / t1[-1] * t1
            self.predicted = (fam1, T1, zp, A1)
        if isinstance(fam1, _CellFamily):
            sigma = (T1 - T0) / t1[-1]
            if abs(t1[-1]) >= 0.25:
                # well away from a fold: T held at T1 from the predictor (no rounding of T to polish off)
                q = self.correct(z1, t1, sigma, A1, lam_fixed=True)
            else:
                # near a fold the arclength row, along the carried tangent; when dT/ds is that small the
                # arclength to the next cell is long, and then it is not a crossing
                q = self.correct(z1, t1, sigma, A1) if abs(sigma) <= self.o.ds_max else None
        else:
            z1[-1] = T1
            q = self.correct(z1, None, 0.0, A1, lam_fixed=True)
        if q is None:
            self.fam = fam0
            return None
        sp_ = None
        drop, enter = self.violations(q)
        if drop.size or enter.size:
            try:
                q = _settle(self, q.lam, q.u, q.f_all(fam1.M))
            except RuntimeError:
                self.fam = fam0
                return None
            # an event between p0 and q is a pair of windows (a cluster) that closes or opens: which of the
            # two windows of a pair carries the force is no event (from a merged mesh the map puts it on both)
            at = fam1.starts_at(q.lam)
            cl = np.rint(at / self.dom.h).astype(int)
            before, after = set(cl[A1].tolist()), set(cl[q.A].tolist())
            opened = [int(k) for k in np.setdiff1d(A1, q.A) if cl[k] not in after]
            closed = [int(k) for k in np.setdiff1d(q.A, A1) if cl[k] not in before]
            if opened or closed:
                words = "; ".join([f"window {k} (x = {at[k]:.6g}) opens" for k in opened] +
                                  [f"window {k} (x = {at[k]:.6g}) closes" for k in closed])
                sp_ = _Special("event", q, abs(q.lam - T0), detail=f"{words} (across the cell boundary "
                               f"T = {0.5 * (T0 + q.lam):.10g} of the mesh)", windows=tuple(sorted(opened + closed)))
            t1 = self.remap(t1, A1, q.A)
        if isinstance(fam1, _CellFamily):
            q.t = self.tangent(q, t1)
            if q.t is None:
                self.fam = fam0
                return None
        else:
            q.t = t1                            # a frozen mesh has no tangent of its own: p0's carried over
        du = q.u - carry.nodal(p0.u, (p1.u_left, p1.u_right))
        q.s = p0.s + math.sqrt(float(fam1.mf @ du[1:-1] ** 2) + (q.lam - T0) ** 2)
        s0, s1 = self.analyse(p0), self.analyse(q)
        err = abs(q.lam - T0)
        if sp_ is None and isinstance(fam1, _CellFamily) and not isinstance(fam0, _FrozenFamily) and \
                np.sign(q.t[-1]) != np.sign(tT):
            sp_ = _Special("fold", q, err, detail=f"dλ/ds changes sign across the cell boundary of the mesh "
                           f"(Morse index {s0.morse_index} → {s1.morse_index})")
        elif sp_ is None and not isinstance(fam0, _FrozenFamily) and isinstance(fam1, _CellFamily) and (
                s0.morse_index != s1.morse_index or s0.face_index != s1.face_index):
            self.analyse(q, vectors=True)
            space, key = ("P", "P") if s0.morse_index != s1.morse_index else ("face", "L")
            mu, V = q.spec[key]
            j = int(np.argmin(np.abs(mu)))
            mode = _nodal(V[:, j])
            S = q.spec["strong"]
            sp_ = _Special("bifurcation", q, err, detail=f"index {s0.morse_index} → {s1.morse_index} on P "
                           f"(face {s0.face_index} → {s1.face_index}) across the cell boundary of the mesh",
                           symmetry=mirror_class(fam1.x, q.u, mode, fam1.mass), eigenvalue=float(mu[j]), space=space,
                           mode=mode, old_tangent=q.t,
                           new_A=S if space == "P" else np.union1d(S, q.spec["weak"]).astype(int))
        return q, sp_


def _continuer(problem_at: Callable[[float], Problem], lam0: float, opts: ContinuationOptions) -> _Continuer:
    """The continuer of a family: cell by cell for a :class:`DomainFamily`, else on its fixed mesh."""
    if isinstance(problem_at, DomainFamily):
        return _TContinuer(problem_at, float(lam0), opts)
    p0 = problem_at(float(lam0))
    if isinstance(p0, Problem) and p0.integrals:
        return _IntegralContinuer(_IntegralFamily(problem_at, lam0, opts))
    return _Continuer(_Family(problem_at, lam0, opts))


# ---- the second variation --------------------------------------------------------------

def _spectrum(Hd: np.ndarray, m: np.ndarray, C: np.ndarray, vectors: bool = False, count: int | None = None):
    """Eigenvalues (and nodal eigenvectors, unit in the lumped-mass norm) of the pencil (H, diag m)
    on {C v = 0}: mass-scaled to a standard problem w = m^{1/2} v, with an orthonormal basis of
    the scaled null space; tridiagonal when nothing is held.  `count`: the smallest few only."""
    d = 1.0 / np.sqrt(m)
    Hs = d[:, None] * Hd * d[None, :]
    n = Hd.shape[0]
    sub = None if count is None or count >= n else [0, count - 1]
    if C.shape[0] == 0:
        if not vectors:
            sel = {} if sub is None else {"select": "i", "select_range": tuple(sub)}
            return sla.eigvalsh_tridiagonal(np.diag(Hs).copy(), np.diag(Hs, 1).copy(), **sel), None
        mu, Y = sla.eigh(Hs, subset_by_index=sub)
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


def _sparse_smallest(H: sp.csc_matrix, m: np.ndarray, C: sp.csr_matrix, k: int):
    """The k smallest eigenpairs of the pencil (H, diag m) on {C v = 0} (:func:`rodopt.kkt.nullspace_smallest`)."""
    return nullspace_smallest(H, m, C, min(k, H.shape[0] - C.shape[0] - 1), vectors=True)


def _cone(muP, muL, VP, Hd, mf, Wf, S, Wk, o: ContinuationOptions, tol: float) -> tuple[float, bool]:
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
        return bool(np.all(val >= -1e-9) or np.all(val <= 1e-9))
    v0 = VP[:, 0] if VP is not None and VP.shape[1] else None
    if v0 is None and Hd is not None:
        v0 = _spectrum(Hd, mf, Wf[S].toarray(), True, 1)[1][:, 0]
    if v0 is not None and admissible(Wd @ v0):
        return float(muP[0]), True
    if Hd is not None and Wk.size <= o.cone_enumerate:
        Cs, Wdd = Wf[S].toarray(), Wd.toarray()
        cone = float(muL[0]) if muL.size else math.inf          # the face F = every weak window
        for r in range(Wk.size):
            for F in itertools.combinations(range(Wk.size), r):
                rest = [j for j in range(Wk.size) if j not in F]
                mu, V = _spectrum(Hd, mf, np.vstack([Cs, Wdd[list(F)]]) if F else Cs, True)
                for j in range(mu.size):
                    if mu[j] >= cone:
                        break
                    if admissible(Wdd[rest] @ V[:, j]):
                        cone = float(mu[j])
                        break
        return cone, True
    lo, hi = float(muP[0]), (float(muL[0]) if muL.size else math.inf)
    return (hi if lo < -tol and hi < -tol else lo), False


def _second_variation(H, Wf, mf, f, B, active, kind, t: Tolerances, o: ContinuationOptions, vectors=False):
    """(Stability, spectra) of the KKT point with Hessian H (all nodes), window rows Wf (free nodes'
    columns), multipliers f, window integrals B and the active set; the spectra dict has the
    strong and weak window indices and, with `vectors`, the eigenpairs on P and L."""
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
    dense = n <= DENSE_MAX
    diag = np.abs(Hf.diagonal() / mf) if n else np.zeros(0)
    tol = o.eig_tol * max(1.0, 2.0 * float(diag.max()) if diag.size else 1.0)
    morse_exact = True
    if dense:
        Hd = Hf.toarray()
        Cs = Wf[S].toarray()
        Cl = np.vstack([Cs, Wf[Wk].toarray()]) if Wk.size else Cs
        muP, VP = _spectrum(Hd, mf, Cs, vectors)
        muL, VL = _spectrum(Hd, mf, Cl, vectors) if Wk.size else (muP, VP)
    else:
        k = max(o.n_eigs, 2)
        while True:
            muP, VP = _sparse_smallest(Hf, mf, Wf[S], k)
            if muP.size == 0 or muP[-1] >= -tol or k >= 64:
                morse_exact = bool(muP.size == 0 or muP[-1] >= -tol)
                break
            k *= 2
        muL, VL = _sparse_smallest(Hf, mf, Wf[np.concatenate([S, Wk])], max(o.n_eigs, 2)) if Wk.size else (muP, VP)
    morse = int((muP < -tol).sum())
    face = int((muL < -tol).sum())
    cone, cone_exact = _cone(muP, muL, VP, Hd if dense else None, mf, Wf, S, Wk, o, tol)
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


def stability(problem: Problem, solution, options: ContinuationOptions | None = None) -> Stability:
    """The second variation of a KKT point of `problem` on its critical cone (see :class:`Stability`).

    Parameters
    ----------
    problem : Problem
    solution : Solution or BranchPoint
        Its ``u`` and ``force`` (exact multipliers: a polished or corrector point, or a branch
        point; an interior-point solution's multiplier tail would blur strong and weak).
    options : ContinuationOptions, optional
        ``eig_tol``, ``n_eigs``, ``cone_enumerate`` and ``tol`` (the tolerances of "B ≈ 0").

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
    o = options or ContinuationOptions(tol=getattr(solution, "tol", 1e-10))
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
        _, gQ, HQ = _IntegralFamily.integral_of(con, mesh, u)
        H = (H - float(rep["tension"]) * HQ).tocsr()
        fmax = float(np.abs(f).max()) if f.size else 0.0
        Wf = sp.vstack([Wf, sp.csr_matrix(gQ[1:-1].reshape(1, -1))]).tocsr()
        f = np.append(f, max(fmax, 2.0 * max(t.multiplier_sign(fmax), STRONG * fmax), 1.0))
        B, active = np.append(B, 0.0), np.append(active, True)
    return _second_variation(H, Wf, m[1:-1], f, B, active, problem.kind, t, o)[0]


def mirror_class(x: np.ndarray, u: np.ndarray, mode: np.ndarray, mass: np.ndarray | None = None,
                 tol: float = MIRROR_TOL) -> str | None:
    """``'symmetric'`` or ``'antisymmetric'`` for a mode φ with φ(T − x) = ±φ(x), or None.

    None also when the mesh or the base point u is not mirror symmetric (then the reflection
    does not map the linearization onto itself and the class means nothing).
    """
    x, u, mode = (np.asarray(a, float) for a in (x, u, mode))
    T = float(x[-1])
    if not np.allclose(x + x[::-1], T, rtol=0, atol=1e-12 * max(1.0, T)):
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


# ---- the start -----------------------------------------------------------------------

def _settle(c: _Continuer, lam: float, u: np.ndarray, f0: np.ndarray | None, max_rounds: int = 30,
            A0: np.ndarray | None = None) -> _Pt:
    """The exact KKT point at λ near (u, f0): Newton on an active set (`A0`, else the windows f0 carries),
    windows in and out until it settles."""
    fam = c.fam
    x, starts = fam.x_at(lam), fam.starts_at(lam)
    if A0 is not None:
        A = np.asarray(A0, int)
    elif fam.kind == "=":
        A = np.arange(fam.M)
    elif fam.kind == ">=" and f0 is not None and f0.size and np.any(f0 > 0):
        fake = Solution(x=x, u=u, zeta=primitive(x, u), window_start=starts,
                        window_end=x[fam.pairs[:, 1]], B=fam.W_at(lam) @ u, force=f0, energy=0.0,
                        result=Result.SUCCESS, status="", iterations=0, build_seconds=0.0, solve_seconds=0.0,
                        tol=c.o.tol, per_turn=fam.mesh.per_turn)
        A = np.flatnonzero(previous_active(fake))
    else:
        A = np.zeros(0, int)
    f_start = np.zeros(fam.M) if f0 is None or not np.asarray(f0).size else np.asarray(f0, float)
    seen = set()
    for _ in range(max_rounds):
        z = np.concatenate([u[1:-1], f_start[A], [lam]])
        p = c.correct(z, None, 0.0, A, lam_fixed=True)
        if p is None:
            raise RuntimeError(f"continuation start: Newton did not converge at λ = {lam:g} on an active set "
                               f"of {A.size} windows")
        drop, enter = c.violations(p)
        if not drop.size and not enter.size:
            return p
        B = c.B(p)
        f = p.f_all(fam.M)
        new = np.setdiff1d(A, drop)
        if enter.size:                                  # the most violated window of each run
            runs = np.split(enter, np.flatnonzero(np.diff(starts[enter]) > 1.5 * fam.mesh.h) + 1)
            new = np.union1d(new, [r[np.argmin(B[r])] for r in runs])
        key = new.tobytes()
        if key in seen:
            raise RuntimeError("continuation start: the active set cycled")
        seen.add(key)
        A, u, f_start = new, p.u, f
    raise RuntimeError(f"continuation start: no settled active set in {max_rounds} rounds")


def _start_point(c: _Continuer, lam0: float, start, solver: SolverOptions | None) -> _Pt:
    fam = c.fam
    if start is None:
        start = solve_problem(fam.problem(lam0), solver or SolverOptions(tol=c.o.tol))
        if not start.success:
            raise RuntimeError(f"continuation start: IPOPT failed at λ = {lam0:g} ({start.status})")
    if isinstance(start, Solution) or hasattr(start, "force"):
        u = np.asarray(start.u, float).copy()
        f0 = np.asarray(start.force, float)
        if u.shape != fam.x.shape:
            raise ValueError("continuation start: the solution is on another mesh")
        if fam.kind == ">=" and f0.size and np.any(f0 > 0) and not np.all((f0 == 0) | (f0 > 1e-6 * f0.max())):
            x = fam.x_at(lam0)
            prob = fam.polish_problem(lam0, start)
            kp = None if prob is None else polish(prob, u, f0, Tolerances.for_solution(c.o.tol, x, u, primitive(x, u),
                                                                                      h=fam.mesh.h))
            if kp is not None and kp.converged:
                u, f0 = kp.u, kp.force
    else:
        u = np.asarray(start, float).copy()
        if u.shape != fam.x.shape:
            raise ValueError(f"continuation start: an array of shape {u.shape}, the mesh has {fam.x.shape}")
        f0 = None
    p = fam.problem(lam0)
    u[0], u[-1] = p.u_left, p.u_right
    return _settle(c, lam0, u, f0)


# ---- following one direction -------------------------------------------------------------

@dataclass
class _Special:
    """A special point before the branches are assembled."""

    type: str
    pt: _Pt
    error: float
    detail: str = ""
    symmetry: str | None = None
    eigenvalue: float | None = None
    space: str | None = None
    mode: np.ndarray | None = None
    windows: tuple = ()
    old_tangent: np.ndarray | None = None    # the old branch's tangent at a bifurcation (for the switch)
    new_A: np.ndarray | None = None
    bracket: tuple = ()                      # (λ_e, λ_e + δ) of an event passed by a natural-parameter step
    passage: str = ""                        # 'natural' for such an event


def _sets(p: _Pt) -> tuple:
    return (p.spec["strong"].tobytes(), p.spec["weak"].tobytes())


def _event(c: _Continuer, p0: _Pt, p1: _Pt, ds: float, drop, enter):
    """Locate the first window that changes between p0 and p1; (located point, error, opened, closed).

    Windows that cross at the located point too (mirror images cross together) change with it:
    those whose own crossing, interpolated from the located point towards p1, lies at it.  A
    window already past its crossing at the located point crossed earlier: it is located
    instead.
    """
    fam = c.fam

    def value(q, closes, w):
        return float((fam.W_at(q.lam)[w] @ q.u)[0]) if closes else float(q.f_all(fam.M)[w])
    cands = [(0, int(i)) for i in drop] + [(1, int(j)) for j in enter]
    end, sigma = p1, ds
    for _ in range(6):
        theta = []
        for closes, w in cands:
            v0, v1 = value(p0, closes, w), value(end, closes, w)
            theta.append(v0 / (v0 - v1) if v1 < 0 and v0 != v1 else np.inf)
        closes, w = cands[int(np.argmin(theta))]
        pe, err, _ = c.locate(p0, end, sigma, lambda q: value(q, closes, w), tangent=True, prefer="before")
        t = c.tols(pe)
        fe = pe.f_all(fam.M)
        tol_f, tol_b = t.multiplier_sign(float(np.abs(fe).max())), t.feasibility
        earlier = [(cl, k) for cl, k in cands
                   if (cl, k) != (closes, w) and value(pe, cl, k) < -(tol_b if cl else tol_f)]
        if not earlier or pe is p0:
            break
        end, sigma = pe, pe.s - p0.s
    out, inn = [], []
    sym = mirror_class(fam.x, pe.u, np.ones(fam.N)) == "symmetric"
    lead = {w, int(fam.mirror[w])} if sym and fam.mirror[w] >= 0 else {w}
    for cl, k in cands:
        ve, v1 = value(pe, cl, k), value(p1, cl, k)
        at = (cl == closes and k in lead) or (v1 < 0 and (ve <= 0 or ve / (ve - v1) <= 1e-6))
        if at:
            (inn if cl else out).append(k)
    if sym:                                  # a mirror-symmetric point: images change together
        out += [int(fam.mirror[k]) for k in out if (0, int(fam.mirror[k])) in cands]
        inn += [int(fam.mirror[k]) for k in inn if (1, int(fam.mirror[k])) in cands]
    return pe, err, sorted(set(out)), sorted(set(inn))


#: Subsets of the windows changing at one event tried (smallest first), before all of them together.
EVENT_TRIALS = 64


def _rate_set(c: _Continuer, pe: _Pt, cands: list, sign: float):
    """The active set of the directional derivative at the event pe with dλ = sign, or None.

    The rates (du, df) of the KKT point solve the linearized KKT system with dλ fixed, in
    which the windows that stay active are equalities and each candidate (a multiplier or a
    B at zero) is a complementarity pair: its B-rate ≥ 0, its f-rate ≥ 0, one of them zero.
    A primal active-set loop on the candidates (drop the most negative f-rate, else add the
    most negative B-rate; one linear solve each) finds it; for a convex problem it is
    unique.  Returns the candidates held closed, or None (no admissible rates, or cycling).
    """
    fam = c.fam
    n = fam.n
    cand = sorted({k for _, k in cands})
    keep = np.setdiff1d(pe.A, cand)                      # strongly active: stay closed
    lam = pe.lam
    dends = fam.dends(lam)
    W, dW = fam.W_at(lam), fam.dW(lam)
    # where the windows move with λ (in T), a B-rate has the part (∂W/∂λ) u dλ as well
    dWu = dW @ pe.u if dW is not None else np.zeros(fam.M)
    work = set(int(k) for k in np.intersect1d(pe.A, cand))
    seen = set()
    f_all = pe.f_all(fam.M)
    for _ in range(4 * len(cand) + 10):
        key = tuple(sorted(work))
        if key in seen:
            return None
        seen.add(key)
        A = np.union1d(keep, list(work)).astype(int)
        v, f = pe.z[:n], f_all[A]
        rl = fam.r_lam(v, f, lam, A)
        x = _solve(fam.jacobian(pe.H, A, lam=lam), -sign * rl)
        if x is None:
            return None
        du = np.concatenate([[dends[0] * sign], x[:n], [dends[1] * sign]])
        df = dict(zip(A.tolist(), x[n:].tolist()))
        scale = 1e-9 * max(1.0, float(np.abs(x).max()))
        f_rate = {k: df[k] for k in work}
        B_rate = {k: float((W[k] @ du)[0]) + float(dWu[k]) * sign for k in cand if k not in work}
        neg = min(f_rate.items(), key=lambda kv: kv[1], default=(None, 0.0))
        vio = min(B_rate.items(), key=lambda kv: kv[1], default=(None, 0.0))
        if neg[1] < -scale and neg[1] <= vio[1]:
            work.discard(neg[0])
        elif vio[1] < -scale:
            work.add(vio[0])
        else:
            return sorted(work)
    return None


def _new_set(c: _Continuer, pe: _Pt, out: list, inn: list, forks: list | None = None, extra: list = ()):
    """The active set after the event at pe, and the point on it with its oriented tangent.

    The candidates (windows whose multiplier reaches 0 and windows whose B reaches 0 at pe)
    can change together or in part (a degenerate event: several crossings at one point).  The
    new set is that of the directional derivative (:func:`_rate_set`), with λ going on as
    before or, if that has no admissible rates, turning back; failing that, subsets of the
    candidates are tried, smallest first and mirror images together, for one whose branch lets
    every changed window go the right way (a window that closed takes force, one that opened
    opens) while every candidate left as it was stays admissible.  (point, opened, closed) or
    None when nothing works.

    With a list `forks`, for a problem not known convex, the sets that open the same windows
    and close other windows at zero instead (`extra`, mirror images together; at most
    :data:`FORK_TRIALS`) are tried too, and each admissible one going on in λ the same way is
    appended as (opened, closed): the branch forks at the event.  Why: a nonconvex
    problem's rates can admit two sets — the rod in T at 50 per turn, T = 3.096943: closing
    windows 77 and 132, or 73 and 136; the continuation followed the first, whose piece ends
    at a corner at 3.0999, while the other goes on (the sweeps' chain), and nothing said so.
    A convex problem's set is unique.  `extra`: inactive windows at zero at pe that did not
    cross (their B within rounding of 0), tried as closing instead of, or with, the first set's.
    """
    fam = c.fam
    cands = [(0, k) for k in out] + [(1, k) for k in inn]
    tries = []
    # a convex problem has one KKT point per λ: its branch never turns back (the simple model in T
    # from 5.7 at 20 per turn turned back at a degenerate event at 5.7023 and ran back to its start)
    convex = _convex_at(fam, pe.lam)
    ahead = np.sign(pe.t[-1]) or 1.0
    for sign in ((ahead,) if convex else (ahead, -ahead)):
        held = _rate_set(c, pe, cands, sign)
        if held is not None:
            tries.append([(0, k) for k in out if k not in held] + [(1, k) for k in inn if k in held])
    # mirror images change together when the point is mirror symmetric: enumerate orbits
    orbits, seen = [], set()
    sym = mirror_class(fam.x, pe.u, np.ones(fam.N)) == "symmetric"
    for cl, k in cands:
        if (cl, k) in seen:
            continue
        orb = [(cl, k)]
        m = int(fam.mirror[k]) if sym else -1
        if m >= 0 and m != k and (cl, m) in cands:
            orb.append((cl, m))
        seen.update(orb)
        orbits.append(orb)
    subsets = (list(itertools.chain(*s)) for r in range(1, len(orbits) + 1)
               for s in itertools.combinations(orbits, r))
    tries += list(itertools.islice(subsets, EVENT_TRIALS)) + [cands]
    weak = None
    for sub in tries:
        got = _try_set(c, pe, cands, sub)
        if got is None:
            continue
        q, A_new, opened, closed, rates, must = got
        if convex and np.sign(q.t[-1]) != ahead:
            continue
        if np.all(rates >= 0) and np.any(must > 0):
            if forks is not None and not convex:
                mirror = fam.mirror if sym else None
                orbits_x = sorted({tuple(sorted({k} | ({int(mirror[k])} if mirror is not None and
                                                     int(mirror[k]) in extra else set()))) for k in extra})
                # the same windows open, others close instead: a set closing more is, as measured, the
                # next event a moment later (T = 3.080175 → 3.080175 + 5e-8 on the rod), no fork
                kept = [(0, k) for k in opened]
                _other_sets(c, pe, cands + [(1, k) for k in extra], [kept + [(1, k) for k in E] for E in orbits_x],
                            q, A_new, forks)
            return q, sorted(opened), sorted(closed)
        if weak is None and np.all(rates >= 0):
            weak = (q, sorted(opened), sorted(closed))
    # None goes the right way at a positive rate, but one set lets none go the wrong way: a window that
    # changes at rate 0.  In T, the two windows of a pair that nearly coincide at the end of a cell of
    # the mesh, both closed inside a contact interval: one of them opens, and its B stays 0 to first
    # order (B of the pair differs by ε (ū at one end − ū at the other), and u is periodic there).
    return weak


#: At most this many further candidate sets are tried for a fork at an event (:func:`_new_set`).
FORK_TRIALS = 8


def _try_set(c: _Continuer, pe: _Pt, cands: list, sub: list):
    """The windows of `sub` changed at the event pe: (q, A_new, opened, closed, rates, must), or None.

    q is the corrected point on the new set A_new with its tangent, oriented so that the windows
    that changed go the right way if either orientation lets them; `rates` are the rates of the
    changed windows and of the candidates left as they were (each ≥ 0 when admissible), `must`
    those of the changed ones alone.
    """
    if not sub:
        return None
    opened = [k for cl, k in sub if cl == 0]
    closed = [k for cl, k in sub if cl == 1]
    A_new = np.union1d(np.setdiff1d(pe.A, opened), closed).astype(int)
    t_new = c.remap(pe.t, pe.A, A_new)
    q = c.correct(c.remap(pe.z, pe.A, A_new), t_new, 0.0, A_new)
    if q is None:
        return None
    q.s = pe.s
    q.t = c.tangent(q, t_new)
    if q.t is None:
        return None
    rest_open = [k for cl, k in cands if cl == 0 and (cl, k) not in sub]     # still active, f = 0
    rest_closed = [k for cl, k in cands if cl == 1 and (cl, k) not in sub]   # still inactive, B = 0
    rates = c.event_rates(q, closed + rest_open, opened + rest_closed)
    must = np.r_[rates[:len(closed)], rates[len(closed) + len(rest_open): len(closed) + len(rest_open)
                                             + len(opened)]]
    if np.all(rates <= 0) and np.any(must < 0):
        q.t, rates, must = -q.t, -rates, -must
    return q, A_new, opened, closed, rates, must


def _other_sets(c: _Continuer, pe: _Pt, cands: list, rest: list, q0: _Pt, A0: np.ndarray, forks: list) -> None:
    """The admissible sets among `rest` other than A0 whose branch goes on in λ as q0's: appended to `forks`."""
    d0 = np.sign(q0.t[-1])
    seen = {A0.tobytes()}
    for sub in rest[:FORK_TRIALS]:
        opened = [k for cl, k in sub if cl == 0]
        closed = [k for cl, k in sub if cl == 1]
        A_new = np.union1d(np.setdiff1d(pe.A, opened), closed).astype(int)
        if not sub or A_new.tobytes() in seen:
            continue
        seen.add(A_new.tobytes())
        got = _try_set(c, pe, cands, sub)
        if got is not None and np.all(got[4] >= 0) and np.any(got[5] > 0) and np.sign(got[0].t[-1]) == d0:
            forks.append((sorted(opened), sorted(closed)))


#: A non-regular event is passed by a natural-parameter step only where ``|dλ/ds|`` of the tangent
#: exceeds this in the norm of (u, λ) (lumped mass on u; the multipliers left out): there λ parametrizes the branch, and a solve at fixed λ past the
#: event finds it again; nearer a fold the solve at fixed λ may land on the other half or on nothing.
NATURAL_SLOPE = 0.1

#: Halvings of the natural-parameter step δ before the branch ends at the event.
NATURAL_HALVINGS = 4


def _as_solution(c: _Continuer, p: _Pt) -> Solution:
    """p as a :class:`~rodopt.solution.Solution` on its family's mesh at its λ (the corrector's start)."""
    fam = c.fam_of(p)
    x = fam.x_at(p.lam)
    return Solution(x=x, u=p.u, zeta=primitive(x, p.u), window_start=fam.starts_at(p.lam),
                    window_end=x[fam.pairs[:, 1]], B=c.B(p), force=p.f_all(fam.M), energy=float(p.e),
                    result=Result.SUCCESS, status="", iterations=0, build_seconds=0.0, solve_seconds=0.0,
                    tol=c.o.tol, per_turn=fam.mesh.per_turn)


def _natural_solve(c: _Continuer, pe: _Pt, lam1: float, u_pred: np.ndarray) -> _Pt | None:
    """The certified KKT point at λ = lam1 next to pe: active-set rounds from the predictor on pe's set
    (:func:`_settle`), else the sweeps' corrector (:func:`rodopt.corrector.correct`) from pe, its point
    settled on this family (the same z layout as every other point of the branch)."""
    fam = c.fam
    try:
        return _settle(c, lam1, u_pred, pe.f_all(fam.M), A0=pe.A)
    except (RuntimeError, ModelError, FloatingPointError):
        pass
    from .corrector import correct
    try:
        sol, _ = correct(fam.problem(lam1), _as_solution(c, pe), SolverOptions(tol=c.o.tol))
        if sol is None:
            return None
        return _settle(c, lam1, np.asarray(sol.u, float), np.asarray(sol.force, float))
    except (RuntimeError, ModelError, FloatingPointError, ValueError):
        return None


def _natural_pass(c: _Continuer, pe: _Pt, ds: float, lam_lo: float, lam_hi: float):
    """Cross a contact event the rates do not resolve by a step in λ itself: (point, δ) or None.

    At the located event pe no active set lets every changing window go the right way (the
    LCP on the rates has no admissible solution, and no subset of the candidates does): a
    corner of the complementarity conditions where several windows change in an order the
    first-order rates do not see (the rod in T at 50 per turn, T = 3.0999: 16 windows closing
    together in four mirrored groups).  Away from a fold (``|dλ/ds|`` > :data:`NATURAL_SLOPE`)
    λ parametrizes the branch, so the point at λ_e + δ (δ the λ-extent of the current step,
    along the travel, inside the range and, in T, inside the cell) is solved with λ fixed from
    the tangent's predictor, its active set found by rounds (:func:`_natural_solve`).  It
    continues the branch when it is certified, lies within half the step of the predictor in
    u, its energy is that of the predictor to a quarter of the predicted change (plus 1e-9
    relative), and its Morse index is that of pe; its tangent keeps the sign of dλ/ds.  A
    failed step is halved :data:`NATURAL_HALVINGS` times before giving up.
    """
    fam = c.fam
    if pe.t is None or isinstance(fam, _FrozenFamily):
        return None
    tl = float(pe.t[-1])
    n = fam.n
    # the slope of λ against u alone: the multipliers' part of the tangent is large in a contact
    # interval (the simple model in T at 20 per turn, T = 5.349: dλ/ds = 0.062 with it, 0.7 without)
    # and says nothing of a fold
    if abs(tl) <= NATURAL_SLOPE * math.sqrt(float(fam.mf @ pe.t[:n] ** 2) + tl ** 2):
        return None
    d = 1.0 if tl > 0 else -1.0
    room = (lam_hi - pe.lam) if d > 0 else (pe.lam - lam_lo)
    if isinstance(fam, _CellFamily):            # the point must be on this cell's mesh
        room = min(room, (fam.hi - fam.edge - pe.lam) if d > 0 else (pe.lam - fam.lo - fam.edge))
    delta = min(abs(ds * tl), room)
    if isinstance(fam, _CellFamily) and delta < 0.5 * abs(ds * tl):
        # the event sits at the edge of the cell (where windows come together in pairs): the step in
        # T goes onto the next cell's mesh
        got = _natural_across(c, pe, d, abs(ds * tl), lam_lo, lam_hi)
        if got is not None or not delta > 1e-12 * max(1.0, abs(pe.lam)):
            return got
    if not delta > 1e-12 * max(1.0, abs(pe.lam)):
        return None
    st_e = c.analyse(pe)
    f_e = pe.f_all(fam.M)[pe.A]
    jump = None                                 # the nearest point in λ that is no continuation
    for _ in range(NATURAL_HALVINGS + 1):
        lam1 = pe.lam + d * delta
        sigma = delta / abs(tl)
        v_pred = pe.z[:n] + sigma * pe.t[:n]
        try:
            u_pred = fam.full_u(v_pred, lam1)
            e_pred = float(fam.residual(v_pred, f_e, lam1, pe.A)[1])
        except (ModelError, RuntimeError, FloatingPointError):
            delta *= 0.5
            continue
        q = _natural_solve(c, pe, lam1, u_pred)
        ok = q is not None and _natural_continues(c, pe, q, st_e, u_pred, e_pred, sigma) and \
            _natural_shrinks(c, pe, q, u_pred, d, delta, tl)
        if ok and _natural_tangent(c, pe, q, d, delta):
            return q, d * delta, "", None
        if q is not None and not ok and c.o.max_jump > 0 and c.certify(q)[0] and \
                c.analyse(q).morse_index == st_e.morse_index and \
                abs(q.e - e_pred) <= c.o.max_jump * max(1.0, abs(pe.e)):
            jump = (q, d * delta, q.e - e_pred)
        delta *= 0.5
    if jump is not None and _natural_tangent(c, pe, jump[0], d, abs(jump[1])):
        return jump[0], jump[1], (f"the branch does not go on past it: a jump onto the KKT point there, energy "
                                  f"{jump[2]:+.3g} from the predictor's"), None
    return None


def _natural_across(c: "_TContinuer", pe: _Pt, d: float, want: float, lam_lo: float, lam_hi: float):
    """The natural-parameter step of :func:`_natural_pass` onto the next cell of the mesh in T: pe carried
    over the boundary (:meth:`_TContinuer._land`) to T1 = b ± δ, δ from `want` halved down to the edge."""
    fam0 = c.fam
    h, edge = c.dom.h, fam0.edge
    b = fam0.hi if d > 0 else fam0.lo
    cell = fam0.cell + (1 if d > 0 else -1)
    if cell < 1:
        return None
    st_e = c.analyse(pe)
    delta = min(max(want, 2 * edge), h - 2 * edge)
    for _ in range(NATURAL_HALVINGS + 1):
        T1 = b + d * max(delta, edge)
        if not lam_lo <= T1 <= lam_hi:
            delta *= 0.5
            continue
        c.fam, c.predicted = fam0, None
        got = c._land(pe, c.family_for(("cell", cell)), T1)
        if got is not None and (got[1] is None or got[1].type == "event") and c.predicted is not None:
            q, sp_ = got
            fam1, _, zp, A1 = c.predicted
            n1 = fam1.n
            try:
                e_pred = float(fam1.residual(zp[:n1], zp[n1:-1], T1, A1)[1])
            except (ModelError, RuntimeError, FloatingPointError):
                e_pred = math.nan
            sigma = abs(T1 - pe.lam) / abs(float(pe.t[-1]))
            c.fam = fam1
            u_pred = fam1.full_u(zp[:n1], T1)
            if _natural_continues(c, pe, q, st_e, u_pred, e_pred, sigma) and np.sign(q.t[-1]) == d and \
                    _across_shrinks(c, pe, q, u_pred, b + d * max(0.5 * delta, edge), fam0, cell):
                c.fam = fam1
                if isinstance(fam0, _CellFamily):
                    fam0.clear()
                return q, T1 - pe.lam, "", sp_
        delta *= 0.5
        if delta < edge:
            break
    c.fam = fam0
    return None


def _across_shrinks(c: "_TContinuer", pe: _Pt, q: _Pt, u_pred, T_half: float, fam0, cell: int) -> bool:
    """:func:`_natural_shrinks` for a step onto the next cell: the landing at `T_half` (nearer the
    boundary) must lie nearer its predictor than q does (at most :data:`NATURAL_SHRINK` of it)."""
    fam1 = c.fam
    if _convex_at(fam1, float(q.lam)):
        return True
    dist = math.sqrt(float(fam1.mf @ ((q.u - u_pred)[1:-1]) ** 2))
    if T_half == float(q.lam) or dist <= 1e-7 * max(1.0, math.sqrt(float(fam1.mf @ q.u[1:-1] ** 2))):
        return True                     # on its predictor, or no nearer landing inside the cell
    c.fam, c.predicted = fam0, None
    got = c._land(pe, c.family_for(("cell", cell)), T_half)
    ok = False
    if got is not None and c.predicted is not None:
        famh, _, zph, _ = c.predicted
        qh = got[0]
        ok = math.sqrt(float(famh.mf @ ((qh.u - famh.full_u(zph[:famh.n], T_half))[1:-1]) ** 2)) \
            <= NATURAL_SHRINK * dist
    c.fam = fam1
    return ok


def _natural_tangent(c: _Continuer, pe: _Pt, q: _Pt, d: float, delta: float) -> bool:
    """q's tangent with dλ/ds of sign d (pe's), and its arclength from pe; False without a tangent."""
    fam, n = c.fam, c.fam.n
    t_prev = c.remap(pe.t, pe.A, q.A)
    t_prev[n:-1] = 0.0                          # the multiplier part jumps at the event
    t = c.tangent(q, t_prev)
    if t is None or t[-1] == 0.0:
        return False
    q.t = t if np.sign(t[-1]) == d else -t      # the orientation of dλ/ds kept
    du = q.u - pe.u
    q.s = pe.s + math.sqrt(float(fam.mf @ du[1:-1] ** 2) + delta ** 2)
    return True


def _convex_hop(c: _Continuer, p0: _Pt, lam_lo: float, lam_hi: float, pts: list, specials: list, why: str):
    """Past a stall of the arclength steps at p0 for a convex problem: a natural-parameter step, recorded; or None.

    A convex problem has one KKT point per λ, so λ parametrizes its branch: where the steps stall
    (events closer together than ds_min resolves; a window that crosses back at once — the simple
    model in T at 20 per turn stalled at 5.784 and at 7.0899), a certified solve at λ + δ goes on
    from p0 (:func:`_natural_pass`), and the passage is an ``event`` with ``passage: "natural"``.
    """
    if p0.t is None or not _convex_at(c.fam, p0.lam):
        return None
    fam_e = c.fam
    nat = _natural_pass(c, p0, c.o.ds, lam_lo, lam_hi)
    if nat is None or nat[0].lam == p0.lam:
        return None
    q, delta, _, _ = nat
    lo_, hi_ = sorted((p0.lam, q.lam))
    same = q.fam is fam_e or q.fam is None
    out = [int(k) for k in np.setdiff1d(p0.A, q.A)] if same else []
    inn = [int(k) for k in np.setdiff1d(q.A, p0.A)] if same else []
    specials.append(_Special(
        "event", q, abs(delta), windows=tuple(sorted(out + inn)), bracket=(p0.lam, q.lam), passage="natural",
        detail=(f"{len(out)} window(s) open and {len(inn)} close in λ ∈ [{lo_:.10g}, {hi_:.10g}], where {why}; "
                "passed by a natural-parameter step (the problem is convex: one KKT point per λ)")))
    pts.append((q, "event", len(specials) - 1))
    return q


def _convex_at(fam, lam: float) -> bool:
    """Whether the family's problem at λ is known convex (one KKT point: no other branch to jump to)."""
    try:
        return bool(fam.problem(lam).convex)
    except Exception:  # a family without problems, or a λ it cannot build: not known
        return False


#: A natural-parameter step continues the branch only if its distance from the predictor
#: shrinks to at most this fraction when the step is halved (a kink: 1/2, smooth: 1/4).
NATURAL_SHRINK = 0.75


def _natural_shrinks(c: _Continuer, pe: _Pt, q: _Pt, u_pred, d: float, delta: float, tl: float) -> bool:
    """Whether q's distance from the predictor shrinks with the step: a continuation, not a jump.

    Why: the distance test of :func:`_natural_continues` scales with the step, so a jump onto
    another KKT point nearer than half the step passed as a continuation (the rod in T at 50
    per turn, T = 3.0999: 0.0034 in L² from the predictor at every δ from 7e-5 to 4e-6, the
    energy 4.7e-6 above; a step of 0.008 let it through).  The point at δ/2 is solved too; on a
    branch through the event its distance from its predictor is at most half (a kink) or a
    quarter (smooth) of q's, a jump's does not shrink.  A point on its predictor to 1e-7
    (relative) passes without the second solve, and so does any point of a convex problem: its
    KKT point is unique, so the certified point at λ_e + δ is the branch (the simple model in T
    near a cell boundary, T = 5.3489 at 20 per turn: the distance did not halve there, the tiny
    cells moving the discrete solution fast, yet the point is rodopt.solve's).
    """
    fam = c.fam
    n = fam.n
    if _convex_at(fam, pe.lam):
        return True
    dist = math.sqrt(float(fam.mf @ ((q.u - u_pred)[1:-1]) ** 2))
    if dist <= 1e-7 * max(1.0, math.sqrt(float(fam.mf @ pe.u[1:-1] ** 2))):
        return True
    half = 0.5 * delta
    lam_h = pe.lam + d * half
    v_h = pe.z[:n] + (half / abs(tl)) * pe.t[:n]
    try:
        u_h = fam.full_u(v_h, lam_h)
    except (ModelError, RuntimeError, FloatingPointError):
        return False
    qh = _natural_solve(c, pe, lam_h, u_h)
    if qh is None or not c.certify(qh)[0]:
        return False
    return math.sqrt(float(fam.mf @ ((qh.u - u_h)[1:-1]) ** 2)) <= NATURAL_SHRINK * dist


def _natural_continues(c: _Continuer, pe: _Pt, q: _Pt, st_e: Stability, u_pred, e_pred: float,
                       sigma: float) -> bool:
    """Whether q (λ fixed past the event at pe) is the branch of pe: see :func:`_natural_pass`."""
    fam = c.fam
    if not c.certify(q)[0]:
        return False
    du = (q.u - u_pred)[1:-1]
    if math.sqrt(float(fam.mf @ du ** 2)) > 0.5 * sigma:
        return False
    if abs(q.e - e_pred) > 0.25 * abs(e_pred - pe.e) + 1e-9 * max(1.0, abs(pe.e)):
        return False
    st = c.analyse(q)
    return st.morse_index == st_e.morse_index


def _detect(c: _Continuer, p0: _Pt, p1: _Pt, ds: float, lam_lo: float, lam_hi: float, pts: list,
            specials: list) -> None:
    """Folds and bifurcation points between p0 and p1 (one active set), located and appended."""
    fam = c.fam
    s0, s1 = c.analyse(p0), c.analyse(p1)
    if p0.t[-1] != 0 and np.sign(p0.t[-1]) != np.sign(p1.t[-1]):
        q, err, _ = c.locate(p0, p1, ds, lambda r: float(r.t[-1]), tangent=True, kind="fold")
        c.analyse(q, vectors=True)
        mu, V = q.spec["P"]
        j = int(np.argmin(np.abs(mu))) if mu.size else 0
        mode = _nodal(V[:, j]) if mu.size else None
        if lam_lo <= q.lam <= lam_hi:
            specials.append(_Special(
                "fold", q, err, detail=f"dλ/ds changes sign; Morse index {s0.morse_index} → {s1.morse_index}",
                symmetry=mirror_class(fam.x, q.u, mode, fam.mass) if mode is not None else None,
                eigenvalue=float(mu[j]) if mu.size else None, space="P", mode=mode))
            pts.append((q, "fold", len(specials) - 1))
        return
    if _sets(p0) != _sets(p1):
        return
    found = []
    for space, key, i0, i1 in (("P", "P", s0.morse_index, s1.morse_index),
                               ("face", "L", s0.face_index, s1.face_index)):
        if i0 == i1 or (space == "face" and (s0.n_weak == 0 or s0.morse_index != s1.morse_index)):
            continue
        for idx in range(min(i0, i1), max(i0, i1)):
            if idx >= min(p0.spec["mu" + key].size, p1.spec["mu" + key].size):
                continue                             # (the sparse path keeps the smallest few only)

            def phi(r, idx=idx, key=key):
                c.analyse(r)
                return float(r.spec["mu" + key][idx])
            q, err, (qa, qb) = c.locate(p0, p1, ds, phi, tangent=True)
            if not lam_lo <= q.lam <= lam_hi:
                continue
            c.analyse(q, vectors=True)
            mu, V = q.spec[key]
            mode = _nodal(V[:, idx])
            S = q.spec["strong"]
            new_A = S if space == "P" else np.union1d(S, q.spec["weak"]).astype(int)
            found.append((q.s, _Special(
                "bifurcation", q, err,
                detail=f"eigenvalue {idx} crosses zero on {'P' if space == 'P' else 'the face'} (index {i0} → {i1})",
                symmetry=mirror_class(fam.x, q.u, mode, fam.mass), eigenvalue=float(mu[idx]), space=space,
                mode=mode, old_tangent=qa.t if qa.t is not None else p0.t, new_A=new_A)))
    for _, sp_ in sorted(found, key=lambda x: x[0]):
        specials.append(sp_)
        pts.append((sp_.pt, "bifurcation", len(specials) - 1))


def _follow(c: _Continuer, p0: _Pt | None, lam_lo: float, lam_hi: float, half: "_Half | None" = None):
    """Follow from p0 (with its tangent) until the range ends, a step limit or a failure.

    With `half` (its journal) every accepted point is stored as the loop reaches it, and a half
    the journal holds unfinished goes on from its last stored point (p0 unused) with the loop's
    state of then: the same steps follow as if it had never stopped.

    Returns (points, specials, reason): points as (point, kind, index into specials or None).
    """
    o, fam = c.o, c.fam
    reason = f"{o.max_steps} steps"
    if half is not None and half.resume is not None:
        pts, specials, (ds, steps, events, attempts, last_change) = half.resume
        p0 = pts[-1][0]
        c.analyse(p0)
    else:
        c.analyse(p0)
        pts: list = [(p0, "start", None)]
        specials: list = []
        ds, steps, events, attempts, last_change = o.ds, 0, 0, 0, None
    c.enter(p0)
    while steps < o.max_steps:
        if half is not None:
            # the top of the loop is its one consistent state: p0 the last point, ds the next step
            half.save(c, pts, specials, _loop_state(ds, steps, events, attempts, last_change, p0))
        c.report(pts, specials, p0.lam)
        attempts += 1
        if attempts > 4 * o.max_steps + 50:
            reason = f"stalled at λ = {p0.lam:.10g} (a cascade of contact events the steps do not resolve)"
            break
        if ds < o.ds_min:
            reason = f"the step fell below ds_min = {o.ds_min:g} at λ = {p0.lam:.10g}"
            if c.escaped:
                reason = (f"escape at λ = {p0.lam:.10g}: the branch runs to max |u| = {c.escaped:.6g} > "
                          f"u_max = {fam.u_max:.6g}")
            else:
                q = _convex_hop(c, p0, lam_lo, lam_hi, pts, specials,
                                f"the arclength steps fell below ds_min = {o.ds_min:g} (events closer together "
                                "than the steps resolve)")
                if q is not None:
                    events += 1
                    if events > o.max_events:
                        reason = f"more than {o.max_events} contact events"
                        break
                    last_change, p0, ds = None, q, o.ds
                    steps += 1
                    continue
            break
        c.escaped = 0.0
        hop = c.hop(p0, ds, lam_lo, lam_hi)
        if hop is not None:
            # continuation in T: a step towards a boundary of the mesh's cell ends at its edge, and from
            # there the point is carried onto the next cell's mesh (_TContinuer.hop)
            what, got = hop
            if what == "stop":
                reason = got
                break
            if what == "end":
                pts.append((got, "end", None))
                reason = f"reached λ = {got.lam:g}"
                break
            if what == "crossed":
                q, sp_, ds = got
                if sp_ is not None:
                    specials.append(sp_)
                    pts.append((q, sp_.type, len(specials) - 1))
                else:
                    pts.append((q, "regular", None))
                last_change = None          # its windows are numbered on the old mesh
                p0 = q
                continue
            ds = got                        # "ds": the step that ends at the edge of the cell
        p1 = c.step_to(p0, ds, tangent=True)
        if p1 is None or c.dot(p1.t, p0.t, p0.A) < o.min_cos:
            ds *= 0.5
            continue
        c.analyse(p1)
        out_of_range = p1.lam > lam_hi or p1.lam < lam_lo
        # ---- contact events --------------------------------------------------------
        drop, enter = c.violations(p1)
        if drop.size or enter.size:
            # windows weakly active at p0 that go the wrong way: the event is at p0 itself, and its
            # new set comes from the rates of every weakly active window there
            weak0 = p0.spec["weak"]
            if np.intersect1d(weak0, np.concatenate([drop, enter])).size and (
                    last_change is None or last_change[3] is not p0):
                inA = np.isin(weak0, p0.A)
                got = _new_set(c, p0, [int(k) for k in weak0[inA]], [int(k) for k in weak0[~inA]])
                if got is not None and (got[1] or got[2]) and not any(v.size for v in c.violations(got[0])):
                    q, out, inn = got
                    c.analyse(q)
                    at = c.starts(q)
                    words = "; ".join([f"window {k} (x = {at[k]:.6g}) opens" for k in out] +
                                      [f"window {k} (x = {at[k]:.6g}) closes" for k in inn])
                    specials.append(_Special("event", q, 0.0, detail=words + " (at a weakly active point)",
                                             windows=tuple(sorted(out + inn))))
                    pts.append((q, "event", len(specials) - 1))
                    events += 1
                    last_change = (steps, np.asarray(out, int), np.asarray(inn, int), q)
                    p0 = q
                    steps += 1
                    continue
            pe, err, out, inn = _event(c, p0, p1, ds, drop, enter)
            d_pe, e_pe = c.violations(pe)
            if np.setdiff1d(d_pe, out).size or np.setdiff1d(e_pe, inn).size or pe is p0:
                # another window crossed inside the step as well: a smaller step sorts them out
                ds *= 0.5
                continue
            if last_change is not None and last_change[0] == steps - 1 and pe.s - p0.s <= 1e-6 * ds and (
                    np.intersect1d(out, last_change[2]).size or np.intersect1d(inn, last_change[1]).size):
                reason = (f"a non-regular contact event at λ = {p0.lam:.10g}: the window that just changed "
                          "crosses back at once (the branch turns at a corner of the complementarity conditions)")
                q = _convex_hop(c, p0, lam_lo, lam_hi, pts, specials, "the window that just changed crosses back at once")
                if q is None:
                    break
                events += 1
                if events > o.max_events:
                    reason = f"more than {o.max_events} contact events"
                    break
                last_change, p0, ds = None, q, o.ds
                steps += 1
                continue
            if lam_lo <= pe.lam <= lam_hi:
                forks: list = []
                B_e = c.B(pe)
                zero = 1e2 * o.tol * max(1.0, float(np.abs(pe.u).max()))
                extra = [int(k) for k in np.flatnonzero(np.abs(B_e) <= zero)
                         if k not in pe.A and k not in inn][:8]
                got = _new_set(c, pe, out, inn, forks, extra)
                at = c.starts(pe)
                words_all = "; ".join([f"window {k} (x = {at[k]:.6g}) opens" for k in out] +
                                      [f"window {k} (x = {at[k]:.6g}) closes" for k in inn])
                if got is None:
                    # the rates leave the event open (a corner of the complementarity conditions the LCP
                    # does not resolve): away from a fold, a step in λ itself crosses it
                    fam_e = c.fam
                    # folds and bifurcations before the event, on pe's family (the step may leave it)
                    pts2, specials2 = list(pts), list(specials)
                    _detect(c, p0, pe, pe.s - p0.s, lam_lo, lam_hi, pts2, specials2)
                    nat = _natural_pass(c, pe, ds, lam_lo, lam_hi)
                    if nat is None:
                        reason = (f"a non-regular contact event at λ = {pe.lam:.10g} ({words_all}): no active "
                                  "set lets every window that changes go the right way")
                        break
                    q, delta, jumped, across = nat
                    pts, specials = pts2, specials2
                    events += 1
                    if events > o.max_events:
                        reason = f"more than {o.max_events} contact events"
                        break
                    if q.fam is not None and q.fam is not fam_e:      # onto the next cell's mesh
                        out, inn = [], []
                        words = across.detail if across is not None else "the windows change across the cell boundary"
                    else:
                        out = [int(k) for k in np.setdiff1d(pe.A, q.A)]
                        inn = [int(k) for k in np.setdiff1d(q.A, pe.A)]
                        at = c.starts(q)
                        words = "; ".join([f"window {k} (x = {at[k]:.6g}) opens" for k in out] +
                                          [f"window {k} (x = {at[k]:.6g}) closes" for k in inn])
                    lo_, hi_ = sorted((pe.lam, q.lam))
                    how = (f"passed by a natural-parameter step, the event lies in λ ∈ [{lo_:.10g}, {hi_:.10g}]"
                           if not jumped else f"{jumped}, by a natural-parameter step over [{lo_:.10g}, {hi_:.10g}]")
                    specials.append(_Special(
                        "event", q, abs(delta), windows=tuple(sorted(out + inn)), bracket=(pe.lam, q.lam),
                        passage="jump" if jumped else "natural",
                        detail=f"{words or 'no window changes'} (a non-regular event at λ = {pe.lam:.10g}: no active "
                               f"set lets every window that changes go the right way; {how})"))
                    pts.append((q, "event", len(specials) - 1))
                    last_change = (steps, np.asarray(out, int), np.asarray(inn, int), q) if q.fam is fam_e \
                        or q.fam is None else None
                    p0 = q
                    steps += 1
                    continue
                q, out, inn = got
                d_q, e_q = c.violations(q)
                if d_q.size or e_q.size:
                    ds *= 0.5
                    continue
                events += 1
                if events > o.max_events:
                    reason = f"more than {o.max_events} contact events"
                    break
                ds = min(ds, max(4 * (pe.s - p0.s), 4 * o.ds_min))
                _detect(c, p0, pe, pe.s - p0.s, lam_lo, lam_hi, pts, specials)     # before the event
                at = c.starts(q)
                words = "; ".join([f"window {k} (x = {at[k]:.6g}) opens" for k in out] +
                                  [f"window {k} (x = {at[k]:.6g}) closes" for k in inn])
                if np.sign(q.t[-1]) != np.sign(pe.t[-1]):
                    words += "; λ turns back here"
                for f_out, f_in in forks:
                    # another admissible set: a nonsmooth branch point; the branch follows the first
                    other = "; ".join([f"window {k} (x = {at[k]:.6g}) opens" for k in f_out] +
                                      [f"window {k} (x = {at[k]:.6g}) closes" for k in f_in])
                    words += f"; the branch forks here: another active set goes on as well ({other}), not followed"
                c.analyse(q)
                # the event point as recorded: the located point on the new active set (a KKT point of
                # both sets up to the location error; pe itself carries the crossing's residue)
                specials.append(_Special("event", q, err, detail=words, windows=tuple(sorted(out + inn))))
                pts.append((q, "event", len(specials) - 1))
                last_change = (steps, np.asarray(out, int), np.asarray(inn, int), q)
                p0 = q
                steps += 1
                continue
        _detect(c, p0, p1, ds, lam_lo, lam_hi, pts, specials)
        # ---- the end of the range ------------------------------------------------------
        if out_of_range:
            bound = lam_hi if p1.lam > lam_hi else lam_lo
            q, _, _ = c.locate(p0, p1, ds, lambda r: r.lam - bound, tangent=True)
            c.analyse(q)
            pts.append((q, "end", None))
            reason = f"reached λ = {bound:g}"
            break
        pts.append((p1, "regular", None))
        p0 = p1
        steps += 1
        if p1.its <= o.fast:
            ds = min(ds * o.grow, o.ds_max)
    if half is not None:
        half.finish(c, pts, specials, reason)
    c.done[0] += len(pts)
    for s in specials:
        c.done[1][s.type] = c.done[1].get(s.type, 0) + 1
    c.report([], [], pts[-1][0].lam)
    return pts, specials, reason


def _nodal(v: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], v, [0.0]])


# ---- the journal: accepted points on disk (resume), halves from other processes ------------

def _loop_state(ds, steps, events, attempts, last_change, p0) -> dict:
    """The state of :func:`_follow`'s loop at its top, as the journal stores it with the last point."""
    lc = None
    if last_change is not None:
        lc = {"steps": int(last_change[0]), "out": [int(k) for k in last_change[1]],
              "inn": [int(k) for k in last_change[2]], "at_p0": last_change[3] is p0}
    return {"ds": float(ds), "steps": int(steps), "events": int(events), "attempts": int(attempts),
            "last_change": lc}


def _encode(c: _Continuer, p: _Pt, kind: str, sp_: _Special | None = None, state: dict | None = None):
    """(meta, arrays) that restore an accepted point exactly (:func:`_decode`): z, the active set, the
    tangent, arclength, Newton iterations, F_h and ∇F_h, the stability, its special point, and the
    loop's state when it is the last point stored.  The Hessian is recomputed from z where it is
    read again (bit for bit the same)."""
    st = p.stab if p.stab is not None else c.analyse(p)
    meta = {"kind": kind, "s": float(p.s), "its": int(p.its), "energy": float(p.e),
            "stability": {"morse_index": int(st.morse_index), "face_index": int(st.face_index),
                          "cone_min": float(st.cone_min), "cone_exact": bool(st.cone_exact),
                          "n_strong": int(st.n_strong), "n_weak": int(st.n_weak), "stable": bool(st.stable),
                          "morse_exact": bool(st.morse_exact)}}
    arrays = {"z": p.z, "A": np.asarray(p.A, np.int64), "g": p.g, "eigenvalues": st.eigenvalues,
              "face_eigenvalues": st.face_eigenvalues}
    if p.t is not None:
        arrays["t"] = p.t
    if sp_ is not None:
        meta["special"] = {"type": sp_.type, "error": float(sp_.error), "detail": sp_.detail,
                           "symmetry": sp_.symmetry, "space": sp_.space,
                           "eigenvalue": None if sp_.eigenvalue is None else float(sp_.eigenvalue),
                           "windows": [int(w) for w in sp_.windows],
                           "bracket": [float(b) for b in sp_.bracket], "passage": sp_.passage}
        for name in ("mode", "old_tangent", "new_A"):
            if getattr(sp_, name) is not None:
                arrays[name] = np.asarray(getattr(sp_, name))
    if state is not None:
        meta["state"] = state
    if c.family_key(p) is not None:         # in T: the cell of the mesh z is on
        meta["family"] = c.family_key(p)
    return meta, arrays


def _decode(c: _Continuer, meta: dict, arrays: dict, full: bool = False):
    """(point, kind, special or None, loop state or None) of :func:`_encode`'s record.

    The Hessian is evaluated again for a special point (a switch starts from it) and with `full`
    (the point a half goes on from); elsewhere it is None: a stored point is only recorded, which
    takes F_h and ∇F_h (an evaluation per point was 2 ms of the 5 ms of reading one back)."""
    z = np.asarray(arrays["z"], float)
    A = np.asarray(arrays["A"], np.int64)
    fam = c.family_for(meta.get("family"))
    v, f, lam = z[:fam.n], z[fam.n:fam.n + len(A)], float(z[-1])
    if full or "special" in meta:
        _, e, g, H, u = fam.residual(v, f, lam, A)
    else:
        e, g, H, u = float(meta["energy"]), np.asarray(arrays["g"], float), None, fam.full_u(v, lam)
    p = _Pt(z, A, e, g, H, u, its=int(meta["its"]), t=arrays.get("t"), s=float(meta["s"]), fam=fam)
    st = meta["stability"]
    p.stab = Stability(eigenvalues=np.asarray(arrays["eigenvalues"], float), morse_index=st["morse_index"],
                       face_eigenvalues=np.asarray(arrays["face_eigenvalues"], float), face_index=st["face_index"],
                       cone_min=st["cone_min"], cone_exact=st["cone_exact"], n_strong=st["n_strong"],
                       n_weak=st["n_weak"], stable=st["stable"], morse_exact=st["morse_exact"])
    sp_ = None
    if "special" in meta:
        m = meta["special"]
        sp_ = _Special(m["type"], p, m["error"], detail=m["detail"], symmetry=m["symmetry"],
                       eigenvalue=m["eigenvalue"], space=m["space"], mode=arrays.get("mode"),
                       windows=tuple(m["windows"]), old_tangent=arrays.get("old_tangent"),
                       new_A=None if arrays.get("new_A") is None else np.asarray(arrays["new_A"], np.int64),
                       bracket=tuple(m.get("bracket", ())), passage=m.get("passage", ""))
    return p, meta["kind"], sp_, meta.get("state")


def _assemble(records: list) -> tuple[list, list]:
    """(points, specials) in :func:`_follow`'s form from decoded records, in their order."""
    pts, specials = [], []
    for p, kind, sp_, _ in records:
        if sp_ is not None:
            specials.append(sp_)
        pts.append((p, kind, len(specials) - 1 if sp_ is not None else None))
    return pts, specials


class _Half:
    """One half (direction) of a branch in the journal (a :class:`rodopt.io.ProgressFolder`): point n
    of :func:`_follow`'s list stored as the loop reaches it, and an end record once the half ended
    (or did not start: a one-sided switch).

    Loading keeps the points up to the last one that carries the loop's state; those of an
    iteration cut short are removed and that iteration is done again, as is everything from a
    file that cannot be read on (its writer never renamed it, or it was damaged since).  After
    loading, `done` is (points, specials, reason) for an ended half or False for one that did
    not start, `resume` (points, specials, loop state) for an unfinished one; both None when
    nothing is stored.
    """

    def __init__(self, store, name: str, journal: "_Journal | None" = None):
        self.store, self.name, self.journal = store, name, journal
        self.saved = 0
        self.done = None
        self.resume = None

    def load(self, c: _Continuer) -> "_Half":
        st, name = self.store, self.name
        end = st.read_end(name)
        if end is not None and end.get("started") is False:
            self.done = False
            return self
        raw = []
        for n in range(st.points(name)):
            try:
                raw.append(st.read_point(name, n))
            except ValueError:
                break
        complete = end is not None and isinstance(end.get("points"), int) and 0 < end["points"] <= len(raw)
        n = end["points"] if complete else 1 + max((k for k, (m, _) in enumerate(raw) if "state" in m), default=-1)
        if not complete:
            st.remove_end(name)
        st.truncate(name, n)             # beyond what is kept: redone, and must not be read later
        if n == 0:
            return self
        records = [_decode(c, m, a, full=not complete and k == n - 1) for k, (m, a) in enumerate(raw[:n])]
        pts, specials = _assemble(records)
        if complete:
            self.done = (pts, specials, str(end.get("reason", "")))
        else:
            state = records[-1][3]
            p0 = pts[-1][0]
            p0.stab = None          # recomputed with its spectra, which the next step reads
            lc = state["last_change"]
            last = None if lc is None else (lc["steps"], np.asarray(lc["out"], int), np.asarray(lc["inn"], int),
                                            p0 if lc["at_p0"] else None)
            self.resume = (pts, specials, (state["ds"], state["steps"], state["events"], state["attempts"], last))
        self.saved = n
        if self.journal is not None:
            self.journal.restored += n
        return self

    def save(self, c: _Continuer, pts: list, specials: list, state: dict | None = None) -> None:
        """Store the points after those stored; `state` (the loop's, at the last point) goes with the last."""
        for n in range(self.saved, len(pts)):
            p, kind, si = pts[n]
            self.store.write_point(self.name, n, *_encode(c, p, kind, specials[si] if si is not None else None,
                                                          state if n == len(pts) - 1 else None))
            self.saved = n + 1

    def finish(self, c: _Continuer, pts: list, specials: list, reason: str) -> None:
        self.save(c, pts, specials)
        self.store.write_end(self.name, {"reason": reason, "points": len(pts)})

    def unstarted(self) -> None:
        self.store.write_end(self.name, {"started": False, "points": 0})


class _Journal:
    """:func:`follow_branch`'s `journal` (a :class:`rodopt.io.ProgressFolder`, which does the file
    work): one :class:`_Half` per half of a branch, ``0+``/``0-`` for the start's, ``s<k>+``/``s<k>-``
    for the switch at special point k."""

    def __init__(self, store):
        self.store = store
        self.restored = 0           # points read back rather than solved

    def half(self, name: str, c: _Continuer) -> _Half:
        return _Half(self.store, name, self).load(c)

    def ended(self, name: str) -> bool:
        """Whether both halves of `name` ended (read back, nothing to solve)."""
        return all(self.store.ended(f"{name}{s}") for s in "+-")


def _half_name(name: str, sign: int) -> str:
    return f"{name}{'+' if sign > 0 else '-'}"


def _decode_half(c: _Continuer, data: tuple) -> tuple:
    """(points, specials, reason) of a half a worker followed (:func:`switch_task`), counted as followed."""
    records, reason = data
    pts, specials = _assemble([_decode(c, m, a) for m, a in records])
    c.done[0] += len(pts)
    for s in specials:
        c.done[1][s.type] = c.done[1].get(s.type, 0) + 1
    return pts, specials, reason


def switch_task(problem_at: Callable[[float], Problem], lam0: float, lam_lo: float, lam_hi: float,
                options: ContinuationOptions, payload: tuple, journal=None, name: str = "") -> dict:
    """Both halves of the branch switched onto at one bifurcation point, as a task for another process.

    Parameters
    ----------
    problem_at, lam0, options
        The family of :func:`follow_branch` (λ₀ gives its reference problem).
    lam_lo, lam_hi : float
        The range.
    payload : tuple
        The bifurcation point as :func:`follow_branch` sends it (its point and critical mode).
    journal : rodopt.io.ProgressFolder, optional
        The journal: the halves are stored as they are followed (``<name>+``, ``<name>-``) and
        resumed from there.
    name : str

    Returns
    -------
    dict
        ``{'halves': {sign: (records, reason)}, 'resumed': n}``: the points of each half that
        started, in :func:`follow_branch`'s encoding, and how many were read back from `journal`.
    """
    c = _continuer(problem_at, lam0, options)
    jr = _Journal(journal) if journal is not None else None
    _, _, sp_, _ = _decode(c, *payload)
    halves = _switch_halves(c, sp_, lam_lo, lam_hi, jr, name)
    out = {sign: ([_encode(c, p, kind, specials[si] if si is not None else None) for p, kind, si in pts], reason)
           for sign, (pts, specials, reason) in halves.items()}
    return {"halves": out, "resumed": jr.restored if jr is not None else 0}


# ---- the driver -------------------------------------------------------------------------

def follow_branch(problem_at: Callable[[float], Problem], lam0: float, lam_min: float, lam_max: float,
                  start=None, *, options: ContinuationOptions | None = None, direction: int = 0,
                  max_branches: int = 1, solver: SolverOptions | None = None,
                  progress: Callable[[dict], None] | None = None, journal=None,
                  switch_runner: Callable | None = None) -> ContinuationResult:
    """Follow the branch of KKT points through the solution at λ₀, and the branches it meets.

    Parameters
    ----------
    problem_at : callable
        λ ↦ :class:`~rodopt.transcribe.Problem` on one fixed mesh (:func:`parameter_family` builds
        it for an end value or a preset model's parameter), or a :class:`DomainFamily`: λ is then
        the domain length T, each T on its own mesh, followed cell by cell of the mesh (module
        notes; the range above the mesh spacing h).  On a fixed mesh the problems may carry one
        length or shortening constraint (the same kind at every λ; its value or radius may move
        with λ): its tension is then continued with the branch and reported in each point's
        ``constraints``; not with a :class:`DomainFamily`.
    lam0 : float
        The start; ``lam_min ≤ lam0 ≤ lam_max``.
    lam_min, lam_max : float
        The range of λ: a branch stops where it leaves it (its last point on the bound) and
        goes on around the folds inside it.
    start : Solution, ndarray or None
        The point to start from: a solution at λ₀ (an interior-point solution's multipliers are
        polished first), nodal values (Newton at λ₀ from them), or None (IPOPT at λ₀ with
        `solver`).
    options : ContinuationOptions, optional
    direction : int
        +1 towards increasing λ, −1 decreasing, 0 both ways (the two halves make one branch).
    max_branches : int
        At most this many branches in the result (1: no branch switching).  The bifurcation
        points are switched at in the order they are found while there is room; each switch
        gives one branch through the point, its two halves (± the critical mode) followed
        away from it.
    solver : SolverOptions, optional
        IPOPT's options for the start from None.
    progress : callable, optional
        Called as the branches are followed (at every step attempt) with a dict: ``points``
        (accepted so far, all branches), ``special_points`` and ``types`` (their number, and
        by type, as located so far, before duplicates are merged), ``param`` (λ of the last
        point) and ``branch`` (the branch being followed).  ``rodopt continue`` prints its
        progress lines from it.
    journal : rodopt.io.ProgressFolder, optional
        Where every accepted point is stored as it is accepted, one file per point and half of a
        branch (``0+``, ``0-``: the start's halves; ``s<k>+``, ``s<k>-``: the halves switched
        onto at special point k), each written atomically.  Given the folder of an interrupted
        call with the same arguments, the halves that ended are read back and an unfinished one
        goes on from its last stored point with its stored tangent, step and counters: the
        result is the one of a call never interrupted (``resumed`` counts the points read
        back).  The caller makes sure the folder belongs to the same problem and arguments
        (:func:`rodopt.api.continue_branch` keys it by its run key).  (The file work is the
        folder's: this module writes no file itself.)
    switch_runner : callable, optional
        Follow the branch switches in other processes: ``switch_runner(tasks)`` yields
        ``(name, switch_task(problem_at, lam0, lam_min, lam_max, options, payload, journal, name))``
        for every ``(name, payload)`` of `tasks`, in any order, with :func:`switch_task` in
        processes that rebuild `problem_at` themselves.  The switches the serial order is about
        to make (while there is room) go out as one batch; the bifurcation points found on the
        new branches make the next.  Branches, their numbers and the special points are those of
        the serial run.  :func:`rodopt.api.continue_branch` builds it from a configuration
        (``workers``, ``scheduler``).

    Returns
    -------
    ContinuationResult

    Examples
    --------
    The classical Bratu fold, −u'' = λ eᵘ on [0, 1] with u = 0 at the ends (a = 1,
    b = −2λeᵘ; windows of half a turn that stay open):

    >>> from rodopt import Problem, make_mesh, make_model
    >>> mesh = make_mesh(1.0, 40, window=0.5)
    >>> bratu = lambda lam: Problem(make_model("custom", {"lam": lam}, a="1", b="-2*lam*exp(u)"), mesh, 0.0, 0.0)
    >>> res = follow_branch(bratu, 0.5, 0.5, 4.0, np.zeros(mesh.n), direction=+1)
    >>> print(f"{res.folds[0].param:.4f}")      # λ* = 3.5138 for −u'' = λeᵘ; the offset is 2.9 h²
    3.5156
    """
    t_start = time.perf_counter()
    o = options or ContinuationOptions()
    if not (lam_min <= lam0 <= lam_max):
        raise ValueError(f"continuation: λ₀ = {lam0!r} is outside [{lam_min!r}, {lam_max!r}]")
    c = _continuer(problem_at, lam0, o)
    c.progress = progress
    p0 = _start_point(c, float(lam0), start, solver)
    jr = _Journal(journal) if journal is not None else None
    e_lam = np.zeros(p0.z.size)
    e_lam[-1] = 1.0
    halves = {}
    for d in ([+1, -1] if direction == 0 else [int(np.sign(direction))]):
        half = jr.half(_half_name("0", d), c) if jr is not None else None
        if half is not None and half.done is not None:
            halves[d] = half.done
            continue
        if half is not None and half.resume is not None:
            halves[d] = _follow(c, None, lam_min, lam_max, half)
            continue
        q = _Pt(p0.z.copy(), p0.A, p0.e, p0.g, p0.H, p0.u, p0.its, fam=p0.fam)
        q.t = c.tangent(q, d * e_lam)
        if q.t is None:
            raise RuntimeError(f"continuation start: the bordered system is singular at λ = {lam0:g} "
                               "(a fold or a bifurcation point: start elsewhere)")
        if (d > 0 and lam0 >= lam_max) or (d < 0 and lam0 <= lam_min):
            c.analyse(q)
            halves[d] = ([(q, "start", None)], [], "λ₀ is the end of the range")
        else:
            halves[d] = _follow(c, q, lam_min, lam_max, half)
    builder = _Builder(c, o)
    builder.add_branch(halves.get(-1), halves.get(+1), parent=None, origin=None)
    # ---- branch switching --------------------------------------------------------
    # The serial order decides everything (which bifurcation is switched at, the branch numbers):
    # with a `switch_runner` the switches this loop is about to make are computed ahead in other
    # processes, a batch at a time, and the loop consumes them in its own order.
    ahead: dict = {}
    while len(builder.branches) < max_branches:
        todo = [k for k, s in enumerate(builder.specials) if s.type == "bifurcation" and k not in builder.tried]
        if not todo:
            break
        k = todo[0]
        builder.tried.add(k)
        if builder.duplicate(k):
            continue
        c.branch = len(builder.branches)
        if k not in ahead:
            batch = [k]
            if switch_runner is not None:
                # the next ones the loop would switch at while there is room: not duplicates of a
                # switched point nor of one in the batch (if that one fails, a later batch has it)
                for j in todo[1:]:
                    if len(batch) >= max_branches - len(builder.branches):
                        break
                    if not builder.duplicate(j) and not any(builder.same(j, i) for i in batch):
                        batch.append(j)
            ahead.update(_switch_batch(c, builder, batch, lam_min, lam_max, jr, switch_runner))
        got = ahead.pop(k)
        if got is not None:
            builder.add_branch(*got, parent=builder.specials[k].branch, origin=k)
    return builder.result(lam_min, lam_max, time.perf_counter() - t_start, jr.restored if jr is not None else 0)


def _switch_batch(c: _Continuer, builder: "_Builder", batch: list, lam_lo: float, lam_hi: float,
                  jr: _Journal | None, runner) -> dict:
    """{k: what :func:`_switch` gives at bifurcation k} for the batch: here, or by `runner` when it
    has two or more switches to make (a switch the journal holds whole is read back here)."""
    todo = [k for k in batch if not (jr is not None and jr.ended(f"s{k}"))]
    remote = todo if runner is not None and len(todo) > 1 else []
    out = {k: _switch(c, builder.raw[k], lam_lo, lam_hi, jr, f"s{k}") for k in batch if k not in remote}
    if remote:
        tasks = [(f"s{k}", _encode(c, builder.raw[k].pt, "bifurcation", builder.raw[k])) for k in remote]
        for name, got in runner(tasks):
            k = int(name[1:])
            if jr is not None:
                jr.restored += got["resumed"]
            halves = {int(sign): _decode_half(c, h) for sign, h in got["halves"].items()}
            out[k] = _switch_join(c, builder.raw[k], halves)
            c.report([], [], builder.raw[k].pt.lam)
    return out


def _switch(c: _Continuer, sp_: _Special, lam_lo: float, lam_hi: float, jr: _Journal | None = None,
            name: str = ""):
    """Both halves of the branch through the bifurcation point `sp_` as (minus, plus); None if neither starts.

    A half is None when its corrector fails or its first point violates a window or a multiplier
    sign (no KKT point of the problem on that side: a one-sided bifurcation).  With a journal `jr`
    the halves are stored (and resumed) as ``<name>+``, ``<name>-``.
    """
    return _switch_join(c, sp_, _switch_halves(c, sp_, lam_lo, lam_hi, jr, name))


def _switch_direction(c: _Continuer, sp_: _Special) -> tuple:
    """(z*, the new active set, d): the point on the new set and the critical mode with its
    multipliers, orthogonal to the old tangent, of unit norm."""
    c.enter(sp_.pt)
    fam = c.fam
    q = sp_.pt
    A = np.asarray(sp_.new_A, int)
    z_star = c.remap(q.z, q.A, A)
    old = c.remap(sp_.old_tangent, q.A, A)
    phi = sp_.mode[1:-1]
    if getattr(fam, "extra", 0):            # the multipliers include a tension (_IntegralContinuer)
        d = c.mode_direction(q, A, phi, sp_.eigenvalue)
    else:
        y = np.zeros(len(A))
        if len(A):
            rhs = q.H[1:-1, 1:-1] @ phi - (sp_.eigenvalue or 0.0) * fam.mf * phi
            y = np.linalg.lstsq(fam.Wf_at(q.lam)[A].toarray().T, rhs, rcond=None)[0]
        d = np.concatenate([phi, y, [0.0]])
    d = d - c.dot(d, old, A) / c.dot(old, old, A) * old
    d = d / math.sqrt(c.dot(d, d, A))
    return z_star, A, d


def _switch_halves(c: _Continuer, sp_: _Special, lam_lo: float, lam_hi: float, jr: _Journal | None = None,
                   name: str = "") -> dict:
    """{sign: (points, specials, reason)} of :func:`_follow` for each half of the switch that starts,
    its first point the corrector's point at ±ε off z* (read back from the journal when stored)."""
    o = c.o
    z_star, A, d = _switch_direction(c, sp_)
    halves = {}
    for sign in (+1, -1):
        half = jr.half(_half_name(name, sign), c) if jr is not None else None
        if half is not None and half.done is not None:
            if half.done:
                halves[sign] = half.done
            continue
        if half is not None and half.resume is not None:
            halves[sign] = _follow(c, None, lam_lo, lam_hi, half)
            continue
        c.enter(sp_.pt)                 # in T the other half may have left the point's cell
        eps, p1 = o.switch_step, None
        for _ in range(4):
            p1 = c.correct(z_star, sign * d, eps, A)
            if p1 is not None:
                break
            eps *= 0.5
        if p1 is not None:
            drop, enter = c.violations(p1)
            if drop.size or enter.size:
                p1 = None
        if p1 is not None:
            p1.s = eps
            p1.t = c.tangent(p1, sign * d)
        if p1 is None or p1.t is None:
            if half is not None:
                half.unstarted()
            continue
        halves[sign] = _follow(c, p1, lam_lo, lam_hi, half)
    return halves


def _switch_join(c: _Continuer, sp_: _Special, halves: dict):
    """:func:`_switch`'s (minus, plus) from the halves: each starts at the bifurcation point itself."""
    q = sp_.pt
    z_star, A, d = _switch_direction(c, sp_)
    fam = c.fam
    out = {}
    for sign in (+1, -1):
        if sign not in halves:
            continue
        pts, specials, reason = halves[sign]
        start = _Pt(z_star, A, q.e, q.g, q.H, fam.full_u(z_star[:fam.n], q.lam), 0, fam=fam)
        start.t, start.s = sign * d, 0.0
        c.analyse(start)
        out[sign] = ([(start, "bifurcation", None), (pts[0][0], "regular", None)] + pts[1:], specials, reason)
    if not out:
        return None
    if len(out) == 1:                          # one-sided: the branch starts at the bifurcation point
        return None, next(iter(out.values()))
    return out.get(-1), out.get(+1)


class _Builder:
    """Assembles the halves into Branch records with global special-point indices."""

    def __init__(self, c: _Continuer, o: ContinuationOptions):
        self.c, self.o = c, o
        self.branches: list = []
        self.specials: list = []      # SpecialPoint
        self.raw: list = []           # _Special, in the same order
        self.tried: set = set()

    def duplicate(self, k: int) -> bool:
        """Whether bifurcation k is one already switched at (same λ and u, reached from another branch)."""
        return any(j != k and self.specials[j].type == "bifurcation" and self.specials[j].switched and self.same(k, j)
                   for j in self.tried)

    def same(self, k: int, j: int) -> bool:
        """Whether special points k and j are one point (λ and u within 1e-6)."""
        a, b = self.specials[k], self.specials[j]
        return abs(a.param - b.param) <= 1e-6 * max(1.0, abs(a.param)) and \
            float(np.abs(a.u - b.u).max()) <= 1e-6 * max(1.0, float(np.abs(a.u).max()))

    def add_branch(self, minus, plus, parent, origin):
        bid = len(self.branches)
        seq: list = []
        ends = ["start", "start"]
        if minus is not None:
            pts, specials, reason = minus
            for p, kind, si in reversed(pts[1:] if plus is not None else pts):
                p.s = -abs(p.s)
                seq.append((p, kind, specials[si] if si is not None else None))
            ends[0] = reason
        if plus is not None:
            pts, specials, reason = plus
            seq += [(p, kind, specials[si] if si is not None else None) for p, kind, si in pts]
            ends[1] = reason
        records = []
        for k, (p, kind, raw) in enumerate(seq):
            rec = self.c.record(p, kind)
            if raw is not None:
                rec = replace(rec, special=len(self.specials))
                self.raw.append(raw)
                self.specials.append(SpecialPoint(
                    type=raw.type, param=p.lam, branch=bid, point=k, s=rec.s, energy=rec.energy, error=raw.error,
                    tolerance=self.o.locate_tol, symmetry=raw.symmetry, eigenvalue=raw.eigenvalue, space=raw.space,
                    mode=raw.mode, u=p.u.copy(), windows=raw.windows,
                    window_starts=tuple(float(self.c.starts(p)[w]) for w in raw.windows), detail=raw.detail,
                    bracket=tuple(float(b) for b in raw.bracket), passage=raw.passage))
            elif kind == "bifurcation" and origin is not None:
                rec = replace(rec, special=origin)
            records.append(rec)
        if origin is not None:
            sp_ = self.specials[origin]
            self.specials[origin] = replace(sp_, switched=sp_.switched + (bid,))
        self.branches.append(Branch(bid, records, parent, origin, tuple(ends)))

    def result(self, lo, hi, seconds, resumed: int = 0) -> ContinuationResult:
        fam = self.c.result_family()
        return ContinuationResult(self.branches, self.specials, fam.mesh, fam.pairs, (float(lo), float(hi)), self.o,
                                  seconds, resumed)


# ---- an integral constraint (length, shortening): its tension as one more unknown ------------

def _check_integral(p: Problem, ref: Problem | None) -> None:
    """A problem of :class:`_IntegralFamily`: windows and one integral constraint, the same kind at every λ."""
    from .constraints import IntegralConstraint
    others = [c.name for c in p.constraints if c.name != "windows" and not isinstance(c, IntegralConstraint)]
    if others or len(p.integrals) != 1:
        raise ValueError(f"continuation with an integral constraint takes the windows and one length or shortening "
                         f"constraint, got {[c.name for c in p.constraints]}")
    if ref is not None and type(p.integrals[0]) is not type(ref.integrals[0]):
        raise ValueError("problem_at must keep the kind of integral constraint (length or shortening)")


#: CasADi cell functions of an integral's density (value, gradient, Hessian in (u_k, u_{k+1})), by
#: (constraint class, radius, cells): built once, as the energy's are (:func:`rodopt.kkt.energy_derivatives`).
_INTEGRAL_CELLS: dict = {}


def _integral_cells(con, n_cells: int):
    key = (type(con), float(con.radius), n_cells)
    fn = _INTEGRAL_CELLS.get(key)
    if fn is None:
        from .mesh import gauss2
        if len(_INTEGRAL_CELLS) > 16:
            _INTEGRAL_CELLS.clear()
        ul, ur, h = ca.SX.sym("ul"), ca.SX.sym("ur"), ca.SX.sym("h")
        e = gauss2(con.density(), ul, ur, h)          # the NLP's own quadrature (IntegralConstraint.cells)
        Hq, gq = ca.hessian(e, ca.vertcat(ul, ur))
        fn = _INTEGRAL_CELLS[key] = ca.Function("integral_cells", [ul, ur, h],
                                                [e, gq, ca.reshape(Hq, 4, 1)]).map(n_cells)
    return fn


class _IntegralFamily(_Family):
    """A fixed-mesh family with one integral constraint Q_h(u) = L (length or shortening).

    Its tension τ (the constraint's multiplier, τ = dF*/dL) is one more unknown, stored in z
    between the window multipliers and λ: z = [v, f_A, τ, λ].  The KKT system is that of the
    Lagrangian F_h − τ (Q_h − L):

        G = [ ∇F_h − τ ∇Q_h at the free nodes − W_𝒜ᵀ f ;  W_𝒜 u ;  Q_h(u) − L ],

    Q_h by the two-point Gauss rule per cell exactly as the NLP computes it.  The Hessian a point
    carries (``_Pt.H``) is that of the Lagrangian, ∇²F_h − τ ∇²Q_h, with ∇Q_h and Q_h attached to it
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
        e, g, H = (np.asarray(a) for a in _integral_cells(con, N - 1)(u[:-1].reshape(1, -1),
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


class _IntegralContinuer(_Continuer):
    """:class:`_Continuer` on an :class:`_IntegralFamily`: z carries τ before λ.

    The corrector, tangent, events and location are the fixed mesh's; what differs: the
    multipliers handed to the family include τ (:meth:`split`), a z or tangent without τ (built by
    the event code from f_A) gets it inserted (:meth:`correct`), the length row is an equality row
    held in the second variation (:meth:`analyse`: ∇Q_h is one more strongly active row, so the
    Morse index is that of the constrained problem), and the certificate checks Q_h(u) = L.
    """

    def split(self, z, A):
        n = self.fam.n
        return z[:n], z[n:-1], float(z[-1])

    def _with_tau(self, z: np.ndarray, A) -> np.ndarray:
        n, m = self.fam.n, len(A)
        if z.size != n + m + 1:
            return z
        v, f, lam = z[:n], z[n:n + m], float(z[-1])
        return np.concatenate([v, f, [self.fam.tension(v, f, lam, A), lam]])

    def correct(self, z0, t0, ds, A, lam_fixed: bool = False) -> _Pt | None:
        z0 = self._with_tau(np.asarray(z0, float), A)
        if t0 is not None and t0.size == z0.size - 1:
            t0 = np.insert(t0, t0.size - 1, 0.0)
        return super().correct(z0, t0, ds, A, lam_fixed)

    def tangent(self, p: _Pt, t_prev: np.ndarray) -> np.ndarray | None:
        fam = self.fam_of(p)
        v, f, lam = self.split(p.z, p.A)
        if t_prev.size == p.z.size - 1:
            t_prev = np.insert(t_prev, t_prev.size - 1, 0.0)
        w = fam.weights(len(p.A))
        rhs = np.zeros(p.z.size)
        rhs[-1] = 1.0
        t = _solve(fam.jacobian(p.H, p.A, fam.r_lam(v, f, lam, p.A), w * t_prev, lam=lam), rhs)
        if t is None:
            return None
        return t / math.sqrt(float(t @ (w * t)))

    def remap(self, z: np.ndarray, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        n = self.fam.n
        if z.size != n + len(A) + 2:
            return super().remap(z, A, B)
        full = np.zeros(self.fam.M)
        full[A] = z[n:n + len(A)]
        return np.concatenate([z[:n], full[B], z[n + len(A):]])

    def analyse(self, p: _Pt, vectors: bool = False) -> Stability:
        if p.stab is not None and (not vectors or (p.spec is not None and "P" in p.spec)):
            return p.stab
        fam = self.fam_of(p)
        f = p.f_all(fam.M)
        active = np.zeros(fam.M, bool)
        active[p.A] = True
        t = self.tols(p)
        fmax = float(np.abs(f).max()) if f.size else 0.0
        # the length row as one more strongly active row: its "force" is above the strong threshold
        # and, being max(fmax, …), leaves the thresholds of the windows as they were
        f_q = max(fmax, 2.0 * max(t.multiplier_sign(fmax), STRONG * fmax))
        Wf = sp.vstack([fam.Wf_at(p.lam), sp.csr_matrix(p.H.gQ[1:-1].reshape(1, -1))]).tocsr()
        stab, spec = _second_variation(p.H, Wf, fam.mf, np.append(f, f_q), np.append(self.B(p), 0.0),
                                       np.append(active, True), fam.kind, t, self.o, vectors=vectors)
        p.stab, p.spec = stab, spec
        return stab

    def report_of(self, p: _Pt) -> dict:
        fam = self.fam_of(p)
        con = fam.constraint(p.lam)
        return {con.name: {"value": float(con.value), "achieved": float(con.cells(fam.mesh, p.u).sum()),
                           "tension": float(p.z[-2])}}

    def certify(self, p: _Pt) -> tuple[bool, tuple, dict]:
        ok, fails, res = super().certify(p)
        fam = self.fam_of(p)
        con = fam.constraint(p.lam)
        (name, rep), = self.report_of(p).items()
        gap = abs(rep["achieved"] - rep["value"])
        res = {**res, name: gap}
        if not gap <= max(10 * self.o.tol, 1e-12) * max(1.0, abs(con.value)):     # IntegralConstraint.feasible
            fails, ok = fails + (name,), False
        return ok, fails, res

    def record(self, p: _Pt, kind: str = "regular") -> BranchPoint:
        return replace(super().record(p, kind), constraints=self.report_of(p))

    def mode_direction(self, q: _Pt, A: np.ndarray, phi: np.ndarray, eigenvalue: float | None) -> np.ndarray:
        """The critical mode φ with its multipliers (windows of A and τ) and dλ = 0, for a branch switch."""
        fam = self.fam
        rhs = q.H[1:-1, 1:-1] @ phi - (eigenvalue or 0.0) * fam.mf * phi
        C = np.vstack([fam.Wf_at(q.lam)[A].toarray(), q.H.gQ[1:-1].reshape(1, -1)])
        y = np.linalg.lstsq(C.T, rhs, rcond=None)[0]
        return np.concatenate([phi, y, [0.0]])
