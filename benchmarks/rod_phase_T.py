"""The rod's changes of P in the (α, T) plane on the structure-fitted system (a first cut of its phase diagram).

Run:  python benchmarks/rod_phase_T.py [--per-turn 50] [--k 2 3 4] [--alpha 0.1 1.0]

The rod r = 2 (ends 1), P k → k + 1 for each --k: located along T from 3 at α = ½ by
:func:`rodopt.fitted_continuation.follow_T` (``convex_only=False``: its steps are the uniform
mesh's corrector, refitted), then followed in α over --alpha by
:func:`rodopt.fitted_curves.trace_fitted_event` (T ∈ [3, 10]).  Prints per curve the points,
the α and T it covers, the largest and the median error estimate (the same event at a coarser
resolution), why each end stopped, the fitted KKT solves and the wall time, then the curve's
points.  Where a curve stops short of the α range the end says why (a turn of the curve in α,
which natural continuation in α cannot pass, or a fitted system that did not converge).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from rodopt import Problem, make_mesh, make_model
from rodopt.fitted_curves import trace_fitted_event
from rodopt.twoparam import CurveOptions


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-turn", type=int, nargs="+", default=[50])
    ap.add_argument("--k", type=int, nargs="+", default=[2, 3, 4])
    ap.add_argument("--alpha", type=float, nargs=2, default=[0.1, 1.0])
    ap.add_argument("--points", action="store_true", help="print every point of each curve")
    a = ap.parse_args(argv)
    for n in a.per_turn:
        def at(alpha, T, n=n):
            return Problem(make_model("rod", {"r": 2.0, "alpha": alpha}), make_mesh(T, n))
        for k in a.k:
            t0 = time.perf_counter()
            try:
                cu = trace_fitted_event(at, "p-change", tuple(a.alpha), (3.0, 10.0), 0.5, 3.0, k + 2.5,
                                        key2="alpha", name=f"P {k} → {k + 1}", convex_only=False,
                                        options=CurveOptions(ds=0.02, ds_max=0.05))
            except RuntimeError as exc:
                print(f"{n} per turn, P {k} → {k + 1}: not traced ({exc})")
                continue
            wall = time.perf_counter() - t0
            print(f"{n} per turn, P {k} → {k + 1}: {len(cu)} points, α ∈ [{cu.mu.min():.4f}, {cu.mu.max():.4f}], "
                  f"T ∈ [{cu.lam.min():.6f}, {cu.lam.max():.6f}], at α = ½ T = {cu.lam[cu.start]:.7f}; error "
                  f"estimate max {cu.error.max():.1e}, median {np.median(cu.error):.1e}; {int(cu.cost.sum())} "
                  f"KKT solves, {wall:.1f} s")
            print(f"  ends: {cu.ends[0]} / {cu.ends[1]}")
            if a.points:
                for m, T, e, x in zip(cu.mu, cu.lam, cu.error, cu.extra["x0"]):
                    print(f"    α {m:.5f}  T {T:.8f}  ± {e:.1e}  x0 {x:.6f}")


if __name__ == "__main__":
    main()
