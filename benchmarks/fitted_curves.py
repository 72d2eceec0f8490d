"""Two-parameter curves in (c, T) on the structure-fitted system, against their closed forms.

Run:  python benchmarks/fitted_curves.py [--per-turn 50 100] [--curves onset interval p-change]

The family a = ½, b = (u + c)²/2, ends 1 (with u = c v the simple model with end value 1/c):
the onset at T = 2 arccosh(2 (1 + c) sinh(½) / c), the point → interval change at
1 + 2 arccosh(1 + 1/c), P 1 → 2 at 2 + 2 arccosh(1 + 1/c).  Each curve is traced over
c ∈ [0.5, 2] by :func:`rodopt.fitted_curves.trace_fitted_event` (located at c = 1 along T from
1.5); per curve and resolution: points, the largest error against the closed form, the largest
stated estimate (half the resolution), the largest ratio error / estimate, the error of
Richardson's value, the fitted KKT solves and the wall time; then the ratio of the largest
errors between consecutive resolutions (4 for O(h²)).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from rodopt import Problem, make_mesh, make_model
from rodopt.fitted_curves import trace_fitted_event

CLOSED = {"onset": lambda c: 2 * np.arccosh(2 * (1 + c) * np.sinh(0.5) / c),
          "interval": lambda c: 1 + 2 * np.arccosh(1 + 1 / c),
          "p-change": lambda c: 2 + 2 * np.arccosh(1 + 1 / c)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-turn", type=int, nargs="+", default=[50, 100])
    ap.add_argument("--curves", nargs="+", default=list(CLOSED), choices=list(CLOSED))
    a = ap.parse_args(argv)
    print(f"{'curve':<10} {'per turn':>8} {'points':>6} {'max error':>10} {'max est.':>9} {'err/est':>8} "
          f"{'Richardson':>10} {'KKT':>5} {'seconds':>8}")
    for ev in a.curves:
        worst = []
        for n in a.per_turn:
            at = lambda c, T, n=n: Problem(make_model("custom", {"c": c}, a="1/2", b="(u+c)^2/2"),  # noqa: E731
                                           make_mesh(T, n), 1.0, 1.0)
            t0 = time.perf_counter()
            cu = trace_fitted_event(at, ev, (0.5, 2.0), (1.5, 8.0), 1.0, 1.5, 8.0, key2="c")
            wall = time.perf_counter() - t0
            err = np.abs(cu.lam - CLOSED[ev](cu.mu))
            rich = np.abs(cu.extra["T_richardson"] - CLOSED[ev](cu.mu))
            worst.append(err.max())
            print(f"{ev:<10} {n:>8} {len(cu):>6} {err.max():>10.2e} {cu.error.max():>9.2e} "
                  f"{(err / cu.error).max():>8.3f} {rich.max():>10.2e} {int(cu.cost.sum()):>5} {wall:>8.2f}"
                  + ("" if cu.mu.min() == 0.5 and cu.mu.max() == 2.0 else f"  ends: {cu.ends}"))
        for (n1, e1), (n2, e2) in zip(zip(a.per_turn, worst), zip(a.per_turn[1:], worst[1:])):
            print(f"{'':<10} error ratio {n1} → {n2} per turn: {e1 / e2:.2f}")


if __name__ == "__main__":
    main()
