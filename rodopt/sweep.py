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

Robustness.  The output folder is locked while a sweep runs (``.rodopt.lock``: pid and
host of the holder; a second sweep on it stops at once, a lock left by a process that
died is taken over).  Every trial solve of a bisection is stored like a point
(``trials/<id>.nc``), and ``events.json`` is reused while the rows it was located from
are unchanged, so a rerun of a finished sweep solves nothing.  A worker process that
dies (killed, out of memory, preempted) loses only the point it was solving: the
unfinished chains go to new workers, the stored points are skipped.  Interrupted
(Ctrl-C, SIGTERM), a sweep stops its workers and writes ``sweep.csv`` for the points
finished so far; rerun the same command to complete it.
"""

from __future__ import annotations

import copy
import hashlib
import json
import time
from contextlib import closing
from dataclasses import dataclass, replace
from itertools import product
from pathlib import Path

import numpy as np

from ._version import __version__
from .api import analyze, measure_contact
from .build import build, check_memory, convex
from .config import Config, ConfigError, UsageError, check_output_dir
from .io import (SWEEP_COLUMNS, analysis_summary, jsonable, load, load_point, read_events, write_events,
                 write_json, write_solution, write_sweep_table)
from .corrector import Corrector
from .fitted import FitError, fit, fit_event
from .fitted_continuation import follow_T
from .mesh import make_mesh
from .console import checkpoint, event_line, point_line, short
from .solution import SolvePath
from .solve import deferred
from .workers import (DASK_NO_WORKERS_SECONDS, LOCK_FILE, MAX_POOL_LOSSES, FolderBusy,  # noqa: F401 (re-exported)
                      WorkersLost, folder_lock as _folder_lock, run_tasks as _run_tasks)

__all__ = ["SweepPoint", "expand", "run_sweep", "COLUMNS", "FolderBusy", "WorkersLost", "LOCK_FILE"]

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


def _number(v) -> float:
    if isinstance(v, bool):         # YAML's true is not T = 1
        raise TypeError("a boolean is not a number")
    return float(v)


def _T_values(spec) -> list[float]:
    if isinstance(spec, dict):
        try:
            start, stop, step = _number(spec["start"]), _number(spec["stop"]), _number(spec["step"])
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
            return [_number(t) for t in spec]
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


def _solve_point(cfg: Config, prev, warm: bool, max_rounds: int | None = None):
    """Solve one point: warm from `prev` (a Solution on another T) when possible, else cold.

    Warm means the active-set corrector from `prev` (:class:`~rodopt.corrector.Corrector`:
    Newton on the discrete KKT system with the mapped active set, accepted only with a
    certificate), with IPOPT from the mapped previous point as its fallback and the
    configured method as the fallback's; `max_rounds` bounds the corrector's active-set
    rounds (default :data:`rodopt.corrector.MAX_ROUNDS`).  Returns (problem, solution,
    warm_used, linear solves of the corrector or None).
    """
    from ._version import versions
    setup = build(cfg)
    problem, options = setup.problem, setup.options
    if warm and prev is not None and prev.success and cfg.solver.method == "direct" and \
            cfg.constraint.thickness is None:
        rounds = {} if max_rounds is None else {"max_rounds": max_rounds}
        sol, st = Corrector(prev, cold=setup.method, **rounds).solve_with_stats(problem, options)
        return problem, replace(sol, config=cfg.to_dict(), versions=versions()), \
            sol.path is not SolvePath.COLD, st.linear_solves
    sol = setup.method.solve(problem, options)
    return problem, replace(sol, config=cfg.to_dict(), versions=versions()), False, None


def _row(pt: SweepPoint, sol, an, seconds: float, warm: bool, linear_solves: int | None = None) -> dict:
    c = analysis_summary(an)["contact"] if an is not None else {}
    return {"id": pt.id, "T": pt.T, "params": json.dumps(pt.cfg.model.params, sort_keys=True),
            "per_turn": pt.cfg.mesh.per_turn, "success": sol.success, "status": sol.status,
            "energy": sol.energy, "case": c.get("case", "none") if sol.success else "failed",
            "x0": c.get("x0"), "x1": c.get("x1"), "G": c.get("G"), "P": c.get("P"),
            "p": c.get("p"), "atoms": len(c.get("atoms", [])), "iterations": sol.iterations,
            "seconds": round(seconds, 4), "warm": warm, "path": sol.method, "linear_solves": linear_solves,
            # (not a sweep.csv column: kept in the point's file and reported once per reason)
            "declined": sol.declined.get("corrector")}


def _stored(pt: SweepPoint, path: Path):
    """(row, solution) of a finished point, or None if its file is unreadable or foreign (recompute)."""
    try:
        sol, extra = load_point(path)                 # a complete rodopt solution file, read once
    except (ValueError, OSError):
        return None
    row = extra.get("sweep_row", {})
    return (row, sol) if row.get("id") == pt.id else None


def _stored_row(path: Path, pid: str) -> dict | None:
    """The sweep row stored in a point file, or None."""
    try:
        row = load_point(path)[1].get("sweep_row", {})
    except (ValueError, OSError):
        return None
    return row if row.get("id") == pid else None


def run_chain(points: list[SweepPoint], out_dir: str, warm: bool = True, on_point=None) -> list[dict]:
    """Solve one chain in order of T (in this process), store each point, return the rows.

    `on_point(row)`, if given, is called after each point (progress of a serial sweep).
    """
    return _run_chain(points, out_dir, warm, on_point)[0]


def _run_chain(points: list[SweepPoint], out_dir: str, warm: bool = True, on_point=None) -> tuple[list[dict], int]:
    """:func:`run_chain` and the number of points it solved (the others were stored)."""
    out = Path(out_dir) / "points"
    out.mkdir(parents=True, exist_ok=True)
    rows, prev, solved = [], None, 0
    for pt in sorted(points, key=lambda p: p.T):
        checkpoint()                        # a requested stop, between two points
        path = out / f"{pt.id}.nc"
        done = _stored(pt, path) if path.exists() else None
        if done is not None:
            rows.append(done[0])
            prev = done[1]
            if on_point:
                on_point(done[0])
            continue
        t0 = time.perf_counter()
        problem, sol, used_warm, solves = _solve_point(pt.cfg, prev, warm)
        solved += 1
        # a convex model's KKT point is its global minimizer: no second-order check per point
        # (unless the config asks for the refinement check, which diagnose runs)
        diag = not problem.convex or bool(pt.cfg.solver.refine_check)
        an = analyze(sol, problem, diagnostics=diag) if sol.success else None
        row = _row(pt, sol, an, time.perf_counter() - t0, used_warm, solves)
        checkpoint()                        # not stored after a requested stop
        write_solution(path, sol, an, extra_info={"sweep_row": row})
        rows.append(row)
        prev = sol
        if on_point:
            on_point(row)
    return rows, solved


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
        for k, (a, b) in enumerate(zip(ch, ch[1:])):
            if _key(a) != _key(b):
                # the chain's points beside the bracket extrapolate the event's indicator
                out.append({"kind": "structure", "a": a, "b": b, "config": by_id[a["id"]].config,
                            "chain": chain_of[a["id"]],
                            "outer": [r["id"] for r in ch[max(k - 1, 0):k] + ch[k + 2:k + 3]],
                            "convex": _convex(by_id[a["id"]])})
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

    Every trial is stored as ``trials/<id>.nc``, its id the hash of its config and of the
    solution it was continued from, so the same bisection run again solves nothing.
    """
    return _locate(br, out_dir, warm, tol)[0]


