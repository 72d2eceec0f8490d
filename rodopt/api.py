"""The public entry points: solve, analyze, crosscheck, run.

- :func:`solve` — a Problem or a configuration → :class:`~rodopt.solution.Solution`;
- :func:`analyze` — measure the contact force, compare it with the theorem, diagnose
  (what ``rodopt solve`` and ``rodopt check`` run after solving);
- :func:`crosscheck` — solve the structured BVP from a solution and compare (``rodopt verify``);
- :func:`run` — a configuration → solve, analyze, write ``solution.nc`` and ``summary.json``;
- :func:`continue_branch` — a configuration continued in one of its keys → branches, special
  points, stability (``rodopt continue``; ``branches.csv``, ``special_points.json``, …);
- :func:`trace_event` — where an event (onset, fold, …) happens in the plane of two keys
  (``rodopt continue --event``; ``curve.csv``, ``curve.json``).

The last two, with their run folders, live in :mod:`rodopt.runs`, above this module (they solve
and analyze through it); their names are forwarded here, looked up when first used (PEP 562), so
``rodopt.api.continue_branch`` keeps working without this module importing the runs.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import scipy.sparse.linalg as spla

from . import arguments as arg
from ._version import versions
from .analysis import (Analysis, certify, compare_with_theorem, exact_pieces, exact_structure, measure,
                       theory_reasons)
from .build import as_config, build, build_problem, solve_config
from .bvp import solve_structured
from .config import Config, ConfigError
from .console import checkpoint
from .diagnostics import diagnose
from .fitted_report import fitted_contact
from .io import write_results
from .corrector import correct, default_method
from .kkt import KKTPoint, energy_derivatives, kkt_residual
from .methods import Direct, Method
from .mesh import window_integrals
from .solution import Solution
from .solve import SolverOptions, solve_problem
from .thickness import THIN_THEOREM_NOT_APPLICABLE, ThicknessContinuation, analyze_thickness
from .transcribe import Problem

__all__ = ["solve", "analyze", "crosscheck", "run", "leave_saddle", "check", "verify", "as_config", "continue_branch",
           "ContinuationRun", "ContinuationStartError", "trace_event", "TraceRun", "TraceError", "TRACE_EVENTS"]


def solve(problem, method: Method | None = None, options: SolverOptions | None = None) -> Solution:
    """Solve Problem (A).

    Parameters
    ----------
    problem : Problem, Config, dict or path
        A ready :class:`Problem`, or a configuration (object, dict or YAML file).
    method : Method, optional
        How to solve it (:mod:`rodopt.methods`); a configuration's own by default,
        :func:`rodopt.corrector.default_method` for a Problem (:class:`~rodopt.corrector.FromCoarse`
        for a convex quadratic one, :class:`~rodopt.methods.Direct` otherwise).  ``solve(problem, SolverOptions(...))``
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
    arg.require(problem, (Problem, Config, dict, str, os.PathLike), "solve", "problem",
                "a Problem, a Config, a configuration dict or the path of a YAML file")
    if method is not None and not callable(getattr(method, "solve", None)):
        raise TypeError("solve: method must be a Method such as rodopt.Direct(), rodopt.Warm(solution) or "
                        f"rodopt.FromSimple() (or None: the default), got {arg.got(method)}"
                        + (" (a method's name is the configuration key solver.method)" if isinstance(method, str)
                           else ""))
    arg.require(options, SolverOptions, "solve", "options", "a SolverOptions, e.g. rodopt.SolverOptions(tol=1e-10, "
                "max_iter=3000, ipopt={...}) (or None: the default)", none=True)
    if isinstance(problem, Problem):
        default = ThicknessContinuation() if problem.constraint("thickness") is not None else \
            default_method(problem)
        return replace((method or default).solve(problem, options), versions=versions())
    cfg = as_config(problem)
    setup = build(cfg)
    return solve_config(cfg, setup.problem, method or setup.method, options or setup.options)


