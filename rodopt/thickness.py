"""Thick rods: a rod of diameter d on the cylinder stays out of itself.

Problem (A) is about a rod of zero thickness: B(u) ≥ 0 keeps the turns in order.  A rod
of diameter d needs every two points of its centre line that are not neighbours along
the rod to be at least d apart.  The centre line is X(x) = r (cos 2πx, sin 2πx, 2π ζ(x))
with ζ = ∫₀ˣ u (x in turns, u = dζ/dψ), so

    ``|X(y) − X(x)|² / r² = 4 sin²(π s) + (2π Z)²``, with s = y − x and Z = ζ(y) − ζ(x),

and the condition is that this is ≥ δ², with δ = d/r the diameter in units of the radius.

**The band.**  Write s = k + t with k an integer and ``|t| ≤ 1/2``.  Where 4 sin²(π t) ≥ δ²,
that is ``|t| ≥ t*`` with t* = arcsin(δ/2)/π, the condition holds whatever Z is.  Only pairs within
t* of a whole number of turns can touch.

- k = 0 (the same turn, ``|s| < t*``): neighbours along the rod.  They are the local part of
  the tube condition, the curvature bound κ ≤ 2/d.  It is checked, not imposed
  (:func:`curvature`).  On the coil κr ≤ 1 and 2/δ ≥ 6.7 for δ ≤ 0.3.
- k = 1 (the next turn): 4 sin²(πt) + (2πZ)² ≥ δ² for ``|t| ≤ t*``.  At t = 0, Z = B(x) ≥ 0
  (the order of the turns), and on the band Z cannot vanish, so Z > 0 on the whole band
  by continuity.  The condition is then the *linear* family
  ζ(x + 1 + t) − ζ(x) ≥ c(t)/2π with c(t) = √(δ² − 4 sin²(π t)), for ``|t| ≤ t*``.  Its t = 0
  member, B(x) ≥ δ/2π > 0, implies B ≥ 0.  So the band rows, with the order they imply,
  are exactly the pairwise condition on the branch that B ≥ 0 selects.  The other branch,
  Z ≤ −c, has the next turn below this one: the turns have crossed.
- k ≥ 2: with Z_k = Z(x, x + k + t), Z_{k+1} − Z_k = B(x + k + t) ≥ 0.  So Z_k ≥ Z_1 > 0,
  and the distance at the same t is at least the k = 1 distance.  Pairs two or more turns
  apart cannot touch first; :func:`min_distance` checks them anyway.

For parallel turns, u ≡ ū near the pair, Z = B + ū t.  The minimum over t is 2πB/√(1 + ū²)
to leading order in δ.  The condition becomes 2πB ≥ δ √(1 + ū²), the paper's gap
ε / sin θ (sin θ = 1/√(1 + u²)).  ``model='parallel'`` imposes that on the windows, with ū
the mean of u at the two ends of the window.

**The pairing.**  The rows are linear in w = [v, ζ, …] for any fixed pair (x_i, y): x_i a
node, y any point.  For piecewise-linear u, ζ on a cell [x_j, x_j+1] is the exact quadratic
ζ_j + h_j (τ u_j + τ²/2 (u_j+1 − u_j)) with τ = (y − x_j)/h_j, a linear combination of ζ_j,
u_j and u_j+1.  So no interpolation of ζ goes beyond what u implies.

- ``partners=None`` (the *band*): every node is paired with every node inside its band,
  plus its window pair at t = 0.  With a partner spacing h the pairing misses the true
  closest point by up to about π²(1 + u²) h² / (2δ) (:func:`gap_bound`).  That is 10 % of d
  at δ = 0.1 with 100 nodes per turn, so the band resolves the condition only when h ≪ δ.
- ``partners`` given (the *closest* pairing): each node gets its window pair plus the
  partners listed, the closest points y*(x_i) found from an iterate (:func:`closest_partners`).
  :class:`ThicknessContinuation` solves, recomputes y* from the new iterate, adds the
  partners that are (nearly) violated and re-solves warm, until no y in any band is
  violated.  Every row is a true consequence of the condition, so each solve is a
  relaxation.  The loop ends at a point that meets the condition at every node for every
  y in the band (:meth:`Thickness.feasible`).  That point is a KKT point of the full
  condition: the multipliers of the rows it kept, zero elsewhere.

Between nodes in x the condition is checked, not imposed.  The error is the same O(h²) a
thin window has between nodes, and :func:`min_distance` measures it on a sampling finer
than the mesh.

**Contact force.**  A row's multiplier w_p = −λ_p is its weight, in the units of a
window's force.  It tends to Problem (A)'s window force f as d → 0.  The same row is the
distance constraint ``|X(y) − X(x)| ≥ d`` on its branch, where dD = (c/δ) d(2πZ).  The force
it transmits, along the unit vector n from X(x) to X(y), is therefore
F_p = w_p δ / (2π c(t)) per unit of D/r.  Their sum is dF/dδ.  The report
(:meth:`Thickness.invert`) lists the contacts (:data:`CONTACT_KEYS`: x, y, weight, force, n
and the distance D/r recomputed from u), the atoms (contacts grouped in x, :data:`ATOM_KEYS`,
with the direction of their resultant), the total per turn and :func:`min_distance`.
:func:`analyze_thickness` carries them into summary.json (:data:`ANALYSIS_KEYS`).  The
weights balance the elastic forces: the gradient of the discrete energy in the nodal u_k
is Σ_p w_p ∫ φ_k over [x_p, y_p] (φ_k the hat function of node k), the load Σ_p w_p 1[x_p, y_p]
of :func:`pair_load` tested against φ_k.

The thin-rod structure theorem (a train of atoms at X_i, Y_i) is about B(u) ≥ 0.  Its checks
do not apply for d > 0 (:data:`THIN_THEOREM_NOT_APPLICABLE`); :func:`analyze_thickness`
measures instead.
"""

from __future__ import annotations

import math
import numbers
import time
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np
import scipy.sparse as sp
from scipy.optimize import brentq

from .constraints import Constraint, Rows
from .contact import contact_intervals
from .mesh import Mesh, primitive
from .methods import Direct, Method, Warm
from .solve import SolverOptions
from .tolerances import Tolerances
from .transcribe import Problem

__all__ = ["Thickness", "ThicknessContinuation", "THICKNESS_MODELS", "THIN_THEOREM_NOT_APPLICABLE",
           "check_thickness", "band_half_width", "gap_bound", "zeta_at", "closest_partners",
           "min_distance", "curvature", "helix_closest", "helix_min_distance", "helix_min_slope",
           "thickness_report", "distance_report", "group_atoms", "pair_distance", "pair_load", "atom_test",
           "analyze_thickness", "ANALYSIS_KEYS", "CONTACT_KEYS", "ATOM_KEYS"]

#: ``constraint.thickness_model``: the pairwise distance condition, or the parallel-strand gap.
THICKNESS_MODELS = ("pairwise", "parallel")

#: Why the thin-rod structure theorem's checks do not apply to a thick rod (for the analysis).
THIN_THEOREM_NOT_APPLICABLE = (
    "constraint.thickness > 0: the structure theorem and the thin-rod checks are about B(u) ≥ 0 for a rod "
    "of zero thickness; a thick rod's contact is the pairwise distance condition between turns (see the "
    "constraint.thickness block: contacts, atoms, force per turn, min_distance)")

