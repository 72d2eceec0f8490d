"""The record of a two-parameter curve: where a special point lies in the plane of two keys.

:class:`EventCurve` is what :func:`rodopt.twoparam.trace_special_point` and
``rodopt continue --event`` return, and what :func:`rodopt.io.read_curve` reads back from
``curve.csv`` and ``curve.json``. It is a plain record (arrays and values), below both the
stage that makes it and the files that store it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["EventCurve"]


@dataclass(frozen=True, eq=False)
class EventCurve:
    """The curve λ*(μ) of a special point in the (μ, λ) plane.

    Attributes
    ----------
    kind : str
        ``'fold'``, ``'bifurcation'``, ``'onset'``, ``'interval'``, ``'p-change'`` or
        ``'event'`` (a contact event chosen by its index).
    key, key2 : str
        The names of λ and μ (the config keys of the two parameters).
    mu, lam : ndarray
        The points, in arclength order along the curve.
    error : ndarray
        Stated bound on ``|lam − λ*_h(mu)|`` of each point: the next Newton correction (extended
        system) or the λ bracket (re-location).
    energy : ndarray
        F_h at each point.
    tolerance : float
        The bound the errors were required to meet.
    method : str
        ``'extended'`` or ``'relocate'``.
    cost : ndarray of int
        Per point: Newton iterations (extended) or corrector points and solves (re-location).
    windows : ndarray of int
        The window whose crossing defines each event point (−1 for folds and bifurcations).
    u : ndarray (points, N)
        The solution at each point.
    start : int
        Index of the point located first (at μ₀).
    ends : tuple of (str, str)
        Why the curve stops at its first and at its last point.
    detail : str
        The special point as located at μ₀, and the symmetry used.
    seconds : float
    extra : dict
        Further columns of ``curve.csv``, after the four (name → array, one value per point):
        a curve on the structure-fitted system (``method='fitted'``) adds ``x0``,
        ``T_coarse``, ``per_turn_coarse``, ``T_richardson`` and ``error_T``
        (:mod:`rodopt.fitted_curves`).
    fitted : tuple
        The :class:`rodopt.fitted.Fitted` event solutions of a fitted curve (their meshes
        differ from point to point, so ``u`` has no columns there).
    """

    kind: str
    key: str
    key2: str
    mu: np.ndarray
    lam: np.ndarray
    error: np.ndarray
    energy: np.ndarray
    tolerance: float
    method: str
    cost: np.ndarray
    windows: np.ndarray
    u: np.ndarray = field(repr=False)
    start: int = 0
    ends: tuple = ("", "")
    detail: str = ""
    seconds: float = 0.0
    extra: dict = field(default_factory=dict, repr=False)
    fitted: tuple = field(default=(), repr=False)

    def __len__(self) -> int:
        return int(self.mu.size)

    def table(self) -> dict:
        """The columns of ``curve.csv``: μ and λ under their keys, then ``error`` and ``energy``
        (and the :attr:`extra` columns after them)."""
        if self.key == self.key2 or {self.key, self.key2} & ({"error", "energy"} | set(self.extra)):
            raise ValueError(f"curve table: the keys {self.key!r} and {self.key2!r} must differ from each other "
                             f"and from {['error', 'energy', *self.extra]}")
        out = {self.key2: self.mu.copy(), self.key: self.lam.copy(), "error": self.error.copy(),
               "energy": self.energy.copy()}
        out.update({k: np.asarray(v, float).copy() for k, v in self.extra.items()})
        return out

    def lam_at(self, mu: float) -> float:
        """λ* at `mu` by linear interpolation between the curve's points (the curve must be a graph over μ)."""
        order = np.argsort(self.mu)
        m, lam = self.mu[order], self.lam[order]
        if not (m[0] <= mu <= m[-1]):
            raise ValueError(f"μ = {mu!r} is outside the curve's range [{m[0]!r}, {m[-1]!r}]")
        return float(np.interp(mu, m, lam))


# ---- symmetries -----------------------------------------------------------------------
