"""The public entry points: solve, analyze, crosscheck, run.

- :func:`solve` — a Problem or a configuration → :class:`~rodopt.solution.Solution`;
- :func:`analyze` — measure the contact force, compare it with the theorem, diagnose
  (what ``rodopt solve`` and ``rodopt check`` run after solving);
- :func:`crosscheck` — solve the structured BVP from a solution and compare (``rodopt verify``);
- :func:`run` — a configuration → solve, analyze, write ``solution.nc`` and ``summary.json``.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import scipy.sparse.linalg as spla

from ._version import versions
from .analysis import Analysis, certify, compare_with_theorem, measure, theory_reasons
from .build import build, build_problem
from .bvp import solve_structured
from .config import Config, ConfigError
from .diagnostics import diagnose
from .io import write_results
from .corrector import correct, default_method
from .kkt import KKTPoint, energy_derivatives, kkt_residual
from .methods import Direct, Method
from .mesh import window_integrals
from .solution import Solution
from .solve import SolverOptions, solve_problem
from .thickness import THIN_THEOREM_NOT_APPLICABLE, ThicknessContinuation, analyze_thickness
from .transcribe import Problem

__all__ = ["solve", "analyze", "crosscheck", "run", "check", "verify", "as_config"]


def as_config(obj) -> Config:
    """A :class:`Config` from a Config, a dict or a YAML path."""
    if isinstance(obj, Config):
        return obj
    if isinstance(obj, dict):
        return Config.from_dict(obj)
    if isinstance(obj, (str, Path)):
        return Config.from_yaml(obj)
    raise TypeError(f"expected a Problem, Config, dict or YAML path, got {type(obj).__name__}")


def solve(problem, method: Method | None = None, options: SolverOptions | None = None) -> Solution:
    """Solve Problem (A).

    Parameters
    ----------
    problem : Problem, Config, dict or path
        A ready :class:`Problem`, or a configuration (object, dict or YAML file).
    method : Method, optional
        How to solve it (:mod:`rodopt.methods`); a configuration's own by default,
        :func:`rodopt.corrector.default_method` for a Problem (:class:`~rodopt.corrector.FromCoarse`
        for a convex quadratic one up to 25 000 nodes, :class:`~rodopt.methods.Direct` otherwise).  ``solve(problem, SolverOptions(...))``
        is read as the options.
    options : SolverOptions, optional
        IPOPT controls; a configuration's own by default.

    Returns
    -------
    Solution
        Check ``solution.success``; ``solution.message`` says what to try otherwise.

    Examples
    --------
    >>> sol = solve({"domain": {"T": 6}, "mesh": {"per_turn": 20}})
    >>> sol.success, round(sol.energy, 3)
    (True, 4.921)
    """
    if isinstance(method, SolverOptions) and options is None:
        method, options = None, method
    if isinstance(problem, Problem):
        default = ThicknessContinuation() if problem.constraint("thickness") is not None else \
            default_method(problem)
        return replace((method or default).solve(problem, options), versions=versions())
    cfg = as_config(problem)
    setup = build(cfg)
    return _solve(cfg, setup.problem, method or setup.method, options or setup.options)


def _solve(cfg: Config, problem: Problem, method: Method, options: SolverOptions) -> Solution:
    # The configuration was validated whole by `build`: an exception from here on is not
    # a configuration error (the CLI reports it as an internal error).
    return replace(method.solve(problem, options), config=cfg.to_dict(), versions=versions())


def _problem_of(sol: Solution, problem: Problem | None) -> Problem:
    if problem is None:
        if not sol.config:
            raise ConfigError("analyze: this solution carries no config (solved from a Problem); pass the problem")
        problem = build_problem(Config.from_dict(sol.config))
    if problem.mesh.n != sol.x.size:
        raise ConfigError("solution.nc: its nodes do not match the mesh of its stored config")
    return problem


def unconstrained_min_window(problem: Problem, sol: Solution) -> float | None:
    """Most negative window B(u) of the unconstrained minimizer (for Corollary `cor:contact`).

    Solved only when `sol` is in contact and the problem is convex (only then is the
    unconstrained minimizer unique, so that it must violate a window); None otherwise or
    when that solve fails.
    """
    if not (problem.constrained and problem.convex and sol.force.size and sol.force.max() > 0):
        return None
    free = problem.unconstrained()
    u = _quadratic_minimizer(free, sol.u) if getattr(problem.model, "quadratic", False) else None
    if u is not None:
        return float(window_integrals(free.mesh.x, u, problem.mesh.pairs).min())
    s = solve_problem(free, SolverOptions(tol=sol.tol, max_iter=500))
    return float(window_integrals(s.x, s.u, problem.mesh.pairs, s.zeta).min()) if s.success else None


def _quadratic_minimizer(problem: Problem, u0: np.ndarray) -> np.ndarray | None:
    """The minimizer of a quadratic energy with only the end values fixed: one sparse solve.

    None when the problem has other constraints or bounds that bind, or when the Newton step
    does not zero the gradient (a model flagged quadratic that is not), so that the caller
    falls back to IPOPT.  A sweep point of the simple model: 1 ms against 65 ms for IPOPT.
    """
    if problem.constraints or problem.symmetric:
        return None
    _, g, H = energy_derivatives(problem, u0)
    u = np.asarray(u0, float).copy()
    u[0], u[-1] = problem.u_left, problem.u_right
    g = g + H @ (u - u0)
    inner = slice(1, problem.mesh.n - 1)
    try:
        u[inner] -= spla.spsolve(H[inner, inner].tocsc(), g[inner])
    except (RuntimeError, ValueError):
        return None
    lo, hi = problem.bounds
    if not np.all(np.isfinite(u)) or np.any(u <= lo) or np.any(u >= hi):
        return None
    grad = energy_derivatives(problem, u)[1][inner]
    return u if float(np.abs(grad).max()) <= 1e-9 * max(1.0, float(np.abs(g).max())) else None


def measure_contact(problem: Problem, sol: Solution, polish_multipliers: bool = True) -> Analysis:
    """:func:`rodopt.analysis.measure`, with the active-set corrector where the polish does not settle.

    The polish's active-set rounds can cycle near a change of the contact structure
    (T = 38.625 at 100 per turn, one cell from a P change: 60 rounds of 400–600 windows in
    and out, every atom lost).  The corrector (:func:`rodopt.corrector.correct`) started
    from `sol` itself finds the exact KKT point there in 3 linear solves; it is taken as the
    polished point when it is certified (:func:`~rodopt.corrector.correct` returns only
    certified points).
    """
    an = measure(problem, sol, polish_multipliers)
    if an.kkt.converged or problem.kind != ">=" or not polish_multipliers or not sol.force.size:
        return an
    c, _ = correct(problem, sol, SolverOptions(tol=sol.tol))
    if c is None:
        return an
    # certified by the corrector at the solver's tolerance (its residual can exceed the interior
    # point's by a sub-tolerance negative multiplier: 4.5e-10 against 2.3e-11 at T = 38.625)
    kkt = KKTPoint(c.u, c.force, c.force > 0, an.kkt.residual_before, kkt_residual(problem, c.u, c.force),
                   True, c.iterations,
                   an.kkt.active_set_changes)
    return measure(problem, sol, kkt=kkt)


def analyze(sol: Solution, problem: Problem | None = None, refine: bool | None = None,
            unconstrained: bool = True, diagnostics: bool = True) -> Analysis:
    """Measure the contact force of `sol`, compare it with the theorem, and diagnose it.

    Parameters
    ----------
    sol : Solution
    problem : Problem, optional
        Default: rebuilt from ``sol.config`` (as stored in solution.nc).
    refine : bool, optional
        Re-solve on a 2× finer mesh for the degeneracy check (default:
        ``solver.refine_check`` of the stored config).
    unconstrained : bool
        Also solve the problem without windows, for Corollary `cor:contact` (when `sol`
        is in contact); False skips it.
    diagnostics : bool
        Also run :func:`rodopt.diagnostics.diagnose` (escapes, box, refinement, the
        second-order check).  False leaves ``diagnostics`` None and the certificate's
        second-order check "not computed" (a sweep of a convex model: a KKT point of a convex
        problem is its global minimizer).

    Returns
    -------
    Analysis
        With ``theory`` (the checks) and ``diagnostics`` filled in.
    """
    problem = _problem_of(sol, problem)
    solver = sol.config.get("solver", {})
    if problem.constraint("thickness") is not None:
        # the thin-rod theorem and its certificate are about B(u) ≥ 0 alone; a thick rod is
        # measured by its own pairwise report
        an = measure(problem, sol, polish_multipliers=False)
        return replace(an, theory={}, theory_reasons=[THIN_THEOREM_NOT_APPLICABLE],
                       diagnostics=diagnose(problem, sol), thickness=analyze_thickness(problem, sol))
    # with a length or shortening constraint the KKT point is one of Problem (A) with
    # the tension on b (Problem.effective): the contact analysis runs on that problem
    eff = problem.effective(sol.constraints)
    an = measure_contact(eff, sol, polish_multipliers=sol.method != "exact")
    B_free = unconstrained_min_window(problem, sol) if unconstrained else None
    refine = bool(solver.get("refine_check", False)) if refine is None else refine
    diag = diagnose(problem, sol, an, refine=refine, options=SolverOptions(tol=sol.tol)) if diagnostics else None
    an = replace(an, theory=compare_with_theorem(eff, an, B_free), theory_reasons=theory_reasons(eff, an),
                 diagnostics=diag)
    return replace(an, certificate=certify(eff, sol, an))


def crosscheck(sol: Solution, problem: Problem | None = None) -> dict:
    """Solve the structured BVP (:mod:`rodopt.bvp`) from a direct solution and compare the two.

    Tolerances scale with the mesh spacing h: max ``|u_direct − u_bvp|`` ≤ h, ``|ΔF|`` ≤ h²,
    ``|Δx0|`` ≤ h/10, ``|ΔG|`` ≤ h (measured at 100 per turn: 7e-6–9e-5, 6e-6–2e-5, 4e-6–4e-5 and
    ≤ 1e-6 on the simple model at T = 4.91635 and 20 and the rod coil).

    Raises
    ------
    ConfigError
        When the solution has no contact interval of positive length.
    """
    problem = _problem_of(sol, problem)
    an = analyze(sol, problem)
    if not np.isfinite(an.x0) or an.x1 - an.x0 <= an.tolerances.length_resolution:
        raise ConfigError("verify: the structured BVP needs a contact interval of positive length; "
                          f"this solution has {'no contact' if not np.isfinite(an.x0) else 'a single contact point'}")
    b = solve_structured(problem.model, problem.mesh.T, problem.u_left, problem.u_right, an.x0, an.G,
                         sol.x, an.kkt.u)
    h = problem.mesh.h
    order = np.argsort(b.x, kind="stable")
    du = float(np.abs(np.interp(sol.x, b.x[order], b.u[order]) - an.kkt.u).max())
    diffs = {"max_abs_u_difference": du, "energy_difference": b.energy - sol.energy,
             "x0_difference": b.x0 - an.x0, "G_difference": b.G - an.G}
    tols = {"max_abs_u_difference": h, "energy_difference": h * h, "x0_difference": h / 10, "G_difference": h}
    agree = all(abs(diffs[k]) <= tols[k] for k in diffs)
    return {**diffs, "tolerances": tols, "success": bool(b.success and agree), "bvp_success": b.success,
            "bvp_message": b.message, "bvp": {"x0": b.x0, "G": b.G, "energy": b.energy, "P": b.P, "p": b.p},
            "direct": {"x0": an.x0, "G": an.G, "energy": sol.energy}}


#: The first round's names of :func:`analyze` and :func:`crosscheck`.
check = analyze
verify = crosscheck


def run(cfg: Config, out_dir: str | Path) -> tuple[Solution, Analysis | None]:
    """Solve `cfg`, analyse the contact force, write ``solution.nc`` and ``summary.json``.

    Bad configurations raise :class:`ConfigError` before anything is written.
    A failed solve still writes both files, with ``success: false``, its diagnostics
    and no analysis.
    """
    setup = build(cfg)
    sol = _solve(cfg, setup.problem, setup.method, setup.options)
    an = analyze(sol, setup.problem) if sol.success else None
    write_results(out_dir, sol, an, None if an is not None else diagnose(setup.problem, sol))
    return sol, an