def _problem_of(sol: Solution, problem: Problem | None, where: str = "analyze") -> Problem:
    arg.require(sol, Solution, where, "sol", "a Solution (from rodopt.solve or rodopt.load)")
    arg.require(problem, Problem, where, "problem", "a Problem or None (rebuilt from the solution's config)",
                none=True)
    if problem is None:
        if not sol.config:
            raise ConfigError("analyze: this solution carries no config (solved from a Problem); pass the problem")
        problem = build_problem(Config.from_dict(sol.config))
        if problem.mesh.n != sol.x.size or np.abs(problem.mesh.x - sol.x).max() > 1e-9 * max(1.0, sol.T):
            # a point on the structure-fitted mesh (a continuation in T): its own shift-closed mesh
            from .fitted import solution_mesh
            mesh = solution_mesh(sol, problem.mesh) if problem.constraint("windows") is not None else None
            if mesh is not None:
                problem = replace(problem, mesh=mesh)
    if problem.mesh.n != sol.x.size:
        raise ConfigError("solution.nc: its nodes do not match the mesh of its stored config")
    return problem


def in_contact(an: Analysis) -> bool:
    """The measured contact force has an atom above the polish's tolerance.

    A multiplier of 1e-12 left by the solver is no contact (the simple model at T = 2, 20 per
    turn: force 5e-10 in all, no atom): a check about contact is gated on this, not on
    ``force.max() > 0``.
    """
    if not an.atoms.shape[0]:
        return False
    fmax = float(np.abs(an.force).max()) if an.force.size else 0.0
    return bool(float(an.atoms[:, 1].max()) > an.tolerances.polish_exact_multiplier(fmax))


def unconstrained_min_window(problem: Problem, sol: Solution, an: Analysis | None = None) -> float | None:
    """Most negative window B(u) of the unconstrained minimizer (for Corollary `cor:contact`).

    Solved only when `sol` is in contact (with its analysis `an`: an atom above the polish's
    tolerance, :func:`in_contact`; without it, any positive multiplier) and the problem is
    convex (only then is the unconstrained minimizer unique, so that it must violate a
    window); None otherwise or when that solve fails.
    """
    touching = in_contact(an) if an is not None else bool(sol.force.size and sol.force.max() > 0)
    if not (problem.constrained and problem.convex and touching):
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

    The documented name of the analysis; ``rodopt.check`` is the same function under the first
    release's name, an alias kept for old scripts.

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
    arg.flag(refine, "analyze", "refine", none=True)
    arg.flag(unconstrained, "analyze", "unconstrained")
    arg.flag(diagnostics, "analyze", "diagnostics")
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
    an = measure_contact(eff, sol, polish_multipliers=sol.discrete)
    B_free = unconstrained_min_window(problem, sol, an) if unconstrained else None
    refine = bool(solver.get("refine_check", False)) if refine is None else refine
    diag = diagnose(problem, sol, an, refine=refine, options=SolverOptions(tol=sol.tol)) if diagnostics else None
    ex = exact_structure(eff, sol)
    if ex is not None:
        # the contact set of an exact solution is its structure's, not the mesh measure's (at
        # T = 3.6341 an interval of length 3.1e-4, which the mesh sees as a point)
        pieces = exact_pieces(ex, problem.mesh.window)
        pc = pieces[0] if pieces else None
        an = replace(an, pieces=pieces, x0=pc.x0 if pc else np.nan, x1=pc.x1 if pc else np.nan,
                     G=pc.G if pc else np.nan, prediction=pc.prediction if pc else None, atoms=pc.atoms if pc else
                     np.zeros((0, 3)), diffuse_mass=0.0)
    an = replace(an, theory=compare_with_theorem(eff, an, B_free, pieces=None if ex is None else an.pieces),
                 theory_reasons=theory_reasons(eff, an), diagnostics=diag)
    return replace(an, certificate=certify(eff, sol, an))


