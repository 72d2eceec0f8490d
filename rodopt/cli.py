"""Command line: ``rodopt solve CONFIG [--set KEY=VALUE ...] [--out DIR] [--quiet]``, and ``sweep``,
``continue``, ``check``, ``verify``, ``plot``.

Thin by design: parse arguments, build a :class:`~rodopt.config.Config`, call the API.
Exit codes: 0 solved and certified (``rodopt check``: every applicable check passed); 1 solver
failure (files written, success false) or an internal error (one line on stderr, the traceback
in ``rodopt-error.log`` in the output folder); 2 bad configuration or usage (nothing written), a
folder of another run, a file that is not a valid rodopt file, or the operating system's refusal
(permission, no space, file too large: one line naming the path; :mod:`rodopt.errors`);
3 constraints infeasible before solving; 4 solved, but the certificate or a theory check failed
(a thick rod: its distance check); 5 degenerate (an escape, a box bound, a mesh-dependent
state): not a rod state, whatever the checks say; 6 a proven saddle that ``rodopt solve``
could not leave (``rodopt check``: the point is a saddle); 130 interrupted (Ctrl-C) and 143
terminated (SIGTERM), with nothing half-written.  ``rodopt continue`` also exits 1 when its
start solve fails (one line naming the key and the value; nothing written), and with
``--event`` when no such event lies along KEY in [--from, --to]; it exits 5 when the run is written but
a branch stopped short of the range's end (the point limit ``--max-points``, the step limit, an escape,
an invalid model, a non-regular event): said first in its summary, and ``reached: false`` with the
``reason`` for that branch in continuation.json.  ``rodopt verify`` exits 6 on a solution without a
contact interval (no contact, or a single point): the BVP does not apply, said before it starts.

A closed stdout or stderr (``rodopt sweep … | head``) never stops a run: output to it
is dropped from then on.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from .console import SafeStream  # the streams of a running command
from .console import Terminated  # noqa: F401  (rodopt.cli.Terminated: SIGTERM's exception)
from .console import checkpoint, clear_stop, request_stop, stop_exception, stop_requested

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INFEASIBLE, EXIT_CHECK_FAILED = 0, 1, 2, 3, 4
# Codes 5 and 6 mean one thing per command (the module docstring and the commands page list them):
#: ``rodopt solve`` / ``check``: a degenerate solution (an escape, a box bound, a mesh-dependent
#: state) and a proven saddle (``rodopt solve``: one it could not leave)
EXIT_DEGENERATE, EXIT_SADDLE = 5, 6
#: ``rodopt continue``: the run was written but a branch stopped short of the range's end (the
#: point limit, the step limit, an escape, an invalid model, a non-regular event)
EXIT_SHORT = 5
#: ``rodopt verify``: the structured BVP does not apply (no contact interval of positive length)
EXIT_NOT_APPLICABLE = 6
#: 128 + the signal's number, as a shell reports a process stopped by it
EXIT_INTERRUPTED, EXIT_TERMINATED = 130, 143
#: Seconds between two heartbeat lines of a solve on a terminal.
HEARTBEAT_SECONDS = 3.0
#: An error message is cut to this many lines and characters.
MAX_MESSAGE_LINES, MAX_MESSAGE_CHARS = 20, 2000


def _on_signal(signum, frame):
    """SIGINT / SIGTERM while a command runs: the stop is recorded and raised by the work at its
    next safe point (:func:`rodopt.console.checkpoint`), never from whatever frame the signal
    interrupted (inside a weakref callback the exception would be lost and the run go on).
    A second signal raises at once: the user insists."""
    again = stop_requested() is not None
    request_stop(signum)
    if again:
        raise stop_exception(stop_requested())


class _Heartbeat:
    """IPOPT's progress every HEARTBEAT_SECONDS: iteration, objective F, infeasibility."""

    def __init__(self, stream):
        self.stream, self.every = stream, HEARTBEAT_SECONDS
        self.t0 = self.last = time.monotonic()

    def __call__(self, it) -> None:
        now = time.monotonic()
        if now - self.last >= self.every:
            self.last = now
            print(f"  ... IPOPT iteration {it.iteration}: objective {it.objective:.10g}, infeasibility "
                  f"{it.infeasibility:.1e} ({now - self.t0:.0f} s)", file=self.stream, flush=True)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own exit code is 2 already; keep its one-line style
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"rodopt: error: {message}\n")


