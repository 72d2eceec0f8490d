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
"""

from __future__ import annotations

from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import scipy.sparse.linalg as spla

from ._version import versions
from .analysis import (Analysis, certify, compare_with_theorem, exact_pieces, exact_structure, measure,
                       theory_reasons)
from .build import build, build_problem
from .bvp import solve_structured
from .config import Config, ConfigError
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
from .workers import Words
from .workers import run_tasks as run_tasks_on_workers

__all__ = ["solve", "analyze", "crosscheck", "run", "leave_saddle", "check", "verify", "as_config", "continue_branch",
           "ContinuationRun", "ContinuationStartError", "trace_event", "TraceRun", "TraceError", "TRACE_EVENTS"]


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


def _start_solve(cfg: Config, setup, where: str, error: type, log) -> Solution:
    """The start of ``rodopt continue``: the configuration's own solve at `where`, or `error`."""
    if log is not None:
        log(f"continue: solving the start, {where} (T = {cfg.domain.T:g}, model {cfg.model.name}, "
            f"{cfg.mesh.per_turn} per turn)")
    sol = _solve(cfg, setup.problem, setup.method, setup.options)
    if not sol.success:
        raise error(f"the start solve at {where} failed: {sol.status} after {sol.iterations} iterations; "
                    f"{sol.message}")
    return sol


def _problem_of(sol: Solution, problem: Problem | None) -> Problem:
    if problem is None:
        if not sol.config:
            raise ConfigError("analyze: this solution carries no config (solved from a Problem); pass the problem")
        problem = build_problem(Config.from_dict(sol.config))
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
    problem = _problem_of(sol, problem)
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
    """
    setup = build(cfg)
    sol = _solve(cfg, setup.problem, setup.method, setup.options)
    an = analyze(sol, setup.problem) if sol.success else None
    if an is not None and an.diagnostics is not None and an.diagnostics.saddle:
        sol, an = leave_saddle(cfg, setup, sol, an)
    if an is not None and an.thickness is None:     # the atoms again, O(h²), on the fitted mesh
        an = replace(an, fitted=fitted_contact(setup.problem, sol))
    write_results(out_dir, sol, an, None if an is not None else diagnose(setup.problem, sol))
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
            trial = _solve(cfg, setup.problem, _with_guess(setup.method, an.kkt.u + sign * eps * v), setup.options)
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

#: Seconds between two progress lines of a continuation.
CONTINUATION_PROGRESS_SECONDS = 5.0

#: Branches a continuation follows by default (``--max-branches``): the start's and up to three
#: switched at bifurcation points.
DEFAULT_MAX_BRANCHES = 4


class ContinuationStartError(RuntimeError):
    """The start of a continuation failed: the solve at ``KEY = --from``, or the start point
    found from it (a singular start, a contact set that does not settle)."""


@dataclass(frozen=True)
class ContinuationRun:
    """What :func:`continue_branch` computed, or found finished in its folder.

    Attributes
    ----------
    key : str
        The configuration key continued in.
    param_range : (float, float)
        ``(--from, --to)`` as given (the start first).
    rows : list of dict
        One per point of every branch: the columns of ``branches.csv``
        (:data:`rodopt.io.BRANCH_COLUMNS`).
    special_points : list of dict
        The records of ``special_points.json``.
    record : dict
        ``continuation.json``: the configuration at the start, key, range, options, versions,
        run key and summary.
    result : ContinuationResult or None
        The branches with their points' arrays; None when a finished run was reused.
    out : Path or None
        The folder written (None: nothing written).
    solved : bool
        False when a finished run with the same run key was found in `out` (nothing solved).
    """

    key: str
    param_range: tuple
    rows: list
    special_points: list
    record: dict
    result: object = None
    out: Path | None = None
    solved: bool = True

    @property
    def reached(self) -> bool:
        """Whether every branch ended at the ends of the range (or its start), not at a limit or a
        failure: the point limit (``--max-points``), the step limit, an escape, an invalid model, a
        non-regular event.  Each branch's ``reached`` and ``reason`` are in
        ``record['summary']['branch_ends']`` (for a run written before these keys, from its ends)."""
        from .continuation import reached_end
        ends = self.record.get("summary", {}).get("branch_ends", [])
        return all(e.get("reached", all(reached_end(x) for x in e.get("ends", ()))) for e in ends)


def _finite(name: str, value) -> float:
    if isinstance(value, bool):
        raise ConfigError(f"{name}: a boolean is not a number (got {value!r})")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected a number, got {value!r}") from None
    if not np.isfinite(v):
        raise ConfigError(f"{name}: must be a finite number, got {value!r}")
    return v


def _count(name: str, value, low: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ConfigError(f"{name}: expected an integer ≥ {low}, got {value!r}")
    return int(value)


#: The fields of a run record that make its run key (with the rodopt version).
_RUN_KEY_FIELDS = ("config", "key", "range", "options")
_CURVE_KEY_FIELDS = ("config", "event", "key", "key2", "range", "range2", "start", "start2", "method", "options")


def _run_key(record: dict, fields: tuple = _RUN_KEY_FIELDS) -> str:
    """A hash of the record's `fields` and the rodopt version: the same run is the same key."""
    import hashlib
    import json
    from ._version import __version__
    canon = json.dumps({k: record[k] for k in fields} | {"rodopt": __version__}, sort_keys=True,
                       separators=(",", ":"))
    return hashlib.sha256(canon.encode()).hexdigest()[:16]


def _finished(out: Path, run_key: str):
    """(record, rows, special points) of a finished run with this key in `out`, else None."""
    from .io import read_branches, read_continuation, read_special_points
    try:
        rec = read_continuation(out)
        if rec.get("run_key") != run_key or not rec.get("complete"):
            return None
        rows, sps = read_branches(out), read_special_points(out)
    except ValueError:
        return None
    if len(rows) != rec.get("summary", {}).get("points") or not all((out / r["file"]).is_file() for r in rows
                                                                    if r.get("file")):
        return None
    return rec, rows, sps