#: The corrector's active-set rounds for a trial solve.  A trial lies next to an event, on a
#: mesh whose two node families interleave unlike the chain's (T off the lattice of h): its
#: atoms spread over 3–5 windows with weak satellites, and the corrector took 33–82 rounds
#: there (simple model, 100 per turn, from the chain's points), a round 3–4 ms against the
#: 0.4–0.6 s of the IPOPT fallback that 30 rounds left to 43 of 124 trials.
TRIAL_ROUNDS = 120

#: With a predicted event (:func:`_hint`) the first two trials go this many tolerances on
#: each side of it: the bracket they make is 0.9 tol wide.
HINT_OFFSET = 0.45

#: What a stored trial keeps of its contact analysis (all a bisection step reads).
_TRIAL_FIELDS = ("case", "P", "p", "x0", "x1", "G", "polished_mass")


def _trial(cfg: Config, prev, prev_id: str, warm: bool, out_dir: str):
    """One trial solve of a bisection, or its stored result: (solution, contact, id, solved)."""
    tid = _point_id({"trial": cfg.to_dict(), "from": prev_id if warm else None})
    path = Path(out_dir) / "trials" / f"{tid}.nc"
    if path.exists():
        try:
            sol, extra = load_point(path)
            rec = extra.get("trial", {})
            if rec.get("id") == tid:
                return sol, rec["contact"], tid, False
        except (ValueError, OSError, KeyError):
            pass                                    # unreadable or foreign: solve again
    problem, sol = _solve_point(cfg, prev, warm, TRIAL_ROUNDS)[:2]
    # the contact structure only: no unconstrained solve, no diagnostics
    c = analysis_summary(measure_contact(problem.effective(sol.constraints), sol))["contact"] if sol.success else {}
    c = {k: c.get(k) for k in _TRIAL_FIELDS}
    c["min_B"] = float(sol.B.min()) if sol.success and sol.B.size else None
    write_solution(path, sol, None, extra_info={"trial": {"id": tid, "T": cfg.domain.T, "contact": c}})
    return sol, c, tid, True


def _indicator(klo: tuple, khi: tuple, c: dict, res: float, window: float):
    """A smooth function of T that crosses 0 where the structure changes from `klo` to `khi`.

    ``c`` is a contact record (a row or a trial's) with ``success``; ``res`` is the length
    resolution (h/2) that decides point against interval and the integer case.  Contact
    onset or loss: the least window integral while there is no contact, minus the contact
    mass once there is (both → 0 at the onset).  A point that becomes an interval: the
    interval's length less ``res``.  A change of P: L − (P_low + res/w), L = (x1 − x0)/w,
    since P = ⌈L − res/w⌉ and L is smooth in T across it.  None where no such function is
    known (failures, several pieces; the locator then bisects) or the record lacks it.
    """
    if not c.get("success", True) or "failed" in (klo[0], khi[0]):
        return None
    names = {klo[0], khi[0]}
    case = "interval" if c.get("case") == "integer" else c.get("case")
    if "none" in names and names <= {"none", "point", "interval"}:
        if case == "none":
            return c.get("min_B")
        m = c.get("polished_mass")
        return None if m is None else -float(m)
    if c.get("x0") is None or c.get("x1") is None:
        return None
    L = (float(c["x1"]) - float(c["x0"])) / window
    if names == {"point", "interval"}:
        return None if case == "point" else L - res / window       # flat on the point side
    if klo[0] == khi[0] == "interval" and None not in (klo[1], khi[1]):
        return L - (min(klo[1], khi[1]) + res / window)
    return None


