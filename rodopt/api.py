"""The public entry points: ``solve`` (problem or config → Solution) and ``run`` (config → files)."""

from __future__ import annotations

import os
import platform
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from .analysis import Analysis, analyze, merge_summary, write_solution_nc
from .bvp import solve_structured
from .config import Config, ConfigError
from .diagnostics import diagnose, effective_problem
from .exact import exact_simple
from .io import write_json
from .mesh import make_mesh
from .models import ModelError, make_model
from .solution import Result, Solution
from .solve import STARTS, SolverOptions, perturbed_starts, solve_homotopy, solve_problem, validate_ipopt_options
from .transcribe import Problem

__all__ = ["solve", "run", "check", "verify", "write_results", "build_problem", "versions", "InfeasibleError"]


class InfeasibleError(ConfigError):
    """A configuration whose constraints no u can satisfy (found before solving)."""


#: a(u) is sampled on the end values ± this margin (and within solver.bounds) before solving.
CHECK_MARGIN = 10.0


def versions() -> dict:
    """Versions of rodopt and of the libraries that determine its numbers."""
    import casadi
    import scipy

    from ._version import __version__
    return {"rodopt": __version__, "casadi": casadi.__version__, "numpy": np.__version__,
            "scipy": scipy.__version__, "python": platform.python_version()}


def build_problem(cfg: Config) -> tuple[Problem, SolverOptions]:
    """Turn a validated :class:`Config` into a :class:`Problem` and :class:`SolverOptions`.

    Checks what needs more than the schema: the model is sampled (a(u) > 0,
    finite values), IPOPT options are tried one by one, a box that makes every
    window negative is refused before IPOPT runs.

    Raises
    ------
    ConfigError
    """
    m, d, s = cfg.model, cfg.domain, cfg.solver
    try:
        model = make_model(m.name, m.params, m.a, m.b)
        lo, hi = s.bounds or (None, None)
        lo = -np.inf if lo is None else lo
        hi = np.inf if hi is None else hi
        ends = (d.u_left, d.u_right)
        model.check(max(lo, min(ends) - CHECK_MARGIN), min(hi, max(ends) + CHECK_MARGIN))
    except ModelError as exc:
        raise ConfigError(str(exc)) from None
    _check_memory(d.T, cfg.mesh.per_turn)
    try:
        mesh = make_mesh(d.T, cfg.mesh.per_turn, cfg.constraint.window)
        validate_ipopt_options(s.ipopt)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    _check_box(cfg, mesh, hi)
    c = cfg.constraint
    integral = ("length", c.length) if c.length is not None else \
        ("shortening", c.shortening) if c.shortening is not None else None
    radius = float(m.params.get("r", 1.0))
    if integral is not None and integral[0] == "length" and c.length <= 2 * np.pi * radius * d.T:
        raise ConfigError(f"constraint.length: a rod over T = {d.T:g} turns of radius {radius:g} is longer "
                          f"than 2πrT = {2 * np.pi * radius * d.T:.6g} (u = 0); got {c.length!r}")
    problem = Problem(model=model, mesh=mesh, u_left=d.u_left, u_right=d.u_right,
                      kind=">=" if c.kind == "none" else c.kind,
                      bounds=(lo, hi), symmetric=s.symmetric, constrained=c.kind != "none",
                      integral=integral, radius=radius)
    guess = s.initial_guess
    if guess not in STARTS and not Path(guess).is_file():
        raise ConfigError(f"solver.initial_guess: no such file {guess!r} (use one of "
                          f"{', '.join(STARTS)} or a solution.nc)")
    return problem, SolverOptions(tol=s.tol, max_iter=s.max_iter, initial_guess=guess, ipopt=dict(s.ipopt))


def exact_solution(problem: Problem, cfg: Config) -> Solution:
    """The exact simple-model minimizer (rodopt.exact) sampled on the mesh of `problem`.

    u and ζ are exact at the nodes, the energy is the exact F(u) (not the discrete one),
    and each atom of f is split over the two window starts around it so that its mass
    and its position (the mass-weighted mean) are kept.
    """
    t0 = time.perf_counter()
    ex = exact_simple(problem.mesh.T, problem.u_left)
    x, pairs = problem.mesh.x, problem.windows
    zeta = ex.U(x)
    starts = x[pairs[:, 0]]
    force = np.zeros(starts.size)
    for z, w in ex.atoms:
        k = int(np.clip(np.searchsorted(starts, z) - 1, 0, max(starts.size - 2, 0)))
        theta = (z - starts[k]) / (starts[k + 1] - starts[k]) if starts.size > 1 else 0.0
        force[k] += w * (1 - theta)
        force[k + 1] += w * theta
    return Solution(x=x, u=ex.u(x), zeta=zeta, window_start=starts, window_end=x[pairs[:, 1]],
                    B=zeta[pairs[:, 1]] - zeta[pairs[:, 0]], force=force, energy=ex.energy,
                    result=Result.SUCCESS, status=f"exact ({ex.regime})", iterations=0,
                    build_seconds=0.0, solve_seconds=time.perf_counter() - t0, tol=cfg.solver.tol,
                    per_turn=problem.mesh.per_turn, config=cfg.to_dict(), versions=versions())