def _other_run(out: Path, run_key: str, name: str = "continuation.json", read=None) -> dict | None:
    """The record (file `name`, read by `read`) of a finished run with another key in `out`, which a
    new run must not overwrite."""
    from .io import read_continuation
    if not (out / name).is_file():
        return None
    try:
        rec = (read or read_continuation)(out)
    except ValueError:
        return None
    return rec if rec.get("complete") and rec.get("run_key") != run_key else None


def _point_rows(res, problem_at, kind: str, files: bool) -> list[dict]:
    """The rows of ``branches.csv``: the result's table, the contact structure of each point
    (:func:`rodopt.analysis.measure` on the point's exact multipliers, no polish; 2 ms a point of
    41 nodes), u at mid-domain."""
    from .io import analysis_summary, point_file
    table = res.table()
    pts = [p for b in res.branches for p in b.points]
    rows = []
    for i, p in enumerate(pts):
        mesh = p.mesh if p.mesh is not None else res.mesh        # in domain.T each point has its own
        row = {k: (v[i].item() if hasattr(v[i], "item") else v[i]) for k, v in table.items()}
        row.update(cone_exact=bool(p.stability.cone_exact), morse_exact=bool(p.stability.morse_exact),
                   u_mid=float(np.interp(0.5 * mesh.T, mesh.x, p.u)), dparam_ds=float(p.dparam_ds), special=p.special,
                   newton_iterations=int(p.newton_iterations),
                   file=point_file(row["branch"], row["point"]) if files else None)
        if kind == ">=":
            sol = res.solution(p)
            # multipliers within the certificate's sign tolerance of 0 are 0 (a weakly active
            # window carries f ≈ 1e-32 from the linear solve: no atom)
            f = np.where(np.abs(sol.force) <= sol.tolerances.multiplier_sign(float(np.abs(sol.force).max(initial=0))),
                         0.0, sol.force)
            prob = problem_at(p.param)
            if p.constraints:           # the contact analysis runs on b − τq (Problem.effective)
                prob = prob.effective(p.constraints)
            an = measure(prob, replace(sol, force=f), polish_multipliers=False)
            c = analysis_summary(an)["contact"]
            row.update(case=c["case"], P=c["P"], p=c["p"], x0=c["x0"], x1=c["x1"], G=c["G"], atoms=len(c["atoms"]))
        else:   # '=': every window held, signed multipliers (no contact force); 'none': no windows
            row.update(case="equality" if kind == "=" else "none", P=None, p=None, x0=None, x1=None, G=None,
                       atoms=0)
        rows.append(row)
    return rows


def _special_records(res, files: bool) -> list[dict]:
    from .io import point_file
    out = []
    for sp_ in res.special_points:
        d = sp_.to_dict()
        d["file"] = point_file(sp_.branch, sp_.point) if files else None
        out.append(d)
    return out


def _reached(branch) -> dict:
    """``reached`` (both ends of the branch are ends of the range, or its start) and ``reason``
    (None when reached, else why it stopped short: its ends that are a limit or a failure)."""
    from .continuation import reached_end
    short = [e for e in branch.ends if not reached_end(e)]
    return {"reached": not short, "reason": " / ".join(short) if short else None}


def _summary(res, rows: list[dict], start_solve: dict, seconds: float) -> dict:
    from .continuation import reached_end
    types = {t: sum(s.type == t for s in res.special_points) for t in ("fold", "bifurcation", "event")}
    return {"reached": all(reached_end(e) for b in res.branches for e in b.ends),
            "branches": len(res.branches), "points": len(rows), "special_points": types,
            "uncertified_points": sum(not r["certified"] for r in rows),
            "branch_ends": [{"branch": b.id, "parent": b.parent, "origin": b.origin, "points": len(b.points),
                             "param_min": float(b.param.min()), "param_max": float(b.param.max()),
                             "ends": list(b.ends), **_reached(b)} for b in res.branches],
            "start_solve": dict(start_solve), "continuation_seconds": res.seconds, "seconds": seconds,
            "resumed_points": int(res.resumed)}


class _ContinuationProgress:
    """Progress lines from :func:`rodopt.continuation.follow_branch`'s callback, every few seconds."""

    def __init__(self, log, key: str):
        import time
        self.log, self.key, self.time = log, key, time.monotonic
        self.t0 = self.last = self.time()

    def __call__(self, info: dict) -> None:
        now = self.time()
        if self.log is None or now - self.last < CONTINUATION_PROGRESS_SECONDS:
            return
        self.last = now
        types = ", ".join(f"{n} {t}{'s' if n > 1 else ''}" for t, n in sorted(info["types"].items()))
        self.log(f"  ... {info['points']} points, {info['special_points']} special point(s)"
                 + (f" ({types})" if types else "") + f"; branch {info['branch']} at {self.key} = "
                 f"{info['param']:.6g} ({now - self.t0:.0f} s)")


def _write_run(out: Path, cfg: Config, key: str, res, rows: list[dict], specials: list[dict], record: dict,
               log) -> None:
    """The files of a continuation folder: each point, then branches.csv and special_points.json, and
    continuation.json last (a folder without it, or with complete false, is an unfinished run)."""
    import re
    from .build import with_value
    from .io import point_file, write_branches, write_continuation, write_solution, write_special_points
    vers = versions()
    data = cfg.to_dict()
    pts = [p for b in res.branches for p in b.points]
    if log is not None and pts:
        log(f"continue: writing {len(pts)} point files to {out / 'points'}")
    for row, p in zip(rows, pts):
        point_cfg = with_value(cfg, key, p.param).to_dict() if key else data
        sol = replace(res.solution(p), config=point_cfg, versions=vers)
        write_solution(out / point_file(row["branch"], row["point"]), sol,
                       extra_info={"continuation_row": {k: row[k] for k in ("branch", "point", "param", "kind")}})
    keep = {Path(r["file"]).name for r in rows}
    for f in (out / "points").glob("*.nc") if (out / "points").is_dir() else []:
        if re.fullmatch(r"\d+_\d+\.nc", f.name) and f.name not in keep:
            f.unlink()          # a point of an unfinished earlier run in this folder
    write_branches(out / "branches.csv", rows)
    write_special_points(out / "special_points.json", specials)
    write_continuation(out / "continuation.json", record)


