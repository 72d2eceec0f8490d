"""Sweep benchmark: cold starts against continuation, 1 against 2 workers.

Run:  python benchmarks/bench_sweep.py [--points 150] [--per-turn 100] [--cold-only] [--rod]

The simple model for T = 3, 3.25, ... (``--points`` values), events off.  Prints wall
time and total IPOPT iterations for each of the four runs, and the ratios.  ``--rod``
adds the rod coil (r = 2, α = 0.5, T = 3 … 8 in steps of 0.5, 50 per turn), cold
against continuation on one worker (a nonconvex chain is never cut between workers).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time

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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=150)
    ap.add_argument("--per-turn", type=int, default=100)
    ap.add_argument("--cold-only", action="store_true", help="only the two cold runs (1 and 2 workers)")
    ap.add_argument("--rod", action="store_true", help="also the rod chain, cold against continuation")
    a = ap.parse_args(argv)
    Ts = [3.0 + 0.25 * k for k in range(a.points)]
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
