"""The simple model exactly: a = 1/2, b = (u + 1)²/2, equal end values u(0) = u(T) = c.

The Euler–Lagrange equation is −u'' + u + 1 = g with g = ∫_{x−1}^x f piecewise
constant, so on each piece u = (g − 1) + A cosh(x − m) + B sinh(x − m), m the
piece's midpoint (so no coefficient grows like e^T), joined C¹.  f is the
theorem's delta train for a contact interval [x0, T − 1 − x0] with ∫_{x0}^{x0+1} g = G,
and g is computed *from f*.

The regime is decided by analytic conditions, not by a tolerance.  g has jumps but no
deltas, so u is C¹ and B = B(u) is C², with

    B'(x) = u(x + 1) − u(x),    B''(x) = u'(x + 1) − u'(x) = ∫_x^{x+1} u'' = B(x) + 1 − ∫_x^{x+1} g.

* none:     B of the unconstrained minimizer is ≥ 0 at the centre window (for c > −1 that
            B is convex and symmetric, so the centre window is its minimum).
* point:    f = m δ(x0), x0 = (T − 1)/2; B(x0) = 0 fixes m, B'(x0) = 0 by symmetry.  It is the
            minimizer iff m ≥ 0 and B''(x0) = 1 − m ≥ 0: then B'' − B = 1 − ∫g ≥ 1 − m ≥ 0 on
            [0, T − 1] with B(x0) = B'(x0) = 0, so B ≥ 0 everywhere; if B''(x0) < 0, B < 0 beside x0.
* interval: B = 0 on [x0, x1] with x1 > x0 forces B''(x0) = 0, i.e. G = 1 exactly; x0 solves
            B(x0) = 0, and B'(x0) = u(x0 + 1) − u(x0) = 0 and B ≥ 0 are then checked.

The problem is convex, so a candidate with f ≥ 0, B ≥ 0 and B = 0 at every atom is the
global minimizer.  For c = 1 the thresholds have closed forms: contact starts at
T = 2·arccosh(4 sinh ½) and the point becomes an interval at T_c = 1 + 2 ln(2 + √3); the
contact length L = T − 1 − 2x0 is an integer k exactly at T = T_c + k (:func:`p_change_thresholds`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from .theory import predict

__all__ = ["ExactSimple", "exact_simple", "regime_thresholds", "p_change_thresholds", "continuum_checks"]

_GRID = 4001          # sanity grid for B ≥ 0 on [0, T − 1]
_SANITY = 1e-12       # roundoff allowance of that sanity check (never decides a boundary)


@dataclass(frozen=True)
class ExactSimple:
    """The constrained minimizer of the simple model.

    Attributes
    ----------
    T, end : float
        Domain length and the common end value.
    regime : {'none', 'point', 'interval'}
    atoms : ndarray (n, 2)
        Positions and weights of f.
    x0, G : float
        Start of the contact set and ∫_x^{x+1} g on it (NaN, 0 without contact; m for a
        point; exactly 1 on an interval).
    """

    T: float
    end: float
    regime: str
    atoms: np.ndarray
    x0: float
    G: float
    _breaks: np.ndarray
    _q: np.ndarray
    _A: np.ndarray
    _B: np.ndarray

    def _piece(self, x):
        x = np.asarray(x, float)
        k = np.clip(np.searchsorted(self._breaks, x, side="right") - 1, 0, self._q.size - 1)
        return k, x - 0.5 * (self._breaks[k] + self._breaks[k + 1])

    def u(self, x) -> np.ndarray:
        """u(x) on any points of [0, T]."""
        k, t = self._piece(x)
        return self._q[k] + self._A[k] * np.cosh(t) + self._B[k] * np.sinh(t)

    def du(self, x) -> np.ndarray:
        """u'(x) (continuous: g has no deltas)."""
        k, t = self._piece(x)
        return self._A[k] * np.sinh(t) + self._B[k] * np.cosh(t)

    def g(self, x) -> np.ndarray:
        """g(x) = ∫_{x−1}^x f (piecewise constant)."""
        k, _ = self._piece(x)
        return self._q[k] + 1.0

    def _piece_integrals(self):
        half = 0.5 * np.diff(self._breaks)
        return 2 * self._q * half + 2 * self._A * np.sinh(half)   # ∫ u over each piece (odd part drops)

    def U(self, x) -> np.ndarray:
        """ζ(x)/2π = ∫_0^x u, exactly."""
        k, t = self._piece(x)
        half = 0.5 * np.diff(self._breaks)
        cum = np.concatenate([[0.0], np.cumsum(self._piece_integrals())])
        # ∫_{−half}^{t} of the piece
        part = self._q[k] * (t + half[k]) + self._A[k] * (np.sinh(t) + np.sinh(half[k])) \
            + self._B[k] * (np.cosh(t) - np.cosh(half[k]))
        return cum[k] + part

    def B(self, x) -> np.ndarray:
        """B(u)(x) = ∫_x^{x+1} u."""
        x = np.asarray(x, float)
        return self.U(x + 1.0) - self.U(x)

    def dB(self, x) -> np.ndarray:
        """B'(x) = u(x + 1) − u(x)."""
        x = np.asarray(x, float)
        return self.u(x + 1.0) - self.u(x)

    def d2B(self, x) -> np.ndarray:
        """B''(x) = u'(x + 1) − u'(x); two-sided, since u is C¹."""
        x = np.asarray(x, float)
        return self.du(x + 1.0) - self.du(x)

    @property
    def L(self) -> float:
        """Length of the contact set (NaN without contact, 0 for a point)."""
        return np.nan if self.regime == "none" else float(self.T - 1.0 - 2.0 * self.x0)

    @property
    def energy(self) -> float:
        """F(u) = ∫ ½u'² + ½(u + 1)², in closed form piece by piece."""
        ell = np.diff(self._breaks)
        s = 0.5 * ell
        g, A, B = self._q + 1.0, self._A, self._B
        # ½ ∫_{−s}^{s} [g² + 2g(A cosh t + B sinh t) + (A² + B²) cosh 2t + 2AB sinh 2t] dt
        return float(0.5 * np.sum(g * g * ell + 4 * g * A * np.sinh(s) + (A * A + B * B) * np.sinh(2 * s)))