@contextmanager
def _run_folder(out: Path | None, lock):
    """Hold the output folder of ``rodopt continue`` (and its ``--event`` form) for the block.

    The folder is created if missing and held with ``lock(out)`` (the sweeps' folder lock, from
    the command line), under which what killed writers left is removed first; a folder this run
    created and left empty (a failed start, an interrupt) is removed again.  Nothing without `out`.
    """
    if out is None:
        yield
        return
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
        with (lock(out) if lock is not None else nullcontext()):
            if lock is not None:
                _clean_continuation_temporaries(out)
            yield
    finally:
        if created and out.is_dir() and not any(out.iterdir()):
            out.rmdir()


def _clean_continuation_temporaries(out: Path) -> None:
    from .io import PROGRESS_DIR
    progress = out / PROGRESS_DIR
    halves = [d for d in progress.iterdir() if d.is_dir()] if progress.is_dir() else []
    for folder in (out, out / "points", progress, *halves):
        if folder.is_dir():
            for f in folder.glob(".*.tmp"):
                try:
                    f.unlink()
                except OSError:
                    pass


def continue_branch(config, key: str, start: float, stop: float, out=None, *, max_branches: int = DEFAULT_MAX_BRANCHES,
                    ds: float | None = None, max_points: int | None = None, max_jump: float | None = None,
                    options=None, log=None,
                    lock=None, workers: int = 1, scheduler: str | None = None, runner=None,
                    verbose: bool = False) -> ContinuationRun:
    """Continue the solution of a configuration in one of its keys, from KEY = `start` to `stop` (``rodopt continue``).

    The configuration is solved at KEY = `start` with its own method (``solver.method``,
    ``solver.initial_guess``: a solution file continues from it); from that solution
    :func:`rodopt.continuation.follow_branch` follows the branch of discrete KKT points with
    exact windows, on the configuration's fixed mesh (in ``domain.T`` on the shift-closed mesh
    of each T: cell by cell of the mesh, each point carried over the boundaries between cells,
    :doc:`/user_guide/continuation`), while KEY stays in [`start`, `stop`]
    (around the folds inside it), locates folds, bifurcations and contact events, computes the
    stability and the Morse index of every point, and switches branches at the bifurcation
    points (at most `max_branches` branches).  Each point's contact structure (case, P, x0, …)
    is measured from its exact multipliers (:func:`rodopt.analysis.measure`, about 2 ms a point).

    Parameters
    ----------
    config : Config, dict or path
    key : str
        ``model.params.NAME``, ``domain.u_left``, ``domain.u_right``, ``domain.ends`` (both end
        values) or ``domain.T`` (the range above h = window / nodes per turn: the mesh of a
        shorter domain has no free node); :func:`rodopt.build.continuation_family`.
    start, stop : float
        The start value (``--from``) and the other end of the range (``--to``); either order.
    out : path, optional
        Write ``points/<branch>_<k>.nc``, ``branches.csv``, ``special_points.json`` and
        ``continuation.json`` there (:doc:`/user_guide/outputs`).  A folder holding the finished
        run of the same run key (the hash of the configuration at `start`, the key, the range,
        the options and the rodopt version) is read back and nothing is solved; a folder
        holding a finished run of another key is refused.  While the run goes on, its start
        solve and every accepted point are kept in ``progress/`` (each file written
        atomically); an interrupted run (Ctrl-C, SIGTERM, a killed process) called again with
        the same arguments goes on from there: the halves of branches that ended are read back,
        an unfinished one continues from its last stored point, and the files are those of a
        run never interrupted.  ``progress/`` is removed once the files are written; one of
        another run key is refused.
    max_branches : int
        At most this many branches (1: no branch switching).
    ds : float, optional
        The first arclength step (:attr:`~rodopt.continuation.ContinuationOptions.ds`).
    max_points : int, optional
        At most this many steps per direction of each branch
        (:attr:`~rodopt.continuation.ContinuationOptions.max_steps`).
    max_jump : float, optional
        Where a branch has no continuation past a contact event, go on onto the nearby KKT
        point when its energy is within this (relative) of the predictor's
        (:attr:`~rodopt.continuation.ContinuationOptions.max_jump`; default 0: the branch ends).
    options : ContinuationOptions, optional
        Default: the library's with ``tol`` = ``solver.tol``; `ds`, `max_points` and `max_jump`
        override it.
    log : callable, optional
        Called with progress lines (``print`` for the command line); None is silent.
    lock : callable, optional
        ``lock(folder)`` → a context manager held while `out` is read and written (the command
        line passes the sweeps' folder lock); also removes what killed writers left there.
    workers : int
        Worker processes for the branches switched onto at bifurcation points (1: all in this
        process, in order).  The switches the serial run would make next, while there is room
        for branches, are followed at the same time, one task each; the bifurcation points found
        on them make the next wave.  The branches, their numbers and the special points are
        those of the serial run.
    scheduler : str, optional
        Address of a dask.distributed scheduler (``tcp://host:port``) to run those tasks on;
        `workers` is then unused.  The workers need `out` on a file system they share.
    runner : callable, optional
        ``runner(fn, tasks, workers, scheduler, log, stored, words)`` yielding ``fn(*task)``
        for each task as it finishes; default: :func:`rodopt.workers.run_tasks` (a local
        process pool, or Dask, as sweeps use; it survives lost workers).
    verbose : bool
        Log every special point in full.  Default: each contact event in one line of at most
        :data:`SUMMARY_LINE_CHARS` characters, and past :data:`SUMMARY_EVENTS` of them a count of
        the others (every one is in ``special_points.json`` and ``run.special_points``); folds and
        bifurcations always in full.

    Returns
    -------
    ContinuationRun

    Raises
    ------
    ConfigError
        A bad configuration, key, range or option, before anything is solved or written.
    ContinuationStartError
        The solve at KEY = `start` failed (nothing is written).

    Examples
    --------
    >>> cfg = {"model": {"name": "double-well", "params": {"alpha": 1}},
    ...        "domain": {"T": 1, "u_left": 0, "u_right": 0}, "mesh": {"per_turn": 20}}
    >>> run = continue_branch(cfg, "model.params.alpha", 1, 8, max_branches=2)
    >>> [(s["type"], round(s["param"], 3), s["symmetry"]) for s in run.special_points]
    [('bifurcation', 4.945, 'symmetric')]
    """
    import time
    from dataclasses import asdict
    from .build import check_continuation_key, continuation_family, with_value
    from .config import UsageError, check_output_dir
    from .continuation import ContinuationOptions
    t0 = time.perf_counter()
    cfg = as_config(config)
    a, b = _finite("--from (start)", start), _finite("--to (stop)", stop)
    if a == b:
        raise ConfigError(f"--from/--to: the range [{a:g}, {b:g}] is empty; give two different values")
    max_branches = _count("--max-branches", max_branches)
    workers = _count("--workers", workers)
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler.strip()):
        raise ConfigError(f"--scheduler: expected an address such as tcp://host:8786, got {scheduler!r}")
    opts = options if options is not None else ContinuationOptions(tol=cfg.solver.tol)
    if ds is not None:
        ds = _finite("--ds", ds)
        if ds <= 0:
            raise ConfigError(f"--ds: the arclength step must be > 0, got {ds!r}")
        opts = replace(opts, ds=ds, ds_max=max(opts.ds_max, ds), ds_min=min(opts.ds_min, ds))
    if max_points is not None:
        opts = replace(opts, max_steps=_count("--max-points", max_points))
    if max_jump is not None:
        jump = _finite("--max-jump", max_jump)
        if jump < 0:
            raise ConfigError(f"--max-jump: a relative energy difference must be >= 0, got {max_jump!r}")
        opts = replace(opts, max_jump=jump)
    check_continuation_key(cfg, key)
    cfg_a = with_value(cfg, key, a)
    try:
        cfg_b = with_value(cfg, key, b)
        if key in ("constraint.length", "constraint.shortening"):
            build_problem(cfg_b)            # a length no u meets (≤ 2πrT) at the end of the range
    except ConfigError as exc:
        raise ConfigError(f"{exc} (at --to {b:g}, the end of the range)") from None
    if key == "domain.T":
        w = cfg.constraint.window
        h = w / max(1, int(round(cfg.mesh.per_turn * w)))
        if min(a, b) <= h * 1.01:
            raise ConfigError(f"--from/--to: continuation in domain.T needs T > h = {h:g} (the mesh spacing: the "
                              f"mesh of a domain shorter than h has no free node), got the range "
                              f"[{min(a, b):g}, {max(a, b):g}]")
    problem_at = continuation_family(cfg_a, key)       # the problem at `start` built once: the mesh, checks
    setup = build(cfg_a)                                # the start's method (a guess file read and matched)
    data = cfg_a.to_dict()
    data["output"]["dir"] = None
    record = {"config": data, "key": key, "range": [a, b], "start": a,
              "options": {**asdict(opts), "max_branches": max_branches}}
    record["run_key"] = _run_key(record)
    if out is not None:
        out = check_output_dir(out, "--out")
        if (out / "sweep.csv").exists():
            raise UsageError(f"--out {str(out)!r} is a sweep folder (sweep.csv); give a folder of its own")
        if (out / "curve.json").exists():
            raise UsageError(f"--out {str(out)!r} is a two-parameter curve folder (curve.json); give a folder of "
                             f"its own")
        other = _other_run(out, record["run_key"])
        if other is not None:
            raise UsageError(f"--out {str(out)!r} holds the finished continuation of another run ({other.get('key')} "
                             f"over {other.get('range')}, run key {other.get('run_key')}); give another folder or "
                             f"remove it")
    with _run_folder(out, lock):
        if out is not None:
            done = _finished(out, record["run_key"])
            if done is not None:
                rec, rows, sps = done
                if log is not None:
                    log(f"continue: {out} holds this finished run (run key {rec['run_key']}): "
                        f"{rec['summary']['points']} points, {len(sps)} special point(s); nothing solved")
                _drop_progress(out)     # left by a run stopped after its last file was written
                return ContinuationRun(key, (a, b), rows, sps, rec, None, out, False)
            if _other_run(out, record["run_key"]) is not None:
                raise UsageError(f"--out {str(out)!r}: another finished continuation appeared there")
        journal = _progress(out, record["run_key"]) if out is not None else None
        return _continue(cfg_a, setup, key, a, b, problem_at, opts, max_branches, log, record, t0, out,
                         journal, workers, scheduler, runner, verbose)


