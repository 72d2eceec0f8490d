"""Is a solution what it claims to be?  Escapes, refinement, box bounds, second order.

The rod model is not coercive: a(u) = 1/(4π²(1+u²)^{5/2}) decays like ``|u|``⁻⁵ and
b → −2α as u → −∞, so steep excursions of u cost almost nothing and a direct solve
can end in an "escape": a state with ``|u|`` in the tens or millions whose discrete
energy depends on the mesh.  Such a state is a KKT point of the discrete problem,
not a rod; :func:`diagnose` labels it ``degenerate`` with the reasons, and says
whether a KKT point is a certified strict local minimizer.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import scipy.sparse as sp

from .analysis import Analysis, Diagnostics, measure
from .kkt import second_order
from .mesh import make_mesh
from .solve import SolverOptions, solve_problem
from .theory import coil_stability
from .tolerances import Tolerances

__all__ = ["diagnose", "assess_end_state", "escape_threshold", "A_DROP", "REFINE_TOL"]

#: ``|u|`` is an escape once a(u) has fallen below this fraction of a(0).
A_DROP = 1e-3
#: Relative energy change under a 2× refinement that flags a mesh-dependent state.
#: A resolved solution changes by O(h²) (simple model, T = 20, 100 → 200 per turn: 1.5e-5).
REFINE_TOL = 1e-3


def escape_threshold(model) -> float:
    """Smallest ``|u|`` with a(u) ≤ A_DROP · a(0), scanning ``|u|`` ≤ 1e6 (inf if there is none).

    For the rod this is (1 + u²)^{5/2} = 1000, ``|u|`` = 3.85.
    """
    mag = np.geomspace(1e-3, 1e6, 4000)
    u = np.concatenate([-mag, mag])
    with np.errstate(all="ignore"):
        a = model.evaluate("a", u)
        a0 = float(model.evaluate("a", np.zeros(1))[0])
    bad = ~(a > A_DROP * a0)
    return float(np.abs(u[bad]).min()) if bad.any() else float("inf")


def _refined(problem, sol, options):
    """Re-solve on the mesh with twice the nodes per turn, from `sol` interpolated."""
    m = problem.mesh
    fine = replace(problem, mesh=make_mesh(m.T, 2 * m.per_turn, m.window))
    opts = options or SolverOptions(tol=sol.tol)
    guess = np.interp(fine.mesh.x, sol.x, sol.u)
    s2 = solve_problem(fine, opts, guess=guess)
    atoms = len(measure(fine.effective(s2.constraints), s2).atoms) if s2.success else None
    return s2, atoms


def diagnose(problem, sol, an: Analysis | None = None, refine: bool = False,
             options: SolverOptions | None = None) -> Diagnostics:
    """Degeneracy flags, the second-order check and the coil's stability for `sol`.

    Parameters
    ----------
    problem : Problem
    sol : Solution
    an : Analysis, optional
        Its analysis (polished KKT point and atoms); the second-order check needs it.
    refine : bool
        Also re-solve on a 2× finer mesh and compare energy and atoms (costs a solve).
    options : SolverOptions, optional
        Solver controls for the refined solve.
    """
    reasons = []
    u = an.kkt.u if an is not None else sol.u
    umax = float(np.abs(u).max())
    thr = escape_threshold(problem.model)
    if umax > thr:
        reasons.append(f"|u| reaches {umax:.4g} > {thr:.3g}, where a(u) < {A_DROP:g}·a(0): an escape of the "
                       "non-coercive model (a → 0 as |u| → ∞), not a resolved rod state")
    lo, hi = problem.bounds
    tol = Tolerances(sol.tol, problem.mesh.h, max(1.0, umax)).box
    box = int(np.sum((sol.u <= lo + tol) | (sol.u >= hi - tol)) - np.sum(
        [(v <= lo + tol) or (v >= hi - tol) for v in (problem.u_left, problem.u_right)]))
    if box > 0:
        reasons.append(f"a box bound of solver.bounds [{lo:g}, {hi:g}] is active at {box} nodes: "
                       "the answer is set by the box, not by the energy")
    ref = None
    if refine and sol.success:
        s2, atoms2 = _refined(problem, sol, options)
        atoms1 = len(an.atoms) if an is not None else None
        dE = float(s2.energy - sol.energy)
        ref = {"per_turn": 2 * problem.mesh.per_turn, "success": s2.success, "energy": s2.energy,
               "energy_change": dE, "atoms": atoms2, "u_max_abs": float(np.abs(s2.u).max())}
        if not s2.success:
            reasons.append(f"the 2× refined solve failed ({s2.status})")
        else:
            if abs(dE) > REFINE_TOL * max(1.0, abs(sol.energy)):
                reasons.append(f"the energy changes by {dE:.3g} under 2× refinement (tolerance "
                               f"{REFINE_TOL:g}·max(1, |F|)): the state depends on the mesh")
            if atoms1 is not None and atoms2 != atoms1:
                reasons.append(f"the number of atoms changes {atoms1} → {atoms2} under 2× refinement")
    eig, local, so = None, None, None
    if an is not None:
        # the Lagrangian's Hessian is the effective problem's; the gradients of the other
        # equality constraints (a length) join the null-space rows
        grads = [g for g in (c.gradient(problem.mesh, an.kkt.u) for c in problem.constraints) if g is not None]
        so = second_order(problem.effective(sol.constraints), an.kkt.u, an.force,
                          extra_rows=sp.vstack(grads).tocsr() if grads else None, tol=sol.tol,
                          # the verdict is about the given solution: the larger of its residual and
                          # the polished point's bounds how far the exact KKT point may lie
                          residual=max(float(an.kkt.residual_before["stationarity"]),
                                       float(an.kkt.residual_after["stationarity"])))
        eig, local = so.min_eig, so.local_min
    return Diagnostics(bool(reasons), reasons, umax, thr, max(box, 0), eig, local,
                       coil_stability(problem.model), ref,
                       second_order=None if so is None else so.verdict,
                       second_order_reason=None if so is None else so.reason,
                       morse_index=None if so is None else so.morse_index,
                       saddle_direction=None if so is None else so.direction)


def assess_end_state(problem, sol, options: SolverOptions | None = None, refine: bool = False):
    """(atoms, :class:`~rodopt.analysis.Diagnostics`) of one end state of a multistart.

    The judgement :class:`~rodopt.methods.Multistart` is given (its ``assess``): the contact
    force measured on the effective problem (None atoms for a failed solve) and :func:`diagnose`.
    """
    an = measure(problem.effective(sol.constraints), sol) if sol.success else None
    d = diagnose(problem, sol, an, refine=refine, options=options)
    return (len(an.atoms) if an is not None else None), d