def _root(samples: list[tuple[float, float, bool]], lo: float, hi: float) -> float | None:
    """Where the indicator crosses 0 between lo and hi, from samples (T, φ, on the left side).

    Far from the event each side's two samples nearest the bracket extrapolate linearly
    (at an onset the indicator has a kink: both slopes are used, not a secant across it);
    once the bracket is narrow (or the extrapolations leave it: near a change of P the
    measured length bends, two atoms merging in one run of windows) the secant across the
    bracket's innermost samples.  None if there is nothing to go on.
    """
    left = sorted((t, v) for t, v, is_left in samples if is_left and v is not None and t <= lo)
    right = sorted((t, v) for t, v, is_left in samples if not is_left and v is not None and t >= hi)
    across = None
    if left and right and left[-1][1] != right[0][1]:
        (t0, v0), (t1, v1) = left[-1], right[0]
        across = t0 - v0 * (t1 - t0) / (v1 - v0)
    if across is not None and (right[0][0] - left[-1][0]) <= NARROW:
        return float(across) if np.isfinite(across) else None
    est = []
    for side in (left[-2:], right[:2]):
        if len(side) == 2 and side[0][1] != side[1][1]:
            (t0, v0), (t1, v1) = side
            e = t1 - v1 * (t1 - t0) / (v1 - v0)
            if np.isfinite(e) and lo < e < hi:
                est.append(e)
    if est:
        return float(np.mean(est))
    return float(across) if across is not None and np.isfinite(across) else None


#: A bracket this narrow in T (between samples of the indicator on both sides) is located
#: by the secant across it.
NARROW = 0.05


def _p_change(br: dict) -> tuple[int, int] | None:
    """(P before, P after) when the bracket is a change of P of a contact interval, else None."""
    klo, khi = _key(br["a"]), _key(br["b"])
    if br["kind"] == "structure" and klo[0] == khi[0] == "interval" and None not in (klo[1], khi[1]):
        return int(klo[1]), int(khi[1])
    return None


def _hint(br: dict, located: list[tuple[tuple[int, int], float]], ends: dict | None, window: float) -> dict | None:
    """The predicted T of a change of P from the changes located before it in the same chain.

    The structure theorem puts the changes of P of a contact interval one window apart
    (x0 is fixed from the left end, x1 = T − x0 from the right: P changes where
    T − 2 x0 passes an integer number of windows); on the discrete problem the spacing
    tends to the window as x0 settles (simple model, 100 per turn: 0.99702, 0.99905,
    0.99953, then within 2·10⁻⁵ of 1).  One change before: the window; two: the last
    spacing; three or more: the spacing's last difference from the window shrunk by its
    last ratio when it shrinks, else the last spacing.  A convex model's trials then start
    from the trials that ended the last bracket (one turn off, the same interleaving of the
    mesh: the corrector settles in 1–11 linear solves there, against 30–80 rounds from the
    chain's points).  ``slope``: the indicator's slope across the last bracket, with which
    a trial that misses the predicted pair places the next (:func:`_locate_from`).  None
    when the bracket is no change of P by one or follows none.
    """
    pc = _p_change(br)
    if pc is None or abs(pc[1] - pc[0]) != 1 or not located:
        return None
    (p0, p1), T_last = located[-1]
    if p1 != pc[0] or p1 - p0 != pc[1] - pc[0]:
        return None
    step = window
    Ts = [T for _, T in located]
    if len(Ts) >= 2:
        s = np.diff(Ts)
        step = float(abs(s[-1]))
        if len(s) >= 2:
            d1, d2 = abs(s[-2]) - window, abs(s[-1]) - window
            if d1 * d2 > 0 and abs(d2) < abs(d1):
                step = window + d2 * (d2 / d1)
    T = T_last + step                     # the brackets come in increasing T
    out = {"T": float(T)}
    if ends and ends.get("slope"):
        out["slope"] = float(ends["slope"])
    if ends and br.get("convex"):
        out.update({k: ends[k] for k in ("left", "right") if ends.get(k) is not None})
    return out


#: Version of the fitted locator (part of the events' input key: a new one locates again).
FITTED_LOCATOR = 1

#: A fitted event whose windows dip below −FITTED_VIOLATION is not taken (measured at the
#: events of the simple model and the rod: 1e-13 to 4e-13): the caller bisects.
FITTED_VIOLATION = 1e-8


def _fitted_kind(br: dict) -> tuple[str, int, str] | None:
    """(fit_event's event, P at the event, side of the bracket whose point starts it) for the
    structure changes the fitted system solves for directly, else None."""
    if br["kind"] != "structure":
        return None
    klo, khi = _key(br["a"]), _key(br["b"])
    if klo[0] == khi[0] == "interval" and None not in (klo[1], khi[1]) and abs(klo[1] - khi[1]) == 1:
        return "p_change", int(min(klo[1], khi[1])), "a" if klo[1] < khi[1] else "b"
    if {klo[0], khi[0]} == {"none", "point"}:
        return "onset", 1, "b" if khi[0] == "point" else "a"
    if {klo[0], khi[0]} == {"point", "interval"}:
        return "split", 1, "a" if klo[0] == "point" else "b"
    return None


@dataclass(frozen=True)
class _Located:
    """What a fitted event keeps for its record and for the next change of P."""

    T: float
    x0: float
    min_weight: float
    T_coarse: float
    jacobian: np.ndarray | None
    jacobian_coarse: np.ndarray | None
    kkt_solves: int
    violation: float | None = None


