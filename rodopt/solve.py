"""IPOPT through CasADi: options, initial guesses, status mapping, feasibility re-check."""

from __future__ import annotations

import os
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from .mesh import primitive
from .solution import IPOPT_STATUS, Result, Solution
from .transcribe import Problem, Transcription, integral_cells, transcribe

__all__ = ["SolverOptions", "solve_problem", "solve_homotopy", "perturbed_starts", "validate_ipopt_options",
           "IPOPT_DEFAULTS", "WARM_IPOPT", "STARTS"]

#: Defaults rodopt sets on IPOPT.  bound_relax_factor = 0: IPOPT's default 1e-8
#: silently relaxes every window to B(u) ≥ −1e-8, which is wrong for a contact
#: problem (FINDINGS.md).
IPOPT_DEFAULTS = {"bound_relax_factor": 0.0, "print_level": 0, "sb": "yes"}

#: IPOPT options added to a warm start of a nonconvex model.  IPOPT's default
#: mu_init = 0.1 pushes a good start far into the interior: on the rod (r = 2,
#: α = 0.5, 50 per turn, T = 6 … 8 from the solution 0.5 before) warm starts took
#: 291/342/414 iterations with it and 17/18/18 with 1e-6 (cold: 313/360/440).  On
#: the convex simple model Mehrotra's method sets μ itself and no warm option helped
#: (measured: mapped primal 16–22, mapped duals with warm_start_init_point 20, cold
#: 15–20 iterations), so convex models get the primal start alone.
WARM_IPOPT = {"mu_init": 1e-6}

