"""Sweeps over T (and model parameters, resolution): chains, continuation, stored points, resume.

A sweep expands into *points* (one resolved config each).  Points that differ only
in T form a *chain*, solved in increasing T; each solve starts from the previous
solution of its chain mapped onto the new mesh (boundary layers kept at the ends),
and a failed warm start is retried cold.  Every point is stored as
``points/<id>.nc`` (id = hash of the canonical point config and the rodopt
version), written atomically, so re-running the same sweep skips what is done and
a killed run resumes with every point exactly once.  ``sweep.csv`` has one row per
point.  Chains run in a pool of worker processes, one thread each.

Events (a change of the contact case, of P or of the number of atoms, a failed
solve) between consecutive points are located by bisection in T with cold solves.

Chains run in local worker processes or, given a scheduler address, on an existing
dask.distributed cluster.  Not yet here: jumps in x0 or energy as events.
"""

from __future__ import annotations

import copy
import csv
import hashlib
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from itertools import product
from pathlib import Path

import numpy as np

from ._version import __version__
from .analysis import write_solution_nc
from .config import Config, ConfigError
from .io import atomic_path
from .solution import load

__all__ = ["SweepPoint", "expand", "run_sweep", "COLUMNS"]

#: sweep.csv columns
COLUMNS = ["id", "T", "params", "per_turn", "success", "status", "energy", "case", "x0", "x1", "G", "P",
           "p", "atoms", "iterations", "seconds", "warm"]

#: Events are located by bisection in T to this width.
EVENT_TOL = 1e-3


@dataclass(frozen=True)
class SweepPoint:
    """One point of a sweep: its id, chain key and resolved configuration (a plain dict)."""

    id: str
    chain: str
    T: float
    config: dict


def _T_values(spec) -> list[float]:
    if isinstance(spec, dict):
        try:
            start, stop, step = float(spec["start"]), float(spec["stop"]), float(spec["step"])
        except (KeyError, TypeError, ValueError):
            raise ConfigError(f"sweep.T: expected a list or {{start, stop, step}}, got {spec!r}") from None
        if not step > 0 or stop < start:
            raise ConfigError(f"sweep.T: need step > 0 and stop ≥ start, got {spec!r}")
        n = int(np.floor((stop - start) / step + 1e-9)) + 1
        return [round(start + k * step, 12) for k in range(n)]
    if isinstance(spec, (list, tuple)) and spec:
        return [float(t) for t in spec]
    raise ConfigError(f"sweep.T: expected a non-empty list or {{start, stop, step}}, got {spec!r}")


def _point_id(cfg: dict) -> str:
    canon = json.dumps({"config": cfg, "rodopt": __version__}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canon.encode()).hexdigest()[:16]


def expand(data: dict) -> list[SweepPoint]:
    """Expand a config dict with a ``sweep`` section into validated points.

    ``sweep.T``: a list or ``{start, stop, step}``; ``sweep.params``: ``{name: [values]}``
    (grid over ``model.params``); ``sweep.per_turn``: a list.  Every point is validated
    as an ordinary config, so a bad value is reported before anything runs.
    """
    data = copy.deepcopy(data)
    spec = data.pop("sweep", None)
    if not isinstance(spec, dict) or "T" not in spec:
        raise ConfigError("sweep: a sweep config needs a 'sweep' section with at least 'T'")
    unknown = set(spec) - {"T", "params", "per_turn"}
    if unknown:
        raise ConfigError(f"sweep.{sorted(unknown)[0]}: unknown key; valid keys: T, params, per_turn")
    Ts = _T_values(spec["T"])
    grid = spec.get("params") or {}
    if not isinstance(grid, dict) or not all(isinstance(v, list) and v for v in grid.values()):
        raise ConfigError(f"sweep.params: expected {{name: [values, ...]}}, got {grid!r}")
    per_turns = spec.get("per_turn") or [data.get("mesh", {}).get("per_turn", 100)]
    names = sorted(grid)
    points = []
    for combo in product(*(grid[n] for n in names)):
        for pt in per_turns:
            base = copy.deepcopy(data)
            base.setdefault("model", {}).setdefault("params", {}).update(dict(zip(names, combo)))
            base.setdefault("mesh", {})["per_turn"] = pt
            base.setdefault("domain", {})["T"] = Ts[0]
            chain = _point_id(base)
            for T in Ts:
                d = copy.deepcopy(base)
                d["domain"]["T"] = T
                d.setdefault("output", {})["dir"] = None
                cfg = Config.from_dict(d).to_dict()
                points.append(SweepPoint(_point_id(cfg), chain, T, cfg))
    return points


def _map_guess(prev, x: np.ndarray, T: float) -> np.ndarray:
    """Previous solution onto a new mesh, each half measured from its own end (keeps the layers)."""
    Tp = prev.T
    left = np.interp(np.minimum(x, 0.5 * Tp), prev.x, prev.u)
    right = np.interp(Tp - (T - np.maximum(x, T - 0.5 * Tp)), prev.x, prev.u)
    return np.where(x <= 0.5 * T, left, right)


