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
    """One statement held against a solution, with the assumptions it needs.

    Attributes
    ----------
    measured, predicted
        What was measured and what the statement predicts (numbers, lists or None).
    error, tolerance : float
        The check passes when error ≤ tolerance (NaN when not applicable).
    passed : bool or None
        None when the check does not apply.
    applicable : bool
        Whether the statement's hypotheses hold for this solution.
    reason : str or None
        Why it does not apply (None when it does).
    assumes : str
        The hypotheses, in words.
    """

    measured: object
    predicted: object
    error: float
    tolerance: float
    passed: bool | None
    applicable: bool = True
    reason: str | None = None
    assumes: str = ""

    @classmethod
    def of(cls, measured, predicted, error, tolerance, assumes: str = "") -> "Check":
        """A check that applies: passes when ``|error|`` ≤ tolerance (a negative error is an error too)."""
        error = float(abs(error))
        return cls(measured, predicted, error, float(tolerance), bool(error <= tolerance), True, None, assumes)

    @classmethod
    def not_applicable(cls, reason: str, assumes: str = "") -> "Check":
        """A check whose hypotheses fail: it neither passes nor fails."""
        return cls(None, None, math.nan, math.nan, None, False, reason, assumes)


@dataclass(frozen=True)
class Piece:
    """One connected piece of the contact set and what the theorem says about it.

    Attributes
    ----------
    x0, x1 : float
        First and last atom of the piece (equal for a single contact point).
    atoms : ndarray (n, 3)
        Its atoms (position, weight, width).
    G : float
        ∫_x^{x+w} g over the piece (for a point: w times its weight).
    prediction : Prediction
        The theorem's delta train for (x0, x1, G).
    isolated : bool
        The theorem's hypothesis: no atom of f in (x0 − w, x0) ∪ (x1 + w, x1 + 2w).
    reason : str or None
        Why the theorem does not apply to it.
    """

    x0: float
    x1: float
    atoms: np.ndarray
    G: float
    prediction: Prediction
    isolated: bool
    reason: str | None = None


@dataclass(frozen=True)
class Certificate:
    """The general KKT certificate of the solution as given (its u and multipliers): always applies.

    ``checks`` maps feasibility, multiplier_signs, complementarity, stationarity,
    polish_distance and second_order to :class:`Check` records.
    """

    checks: dict = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        """Every applicable check passed."""
        return all(c.passed for c in self.checks.values() if c.applicable)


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
    second_order : str or None
        The second-order verdict (:func:`rodopt.kkt.second_order`): ``minimizer`` (a strict
        local minimizer), ``saddle`` (a direction of negative curvature that no inequality
        blocks: not a local minimizer) or ``inconclusive``; None without an analysis.
    second_order_reason : str or None
        The verdict in words: the eigenvalue, the rows it was computed on, and for
        ``inconclusive`` what could block the direction.
    morse_index : int or None
        Negative eigenvalues of the reduced Hessian on the null space of the strongly active
        windows (a lower bound past the few computed).
    saddle_direction : ndarray or None
        For a saddle, the direction v (max ``|v|`` = 1) along which F decreases; not written to
        summary.json.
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
    second_order: str | None = None
    second_order_reason: str | None = None
    morse_index: int | None = None
    saddle_direction: np.ndarray | None = field(default=None, repr=False)

    @property
    def saddle(self) -> bool:
        """The point is a proven saddle (not a local minimizer)."""
        return self.second_order == "saddle"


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
    pieces : list of Piece
        The connected pieces of the contact set, each with its prediction.
    runs : list
        [first, last] window starts of the runs of nearly closed windows at the solver's
        iterate (what joins atoms into pieces).
    theory_reasons : list of str
        Why the theorem does not apply (to the whole solution or to a piece).
    certificate : Certificate or None
        :func:`certify`; None until certified.
    thickness : dict or None
        For a thick rod (``constraint.thickness``): its contacts, atoms, force per turn and
        the minimal distance between turns recomputed from u (:mod:`rodopt.thickness`).
    fitted : dict or None
        The structure-fitted refit's atoms, contact set and error estimate
        (:func:`rodopt.fitted_report.fitted_contact`; ``rodopt solve`` fills it in).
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
    pieces: list = field(default_factory=list)
    runs: list = field(default_factory=list)
    theory_reasons: list = field(default_factory=list)
    certificate: Certificate | None = None
    thickness: dict | None = None
    fitted: dict | None = None

    @property
    def theory_applicable(self) -> bool:
        """Some theorem check applies."""
        return any(c.applicable for c in self.theory.values())

    @property
    def theory_passed(self) -> bool | None:
        """Every applicable theorem check passed; None when none applies."""
        if not self.theory_applicable:
            return None
        return all(c.passed for c in self.theory.values() if c.applicable)

    @property
    def passed(self) -> bool:
        """The certificate (when computed) and every applicable theorem check passed."""
        cert = self.certificate is None or self.certificate.passed
        return bool(cert and self.theory_passed is not False)

    @property
    def contact_intervals(self) -> list[list[float]]:
        """The contact set from the atoms: [x0, x1] of each piece of positive length."""
        return [[p.x0, p.x1] for p in self.pieces if p.prediction.case != "point"]

    @property
    def contact_points(self) -> list[float]:
        """The single contact points (pieces of one atom)."""
        return [p.x0 for p in self.pieces if p.prediction.case == "point"]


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


