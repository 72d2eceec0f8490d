"""Runs in a results folder: following branches (``rodopt continue``) and tracing a special point
in the plane of two keys (``rodopt continue --event``) — their run keys, locks, journals,
resumes and files.  :mod:`rodopt.api` re-exports the public names."""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
import numpy as np

from ._version import versions
from . import arguments as arg
from .analysis import measure
from .build import as_config, build, build_problem, solve_config
from .config import Config, ConfigError
from .errors import FolderError, InputFileError, SolveError
from .folders import RunFolder
from .solution import Solution
from .workers import Words
from .workers import run_tasks as run_tasks_on_workers


def _start_solve(cfg: Config, setup, where: str, error: type, log) -> Solution:
    """The start of ``rodopt continue``: the configuration's own solve at `where`, or `error`."""
    if log is not None:
        log(f"continue: solving the start, {where} (T = {cfg.domain.T:g}, model {cfg.model.name}, "
            f"{cfg.mesh.per_turn} per turn)")
    sol = solve_config(cfg, setup.problem, setup.method, setup.options)
    if not sol.success:
        raise error(f"the start solve at {where} failed: {sol.status} after {sol.iterations} iterations; "
                    f"{sol.message}")
    return sol


#: Seconds between two progress lines of a continuation.
CONTINUATION_PROGRESS_SECONDS = 5.0

#: Branches a continuation follows by default (``--max-branches``): the start's and up to three
#: switched at bifurcation points.
DEFAULT_MAX_BRANCHES = 4


class ContinuationStartError(SolveError):
    """The start of a continuation failed: the solve at ``KEY = --from``, or the start point
    found from it (a singular start, a contact set that does not settle)."""

    prefix = "continue: "


@dataclass(frozen=True)
class ContinuationRun:
    """What :func:`continue_branch` computed, or found finished in its folder.

    Attributes
    ----------
    key : str
        The configuration key continued in.
    param_range : (float, float)
        ``(--from, --to)`` as given (the start first).
    rows : list of dict
        One per point of every branch: the columns of ``branches.csv``
        (:data:`rodopt.io.BRANCH_COLUMNS`).
    special_points : list of dict
        The records of ``special_points.json``.
    record : dict
        ``continuation.json``: the configuration at the start, key, range, options, versions,
        run key and summary.
    result : ContinuationResult or None
        The branches with their points' arrays; None when a finished run was reused.
    out : Path or None
        The folder written (None: nothing written).
    solved : bool
        False when a finished run with the same run key was found in `out` (nothing solved).
    """

    key: str
    param_range: tuple
    rows: list
    special_points: list
    record: dict
    result: object = None
    out: Path | None = None
    solved: bool = True

    @property
    def reached(self) -> bool:
        """Whether every branch ended at the ends of the range (or its start), not at a limit or a
        failure: the point limit (``--max-points``), the step limit, an escape, an invalid model, a
        non-regular event.  Each branch's ``reached`` and ``reason`` are in
        ``record['summary']['branch_ends']`` (for a run written before these keys, from its ends)."""
        from .continuation import reached_end
        ends = self.record.get("summary", {}).get("branch_ends", [])
        return all(e.get("reached", all(reached_end(x) for x in e.get("ends", ()))) for e in ends)


def _finite(name: str, value) -> float:
    if isinstance(value, bool):
        raise ConfigError(f"{name}: a boolean is not a number (got {value!r})")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected a number, got {value!r}") from None
    if not np.isfinite(v):
        raise ConfigError(f"{name}: must be a finite number, got {value!r}")
    return v