def _parser() -> argparse.ArgumentParser:
    from ._version import __version__
    p = _Parser(prog="rodopt", description="Self-contact of a rod on a cylinder (Problem (A)).")
    p.add_argument("--version", action="version", version=f"rodopt {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("solve", help="solve one configuration, write solution.nc and summary.json")
    s.add_argument("config", help="YAML configuration file")
    s.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key, e.g. --set domain.T=7.3 (repeatable)")
    s.add_argument("--out", help="output folder (default: output.dir, else results/<config name>)")
    s.add_argument("--quiet", action="store_true", help="print nothing on success")
    w = sub.add_parser("sweep", help="solve a sweep over T (and params, per_turn); resumable")
    w.add_argument("config", help="YAML configuration with a 'sweep' section")
    w.add_argument("--out", required=True, help="output folder (points/*.nc, sweep.csv)")
    w.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    w.add_argument("--cold", action="store_true", help="no continuation: every point from the constant guess")
    w.add_argument("--no-events", action="store_true", help="skip locating contact events by bisection")
    w.add_argument("--scheduler", metavar="ADDRESS", help="run the chains on a dask.distributed scheduler, "
                   "e.g. tcp://host:8786")
    w.add_argument("--progress", action="store_true", help="a progress bar on stderr also when it is not a terminal "
                   "(default: on a terminal only; otherwise a line at every tenth of the points)")
    w.add_argument("--verbose", action="store_true", help="a line per point and per event as it is solved or located "
                   "(default: the progress, then a summary with the events one line each; all in events.json)")
    w.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key of the base config, e.g. --set sweep.T.stop=5 (repeatable)")
    k = sub.add_parser("continue", help="continue the solution in one config key (pseudo-arclength, exact windows): "
                       "branches, stability, folds, bifurcations, branch switching; branches.csv; resumable, also "
                       "mid-run (the same command again goes on from the last stored point)")
    k.add_argument("config", help="YAML configuration file")
    k.add_argument("--param", required=True, metavar="KEY",
                   help="the key continued in: model.params.NAME, domain.u_left, domain.u_right, domain.ends or "
                        "domain.T (a new mesh for each T, followed cell by cell; with --event on the fitted system), or "
                        "constraint.length / constraint.shortening when the configuration sets it (its "
                        "tension is continued too; not with domain.T or --event)")
    k.add_argument("--from", dest="start", type=float, metavar="A",
                   help="start value of KEY (the configuration is solved there); required without --event, "
                        "with --event default: the configured value of KEY")
    k.add_argument("--to", dest="stop", type=float, metavar="B",
                   help="the other end of the range [A, B] of KEY (required; with --event the event is searched "
                        "from A towards B)")
    k.add_argument("--event", metavar="NAME",
                   help="two-parameter continuation: trace where NAME (onset, interval, p-change, fold, bifurcation) "
                        "happens as --param2 varies; writes curve.csv and curve.json")
    k.add_argument("--param2", metavar="KEY2", help="with --event: the second key, followed over [--from2, --to2]")
    k.add_argument("--from2", type=float, metavar="A2", help="with --event: one end of the range of KEY2")
    k.add_argument("--to2", type=float, metavar="B2", help="with --event: the other end of the range of KEY2")
    k.add_argument("--method", default="auto", choices=("auto", "extended", "relocate"),
                   help="with --event: extended systems where they apply (auto, default), or re-location per KEY2")
    k.add_argument("--out", help="output folder (default: results/<config name>-continue-<KEY> or, with --event, "
                   "results/<config name>-<NAME>-<KEY>-<KEY2>)")
    k.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key of the configuration (repeatable)")
    k.add_argument("--max-branches", type=int, default=None, metavar="N",
                   help="at most N branches, the start's and those switched onto at bifurcations (default 4; "
                        "1: no branch switching)")
    k.add_argument("--ds", type=float, default=None, metavar="DS", help="first arclength step (default 0.05)")
    k.add_argument("--max-points", type=int, default=None, metavar="N",
                   help="at most N steps per direction of each branch (default 400)")
    k.add_argument("--verbose", action="store_true",
                   help="list every special point in full (default: each contact event in one line of at most "
                        "120 characters, past 10 of them a count of the others; all are in special_points.json)")
    k.add_argument("--max-jump", type=float, default=None, metavar="REL",
                   help="where a branch has no continuation past a contact event (a corner of the discrete "
                        "problem), go on onto the nearby KKT point when its energy is within REL (relative) of "
                        "the predictor's; recorded as an event with passage 'jump' (default 0: the branch ends)")
    k.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes for the branches switched onto at bifurcations, each followed as a task "
                        "(default 1: one after the other); the result is the serial one")
    k.add_argument("--scheduler", metavar="ADDRESS", help="run those branches on a dask.distributed scheduler, "
                   "e.g. tcp://host:8786 (the workers need --out on a shared file system)")
    c = sub.add_parser("check", help="re-run the theory checks on a saved solution (exit 4 if one fails)")
    c.add_argument("dir", help="folder with solution.nc, or a solution file (e.g. a sweep's points/ID.nc)")
    v = sub.add_parser("verify", help="solve the structured BVP from a saved solution, write verify.json")
    v.add_argument("dir", help="folder with solution.nc, or a solution file")
    q = sub.add_parser("plot", help="draw g, f, u (Figure fig:fg) and the contact forces, PNG and PDF; "
                       "on a sweep folder, x0(T), F(T) and the atom map; on a continuation folder, the "
                       "bifurcation diagram; on a curve folder, the curve")
    q.add_argument("dir", help="folder with solution.nc, a solution file, a sweep folder (sweep.csv), a "
                   "continuation folder (branches.csv: bifurcation.png/pdf) or a curve folder (curve.csv: "
                   "curve.png/pdf)")
    q.add_argument("--measure", default=None, metavar="M",
                   help="on a continuation folder, the y axis of the bifurcation diagram: energy, max_u, l2 (the L2 "
                        "norm of u), x0, contact_length, energy_minus_T/2, u_mid or contact_mass (default: "
                        "energy_minus_T/2 for the simple model in domain.T, else l2)")
    q.add_argument("--3d", dest="three_d", action="store_true",
                   help="also the centre line on its cylinder (front, back) with the forces per turn: rod3d.png/pdf")
    return p


