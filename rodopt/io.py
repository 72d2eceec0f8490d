"""Every file rodopt writes, and its reader: solution.nc, summary.json, sweep.csv, events.json, and a
continuation's branches.csv, special_points.json and continuation.json, and a two-parameter
continuation's curve.csv and curve.json.

One module owns the formats, so a key, a column or a variable has one writer and one
reader.  They keep their names from version to version (fields are added, never
renamed; a rename needs a version bump and a reader for the old one).

Every file is written to a temporary name in the target folder and then renamed over
the final name (``os.replace`` is atomic on POSIX), so a reader or an interrupted run
never sees a half-written file.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .analysis import Analysis, Diagnostics
from .curve import EventCurve
from .errors import InputFileError
from .solution import HomotopyPath, HomotopyStep, Minimum, MultistartRecord, Result, Solution, SolvePath

#: Version of the solution.nc layout (attribute ``rodopt_format_version``).
FORMAT_VERSION = 1
#: Version of the summary.json layout (key ``schema_version``).
SUMMARY_VERSION = 1

__all__ = ["atomic_path", "write_json", "jsonable", "FORMAT_VERSION", "SUMMARY_VERSION", "summary",
           "write_summary", "analysis_summary", "solution_dataset", "write_solution", "load", "load_point", "write_results",
           "SWEEP_COLUMNS", "write_sweep_table", "read_sweep_table", "write_events", "read_events",
           "CONTINUATION_VERSION", "BRANCH_COLUMNS", "point_file", "write_branches", "read_branches",
           "write_special_points", "read_special_points", "write_continuation", "read_continuation",
           "is_continuation_dir", "PROGRESS_DIR", "PROGRESS_FILE", "PROGRESS_VERSION", "write_progress",
           "read_progress", "write_arrays", "read_arrays", "ProgressFolder", "CURVE_VERSION", "CURVE_FILE", "CURVE_RECORD_FILE", "CURVE_VALUE_COLUMNS",
           "write_curve_table", "read_curve_table", "write_curve_record", "read_curve_record", "read_curve",
           "is_curve_dir"]


@contextmanager
def atomic_path(path: str | os.PathLike):
    """Yield a temporary path next to `path`; rename it to `path` if the block succeeds.

    A block that fails leaves `path` as it was (the temporary is removed).  The operating
    system's refusal (no space, the file size limit, a permission, a read-only file system) is
    raised as :class:`~rodopt.errors.EnvironmentFault` naming `path`.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise _write_fault(exc, path) from None
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())   # mkstemp makes 0600; results are ordinary files
        os.replace(tmp, path)
    except OSError as exc:
        raise _write_fault(exc, path) from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _write_fault(exc: OSError, path: Path) -> OSError:
    """`exc` as the EnvironmentFault 'cannot write PATH: REASON', or itself when it is not the
    environment's (rodopt.errors.ENVIRONMENT_ERRNOS)."""
    from .errors import environment_fault
    return environment_fault(exc, path, "cannot write") or exc


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def jsonable(obj):
    """Convert NumPy scalars/arrays and non-finite floats into strict JSON values."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    return obj


def write_json(path: str | os.PathLike, data: dict) -> None:
    """Write `data` as indented strict JSON, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(encoding="utf-8", data=json.dumps(jsonable(data), indent=2, allow_nan=False, ensure_ascii=False) + "\n")


# ---------------------------------------------------------------------------
# summary.json
# ---------------------------------------------------------------------------

def _solution_block(sol: Solution) -> dict:
    tols = sol.tolerances
    raw = sol.raw_contact_intervals()
    signed = bool(sol.config.get("constraint", {}).get("kind") == "=")
    intervals = [iv for iv in raw if iv[1] - iv[0] > tols.point_extent]
    points = [0.5 * (iv[0] + iv[1]) for iv in raw if iv[1] - iv[0] <= tols.point_extent]
    return {
        "schema_version": SUMMARY_VERSION,
        "success": sol.success,
        "status": sol.status,
        "result": sol.result.value,
        "message": sol.message,
        "method": sol.method,
        "solve_path": sol.path.value,
        "exact_multipliers": sol.exact_multipliers,
        "energy": sol.energy,
        "T": sol.T,
        "per_turn": sol.per_turn,
        "nodes": int(sol.x.size),
        "windows": int(sol.window_start.size),
        "iterations": sol.iterations,
        "build_seconds": sol.build_seconds,
        "solve_seconds": sol.solve_seconds,
        "u_max_abs": float(np.abs(sol.u).max()),
        "B_min": float(sol.B.min()) if sol.B.size else None,
        "contact": {
            # equality windows have signed multipliers: not a contact force
            "total_mass": None if signed else float(sol.force.sum()),
            "multiplier_sum": float(sol.force.sum()),
            # without an analysis the contact set is IPOPT's raw one (the analysis replaces
            # intervals and points by its atoms' pieces; the raw set stays as raw_*)
            "intervals": intervals,
            "points": points,
            "raw_intervals": intervals,
            "raw_points": points,
            "tolerance": tols.contact,
        },
        **sol.info,
        "versions": sol.versions,
    }


def _check_block(c) -> dict:
    return {f: getattr(c, f) for f in c.__dataclass_fields__}


def _diagnostics_block(d: Diagnostics) -> dict:
    # the saddle's direction is an array over the nodes: it belongs in no summary
    out = {k: getattr(d, k) for k in d.__dataclass_fields__ if k != "saddle_direction"}
    out["escape_threshold"] = out["escape_threshold"] if np.isfinite(out["escape_threshold"]) else None
    return out


def _no_piece_case(an: Analysis) -> str:
    """``none`` without contact force; ``unresolved`` when there is force but no atom.

    The second is a polish that did not settle, leaving the interior-point multipliers,
    whose tails are no atoms (measured: T = 38.625 at 100 per turn, 36.0 of force, all of it
    diffuse).  Calling that "none" made a sweep report contact lost between two contact
    intervals.
    """
    return "unresolved" if an.diffuse_mass > an.tolerances.contact_mass else "none"