def _count(name: str, value, low: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ConfigError(f"{name}: expected an integer ≥ {low}, got {value!r}")
    return int(value)


#: The fields of a run record that make its run key (with the rodopt version).
_RUN_KEY_FIELDS = ("config", "key", "range", "options")
_CURVE_KEY_FIELDS = ("config", "event", "key", "key2", "range", "range2", "start", "start2", "method", "options")


def _run_key(record: dict, fields: tuple = _RUN_KEY_FIELDS) -> str:
    """A hash of the record's `fields` and the rodopt version: the same run is the same key."""
    import hashlib
    import json
    from ._version import __version__
    canon = json.dumps({k: record[k] for k in fields} | {"rodopt": __version__}, sort_keys=True,
                       separators=(",", ":"))
    return hashlib.sha256(canon.encode()).hexdigest()[:16]


def _finished(out: Path, run_key: str):
    """(record, rows, special points) of a finished run with this key in `out`, else None."""
    from .io import read_branches, read_continuation, read_special_points
    rec = RunFolder(out, "continuation").finished(run_key, read_continuation)
    if rec is None:
        return None
    try:        # a truncated or edited table: not finished, the run rebuilds it
        rows, sps = read_branches(out), read_special_points(out)
    except ValueError:
        return None
    if len(rows) != rec.get("summary", {}).get("points") or not all((out / r["file"]).is_file() for r in rows
                                                                    if r.get("file")):
        return None
    return rec, rows, sps


def _other_run(out: Path, run_key: str, name: str = "continuation.json", read=None) -> dict | None:
    """The record (file `name`, read by `read`) of a finished run with another key in `out`, which a
    new run must not overwrite."""
    from .io import read_continuation
    if not (out / name).is_file():
        return None
    return RunFolder(out, "curve" if name == "curve.json" else "continuation").other_run(
        run_key, read or read_continuation)


def _point_rows(res, problem_at, kind: str, files: bool) -> list[dict]:
    """The rows of ``branches.csv``: the result's table, the contact structure of each point
    (:func:`rodopt.analysis.measure` on the point's exact multipliers, no polish; 2 ms a point of
    41 nodes), u at mid-domain."""
    from .io import analysis_summary, point_file
    table = res.table()
    pts = [p for b in res.branches for p in b.points]
    rows = []
    for i, p in enumerate(pts):
        mesh = p.mesh if p.mesh is not None else res.mesh        # in domain.T each point has its own
        row = {k: (v[i].item() if hasattr(v[i], "item") else v[i]) for k, v in table.items()}
        row.update(cone_exact=bool(p.stability.cone_exact), morse_exact=bool(p.stability.morse_exact),
                   u_mid=float(np.interp(0.5 * mesh.T, mesh.x, p.u)), dparam_ds=float(p.dparam_ds), special=p.special,
                   newton_iterations=int(p.newton_iterations),
                   file=point_file(row["branch"], row["point"]) if files else None)
        if kind == ">=":
            sol = res.solution(p)
            # multipliers within the certificate's sign tolerance of 0 are 0 (a weakly active
            # window carries f ≈ 1e-32 from the linear solve: no atom)
            f = np.where(np.abs(sol.force) <= sol.tolerances.multiplier_sign(float(np.abs(sol.force).max(initial=0))),
                         0.0, sol.force)
            prob = problem_at(p.param)
            if p.constraints:           # the contact analysis runs on b − τq (Problem.effective)
                prob = prob.effective(p.constraints)
            an = measure(prob, replace(sol, force=f), polish_multipliers=False)
            c = analysis_summary(an)["contact"]
            row.update(case=c["case"], P=c["P"], p=c["p"], x0=c["x0"], x1=c["x1"], G=c["G"], atoms=len(c["atoms"]))
        else:   # '=': every window held, signed multipliers (no contact force); 'none': no windows
            row.update(case="equality" if kind == "=" else "none", P=None, p=None, x0=None, x1=None, G=None,
                       atoms=0)
        rows.append(row)
    return rows


def _special_records(res, files: bool) -> list[dict]:
    from .io import point_file
    out = []
    for sp_ in res.special_points:
        d = sp_.to_dict()
        d["file"] = point_file(sp_.branch, sp_.point) if files else None
        out.append(d)
    return out


def _reached(branch) -> dict:
    """``reached`` (both ends of the branch are ends of the range, or its start) and ``reason``
    (None when reached, else why it stopped short: its ends that are a limit or a failure)."""
    from .continuation import reached_end
    short = [e for e in branch.ends if not reached_end(e)]
    return {"reached": not short, "reason": " / ".join(short) if short else None}


def _summary(res, rows: list[dict], start_solve: dict, seconds: float) -> dict:
    from .continuation import reached_end
    types = {t: sum(s.type == t for s in res.special_points) for t in ("fold", "bifurcation", "event")}
    return {"reached": all(reached_end(e) for b in res.branches for e in b.ends),
            "branches": len(res.branches), "points": len(rows), "special_points": types,
            "uncertified_points": sum(not r["certified"] for r in rows),
            "branch_ends": [{"branch": b.id, "parent": b.parent, "origin": b.origin, "points": len(b.points),
                             "param_min": float(b.param.min()), "param_max": float(b.param.max()),
                             "ends": list(b.ends), **_reached(b)} for b in res.branches],
            "start_solve": dict(start_solve), "continuation_seconds": res.seconds, "seconds": seconds,
            "resumed_points": int(res.resumed)}


class _ContinuationProgress:
    """Progress lines from :func:`rodopt.continuation.follow_branch`'s callback, every few seconds."""

    def __init__(self, log, key: str):
        import time
        self.log, self.key, self.time = log, key, time.monotonic
        self.t0 = self.last = self.time()

    def __call__(self, info: dict) -> None:
        now = self.time()
        if self.log is None or now - self.last < CONTINUATION_PROGRESS_SECONDS:
            return
        self.last = now
        types = ", ".join(f"{n} {t}{'s' if n > 1 else ''}" for t, n in sorted(info["types"].items()))
        self.log(f"  ... {info['points']} points, {info['special_points']} special point(s)"
                 + (f" ({types})" if types else "") + f"; branch {info['branch']} at {self.key} = "
                 f"{info['param']:.6g} ({now - self.t0:.0f} s)")


def _write_run(out: Path, cfg: Config, key: str, res, rows: list[dict], specials: list[dict], record: dict,
               log) -> None:
    """The files of a continuation folder: each point, then branches.csv and special_points.json, and
    continuation.json last (a folder without it, or with complete false, is an unfinished run)."""
    import re
    from .build import with_value
    from .io import point_file, write_branches, write_continuation, write_solution, write_special_points
    vers = versions()
    data = cfg.to_dict()
    pts = [p for b in res.branches for p in b.points]
    if log is not None and pts:
        log(f"  writing {len(pts)} point files to {out / 'points'}")
    for row, p in zip(rows, pts):
        point_cfg = with_value(cfg, key, p.param).to_dict() if key else data
        sol = replace(res.solution(p), config=point_cfg, versions=vers)
        # a point on the structure-fitted mesh (in T) stores the residues and counts of its mesh
        write_solution(out / point_file(row["branch"], row["point"]), sol,
                       extra_info={"continuation_row": {k: row[k] for k in ("branch", "point", "param", "kind")}},
                       mesh=p.mesh)
    keep = {Path(r["file"]).name for r in rows}
    for f in (out / "points").glob("*.nc") if (out / "points").is_dir() else []:
        if re.fullmatch(r"\d+_\d+\.nc", f.name) and f.name not in keep:
            f.unlink()          # a point of an unfinished earlier run in this folder
    write_branches(out / "branches.csv", rows)
    write_special_points(out / "special_points.json", specials)
    write_continuation(out / "continuation.json", record)


@contextmanager
def _run_folder(out: Path | None, lock, kind: str):
    """Hold the output folder of ``rodopt continue`` (`kind` 'continuation') or its ``--event``
    form ('curve') for the block (:meth:`rodopt.folders.RunFolder.hold`).

    The folder is created if missing and held with ``lock(out)`` (the sweeps' folder lock, from
    the command line), under which its kind is checked again and what killed writers left is
    removed first; its kind is written first; a folder this run created and left empty (a failed
    start, an interrupt) is removed again.  Nothing without `out`.
    """
    if out is None:
        yield
        return
    with RunFolder(out, kind).hold(lock, _clean_continuation_temporaries if lock is not None else None):
        yield


def _clean_continuation_temporaries(out: Path) -> None:
    from .io import PROGRESS_DIR
    progress = out / PROGRESS_DIR
    halves = [d for d in progress.iterdir() if d.is_dir()] if progress.is_dir() else []
    for folder in (out, out / "points", progress, *halves):
        if folder.is_dir():
            for f in folder.glob(".*.tmp"):
                try:
                    f.unlink()
                except OSError:
                    pass


def continue_branch(config, key: str, start: float, stop: float, out=None, *, max_branches: int = DEFAULT_MAX_BRANCHES,
                    ds: float | None = None, max_points: int | None = None, max_jump: float | None = None,
                    options=None, log=None,
                    lock=None, workers: int = 1, scheduler: str | None = None, runner=None,
                    verbose: bool = False) -> ContinuationRun:
    """Continue the solution of a configuration in one of its keys, from KEY = `start` to `stop` (``rodopt continue``).

    The configuration is solved at KEY = `start` with its own method (``solver.method``,
    ``solver.initial_guess``: a solution file continues from it); from that solution
    :func:`rodopt.continuation.follow_branch` follows the branch of discrete KKT points with
    exact windows, on the configuration's fixed mesh (in ``domain.T`` on the shift-closed mesh
    of each T: cell by cell of the mesh, each point carried over the boundaries between cells,
    :doc:`/user_guide/continuation`), while KEY stays in [`start`, `stop`]
    (around the folds inside it), locates folds, bifurcations and contact events, computes the
    stability and the Morse index of every point, and switches branches at the bifurcation
    points (at most `max_branches` branches).  Each point's contact structure (case, P, x0, …)
    is measured from its exact multipliers (:func:`rodopt.analysis.measure`, about 2 ms a point).

    Parameters
    ----------
    config : Config, dict or path
    key : str
        ``model.params.NAME``, ``domain.u_left``, ``domain.u_right``, ``domain.ends`` (both end
        values) or ``domain.T`` (the range above h = window / nodes per turn: the mesh of a
        shorter domain has no free node); :func:`rodopt.build.continuation_family`.
    start, stop : float
        The start value (``--from``) and the other end of the range (``--to``); either order.
    out : path, optional
        Write ``points/<branch>_<k>.nc``, ``branches.csv``, ``special_points.json`` and
        ``continuation.json`` there (:doc:`/user_guide/outputs`).  A folder holding the finished
        run of the same run key (the hash of the configuration at `start`, the key, the range,
        the options and the rodopt version) is read back and nothing is solved; a folder
        holding a finished run of another key is refused.  While the run goes on, its start
        solve and every accepted point are kept in ``progress/`` (each file written
        atomically); an interrupted run (Ctrl-C, SIGTERM, a killed process) called again with
        the same arguments goes on from there: the halves of branches that ended are read back,
        an unfinished one continues from its last stored point, and the files are those of a
        run never interrupted.  ``progress/`` is removed once the files are written; one of
        another run key is refused.
    max_branches : int
        At most this many branches (1: no branch switching).
    ds : float, optional
        The first arclength step (:attr:`~rodopt.continuation.ContinuationOptions.ds`).
    max_points : int, optional
        At most this many steps per direction of each branch
        (:attr:`~rodopt.continuation.ContinuationOptions.max_steps`).
    max_jump : float, optional
        Where a branch has no continuation past a contact event, go on onto the nearby KKT
        point when its energy is within this (relative) of the predictor's
        (:attr:`~rodopt.continuation.ContinuationOptions.max_jump`; default 0: the branch ends).
    options : ContinuationOptions, optional
        Default: the library's with ``tol`` = ``solver.tol``; `ds`, `max_points` and `max_jump`
        override it.
    log : callable, optional
        Called with progress lines (``print`` for the command line); None is silent.
    lock : callable, optional
        ``lock(folder)`` → a context manager held while `out` is read and written (the command
        line passes the sweeps' folder lock); also removes what killed writers left there.
    workers : int
        Worker processes for the branches switched onto at bifurcation points (1: all in this
        process, in order).  The switches the serial run would make next, while there is room
        for branches, are followed at the same time, one task each; the bifurcation points found
        on them make the next wave.  The branches, their numbers and the special points are
        those of the serial run.
    scheduler : str, optional
        Address of a dask.distributed scheduler (``tcp://host:port``) to run those tasks on;
        `workers` is then unused.  The workers need `out` on a file system they share.
    runner : callable, optional
        ``runner(fn, tasks, workers, scheduler, log, stored, words)`` yielding ``fn(*task)``
        for each task as it finishes; default: :func:`rodopt.workers.run_tasks` (a local
        process pool, or Dask, as sweeps use; it survives lost workers).
    verbose : bool
        Log every special point in full.  Default: each contact event in one line of at most
        :data:`SUMMARY_LINE_CHARS` characters, and past :data:`SUMMARY_EVENTS` of them a count of
        the others (every one is in ``special_points.json`` and ``run.special_points``); folds and
        bifurcations always in full.

    Returns
    -------
    ContinuationRun

    Raises
    ------
    ConfigError
        A bad configuration, key, range or option, before anything is solved or written.
    ContinuationStartError
        The solve at KEY = `start` failed (nothing is written).

    Examples
    --------
    >>> cfg = {"model": {"name": "double-well", "params": {"alpha": 1}},
    ...        "domain": {"T": 1, "u_left": 0, "u_right": 0}, "mesh": {"per_turn": 20}}
    >>> run = continue_branch(cfg, "model.params.alpha", 1, 8, max_branches=2)
    >>> [(s["type"], round(s["param"], 3), s["symmetry"]) for s in run.special_points]
    [('bifurcation', 4.945, 'symmetric')]
    """
    where = "continue_branch"
    arg.require(key, str, where, "key", "a configuration key such as 'model.params.alpha' or 'domain.T'")
    # the types here; the values (finite, in range) below, in the command line's words
    arg.real(start, where, "start")
    arg.real(stop, where, "stop")
    arg.integer(max_branches, where, "max_branches")
    arg.real(ds, where, "ds", none=True)
    arg.integer(max_points, where, "max_points", none=True)
    arg.real(max_jump, where, "max_jump", none=True)
    arg.integer(workers, where, "workers")
    arg.flag(verbose, where, "verbose")
    import time
    from dataclasses import asdict
    from .build import check_continuation_key, continuation_family, with_value
    from .config import check_output_dir
    from .continuation import ContinuationOptions
    t0 = time.perf_counter()
    cfg = as_config(config)
    a, b = _finite("--from (start)", start), _finite("--to (stop)", stop)
    if a == b:
        raise ConfigError(f"--from/--to: the range [{a:g}, {b:g}] is empty; give two different values")
    max_branches = _count("--max-branches", max_branches)
    workers = _count("--workers", workers)
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler.strip()):
        raise ConfigError(f"--scheduler: expected an address such as tcp://host:8786, got {scheduler!r}")
    opts = options if options is not None else ContinuationOptions(tol=cfg.solver.tol)
    if ds is not None:
        ds = _finite("--ds", ds)
        if ds <= 0:
            raise ConfigError(f"--ds: the arclength step must be > 0, got {ds!r}")
        opts = replace(opts, ds=ds, ds_max=max(opts.ds_max, ds), ds_min=min(opts.ds_min, ds))
    if max_points is not None:
        opts = replace(opts, max_steps=_count("--max-points", max_points))
    if max_jump is not None:
        jump = _finite("--max-jump", max_jump)
        if jump < 0:
            raise ConfigError(f"--max-jump: a relative energy difference must be >= 0, got {max_jump!r}")
        opts = replace(opts, max_jump=jump)
    check_continuation_key(cfg, key)
    cfg_a = with_value(cfg, key, a)
    try:
        cfg_b = with_value(cfg, key, b)
        if key in ("constraint.length", "constraint.shortening"):
            build_problem(cfg_b)            # a length no u meets (≤ 2πrT) at the end of the range
    except ConfigError as exc:
        raise ConfigError(f"{exc} (at --to {b:g}, the end of the range)") from None
    if key == "domain.T":
        w = cfg.constraint.window
        h = w / max(1, int(round(cfg.mesh.per_turn * w)))
        if min(a, b) <= h * 1.01:
            raise ConfigError(f"--from/--to: continuation in domain.T needs T > h = {h:g} (the mesh spacing: the "
                              f"mesh of a domain shorter than h has no free node), got the range "
                              f"[{min(a, b):g}, {max(a, b):g}]")
    problem_at = continuation_family(cfg_a, key)       # the problem at `start` built once: the mesh, checks
    setup = build(cfg_a)                                # the start's method (a guess file read and matched)
    data = cfg_a.to_dict()
    data["output"]["dir"] = None
    record = {"config": data, "key": key, "range": [a, b], "start": a,
              "options": {**asdict(opts), "max_branches": max_branches}}
    record["run_key"] = _run_key(record)
    if out is not None:
        out = check_output_dir(out, "--out")
        RunFolder(out, "continuation").check()      # a sweep, a curve, a solve: refused, interrupted ones too
        other = _other_run(out, record["run_key"])
        if other is not None:
            raise FolderError(f"--out {str(out)!r} holds the finished continuation of another run ({other.get('key')} "
                             f"over {other.get('range')}, run key {other.get('run_key')}); give another folder or "
                             f"remove it")
    with _run_folder(out, lock, "continuation"):
        if out is not None:
            done = _finished(out, record["run_key"])
            if done is not None:
                rec, rows, sps = done
                if log is not None:
                    log(f"continue: {out} holds this finished run (run key {rec['run_key']}): "
                        f"{rec['summary']['points']} points, {len(sps)} special point(s); nothing solved")
                _drop_progress(out)     # left by a run stopped after its last file was written
                return ContinuationRun(key, (a, b), rows, sps, rec, None, out, False)
            if _other_run(out, record["run_key"]) is not None:
                raise FolderError(f"--out {str(out)!r}: another finished continuation appeared there")
        journal = _progress(out, record["run_key"]) if out is not None else None
        return _continue(cfg_a, setup, key, a, b, problem_at, opts, max_branches, log, record, t0, out,
                         journal, workers, scheduler, runner, verbose, step=ds)


