"""Sweeps over T (and model parameters, resolution): chains, continuation, stored points, resume.

A sweep expands into *points* (one resolved config each).  Points that differ only
in T form a *chain*, solved in increasing T; each solve starts from the previous
solution of its chain mapped onto the new mesh (boundary layers kept at the ends),
and a failed warm start is retried cold.  Every point is stored as
``points/<id>.nc`` (id = hash of the canonical point config and the rodopt
version), written atomically, so re-running the same sweep skips what is done and
a killed run resumes with every point exactly once.  ``sweep.csv`` has one row per
point.  Chains run in a pool of worker processes, one thread each.

Events between consecutive points of a chain, once all points are done: a change
of the contact case, of P or of the number of atoms, or a failed solve, and a jump
of the energy or of x0 with the structure unchanged (a switch of the continuation to
another local minimizer); each is bisected in T with trial solves continued from the
left end of its bracket.  Written to ``events.json``.

Chains and event bisections run in local worker processes or, given a scheduler
address, on an existing dask.distributed cluster.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass, replace
from itertools import product
from pathlib import Path

import numpy as np

from ._version import __version__
from .analysis import measure
from .api import analyze
from .build import build, check_memory, convex
from .config import Config, ConfigError
from .io import SWEEP_COLUMNS, analysis_summary, load, load_point, write_events, write_solution, write_sweep_table
from .methods import Warm

__all__ = ["SweepPoint", "expand", "run_sweep", "COLUMNS"]

#: sweep.csv columns (rodopt.io owns the file)
COLUMNS = list(SWEEP_COLUMNS)

#: Events are located by bisection in T to this width.
EVENT_TOL = 1e-3


@dataclass(frozen=True)
class SweepPoint:
    """One point of a sweep: its id, chain key and validated configuration.

    ``config`` is the canonical dict the id is the hash of; ``cfg`` the same, validated
    once when the sweep was expanded.
    """

    id: str
    chain: str
    T: float
    cfg: Config

    @property
    def config(self) -> dict:
        return self.cfg.to_dict()


#: A sweep of more points than this is refused before anything runs (a step typed
#: 1e-9 for 1e-1 would otherwise validate 10¹⁰ configs).
MAX_POINTS = 20_000


def _T_values(spec) -> list[float]:
    if isinstance(spec, dict):
        try:
            start, stop, step = float(spec["start"]), float(spec["stop"]), float(spec["step"])
        except (KeyError, TypeError, ValueError):
            raise ConfigError(f"sweep.T: expected a list or {{start, stop, step}}, got {spec!r}") from None
        if not all(np.isfinite([start, stop, step])) or not step > 0 or stop < start:
            raise ConfigError(f"sweep.T: need finite values with step > 0 and stop ≥ start, got {spec!r}")
        n = int(np.floor((stop - start) / step + 1e-9)) + 1
        if n > MAX_POINTS:
            raise ConfigError(f"sweep.T: {{start: {start:g}, stop: {stop:g}, step: {step:g}}} is {n:.3g} "
                              f"values, more than {MAX_POINTS}; use a larger step")
        return [round(start + k * step, 12) for k in range(n)]
    if isinstance(spec, (list, tuple)) and spec:
        try:
            return [float(t) for t in spec]
        except (TypeError, ValueError):
            raise ConfigError(f"sweep.T: expected numbers, got {list(spec)!r}") from None
    raise ConfigError(f"sweep.T: expected a non-empty list or {{start, stop, step}}, got {spec!r}")


def _point_id(cfg: dict) -> str:
    canon = json.dumps({"config": cfg, "rodopt": __version__}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canon.encode()).hexdigest()[:16]


def _section(d: dict, key: str, prefix: str = "") -> dict:
    """d[key] as a dict (created if missing); a non-mapping there is a config error."""
    sec = d.setdefault(key, {})
    if sec is None:
        sec = d[key] = {}
    if not isinstance(sec, dict):
        raise ConfigError(f"{prefix}{key}: expected a mapping, got {sec!r}")
    return sec


def expand(data: dict) -> list[SweepPoint]:
    """Expand a config dict with a ``sweep`` section into validated points.

    ``sweep.T``: a list or ``{start, stop, step}``; ``sweep.params``: ``{name: [values]}``
    (grid over ``model.params``); ``sweep.per_turn``: a list.  Every point is validated
    as an ordinary config, so a bad value is reported before anything runs.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"config: expected a mapping of sections, got {type(data).__name__}")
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
    per_turns = spec.get("per_turn") or [_section(data, "mesh").get("per_turn", 100)]
    if not isinstance(per_turns, list):
        raise ConfigError(f"sweep.per_turn: expected a list of integers, got {per_turns!r}")
    names = sorted(grid)
    total = len(Ts) * len(per_turns) * int(np.prod([len(v) for v in grid.values()]))
    if total > MAX_POINTS:
        raise ConfigError(f"sweep: {total} points (T × params × per_turn), more than {MAX_POINTS}")
    points = []
    for combo in product(*(grid[n] for n in names)):
        for pt in per_turns:
            base = copy.deepcopy(data)
            _section(_section(base, "model"), "params", "model.").update(dict(zip(names, combo)))
            _section(base, "mesh")["per_turn"] = pt
            cfgs = []
            for T in Ts:
                d = copy.deepcopy(base)
                _section(d, "domain")["T"] = T
                _section(d, "output")["dir"] = None
                cfgs.append(Config.from_dict(d))
            chain = _point_id(cfgs[0].to_dict())   # named after its first point: a validated, canonical dict
            points += [SweepPoint(_point_id(c.to_dict()), chain, T, c) for T, c in zip(Ts, cfgs)]
    big = max(points, key=lambda p: p.T * p.cfg.mesh.per_turn)
    check_memory(big.T, big.cfg.mesh.per_turn)      # the largest point, before any runs
    return points