def _pieces(problem: Problem, x: np.ndarray, g: np.ndarray, atoms: np.ndarray, runs: list,
            tols: Tolerances) -> list[Piece]:
    """Split the atoms into the connected pieces of the contact set and predict each.

    Two atoms are in one piece when one run of closed windows (B ≤
    :attr:`Tolerances.piece_join` at the solver's iterate) joins them; an atom outside
    every run is its own piece.
    """
    w = problem.mesh.window
    if atoms.shape[0] == 0:
        return []
    pos = atoms[:, 0]
    slack = tols.point_extent
    run = np.full(pos.size, -1)
    for k, (a, b) in enumerate(runs):
        run[(pos >= a - slack) & (pos <= b + slack)] = k
    groups = [[0]]
    for i in range(1, pos.size):
        if run[i] == run[i - 1] and run[i] >= 0:
            groups[-1].append(i)
        else:
            groups.append([i])
    cg = _cum_integral(x, g)
    h = problem.mesh.h
    out = []
    for idx in groups:
        at = atoms[idx]
        x0, x1 = float(at[0, 0]), float(at[-1, 0])
        if x1 - x0 <= tols.length_resolution:
            # a point: its weight is its run's whole mass (a Dirac between nodes spreads over
            # a few windows), and G = w · weight
            G = float(at[:, 1].sum()) * w
            x1 = x0 = float(np.dot(at[:, 0], at[:, 1]) / at[:, 1].sum())
        else:
            # G = ∫_x^{x+w} g is constant for x in [x0, x1]; average it over the interior
            # (at x0 itself the split atoms at x0 and x0 + w bias a single evaluation)
            inner = x[(x >= x0 + 2 * h) & (x <= x1 - 2 * h)]
            xs = inner if inner.size else np.array([0.5 * (x0 + x1)])
            G = float(np.mean(np.interp(xs + w, x, cg) - np.interp(xs, x, cg)))
        out.append(Piece(x0, x1, at, G, predict(x0, x1, G, integer_tol=tols.length_resolution, window=w), True))
    # the theorem's hypothesis: supp f ∩ ((x0 − w, x0) ∪ (x1 + w, x1 + 2w)) = ∅, up to the
    # resolution of an atom's position
    result = []
    for k, pc in enumerate(out):
        if pc.x0 <= slack or pc.x1 >= problem.mesh.T - w - slack:
            # B(x) = 0 at an end of the window range [0, T − w] is a boundary minimum: B' need
            # not vanish there, and the lemmas (u(x) = u(x + w) on the contact set) do not follow
            end = 0.0 if pc.x0 <= slack else problem.mesh.T - w
            result.append(replace(pc, isolated=False, reason=(
                f"the contact piece [{pc.x0:.6g}, {pc.x1:.6g}] touches the end x = {end:.6g} of the window "
                "range, where B(u) need not be stationary: the theorem and its lemmas are about interior contact")))
            continue
        others = np.concatenate([q.atoms[:, 0] for j, q in enumerate(out) if j != k] or [np.zeros(0)])
        near = others[((others > pc.x0 - w + slack) & (others < pc.x0 - slack)) |
                      ((others > pc.x1 + w + slack) & (others < pc.x1 + 2 * w - slack))]
        if near.size:
            why = (f"the contact piece [{pc.x0:.6g}, {pc.x1:.6g}] has atoms of f within one window of its ends "
                   f"(at {', '.join(f'{z:.6g}' for z in near[:4])}): the theorem needs "
                   f"f = 0 on (x0 − w, x0) ∪ (x1 + w, x1 + 2w)")
            result.append(replace(pc, isolated=False, reason=why))
        else:
            result.append(pc)
    return result


