"""The simple model in T on the structure-fitted system: every event with its closed form and error.

Run:  python benchmarks/fitted_T.py [--to 20] [--per-turn 50 100] [--dT 0.1]

:func:`rodopt.fitted_continuation.follow_T` from T = 2.5 (ends 1) to ``--to`` at each resolution;
prints per event its T, the closed form (onset 2 arccosh(4 sinh ½), T_c = 1 + 2 ln(2 + √3), the
changes of P at T_c + k), the error, the estimate |T − T_coarse| / 3 from half the resolution and
Richardson's value; then the points, the events and the wall time per resolution, and the
ratio of the errors between resolutions (4 for O(h²)).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from rodopt import Problem, make_mesh, make_model
from rodopt.exact import p_change_thresholds, regime_thresholds
from rodopt.fitted_continuation import follow_T


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--to", type=float, default=20.0)
    ap.add_argument("--per-turn", type=int, nargs="+", default=[50, 100])
    ap.add_argument("--dT", type=float, default=0.1)
    a = ap.parse_args(argv)
    onset, tc = regime_thresholds()
    exact = {"onset of contact": onset, "single point → interval": tc}
    exact.update({f"P {k} → {k + 1}": T for k, T in enumerate(p_change_thresholds(int(a.to) + 2), start=1)})
    errs = {}
    for n in a.per_turn:
        t0 = time.perf_counter()
        br = follow_T(Problem(make_model("simple"), make_mesh(2.5, n)), 2.5, a.to, a.dT)
        wall = time.perf_counter() - t0
        print(f"{n} per turn: {len(br.points)} points, {len(br.events)} events, reached {br.reached:.6g} "
              f"({br.reason}), {wall:.2f} s")
        print(f"  {'event':<26} {'T':>12} {'closed form':>12} {'error':>10} {'estimate':>9} {'Richardson err':>15}")
        errs[n] = []
        for e in br.events:
            x = exact[e["event"]]
            errs[n].append(e["T"] - x)
            print(f"  {e['event']:<26} {e['T']:>12.7f} {x:>12.7f} {e['T'] - x:>+10.2e} {e['error']:>9.1e} "
                  f"{e['T_richardson'] - x:>+15.1e}")
        print(f"  max |error| {np.abs(errs[n]).max():.2e}")
    ns = sorted(errs)
    for a_, b in zip(ns, ns[1:]):
        if len(errs[a_]) == len(errs[b]):
            r = np.abs(errs[a_]) / np.abs(errs[b])
            print(f"error ratio {a_} -> {b} per turn: median {np.median(r):.2f}, range [{r.min():.2f}, {r.max():.2f}]")


if __name__ == "__main__":
    main()
