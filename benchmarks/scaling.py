"""Cost of rodopt against problem size: solve and contact analysis, and whether the analysis is right.

Run:  python benchmarks/scaling.py [--quick | --long | --large [--max-T T]] [--out DIR]

Each size runs in a fresh subprocess (so peak RSS is that size's own, from
``resource.getrusage``): the simple model at T = 20 … 200 at 100 per turn (``--long``
adds T = 500 and 1000, 50 001 and 100 001 nodes: about 25 s and 50 s of solving each),
and T = 20 at 50 … 800 per turn.  Per row:

- nodes, build and solve seconds (transcription + nlpsol; IPOPT) and IPOPT iterations;
- analysis seconds (:func:`rodopt.analysis.measure`: the KKT polish, the atoms, g, H and the
  contact pieces) and its ratio to the solve, and the polish's active-set rounds;
- checks seconds (the theorem checks and the certificate of the analysis) and whether all
  of them pass, the second-order check's seconds;
- atoms found against the exact solution's 2P (:func:`rodopt.exact.exact_simple`), the
  largest position error of the atoms of weight ≥ 5 % of the heaviest (in h), the diffuse
  fraction of the polished mass, and the KKT residual of IPOPT's point and of the polished one;
- peak RSS.

Fits the exponent of build + solve time against T and of the analysis time against nodes
(all rows).  ``--quick`` stops at T = 100 and 200 per turn.

``--large`` measures what one user call costs along the rod's length instead: the simple
model at 100 per turn from T = 10 (10³ nodes) up to ``--max-T`` (default 800, 8·10⁴ nodes;
10⁴ reaches 10⁶; ``--T`` picks sizes), each size in a fresh process: ``rodopt.solve`` with
the default path (:func:`rodopt.corrector.default_method`), or with ``--path coarse``
:class:`~rodopt.corrector.FromCoarse` at every size, and then ``rodopt.analyze(sol, problem,
refine=False, unconstrained=False, diagnostics=False)`` (the polish or the exact
multipliers, the atoms, the pieces, the theorem checks and the certificate).  Per row: the
path taken, its linear solves (the corrector's KKT solves, else IPOPT's iterations), solve
and analysis seconds, peak RSS, the energy and atom count, whether the certificate passes
and whether the theorem's applicable checks do (the failed ones named).  Side by side in
the same run, up to ``--other-max-T``: the other path at the same T (IPOPT alone beside the
corrector, FromCoarse beside IPOPT) with its energy relative to the first one's and its
atom count.  Fits the exponent of solve + analysis time against nodes from 10⁴ nodes on.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

CHILD = r"""
import json, resource, sys, time
import numpy as np
from rodopt import Problem, SolverOptions, make_mesh, make_model
from rodopt.analysis import certify, compare_with_theorem, measure
from rodopt.exact import exact_simple
from rodopt.kkt import second_order
from rodopt.solve import solve_problem
T, n = float(sys.argv[1]), int(sys.argv[2])
p = Problem(make_model("simple"), make_mesh(T, n))
s = solve_problem(p, SolverOptions())
t0 = time.perf_counter()
an = measure(p, s)
ana = time.perf_counter() - t0
t0 = time.perf_counter()
theory = compare_with_theorem(p, an)
cert = certify(p, s, an)
checks = time.perf_counter() - t0
passed = all(c.passed for c in theory.values() if c.applicable) and (cert is None or cert.passed)
failed = sorted(k for k, c in theory.items() if c.applicable and not c.passed)
t0 = time.perf_counter()
so = second_order(p, an.kkt.u, an.force)
sec = time.perf_counter() - t0
ex = exact_simple(T).atoms
pos = None
if an.atoms.shape[0] == ex.shape[0] and ex.shape[0]:
    heavy = ex[:, 1] >= 0.05 * ex[:, 1].max()
    pos = float(np.abs(an.atoms[heavy, 0] - ex[heavy, 0]).max() / p.mesh.h)