def _row(pt: SweepPoint, sol, an, seconds: float, warm: bool) -> dict:
    c = an.summary()["contact"] if an is not None else {}
    return {"id": pt.id, "T": pt.T, "params": json.dumps(pt.config["model"]["params"], sort_keys=True),
            "per_turn": pt.config["mesh"]["per_turn"], "success": sol.success, "status": sol.status,
            "energy": sol.energy, "case": c.get("case", "none") if sol.success else "failed",
            "x0": c.get("x0"), "x1": c.get("x1"), "G": c.get("G"), "P": c.get("P"),
            "p": c.get("p"), "atoms": len(c.get("atoms", [])), "iterations": sol.iterations,
            "seconds": round(seconds, 4), "warm": warm}


def _stored(pt: SweepPoint, path: Path):
    """(row, solution) of a finished point, or None if its file is unreadable or foreign (recompute)."""
    import xarray as xr
    try:
        sol = load(path)                              # a complete rodopt solution file
        with xr.open_dataset(path, engine="h5netcdf") as ds:
            row = json.loads(ds.attrs.get("sweep_row", "{}"))
    except (ValueError, OSError):
        return None
    return (row, sol) if row.get("id") == pt.id else None


def _classify(cfg: dict):
    """(case, P, number of atoms) of a cold solve of `cfg`: what an event changes."""
    from .api import _solve_config, check
    problem, sol = _solve_config(Config.from_dict(cfg))
    if not sol.success:
        return ("failed", None, None)
    c = check(sol, problem).summary()["contact"]
    return (c["case"], c["P"], len(c["atoms"]))


def _key(row: dict):
    return (row["case"], row["P"], row["atoms"]) if row["success"] else ("failed", None, None)


_EVENT_NAMES = {("none", "point"): "onset of contact", ("point", "none"): "contact lost",
                ("point", "interval"): "single point → interval", ("interval", "point"): "interval → single point"}


def find_events(rows: list[dict], points: list[SweepPoint], tol: float = EVENT_TOL) -> list[dict]:
    """Changes of (case, P, atoms) between consecutive points of a chain, bisected in T to `tol`."""
    by_T = {p.T: p for p in points}
    rows = sorted(rows, key=lambda r: r["T"])
    events = []
    for a, b in zip(rows, rows[1:]):
        ka, kb = _key(a), _key(b)
        if ka == kb:
            continue
        lo, hi, klo, khi = a["T"], b["T"], ka, kb
        base = by_T[a["T"]].config
        while hi - lo > tol:
            mid = 0.5 * (lo + hi)
            cfg = {**base, "domain": {**base["domain"], "T": mid}}
            km = _classify(cfg)
            if km == klo:
                lo = mid
            else:
                hi, khi = mid, km
        kind = _EVENT_NAMES.get((klo[0], khi[0]))
        if kind is None:
            kind = "solve failed" if "failed" in (klo[0], khi[0]) else \
                f"number of atoms {klo[2]} → {khi[2]}" + (f" (P {klo[1]} → {khi[1]})" if klo[1] != khi[1] else "")
        events.append({"event": kind, "T_low": lo, "T_high": hi, "T": 0.5 * (lo + hi),
                       "before": list(klo), "after": list(khi), "params": a["params"], "per_turn": a["per_turn"]})
    return events


def run_chain(points: list[SweepPoint], out_dir: str, warm: bool = True,
              events: bool = False) -> tuple[list[dict], list[dict]]:
    """Solve one chain in order of T (in this process); return its rows and (optionally) events."""
    from .api import _solve_config, check
    from .solve import SolverOptions, solve_problem
    out = Path(out_dir) / "points"
    out.mkdir(parents=True, exist_ok=True)
    rows, prev = [], None
    for pt in sorted(points, key=lambda p: p.T):
        path = out / f"{pt.id}.nc"
        if path.exists():
            done = _stored(pt, path)
            if done is not None:
                rows.append(done[0])
                prev = done[1]
                continue
        cfg = Config.from_dict(pt.config)
        t0 = time.perf_counter()
        used_warm = False
        if warm and prev is not None and prev.success and cfg.solver.method == "direct":
            from .api import build_problem, versions
            problem, opts = build_problem(cfg)
            guess = _map_guess(prev, problem.mesh.x, pt.T)
            sol = solve_problem(problem, SolverOptions(opts.tol, opts.max_iter, guess, opts.ipopt),
                                config=cfg.to_dict(), versions=versions())
            used_warm = sol.success
            if not sol.success:                      # cold restart
                problem, sol = _solve_config(cfg)
        else:
            problem, sol = _solve_config(cfg)
        an = check(sol, problem) if sol.success else None
        row = _row(pt, sol, an, time.perf_counter() - t0, used_warm)
        write_solution_nc(path, sol, an, {"sweep_row": json.dumps(row)})
        rows.append(row)
        prev = sol
    return rows, (find_events(rows, points) if events else [])