def _pieces(T: float, end: float, atoms: np.ndarray):
    """Piecewise solution for g = ∫_{x−1}^x f, f = Σ w δ(x − z); C¹ joins."""
    z = atoms[:, 0] if atoms.size else np.zeros(0)
    w = atoms[:, 1] if atoms.size else np.zeros(0)
    pts = np.unique(np.clip(np.concatenate([[0.0, T], z, z + 1.0]), 0.0, T))
    pts = pts[np.concatenate([[True], np.diff(pts) > 1e-14 * max(1.0, T)])]
    pts[-1] = T
    mid = 0.5 * (pts[:-1] + pts[1:])
    q = np.array([w[(z < m) & (z > m - 1.0)].sum() for m in mid]) - 1.0
    K = q.size
    c, s = np.cosh(0.5 * np.diff(pts)), np.sinh(0.5 * np.diff(pts))
    M = np.zeros((2 * K, 2 * K))
    r = np.zeros(2 * K)
    M[0, :2] = [c[0], -s[0]]                    # u(0) = end
    r[0] = end - q[0]
    for k in range(K - 1):                      # u, u' continuous at pts[k + 1]
        M[1 + 2 * k, [2 * k, 2 * k + 1, 2 * k + 2, 2 * k + 3]] = [c[k], s[k], -c[k + 1], s[k + 1]]
        r[1 + 2 * k] = q[k + 1] - q[k]
        M[2 + 2 * k, [2 * k, 2 * k + 1, 2 * k + 2, 2 * k + 3]] = [s[k], c[k], s[k + 1], -c[k + 1]]
    M[-1, -2:] = [c[-1], s[-1]]                 # u(T) = end
    r[-1] = end - q[-1]
    coef = np.linalg.solve(M, r)
    return pts, q, coef[0::2], coef[1::2]


