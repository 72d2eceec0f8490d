"""Thick rods: the measured tables of docs/thick_rods.rst.

Run:  python benchmarks/thick.py [--quick] [--repeat N] [--full-band] [--only TABLE ...]

Tables (each printed with the command-line that reran it):

- ``limit``: d → 0 on the rod coil (r = 2, α = 0.5, T = 6).  Energy, atoms and forces
  against Problem (A)'s, and the observed order in d.
- ``coil``: d/r from 0.01 to 0.3, the pairwise condition against the parallel-strand
  approximation.  Energy, pitch, contact structure, the true min distance of each, time.
- ``structure``: the force at tol 1e-12: atoms, spread weight, and the atom test.
- ``helix``: the minimal pitch of a uniform helix against the tight-helix literature and
  the constraint.
- ``mesh``: min_distance and energy under refinement at d = 0.1.
- ``cost``: solve time and iterations of the thin problem, the closest pairing and the
  band pairing, median of ``--repeat`` runs in one process.  With ``--full-band`` also
  the direct attempt: nonlinear distance rows on every node pair with y − x in [0.75, 1.25].
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from dataclasses import dataclass

import numpy as np

from rodopt import Problem, SolverOptions, Warm, Windows, make_mesh, make_model, solve
from rodopt.constraints import Constraint, Rows
from rodopt.thickness import (Thickness, ThicknessContinuation, analyze_thickness, group_atoms,
                              helix_closest, helix_min_slope, min_distance)

ROD = {"r": 2.0, "alpha": 0.5}
T = 6.0


def rod():
    return make_model("rod", ROD)


def thin_atoms(sol, h):
    """Problem (A)'s atoms of a thin solution, grouped like the thick ones (raw multipliers)."""
    f = sol.force
    keep = f >= 1e-4 * f.max()
    atoms, _ = group_atoms(sol.window_start[keep], sol.window_end[keep], f[keep], f[keep], h)
    return atoms


def order(ds, errs):
    """Observed orders between successive (d, error) pairs."""
    return [math.log(errs[k + 1] / errs[k]) / math.log(ds[k + 1] / ds[k])
            if errs[k] > 0 and errs[k + 1] > 0 else float("nan") for k in range(len(ds) - 1)]


def solve_thick(mesh, d, model="pairwise", pairing="closest", tol=1e-10, bounds=(-3.0, 3.0), start=None):
    p = Problem(rod(), mesh, constraints=(Windows(), Thickness(d, ROD["r"], model=model)), bounds=bounds)
    t0 = time.perf_counter()
    s = solve(p, ThicknessContinuation(pairing=pairing, start=start), SolverOptions(tol=tol))
    return p, s, time.perf_counter() - t0


def table_limit(a):
    n = 50 if a.quick else 100
    mesh = make_mesh(T, n)
    thin = solve(Problem(rod(), mesh, bounds=(-3, 3)), SolverOptions(tol=1e-12))
    ta = thin_atoms(thin, mesh.h)
    # first order: dF/dδ at δ = 0 is Σ f √(1 + ū²)/2π over the windows (the envelope of B ≥ δ√(1+ū²)/2π)
    ub = 0.5 * (thin.u[mesh.pairs[:, 0]] + thin.u[mesh.pairs[:, 1]])
    slope0 = float(np.sum(thin.force * np.sqrt(1 + ub ** 2)) / (2 * np.pi))
    print(f"\nd -> 0 on the rod coil (r = 2, alpha = 0.5, T = 6, {n} per turn, tol 1e-12)")
    print(f"thin: F = {thin.energy:.10f}, {len(ta)} atoms, total force {thin.force.sum():.6f}; "
          f"first-order slope sum f sqrt(1+u^2)/2pi = {slope0:.6f}")
    print(f"{'d/r':>7} {'F - F_thin':>12} {'(F-Fthin)/d':>12} {'rem/d^2':>9} {'atoms':>5} "
          f"{'max|dx|':>9} {'max|dw|':>9} {'|dW|':>9} {'spread':>9}")
    ds = [0.0025, 0.005, 0.01, 0.02, 0.04, 0.08] if not a.quick else [0.005, 0.01, 0.02, 0.04]
    rows = []
    for d in ds:
        p, s, _ = solve_thick(mesh, d, tol=1e-12)
        rep = s.constraints["thickness"]
        at = rep["atoms"]
        dF = s.energy - thin.energy
        if len(at) == len(ta):
            dx = max(abs(x["x"] - y["x"]) for x, y in zip(at, ta))
            dw = max(abs(x["weight"] - y["weight"]) for x, y in zip(at, ta))
        else:
            dx = dw = float("nan")
        dW = abs(rep["total_weight"] - thin.force.sum())
        rows.append((d, dF, dx, dw, dW))
        print(f"{d:7.4f} {dF:12.5e} {dF / d:12.6f} {(dF - slope0 * d) / d ** 2:9.4f} {len(at):5d} "
              f"{dx:9.2e} {dw:9.2e} {dW:9.2e} {rep['spread_weight']:9.2e}")
    d_, dF_, dx_, dw_, dW_ = (np.array(c) for c in zip(*rows))
    print("observed order of F - F_thin:           ", " ".join(f"{v:.3f}" for v in order(d_, dF_)))
    print("observed order of F - F_thin - slope0 d:", " ".join(f"{v:.3f}" for v in order(d_, np.abs(dF_ - slope0 * d_))))
    print("observed order of max|atom weight - thin|:", " ".join(f"{v:.3f}" for v in order(d_, dw_)))
    print("observed order of |total weight - thin|:  ", " ".join(f"{v:.3f}" for v in order(d_, dW_)))


