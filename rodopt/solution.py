"""The result of a solve: a frozen :class:`Solution`, its status enum, netCDF round trip."""

from __future__ import annotations

import enum
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .contact import contact_intervals, contact_tolerance
from .io import atomic_path

__all__ = ["Result", "Solution", "load", "FORMAT_VERSION"]

#: Version of the solution.nc layout; bumped when a variable changes meaning.
FORMAT_VERSION = 1


class Result(enum.Enum):
    """Outcome of a solve.  ``message`` says what happened and what to try."""

    SUCCESS = "success"
    ACCEPTABLE = "acceptable"
    MAX_ITER = "max_iter"
    INFEASIBLE = "infeasible"
    RESTORATION_FAILED = "restoration_failed"
    INVALID_NUMBER = "invalid_number"
    DIVERGING = "diverging"
    FEASIBILITY_CHECK_FAILED = "feasibility_check_failed"
    ERROR = "error"

    @property
    def message(self) -> str:
        return _MESSAGES[self]

    @property
    def ok(self) -> bool:
        return self is Result.SUCCESS


_MESSAGES = {
    Result.SUCCESS: "Solved: IPOPT converged and the recomputed windows and ζ recursion are feasible.",
    Result.ACCEPTABLE: "IPOPT stopped at its 'acceptable' level, not at solver.tol; raise solver.max_iter "
                       "or restart from this solution (solver.initial_guess: DIR/solution.nc).",
    Result.MAX_ITER: "Maximum number of iterations reached; raise solver.max_iter, restart from this "
                     "iterate (solver.initial_guess: DIR/solution.nc), or solve on a coarser mesh first.",
    Result.INFEASIBLE: "IPOPT found the constraints locally infeasible; check solver.bounds, the end "
                       "values and constraint.length / constraint.shortening: every window needs "
                       "∫u ≥ 0 over one turn.",
    Result.RESTORATION_FAILED: "IPOPT's restoration phase failed; try another initial guess or "
                               "solver.ipopt: {mu_strategy: adaptive}.",
    Result.INVALID_NUMBER: "a(u) or b(u) returned NaN or inf at an iterate; add solver.bounds that keep u "
                           "inside the model's domain.",
    Result.DIVERGING: "The iterates ran away (|u| or −F grew without bound): the energy may be unbounded "
                      "below (b(u) → −∞) or the model not coercive (the rod model's a(u) → 0 as "
                      "|u| → ∞); add solver.bounds or constraint.length.",
    Result.FEASIBILITY_CHECK_FAILED: "IPOPT reported convergence, but the windows B(u) recomputed from u "
                                     "violate the constraint beyond tolerance; tighten solver.tol.",
    Result.ERROR: "IPOPT stopped with an error status (see status); try another initial guess or "
                  "a coarser mesh.",
}

#: IPOPT return_status -> Result (anything not listed is Result.ERROR)
IPOPT_STATUS = {
    "Solve_Succeeded": Result.SUCCESS,
    "Solved_To_Acceptable_Level": Result.ACCEPTABLE,
    "Maximum_Iterations_Exceeded": Result.MAX_ITER,
    "Maximum_CpuTime_Exceeded": Result.MAX_ITER,
    "Maximum_WallTime_Exceeded": Result.MAX_ITER,
    "Infeasible_Problem_Detected": Result.INFEASIBLE,
    "Restoration_Failed": Result.RESTORATION_FAILED,
    "Invalid_Number_Detected": Result.INVALID_NUMBER,
    "Diverging_Iterates": Result.DIVERGING,
}

_ARRAYS = {  # name: (dimension, long_name, units)
    "x": ("node", "position along the rod, ψ/2π (one turn = 1)", "1"),
    "u": ("node", "u = dζ/dψ, axial slope of the centre line", "1"),
    "zeta": ("node", "lifted primitive ζ(x) = ∫_0^x u", "1"),
    "window_start": ("window", "x_i, start of window [x_i, x_i + w]", "1"),
    "window_end": ("window", "x_j = x_i + w, end of window", "1"),
    "B": ("window", "window integral B(u)(x_i) = ∫ u over the window", "1"),
    "force": ("window", "window multiplier: weight of the discrete contact measure f", "1"),
}