def _progress(out: Path, run_key: str) -> dict | None:
    """The record of ``out/progress`` when it holds the unfinished run of this run key (resumed),
    else None.  Progress of another run key is refused, as a finished run of another key is: it
    may be hours of work, and only its own command can resume it."""
    from .config import UsageError
    from .io import PROGRESS_DIR, PROGRESS_FILE, read_progress
    folder = out / PROGRESS_DIR
    if not folder.is_dir():
        return None
    if not (folder / PROGRESS_FILE).is_file():
        # journal.json is written before any point: without it only a start is there, or nothing
        _drop_progress(out)
        return None
    try:
        rec = read_progress(folder)
    except ValueError as exc:
        raise UsageError(f"--out {str(out)!r} holds progress this rodopt cannot read ({exc}); give another folder "
                         f"or remove {str(folder)!r}") from None
    if rec.get("run_key") != run_key:
        raise UsageError(f"--out {str(out)!r} holds the unfinished continuation of another run ({rec.get('key')} over "
                         f"{rec.get('range')}, run key {rec.get('run_key')}): run that command again to finish it, "
                         f"or remove {str(folder)!r} to start this one there, or give another folder")
    return rec


def _drop_progress(out: Path) -> None:
    import shutil
    from .io import PROGRESS_DIR
    shutil.rmtree(out / PROGRESS_DIR, ignore_errors=True)


