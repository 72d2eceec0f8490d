"""Cost of rodopt against problem size: time, iterations and peak memory.

Run:  python benchmarks/scaling.py [--quick] [--out DIR]

Each size runs in a fresh subprocess (so peak RSS is that size's own, from
``resource.getrusage``): the simple model at T = 20 … 1000, 100 per turn (up to 10⁵
nodes), and at T = 20 for 50 … 800 per turn.  Columns: nodes, build, solve and
analysis seconds (transcription + nlpsol; IPOPT; polish + atoms + theory checks),
the second-order check's seconds, IPOPT
iterations, seconds per iteration, peak RSS in MB.  Fits the exponent of total
time (build + solve) against T and of the analysis time against nodes.
``--quick`` stops at T = 200 and 400 per turn.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

CHILD = r"""
import json, resource, sys, time
from rodopt import Problem, SolverOptions, make_mesh, make_model
from rodopt.analysis import measure
from rodopt.solve import solve_problem
T, n = float(sys.argv[1]), int(sys.argv[2])
p = Problem(make_model("simple"), make_mesh(T, n))
s = solve_problem(p, SolverOptions())
if sys.argv[3] == "solve":
    an = so = None
    ana = sec = float("nan")
else:
    t0 = time.perf_counter()
    an = measure(p, s)
    ana = time.perf_counter() - t0
    from rodopt.kkt import second_order
    t0 = time.perf_counter()
    so = second_order(p, an.kkt.u, an.force)
    sec = time.perf_counter() - t0
print(json.dumps({"T": T, "per_turn": n, "nodes": int(s.x.size), "build": s.build_seconds,
                  "solve": s.solve_seconds, "analysis": ana, "second_order": sec, "min_eig": so.min_eig if so else None, "iterations": s.iterations,
                  "status": s.status, "polished": bool(an.kkt.converged) if an else True,
                  "atoms": int(an.atoms.shape[0]) if an else -1,
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def measure(T: float, n: int, analysis: bool = True) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(T), str(n), "all" if analysis else "solve"],
                         capture_output=True, text=True,
                         env={"OMP_NUM_THREADS": "1", **__import__("os").environ})
    if out.returncode:
        raise RuntimeError(out.stderr[-2000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


def table(title: str, runs: list[dict]) -> list[str]:
    lines = [title, f"{'T':>6} {'per turn':>8} {'nodes':>7} {'build s':>8} {'solve s':>8} {'analysis s':>10} "
             f"{'2nd ord s':>9} {'iters':>5} {'s/iter':>8} {'RSS MB':>7} {'atoms':>5}  status"]
    for r in runs:
        lines.append(f"{r['T']:>6g} {r['per_turn']:>8} {r['nodes']:>7} {r['build']:>8.2f} {r['solve']:>8.2f} "
                     f"{r['analysis']:>10.2f} {r['second_order']:>9.2f} {r['iterations']:>5} {r['solve'] / max(r['iterations'], 1):>8.4f} "
                     f"{r['rss_mb']:>7.0f} {r['atoms']:>5}  {r['status']}{'' if r['polished'] else ' (polish not converged)'}")
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", help="also write scaling.json and scaling.md here")
    ap.add_argument("--analysis-max-nodes", type=int, default=20001,
                    help="skip the contact analysis above this many nodes (it is not O(N): ~88 s at 50001)")
    a = ap.parse_args(argv)
    Ts = (20, 50, 100, 200) if a.quick else (20, 50, 100, 200, 500, 1000)
    ns = (50, 100, 200, 400) if a.quick else (50, 100, 200, 400, 800)
    by_T, by_n = [], []
    for T in Ts:
        by_T.append(measure(float(T), 100, 100 * T + 1 <= a.analysis_max_nodes))
        print("\n".join(table("", by_T[-1:])[1:]), flush=True)
    for n in ns:
        by_n.append(measure(20.0, n, 20 * n + 1 <= a.analysis_max_nodes))
        print("\n".join(table("", by_n[-1:])[1:]), flush=True)
    lines = table("Simple model, 100 per turn", by_T) + [""] + table("Simple model, T = 20", by_n)
    tot = [r["build"] + r["solve"] for r in by_T]
    e_T = np.polyfit(np.log(Ts), np.log(tot), 1)[0]
    nodes = [r["nodes"] for r in by_T + by_n]
    done = [r for r in by_T + by_n if np.isfinite(r["analysis"])]
    e_a = np.polyfit(np.log([r["nodes"] for r in done]), np.log([r["analysis"] for r in done]), 1)[0]
    e_s = np.polyfit(np.log([r["nodes"] for r in done]), np.log([r["second_order"] for r in done]), 1)[0]
    lines += ["", f"fitted exponent of build + solve time against T (100 per turn): {e_T:.3f}",
              f"fitted exponent of the analysis time against nodes: {e_a:.3f}, of the second-order check: {e_s:.3f}",
              f"largest run: {max(nodes)} nodes, peak RSS {max(r['rss_mb'] for r in by_T + by_n):.0f} MB, "
              f"iterations {min(r['iterations'] for r in by_T + by_n)}–{max(r['iterations'] for r in by_T + by_n)}"]
    print("\n".join(lines))
    if a.out:
        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "scaling.json").write_text(json.dumps({"by_T": by_T, "by_per_turn": by_n, "exponent_T": e_T,
                                                      "exponent_analysis": e_a}, indent=1))
        (out / "scaling.md").write_text("```\n" + "\n".join(lines) + "\n```\n")


if __name__ == "__main__":
    main()