def _map_guess(prev, x: np.ndarray, T: float) -> np.ndarray:
    """Previous solution onto a new mesh, each half measured from its own end (keeps the layers)."""
    Tp = prev.T
    left = np.interp(np.minimum(x, 0.5 * Tp), prev.x, prev.u)
    right = np.interp(Tp - (T - np.maximum(x, T - 0.5 * Tp)), prev.x, prev.u)
    return np.where(x <= 0.5 * T, left, right)


def _solve_point(cfg: Config, prev, warm: bool):
    """Solve one point: warm from `prev` (a Solution on another T) when possible, else cold.

    Returns (problem, solution, warm_used); a failed warm start is retried with the
    configured method.
    """
    from ._version import versions
    setup = build(cfg)
    problem, options = setup.problem, setup.options
    if warm and prev is not None and prev.success and cfg.solver.method == "direct":
        sol = Warm(_map_guess(prev, problem.mesh.x, cfg.domain.T)).solve(problem, options)
        if sol.success:
            return problem, replace(sol, config=cfg.to_dict(), versions=versions()), True
    sol = setup.method.solve(problem, options)
    return problem, replace(sol, config=cfg.to_dict(), versions=versions()), False


def _row(pt: SweepPoint, sol, an, seconds: float, warm: bool) -> dict:
    c = analysis_summary(an)["contact"] if an is not None else {}
    return {"id": pt.id, "T": pt.T, "params": json.dumps(pt.cfg.model.params, sort_keys=True),
            "per_turn": pt.cfg.mesh.per_turn, "success": sol.success, "status": sol.status,
            "energy": sol.energy, "case": c.get("case", "none") if sol.success else "failed",
            "x0": c.get("x0"), "x1": c.get("x1"), "G": c.get("G"), "P": c.get("P"),
            "p": c.get("p"), "atoms": len(c.get("atoms", [])), "iterations": sol.iterations,
            "seconds": round(seconds, 4), "warm": warm}


def _stored(pt: SweepPoint, path: Path):
    """(row, solution) of a finished point, or None if its file is unreadable or foreign (recompute)."""
    try:
        sol, extra = load_point(path)                 # a complete rodopt solution file, read once
    except (ValueError, OSError):
        return None
    row = extra.get("sweep_row", {})
    return (row, sol) if row.get("id") == pt.id else None