def analysis_summary(an: Analysis) -> dict:
    """The ``contact``, ``kkt``, ``theory``, ``certificate`` (and ``diagnostics``) blocks of summary.json."""
    pr = an.prediction
    many = len(an.pieces) > 1
    out = {
        "contact": {
            "atoms": [[float(a), float(w)] for a, w, _ in an.atoms],
            "atom_widths": [float(d) for d in an.atoms[:, 2]],
            "intervals": an.contact_intervals,
            "points": an.contact_points,
            "pieces": [{"x0": p.x0, "x1": p.x1, "G": p.G, "case": p.prediction.case, "P": p.prediction.P,
                        "p": p.prediction.p, "atoms": int(p.atoms.shape[0]), "theorem_applies": p.isolated,
                        "reason": p.reason} for p in an.pieces],
            "omega_c": an.omega_c,
            "omega_c_hull": [an.omega_c[0][0], an.omega_c[-1][1]] if an.omega_c else [],
            "diffuse_mass": an.diffuse_mass,
            "polished_mass": float(an.force.sum()),
            "x0": an.x0, "x1": an.x1, "G": an.G,
            "case": "pieces" if many else pr.case if pr else _no_piece_case(an),
            "g1": pr.g1 if pr else None, "g2": pr.g2 if pr else None,
            "P": pr.P if pr else None, "p": pr.p if pr else None,
            **({"fitted": an.fitted} if an.fitted is not None else {}),
        },
        "kkt": {"residual_before": an.kkt.residual_before["max"],
                "residual_after": an.kkt.residual_after["max"],
                "before": an.kkt.residual_before, "after": an.kkt.residual_after,
                "polished": an.kkt.converged, "newton_steps": an.kkt.iterations},
        "theory": {**{k: _check_block(c) for k, c in an.theory.items()},
                   "applicable": an.theory_applicable, "reasons": an.theory_reasons,
                   "passed": an.theory_passed},
    }
    if an.thickness is not None:
        out["thickness"] = an.thickness
    if an.certificate is not None:
        out["certificate"] = {"passed": an.certificate.passed,
                              "checks": {k: _check_block(c) for k, c in an.certificate.checks.items()}}
    if an.diagnostics is not None:
        out["diagnostics"] = _diagnostics_block(an.diagnostics)
    return out


def summary(sol: Solution, an: Analysis | None = None, diagnostics: Diagnostics | None = None) -> dict:
    """The dict written as ``summary.json``: the solve, and the analysis blocks when there are any.

    The analysis extends the ``contact`` block (it does not replace it); `diagnostics`
    is for a failed solve, which has no analysis but whose last iterate is still diagnosed.
    """
    out = _solution_block(sol)
    extra = analysis_summary(an) if an is not None else {}
    if diagnostics is not None:
        extra["diagnostics"] = _diagnostics_block(diagnostics)
    for k, v in extra.items():
        out[k] = {**out.get(k, {}), **v} if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def write_summary(path: str | os.PathLike, sol: Solution, an: Analysis | None = None,
                  diagnostics: Diagnostics | None = None) -> None:
    """Write ``summary.json`` (:func:`summary`), atomically."""
    write_json(path, summary(sol, an, diagnostics))


# ---------------------------------------------------------------------------
# solution.nc
# ---------------------------------------------------------------------------

_ARRAYS = {  # name: (dimension, long_name, units)
    "x": ("node", "position along the rod, ψ/2π (one turn = 1)", "1"),
    "u": ("node", "u = dζ/dψ, axial slope of the centre line", "1"),
    "zeta": ("node", "lifted primitive ζ(x) = ∫_0^x u", "1"),
    "window_start": ("window", "x_i, start of window [x_i, x_i + w]", "1"),
    "window_end": ("window", "x_j = x_i + w, end of window", "1"),
    "B": ("window", "window integral B(u)(x_i) = ∫ u over the window", "1"),
    "force": ("window", "window multiplier: weight of the discrete contact measure f", "1"),
}


def _solution_contents(sol: Solution, an: Analysis | None = None, extra_info: dict | None = None, mesh=None):
    """The variables ``{name: (dims, values, attrs)}`` and the global attributes of ``solution.nc``.

    A `mesh` built by :func:`rodopt.mesh.lattice_mesh` (the structure-fitted mesh of a point of a
    continuation in T) adds ``mesh_kind = 'lattice'`` and the ``mesh_lattice_residues`` and
    ``mesh_lattice_counts`` it is built from, so that a reader can build it again.
    """
    data = {}
    for name, (dim, long_name, units) in _ARRAYS.items():
        data[name] = ((dim,), np.asarray(getattr(sol, name), float), {"long_name": long_name, "units": units})
    attrs = {
        "title": "rodopt solution of Problem (A)",
        "rodopt_format_version": FORMAT_VERSION,
        "energy": float(sol.energy),
        "success": int(sol.success),
        "result": sol.result.value,
        "status": sol.status,
        "message": sol.message,
        "method": sol.method,
        "solve_path": sol.path.value,
        "exact_multipliers": int(sol.exact_multipliers),
        "iterations": int(sol.iterations),
        "build_seconds": float(sol.build_seconds),
        "solve_seconds": float(sol.solve_seconds),
        "tol": float(sol.tol),
        "per_turn": int(sol.per_turn),
        "config": json.dumps(sol.config),
        "versions": json.dumps(sol.versions),
        "info": json.dumps(jsonable({**sol.info, **(extra_info or {})})),
    }
    lattice = getattr(mesh, "lattice", None)
    if lattice is not None:
        attrs["mesh_kind"] = "lattice"
        attrs["mesh_lattice_residues"] = np.asarray(lattice[0], float)
        attrs["mesh_lattice_counts"] = np.asarray(lattice[1], np.int64)
    if an is None:
        return data, attrs
    x = sol.x
    data["f"] = (("window",), np.asarray(an.force, float),
                 {"long_name": "polished window multipliers: the discrete contact measure f", "units": "1"})
    data["cell_mid"] = (("cell",), 0.5 * (x[1:] + x[:-1]), {"long_name": "cell midpoint", "units": "1"})
    data["g"] = (("cell",), np.asarray(an.g, float),
                 {"long_name": "g(x) = integral of f over [x - 1, x]", "units": "1"})
    data["H"] = (("cell",), np.asarray(an.H, float), {"long_name": "H = -a(u) u'^2 + b(u) - g u", "units": "1"})
    for name, col, long in (("atom_position", 0, "position of an atom of f"),
                            ("atom_weight", 1, "weight (mass) of an atom of f"),
                            ("atom_width", 2, "extent of the windows an atom spreads over")):
        data[name] = (("atom",), np.asarray(an.atoms[:, col], float), {"long_name": long, "units": "1"})
    # 1 passed, 0 failed, -1 the theorem does not apply (summary.json says why)
    attrs["theory_passed"] = -1 if an.theory_passed is None else int(an.theory_passed)
    if an.certificate is not None:
        attrs["certificate_passed"] = int(an.certificate.passed)
    attrs["diffuse_mass"] = float(an.diffuse_mass)
    return data, attrs


