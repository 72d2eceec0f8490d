"""IPOPT through CasADi: options, initial guesses, status mapping, feasibility re-check."""

from __future__ import annotations

import os
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .mesh import primitive
from .solution import IPOPT_STATUS, Result, Solution
from .transcribe import Problem, Transcription, transcribe

__all__ = ["SolverOptions", "solve_problem", "validate_ipopt_options", "IPOPT_DEFAULTS"]

#: Defaults rodopt sets on IPOPT.  bound_relax_factor = 0: IPOPT's default 1e-8
#: silently relaxes every window to B(u) ≥ −1e-8, which is wrong for a contact
#: problem (FINDINGS.md).
IPOPT_DEFAULTS = {"bound_relax_factor": 0.0, "print_level": 0, "sb": "yes"}


@dataclass(frozen=True)
class SolverOptions:
    """Controls of the direct solver.

    Parameters
    ----------
    tol : float
        IPOPT's ``tol`` (scaled KKT error), default 1e-10.
    max_iter : int
        IPOPT's ``max_iter``, default 3000.
    initial_guess : str or ndarray
        ``'constant'`` (linear between the end values; u ≡ 1 for the paper's
        ends), a path to a previous ``solution.nc`` (interpolated onto this
        mesh), or an array of nodal values.
    ipopt : dict
        Further IPOPT options, validated by :func:`validate_ipopt_options`.
    """

    tol: float = 1e-10
    max_iter: int = 3000
    initial_guess: object = "constant"
    ipopt: dict = field(default_factory=dict)

    def ipopt_options(self, convex: bool = False) -> dict:
        """IPOPT options: rodopt's defaults, then tol/max_iter, then the user's `ipopt`.

        For a convex model (a quadratic program in the simple case) Mehrotra's
        predictor-corrector cuts the iterations (T = 20, 400 per turn: 17 against
        48); on the nonconvex rod model it wanders to escaping states, so it is
        only the default where convexity is known.
        """
        opts = dict(IPOPT_DEFAULTS, tol=self.tol, max_iter=self.max_iter)
        # The constraints are linear by construction (g = A w): say so, IPOPT then
        # evaluates the Jacobian once.
        opts.update(jac_c_constant="yes", jac_d_constant="yes")
        if convex:
            opts["mehrotra_algorithm"] = "yes"
        # Feasibility of the windows is what a contact problem is about: hold the
        # unscaled constraint violation to the same tolerance (IPOPT's 1e-4 is far too loose).
        opts["constr_viol_tol"] = self.tol
        opts.update(self.ipopt)
        return opts


@contextmanager
def _quiet_stdout():
    """Silence C-level stdout (IPOPT prints option documentation on a bad option)."""
    sys.stdout.flush()
    saved = os.dup(1)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
    try:
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def validate_ipopt_options(opts: dict, key: str = "solver.ipopt") -> None:
    """Raise ValueError naming the option and value that IPOPT refuses.

    Each option is tried on a one-variable NLP, so the message names the
    offending option itself rather than the whole set.
    """
    x = ca.SX.sym("x")
    for name, value in opts.items():
        if not isinstance(value, (str, int, float)) or isinstance(value, bool):
            raise ValueError(f"{key}.{name}: IPOPT options take a number or a string, got {value!r}")
        try:
            with _quiet_stdout():
                ca.nlpsol("probe", "ipopt", {"x": x, "f": x ** 2},
                          {"ipopt": {name: value, "print_level": 0, "sb": "yes"}, "print_time": False})
        except RuntimeError as exc:
            text = str(exc)
            why = "unknown IPOPT option" if "No such IPOPT option" in text else \
                  "wrong type" if "type mismatch" in text else "value refused by IPOPT"
            raise ValueError(f"{key}.{name}: {why} (got {value!r})") from None


