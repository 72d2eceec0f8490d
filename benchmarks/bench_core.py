"""Core solver benchmark: resolution and T scaling, and rodopt against a plain lifted-window script.

Run:  python benchmarks/bench_core.py [--repeat 3] [--quick]

Prints three tables (median of --repeat runs, in-process wall clock):
1. the simple model at T = 20 for 50/100/200/400 nodes per turn: build and solve
   seconds, IPOPT iterations, nonzeros of the constraint Jacobian and of the
   Lagrangian Hessian, energy error against the semi-analytic solution;
2. T = 20, 80, 320 at 100 per turn (cost should grow about linearly in T);
3. T = 20, 400 per turn: rodopt against a plain CasADi/IPOPT script (the whole
   energy as one SX expression, windows lifted, IPOPT's own barrier strategy,
   start u ≡ 1, the same tol 1e-10 and bound_relax_factor 0).
"""

from __future__ import annotations

import argparse
import statistics
import time

import casadi as ca
import numpy as np

from rodopt import Problem, SolverOptions, make_mesh, make_model
from rodopt.exact import exact_simple
from rodopt.solve import solve_problem
from rodopt.transcribe import transcribe

SIMPLE = make_model("simple")


def rodopt_run(T, per_turn):
    p = Problem(SIMPLE, make_mesh(T, per_turn))
    tr = transcribe(p)
    t0 = time.perf_counter()
    s = solve_problem(p, SolverOptions())
    total = time.perf_counter() - t0
    # nonzeros as IPOPT sees them (Hessian: lower triangle), outside the timing
    S = ca.nlpsol("count", "ipopt", tr.nlp, {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes"}})
    return dict(build=s.build_seconds, solve=s.solve_seconds, total=total, iters=s.iterations,
                energy=s.energy, nnz_jac=S.get_function("nlp_jac_g").sparsity_out(1).nnz(),
                nnz_hess=S.get_function("nlp_hess_l").sparsity_out(0).nnz(), ok=s.success)


def plain_run(T, per_turn):
    """What a user would write first: SX over all nodes, lifted windows, IPOPT defaults."""
    t0 = time.perf_counter()
    m = make_mesh(T, per_turn)
    N, h = m.n, np.diff(m.x)
    u, z = ca.SX.sym("u", N), ca.SX.sym("z", N)
    du, um = u[1:] - u[:-1], 0.5 * (u[1:] + u[:-1])
    g2 = 0.5 / np.sqrt(3)
    f = ca.sum1(0.5 * du ** 2 / h + 0.25 * h * ((um - g2 * du + 1) ** 2 + (um + g2 * du + 1) ** 2))
    g = ca.vertcat(z[1:] - z[:-1] - 0.5 * h * (u[1:] + u[:-1]), z[m.pairs[:, 1]] - z[m.pairs[:, 0]])
    S = ca.nlpsol("plain", "ipopt", {"x": ca.vertcat(u, z), "f": f, "g": g},
                  {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-10,
                                                   "bound_relax_factor": 0.0}})
    lbx = np.r_[1.0, np.full(N - 2, -np.inf), 1.0, 0.0, np.full(N - 1, -np.inf)]
    ubx = np.r_[1.0, np.full(N - 2, np.inf), 1.0, 0.0, np.full(N - 1, np.inf)]
    M = m.pairs.shape[0]
    build = time.perf_counter() - t0
    t1 = time.perf_counter()
    r = S(x0=np.r_[np.ones(N), m.x], lbx=lbx, ubx=ubx, lbg=np.zeros(N - 1 + M),
          ubg=np.r_[np.zeros(N - 1), np.full(M, np.inf)])
    solve = time.perf_counter() - t1
    return dict(build=build, solve=solve, total=build + solve, iters=S.stats()["iter_count"],
                energy=float(r["f"]), ok=S.stats()["success"])


def median_of(fn, repeat, *args):
    runs = [fn(*args) for _ in range(repeat)]
    out = dict(runs[0])
    for k in ("build", "solve", "total"):
        out[k] = statistics.median(r[k] for r in runs)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="skip 400 per turn and T = 320")
    a = ap.parse_args(argv)
    rs = (50, 100, 200) if a.quick else (50, 100, 200, 400)
    Ts = (20, 80) if a.quick else (20, 80, 320)

    E20 = exact_simple(20.0).energy
    print(f"Simple model, T = 20 (exact energy {E20:.12f})")
    print(f"{'per_turn':>8} {'nodes':>6} {'nnz J':>7} {'nnz H':>6} {'build s':>8} {'solve s':>8} "
          f"{'iters':>5} {'energy error':>13}")
    errs = []
    for n in rs:
        r = median_of(rodopt_run, a.repeat, 20.0, n)
        errs.append(r["energy"] - E20)
        print(f"{n:>8} {20 * n + 1:>6} {r['nnz_jac']:>7} {r['nnz_hess']:>6} {r['build']:>8.3f} "
              f"{r['solve']:>8.3f} {r['iters']:>5} {errs[-1]:>13.3e}")
    order = -np.polyfit(np.log(rs), np.log(np.abs(errs)), 1)[0]
    print(f"observed order of the energy error: {order:.3f}\n")

    print("Scaling in T at 100 per turn")
    print(f"{'T':>5} {'nodes':>7} {'build s':>8} {'solve s':>8} {'iters':>5} {'s/iter':>8} {'F - T/2':>12}")
    times = []
    for T in Ts:
        r = median_of(rodopt_run, a.repeat, float(T), 100)
        times.append(r["total"])
        print(f"{T:>5} {100 * T + 1:>7} {r['build']:>8.3f} {r['solve']:>8.3f} {r['iters']:>5} "
              f"{r['solve'] / r['iters']:>8.4f} {r['energy'] - T / 2:>12.8f}")
    slope = np.polyfit(np.log(Ts), np.log(times), 1)[0]
    print(f"fitted exponent of total time vs T: {slope:.3f}\n")

    n = rs[-1]
    print(f"T = 20, {n} per turn: rodopt against a plain lifted-window CasADi/IPOPT script")
    print(f"{'':>8} {'build s':>8} {'solve s':>8} {'total s':>8} {'iters':>5} {'energy':>16}")
    ro = median_of(rodopt_run, a.repeat, 20.0, n)
    pl = median_of(plain_run, a.repeat, 20.0, n)
    for name, r in (("rodopt", ro), ("plain", pl)):
        print(f"{name:>8} {r['build']:>8.3f} {r['solve']:>8.3f} {r['total']:>8.3f} {r['iters']:>5} {r['energy']:>16.10f}")
    print(f"ratio rodopt/plain (build + solve): {ro['total'] / pl['total']:.3f}")


if __name__ == "__main__":
    main()
