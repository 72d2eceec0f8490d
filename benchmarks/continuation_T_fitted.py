"""``rodopt continue --param domain.T`` of the simple model on the structure-fitted system: wall time,
every event against its closed form.

Run:  python benchmarks/continuation_T_fitted.py [--to 20] [--per-turn 50 100] [--no-files]

For each resolution: :func:`rodopt.continue_branch` of the simple model (ends 1) in T from 2.5 to
``--to``, writing its folder (point files, branches.csv, special_points.json, continuation.json)
into a temporary directory as the command line does; prints the wall time (the target is ≤ 30 s
at 100 per turn), the points, and per event its T, the closed form (onset 2 arccosh(4 sinh ½),
T_c = 1 + 2 ln(2 + √3), P k → k + 1 at T_c + k), the error, the stated estimate and Richardson's
error; then the ratio of the errors between resolutions (4 for O(h²)).
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

import rodopt


def closed(ev) -> float:
    t_c = 1 + 2 * math.log(2 + math.sqrt(3))
    return {"onset": 2 * math.acosh(4 * math.sinh(0.5)), "split": t_c}.get(ev.change, t_c + (ev.P_before or 0))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--to", type=float, default=20.0)
    ap.add_argument("--per-turn", type=int, nargs="+", default=[50, 100])
    ap.add_argument("--no-files", action="store_true", help="do not write the folder")
    a = ap.parse_args(argv)
    errs = {}
    for n in a.per_turn:
        cfg = {"model": {"name": "simple"}, "domain": {"T": 2.5}, "mesh": {"per_turn": n}}
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            run = rodopt.continue_branch(cfg, "domain.T", 2.5, a.to, None if a.no_files else Path(tmp) / "out")
            wall = time.perf_counter() - t0
        s = run.record["summary"]
        print(f"{n} per turn: {s['points']} points, {s['special_points']['event']} events, reached {run.reached} "
              f"(system {s['system']}); wall {wall:.2f} s (continuation {s['continuation_seconds']:.2f} s)")
        print(f"  {'event':<12} {'P':>7} {'T':>12} {'closed form':>12} {'error':>10} {'estimate':>9} "
              f"{'Richardson err':>15}")
        errs[n] = []
        for sp_ in run.result.events:
            ev = sp_.event
            x = closed(ev)
            errs[n].append(ev.parameter - x)
            print(f"  {ev.change:<12} {ev.P_before:>3}→{ev.P_after:<3} {ev.parameter:>12.7f} {x:>12.7f} "
                  f"{ev.parameter - x:>+10.2e} {ev.error:>9.1e} {ev.richardson - x:>+15.1e}")
        print(f"  max |error| {np.abs(errs[n]).max():.2e}")
    ns = sorted(errs)
    for lo, hi in zip(ns, ns[1:]):
        if len(errs[lo]) == len(errs[hi]):
            r = np.abs(errs[lo]) / np.abs(errs[hi])
            print(f"error ratio {lo} -> {hi} per turn: median {np.median(r):.2f}, range [{r.min():.2f}, {r.max():.2f}]")


if __name__ == "__main__":
    main()