#: Peak memory of a solve: about this much per node plus a base (measured, simple model, 100
#: per turn: 121 MB at 2001 nodes, 480 MB at 50001, 807 MB at 100001 → ~7 kB per node; the
#: contact analysis needs more, so twice that is budgeted).
BYTES_PER_NODE = 14e3
BASE_BYTES = 150e6


def _check_memory(T: float, per_turn: int) -> None:
    """Refuse a mesh whose estimated peak memory exceeds this machine's, before building it."""
    nodes = 2 * T * per_turn + 1          # the shift-closed mesh has up to two node families
    need = BASE_BYTES + BYTES_PER_NODE * nodes
    try:
        have = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return
    if need > have:
        raise ConfigError(f"mesh.per_turn: {per_turn} per turn over T = {T:g} is up to {nodes:.3g} nodes, "
                          f"about {need / 1e9:.3g} GB ({BYTES_PER_NODE / 1e3:g} kB per node, measured), more "
                          f"than this machine's {have / 1e9:.3g} GB; lower mesh.per_turn or domain.T")


def _check_box(cfg: Config, mesh, hi: float) -> None:
    """Refuse a box under which no u meets the windows (before IPOPT is called)."""
    if cfg.constraint.kind == "none" or not mesh.pairs.size:
        return
    ends = (cfg.domain.u_left, cfg.domain.u_right)
    # u ≤ hi < 0 makes every window integral negative; u ≤ 0 with B ≥ 0 forces u ≡ 0 on
    # the windows, which cover [0, T], so the ends would have to be 0 as well.
    if hi < 0 or (hi == 0 and any(e != 0 for e in ends)):
        raise InfeasibleError(f"solver.bounds: upper bound {hi} leaves no u with ∫u ≥ 0 over every "
                              f"window (end values {ends[0]}, {ends[1]})")


def _as_config(obj) -> Config:
    if isinstance(obj, Config):
        return obj
    if isinstance(obj, dict):
        return Config.from_dict(obj)
    if isinstance(obj, (str, Path)):
        return Config.from_yaml(obj)
    raise TypeError(f"expected a Problem, Config, dict or YAML path, got {type(obj).__name__}")


