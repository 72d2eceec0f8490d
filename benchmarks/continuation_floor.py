"""The floor of a continuation step: a minimal numpy/scipy pseudo-arclength loop against ``rodopt continue``.

Run:  python benchmarks/continuation_floor.py [--nodes 400] [--repeat 3] [--baseline DIR]

The problem: −u'' = λ eᵘ on (0, 1), u(0) = u(1) = 0, no windows, from λ = 0.5 on the lower
branch around the fold λ* = 8 / sinh² s (s tanh s = 1, λ* = 3.5138307…) back to λ = 0.5 on the
upper branch.

* The floor: finite differences on N interior nodes, pseudo-arclength (arclength in the
  discrete L² norm of u and λ), Newton on the bordered system [[F_u, F_λ], [h u̇ᵀ, λ̇]] (one
  sparse LU per Newton step; the tangent from the last one), the step doubled after an easy
  corrector and halved after a hard one, the fold where dλ/ds changes sign (located by
  secant steps on dλ/ds, each a corrected point), the stability of every point by the signs
  of the pivots of F_u (Sylvester: F_u is symmetric tridiagonal, its LDLᵀ pivots by a
  recurrence), the last point put back on λ = 0.5.  About 70 lines, below.
* rodopt: :func:`rodopt.continue_branch` (what ``rodopt continue`` runs, in this process, no
  files) on the configuration a = 1, b = −2λ eᵘ (so −2u'' + b'(u) = 0 is the same equation),
  ``constraint.kind: none``, N + 1 cells on [0, 1].

Both are timed side by side, ``--repeat`` times each (the best is kept: the machine is
shared), and the ratio printed with each one's points, fold and fold error (both O(h²); the
two discretizations differ, so their constants do too).  ``--baseline DIR`` times a second
rodopt, the source tree in DIR (another checkout, e.g. the main branch), in a child process
in the same rounds, so a change is measured against what it replaces under the same load.
Nothing is optimised here: it measures.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.optimize import brentq


def lam_star() -> float:
    s = brentq(lambda s: s * math.tanh(s) - 1.0, 0.5, 2.0)
    return 8.0 / math.sinh(s) ** 2


def _negative_pivots(diag: np.ndarray, off: float) -> int:
    """Number of negative LDLᵀ pivots of the symmetric tridiagonal (diag, off): its Morse index."""
    d, neg = diag[0], int(diag[0] < 0)
    for a in diag[1:]:
        d = a - off * off / d
        neg += d < 0
    return neg


def floor_loop(N: int, lam0: float = 0.5, ds0: float = 0.2, tol: float = 1e-10, max_steps: int = 400) -> dict:
    """The minimal pseudo-arclength loop; returns points, fold, Morse indices."""
    h = 1.0 / (N + 1)
    K = sp.diags([-np.ones(N - 1), 2 * np.ones(N), -np.ones(N - 1)], [-1, 0, 1], format="csc") / h ** 2
    wgt = np.concatenate([np.full(N, h), [1.0]])            # arclength in the discrete L2 norm of u

    def F(u, lam):
        return K @ u - lam * np.exp(u)

    def bordered(z, t):
        eu = np.exp(z[:-1])
        return spla.splu(sp.bmat([[K - sp.diags(z[-1] * eu), sp.csc_matrix(-eu[:, None])],
                                  [sp.csr_matrix((wgt * t)[None, :-1]), sp.csr_matrix([[t[-1]]])]], format="csc"))

    def correct(z0, t, ds):
        """Newton on F = 0, ⟨t, z − z0⟩ = ds; (z, its tangent, Newton steps) or None."""
        zp = z0 + ds * t
        zn = zp.copy()
        for it in range(8):
            lu = bordered(zn, t)
            dz = lu.solve(-np.concatenate([F(zn[:-1], zn[-1]), [(wgt * t) @ (zn - zp)]]))
            zn += dz
            if np.abs(dz).max() < tol:
                tn = lu.solve(np.concatenate([np.zeros(N), [1.0]]))     # the tangent: [F_z; tᵀ] τ = e
                return zn, tn / math.sqrt((wgt * tn) @ tn), it
        return None

    u = np.zeros(N)
    for _ in range(30):                               # the start: Newton in u at λ0
        du = spla.spsolve((K - sp.diags(lam0 * np.exp(u))).tocsc(), -F(u, lam0))
        u += du
        if np.abs(du).max() < tol:
            break
    t = np.concatenate([spla.spsolve((K - sp.diags(lam0 * np.exp(u))).tocsc(), np.exp(u)), [1.0]])
    t /= math.sqrt((wgt * t) @ t)
    z = np.concatenate([u, [lam0]])
    pts, morse, ds, fold = [z.copy()], [0], ds0, None
    for _ in range(max_steps):
        out = correct(z, t, ds)
        if out is None:
            ds *= 0.5
            continue
        zn, tn, it = out
        if fold is None and t[-1] * tn[-1] < 0:
            # dλ/ds changed sign: secant steps on dλ/ds from z (each a corrected point)
            s0, d0, s1, d1 = 0.0, t[-1], ds, tn[-1]
            for _ in range(4):
                s = s1 - d1 * (s1 - s0) / (d1 - d0)
                zs, ts, _ = correct(z, t, s)
                s0, d0, s1, d1 = s1, d1, s, ts[-1]
                if abs(s1 - s0) < 1e-10:
                    break
            fold = zs[-1]
        z, t = zn, tn
        pts.append(z.copy())
        morse.append(_negative_pivots(2 / h ** 2 - z[-1] * np.exp(z[:-1]), -1 / h ** 2))
        ds = min(2 * ds, 1.0) if it <= 2 else ds * (0.5 if it >= 5 else 1.0)
        if fold is not None and z[-1] <= lam0:
            # the last point back at λ0 exactly: Newton in u at fixed λ0
            u = z[:-1]
            for _ in range(30):
                du = spla.spsolve((K - sp.diags(lam0 * np.exp(u))).tocsc(), -F(u, lam0))
                u = u + du
                if np.abs(du).max() < tol:
                    break
            pts[-1] = np.concatenate([u, [lam0]])
            break
    return {"points": len(pts), "fold": fold, "morse": morse, "lam_end": pts[-1][-1]}


def rodopt_loop(N: int, lam0: float = 0.5) -> dict:
    import rodopt
    cfg = {"model": {"name": "custom", "a": "1", "b": "-2*lam*exp(u)", "params": {"lam": lam0}},
           "domain": {"T": 1.0, "u_left": 0.0, "u_right": 0.0}, "mesh": {"per_turn": N + 1},
           "constraint": {"kind": "none"}}
    run = rodopt.continue_branch(cfg, "model.params.lam", lam0, 4.0, max_branches=1)
    res = run.result
    folds = [p.param for p in res.special_points if p.type == "fold"]
    (br,) = res.branches[:1]
    return {"points": len(br.points), "fold": folds[0] if folds else None, "lam_end": float(br.param[-1])}


_CHILD = """
import json, sys, time
sys.path.insert(0, {bench!r})
import continuation_floor as cf
import rodopt
cf.rodopt_loop(50)
print(json.dumps({{"rodopt": rodopt.__file__}}), flush=True)
for line in sys.stdin:                   # one round per line: the parent's rounds and these alternate
    t0 = time.perf_counter()
    r = cf.rodopt_loop({nodes})
    print(json.dumps({{"t": time.perf_counter() - t0, **r}}), flush=True)