def _make(T, end, regime, atoms, x0, G) -> ExactSimple:
    return ExactSimple(T, end, regime, atoms, x0, G, *_pieces(T, end, atoms))


def _free(T: float, end: float) -> ExactSimple:
    """The unconstrained minimizer, −1 + (c + 1) cosh(x − T/2)/cosh(T/2)."""
    return _make(T, end, "none", np.zeros((0, 2)), np.nan, 0.0)


def _point(T: float, end: float) -> ExactSimple:
    """f = m δ(x0), x0 = (T − 1)/2, with m from B(x0) = 0 (u is affine in m)."""
    xc = 0.5 * (T - 1.0)
    b0 = _free(T, end).B(xc)
    b1 = _make(T, end, "point", np.array([[xc, 1.0]]), xc, 1.0).B(xc) - b0
    m = float(-b0 / b1)
    return _make(T, end, "point", np.array([[xc, m]]), xc, m)


def _point_curvature(T: float, end: float) -> float:
    """B''(x0) = u'(x0 + 1) − u'(x0) of the single-point solution.

    u' is continuous: g = m on [x0, x0 + 1) jumps at x0 and x0 + 1, which makes u'' jump,
    not u'.  So B'' needs no one-sided choice; one-sided values first enter at
    B'''(x0±) = u''(x0 + 1 ±) − u''(x0 ±) = ±m (u'' = u + 1 − g, u(x0 + 1) = u(x0)), so

        B(x0 + h) = ½ B''(x0) h² + m |h|³/6 + O(h⁴):

    with m > 0 the point is admissible near x0 iff B''(x0) ≥ 0 (also at B''(x0) = 0), and
    B''(x0) < 0 gives B < 0 for 0 < ``|h|`` < 3|B''(x0)|/m.  Since B(x0) = 0, B''(x0) = 1 − m.
    """
    p = _point(T, end)
    return float(p.d2B(p.x0))


def _interval_at(T: float, end: float, L: float, integer_tol: float) -> ExactSimple:
    x0 = 0.5 * (T - 1.0 - L)
    pr = predict(x0, T - 1.0 - x0, 1.0, integer_tol=integer_tol)
    return _make(T, end, "interval", pr.atoms, x0, 1.0)


def _interval(T: float, end: float) -> ExactSimple | None:
    """The contact-interval candidate: G = 1, L ∈ (0, T − 1] from B(x0) = 0 (brentq).

    G = 1 is not fitted: B = 0 on [x0, x1] with x1 > x0 makes B''(x0) = 0 (B is C²), and
    B''(x0) = B(x0) + 1 − ∫_{x0}^{x0+1} g.  At L = 0 this B(x0) is the single point's with
    weight 1 instead of m, negative iff m > 1, i.e. iff the point fails; B'(x0) = 0 is the
    condition left to check.  None if B(x0) has no sign change on (0, T − 1].
    """
    def gap(L):
        # integer_tol = 0 keeps gap continuous in L across integer lengths
        s = _interval_at(T, end, L, 0.0)
        return float(s.B(s.x0))

    lo, hi = 0.0, T - 1.0
    if not (gap(lo) < 0 < gap(hi)):
        return None
    L = brentq(gap, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200)
    # the returned atoms: an integer length (to 1e-12) gives the P + 1 atoms of weight 1
    return _interval_at(T, end, L, 1e-12)


def _certified(sol: ExactSimple, xs: np.ndarray, tol: float = 1e-10) -> bool:
    ok = bool(np.all(sol.atoms[:, 1] >= -tol) and
              (sol.atoms.size == 0 or np.abs(sol.B(sol.atoms[:, 0])).max() < tol) and
              (xs.size == 0 or sol.B(xs).min() > -tol))
    if ok and sol.regime == "interval":
        ok = abs(float(sol.dB(sol.x0))) < tol
    return ok