def measure(problem: Problem, sol: Solution, polish_multipliers: bool = True, kkt: KKTPoint | None = None) -> Analysis:
    """Measure the contact force of `sol` without assuming the theorem.

    Polish the multipliers (:func:`rodopt.kkt.polish`), group them into atoms
    (:func:`rodopt.contact.find_atoms`) and the atoms into the connected pieces of the
    contact set, and compute g, H, x0, x1, G and the theorem's prediction for each piece.

    Parameters
    ----------
    problem : Problem
        The problem `sol` solves (same mesh); with a length or shortening constraint, the
        effective Problem (A) (:meth:`Problem.effective`).
    sol : Solution
    polish_multipliers : bool
        False takes ``sol.force`` as it is (for the exact solution).  A solution of the
        active-set corrector (``sol.exact_multipliers``) is never polished: its
        multipliers already are the discrete problem's own, solved exactly on its active
        set and certified.  Polishing it again costs one Newton solve and gives another
        exact point of the degenerate windows inside an atom (T = 12.5 at 100 per turn: the same
        active-set rounds, none; weights within 4e-5, positions within 3e-5), 20 ms instead of 4.
    kkt : KKTPoint, optional
        An exact KKT point of the discrete problem near `sol` found otherwise (the
        corrector started from `sol`, when the polish did not settle): used as the polished
        point.
    """
    tols = Tolerances.for_solution(sol.tol, sol.x, sol.u, sol.zeta, h=problem.mesh.h)
    if kkt is not None:
        pass
    elif polish_multipliers and problem.kind == ">=" and not sol.exact_multipliers:
        kkt = polish(problem, sol.u, sol.force, tols)
    else:
        r = kkt_residual(problem, sol.u, sol.force)
        kkt = KKTPoint(sol.u, sol.force, sol.force > 0, r, r, True, 0)
    f = kkt.force
    u, x = kkt.u, problem.mesh.x
    atoms, diffuse = find_atoms(sol.window_start, f, problem.mesh.h) if problem.kind == ">=" else \
        (np.zeros((0, 3)), 0.0)
    g = window_g(x.size, problem.windows, f)
    H = first_integral(problem.model, x, u, g)
    pairs = problem.windows
    B = window_integrals(x, u, pairs)
    omega = contact_intervals(x[pairs[:, 0]], B, tols.run_gap, tols.polished_contact)
    # a window closed at the solver's iterate or at the polished point joins atoms: between the
    # atoms the polished B is the discrete O(h³) (the rod coil r = 3 at 400 per turn: 2.4e-7),
    # while the iterate's degenerate windows carry B ≈ μ/λ, which for the rod's small a(u) and
    # light multipliers exceeds √tol (1.4e-5 there: one interval split into three pieces)
    joined = np.minimum(sol.B, B) if sol.B.shape == B.shape else sol.B
    runs = contact_intervals(sol.window_start, joined, tols.run_gap, tols.piece_join)
    pieces = _pieces(problem, x, g, atoms, runs, tols)
    if not pieces:
        x0 = x1 = G = math.nan
        pred = None
    elif len(pieces) == 1:
        x0, x1, G, pred = pieces[0].x0, pieces[0].x1, pieces[0].G, pieces[0].prediction
    else:
        x0, x1, G, pred = pieces[0].x0, pieces[-1].x1, math.nan, None
    return Analysis(kkt, f, atoms, diffuse, g, H, x0, x1, G, pred, omega, tolerances=tols, pieces=pieces,
                    runs=runs)