def run_chain(points: list[SweepPoint], out_dir: str, warm: bool = True, on_point=None) -> list[dict]:
    """Solve one chain in order of T (in this process), store each point, return the rows.

    `on_point(row)`, if given, is called after each point (progress of a serial sweep).
    """
    out = Path(out_dir) / "points"
    out.mkdir(parents=True, exist_ok=True)
    rows, prev = [], None
    for pt in sorted(points, key=lambda p: p.T):
        path = out / f"{pt.id}.nc"
        done = _stored(pt, path) if path.exists() else None
        if done is not None:
            rows.append(done[0])
            prev = done[1]
            if on_point:
                on_point(done[0])
            continue
        t0 = time.perf_counter()
        problem, sol, used_warm = _solve_point(pt.cfg, prev, warm)
        an = analyze(sol, problem) if sol.success else None
        row = _row(pt, sol, an, time.perf_counter() - t0, used_warm)
        write_solution(path, sol, an, extra_info={"sweep_row": row})
        rows.append(row)
        prev = sol
        if on_point:
            on_point(row)
    return rows


# ---- events ----------------------------------------------------------------
# Two kinds: a change of the contact structure (case, P, number of atoms, failure),
# and a jump of the energy or of x0 with the structure unchanged, a switch of the
# continuation path to another local minimizer.  Both are bisected with trial
# solves continued from the left, like the chain itself.

def _key(row: dict):
    """(case, P) of a row (or of a contact summary with ``success``): what an event changes.

    The number of atoms follows from case and P (2P, or P + 1 when L is an integer) and
    its count from the polished measure is noisier (measured: 24 instead of 18 at
    T = 12.5 from a cold start, 18 from a warm one).  'integer' (L within the analysis'
    tolerance of an integer) is the moment P changes, not a case of its own.
    """
    if not row["success"]:
        return ("failed", None)
    return ("interval" if row["case"] == "integer" else row["case"], row["P"])


_EVENT_NAMES = {("none", "point"): "onset of contact", ("point", "none"): "contact lost",
                ("point", "interval"): "single point → interval", ("interval", "point"): "interval → single point"}

#: A jump must exceed this many times the chain's median second difference …
JUMP_FACTOR = 10.0
#: … and this fraction of its median step ``|v_{k+1} − v_k|`` (the rod's branch switch at
#: T = 7.5 is 7 % of a step; the simple model's kinks at integer L are below 2 %).
JUMP_FRACTION = 0.05


def find_jumps(T: np.ndarray, v: np.ndarray) -> list[int]:
    """Indices k where `v` may jump between T[k] and T[k+1] (a branch switch).

    A jump J between k and k+1 puts second differences ≈ +J at k and ≈ −J at k+1
    (opposite signs, similar size); a kink puts one.  Flagged when both exceed
    JUMP_FACTOR × the median ``|second difference|``, JUMP_FRACTION × the median step
    and 1e-8·max(1, ``|v|``).  A candidate is confirmed only if the difference survives
    bisection (:func:`locate_event`): a kink's shrinks with the bracket, a jump's does not.
    """
    T, v = np.asarray(T, float), np.asarray(v, float)
    if v.size < 4:
        return []
    d1 = np.diff(v) / np.diff(T)
    d2 = np.diff(d1) * np.diff(T)[1:]          # ≈ v'' ΔT², a jump J shows as ±J
    floor = max(JUMP_FACTOR * float(np.median(np.abs(d2))), JUMP_FRACTION * float(np.median(np.abs(np.diff(v)))),
                1e-8 * max(1.0, float(np.abs(v).max())))
    out = []
    for k in range(d2.size - 1):               # d2[k] is centred at point k+1
        a, b = d2[k], d2[k + 1]
        if a * b < 0 and min(abs(a), abs(b)) > max(floor, 0.5 * max(abs(a), abs(b))):
            out.append(k + 1)
    return out


def _brackets(rows: list[dict], points: list[SweepPoint]) -> list[dict]:
    """Pairs of consecutive points of one (uncut) chain between which something changed."""
    chain_of = {p.id: p.chain for p in points}
    by_id = {p.id: p for p in points}
    chains: dict[str, list[dict]] = {}
    for r in rows:
        chains.setdefault(chain_of[r["id"]], []).append(r)
    out = []
    for ch in chains.values():
        ch.sort(key=lambda r: r["T"])
        for a, b in zip(ch, ch[1:]):
            if _key(a) != _key(b):
                out.append({"kind": "structure", "a": a, "b": b, "config": by_id[a["id"]].config})
        ok = [r for r in ch if r["success"]]
        # a convex model has one minimizer: no branch to switch to
        for name in (() if _convex(by_id[ch[0]["id"]]) else ("energy", "x0")):
            sel = [r for r in ok if r[name] is not None]
            for k in find_jumps([r["T"] for r in sel], [r[name] for r in sel]):
                a, b = sel[k], sel[k + 1]
                if _key(a) == _key(b):             # else already a structure event
                    out.append({"kind": "jump", "quantity": name, "a": a, "b": b,
                                "left": [(r["T"], r[name]) for r in sel[k - 1:k + 1]],
                                "right": [(r["T"], r[name]) for r in sel[k + 1:k + 3]],
                                "config": by_id[a["id"]].config})
    return out