def _verdict(an) -> int:
    """The exit code of an analysed solution: degenerate first, then a saddle, then a failed check."""
    d = an.diagnostics
    if d is not None and d.degenerate:
        return EXIT_DEGENERATE
    if d is not None and d.saddle:
        return EXIT_SADDLE
    ok = an.thickness["feasible"] if an.thickness is not None else an.passed
    return EXIT_OK if ok else EXIT_CHECK_FAILED


def _verdict_head(an) -> list[str]:
    """What must be read first: a degenerate state or a proven saddle (no lines otherwise)."""
    d = an.diagnostics
    rows = []
    if d is not None and d.degenerate:
        rows.append("DEGENERATE: " + "; ".join(d.reasons) + " -- the checks below are about the discrete KKT "
                    "point, they do not make it a rod state")
    if d is not None and d.saddle:
        rows.append(f"SADDLE: {d.second_order_reason}")
    return rows


def _check_table(an) -> str:
    head = _verdict_head(an)
    if an.thickness is not None:
        t = an.thickness
        return "\n".join(head + [
            f"thick rod, d = {t['d']:g} r ({t['model']} model): the thin-rod theorem and certificate do not apply",
            f"min distance between turns {t['min_distance']:.6g} (recomputed from u on a finer sampling), "
            f"deficit {t['distance_deficit']:.3g}: {'feasible' if t['feasible'] else 'NOT FEASIBLE'}: {t['verdict']}",
            f"{t['atom_count']} contacts, spread fraction of the force {t['spread_fraction']:.3g}",
            _final(an, ("SOME CHECKS FAILED: the distance between turns" if not t["feasible"] else
                        "all checks passed" if t.get("feasible_between_nodes") is not None else
                        "all applicable checks passed (the distance between nodes: not applicable, see above)"))])
    rows = head + [f"{'check':<30} {'error':>11} {'tolerance':>11}  result"]

    def table(checks):
        skipped = []
        for name, c in checks.items():
            if not c.applicable:
                skipped.append(f"  {name}: {c.reason}")
                continue
            rows.append(f"{name:<30} {c.error:>11.3e} {c.tolerance:>11.3e}  {'pass' if c.passed else 'FAIL'}")
        return skipped

    skipped = []
    if an.certificate is not None:
        rows.append("certificate of the given solution (always applies)")
        skipped += table(an.certificate.checks)
        rows.append("the paper's theorem")
    skipped += table(an.theory)
    k = an.kkt
    if an.certificate is not None and "ode_residual" in an.certificate.checks:
        rows.append("KKT residual of the discrete problem: not applicable (the exact continuum solution sampled "
                    f"at the nodes: {k.residual_before['max']:.2e})")
    else:
        rows.append(f"KKT residual of the discrete problem {k.residual_before['max']:.2e} (solver) -> "
                    f"{k.residual_after['max']:.2e} (polished{'' if k.converged else ', NOT converged'})")
    for pc in an.pieces:
        kind = "point" if pc.prediction.case == "point" else f"[{pc.x0:.6f}, {pc.x1:.6f}]"
        rows.append(f"contact {kind}, G = {pc.G:.6f}, {pc.atoms.shape[0]} atoms"
                    + ("" if pc.isolated else " (theorem does not apply)"))
    if an.pieces:
        rows.append(f"diffuse mass {an.diffuse_mass:.2e}")
    if skipped:
        rows.append("not applicable:")
        rows += skipped
    cert = an.certificate is None or an.certificate.passed
    theory = an.theory_passed
    if cert and theory:
        last = "all checks passed: the certificate and every applicable theorem check"
    elif cert and theory is None:
        last = "certificate passed; the theorem does not apply (see above)"
    else:
        last = "SOME CHECKS FAILED: " + ", ".join(
            (["the certificate"] if not cert else []) + (["the theorem checks"] if theory is False else []))
    rows.append(_final(an, last))
    return "\n".join(rows)


def _final(an, last: str) -> str:
    """The last line of ``rodopt check``: a degenerate state or a saddle is named before any pass."""
    code = _verdict(an)
    if code == EXIT_DEGENERATE:
        return f"NOT A ROD STATE (degenerate, exit {code}): {last}"
    if code == EXIT_SADDLE:
        return f"NOT A MINIMIZER (a saddle, exit {code}): {last}"
    return last