def _stored_start(folder: Path | None, journal: dict | None):
    """The start solution's (u, force) kept in ``progress/start.npz``, or None."""
    from types import SimpleNamespace
    from .io import read_arrays
    if folder is None or journal is None or not isinstance(journal.get("start_solve"), dict):
        return None
    try:
        _, arr = read_arrays(folder / "start.npz")
        return SimpleNamespace(u=np.asarray(arr["u"], float), force=np.asarray(arr["force"], float))
    except (ValueError, KeyError):
        return None


#: Families a worker process has built, by their configuration (the tasks of one run share one).
_WORKER_FAMILIES: dict = {}


def _switch_worker(family: dict, lam_lo: float, lam_hi: float, options, payload, journal, name: str):
    """One branch switch in a worker process (:func:`rodopt.continuation.switch_task`): the family
    rebuilt from the configuration, since only configurations and arrays travel."""
    import json
    from .build import continuation_family
    from .continuation import switch_task
    from .io import ProgressFolder
    tag = json.dumps(family, sort_keys=True, default=str)
    if tag not in _WORKER_FAMILIES:
        _WORKER_FAMILIES.clear()
        _WORKER_FAMILIES[tag] = continuation_family(Config.from_dict(family["config"]), family["key"])
    return name, switch_task(_WORKER_FAMILIES[tag], family["lam0"], lam_lo, lam_hi, options, payload,
                             ProgressFolder(journal) if journal is not None else None, name)


#: How the worker pool and the folder lock name a continuation run in their messages.
CONTINUE_WORDS = Words("continue", "continuation", "branch switches",
                       "the points followed so far are kept in progress/", "the points already stored are kept")


def _switch_runner(cfg_a, key, a, lo, hi, opts, folder, workers, scheduler, runner, log):
    """follow_branch's `switch_runner`: each batch of branch switches as tasks of `runner`."""
    from contextlib import closing
    run_tasks = runner if runner is not None else run_tasks_on_workers
    data = cfg_a.to_dict()
    data["output"]["dir"] = None
    family = {"config": data, "key": key, "lam0": a}
    journal = str(folder.resolve()) if folder is not None else None     # a Dask worker has its own working dir
    say = log

    def stored() -> int:       # results on disk: the pool tells a loss from progress by it
        return sum(1 for _ in folder.rglob("*.npz")) if folder is not None else 0

    def switch_runner(tasks):
        jobs = [(family, lo, hi, opts, payload, journal, name) for name, payload in tasks]
        if say is not None:
            say(f"  ... {len(jobs)} branch switches at once on "
                + (f"the dask cluster at {scheduler}" if scheduler else f"{min(workers, len(jobs))} worker process(es)"))
        with closing(run_tasks(_switch_worker, jobs, workers, scheduler, say, stored, CONTINUE_WORDS)) as results:
            yield from results
    return switch_runner


#: Without ``verbose``, a contact event's summary line is cut to this many characters, and past
#: this many contact events the others are counted, not listed (a walk across the nodes makes one
#: event per node: the rod in T prints hundreds).
SUMMARY_LINE_CHARS, SUMMARY_EVENTS = 120, 10


def _short(line: str, verbose: bool) -> str:
    return line if verbose or len(line) <= SUMMARY_LINE_CHARS else line[:SUMMARY_LINE_CHARS - 1] + "…"


