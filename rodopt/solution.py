"""The records of a solve: the :class:`Result` enum with its advice, and the frozen :class:`Solution`.

Records are typed data; JSON appears only at the edge (:mod:`rodopt.io` writes and
reads every file).
"""

from __future__ import annotations

import enum
from dataclasses import asdict, dataclass, field

import numpy as np

from .contact import contact_intervals
from .tolerances import Tolerances

__all__ = ["Result", "SolvePath", "Solution", "HomotopyStep", "HomotopyPath", "Minimum", "MultistartRecord", "IPOPT_STATUS"]


class Result(enum.Enum):
    """Outcome of a solve.  ``message`` says what happened and what to try."""

    SUCCESS = "success"
    ACCEPTABLE = "acceptable"
    MAX_ITER = "max_iter"
    INFEASIBLE = "infeasible"
    RESTORATION_FAILED = "restoration_failed"
    INVALID_NUMBER = "invalid_number"
    DIVERGING = "diverging"
    FEASIBILITY_CHECK_FAILED = "feasibility_check_failed"
    ERROR = "error"

    @property
    def message(self) -> str:
        return _MESSAGES[self]

    @property
    def ok(self) -> bool:
        return self is Result.SUCCESS


_MESSAGES = {
    Result.SUCCESS: "Solved: IPOPT converged and the recomputed windows and ζ recursion are feasible.",
    Result.ACCEPTABLE: "IPOPT stopped at its 'acceptable' level, not at solver.tol; raise solver.max_iter "
                       "or restart from this solution (solver.initial_guess: DIR/solution.nc).",
    Result.MAX_ITER: "Maximum number of iterations reached; raise solver.max_iter, restart from this "
                     "iterate (solver.initial_guess: DIR/solution.nc), or solve on a coarser mesh first.",
    Result.INFEASIBLE: "IPOPT found the constraints locally infeasible; check solver.bounds, the end "
                       "values and constraint.length / constraint.shortening: every window needs "
                       "∫u ≥ 0 over one turn.",
    Result.RESTORATION_FAILED: "IPOPT's restoration phase failed; try another initial guess or "
                               "solver.ipopt: {mu_strategy: adaptive}.",
    Result.INVALID_NUMBER: "a(u) or b(u) returned NaN or inf at an iterate; add solver.bounds that keep u "
                           "inside the model's domain.",
    Result.DIVERGING: "The iterates ran away (|u| or −F grew without bound): the energy may be unbounded "
                      "below (b(u) → −∞) or the model not coercive (the rod model's a(u) → 0 as "
                      "|u| → ∞); add solver.bounds or constraint.length.",
    Result.FEASIBILITY_CHECK_FAILED: "IPOPT reported convergence, but the windows B(u) recomputed from u "
                                     "violate the constraint beyond tolerance; tighten solver.tol.",
    Result.ERROR: "IPOPT stopped with an error status (see status); try another initial guess or "
                  "a coarser mesh.",
}

#: IPOPT return_status -> Result (anything not listed is Result.ERROR)
IPOPT_STATUS = {
    "Solve_Succeeded": Result.SUCCESS,
    "Solved_To_Acceptable_Level": Result.ACCEPTABLE,
    "Maximum_Iterations_Exceeded": Result.MAX_ITER,
    "Maximum_CpuTime_Exceeded": Result.MAX_ITER,
    "Maximum_WallTime_Exceeded": Result.MAX_ITER,
    "Infeasible_Problem_Detected": Result.INFEASIBLE,
    "Restoration_Failed": Result.RESTORATION_FAILED,
    "Invalid_Number_Detected": Result.INVALID_NUMBER,
    "Diverging_Iterates": Result.DIVERGING,
}

