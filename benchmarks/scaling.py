"""Cost of rodopt against problem size: solve and contact analysis, and whether the analysis is right.

Run:  python benchmarks/scaling.py [--quick | --long] [--out DIR]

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
    ap.add_argument("--out", help="also write scaling.json and scaling.md here")
    a = ap.parse_args(argv)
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