def exact_simple(T: float, end: float = 1.0) -> ExactSimple:
    """The constrained minimizer of the simple model with u(0) = u(T) = `end`.

    The regime follows from the analytic conditions of the module docstring: no contact
    iff B(free minimizer) ≥ 0 at the centre window; one point iff its weight m ≥ 0 and
    B''(x0) ≥ 0 (and B ≥ 0 on a grid, a sanity check); an interval otherwise.

    Raises
    ------
    ValueError
        If T ≤ 0, or the candidate the conditions select fails its certificate (the
        structure assumed here does not apply to these end values).
    """
    if not (np.isfinite(T) and T > 0):
        raise ValueError(f"domain.T: must be a finite number > 0, got {T!r}")
    T = float(T)
    free = _free(T, end)
    if T <= 1:
        return free
    xs = np.linspace(0.0, T - 1.0, _GRID)
    xc = 0.5 * (T - 1.0)
    if free.B(xc) >= 0 and free.B(xs).min() >= -_SANITY:
        return free
    point = _point(T, end)
    if point.G >= 0 and point.d2B(xc) >= 0 and point.B(xs).min() >= -_SANITY:
        return point
    sol = _interval(T, end)
    if sol is None and point.G >= 0 and abs(float(point.d2B(xc))) <= 1e-14:
        return point        # T within roundoff of T_c: the interval has length 0
    if sol is None or not _certified(sol, xs):
        raise ValueError(f"exact_simple: no certified minimizer for T = {T}, end value {end} "
                         "(the one-interval structure does not apply)")
    return sol


def _onset(end: float) -> float:
    """T where B of the free minimizer at its centre window reaches 0 (1.0 if it is ≤ 0 at T = 1)."""
    def contact_gap(T):
        return float(_free(T, end).B(0.5 * (T - 1.0)))

    if contact_gap(1.0) <= 0:
        return 1.0
    hi = 2.0
    while contact_gap(hi) > 0:
        hi *= 2.0
        if hi > 1e3:
            raise ValueError(f"regime_thresholds: no contact onset below T = 1000 for end value {end}")
    return float(brentq(contact_gap, 1.0, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200))


def regime_thresholds(end: float = 1.0) -> tuple[float, float]:
    """T where contact starts and where the single contact point becomes an interval.

    Both are roots (brentq, to ~1e-15) of analytic conditions, for end value c:

    * t1: B(u_free)((T − 1)/2) = 0, u_free = −1 + (c + 1) cosh(x − T/2)/cosh(T/2) the
      unconstrained minimizer, i.e. cosh(t1/2) = 2(c + 1) sinh ½ (for c > −1 its B is convex
      and symmetric, so the centre window touches first).  For c = 1:
      t1 = 2·arccosh(4 sinh ½) = 2.7287202630.  If c + 1 ≤ coth(½)/2 the centre window
      is already negative at T = 1 and t1 = 1.
    * t_c: B''(x0) = u'(x0 + 1) − u'(x0) = 0 for the single-point solution, i.e. m = 1.
      There u ≡ 0 on the window and u = −1 + cosh(x − x0) left of it, so
      t_c = 1 + 2 arccosh(c + 1); for c = 1, t_c = 1 + 2 ln(2 + √3) = 3.6339157938.

    Raises
    ------
    ValueError
        If end ≤ 0 (m > 1 as soon as a window fits: no single-point regime).
    """
    if not end > 0:
        raise ValueError(f"regime_thresholds: end value {end} ≤ 0 has no single-point regime")
    t1 = _onset(end)
    lo, hi = t1, t1 + 1.0                # B''(x0) = 1 > 0 at t1, where m = 0
    while _point_curvature(hi, end) > 0:
        lo, hi = hi, hi + 1.0
        if hi > 1e3:
            raise ValueError(f"regime_thresholds: no point → interval change below T = 1000 for end value {end}")
    tc = brentq(lambda T: _point_curvature(T, end), lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps,
                maxiter=200)
    return float(t1), float(tc)


