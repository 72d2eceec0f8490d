"""From a validated :class:`~rodopt.config.Config` to what solves it: a Problem, a Method and SolverOptions.

Everything here checks what needs more than the schema, before anything is solved
or written: the model is sampled (a(u) > 0, finite values), IPOPT options are tried,
the estimated memory is compared with the machine's, a box or a length that no u
can meet is refused, and a start file is read and matched to the model.  Each
failure is a :class:`~rodopt.config.ConfigError` naming the key and the value.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import Config, ConfigError
from .corrector import default_method
from .constraints import CONSTRAINTS, Windows
from .io import load
from .mesh import make_mesh
from .methods import Direct, Exact, FromSimple, Homotopy, Method, Multistart, Warm
from .models import ModelError, make_model
from .solve import SolverOptions, validate_ipopt_options
from .thickness import Thickness, ThicknessContinuation
from .transcribe import Problem

__all__ = ["Setup", "build", "build_problem", "InfeasibleError", "check_memory", "STARTS", "CHECK_MARGIN"]

#: Named starts of ``solver.initial_guess`` (besides a solution.nc path).
STARTS = ("constant", "simple", "homotopy")

#: a(u) is sampled on the end values ± this margin (and within solver.bounds) before solving.
CHECK_MARGIN = 10.0

#: Peak memory of a solve: about this much per node plus a base (measured, simple model, 100
#: per turn: 121 MB at 2001 nodes, 480 MB at 50001, 807 MB at 100001 → ~7 kB per node; the
#: contact analysis needs more, so twice that is budgeted).
BYTES_PER_NODE = 14e3
BASE_BYTES = 150e6


class InfeasibleError(ConfigError):
    """A configuration whose constraints no u can satisfy (found before solving)."""


@dataclass(frozen=True)
class Setup:
    """What a configuration asks for: the problem, the method and the solver controls."""

    problem: Problem
    method: Method
    options: SolverOptions


def check_memory(T: float, per_turn: int) -> None:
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


def build_problem(cfg: Config) -> Problem:
    """The :class:`Problem` of a validated configuration (model sampled, mesh built, constraints checked).

    Raises
    ------
    ConfigError
    """
    m, d, s, c = cfg.model, cfg.domain, cfg.solver, cfg.constraint
    try:
        model = make_model(m.name, m.params, m.a, m.b)
        lo, hi = s.bounds or (None, None)
        lo = -np.inf if lo is None else lo
        hi = np.inf if hi is None else hi
        ends = (d.u_left, d.u_right)
        model.check(max(lo, min(ends) - CHECK_MARGIN), min(hi, max(ends) + CHECK_MARGIN))
    except ModelError as exc:
        raise ConfigError(str(exc)) from None
    check_memory(d.T, cfg.mesh.per_turn)
    try:
        mesh = make_mesh(d.T, cfg.mesh.per_turn, c.window)
        validate_ipopt_options(s.ipopt)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    _check_box(cfg, mesh, hi)
    radius = float(m.params.get("r", 1.0))
    constraints = [] if c.kind == "none" else [Windows(c.kind)]
    for key, cls in CONSTRAINTS.items():
        value = getattr(c, key)
        if value is not None:
            con = cls(float(value), radius)
            why = con.check(mesh, radius)
            if why:
                raise ConfigError(why)
            constraints.append(con)
    if c.thickness is not None:
        if c.kind != ">=":
            raise ConfigError(f"constraint.thickness: a thick rod needs windows '>=' (the order of the turns), "
                              f"not kind {c.kind!r}")
        try:
            constraints.append(Thickness(c.thickness, radius, model=c.thickness_model))
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
    return Problem(model=model, mesh=mesh, u_left=d.u_left, u_right=d.u_right, constraints=tuple(constraints),
                   bounds=(lo, hi), symmetric=s.symmetric)


def _start(cfg: Config, problem: Problem) -> Method:
    """The method for ``solver.initial_guess``: a named start or a solution file of the same model."""
    guess = cfg.solver.initial_guess
    if guess == "constant":
        return default_method(problem)
    if guess == "simple":
        return FromSimple()
    if guess == "homotopy":
        return Homotopy(cfg.solver.homotopy_steps)
    if not Path(guess).is_file():
        raise ConfigError(f"solver.initial_guess: no such file {guess!r} (use one of "
                          f"{', '.join(STARTS)} or a solution.nc)")
    try:
        prev = load(guess)
    except ValueError as exc:
        raise ConfigError(f"solver.initial_guess: {exc}") from None
    prev_model = prev.config.get("model", {}).get("name")
    if prev_model is not None and prev_model != problem.model.name:
        raise ConfigError(f"solver.initial_guess: {str(guess)!r} is a solution of model "
                          f"{prev_model!r}, not {problem.model.name!r}")
    return Warm(prev)


def build(cfg: Config) -> Setup:
    """The :class:`Setup` (problem, method, options) of a validated configuration.

    Raises
    ------
    ConfigError
    """
    problem = build_problem(cfg)
    s = cfg.solver
    options = SolverOptions(tol=s.tol, max_iter=s.max_iter, ipopt=dict(s.ipopt))
    if s.method == "exact":
        if cfg.constraint.thickness is not None:
            raise ConfigError("solver.method: 'exact' is the thin simple model; it does not take constraint.thickness")
        return Setup(problem, Exact(), options)
    method = _start(cfg, problem)
    if s.multistart:
        label = "initial guess: " + s.initial_guess
        method = Multistart(s.multistart, s.seed, method, refine=s.refine_check, label=label)
    if cfg.constraint.thickness is not None:
        # a thick rod from the thin solution, pairing each node with its closest partners
        method = ThicknessContinuation(start=method)
    return Setup(problem, method, options)


def convex(cfg: Config) -> bool:
    """Whether the configured problem is a convex program, without building its mesh."""
    m, c = cfg.model, cfg.constraint
    return bool(make_model(m.name, m.params, m.a, m.b).convex and c.length is None and c.shortening is None
                and (c.thickness is None or c.thickness_model == "pairwise"))
