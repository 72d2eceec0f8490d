"""Sweep benchmark: cold starts against continuation, 1 against 2 workers; and the corrector against IPOPT.

Run:  python benchmarks/bench_sweep.py [--points 150] [--per-turn 100] [--cold-only] [--rod]
      python benchmarks/bench_sweep.py --corrector [--points 80] [--per-turn 100] [--reference]
      python benchmarks/bench_sweep.py --end-to-end [--points 80]

The simple model for T = 3, 3.25, ... (``--points`` values), events off.  Prints wall
time and total IPOPT iterations for each of the four runs, and the ratios.  ``--rod``
adds the rod coil (r = 2, α = 0.5, T = 3 … 8 in steps of 0.5, 50 per turn), cold
against continuation on one worker (a nonconvex chain is never cut between workers).

``--end-to-end``: the goal of the sweeps, whole commands: the points T = 4, 4.5, … solved
cold by IPOPT one after the other in this process (no analysis, no files), against
``rodopt sweep`` of the same points in a fresh process (start-up, analysis and files
included) without events and with them; the ratios, the events and their trial solves,
the paths and the corrector's linear solves per point, the energies against the cold ones.

``--corrector``: one chain T = 4, 4.5, … (80 points to 43.5 by default), simple model,
solved three ways side by side, point by point (so the load of a shared machine falls on
all three alike): cold IPOPT at every point, IPOPT warm from the previous point
(rodopt.methods.Warm, the mapped start the sweeps use), and the active-set corrector
(rodopt.corrector.Corrector, IPOPT as its fallback); the first point is one cold solve
shared by the two chains.  Method level: a Problem per point, no analysis, no files.
Prints the wall time of each, the ratios, the largest relative energy difference to the
cold solves, and the cost per point: IPOPT iterations (one KKT factorization each, at
least) for cold and warm, linear solves (one KKT factorization each) for the corrector,
as distributions, with the corrector's steps split into those where the number of atoms
changes (an event: P changes) and the others.  ``--reference`` also solves every point
cold at tol 1e-12 and compares all three against it.  ``--rod`` adds the rod chain.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time

import numpy as np

from rodopt.sweep import run_sweep


def _run(spec: dict, workers: int, warm: bool) -> tuple[float, list[dict]]:
    d = tempfile.mkdtemp()
    try:
        t0 = time.perf_counter()
        rows = run_sweep(spec, d, workers=workers, warm=warm, events=False, log=lambda s: None)
        return time.perf_counter() - t0, rows
    finally:
        shutil.rmtree(d)


def _table(title: str, spec: dict, runs) -> dict:
    print(title)
    print(f"{'run':<24} {'wall s':>8} {'iterations':>11} {'warm points':>12}")
    res = {}
    for warm, workers in runs:
        wall, rows = _run(spec, workers, warm)
        it = sum(r["iterations"] for r in rows)
        res[warm, workers] = (wall, it, rows)
        name = f"{'continuation' if warm else 'cold'}, {workers} worker{'s' if workers > 1 else ''}"
        print(f"{name:<24} {wall:>8.1f} {it:>11} {sum(r['warm'] for r in rows):>12}", flush=True)
    return res


# ---- the corrector against IPOPT, one chain --------------------------------------------

def _atoms(sol) -> int:
    """Number of atoms of a solution's force (runs of windows above 1e-3 of the largest)."""
    from rodopt.corrector import atoms_of, previous_active
    return len(atoms_of(sol, previous_active(sol)).windows)


def _dist(values) -> str:
    v = np.asarray(values)
    if v.size == 0:
        return "—"
    counts = np.bincount(v)
    hist = ", ".join(f"{k}: {c}" for k, c in enumerate(counts) if c)
    return f"mean {v.mean():.2f}, median {np.median(v):g}, max {v.max()}  [{hist}]"