def _continue(cfg_a, setup, key, a, b, problem_at, opts, max_branches, log, record, t0, out, journal=None,
              workers: int = 1, scheduler: str | None = None, runner=None, verbose: bool = False) -> ContinuationRun:
    """Solve the start (or read it from ``progress/``), follow the branches (journaled in ``progress/``
    when writing a folder), measure the points, write the folder (under its lock)."""
    import time
    from .continuation import follow_branch
    from .io import PROGRESS_DIR, PROGRESS_FILE, ProgressFolder, write_arrays, write_progress
    folder = out / PROGRESS_DIR if out is not None else None
    lo, hi = min(a, b), max(a, b)
    start = _stored_start(folder, journal)
    if start is not None:
        start_solve = journal["start_solve"]
        if log is not None:
            stored = sum(1 for _ in folder.glob("*/*.npz"))
            log(f"continue: resuming the unfinished run in {out} (run key {record['run_key']}): the start solve and "
                f"{stored} point(s) are stored in {folder}; following on towards {key} = {b:g}")
    else:
        sol = _start_solve(cfg_a, setup, f"{key} = {a:g}", ContinuationStartError, log)
        start = sol
        start_solve = {"status": sol.status, "method": sol.method, "iterations": sol.iterations,
                       "energy": sol.energy}
        if folder is not None:
            _drop_progress(out)         # a start without its journal: superseded by this one
            # the start first, the journal that names it second: a journal always has its start
            write_arrays(folder / "start.npz", {}, {"u": sol.u, "force": sol.force})
            write_progress(folder / PROGRESS_FILE, {"run_key": record["run_key"], "key": key, "range": [a, b],
                                                    "start_solve": start_solve})
        if log is not None:
            log(f"  start solved: {sol.status}, energy {sol.energy:.10g}; following the branch towards {key} = {b:g}"
                f" (at most {max_branches} branch{'es' if max_branches > 1 else ''})")
    parallel = (workers > 1 or scheduler is not None) and max_branches > 2
    switches = _switch_runner(cfg_a, key, a, lo, hi, opts, folder, workers, scheduler, runner, log) if parallel \
        else None
    try:
        res = follow_branch(problem_at, a, lo, hi, start, options=opts, direction=1 if b > a else -1,
                            max_branches=max_branches, progress=_ContinuationProgress(log, key),
                            journal=ProgressFolder(folder) if folder is not None else None, switch_runner=switches)
    except (RuntimeError, ValueError) as exc:
        if str(exc).startswith("continuation start"):
            raise ContinuationStartError(f"the start point at {key} = {a:g}: {exc}") from None
        raise
    if log is not None:
        for note in res.notes:
            log(f"  note: {note.replace('λ', key)}")
    kind = setup.problem.kind if setup.problem.constrained else "none"
    rows = _point_rows(res, problem_at, kind, files=out is not None)
    specials = _special_records(res, files=out is not None)
    record = {**record, "complete": True, "versions": versions(),
              "summary": {**_summary(res, rows, start_solve, time.perf_counter() - t0), "workers": workers,
                          "scheduler": scheduler}}
    if log is not None:
        n = record["summary"]["special_points"]
        for e in record["summary"]["branch_ends"]:
            if not e["reached"]:        # said first: the run is not what --to asked for
                log(f"continue: STOPPED SHORT of {key} = {b:g}: branch {e['branch']} ends over "
                    f"[{e['param_min']:.6g}, {e['param_max']:.6g}]: {e['reason'].replace('λ', key)}"
                    + (" (--max-points N raises the limit)" if "point limit" in e["reason"] else ""))
        log(f"continue: {len(res.branches)} branch(es), {len(rows)} points, {n['fold']} fold(s), "
            f"{n['bifurcation']} bifurcation(s), {n['event']} contact event(s) in {res.seconds:.1f} s")
        seen = 0
        for s in specials:
            seen += s["type"] == "event"
            if s["type"] == "event" and seen > SUMMARY_EVENTS and not verbose:
                continue
            sym = f", {s['symmetry']}" if s["type"] == "bifurcation" else ""
            line = (f"  {s['type']:<11} {key} = {s['param']:.10g} ± {s['error']:.1g} (branch {s['branch']}{sym})"
                    + (f": {s['detail']}" if s.get("detail") else ""))
            log(_short(line, verbose) if s["type"] == "event" else line)      # folds and bifurcations in full
        if seen > SUMMARY_EVENTS and not verbose:
            log(f"  … and {seen - SUMMARY_EVENTS} more contact events, every one in "
                + (f"{out / 'special_points.json'}" if out is not None else "run.special_points")
                + " (--verbose lists them)")
        for e in record["summary"]["branch_ends"]:
            log(f"  branch {e['branch']}: {e['points']} points over [{e['param_min']:.6g}, {e['param_max']:.6g}]; "
                f"ends: {e['ends'][0].replace('λ', key)} / {e['ends'][1].replace('λ', key)}")
    if out is not None:
        _write_run(out, cfg_a, key, res, rows, specials, record, log)
        _drop_progress(out)             # continuation.json is written: the run is finished
        if log is not None:
            log(f"  wrote {out / 'branches.csv'}, {out / 'special_points.json'}, {out / 'continuation.json'}"
                + (f" ({res.resumed} point(s) read back from the interrupted run)" if res.resumed else ""))
    return ContinuationRun(key, (a, b), rows, specials, record, res, out, True)


def _structure_name(case: str, P: int) -> str:
    """A region's name from :func:`rodopt.twoparam.contact_structure`'s (case, P)."""
    return {"none": "no contact", "point": "contact at a point"}.get(case, f"contact, P = {P}" if case == "interval"
                                                                    else f"contact in {P} pieces")


def _curve_sides(cfg_a, key, key2, a, b, mu0, sol, curve, problem_at2) -> dict | None:
    """The contact structure on each side of a curve at KEY2 = μ₀: at the start (KEY = `a`, solved
    already) and a little past the curve towards `b` (one solve at a twentieth of the way from the
    curve to `b`): what :func:`rodopt.plot.figure_curve` names its regions by.  None when the
    solve past the curve fails or the problem has no windows."""
    from .twoparam import contact_structure
    from .build import with_value
    if len(curve) == 0:
        return None
    lam_c = float(np.interp(mu0, *(np.asarray(v)[np.argsort(curve.mu)] for v in (curve.mu, curve.lam))))
    past = lam_c + 0.05 * (b - lam_c)
    tol = cfg_a.solver.tol
    try:
        here = contact_structure(problem_at2(a, mu0), sol.u, sol.force, tol)
        cfg_p = with_value(cfg_a, key, past)
        setup = build(cfg_p)
        other = _solve(cfg_p, setup.problem, setup.method, setup.options)
        if not other.success:
            return None
        there = contact_structure(problem_at2(past, mu0), other.u, other.force, tol)
    except (ConfigError, RuntimeError, ValueError):
        return None
    return {"key2": float(mu0), "start": {"key": float(a), "case": here[0], "P": int(here[1]),
                                           "name": _structure_name(*here)},
            "past": {"key": float(past), "case": there[0], "P": int(there[1]), "name": _structure_name(*there)}}


# ---------------------------------------------------------------------------
# two-parameter continuation of an event (``rodopt continue --event``)
# ---------------------------------------------------------------------------

#: The events ``rodopt continue --event`` traces (:func:`rodopt.twoparam.trace_special_point`'s kinds).
TRACE_EVENTS = ("onset", "interval", "p-change", "fold", "bifurcation")


class TraceError(RuntimeError):
    """A two-parameter continuation failed: the start solve, or no event of the kind along KEY
    in its range (nothing is written)."""


@dataclass(frozen=True)
class TraceRun:
    """What :func:`trace_event` computed, or found finished in its folder.

    Attributes
    ----------
    curve : EventCurve
        The curve in the (KEY2, KEY) plane (:class:`rodopt.twoparam.EventCurve`; read back from
        ``curve.csv`` and ``curve.json`` when a finished run was reused: then ``u`` has no columns).
    table : dict
        The columns of ``curve.csv``: KEY2, KEY, ``error``, ``energy``.
    record : dict
        ``curve.json``: the configuration at the start, event, keys, ranges, method, options,
        versions, run key and summary (cost, tolerance, ends).
    out : Path or None
        The folder written (None: nothing written).
    solved : bool
        False when a finished run with the same run key was found in `out` (nothing solved).
    problem_at2 : callable or None
        (λ, μ) ↦ Problem of the two keys (:func:`rodopt.build.continuation_family2`), for a
        phase diagram.
    """

    curve: object
    table: dict
    record: dict
    out: Path | None = None
    solved: bool = True
    problem_at2: object = None