#: Predicted atoms closer than this many h may not be told apart by the discrete measure:
#: each spreads over the 2–4 windows around it (up to 3 h) and runs of windows at most
#: :data:`rodopt.contact.ATOM_GAP` h apart are one atom, so two atoms within 5.5 h can merge
#: (T = 38.625 at 100 per turn: p = 0.990, the X and Y atoms 0.97 h apart, 36 runs for the
#: theorem's 70).  Such a piece's atoms are compared only if their count agrees.
ATOM_RESOLUTION = 5.5

#: Atoms of at least this fraction of the heaviest weight must sit within h of the prediction.
ATOM_RESOLVED = 0.05

_STRUCTURE = ("Theorem thm:structure_g_3: a stationary point, windows '>=', and for each contact piece "
              "[x0, x1] no atom of f in (x0 − w, x0) ∪ (x1 + w, x1 + 2w)")


def _gap(pr: Prediction) -> float:
    """The distance between neighbouring atoms of a prediction (inf for a single point)."""
    z = np.sort(pr.atoms[:, 0])
    return float(np.diff(z).min()) if z.size > 1 else math.inf


def slope_tolerance(x: np.ndarray, cell_slope: np.ndarray, cells: np.ndarray, h: float) -> float:
    """The error model of ``slope_at_jumps``: 2h · max(1, max ``|u''|`` on the cells around the jumps).

    A cell's slope is u' somewhere in the cell, so it differs from u' at the jump point by at
    most h max ``|u''|`` there, and the jump point itself is placed from the atoms to about h
    (one cell off): two slopes differ by up to 2h max ``|u''|`` where the theorem says they are
    equal.  ``|u''|`` is read from the differences of neighbouring cell slopes within two cells
    of each jump.  For the simple model ``|u''|`` ≤ 1 there and the bound is 2h (T = 20: spreads
    3.7e-4 against 2e-2 at 100 per turn and 5e-3 at 400); the rod coil r = 3, whose a(u) is
    small, has ``|u''|`` ≈ 10 at the jumps: spreads 1.9e-2, 1.9e-2 and 6.2e-3 at 100, 200 and
    400 per turn against 0.20, 0.10 and 0.05 (the former fixed 2h failed at 200 and 400).
    """
    if cell_slope.size < 2:
        return 2 * h
    mid = 0.5 * (x[1:] + x[:-1])
    second = np.abs(np.diff(cell_slope) / np.diff(mid))          # on the interior nodes 1 … N − 2
    near = np.unique(np.clip((cells[:, None] + np.arange(-2, 2)[None, :]).ravel(), 0, second.size - 1))
    return 2 * h * max(1.0, float(second[near].max()))


def theory_reasons(problem: Problem, an: Analysis) -> list[str]:
    """Why the theorem does not apply, to the whole solution or to a piece of its contact set."""
    if not problem.constrained:
        return ["no window constraint (constraint.kind: none): there is no contact to describe"]
    if problem.kind != ">=":
        return ["the windows are equalities (constraint.kind: '='): the theorem is about B(u) ≥ 0, and "
                "equality multipliers are signed, not a contact force"]
    return [pc.reason for pc in an.pieces if pc.reason]


def _mirror_symmetric(problem: Problem) -> str | None:
    """Why the problem is not known to have a mirror-symmetric minimizer (None when it is)."""
    if problem.u_left != problem.u_right:
        return f"unequal end values ({problem.u_left:g}, {problem.u_right:g})"
    if not problem.mesh.is_symmetric():
        return "the mesh is not mirror symmetric"
    lo, hi = problem.bounds
    if not problem.model.convex:
        return ("the model is not known to be convex (rodopt recognises a positive constant a with a "
                "quadratic convex b), so neither uniqueness nor the comparison principle is established")
    return None


