"""Semi-analytic constrained minimizer of the simple model (a = 1/2, b = (u+1)²/2), u(0) = u(T) = 1.

Test reference only (the package's own `exact` module is a later issue).  The
Euler–Lagrange equation is −u'' + u + 1 = g with g = ∫_{x−1}^x f piecewise
constant, so on each piece u = (g − 1) + A cosh(x − s) + B sinh(x − s), joined C¹.
f is built from the theorem's delta train (atoms at X_i = x0 + i, Y_i = x0 + p + i
with weights a_i = g1(1 − i/P), b_i = g1(i + 1)/P), g is then *computed from f*,
and (x0, G) solve u(x0) = u(x0 + 1), B(u)(x0) = 0.  The result certifies itself:
the problem is convex, so f ≥ 0, B(u) ≥ 0 and B(u) = 0 at every atom make it the
global minimizer; :func:`exact_simple` checks all three.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import root

ARCCOSH_T = 2 * np.arccosh(4 * np.sinh(0.5))   # ≈ 2.72872: first contact


@dataclass(frozen=True)
class Exact:
    T: float
    regime: str           # 'none' | 'point' | 'interval'
    atoms: np.ndarray     # (n, 2): position, weight
    breaks: np.ndarray    # piece boundaries s_0 = 0 < ... < s_K = T
    q: np.ndarray         # g − 1 on each piece
    A: np.ndarray
    Bc: np.ndarray
    x0: float
    G: float

    def _piece(self, x):
        k = np.clip(np.searchsorted(self.breaks, x, side="right") - 1, 0, self.q.size - 1)
        return k, x - self.breaks[k]

    def u(self, x):
        k, t = self._piece(np.asarray(x, float))
        return self.q[k] + self.A[k] * np.cosh(t) + self.Bc[k] * np.sinh(t)

    def du(self, x):
        k, t = self._piece(np.asarray(x, float))
        return self.A[k] * np.sinh(t) + self.Bc[k] * np.cosh(t)

    def U(self, x):
        """∫_0^x u."""
        x = np.asarray(x, float)
        ell = np.diff(self.breaks)
        full = self.q * ell + self.A * np.sinh(ell) + self.Bc * (np.cosh(ell) - 1)
        cum = np.concatenate([[0.0], np.cumsum(full)])
        k, t = self._piece(x)
        return cum[k] + self.q[k] * t + self.A[k] * np.sinh(t) + self.Bc[k] * (np.cosh(t) - 1)

    def B(self, x):
        return self.U(np.asarray(x) + 1.0) - self.U(x)

    @property
    def energy(self) -> float:
        """F(u) by 40-point Gauss on every piece (pieces are smooth: exact to rounding)."""
        t, w = np.polynomial.legendre.leggauss(40)
        E = 0.0
        for a, b in zip(self.breaks[:-1], self.breaks[1:]):
            x = 0.5 * (a + b) + 0.5 * (b - a) * t
            E += 0.5 * (b - a) * np.sum(w * (0.5 * self.du(x) ** 2 + 0.5 * (self.u(x) + 1) ** 2))
        return float(E)


def _solve_pieces(T, atoms, ul=1.0, ur=1.0):
    """u for g = ∫_{x−1}^x f with f = Σ w δ(x − z): pieces, g values, C¹ join."""
    z = atoms[:, 0] if atoms.size else np.zeros(0)
    w = atoms[:, 1] if atoms.size else np.zeros(0)
    pts = np.concatenate([[0.0, T], z, z + 1.0])
    pts = np.unique(np.clip(pts, 0.0, T))
    mid = 0.5 * (pts[:-1] + pts[1:])
    g = np.array([w[(z < m) & (z > m - 1.0)].sum() for m in mid])
    q = g - 1.0
    K = q.size
    ell = np.diff(pts)
    M = np.zeros((2 * K, 2 * K))
    r = np.zeros(2 * K)
    M[0, 0] = 1.0
    r[0] = ul - q[0]
    for k in range(K - 1):          # u and u' continuous at pts[k+1]
        c, s = np.cosh(ell[k]), np.sinh(ell[k])
        M[1 + 2 * k, [2 * k, 2 * k + 1, 2 * k + 2]] = [c, s, -1.0]
        r[1 + 2 * k] = q[k + 1] - q[k]
        M[2 + 2 * k, [2 * k, 2 * k + 1, 2 * k + 3]] = [s, c, -1.0]
    M[-1, [2 * K - 2, 2 * K - 1]] = [np.cosh(ell[-1]), np.sinh(ell[-1])]
    r[-1] = ur - q[-1]
    c = np.linalg.solve(M, r)
    return pts, q, c[0::2], c[1::2]


def theorem_atoms(x0, x1, G):
    """Delta train of the theorem (as its proof derives it) for contact interval [x0, x1]."""
    L = x1 - x0
    P = int(np.ceil(L - 1e-12))
    p = L - (P - 1)
    if abs(p - 1) < 1e-12:
        return np.array([[x0 + i, G] for i in range(P + 1)])
    g1 = G * P / (P + 1 - p)
    i = np.arange(P)
    a = np.stack([x0 + i, g1 * (1 - i / P)], 1)
    b = np.stack([x0 + p + i, g1 * (i + 1) / P], 1)
    return np.concatenate([a, b])[np.argsort(np.concatenate([a[:, 0], b[:, 0]]))]


def _make(T, regime, atoms, x0, G):
    pts, q, A, Bc = _solve_pieces(T, atoms)
    return Exact(T, regime, atoms, pts, q, A, Bc, x0, G)


def exact_simple(T: float) -> Exact:
    """The constrained minimizer for the simple model with u(0) = u(T) = 1, certified."""
    none = _make(T, "none", np.zeros((0, 2)), np.nan, 0.0)
    xs = np.linspace(0, max(T - 1, 0), 4001)
    if T <= 1 or none.B(xs).min() >= 0:
        return none
    xc = 0.5 * (T - 1)
    # Single point: B(xc) is affine in the weight m.
    b0 = none.B(xc)
    b1 = _make(T, "point", np.array([[xc, 1.0]]), xc, 1.0).B(xc) - b0
    m = -b0 / b1
    sol = _make(T, "point", np.array([[xc, m]]), xc, m)
    if m >= 0 and sol.B(xs).min() >= -1e-12:
        return _certify(sol, xs)

    def resid(v):
        x0, G = v
        s = _make(T, "interval", theorem_atoms(x0, T - 1 - x0, G), x0, G)
        return [s.u(x0) - s.u(x0 + 1), s.B(x0)]

    x0, G = root(resid, [min(np.log(2 + np.sqrt(3)), xc - 0.05), 1.0], method="hybr", tol=1e-13).x
    return _certify(_make(T, "interval", theorem_atoms(x0, T - 1 - x0, G), x0, G), xs)


def _certify(sol: Exact, xs) -> Exact:
    assert np.all(sol.atoms[:, 1] >= -1e-12), "negative contact force"
    assert np.abs(sol.B(sol.atoms[:, 0])).max() < 1e-10, "an atom off the contact set"
    assert sol.B(xs).min() > -1e-10, "constraint violated"
    return sol
