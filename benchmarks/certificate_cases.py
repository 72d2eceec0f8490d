"""The certificate and the theorem checks on a table of problems beyond the paper's cases.

For each case and resolution: the verdict and the error of every applicable check against
its tolerance, with an independent reference for the solve itself (the exact solution of
the simple model, or the same problem on a 4× finer mesh): the energy difference and
whether the atom counts agree.  Then, per check, the observed order and constant of its
error in h (a least-squares fit of log error against log h over the cases where it applies),
which is the error model behind the tolerances in rodopt.tolerances.

    python benchmarks/certificate_cases.py [--per-turn 50 100 200] [--only NAME ...]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

import rodopt
from rodopt.exact import exact_simple

#: name -> (config without mesh, reference: 'exact' or 'fine')
CASES = {
    "simple T=20": ({"domain": {"T": 20}}, "exact"),
    "simple T=4.91635": ({"domain": {"T": 4.91635}}, "exact"),
    "simple T=3 (point)": ({"domain": {"T": 3}}, "exact"),
    "simple T=3.7 (just past T_c)": ({"domain": {"T": 3.7}}, "exact"),
    "unequal ends 1, 0.2, T=6": ({"domain": {"T": 6, "u_left": 1, "u_right": 0.2}}, "fine"),
    "unequal ends 1, 2, T=9": ({"domain": {"T": 9, "u_left": 1, "u_right": 2}}, "fine"),
    "window 0.5, T=4": ({"domain": {"T": 4}, "constraint": {"window": 0.5}}, "fine"),
    "window 1.5, T=8": ({"domain": {"T": 8}, "constraint": {"window": 1.5}}, "fine"),
    "window 2, T=10": ({"domain": {"T": 10}, "constraint": {"window": 2}}, "fine"),
    "custom convex k=2, T=10": ({"model": {"name": "custom", "params": {"k": 2}, "a": "1/2",
                                           "b": "k*(u+1)^2/2"}, "domain": {"T": 10}}, "fine"),
    "custom nonconvex cubic, T=5": ({"model": {"name": "custom", "a": "1/2", "b": "(u+1)^2/2 - 0.3*u^3"},
                                     "domain": {"T": 5}}, "fine"),
    "custom nonconvex coercive, T=8": ({"model": {"name": "custom", "a": "1/2 + 0.1*u^2",
                                                  "b": "(u+1)^2/2 + 0.1*cos(3*u)"}, "domain": {"T": 8}}, "fine"),
    "rod coil r=2, T=6": ({"model": {"name": "rod", "params": {"r": 2.0, "alpha": 0.5}}, "domain": {"T": 6}},
                          "fine"),
    "boundary contact -0.5, T=4": ({"domain": {"T": 4, "u_left": -0.5, "u_right": -0.5}}, "fine"),
    "equality windows T=5": ({"domain": {"T": 5}, "constraint": {"kind": "="}}, "fine"),
    "no windows T=6": ({"domain": {"T": 6}, "constraint": {"kind": "none"}}, "fine"),
    "simple T=100": ({"domain": {"T": 100}}, "exact"),
}


def run(name, per_turn):
    cfg, ref = CASES[name]
    cfg = {**cfg, "mesh": {"per_turn": per_turn}}
    t0 = time.perf_counter()
    sol = rodopt.solve(cfg)
    an = rodopt.analyze(sol) if sol.success else None
    seconds = time.perf_counter() - t0
    if ref == "exact":
        ex = exact_simple(cfg["domain"]["T"])
        ref_energy, ref_atoms = ex.energy, len(ex.atoms)
    else:
        fine = rodopt.solve({**cfg, "mesh": {"per_turn": 4 * per_turn}})
        ref_energy = fine.energy
        ref_atoms = len(rodopt.analyze(fine, unconstrained=False).atoms) if fine.success else None
    return sol, an, seconds, ref_energy, ref_atoms


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-turn", type=int, nargs="+", default=[50, 100, 200])
    ap.add_argument("--only", nargs="+", help="run only cases whose name contains one of these")
    a = ap.parse_args(argv)
    names = [n for n in CASES if not a.only or any(o in n for o in a.only)]
    errors: dict[str, list[tuple[float, float]]] = {}
    for name in names:
        for pt in a.per_turn:
            sol, an, sec, e_ref, n_ref = run(name, pt)
            if an is None:
                print(f"{name:<34} {pt:>4}  solve failed: {sol.status}")
                continue
            cert = "pass" if an.certificate.passed else "FAIL"
            th = {True: "pass", False: "FAIL", None: "n/a"}[an.theory_passed]
            print(f"{name:<34} {pt:>4}  {sec:6.2f} s  |F - F_ref| {abs(sol.energy - e_ref):.2e}  atoms {len(an.atoms)}"
                  f" (ref {n_ref})  certificate {cert}  theory {th}")
            for group, checks in (("cert", an.certificate.checks), ("theory", an.theory)):
                for k, c in checks.items():
                    if c.applicable:
                        flag = "" if c.passed else "   <-- FAIL"
                        print(f"      {group:<6} {k:<30} {c.error:10.3e} / {c.tolerance:10.3e}{flag}")
                        if c.error > 0 and math.isfinite(c.error):
                            errors.setdefault(k, []).append((1.0 / pt, c.error))
                    else:
                        print(f"      {group:<6} {k:<30} n/a: {c.reason[:90]}")
    print("\nerror model per check: error ≈ C h^k (fit over all cases and resolutions where it applies)")
    for k, pts in sorted(errors.items()):
        h, e = np.array(pts).T
        if np.unique(h).size < 2:
            continue
        slope, icpt = np.polyfit(np.log(h), np.log(e), 1)
        # the constant that bounds every case at the fitted order
        C = float(np.max(e / h ** slope))
        print(f"  {k:<30} k = {slope:5.2f}   C (max over cases) = {C:.3g}   largest error {e.max():.3g}")


if __name__ == "__main__":
    main()