total = float(an.force.sum())
print(json.dumps({"T": T, "per_turn": n, "nodes": int(s.x.size), "build": s.build_seconds,
                  "solve": s.solve_seconds, "iterations": s.iterations, "status": s.status,
                  "analysis": ana, "rounds": len(an.kkt.active_set_changes), "polished": bool(an.kkt.converged),
                  "checks": checks, "passed": bool(passed), "failed": failed,
                  "second_order": sec, "min_eig": so.min_eig,
                  "atoms": int(an.atoms.shape[0]), "exact_atoms": int(ex.shape[0]), "position_error_h": pos,
                  "diffuse_fraction": an.diffuse_mass / total if total > 0 else 0.0,
                  "kkt_before": an.kkt.residual_before["max"], "kkt_after": an.kkt.residual_after["max"],
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


LARGE_CHILD = r"""
import json, resource, sys, time
import rodopt
from rodopt import Problem, make_mesh, make_model
from rodopt.corrector import FromCoarse, default_method
from rodopt.methods import Direct
T, n, which = float(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
p = Problem(make_model("simple"), make_mesh(T, n))
default = default_method(p)
main = FromCoarse() if which.startswith("coarse") else default
if which.endswith("other"):
    method = Direct() if isinstance(main, FromCoarse) else FromCoarse()
else:
    method = main
t0 = time.perf_counter()
if isinstance(method, FromCoarse):
    sol, st = method.solve_with_stats(p)
    solves = st.linear_solves
else:
    sol = rodopt.solve(p, method)
    solves = sol.iterations
solve = time.perf_counter() - t0
t0 = time.perf_counter()
an = rodopt.analyze(sol, p, refine=False, unconstrained=False, diagnostics=False)
ana = time.perf_counter() - t0
cert = an.certificate
print(json.dumps({"T": T, "nodes": int(sol.x.size), "path": sol.method or type(method).__name__,
                  "success": bool(sol.success), "solves": int(solves), "solve": solve, "analysis": ana,
                  "energy": float(sol.energy), "atoms": int(an.atoms.shape[0]),
                  "certified": bool(cert is None or cert.passed), "theory": an.theory_passed,
                  "failed": sorted(k for k, c in an.theory.items() if c.applicable and not c.passed),
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""

LARGE_HEADER = (f"{'T':>6} {'nodes':>8} {'path':<24} {'lin.solves':>10} {'solve s':>8} {'analyze s':>9} "
                f"{'an/so':>6} {'RSS MB':>7} {'atoms':>6} {'cert':>5} {'theory':>6}   other path (same T): {'path':<24} "
                f"{'solves':>6} {'solve s':>8} {'analyze s':>9} {'ΔF rel':>8} {'atoms':>6}")


def large_row(r: dict, o: dict | None) -> str:
    s = (f"{r['T']:>6g} {r['nodes']:>8} {r['path']:<24} {r['solves']:>10} {r['solve']:>8.2f} {r['analysis']:>9.2f} "
         f"{r['analysis'] / r['solve']:>6.2f} {r['rss_mb']:>7.0f} {r['atoms']:>6} "
         f"{'pass' if r['certified'] else 'FAIL':>5} {_verdict(r.get('theory')):>6}")
    if o is not None:
        d = (o["energy"] - r["energy"]) / abs(r["energy"])
        s += (f"   {'':>20} {o['path']:<24} {o['solves']:>6} {o['solve']:>8.2f} {o['analysis']:>9.2f} "
              f"{d:>8.1e} {o['atoms']:>6}")
    return s + (f"  theory failed: {', '.join(r['failed'])}" if r.get("failed") else "")


def _verdict(v) -> str:
    return "n/a" if v is None else ("pass" if v else "FAIL")


def large(max_T: float, other: float, only: list | None = None, path: str = "default") -> list[str]:
    """The ``--large`` table: one user call per size, the default path and the other one side by side."""
    Ts = [T for T in (10, 25, 50, 100, 200, 400, 800, 1600, 3200, 10000) if T <= max_T] if only is None else only
    print(LARGE_HEADER, flush=True)
    lines, rows = [LARGE_HEADER], []
    for T in Ts:
        r = measure_large(float(T), 100, path)
        o = measure_large(float(T), 100, path + "-other") if T <= other else None
        rows.append(r)
        lines.append(large_row(r, o))
        print(lines[-1], flush=True)
    big = [r for r in rows if r["nodes"] >= 10_000]
    if len(big) >= 2:
        e = fit([r["nodes"] for r in big], [r["solve"] + r["analysis"] for r in big])
        e_s = fit([r["nodes"] for r in big], [r["solve"] for r in big])
        e_a = fit([r["nodes"] for r in big], [r["analysis"] for r in big])
        lines += ["", f"fitted exponents against nodes ({big[0]['nodes']}–{big[-1]['nodes']}): solve + analysis "
                  f"{e:.2f}, solve {e_s:.2f}, analysis {e_a:.2f}"]
        print(lines[-1])
    return lines


def measure_large(T: float, n: int, which: str) -> dict:
    """One size of ``--large`` in a fresh process (one thread for MUMPS/OpenBLAS)."""
    out = subprocess.run([sys.executable, "-c", LARGE_CHILD, str(T), str(n), which], capture_output=True,
                         text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    if out.returncode:
        raise RuntimeError(out.stderr[-2000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


def measure(T: float, n: int) -> dict:
    """One size in a fresh process (one thread for MUMPS/OpenBLAS)."""
    out = subprocess.run([sys.executable, "-c", CHILD, str(T), str(n)], capture_output=True, text=True,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    if out.returncode:
        raise RuntimeError(out.stderr[-2000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


HEADER = (f"{'T':>6} {'/turn':>5} {'nodes':>7} {'solve s':>8} {'anal. s':>8} {'an/so':>6} {'rounds':>6} "
          f"{'atoms':>5} {'2P':>5} {'pos/h':>6} {'diffuse':>8} {'KKT IPOPT':>9} {'polished':>9} {'checks':>6} "
          f"{'chk s':>6} {'2nd s':>6} {'iters':>5} {'RSS MB':>6}")


def row(r: dict) -> str:
    pos = f"{r['position_error_h']:.2f}" if r["position_error_h"] is not None else "—"
    ok = "pass" if r["passed"] else "FAIL"
    return (f"{r['T']:>6g} {r['per_turn']:>5} {r['nodes']:>7} {r['solve']:>8.2f} {r['analysis']:>8.2f} "
            f"{r['analysis'] / r['solve']:>6.2f} {r['rounds']:>6} {r['atoms']:>5} {r['exact_atoms']:>5} {pos:>6} "
            f"{r['diffuse_fraction']:>8.1e} {r['kkt_before']:>9.1e} {r['kkt_after']:>9.1e} {ok:>6} "
            f"{r['checks']:>6.2f} {r['second_order']:>6.2f} {r['iterations']:>5} {r['rss_mb']:>6.0f}"
            + ("" if r["polished"] else "  (polish not converged)")
            + (f"  failed: {', '.join(r['failed'])}" if r["failed"] else ""))


def fit(xs, ys) -> float:
    """Slope of log y against log x."""
    return float(np.polyfit(np.log(xs), np.log(ys), 1)[0])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    size = ap.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="T ≤ 100 and ≤ 200 per turn")
    size.add_argument("--long", action="store_true", help="also T = 500 and 1000 at 100 per turn (10⁵ nodes)")
    size.add_argument("--large", action="store_true",
                      help="one rodopt.solve + rodopt.analyze per T from 10³ nodes to --max-T, the other path beside")
    ap.add_argument("--max-T", type=float, default=800.0, help="--large: the longest rod (default 800)")
    ap.add_argument("--other-max-T", type=float, default=800.0,
                    help="--large: the other path up to this T (default 800; 0: never)")
    ap.add_argument("--T", type=float, nargs="+", help="--large: just these T")
    ap.add_argument("--path", choices=("default", "coarse"), default="default",
                    help="--large: rodopt's default path, or FromCoarse at every size")
    ap.add_argument("--out", help="also write scaling.json and scaling.md here")
    a = ap.parse_args(argv)
    if a.large:
        lines = large(a.max_T, a.other_max_T, a.T, a.path)
        if a.out:
            out = Path(a.out)
            out.mkdir(parents=True, exist_ok=True)
            (out / "scaling_large.md").write_text("```\n" + "\n".join(lines) + "\n```\n")
        return
    Ts = (20, 50, 100) if a.quick else (20, 50, 100, 200) + ((500, 1000) if a.long else ())
    ns = (50, 100, 200) if a.quick else (50, 100, 200, 400, 800)
    print(HEADER, flush=True)
    by_T = []
    for T in Ts:
        by_T.append(measure(float(T), 100))
        print(row(by_T[-1]), flush=True)
    by_n = []
    for n in ns:
        by_n.append(measure(20.0, n))
        print(row(by_n[-1]), flush=True)
    rows = by_T + by_n
    e_T = fit(Ts, [r["build"] + r["solve"] for r in by_T])
    e_a = fit([r["nodes"] for r in rows], [r["analysis"] for r in rows])
    e_s = fit([r["nodes"] for r in rows], [r["second_order"] for r in rows])
    lines = (["Simple model, 100 per turn", HEADER] + [row(r) for r in by_T] + ["", "Simple model, T = 20", HEADER]
             + [row(r) for r in by_n] + [
        "",
        f"fitted exponent of build + solve time against T (100 per turn): {e_T:.3f}",
        f"fitted exponent of the analysis time against nodes ({min(r['nodes'] for r in rows)}–"
        f"{max(r['nodes'] for r in rows)}): {e_a:.3f}, of the second-order check: {e_s:.3f}",
        f"analysis / solve: at most {max(r['analysis'] / r['solve'] for r in rows):.2f}; polish rounds "
        f"{min(r['rounds'] for r in rows)}–{max(r['rounds'] for r in rows)}; atoms = 2P on "
        f"{sum(r['atoms'] == r['exact_atoms'] for r in rows)} of {len(rows)} rows; checks pass on "
        f"{sum(r['passed'] for r in rows)} of {len(rows)}",
        f"largest run: {max(r['nodes'] for r in rows)} nodes, peak RSS {max(r['rss_mb'] for r in rows):.0f} MB, "
        f"IPOPT iterations {min(r['iterations'] for r in rows)}–{max(r['iterations'] for r in rows)}"])
    print("\n".join(lines[-4:]))
    if a.out:
        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "scaling.json").write_text(json.dumps({"by_T": by_T, "by_per_turn": by_n, "exponent_T": e_T,
                                                      "exponent_analysis": e_a, "exponent_second_order": e_s},
                                                     indent=1))
        (out / "scaling.md").write_text("```\n" + "\n".join(lines) + "\n```\n")


if __name__ == "__main__":
    main()
