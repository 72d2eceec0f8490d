"""The IPOPT core: options, the start, one solve of a transcription, status mapping, feasibility re-check.

Strategies (a warm start, a homotopy, a multistart, the exact solution) are
:mod:`rodopt.methods`; this module solves one NLP from one start.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from . import arguments as arg
from .console import checkpoint
from .mesh import primitive, window_integrals
from .solution import IPOPT_STATUS, Result, Solution
from .tolerances import Tolerances
from .transcribe import Problem, Transcription, transcribe

__all__ = ["SolverOptions", "solve_problem", "reporting", "Iterate", "deferred", "validate_ipopt_options",
           "linear_start", "start_values",
           "IPOPT_DEFAULTS", "WARM_IPOPT", "RUNAWAY_U", "RUNAWAY_F"]

#: Defaults rodopt sets on IPOPT.  bound_relax_factor = 0: IPOPT's default 1e-8
#: silently relaxes every window to B(u) ≥ −1e-8, which is wrong for a contact problem.
IPOPT_DEFAULTS = {"bound_relax_factor": 0.0, "print_level": 0, "sb": "yes"}

#: IPOPT options added to a warm start of a nonconvex model.  IPOPT's default
#: mu_init = 0.1 pushes a good start far into the interior: on the rod (r = 2,
#: α = 0.5, 50 per turn, T = 6 … 8 from the solution 0.5 before) warm starts took
#: 291/342/414 iterations with it and 17/18/18 with 1e-6 (cold: 313/360/440).  On
#: the convex simple model Mehrotra's method sets μ itself and no warm option helped
#: (measured: mapped primal 16–22, mapped duals with warm_start_init_point 20, cold
#: 15–20 iterations), so convex models get the primal start alone.
WARM_IPOPT = {"mu_init": 1e-6}


@dataclass(frozen=True)
class SolverOptions:
    """Controls of IPOPT.  The start is the method's data, not a control (:class:`~rodopt.methods.Warm`).

    Parameters
    ----------
    tol : float
        IPOPT's ``tol`` (scaled KKT error), default 1e-10; also ``constr_viol_tol``.
    max_iter : int
        IPOPT's ``max_iter``, default 3000.
    ipopt : dict
        Further IPOPT options, validated by :func:`validate_ipopt_options`.
    """

    tol: float = 1e-10
    max_iter: int = 3000
    ipopt: dict = field(default_factory=dict)

    def __post_init__(self):
        # checked here, not by IPOPT at the first solve (a CasADi RuntimeError far from the cause)
        arg.number(self.tol, "SolverOptions", "tol", positive=True)
        arg.integer(self.max_iter, "SolverOptions", "max_iter", minimum=0)
        arg.require(self.ipopt, dict, "SolverOptions", "ipopt", "a dict of IPOPT options, e.g. {'mu_init': 1e-6}")
        bad = [k for k in self.ipopt if not isinstance(k, str)]
        if bad:
            raise TypeError(f"SolverOptions: ipopt's keys must be IPOPT option names (str), got {arg.got(bad[0])}")
        validate_ipopt_options(self.ipopt, "SolverOptions.ipopt")

    def warm(self, problem: Problem) -> "SolverOptions":
        """These options for a start near the answer (:data:`WARM_IPOPT` unless the problem is convex)."""
        return self if problem.convex else replace(self, ipopt={**WARM_IPOPT, **self.ipopt})

    def ipopt_options(self, convex: bool = False, linear: bool = True, quadratic: bool = False) -> dict:
        """IPOPT options: rodopt's defaults, then tol/max_iter, then the user's `ipopt`.

        For a convex model (a quadratic program in the simple case) Mehrotra's
        predictor-corrector cuts the iterations (T = 20, 400 per turn: 17 against
        48); on the nonconvex rod model it wanders to escaping states, so it is
        only the default where convexity is known.
        """
        opts = dict(IPOPT_DEFAULTS, tol=self.tol, max_iter=self.max_iter)
        # Linear constraints (g = A w): say so, IPOPT then evaluates the Jacobian once.
        # A length or shortening constraint adds nonlinear equality rows: `linear` False.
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


#: (name, value) pairs IPOPT accepted: a sweep of many points probes each option once.
_ACCEPTED: set = set()


def validate_ipopt_options(opts: dict, key: str = "solver.ipopt") -> None:
    """Raise ValueError naming the option and value that IPOPT refuses.

    Each option is tried on a one-variable NLP, so the message names the offending
    option itself rather than the whole set; accepted pairs are remembered.
    """
    x = ca.SX.sym("x")
    for name, value in opts.items():
        if not isinstance(value, (str, int, float)) or isinstance(value, bool):
            raise ValueError(f"{key}.{name}: IPOPT options take a number or a string, got {value!r}")
        if (name, value) in _ACCEPTED:
            continue
        try:
            with _quiet_stdout():
                ca.nlpsol("probe", "ipopt", {"x": x, "f": x ** 2},
                          {"ipopt": {name: value, "print_level": 0, "sb": "yes"}, "print_time": False})
        except RuntimeError as exc:
            text = str(exc)
            why = "unknown IPOPT option" if "No such IPOPT option" in text else \
                  "wrong type" if "type mismatch" in text else "value refused by IPOPT"
            raise ValueError(f"{key}.{name}: {why} (got {value!r})") from None
        _ACCEPTED.add((name, value))


def linear_start(problem: Problem) -> np.ndarray:
    """The default start: u linear between the end values (u ≡ 1 for the paper's ends)."""
    return problem.u_left + (problem.u_right - problem.u_left) * problem.mesh.x / problem.mesh.T


def start_values(problem: Problem, guess=None) -> np.ndarray:
    """Nodal u to start from: the linear start (None), an array on this mesh, or a Solution on any mesh.

    A solution of another T is mapped in the scaled coordinate x/T, so it still fits;
    the ends are set to the problem's end values and the start is clipped to the box.
    """
    x = problem.mesh.x
    if guess is None:
        u0 = linear_start(problem)
    elif isinstance(guess, Solution):
        u0 = np.interp(x / problem.mesh.T, guess.x / guess.T, guess.u)
    else:
        u0 = np.asarray(guess, float)
        if u0.shape != x.shape:
            raise ValueError(f"start: an array of shape {u0.shape}, but the mesh has {x.shape}")
    u0 = u0.copy()
    u0[0], u0[-1] = problem.u_left, problem.u_right
    lo, hi = problem.bounds
    return np.clip(u0, lo, hi)


def solve_problem(problem: Problem, options: SolverOptions | None = None, *, guess=None,
                  transcription: Transcription | None = None, lbg=None, config: dict | None = None,
                  versions: dict | None = None, method: str = "direct") -> Solution:
    """Solve `problem` with IPOPT from one start and return a :class:`Solution`.

    Parameters
    ----------
    problem : Problem
    options : SolverOptions, optional
    guess : ndarray or Solution, optional
        The start (:func:`start_values`); the linear start by default.
    transcription : Transcription, optional
        Reuse a transcription (it must belong to `problem`).
    lbg : ndarray, optional
        Lower bounds of the constraint rows (default ``transcription.lbg``);
        perturbing one window's bound gives the sensitivity dF/dε = force.
    config, versions : dict, optional
        Stored with the result.
    method : str
        The name of the method, recorded in the solution.
    """
    arg.require(problem, Problem, "solve_problem", "problem", "a Problem (rodopt.Problem(model, mesh, ...))")
    arg.require(options, SolverOptions, "solve_problem", "options", "a SolverOptions or None", none=True)
    options = options or SolverOptions()
    checkpoint()                            # a stop the command line was asked for: not one more solve
    t0 = time.perf_counter()
    tr = transcription or transcribe(problem)
    lbg = tr.lbg if lbg is None else np.asarray(lbg, float)
    # A per-iteration callback only when it has work: the progress hook of `reporting`, or
    # stopping the solve when SIGINT/SIGTERM arrives (only the main thread receives them)
    hook = _PROGRESS.get()
    callback = None
    if hook is not None or _holdable():
        callback = _IterationCallback(tr.nlp["x"].shape[0], tr.nlp["g"].shape[0], hook,
                                      (tr.lbx, tr.ubx, lbg, tr.ubg))
    solver = ca.nlpsol("rodopt", "ipopt", tr.nlp,
                       {"ipopt": options.ipopt_options(problem.convex, problem.linear, problem.model.quadratic),
                        # NaN/inf at a trial point is IPOPT's to handle (it cuts the step);
                        # CasADi's warning per evaluation only floods the terminal
                        "print_time": False, "show_eval_warnings": False,
                        **({"iteration_callback": callback} if callback is not None else {})})
    build = time.perf_counter() - t0

    u0 = start_values(problem, guess)
    t1 = time.perf_counter()
    # Ctrl-C or SIGTERM during the solve: held, the solve stopped at its next iteration
    # (User_Requested_Stop), then handed to the caller's handler as this call returns
    # (KeyboardInterrupt for Ctrl-C): an interrupted solve is never reported as a result.
    with deferred() as pending:
        if callback is not None:
            callback.pending = pending
        out = solver(x0=tr.pack(u0), lbx=tr.lbx, ubx=tr.ubx, lbg=lbg, ubg=tr.ubg)
    seconds = time.perf_counter() - t1
    stats = solver.stats()

    # ---- map back: u, then each constraint's multipliers by the names of its rows
    u, _ = tr.split(np.asarray(out["x"]).ravel())
    mesh = problem.mesh
    lam = tr.multipliers(out["lam_g"])
    reports = {c.name: c.invert(mesh, u, lam) for c in problem.constraints}
    force = reports.pop("windows", {}).get("force", np.zeros(0))
    status = stats.get("return_status", "unknown")
    sol = Solution(x=mesh.x, u=u, zeta=primitive(mesh.x, u), window_start=mesh.x[problem.windows[:, 0]],
                   window_end=mesh.x[problem.windows[:, 1]], B=np.zeros(0), force=force, energy=float(out["f"]),
                   result=IPOPT_STATUS.get(status, Result.ERROR), status=status,
                   iterations=int(stats.get("iter_count", 0)), build_seconds=build, solve_seconds=seconds,
                   tol=options.tol, per_turn=mesh.per_turn, config=config or {}, versions=versions or {},
                   constraints={k: v for k, v in reports.items() if v}, method=method)
    return checked(problem, sol, lbg[tr.window_rows])


# ---- the iteration hook of solve_problem -------------------------------------

#: The hook :func:`reporting` installs (None: no per-iteration callback, the default).
_PROGRESS: ContextVar = ContextVar("rodopt_progress", default=None)


@dataclass(frozen=True)
class Iterate:
    """One IPOPT iteration as a :func:`reporting` hook sees it: the iteration number (0 is
    the start), the objective F and, computed when read, the largest violation of a
    constraint or a bound."""

    iteration: int
    objective: float
    _x: object = field(repr=False)
    _g: object = field(repr=False)
    _bounds: tuple = field(repr=False)

    @property
    def infeasibility(self) -> float:
        lbx, ubx, lbg, ubg = self._bounds
        x, g = np.asarray(self._x, float).ravel(), np.asarray(self._g, float).ravel()
        parts = [0.0]
        for v, lo, hi in ((x, lbx, ubx), (g, lbg, ubg)):
            if v.size:
                with np.errstate(invalid="ignore"):
                    parts += [float(np.max(lo - v)), float(np.max(v - hi))]
        return max(p for p in parts if not np.isnan(p))


@contextmanager
def reporting(hook):
    """Call ``hook(Iterate)`` at every IPOPT iteration of the solves in this block (this
    thread or task only).  Off by default; ``rodopt solve`` uses it for its heartbeat.

    A hook that raises is dropped for the rest of that solve; it never stops a solve.
    """
    token = _PROGRESS.set(hook)
    try:
        yield
    finally:
        _PROGRESS.reset(token)


#: The signals :func:`deferred` holds: Ctrl-C and a batch scheduler's stop.
SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def deferred(signals=SIGNALS):
    """Hold `signals` for the block; yield the list that records them as ``(signum, frame)``.

    Around an IPOPT solve (CasADi would otherwise catch the KeyboardInterrupt itself and
    return a status as if the solve had failed) and around the renames that publish a pair
    of result files.  At the end of the block the first signal received is handed to the
    handler that was in place (for SIGINT Python's own, which raises KeyboardInterrupt).

    Yields None when nothing can be held: outside the main thread (only it receives
    signals in Python), or when none of `signals` has a Python handler (ignored, or the
    default action of the operating system, which is left alone).
    """
    if threading.current_thread() is not threading.main_thread():
        yield None
        return
    previous = {s: signal.getsignal(s) for s in signals}
    previous = {s: h for s, h in previous.items() if callable(h)}
    if not previous:
        yield None
        return
    pending: list = []

    def record(signum, frame):
        pending.append((signum, frame))

    for s in previous:
        signal.signal(s, record)
    try:
        yield pending
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        if pending:
            signum, frame = pending[0]
            previous[signum](signum, frame)
            # the command line's handler only records the stop (rodopt.console): it is raised here
            checkpoint()


def _holdable() -> bool:
    """Whether a solve here can hold SIGINT/SIGTERM: the main thread with a Python handler."""
    return threading.current_thread() is threading.main_thread() and any(
        callable(signal.getsignal(s)) for s in SIGNALS)


class _IterationCallback(ca.Callback):
    """CasADi's ``iteration_callback``: calls the hook, and returns 1 (IPOPT stops with
    User_Requested_Stop) once a held signal is pending."""

    def __init__(self, nx: int, ng: int, hook, bounds):
        ca.Callback.__init__(self)
        self.nx, self.ng, self.hook, self.bounds = nx, ng, hook, bounds
        self.pending, self.k = None, 0
        self.construct("rodopt_iteration", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        # only what is read is copied at every iteration: f, and x and g for a hook
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name == "x" and self.hook is not None:
            return ca.Sparsity.dense(self.nx)
        if name == "g" and self.hook is not None:
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        if self.hook is not None:
            try:
                self.hook(Iterate(self.k, float(arg[1]), arg[0], arg[2], self.bounds))
            except Exception:
                self.hook = None
        self.k += 1
        return [1 if self.pending else 0]


#: A failed solve whose iterate has ``|u|`` or −F beyond these has run away (IPOPT's own
#: diverging_iterates_tol is 1e20).  b(u) = −u⁴: ``|u|`` = 1.9e9, F = −2.8e35 after 200
#: iterations; b(u) = −eᵘ: F = −3.8e21 at a failed step computation.
RUNAWAY_U, RUNAWAY_F = 1e6, 1e12


def checked(problem: Problem, sol: Solution, window_lower: np.ndarray | None = None) -> Solution:
    """`sol` with B recomputed from u alone and its result corrected by what the recomputation shows.

    IPOPT's own success is not trusted: every window (against `window_lower`, default 0),
    the box and every other constraint is re-checked from u with
    :attr:`Tolerances.feasibility`; a failed solve whose iterate ran away is DIVERGING.
    """
    x, u, zeta = sol.x, sol.u, sol.zeta
    B = window_integrals(x, u, problem.windows, zeta)
    t = Tolerances.for_solution(sol.tol, x, u, zeta).feasibility
    gap = B - (0.0 if window_lower is None else window_lower)
    ok = not B.size or bool(gap.min() >= -t if problem.kind == ">=" else np.abs(gap).max() <= t)
    lo, hi = problem.bounds
    ok = ok and bool(np.all(u >= lo - t) and np.all(u <= hi + t))
    ok = ok and all(c.feasible(problem.mesh, u, sol.constraints.get(c.name, {}), sol.tol)
                    for c in problem.constraints)
    result = sol.result
    if result is Result.SUCCESS and not ok:
        result = Result.FEASIBILITY_CHECK_FAILED
    if not result.ok and result is not Result.ACCEPTABLE and _runaway(u, sol.energy):
        # IPOPT stops at max_iter or a failed step long before its own divergence
        # test (|x| > 1e20) fires; what the user needs to hear is "not bounded below"
        result = Result.DIVERGING
    return replace(sol, B=B, result=result)


def _runaway(u: np.ndarray, energy: float) -> bool:
    return bool(np.abs(u).max() > RUNAWAY_U or not np.isfinite(energy) or energy < -RUNAWAY_F)