def bvp_not_applicable(an: Analysis) -> str | None:
    """Why the structured BVP of :func:`crosscheck` does not apply to an analysed solution, or None.

    It needs a contact interval of positive length (longer than the length resolution): a
    solution without contact, or with a single contact point, has no structure to solve for."""
    arg.require(an, Analysis, "bvp_not_applicable", "an", "an Analysis (from rodopt.analyze)")
    if not np.isfinite(an.x0):
        return "the structured BVP needs a contact interval of positive length; this solution has no contact"
    if an.x1 - an.x0 <= an.tolerances.length_resolution:
        return ("the structured BVP needs a contact interval of positive length; this solution has a single "
                "contact point")
    return None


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
    problem = _problem_of(sol, problem, "crosscheck")
    an = analyze(sol, problem)
    why = bvp_not_applicable(an)
    if why is not None:
        raise ConfigError(f"verify: {why}")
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


#: ``rodopt.check`` is :func:`analyze` under the first release's name, kept as an alias (the same
#: function); new code uses ``analyze``.  Likewise ``rodopt.verify`` is :func:`crosscheck`.
check = analyze
#: ``rodopt.verify`` is :func:`crosscheck` under the first release's name (an alias).
verify = crosscheck


def run(cfg: Config, out_dir: str | Path) -> tuple[Solution, Analysis | None]:
    """Solve `cfg`, analyse the contact force, write ``solution.nc`` and ``summary.json``.

    Bad configurations raise :class:`ConfigError` before anything is written.
    A failed solve still writes both files, with ``success: false``, its diagnostics
    and no analysis.  A solution that the second-order check proves a saddle is left along
    its direction of negative curvature (:func:`leave_saddle`); the minimizer reached is
    written, with the saddle in ``summary.json`` (``saddle``); ``contact.fitted``: the refit.

    `out_dir` is held for the solve (:class:`rodopt.folders.RunFolder`, kind ``solve``): a
    folder of another run (a sweep, a continuation, a curve) or one another rodopt holds (its
    lock) is refused before the solve, with :class:`~rodopt.errors.FolderKindError` and
    :class:`~rodopt.errors.FolderBusy`.
    """
    arg.require(cfg, Config, "run", "cfg", "a Config (rodopt.Config.from_yaml(path), Config.from_dict(data))")
    arg.require(out_dir, (str, os.PathLike), "run", "out_dir", "a folder path (str or Path)")
    from .folders import RunFolder
    from .workers import folder_lock
    setup = build(cfg)
    with RunFolder(out_dir, "solve").hold(lambda p: folder_lock(p, lambda s: None)):
        sol = solve_config(cfg, setup.problem, setup.method, setup.options)
        an = analyze(sol, setup.problem) if sol.success else None
        if an is not None and an.diagnostics is not None and an.diagnostics.saddle:
            sol, an = leave_saddle(cfg, setup, sol, an)
        if an is not None and an.thickness is None:     # the atoms again, O(h²), on the fitted mesh
            an = replace(an, fitted=fitted_contact(setup.problem, sol))
        diag = None if an is not None else diagnose(setup.problem, sol)
        checkpoint()                        # stopped: the folder's earlier result stays as it was
        write_results(out_dir, sol, an, diag)
    return sol, an


#: The step ε of a start u ± εv off a saddle, relative to max(1, max |u|) (v has max |v| = 1).
SADDLE_STEP = 0.1

#: At most this many saddles are left in a row (each minimizer reached may be a saddle again).
MAX_SADDLE_ESCAPES = 3


def _with_guess(method: Method, guess: np.ndarray) -> Method:
    """The configured method started from `guess` where it takes one (Direct, Warm), else IPOPT from it."""
    if "guess" in getattr(method, "__dataclass_fields__", {}):
        return replace(method, guess=guess)
    return Direct(guess)


def _saddle_record(sol: Solution, an: Analysis) -> dict:
    d = an.diagnostics
    return {"energy": float(sol.energy), "u_max_abs": float(np.abs(sol.u).max()), "status": sol.status,
            "min_eigenvalue": d.min_reduced_hessian_eig, "morse_index": d.morse_index,
            "reason": d.second_order_reason}