@dataclass(frozen=True, eq=False)
class Solution:
    """A discrete solution of Problem (A) and how it was obtained.

    Attributes
    ----------
    x, u, zeta : ndarray, shape (N,)
        Nodes, nodal values, and ζ = ∫_0^x u.
    window_start, window_end : ndarray, shape (M,)
        Window ends; ``B = zeta[j] - zeta[i]``.
    B : ndarray, shape (M,)
        Window integrals recomputed from u.
    force : ndarray, shape (M,)
        Window multipliers as weights of a discrete measure (≥ 0 for ``>=``
        windows; signed for ``=``).  ``force.sum()`` approximates the total mass of f.
    energy : float
        Discrete energy F_h(u).
    result : Result
    status : str
        IPOPT's return_status.
    iterations : int
    build_seconds, solve_seconds : float
    tol : float
        Solver tolerance used (sets the contact tolerance).
    per_turn : int
        Mesh resolution, nodes per unit of x.
    config : dict
        The resolved configuration (JSON-able).
    versions : dict
    info : dict
        Further records merged into the summary (JSON-able): ``start`` (how the
        initial guess was made, e.g. the homotopy path), ``multistart`` (the minima
        found), ``constraint`` (multipliers of a length or shortening constraint).
    """

    x: np.ndarray
    u: np.ndarray
    zeta: np.ndarray
    window_start: np.ndarray
    window_end: np.ndarray
    B: np.ndarray
    force: np.ndarray
    energy: float
    result: Result
    status: str
    iterations: int
    build_seconds: float
    solve_seconds: float
    tol: float = 1e-10
    per_turn: int = 0
    config: dict = field(default_factory=dict)
    versions: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.result.ok

    @property
    def message(self) -> str:
        return self.result.message

    @property
    def T(self) -> float:
        return float(self.x[-1])

    def contact_intervals(self, tol: float | None = None) -> list[list[float]]:
        """Maximal runs of consecutive windows with B(u) ≤ tol, as [start, end] of their starts.

        The default tolerance is ``contact_tolerance(self)``; see there for why.
        """
        tol = self.contact_tolerance if tol is None else tol
        return contact_intervals(self.window_start, self.B, np.diff(self.x).max(), tol)

    @property
    def contact_tolerance(self) -> float:
        """Threshold on B(u) below which a window counts as in contact (see :func:`contact_tolerance`)."""
        return contact_tolerance(self.tol, float(np.abs(self.u).max()))

    def summary(self) -> dict:
        """The JSON summary written as ``summary.json``."""
        intervals = self.contact_intervals()
        h = float(np.diff(self.x).max()) if self.x.size > 1 else 0.0
        return {
            "success": self.success,
            "status": self.status,
            "result": self.result.value,
            "message": self.message,
            "energy": self.energy,
            "T": self.T,
            "per_turn": self.per_turn,
            "nodes": int(self.x.size),
            "windows": int(self.window_start.size),
            "iterations": self.iterations,
            "build_seconds": self.build_seconds,
            "solve_seconds": self.solve_seconds,
            "u_max_abs": float(np.abs(self.u).max()),
            "B_min": float(self.B.min()) if self.B.size else None,
            "contact": {
                "total_mass": float(self.force.sum()),
                # a run of at most three windows is an isolated contact point, not an interval
                "intervals": [iv for iv in intervals if iv[1] - iv[0] > 2.5 * h],
                "points": [0.5 * (iv[0] + iv[1]) for iv in intervals if iv[1] - iv[0] <= 2.5 * h],
                "tolerance": self.contact_tolerance,
            },
            **self.info,
            "versions": self.versions,
        }

    # ---- netCDF ------------------------------------------------------------
    def to_dataset(self):
        """An :class:`xarray.Dataset` with CF-style attributes."""
        import xarray as xr
        data = {}
        for name, (dim, long_name, units) in _ARRAYS.items():
            arr = np.asarray(getattr(self, name), float)
            data[name] = xr.Variable((dim,), arr, {"long_name": long_name, "units": units})
        ds = xr.Dataset(data)
        ds.attrs.update({
            "title": "rodopt solution of Problem (A)",
            "rodopt_format_version": FORMAT_VERSION,
            "energy": float(self.energy),
            "success": int(self.success),
            "result": self.result.value,
            "status": self.status,
            "message": self.message,
            "iterations": int(self.iterations),
            "build_seconds": float(self.build_seconds),
            "solve_seconds": float(self.solve_seconds),
            "tol": float(self.tol),
            "per_turn": int(self.per_turn),
            "config": json.dumps(self.config),
            "versions": json.dumps(self.versions),
            "info": json.dumps(self.info),
        })
        return ds

    def to_netcdf(self, path) -> Path:
        """Write the solution to `path` (netCDF4 via h5netcdf), atomically.

        ``rodopt.api.write_results`` writes the same file with the contact analysis added.
        """
        with atomic_path(path) as tmp:
            self.to_dataset().to_netcdf(tmp, engine="h5netcdf")
        return Path(path)


def load(path) -> Solution:
    """Read a ``solution.nc`` written by :meth:`Solution.to_netcdf`.

    Raises
    ------
    ValueError
        If the file is missing, unreadable, or not a rodopt solution.
    """
    import xarray as xr
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no solution file at {str(path)!r}")
    try:
        with xr.open_dataset(path, engine="h5netcdf") as ds:
            ds.load()
    except Exception as exc:  # corrupt or foreign file
        raise ValueError(f"cannot read {str(path)!r} as netCDF: {exc}") from None
    version = ds.attrs.get("rodopt_format_version")
    if version is None or any(k not in ds for k in _ARRAYS):
        raise ValueError(f"{str(path)!r} is not a rodopt solution file")
    if int(version) > FORMAT_VERSION:
        versions = json.loads(ds.attrs.get("versions", "{}"))
        raise ValueError(f"{str(path)!r} was written by rodopt {versions.get('rodopt', '?')} "
                         f"(format {version}); this rodopt reads format ≤ {FORMAT_VERSION}")
    kw = {k: np.asarray(ds[k].values) for k in _ARRAYS}
    return Solution(**kw, energy=float(ds.attrs["energy"]), result=Result(ds.attrs["result"]),
                    status=str(ds.attrs["status"]), iterations=int(ds.attrs["iterations"]),
                    build_seconds=float(ds.attrs["build_seconds"]),
                    solve_seconds=float(ds.attrs["solve_seconds"]),
                    tol=float(ds.attrs["tol"]), per_turn=int(ds.attrs["per_turn"]),
                    config=json.loads(ds.attrs["config"]), versions=json.loads(ds.attrs["versions"]),
                    info=json.loads(ds.attrs.get("info", "{}")))