def initial_values(tr: Transcription, guess) -> np.ndarray:
    """Nodal u for the initial guess `guess` (see :class:`SolverOptions`)."""
    p = tr.problem
    x = p.mesh.x
    if isinstance(guess, np.ndarray):
        u0 = np.asarray(guess, float)
        if u0.shape != x.shape:
            raise ValueError(f"solver.initial_guess: array of shape {u0.shape}, mesh has {x.shape}")
    elif isinstance(guess, str) and guess == "constant":
        u0 = p.u_left + (p.u_right - p.u_left) * x / p.mesh.T
    else:
        from .solution import load
        try:
            prev = load(guess)
        except ValueError as exc:
            raise ValueError(f"solver.initial_guess: {exc}") from None
        prev_model = prev.config.get("model", {}).get("name")
        if prev_model is not None and prev_model != p.model.name:
            raise ValueError(f"solver.initial_guess: {str(guess)!r} is a solution of model "
                             f"{prev_model!r}, not {p.model.name!r}")
        # Map onto this mesh in the scaled coordinate x/T so a start from another T still fits.
        u0 = np.interp(x / p.mesh.T, prev.x / prev.T, prev.u)
    u0 = u0.copy()
    u0[0], u0[-1] = p.u_left, p.u_right
    lo, hi = p.bounds
    return np.clip(u0, lo, hi)


def _feasibility(tr: Transcription, u: np.ndarray, tol: float,
                 lower: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """Recompute ζ and the windows from u alone; check B ≥ lower − tol (or |B − lower| ≤ tol for '=')."""
    p = tr.problem
    zeta = primitive(p.mesh.x, u)
    pairs = p.windows
    B = zeta[pairs[:, 1]] - zeta[pairs[:, 0]]
    # Tolerance relative to the size of the windows' terms: ζ accumulates O(T) of rounding.
    scale = max(1.0, float(np.abs(zeta).max()))
    t = max(10 * tol, 1e-12) * scale
    ok = bool(B.size == 0 or ((B - lower).min() >= -t if p.kind == ">=" else np.abs(B - lower).max() <= t))
    lo, hi = p.bounds
    ok = ok and bool(np.all(u >= lo - t) and np.all(u <= hi + t))
    return zeta, B, ok


def solve_problem(problem: Problem, options: SolverOptions | None = None, *,
                  transcription: Transcription | None = None, lbg=None, config: dict | None = None,
                  versions: dict | None = None) -> Solution:
    """Solve `problem` with IPOPT and return a :class:`Solution`.

    Parameters
    ----------
    problem : Problem
    options : SolverOptions, optional
    transcription : Transcription, optional
        Reuse a transcription (it must belong to `problem`).
    lbg : ndarray, optional
        Lower bounds of the constraint rows (default ``transcription.lbg``);
        perturbing one window's bound gives the sensitivity dF/dε = force.
    config, versions : dict, optional
        Stored with the result.
    """
    options = options or SolverOptions()
    t0 = time.perf_counter()
    tr = transcription or transcribe(problem)
    solver = ca.nlpsol("rodopt", "ipopt", tr.nlp,
                       {"ipopt": options.ipopt_options(problem.model.convex), "print_time": False})
    build = time.perf_counter() - t0

    u0 = initial_values(tr, options.initial_guess)
    t1 = time.perf_counter()
    lbg = tr.lbg if lbg is None else lbg
    out = solver(x0=tr.pack(u0), lbx=tr.lbx, ubx=tr.ubx, lbg=lbg, ubg=tr.ubg)
    seconds = time.perf_counter() - t1
    stats = solver.stats()

    # ---- post-processing: map back to u, ζ and the window forces -----------
    w = np.asarray(out["x"]).ravel()
    u, _ = tr.split(w)
    zeta, B, feasible = _feasibility(tr, u, options.tol, np.asarray(lbg, float)[tr.window_rows])
    lam = np.asarray(out["lam_g"]).ravel()[tr.window_rows]
    force = -lam   # CasADi: lam_g < 0 at an active lower bound, so f = −λ ≥ 0 for ζ_j − ζ_i ≥ 0
    status = stats.get("return_status", "unknown")
    result = IPOPT_STATUS.get(status, Result.ERROR)
    if result is Result.SUCCESS and not feasible:
        result = Result.FEASIBILITY_CHECK_FAILED
    pairs = problem.windows
    x = problem.mesh.x
    return Solution(x=x, u=u, zeta=zeta, window_start=x[pairs[:, 0]], window_end=x[pairs[:, 1]],
                    B=B, force=force, energy=float(out["f"]), result=result, status=status,
                    iterations=int(stats.get("iter_count", 0)), build_seconds=build,
                    solve_seconds=seconds, tol=options.tol, per_turn=problem.mesh.per_turn,
                    config=config or {}, versions=versions or {})