def _progress(out: Path, run_key: str) -> dict | None:
    """The record of ``out/progress`` when it holds the unfinished run of this run key (resumed),
    else None.  Progress of another run key is refused, as a finished run of another key is: it
    may be hours of work, and only its own command can resume it."""
    from .io import PROGRESS_DIR, PROGRESS_FILE, read_progress
    folder = out / PROGRESS_DIR
    if not folder.is_dir():
        return None
    if not (folder / PROGRESS_FILE).is_file():
        # journal.json is written before any point: without it only a start is there, or nothing
        _drop_progress(out)
        return None
    try:
        rec = read_progress(folder)
    except ValueError as exc:
        raise InputFileError(f"--out {str(out)!r} holds progress this rodopt cannot read ({exc}); give another folder "
                         f"or remove {str(folder)!r}") from None
    if rec.get("run_key") != run_key:
        raise FolderError(f"--out {str(out)!r} holds the unfinished continuation of another run ({rec.get('key')} over "
                         f"{rec.get('range')}, run key {rec.get('run_key')}): run that command again to finish it, "
                         f"or remove {str(folder)!r} to start this one there, or give another folder")
    return rec


def _drop_progress(out: Path) -> None:
    import shutil
    from .io import PROGRESS_DIR
    shutil.rmtree(out / PROGRESS_DIR, ignore_errors=True)