#: Named initial guesses (besides a solution.nc path).
STARTS = ("constant", "simple", "homotopy")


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
        ends), ``'simple'`` (the simple model's solution on the same mesh),
        ``'homotopy'`` (see :func:`solve_homotopy`; only through that function
        or a config), a path to a previous ``solution.nc`` (interpolated onto
        this mesh), or an array of nodal values.
    ipopt : dict
        Further IPOPT options, validated by :func:`validate_ipopt_options`.
    """

    tol: float = 1e-10
    max_iter: int = 3000
    initial_guess: object = "constant"
    ipopt: dict = field(default_factory=dict)

    def ipopt_options(self, convex: bool = False, linear: bool = True, quadratic: bool = False) -> dict:
        """IPOPT options: rodopt's defaults, then tol/max_iter, then the user's `ipopt`.

        For a convex model (a quadratic program in the simple case) Mehrotra's
        predictor-corrector cuts the iterations (T = 20, 400 per turn: 17 against
        48); on the nonconvex rod model it wanders to escaping states, so it is
        only the default where convexity is known.
        """
        opts = dict(IPOPT_DEFAULTS, tol=self.tol, max_iter=self.max_iter)
        # The constraints are linear by construction (g = A w): say so, IPOPT then
        # evaluates the Jacobian once.
        # (A length or shortening constraint adds nonlinear equality rows: `linear` False.)
        opts.update(jac_c_constant="yes" if linear else "no", jac_d_constant="yes")
        if convex:
            opts["mehrotra_algorithm"] = "yes"
        if quadratic and linear:
            # a quadratic energy with linear constraints: the Lagrangian's Hessian is constant
            # (T = 20, 100/200 per turn: 0.81 → 0.72 s and 1.55 → 1.42 s, same iterates)
            opts["hessian_constant"] = "yes"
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


def linear_start(problem: Problem) -> np.ndarray:
    """The ``'constant'`` start: u linear between the end values (u ≡ 1 for the paper's ends)."""
    return problem.u_left + (problem.u_right - problem.u_left) * problem.mesh.x / problem.mesh.T


def initial_values(tr: Transcription, guess) -> np.ndarray:
    """Nodal u for the initial guess `guess` (see :class:`SolverOptions`)."""
    p = tr.problem
    x = p.mesh.x
    if isinstance(guess, np.ndarray):
        u0 = np.asarray(guess, float)
        if u0.shape != x.shape:
            raise ValueError(f"solver.initial_guess: array of shape {u0.shape}, mesh has {x.shape}")
    elif isinstance(guess, str) and guess == "constant":
        u0 = linear_start(p)
    elif isinstance(guess, str) and guess == "simple":
        from .models import make_model
        u0 = solve_problem(replace(p, model=make_model("simple"))).u
    elif isinstance(guess, str) and guess == "homotopy":
        raise ValueError("solver.initial_guess: 'homotopy' is a path of solves; use solve_homotopy")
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
                       {"ipopt": options.ipopt_options(problem.convex, problem.integral is None,
                                                       problem.model.quadratic),
                        # NaN/inf at a trial point is IPOPT's to handle (it cuts the step);
                        # CasADi's warning per evaluation only floods the terminal
                        "print_time": False, "show_eval_warnings": False})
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
    info = {}
    if problem.integral is not None:
        # τ = −λ of the fixed end value S_N: ∇F = τ ∇I, and τ = dF*/d(value)
        kind, value = problem.integral
        achieved = float(integral_cells(problem, u).sum())
        tension = -float(np.asarray(out["lam_x"]).ravel()[-1])
        info["constraint"] = {kind: {"value": float(value), "achieved": achieved, "tension": tension}}
        feasible = feasible and abs(achieved - value) <= max(10 * options.tol, 1e-12) * max(1.0, abs(value))
    if result is Result.SUCCESS and not feasible:
        result = Result.FEASIBILITY_CHECK_FAILED
    energy = float(out["f"])
    if not result.ok and result is not Result.ACCEPTABLE and _runaway(u, energy):
        # IPOPT stops at max_iter or a failed step long before its own divergence
        # test (|x| > 1e20) fires; what the user needs to hear is "not bounded below"
        result = Result.DIVERGING
    pairs = problem.windows
    x = problem.mesh.x
    return Solution(x=x, u=u, zeta=zeta, window_start=x[pairs[:, 0]], window_end=x[pairs[:, 1]],
                    B=B, force=force, energy=energy, result=result, status=status,
                    iterations=int(stats.get("iter_count", 0)), build_seconds=build,
                    solve_seconds=seconds, tol=options.tol, per_turn=problem.mesh.per_turn,
                    config=config or {}, versions=versions or {}, info=info)


#: A failed solve whose iterate has |u| or −F beyond these has run away (IPOPT's own
#: diverging_iterates_tol is 1e20).  b(u) = −u⁴: |u| = 1.9e9, F = −2.8e35 after 200
#: iterations; b(u) = −eᵘ: F = −3.8e21 at a failed step computation.
RUNAWAY_U, RUNAWAY_F = 1e6, 1e12


def _runaway(u: np.ndarray, energy: float) -> bool:
    return bool(np.abs(u).max() > RUNAWAY_U or not np.isfinite(energy) or energy < -RUNAWAY_F)


def warm_options(problem: Problem, options: SolverOptions, guess) -> SolverOptions:
    """`options` for a start from a nearby solution `guess` (WARM_IPOPT unless convex)."""
    ipopt = options.ipopt if problem.convex else {**WARM_IPOPT, **options.ipopt}
    return replace(options, initial_guess=guess, ipopt=ipopt)


def solve_homotopy(problem: Problem, options: SolverOptions | None = None, steps: int = 10, *,
                   config: dict | None = None, versions: dict | None = None) -> Solution:
    """Continue from the simple model (s = 0) to ``problem.model`` (s = 1), warm-started.

    a_s = (1 − s) a_simple + s a and b_s likewise, for s = 0, 1/steps, …, 1.  Each
    solve starts from the previous one.  ``info['start']`` records the path (s,
    energy, iterations, contact mass, u_max_abs) and ``contact_lost_at``, the first s
    without contact after a step with contact (FINDINGS.md: the paper's rod loses
    it near s = 0.7).
    """
    from .models import make_model
    options = options or SolverOptions()
    simple = make_model("simple")
    target = problem.model
    path, guess, lost = [], options.initial_guess, None
    if isinstance(guess, str) and guess == "homotopy":
        guess = "constant"
    for k in range(steps + 1):
        s = k / steps
        model = target if k == steps else simple.blend(target, s)
        step = replace(problem, model=model)
        # each step from the last solution that succeeded (the first from the configured start)
        opts = replace(options, initial_guess=guess) if k == 0 else warm_options(step, options, guess)
        sol = solve_problem(step, opts, config=config, versions=versions)
        mass = float(sol.force.sum()) if sol.force.size else 0.0
        contact = bool(mass > 1e3 * sol.tol)
        if path and path[-1]["contact"] and not contact and lost is None:
            lost = s
        path.append({"s": s, "energy": sol.energy, "iterations": sol.iterations, "success": sol.success,
                     "contact": contact, "contact_mass": mass, "u_max_abs": float(np.abs(sol.u).max())})
        if sol.success:
            guess = sol.u
    total = sum(p["iterations"] for p in path)
    info = {**sol.info, "start": {"kind": "homotopy", "steps": steps, "path": path, "contact_lost_at": lost,
                                  "iterations": total}}
    return replace(sol, info=info, iterations=total)


def perturbed_starts(problem: Problem, count: int, seed: int = 0, amplitude: float = 2.0,
                     modes: int = 8) -> list[np.ndarray]:
    """`count` smooth random starts: the constant start plus Σ_k c_k sin(kπx/T)/k, c_k ~ N(0, amplitude²).

    A fixed `seed` makes a multistart reproducible; amplitude 2 puts about half of
    the starts below u = −1 somewhere, where the rod model's escapes begin.
    """
    rng = np.random.default_rng(seed)
    k = np.arange(1, modes + 1)
    basis = np.sin(np.pi * np.outer(problem.mesh.x / problem.mesh.T, k)) / k
    base = linear_start(problem)
    return [base + basis @ (amplitude * rng.standard_normal(modes)) for _ in range(count)]