def table_coil(a):
    n = 50 if a.quick else 100
    mesh = make_mesh(T, n)
    thin = solve(Problem(rod(), mesh, bounds=(-3, 3)))
    print(f"\nThe rod coil (r = 2, alpha = 0.5, T = 6, {n} per turn): pairwise condition vs parallel strands")
    print(f"thin: F = {thin.energy:.8f}")
    print(f"{'d/r':>5} {'model':>9} {'F':>12} {'F-F_thin':>10} {'pitch/r':>9} {'2pi c_h':>9} {'atoms':>5} "
          f"{'spread':>7} {'contact set':>14} {'min D/r - d':>11} {'iters':>5} {'s':>5}")
    ds = [0.01, 0.02, 0.05, 0.1, 0.2, 0.3] if not a.quick else [0.01, 0.1, 0.3]
    for d in ds:
        sols = {}
        for model in ("pairwise", "parallel"):
            p, s, secs = solve_thick(mesh, d, model=model)
            an = analyze_thickness(p, s, test_atoms=False)
            sols[model] = s
            cs = an["contact_intervals"]
            cs = f"[{cs[0][0]:.2f}, {cs[-1][1]:.2f}]" if cs else "none"
            print(f"{d:5.2f} {model:>9} {s.energy:12.8f} {s.energy - thin.energy:10.6f} {an['pitch']:9.6f} "
                  f"{2 * np.pi * helix_min_slope(d):9.6f} {an['atom_count']:5d} "
                  f"{an['spread_fraction']:7.2%} {cs:>14} {an['min_distance'] - d:11.2e} {s.iterations:5d} "
                  f"{secs:5.2f}")
        du = np.abs(sols["parallel"].u - sols["pairwise"].u)
        k = int(np.argmax(du))
        print(f"{'':5} parallel - pairwise: F {sols['parallel'].energy - sols['pairwise'].energy:+.3e}, "
              f"max|du| {du[k]:.2e} at x = {mesh.x[k]:.3f} (u = {sols['pairwise'].u[k]:.3f})")


def table_helix(a):
    print("\nUniform helix of radius r, slope c (rise 2 pi r c per turn), rod diameter d = delta r")
    print(f"{'d/r':>6} {'c_min':>14} {'P/d':>10} {'1 - s*':>10} {'flat c - c_min':>14} "
          f"{'viol(0.999999c)':>15} {'viol(c)':>9} {'offset err':>10} {'solve max|u-c|':>14}")
    for d in (0.01, 0.1, 0.3, 0.5, 1.0, 1.5):
        c = helix_min_slope(d)
        s, D = helix_closest(c)
        flat = d / math.sqrt(4 * math.pi ** 2 - d ** 2)
        mesh = make_mesh(4.0, 40)
        th = Thickness(d)
        from rodopt.thickness import closest_partners
        i, y, _ = closest_partners(mesh.x, np.full(mesh.n, c), d)
        off = float(np.median(y - mesh.x[i]) - s)
        p = Problem(make_model("custom", {}, a="10", b="u"), mesh, u_left=c, u_right=c,
                    constraints=(Windows(), th))
        sol = solve(p, ThicknessContinuation(), SolverOptions(tol=1e-12))
        print(f"{d:6.2f} {c:14.10f} {2 * math.pi * c / d:10.6f} {1 - s:10.3e} {flat - c:14.3e} "
              f"{th.violation(mesh, np.full(mesh.n, c * (1 - 1e-6))):15.3e} "
              f"{th.violation(mesh, np.full(mesh.n, c)):9.1e} {off:10.1e} {np.abs(sol.u - c).max():14.2e}")
    print("literature: Przybyl & Pieranski (2001): at r = 2D the pitch cannot be below about 1.003 D "
          f"(here d/r = 0.5: P/d = {2 * math.pi * helix_min_slope(0.5) / 0.5:.5f})")
    from scipy.optimize import brentq
    c = brentq(lambda c: helix_closest(c)[1] - 2 * (1 + c * c), 0.2, 0.45, xtol=1e-15)
    print(f"Maritan et al. (2000) optimal helix, turn distance = 2 x curvature radius r(1 + c^2): "
          f"P/r = 2 pi c = {2 * math.pi * c:.5f} (literature 2.512), d/r = {2 * (1 + c * c):.5f}")