#: A thick rod's printout lists at most this many atoms (all are in summary.json).
THICK_ATOMS_SHOWN = 12


def _thick_contact_lines(t: dict) -> str:
    """The contacts of a thick rod (``an.thickness``, :func:`rodopt.thickness.analyze_thickness`), as lines."""
    atoms = t["atoms"]
    where = ", ".join(f"[{a:.4f}, {b:.4f}]" for a, b in t["contact_intervals"]) or "none"
    n = t["atom_count"]
    lines = [f"  thick rod d = {t['d']:g} r ({t['model']}): {n} contact{'' if n == 1 else 's'} x -> y (atoms of "
             f"{t['contact_count']} pair rows), total weight {t['total_weight']:.6g}, total force "
             f"{t['total_force']:.6g}"]
    for a in atoms[:THICK_ATOMS_SHOWN]:
        lines.append(f"    x {a['x']:9.6f} -> y {a['y']:9.6f}   weight {a['weight']:.6g}   force {a['force']:.6g}"
                     f"   distance {a['distance']:.6g} r")
    if len(atoms) > THICK_ATOMS_SHOWN:
        lines.append(f"    ... {len(atoms) - THICK_ATOMS_SHOWN} more in summary.json (thickness.atoms)")
    if t["force_per_turn"]:
        lines.append("    force per turn " + " ".join(f"{v:.4g}" for v in t["force_per_turn"])
                     + (f"; spread weight {100 * t['spread_fraction']:.2g}% outside the atoms"
                        if t["spread_fraction"] is not None else ""))
    lines.append(f"  turns touching (within the contact gap) on {where}")
    lines.append(f"  min distance between turns {t['min_distance']:.6g} r against d = {t['d']:g} r "
                 f"(deficit {t['distance_deficit']:.2g}, recomputed from u on a sampling finer than the mesh)")
    return "\n".join(lines) + "\n"


def _report(sol, out: Path, an=None) -> str:
    from .io import summary
    s = summary(sol, an)
    c = s["contact"]
    where = ", ".join([f"[{a:.6f}, {b:.6f}]" for a, b in c["intervals"]] +
                      [f"point {x:.6f}" for x in c["points"]]) or "none"
    if an is None:
        where += " (IPOPT's raw set: B ≤ √tol)"
    thick = an is not None and an.thickness is not None
    steps = "linear solves" if s["status"] == "Corrector_Succeeded" else "iterations"
    return (f"{'solved' if sol.success else 'FAILED'}: {s['status']} after {s['iterations']} {steps} "
            f"({s['build_seconds']:.2f} s build, {s['solve_seconds']:.2f} s solve)\n"
            f"  energy {s['energy']:.12g}   T {s['T']:g}   nodes {s['nodes']}   |u|max {s['u_max_abs']:.4g}\n"
            # a thick rod's contact is its pair rows (the thin windows carry nothing)
            + (_thick_contact_lines(an.thickness) if thick else
               f"  contact mass {c['total_mass']:.6g}   contact {where}\n" if c["total_mass"] is not None else
               f"  equality windows: multiplier sum {c['multiplier_sum']:.6g} (signed)\n")
            + ("" if sol.success else f"  {s['message']}\n")
            + f"  wrote {out / 'solution.nc'} and {out / 'summary.json'}")


def _results_dir(d: str) -> Path:
    """Where outputs about the solution `d` go: the folder itself, or for a solution file
    (e.g. a sweep's points/ID.nc) a folder beside it named after it (points/ID/)."""
    path = Path(d)
    return path if path.is_dir() else path.with_suffix("")