def solution_dataset(sol: Solution, an: Analysis | None = None, extra_info: dict | None = None, mesh=None):
    """The :class:`xarray.Dataset` of ``solution.nc``: the solution, and the analysis (f, g, H, atoms) if given."""
    import xarray as xr
    data, attrs = _solution_contents(sol, an, extra_info, mesh)
    ds = xr.Dataset({k: xr.Variable(*v) for k, v in data.items()})
    ds.attrs.update(attrs)
    return ds


#: The NAME of a netCDF-4 dimension that is not also a variable (the netCDF-C convention).
_PHONY_DIMENSION = "This is a netCDF dimension but not a netCDF variable."


def _nc_attr(v):
    """An attribute value as netCDF-4 stores it: numbers as one-element arrays, strings as they are."""
    if isinstance(v, (bool, int, float, np.integer, np.floating)):
        return np.array([v])
    return v


def write_solution(path: str | os.PathLike, sol: Solution, an: Analysis | None = None,
                   extra_info: dict | None = None, mesh=None) -> Path:
    """Write ``solution.nc`` (netCDF-4/HDF5, CF-style attributes), atomically.

    `extra_info` is stored beside the solution's own records in the ``info`` attribute
    (a sweep stores its row there).  The file holds the dataset ``solution_dataset(...)``
    describes, written with h5py directly as a netCDF-4 file (dimension scales, ``_FillValue``,
    CF attributes): netCDF-C, xarray and h5netcdf read it back as the dataset xarray writes
    itself (``tests/test_fast_paths.py``); it costs a fraction of writing through xarray, which
    was most of a warm sweep's time (``python benchmarks/bench_io.py``).  A `mesh` built by
    :func:`rodopt.mesh.lattice_mesh` (a point on the structure-fitted mesh) is described in the
    attributes ``mesh_kind``, ``mesh_lattice_residues`` and ``mesh_lattice_counts``, from which
    :func:`load_point` builds it again to check the nodes.
    """
    data = _solution_bytes(sol, an, extra_info, mesh)
    with atomic_path(path) as tmp:
        _write_bytes(tmp, data)
    return Path(path)


def _write_bytes(path: Path, data: bytes) -> None:
    """`data` into the file `path` with plain writes: a full disk or the file size limit is an
    OSError here, not a failure inside HDF5 (which leaves its objects half-closed and, at the
    file size limit, crashed the interpreter at exit)."""
    with open(path, "wb") as fh:
        fh.write(data)


def _solution_bytes(sol: Solution, an: Analysis | None = None, extra_info: dict | None = None,
                    mesh=None) -> bytes:
    """The bytes of a solution file: the netCDF-4 file :func:`write_solution` describes, built in memory."""
    import io
    import h5netcdf
    import h5py
    data, attrs = _solution_contents(sol, an, extra_info, mesh)
    dims: dict[str, int] = {}
    for dnames, values, _ in data.values():
        for d, n in zip(dnames, values.shape):
            dims.setdefault(d, n)
    buffer = io.BytesIO()
    with h5py.File(buffer, "w", track_order=True) as f:
        f.attrs["_NCProperties"] = np.bytes_(f"version=2,h5netcdf={h5netcdf.__version__},"
                                             f"hdf5={h5py.version.hdf5_version},h5py={h5py.__version__}")
        ids, scales = {}, {}
        for k, (d, n) in enumerate(dims.items()):
            ds = f.create_dataset(d, (n,), dtype=">f4")
            ds.make_scale(f"{_PHONY_DIMENSION}{n:10d}")
            ds.attrs["_Netcdf4Dimid"] = np.int32(k)
            ids[d], scales[d] = k, ds
        for name, (dnames, values, vattrs) in data.items():
            ds = f.create_dataset(name, data=values, fillvalue=np.nan)
            for i, d in enumerate(dnames):
                ds.dims[i].attach_scale(scales[d])
            ds.attrs["_Netcdf4Coordinates"] = np.array([ids[d] for d in dnames], np.int32)
            ds.attrs["_Netcdf4Dimid"] = np.int32(ids[dnames[0]])
            ds.attrs["_FillValue"] = np.array([np.nan])
            for key, v in vattrs.items():
                ds.attrs[key] = _nc_attr(v)
        for key, v in attrs.items():
            f.attrs[key] = _nc_attr(v)
    return buffer.getvalue()


def _records(info: dict) -> dict:
    """Typed records from the ``info`` attribute."""
    out = {"constraints": dict(info.get("constraint", {})), "declined": dict(info.get("declined", {}))}
    st = info.get("start")
    if st:
        out["start"] = HomotopyPath(st["steps"], [HomotopyStep(**p) for p in st["path"]], st["contact_lost_at"],
                                    st["iterations"], st.get("kind", "homotopy"))
    ms = info.get("multistart")
    if ms:
        out["multistart"] = MultistartRecord(ms["starts"], ms["seed"], ms["chosen"],
                                             [Minimum(**m) for m in ms["minima"]])
    return out


class _Variable:
    """What :func:`load_point` reads of a variable: its values and dimension names."""

    def __init__(self, values: np.ndarray, dims: tuple):
        self.values, self.dims = values, dims


class _H5Dataset(dict):
    """The variables of a netCDF-4 file read with h5py, with the file's global ``attrs``."""

    attrs: dict


def _attr(v):
    """An HDF5 attribute as xarray reads it from netCDF-4: one-element arrays as scalars, bytes as text."""
    if isinstance(v, bytes):
        return v.decode("utf-8")
    if isinstance(v, np.ndarray) and v.size == 1 and v.ndim == 1:
        return v[0].item() if hasattr(v[0], "item") else v[0]
    return v.item() if isinstance(v, np.generic) else v


def _read_h5(path: Path) -> "_H5Dataset | None":
    """The solution variables and attributes of `path` read with h5py, or None to read it with xarray.

    Why: opening a point file with xarray costs about 60 ms (most of it building the lazy
    variables), h5py reads the seven arrays in about 2 ms; a sweep's event location reads a
    stored point or trial per step.  Only files in the layout :func:`write_solution` writes
    (every variable one-dimensional on a named dimension scale) are read here; anything
    else, or any error, goes to xarray, which also words the error for a corrupt file.
    """
    try:
        import h5py
        with h5py.File(path, "r") as f:
            ds = _H5Dataset()
            ds.attrs = {k: _attr(v) for k, v in f.attrs.items() if not k.startswith("_")}
            for name in _ARRAYS:
                if name not in f:
                    continue
                v = f[name]
                if v.ndim != 1 or len(v.dims[0]) != 1:
                    return None
                dim = v.dims[0][0].name.lstrip("/")
                ds[name] = _Variable(np.asarray(v[()]), (dim,))
            return ds
    except Exception:  # not HDF5, or not our layout: xarray decides
        return None