#: A row is listed as a contact when its weight is at least this fraction of the heaviest
#: row's.  Lighter rows are the interior-point tail (B λ ≈ μ on every nearly active row), and
#: their total is reported as ``tail_weight``.
CONTACT_FRACTION = 1e-4
#: A node whose weight is at least this fraction of the heaviest node's is the peak of an
#: atom.  On the rod coil the lightest thin-rod atom carries 0.2 of the heaviest.  A force
#: spread evenly over a contact interval would put about h/(length) ≈ 3e-3 on each node at
#: 100 per turn.
PEAK_FRACTION = 1e-2
#: Peaks within this many h are one atom, and an atom takes in the weight this close
#: (the value of :data:`rodopt.contact.ATOM_GAP`).
ATOM_GAP = 2.5
#: A node is in geometric contact when its closest partner's slack is below this (ζ units;
#: √tol for the default tol = 1e-10, the level IPOPT leaves on nearly active rows).
CONTACT_GAP = 1e-5

#: The keys of one contact (one pair row) in the reports: the node x and its partner y
#: (turns), the weight −λ (window-force units), the force along the line X(x) → X(y) (per
#: unit of D/r), the unit vector ``direction`` from X(x) to X(y), and the ``distance``
#: ``|X(y) − X(x)|/r`` recomputed from u.  Keys are added, never renamed.
CONTACT_KEYS = ("x", "y", "weight", "force", "direction", "distance")
#: The keys of one atom: weighted mean x and y, total weight and force, extent ``width``
#: in x, the number of ``rows`` it groups, the ``direction`` of its resultant force and the
#: ``distance`` D/r between its x and y.
ATOM_KEYS = ("x", "y", "weight", "force", "width", "rows", "direction", "distance")
#: The keys of :func:`analyze_thickness`, the ``thickness`` block of summary.json.
ANALYSIS_KEYS = ("thin_theorem", "d", "model", "radius", "diameter", "atoms", "atom_count", "contacts",
                 "contact_count", "spread_weight", "spread_fraction", "tail_weight", "contact_intervals",
                 "weight_per_turn", "force_per_turn", "total_weight", "total_force", "min_distance",
                 "min_distance_at", "min_distance_turns_apart", "min_distance_at_nodes", "distance_deficit",
                 "local_condition", "pitch", "feasible", "atom_test", "distance_tolerance",
                 "feasible_between_nodes", "feasible_at_nodes", "between_nodes_check", "verdict")

#: Samples of t per band in :func:`closest_partners` before the golden-section refinement.
BAND_SAMPLES = 64
#: Golden-section steps: the bracket shrinks by 0.618^60 ≈ 3e-13.
GOLDEN_STEPS = 60
_GOLD = 0.5 * (math.sqrt(5.0) - 1.0)


def check_thickness(d, model: str = "pairwise") -> float:
    """Validate the diameter δ = d/r and the model name; return δ as a float.

    Raises
    ------
    ValueError
        Naming ``constraint.thickness`` (δ not a number, δ ≤ 0, or δ ≥ 2: a rod at least as
        thick as the cylinder's diameter touches the opposite side of its own turn) or
        ``constraint.thickness_model``.
    """
    if isinstance(d, bool) or not isinstance(d, numbers.Real):
        raise ValueError(f"constraint.thickness: the rod diameter d/r must be a number, got {d!r}")
    d = float(d)
    if not math.isfinite(d) or d <= 0:
        raise ValueError(f"constraint.thickness: the rod diameter d/r must be a finite number > 0 "
                         f"(0 is Problem (A): leave the key out), got {d!r}")
    if d >= 2:
        raise ValueError(f"constraint.thickness: the rod diameter d/r must be < 2; at d ≥ 2r the rod is at "
                         f"least as thick as the cylinder's diameter and meets its own turn across the "
                         f"cylinder, got {d!r}")
    if model not in THICKNESS_MODELS:
        raise ValueError(f"constraint.thickness_model: must be one of {', '.join(THICKNESS_MODELS)}, "
                         f"got {model!r}")
    return d


def band_half_width(delta: float) -> float:
    """t* = arcsin(δ/2)/π: pairs with s = y − x more than t* from a whole number of turns cannot touch."""
    return math.asin(delta / 2) / math.pi


def _c(delta: float, t):
    """c(t) = √(δ² − 4 sin²(πt)) on the band, 0 outside it."""
    return np.sqrt(np.maximum(delta ** 2 - 4 * np.sin(np.pi * np.asarray(t, float)) ** 2, 0.0))


def gap_bound(delta: float, spacing: float, slope: float = 1.0) -> float:
    """How far, in units of r, a pairing with partners `spacing` apart may miss the closest point.

    Near its minimum D² ≈ D_min² + 4π²(1 + ū²) Δt², and Δt is at most spacing/2.  So
    D − D_min ≤ π²(1 + ū²) spacing² / (2δ).  The estimate is for the parallel-strand
    geometry at slope ``ū = slope``.
    """
    return math.pi ** 2 * (1 + slope ** 2) * spacing ** 2 / (2 * delta)


# ---------------------------------------------------------------------------
# ζ between nodes, exactly for piecewise-linear u
# ---------------------------------------------------------------------------

def _cell(x: np.ndarray, y: np.ndarray):
    """Cell index j (x_j ≤ y ≤ x_j+1) and τ = (y − x_j)/h_j of each point y."""
    j = np.clip(np.searchsorted(x, y, side="right") - 1, 0, x.size - 2)
    h = x[j + 1] - x[j]
    return j, (y - x[j]) / h, h


def zeta_at(x: np.ndarray, u: np.ndarray, zeta: np.ndarray, y) -> np.ndarray:
    """ζ(y) = ∫₀ʸ u for the piecewise-linear u with nodal values `u`, at any y in [0, T] (exact)."""
    y = np.asarray(y, float)
    j, tau, h = _cell(x, y)
    return zeta[j] + h * (tau * u[j] + 0.5 * tau ** 2 * (u[j + 1] - u[j]))


def pair_distance(x: np.ndarray, u: np.ndarray, xs, ys, zeta: np.ndarray | None = None) -> np.ndarray:
    """The distance ``|X(y) − X(x)|/r`` between the points xs and ys of the centre line, from nodal u.

    ``D²/r² = 4 sin²(π(y − x)) + (2π(ζ(y) − ζ(x)))²``, with ζ exact between the nodes
    (:func:`zeta_at`).  xs and ys may be anywhere in [0, T].
    """
    x, u = np.asarray(x, float), np.asarray(u, float)
    zeta = primitive(x, u) if zeta is None else np.asarray(zeta, float)
    xs, ys = np.asarray(xs, float), np.asarray(ys, float)
    Z = zeta_at(x, u, zeta, ys) - zeta_at(x, u, zeta, xs)
    return np.sqrt(4 * np.sin(np.pi * (ys - xs)) ** 2 + (2 * np.pi * Z) ** 2)


