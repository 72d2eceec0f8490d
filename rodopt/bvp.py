"""The structured boundary-value problem: the paper's second method, for any a, b.

Given the structure of g from the theorem, a stationary point with a contact interval
[x0, T − 1 − x0] solves (section `sec:numerics`)

    −2a(u)u'' − a'(u)u'² + b'(u) = g(x; x0, G),   u(0) = u_L, u(T) = u_R,
    u(x0) = u(x0 + 1),   ∫_{x0}^{x0+1} u = 0,

with x0 and G unknown.  g jumps at the 2P + 2 points X_i, Y_i, so the domain is cut
there into K pieces; each piece is mapped onto s ∈ [0, 1] (x = s_k + ℓ_k(x0) s)
and carries its own copy of (u, u', U = ∫u), joined continuously.  This is the
full-domain version of the paper's five-subdomain system `eq:MATLAB1`; it is solved
with ``scipy.integrate.solve_bvp``, (x0, G) as the unknown parameters, from a direct
solution as the initial guess.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_bvp

from .console import checkpoint
from .mesh import primitive
from .models import Model
from .theory import plateaus, predict

__all__ = ["BVPSolution", "solve_structured"]


@dataclass(frozen=True)
class BVPSolution:
    """Result of :func:`solve_structured`."""

    success: bool
    message: str
    x0: float
    G: float
    energy: float
    x: np.ndarray           # fine evaluation grid
    u: np.ndarray
    P: int
    p: float


def _layout(T: float, x0: float, G: float, P: int):
    """Break points and g values of the pieces for a symmetric contact interval, P fixed."""
    x1 = T - 1 - x0
    pr = predict(x0, x1, G, integer_tol=0.0)
    if pr.P != P:
        # keep the piece layout fixed while x0 moves: P comes from the initial guess
        p = x1 - x0 - (P - 1)
        g1, g2 = plateaus(P, p, G)
    else:
        p, g1, g2 = pr.p, pr.g1, pr.g2
    X = x0 + np.arange(P + 1)
    Y = x0 + p + np.arange(P + 1)
    br = np.concatenate([[0.0], np.sort(np.concatenate([X, Y])), [T]])
    gv = np.zeros(br.size - 1)
    for k in range(1, br.size - 2):
        gv[k] = g1 if (k - 1) % 2 == 0 else g2
    return br, gv, p


def solve_structured(model: Model, T: float, u_left: float, u_right: float, x0: float, G: float,
                     x_guess: np.ndarray, u_guess: np.ndarray, tol: float = 1e-8,
                     nodes: int = 30) -> BVPSolution:
    """Solve the structured BVP for (u, x0, G) from a guess (e.g. a direct solution).

    Parameters
    ----------
    model : Model
    T, u_left, u_right : float
    x0, G : float
        Initial guesses (from the atoms of a direct solution).
    x_guess, u_guess : ndarray
        A guess for u on [0, T].
    tol : float
        ``solve_bvp`` tolerance.
    nodes : int
        Initial nodes per piece.
    """
    L = T - 1 - 2 * x0
    if L <= 0:
        raise ValueError(f"structured BVP needs a contact interval of positive length, got x0 = {x0} for T = {T}")
    P = int(np.ceil(L))
    d = model.derivatives()
    a, da, db = d["a"], d["da"], d["db"]

    def ev(fn, u):
        return np.asarray(fn(u.reshape(1, -1))).reshape(u.shape)
    br0, g0, _ = _layout(T, x0, G, P)
    K = g0.size
    s = np.linspace(0.0, 1.0, nodes)

    def unpack(y):
        return y[0::3], y[1::3], y[2::3]      # u, u', U per piece

    def f(s_, y, prm):
        checkpoint()                        # a requested stop ends the minute-long BVP solve here
        br, gv, _ = _layout(T, prm[0], prm[1], P)
        ell = np.diff(br)[:, None]
        u, v, _ = unpack(y)
        upp = (ev(db, u) - ev(da, u) * v * v - gv[:, None]) / (2 * ev(a, u))
        out = np.empty_like(y)
        out[0::3], out[1::3], out[2::3] = ell * v, ell * upp, ell * u
        return out

    def f_jac(s_, y, prm):
        # block diagonal in the pieces: analytic in (u, u', U), differences in (x0, G)
        br, gv, _ = _layout(T, prm[0], prm[1], P)
        ell = np.diff(br)[:, None]
        u, v, _ = unpack(y)
        A, dA, ddA = ev(a, u), ev(da, u), ev(d["dda"], u)
        N = ev(db, u) - dA * v * v - gv[:, None]
        J = np.zeros((y.shape[0], y.shape[0], y.shape[1]))
        k = np.arange(K)
        J[3 * k, 3 * k + 1] = ell
        J[3 * k + 1, 3 * k] = ell * ((ev(d["ddb"], u) - ddA * v * v) / (2 * A) - N * dA / (2 * A * A))
        J[3 * k + 1, 3 * k + 1] = -ell * dA * v / A
        J[3 * k + 2, 3 * k] = ell
        Jp = np.zeros((y.shape[0], 2, y.shape[1]))
        for i in range(2):
            e = np.zeros(2)
            e[i] = 1e-7 * max(1.0, abs(prm[i]))
            Jp[:, i] = (f(s_, y, prm + e) - f(s_, y, prm - e)) / (2 * e[i])
        return J, Jp

    def bc(ya, yb, prm):
        ua, va, Ua = unpack(ya)
        ub, vb, Ub = unpack(yb)
        res = [ua[0] - u_left, Ua[0], ub[-1] - u_right]
        for k in range(K - 1):
            res += [ub[k] - ua[k + 1], vb[k] - va[k + 1], Ub[k] - Ua[k + 1]]
        # x0 is the start of piece 1 and x0 + 1 the start of piece 3 (X_1 follows Y_0)
        res += [ua[1] - ua[3], Ua[3] - Ua[1]]
        return np.array(res)

    y0 = np.zeros((3 * K, s.size))
    du_guess = np.gradient(u_guess, x_guess)
    U_guess = primitive(x_guess, u_guess)
    for k in range(K):
        xs = br0[k] + s * (br0[k + 1] - br0[k])
        y0[3 * k] = np.interp(xs, x_guess, u_guess)
        y0[3 * k + 1] = np.interp(xs, x_guess, du_guess)
        y0[3 * k + 2] = np.interp(xs, x_guess, U_guess)
    res = solve_bvp(f, bc, s, y0, p=np.array([x0, G]), tol=tol, max_nodes=200000, fun_jac=f_jac)
    x0n, Gn = map(float, res.p)
    br, gv, p = _layout(T, x0n, Gn, P)
    # energy ∫ a u'² + b by 8-point Gauss on each interval of the final s-mesh of each piece
    t, w = np.polynomial.legendre.leggauss(8)
    sm = res.x
    sq = (0.5 * (sm[1:] + sm[:-1])[:, None] + 0.5 * np.diff(sm)[:, None] * t[None, :]).ravel()
    wq = (0.5 * np.diff(sm)[:, None] * w[None, :]).ravel()
    Y = res.sol(sq)
    E = 0.0
    xs_all, us_all = [], []
    for k in range(K):
        ell = br[k + 1] - br[k]
        u, v = Y[3 * k], Y[3 * k + 1]
        integrand = ev(a, u) * v * v + ev(d["b"], u)
        E += ell * float(np.dot(wq, integrand))
        xs_all.append(br[k] + sm * ell)
        us_all.append(res.sol(sm)[3 * k])
    return BVPSolution(bool(res.success), str(res.message), x0n, Gn, float(E),
                       np.concatenate(xs_all), np.concatenate(us_all), P, float(p))
