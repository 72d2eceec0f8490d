"""The plane of problems (λ, μ): the families along λ at each μ, the exact KKT point at (λ, μ), and the
contact structure of a point."""

from __future__ import annotations

import numpy as np

from ..analysis import measure
from ..continuation import ContinuationOptions
from ..continuation.families import Family, check_problem
from ..continuation.options import STRONG
from ..continuation.step import Continuer, settle
from ..kkt import energy_derivatives
from ..mesh import primitive
from ..solution import Result, Solution
from ..solve import SolverOptions, solve_problem
from ..tolerances import Tolerances
from ..transcribe import Problem


# ---- the plane of problems ------------------------------------------------------------

class Plane:
    """problem_at2 with a cache, the mesh data of continuation's family, and G, K at (λ, μ)."""

    def __init__(self, problem_at2, lam0: float, mu0: float, copt: ContinuationOptions):
        self.at2, self.copt = problem_at2, copt
        self.fam = Family(lambda lam: problem_at2(lam, mu0), lam0, copt)
        self.cache: dict = {}
        self.families: dict = {}

    def problem(self, lam: float, mu: float) -> Problem:
        key = (float(lam), float(mu))
        p = self.cache.get(key)
        if p is None:
            p = self.at2(*key)
            check_problem(p, self.fam.ref)
            if len(self.cache) > 64:
                self.cache.clear()
            self.cache[key] = p
        return p

    def family(self, mu: float, lam: float) -> Continuer:
        """The one-parameter family at μ (for solves at fixed μ), built at a valid λ."""
        key = float(mu)
        c = self.families.get(key)
        if c is None:
            if len(self.families) > 16:
                self.families.clear()
            c = self.families[key] = Continuer(Family(lambda lam_, key=key: self.problem(lam_, key), lam,
                                                        self.copt))
        return c

    def full_u(self, v, lam, mu) -> np.ndarray:
        p = self.problem(lam, mu)
        return np.concatenate([[p.u_left], v, [p.u_right]])

    def eval(self, y, lam, mu, A):
        """(G, F_h, ∇F_h, Hessian, u) at y = (v, f_A), λ, μ."""
        n = self.fam.n
        p = self.problem(lam, mu)
        u = np.concatenate([[p.u_left], y[:n], [p.u_right]])
        e, g, H = energy_derivatives(p, u)
        WA, WfA, _ = self.fam.rows(A)
        return np.concatenate([g[1:-1] - WfA.T @ y[n:], WA @ u]), e, g, H, u

    def steps(self, lam, mu) -> tuple[float, float]:
        d = self.copt.fd_step
        return d * max(1.0, abs(lam)), d * max(1.0, abs(mu))

    def tols(self, u) -> Tolerances:
        x = self.fam.x
        return Tolerances.for_solution(self.copt.tol, x, u, primitive(x, u), h=self.fam.mesh.h)

    def violations(self, u, f_all, A, skip=()) -> tuple[np.ndarray, np.ndarray]:
        """(windows of A with a negative multiplier, windows outside A with B < 0), `skip` excepted."""
        fam = self.fam
        if fam.kind != ">=" or fam.M == 0:
            return np.zeros(0, int), np.zeros(0, int)
        t = self.tols(u)
        B = fam.W @ u
        inA = np.zeros(fam.M, bool)
        inA[A] = True
        ok = np.ones(fam.M, bool)
        ok[list(skip)] = False
        drop = np.flatnonzero(inA & ok & (f_all < -t.multiplier_sign(float(np.abs(f_all).max()))))
        enter = np.flatnonzero(~inA & ok & (B < -t.feasibility))
        return drop, enter


def strong_weak(plane: Plane, u, f, active) -> tuple[np.ndarray, np.ndarray]:
    """The strongly and weakly active windows of a KKT point (the rule of continuation's stability)."""
    fam = plane.fam
    if fam.kind == "=":
        return np.arange(fam.M), np.zeros(0, int)
    if fam.M == 0:
        return np.zeros(0, int), np.zeros(0, int)
    t = plane.tols(u)
    fmax = float(np.abs(f).max())
    eps_f = max(t.multiplier_sign(fmax), STRONG * fmax)
    B = fam.W @ u
    strong = active & (f > eps_f)
    weak = ~strong & ((active & (np.abs(f) <= eps_f)) | (~active & (np.abs(B) <= t.feasibility)))
    return np.flatnonzero(strong), np.flatnonzero(weak)


def structure_label(case: str, P) -> str:
    return f"interval P={P}" if case == "interval" else case


def contact_structure(problem: Problem, u: np.ndarray, force: np.ndarray, tol: float = 1e-10) -> tuple[str, int]:
    """(case, P) of a KKT point: ``('none', 0)``, ``('point', 0)``, ``('interval', P)``, or ``('pieces', k)``.

    The contact force is measured by :func:`rodopt.analysis.measure` from the exact multipliers
    (no polish): its atoms grouped into the connected pieces of the contact set, each a single
    point (an extent within the length resolution, a few h) or an interval with the P of the
    theorem (an integer length counts as an interval).

    Parameters
    ----------
    problem : Problem
    u : ndarray (N,)
    force : ndarray (M,)
        Exact window multipliers (zero off the active set).
    tol : float
        The tolerance the point was solved to.

    Returns
    -------
    (str, int)
    """
    x, pairs = problem.mesh.x, problem.windows
    u = np.asarray(u, float)
    if problem.window_constraint is None or pairs.shape[0] == 0 or problem.kind != ">=":
        return ("none", 0)
    zeta = primitive(x, u)
    sol = Solution(x=x, u=u, zeta=zeta, window_start=x[pairs[:, 0]], window_end=x[pairs[:, 1]],
                   B=zeta[pairs[:, 1]] - zeta[pairs[:, 0]], force=np.asarray(force, float), energy=0.0,
                   result=Result.SUCCESS, status="", iterations=0, build_seconds=0.0, solve_seconds=0.0, tol=tol,
                   per_turn=problem.mesh.per_turn, method="continuation")
    an = measure(problem, sol, polish_multipliers=False)
    if not an.pieces:
        return ("none", 0)
    if len(an.pieces) > 1:
        return ("pieces", len(an.pieces))
    pr = an.pieces[0].prediction
    return ("point", 0) if pr.case == "point" else ("interval", int(pr.P))


def kkt_point(plane: Plane, lam, mu, guess, solver=None):
    """The exact KKT point at (λ, μ) by the active-set Newton from guess (u, f); IPOPT if that fails."""
    c = plane.family(mu, lam)
    try:
        p = settle(c, float(lam), np.asarray(guess[0], float).copy(), np.asarray(guess[1], float))
        return p.u, p.f_all(plane.fam.M), float(p.e)
    except RuntimeError:
        pass
    sol = solve_problem(plane.problem(lam, mu), solver or SolverOptions(tol=plane.copt.tol))
    if not sol.success:
        raise RuntimeError(f"no KKT point at λ = {lam:g}, μ = {mu:g} ({sol.status})")
    p = settle(c, float(lam), sol.u.copy(), sol.force)
    return p.u, p.f_all(plane.fam.M), float(p.e)