def _extrapolate(pts, T):
    (t0, v0), (t1, v1) = pts
    return v1 + (v1 - v0) * (T - t1) / (t1 - t0)


def locate_event(br: dict, out_dir: str, warm: bool = True, tol: float = EVENT_TOL) -> dict:
    """Bisect one bracket from :func:`_brackets` in T to `tol`; return the event record.

    None for a jump candidate that does not survive: its difference shrank with the bracket.

    With `warm`, each trial point is continued from the last point on the left side, as
    the chain itself was, so the bisection follows the same branch of local minimizers
    (cold trial solves of the rod land on other branches: measured); else trial solves
    are cold, like the points of a cold sweep.
    """
    a, b, base = br["a"], br["b"], br["config"]
    lo, hi = a["T"], b["T"]
    klo, khi = _key(a), _key(b)
    q = br.get("quantity")
    prev = load(Path(out_dir) / "points" / f"{a['id']}.nc")
    v_lo, v_hi = (a[q], b[q]) if q else (None, None)
    failures = []

    def trial(T):
        return _solve_point(Config.from_dict({**base, "domain": {**base["domain"], "T": T}}), prev, warm)[:2]

    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        problem, sol = trial(mid)
        if not sol.success and "failed" not in (klo[0], khi[0]):
            # an isolated failed trial (IPOPT stopping at its acceptable level at one T)
            # must not hide the change being bisected: note it, try a nearby T once
            failures.append({"T": mid, "status": sol.status})
            mid = lo + 0.6 * (hi - lo)
            problem, sol = trial(mid)
        # the contact structure only: no unconstrained solve, no diagnostics
        c = analysis_summary(measure(problem.effective(sol.constraints), sol))["contact"] if sol.success else {}
        km = _key({**c, "success": sol.success})
        v = None
        if br["kind"] == "structure":
            left = km == klo
        else:
            v = sol.energy if q == "energy" else c.get("x0")
            left = km == klo and v is not None and \
                abs(v - _extrapolate(br["left"], mid)) <= abs(v - _extrapolate(br["right"], mid))
        if left:
            lo, prev, v_lo = mid, sol, v
        else:
            hi, khi, v_hi = mid, km, v
    if q:
        jump = b[q] - _extrapolate(br["left"], b["T"])     # what the candidate looked like
        if v_lo is None or v_hi is None or abs(v_hi - v_lo) < 0.5 * abs(jump):
            return None      # the difference shrank with the bracket: a kink, not a jump
    if br["kind"] == "structure":
        kind = _EVENT_NAMES.get((klo[0], khi[0]))
        if kind is None:
            kind = "solve failed" if "failed" in (klo[0], khi[0]) else \
                f"{klo[0]} → {khi[0]}" if klo[0] != khi[0] else f"P {klo[1]} → {khi[1]}"
        before, after = list(klo), list(khi)
    else:
        kind, before, after = f"jump in {q} (branch switch)", a[q], b[q]
    return {"event": kind, "T_low": lo, "T_high": hi, "T": 0.5 * (lo + hi), "before": before,
            "after": after, "params": a["params"], "per_turn": a["per_turn"], "failed_trials": failures}


class _Progress:
    """A tqdm bar on a terminal (points, failures, ETA); plain lines otherwise."""

    def __init__(self, total: int, log):
        import sys
        self.log, self.done, self.failed, self.total = log, 0, 0, total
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

    def point(self, row: dict) -> None:
        self.update([row], self.total)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


