"""Closed forms the continuation tests hold rodopt against (shared by several test modules).

Each is derived in its docstring and computed from its formula, never copied from a run.
"""

import math

import numpy as np
from scipy.linalg import eigh, null_space
from scipy.optimize import brentq


def fem_alpha(k: int, h: float) -> float:
    """The k-th discrete threshold of the double well on [0, 1] (uniform mesh, spacing h).

    The Hessian of F_h at u ≡ 0 is 2K − 4αM: K the P1 stiffness matrix (the midpoint rule is exact
    for a = 1) and M the consistent mass matrix (two-point Gauss integrates b''(0) φᵢφⱼ exactly).
    Its null vectors are sin(kπx) at the nodes, with K v = λ M v for
    λ = (6/h²)(1 − cos kπh)/(2 + cos kπh); so α_k,h = λ/2 = (kπ)²/2 · (1 + (kπh)²/12 + O(h⁴)).
    """
    c = math.cos(k * math.pi * h)
    return 3.0 / h ** 2 * (1 - c) / (2 + c)


def face_threshold(h: float | None = None) -> float:
    """The double well's threshold on the face ∫u = 0 for symmetric modes.

    On {v : v(0) = v(1) = 0, ∫v = 0} the second variation ∫ 2v'² − 4αv² is stationary where
    −2v'' − 4αv = c (a Lagrange multiplier).  Symmetric solutions: v = cos(k(x − ½)) − cos(k/2)
    with ∫v = (2/k) sin(k/2) − cos(k/2) = 0, i.e. tan(k/2) = k/2, k = 8.98682…; the eigenvalue
    2k² − 4α vanishes at α = k²/2 = 40.3815 — the paper's 2/c (c = 4/k² ≈ 0.0495 is its Poincaré
    constant for d = ½).  With `h`: the same on the P1 space (assembled here independently: the
    second smallest constrained eigenvalue of K v = λ M v, the smallest being sin 2πx).
    """
    if h is None:
        k = 2 * brentq(lambda y: math.tan(y) - y, 4.0, 4.6)
        return k * k / 2
    n = round(1 / h)
    K = (np.diag(np.full(n - 1, 2.0)) - np.diag(np.ones(n - 2), 1) - np.diag(np.ones(n - 2), -1)) / h
    M = (np.diag(np.full(n - 1, 4.0)) + np.diag(np.ones(n - 2), 1) + np.diag(np.ones(n - 2), -1)) * h / 6
    Z = null_space(np.full((1, n - 1), h))
    lam = eigh(Z.T @ K @ Z, Z.T @ M @ Z, eigvals_only=True)
    return lam[1] / 2
