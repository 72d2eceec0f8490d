"""The paper's predictions for the contact force, with x measured in windows.

Theorem `thm:structure_g_3` as its proof derives it (the statement misprints the
weights), for windows of length w (the paper's w = 1): for a contact interval
[x0, x1], L = (x1 − x0)/w, P = ⌈L⌉, p = L − (P − 1), X_i = x0 + i w, Y_i = x0 + (p + i) w,
g1 = G' P/(P + 1 − p), g2 = (P + 1) g1 / P with G' = G/w (G = ∫_x^{x+w} g), and
f = Σ_{i<P} [a_i δ(X_i) + b_i δ(Y_i)] with a_i = g1 (1 − i/P), b_i = g1 (i + 1)/P.  If L is
an integer, f = G' Σ_{i≤P} δ(X_i); a single contact point carries G'.  (Scaling x by w
leaves the masses of f and the values of g(x) = ∫_{x−w}^x f unchanged and divides G by w.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Prediction", "predict", "plateaus", "statement_weights", "coil_stability"]


@dataclass(frozen=True)
class Prediction:
    """Predicted contact force of one contact piece.

    Attributes
    ----------
    case : {'point', 'integer', 'interval'}
    atoms : ndarray (n, 2)
        Positions and weights, sorted by position.
    x0, x1, G : float
        The piece and G = ∫_x^{x+w} g on it.
    P, p, g1, g2 : float
        As in the theorem (NaN where they do not apply).
    window : float
        The window length w.
    """

    case: str
    atoms: np.ndarray
    x0: float = math.nan
    x1: float = math.nan
    G: float = math.nan
    P: int = 0
    p: float = math.nan
    g1: float = math.nan
    g2: float = math.nan
    window: float = 1.0

    def g(self, x: np.ndarray) -> np.ndarray:
        """g(x) = ∫_{x−w}^x f of the predicted atoms."""
        x = np.asarray(x, float)
        order = np.argsort(self.atoms[:, 0])
        z = self.atoms[order, 0]
        cum = np.concatenate([[0.0], np.cumsum(self.atoms[order, 1])])   # C(t) = Σ_{z ≤ t} w
        # O((N + M) log M): an N × M mask needs 1.6 GB at 10⁵ nodes and 2000 atoms
        return cum[np.searchsorted(z, x, side="right")] - cum[np.searchsorted(z, x - self.window, side="right")]

    @property
    def jumps(self) -> np.ndarray:
        """Points where g jumps: the atoms and the atoms + w."""
        z = self.atoms[:, 0]
        return np.unique(np.concatenate([z, z + self.window]))


def plateaus(P: int, p: float, G: float) -> tuple[float, float]:
    """The two values of g on a contact interval: g1 = G P/(P + 1 − p) on [X_i, Y_i], g2 = (P + 1) g1 / P.

    They solve G = p g1 + (1 − p) g2 (the integral of g over one window, in windows) with
    g2 / g1 = (P + 1)/P.
    """
    g1 = G * P / (P + 1 - p)
    return g1, (P + 1) * g1 / P


def predict(x0: float, x1: float, G: float, integer_tol: float = 1e-9, window: float = 1.0) -> Prediction:
    """Delta train for a contact piece [x0, x1] with ∫_x^{x+w} g = G on it, windows of length `window`.

    ``x1 == x0`` (within `integer_tol`) is the single-point case (f = (G/w) δ(x0), g = G/w
    on [x0, x0 + w]); a length within `integer_tol` of an integer number of windows is
    the integer case.
    """
    w = float(window)
    L = (x1 - x0) / w
    tol = integer_tol / w
    Gw = G / w
    if L < -tol:
        raise ValueError(f"contact interval with x1 < x0: [{x0}, {x1}]")
    if L <= tol:
        return Prediction("point", np.array([[x0, Gw]]), x0, x0, G, 0, math.nan, Gw, math.nan, w)
    P = int(math.ceil(L - tol))
    p = L - (P - 1)
    if abs(p - 1) <= tol:
        atoms = np.array([[x0 + i * w, Gw] for i in range(P + 1)])
        return Prediction("integer", atoms, x0, x1, G, P, 1.0, Gw, Gw, w)
    g1, g2 = plateaus(P, p, Gw)
    i = np.arange(P)
    atoms = np.concatenate([np.stack([x0 + i * w, g1 * (1 - i / P)], 1),
                            np.stack([x0 + (p + i) * w, g1 * (i + 1) / P], 1)])
    atoms = atoms[np.argsort(atoms[:, 0])]
    return Prediction("interval", atoms, x0, x1, G, P, p, g1, g2, w)


def statement_weights(pred: Prediction) -> np.ndarray:
    """The weights as the theorem's *statement* prints them: a_i = (G − i/P) g1, b_i = (G + i)/P g1.

    They agree with the proof's formulas only when G = 1; kept to show the misprint.
    """
    if pred.case != "interval":
        return pred.atoms[:, 1].copy()
    P, G, g1, w = pred.P, pred.G / pred.window, pred.g1, pred.window
    i = np.arange(P)
    a = (G - i / P) * g1
    b = (G + i) / P * g1
    pos = np.concatenate([pred.x0 + i * w, pred.x0 + (pred.p + i) * w])
    return np.concatenate([a, b])[np.argsort(pos)]


def coil_stability(model, u: float = 0.0) -> dict:
    """Linear stability of the uniform coil u ≡ `u` against period-one modes.

    The mode v = sin 2πx keeps every window integral at zero, so it is admissible on
    a contact interval; the second variation along it, per ∫v², is

        κ = 8π² a(u) + b''(u)       (∫ 2a v'² + b'' v² with ∫v'² = 4π² ∫v²).

    κ > 0: stable.  For the rod, a(0) = 1/(4π²) and b''(0) = −3/r², so κ = 2 − 3/r²
    and the coil is stable iff r² > 3/2.  κ is also the smallest
    eigenvalue of the reduced Hessian of the coil with two contact windows per turn
    (``kkt.second_order``: 1.24974 at r = 2, 80 per turn, against 1.25).
    """
    d = model.derivatives()
    kappa = float(8 * math.pi ** 2 * float(d["a"](u)) + float(d["ddb"](u)))
    return {"u": float(u), "kappa": kappa, "stable": bool(kappa > 0)}
