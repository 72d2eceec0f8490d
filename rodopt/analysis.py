"""The contact analysis of a solve: measure the contact force, then hold the paper's theorem against it.

Two steps with names that say what they do:

- :func:`measure` — polish IPOPT's multipliers into the discrete problem's own
  (:func:`rodopt.kkt.polish`), group them into atoms, and compute g, H, x0, x1, G and
  the contact set, without assuming the theorem;
- :func:`compare_with_theorem` — the theorem's predictions against what was measured,
  each a :class:`Check` with its error and tolerance.

:func:`rodopt.diagnostics.diagnose` (escapes, box, refinement, second order) and the
whole pipeline :func:`rodopt.api.analyze` build on these.  The records
(:class:`Analysis`, :class:`Check`, :class:`Diagnostics`) are typed; :mod:`rodopt.io`
writes them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .contact import contact_intervals, find_atoms, first_integral, window_g
from .kkt import KKTPoint, kkt_residual, polish
from .mesh import window_integrals
from .solution import Solution
from .theory import Prediction, predict
from .tolerances import Tolerances
from .transcribe import Problem

__all__ = ["Analysis", "Check", "Diagnostics", "measure", "compare_with_theorem"]


@dataclass(frozen=True)
class Check:
    """One statement of the paper held against a solution.

    Attributes
    ----------
    measured, predicted
        What was measured and what the statement predicts (numbers, lists or None).
    error, tolerance : float
        The check passes when error ≤ tolerance.
    passed : bool
    """

    measured: object
    predicted: object
    error: float
    tolerance: float
    passed: bool

    @classmethod
    def of(cls, measured, predicted, error, tolerance) -> "Check":
        return cls(measured, predicted, float(error), float(tolerance), bool(error <= tolerance))


@dataclass(frozen=True)
class Diagnostics:
    """What :func:`rodopt.diagnostics.diagnose` found.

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
        Smallest eigenvalue of the reduced Hessian (:func:`rodopt.kkt.second_order`);
        None without an analysis.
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


@dataclass(frozen=True)
class Analysis:
    """What the analysis of a solution found.

    Attributes
    ----------
    kkt : KKTPoint
        The polished KKT point (u and the discrete problem's own multipliers).
    force : ndarray (M,)
        Polished window forces: the discrete measure f.
    atoms : ndarray (n, 3)
        Rows (position, weight, width) of the atoms of f.
    diffuse_mass : float
        Mass of f not in an atom.
    g, H : ndarray
        g(x) = ∫_{x−1}^x f and H = −a u'² + b − g u on the cells.
    x0, x1, G : float
        First and last atom and ∫_x^{x+1} g over the contact set (NaN without contact).
    prediction : Prediction or None
        The theorem's delta train for (x0, x1, G).
    omega_c : list
        [start, end] runs of closed windows at the polished point.
    theory : dict of str to Check
        :func:`compare_with_theorem`; empty until compared.
    diagnostics : Diagnostics or None
        :func:`rodopt.diagnostics.diagnose`; None until diagnosed.
    tolerances : Tolerances
        The thresholds this analysis used.
    """

    kkt: KKTPoint
    force: np.ndarray
    atoms: np.ndarray
    diffuse_mass: float
    g: np.ndarray
    H: np.ndarray
    x0: float
    x1: float
    G: float
    prediction: Prediction | None
    omega_c: list = field(default_factory=list)
    theory: dict = field(default_factory=dict)
    diagnostics: Diagnostics | None = None
    tolerances: Tolerances | None = None

    @property
    def passed(self) -> bool:
        """Every theorem check passed."""
        return all(c.passed for c in self.theory.values())