def load_point(path: str | os.PathLike) -> tuple[Solution, dict]:
    """A :class:`Solution` from a ``solution.nc`` and the extra records of its ``info`` (e.g. a sweep row).

    Raises
    ------
    ValueError
        If the file is missing, unreadable, not a rodopt solution, or of a newer format.
    """
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"no solution file at {str(path)!r}")
    ds = _read_h5(path)
    if ds is None:
        import xarray as xr
        try:
            with xr.open_dataset(path, engine="h5netcdf") as ds:
                ds.load()
        except Exception as exc:  # corrupt or foreign file
            raise InputFileError(f"cannot read {str(path)!r} as netCDF: {exc}") from None
    version = ds.attrs.get("rodopt_format_version")
    if version is None or any(k not in ds for k in _ARRAYS):
        raise InputFileError(f"{str(path)!r} is not a rodopt solution file")

    def invalid(why: str) -> ValueError:
        return InputFileError(f"not a valid rodopt file: {str(path)!r}: {why}")

    try:
        version = int(version)
    except (TypeError, ValueError):
        raise invalid(f"format version {str(version)[:40]!r} is not an integer") from None
    if version > FORMAT_VERSION:
        versions = _json_attr(ds, "versions", "{}", invalid)
        raise InputFileError(f"{str(path)!r} was written by rodopt {versions.get('rodopt', '?')} "
                             f"(format {version}); this rodopt reads format ≤ {FORMAT_VERSION}")
    if version < 1:
        raise invalid(f"format version {version}; rodopt's formats start at 1 (this rodopt reads 1 to {FORMAT_VERSION})")
    missing = [a for a in _REQUIRED_ATTRS if a not in ds.attrs]
    if missing:
        raise invalid(f"attribute {missing[0]!r} is missing")
    info, config = _json_attr(ds, "info", "{}", invalid), _json_attr(ds, "config", None, invalid)
    versions = _json_attr(ds, "versions", None, invalid)
    kw = {k: np.asarray(ds[k].values) for k in _ARRAYS}
    why = _layout_problem(ds, kw, config)
    if why:
        raise invalid(why)
    try:
        # the path and the multipliers' kind were added in 0.2; an older file's follow from its method
        method = str(ds.attrs.get("method", "direct"))
        solve_path = SolvePath.of_file(ds.attrs.get("solve_path"), method)
        sol = Solution(**kw, energy=float(ds.attrs["energy"]), result=Result(ds.attrs["result"]),
                       status=str(ds.attrs["status"]), iterations=int(ds.attrs["iterations"]),
                       build_seconds=float(ds.attrs["build_seconds"]),
                       solve_seconds=float(ds.attrs["solve_seconds"]),
                       tol=float(ds.attrs["tol"]), per_turn=int(ds.attrs["per_turn"]),
                       config=config, versions=versions,
                       method=method, path=solve_path,
                       exact_multipliers=bool(int(ds.attrs.get("exact_multipliers", solve_path is SolvePath.CORRECTOR))),
                       **_records(info))
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise invalid(f"{type(exc).__name__}: {str(exc)[:200]}") from None
    extra = {k: v for k, v in info.items() if k not in ("constraint", "start", "multistart", "declined")}
    return sol, extra


#: Attributes every solution.nc has (format 1).
_REQUIRED_ATTRS = ("energy", "result", "status", "iterations", "build_seconds", "solve_seconds", "tol",
                   "per_turn", "config", "versions")


def _json_attr(ds, name: str, default, invalid):
    """The JSON attribute `name` of `ds` as a dict (`default` text if absent)."""
    try:
        value = json.loads(ds.attrs.get(name, default))
    except (TypeError, ValueError) as exc:
        raise invalid(f"attribute {name!r} is not JSON ({str(exc)[:80]})") from None
    if not isinstance(value, dict):
        raise invalid(f"attribute {name!r} is not a JSON object")
    return value


def _layout_problem(ds, kw: dict, config: dict) -> str | None:
    """What is inconsistent in the arrays of a solution file, or None.

    x strictly increasing from 0 to T; the node and window arrays on their dimensions;
    every window starting and ending on a node, all of one length (constraint.window).
    """
    for name, (dim, _, _) in _ARRAYS.items():
        if ds[name].dims != (dim,):
            return f"variable {name!r} has dimensions {ds[name].dims}, not ({dim!r},)"
    x, a, b = kw["x"].astype(float), kw["window_start"].astype(float), kw["window_end"].astype(float)
    if x.size < 2 or not np.all(np.isfinite(x)) or not np.all(np.diff(x) > 0):
        return "the nodes x are not a finite, strictly increasing sequence of at least two values"
    T = config.get("domain", {}).get("T") if isinstance(config.get("domain"), dict) else None
    scale = 1e-9 * max(1.0, float(abs(x[-1])))
    if x[0] != 0 or (isinstance(T, (int, float)) and abs(x[-1] - T) > scale):
        return f"the nodes run from {x[0]:g} to {x[-1]:g}, not from 0 to domain.T = {T}"
    if a.size:
        on = _on_nodes(a, x) & _on_nodes(b, x)
        if not np.all(on):
            k = int(np.flatnonzero(~on)[0])
            return f"window {k} [{a[k]:.17g}, {b[k]:.17g}] does not start and end on nodes"
        c = config.get("constraint", {})
        w = c.get("window", 1.0) if isinstance(c, dict) and config else float(np.median(b - a))
        bad = np.flatnonzero(np.abs(b - a - w) > scale)
        if bad.size:
            k = int(bad[0])
            return f"window {k} [{a[k]:.17g}, {b[k]:.17g}] has length {b[k] - a[k]:.17g}, not the window {w}"
    return _mesh_problem(x, a, config, scale, ds.attrs)