def corrector_chain(Ts, per_turn: int, model_name: str = "simple", params: dict | None = None,
                    reference: bool = False, verbose: bool = True) -> dict:
    """Cold, warm and corrector along one chain, point by point; returns the per-point records."""
    from rodopt import Problem, SolverOptions, make_mesh, make_model
    from rodopt.corrector import Corrector, map_guess
    from rodopt.methods import Warm
    from rodopt.solve import solve_problem

    model = make_model(model_name, params or {})
    opts = SolverOptions()
    rec = {k: [] for k in ("T", "cold_s", "warm_s", "corr_s", "cold_E", "warm_E", "corr_E", "ref_E",
                           "cold_it", "warm_it", "corr_solves", "corr_lu", "corr_path", "corr_rounds", "atoms")}
    prev_w = prev_c = None
    if verbose:
        print(f"{'T':>6} {'cold s':>7} {'it':>3} {'warm s':>7} {'it':>3} {'corr s':>7} {'solves':>6} "
              f"{'rounds':>6}  {'path':<16} {'atoms':>5} {'dE/E warm':>10} {'dE/E corr':>10}")
    for k, T in enumerate(Ts):
        t0 = time.perf_counter()
        p = Problem(model, make_mesh(T, per_turn))
        cold = solve_problem(p, opts)
        t_cold = time.perf_counter() - t0
        if k == 0:
            warm = corr = cold
            t_warm = t_corr = t_cold
            solves, lus, path, rounds = 0, 0, "cold", 0
        else:
            t0 = time.perf_counter()
            p = Problem(model, make_mesh(T, per_turn))
            warm = Warm(map_guess(prev_w, p.mesh.x, T)).solve(p, opts)
            t_warm = time.perf_counter() - t0
            t0 = time.perf_counter()
            p = Problem(model, make_mesh(T, per_turn))
            corr, st = Corrector(prev_c).solve_with_stats(p, opts)
            t_corr = time.perf_counter() - t0
            solves, lus, path, rounds = st.linear_solves, st.factorizations, st.path, st.rounds
        ref = solve_problem(p, SolverOptions(tol=1e-12)).energy if reference else np.nan
        prev_w, prev_c = warm, corr
        for key, val in (("T", T), ("cold_s", t_cold), ("warm_s", t_warm), ("corr_s", t_corr),
                         ("cold_E", cold.energy), ("warm_E", warm.energy), ("corr_E", corr.energy), ("ref_E", ref),
                         ("cold_it", cold.iterations), ("warm_it", warm.iterations), ("corr_solves", solves),
                         ("corr_lu", lus), ("corr_path", path), ("corr_rounds", rounds), ("atoms", _atoms(corr))):
            rec[key].append(val)
        if verbose:
            dw = (warm.energy - cold.energy) / abs(cold.energy)
            dc = (corr.energy - cold.energy) / abs(cold.energy)
            print(f"{T:>6g} {t_cold:>7.3f} {cold.iterations:>3} {t_warm:>7.3f} {warm.iterations:>3} {t_corr:>7.3f} "
                  f"{solves:>6} {rounds:>6}  {path:<16} {rec['atoms'][-1]:>5} {dw:>10.1e} {dc:>10.1e}", flush=True)
    return {k: np.asarray(v) for k, v in rec.items()}