def _stored_start(folder: Path | None, journal: dict | None):
    """The start solution's (u, force) kept in ``progress/start.npz``, or None."""
    from types import SimpleNamespace
    from .io import read_arrays
    if folder is None or journal is None or not isinstance(journal.get("start_solve"), dict):
        return None
    try:
        _, arr = read_arrays(folder / "start.npz")
        return SimpleNamespace(u=np.asarray(arr["u"], float), force=np.asarray(arr["force"], float))
    except (ValueError, KeyError):
        return None


#: Families a worker process has built, by their configuration (the tasks of one run share one).
_WORKER_FAMILIES: dict = {}


def _switch_worker(family: dict, lam_lo: float, lam_hi: float, options, payload, journal, name: str):
    """One branch switch in a worker process (:func:`rodopt.continuation.switch_task`): the family
    rebuilt from the configuration, since only configurations and arrays travel."""
    import json
    from .build import continuation_family
    from .continuation import switch_task
    from .io import ProgressFolder
    tag = json.dumps(family, sort_keys=True, default=str)
    if tag not in _WORKER_FAMILIES:
        _WORKER_FAMILIES.clear()
        _WORKER_FAMILIES[tag] = continuation_family(Config.from_dict(family["config"]), family["key"])
    return name, switch_task(_WORKER_FAMILIES[tag], family["lam0"], lam_lo, lam_hi, options, payload,
                             ProgressFolder(journal) if journal is not None else None, name)