def _on_nodes(v: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Whether each value of `v` is one of the increasing nodes `x` exactly (np.isin without its sort)."""
    j = np.clip(np.searchsorted(x, v), 0, x.size - 1)
    return x[j] == v


def _lattice_of(attrs) -> tuple | str | None:
    """The (residues, counts) of a structure-fitted mesh stored in a file's attributes, None if it
    has none (a uniform mesh), or what is wrong with them."""
    kind = attrs.get("mesh_kind")
    if kind is None:
        return None
    if kind != "lattice":
        return f"attribute 'mesh_kind' is {str(kind)[:40]!r}; this rodopt knows 'lattice'"
    try:
        res = np.atleast_1d(np.asarray(attrs["mesh_lattice_residues"], float))
        counts = np.atleast_1d(np.asarray(attrs["mesh_lattice_counts"]))
    except KeyError as exc:
        return f"mesh_kind 'lattice' without the attribute {exc.args[0]!r}"
    except (TypeError, ValueError):
        return "attribute 'mesh_lattice_residues' is not an array of numbers"
    if res.ndim != 1 or not np.all(np.isfinite(res)):
        return "attribute 'mesh_lattice_residues' is not a finite one-dimensional array"
    if counts.ndim != 1 or counts.dtype.kind not in "iu" or not np.all(counts >= 1):
        return "attribute 'mesh_lattice_counts' is not an array of positive integers"
    return tuple(float(r) for r in res), tuple(int(m) for m in counts)


def _mesh_problem(x: np.ndarray, a: np.ndarray, config: dict, scale: float, attrs=None) -> str | None:
    """Whether nodes and windows are those of the mesh of the stored config (when it has one).

    The mesh is the uniform one of :func:`rodopt.mesh.make_mesh`, or, for a file whose
    attributes describe a structure-fitted mesh (``mesh_kind = 'lattice'``, the point of a
    continuation in T), the :func:`rodopt.mesh.lattice_mesh` through the stored residues with
    the stored counts.
    """
    from .mesh import lattice_mesh, make_mesh
    lattice = _lattice_of(attrs or {})
    if isinstance(lattice, str):
        return lattice
    dom, msh, con = config.get("domain"), config.get("mesh"), config.get("constraint") or {}
    if not (isinstance(dom, dict) and isinstance(msh, dict) and isinstance(con, dict)):
        return None                     # saved from a Problem: no config to compare with
    try:
        T, per_turn, window = float(dom["T"]), int(msh["per_turn"]), float(con.get("window", 1.0))
    except (KeyError, TypeError, ValueError):
        return "its config has no usable domain.T and mesh.per_turn"
    if not (T > 0 and per_turn >= 2 and window > 0 and 0.5 * T * per_turn <= x.size <= 2 * T * per_turn + 2):
        return f"its {x.size} nodes cannot be the mesh of its config (T = {T:g}, {per_turn} per turn)"
    if lattice is not None:
        if sum(lattice[1]) > 2 * per_turn * window + len(lattice[1]):
            return (f"its fitted-mesh attributes divide a turn into {sum(lattice[1])} cells, "
                    f"not about {per_turn} (mesh.per_turn)")
        try:
            mesh = lattice_mesh(T, per_turn, lattice[0], window, lattice[1])[0]
        except ValueError as exc:
            return f"its fitted-mesh attributes do not make a mesh at T = {T:g} ({exc})"
        if mesh.n != x.size or np.abs(mesh.x - x).max() > scale:
            return (f"its {x.size} nodes are not the structure-fitted mesh its attributes describe "
                    f"({mesh.n} nodes at T = {T:g}, {per_turn} per turn)")
    else:
        mesh = make_mesh(T, per_turn, window)
    if mesh.n != x.size or np.abs(mesh.x - x).max() > scale:
        return f"its {x.size} nodes are not the mesh of its config ({mesh.n} nodes at T = {T:g}, {per_turn} per turn)"
    expect = 0 if con.get("kind") == "none" else len(mesh.pairs)
    if a.size != expect:
        return f"it has {a.size} windows where the mesh of its config has {expect}"
    return None


def load(path: str | os.PathLike) -> Solution:
    """Read a ``solution.nc`` written by rodopt (:func:`write_solution`).

    Raises
    ------
    ValueError
        If the file is missing, unreadable, not a rodopt solution, or of a newer format.
    """
    return load_point(path)[0]


def write_results(out_dir: str | os.PathLike, sol: Solution, an: Analysis | None = None,
                  diagnostics: Diagnostics | None = None) -> None:
    """Write ``solution.nc`` and ``summary.json`` into `out_dir`, as a pair.

    Both are written to temporary names first and renamed only when both are complete,
    back to back with SIGINT and SIGTERM held, so an interrupted run leaves the folder's
    earlier files as they were (never a new solution beside an old summary).
    """
    from .solve import deferred
    out = Path(out_dir)
    names, tmps = ("solution.nc", "summary.json"), []
    target = out / names[0]
    try:
        out.mkdir(parents=True, exist_ok=True)
        for name in names:
            target = out / name
            fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=out)
            os.close(fd)
            tmps.append(Path(tmp))
        target = out / names[0]
        _write_bytes(tmps[0], _solution_bytes(sol, an))
        target = out / names[1]
        tmps[1].write_text(json.dumps(jsonable(summary(sol, an, diagnostics)), indent=2, allow_nan=False,
                                      ensure_ascii=False) + "\n", encoding="utf-8")
        with deferred():                    # an interrupt now waits for the second rename
            for tmp, name in zip(tmps, names):
                target = out / name
                os.chmod(tmp, 0o666 & ~_umask())
                os.replace(tmp, out / name)
    except OSError as exc:                  # a full disk, the file size limit: the earlier pair stays
        raise _write_fault(exc, target) from None
    finally:
        for tmp in tmps:
            if tmp.exists():
                tmp.unlink()


# ---------------------------------------------------------------------------
# sweep.csv and events.json
# ---------------------------------------------------------------------------

#: sweep.csv columns and their types (a column is never renamed; new ones are appended).
#: ``params`` is the JSON of the point's model.params; empty cells are None.
SWEEP_COLUMNS: dict[str, type] = {
    "id": str, "T": float, "params": str, "per_turn": int, "success": bool, "status": str, "energy": float,
    "case": str, "x0": float, "x1": float, "G": float, "P": int, "p": float, "atoms": int,
    "iterations": int, "seconds": float, "warm": bool,
    # added in 0.2: which method produced the point (direct, corrector, corrector→ipopt, …)
    # and the corrector's linear solves
    "path": str, "linear_solves": int,
}


def write_sweep_table(path: str | os.PathLike, rows: list[dict]) -> None:
    """Write the rows of a sweep as ``sweep.csv`` (columns :data:`SWEEP_COLUMNS`), atomically."""
    import csv
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=list(SWEEP_COLUMNS), extrasaction="ignore")
            w.writeheader()
            # one representation for a fresh row and one read back from its point file (a
            # missing p was 'nan' in the first and '' in the second): non-finite and None as ''
            w.writerows({k: _csv_cell(r.get(k)) for k in SWEEP_COLUMNS} for r in rows)


def _typed(kind: type, text: str):
    if text in ("", "None"):
        return None
    if kind is bool:
        if text not in ("True", "False"):
            raise ValueError(f"{text!r} is not True or False")
        return text == "True"
    if kind is int:
        return int(float(text))
    return kind(text)


def _typed_rows(path: Path, reader, columns: dict, what: str) -> list[dict]:
    """The rows of a csv.DictReader as typed values; InputFileError naming the file and the row
    when a row is short (a truncated file), long, or holds a value of the wrong type (edited)."""
    from .errors import InputFileError
    rows = []
    for n, r in enumerate(reader, start=2):
        if None in r or any(v is None for v in r.values()):
            raise InputFileError(f"{str(path)!r} is not a valid rodopt file: line {n} of the {what} has "
                                 f"{'more' if None in r else 'fewer'} fields than its header (a truncated or "
                                 f"edited file); a rerun of the command that wrote it rebuilds it")
        try:
            rows.append({k: _typed(columns[k], v) if k in columns else v for k, v in r.items()})
        except (TypeError, ValueError) as exc:
            raise InputFileError(f"{str(path)!r} is not a valid rodopt file: line {n} of the {what}: {exc}; a "
                                 f"rerun of the command that wrote it rebuilds it") from None
    return rows


def read_sweep_table(path: str | os.PathLike) -> list[dict]:
    """Read ``sweep.csv`` (a file or the sweep folder) into rows of typed values.

    Numbers are floats or ints, ``success`` and ``warm`` booleans, empty cells None;
    columns this rodopt does not know are kept as strings.

    Raises
    ------
    ValueError
        If the file is missing or its header lacks a column of :data:`SWEEP_COLUMNS`.
    """
    import csv
    path = Path(path)
    if path.is_dir():
        path = path / "sweep.csv"
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            missing = [c for c in SWEEP_COLUMNS if c not in (reader.fieldnames or [])]
            if missing:
                raise _invalid(path, f"a rodopt sweep table has the column {missing[0]!r}")
            return _typed_rows(path, reader, SWEEP_COLUMNS, "sweep table")
    except (OSError, UnicodeDecodeError) as exc:
        raise _unreadable(path, exc) from None


def write_events(path: str | os.PathLike, tolerance: float, events: list[dict]) -> None:
    """Write ``events.json``: ``{"tolerance": …, "events": [{event, T, T_low, T_high, before, after,
    params, per_turn, failed_trials}, …]}``, atomically."""
    write_json(path, {"tolerance": tolerance, "events": events})


def read_events(path: str | os.PathLike) -> list[dict]:
    """The events of ``events.json`` (a file or the sweep folder); [] when the sweep located none."""
    path = Path(path)
    if path.is_dir():
        path = path / "events.json"
    if not path.is_file():
        return []
    data = _read_json(path)
    events = data.get("events") if isinstance(data, dict) else None
    if not isinstance(events, list) or not all(isinstance(e, dict) and {"event", "T"} <= set(e) for e in events):
        raise _invalid(path, "rodopt events are an object whose 'events' is a list of objects with event and T")
    return list(events)


# ---------------------------------------------------------------------------
# continuation: branches.csv, special_points.json, continuation.json
# ---------------------------------------------------------------------------

#: Version of the continuation folder's layout (``schema_version`` of continuation.json).
CONTINUATION_VERSION = 1

#: branches.csv columns and their types (never renamed; new ones are appended).  One row per
#: point of every branch, in arclength order along each branch; empty cells are None.
BRANCH_COLUMNS: dict[str, type] = {
    "branch": int, "point": int, "param": float, "energy": float, "stable": bool, "morse_index": int,
    "case": str, "P": int, "x0": float, "x1": float, "G": float, "p": float, "atoms": int,
    "s": float, "face_index": int, "min_eig": float, "cone_min": float, "cone_exact": bool, "morse_exact": bool,
    "n_active": int, "n_weak": int, "contact_mass": float, "u_max_abs": float, "u_mid": float,
    "dparam_ds": float, "certified": bool, "kind": str, "special": int, "newton_iterations": int, "file": str,
    "tension": float,       # τ of a length or shortening constraint (empty without one)
    "u_l2": float,          # the L2 norm (∫₀ᵀ u² dx)^½ of the P1 interpolant, the bifurcation diagram's measure
}

#: The files of a continuation folder.
BRANCHES_FILE, SPECIAL_FILE, CONTINUATION_FILE, POINTS_DIR = ("branches.csv", "special_points.json",
                                                              "continuation.json", "points")

def point_file(branch: int, point: int) -> str:
    """The solution file of point `point` of branch `branch`, relative to the folder: ``points/<branch>_<point>.nc``."""
    return f"{POINTS_DIR}/{int(branch)}_{int(point)}.nc"


def _csv_cell(v):
    if v is None:
        return ""
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return repr(f) if math.isfinite(f) else ""
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    return v


def write_branches(path: str | os.PathLike, rows: list[dict]) -> None:
    """Write ``branches.csv`` (columns :data:`BRANCH_COLUMNS`; floats to full precision, non-finite
    as empty), atomically."""
    import csv
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=list(BRANCH_COLUMNS), extrasaction="ignore")
            w.writeheader()
            w.writerows({k: _csv_cell(r.get(k)) for k in BRANCH_COLUMNS} for r in rows)


def _folder_file(path: str | os.PathLike, name: str) -> Path:
    path = Path(path)
    return path / name if path.is_dir() else path


def read_branches(path: str | os.PathLike) -> list[dict]:
    """Read ``branches.csv`` (a file or the continuation folder) into rows of typed values.

    Numbers are floats or ints, ``stable``, ``certified``, ``cone_exact`` and ``morse_exact``
    booleans, empty cells None; columns this rodopt does not know are kept as strings.

    Raises
    ------
    ValueError
        If the file is missing or its header lacks a column of :data:`BRANCH_COLUMNS`.
    """
    import csv
    path = _folder_file(path, BRANCHES_FILE)
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            missing = [c for c in BRANCH_COLUMNS if c not in (reader.fieldnames or [])]
            if missing:
                raise _invalid(path, f"a rodopt branch table has the column {missing[0]!r}")
            return _typed_rows(path, reader, BRANCH_COLUMNS, "branch table")
    except (OSError, UnicodeDecodeError) as exc:
        raise _unreadable(path, exc) from None


def write_special_points(path: str | os.PathLike, points: list[dict]) -> None:
    """Write ``special_points.json``: a list of objects (:meth:`rodopt.continuation.SpecialPoint.to_dict`
    and ``file``), atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(jsonable(list(points)), indent=2, allow_nan=False, ensure_ascii=False) + "\n",
                       encoding="utf-8")


