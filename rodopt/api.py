"""The public entry points: ``solve`` (problem or config → Solution) and ``run`` (config → files)."""

from __future__ import annotations

import platform
from pathlib import Path

import numpy as np

from dataclasses import replace

from .analysis import Analysis, add_analysis, analyze, merge_summary
from .config import Config, ConfigError
from .io import atomic_path, write_json
from .mesh import make_mesh
from .models import ModelError, make_model
from .solution import Solution
from .solve import SolverOptions, solve_problem, validate_ipopt_options
from .transcribe import Problem

__all__ = ["solve", "run", "check", "write_results", "build_problem", "versions", "InfeasibleError"]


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
    try:
        mesh = make_mesh(d.T, cfg.mesh.per_turn, cfg.constraint.window)
        validate_ipopt_options(s.ipopt)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    _check_box(cfg, mesh, hi)
    problem = Problem(model=model, mesh=mesh, u_left=d.u_left, u_right=d.u_right,
                      kind=">=" if cfg.constraint.kind == "none" else cfg.constraint.kind,
                      bounds=(lo, hi), symmetric=s.symmetric, constrained=cfg.constraint.kind != "none")
    guess = s.initial_guess
    if guess != "constant" and not Path(guess).is_file():
        raise ConfigError(f"solver.initial_guess: no such file {guess!r} (use 'constant' or a solution.nc)")
    return problem, SolverOptions(tol=s.tol, max_iter=s.max_iter, initial_guess=guess, ipopt=dict(s.ipopt))


def _check_box(cfg: Config, mesh, hi: float) -> None:
    """Refuse a box under which no u meets the windows (before IPOPT is called)."""
    if cfg.constraint.kind == "none" or not mesh.pairs.size:
        return
    ends = (cfg.domain.u_left, cfg.domain.u_right)
    # u ≤ hi < 0 makes every window integral negative; u ≤ 0 with B ≥ 0 forces u ≡ 0 on
    # the windows, which cover [0, T], so the ends would have to be 0 as well.
    if hi < 0 or (hi == 0 and any(e != 0 for e in ends)) or (cfg.constraint.kind == "=" and hi < 0):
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
    prob, opts = build_problem(cfg)
    try:
        return solve_problem(prob, opts, config=cfg.to_dict(), versions=versions())
    except ValueError as exc:   # e.g. an initial-guess file that cannot be used
        raise ConfigError(str(exc)) from None


def check(sol: Solution, problem: Problem | None = None) -> Analysis:
    """Polish the multipliers, find the atoms of f and run the theory checks.

    `problem` defaults to the one rebuilt from ``sol.config`` (as stored in solution.nc).
    The unconstrained problem is solved too, for Corollary `cor:contact`, when the
    solution is in contact.
    """
    if problem is None:
        problem, _ = build_problem(Config.from_dict(sol.config))
    if problem.mesh.n != sol.x.size:
        raise ConfigError("solution.nc: its nodes do not match the mesh of its stored config")
    B_free = None
    if problem.constrained and sol.force.size and sol.force.max() > 0:
        free = solve_problem(replace(problem, constrained=False), SolverOptions(tol=sol.tol, max_iter=500))
        if free.success:
            z, pairs = free.zeta, problem.mesh.pairs
            B_free = float((z[pairs[:, 1]] - z[pairs[:, 0]]).min())
    return analyze(problem, sol, unconstrained_B=B_free)


def write_results(sol: Solution, an: Analysis | None, out_dir: str | Path) -> None:
    """Write ``solution.nc`` and ``summary.json`` (each atomically) into `out_dir`."""
    out = Path(out_dir)
    ds = sol.to_dataset()
    summary = sol.summary()
    if an is not None:
        ds = add_analysis(ds, sol, an)
        summary = merge_summary(summary, an.summary())
    with atomic_path(out / "solution.nc") as tmp:
        ds.to_netcdf(tmp, engine="h5netcdf")
    write_json(out / "summary.json", summary)


def run(cfg: Config, out_dir: str | Path) -> tuple[Solution, Analysis | None]:
    """Solve `cfg`, analyse the contact force, write ``solution.nc`` and ``summary.json``.

    Bad configurations raise :class:`ConfigError` before anything is written.
    A failed solve still writes both files, with ``success: false`` (and no analysis).
    """
    problem, opts = build_problem(cfg)
    try:
        sol = solve_problem(problem, opts, config=cfg.to_dict(), versions=versions())
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    an = check(sol, problem) if sol.success else None
    write_results(sol, an, out_dir)
    return sol, an