class SolvePath(enum.Enum):
    """How a :class:`Solution`'s point was reached: what later stages may rely on, typed.

    ``Solution.method`` names the method (a free string, kept in every file); the path says
    which kind of solver produced the point, so that no stage keys its behaviour on a name.

    IPOPT
        An interior-point solve (:class:`~rodopt.methods.Direct`, ``Warm``, ``Homotopy``, …),
        also the warm fallback of a chain that was not the corrector's.
    CORRECTOR
        The active-set corrector's certified point (:func:`rodopt.corrector.correct`), from a
        previous point or from a coarse mesh: its multipliers solve the discrete KKT system
        on their active set exactly.
    CORRECTOR_IPOPT
        The corrector could not take the step; IPOPT started warm from the mapped previous point.
    COLD
        A warm route (corrector, then IPOPT) failed and the cold method solved from scratch.
    CLOSED_FORM
        The exact continuum minimizer sampled at the nodes (:class:`~rodopt.methods.Exact`):
        not a discrete solution.
    """

    IPOPT = "ipopt"
    CORRECTOR = "corrector"
    CORRECTOR_IPOPT = "corrector→ipopt"
    COLD = "cold"
    CLOSED_FORM = "closed-form"

    @classmethod
    def of_file(cls, value: str | None, method: str) -> "SolvePath":
        """The path a file records, or for a file written before the path was (``method`` only) the one
        its method name implies: the one place a method string is read, for older files."""
        if value:
            return cls(value)
        if method == "exact":
            return cls.CLOSED_FORM
        if method.endswith("→cold"):
            return cls.COLD
        if method.endswith("→ipopt"):
            return cls.CORRECTOR_IPOPT
        if method in ("corrector", "coarse→corrector"):
            return cls.CORRECTOR
        return cls.IPOPT


@dataclass(frozen=True)
class HomotopyStep:
    """One step s of a homotopy from the simple model: what the solve at a_s, b_s gave."""

    s: float
    energy: float
    iterations: int
    success: bool
    contact: bool
    contact_mass: float
    u_max_abs: float


@dataclass(frozen=True)
class HomotopyPath:
    """How a :class:`~rodopt.methods.Homotopy` start went: its steps and where contact was lost."""

    steps: int
    path: list
    contact_lost_at: float | None
    iterations: int
    kind: str = "homotopy"

    def to_dict(self) -> dict:
        return {"kind": self.kind, "steps": self.steps, "path": [asdict(p) for p in self.path],
                "contact_lost_at": self.contact_lost_at, "iterations": self.iterations}


@dataclass(frozen=True)
class Minimum:
    """A distinct end state of a multistart (same energy to 1e-6 relative and same atoms = same minimum)."""

    energy: float
    success: bool
    u_min: float
    u_max: float
    u_max_abs: float
    atoms: int | None
    degenerate: bool
    reasons: list
    min_reduced_hessian_eig: float | None
    local_min: bool | None
    iterations: int
    starts: list


@dataclass(frozen=True)
class MultistartRecord:
    """The end states a :class:`~rodopt.methods.Multistart` found, best first; ``chosen`` indexes the returned one."""

    starts: int
    seed: int
    chosen: int
    minima: list

    def to_dict(self) -> dict:
        return {"starts": self.starts, "seed": self.seed, "chosen": self.chosen,
                "minima": [asdict(m) for m in self.minima]}