#: How the worker pool and the folder lock name a continuation run in their messages.
CONTINUE_WORDS = Words("continue", "continuation", "branch switches",
                       "the points followed so far are kept in progress/", "the points already stored are kept")


def _switch_runner(cfg_a, key, a, lo, hi, opts, folder, workers, scheduler, runner, log):
    """follow_branch's `switch_runner`: each batch of branch switches as tasks of `runner`."""
    from contextlib import closing
    run_tasks = runner if runner is not None else run_tasks_on_workers
    data = cfg_a.to_dict()
    data["output"]["dir"] = None
    family = {"config": data, "key": key, "lam0": a}
    journal = str(folder.resolve()) if folder is not None else None     # a Dask worker has its own working dir
    say = log

    def stored() -> int:       # results on disk: the pool tells a loss from progress by it
        return sum(1 for _ in folder.rglob("*.npz")) if folder is not None else 0

    def switch_runner(tasks):
        jobs = [(family, lo, hi, opts, payload, journal, name) for name, payload in tasks]
        if say is not None:
            say(f"  ... {len(jobs)} branch switches at once on "
                + (f"the dask cluster at {scheduler}" if scheduler else f"{min(workers, len(jobs))} worker process(es)"))
        with closing(run_tasks(_switch_worker, jobs, workers, scheduler, say, stored, CONTINUE_WORDS)) as results:
            yield from results
    return switch_runner


#: Without ``verbose``, a contact event's summary line is cut to this many characters, and past
#: this many contact events the others are counted, not listed (a walk across the nodes makes one
#: event per node: the rod in T prints hundreds).
SUMMARY_LINE_CHARS, SUMMARY_EVENTS = 120, 10


def _short(line: str, verbose: bool) -> str:
    return line if verbose or len(line) <= SUMMARY_LINE_CHARS else line[:SUMMARY_LINE_CHARS - 1] + "…"


def _continue(cfg_a, setup, key, a, b, problem_at, opts, max_branches, log, record, t0, out, journal=None,
              workers: int = 1, scheduler: str | None = None, runner=None, verbose: bool = False,
              step: float | None = None) -> ContinuationRun:
    """Solve the start (or read it from ``progress/``), follow the branches (journaled in ``progress/``
    when writing a folder), measure the points, write the folder (under its lock).  In ``domain.T``
    a problem in :func:`rodopt.fitted_continuation.fitted_scope` is followed on the fitted system
    (`step` apart in T; rerun from the stored start when resumed: it costs seconds)."""
    import time
    from .continuation import follow_branch
    from .io import PROGRESS_DIR, PROGRESS_FILE, ProgressFolder, write_arrays, write_progress
    folder = out / PROGRESS_DIR if out is not None else None
    lo, hi = min(a, b), max(a, b)
    start = _stored_start(folder, journal)
    if start is not None:
        start_solve = journal["start_solve"]
        if log is not None:
            stored = sum(1 for _ in folder.glob("*/*.npz"))
            log(f"continue: resuming the unfinished run in {out} (run key {record['run_key']}): the start solve and "
                f"{stored} point(s) are stored in {folder}; following on towards {key} = {b:g}")
    else:
        sol = _start_solve(cfg_a, setup, f"{key} = {a:g}", ContinuationStartError, log)
        start = sol
        start_solve = {"status": sol.status, "method": sol.method, "iterations": sol.iterations,
                       "energy": sol.energy}
        if folder is not None:
            _drop_progress(out)         # a start without its journal: superseded by this one
            # the start first, the journal that names it second: a journal always has its start
            write_arrays(folder / "start.npz", {}, {"u": sol.u, "force": sol.force})
            write_progress(folder / PROGRESS_FILE, {"run_key": record["run_key"], "key": key, "range": [a, b],
                                                    "start_solve": start_solve})
        if log is not None:
            log(f"  start solved: {sol.status}, energy {sol.energy:.10g}; following the branch towards {key} = {b:g}"
                f" (at most {max_branches} branch{'es' if max_branches > 1 else ''})")
    parallel = (workers > 1 or scheduler is not None) and max_branches > 2
    switches = _switch_runner(cfg_a, key, a, lo, hi, opts, folder, workers, scheduler, runner, log) if parallel \
        else None
    from .fitted_continuation import continue_in_T, fitted_scope
    fitted = False
    if key == "domain.T" and opts.max_jump == 0:          # --max-jump is the cell-by-cell continuation's
        if not isinstance(start, Solution) and not problem_at.problem.convex and np.size(start.force) and \
                float(np.max(start.force)) > 0:
            # resumed: a nonconvex branch on the fitted system starts from the start's solve (the same again)
            start = _start_solve(cfg_a, setup, f"{key} = {a:g}", ContinuationStartError, None)
        fitted = fitted_scope(problem_at.problem, start, b > a) is None
    try:
        if fitted:
            if log is not None:
                log("  on the structure-fitted system: the atoms of f are nodes that move with T, so the events are "
                    "the continuum's (onset, point → interval, changes of P), each solved for at this resolution and "
                    "at half of it")
            # the start solved again by follow_T (not taken from the config's solve): a resumed run is then
            # the same run
            res, problem_at = continue_in_T(problem_at, a, b, None if problem_at.problem.convex else start,
                                            options=opts, dT=step, progress=_ContinuationProgress(log, key))
        else:
            res = follow_branch(problem_at, a, lo, hi, start, options=opts, direction=1 if b > a else -1,
                                max_branches=max_branches, progress=_ContinuationProgress(log, key),
                                journal=ProgressFolder(folder) if folder is not None else None,
                                switch_runner=switches)
    except (RuntimeError, ValueError) as exc:
        if str(exc).startswith("continuation start"):
            raise ContinuationStartError(f"the start point at {key} = {a:g}: {exc}") from None
        raise
    if log is not None:
        for note in res.notes:
            log(f"  note: {note.replace('λ', key)}")
    kind = setup.problem.kind if setup.problem.constrained else "none"
    rows = _point_rows(res, problem_at, kind, files=out is not None)
    specials = _special_records(res, files=out is not None)
    record = {**record, "complete": True, "versions": versions(),
              "summary": {**_summary(res, rows, start_solve, time.perf_counter() - t0), "workers": workers,
                          "scheduler": scheduler, "system": "fitted" if fitted else "mesh"}}
    # the files first, then what is said about them (a printing error never costs the result)
    if out is not None:
        _write_run(out, cfg_a, key, res, rows, specials, record, log)
        _drop_progress(out)             # continuation.json is written: the run is finished
    if log is not None:
        n = record["summary"]["special_points"]
        for e in record["summary"]["branch_ends"]:
            if not e["reached"]:        # said first: the run is not what --to asked for
                log(f"continue: STOPPED SHORT of {key} = {b:g}: branch {e['branch']} ends over "
                    f"[{e['param_min']:.6g}, {e['param_max']:.6g}]: {e['reason'].replace('λ', key)}"
                    + (" (--max-points N raises the limit)" if "point limit" in e["reason"] else ""))
        log(f"continue: {len(res.branches)} branch(es), {len(rows)} points, {n['fold']} fold(s), "
            f"{n['bifurcation']} bifurcation(s), {n['event']} contact event(s) in {res.seconds:.1f} s")
        seen = 0
        for s in specials:
            seen += s["type"] == "event"
            if s["type"] == "event" and seen > SUMMARY_EVENTS and not verbose:
                continue
            sym = f", {s['symmetry']}" if s["type"] == "bifurcation" else ""
            line = (f"  {s['type']:<11} {key} = {s['param']:.10g} ± {s['error']:.1g} (branch {s['branch']}{sym})"
                    + (f": {s['detail']}" if s.get("detail") else ""))
            log(_short(line, verbose) if s["type"] == "event" else line)      # folds and bifurcations in full
        if seen > SUMMARY_EVENTS and not verbose:
            log(f"  … and {seen - SUMMARY_EVENTS} more contact events, every one in "
                + (f"{out / 'special_points.json'}" if out is not None else "run.special_points")
                + " (--verbose lists them)")
        for e in record["summary"]["branch_ends"]:
            log(f"  branch {e['branch']}: {e['points']} points over [{e['param_min']:.6g}, {e['param_max']:.6g}]; "
                f"ends: {e['ends'][0].replace('λ', key)} / {e['ends'][1].replace('λ', key)}")
    if out is not None and log is not None:
        log(f"  wrote {out / 'branches.csv'}, {out / 'special_points.json'}, {out / 'continuation.json'}"
            + (f" ({res.resumed} point(s) read back from the interrupted run)" if res.resumed else ""))
    return ContinuationRun(key, (a, b), rows, specials, record, res, out, True)


