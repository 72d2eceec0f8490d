"""The simple model exactly: a = 1/2, b = (u + 1)²/2, equal end values u(0) = u(T) = c.

The Euler–Lagrange equation is −u'' + u + 1 = g with g = ∫_{x−1}^x f piecewise
constant, so on each piece u = (g − 1) + A cosh(x − m) + B sinh(x − m), m the
piece's midpoint (so no coefficient grows like e^T), joined C¹.  f is the
theorem's delta train for a contact interval [x0, T − 1 − x0] with ∫ g = G, g is
computed *from f*, and (x0, G) solve u(x0) = u(x0 + 1), B(u)(x0) = 0.  The
problem is convex, so the result is certified as the global minimizer by
f ≥ 0, B(u) ≥ 0 and B(u) = 0 at every atom; the regime (no contact, one point,
an interval) is the first candidate that passes, not a hard-coded threshold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq, root

from .theory import predict

__all__ = ["ExactSimple", "exact_simple", "regime_thresholds"]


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
        Start of the contact set and ∫_x^{x+1} g on it (NaN, 0 without contact).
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
        """u'(x)."""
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


def _certified(sol: ExactSimple, xs: np.ndarray, tol: float = 1e-10) -> bool:
    return bool(np.all(sol.atoms[:, 1] >= -tol) and
                (sol.atoms.size == 0 or np.abs(sol.B(sol.atoms[:, 0])).max() < tol) and
                (xs.size == 0 or sol.B(xs).min() > -tol))


def exact_simple(T: float, end: float = 1.0) -> ExactSimple:
    """The constrained minimizer of the simple model with u(0) = u(T) = `end`.

    Raises
    ------
    ValueError
        If T ≤ 0, or no candidate of the three regimes passes the certificate (the
        structure assumed here does not apply to these end values).
    """
    if not (np.isfinite(T) and T > 0):
        raise ValueError(f"domain.T: must be a finite number > 0, got {T!r}")
    xs = np.linspace(0.0, max(T - 1.0, 0.0), 4001) if T > 1 else np.zeros(0)
    none = _make(T, end, "none", np.zeros((0, 2)), np.nan, 0.0)
    if T <= 1 or none.B(xs).min() >= 0:
        return none
    xc = 0.5 * (T - 1)
    b0 = none.B(xc)
    b1 = _make(T, end, "point", np.array([[xc, 1.0]]), xc, 1.0).B(xc) - b0
    m = -b0 / b1
    point = _make(T, end, "point", np.array([[xc, m]]), xc, m)
    if m >= 0 and point.B(xs).min() >= -1e-12:
        return point

    def interval(v):
        x0, G = v
        return _make(T, end, "interval", predict(x0, T - 1 - x0, G, integer_tol=1e-12).atoms, x0, G)

    def resid(v):
        s = interval(v)
        return [s.u(v[0]) - s.u(v[0] + 1), s.B(v[0])]

    start = [min(np.log(2 + np.sqrt(3)), xc - 0.05), 1.0]
    x0, G = root(resid, start, method="hybr", tol=1e-14).x
    sol = interval((x0, G))
    if not _certified(sol, xs):
        raise ValueError(f"exact_simple: no certified minimizer for T = {T}, end value {end} "
                         "(the one-interval structure does not apply)")
    return sol


def regime_thresholds(end: float = 1.0) -> tuple[float, float]:
    """T where contact starts and where the single contact point becomes an interval.

    Found by bisection on the regime that :func:`exact_simple` certifies (for end = 1:
    2·arccosh(4 sinh ½) ≈ 2.72872 and T_c ≈ 3.634).
    """
    def contact_gap(T):
        # B at the centre window of the unconstrained minimizer: first contact where it vanishes
        return _make(T, end, "none", np.zeros((0, 2)), np.nan, 0.0).B(0.5 * (T - 1))

    t1 = brentq(contact_gap, 1.0 + 1e-9, 50.0, xtol=1e-13)

    def point_ok(T):
        return exact_simple(T, end).regime == "point"

    lo, hi = t1 + 1e-9, t1 + 0.01
    while point_ok(hi):
        lo, hi = hi, hi + 0.1
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if point_ok(mid) else (lo, mid)
    return float(t1), float(0.5 * (lo + hi))
