"""Is a solution what it claims to be?  Escapes, refinement, box bounds, second order.

The rod model is not coercive: a(u) = 1/(4π²(1+u²)^{5/2}) decays like |u|⁻⁵ and
b → −2α as u → −∞, so steep excursions of u cost almost nothing and a direct solve
can end in an "escape": a state with |u| in the tens or millions whose discrete
energy depends on the mesh (FINDINGS.md).  Such a state is a KKT point of the
discrete problem, not a rod; :func:`diagnose` labels it ``degenerate`` with the
reasons, and says whether a KKT point is a certified strict local minimizer.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .kkt import second_order
from .mesh import make_mesh
from .theory import coil_stability
from .transcribe import integral_gradient

__all__ = ["Diagnostics", "diagnose", "effective_problem", "escape_threshold", "A_DROP", "REFINE_TOL"]

#: |u| is an escape once a(u) has fallen below this fraction of a(0).
A_DROP = 1e-3
#: Relative energy change under a 2× refinement that flags a mesh-dependent state.
#: A resolved solution changes by O(h²) (simple model, T = 20, 100 → 200 per turn: 1.5e-5).
REFINE_TOL = 1e-3


def escape_threshold(model) -> float:
    """Smallest |u| with a(u) ≤ A_DROP · a(0), scanning |u| ≤ 1e6 (inf if there is none).

    For the rod this is (1 + u²)^{5/2} = 1000, |u| = 3.85.
    """
    mag = np.geomspace(1e-3, 1e6, 4000)
    u = np.concatenate([-mag, mag])
    with np.errstate(all="ignore"):
        a = model.evaluate("a", u)
        a0 = float(model.evaluate("a", np.zeros(1))[0])
    bad = ~(a > A_DROP * a0)
    return float(np.abs(u[bad]).min()) if bad.any() else float("inf")


@dataclass(frozen=True)
class Diagnostics:
    """What :func:`diagnose` found; ``summary()`` is the ``diagnostics`` block of summary.json.

    Attributes
    ----------
    degenerate : bool
        The state is an escape or an artefact (see `reasons`), not a physical minimizer.
    reasons : list of str
        Each reason in words, with its numbers.
    u_max_abs, escape_threshold : float
    box_active : int
        Nodes at a box bound of ``solver.bounds``.
    min_reduced_hessian_eig : float or None
        Smallest eigenvalue of the reduced Hessian (``kkt.second_order``); None without
        an analysis.
    local_min : bool or None
        Strict local minimizer certified by the second-order check.
    coil : dict
        :func:`rodopt.theory.coil_stability` of the model.
    refine : dict or None
        Energy and atoms on the 2× refined mesh (``solver.refine_check``).
    """

    degenerate: bool
    reasons: list = field(default_factory=list)
    u_max_abs: float = 0.0
    escape_threshold: float = float("inf")
    box_active: int = 0
    min_reduced_hessian_eig: float | None = None
    local_min: bool | None = None
    coil: dict = field(default_factory=dict)
    refine: dict | None = None

    def summary(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["escape_threshold"] = d["escape_threshold"] if np.isfinite(d["escape_threshold"]) else None
        return {"diagnostics": d}


def effective_problem(problem, sol):
    """Problem (A) whose KKT points `sol` is one of: with a length or shortening constraint,
    b − τq at the solve's tension τ (:meth:`Problem.effective`); else `problem` itself."""
    if problem.integral is None:
        return problem
    return problem.effective(sol.info["constraint"][problem.integral[0]]["tension"])


def _refined(problem, sol, options):
    """Re-solve on the mesh with twice the nodes per turn, from `sol` interpolated."""
    from .analysis import analyze
    from .solve import SolverOptions, solve_problem
    m = problem.mesh
    fine = replace(problem, mesh=make_mesh(m.T, 2 * m.per_turn, m.window))
    opts = options or SolverOptions(tol=sol.tol)
    guess = np.interp(fine.mesh.x, sol.x, sol.u)
    s2 = solve_problem(fine, replace(opts, initial_guess=guess))
    atoms = len(analyze(fine, s2).atoms) if s2.success else None
    return s2, atoms


def diagnose(problem, sol, an=None, refine: bool = False, options=None) -> Diagnostics:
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
    tol = 1e-8 * max(1.0, umax)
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
    eig, local = None, None
    if an is not None:
        # the Lagrangian's Hessian is the effective problem's; ∇I joins the null-space rows
        extra = integral_gradient(problem, an.kkt.u) if problem.integral is not None else None
        so = second_order(effective_problem(problem, sol), an.kkt.u, an.force, extra_rows=extra)
        eig, local = so.min_eig, so.local_min
    return Diagnostics(bool(reasons), reasons, umax, thr, max(box, 0), eig, local,
                       coil_stability(problem.model), ref)