def compare_with_theorem(problem: Problem, an: Analysis, unconstrained_B: float | None = None,
                         pieces: list | None = None) -> dict:
    """Hold the paper's statements against the measured contact force and solution.

    Each statement is checked only where its hypotheses hold, on the pieces of the contact
    set that satisfy them; elsewhere its :class:`Check` is not applicable, with the reason.

    `pieces`, if given, is the contact set to judge (an exact solution's, from its structure);
    by default the pieces are formed from the record's atoms.

    Returns
    -------
    dict of str to Check
        Name → check; ``unconstrained_B`` (the most negative window of the unconstrained
        minimizer) adds Corollary `cor:contact`'s check.
    """
    mesh = problem.mesh
    h, x, u, w = mesh.h, mesh.x, an.kkt.u, mesh.window
    glob = theory_reasons(problem, an) if not problem.constrained or problem.kind != ">=" else []
    names = ("diffuse_mass", "no_contact", "atom_count", "atom_positions", "atom_weights", "g_values",
             "H_piecewise_constant", "periodicity", "equal_u", "slope_at_jumps", "mirror_symmetry")
    if glob:
        out = {k: Check.not_applicable(glob[0], _STRUCTURE) for k in names}
        if unconstrained_B is not None:
            out["unconstrained_self_intersects"] = Check.not_applicable(glob[0])
        return out
    out = {}
    total = float(an.force.sum())
    # the pieces from the record's atoms and g (so that a planted atom or g is what is judged)
    an = replace(an, pieces=_pieces(problem, x, an.g, an.atoms, an.runs, an.tolerances) if pieces is None else
                 list(pieces))
    ok = [pc for pc in an.pieces if pc.isolated]
    bad = [pc for pc in an.pieces if not pc.isolated]
    # two predicted atoms closer than the mesh resolves share a run of windows, and a run of two
    # atoms is no atom: its mass counts as diffuse (T = 20 at 10 per turn: 76 %)
    merged = [pc for pc in ok if _gap(pc.prediction) < ATOM_RESOLUTION * h
              and pc.atoms.shape[0] != pc.prediction.atoms.shape[0]]
    if bad:
        out["diffuse_mass"] = Check.not_applicable(
            f"{len(bad)} of {len(an.pieces)} contact pieces do not meet the theorem's hypothesis", _STRUCTURE)
    elif merged:
        gap = min(_gap(pc.prediction) for pc in merged)
        out["diffuse_mass"] = Check.not_applicable(
            f"the theorem's neighbouring atoms are {gap:.3g} apart, closer than the {ATOM_RESOLUTION:g} h "
            f"= {ATOM_RESOLUTION * h:.3g} the discrete measure resolves (they share a run of windows, whose mass "
            "is no atom's): refine the mesh", _STRUCTURE)
    else:
        out["diffuse_mass"] = Check.of(an.diffuse_mass, 0.0, an.diffuse_mass / total if total > 0 else 0.0, 1e-3,
                                       _STRUCTURE + ": f is a finite sum of atoms")
    if not an.pieces:
        out["no_contact"] = Check.of(total, 0.0, total, an.tolerances.contact_mass,
                                     "no atom found: the polished multipliers must vanish")
    else:
        out["no_contact"] = Check.not_applicable("the solution is in contact")
    # ---- atoms, piece by piece ---------------------------------------------------------
    # two predicted atoms closer than the mesh resolves fall into one run of windows
    # (a piece whose count agrees is compared all the same)
    resolved = [pc for pc in ok if _gap(pc.prediction) >= ATOM_RESOLUTION * h
                or pc.atoms.shape[0] == pc.prediction.atoms.shape[0]]
    if ok and not resolved:
        gap = min(_gap(pc.prediction) for pc in ok)
        out["atom_count"] = out["atom_positions"] = out["atom_weights"] = Check.not_applicable(
            f"the theorem's neighbouring atoms are {gap:.3g} apart, closer than the {ATOM_RESOLUTION:g} h "
            f"= {ATOM_RESOLUTION * h:.3g} the discrete measure resolves (they share a run of windows): "
            "refine the mesh to count them", _STRUCTURE)
    if resolved:
        counts = [(pc.atoms.shape[0], pc.prediction.atoms.shape[0]) for pc in resolved]
        out["atom_count"] = Check.of([c[0] for c in counts], [c[1] for c in counts],
                                     sum(abs(a - b) for a, b in counts), 0, _STRUCTURE)
        pos_err, w_err = [], []
        tols = an.tolerances
        for pc in resolved:
            meas, pr = pc.atoms[:, :2], pc.prediction
            if meas.shape[0] != pr.atoms.shape[0]:
                continue
            # An atom's position is resolved in proportion to its weight (f_h → f weakly: what
            # converges is ∫ φ df): light atoms, ≲ 5 % of the heaviest, where a linearly varying
            # family runs out, get slack in that ratio (T = 200, 100 per turn: 1.8 h at 0.4 %).
            wt = np.minimum(1.0, np.abs(pr.atoms[:, 1]) / (ATOM_RESOLVED * np.abs(pr.atoms[:, 1]).max()))
            pos_err.append(float((wt * np.abs(meas[:, 0] - pr.atoms[:, 0])).max()))
            scale = max(pr.g1 if math.isfinite(pr.g1) else pr.G / w, 1e-300)
            w_err.append((float(np.abs(meas[:, 1] - pr.atoms[:, 1]).max() / scale),
                          tols.atom_weight(_gap(pr))))
        if pos_err:
            out["atom_positions"] = Check.of(None, None, max(pos_err), h, _STRUCTURE)
            e, t = max(w_err, key=lambda et: et[0] / et[1])
            out["atom_weights"] = Check.of(None, None, e, t, _STRUCTURE + "; weights relative to g1 (a point: G/w)")
        else:
            out["atom_positions"] = out["atom_weights"] = Check.not_applicable(
                "the atom count differs from the theorem's: positions and weights are not compared", _STRUCTURE)
    if ok:
        tols = an.tolerances
        # g and H on each piece's support [x0, x1 + w], away from the jumps
        mid = 0.5 * (x[1:] + x[:-1])
        g_err, spreads = [], []
        for pc in ok:
            pr = pc.prediction
            inside = (mid > pc.x0) & (mid < pc.x1 + w)
            far = inside & (_distance_to(mid, pr.jumps) > 2 * h)
            if not far.any():       # (a mesh of a few cells per turn may have none away from the jumps)
                continue
            gp = pr.g(mid)
            scale = max(pr.g1 if math.isfinite(pr.g1) else pr.G / w, 1e-300)
            g_err.append((float(np.abs(an.g[far] - gp[far]).max() / scale), tols.atom_weight(_gap(pr))))
            for val in np.unique(np.round(gp[far], 12)):
                sel = far & (np.abs(gp - val) < 1e-12)
                if sel.sum() > 1:
                    spreads.append(float(np.ptp(an.H[sel])))
        out["g_values"] = Check.of(None, None, *max(g_err, key=lambda et: et[0] / et[1]), _STRUCTURE) if g_err else \
            Check.not_applicable("no cell of a piece's support lies away from the jumps of g (too coarse a mesh)")
        out["H_piecewise_constant"] = Check.of(spreads, [0.0] * len(spreads), max(spreads, default=0.0), h,
                                               _STRUCTURE + "; H' = −g' u, so H is constant where g is")
        # Lemma lem:equal-u: u(x0) = u(x0 + p w) = u(x0 + w) = ... = u(x1 + w), per piece
        spread_u = []
        for pc in ok:
            pts = pc.prediction.jumps
            pts = pts[pts <= mesh.T]
            spread_u.append(float(np.ptp(np.interp(pts, x, u))))
        out["equal_u"] = Check.of(spread_u, None, max(spread_u), h, "Lemma lem:equal-u, under " + _STRUCTURE)
    else:
        why = bad[0].reason if bad else "the solution has no contact"
        for k in ("atom_count", "atom_positions", "atom_weights", "g_values", "H_piecewise_constant", "equal_u"):
            out[k] = Check.not_applicable(why, _STRUCTURE)
    # Lemma lem:ctct-periodicity: u(x) = u(x + w) on the contact set (any stationary point, at
    # interior contact, where B(x) = 0 is an interior minimum so that B'(x) = u(x + w) − u(x) = 0)
    i, j = problem.windows[:, 0], problem.windows[:, 1]
    on = np.zeros(i.size, bool)
    slack = an.tolerances.point_extent
    for pc in an.pieces:
        if pc.x0 > slack and pc.x1 < mesh.T - w - slack:
            on |= (x[i] >= pc.x0 - 0.5 * h) & (x[i] <= pc.x1 + 0.5 * h)
    if on.any():
        out["periodicity"] = Check.of(None, 0.0, np.abs(u[i[on]] - u[j[on]]).max(), h,
                                      "Lemma lem:ctct-periodicity: a stationary point, windows '>=', interior contact")
    else:
        out["periodicity"] = Check.not_applicable(
            "no window of an interior contact piece starts on a node" if an.pieces else "the solution has no contact",
            "Lemma lem:ctct-periodicity: interior contact")
    # Theorem thm:symmetry (1): |u'| is the same at all jump points of g — one contact interval
    single = len(an.pieces) == 1 and an.pieces[0].isolated and an.pieces[0].prediction.case != "point"
    if single:
        pts = an.pieces[0].prediction.jumps
        pts = pts[pts <= mesh.T]
        cells = np.clip(np.searchsorted(x, pts) - 1, 0, x.size - 2)
        cell_slope = np.diff(u) / np.diff(x)
        slopes = np.abs(cell_slope)[cells]
        out["slope_at_jumps"] = Check.of(slopes.tolist(), float(slopes.mean()), float(np.ptp(slopes)),
                                         slope_tolerance(x, cell_slope, cells, h),
                                         "Theorem thm:symmetry (1): a stationary point with a single contact "
                                         "interval; slopes of the cells holding the jump points")
    else:
        out["slope_at_jumps"] = Check.not_applicable(
            f"the contact set has {len(an.pieces)} pieces" if len(an.pieces) != 1 else
            "the contact set is a single point" if an.pieces[0].prediction.case == "point" else an.pieces[0].reason,
            "Theorem thm:symmetry (1): a single contact interval")
    why = _mirror_symmetric(problem)
    if why is None:
        out["mirror_symmetry"] = Check.of(None, 0.0, float(np.abs(u - u[::-1]).max()), h * h,
                                          "a convex, mirror-symmetric problem: its minimizer is unique, hence "
                                          "symmetric (thm:symmetry (2) for a single interval)")
    else:
        out["mirror_symmetry"] = Check.not_applicable(why, "a convex, mirror-symmetric problem")
    if unconstrained_B is not None:
        if problem.convex:
            out["unconstrained_self_intersects"] = Check.of(
                unconstrained_B, "< 0", max(unconstrained_B, 0.0), 0.0,
                "a convex problem whose constrained minimizer carries contact force: the unconstrained "
                "minimizer violates a window (Corollary cor:contact)")
        else:
            out["unconstrained_self_intersects"] = Check.not_applicable(
                "the problem is not known to be convex: the unconstrained solve may find another local minimizer")
    return out