def _structure_name(case: str, P: int) -> str:
    """A region's name from :func:`rodopt.twoparam.contact_structure`'s (case, P)."""
    return {"none": "no contact", "point": "contact at a point"}.get(case, f"contact, P = {P}" if case == "interval"
                                                                    else f"contact in {P} pieces")


def _curve_sides(cfg_a, key, key2, a, b, mu0, sol, curve, problem_at2) -> dict | None:
    """The contact structure on each side of a curve at KEY2 = μ₀: at the start (KEY = `a`, solved
    already) and a little past the curve towards `b` (one solve at a twentieth of the way from the
    curve to `b`): what :func:`rodopt.plot.figure_curve` names its regions by.  None when the
    solve past the curve fails or the problem has no windows."""
    from .twoparam import contact_structure
    from .build import with_value
    if len(curve) == 0:
        return None
    lam_c = float(np.interp(mu0, *(np.asarray(v)[np.argsort(curve.mu)] for v in (curve.mu, curve.lam))))
    past = lam_c + 0.05 * (b - lam_c)
    tol = cfg_a.solver.tol
    try:
        here = contact_structure(problem_at2(a, mu0), sol.u, sol.force, tol)
        cfg_p = with_value(cfg_a, key, past)
        setup = build(cfg_p)
        other = solve_config(cfg_p, setup.problem, setup.method, setup.options)
        if not other.success:
            return None
        there = contact_structure(problem_at2(past, mu0), other.u, other.force, tol)
    except (ConfigError, RuntimeError, ValueError):
        return None
    return {"key2": float(mu0), "start": {"key": float(a), "case": here[0], "P": int(here[1]),
                                           "name": _structure_name(*here)},
            "past": {"key": float(past), "case": there[0], "P": int(there[1]), "name": _structure_name(*there)}}


# ---------------------------------------------------------------------------
# two-parameter continuation of an event (``rodopt continue --event``)
# ---------------------------------------------------------------------------

#: The events ``rodopt continue --event`` traces (:func:`rodopt.twoparam.trace_special_point`'s kinds).
TRACE_EVENTS = ("onset", "interval", "p-change", "fold", "bifurcation")


class TraceError(SolveError):
    """A two-parameter continuation failed: the start solve, or no event of the kind along KEY
    in its range (nothing is written)."""

    prefix = "continue: "


@dataclass(frozen=True)
class TraceRun:
    """What :func:`trace_event` computed, or found finished in its folder.

    Attributes
    ----------
    curve : EventCurve
        The curve in the (KEY2, KEY) plane (:class:`rodopt.twoparam.EventCurve`; read back from
        ``curve.csv`` and ``curve.json`` when a finished run was reused: then ``u`` has no columns).
    table : dict
        The columns of ``curve.csv``: KEY2, KEY, ``error``, ``energy``.
    record : dict
        ``curve.json``: the configuration at the start, event, keys, ranges, method, options,
        versions, run key and summary (cost, tolerance, ends).
    out : Path or None
        The folder written (None: nothing written).
    solved : bool
        False when a finished run with the same run key was found in `out` (nothing solved).
    problem_at2 : callable or None
        (λ, μ) ↦ Problem of the two keys (:func:`rodopt.build.continuation_family2`), for a
        phase diagram.
    """

    curve: object
    table: dict
    record: dict
    out: Path | None = None
    solved: bool = True
    problem_at2: object = None