"""


def baseline_child(src: str, nodes: int) -> subprocess.Popen:
    """A child process that times `rodopt_loop` with the rodopt of the source tree `src`, one round
    per line written to it (so it never runs at the same time as the parent's rounds)."""
    env = {**os.environ, "PYTHONPATH": os.path.abspath(src)}
    code = _CHILD.format(bench=os.path.dirname(os.path.abspath(__file__)), nodes=nodes)
    proc = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True, env=env, cwd=os.path.abspath(src))
    where = json.loads(proc.stdout.readline())["rodopt"]
    if not os.path.abspath(where).startswith(os.path.abspath(src)):
        raise SystemExit(f"--baseline {src}: the child imported rodopt from {where}, not from that tree")
    return proc


def baseline_round(proc: subprocess.Popen) -> dict:
    proc.stdin.write("go\n")
    proc.stdin.flush()
    return json.loads(proc.stdout.readline())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, default=400, help="interior nodes")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline", metavar="DIR", help="also time the rodopt of this source tree (a checkout)")
    a = ap.parse_args(argv)
    ref = lam_star()
    rodopt_loop(50)                                  # CasADi's first build outside the timing
    child = baseline_child(a.baseline, a.nodes) if a.baseline else None
    t_floor, t_rod, t_base, base = [], [], [], None
    for _ in range(a.repeat):                        # side by side: the machine's load falls on all
        t0 = time.perf_counter()
        fl = floor_loop(a.nodes)
        t_floor.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        ro = rodopt_loop(a.nodes)
        t_rod.append(time.perf_counter() - t0)
        if child is not None:
            base = baseline_round(child)
            t_base.append(base["t"])
    if child is not None:
        child.stdin.close()
        child.wait()
    print(f"-u'' = lam e^u on (0, 1), {a.nodes} interior nodes, lam 0.5 -> fold -> 0.5; lam* = {ref:.9f}")
    print(f"{'loop':<34} {'best s':>8} {'points':>7} {'ms/point':>9} {'fold':>13} {'fold error':>11}")
    rows = [("numpy/scipy floor (FD, bordered)", t_floor, fl), ("rodopt continue (P1 + Gauss)", t_rod, ro)]
    if base is not None:
        rows.append((f"baseline rodopt ({os.path.basename(os.path.abspath(a.baseline))})", t_base, base))
    for name, t, r in rows:
        err = (r["fold"] - ref) if r["fold"] is not None else float("nan")
        print(f"{name:<34} {min(t):>8.3f} {r['points']:>7d} {1e3 * min(t) / r['points']:>9.2f} "
              f"{r['fold'] if r['fold'] is not None else float('nan'):>13.8f} {err:>+11.2e}")
    m = np.asarray(fl["morse"])
    print(f"floor: Morse index 0 on {int((m == 0).sum())} points, 1 on {int((m == 1).sum())}; "
          f"ends at lam = {fl['lam_end']:.4f}; rodopt ends at {ro['lam_end']:.4f}")
    print(f"ratio rodopt / floor (best of {a.repeat}): {min(t_rod) / min(t_floor):.2f}x (target <= 2x)")
    if base is not None:
        print(f"ratio baseline / floor (best of {len(t_base)}): {min(t_base) / min(t_floor):.2f}x; "
              f"baseline / rodopt: {min(t_base) / min(t_rod):.2f}x")


if __name__ == "__main__":
    main()