def pair_load(x: np.ndarray, xs, ys, weights) -> np.ndarray:
    """The load g of the pair rows on each cell: ``g(s) = Σ_p w_p 1[x_p ≤ s ≤ y_p]``, cell averages.

    A pairwise row p is ζ(y_p) − ζ(x_p) ≥ c/2π.  Its gradient in u is the indicator of
    [x_p, y_p] (ζ is the integral of u), so ``Σ_p w_p 1[x_p, y_p]`` is the right-hand side
    of the Euler–Lagrange equation, as g is for a thin rod.  For window rows, y = x + 1,
    it is the thin g(s) = ∫_{s−1}^s f.  For the parallel model it leaves out the
    ū-dependence of the rows' bound.

    Parameters
    ----------
    x : ndarray
        The mesh nodes.
    xs, ys, weights : array_like
        The pairs' ends (xs ≤ ys) and weights.

    Returns
    -------
    ndarray
        One value per cell [x_k, x_k+1]: the weight of the pairs covering it, averaged
        over the cell.
    """
    x = np.asarray(x, float)
    xs, ys, w = (np.asarray(a, float).ravel() for a in (xs, ys, weights))
    # the covered length of each cell, as the difference of a cumulative coverage function
    # C(s) = Σ_p w_p |[x_p, y_p] ∩ [0, s]|, piecewise linear with kinks at the ends
    ends = np.concatenate([xs, ys])
    slope = np.concatenate([w, -w])
    order = np.argsort(ends, kind="stable")
    ends, slope = ends[order], slope[order]
    cum_slope = np.cumsum(slope)
    # C at the kinks, then at the nodes by integrating the step function of slopes
    C_k = np.concatenate([[0.0], np.cumsum(cum_slope[:-1] * np.diff(ends))]) if ends.size else np.zeros(0)
    if ends.size == 0:
        return np.zeros(x.size - 1)
    k = np.searchsorted(ends, x, side="right") - 1
    inside = k >= 0
    C = np.zeros(x.size)
    C[inside] = C_k[k[inside]] + cum_slope[k[inside]] * (x[inside] - ends[k[inside]])
    return np.diff(C) / np.diff(x)


def _row_weights(x: np.ndarray, y: np.ndarray):
    """ζ(y) as weights on (ζ_j, u_j, u_j+1): returns j, and the weights of u_j and u_j+1."""
    j, tau, h = _cell(x, y)
    return j, h * (tau - 0.5 * tau ** 2), 0.5 * h * tau ** 2


# ---------------------------------------------------------------------------
# Closest partners and the independent distance check
# ---------------------------------------------------------------------------

def _golden(f, lo: np.ndarray, hi: np.ndarray, steps: int = GOLDEN_STEPS):
    """Vectorized golden-section minimization of f on [lo, hi] (elementwise); returns (argmin, min)."""
    a, b = lo.copy(), hi.copy()
    c = b - _GOLD * (b - a)
    d = a + _GOLD * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(steps):
        left = fc < fd                       # the minimum is in [a, d]: d becomes the new b
        b = np.where(left, d, b)
        a = np.where(left, a, c)
        new = np.where(left, b - _GOLD * (b - a), a + _GOLD * (b - a))
        fnew = f(new)                        # one new point per step, the other is reused
        c, d, fc, fd = (np.where(left, new, d), np.where(left, c, new),
                        np.where(left, fnew, fd), np.where(left, fc, fnew))
    t = np.where(fc < fd, c, d)
    # the ends themselves: a minimum at the end of an interval is not interior
    cand = np.stack([t, lo, hi])
    vals = np.stack([f(t), f(lo), f(hi)])
    k = np.argmin(vals, axis=0)
    idx = np.arange(t.size)
    return cand[k, idx], vals[k, idx]


def _minimize_on(f, lo: np.ndarray, hi: np.ndarray, samples: int = BAND_SAMPLES, steps: int = GOLDEN_STEPS):
    """Minimize f(t) (elementwise over rows) on [lo, hi]: sample, then golden section around the best sample."""
    n = lo.size
    if n == 0:
        return np.zeros(0), np.zeros(0)
    grid = np.linspace(0.0, 1.0, samples + 1)
    T = lo[:, None] + (hi - lo)[:, None] * grid[None, :]
    vals = f(T)
    k = np.argmin(vals, axis=1)
    step = (hi - lo) / samples
    a = np.maximum(lo, lo + (k - 1) * step)
    b = np.minimum(hi, lo + (k + 1) * step)
    return _golden(f, a, b, steps)


def closest_partners(x: np.ndarray, u: np.ndarray, delta: float, zeta: np.ndarray | None = None,
                     nodes: np.ndarray | None = None):
    """For each node x_i, the point y* of the next turn's band where the row's slack is least.

    The slack is φ(y) = ζ(y) − ζ(x_i) − c(y − x_i − 1)/2π over the band
    y ∈ [x_i + 1 − t*, x_i + 1 + t*] ∩ [0, T].  φ ≥ 0 for every y in the band is the
    pairwise condition for k = 1.  φ'' = u' − c''/2π ≥ u' + 2π(1 − δ²/2)/δ, so φ is convex
    on the band while ``|u'| < 2π(1 − δ²/2)/δ`` (δ ≤ √2; 63 at δ = 0.1).  The minimum is taken by
    sampling, then a golden-section refinement, with ζ exact between the nodes.

    Returns
    -------
    i : ndarray of int
        The nodes that have a band inside [0, T].
    y, phi : ndarray
        The partner and the slack there (in units of ζ: a window's B).
    """
    x, u = np.asarray(x, float), np.asarray(u, float)
    zeta = primitive(x, u) if zeta is None else np.asarray(zeta, float)
    T = float(x[-1])
    ts = band_half_width(delta)
    i = np.arange(x.size) if nodes is None else np.asarray(nodes)
    hi = np.minimum(ts, T - 1 - x[i])
    keep = hi >= -ts
    i, hi = i[keep], hi[keep]
    lo = np.full(i.size, -ts)
    xi, zi = x[i], zeta[i]

    def phi(t):
        xx = xi.reshape((-1,) + (1,) * (t.ndim - 1)) if t.ndim > 1 else xi
        zz = zi.reshape((-1,) + (1,) * (t.ndim - 1)) if t.ndim > 1 else zi
        y = np.clip(xx + 1 + t, 0.0, T)
        return zeta_at(x, u, zeta, y) - zz - _c(delta, t) / (2 * np.pi)

    t, val = _minimize_on(phi, lo, hi)
    return i, np.clip(xi + 1 + t, 0.0, T), val