def _summary(r: dict, title: str, reference: bool) -> None:
    print(f"\n{title}")
    cold, warm, corr = r["cold_s"].sum(), r["warm_s"][1:].sum() + r["cold_s"][0], r["corr_s"][1:].sum() + r["cold_s"][0]
    print(f"{'run':<34} {'wall s':>8} {'/ cold':>7}  cost per point")
    print(f"{'cold IPOPT, every point':<34} {cold:>8.2f} {1:>7.3f}  IPOPT iterations {_dist(r['cold_it'])}")
    print(f"{'IPOPT warm (Warm), chain':<34} {warm:>8.2f} {warm / cold:>7.3f}  IPOPT iterations {_dist(r['warm_it'][1:])}")
    print(f"{'corrector (Corrector), chain':<34} {corr:>8.2f} {corr / cold:>7.3f}  linear solves {_dist(r['corr_solves'][1:])}")
    ev = np.r_[False, np.diff(r["atoms"]) != 0]
    s = r["corr_solves"]
    print(f"  of which factorizations (the rest border one): {_dist(r['corr_lu'][1:])}")
    print(f"  corrector steps where the atom count changes ({int(ev[1:].sum())}): linear solves {_dist(s[ev])}")
    print(f"  corrector steps without ({int((~ev[1:]).sum())}): linear solves {_dist(s[1:][~ev[1:]])}")
    paths = {str(p): int((r["corr_path"][1:] == p).sum()) for p in np.unique(r["corr_path"][1:])}
    print(f"  paths: {paths}")
    slow = [(float(T), int(n)) for T, n in zip(r["T"][1:], s[1:]) if n > 3]
    print(f"  points with more than 3 linear solves: {slow}")
    for name in ("warm", "corr"):
        d = np.abs(r[f"{name}_E"] - r["cold_E"]) / np.abs(r["cold_E"])
        print(f"  max |F_{name} − F_cold| / |F_cold| = {d.max():.2e} (at T = {r['T'][np.argmax(d)]:g}); "
              f"F_{name} − F_cold: min {((r[f'{name}_E'] - r['cold_E']) / np.abs(r['cold_E'])).min():.2e}, "
              f"max {((r[f'{name}_E'] - r['cold_E']) / np.abs(r['cold_E'])).max():.2e}")
    if reference:
        for name in ("cold", "warm", "corr"):
            d = np.abs(r[f"{name}_E"] - r["ref_E"]) / np.abs(r["ref_E"])
            print(f"  against cold IPOPT at tol 1e-12: max relative difference of {name} {d.max():.2e}")


# ---- end to end: `rodopt sweep` in a fresh process against cold solves ------------------

