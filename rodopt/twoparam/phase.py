"""The phase diagram: the (μ, λ) plane labelled by the contact structure of its solutions."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..continuation import ContinuationOptions
from ..models import ModelError
from ..solve import SolverOptions, solve_problem
from ..transcribe import Problem
from .plane import Plane, contact_structure, kkt_point, structure_label


# ---- the phase diagram --------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class PhaseDiagram:
    """The (μ, λ) plane sampled on a grid and labelled by the contact structure of its solutions.

    Attributes
    ----------
    key, key2 : str
        The names of λ and μ.
    mu, lam : ndarray
        The grid's coordinates (``len(mu)`` columns, ``len(lam)`` rows).
    labels : ndarray of str, shape (len(lam), len(mu))
        ``'none'``, ``'point'``, ``'interval P=k'``, ``'pieces (k)'``, or ``'failed'``.
    case : ndarray of str
        ``'none'``, ``'point'``, ``'interval'``, ``'pieces'`` or ``'failed'``.
    P : ndarray of int
        P of an interval (0 otherwise; the number of pieces for ``'pieces'``).
    energy : ndarray
        F_h of each grid point (NaN where the solve failed).
    curves : tuple of EventCurve
        The curves drawn over it.
    solves : int
        KKT solves spent (active-set Newton; IPOPT where that did not converge).
    seconds : float
    """

    key: str
    key2: str
    mu: np.ndarray
    lam: np.ndarray
    labels: np.ndarray
    case: np.ndarray
    P: np.ndarray
    energy: np.ndarray
    curves: tuple = ()
    solves: int = 0
    seconds: float = 0.0

    @property
    def regions(self) -> list:
        """The labels that occur, in order of first appearance (by column, from low λ)."""
        out = []
        for lab in self.labels.T.ravel():
            if lab not in out:
                out.append(str(lab))
        return out

    def table(self) -> dict:
        """One row per grid point: μ and λ under their keys, ``label``, ``case``, ``P``, ``energy``."""
        mm, ll = np.meshgrid(self.mu, self.lam)
        return {self.key2: mm.ravel(), self.key: ll.ravel(), "label": self.labels.ravel(),
                "case": self.case.ravel(), "P": self.P.ravel(), "energy": self.energy.ravel()}


def phase_diagram(curves, problem_at2: Callable[[float, float], Problem], lam_range=None, mu_range=None, *,
                  n_lam: int = 13, n_mu: int = 9, start=None, cold: bool = False, key: str | None = None,
                  key2: str | None = None, continuation: ContinuationOptions | None = None,
                  solver: SolverOptions | None = None) -> PhaseDiagram:
    """Label the (μ, λ) plane by contact structure on a grid, for a figure with `curves` over it.

    Each column (fixed μ) is solved from its lowest λ up: the first point by IPOPT (or from
    `start`, then from the previous column's first point), the others by the active-set Newton
    of :mod:`rodopt.continuation` warm-started from their neighbour (IPOPT where it does not
    converge), each made an exact KKT point and classified by :func:`contact_structure`.  For a
    convex problem these are the minimizers; otherwise the KKT points reached from the
    neighbours (``cold=True``: IPOPT from scratch at every point).  The labels change across the
    event curves of the contact structure (the onset between ``'none'`` and ``'point'``, the
    ``'interval'`` curve between ``'point'`` and ``'interval P=1'``, …), which is the consistency a
    figure shows.

    Parameters
    ----------
    curves : sequence of EventCurve
        Drawn over the diagram; their keys and extent give the defaults of `key`, `key2` and
        the ranges.
    problem_at2 : callable
        (λ, μ) ↦ Problem on one fixed mesh.
    lam_range, mu_range : (float, float), optional
        The plane's box (default: the curves' extent, widened by a fifth).
    n_lam, n_mu : int
        Grid points per axis.
    start : Solution or ndarray, optional
        A start for the first column's first point (nodal values or a solution).
    cold : bool
        IPOPT from scratch at every grid point.
    key, key2 : str, optional
    continuation : ContinuationOptions, optional
        ``tol`` of the exact KKT points.
    solver : SolverOptions, optional

    Returns
    -------
    PhaseDiagram
    """
    t0 = time.perf_counter()
    curves = tuple(curves)
    if (lam_range is None or mu_range is None) and not curves:
        raise ValueError("phase_diagram: give lam_range and mu_range, or curves to take them from")

    def extent(vals, rng):
        if rng is not None:
            return tuple(map(float, rng))
        lo, hi = float(min(v.min() for v in vals)), float(max(v.max() for v in vals))
        pad = 0.2 * max(hi - lo, 1e-3 * max(1.0, abs(hi)))
        return lo - pad, hi + pad
    lam_lo, lam_hi = extent([c.lam for c in curves], lam_range)
    mu_lo, mu_hi = extent([c.mu for c in curves], mu_range)
    key = key or (curves[0].key if curves else "lam")
    key2 = key2 or (curves[0].key2 if curves else "mu")
    copt = continuation or ContinuationOptions()
    lam = np.linspace(lam_lo, lam_hi, int(n_lam))
    mu = np.linspace(mu_lo, mu_hi, int(n_mu))
    plane = Plane(problem_at2, lam[0], mu[0], copt)
    shape = (lam.size, mu.size)
    labels = np.full(shape, "failed", dtype=object)
    case = np.full(shape, "failed", dtype=object)
    P = np.zeros(shape, int)
    energy = np.full(shape, np.nan)
    solves = 0
    column_start = None
    if start is not None:
        u0 = np.asarray(start.u if hasattr(start, "u") else start, float)
        f0 = np.asarray(start.force, float) if hasattr(start, "force") else np.zeros(plane.fam.M)
        column_start = (u0, f0)
    for jm, m in enumerate(mu):
        guess = None if cold else column_start
        for il, l in enumerate(lam):
            solves += 1
            try:
                if guess is None:
                    sol = solve_problem(plane.problem(l, m), solver or SolverOptions(tol=copt.tol))
                    if not sol.success:
                        raise RuntimeError(sol.status)
                    guess = (sol.u, sol.force)
                u, f, e = kkt_point(plane, l, m, guess, solver)
            except (RuntimeError, ModelError, ValueError):
                guess = None
                continue
            guess = None if cold else (u, f)
            if il == 0:
                column_start = (u, f)
            c, k = contact_structure(plane.problem(l, m), u, f, copt.tol)
            case[il, jm], P[il, jm], energy[il, jm] = c, k, e
            labels[il, jm] = structure_label(c, k) if c != "pieces" else f"pieces ({k})"
    return PhaseDiagram(key=key, key2=key2, mu=mu, lam=lam, labels=labels, case=case, P=P, energy=energy,
                        curves=curves, solves=solves, seconds=time.perf_counter() - t0)


def plot_phase_diagram(diagram: PhaseDiagram, ax=None):
    """Draw a :class:`PhaseDiagram`: the grid's cells coloured by label, the curves over them.

    matplotlib is imported here, not with the module.

    Parameters
    ----------
    diagram : PhaseDiagram
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib Axes
    """
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    if ax is None:
        _, ax = plt.subplots(figsize=(6, 4.5))
    regions = diagram.regions
    index = np.vectorize(lambda s: regions.index(str(s)))(diagram.labels).astype(float)
    colours = plt.get_cmap("Pastel1").colors
    cmap = ListedColormap([colours[k % len(colours)] for k in range(len(regions))])

    def edges(c):
        mid = 0.5 * (c[1:] + c[:-1])
        return np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]]) if c.size > 1 else \
            np.array([c[0] - 0.5, c[0] + 0.5])
    ax.pcolormesh(edges(diagram.mu), edges(diagram.lam), index, cmap=cmap, vmin=-0.5, vmax=len(regions) - 0.5,
                  shading="flat")
    handles = [Patch(color=cmap(k), label=r) for k, r in enumerate(regions)]
    for c in diagram.curves:
        (line,) = ax.plot(c.mu, c.lam, lw=1.5, label=c.kind)
        handles.append(line)
    ax.set_xlabel(diagram.key2)
    ax.set_ylabel(diagram.key)
    ax.legend(handles=handles, fontsize="small", loc="best")
    return ax