#: Why the discrete certificate does not apply to :class:`~rodopt.methods.Exact`'s solution.
NOT_DISCRETE = ("not a discrete solution: the exact continuum minimizer sampled at the nodes (solver.method: exact), "
                "its atoms split over neighbouring windows; the discrete problem's KKT conditions are not its own "
                "(its continuum checks are)")


def exact_structure(problem: Problem, sol: Solution):
    """The :class:`~rodopt.exact.ExactSimple` behind an exact solution (None for any other method)."""
    if sol.discrete:
        return None
    from .exact import exact_simple
    return exact_simple(problem.mesh.T, problem.u_left)


def exact_pieces(ex, window: float = 1.0) -> list[Piece]:
    """The contact set of the exact solution as :class:`Piece` records, from its structure (not a mesh).

    An interval shorter than a cell is still an interval (T = 3.6341, just past the point →
    interval change at 3.6339158: length 3.8e-4).
    """
    if ex.regime == "none":
        return []
    x0 = float(ex.x0)
    x1 = float(ex.T - 1.0 - x0) if ex.regime == "interval" else x0
    atoms = np.column_stack([ex.atoms, np.zeros(ex.atoms.shape[0])])
    # integer_tol 0: the structure's own length decides the case (a point has x1 = x0 exactly)
    pr = predict(x0, x1, ex.G, integer_tol=1e-12 if ex.regime == "interval" else 0.0, window=window)
    return [Piece(x0, x1, atoms, float(ex.G), pr, True)]


