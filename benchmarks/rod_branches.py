"""Branches of the rod coil (r = 2, α = 0.5) over T = 3 … 10: which exist, how stable, where each ends.

Run:  python benchmarks/rod_branches.py [--per-turn 50] [--starts 6] [--step 0.1] [--out DIR]

Continuation in T changes the mesh (the shift-closed grid has a node family anchored at
each end), so :func:`rodopt.follow_branch` (a fixed mesh) does not apply; this script
follows branches in T as sweeps do, point by point, and measures what the continuation
module measures at each point:

1. Seeds: at T = 3, 4, …, 10 the starts of a multistart (the constant one, the homotopy
   from the simple model and ``--starts`` smooth random ones, as :class:`rodopt.Multistart`
   draws them), every end state kept that is not an escape.
2. Each seed is followed up and down in T in steps of ``--step`` with the active-set
   corrector (:class:`rodopt.Corrector`, certified exact KKT points; IPOPT from the mapped
   point as its fallback).  At each point: the energy, the contact structure (number of
   atoms), max ``|u|`` and the stability on the critical cone with the Morse index
   (:func:`rodopt.stability`).
3. A branch ends where a step lands elsewhere: the energy leaves the quadratic
   extrapolation of the last three points by more than 1e-6 relative + 4 × the last third
   difference of the energy scaled to the step (after halving the step down to 1e-3), or max ``|u|`` passes 10 (an escape).  If the smallest eigenvalue on
   the cone falls towards 0 at the last points, the end is a fold (the eigenvalue's linear
   extrapolation to 0 estimates where); otherwise the branch is cut there by a jump.
   The domain ends (3, 10) end the others.
4. Branches traced from different seeds that carry the same energy at the same T (1e-7
   relative) are one branch.

Prints one line per branch (T range, energy range, stability, Morse indices, atoms at both
ends, how each end ends) and writes ``rod_branches.png`` (F(T) − F_low(T) against T, F_low
the lowest energy found at that T; stable solid, unstable dashed, ends marked) with --out.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rodopt import Corrector, Problem, SolverOptions, make_mesh, make_model, stability
from rodopt.analysis import measure
from rodopt.methods import Direct, Homotopy, perturbed_starts

ROD = make_model("rod", {"r": 2.0, "alpha": 0.5})
OPTS = SolverOptions()


@dataclass
class Point:
    T: float
    energy: float
    umax: float
    atoms: int
    morse: int
    min_eig: float
    stable: bool
    sol: object = field(repr=False)


@dataclass
class Branch:
    points: list
    ends: dict        # 'low' / 'high' -> (kind, T estimate)
    seeds: list


def _point(problem: Problem, sol) -> Point:
    an = measure(problem, sol)
    st = stability(problem, an.kkt)
    return Point(problem.mesh.T, sol.energy, float(np.abs(sol.u).max()), int(an.atoms.shape[0]), st.morse_index,
                 float(st.min_eig), bool(st.stable), sol)


def _step(prev: Point, T: float, per_turn: int) -> Point | None:
    p = Problem(ROD, make_mesh(T, per_turn))
    sol = Corrector(prev.sol).solve(p, OPTS)
    return _point(p, sol) if sol.success else None


def _extrapolate(pts: list, T: float) -> float:
    t = np.array([q.T for q in pts[-3:]])
    e = np.array([q.energy for q in pts[-3:]])
    return float(np.polyval(np.polyfit(t, e, min(2, t.size - 1)), T))


def _allowance(pts: list, ds: float) -> float:
    """4 × the last third (or second) difference of the energy, scaled from its spacing to `ds`."""
    e = np.array([q.energy for q in pts[-4:]])
    spacing = abs(pts[-1].T - pts[-2].T)
    k = 3 if e.size >= 4 else 2
    return 4.0 * abs(float(np.diff(e, k)[-1])) * (ds / spacing) ** k


def follow(seed: Point, direction: int, lo: float, hi: float, step: float, per_turn: int):
    """Points from `seed` in one direction and how the branch ends there."""
    pts, ds = [seed], step
    while True:
        T = round(pts[-1].T + direction * ds, 6)
        if T < lo - 1e-9 or T > hi + 1e-9:
            return pts, ("domain end", pts[-1].T)
        q = _step(pts[-1], T, per_turn)
        ok = q is not None and q.umax < 10.0
        if ok and len(pts) >= 3:
            # a smooth branch leaves its quadratic extrapolation by about its third difference
            # (scaled to the step); another branch is a finite jump (T = 7.5: 9e-3) that does not
            # shrink with the step
            ok = abs(q.energy - _extrapolate(pts, T)) <= 1e-6 * max(1.0, abs(q.energy)) + _allowance(pts, ds)
        if ok:
            pts.append(q)
            ds = min(step, 2 * ds)
            continue
        if ds > 1e-3:
            ds /= 2
            continue
        if q is not None and q.umax >= 10.0:
            return pts, ("escape", T)
        eig = np.array([p.min_eig for p in pts[-4:]])
        ts = np.array([p.T for p in pts[-4:]])
        if eig.size >= 3 and eig[-1] < 0.25 * eig[0] and np.all(np.diff(eig) < 0):
            slope, icpt = np.polyfit(ts, eig, 1)
            return pts, ("fold", float(-icpt / slope))
        return pts, ("jump", T)


def _same(a: Point, b: Point) -> bool:
    return abs(a.T - b.T) < 1e-9 and abs(a.energy - b.energy) <= 1e-7 * max(1.0, abs(a.energy))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-turn", type=int, default=50)
    ap.add_argument("--starts", type=int, default=6)
    ap.add_argument("--step", type=float, default=0.1)
    ap.add_argument("--out")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    lo, hi = 3.0, 10.0
    seeds, escapes = [], []
    for T in np.arange(lo, hi + 1e-9, 1.0):
        p = Problem(ROD, make_mesh(float(T), a.per_turn))
        # the starts of a multistart (rodopt.methods.Multistart), every end state kept
        for method in [Direct(), Homotopy()] + [Direct(g) for g in perturbed_starts(p, a.starts, 0)]:
            sol = method.solve(p, OPTS)
            if sol.success and np.abs(sol.u).max() < 10.0:
                seeds.append(_point(p, sol))
            elif sol.success:
                escapes.append((float(T), method.name, sol.energy, float(np.abs(sol.u).max())))
    # distinct seeds
    uniq = []
    for s in seeds:
        if not any(_same(s, u) for u in uniq):
            uniq.append(s)
    for s in uniq:
        print(f"  seed T = {s.T:g}: F = {s.energy:.7f}, atoms {s.atoms}, Morse index {s.morse}, "
              f"max |u| {s.umax:.3g}")
    for T, name, F, umax in escapes:
        print(f"  escape (not a rod: max |u| {umax:.3g}) from the {name} start at T = {T:g}: F = {F:.7f}")
    branches: list[Branch] = []
    for s in uniq:
        if any(any(_same(s, q) for q in b.points) for b in branches):
            continue
        down, end_lo = follow(s, -1, lo, hi, a.step, a.per_turn)
        up, end_hi = follow(s, +1, lo, hi, a.step, a.per_turn)
        pts = down[::-1] + up[1:]
        # the same branch reached from another seed: merge
        other = next((b for b in branches if any(_same(q, r) for q in pts for r in b.points)), None)
        if other is not None:            # one branch: the union of the points, the farther ends
            other.seeds.append(s.T)
            if pts[0].T < other.points[0].T:
                other.ends["low"] = end_lo
            if pts[-1].T > other.points[-1].T:
                other.ends["high"] = end_hi
            known = {round(q.T, 6) for q in other.points}
            other.points = sorted(other.points + [q for q in pts if round(q.T, 6) not in known], key=lambda q: q.T)
            continue
        branches.append(Branch(pts, {"low": end_lo, "high": end_hi}, [s.T]))
    low = {}                     # the lowest rod (not escape) energy at each T
    for b in branches:
        for q in b.points:
            low[round(q.T, 6)] = min(low.get(round(q.T, 6), np.inf), q.energy)
    print(f"rod r = 2, alpha = 0.5, {a.per_turn} per turn, seeds at T = 3 … 10 ({a.starts} random starts each), "
          f"step {a.step}: {len(uniq)} distinct seeds, {len(branches)} branches, {time.perf_counter() - t0:.0f} s")
    print(f"{'branch':>6} {'T from':>7} {'T to':>7} {'F at ends':>24} {'lowest?':>8} {'stable':>7} {'Morse':>6} "
          f"{'atoms':>7}  ends (low; high)")
    for k, b in enumerate(branches):
        P = b.points
        lowest = np.mean([abs(q.energy - low[round(q.T, 6)]) <= 1e-7 * abs(q.energy) for q in P])
        stab = np.mean([q.stable for q in P])
        morse = sorted({q.morse for q in P})
        ends = "; ".join(f"{kind}" + (f" at T ≈ {Tq:.3f}" if kind != "domain end" else "")
                         for kind, Tq in (b.ends["low"], b.ends["high"]))
        print(f"{k:>6} {P[0].T:>7.3f} {P[-1].T:>7.3f} {P[0].energy:>11.7f} {P[-1].energy:>12.7f} {lowest:>8.0%} "
              f"{stab:>7.0%} {str(morse):>6} {P[0].atoms:>3}-{P[-1].atoms:<3}  {ends}")
    if a.out:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(7, 4))
        for k, b in enumerate(branches):
            T = np.array([q.T for q in b.points])
            d = np.array([q.energy - low[round(q.T, 6)] for q in b.points])
            st = np.array([q.stable for q in b.points])
            col = f"C{k % 10}"
            for mask, ls in ((st, "-"), (~st, "--")):
                ax.plot(np.where(mask, T, np.nan), np.where(mask, d, np.nan), ls, color=col, lw=1.4)
            for side, i in (("low", 0), ("high", -1)):
                kind, Tq = b.ends[side]
                if kind != "domain end":
                    ax.plot(T[i], d[i], "o" if kind == "fold" else "x", color=col)
                    ax.annotate({"fold": "LP", "jump": "J", "escape": "E"}[kind], (T[i], d[i]), fontsize=8,
                                xytext=(3, 3), textcoords="offset points")
        esc = [(T, F - low[round(T, 6)]) for T, _, F, _ in escapes if round(T, 6) in low]
        if esc:
            ax.plot(*zip(*esc), "x", color="0.5", ms=5, label="escapes (max |u| > 10: not a rod)")
            ax.legend(fontsize=8, loc="lower left")
        ax.set_xlabel("T (turns)")
        ax.set_ylabel("F − F of the lowest rod branch at T")
        ax.set_title("rod r = 2, α = 0.5: branches (solid stable, dashed unstable)", fontsize=10)
        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        fig.tight_layout()
        fig.savefig(out / "rod_branches.png", dpi=120)
        print(f"wrote {out / 'rod_branches.png'}")


if __name__ == "__main__":
    main()