def _load_dir(d: str):
    """The solution in folder `d` (its solution.nc), or in the file `d`."""
    from .config import ConfigError, UsageError
    from .folders import folder_kind, kind_name
    from .io import load
    path = Path(d)
    found = folder_kind(path) if path.is_dir() and not (path / "solution.nc").exists() else None
    if found is not None and found[0] != "solve":
        kind, evidence = found
        draws = {"sweep": "the sweep", "continuation": "the bifurcation diagram", "curve": "the curve"}
        one = {"sweep": f"check or verify one point with its file, e.g. {d}/points/<id>.nc",
               "continuation": f"check or verify one point with its file, e.g. {d}/points/0_0.nc"}
        raise ConfigError(f"{d!r} is {kind_name(kind)} ({evidence}): `rodopt plot {d}` draws "
                          f"{draws.get(kind, 'what it holds')}; "
                          + one.get(kind, "it holds no solution to check or verify"))
    try:
        return load(path if path.is_file() else path / "solution.nc")
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _check_or_plot(args) -> int:
    from .api import analyze
    from .io import is_continuation_dir
    if args.command in ("plot", "verify") and Path(args.dir).exists():
        # a folder that cannot take the figures or verify.json is refused before any work
        from .config import check_output_dir
        check_output_dir(_results_dir(args.dir), args.command)
    if getattr(args, "measure", None) is not None and not is_continuation_dir(args.dir):
        from .config import UsageError
        raise UsageError(f"plot: --measure {args.measure} applies to a continuation folder (branches.csv) only")
    from .folders import folder_kind
    kind = (folder_kind(args.dir) or ("", ""))[0]
    if args.command == "plot" and (kind == "sweep" or kind in ("curve", "continuation") and
                                   not (Path(args.dir) / "solution.nc").exists()):
        from .plot import plot_bifurcation, plot_curve, plot_sweep
        draw = {"sweep": plot_sweep, "curve": plot_curve,
                "continuation": lambda d: plot_bifurcation(d, args.measure)}[kind]
        from .config import UsageError
        try:        # an unreadable, truncated or foreign table or record: exit 2, not a bug
            paths = draw(args.dir)
        except ValueError as exc:
            raise (exc if isinstance(exc, UsageError) else UsageError(str(exc))) from None
        for path in paths:
            print(f"wrote {path}")
        return EXIT_OK
    args.log_dir = _results_dir(args.dir)
    sol = _load_dir(args.dir)
    an = analyze(sol)
    if args.command == "check":
        print(_check_table(an))
        return _verdict(an)
    if args.command == "verify":
        from .api import bvp_not_applicable, crosscheck
        from .io import write_json
        why = bvp_not_applicable(an)
        if why is not None:                 # said before any BVP is started; nothing written
            print(f"rodopt verify: not applicable: {why} (nothing to cross-check; nothing written)", file=sys.stderr)
            return EXIT_NOT_APPLICABLE
        print("solving the structured BVP from this solution's contact structure "
              "(a minute at 100 per turn) ...", flush=True)
        rep = crosscheck(sol)
        target = _results_dir(args.dir) / "verify.json"
        checkpoint()                        # stopped: an earlier verify.json stays as it was
        write_json(target, rep)
        for k in ("max_abs_u_difference", "energy_difference", "x0_difference", "G_difference"):
            print(f"{k:<22} {rep[k]:>12.3e}  (tolerance {rep['tolerances'][k]:.1e})")
        print(f"{'agree' if rep['success'] else 'DISAGREE'}; wrote {target}")
        return EXIT_OK if rep["success"] else EXIT_CHECK_FAILED
    from .plot import plot_all
    for path in plot_all(sol, an, _results_dir(args.dir), three_d=args.three_d):
        print(f"wrote {path}")
    return EXIT_OK


def _sweep(args) -> int:
    from .config import apply_sets, load_yaml
    from .sweep import run_sweep
    if args.workers < 1:
        print(f"rodopt: --workers: must be ≥ 1, got {args.workers}", file=sys.stderr)
        return EXIT_USAGE
    if args.scheduler:
        import importlib.util
        if importlib.util.find_spec("distributed") is None:
            print("rodopt: --scheduler needs dask.distributed: pip install 'rodopt[cluster]'", file=sys.stderr)
            return EXIT_USAGE
    args.log_dir = Path(args.out)
    data = apply_sets(load_yaml(args.config), args.sets)
    rows = run_sweep(data, args.out, workers=args.workers, warm=not args.cold, log=print, events=not args.no_events,
                     scheduler=args.scheduler, bar=True if args.progress else None, verbose=args.verbose)
    return EXIT_OK if all(r["success"] for r in rows) else EXIT_FAILED