def _invalid(path: Path, why: str):
    """InputFileError (a ValueError): 'PATH is not a valid rodopt file: WHY'."""
    from .errors import InputFileError
    return InputFileError(f"{str(path)!r} is not a valid rodopt file: {why}")


def _unreadable(path: Path, exc: Exception):
    """A file that cannot be read: the operating system's refusal (EnvironmentFault, e.g. a
    permission), or InputFileError (a missing file, or bytes that are not text)."""
    from .errors import InputFileError, environment_fault
    if isinstance(exc, OSError) and not isinstance(exc, FileNotFoundError):
        fault = environment_fault(exc, path, "cannot read")
        if fault is not None:
            return fault
    why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
    return InputFileError(f"cannot read {str(path)!r}: {why}")


def _read_json(path: Path):
    """The JSON value of a file; a ValueError naming it (InputFileError) if it is unreadable or not JSON."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise _unreadable(path, exc) from None
    except ValueError as exc:
        raise _invalid(path, f"not JSON ({exc}): a truncated or edited file") from None


def _read_record(path: Path, version: int, what: str, required: tuple = ()) -> dict:
    """A versioned run record (``schema_version`` ≤ `version`, the `required` keys present)."""
    data = _read_json(path)
    if not isinstance(data, dict) or not isinstance(data.get("schema_version"), int) or \
            not set(required) <= set(data):
        raise _invalid(path, f"not a rodopt {what} (a JSON object with schema_version"
                       + (f" and {', '.join(required)}" if required else "") + ")")
    if data["schema_version"] > version:
        raise InputFileError(f"{str(path)!r} has layout {data['schema_version']}; this rodopt reads ≤ {version}")
    return data


def read_special_points(path: str | os.PathLike) -> list[dict]:
    """The special points of ``special_points.json`` (a file or the continuation folder).

    Raises
    ------
    ValueError
        If the file is missing, not JSON, or not a list of objects with ``type``, ``param`` and ``branch``.
    """
    path = _folder_file(path, SPECIAL_FILE)
    data = _read_json(path)
    if not isinstance(data, list) or not all(isinstance(d, dict) and {"type", "param", "branch"} <= set(d)
                                             for d in data):
        raise _invalid(path, "a rodopt special-point list is a list of objects with type, param, branch")
    return data


def write_continuation(path: str | os.PathLike, record: dict) -> None:
    """Write ``continuation.json`` (the run's record; ``schema_version`` added), atomically."""
    write_json(path, {"schema_version": CONTINUATION_VERSION, **record})


def read_continuation(path: str | os.PathLike) -> dict:
    """The record of ``continuation.json`` (a file or the continuation folder).

    Raises
    ------
    ValueError
        If the file is missing, not a JSON object, or of a newer layout than this rodopt reads.
    """
    return _read_record(_folder_file(path, CONTINUATION_FILE), CONTINUATION_VERSION, "continuation record")


def is_continuation_dir(path: str | os.PathLike) -> bool:
    """Whether `path` is a folder holding a continuation's ``branches.csv``."""
    path = Path(path)
    return path.is_dir() and (path / BRANCHES_FILE).is_file()


#: The progress of an unfinished continuation: ``progress/journal.json`` (the run key, the start
#: solve), ``progress/start.npz`` (the start solution's u and force) and one folder per half of a
#: branch (``0+``, ``0-``, ``s<k>+``, ``s<k>-``: the start's halves and those switched onto at
#: special point k) holding ``<n>.npz`` per accepted point and ``end.json`` once the half ended.
#: Removed when the run has written its files.
PROGRESS_DIR, PROGRESS_FILE = "progress", "journal.json"
#: Version of the progress folder's layout (``schema_version`` of journal.json).
PROGRESS_VERSION = 1


def write_progress(path: str | os.PathLike, record: dict) -> None:
    """Write ``progress/journal.json`` (``schema_version`` added), atomically."""
    write_json(path, {"schema_version": PROGRESS_VERSION, **record})


def read_progress(path: str | os.PathLike) -> dict:
    """The record of ``progress/journal.json`` (the file, or the progress folder).

    Raises
    ------
    ValueError
        If the file is missing, not a JSON object with ``run_key``, or of a newer layout.
    """
    return _read_record(_folder_file(path, PROGRESS_FILE), PROGRESS_VERSION, "continuation progress record",
                        ("run_key",))


def _plain(v):
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(f"{type(v).__name__} is not JSON serializable")


def write_arrays(path: str | os.PathLike, meta: dict, arrays: dict) -> None:
    """Write an ``.npz`` of `arrays` and `meta` (a JSON object, stored as the array ``meta``), atomically.

    The JSON keeps non-finite floats (``Infinity``): these files restore numbers exactly, they are
    not an interface for other tools.  No object arrays: :func:`read_arrays` reads without pickle.
    """
    text = json.dumps(meta, default=_plain, allow_nan=True, ensure_ascii=False)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:          # a file object: np.savez would append .npz to the name
            np.savez(fh, meta=np.array(text), **{k: np.asarray(v) for k, v in arrays.items()})


def read_arrays(path: str | os.PathLike) -> tuple[dict, dict]:
    """(meta, arrays) of a file written by :func:`write_arrays`.

    Raises
    ------
    ValueError
        If the file is missing, truncated or not such a file.
    """
    import zipfile
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        meta = json.loads(str(arrays.pop("meta")[()]))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise InputFileError(f"cannot read {str(path)!r}: {exc}") from None
    if not isinstance(meta, dict):
        raise InputFileError(f"{str(path)!r}: its meta is not a JSON object")
    return meta, arrays


class ProgressFolder:
    """The files of a continuation's progress folder, for :func:`rodopt.continuation.follow_branch`'s
    `journal` (which decides what goes into them): per half of a branch a subfolder `half` with
    ``<n>.npz`` (:func:`write_arrays`) for its n-th point and ``end.json``, every file atomic.

    Parameters
    ----------
    folder : path
        ``DIR/progress`` for ``rodopt continue``; created on the first write.
    """

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)

    def __repr__(self) -> str:
        return f"ProgressFolder({str(self.folder)!r})"

    def _point(self, half: str, n: int) -> Path:
        return self.folder / half / f"{int(n):06d}.npz"

    def points(self, half: str) -> int:
        """How many point files of `half` there are in a row from 0 (not read)."""
        n = 0
        while self._point(half, n).is_file():
            n += 1
        return n

    def read_point(self, half: str, n: int) -> tuple[dict, dict]:
        """(meta, arrays) of point n of `half`; ValueError when missing or unreadable."""
        return read_arrays(self._point(half, n))

    def write_point(self, half: str, n: int, meta: dict, arrays: dict) -> None:
        write_arrays(self._point(half, n), meta, arrays)

    def truncate(self, half: str, n: int) -> None:
        """Remove the point files of `half` from n on (and any other ``.npz`` there)."""
        folder = self.folder / half
        for f in folder.glob("*.npz") if folder.is_dir() else []:
            if not f.stem.isdigit() or int(f.stem) >= n:
                f.unlink(missing_ok=True)

    def read_end(self, half: str) -> dict | None:
        """The record of ``end.json`` of `half`, or None (none, or unreadable)."""
        try:
            data = _read_json(self.folder / half / "end.json")
        except ValueError:
            return None
        return data if isinstance(data, dict) else None

    def write_end(self, half: str, record: dict) -> None:
        write_json(self.folder / half / "end.json", record)

    def remove_end(self, half: str) -> None:
        (self.folder / half / "end.json").unlink(missing_ok=True)

    def ended(self, half: str) -> bool:
        return (self.folder / half / "end.json").is_file()


