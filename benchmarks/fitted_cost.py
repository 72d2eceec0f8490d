"""The structure-fitted refit against the solve it starts from: cost and atom errors.

Run:  python benchmarks/fitted_cost.py

For the simple model (against its exact solution, rodopt.exact) and the rod r = 2, α = ½ (against
the fitted refit on twice the resolution: Richardson), at several T and resolutions: the default
solve's wall time, the refit's (:func:`rodopt.fit`, the analysis that identifies the pieces
included), their ratio, and the largest atom-position and weight errors of the uniform mesh's
analysis and of the refit.  Each case is timed side by side in one process.
"""

from __future__ import annotations

import time

import numpy as np

from rodopt import Problem, fit, make_mesh, make_model, solve
from rodopt.analysis import measure
from rodopt.exact import exact_simple


def _errs(at, ref):
    at = at[np.argsort(at[:, 0])]
    if len(at) != len(ref):
        return float("nan"), float("nan")
    return float(np.abs(at[:, 0] - ref[:, 0]).max()), float(np.abs(at[:, 1] - ref[:, 1]).max())


def main():
    print(f"{'model':<7} {'T':>5} {'n':>4} {'solve s':>8} {'fit s':>7} {'fit/solve':>9} "
          f"{'dx uniform':>11} {'dx fitted':>10} {'dw uniform':>11} {'dw fitted':>10}")
    cases = [("simple", T, n) for T in (7.3, 20.0, 43.5) for n in (50, 100, 200)] + \
            [("rod", 6.0, n) for n in (50, 100)]
    for name, T, n in cases:
        model = make_model(name, {"r": 2.0, "alpha": 0.5} if name == "rod" else {})
        p = Problem(model, make_mesh(T, n))
        t0 = time.perf_counter()
        s = solve(p)
        t_solve = time.perf_counter() - t0
        t0 = time.perf_counter()
        fd = fit(s, p)
        t_fit = time.perf_counter() - t0
        uni = np.asarray(measure(p, s).atoms)[:, :2]
        if name == "simple":
            ref = np.asarray(exact_simple(T).atoms)
            ref = ref[np.argsort(ref[:, 0])]
        else:
            p2 = Problem(model, make_mesh(T, 2 * n))
            f2 = fit(solve(p2), p2)
            ref = f2.atoms + (f2.atoms - fd.atoms) / 3.0 if len(f2.atoms) == len(fd.atoms) else f2.atoms
        dxu, dwu = _errs(uni, ref)
        dxf, dwf = _errs(fd.atoms.copy(), ref)
        print(f"{name:<7} {T:>5g} {n:>4d} {t_solve:>8.3f} {t_fit:>7.3f} {t_fit / t_solve:>9.2f} "
              f"{dxu:>11.2e} {dxf:>10.2e} {dwu:>11.2e} {dwf:>10.2e}")


if __name__ == "__main__":
    main()