def _continue(args) -> int:
    from contextlib import ExitStack, contextmanager
    from .runs import CONTINUE_WORDS, DEFAULT_MAX_BRANCHES, continue_branch
    from .config import Config, UsageError, check_output_dir
    from .workers import folder_lock
    two = [f"--{n}" for n in ("param2", "from2", "to2") if getattr(args, n) is not None]
    if args.event is None:
        if two:
            raise UsageError(f"continue: {two[0]} needs --event NAME (a two-parameter continuation)")
        missing = [n for n, v in (("--from", args.start), ("--to", args.stop)) if v is None]
        if missing:
            raise UsageError(f"continue: the following arguments are required: {', '.join(missing)}")
    else:
        missing = [n for n, v in (("--param2", args.param2), ("--from2", args.from2), ("--to2", args.to2),
                                  ("--to", args.stop)) if v is None]
        if missing:
            raise UsageError(f"continue --event: the following arguments are required: {', '.join(missing)}")
        ignored = [n for n, v in (("--max-branches", args.max_branches), ("--ds", args.ds),
                                  ("--max-points", args.max_points), ("--max-jump", args.max_jump),
                                  ("--workers", args.workers),
                                  ("--scheduler", args.scheduler),
                                  ("--verbose", True if args.verbose else None)) if v is not None]
        if ignored:
            raise UsageError(f"continue --event: {ignored[0]} applies to the one-parameter continuation only")
    cfg = Config.from_yaml(args.config, args.sets)
    stem = Path(args.config).stem
    default = (f"{stem}-continue-{args.param}" if args.event is None else
               f"{stem}-{args.event}-{args.param}-{args.param2}")
    out = Path(args.out or cfg.output.dir or Path("results") / default)
    check_output_dir(out, "--out" if args.out else "output.dir" if cfg.output.dir else "output folder")

    @contextmanager
    def lock(folder):
        # the sweeps' folder lock: one run at a time on a folder, a dead holder's lock taken over
        with ExitStack() as stack:
            stack.enter_context(folder_lock(folder, print, CONTINUE_WORDS))
            yield

    args.log_dir = out
    if args.event is not None:
        from .runs import trace_event
        trace_event(cfg, args.event, args.param, args.param2, (args.from2, args.to2), (args.start, args.stop), out,
                    method=args.method, log=print, lock=lock)
        print(f"  rodopt plot {out} draws the curve (curve.png)")
        return EXIT_OK
    if args.scheduler:
        import importlib.util
        if importlib.util.find_spec("distributed") is None:
            raise UsageError("--scheduler needs dask.distributed: pip install 'rodopt[cluster]'")
    from .workers import run_tasks
    run = continue_branch(cfg, args.param, args.start, args.stop, out,
                          max_branches=DEFAULT_MAX_BRANCHES if args.max_branches is None else args.max_branches,
                          ds=args.ds, max_points=args.max_points, max_jump=args.max_jump, log=print, lock=lock,
                          workers=1 if args.workers is None else args.workers, scheduler=args.scheduler,
                          runner=run_tasks, verbose=args.verbose)
    if run.solved:
        bad = run.record["summary"]["uncertified_points"]
        if bad:
            print(f"  note: {bad} point(s) did not pass the KKT certificate (certified false in branches.csv)")
    print(f"  rodopt plot {out} draws the bifurcation diagram (bifurcation.png)")
    return EXIT_OK if run.reached else EXIT_SHORT


def _solve(args) -> int:
    from contextlib import nullcontext
    from .api import run
    from .config import Config, check_output_dir
    from .folders import RunFolder
    from .solve import reporting
    cfg = Config.from_yaml(args.config, args.sets)
    out = Path(args.out or cfg.output.dir or Path("results") / Path(args.config).stem)
    check_output_dir(out, "--out" if args.out else "output.dir" if cfg.output.dir else "output folder")
    RunFolder(out, "solve").check()         # a folder of another run: refused before the first line
    args.log_dir = out
    earlier = [n for n in ("solution.nc", "summary.json") if (out / n).is_file()]
    if not args.quiet:
        print(f"rodopt: solving {args.config} (T = {cfg.domain.T:g}, model {cfg.model.name}, "
              f"{cfg.mesh.per_turn} per turn)", flush=True)
        if earlier:                          # said once, before the work; replaced only when written
            print(f"  replaces the earlier result in {out} ({', '.join(earlier)}) once written", flush=True)
    heartbeat = not args.quiet and sys.stderr.isatty()
    with reporting(_Heartbeat(sys.stderr)) if heartbeat else nullcontext():
        sol, an = run(cfg, out)
    if not args.quiet or not sol.success:
        print(_report(sol, out, an), file=sys.stdout if sol.success else sys.stderr)
    if an is not None and not args.quiet:
        for line in _verdict_head(an):
            print(f"  {line}")
        if sol.saddle is not None:
            print(_saddle_line(sol.saddle))
    if an is not None and not args.quiet and an.thickness is not None:
        t = an.thickness
        print(f"  {'feasible' if t['feasible'] else 'NOT feasible'}: {t['verdict']}; the thin-rod theorem does not "
              f"apply (rodopt check {out})")
    elif an is not None and not args.quiet:
        theory = an.theory_passed
        exact = not sol.discrete
        print(f"  {'continuum certificate' if exact else 'certificate'} {'passed' if an.certificate.passed else 'FAILED'}"
              "; theory checks: "
              + ("all applicable passed" if theory else "the theorem does not apply" if theory is None else
                 "SOME FAILED") + (f" (rodopt check {out})" if not an.passed or theory is None else "")
              + ("; the discrete KKT certificate does not apply (not a discrete solution)" if exact else
                 f"; KKT residual {an.kkt.residual_before['max']:.1e} -> {an.kkt.residual_after['max']:.1e}"))
        print(_diagnostics_line(an.diagnostics, sol))
        if an.fitted is not None:
            from .fitted_report import fitted_line
            print(fitted_line(an.fitted))
    if not sol.success:
        return EXIT_FAILED
    code = EXIT_OK if an is None else _verdict(an)
    if code != EXIT_OK and not args.quiet:
        print(f"  exit {code}: " + {EXIT_DEGENERATE: "degenerate, not a rod state",
                                    EXIT_SADDLE: "a saddle that could not be left",
                                    EXIT_CHECK_FAILED: "solved, but not certified (a check failed)"}[code])
    return code