def _locate_fitted(br: dict, out_dir: str, previous: dict | None = None) -> dict | None:
    """A change of P, the onset (or loss) of contact, or a point becoming an interval (or back)
    solved for on the fitted system, or None.

    The event is one solve of :func:`rodopt.fitted.fit_event` (T an unknown, the structure at
    the event imposed) started from the bracket's point with the smaller P (the contact point
    at an onset or a split): O(h²) from the continuum's event, with no trial solves.  Its error is
    estimated by the same solve on half the resolution, ``error`` = abs(T − T_coarse) / 3 (the
    order 2 measured on the simple model: 1.1e-5 and 4.5e-5 at 100 and 50 per turn, ratio 4.0);
    the record's T_low and T_high are T ∓ 2·error, ``T_richardson`` = T + (T − T_coarse)/3.  None when it does not apply (no change
    of that kind, a problem the fitted discretization does not handle, a solve that failed or
    landed outside the bracket): the caller bisects instead.  `previous`, the last fitted
    change of P of the chain (one less), predicts this one: T one window on, the same x0, and
    its Jacobians (Broyden from there: 3–4 KKT solves per event instead of 7–13).
    """
    spec = _fitted_kind(br)
    if spec is None:
        return None
    event, P, side = spec
    row = br[side]
    base = br["config"]
    try:
        cfg = Config.from_dict({**base, "domain": {**base["domain"], "T": row["T"]}})
        problem = build(cfg).problem
        sol = load(Path(out_dir) / "points" / f"{row['id']}.nc")
        x0, x1, T = row.get("x0"), row.get("x1"), float(row["T"])
        if x0 is None or not sol.success:
            return None
        x0 = float(x0)
        # the event's T from the anchors: x0 stays, the right margin T − x1 stays; or one
        # window after the chain's last change of P
        T_guess = x0 + P * problem.mesh.window + (T - float(x1)) if event == "p_change" else T
        J = Jc = None
        if previous is not None and event == "p_change" and previous["P"] == P - 1:
            T_guess, x0 = previous["T"] + problem.mesh.window, previous["x0"]
            J, Jc = previous["jacobian"], previous["jacobian_coarse"]
        n_c = max(2, problem.mesh.per_turn // 2)
        try:
            fine = fit_event(problem, event, x0, P, T_guess, (sol.x, sol.u), jacobian=J)
            coarse = fit_event(replace(problem, mesh=make_mesh(fine.T, n_c, problem.mesh.window)), event,
                               fine.pieces[0].x0, P, fine.T, (fine.solution.x, fine.solution.u), jacobian=Jc)
        except FitError:
            if event != "p_change" or side != "a":
                raise
            # from too far for a nonconvex energy's Newton (the rod: the lattices drift with T):
            # walk the bracket on the fitted system with the structure held, and solve for the
            # event from next to it (follow_T inside one bracket of one branch)
            walk = follow_T(problem, T, br["b"]["T"], 0.1, start=fit(sol, problem), max_events=1,
                            convex_only=False, start_uniform=sol)
            if not walk.events:
                return None
            e = walk.events[0]
            fine = _Located(e["T"], e["x0"], walk.points[-1]["min_weight"], e["T_coarse"], None, None,
                            walk.kkt_solves)
            coarse = None
    except (FitError, ValueError, OSError, ConfigError, np.linalg.LinAlgError, RuntimeError):
        return None
    if coarse is not None:
        fine = _Located(fine.T, fine.pieces[0].x0, fine.min_weight, coarse.T, fine.jacobian, coarse.jacobian,
                        fine.kkt_solves + coarse.kkt_solves, fine.violation)
    lo, hi = br["a"]["T"], br["b"]["T"]
    if not (lo < fine.T < hi) or (event != "onset" and fine.min_weight <= 0) or \
            (fine.violation is not None and fine.violation > FITTED_VIOLATION):
        return None
    err = abs(fine.T - fine.T_coarse) / 3.0          # Richardson's estimate of the fine solve's error
    klo, khi = _key(br["a"]), _key(br["b"])
    kind = _EVENT_NAMES.get((klo[0], khi[0])) or f"P {klo[1]} → {khi[1]}"
    # the bracket: twice the estimate (measured on the 80-point sweep at 100 per turn: the
    # largest |T − exact| / estimate over its 39 changes of P is 1.09)
    return {"event": kind, "T_low": fine.T - 2 * err, "T_high": fine.T + 2 * err, "T": fine.T, "before": list(klo),
            "after": list(khi), "params": br["a"]["params"], "per_turn": br["a"]["per_turn"], "failed_trials": [],
            "trials": 0, "located_by": "fitted", "error": err, "T_coarse": fine.T_coarse, "per_turn_coarse": n_c,
            "T_richardson": fine.T + (fine.T - fine.T_coarse) / 3.0, "x0": fine.x0,
            "fitted_solves": 2, "kkt_solves": fine.kkt_solves, "T_bracket": [lo, hi], "violation": fine.violation,
            "_next": {"P": P, "T": fine.T, "x0": fine.x0, "jacobian": fine.jacobian,
                      "jacobian_coarse": fine.jacobian_coarse}}


def _locate_chain(brackets: list[dict], out_dir: str, warm: bool = True,
                  tol: float = EVENT_TOL) -> list[tuple[dict | None, int]]:
    """:func:`_locate` for the brackets of one chain in order of T, each change of P predicted from those before.

    See :func:`_hint`.  Returns one (event, trials solved) per bracket.
    """
    out, located, ends, previous = [], [], None, None
    for br in sorted(brackets, key=lambda b: b["a"]["T"]):
        window = float(br["config"].get("constraint", {}).get("window", 1.0))
        ev = _locate_fitted(br, out_dir, previous)
        if ev is not None:
            previous = ev.pop("_next")
            out.append((ev, 0))
            continue
        previous = None
        hint = _hint(br, located, ends, window)
        ev, n, new_ends = _locate_from(br, out_dir, warm, tol, hint)
        out.append((ev, n))
        pc = _p_change(br)
        if ev is None or pc is None:
            continue
        if located and located[-1][0][1] != pc[0]:
            located = []                  # not the next change of the same interval: start again
        located.append((pc, float(ev["T"])))
        ends = new_ends
    return out


def _locate(br: dict, out_dir: str, warm: bool = True, tol: float = EVENT_TOL,
            hint: dict | None = None) -> tuple[dict | None, int]:
    """:func:`locate_event` and the number of trials it solved (the others were stored)."""
    return _locate_from(br, out_dir, warm, tol, hint)[:2]


def _locate_from(br: dict, out_dir: str, warm: bool = True, tol: float = EVENT_TOL,
                 hint: dict | None = None) -> tuple[dict | None, int, dict]:
    """:func:`_locate` with a `hint` from the event before it, and the two trials that end the bracket.

    `hint` (:func:`_hint`): ``T``, the predicted event, and ``left``/``right``, optional
    (solution, id) starts for the trials on each side.  With it the first two trials go to
    ``T ∓ 0.45 tol``, each started from its side's start; when they land on the two sides
    the event is bracketed in two trials, else the search goes on as without it.  Returns
    (event, trials solved, ``{"left": (solution, id), "right": (solution, id)}``).

    A structure event is located from the branch: a smooth indicator of the change
    (:func:`_indicator`) is extrapolated from the points on each side (:func:`_root`), the
    first trial goes there, and the next one a little more than the estimate's error beyond
    it, so that two trials usually bracket the event to `tol`; where the indicator is not
    defined, or the estimate falls outside the bracket, the step is a bisection.  Jumps
    (branch switches) are bisected.
    """
    a, b, base = br["a"], br["b"], br["config"]
    lo, hi = a["T"], b["T"]
    klo, khi = _key(a), _key(b)
    q = br.get("quantity")
    pts = Path(out_dir) / "points"
    prev, prev_id = load(pts / f"{a['id']}.nc"), a["id"]
    v_lo, v_hi = (a[q], b[q]) if q else (None, None)
    failures, solved = [], 0
    window = float(base.get("constraint", {}).get("window", 1.0))
    per_turn = int(base.get("mesh", {}).get("per_turn", 100))
    res = 0.5 * window / max(1, round(per_turn * window))          # Tolerances.length_resolution
    samples: list[tuple[float, float | None, bool]] = []
    nearest_right = None
    if br["kind"] == "structure":
        def record(row_id, row, is_left):
            sol = load(pts / f"{row_id}.nc")
            c = {**row, "min_B": float(sol.B.min()) if sol.B.size else None,
                 "polished_mass": float(sol.force.sum())}
            samples.append((row["T"], _indicator(klo, khi, c, res, window), is_left))
            return sol
        record(a["id"], a, True)
        nearest_right = (record(b["id"], b, False), b["id"])
        by_T = {}
        for rid in br.get("outer", []):
            done = _stored_row(pts / f"{rid}.nc", rid)
            if done is not None:
                by_T[done["T"]] = done
        for T, row in by_T.items():
            c = {**row, "min_B": None, "polished_mass": None}
            samples.append((T, _indicator(klo, khi, c, res, window), T < lo))
    # a convex model has one branch: a trial may continue from the nearer side
    convex_model = br.get("convex", False)

    def trial(T, side=None, given=None):
        # a convex model's trial continues from the nearer solved point (measured: starting on
        # the side the trial is expected on made more corrector failures, 73 of 125 against 57)
        nonlocal solved
        start, start_id = prev, prev_id
        if given is not None:
            start, start_id = given
        elif convex_model and nearest_right is not None and hi - T < T - lo:
            start, start_id = nearest_right
        sol, c, tid, new = _trial(Config.from_dict({**base, "domain": {**base["domain"], "T": T}}), start,
                                  start_id, warm, out_dir)
        solved += new
        return sol, c, tid

    planned, replans = [], 0
    slope = hint.get("slope") if hint is not None else None
    if hint is not None and br["kind"] == "structure" and lo < hint["T"] - HINT_OFFSET * tol and \
            hint["T"] + HINT_OFFSET * tol < hi:
        planned = [(hint["T"] - HINT_OFFSET * tol, hint.get("left")), (hint["T"] + HINT_OFFSET * tol, hint.get("right"))]
    step = 0
    while hi - lo > tol:
        step += 1
        mid, side, given = 0.5 * (lo + hi), None, None
        guess = _root(samples, lo, hi) if br["kind"] == "structure" else None
        r = None
        if slope and replans < 1 and step > 1 and samples[-1][1] is not None and samples[-1][0] in (lo, hi):
            T_l = samples[-1][0]
            r = T_l - samples[-1][1] / slope
            if planned and min(T_l, planned[0][0]) < r < max(T_l, planned[0][0]):
                r = None                      # the planned trial brackets it: go on as planned
        if r is not None:
            # a predicted pair misses: the last trial's indicator and the last event's slope
            # put the event at r; one trial closes the bracket if r is near, else a new pair
            replans += 1
            planned = []
            if lo < r < hi and abs(r - T_l) <= 0.5 * tol:
                planned = [(T_l + (0.9 if T_l == lo else -0.9) * tol, None)]
            elif lo < r < hi:
                planned = [(r - HINT_OFFSET * tol, hint.get("left")), (r + HINT_OFFSET * tol, hint.get("right"))]
        if planned and lo < planned[0][0] < hi:
            # the predicted pair: the second only while the first landed on the left
            (mid, given), planned = planned[0], planned[1:]
        elif guess is not None and lo < guess < hi:
            planned = []
            # beside a trial that came close, the next one goes just past the estimate, so that
            # the two bracket the event within tol
            if guess - lo < 0.5 * tol and step > 1:
                mid, side = min(lo + 0.95 * tol, 0.5 * (lo + hi)), "right"
            elif hi - guess < 0.5 * tol and step > 1:
                mid, side = max(hi - 0.95 * tol, 0.5 * (lo + hi)), "left"
            else:
                mid = min(max(guess, lo + 0.25 * tol), hi - 0.25 * tol)
        else:
            planned = []
        sol, c, tid = trial(mid, side, given)
        if not sol.success and "failed" not in (klo[0], khi[0]):
            # an isolated failed trial (IPOPT stopping at its acceptable level at one T)
            # must not hide the change being bisected: note it, try a nearby T once
            failures.append({"T": mid, "status": sol.status})
            mid = lo + 0.6 * (hi - lo)
            sol, c, tid = trial(mid)
        cs = {**c, "success": sol.success}
        km = _key(cs)
        v = None
        if br["kind"] == "structure":
            left = km == klo
            samples.append((mid, _indicator(klo, khi, cs, res, window), left))
        else:
            v = sol.energy if q == "energy" else c.get("x0")
            left = km == klo and v is not None and \
                abs(v - _extrapolate(br["left"], mid)) <= abs(v - _extrapolate(br["right"], mid))
        if left:
            lo, prev, prev_id, v_lo = mid, sol, tid, v
        else:
            hi, khi, v_hi = mid, km, v
            nearest_right = (sol, tid) if sol.success else nearest_right
            planned = []
    if q:
        jump = b[q] - _extrapolate(br["left"], b["T"])     # what the candidate looked like
        if v_lo is None or v_hi is None or abs(v_hi - v_lo) < 0.5 * abs(jump):
            return None, solved, {}  # the difference shrank with the bracket: a kink, not a jump
    T_event = 0.5 * (lo + hi)
    if br["kind"] == "structure":
        kind = _EVENT_NAMES.get((klo[0], khi[0]))
        if kind is None:
            kind = "solve failed" if "failed" in (klo[0], khi[0]) else \
                f"{klo[0]} → {khi[0]}" if klo[0] != khi[0] else f"P {klo[1]} → {khi[1]}"
        before, after = list(klo), list(khi)
        root = _root(samples, lo, hi)
        if root is not None and lo <= root <= hi:
            T_event = root                    # the indicator's zero inside the final bracket
    else:
        kind, before, after = f"jump in {q} (branch switch)", a[q], b[q]
    ends = {"left": (prev, prev_id), "right": nearest_right}
    at = {t: v for t, v, _ in samples if t in (lo, hi) and v is not None}
    if len(at) == 2 and br["kind"] == "structure":
        # the indicator's slope across the final bracket: the next change's (see _hint)
        ends["slope"] = (at[hi] - at[lo]) / (hi - lo)
    return {"event": kind, "T_low": lo, "T_high": hi, "T": T_event, "before": before,
            "after": after, "params": a["params"], "per_turn": a["per_turn"], "failed_trials": failures,
            "trials": step}, solved, ends


class _Progress:
    """A tqdm bar on stderr (on a terminal, or when asked); else a line at every tenth of the
    points; with `verbose`, a line per point (:func:`rodopt.console.point_line`)."""

    def __init__(self, total: int, log, bar: bool | None = None, verbose: bool = False):
        import sys
        self.log, self.done, self.failed, self.total, self.verbose = log, 0, 0, total, verbose
        self.bar, self.said = None, 0
        if (log is print and sys.stderr.isatty()) if bar is None else bar:
            from tqdm import tqdm
            self.bar = tqdm(total=total, unit="point", desc="sweep", file=sys.stderr, dynamic_ncols=True)

    def update(self, rows: list[dict], total: int) -> None:
        self.done += len(rows)
        self.failed += sum(not r["success"] for r in rows)
        if self.verbose:
            for r in rows:
                self.log(point_line(r))
        if self.bar is not None:
            self.bar.update(len(rows))
            self.bar.set_postfix(failed=self.failed)
        elif not self.verbose and (10 * self.done // max(total, 1) > self.said or self.done == total):
            self.said = 10 * self.done // max(total, 1)
            self.log(f"sweep: {self.done}/{total} points done, {self.failed} failed")

    def point(self, row: dict) -> None:
        self.update([row], self.total)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _clean_temporaries(out: Path) -> None:
    """Remove what killed writers left: the temporary files of atomic writes (we hold the lock)."""
    for folder, pattern in ((out / "points", ".*.tmp"), (out / "trials", ".*.tmp"),
                            (out, ".sweep.csv.*.tmp"), (out, ".events.json.*.tmp")):
        if folder.is_dir():
            for f in folder.glob(pattern):
                try:
                    f.unlink()
                except OSError:
                    pass


def _stored_count(out: Path) -> int:
    return sum(len(list((out / d).glob("*.nc"))) for d in ("points", "trials") if (out / d).is_dir())


# ---- events.json reused while its inputs are unchanged ------------------------

_EVENT_INPUTS = ("id", "T", "params", "per_turn", "success", "status", "energy", "case", "x0", "x1", "G", "P",
                 "p", "atoms")


def _events_key(rows: list[dict], warm: bool, tol: float) -> str:
    """Hash of what the events are located from: the rows (ids hash the configs), warm, tolerance."""
    # through jsonable: a fresh row holds NumPy numbers, a stored one (read back) plain ones
    canon = json.dumps(jsonable({"rows": [{k: r.get(k) for k in _EVENT_INPUTS} for r in rows], "warm": warm,
                                 "tol": tol, "rodopt": __version__, "locator": FITTED_LOCATOR}), sort_keys=True)
    return hashlib.sha256(canon.encode()).hexdigest()


def _events_current(out: Path, key: str) -> bool:
    """Whether ``events.json`` was written from these inputs (``trials/events.key``) and is unchanged since."""
    try:
        rec = json.loads((out / "trials" / "events.key").read_text(encoding="utf-8"))
        digest = hashlib.sha256((out / "events.json").read_bytes()).hexdigest()
    except (OSError, ValueError):
        return False
    return isinstance(rec, dict) and rec.get("inputs") == key and rec.get("events_sha256") == digest


def _convex(pt: SweepPoint) -> bool:
    """Whether the point's problem is a convex program (from its model and constraints; no mesh built)."""
    return convex(pt.cfg)


def _costliest_first(chains: dict) -> list[list[SweepPoint]]:
    """Chains by estimated cost (Σ T · per_turn, the node count), largest first."""
    def cost(ch):
        return sum(p.T * p.cfg.mesh.per_turn for p in ch)
    return sorted(chains.values(), key=cost, reverse=True)


def run_sweep(data: dict, out_dir: str | Path, workers: int = 1, warm: bool = True,
              log=print, events: bool = True, scheduler: str | None = None, bar: bool | None = None,
              verbose: bool = False) -> list[dict]:
    """Run (or resume) a sweep; write ``points/*.nc`` and ``sweep.csv``; return the rows by T.

    Parameters
    ----------
    data : dict
        A config dict with a ``sweep`` section.
    out_dir : path
        The output folder; locked while the sweep runs (:data:`LOCK_FILE`).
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
    bar : bool, optional
        A progress bar on stderr (default: when `log` is print and stderr a terminal).
    verbose : bool
        Every point and every event in a line of `log` as it is solved or located (default: the
        progress at every tenth of the points, then a summary: the events one line each, past
        :data:`SUMMARY_EVENTS` a count of the others, all of them in ``events.json``).

    Raises
    ------
    ConfigError
        A bad sweep, before anything is written; :class:`FolderBusy` (a UsageError) when
        another run holds `out_dir`, :class:`~rodopt.errors.FolderKindError` when it holds a run
        of another kind (a continuation, a curve, a solve), or a UsageError when it cannot be
        written.
    WorkersLost
        When the workers keep dying.  Then, and when interrupted (KeyboardInterrupt, or any
        exception), ``sweep.csv`` lists the points finished so far before the exception
        goes on; the same call resumes.
    """
    from .folders import RunFolder
    points = expand(data)
    out = check_output_dir(out_dir, "--out")
    # a folder of another kind (a continuation, a curve, a solve; interrupted ones too) is refused
    with RunFolder(out, "sweep").hold(lambda p: _folder_lock(p, log), _clean_temporaries):
        return _run_locked(points, out, workers, warm, log, events, scheduler, bar, verbose)


#: The summary of ``rodopt sweep`` lists this many events (all of them with ``--verbose``).
SUMMARY_EVENTS = 20


def _run_locked(points, out: Path, workers, warm, log, events, scheduler, bar, verbose=False) -> list[dict]:
    chains: dict[str, list[SweepPoint]] = {}
    for pt in points:
        chains.setdefault(pt.chain, []).append(pt)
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
    # finished chains are read here, not sent to a worker: a rerun of a finished sweep
    # starts no process and solves nothing
    stored = _stored_rows(points, out)
    rows = [stored[p.id] for ch in chains.values() if all(p.id in stored for p in ch) for p in ch]
    todo = [ch for ch in _costliest_first(chains) if not all(p.id in stored for p in ch)]
    serial = scheduler is None and (workers <= 1 or len(todo) <= 1)
    log(f"sweep: {len(points)} points in {len(chains)} chain(s) on "
        f"{'a dask cluster' if scheduler else f'{1 if serial else min(workers, len(todo))} worker(s)'}"
        + (f"; {len(stored)} already done, resumed" if stored else "")
        + ("; a nonconvex chain is continued in order, not split, so one worker runs it"
           if workers > 1 and len(chains) == 1 and not scheduler else ""))
    progress = _Progress(len(points), log, bar, verbose)
    if rows:
        progress.update(rows, len(points))
    try:
        tasks = [(ch, str(out), warm, progress.point if serial else None) for ch in todo]
        with closing(_run_tasks(_run_chain, tasks, workers, scheduler, log, lambda: _stored_count(out))) as results:
            for r, _ in results:
                rows += r
                if not serial:
                    progress.update(r, len(points))
    except BaseException as exc:
        progress.close()
        _stopped(exc, points, out, log)
        raise
    progress.close()
    rows.sort(key=lambda r: (r["params"], r["per_turn"], r["T"]))
    write_sweep_table(out / "sweep.csv", rows)
    try:
        trials, evs = _events(rows, points, out, warm, workers, scheduler, log, verbose) if events else (0, None)
    except BaseException as exc:
        with deferred():
            _clean_temporaries(out)
        if _why(exc) or isinstance(exc, WorkersLost):
            log(f"sweep: stopped while locating events; {out / 'sweep.csv'} is complete and the trial solves "
                f"done so far are stored; run the same command again to finish events.json")
        raise
    failed = sum(not r["success"] for r in rows)
    # said once the files are written; the last line sums up
    _summary(rows, evs, log, verbose)
    declined = [r["declined"] for r in rows if r.get("declined")]
    for why in dict.fromkeys(declined):
        log(f"sweep: corrector not used at {declined.count(why)} point(s): {why}")
    log(f"  wrote {out / 'sweep.csv'}" + (" and events.json" if evs is not None else ""))
    log(f"sweep: {len(rows)} points, {failed} failed, {sum(r['iterations'] for r in rows)} IPOPT iterations; "
        f"{len(points) - len(stored)} point(s) and {trials} event trial(s) solved in this run")
    return rows


def _summary(rows: list[dict], evs: list[dict] | None, log, verbose: bool) -> None:
    """The sweep's summary table: each chain in a line, the events one line each (past
    :data:`SUMMARY_EVENTS` a count of the others unless `verbose`)."""
    chains: dict = {}
    for r in rows:
        chains.setdefault((r["params"], r["per_turn"]), []).append(r)
    log(f"  {'points':>6} {'failed':>6}  {'T from':>9} {'to':>9}  {'per turn':>8}  params")
    for (params, per_turn), rs in list(chains.items())[:SUMMARY_EVENTS]:
        log(short(f"  {len(rs):>6} {sum(not r['success'] for r in rs):>6}  {min(r['T'] for r in rs):>9.6g} "
                  f"{max(r['T'] for r in rs):>9.6g}  {per_turn:>8}  {params}"))
    if len(chains) > SUMMARY_EVENTS:
        log(f"  … and {len(chains) - SUMMARY_EVENTS} more chains, every point in sweep.csv")
    if evs is not None:
        log(f"  {len(evs)} event(s)" + (":" if evs else ""))
        for e in evs if verbose else evs[:SUMMARY_EVENTS]:
            log(event_line(e))
        if len(evs) > SUMMARY_EVENTS and not verbose:
            log(f"  … and {len(evs) - SUMMARY_EVENTS} more, every one in events.json (--verbose lists them)")


def _why(exc: BaseException) -> str | None:
    """'interrupted' (Ctrl-C), 'terminated' (SIGTERM: the command line's Terminated, named
    here rather than imported, the library not depending on its front end), else None.

    The signal's exception may be the cause of the one that arrives (raised inside a C
    extension's callback it comes out as SystemError from CasADi's ``DM.__array__``): the
    chain of causes is read."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, KeyboardInterrupt):
            return "interrupted"
        if type(exc).__name__ == "Terminated":
            return "terminated"
        exc = exc.__cause__ or exc.__context__
    return None


def _stored_rows(points: list[SweepPoint], out: Path) -> dict[str, dict]:
    """id -> row of every point stored in `out` (a complete, matching file)."""
    rows = {}
    for pt in points:
        path = out / "points" / f"{pt.id}.nc"
        done = _stored(pt, path) if path.exists() else None
        if done is not None:
            rows[pt.id] = done[0]
    return rows


def _stopped(exc: BaseException, points: list[SweepPoint], out: Path, log) -> None:
    """The sweep stops on `exc`: ``sweep.csv`` for the points stored so far (a second
    Ctrl-C does not cut this short), and what to do next."""
    with deferred():
        _clean_temporaries(out)             # of writers stopped mid-file (the workers are stopped by now)
        rows = sorted(_stored_rows(points, out).values(), key=lambda r: (r["params"], r["per_turn"], r["T"]))
        write_sweep_table(out / "sweep.csv", rows)
    why = _why(exc) or "stopped"
    try:
        log(f"sweep: {why}; {len(rows)} of {len(points)} points are finished, stored and listed in "
            f"{out / 'sweep.csv'}; run the same command again to resume")
    except Exception:
        pass


def _event_groups(brackets: list[dict], workers: int) -> list[list[dict]]:
    """The brackets as tasks: those of one chain together, in order of T (:func:`_locate_chain`).

    A chain's changes of P are predicted from the ones before (:func:`_hint`), so a chain is
    one task; with fewer chains than workers each chain is cut into contiguous pieces, one
    per worker (each piece's first change of P is located without a prediction).
    """
    chains: dict[str, list[dict]] = {}
    for br in brackets:
        chains.setdefault(br["a"]["id"] if br["kind"] != "structure" else br.get("chain", ""), []).append(br)
    groups = []
    pieces = max(1, -(-max(1, workers) // max(1, len(chains))))
    for brs in chains.values():
        brs.sort(key=lambda b: b["a"]["T"])
        n = min(pieces, len(brs))
        groups += [g for g in (brs[i * len(brs) // n:(i + 1) * len(brs) // n] for i in range(n)) if g]
    return groups


def _events(rows: list[dict], points: list[SweepPoint], out: Path, warm: bool, workers: int, scheduler, log,
            verbose: bool = False) -> tuple[int, list[dict]]:
    """Locate the events (or reuse ``events.json``); return the number of trials solved and the events."""
    key = _events_key(rows, warm, EVENT_TOL)
    if _events_current(out, key):
        log("events: the points are unchanged since events.json was written; reused")
        return 0, read_events(out / "events.json")
    brackets = _brackets(rows, points)
    if brackets:
        log(f"locating {len(brackets)} event(s): on the fitted system where it applies, else by "
            f"bisection in T (to {EVENT_TOL:g})")
    evs, solved, k = [], 0, 0
    tasks = [(grp, str(out), warm) for grp in _event_groups(brackets, workers)]
    with closing(_run_tasks(_locate_chain, tasks, workers, scheduler, log, lambda: _stored_count(out))) as results:
        for group in results:
            for e, n in group:
                k += 1
                solved += n
                if e is not None:
                    evs.append(e)
                    if verbose:
                        log(f"event {k}/{len(brackets)}:" + event_line(e)[1:])
    evs.sort(key=lambda e: (e["params"], e["per_turn"], e["T"]))
    write_events(out / "events.json", EVENT_TOL, evs)
    digest = hashlib.sha256((out / "events.json").read_bytes()).hexdigest()
    write_json(out / "trials" / "events.key", {"inputs": key, "events_sha256": digest})
    return solved, evs