# ---------------------------------------------------------------------------
# two-parameter continuation: curve.csv, curve.json
# ---------------------------------------------------------------------------

#: Version of the curve folder's layout (``schema_version`` of curve.json).
CURVE_VERSION = 1

#: The files of a curve folder (``rodopt continue --event``).
CURVE_FILE, CURVE_RECORD_FILE = "curve.csv", "curve.json"

#: curve.csv's columns after the two keys' (KEY2, then KEY).
CURVE_VALUE_COLUMNS = ("error", "energy")


def write_curve_table(path: str | os.PathLike, table: dict) -> None:
    """Write ``curve.csv``: the columns of :meth:`rodopt.twoparam.EventCurve.table` in its order
    (KEY2, KEY, ``error``, ``energy``, then any further columns of the curve), one row per curve
    point in arclength order; floats to full precision, non-finite as empty; atomically."""
    import csv
    cols = list(table)
    if len(cols) < 4 or tuple(cols[2:4]) != CURVE_VALUE_COLUMNS:
        raise ValueError(f"curve table: expected the columns KEY2, KEY, error, energy, got {cols}")
    n = {len(np.asarray(v)) for v in table.values()}
    if len(n) != 1:
        raise ValueError("curve table: the columns differ in length")
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(cols)
            for row in zip(*(np.asarray(table[c], float) for c in cols)):
                w.writerow([_csv_cell(v) for v in row])


