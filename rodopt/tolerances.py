"""Every "in contact", "feasible" and "the same" threshold rodopt uses, in one place, each with its error model.

A :class:`Tolerances` is built from the solver tolerance ``tol``, the nominal mesh
spacing ``h`` and the size of the solution (``u_scale = max(1, max|u|)``,
``zeta_scale = max(1, max|ζ|)``), and is passed through the analysis.  Each
property documents the error it guards against and the measurement behind it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import arguments as arg

__all__ = ["Tolerances"]


@dataclass(frozen=True)
class Tolerances:
    """Thresholds for one solution.

    Parameters
    ----------
    tol : float
        The solver tolerance (IPOPT's ``tol`` and ``constr_viol_tol``).
    h : float
        The nominal mesh spacing 1/per_turn (window length / nodes per window).
    u_scale : float
        max(1, max ``|u|``): windows and multipliers are compared relative to it.
    zeta_scale : float
        max(1, max ``|ζ|``): ζ accumulates O(T) rounding, so recomputed windows are compared
        relative to it.
    """

    tol: float
    h: float
    u_scale: float = 1.0
    zeta_scale: float = 1.0

    def __post_init__(self):
        arg.number(self.tol, "Tolerances", "tol", nonnegative=True)
        arg.number(self.h, "Tolerances", "h", nonnegative=True)
        arg.number(self.u_scale, "Tolerances", "u_scale", positive=True)
        arg.number(self.zeta_scale, "Tolerances", "zeta_scale", positive=True)

    @classmethod
    def for_solution(cls, tol: float, x: np.ndarray, u: np.ndarray, zeta: np.ndarray | None = None,
                     h: float | None = None) -> "Tolerances":
        """The tolerances of a solution (x, u, ζ); `h` defaults to the largest cell."""
        h = float(np.diff(x).max()) if h is None and x.size > 1 else float(h or 0.0)
        return cls(float(tol), h, max(1.0, float(np.abs(u).max())),
                   max(1.0, float(np.abs(zeta).max())) if zeta is not None and zeta.size else 1.0)

    # ---- feasibility -----------------------------------------------------------
    @property
    def feasibility(self) -> float:
        """A window or an integral constraint recomputed from u may miss its bound by this.

        IPOPT holds the scaled violation to ``tol``; the recomputed B = ζ_j − ζ_i carries the
        rounding of a sum over O(T/h) cells, so 10·tol relative to max ``|ζ|`` (floor 1e-12).
        """
        return max(10 * self.tol, 1e-12) * self.zeta_scale

    @property
    def box(self) -> float:
        """A node within this of a box bound of ``solver.bounds`` counts as at the bound."""
        return 1e-8 * self.u_scale

    # ---- contact set from IPOPT's iterate ----------------------------------------
    @property
    def contact(self) -> float:
        """B(u) ≤ this counts as "in contact" at an interior-point solution: √tol · u_scale.

        On the contact set IPOPT keeps B_i λ_i ≈ μ ≤ tol, and most windows of a contact
        interval are degenerate (active with multiplier ≈ 0), so B_i and λ_i both stay near
        √μ there (measured on the simple model, T = 20, tol = 1e-10: max B on the contact
        set 2.6e-6 at 50, 4.2e-7 at 100, 5.2e-7 at 200, 7.4e-7 at 400 per turn).  Off the
        contact set B grows like c d³, so the ends of this raw set are off by
        (√tol / c)^{1/3} (about 0.03 for the simple model); the analysis' atoms place them
        within h.
        """
        return math.sqrt(self.tol) * self.u_scale

    @property
    def contact_mass(self) -> float:
        """A total window multiplier above this means contact: 1e3·tol.

        IPOPT's multipliers of windows that are not in contact are of the order of its final
        barrier parameter (≤ tol) each; the polished ones are exactly zero there.
        """
        return 1e3 * self.tol

    # ---- the polish (exact multipliers on an active set) ---------------------------
    @property
    def polish_violation(self) -> float:
        """A window violated by more than this enters the polish's active set.

        min(10·tol, 1e-3·h³) · u_scale.  Between the atoms of a contact interval the exact
        discrete B_i are tiny but positive; demanding B_i ≥ 0 to rounding closes runs of
        degenerate windows and the active-set steps cycle, so only violations beyond the
        solver's own tolerance count.  Near an atom B grows like the cube of the distance,
        so on fine meshes the B_i between atoms are ~h³: at 800 per turn (h³ = 2e-9) 10·tol
        alone let 58 "atoms" through for the theorem's 34; a thousandth of h³ resolves them.
        """
        return min(10 * self.tol, 1e-3 * self.h ** 3) * self.u_scale

    @property
    def piece_join(self) -> float:
        """Windows with B(u) ≤ this join atoms into one piece of the contact set: max(√tol, h²) · u_scale.

        Between the atoms of one contact interval the continuous B is 0, but the discrete
        one is only O(h³)-small (measured up to 1.8e-5 at 50 per turn with windows of two
        turns, where h³ = 8e-6; 2.6e-6 with windows of one turn), above the interior-point
        noise √tol.  Outside a piece B grows like c d³, so a run overshoots a piece's ends
        by (h²/c)^{1/3}; pieces of the contact set are much farther apart than that.
        """
        return max(math.sqrt(self.tol), self.h ** 2) * self.u_scale

    @staticmethod
    def polish_multiplier(force_scale: float) -> float:
        """A polished multiplier below −this is dropped from the active set: 1e-8 · max(1, max f)."""
        return 1e-8 * max(1.0, force_scale)

    @property
    def polish_exact(self) -> float:
        """The polish (:func:`rodopt.kkt.polish`) accepts a window violated by this: min(0.1·tol, 1e-3·h³) · u_scale.

        Below the solver's own residual (IPOPT ends with f_i B_i ≈ μ ≈ tol/3), so the polished
        KKT point is the better one.  Looser is wrong on long domains: the multipliers of a
        contact interval have modes that barely move B (T = 100, 100 per turn: dropping a
        window of weight 1.8e-3 changes f by 3e-3 along the whole interval and B by 1e-8), so
        :attr:`polish_violation`'s 1e-9 leaves f free at the 3e-4 level, a third of the
        lightest atoms at T = 1000 (1e-3 of the heaviest).  Measured KKT residuals after the
        polish at 100 per turn: 2e-12–1e-11 for T = 20 … 1000 against the solver's
        3e-11–7e-11 (at 400–800 per turn the stationarity of the Newton solves, 3e-11–1.2e-10
        per unit x, is the floor, still below the solver's).  The h³ cap is
        :attr:`polish_violation`'s: B between the atoms is ~h³ on fine meshes.  B itself is
        recomputed to ~1e-15 (max ``|ζ|`` ≈ 1).
        """
        return min(0.1 * self.tol, 1e-3 * self.h ** 3) * self.u_scale

    def polish_exact_multiplier(self, force_scale: float) -> float:
        """The polish accepts a multiplier negative by this: 0.1·tol · max(1, max f).

        The same margin below the solver's residual as :attr:`polish_exact`, for the dual
        side; the Newton solves on an active set end at stationarity ~2e-12.
        """
        return 0.1 * self.tol * max(1.0, force_scale)

    @property
    def polished_contact(self) -> float:
        """B(u) ≤ this counts as closed at the polished point: 100·tol · u_scale.

        There B is ±10·tol on the contact set instead of ≈ √μ, so the ends are placed within
        (100 tol / c)^{1/3} (B ≈ c d³ outside).
        """
        return 100 * self.tol * self.u_scale

    # ---- the certificate of a given solution (u and its own multipliers) ----------
    def multiplier_sign(self, force_scale: float) -> float:
        """An inequality multiplier may be negative by this: 10·tol · max(1, max ``|f|``).

        IPOPT keeps its multipliers strictly positive; the exact solution's are ≥ 0 by
        construction; so this only absorbs rounding.
        """
        return 10 * self.tol * max(1.0, force_scale)

    def complementarity(self, force_scale: float) -> float:
        """max ``|f_i B_i|`` may reach this: 100·tol · max(1, max ``|f|``).

        An interior-point solution keeps f_i B_i ≈ μ ≤ tol on every nearly active window
        (IPOPT scales its complementarity test by up to 100).
        """
        return 100 * self.tol * max(1.0, force_scale)

    def stationarity(self, force_scale: float) -> float:
        """The discrete Euler–Lagrange residual per unit x may reach this: 100·tol/h · max(1, max ``|f|``).

        IPOPT holds the gradient of the Lagrangian (per node) to tol, scaled by up to 100;
        rodopt's residual is per unit x, i.e. divided by the cell length h.
        """
        return 100 * self.tol / self.h * max(1.0, force_scale) if self.h > 0 else math.inf

    @property
    def polish_distance(self) -> float:
        """The polished KKT point may differ from the given u by this: ½·√tol/h · u_scale.

        The polish replaces the interior-point iterate (B_i λ_i ≈ μ) by the exact discrete
        KKT point on its active set.  The iterate's nearly degenerate windows carry
        B_i ≈ √μ, a perturbation that can alternate from cell to cell, so u moves by
        O(√μ/h).  Measured (tol = 1e-10, the largest on the table of benchmarks/
        certificate_cases.py, the rod coil): 3.3e-5, 4.9e-5, 6.3e-5 at 50, 100, 200 per turn,
        against 1e-4, 5e-4, 1e-3 here.  A u bent by 0.1 (a planted error) is off by 0.1.
        """
        return 0.5 * math.sqrt(self.tol) / self.h * self.u_scale if self.h > 0 else math.inf

    # ---- the theorem's checks: discretization error at this h ---------------------
    def atom_weight(self, gap: float) -> float:
        """An atom's weight (relative to g1) and the values of g may be off by h + (h/gap)².

        `gap` is the distance between neighbouring atoms of the piece (min(p, 1 − p)·w on a
        contact interval).  First order in h with constant ≤ 0.77 on every case of
        benchmarks/certificate_cases.py at 50–200 per turn where neighbours are ≥ 0.3 w
        apart; two atoms `gap` apart are told apart only to (h/gap)²: unequal ends 1 and 0.2
        at T = 6 (p = 0.07) had 2.09e-2 at 100 per turn and 3.4e-3 at 200, against
        h + (h/gap)² = 3.0e-2 and 1.0e-2.
        """
        return self.h + (self.h / gap) ** 2 if gap > 0 else math.inf

    # ---- grouping in x ----------------------------------------------------------
    @property
    def point_extent(self) -> float:
        """A run of closed windows at most this long (2.5 h: two or three windows) is a point, not an interval."""
        return 2.5 * self.h

    @property
    def length_resolution(self) -> float:
        """Lengths are known to h/2: a contact interval shorter than this is a point, and one
        within this of an integer length is the theorem's integer case.

        The ends are known to about h (atoms sit between nodes), so a finer test would
        decide the case by discretization noise.
        """
        return 0.5 * self.h

    @property
    def run_gap(self) -> float:
        """Windows at most this far apart (1.5 h) are one run of a contact set.

        Consecutive windows of one node family are h apart; on a two-family mesh a node of
        the other family can sit between them, never two.
        """
        return 1.5 * self.h