def _curve_other(out: Path, run_key: str) -> dict | None:
    """:func:`_other_run` for a two-parameter curve folder (``curve.json``)."""
    from .io import read_curve_record
    return _other_run(out, run_key, "curve.json", read_curve_record)


def _curve_finished(out: Path, run_key: str):
    from .io import read_curve, read_curve_record
    try:
        rec = read_curve_record(out)
        if rec.get("run_key") != run_key or not rec.get("complete"):
            return None
        curve = read_curve(out)
    except ValueError:
        return None
    return (rec, curve) if len(curve) == rec.get("summary", {}).get("points") else None


def trace_event(config, event: str, key: str, key2: str, range2, range=None, out=None, *, method: str = "auto",
                options=None, log=None, lock=None) -> TraceRun:
    """Trace where `event` happens in the (KEY2, KEY) plane as `key2` runs over `range2` (``rodopt continue --event``).

    The configuration is solved at KEY = ``range[0]`` (its own method: ``solver.method``,
    ``solver.initial_guess``) with KEY2 at its configured value μ₀; from there the branch is
    followed along KEY towards ``range[1]`` until the first `event` is met and located
    (:func:`rodopt.twoparam.trace_special_point`), and the event is then followed while KEY2
    runs over `range2` both ways from μ₀: the curve KEY*(KEY2).

    Parameters
    ----------
    config : Config, dict or path
    event : str
        ``'onset'`` (contact sets in), ``'interval'`` (a point of contact becomes an interval),
        ``'p-change'`` (the P of an interval changes), ``'fold'`` or ``'bifurcation'``.
    key, key2 : str
        The continuation keys (:func:`rodopt.build.continuation_keys`): KEY along which the
        event is located, KEY2 along which it is followed; different; ``domain.T`` as either runs
        on the fitted system (:func:`rodopt.fitted_curves.trace_config_curve`).
    range2 : (float, float)
        ``(--from2, --to2)``: the range of KEY2; the configured value of KEY2 must lie in it.
    range : (float, float), optional
        ``(--from, --to)``: the search starts at KEY = ``range[0]`` and runs towards ``range[1]``;
        the curve stops where it leaves [min, max] of it.  Default: none — ``range[1]`` must be
        given (there is no sensible default for where an event lies); ``range[0]`` defaults
        to the configured value of KEY (as ``range=(None, B)``).
    out : path, optional
        Write ``curve.csv`` and ``curve.json`` there (:doc:`/user_guide/outputs`).  A folder
        holding the finished run of the same run key (the hash of the configuration, the event,
        keys, ranges, method, options and the rodopt version) is read back and nothing is solved;
        a folder holding another run (a sweep, a one-parameter continuation, another curve) is
        refused.
    method : {'auto', 'extended', 'relocate'}
        ``'auto'``: the extended system where it applies, re-location otherwise.
    options : CurveOptions, optional
        Default: the library's (:class:`rodopt.twoparam.CurveOptions`).
    log : callable, optional
        Called with progress lines (``print`` for the command line); None is silent.
    lock : callable, optional
        ``lock(folder)`` → a context manager held while `out` is read and written.

    Returns
    -------
    TraceRun

    Raises
    ------
    ConfigError
        A bad configuration, event, key, range or option, before anything is solved or written.
    TraceError
        The start solve failed, or no `event` lies along KEY in `range` (nothing is written).

    Examples
    --------
    The contact onset of a = 1/2, b = k(u + 1)²/2 on T = 3 in the end value, as k varies:

    >>> cfg = {"model": {"name": "custom", "params": {"k": 1}, "a": "1/2", "b": "k*(u+1)^2/2"},
    ...        "domain": {"T": 3}, "mesh": {"per_turn": 10}}
    >>> run = trace_event(cfg, "onset", "domain.ends", "model.params.k", (0.5, 2), range=(4, 0))
    >>> list(run.table), run.curve.method
    (['model.params.k', 'domain.ends', 'error', 'energy'], 'extended')
    >>> round(run.curve.lam_at(1.0), 3)          # the continuum's 1.25718, less C h²
    1.256
    """
    import time
    from dataclasses import asdict
    from .build import check_continuation_keys2, config_value, continuation_family2, with_value
    from .config import UsageError, check_output_dir
    from .twoparam import CurveOptions, trace_special_point
    t0 = time.perf_counter()
    cfg = as_config(config)
    if event not in TRACE_EVENTS:
        raise ConfigError(f"--event {event}: unknown event; expected one of {', '.join(TRACE_EVENTS)}")
    if method not in ("auto", "extended", "relocate"):
        raise ConfigError(f"--method {method}: expected auto, extended or relocate")
    from .fitted_curves import check_fitted_keys, fitted_family2, trace_config_curve
    fitted = "domain.T" in (key, key2)        # on the structure-fitted system (rodopt.fitted_curves)
    check_fitted_keys(cfg, key, key2, event, method) if fitted else check_continuation_keys2(cfg, key, key2)
    try:
        lo2, hi2 = range2
    except (TypeError, ValueError):
        raise ConfigError(f"--from2/--to2: expected two numbers, got {range2!r}") from None
    lo2, hi2 = _finite("--from2", lo2), _finite("--to2", hi2)
    if lo2 == hi2:
        raise ConfigError(f"--from2/--to2: the range [{lo2:g}, {hi2:g}] of {key2} is empty; give two different values")
    lo2, hi2 = min(lo2, hi2), max(lo2, hi2)
    a, b = (None, None) if range is None else range
    if b is None:
        raise ConfigError(f"--to: give the other end of the search along {key} (the event is located from --from "
                          f"towards --to)")
    a = config_value(cfg, key) if a is None else _finite("--from", a)
    b = _finite("--to", b)
    if a == b:
        raise ConfigError(f"--from/--to: the range [{a:g}, {b:g}] of {key} is empty; give two different values")
    mu0 = config_value(cfg, key2)
    if not lo2 <= mu0 <= hi2:
        raise ConfigError(f"--param2 {key2}: the configured value {mu0:g} lies outside [--from2, --to2] = "
                          f"[{lo2:g}, {hi2:g}]; set it inside with --set {key2}=VALUE")
    opts = options if options is not None else CurveOptions()
    cfg_a = with_value(cfg, key, a)
    for k, v, name in ((key, b, "--to"), (key2, lo2, "--from2"), (key2, hi2, "--to2")):
        try:
            with_value(cfg_a, k, v)
        except ConfigError as exc:
            raise ConfigError(f"{exc} (at {name} {v:g}, the end of the range of {k})") from None
    problem_at2 = (fitted_family2 if fitted else continuation_family2)(cfg_a, key, key2)
    setup = build(cfg_a)
    data = cfg_a.to_dict()
    data["output"]["dir"] = None
    record = {"config": data, "event": event, "key": key, "key2": key2, "range": [a, b], "range2": [lo2, hi2],
              "start": a, "start2": mu0, "method": method, "options": asdict(opts)}
    record["run_key"] = _run_key(record, _CURVE_KEY_FIELDS)
    if out is not None:
        out = check_output_dir(out, "--out")
        for f, what in (("sweep.csv", "a sweep folder"), ("branches.csv", "a continuation folder")):
            if (out / f).exists():
                raise UsageError(f"--out {str(out)!r} is {what} ({f}); give a folder of its own")
        other = _curve_other(out, record["run_key"])
        if other is not None:
            raise UsageError(f"--out {str(out)!r} holds the finished curve of another run ({other.get('event')} in "
                             f"{other.get('key')} over {other.get('key2')} ∈ {other.get('range2')}, run key "
                             f"{other.get('run_key')}); give another folder or remove it")
    with _run_folder(out, lock):
        if out is not None:
            done = _curve_finished(out, record["run_key"])
            if done is not None:
                rec, curve = done
                if log is not None:
                    log(f"continue: {out} holds this finished curve (run key {rec['run_key']}): "
                        f"{len(curve)} points; nothing solved")
                return TraceRun(curve, curve.table(), rec, out, False, problem_at2)
            if _curve_other(out, record["run_key"]) is not None:
                raise UsageError(f"--out {str(out)!r}: another finished curve appeared there")
        sol = _start_solve(cfg_a, setup, f"{key} = {a:g}, {key2} = {mu0:g}", TraceError, log)
        if log is not None:
            log(f"  start solved: {sol.status}, energy {sol.energy:.10g}; locating the {event} along {key} "
                f"towards {b:g}, then following it over {key2} ∈ [{lo2:g}, {hi2:g}]")
        from .continuation import ContinuationOptions
        try:
            curve = trace_config_curve(problem_at2, event, key, key2, (a, b), (lo2, hi2), mu0, opts) if fitted else \
                trace_special_point(problem_at2, event, (min(a, b), max(a, b)), (lo2, hi2), lam0=a, mu0=mu0,
                                        start=sol, direction=1 if b > a else -1, key=key, key2=key2,
                                        method=method, options=opts,
                                        continuation=ContinuationOptions(locate_tol=opts.locate_tol,
                                                                         tol=cfg.solver.tol))
        except (RuntimeError, ValueError) as exc:
            raise TraceError(str(exc).replace("λ₀", key).replace("λ", key).replace("μ₀", key2)
                             .replace("μ", key2)) from None
        table = curve.table()
        sides = _curve_sides(cfg_a, key, key2, a, b, mu0, sol, curve, problem_at2)
        summary = {"sides": sides, "kind": curve.kind, "method": curve.method, "points": len(curve),
                   "tolerance": curve.tolerance, "max_error": float(np.max(curve.error)),
                   "cost": curve.cost.tolist(), "cost_total": int(curve.cost.sum()),
                   "cost_unit": {"extended": "Newton iterations", "fitted": "fitted KKT solves"}.get(
                       curve.method, "corrector points and solves"),
                   "windows": curve.windows.tolist(), "start": curve.start,
                   "ends": [e.replace("μ", key2).replace("λ", key) for e in curve.ends],
                   "detail": curve.detail.replace("μ₀", key2).replace("λ", key), "start_solve": {"status": sol.status, "method": sol.method,
                                                           "iterations": sol.iterations, "energy": sol.energy},
                   "curve_seconds": curve.seconds, "seconds": time.perf_counter() - t0}
        record = {**record, "complete": True, "versions": versions(), "summary": summary}
        if log is not None:
            log(f"continue: {curve.kind} curve of {len(curve)} points ({curve.method}), {key2} over "
                f"[{curve.mu.min():.6g}, {curve.mu.max():.6g}], {key} over [{curve.lam.min():.6g}, "
                f"{curve.lam.max():.6g}]; stated error ≤ {summary['max_error']:.1e} (tolerance "
                f"{curve.tolerance:.0e}); cost {summary['cost_total']} {summary['cost_unit']}; "
                f"{curve.seconds:.1f} s")
            log(f"  {summary['detail']}")
            log(f"  ends: {summary['ends'][0]} / {summary['ends'][1]}")
        if out is not None:
            from .io import write_curve_record, write_curve_table
            write_curve_table(out / "curve.csv", table)
            write_curve_record(out / "curve.json", record)
            if log is not None:
                log(f"  wrote {out / 'curve.csv'}, {out / 'curve.json'}")
        return TraceRun(curve, table, record, out, True, problem_at2)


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
    return fit_on_lattices(solution, _problem_of(solution, problem), tol=tol)