@contextmanager
def _one_thread_env():
    """OMP/OpenBLAS threads 1 in the environment the worker processes inherit.

    MUMPS and OpenBLAS otherwise spin a thread per core in every worker.
    """
    env = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
    os.environ.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    try:
        yield
    finally:
        for k, v in env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _run_tasks(fn, tasks: list[tuple], workers: int, scheduler: str | None):
    """Yield fn(*task) for every task as each finishes: in this process, a local pool or Dask.

    Only configs, rows and paths travel; each worker builds its own CasADi solvers.
    """
    if not tasks:
        return
    if scheduler:
        from distributed import Client, as_completed as dask_completed
        with Client(scheduler) as client:
            for f in dask_completed([client.submit(fn, *t, pure=False) for t in tasks]):
                yield f.result()
    elif workers <= 1 or len(tasks) == 1:
        for t in tasks:
            yield fn(*t)
    else:
        import multiprocessing as mp
        with _one_thread_env(), ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
            for f in as_completed([pool.submit(fn, *t) for t in tasks]):
                yield f.result()


def _convex(pt: SweepPoint) -> bool:
    """Whether the point's problem is a convex program (from its model and constraints; no mesh built)."""
    return convex(pt.cfg)


def _costliest_first(chains: dict) -> list[list[SweepPoint]]:
    """Chains by estimated cost (Σ T · per_turn, the node count), largest first."""
    def cost(ch):
        return sum(p.T * p.cfg.mesh.per_turn for p in ch)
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
        Locate the events between consecutive points (structure changes, failures,
        branch switches; see the module docstring) by bisection in T to EVENT_TOL and
        write ``events.json``.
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
    if len(chains) < n_par and all(_convex(ch[0]) for ch in chains.values()):
        # fewer chains than workers: cut each chain into contiguous segments in T, each
        # continued on its own (events are found afterwards on the uncut chain).  Only for
        # convex models, whose minimizer does not depend on the start: a nonconvex chain
        # cut in two restarts cold mid-way and may land on another branch (the rod at
        # T = 7.5 did: 17 atoms instead of the continued 12), and loses the warm starts
        # that make it 12× cheaper (measured, configs/sweep-rod.yaml).  Four
        # segments per worker, handed out costliest first, balance the load: the cost of a
        # point grows with T (measured: two halves of T = 3 … 40 gave 1.42× on 2 workers).
        pieces = -(-4 * n_par // len(chains))
        chains = {f"{k}/{i}": seg for k, ch in chains.items()
                  for i, seg in enumerate(np.array_split(np.array(sorted(ch, key=lambda p: p.T), dtype=object),
                                                         min(pieces, len(ch))))}
        chains = {k: list(v) for k, v in chains.items() if len(v)}
    rows: list[dict] = []
    done = sum((out / "points" / f"{pt.id}.nc").exists() for pt in points)
    serial = scheduler is None and (workers <= 1 or len(chains) == 1)
    log(f"sweep: {len(points)} points in {len(chains)} chain(s) on "
        f"{'a dask cluster' if scheduler else f'{1 if serial else min(workers, len(chains))} worker(s)'}"
        + (f"; {done} already done, resumed" if done else "")
        + ("; a nonconvex chain is continued in order, not split, so one worker runs it"
           if workers > 1 and len(chains) == 1 and not scheduler else ""))
    progress = _Progress(len(points), log)
    tasks = [(ch, str(out), warm, progress.point if serial else None) for ch in _costliest_first(chains)]
    for r in _run_tasks(run_chain, tasks, workers, scheduler):
        rows += r
        if not serial:
            progress.update(r, len(points))
    progress.close()
    rows.sort(key=lambda r: (r["params"], r["per_turn"], r["T"]))
    write_sweep_table(out / "sweep.csv", rows)
    if events:
        brackets = _brackets(rows, points)
        if brackets:
            log(f"locating {len(brackets)} event(s) by bisection in T (to {EVENT_TOL:g})")
        evs = []
        for k, e in enumerate(_run_tasks(locate_event, [(br, str(out), warm) for br in brackets], workers,
                                         scheduler), 1):
            if e is not None:
                evs.append(e)
                log(f"event {k}/{len(brackets)}: {e['event']} at T = {e['T']:.4f} "
                    f"(between {e['T_low']:.4f} and {e['T_high']:.4f})")
        evs.sort(key=lambda e: (e["params"], e["per_turn"], e["T"]))
        write_events(out / "events.json", EVENT_TOL, evs)
    failed = sum(not r["success"] for r in rows)
    log(f"sweep: {len(rows)} points, {failed} failed, "
        f"{sum(r['iterations'] for r in rows)} IPOPT iterations; wrote {out / 'sweep.csv'}")
    return rows