def table_mesh(a):
    print("\nRefinement at d/r = 0.1 (rod coil, closest pairing): min_distance from u on 8x finer x")
    print(f"{'per_turn':>8} {'F':>14} {'F - F_prev':>11} {'min D/r - d':>12} {'at x':>7} {'thin 2pi min B':>14}")
    prev = None
    from rodopt.thickness import zeta_at
    for n in ((30, 60, 120) if a.quick else (30, 60, 120, 240)):
        mesh = make_mesh(T, n)
        _, s, _ = solve_thick(mesh, 0.1)
        rep = s.constraints["thickness"]
        thin = solve(Problem(rod(), mesh, bounds=(-3, 3)))
        xs = np.linspace(0, T - 1, 200001)
        B = zeta_at(mesh.x, thin.u, thin.zeta, xs + 1) - zeta_at(mesh.x, thin.u, thin.zeta, xs)
        print(f"{n:8d} {s.energy:14.10f} {(s.energy - prev) if prev is not None else float('nan'):11.3e} "
              f"{rep['min_distance'] - 0.1:12.3e} {rep['min_distance_at'][0]:7.3f} {2 * np.pi * B.min():14.3e}")
        prev = s.energy


def table_structure(a):
    print("\nContact structure of the thick coil at tol 1e-12 (IPOPT's tail B*lambda ~ mu shrinks with tol)")
    print("spread = weight not within 2.5 h of an atom; 'atom test' = solve with the atoms' rows alone, then the")
    print("largest violation of the pairwise condition (in D/r) and where")
    print(f"{'d/r':>5} {'per_turn':>8} {'atoms':>5} {'atom weight':>11} {'spread':>9} {'in (X_i,Y_i)':>12} "
          f"{'(Y_i,X_i+1)':>11} {'offset t':>9} {'atom test':>10}  violated on")
    for d in ((0.05, 0.2) if a.quick else (0.01, 0.05, 0.1, 0.2, 0.3)):
        for n in ((50, 100) if a.quick else (50, 100, 200)):
            mesh = make_mesh(T, n)
            p, s, _ = solve_thick(mesh, d, tol=1e-12)
            an = analyze_thickness(p, s)
            rep = s.constraints["thickness"]
            c = rep["contacts"]
            xs = np.array([q["x"] for q in c])
            ws = np.array([q["weight"] for q in c])
            _, spread = group_atoms(xs, np.array([q["y"] for q in c]), ws, ws, mesh.h)
            frac = xs % 1
            inner = float(ws[spread & (frac > 0.43) & (frac < 0.57)].sum())
            outer = float(ws[spread & ((frac >= 0.57) | (frac <= 0.43))].sum())
            off = max((abs(q["y"] - q["x"] - 1) for q in an["atoms"]), default=float("nan"))
            at = an["atom_test"]
            where = ", ".join(f"[{u:.2f}, {v:.2f}]" for u, v in at["violated_at"][:3])
            print(f"{d:5.2f} {n:8d} {an['atom_count']:5d} {sum(q['weight'] for q in an['atoms']):11.6f} "
                  f"{an['spread_weight']:9.2e} {inner:12.2e} {outer:11.2e} {off:9.2e} "
                  f"{2 * np.pi * at['max_violation']:10.2e}  {where}")


@dataclass(frozen=True, eq=False)
class DistanceBand(Constraint):
    """The direct attempt, for comparison: |X(y) − X(x)|²/r² ≥ δ² on every node pair with y − x in [lo, hi]."""

    d: float
    lo: float = 0.75
    hi: float = 1.25
    name = "distance_band"
    linear = False

    def pairs(self, mesh):
        x = mesh.x
        a = np.searchsorted(x, x + self.lo)
        b = np.searchsorted(x, x + self.hi, side="right")
        i = np.repeat(np.arange(x.size), np.maximum(b - a, 0))
        j = np.concatenate([np.arange(p, q) for p, q in zip(a, b) if q > p])
        return i, j

    def apply(self, layout, offset, w, u):
        i, j = self.pairs(layout.mesh)
        s = layout.mesh.x[j] - layout.mesh.x[i]
        Z = w[layout.zeta(j).tolist()] - w[layout.zeta(i).tolist()]
        g = 4 * np.sin(np.pi * s) ** 2 + (2 * np.pi * Z) ** 2
        return [Rows(self.name, np.full(i.size, self.d ** 2), np.full(i.size, np.inf), g=g)]