def continuum_certificate(ex) -> dict:
    """:func:`rodopt.exact.continuum_checks` as :class:`Check` records."""
    from .exact import continuum_checks
    return {k: Check.of(c["measured"], None, c["error"], c["tolerance"], c["assumes"])
            for k, c in continuum_checks(ex).items()}


def certify(problem: Problem, sol: Solution, an: Analysis) -> Certificate:
    """The KKT certificate of the solution as given: its u and its own multipliers, not the polished ones.

    Feasibility (min B against its bound), multiplier signs (≥ 0 for inequality windows;
    equality multipliers are signed), complementarity, stationarity (the discrete KKT
    residual), how far the polished point lies from the given one, and the second-order
    result where it was computed.  Each with its tolerance (:class:`~rodopt.tolerances.Tolerances`).
    """
    ex = exact_structure(problem, sol)
    if ex is not None:
        # the exact method's own certificate: the continuum conditions, not the discrete ones
        out = {k: Check.not_applicable(NOT_DISCRETE) for k in
               ("feasibility", "multiplier_signs", "complementarity", "stationarity", "polish_distance",
                "second_order")}
        return Certificate({**out, **continuum_certificate(ex)})
    t = an.tolerances
    r = kkt_residual(problem, sol.u, sol.force)
    fmax = float(np.abs(sol.force).max()) if sol.force.size else 0.0
    out = {"feasibility": Check.of(float(sol.B.min()) if sol.B.size else None, ">= 0", r["primal"], t.feasibility,
                                   "windows recomputed from the given u")}
    if problem.kind == ">=":
        out["multiplier_signs"] = Check.of(None, ">= 0", r["dual"], t.multiplier_sign(fmax),
                                           "inequality windows: the contact force is non-negative")
        out["complementarity"] = Check.of(None, 0.0, r["complementarity"], t.complementarity(fmax),
                                          "force only on closed windows: max |f_i B_i|")
    else:
        why = "no window constraint" if problem.kind is None else "equality windows: multipliers are signed"
        out["multiplier_signs"] = Check.not_applicable(why)
        out["complementarity"] = Check.not_applicable(why)
    out["stationarity"] = Check.of(None, 0.0, r["stationarity"], t.stationarity(fmax),
                                   "the discrete Euler–Lagrange equation N_h(u) = g at the free nodes, per unit x")
    if an.kkt.converged and an.kkt.iterations:
        d = float(np.abs(an.kkt.u - sol.u).max())
        out["polish_distance"] = Check.of(d, 0.0, d, t.polish_distance,
                                          "the polished KKT point explains the given one: max |u_polished − u|")
    else:
        out["polish_distance"] = Check.not_applicable(
            "the polish did not converge" if not an.kkt.converged else "no polish (the multipliers were taken as given)")
    d = an.diagnostics
    if d is not None and d.second_order == "saddle":
        eig = d.min_reduced_hessian_eig
        out["second_order"] = Check(eig, "> 0", abs(eig), 0.0, False, True, None,
                                    "the windows are linear in u: negative curvature along a direction that keeps "
                                    "every active window feasible proves that the point is not a local minimizer; "
                                    + (d.second_order_reason or ""))
    elif d is not None and d.local_min:
        out["second_order"] = Check.of(d.min_reduced_hessian_eig, "> 0", 0.0, 0.0,
                                       "the Hessian of the Lagrangian is positive definite on the null space of "
                                       "the strongly active windows: a strict local minimizer")
    else:
        eig = None if d is None else d.min_reduced_hessian_eig
        out["second_order"] = Check.not_applicable(
            "not computed" if d is None or eig is None else
            d.second_order_reason if d.second_order_reason and d.second_order == "inconclusive" else
            f"inconclusive: min eigenvalue {eig:.3g} on the null space of the strongly active windows (weakly "
            "active windows may forbid that direction)")
    return Certificate(out)