def read_curve_table(path: str | os.PathLike) -> dict:
    """``curve.csv`` (a file or the curve folder) as columns: {KEY2: array, KEY: array, ``'error'``,
    ``'energy'``, and any further columns (a fitted curve's ``x0``, ``T_coarse``, …)}.

    Raises
    ------
    ValueError
        If the file is missing or not a curve table (KEY2, KEY, ``error``, ``energy`` first).
    """
    import csv
    path = _folder_file(path, CURVE_FILE)
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as exc:
        raise _unreadable(path, exc) from None
    if not rows or len(rows[0]) < 4 or tuple(rows[0][2:4]) != CURVE_VALUE_COLUMNS or rows[0][0] == rows[0][1]:
        raise _invalid(path, "a rodopt curve table has the columns KEY2, KEY, error, energy")
    short = [n for n, r in enumerate(rows[1:], start=2) if len(r) != len(rows[0])]
    if short:
        raise _invalid(path, f"line {short[0]} of the curve table has {len(rows[short[0] - 1])} fields, its header "
                             f"{len(rows[0])} (a truncated or edited file)")
    try:
        data = np.array([[float(v) if v != "" else np.nan for v in r] for r in rows[1:]],
                        float).reshape(-1, len(rows[0]))
    except ValueError as exc:
        raise _invalid(path, f"not a number in the curve table ({exc})") from None
    return {c: data[:, i].copy() for i, c in enumerate(rows[0])}


def write_curve_record(path: str | os.PathLike, record: dict) -> None:
    """Write ``curve.json`` (the run's record; ``schema_version`` added), atomically."""
    write_json(path, {"schema_version": CURVE_VERSION, **record})


def read_curve_record(path: str | os.PathLike) -> dict:
    """The record of ``curve.json`` (a file or the curve folder).

    Raises
    ------
    ValueError
        If the file is missing, not a JSON object, or of a newer layout than this rodopt reads.
    """
    return _read_record(_folder_file(path, CURVE_RECORD_FILE), CURVE_VERSION, "curve record", ("key2",))


def read_curve(path: str | os.PathLike):
    """The curve of a folder written by ``rodopt continue --event`` as an
    :class:`~rodopt.twoparam.EventCurve` (``curve.csv`` and ``curve.json``; the solutions are
    not stored: ``u`` has no columns).

    Raises
    ------
    ValueError
        If a file is missing or unreadable, or the table's columns do not match the record's keys.
    """
    path = Path(path)
    folder = path if path.is_dir() else path.parent
    table = read_curve_table(folder)
    rec = read_curve_record(folder)
    key, key2 = rec.get("key"), rec.get("key2")
    if list(table)[:2] != [key2, key]:
        raise InputFileError(f"{str(folder / CURVE_FILE)!r}: columns {list(table)[:2]} do not match curve.json's keys "
                         f"[{key2!r}, {key!r}]")
    s = rec.get("summary", {})
    n = table[key].size
    cost = np.asarray(s.get("cost", [0] * n), int)
    windows = np.asarray(s.get("windows", [-1] * n), int)
    if cost.size != n:
        cost = np.zeros(n, int)
    if windows.size != n:
        windows = np.full(n, -1, int)
    return EventCurve(kind=str(s.get("kind", rec.get("event", ""))), key=key, key2=key2, mu=table[key2],
                      lam=table[key], error=table["error"], energy=table["energy"],
                      tolerance=float(s.get("tolerance", np.nan)), method=str(s.get("method", "")), cost=cost,
                      windows=windows, u=np.zeros((n, 0)), start=int(s.get("start", 0)),
                      ends=tuple(s.get("ends", ("", ""))), detail=str(s.get("detail", "")),
                      seconds=float(s.get("curve_seconds", 0.0)),
                      extra={c: v for c, v in list(table.items())[4:]})


def is_curve_dir(path: str | os.PathLike) -> bool:
    """Whether `path` is a folder holding a two-parameter continuation's ``curve.csv``."""
    path = Path(path)
    return path.is_dir() and (path / CURVE_FILE).is_file()
