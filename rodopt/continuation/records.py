"""The records of a continuation: a point's stability, branch points, branches, special points, the result."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..mesh import Mesh, primitive
from ..solution import Result, Solution
from .options import ContinuationOptions

if TYPE_CHECKING:
    import scipy.sparse as sp

    from .families import Family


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


@dataclass
class Pt:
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
    fam: "Family | None" = None    # the family z belongs to (in T, the cell of the mesh); None: the continuer's

    @property
    def lam(self) -> float:
        return float(self.z[-1])

    def f_all(self, M: int) -> np.ndarray:
        f = np.zeros(M)
        # z = [v, f_A, (τ of an integral constraint), λ]: the family says how many unknowns follow f_A
        n = self.z.size - 1 - self.A.size - getattr(self.fam, "extra", 0)
        f[self.A] = self.z[n:n + self.A.size]
        return f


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


@dataclass(frozen=True)
class Event:
    """A contact event as a record: which windows changed, where, how the branch passed it.

    Attributes
    ----------
    kind : str
        ``'regular'`` (located between two points, the new active set from the rates), ``'weak'``
        (at a point with weakly active windows that go the wrong way), ``'cell'`` (between the
        two points either side of a cell boundary of the mesh, in T), ``'non-regular'`` (no active
        set lets every changing window go the right way: passed by a natural-parameter step or a
        jump), ``'convex'`` (the arclength steps stalled; a convex problem passed by a
        natural-parameter step) or ``'fitted'`` (a structure change of the continuum located on
        the structure-fitted system: `change`).
    parameter : float
        λ of the recorded point (on the new active set; of a ``'fitted'`` event, the event itself).
    error : float
        Bound on ``|parameter − λ_e|``: the location's bracket in λ, or the natural step δ; of a
        ``'fitted'`` event, the estimate of its distance from the continuum's event.
    opened, closed : tuple of (int, float)
        The windows (index, start x at the recorded point) that open and that close.
    passage : str
        ``''``, ``'natural'`` or ``'jump'`` (:attr:`SpecialPoint.passage`).
    bracket : tuple of float
        (λ_e, λ_e + δ) of a natural-parameter step, else empty.
    forks : tuple of (opened, closed)
        Other admissible active sets at the event (each as `opened`, `closed`), not followed.
    turns_back : bool
        λ turns back at the event (the new set's branch goes the other way in λ).
    located : float or None
        λ_e, where a non-regular event was located (the step starts there).
    jump_energy : float or None
        Of a jump: the energy of the point reached less the predictor's.
    boundary : float or None
        Of a ``'cell'`` event: T of the cell boundary.
    reason : str
        Of a ``'convex'`` event: why the arclength steps stalled.
    across : Event or None
        The ``'cell'`` event a natural-parameter step onto the next cell's mesh passed.
    next_cell : bool
        A natural-parameter step onto the next cell's mesh (its windows are another mesh's).
    change : str
        Of a ``'fitted'`` event (a structure change of the continuum, solved for on the
        structure-fitted system, :func:`rodopt.fitted_continuation.continue_in_T`): ``'onset'``
        (contact sets in at a point), ``'split'`` (the point becomes an interval) or
        ``'p_change'`` (the interval's P grows by one).
    P_before, P_after : int or None
        Of a ``'fitted'`` event: the atoms per lattice before and after (0 without contact).
    x0 : float or None
        Of a ``'fitted'`` event: the first atom at the event.
    coarse : float or None
        Of a ``'fitted'`` event: the same event solved for at `coarse_per_turn` nodes per turn
        (n_c: half the run's n, else two thirds or twice it); `error` is
        ``|parameter − coarse| / |(n / n_c)² − 1|`` (a third of the difference at half: the error
        of an O(h²) location).
    coarse_per_turn : int or None
    richardson : float or None
        Of a ``'fitted'`` event: ``parameter + (parameter − coarse) / ((n / n_c)² − 1)``.
    """

    kind: str
    parameter: float
    error: float
    opened: tuple = ()
    closed: tuple = ()
    passage: str = ""
    bracket: tuple = ()
    forks: tuple = ()
    turns_back: bool = False
    located: float | None = None
    jump_energy: float | None = None
    boundary: float | None = None
    reason: str = ""
    across: "Event | None" = None
    next_cell: bool = False
    change: str = ""
    P_before: int | None = None
    P_after: int | None = None
    x0: float | None = None
    coarse: float | None = None
    coarse_per_turn: int | None = None
    richardson: float | None = None

    @property
    def windows(self) -> tuple:
        """The windows that change, sorted."""
        return tuple(sorted(k for k, _ in self.opened + self.closed))

    @property
    def opened_windows(self) -> tuple:
        return tuple(k for k, _ in self.opened)

    @property
    def closed_windows(self) -> tuple:
        return tuple(k for k, _ in self.closed)

    def words(self) -> str:
        """The event in words (:attr:`SpecialPoint.detail`): every sentence about events is made here."""
        if self.kind == "fitted":
            what = {"onset": f"contact sets in at a point, x0 = {self.x0:.7g}",
                    "split": f"the contact point at x0 = {self.x0:.7g} becomes an interval",
                    "p_change": f"P {self.P_before} → {self.P_after} (x0 = {self.x0:.7g})"}[self.change]
            return (f"{what}; {self.coarse:.10g} at {self.coarse_per_turn} per turn, Richardson "
                    f"{self.richardson:.10g} (structure-fitted system)")
        if self.kind == "convex":
            lo, hi = sorted(self.bracket)
            return (f"{len(self.opened)} window(s) open and {len(self.closed)} close in λ ∈ [{lo:.10g}, {hi:.10g}], "
                    f"where {self.reason}; passed by a natural-parameter step (the problem is convex: one KKT point "
                    "per λ)")
        words = window_words(self.opened, self.closed)
        if self.kind == "weak":
            return words + " (at a weakly active point)"
        if self.kind == "cell":
            return f"{words} (across the cell boundary T = {self.boundary:.10g} of the mesh)"
        if self.kind == "non-regular":
            if self.across is not None:
                words = self.across.words()
            elif self.next_cell:
                words = "the windows change across the cell boundary"
            lo, hi = sorted(self.bracket)
            how = (f"passed by a natural-parameter step, the event lies in λ ∈ [{lo:.10g}, {hi:.10g}]"
                   if self.passage != "jump" else
                   f"{jump_words(self.jump_energy)}, by a natural-parameter step over [{lo:.10g}, {hi:.10g}]")
            return (f"{words or 'no window changes'} (a non-regular event at λ = {self.located:.10g}: no active "
                    f"set lets every window that changes go the right way; {how})")
        if self.turns_back:
            words += "; λ turns back here"
        for f_open, f_close in self.forks:
            words += (f"; the branch forks here: another active set goes on as well ({window_words(f_open, f_close)}), "
                      "not followed")
        return words

    def to_dict(self) -> dict:
        """Plain values (the journal stores it so)."""
        return {"kind": self.kind, "parameter": float(self.parameter), "error": float(self.error),
                "opened": [[int(k), float(x)] for k, x in self.opened],
                "closed": [[int(k), float(x)] for k, x in self.closed], "passage": self.passage,
                "bracket": [float(b) for b in self.bracket],
                "forks": [[[[int(k), float(x)] for k, x in o], [[int(k), float(x)] for k, x in c]]
                          for o, c in self.forks],
                "turns_back": bool(self.turns_back), "located": self.located, "jump_energy": self.jump_energy,
                "boundary": self.boundary, "reason": self.reason,
                "across": None if self.across is None else self.across.to_dict(), "next_cell": bool(self.next_cell),
                "change": self.change, "P_before": self.P_before, "P_after": self.P_after, "x0": self.x0,
                "coarse": self.coarse, "coarse_per_turn": self.coarse_per_turn, "richardson": self.richardson}

    @classmethod
    def from_dict(cls, d: dict) -> "Event":
        pairs = (lambda v: tuple((int(k), float(x)) for k, x in v))
        return cls(kind=d["kind"], parameter=d["parameter"], error=d["error"], opened=pairs(d["opened"]),
                   closed=pairs(d["closed"]), passage=d["passage"], bracket=tuple(d["bracket"]),
                   forks=tuple((pairs(o), pairs(c)) for o, c in d["forks"]), turns_back=d["turns_back"],
                   located=d["located"], jump_energy=d["jump_energy"], boundary=d["boundary"], reason=d["reason"],
                   across=None if d["across"] is None else cls.from_dict(d["across"]), next_cell=d["next_cell"],
                   change=d.get("change", ""), P_before=d.get("P_before"), P_after=d.get("P_after"), x0=d.get("x0"),
                   coarse=d.get("coarse"), coarse_per_turn=d.get("coarse_per_turn"), richardson=d.get("richardson"))


def l2_norm(x: np.ndarray, u: np.ndarray) -> float:
    """(∫ u² dx)^½ of the P1 interpolant of nodal values `u` on nodes `x`, exactly:
    each cell contributes h (a² + ab + b²)/3 for its end values a, b."""
    x, u = np.asarray(x, float), np.asarray(u, float)
    a, b = u[:-1], u[1:]
    return float(math.sqrt(max(0.0, float(np.sum(np.diff(x) * (a * a + a * b + b * b)) / 3.0))))


def window_words(opened, closed) -> str:
    """``'window 12 (x = 1.1) opens; window 14 (x = 1.2) closes'`` for (index, x) pairs."""
    return "; ".join([f"window {k} (x = {x:.6g}) opens" for k, x in opened] +
                     [f"window {k} (x = {x:.6g}) closes" for k, x in closed])


def jump_words(energy: float) -> str:
    return (f"the branch does not go on past it: a jump onto the KKT point there, energy {energy:+.3g} from the "
            "predictor's")


def changes(at: np.ndarray, windows) -> tuple:
    """(index, start x) of each window, x from the window starts `at`."""
    return tuple((int(k), float(at[k])) for k in windows)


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
    event : Event or None
        A contact event as a record (its fields; `detail` is :meth:`Event.words`); None for folds and
        bifurcations, and for an event read back from a file.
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
    event: Event | None = field(default=None, repr=False)

    def to_dict(self) -> dict:
        """The record without its arrays and its event record, whose words are ``detail`` (for
        ``special_points.json``)."""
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
    notes : tuple of str
        What the user should know of the run beyond its branches: a range clipped where the model
        stops being valid (a(u) ≤ 0 or a value not finite on the start's range of u).
    """

    branches: list
    special_points: list
    mesh: Mesh
    windows: np.ndarray
    param_range: tuple
    options: ContinuationOptions
    seconds: float = 0.0
    resumed: int = 0
    notes: tuple = ()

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
                "tension": col(lambda b, k, p: math.nan if p.tension is None else p.tension),
                "u_l2": col(lambda b, k, p: l2_norm((p.mesh if p.mesh is not None else self.mesh).x, p.u))}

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


# ---- following one direction -------------------------------------------------------------

@dataclass
class Located:
    """A special point before the branches are assembled."""

    type: str
    pt: Pt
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
    event: Event | None = None               # a contact event as a record (detail is its words)


@dataclass
class LastChange:
    """The last change of the active set taken by the walk (a contact event)."""

    step: int                       # the step count when it was taken
    opened: np.ndarray              # windows that opened there
    closed: np.ndarray              # windows that closed there
    point: Pt | None                # the point it was taken at (None: not the walk's current point)


@dataclass
class BranchState:
    """One direction of a branch at the top of an iteration of its walk.

    Attributes
    ----------
    point : Pt
        The last accepted point, with its unit tangent (``point.t``) oriented along the walk.
    ds : float
        The next arclength step.
    points : list
        The accepted points, as (point, kind, index into `specials` or None); ``points[-1][0]``
        is `point`.
    specials : list of Located
    steps, events, attempts : int
        Accepted steps, contact events taken, step attempts.
    last_change : LastChange or None
    """

    point: Pt
    ds: float
    points: list = field(default_factory=list)
    specials: list = field(default_factory=list)
    steps: int = 0
    events: int = 0
    attempts: int = 0
    last_change: LastChange | None = None

    @classmethod
    def start(cls, p0: Pt, ds: float) -> "BranchState":
        return cls(point=p0, ds=ds, points=[(p0, "start", None)])

    @property
    def tangent(self) -> np.ndarray | None:
        return self.point.t

    @property
    def changed_here(self) -> bool:
        """Whether the last change of the active set was taken at the current point."""
        return self.last_change is not None and self.last_change.point is self.point

    def add(self, q: Pt, kind: str, special: Located | None = None) -> None:
        """Record q (and its special point)."""
        if special is not None:
            self.specials.append(special)
        self.points.append((q, kind, len(self.specials) - 1 if special is not None else None))

    def advance(self, q: Pt, change: LastChange | None = None) -> None:
        """q becomes the current point, one accepted step more."""
        self.point, self.last_change = q, change
        self.steps += 1

    def to_json(self) -> dict:
        """The counters, the step and the last change (the point and its tangent are stored with it)."""
        lc = None
        if self.last_change is not None:
            lc = {"steps": int(self.last_change.step), "out": [int(k) for k in self.last_change.opened],
                  "inn": [int(k) for k in self.last_change.closed], "at_p0": self.changed_here}
        return {"ds": float(self.ds), "steps": int(self.steps), "events": int(self.events),
                "attempts": int(self.attempts), "last_change": lc}

    @classmethod
    def from_json(cls, data: dict, points: list, specials: list) -> "BranchState":
        """The state :meth:`to_json` stored with the last of `points`."""
        p0 = points[-1][0]
        lc = data["last_change"]
        last = None if lc is None else LastChange(lc["steps"], np.asarray(lc["out"], int), np.asarray(lc["inn"], int),
                                                  p0 if lc["at_p0"] else None)
        return cls(point=p0, ds=data["ds"], points=points, specials=specials, steps=data["steps"],
                   events=data["events"], attempts=data["attempts"], last_change=last)