def _curve_other(out: Path, run_key: str) -> dict | None:
    """:func:`_other_run` for a two-parameter curve folder (``curve.json``)."""
    from .io import read_curve_record
    return _other_run(out, run_key, "curve.json", read_curve_record)


def _curve_finished(out: Path, run_key: str):
    from .io import read_curve, read_curve_record
    rec = RunFolder(out, "curve").finished(run_key, read_curve_record)
    if rec is None:
        return None
    try:        # a truncated or edited table: not finished, the run rebuilds it
        curve = read_curve(out)
    except ValueError:
        return None
    return (rec, curve) if len(curve) == rec.get("summary", {}).get("points") else None


def trace_event(config, event: str, key: str, key2: str, range2, range=None, out=None, *, method: str = "auto",
                options=None, log=None, lock=None) -> TraceRun:
    """Trace where `event` happens in the (KEY2, KEY) plane as `key2` runs over `range2` (``rodopt continue --event``).

    The configuration is solved at KEY = ``range[0]`` (its own method: ``solver.method``,
    ``solver.initial_guess``) with KEY2 at its configured value μ₀; from there the branch is
    followed along KEY towards ``range[1]`` until the first `event` is met and located
    (:func:`rodopt.twoparam.trace_special_point`), and the event is then followed while KEY2
    runs over `range2` both ways from μ₀: the curve KEY*(KEY2).

    Parameters
    ----------
    config : Config, dict or path
    event : str
        ``'onset'`` (contact sets in), ``'interval'`` (a point of contact becomes an interval),
        ``'p-change'`` (the P of an interval changes), ``'fold'`` or ``'bifurcation'``.
    key, key2 : str
        The continuation keys (:func:`rodopt.build.continuation_keys`): KEY along which the
        event is located, KEY2 along which it is followed; different; ``domain.T`` as either runs
        on the fitted system (:func:`rodopt.fitted_curves.trace_config_curve`).
    range2 : (float, float)
        ``(--from2, --to2)``: the range of KEY2; the configured value of KEY2 must lie in it.
    range : (float, float), optional
        ``(--from, --to)``: the search starts at KEY = ``range[0]`` and runs towards ``range[1]``;
        the curve stops where it leaves [min, max] of it.  Default: none — ``range[1]`` must be
        given (there is no sensible default for where an event lies); ``range[0]`` defaults
        to the configured value of KEY (as ``range=(None, B)``).
    out : path, optional
        Write ``curve.csv`` and ``curve.json`` there (:doc:`/user_guide/outputs`).  A folder
        holding the finished run of the same run key (the hash of the configuration, the event,
        keys, ranges, method, options and the rodopt version) is read back and nothing is solved;
        a folder holding another run (a sweep, a one-parameter continuation, another curve) is
        refused.
    method : {'auto', 'extended', 'relocate'}
        ``'auto'``: the extended system where it applies, re-location otherwise.
    options : CurveOptions, optional
        Default: the library's (:class:`rodopt.twoparam.CurveOptions`).
    log : callable, optional
        Called with progress lines (``print`` for the command line); None is silent.
    lock : callable, optional
        ``lock(folder)`` → a context manager held while `out` is read and written.

    Returns
    -------
    TraceRun

    Raises
    ------
    ConfigError
        A bad configuration, event, key, range or option, before anything is solved or written.
    TraceError
        The start solve failed, or no `event` lies along KEY in `range` (nothing is written).

    Examples
    --------
    The contact onset of a = 1/2, b = k(u + 1)²/2 on T = 3 in the end value, as k varies:

    >>> cfg = {"model": {"name": "custom", "params": {"k": 1}, "a": "1/2", "b": "k*(u+1)^2/2"},
    ...        "domain": {"T": 3}, "mesh": {"per_turn": 10}}
    >>> run = trace_event(cfg, "onset", "domain.ends", "model.params.k", (0.5, 2), range=(4, 0))
    >>> list(run.table), run.curve.method
    (['model.params.k', 'domain.ends', 'error', 'energy'], 'extended')
    >>> round(run.curve.lam_at(1.0), 3)          # the continuum's 1.25718, less C h²
    1.256
    """
    where = "trace_event"
    arg.require(event, str, where, "event", "an event name: 'onset', 'interval', 'p-change', 'fold' or 'bifurcation'")
    arg.require(key, str, where, "key", "a configuration key such as 'model.params.alpha'")
    arg.require(key2, str, where, "key2", "a configuration key such as 'domain.T'")
    arg.pair(range2, where, "range2")
    if range is not None:
        if isinstance(range, (str, bytes)) or not hasattr(range, "__len__") or len(range) != 2:
            raise (ValueError if hasattr(range, "__len__") and not isinstance(range, (str, bytes)) else TypeError)(
                f"{where}: range must be a pair (a, b) of numbers (a may be None: the configured value), got "
                f"{arg.got(range)}")
        arg.number(range[0], where, "range[0]", none=True)
        arg.number(range[1], where, "range[1]")
    arg.require(method, str, where, "method", "'auto', 'extended' or 'relocate'")
    import time
    from dataclasses import asdict
    from .build import check_continuation_keys2, config_value, continuation_family2, with_value
    from .config import check_output_dir
    from .twoparam import CurveOptions, trace_special_point
    t0 = time.perf_counter()
    cfg = as_config(config)
    if event not in TRACE_EVENTS:
        raise ConfigError(f"--event {event}: unknown event; expected one of {', '.join(TRACE_EVENTS)}")
    if method not in ("auto", "extended", "relocate"):
        raise ConfigError(f"--method {method}: expected auto, extended or relocate")
    from .fitted_curves import check_fitted_keys, fitted_family2, trace_config_curve
    fitted = "domain.T" in (key, key2)        # on the structure-fitted system (rodopt.fitted_curves)
    check_fitted_keys(cfg, key, key2, event, method) if fitted else check_continuation_keys2(cfg, key, key2)
    try:
        lo2, hi2 = range2
    except (TypeError, ValueError):
        raise ConfigError(f"--from2/--to2: expected two numbers, got {range2!r}") from None
    lo2, hi2 = _finite("--from2", lo2), _finite("--to2", hi2)
    if lo2 == hi2:
        raise ConfigError(f"--from2/--to2: the range [{lo2:g}, {hi2:g}] of {key2} is empty; give two different values")
    lo2, hi2 = min(lo2, hi2), max(lo2, hi2)
    a, b = (None, None) if range is None else range
    if b is None:
        raise ConfigError(f"--to: give the other end of the search along {key} (the event is located from --from "
                          f"towards --to)")
    a = config_value(cfg, key) if a is None else _finite("--from", a)
    b = _finite("--to", b)
    if a == b:
        raise ConfigError(f"--from/--to: the range [{a:g}, {b:g}] of {key} is empty; give two different values")
    mu0 = config_value(cfg, key2)
    if not lo2 <= mu0 <= hi2:
        raise ConfigError(f"--param2 {key2}: the configured value {mu0:g} lies outside [--from2, --to2] = "
                          f"[{lo2:g}, {hi2:g}]; set it inside with --set {key2}=VALUE")
    opts = options if options is not None else CurveOptions()
    cfg_a = with_value(cfg, key, a)
    for k, v, name in ((key, b, "--to"), (key2, lo2, "--from2"), (key2, hi2, "--to2")):
        try:
            with_value(cfg_a, k, v)
        except ConfigError as exc:
            raise ConfigError(f"{exc} (at {name} {v:g}, the end of the range of {k})") from None
    problem_at2 = (fitted_family2 if fitted else continuation_family2)(cfg_a, key, key2)
    setup = build(cfg_a)
    data = cfg_a.to_dict()
    data["output"]["dir"] = None
    record = {"config": data, "event": event, "key": key, "key2": key2, "range": [a, b], "range2": [lo2, hi2],
              "start": a, "start2": mu0, "method": method, "options": asdict(opts)}
    record["run_key"] = _run_key(record, _CURVE_KEY_FIELDS)
    if out is not None:
        out = check_output_dir(out, "--out")
        RunFolder(out, "curve").check()             # a sweep, a continuation, a solve: refused
        other = _curve_other(out, record["run_key"])
        if other is not None:
            raise FolderError(f"--out {str(out)!r} holds the finished curve of another run ({other.get('event')} in "
                             f"{other.get('key')} over {other.get('key2')} ∈ {other.get('range2')}, run key "
                             f"{other.get('run_key')}); give another folder or remove it")
    with _run_folder(out, lock, "curve"):
        if out is not None:
            done = _curve_finished(out, record["run_key"])
            if done is not None:
                rec, curve = done
                if log is not None:
                    log(f"continue: {out} holds this finished curve (run key {rec['run_key']}): "
                        f"{len(curve)} points; nothing solved")
                return TraceRun(curve, curve.table(), rec, out, False, problem_at2)
            if _curve_other(out, record["run_key"]) is not None:
                raise FolderError(f"--out {str(out)!r}: another finished curve appeared there")
        sol = _start_solve(cfg_a, setup, f"{key} = {a:g}, {key2} = {mu0:g}", TraceError, log)
        if log is not None:
            log(f"  start solved: {sol.status}, energy {sol.energy:.10g}; locating the {event} along {key} "
                f"towards {b:g}, then following it over {key2} ∈ [{lo2:g}, {hi2:g}]")
        from .continuation import ContinuationOptions
        try:
            curve = trace_config_curve(problem_at2, event, key, key2, (a, b), (lo2, hi2), mu0, opts) if fitted else \
                trace_special_point(problem_at2, event, (min(a, b), max(a, b)), (lo2, hi2), lam0=a, mu0=mu0,
                                        start=sol, direction=1 if b > a else -1, key=key, key2=key2,
                                        method=method, options=opts,
                                        continuation=ContinuationOptions(locate_tol=opts.locate_tol,
                                                                         tol=cfg.solver.tol))
        except (RuntimeError, ValueError) as exc:
            raise TraceError(str(exc).replace("λ₀", key).replace("λ", key).replace("μ₀", key2)
                             .replace("μ", key2)) from None
        table = curve.table()
        sides = _curve_sides(cfg_a, key, key2, a, b, mu0, sol, curve, problem_at2)
        summary = {"sides": sides, "kind": curve.kind, "method": curve.method, "points": len(curve),
                   "tolerance": curve.tolerance, "max_error": float(np.max(curve.error)),
                   "cost": curve.cost.tolist(), "cost_total": int(curve.cost.sum()),
                   "cost_unit": {"extended": "Newton iterations", "fitted": "fitted KKT solves"}.get(
                       curve.method, "corrector points and solves"),
                   "windows": curve.windows.tolist(), "start": curve.start,
                   "ends": [e.replace("μ", key2).replace("λ", key) for e in curve.ends],
                   "detail": curve.detail.replace("μ₀", key2).replace("λ", key), "start_solve": {"status": sol.status, "method": sol.method,
                                                           "iterations": sol.iterations, "energy": sol.energy},
                   "curve_seconds": curve.seconds, "seconds": time.perf_counter() - t0}
        record = {**record, "complete": True, "versions": versions(), "summary": summary}
        if out is not None:
            from .io import write_curve_record, write_curve_table
            write_curve_table(out / "curve.csv", table)
            write_curve_record(out / "curve.json", record)
        if log is not None:
            log(f"continue: {curve.kind} curve of {len(curve)} points ({curve.method}), {key2} over "
                f"[{curve.mu.min():.6g}, {curve.mu.max():.6g}], {key} over [{curve.lam.min():.6g}, "
                f"{curve.lam.max():.6g}]; stated error ≤ {summary['max_error']:.1e} (tolerance "
                f"{curve.tolerance:.0e}); cost {summary['cost_total']} {summary['cost_unit']}; "
                f"{curve.seconds:.1f} s")
            log(f"  {summary['detail']}")
            log(f"  ends: {summary['ends'][0]} / {summary['ends'][1]}")
        if out is not None and log is not None:
            log(f"  wrote {out / 'curve.csv'}, {out / 'curve.json'}")
        return TraceRun(curve, table, record, out, True, problem_at2)