def min_distance(x: np.ndarray, u: np.ndarray, delta: float, per_cell: int = 8,
                 zeta: np.ndarray | None = None, reach: float | None = None) -> dict:
    """The least distance between turns of the centre line, recomputed from nodal u alone (units of r).

    Nothing from the solver is used: ζ comes from u, exactly between the nodes.  The
    points x run over a sampling `per_cell` times finer than the mesh, nodes included.
    For each x and each k = 1, 2, … the distance D(x, y)/r is minimized over
    y ∈ [x + k − reach, x + k + reach] ∩ [0, T], by sampling and a golden-section
    refinement.  The default reach is max(1.5 t*, 0.02), never more than half a turn:
    y = x + s is searched only on the turn that faces x (s nearest to k), since points with
    s − k ≥ 1/2 belong to the next k, and a point on the same turn (s < 1/2) is a neighbour
    along the rod, not a facing turn (with d = 1.99 r, s = 0.3 of one turn is 1.62 r
    away while the facing turns are 1.99 r apart).  Pairs outside these windows are at
    least 2 sin(π reach) apart, reported as ``beyond``.  The check does not rely on the
    band argument: k ≥ 2 is searched too.

    Returns
    -------
    dict
        ``min_distance`` (D/r), ``at`` ([x, y] of the minimum), ``turns_apart`` (its k),
        ``per_turn_apart`` (the minimum for each k), ``at_nodes`` (the minimum over
        node x only), ``beyond`` and ``samples`` (how many x were sampled).
    """
    x, u = np.asarray(x, float), np.asarray(u, float)
    zeta = primitive(x, u) if zeta is None else np.asarray(zeta, float)
    T = float(x[-1])
    frac = np.arange(per_cell) / per_cell
    xs = np.concatenate([(x[:-1, None] + np.diff(x)[:, None] * frac[None, :]).ravel(), [T]])
    at_node = np.concatenate([np.tile(frac == 0, x.size - 1), [True]])
    zs = zeta_at(x, u, zeta, xs)
    w = min(max(1.5 * band_half_width(delta), 0.02) if reach is None else float(reach), 0.5)
    best = {"min_distance": math.inf, "at": None, "turns_apart": None, "per_turn_apart": {},
            "at_nodes": math.inf, "beyond": 2 * math.sin(math.pi * min(w, 0.5)), "samples": int(xs.size)}
    for k in range(1, int(math.floor(T + w)) + 1):
        lo_y = np.maximum(xs + k - w, 0.0)
        hi_y = np.minimum(xs + k + w, T)
        sel = hi_y > lo_y
        if not sel.any():
            continue
        xk, zk = xs[sel], zs[sel]

        def dist2(y, xk=xk, zk=zk):
            xx = xk.reshape((-1,) + (1,) * (y.ndim - 1)) if y.ndim > 1 else xk
            zz = zk.reshape((-1,) + (1,) * (y.ndim - 1)) if y.ndim > 1 else zk
            return 4 * np.sin(np.pi * (y - xx)) ** 2 + (2 * np.pi * (zeta_at(x, u, zeta, y) - zz)) ** 2

        y, d2 = _minimize_on(dist2, lo_y[sel], hi_y[sel], samples=32, steps=40)
        D = np.sqrt(np.maximum(d2, 0.0))
        m = int(np.argmin(D))
        best["per_turn_apart"][k] = float(D[m])
        node_sel = at_node[sel]
        if node_sel.any():
            best["at_nodes"] = min(best["at_nodes"], float(D[node_sel].min()))
        if D[m] < best["min_distance"]:
            best.update(min_distance=float(D[m]), at=[float(xk[m]), float(y[m])], turns_apart=k)
    return best