@dataclass(frozen=True, eq=False)
class Solution:
    """A discrete solution of Problem (A) and how it was obtained.

    Attributes
    ----------
    x, u, zeta : ndarray, shape (N,)
        Nodes, nodal values, and ζ = ∫_0^x u.
    window_start, window_end : ndarray, shape (M,)
        Window ends; ``B = zeta[j] - zeta[i]``.
    B : ndarray, shape (M,)
        Window integrals recomputed from u.
    force : ndarray, shape (M,)
        The window constraint's multipliers as weights of a discrete measure (≥ 0 for
        ``>=`` windows; signed for ``=``).  ``force.sum()`` approximates the total mass of f.
    energy : float
        Discrete energy F_h(u) (the exact F for :class:`~rodopt.methods.Exact`).
    result : Result
    status : str
        IPOPT's return_status (or the method's own).
    iterations : int
    build_seconds, solve_seconds : float
    tol : float
        Solver tolerance used (sets the tolerances of the analysis).
    per_turn : int
        Mesh resolution, nodes per unit of x.
    config : dict
        The resolved configuration (JSON-able), empty when solved from a Problem.
    versions : dict
    constraints : dict
        Reports of the other constraints by name, e.g. ``{'length': {'value', 'achieved', 'tension'}}``.
    start : HomotopyPath or None
        The path of a homotopy start.
    multistart : MultistartRecord or None
        The minima of a multistart.
    method : str
        The method that produced it (``direct``, ``warm``, ``homotopy``, ``multistart``, ``exact``,
        ``corrector→ipopt``, …): a name for people and files; no stage reads it.
    saddle : dict or None
        When ``rodopt solve`` (:func:`rodopt.api.run`) found a proven saddle and left it: the
        saddle's energy, eigenvalue and Morse index, the steps u ± εv tried and whether the
        minimizer reached is this solution (``escaped``).
    path : SolvePath
        The kind of solver that produced the point (:class:`SolvePath`).
    exact_multipliers : bool
        ``force`` holds the discrete problem's exact window multipliers (solved on their active
        set and certified, as the corrector's are): the analysis takes them as they are instead
        of polishing them.
    declined : dict
        The methods that refused this problem on the way, by name, with the reason their
        ``accepts`` gave (``{'corrector': "the corrector handles Problem (A) with '>=' windows and
        no other constraint (got length)"}``): the solution is the fallback's.
    """

    x: np.ndarray
    u: np.ndarray
    zeta: np.ndarray
    window_start: np.ndarray
    window_end: np.ndarray
    B: np.ndarray
    force: np.ndarray
    energy: float
    result: Result
    status: str
    iterations: int
    build_seconds: float
    solve_seconds: float
    tol: float = 1e-10
    per_turn: int = 0
    config: dict = field(default_factory=dict)
    versions: dict = field(default_factory=dict)
    constraints: dict = field(default_factory=dict)
    start: HomotopyPath | None = None
    multistart: MultistartRecord | None = None
    method: str = "direct"
    saddle: dict | None = None
    path: SolvePath = SolvePath.IPOPT
    exact_multipliers: bool = False
    declined: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.result.ok

    @property
    def message(self) -> str:
        return self.result.message

    @property
    def discrete(self) -> bool:
        """A solution of the discrete problem (False for the sampled continuum minimizer of ``Exact``)."""
        return self.path is not SolvePath.CLOSED_FORM

    @property
    def T(self) -> float:
        return float(self.x[-1])

    @property
    def tolerances(self) -> Tolerances:
        """The :class:`~rodopt.tolerances.Tolerances` of this solution."""
        return Tolerances.for_solution(self.tol, self.x, self.u, self.zeta,
                                       h=1.0 / self.per_turn if self.per_turn else None)

    @property
    def contact_tolerance(self) -> float:
        """Threshold on B(u) below which a window counts as in contact at IPOPT's iterate."""
        return self.tolerances.contact

    def raw_contact_intervals(self, tol: float | None = None) -> list[list[float]]:
        """IPOPT's raw contact set: maximal runs of windows with B(u) ≤ tol, as [first, last start].

        The default tolerance is :attr:`contact_tolerance` (√tol · max(1, max|u|)); the
        ends are off by about (√tol / c)^{1/3}.  The analysis places them from the atoms.
        """
        tol = self.contact_tolerance if tol is None else tol
        return contact_intervals(self.window_start, self.B, 1.5 * float(np.diff(self.x).max()), tol)

    # the name the first round used
    contact_intervals = raw_contact_intervals

    @property
    def info(self) -> dict:
        """The records beside the arrays as JSON (``constraint``, ``start``, ``multistart``, ``saddle``,
        ``declined``), as files store them."""
        out = {}
        if self.constraints:
            out["constraint"] = self.constraints
        if self.start is not None:
            out["start"] = self.start.to_dict()
        if self.multistart is not None:
            out["multistart"] = self.multistart.to_dict()
        if self.saddle is not None:
            out["saddle"] = self.saddle
        if self.declined:
            out["declined"] = self.declined
        return out