def leave_saddle(cfg: Config, setup, sol: Solution, an: Analysis) -> tuple[Solution, Analysis]:
    """From a proven saddle, solve again from u ± εv (both signs) and keep the lower end state.

    v is the direction of negative curvature of the second-order check (max ``|v|`` = 1,
    every active window kept feasible), ε = :data:`SADDLE_STEP` · max(1, max ``|u|``), and
    each start is solved by the configured method (:class:`~rodopt.methods.Direct` for one
    that takes no start).  A trial counts only if it succeeds below the saddle's energy;
    the lowest is analysed and, if it is a saddle again, left in turn (up to
    :data:`MAX_SADDLE_ESCAPES`).

    Returns
    -------
    (Solution, Analysis)
        The solution reached, its ``saddle`` record saying where it came from
        (``escaped``: True), or the saddle itself with ``escaped``: False when no trial
        went below it.
    """
    first = sol
    chain = []
    while an.diagnostics is not None and an.diagnostics.saddle and len(chain) < MAX_SADDLE_ESCAPES:
        v = an.diagnostics.saddle_direction
        eps = SADDLE_STEP * max(1.0, float(np.abs(an.kkt.u).max()))
        rec = {**_saddle_record(sol, an), "step": eps, "trials": []}
        best = None
        for sign in (1.0, -1.0):
            trial = solve_config(cfg, setup.problem, _with_guess(setup.method, an.kkt.u + sign * eps * v), setup.options)
            rec["trials"].append({"sign": sign, "success": trial.success, "status": trial.status,
                                  "energy": float(trial.energy), "u_max_abs": float(np.abs(trial.u).max())})
            scale = max(1.0, abs(sol.energy))
            if trial.success and trial.energy < sol.energy - 1e-9 * scale and \
                    (best is None or trial.energy < best.energy):
                best = trial
        chain.append(rec)
        if best is None:
            break
        sol, an = best, analyze(best, setup.problem)
    escaped = sol is not first and not (an.diagnostics is not None and an.diagnostics.saddle)
    # the first saddle's record, and those of any saddles reached after it
    record = {**chain[0], "escaped": bool(escaped), "energy_reached": float(sol.energy),
              "saddles_left": len(chain) if sol is not first else 0, "further": chain[1:]}
    return replace(sol, saddle=record), an


# ---------------------------------------------------------------------------
# continuation of a configuration in one of its keys (``rodopt continue``)
# ---------------------------------------------------------------------------


def fit(solution: Solution, problem: Problem | None = None, *, tol: float = 1e-11):
    """Refit a uniform-mesh solution on the structure-fitted mesh (:func:`rodopt.fitted.fit`).

    Parameters
    ----------
    solution : Solution
        A solution of Problem (A) on its uniform shift-closed mesh, e.g. ``rodopt.load(path)``.
    problem : Problem, optional
        Its problem; by default rebuilt from ``solution.config``.
    tol : float
        Passed on.

    Returns
    -------
    rodopt.fitted.Fitted
    """
    from .fitted import fit as fit_on_lattices
    arg.number(tol, "fit", "tol", positive=True)
    return fit_on_lattices(solution, _problem_of(solution, problem, "fit"), tol=tol)


#: The names of :mod:`rodopt.runs` that ``rodopt.api`` forwards.
RUNS_NAMES = ("CONTINUATION_PROGRESS_SECONDS", "CONTINUE_WORDS", "ContinuationRun", "ContinuationStartError",
              "DEFAULT_MAX_BRANCHES", "TRACE_EVENTS", "TraceError", "TraceRun", "continue_branch", "trace_event")


def __getattr__(name: str):
    if name in RUNS_NAMES:
        from . import runs      # a forwarder (PEP 562): this module itself stays below the runs
        return getattr(runs, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