class _Progress:
    """A tqdm bar on a terminal (points, failures, ETA); plain lines otherwise."""

    def __init__(self, total: int, log):
        import sys
        self.log, self.done, self.failed = log, 0, 0
        self.bar = None
        if log is print and sys.stderr.isatty():
            from tqdm import tqdm
            self.bar = tqdm(total=total, unit="point", desc="sweep")

    def update(self, rows: list[dict], total: int) -> None:
        self.done += len(rows)
        self.failed += sum(not r["success"] for r in rows)
        if self.bar is not None:
            self.bar.update(len(rows))
            self.bar.set_postfix(failed=self.failed)
        else:
            self.log(f"{self.done}/{total} points done, {self.failed} failed")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _run_dask(address: str, chains, out: Path, warm: bool, events: bool, progress, total: int):
    """The same chains on an existing dask.distributed cluster (workers import rodopt themselves)."""
    from distributed import Client, as_completed as dask_completed
    rows, evs = [], []
    with Client(address) as client:
        futs = [client.submit(run_chain, ch, str(out), warm, events, pure=False) for ch in chains]
        for f in dask_completed(futs):
            r, e = f.result()
            rows, evs = rows + r, evs + e
            progress.update(r, total)
    return rows, evs


def _costliest_first(chains: dict) -> list[list[SweepPoint]]:
    """Chains by estimated cost (Σ T · per_turn, the node count), largest first."""
    def cost(ch):
        return sum(p.T * p.config["mesh"]["per_turn"] for p in ch)
    return sorted(chains.values(), key=cost, reverse=True)


def run_sweep(data: dict, out_dir: str | Path, workers: int = 1, warm: bool = True,
              log=print, events: bool = True, scheduler: str | None = None) -> list[dict]:
    """Run (or resume) a sweep; write ``points/*.nc`` and ``sweep.csv``; return the rows by T.

    Parameters
    ----------
    data : dict
        A config dict with a ``sweep`` section.
    out_dir : path
    workers : int
        Worker processes; chains are distributed over them (one thread each).
    warm : bool
        Continuation along each chain (False: every point cold).
    events : bool
        Locate changes of the contact structure between consecutive points by bisection in
        T (cold solves, to EVENT_TOL) and write ``events.json``.
    scheduler : str, optional
        Address of a dask.distributed scheduler (``tcp://host:port``); `workers` is then unused.
    """
    points = expand(data)
    chains: dict[str, list[SweepPoint]] = {}
    for pt in points:
        chains.setdefault(pt.chain, []).append(pt)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n_par = workers if not scheduler else max(workers, 2 * len(chains))
    if len(chains) < n_par:
        # fewer chains than workers: cut each chain into contiguous segments in T, each
        # continued on its own (an event between two segments is then not bisected).  Four
        # segments per worker, handed out costliest first, balance the load: the cost of a
        # point grows with T (measured: two halves of T = 3 … 40 gave 1.42× on 2 workers).
        pieces = -(-4 * n_par // len(chains))
        chains = {f"{k}/{i}": seg for k, ch in chains.items()
                  for i, seg in enumerate(np.array_split(np.array(sorted(ch, key=lambda p: p.T), dtype=object),
                                                         min(pieces, len(ch))))}
        chains = {k: list(v) for k, v in chains.items() if len(v)}
    rows: list[dict] = []
    evs: list[dict] = []
    progress = _Progress(len(points), log)
    if scheduler:
        rows, evs = _run_dask(scheduler, _costliest_first(chains), out, warm, events, progress, len(points))
    elif workers <= 1:
        for ch in chains.values():
            r, e = run_chain(ch, str(out), warm, events)
            rows, evs = rows + r, evs + e
            progress.update(r, len(points))
    else:
        # One thread per worker: MUMPS and OpenBLAS would otherwise spin on both cores.
        env = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
        os.environ.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
        try:
            import multiprocessing as mp
            with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
                futs = [pool.submit(run_chain, ch, str(out), warm, events) for ch in _costliest_first(chains)]
                for f in as_completed(futs):
                    r, e = f.result()
                    rows, evs = rows + r, evs + e
                    progress.update(r, len(points))
        finally:
            for k, v in env.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
    progress.close()
    rows.sort(key=lambda r: (r["params"], r["per_turn"], r["T"]))
    with atomic_path(out / "sweep.csv") as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=COLUMNS)
            w.writeheader()
            w.writerows(rows)
    if events:
        from .io import write_json
        evs.sort(key=lambda e: (e["params"], e["per_turn"], e["T"]))
        write_json(out / "events.json", {"tolerance": EVENT_TOL, "events": evs})
        for e in evs:
            log(f"event: {e['event']} at T = {e['T']:.4f} (between {e['T_low']:.4f} and {e['T_high']:.4f})")
    failed = sum(not r["success"] for r in rows)
    log(f"sweep: {len(rows)} points, {failed} failed, "
        f"{sum(r['iterations'] for r in rows)} IPOPT iterations; wrote {out / 'sweep.csv'}")
    return rows
