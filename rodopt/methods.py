"""Ways to solve a :class:`~rodopt.transcribe.Problem`, as objects: each ``solve(problem, options) -> Solution``.

The problem is data, the method a strategy, the :class:`~rodopt.solve.SolverOptions`
the controls (the pattern of optimistix and diffrax).  A start is data of a method
(``Direct(guess)``, ``Warm(guess)``), never a control.

- :class:`Direct` — IPOPT from a start (the linear one by default);
- :class:`Warm` — IPOPT from a nearby solution, with a small initial barrier unless convex;
- :class:`FromSimple` — solve the simple model on the same mesh first, start from it;
- :class:`Homotopy` — continue from the simple model to the target model in steps;
- :class:`Multistart` — an inner method plus smooth random starts; the best non-degenerate end state;
- :class:`Exact` — the simple model's semi-analytic minimizer sampled on the mesh (no solve).

A new method (continuation, an active-set corrector) is one more class here.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from .exact import exact_simple
from .mesh import window_integrals
from .models import make_model
from .solution import HomotopyPath, HomotopyStep, Minimum, MultistartRecord, Result, Solution, SolvePath
from .solve import SolverOptions, linear_start, solve_problem
from .tolerances import Tolerances
from .transcribe import Problem

__all__ = ["Method", "Direct", "Warm", "FromSimple", "Homotopy", "Multistart", "Exact", "perturbed_starts",
           "SAME_MINIMUM", "NOT_ASSESSED"]


class Method:
    """Base class of the solve methods."""

    #: Recorded as ``Solution.method``.
    name = "method"

    def accepts(self, problem: Problem) -> str | None:
        """Why this method cannot solve `problem` (None when it can).

        The one statement of a method's scope: a method that refuses a problem raises or falls
        back with this reason, and a caller choosing among methods asks it first (the base
        class accepts every problem).
        """
        return None

    def solve(self, problem: Problem, options: SolverOptions | None = None) -> Solution:
        """Solve `problem` under `options`; check ``success`` of the result."""
        raise NotImplementedError


@dataclass(frozen=True)
class Direct(Method):
    """IPOPT on the transcription from one start.

    Parameters
    ----------
    guess : ndarray or Solution, optional
        Nodal u on the problem's mesh, or a solution on any mesh (mapped in x/T); the
        linear start between the end values by default.
    """

    guess: object = None
    name = "direct"

    def solve(self, problem, options=None):
        return solve_problem(problem, options, guess=self.guess, method=self.name)


@dataclass(frozen=True)
class Warm(Method):
    """IPOPT from a nearby solution (a previous T, a restart): :meth:`SolverOptions.warm` options.

    Parameters
    ----------
    guess : ndarray or Solution
    """

    guess: object
    name = "warm"

    def solve(self, problem, options=None):
        return solve_problem(problem, (options or SolverOptions()).warm(problem), guess=self.guess,
                             method=self.name)


@dataclass(frozen=True)
class FromSimple(Method):
    """Start from the simple model's solution on the same mesh and constraints."""

    name = "simple-start"

    def solve(self, problem, options=None):
        first = solve_problem(replace(problem, model=make_model("simple")), options)
        return solve_problem(problem, options, guess=first.u, method=self.name)


@dataclass(frozen=True)
class Homotopy(Method):
    """Continue from the simple model (s = 0) to ``problem.model`` (s = 1), each step warm-started.

    a_s = (1 − s) a_simple + s a and b_s likewise, for s = 0, 1/steps, …, 1.  Each step
    starts from the last one that succeeded (the first from `start`).  The solution's
    ``start`` records the path and ``contact_lost_at``, the first s without contact after a
    step with contact.

    Parameters
    ----------
    steps : int
    start : Method, optional
        How the s = 0 problem is solved (default :class:`Direct`).
    """

    steps: int = 10
    start: Method | None = None
    name = "homotopy"

    def solve(self, problem, options=None):
        options = options or SolverOptions()
        simple, target = make_model("simple"), problem.model
        path, guess, lost = [], None, None
        contact_mass = Tolerances(options.tol, problem.mesh.h).contact_mass
        for k in range(self.steps + 1):
            s = k / self.steps
            step = replace(problem, model=target if k == self.steps else simple.blend(target, s))
            if k == 0:
                sol = (self.start or Direct()).solve(step, options)
            else:
                sol = Warm(guess).solve(step, options)
            mass = float(sol.force.sum()) if sol.force.size else 0.0
            contact = bool(mass > contact_mass)
            if path and path[-1].contact and not contact and lost is None:
                lost = s
            path.append(HomotopyStep(s, sol.energy, sol.iterations, sol.success, contact, mass,
                                     float(np.abs(sol.u).max())))
            if sol.success or guess is None:
                guess = sol.u
        total = sum(p.iterations for p in path)
        return replace(sol, start=HomotopyPath(self.steps, path, lost, total), iterations=total, method=self.name)


def perturbed_starts(problem: Problem, count: int, seed: int = 0, amplitude: float = 2.0,
                     modes: int = 8) -> list[np.ndarray]:
    """`count` smooth random starts: the linear start plus Σ_k c_k sin(kπx/T)/k, c_k ~ N(0, amplitude²).

    A fixed `seed` makes a multistart reproducible; amplitude 2 puts about half of
    the starts below u = −1 somewhere, where the rod model's escapes begin.
    """
    rng = np.random.default_rng(seed)
    k = np.arange(1, modes + 1)
    basis = np.sin(np.pi * np.outer(problem.mesh.x / problem.mesh.T, k)) / k
    base = linear_start(problem)
    return [base + basis @ (amplitude * rng.standard_normal(modes)) for _ in range(count)]


