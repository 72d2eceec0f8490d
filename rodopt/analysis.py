"""Post-processing of a solve: KKT polish, contact measure, and the theorem's certificate.

``analyze(problem, solution)`` measures f without assuming the theorem (polished
multipliers grouped into atoms by gaps), then holds the paper's predictions
against what it measured.  Each check carries measured value, prediction, error
and a tolerance that scales with the mesh spacing h.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .contact import contact_intervals, find_atoms, first_integral, window_g
from .io import atomic_path
from .kkt import KKTPoint, kkt_residual, polish
from .mesh import window_integrals
from .solution import Solution
from .theory import Prediction, predict
from .transcribe import Problem

__all__ = ["Analysis", "analyze", "run_checks", "add_analysis", "merge_summary", "write_solution_nc"]


@dataclass(frozen=True)
class Analysis:
    """What :func:`analyze` found.  ``theory`` maps a check name to its record."""

    kkt: KKTPoint
    force: np.ndarray          # polished window forces (the discrete measure f)
    atoms: np.ndarray          # (n, 3): position, weight, width
    diffuse_mass: float
    g: np.ndarray              # on the cells
    H: np.ndarray              # on the cells
    x0: float
    x1: float
    G: float
    prediction: Prediction | None
    omega_c: list = field(default_factory=list)     # [start, end] runs of closed windows, polished u
    theory: dict = field(default_factory=dict)
    diagnostics: dict = field(default_factory=dict)   # {'diagnostics': …} from rodopt.diagnostics

    @property
    def passed(self) -> bool:
        return all(c["passed"] for c in self.theory.values())

    def summary(self) -> dict:
        """The ``contact``, ``kkt`` and ``theory`` blocks of summary.json."""
        pr = self.prediction
        return {
            "contact": {
                "atoms": [[float(a), float(w)] for a, w, _ in self.atoms],
                "atom_widths": [float(d) for d in self.atoms[:, 2]],
                "omega_c": self.omega_c,
                "omega_c_hull": [self.omega_c[0][0], self.omega_c[-1][1]] if self.omega_c else [],
                "diffuse_mass": self.diffuse_mass,
                "polished_mass": float(self.force.sum()),
                "x0": self.x0, "x1": self.x1, "G": self.G,
                "case": pr.case if pr else "none",
                "g1": pr.g1 if pr else None, "g2": pr.g2 if pr else None,
                "P": pr.P if pr else None, "p": pr.p if pr else None,
            },
            "kkt": {"residual_before": self.kkt.residual_before["max"],
                    "residual_after": self.kkt.residual_after["max"],
                    "before": self.kkt.residual_before, "after": self.kkt.residual_after,
                    "polished": self.kkt.converged, "newton_steps": self.kkt.iterations},
            "theory": {**self.theory, "passed": self.passed},
            **self.diagnostics,
        }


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


def analyze(problem: Problem, sol: Solution, unconstrained_B: float | None = None,
            polish_multipliers: bool = True) -> Analysis:
    """Polish the multipliers of `sol`, find the atoms of f, and run the theory checks.

    Parameters
    ----------
    problem : Problem
        The problem `sol` solves (the same mesh).
    sol : Solution
    unconstrained_B : float, optional
        Most negative B(u) of the unconstrained minimizer (Corollary `cor:contact`);
        the check is skipped when not given.
    polish_multipliers : bool
        False takes ``sol.force`` as it is (for the exact solution).
    """
    if polish_multipliers:
        kkt = polish(problem, sol.u, sol.force, sol.contact_tolerance, tol=sol.tol)
    else:
        r = kkt_residual(problem, sol.u, sol.force)
        kkt = KKTPoint(sol.u, sol.force, sol.force > 0, r, r, True, 0)
    f = kkt.force
    u, x = kkt.u, problem.mesh.x
    atoms, diffuse = find_atoms(sol.window_start, f, problem.mesh.h)
    g = window_g(x.size, problem.windows, f)
    H = first_integral(problem.model, x, u, g)
    if atoms.shape[0] == 0:
        x0 = x1 = G = math.nan
        pred = None
    else:
        x0, x1 = float(atoms[0, 0]), float(atoms[-1, 0])
        # G = ∫_x^{x+1} g is constant for x in [x0, x1]; average it over the interval
        # (at x0 itself the split atoms at x0 and x0 + 1 bias a single evaluation).
        cg = _cum_integral(x, g)
        inner = x[(x >= x0 + 2 * problem.mesh.h) & (x <= x1 - 2 * problem.mesh.h)]
        at = inner if inner.size else np.array([x0])
        G = float(np.mean(np.interp(at + 1, x, cg) - np.interp(at, x, cg)))
        pred = predict(x0, x1, G, integer_tol=0.5 * problem.mesh.h)
    # ω_c from the polished u: there B is ±10·tol on the contact set instead of ≈ √μ,
    # so a threshold of 100·tol places the ends within (100 tol / c)^{1/3} (B ≈ c d³ outside).
    h = problem.mesh.cells
    pairs = problem.windows
    B = window_integrals(x, u, pairs)
    omega = contact_intervals(x[pairs[:, 0]], B, float(h.max()) if h.size else 0.0,
                              100 * sol.tol * max(1.0, float(np.abs(u).max())))
    an = Analysis(kkt, f, atoms, diffuse, g, H, x0, x1, G, pred, omega)
    return Analysis(**{**an.__dict__, "theory": run_checks(problem, an, unconstrained_B)})


def _check(measured, predicted, error, tolerance) -> dict:
    return {"measured": measured, "predicted": predicted, "error": float(error),
            "tolerance": float(tolerance), "passed": bool(error <= tolerance)}


#: Atoms of at least this fraction of the heaviest weight must sit within h of the prediction.
ATOM_RESOLVED = 0.05


def run_checks(problem: Problem, an: Analysis, unconstrained_B: float | None = None) -> dict:
    """Hold the paper's statements against the measured contact force and solution."""
    mesh = problem.mesh
    h, x, u = mesh.h, mesh.x, an.kkt.u
    total = float(an.force.sum())
    out = {"diffuse_mass": _check(an.diffuse_mass, 0.0, an.diffuse_mass / max(total, 1e-300)
                                  if total > 0 else 0.0, 1e-3)}
    pr = an.prediction
    if pr is None:
        out["no_contact"] = _check(total, 0.0, total, math.sqrt(problem.mesh.h) * 1e-6 + 1e-8)
        return out
    meas = an.atoms[:, :2]
    n_pred = pr.atoms.shape[0]
    out["atom_count"] = _check(int(meas.shape[0]), n_pred, abs(meas.shape[0] - n_pred), 0)
    scale = max(pr.g1 if math.isfinite(pr.g1) else pr.G, 1e-300)
    if meas.shape[0] == n_pred:
        # An atom's position is resolved in proportion to its weight (f_h → f weakly: what
        # converges is ∫ φ df): light atoms, ≲ 5 % of the heaviest, where a linearly varying
        # family runs out, get slack in that ratio (T = 200, 100 per turn: 1.8 h at 0.4 %).
        w = np.minimum(1.0, np.abs(pr.atoms[:, 1]) / (ATOM_RESOLVED * np.abs(pr.atoms[:, 1]).max()))
        out["atom_positions"] = _check(meas[:, 0].tolist(), pr.atoms[:, 0].tolist(),
                                       (w * np.abs(meas[:, 0] - pr.atoms[:, 0])).max(), h)
        out["atom_weights"] = _check(meas[:, 1].tolist(), pr.atoms[:, 1].tolist(),
                                     np.abs(meas[:, 1] - pr.atoms[:, 1]).max() / scale, h)
    # g piecewise constant, g1 on [X_i, Y_i], g2 on [Y_i, X_{i+1}], away from the jumps
    mid = 0.5 * (x[1:] + x[:-1])
    gp = pr.g(mid)
    far = _distance_to(mid, pr.jumps) > 2 * h
    if far.any():       # (a mesh of a few cells per turn may have none away from the jumps)
        out["g_values"] = _check(None, None, np.abs(an.g[far] - gp[far]).max() / scale, h)
    # H piecewise constant on the pieces of g (three values: g = 0, g1, g2)
    spreads = []
    for val in np.unique(np.round(gp[far], 12)):
        sel = far & (np.abs(gp - val) < 1e-12)
        if sel.sum() > 1:
            spreads.append(float(np.ptp(an.H[sel])))
    out["H_piecewise_constant"] = _check(spreads, [0.0] * len(spreads), max(spreads, default=0.0), h)
    # Lemma lem:ctct-periodicity: u(x) = u(x + 1) on the contact interval
    i, j = problem.windows[:, 0], problem.windows[:, 1]
    on = (x[i] >= an.x0) & (x[i] <= an.x1)
    if on.any():
        out["periodicity"] = _check(None, 0.0, np.abs(u[i[on]] - u[j[on]]).max(), h)
    # Lemma lem:equal-u: u(x0) = u(x0 + p) = u(x0 + 1) = ... = u(x1 + 1)
    pts = np.unique(np.concatenate([pr.atoms[:, 0], pr.atoms[:, 0] + 1]))
    pts = pts[pts <= mesh.T]
    ue = np.interp(pts, x, u)
    out["equal_u"] = _check(ue.tolist(), float(ue.mean()), float(np.ptp(ue)), h)
    # Theorem thm:symmetry: |u'| is the same at all jump points of g
    cells = np.clip(np.searchsorted(x, pts) - 1, 0, x.size - 2)
    slopes = np.abs(np.diff(u) / np.diff(x))[cells]
    out["slope_at_jumps"] = _check(slopes.tolist(), float(slopes.mean()), float(np.ptp(slopes)), 2 * h)
    if problem.model.convex and problem.u_left == problem.u_right and mesh.is_symmetric():
        out["mirror_symmetry"] = _check(None, 0.0, float(np.abs(u - u[::-1]).max()), h * h)
    if unconstrained_B is not None:
        out["unconstrained_self_intersects"] = _check(unconstrained_B, "< 0", max(unconstrained_B, 0.0), 0.0)
    return out


