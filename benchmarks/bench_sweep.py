"""Sweep benchmark: cold starts against continuation, 1 against 2 workers.

Run:  python benchmarks/bench_sweep.py [--points 150] [--per-turn 100]

The simple model for T = 3, 3.25, ... (``--points`` values), events off.  Prints wall
time and total IPOPT iterations for each of the four runs, and the ratios.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time

from rodopt.sweep import run_sweep


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=150)
    ap.add_argument("--per-turn", type=int, default=100)
    ap.add_argument("--cold-only", action="store_true", help="only the two cold runs (1 and 2 workers)")
    a = ap.parse_args(argv)
    Ts = [3.0 + 0.25 * k for k in range(a.points)]
    spec = {"mesh": {"per_turn": a.per_turn}, "sweep": {"T": Ts}}
    print(f"simple model, {len(Ts)} points T = {Ts[0]:g} … {Ts[-1]:g}, {a.per_turn} per turn")
    print(f"{'run':<24} {'wall s':>8} {'iterations':>11} {'warm points':>12}")
    res = {}
    for warm in ((False,) if a.cold_only else (False, True)):
        for workers in (1, 2):
            d = tempfile.mkdtemp()
            t0 = time.perf_counter()
            rows = run_sweep(spec, d, workers=workers, warm=warm, events=False, log=lambda s: None)
            wall = time.perf_counter() - t0
            shutil.rmtree(d)
            it = sum(r["iterations"] for r in rows)
            res[warm, workers] = (wall, it)
            name = f"{'continuation' if warm else 'cold'}, {workers} worker{'s' if workers > 1 else ''}"
            print(f"{name:<24} {wall:>8.1f} {it:>11} {sum(r['warm'] for r in rows):>12}", flush=True)
    print(f"speed-up 2 workers (cold): {res[False, 1][0] / res[False, 2][0]:.2f}")
    if not a.cold_only:
        print(f"iterations cold/continuation (1 worker): {res[False, 1][1] / res[True, 1][1]:.2f}")
        print(f"speed-up 2 workers (continuation): {res[True, 1][0] / res[True, 2][0]:.2f}")


if __name__ == "__main__":
    main()