def curvature(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """κ r of the centre line on each cell (u' = Δu/h there, u its larger end value in magnitude).

    With X = r (cos 2πx, sin 2πx, 2πζ): κ r = √(u'²/4π² + 1 + u²) / (1 + u²)^{3/2}.
    The local part of the tube condition is κ ≤ 2/d, that is κ r δ/2 ≤ 1.
    """
    du = np.diff(u) / np.diff(x)
    um = np.minimum(np.abs(u[1:]), np.abs(u[:-1]))      # the smaller |u| gives the larger κ
    return np.sqrt(du ** 2 / (4 * np.pi ** 2) + 1 + um ** 2) / (1 + um ** 2) ** 1.5


# ---------------------------------------------------------------------------
# The uniform helix (a check with a known answer)
# ---------------------------------------------------------------------------

def helix_closest(c: float) -> tuple[float, float]:
    """For the uniform helix u ≡ c: the offset s of the closest point of the next turn, and D/r there.

    D²/r² = 4 sin²(πs) + (2πcs)² is least near s = 1, where its derivative
    4π sin(2πs) + 8π²c² s vanishes.  With s = 1 − ε this is sin(2πε) = 2πc²(1 − ε).  So
    the closest point is less than a whole turn ahead, by ε ≈ c² turns for a small pitch.
    A root with ε < 1/4 exists while c² < 2/(3π).
    """
    c = abs(float(c))
    if c == 0:
        return 1.0, 0.0

    def g(eps):
        return np.sin(2 * np.pi * eps) - 2 * np.pi * c * c * (1 - eps)

    if g(0.25) <= 0:
        raise ValueError(f"helix_closest: no closest point within a quarter turn of s = 1 for slope {c!r} "
                         f"(needs c² < 2/(3π))")
    eps = brentq(g, 0.0, 0.25, xtol=1e-16, rtol=1e-15)
    s = 1.0 - eps
    return s, math.sqrt(4 * math.sin(math.pi * eps) ** 2 + (2 * math.pi * c * s) ** 2)


def helix_min_distance(c: float) -> float:
    """D/r between neighbouring turns of the uniform helix u ≡ c (radius r, rise 2πrc per turn)."""
    return helix_closest(c)[1]


def helix_min_slope(delta: float) -> float:
    """The least slope c of a uniform helix of radius r whose turns are δr apart (a rod of diameter δr).

    It solves helix_min_distance(c) = δ.  The rise per turn is 2πrc.  For small δ,
    c ≈ δ/2π, the flat gap.  :func:`helix_min_distance` increases with c.
    """
    delta = check_thickness(delta)
    top = math.sqrt(2 / (3 * math.pi)) * (1 - 1e-9)
    if helix_min_distance(top) < delta:
        raise ValueError(f"constraint.thickness: no uniform helix has neighbouring turns {delta!r} r apart "
                         f"with the closest point within a quarter turn")
    return brentq(lambda c: helix_min_distance(c) - delta, 0.0, top, xtol=1e-16, rtol=1e-15)


# ---------------------------------------------------------------------------
# The constraint
# ---------------------------------------------------------------------------

def _band_pairs(x: np.ndarray, ts: float, exact_pairs: np.ndarray):
    """Node partners (i, j) with ``|x_j − x_i − 1| ≤ t*`` (the band), window pairs included."""
    lo = np.searchsorted(x, x + 1 - ts - 1e-12, side="left")
    hi = np.searchsorted(x, x + 1 + ts + 1e-12, side="right")
    counts = np.maximum(hi - lo, 0)
    i = np.repeat(np.arange(x.size), counts)
    j = np.concatenate([np.arange(a, b) for a, b in zip(lo, hi) if b > a] or [np.zeros(0, int)]).astype(int)
    pairs = np.unique(np.concatenate([np.stack([i, j], 1), exact_pairs]).reshape(-1, 2), axis=0)
    return pairs[:, 0], x[pairs[:, 1]], pairs[:, 1]


@dataclass(frozen=True, eq=False)
class Thickness(Constraint):
    """A rod of diameter d = δ r: the pairwise distance condition between neighbouring turns.

    Parameters
    ----------
    d : float
        The diameter in units of the cylinder radius, 0 < d < 2 (``constraint.thickness``).
    radius : float
        The cylinder radius r (``model.params.r``, 1 without it).  It only converts the
        reported distances into lengths (``diameter = d r``).
    model : {'pairwise', 'parallel'}
        ``'pairwise'``: ζ(x_i + 1 + t) − ζ(x_i) ≥ c(t)/2π over the band ``|t| ≤ t*``, linear
        rows.  ``'parallel'``: 2πB(x_i) ≥ δ √(1 + ū²) on the windows, ū = (u_i + u_j)/2,
        nonlinear rows (``constraint.thickness_model``).
    partners : tuple (node indices, positions) or None
        Pairwise model only: the pair set.  None pairs every node with every node of its
        band.  Given, the rows are the window pairs plus these (x_i, y) pairs, y anywhere.
        :class:`ThicknessContinuation` builds this set with :meth:`around`.
    windows : bool
        With `partners`, also keep the window pair (t = 0) of every node.  Its row,
        B ≥ δ/2π, keeps the order of the turns.  False leaves the partners alone; the
        atom test of :func:`analyze_thickness` uses that.
    check_distance : bool
        Compute :func:`min_distance` in the report (:meth:`invert`).  The continuation skips
        it on the intermediate rounds and adds it at the end.

    Each row's multiplier is reported as a weight (the units of Problem (A)'s window
    force) and as a force along the line between the two points (see the module).
    """

    d: float
    radius: float = 1.0
    model: str = "pairwise"
    partners: tuple | None = None
    windows: bool = True
    check_distance: bool = True
    name = "thickness"

    def __post_init__(self):
        object.__setattr__(self, "d", check_thickness(self.d, self.model))
        r = self.radius
        if isinstance(r, bool) or not isinstance(r, numbers.Real) or not (math.isfinite(r) and r > 0):
            raise ValueError(f"constraint.thickness: the cylinder radius (model.params.r) must be a finite "
                             f"number > 0, got {r!r}")
        object.__setattr__(self, "radius", float(r))
        if self.partners is not None:
            if self.model != "pairwise":
                raise ValueError("constraint.thickness_model: partners are for the pairwise model")
            i, y = (np.asarray(a) for a in self.partners)
            object.__setattr__(self, "partners", (i.astype(np.int64), y.astype(float)))

    # ---- what the transcription needs ------------------------------------------------
    @property
    def linear(self) -> bool:
        """The pairwise rows are linear in w; the parallel model's are not."""
        return self.model == "pairwise"

    @property
    def band(self) -> float:
        """t*, the half width of the band in turns."""
        return band_half_width(self.d)

    @property
    def pairing(self) -> str:
        """``'band'`` (every node partner in the band) or ``'closest'`` (an explicit pair set)."""
        if self.model == "parallel":
            return "windows"
        return "band" if self.partners is None else "closest"

    def pairs(self, mesh: Mesh):
        """The rows' pairs: node indices i, partner positions y, and t = y − x_i − 1."""
        x = mesh.x
        if self.model == "parallel":
            i = mesh.pairs[:, 0]
            y = x[mesh.pairs[:, 1]]
        elif self.partners is None:
            i, y, _ = _band_pairs(x, self.band, mesh.pairs)
        else:
            pi, py = self.partners
            base = mesh.pairs if self.windows else np.zeros((0, 2), np.int64)
            i = np.concatenate([base[:, 0], pi])
            y = np.concatenate([x[base[:, 1]], py])
        return i, y, y - x[i] - 1

    def around(self, mesh: Mesh, u: np.ndarray, margin: float = math.inf, tol: float = 0.0) -> "Thickness":
        """This constraint with the closest partners of `u` added where the slack is below `margin`.

        A partner within `tol` (in x) of one the node already has is not added again.  So
        a later round only adds the points that moved.
        """
        i, y, phi = closest_partners(mesh.x, u, self.d)
        sel = phi < margin
        i, y = i[sel], y[sel]
        if self.partners is not None and self.partners[0].size:
            old_i, old_y = self.partners
            # one number per pair, node by node (y ∈ [0, T], so nodes never overlap); the
            # nearest existing pair of the same node decides whether a partner is new
            span = 4 * (mesh.T + 2)
            ks = np.sort(old_i * span + old_y)
            q = i * span + y
            pos = np.searchsorted(ks, q)
            near = np.minimum(np.abs(ks[np.clip(pos - 1, 0, ks.size - 1)] - q),
                              np.abs(ks[np.clip(pos, 0, ks.size - 1)] - q))
            new = near > max(tol, 1e-14)
            i = np.concatenate([old_i, i[new]])
            y = np.concatenate([old_y, y[new]])
        return replace(self, partners=(i, y))

    def apply(self, layout, offset, w, u):
        mesh = layout.mesh
        x = mesh.x
        i, y, t = self.pairs(mesh)
        M = i.size
        if self.model == "parallel":
            j = mesh.pairs[:, 1]
            ub = 0.5 * (u[i.tolist()] + u[j.tolist()])
            g = (w[layout.zeta(j).tolist()] - w[layout.zeta(i).tolist()]
                 - self.d / (2 * np.pi) * ca.sqrt(1 + ub ** 2))
            return [Rows(self.name, np.zeros(M), np.full(M, np.inf), g=g)]
        j, wl, wr = _row_weights(x, y)
        r = np.arange(M)
        cols = [layout.zeta(j), layout.u_index[j], layout.u_index[j + 1], layout.zeta(i)]
        vals = [np.ones(M), wl, wr, -np.ones(M)]
        rows = np.concatenate([r] * 4)
        A = sp.coo_matrix((np.concatenate(vals), (rows, np.concatenate(cols))), shape=(M, layout.n_w)).tocsr()
        A.eliminate_zeros()
        return [Rows(self.name, _c(self.d, t) / (2 * np.pi), np.full(M, np.inf), A=A)]

    # ---- what the solution says ------------------------------------------------------
    def slack(self, mesh: Mesh, u: np.ndarray) -> np.ndarray:
        """The rows' slack at u (ζ units), recomputed from u."""
        x = mesh.x
        zeta = primitive(x, u)
        i, y, t = self.pairs(mesh)
        Z = zeta_at(x, u, zeta, y) - zeta[i]
        if self.model == "parallel":
            ub = 0.5 * (u[i] + u[mesh.pairs[:, 1]])
            return Z - self.d / (2 * np.pi) * np.sqrt(1 + ub ** 2)
        return Z - _c(self.d, t) / (2 * np.pi)

    def violation(self, mesh: Mesh, u: np.ndarray) -> float:
        """The largest violation of the condition itself at the nodes, recomputed from u.

        For the pairwise model this is over every y of every band, not only the rows'
        pairs; for the parallel model it is over the windows.  ζ units; 0 when it holds.
        """
        if self.model == "parallel":
            s = self.slack(mesh, u)
            return float(max(0.0, -s.min())) if s.size else 0.0
        _, _, phi = closest_partners(mesh.x, u, self.d)
        rows = self.slack(mesh, u)
        worst = min(phi.min() if phi.size else 0.0, rows.min() if rows.size else 0.0)
        return float(max(0.0, -worst))

    def invert(self, mesh, u, lam):
        return thickness_report(self, mesh, u, -np.asarray(lam[self.name], float),
                                fine=8 if self.check_distance else 0)

    def feasible(self, mesh, u, report, tol):
        t = Tolerances.for_solution(tol, mesh.x, u, primitive(mesh.x, u)).feasibility
        return self.violation(mesh, u) <= t



def _directions(x: np.ndarray, y: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """Unit vectors from X(x) to X(y), X = r (cos 2πx, sin 2πx, 2πζ)."""
    v = np.stack([np.cos(2 * np.pi * y) - np.cos(2 * np.pi * x), np.sin(2 * np.pi * y) - np.sin(2 * np.pi * x),
                  2 * np.pi * Z], 1)
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def group_atoms(xs: np.ndarray, ys: np.ndarray, weights: np.ndarray, forces: np.ndarray, h: float,
                directions: np.ndarray | None = None):
    """Group contact weights (by node x) into atoms and a spread part.

    A peak is a node whose weight is at least :data:`PEAK_FRACTION` of the heaviest
    node's.  Peaks at most ATOM_GAP · h apart form one atom.  An atom also takes in
    the weight within ATOM_GAP · h of its peaks: a Dirac between two nodes spreads over
    the rows next to it.  Everything else is the spread part.

    Parameters
    ----------
    xs, ys, weights, forces : ndarray
        Per contact: its node x, its partner y, its weight and its force.
    h : float
        The mesh spacing.
    directions : ndarray of shape (n, 3), optional
        Per contact: the unit vector n from X(x) to X(y).  Given, each atom also gets the
        direction of its resultant force.

    Returns
    -------
    atoms : list of dict
        ``x`` (weighted mean), ``y`` (weighted mean partner), ``weight``, ``force``,
        ``width`` (extent in x), ``rows`` (how many contacts), and with `directions`
        ``direction``: Σ F_p n_p normalized, the unit vector of the atom's resultant.
    spread : ndarray of bool
        Per contact: not in an atom.
    """
    if xs.size == 0:
        return [], np.zeros(0, bool)
    ux, inv = np.unique(xs, return_inverse=True)
    uw = np.bincount(inv, weights=weights, minlength=ux.size)
    peaks = ux[uw >= PEAK_FRACTION * uw.max()]
    runs = np.split(peaks, np.flatnonzero(np.diff(peaks) > ATOM_GAP * h + 1e-12) + 1)
    member = np.full(xs.size, -1)
    for k, run in enumerate(runs):
        near = (xs >= run[0] - ATOM_GAP * h - 1e-12) & (xs <= run[-1] + ATOM_GAP * h + 1e-12) & (member < 0)
        member[near] = k
    atoms = []
    for k in range(len(runs)):
        sel = member == k
        w = weights[sel]
        atom = {"x": float(np.dot(xs[sel], w) / w.sum()), "y": float(np.dot(ys[sel], w) / w.sum()),
                "weight": float(w.sum()), "force": float(forces[sel].sum()),
                "width": float(xs[sel].max() - xs[sel].min()), "rows": int(sel.sum())}
        if directions is not None:
            v = (np.asarray(forces)[sel, None] * np.asarray(directions)[sel]).sum(0)
            atom["direction"] = [float(c) for c in v / max(float(np.linalg.norm(v)), 1e-300)]
        atoms.append(atom)
    return atoms, member < 0


def thickness_report(con: Thickness, mesh: Mesh, u: np.ndarray, weight: np.ndarray,
                     fine: int = 8) -> dict:
    """The report of a thick solve: contacts with their forces, atoms, force per turn, min_distance.

    Parameters
    ----------
    con : Thickness
    mesh : Mesh
    u : ndarray
        The solution.
    weight : ndarray
        The rows' multipliers with sign flipped, −λ ≥ 0 (window-force units).
    fine : int
        :func:`min_distance` samples x `fine` times finer than the mesh.  0 skips it.

    Returns
    -------
    dict
        ``contacts``: the rows with a weight of at least :data:`CONTACT_FRACTION` of the
        heaviest, each with the keys of :data:`CONTACT_KEYS` (x, y, weight, force,
        direction, distance).  ``tail_weight``: what the lighter rows carry.  ``atoms``
        (each with :data:`ATOM_KEYS`), ``spread_weight``: :func:`group_atoms`.
        ``contact_intervals``: the runs of nodes whose closest partner is within
        :data:`CONTACT_GAP` of touching, a geometric set.  ``weight_per_turn`` and
        ``force_per_turn``, by the turn of x.  ``min_distance`` and its companions:
        :func:`min_distance`.  ``pitch``: 2πB at the middle window, in units of r.
        ``local_condition``: max κ r δ/2, which must stay ≤ 1.
    """
    x = mesh.x
    zeta = primitive(x, u)
    i, y, t = con.pairs(mesh)
    Z = zeta_at(x, u, zeta, y) - zeta[i]
    delta = con.d
    if con.model == "parallel":
        ub = 0.5 * (u[i] + u[mesh.pairs[:, 1]])
        force = weight * np.sqrt(1 + ub ** 2) / (2 * np.pi)
        # between parallel strands the force is normal to them, in the cylinder's surface
        ang = 2 * np.pi * x[i]
        n = np.stack([ub * np.sin(ang), -ub * np.cos(ang), np.ones_like(ub)], 1) / np.sqrt(1 + ub ** 2)[:, None]
    else:
        c = _c(delta, t)
        force = weight * delta / (2 * np.pi * np.maximum(c, 1e-300))
        n = _directions(x[i], y, Z)
    wmax = float(weight.max()) if weight.size else 0.0
    keep = (weight > 0) & (weight >= CONTACT_FRACTION * wmax)
    order = np.argsort(x[i][keep] + 1e-9 * y[keep], kind="stable")
    ci, cy, cw, cf, cn = i[keep][order], y[keep][order], weight[keep][order], force[keep][order], n[keep][order]
    cd = pair_distance(x, u, x[ci], cy, zeta)
    contacts = [{"x": float(x[a]), "y": float(b), "weight": float(wt), "force": float(f),
                 "direction": [float(v) for v in d], "distance": float(D)}
                for a, b, wt, f, d, D in zip(ci, cy, cw, cf, cn, cd)]
    atoms, spread = _contact_atoms(x, u, zeta, x[ci], cy, cw, cf, cn, mesh.h)
    turns = max(1, int(math.ceil(mesh.T)))
    turn = np.minimum(np.floor(x[ci]).astype(int), turns - 1)
    per_turn_w = np.bincount(turn, weights=cw, minlength=turns)
    per_turn_f = np.bincount(turn, weights=cf, minlength=turns)
    # the geometric contact set: nodes whose closest partner (or own row) is within CONTACT_GAP of touching
    if con.model == "parallel":
        gx, gphi = x[i], con.slack(mesh, u)
    else:
        gi, _, gphi = closest_partners(x, u, delta, zeta)
        gx = x[gi]
    touching = contact_intervals(gx, gphi, ATOM_GAP * mesh.h, CONTACT_GAP)
    kr = curvature(x, u)
    B = zeta[mesh.pairs[:, 1]] - zeta[mesh.pairs[:, 0]] if mesh.pairs.size else np.zeros(0)
    mid = int(np.argmin(np.abs(x[mesh.pairs[:, 0]] - 0.5 * (mesh.T - 1)))) if B.size else None
    out = {
        "d": delta,
        "diameter": delta * con.radius,
        "radius": float(con.radius),
        "model": con.model,
        "pairing": con.pairing,
        "band_half_width": con.band,
        "rows": int(i.size),
        "contacts": contacts,
        "tail_weight": float(weight[(weight > 0) & ~keep].sum()),
        "atoms": atoms,
        "spread_weight": float(cw[spread].sum()),
        "contact_intervals": touching,
        "total_weight": float(cw.sum()),
        "total_force": float(cf.sum()),
        "weight_per_turn": [float(v) for v in per_turn_w],
        "force_per_turn": [float(v) for v in per_turn_f],
        "pitch": float(2 * np.pi * B[mid]) if mid is not None else None,
        "pitch_min": float(2 * np.pi * B.min()) if B.size else None,
        "curvature_max": float(kr.max()) if kr.size else 0.0,
        "local_condition": float(kr.max() * delta / 2) if kr.size else 0.0,
    }
    if fine:
        out.update(distance_report(x, u, delta, fine, zeta))
    return out


def _contact_atoms(x, u, zeta, xs, ys, weights, forces, directions, h):
    """:func:`group_atoms` with each atom's direction and the distance D/r between its x and y."""
    atoms, spread = group_atoms(xs, ys, weights, forces, h, directions)
    if atoms:
        D = pair_distance(x, u, [a["x"] for a in atoms], [a["y"] for a in atoms], zeta)
        for a, v in zip(atoms, D):
            a["distance"] = float(v)
    return atoms, spread


def distance_report(x: np.ndarray, u: np.ndarray, delta: float, fine: int = 8, zeta=None) -> dict:
    """The :func:`min_distance` entries of the report (``min_distance``, ``distance_deficit``, …)."""
    md = min_distance(x, u, delta, per_cell=fine, zeta=zeta)
    return {
        "min_distance": md["min_distance"],
        "min_distance_at": md["at"],
        "min_distance_turns_apart": md["turns_apart"],
        "min_distance_per_turn_apart": {str(k): v for k, v in md["per_turn_apart"].items()},
        "min_distance_at_nodes": md["at_nodes"],
        "min_distance_beyond": md["beyond"],
        "min_distance_samples": md["samples"],
        "distance_deficit": float(delta - md["min_distance"]),
    }


# ---------------------------------------------------------------------------
# The method: thin coil first, then continuation in d with the closest pairing
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class ThicknessContinuation(Method):
    """Solve a thick problem from the thin one: Problem (A) first, then warm solves in d.

    The problem's :class:`Thickness` constraint is removed and the rest is solved by
    `start` (:class:`~rodopt.methods.Direct` by default): the thin coil.  Then, for each d
    of the schedule, up to the problem's own d, warm solves follow.  With the pairwise
    model the pair set comes from the closest partners of the last iterate.  After each
    solve the closest partners of the new iterate are recomputed over the continuous
    bands.  Those with a slack below `margin` are added and the problem is re-solved
    warm, until no y in any band is violated or `rounds` is reached.

    Parameters
    ----------
    fractions : tuple of float
        The schedule as fractions of the target d, ending at 1.  The default (1.0,) goes
        straight to d; no step was needed on the rod coil up to d = r.
    start : Method, optional
        How the thin problem is solved.  ``Warm(thin_solution)`` reuses a thin solve.
    rounds : int
        Most closest-pairing rounds per d.
    pairing : {'closest', 'band'}
        ``'band'`` keeps the constraint's band pairs (:meth:`Thickness.pairs`).  It is one
        solve per d, for comparison.
    margin : float
        A new closest partner is added when its slack is below this (ζ units).  It is
        positive so that rows about to become active are there for the next solve.

    The solution's ``constraints['thickness']`` carries the report of the last solve, with
    :func:`min_distance`, and ``continuation``: one entry per solve with d, round, rows,
    iterations, seconds, status, max_violation and energy.  Its iterations and seconds
    are the totals, the thin solve included.
    """

    fractions: tuple = (1.0,)
    start: Method | None = None
    rounds: int = 8
    pairing: str = "closest"
    margin: float = 1e-7
    name = "thickness-continuation"

    def accepts(self, problem: Problem) -> str | None:
        if not isinstance(problem.constraint("thickness"), Thickness):
            return "the thickness continuation needs a constraint.thickness"
        return None

    def solve(self, problem: Problem, options: SolverOptions | None = None):
        options = options or SolverOptions()
        why = self.accepts(problem)
        if why is not None:
            raise ValueError(f"solver.method: {why}")
        th = problem.constraint("thickness")
        if self.pairing not in ("closest", "band"):
            raise ValueError(f"thickness pairing: 'closest' or 'band', got {self.pairing!r}")
        fr = [float(f) for f in self.fractions]
        if not fr or fr[-1] != 1.0 or any(not 0 < f <= 1 for f in fr):
            raise ValueError(f"thickness continuation: fractions in (0, 1] ending at 1, got {self.fractions!r}")
        others = tuple(c for c in problem.constraints if c is not th)
        mesh = problem.mesh
        t0 = time.perf_counter()
        sol = (self.start or Direct()).solve(replace(problem, constraints=others), options)
        path = [_step(sol, 0.0, 0, 0, None)]
        iters, secs = sol.iterations, sol.solve_seconds + sol.build_seconds
        if not sol.success:
            return replace(sol, method=self.name)
        tol = Tolerances.for_solution(options.tol, mesh.x, sol.u, sol.zeta).feasibility
        u, con = sol.u, th
        closest = con.model == "pairwise" and self.pairing == "closest"
        for f in fr:
            con = replace(th, d=th.d * f, partners=None, check_distance=False)
            if closest:
                con = con.around(mesh, u)
            for k in range(1, (self.rounds if closest else 1) + 1):
                sol = Warm(u).solve(replace(problem, constraints=others + (con,)), options)
                iters += sol.iterations
                secs += sol.solve_seconds + sol.build_seconds
                viol = con.violation(mesh, sol.u)
                path.append(_step(sol, con.d, k, int(con.pairs(mesh)[0].size), viol))
                if sol.status not in _CONVERGED:
                    break
                u = sol.u
                if not closest or viol <= 0.5 * tol:
                    break
                con = con.around(mesh, u, margin=self.margin, tol=1e-12)
            if sol.status not in _CONVERGED:
                break
        rep = dict(sol.constraints.get("thickness", {}))
        if rep:
            rep.update(distance_report(mesh.x, sol.u, con.d, zeta=sol.zeta))
        rep["continuation"] = path
        rep["wall_seconds"] = time.perf_counter() - t0
        return replace(sol, constraints={**sol.constraints, "thickness": rep}, iterations=iters,
                       solve_seconds=secs, build_seconds=0.0, method=self.name)


_CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def _step(sol, d, k, rows, viol) -> dict:
    return {"d": d, "round": k, "rows": rows, "iterations": sol.iterations,
            "seconds": sol.solve_seconds + sol.build_seconds, "status": sol.status,
            "max_violation": viol, "energy": sol.energy}


# ---------------------------------------------------------------------------
# The analysis of a thick solution
# ---------------------------------------------------------------------------

def atom_test(problem: Problem, sol, fraction: float = PEAK_FRACTION, options: SolverOptions | None = None) -> dict:
    """Is the force of a thick solution a train of atoms?  Solve with the atoms' rows alone and see.

    The rows of the contacts that belong to atoms (:func:`group_atoms`, each row at least
    `fraction` of the heaviest) are kept; every other thickness row is dropped.  The
    relaxation is solved warm from `sol`.  If the atoms alone carried the force, its
    solution would still meet the whole condition.  Otherwise the condition is violated
    where the dropped force was needed.

    Returns
    -------
    dict
        ``rows``, ``energy_change`` (relaxed − full), ``max_violation`` (ζ units, over every
        band, from u), ``violated_at`` (the nodes violated by more than 1 % of the largest
        violation, as [first, last] runs), ``status``.
    """
    th = problem.constraint("thickness")
    rep = sol.constraints.get("thickness", {})
    if not isinstance(th, Thickness) or th.model != "pairwise" or not rep.get("contacts"):
        return {"rows": 0, "energy_change": None, "max_violation": None, "violated_at": [], "status": "not run"}
    mesh = problem.mesh
    c = rep["contacts"]
    xs = np.array([q["x"] for q in c])
    ys = np.array([q["y"] for q in c])
    ws = np.array([q["weight"] for q in c])
    _, spread = group_atoms(xs, ys, ws, ws, mesh.h)
    sel = ~spread & (ws >= fraction * ws.max())
    nodes = np.searchsorted(mesh.x, xs[sel] - 1e-12)
    relaxed = replace(th, partners=(nodes, ys[sel]), windows=False, check_distance=False)
    others = tuple(k for k in problem.constraints if k is not th)
    s2 = Warm(sol.u).solve(replace(problem, constraints=others + (relaxed,)), options)
    i, _, phi = closest_partners(mesh.x, s2.u, th.d)
    worst = float(max(0.0, -phi.min())) if phi.size else 0.0
    bad = phi < -0.01 * worst if worst > 0 else np.zeros(phi.size, bool)
    return {"rows": int(sel.sum()), "energy_change": float(s2.energy - sol.energy), "max_violation": worst,
            "violated_at": contact_intervals(mesh.x[i], np.where(bad, 0.0, 1.0), ATOM_GAP * mesh.h, 0.5),
            "status": s2.status}


def analyze_thickness(problem: Problem, sol, test_atoms: bool = True) -> dict:
    """What a thick solution's contact looks like, in place of the thin-rod theorem's checks.

    The thin-rod checks are not applicable for d > 0 (:data:`THIN_THEOREM_NOT_APPLICABLE`).
    Measured instead: the contacts and atoms (their number, positions x and partners y,
    weights, forces), the spread weight and the force per turn.  Also the geometric
    contact set, :func:`min_distance` (≥ d within the discretization error), the local
    curvature condition and, with `test_atoms`, :func:`atom_test`.

    Returns
    -------
    dict
        The ``thickness`` block of summary.json, with the keys of :data:`ANALYSIS_KEYS`:
        ``thin_theorem`` ({applicable: False, reason}), ``d``, ``model``, ``radius``,
        ``diameter``; ``atoms`` (each with :data:`ATOM_KEYS`) and ``atom_count``;
        ``contacts`` (each with :data:`CONTACT_KEYS`) and ``contact_count``;
        ``spread_weight``, ``spread_fraction``, ``tail_weight``; ``contact_intervals``;
        ``weight_per_turn``, ``force_per_turn``, ``total_weight``, ``total_force``;
        ``min_distance`` with ``min_distance_at``, ``min_distance_turns_apart``,
        ``min_distance_at_nodes`` and ``distance_deficit``; ``local_condition``,
        ``pitch``; ``feasible`` (the condition at every node, every y in the band,
        recomputed from u) and ``atom_test``.
    """
    th = problem.constraint("thickness")
    if not isinstance(th, Thickness):
        raise ValueError("analyze_thickness: the problem has no constraint.thickness")
    rep = dict(sol.constraints.get("thickness", {}))
    mesh = problem.mesh
    # always recomputed from u: a stored report may come from another version's search
    rep.update(distance_report(mesh.x, sol.u, th.d, zeta=sol.zeta))
    total = rep.get("total_weight", 0.0) or 0.0
    tol = Tolerances.for_solution(sol.tol, sol.x, sol.u, sol.zeta).feasibility
    # the contacts and atoms with their geometry, recomputed from u (a solution file of an
    # earlier version carries the contacts without the distances)
    contacts, atoms = list(rep.get("contacts", [])), rep.get("atoms", [])
    if contacts:
        zeta = primitive(mesh.x, sol.u)
        xs, ys = (np.array([c[k] for c in contacts], float) for k in ("x", "y"))
        D = pair_distance(mesh.x, sol.u, xs, ys, zeta)
        contacts = [{**c, "distance": float(v)} for c, v in zip(contacts, D)]
        atoms, _ = _contact_atoms(mesh.x, sol.u, zeta, xs, ys, np.array([c["weight"] for c in contacts], float),
                                  np.array([c["force"] for c in contacts], float),
                                  np.array([c["direction"] for c in contacts], float).reshape(-1, 3), mesh.h)
    out = {
        "thin_theorem": {"applicable": False, "reason": THIN_THEOREM_NOT_APPLICABLE},
        "d": th.d, "model": th.model,
        "radius": th.radius, "diameter": th.d * th.radius,
        "atoms": atoms,
        "atom_count": len(atoms),
        "contacts": contacts,
        "contact_count": len(contacts),
        "spread_weight": rep.get("spread_weight"),
        "spread_fraction": (rep.get("spread_weight", 0.0) / total) if total > 0 else None,
        "tail_weight": rep.get("tail_weight"),
        "contact_intervals": rep.get("contact_intervals", []),
        "weight_per_turn": rep.get("weight_per_turn", []),
        "force_per_turn": rep.get("force_per_turn", []),
        "total_weight": total,
        "total_force": rep.get("total_force", 0.0),
        "min_distance": rep["min_distance"],
        "min_distance_at": rep.get("min_distance_at"),
        "min_distance_turns_apart": rep.get("min_distance_turns_apart"),
        "min_distance_at_nodes": rep.get("min_distance_at_nodes"),
        "distance_deficit": rep["distance_deficit"],
        "local_condition": rep.get("local_condition"),
        "pitch": rep.get("pitch"),
        "feasible": bool(th.violation(mesh, sol.u) <= tol),
    }
    # between nodes the pairing can miss the closest point by the gap bound (the mesh's own
    # discretization error, not the solver's): the recomputed distance is judged against it
    slope = float(np.abs(sol.u).max()) if sol.u.size else 0.0
    out["distance_tolerance"] = gap_bound(th.d, mesh.h, slope)
    out.update(distance_verdict(th.d, rep["min_distance"], out["distance_tolerance"], out["feasible"]))
    out["atom_test"] = atom_test(problem, sol) if test_atoms and sol.success else None
    return out


def distance_verdict(delta: float, distance: float, tolerance: float, at_nodes: bool) -> dict:
    """The verdict on the distance between turns: at the nodes, then between them within `tolerance`.

    The check between nodes asks min distance ≥ d − tolerance.  When the tolerance (the
    pairing's discretization error, :func:`gap_bound`) is at least d, that holds for any
    distance ≥ 0, so the check cannot fail: it is not applicable, with the reason (refine
    the mesh until h ≪ d).  ``feasible`` is the condition at every node and, where the check
    applies, between the nodes; ``feasible_at_nodes`` the first alone.

    Returns
    -------
    dict
        ``feasible``, ``feasible_at_nodes``, ``feasible_between_nodes`` (None when not
        applicable), ``between_nodes_check`` ({applicable, passed, error, tolerance,
        reason}) and ``verdict`` (one line).
    """
    deficit = float(delta - distance)
    if not tolerance < delta:
        reason = (f"the pairing's discretization error between nodes {tolerance:.2g} r is not below d = {delta:g} r: "
                  "a min distance ≥ d − error holds for any rod, so the check cannot fail (refine the mesh: h ≪ d)")
        between = None
        check = {"applicable": False, "passed": None, "error": deficit, "tolerance": tolerance, "reason": reason}
        words = (f"the condition holds at every node (recomputed from u); between nodes not applicable: {reason}"
                 if at_nodes else "the condition FAILS at a node (recomputed from u)")
    else:
        between = bool(deficit <= tolerance)
        check = {"applicable": True, "passed": between, "error": deficit, "tolerance": tolerance, "reason": None}
        words = (("the condition holds at every node (recomputed from u)" if at_nodes else
                  "the condition FAILS at a node (recomputed from u)")
                 + f"; between nodes min distance {distance:.6g} r, deficit {deficit:.3g} "
                 + ("within" if between else "BEYOND") + f" the pairing's discretization error {tolerance:.2g} r")
    return {"feasible": bool(at_nodes and between is not False), "feasible_at_nodes": bool(at_nodes),
            "feasible_between_nodes": between, "between_nodes_check": check, "verdict": words}