def _cli_sweep(cfg_path: str, out: str, *flags: str) -> float:
    """Wall seconds of ``rodopt sweep`` in a fresh process (start-up included)."""
    import subprocess
    import sys
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "rodopt.cli", "sweep", cfg_path, "--out", out, *flags], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def end_to_end(Ts, per_turn: int, model: dict | None = None) -> None:
    """Cold IPOPT solves of the points in one process against ``rodopt sweep`` with and without events."""
    import json
    from pathlib import Path

    import yaml

    from rodopt import Config, Direct, solve
    from rodopt.build import build
    from rodopt.corrector import default_method
    from rodopt.io import read_sweep_table
    model = model or {"name": "simple"}
    d = Path(tempfile.mkdtemp())
    try:
        cfg = {"model": model, "mesh": {"per_turn": per_turn}, "sweep": {"T": [float(T) for T in Ts]}}
        (d / "sweep.yaml").write_text(yaml.safe_dump(cfg))
        point = lambda T: {"model": model, "domain": {"T": float(T)}, "mesh": {"per_turn": per_turn}}  # noqa: E731
        t0 = time.perf_counter()
        cold = [solve(point(T), Direct()) for T in Ts]                 # IPOPT, the goal's reference
        t_cold = time.perf_counter() - t0
        t_plain = _cli_sweep(str(d / "sweep.yaml"), str(d / "plain"), "--no-events")
        t_events = _cli_sweep(str(d / "sweep.yaml"), str(d / "events"))
        t0 = time.perf_counter()
        for T in Ts:                                                   # rodopt's own cold path
            solve(point(T))
        t_default = time.perf_counter() - t0
        rows = read_sweep_table(d / "events")
        ev = json.loads((d / "events" / "events.json").read_text())["events"]
        trials = len(list((d / "events" / "trials").glob("*.nc")))
        dE = max(abs(r["energy"] - c.energy) / abs(c.energy) for r, c in zip(rows, cold))
        paths = {p: sum(r["path"] == p for r in rows) for p in sorted({r["path"] for r in rows})}
        solves = [r["linear_solves"] for r in rows if r["linear_solves"] is not None]
        print(f"{model['name']} model, {len(Ts)} points T = {Ts[0]:g} … {Ts[-1]:g}, {per_turn} per turn, one worker")
        print(f"{'run':<44} {'wall s':>8} {'/ cold':>7}")
        print(f"{'cold IPOPT solves, one process (no analysis)':<44} {t_cold:>8.2f} {1:>7.3f}")
        print(f"{'cold default solves (' + type(default_method(build(Config.from_dict(point(Ts[0]))).problem)).__name__ + '), one process':<44} "
              f"{t_default:>8.2f} {t_default / t_cold:>7.3f}")
        print(f"{'rodopt sweep --no-events (fresh process)':<44} {t_plain:>8.2f} {t_plain / t_cold:>7.3f}")
        print(f"{'rodopt sweep (events located)':<44} {t_events:>8.2f} {t_events / t_cold:>7.3f}")
        print(f"against the default cold path: without events {t_plain / t_default:.3f}, with {t_events / t_default:.3f}")
        print(f"events: {len(ev)}, trial solves {trials} ({trials / max(1, len(ev)):.2f} per event)")
        print(f"paths: {paths}; corrector linear solves per point: {_dist(np.asarray(solves, int))}")
        print(f"max |F_sweep − F_cold| / |F_cold| = {dE:.2e}")
    finally:
        shutil.rmtree(d)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=None, help="150 (sweeps) or 80 (--corrector)")
    ap.add_argument("--per-turn", type=int, default=100)
    ap.add_argument("--cold-only", action="store_true", help="only the two cold runs (1 and 2 workers)")
    ap.add_argument("--rod", action="store_true", help="also the rod chain, cold against continuation")
    ap.add_argument("--corrector", action="store_true", help="cold, warm and corrector along one chain")
    ap.add_argument("--reference", action="store_true", help="with --corrector: also cold solves at tol 1e-12")
    ap.add_argument("--end-to-end", action="store_true",
                    help="cold solves against `rodopt sweep` with and without events, in fresh processes")
    a = ap.parse_args(argv)
    if a.end_to_end:
        n = a.points or 80
        end_to_end([4.0 + 0.5 * k for k in range(n)], a.per_turn)
        return
    if a.corrector:
        n = a.points or 80
        Ts = [4.0 + 0.5 * k for k in range(n)]
        r = corrector_chain(Ts, a.per_turn, reference=a.reference)
        _summary(r, f"simple model, {n} points T = {Ts[0]:g} … {Ts[-1]:g}, {a.per_turn} per turn", a.reference)
        if a.rod:
            Tr = [3.0 + 0.5 * k for k in range(11)]
            r = corrector_chain(Tr, 50, "rod", {"r": 2.0, "alpha": 0.5})
            _summary(r, "rod r = 2, alpha = 0.5, 11 points T = 3 … 8, 50 per turn (energies against the cold "
                        "solves, which end in other minima at T = 7.5 and 8)", False)
        return
    n = a.points or 150
    Ts = [3.0 + 0.25 * k for k in range(n)]
    spec = {"mesh": {"per_turn": a.per_turn}, "sweep": {"T": Ts}}
    runs = [(False, 1), (False, 2)] + ([] if a.cold_only else [(True, 1), (True, 2)])
    res = _table(f"simple model, {len(Ts)} points T = {Ts[0]:g} … {Ts[-1]:g}, {a.per_turn} per turn", spec, runs)
    print(f"speed-up 2 workers (cold): {res[False, 1][0] / res[False, 2][0]:.2f}")
    if not a.cold_only:
        print(f"iterations cold/continuation (1 worker): {res[False, 1][1] / res[True, 1][1]:.2f}")
        print(f"speed-up 2 workers (continuation): {res[True, 1][0] / res[True, 2][0]:.2f}")
    if a.rod:
        rod = {"model": {"name": "rod", "params": {"r": 2.0, "alpha": 0.5}}, "mesh": {"per_turn": 50},
               "sweep": {"T": {"start": 3, "stop": 8, "step": 0.5}}}
        r = _table("\nrod r = 2, alpha = 0.5, 11 points T = 3 … 8, 50 per turn", rod, [(False, 1), (True, 1)])
        print(f"iterations cold/continuation: {r[False, 1][1] / r[True, 1][1]:.2f}, "
              f"wall cold/continuation: {r[False, 1][0] / r[True, 1][0]:.2f}")
        diff = [(c["T"], c["energy"], w["energy"]) for c, w in zip(r[False, 1][2], r[True, 1][2])
                if abs(c["energy"] - w["energy"]) > 1e-6]
        for T, ec, ew in diff:
            print(f"  T = {T:g}: cold and continued starts end in different minima, F = {ec:.7f} / {ew:.7f}")


if __name__ == "__main__":
    main()