def p_change_thresholds(k_max: int, end: float = 1.0) -> np.ndarray:
    """T_k, k = 1 … k_max, where the contact length L = T − 1 − 2x0 equals k (P: k → k + 1).

    Each is the root (brentq) of L(T) − k with L from :func:`exact_simple`, bracketed by
    steps of ½ from the previous one (k = 0 is t_c of :func:`regime_thresholds`).  They
    agree with the closed form T_k = t_c + k = 1 + 2 arccosh(end + 1) + k: at an integer
    L = k ≥ 1 the atoms are k + 1 unit weights one apart, g = 1 on (x0, T − x0), u(x0) =
    u(x0 + 1) forces u ≡ 0 there, and u = −1 + cosh(x − x0) on [0, x0] gives
    cosh x0 = end + 1 (for end = 1, x0 = ln(2 + √3) and F − T/2 = 2√3 − ln(2 + √3) exactly).
    """
    k_max = int(k_max)
    if k_max < 0:
        raise ValueError(f"p_change_thresholds: k_max must be ≥ 0, got {k_max}")

    def length(T):
        return exact_simple(T, end).L

    out = []
    lo = regime_thresholds(end)[1]
    for k in range(1, k_max + 1):
        hi = lo + 0.5
        while length(hi) < k:
            lo, hi = hi, hi + 0.5
        lo = brentq(lambda T: length(T) - k, lo, hi, xtol=1e-14, rtol=4 * np.finfo(float).eps, maxiter=200)
        out.append(lo)
    return np.array(out, float)


#: Step of the second differences of the ODE residual (truncation δ²/12 ``|u''''|``, rounding
#: 4 eps ``|u|``/δ²: 1e-7 and 1e-9 for ``|u|`` ≈ 1).
ODE_STEP = 1e-3
#: Samples of B on [0, T − 1] for its sign and zero set.
B_SAMPLES = 20001


def _piece_values(sol: ExactSimple, k: int, x):
    """u and u' of piece k's closed form at x (also outside the piece: for the joins)."""
    t = np.asarray(x, float) - 0.5 * (sol._breaks[k] + sol._breaks[k + 1])
    return (sol._q[k] + sol._A[k] * np.cosh(t) + sol._B[k] * np.sinh(t),
            sol._A[k] * np.sinh(t) + sol._B[k] * np.cosh(t))