def _distance_to(x: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance from each x to the nearest of the sorted `points` (inf if there are none)."""
    if points.size == 0:
        return np.full(x.shape, np.inf)
    k = np.searchsorted(points, x)
    left = points[np.clip(k - 1, 0, points.size - 1)]
    right = points[np.clip(k, 0, points.size - 1)]
    return np.minimum(np.abs(x - left), np.abs(right - x))


def _cum_integral(x, g):
    return np.concatenate([[0.0], np.cumsum(np.diff(x) * g)])


def measure(problem: Problem, sol: Solution, polish_multipliers: bool = True) -> Analysis:
    """Measure the contact force of `sol` without assuming the theorem.

    Polish the multipliers (:func:`rodopt.kkt.polish`), group them into atoms
    (:func:`rodopt.contact.find_atoms`), and compute g, H, x0, x1, G, the theorem's
    prediction for them and the contact set of the polished point.

    Parameters
    ----------
    problem : Problem
        The problem `sol` solves (same mesh); with a length or shortening constraint, the
        effective Problem (A) (:meth:`Problem.effective`).
    sol : Solution
    polish_multipliers : bool
        False takes ``sol.force`` as it is (for the exact solution).
    """
    tols = Tolerances.for_solution(sol.tol, sol.x, sol.u, sol.zeta, h=problem.mesh.h)
    if polish_multipliers:
        kkt = polish(problem, sol.u, sol.force, tols)
    else:
        r = kkt_residual(problem, sol.u, sol.force)
        kkt = KKTPoint(sol.u, sol.force, sol.force > 0, r, r, True, 0)
    f = kkt.force
    u, x = kkt.u, problem.mesh.x
    atoms, diffuse = find_atoms(sol.window_start, f, problem.mesh.h)
    g = window_g(x.size, problem.windows, f)
    H = first_integral(problem.model, x, u, g)
    if atoms.shape[0] == 0:
        x0 = x1 = G = math.nan
        pred = None
    else:
        x0, x1 = float(atoms[0, 0]), float(atoms[-1, 0])
        # G = ∫_x^{x+1} g is constant for x in [x0, x1]; average it over the interval
        # (at x0 itself the split atoms at x0 and x0 + 1 bias a single evaluation).
        cg = _cum_integral(x, g)
        inner = x[(x >= x0 + 2 * problem.mesh.h) & (x <= x1 - 2 * problem.mesh.h)]
        at = inner if inner.size else np.array([x0])
        G = float(np.mean(np.interp(at + 1, x, cg) - np.interp(at, x, cg)))
        pred = predict(x0, x1, G, integer_tol=tols.length_resolution)
    pairs = problem.windows
    B = window_integrals(x, u, pairs)
    omega = contact_intervals(x[pairs[:, 0]], B, tols.run_gap, tols.polished_contact)
    return Analysis(kkt, f, atoms, diffuse, g, H, x0, x1, G, pred, omega, tolerances=tols)


#: Atoms of at least this fraction of the heaviest weight must sit within h of the prediction.
ATOM_RESOLVED = 0.05


def compare_with_theorem(problem: Problem, an: Analysis, unconstrained_B: float | None = None) -> dict:
    """Hold the paper's statements against the measured contact force and solution.

    Returns
    -------
    dict of str to Check
        Name → check; ``unconstrained_B`` (the most negative window of the unconstrained
        minimizer) adds Corollary `cor:contact`'s check.
    """
    mesh = problem.mesh
    h, x, u = mesh.h, mesh.x, an.kkt.u
    total = float(an.force.sum())
    out = {"diffuse_mass": Check.of(an.diffuse_mass, 0.0, an.diffuse_mass / max(total, 1e-300)
                                  if total > 0 else 0.0, 1e-3)}
    pr = an.prediction
    if pr is None:
        out["no_contact"] = Check.of(total, 0.0, total, an.tolerances.contact_mass)
        return out
    meas = an.atoms[:, :2]
    n_pred = pr.atoms.shape[0]
    out["atom_count"] = Check.of(int(meas.shape[0]), n_pred, abs(meas.shape[0] - n_pred), 0)
    scale = max(pr.g1 if math.isfinite(pr.g1) else pr.G, 1e-300)
    if meas.shape[0] == n_pred:
        # An atom's position is resolved in proportion to its weight (f_h → f weakly: what
        # converges is ∫ φ df): light atoms, ≲ 5 % of the heaviest, where a linearly varying
        # family runs out, get slack in that ratio (T = 200, 100 per turn: 1.8 h at 0.4 %).
        w = np.minimum(1.0, np.abs(pr.atoms[:, 1]) / (ATOM_RESOLVED * np.abs(pr.atoms[:, 1]).max()))
        out["atom_positions"] = Check.of(meas[:, 0].tolist(), pr.atoms[:, 0].tolist(),
                                       (w * np.abs(meas[:, 0] - pr.atoms[:, 0])).max(), h)
        out["atom_weights"] = Check.of(meas[:, 1].tolist(), pr.atoms[:, 1].tolist(),
                                     np.abs(meas[:, 1] - pr.atoms[:, 1]).max() / scale, h)
    # g piecewise constant, g1 on [X_i, Y_i], g2 on [Y_i, X_{i+1}], away from the jumps
    mid = 0.5 * (x[1:] + x[:-1])
    gp = pr.g(mid)
    far = _distance_to(mid, pr.jumps) > 2 * h
    if far.any():       # (a mesh of a few cells per turn may have none away from the jumps)
        out["g_values"] = Check.of(None, None, np.abs(an.g[far] - gp[far]).max() / scale, h)
    # H piecewise constant on the pieces of g (three values: g = 0, g1, g2)
    spreads = []
    for val in np.unique(np.round(gp[far], 12)):
        sel = far & (np.abs(gp - val) < 1e-12)
        if sel.sum() > 1:
            spreads.append(float(np.ptp(an.H[sel])))
    out["H_piecewise_constant"] = Check.of(spreads, [0.0] * len(spreads), max(spreads, default=0.0), h)
    # Lemma lem:ctct-periodicity: u(x) = u(x + 1) on the contact interval
    i, j = problem.windows[:, 0], problem.windows[:, 1]
    on = (x[i] >= an.x0) & (x[i] <= an.x1)
    if on.any():
        out["periodicity"] = Check.of(None, 0.0, np.abs(u[i[on]] - u[j[on]]).max(), h)
    # Lemma lem:equal-u: u(x0) = u(x0 + p) = u(x0 + 1) = ... = u(x1 + 1)
    pts = np.unique(np.concatenate([pr.atoms[:, 0], pr.atoms[:, 0] + 1]))
    pts = pts[pts <= mesh.T]
    ue = np.interp(pts, x, u)
    out["equal_u"] = Check.of(ue.tolist(), float(ue.mean()), float(np.ptp(ue)), h)
    # Theorem thm:symmetry: |u'| is the same at all jump points of g
    cells = np.clip(np.searchsorted(x, pts) - 1, 0, x.size - 2)
    slopes = np.abs(np.diff(u) / np.diff(x))[cells]
    out["slope_at_jumps"] = Check.of(slopes.tolist(), float(slopes.mean()), float(np.ptp(slopes)), 2 * h)
    if problem.model.convex and problem.u_left == problem.u_right and mesh.is_symmetric():
        out["mirror_symmetry"] = Check.of(None, 0.0, float(np.abs(u - u[::-1]).max()), h * h)
    if unconstrained_B is not None:
        out["unconstrained_self_intersects"] = Check.of(unconstrained_B, "< 0", max(unconstrained_B, 0.0), 0.0)
    return out