def solve(problem, options: SolverOptions | None = None) -> Solution:
    """Solve Problem (A).

    Parameters
    ----------
    problem : Problem, Config, dict or path
        A ready :class:`Problem`, or a configuration (object, dict or YAML file).
    options : SolverOptions, optional
        Only with a :class:`Problem`; a configuration carries its own.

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
    if isinstance(problem, Problem):
        return solve_problem(problem, options, versions=versions())
    cfg = _as_config(problem)
    if options is not None:
        raise TypeError("options go with a Problem; a Config carries its own solver settings")
    return _solve_config(cfg)[1]


def _solve_config(cfg: Config) -> tuple[Problem, Solution]:
    prob, opts = build_problem(cfg)
    if cfg.solver.method == "exact":
        return prob, exact_solution(prob, cfg)
    s = cfg.solver
    try:
        if s.multistart:
            return prob, _multistart(prob, opts, cfg)
        return prob, _single(prob, opts, cfg)
    except ValueError as exc:   # e.g. an initial-guess file that cannot be used
        raise ConfigError(str(exc)) from None


def _single(prob: Problem, opts: SolverOptions, cfg: Config) -> Solution:
    if isinstance(opts.initial_guess, str) and opts.initial_guess == "homotopy":
        return solve_homotopy(prob, opts, cfg.solver.homotopy_steps, config=cfg.to_dict(), versions=versions())
    return solve_problem(prob, opts, config=cfg.to_dict(), versions=versions())


#: Two minima are the same if their energies agree to this (relative) and their atoms match.
SAME_MINIMUM = 1e-6


def _multistart(prob: Problem, opts: SolverOptions, cfg: Config) -> Solution:
    """The configured start plus ``solver.multistart`` smooth random ones; the best non-degenerate wins.

    ``info['multistart']['minima']`` lists the distinct end states (energy and number of
    atoms), each with success, u_max_abs, degenerate (+ reasons), the second-order
    eigenvalue and how many starts reached it.
    """
    s = cfg.solver
    starts = [("initial guess: " + (s.initial_guess if isinstance(s.initial_guess, str) else "array"), None)]
    starts += [(f"perturbed #{k + 1} (seed {s.seed})", g)
               for k, g in enumerate(perturbed_starts(prob, s.multistart, s.seed))]
    minima, sols = [], []
    for label, guess in starts:
        sol = _single(prob, opts if guess is None else replace(opts, initial_guess=guess), cfg)
        an = analyze(effective_problem(prob, sol), sol) if sol.success else None
        d = diagnose(prob, sol, an, refine=s.refine_check, options=opts)
        rec = {"energy": sol.energy, "success": sol.success, "u_min": float(sol.u.min()),
               "u_max": float(sol.u.max()), "u_max_abs": d.u_max_abs,
               "atoms": len(an.atoms) if an is not None else None, "degenerate": d.degenerate,
               "reasons": d.reasons, "min_reduced_hessian_eig": d.min_reduced_hessian_eig,
               "local_min": d.local_min, "iterations": sol.iterations, "starts": [label]}
        same = next((m for m in minima if m["success"] == rec["success"] and m["atoms"] == rec["atoms"]
                     and abs(m["energy"] - rec["energy"]) <= SAME_MINIMUM * max(1.0, abs(rec["energy"]))), None)
        if same is not None:
            same["starts"].append(label)
            continue
        minima.append(rec)
        sols.append(sol)
    ok = [i for i, m in enumerate(minima) if m["success"] and not m["degenerate"]] or \
         [i for i, m in enumerate(minima) if m["success"]] or [0]
    best = min(ok, key=lambda i: minima[i]["energy"])
    order = sorted(range(len(minima)), key=lambda i: (not minima[i]["success"], minima[i]["energy"]))
    info = {**sols[best].info, "multistart": {"starts": len(starts), "seed": s.seed,
                                              "chosen": order.index(best), "minima": [minima[i] for i in order]}}
    return replace(sols[best], info=info)


def check(sol: Solution, problem: Problem | None = None, refine: bool | None = None) -> Analysis:
    """Polish the multipliers, find the atoms of f, run the theory checks and the diagnostics.

    `problem` defaults to the one rebuilt from ``sol.config`` (as stored in solution.nc).
    The unconstrained problem is solved too, for Corollary `cor:contact`, when the
    solution is in contact.  ``refine`` (default: ``solver.refine_check`` of the stored
    config) re-solves on a 2× finer mesh for the degeneracy check.
    """
    if problem is None:
        if not sol.config:
            raise ConfigError("check: this solution carries no config (solved from a Problem); pass the problem")
        problem, _ = build_problem(Config.from_dict(sol.config))
    if problem.mesh.n != sol.x.size:
        raise ConfigError("solution.nc: its nodes do not match the mesh of its stored config")
    B_free = None
    if problem.constrained and sol.force.size and sol.force.max() > 0 and problem.integral is None:
        free = solve_problem(replace(problem, constrained=False), SolverOptions(tol=sol.tol, max_iter=500))
        if free.success:
            z, pairs = free.zeta, problem.mesh.pairs
            B_free = float((z[pairs[:, 1]] - z[pairs[:, 0]]).min())
    solver = sol.config.get("solver", {})
    # with a length or shortening constraint the KKT point is one of Problem (A) with
    # the tension on b (Problem.effective): the contact analysis runs on that problem
    an = analyze(effective_problem(problem, sol), sol, unconstrained_B=B_free,
                 polish_multipliers=solver.get("method") != "exact")
    refine = bool(solver.get("refine_check", False)) if refine is None else refine
    diag = diagnose(problem, sol, an, refine=refine, options=SolverOptions(tol=sol.tol))
    return replace(an, diagnostics=diag.summary())


def verify(sol: Solution, problem: Problem | None = None) -> dict:
    """Solve the structured BVP (rodopt.bvp) from a direct solution and compare the two.

    Tolerances scale with the mesh spacing h: max |u_direct − u_bvp| ≤ h, |ΔF| ≤ h²,
    |Δx0| ≤ h/10, |ΔG| ≤ h (measured at 100 per turn: 7e-6–9e-5, 6e-6–2e-5, 4e-6–4e-5 and
    ≤ 1e-6 on the simple model at T = 4.91635 and 20 and the rod coil).

    Raises
    ------
    ConfigError
        When the solution has no contact interval of positive length.
    """
    if problem is None:
        problem, _ = build_problem(Config.from_dict(sol.config))
    an = check(sol, problem)
    if not np.isfinite(an.x0) or an.x1 - an.x0 <= 0.5 * problem.mesh.h:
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


def write_results(sol: Solution, an: Analysis | None, out_dir: str | Path) -> None:
    """Write ``solution.nc`` and ``summary.json`` (each atomically) into `out_dir`."""
    out = Path(out_dir)
    write_solution_nc(out / "solution.nc", sol, an)
    if an is not None:
        summary = merge_summary(sol.summary(), an.summary())
    else:                         # a failed solve: still say what its last iterate is
        problem, _ = build_problem(Config.from_dict(sol.config)) if sol.config else (None, None)
        summary = sol.summary() if problem is None else {**sol.summary(), **diagnose(problem, sol).summary()}
    write_json(out / "summary.json", summary)


def run(cfg: Config, out_dir: str | Path) -> tuple[Solution, Analysis | None]:
    """Solve `cfg`, analyse the contact force, write ``solution.nc`` and ``summary.json``.

    Bad configurations raise :class:`ConfigError` before anything is written.
    A failed solve still writes both files, with ``success: false`` (and no analysis).
    """
    problem, sol = _solve_config(cfg)
    an = check(sol, problem) if sol.success else None
    write_results(sol, an, out_dir)
    return sol, an