def continuum_checks(sol: ExactSimple) -> dict:
    """The exact solution's own certificate: the conditions that make it the continuum minimizer.

    Each entry is ``{measured, error, tolerance, assumes}``; an entry passes when error ≤
    tolerance.  The checks, all on the closed form (nothing from a mesh):

    * ``ode_residual`` — −u'' + u + 1 − g on each piece, u'' from second differences of the
      closed form with step :data:`ODE_STEP` (tolerance: their truncation and rounding);
    * ``c1_joins`` — u and u' continuous at every break, and the end values;
    * ``force_signs`` — every atom of f has weight ≥ 0;
    * ``B_nonnegative`` — min B on :data:`B_SAMPLES` points of [0, T − 1] and at the atoms;
    * ``B_zero_set`` — B = 0 and B' = 0 on the contact set (at every atom, and on [x0, x1]
      for an interval), B > 0 off it; the zero set of the samples is the regime's;
    * ``g_values`` — g on the support of f takes the theorem's values (two values g1 < g2 on
      an interval, the point's weight m on [x0, x0 + 1]) and ∫_x^{x+1} g = G there;
    * ``first_integral`` — H = −u'²/2 + (u + 1)²/2 − g u is constant on each piece (the
      energy identity: H' = u'(−u'' + u + 1 − g) = 0);
    * ``energy`` — the closed-form F against Simpson's rule on each piece.
    """
    T, xs = sol.T, None
    scale = max(1.0, float(np.abs(sol._q).max() + np.abs(sol._A).max() + np.abs(sol._B).max()))
    eps = np.finfo(float).eps
    out = {}
    # ---- the ODE on each piece -------------------------------------------------------
    d = ODE_STEP
    res = []
    for k in range(sol._q.size):
        a, b = sol._breaks[k], sol._breaks[k + 1]
        if b - a <= 2 * d:
            continue
        x = np.linspace(a + d, b - d, 9)
        u0, _ = _piece_values(sol, k, x)
        up, _ = _piece_values(sol, k, x + d)
        um, _ = _piece_values(sol, k, x - d)
        upp = (up - 2 * u0 + um) / d ** 2
        res.append(float(np.abs(-upp + u0 + 1.0 - (sol._q[k] + 1.0)).max()))
    out["ode_residual"] = {"measured": res, "error": max(res, default=0.0),
                           "tolerance": d * d * scale + 100 * eps * scale / d ** 2,
                           "assumes": "the Euler–Lagrange equation −u'' + u + 1 = g, g piecewise constant"}
    # ---- C¹ joins and end values -------------------------------------------------------
    jumps = [0.0]
    for k in range(sol._q.size - 1):
        z = sol._breaks[k + 1]
        ul, dl = _piece_values(sol, k, z)
        ur, dr = _piece_values(sol, k + 1, z)
        jumps.append(float(max(abs(ul - ur), abs(dl - dr))))
    ends = max(abs(float(_piece_values(sol, 0, 0.0)[0]) - sol.end),
               abs(float(_piece_values(sol, sol._q.size - 1, T)[0]) - sol.end))
    out["c1_joins"] = {"measured": {"joins": max(jumps), "ends": ends}, "error": max(max(jumps), ends),
                       "tolerance": 1e3 * eps * scale * max(1.0, T),
                       "assumes": "u is C¹ (g has jumps, no deltas) with u(0) = u(T) = the end value"}
    w = sol.atoms[:, 1] if sol.atoms.size else np.zeros(0)
    z = sol.atoms[:, 0] if sol.atoms.size else np.zeros(0)
    out["force_signs"] = {"measured": float(w.min()) if w.size else None, "error": float(max(0.0, -w.min()))
                          if w.size else 0.0, "tolerance": 0.0, "assumes": "f is a non-negative measure"}
    # ---- B ≥ 0 and its zero set ---------------------------------------------------------
    btol = 1e3 * eps * scale * max(1.0, T)
    if T > 1.0:
        xs = np.linspace(0.0, T - 1.0, B_SAMPLES)
        Bs = sol.B(xs)
        Bat = sol.B(z) if z.size else np.zeros(0)
        out["B_nonnegative"] = {"measured": float(min(Bs.min(), Bat.min() if Bat.size else np.inf)),
                                "error": float(max(0.0, -min(Bs.min(), Bat.min() if Bat.size else np.inf))),
                                "tolerance": btol, "assumes": "the windows B(u)(x) = ∫_x^{x+1} u ≥ 0 on [0, T − 1]"}
        if sol.regime == "none":
            zero_err, zero_meas = float(max(0.0, btol - Bs.min())) if Bs.min() <= btol else 0.0, float(Bs.min())
        else:
            x0, x1 = float(sol.x0), float(T - 1.0 - sol.x0) if sol.regime == "interval" else float(sol.x0)
            on = (xs >= x0) & (xs <= x1)
            on_err = float(np.abs(Bs[on]).max()) if on.any() else 0.0
            at_err = float(max(np.abs(Bat).max(), np.abs(sol.dB(z)).max())) if z.size else 0.0
            # off the contact set B > 0: the samples at zero (to rounding) lie in [x0, x1]
            zero = xs[Bs <= btol]
            off = float(np.maximum(x0 - zero, zero - x1).max()) if zero.size else 0.0
            # B grows like c d² or c d³ off the set: a sample within (btol/c)^(1/3) ~ 1e-4 is rounding
            zero_meas = {"on_set": on_err, "at_atoms": at_err, "zero_samples_outside": off}
            zero_err = max(on_err, at_err) + (off if off > 1e-3 else 0.0)
        out["B_zero_set"] = {"measured": zero_meas, "error": zero_err, "tolerance": 10 * btol,
                             "assumes": "complementarity: B = B' = 0 where f has atoms (and on the contact "
                                        "interval), B > 0 elsewhere"}
    # ---- g on the support of f ---------------------------------------------------------
    if sol.regime != "none":
        x0 = float(sol.x0)
        x1 = float(T - 1.0 - x0) if sol.regime == "interval" else x0
        pr = predict(x0, x1, sol.G, integer_tol=1e-12)
        mid = 0.5 * (sol._breaks[1:] + sol._breaks[:-1])
        inside = (mid > x0) & (mid < x1 + 1.0)
        errs = np.abs(sol.g(mid[inside]) - pr.g(mid[inside])) if inside.any() else np.zeros(0)
        xg = np.linspace(x0, x1, 7)
        cum = sol._breaks
        G_err = 0.0
        for xv in xg:
            # ∫_x^{x+1} g exactly: g is constant on each piece
            lo, hi = xv, xv + 1.0
            ell = np.clip(np.minimum(cum[1:], hi) - np.maximum(cum[:-1], lo), 0.0, None)
            G_err = max(G_err, abs(float(ell @ (sol._q + 1.0)) - sol.G))
        out["g_values"] = {"measured": {"g1": pr.g1, "g2": pr.g2, "G": sol.G},
                           "error": float(max(errs.max() if errs.size else 0.0, G_err)),
                           "tolerance": 1e3 * eps * max(1.0, abs(sol.G)) * max(1.0, T),
                           "assumes": "the theorem's delta train: g takes the values g1, g2 (a point: m) on the "
                                      "support and ∫_x^{x+1} g = G on the contact set"}
    # ---- the energy identity and the energy ---------------------------------------------
    spread, quad = [], 0.0
    for k in range(sol._q.size):
        a, b = sol._breaks[k], sol._breaks[k + 1]
        x = np.linspace(a, b, 2 * 64 + 1)
        u, du = _piece_values(sol, k, x)
        g = sol._q[k] + 1.0
        H = -0.5 * du ** 2 + 0.5 * (u + 1.0) ** 2 - g * u
        spread.append(float(np.ptp(H)))
        f = 0.5 * du ** 2 + 0.5 * (u + 1.0) ** 2
        hh = (b - a) / 128
        quad += hh / 3 * float(f[0] + f[-1] + 4 * f[1:-1:2].sum() + 2 * f[2:-1:2].sum())
    out["first_integral"] = {"measured": spread, "error": max(spread, default=0.0),
                             "tolerance": 1e3 * eps * scale ** 2,
                             "assumes": "H = −a u'² + b − g u is constant where g is (a = 1/2, b = (u + 1)²/2)"}
    # Simpson's error on a piece of length ℓ: ℓ (ℓ/128)⁴ max|f''''|/180, f'''' ≤ 16 (|A| + |B|)² cosh² …
    ell = float(np.diff(sol._breaks).max())
    out["energy"] = {"measured": {"closed_form": sol.energy, "quadrature": quad}, "error": abs(sol.energy - quad),
                     "tolerance": T * (ell / 128) ** 4 * 16 * scale ** 2 * np.cosh(ell) ** 2 / 180 * 10
                     + 1e3 * eps * max(1.0, abs(sol.energy)),
                     "assumes": "F(u) = ∫ ½u'² + ½(u + 1)² in closed form"}
    return out