def _median_run(fn, repeat):
    """Median wall and CPU seconds of `repeat` runs of fn() -> (wall seconds, solution)."""
    out = []
    for _ in range(repeat):
        c0 = time.process_time()
        wall, sol = fn()
        out.append((wall, time.process_time() - c0, sol))
    return statistics.median(o[0] for o in out), statistics.median(o[1] for o in out), out[-1][2]


def table_cost(a):
    n = 100
    mesh = make_mesh(T, n)
    opts = SolverOptions()
    print(f"\nCost on the rod coil (T = 6, {n} per turn, tol 1e-10, box |u| <= 3), median of {a.repeat} runs")
    print("(wall seconds on a shared 2-core machine; CPU seconds of this process, which is single-threaded)")
    print(f"{'d/r':>5} {'what':>28} {'rows':>6} {'iters':>6} {'solves':>6} {'wall s':>7} {'cpu s':>7} {'x thin':>7} "
          f"{'F':>14} {'min D/r - d':>11}")

    def thin():
        p = Problem(rod(), mesh, bounds=(-3, 3))
        t0 = time.perf_counter()
        s = solve(p, opts)
        return time.perf_counter() - t0, s

    t_thin, c_thin, s_thin = _median_run(thin, a.repeat)
    print(f"{0:5.2f} {'thin (Problem (A))':>28} {len(mesh.pairs):6d} {s_thin.iterations:6d} {1:6d} {t_thin:7.2f} "
          f"{c_thin:7.2f} {1:7.2f} {s_thin.energy:14.8f} {'':>11}")
    for d in ((0.1,) if a.quick else (0.02, 0.1, 0.3)):
        for label, pairing, start in (("closest pairing", "closest", None),
                                      ("closest, from the thin sol.", "closest", Warm(s_thin)),
                                      ("band pairing (node partners)", "band", None)):
            def run():
                _, s, secs = solve_thick(mesh, d, pairing=pairing, start=start)
                return secs, s
            secs, cpu, s = _median_run(run, a.repeat)
            rep = s.constraints["thickness"]
            path = rep["continuation"]
            print(f"{d:5.2f} {label:>28} {rep['rows']:6d} {s.iterations:6d} {len(path):6d} {secs:7.2f} "
                  f"{cpu:7.2f} {cpu / c_thin:7.2f} {s.energy:14.8f} {rep['min_distance'] - d:11.2e}"
                  + ("" if s.success else f"  ({s.result.value})"))
    if a.full_band:
        d = 0.1
        band = DistanceBand(d)
        p = Problem(rod(), mesh, constraints=(Windows(), band), bounds=(-3, 3))
        t0, c0 = time.perf_counter(), time.process_time()
        s = Warm(s_thin).solve(p, SolverOptions(ipopt={"max_cpu_time": a.max_cpu}))
        secs, cpu = time.perf_counter() - t0, time.process_time() - c0
        md = min_distance(mesh.x, s.u, d)
        print(f"{d:5.2f} {'direct: distance^2 rows, band':>28} {band.pairs(mesh)[0].size:6d} {s.iterations:6d} "
              f"{1:6d} {secs:7.2f} {cpu:7.2f} {cpu / c_thin:7.2f} {s.energy:14.8f} {md['min_distance'] - d:11.2e}"
              f"  ({s.status}, max|u| = {np.abs(s.u).max():.3g}, from the thin solution)")


TABLES = {"limit": table_limit, "coil": table_coil, "structure": table_structure, "helix": table_helix,
          "mesh": table_mesh, "cost": table_cost}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer and coarser cases")
    ap.add_argument("--repeat", type=int, default=3, help="runs per timing (median)")
    ap.add_argument("--full-band", action="store_true", help="also time the direct attempt (slow)")
    ap.add_argument("--max-cpu", type=float, default=1800.0, help="IPOPT's max_cpu_time for the direct attempt")
    ap.add_argument("--only", nargs="*", choices=sorted(TABLES), help="tables to run (default all)")
    a = ap.parse_args(argv)
    print("python benchmarks/thick.py " + " ".join(sys.argv[1:] if argv is None else argv))
    for name in a.only or TABLES:
        TABLES[name](a)


if __name__ == "__main__":
    main()