def merge_summary(base: dict, extra: dict) -> dict:
    """summary.json with the analysis blocks merged in (``contact`` is extended, not replaced)."""
    out = dict(base)
    for k, v in extra.items():
        out[k] = {**out.get(k, {}), **v} if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def write_solution_nc(path, sol: Solution, an: Analysis | None) -> None:
    """Write ``solution.nc`` (with the analysis, when there is one) atomically."""
    ds = sol.to_dataset()
    if an is not None:
        ds = add_analysis(ds, sol, an)
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp, engine="h5netcdf")


def add_analysis(ds, sol: Solution, an: Analysis):
    """The solution dataset with f, g, H and the atoms added (CF-style attributes)."""
    import xarray as xr
    x = sol.x
    ds = ds.copy()
    ds["f"] = xr.Variable(("window",), an.force, {"long_name": "polished window multipliers: "
                                                   "the discrete contact measure f", "units": "1"})
    ds["cell_mid"] = xr.Variable(("cell",), 0.5 * (x[1:] + x[:-1]), {"long_name": "cell midpoint", "units": "1"})
    ds["g"] = xr.Variable(("cell",), an.g, {"long_name": "g(x) = integral of f over [x - 1, x]", "units": "1"})
    ds["H"] = xr.Variable(("cell",), an.H, {"long_name": "H = -a(u) u'^2 + b(u) - g u", "units": "1"})
    for name, col, long in (("atom_position", 0, "position of an atom of f"),
                            ("atom_weight", 1, "weight (mass) of an atom of f"),
                            ("atom_width", 2, "extent of the windows an atom spreads over")):
        ds[name] = xr.Variable(("atom",), an.atoms[:, col], {"long_name": long, "units": "1"})
    ds.attrs["theory_passed"] = int(an.passed)
    ds.attrs["diffuse_mass"] = float(an.diffuse_mass)
    return ds