#: Two end states are the same minimum if their energies agree to this (relative) and their atoms match.
SAME_MINIMUM = 1e-6

#: The reason a :class:`Multistart` without `assess` records for each end state.
NOT_ASSESSED = "not diagnosed (Multistart without assess): told apart by success and energy only"


@dataclass(frozen=True)
class Multistart(Method):
    """`inner` plus `k` smooth random starts (:func:`perturbed_starts`); the best non-degenerate end state wins.

    Each end state is judged by `assess` (:func:`rodopt.diagnostics.assess_end_state`: measured
    and diagnosed — escape, box, second order); the solution's ``multistart`` lists the distinct
    ones (:class:`~rodopt.solution.Minimum`), best first.  The diagnosis is passed in, not
    called from here, so that the methods stand below the analysis that judges their results
    (:func:`rodopt.build.build` passes it for ``solver.multistart``).

    Parameters
    ----------
    k : int
    seed : int
    inner : Method, optional
        The first start (default :class:`Direct`).
    refine : bool
        Also re-solve each end state on a 2× finer mesh in the diagnosis (passed to `assess`).
    label : str
        How the inner start is named in the record.
    assess : callable, optional
        ``assess(problem, sol, options, refine) -> (atoms, diagnostics)``: the number of atoms
        (None when not measured) and a :class:`~rodopt.analysis.Diagnostics`.  Without it the
        end states are told apart by success and energy alone, and each record says so in its
        ``reasons`` (nothing is called degenerate that was not diagnosed).
    """

    k: int = 8
    seed: int = 0
    inner: Method | None = None
    refine: bool = False
    label: str = "initial guess: constant"
    assess: Callable | None = None
    name = "multistart"

    def solve(self, problem, options=None):
        options = options or SolverOptions()
        starts = [(self.label, self.inner or Direct())]
        starts += [(f"perturbed #{i + 1} (seed {self.seed})", Direct(g))
                   for i, g in enumerate(perturbed_starts(problem, self.k, self.seed))]
        minima, sols = [], []
        for label, method in starts:
            sol = method.solve(problem, options)
            if self.assess is None:
                rec = Minimum(sol.energy, sol.success, float(sol.u.min()), float(sol.u.max()),
                              float(np.abs(sol.u).max()), None, False, [NOT_ASSESSED], None, None,
                              sol.iterations, [label])
            else:
                atoms, d = self.assess(problem, sol, options, self.refine)
                rec = Minimum(sol.energy, sol.success, float(sol.u.min()), float(sol.u.max()), d.u_max_abs,
                              atoms, d.degenerate, d.reasons, d.min_reduced_hessian_eig, d.local_min,
                              sol.iterations, [label])
            same = next((m for m in minima if m.success == rec.success and m.atoms == rec.atoms
                         and abs(m.energy - rec.energy) <= SAME_MINIMUM * max(1.0, abs(rec.energy))), None)
            if same is not None:
                same.starts.append(label)
                continue
            minima.append(rec)
            sols.append(sol)
        ok = [i for i, m in enumerate(minima) if m.success and not m.degenerate] or \
             [i for i, m in enumerate(minima) if m.success] or [0]
        best = min(ok, key=lambda i: minima[i].energy)
        order = sorted(range(len(minima)), key=lambda i: (not minima[i].success, minima[i].energy))
        record = MultistartRecord(len(starts), self.seed, order.index(best), [minima[i] for i in order])
        return replace(sols[best], multistart=record, method=self.name)


def _is_simple(problem: Problem) -> bool:
    """a = 1/2 and b = (u + 1)²/2 (sampled; the exact solution is for that model only)."""
    u = np.linspace(-3.0, 3.0, 13)
    m = problem.model
    with np.errstate(all="ignore"):
        return bool(np.allclose(m.evaluate("a", u), 0.5, rtol=0, atol=1e-14)
                    and np.allclose(m.evaluate("b", u), 0.5 * (u + 1) ** 2, rtol=0, atol=1e-12))


@dataclass(frozen=True)
class Exact(Method):
    """The exact simple-model minimizer (:func:`rodopt.exact.exact_simple`) sampled on the mesh.

    u and ζ are exact at the nodes, the energy is the exact F(u) (not the discrete one),
    and each atom of f is split over the two window starts around it so that its mass
    and its position (the mass-weighted mean) are kept.  Only for the simple model with
    ``>=`` windows of length 1 and equal end values.
    """

    name = "exact"

    def accepts(self, problem):
        if not _is_simple(problem) or problem.kind != ">=" or problem.mesh.window != 1 or \
                problem.u_left != problem.u_right or problem.integrals or problem.symmetric:
            return "'exact' is the simple model with '>=' windows of length 1, equal end values and no other constraint"
        return None

    def solve(self, problem, options=None):
        options = options or SolverOptions()
        why = self.accepts(problem)
        if why is not None:
            raise ValueError(f"solver.method: {why}")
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
                        B=window_integrals(x, None, pairs, zeta), force=force, energy=ex.energy,
                        result=Result.SUCCESS, status=f"exact ({ex.regime})", iterations=0,
                        build_seconds=0.0, solve_seconds=time.perf_counter() - t0, tol=options.tol,
                        per_turn=problem.mesh.per_turn, method=self.name, path=SolvePath.CLOSED_FORM)