def _saddle_line(rec: dict) -> str:
    """Where the solve started from: the saddle it left (or could not leave)."""
    tried = ", ".join(f"{'+' if t['sign'] > 0 else '-'}: {t['energy']:.10g}" if t["success"] else
                      f"{'+' if t['sign'] > 0 else '-'}: {t['status']}" for t in rec["trials"])
    head = (f"  left a saddle: energy {rec['energy']:.10g}, |u|max {rec['u_max_abs']:.4g}, min eigenvalue "
            f"{rec['min_eigenvalue']:.4g}, Morse index {rec['morse_index']}; solved from u ± εv (ε = {rec['step']:g}): "
            f"{tried}")
    return head + ("" if rec["escaped"] else "\n  NOT escaped: the answer reported is still a saddle") + \
        (f"; {rec['saddles_left']} saddles left in a row" if rec.get("saddles_left", 0) > 1 else "")


def _internal_error(args) -> int:
    """One line on stderr; the traceback in ``rodopt-error.log`` in the output folder, else in a
    file of a unique name in the user's own state folder (:func:`_error_log`)."""
    import traceback
    exc = sys.exc_info()[1]
    log = _error_log(traceback.format_exc(), getattr(args, "log_dir", None))
    print(f"rodopt: internal error ({type(exc).__name__}: {str(exc)[:200]}): a bug in rodopt, not in the "
          f"configuration; the full traceback is in {log if log else '(could not be written)'}", file=sys.stderr)
    return EXIT_FAILED


def _error_log(text: str, where) -> Path | None:
    """Write `text` to an error log; its path, or None when nowhere could take it.

    Never under a fixed name in a folder others can write: ``rodopt-error.log`` in the output
    folder (the user's own: a link planted there is not followed, O_NOFOLLOW), else a new file
    of a unique name (created exclusively, mode 0600) in ``$XDG_STATE_HOME/rodopt`` (default
    ``~/.local/state/rodopt``), else in the temporary folder."""
    import tempfile
    data = text.encode("utf-8", "replace")
    if where:
        folder = Path(where)
        try:
            folder.mkdir(parents=True, exist_ok=True)
            log = folder / "rodopt-error.log"
            fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_NOFOLLOW", 0), 0o644)
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
            return log
        except OSError:
            pass
    state = Path(os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state") / "rodopt"
    for folder in (state, None):
        try:
            if folder is not None:
                folder.mkdir(parents=True, exist_ok=True, mode=0o700)
            fd, name = tempfile.mkstemp(prefix="rodopt-error-", suffix=".log", dir=folder)   # O_EXCL, 0600
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
            return Path(name)
        except OSError:
            continue
    return None


def _file_size_limit_as_error() -> None:
    """SIGXFSZ ignored (``ulimit -f``): a write past the limit then fails with EFBIG, an OSError
    reported with its path, instead of the signal killing the process mid-file."""
    import signal
    import threading
    if hasattr(signal, "SIGXFSZ") and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)


def _bounded(exc) -> str:
    """An error message cut to MAX_MESSAGE_LINES lines and MAX_MESSAGE_CHARS characters."""
    text = str(exc)
    lines = text.splitlines() or [""]
    if len(lines) > MAX_MESSAGE_LINES:
        lines = lines[:MAX_MESSAGE_LINES] + [f"... ({len(lines) - MAX_MESSAGE_LINES} more lines)"]
    text = "\n".join(lines)
    return text if len(text) <= MAX_MESSAGE_CHARS else text[:MAX_MESSAGE_CHARS] + " ... (message cut)"


def _signals(install: bool, saved=None):
    """SIGINT and SIGTERM ask for a stop while a command runs (install, :func:`_on_signal`); restored
    afterwards.
    Outside the main thread (main() called from a thread) nothing is changed."""
    import signal
    import threading
    if threading.current_thread() is not threading.main_thread():
        return None
    if install:
        clear_stop()
        sigint = signal.getsignal(signal.SIGINT)
        # Ctrl-C is recorded too, where Python's own handler (KeyboardInterrupt) is in place (an
        # ignored SIGINT, as in a job started with nohup or &, stays ignored)
        return {signal.SIGTERM: signal.signal(signal.SIGTERM, _on_signal),
                signal.SIGINT: signal.signal(signal.SIGINT, _on_signal) if sigint is signal.default_int_handler
                else sigint}
    if saved:
        for s, h in saved.items():
            if h is not None:
                signal.signal(s, h)
    return None


def _on_signal_at_exit(signum, frame):
    os._exit(128 + signum)


def _signals_at_exit() -> None:
    """After the command of a rodopt process: SIGINT and SIGTERM end it with 130/143 at once (its
    files are written; the interpreter's teardown is not waited for), not by the signal itself."""
    import signal
    import threading
    if threading.current_thread() is threading.main_thread():
        for s in (signal.SIGINT, signal.SIGTERM):
            if signal.getsignal(s) not in (signal.SIG_IGN, None):
                signal.signal(s, _on_signal_at_exit)


def _stop_listening() -> None:
    """Once interrupted: a second Ctrl-C or SIGTERM during the last words is ignored."""
    import signal
    import threading
    if threading.current_thread() is threading.main_thread():
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, signal.SIG_IGN)


def _signal_number(name: str) -> int:
    import signal
    return int(getattr(signal, name))


def _stopped(signum: int) -> int:
    """The last words of a command stopped by Ctrl-C (130) or SIGTERM (143)."""
    _stop_listening()
    if signum == _signal_number("SIGTERM"):
        print("rodopt: terminated (SIGTERM)", file=sys.stderr)
        return EXIT_TERMINATED
    print("rodopt: interrupted", file=sys.stderr)
    return EXIT_INTERRUPTED


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``rodopt`` console script; returns the exit code.

    Without `argv` (a process of its own: the console script, ``python -m rodopt.cli``) a signal
    after the command, while the interpreter exits, ends the process at once with 130/143 (its
    files are written) until Python's own teardown of its signal handling.
    """
    code = _main(argv)
    stop = stop_requested()
    clear_stop()                        # the library's later calls (argv given) are not stopped by it
    if stop is not None and code not in (EXIT_INTERRUPTED, EXIT_TERMINATED):
        # arrived while the command's last lines were said: answered all the same
        term = stop == _signal_number("SIGTERM")
        print("rodopt: terminated (SIGTERM)" if term else "rodopt: interrupted", file=sys.stderr)
        code = EXIT_TERMINATED if term else EXIT_INTERRUPTED
    return code


def _main(argv: list[str] | None) -> int:
    from .errors import RodoptError, environment_fault
    args = _parser().parse_args(argv)
    command = _check_or_plot if args.command in ("check", "plot", "verify") else \
        _sweep if args.command == "sweep" else _continue if args.command == "continue" else _solve
    streams = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = (s if s is None else SafeStream(s) for s in streams)
    saved = _signals(True)
    _file_size_limit_as_error()
    try:
        code = command(args)
        # a stop that arrived after the last safe point: the work is complete, and the signal
        # is still answered (never swallowed)
        return code if stop_requested() is None else _stopped(stop_requested())
    except KeyboardInterrupt:
        return _stopped(stop_requested() or _signal_number("SIGINT"))
    except Terminated:
        return _stopped(stop_requested() or _signal_number("SIGTERM"))
    except Exception as exc:
        # an error rodopt raised on purpose, or the operating system's refusal (permission, no
        # space, file too large, read-only, missing): its class gives the exit code (rodopt.errors)
        known = exc if isinstance(exc, RodoptError) else environment_fault(exc) if isinstance(exc, OSError) \
            else None
        if stop_requested() is not None and (known is None or known.exit_code == EXIT_FAILED):
            # the stop's exception came out of a C extension as another one
            return _stopped(stop_requested())
        if known is None:
            return _internal_error(args)
        print(f"rodopt: {known.prefix}{_bounded(known)}", file=sys.stderr)
        return known.exit_code
    finally:
        for stream in (sys.stdout, sys.stderr):
            if stream is not None:
                stream.flush()
        sys.stdout, sys.stderr = streams
        # a process of its own (the console script, python -m rodopt.cli) ends now: a signal while
        # the interpreter shuts down exits at once with the signal's code (the files are complete);
        # called from Python (argv given), the caller's handlers come back
        _signals(False, saved) if argv is not None else _signals_at_exit()


def _diagnostics_line(d, sol) -> str:
    """What the diagnostics say, in one or a few lines (the details are in summary.json)."""
    eig = d.min_reduced_hessian_eig
    verdict = {"minimizer": "strict local minimizer", "saddle": "SADDLE (not a local minimizer)"}.get(
        d.second_order, "inconclusive" if d.second_order else "not certified")
    lines = [f"  {'degenerate (see above)' if d.degenerate else 'not degenerate'}; "
             f"second order: {verdict}"
             + (f" (min eigenvalue {eig:.4g})" if eig is not None else "")]
    if d.second_order == "inconclusive" and d.second_order_reason:
        lines.append(f"    {d.second_order_reason}")
    ms = sol.multistart
    if ms:
        lines.append(f"  multistart: {ms.starts} starts, {len(ms.minima)} distinct end states:")
        for k, m in enumerate(ms.minima):
            lines.append(f"    {'*' if k == ms.chosen else ' '} F = {m.energy:.8g}  |u|max {m.u_max_abs:.4g}  "
                         f"atoms {m.atoms}  {'degenerate' if m.degenerate else 'ok' if m.success else 'failed'}"
                         f"  ({len(m.starts)} start{'s' if len(m.starts) > 1 else ''})")
    st = sol.start
    if st is not None:
        lost = st.contact_lost_at
        lines.append(f"  homotopy from the simple model: {'contact lost at s = ' + format(lost, 'g') if lost is not None else 'contact kept'}")
    for kind, c in sol.constraints.items():
        lines.append(f"  {kind} {c['value']:.8g} (achieved {c['achieved']:.8g}): tension {c['tension']:.6g}")
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
