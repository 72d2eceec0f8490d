"""Reproduce the quantitative statements of the paper; write docs/paper.md and its figures.

Run:  python benchmarks/paper.py [--quick] [--out docs]

Every number in docs/paper.md comes from this script; tests/test_paper.py checks the
functions below against the exact solution (rodopt.exact), closed forms and the
structured BVP.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rodopt import Config, Direct, Problem, SolverOptions, Windows, make_mesh, make_model, solve  # noqa: E402
from rodopt.api import check  # noqa: E402
from rodopt.exact import exact_simple, regime_thresholds  # noqa: E402
from rodopt.theory import statement_weights  # noqa: E402

LN = float(np.log(2 + np.sqrt(3)))
LIMIT = float(2 * np.sqrt(3) - LN)


def compare(T=4.91635, per_turn=100):
    """fig:compare: direct against exact at T = 4.91635."""
    ex = exact_simple(T)
    p = Problem(make_model("simple"), make_mesh(T, per_turn))
    s = solve(p)
    an = check(s, p)
    return {"T": T, "per_turn": per_turn, "E_exact": ex.energy, "E_direct": s.energy,
            "u_max_diff": float(np.abs(s.u - ex.u(s.x)).max()), "x0_exact": ex.x0, "x0_direct": an.x0,
            "atoms_exact": ex.atoms, "atoms_direct": an.atoms[:, :2], "x": s.x, "u_direct": s.u}


def x0_and_energy_vs_T(Ts, direct_Ts=(), per_turn=100):
    """fig:x0t and fig:FvsT: x0(T) and F − T/2 from the exact solution, direct spot checks."""
    rows = []
    for T in Ts:
        ex = exact_simple(T)
        rows.append((T, ex.x0 if ex.regime == "interval" else np.nan, ex.energy - T / 2, ex.regime))
    spots = []
    for T in direct_Ts:
        p = Problem(make_model("simple"), make_mesh(T, per_turn))
        s = solve(p)
        an = check(s, p)
        spots.append((T, an.x0, s.energy - T / 2))
    return rows, spots


def misprint(per_turn=100):
    """thm:structure_g_3: measured weights of the rod coil (G ≠ 1) against statement and proof."""
    cfg = Config.from_yaml(Path(__file__).resolve().parents[1] / "configs" / "rod.yaml",
                           [f"mesh.per_turn={per_turn}"])
    s = solve(cfg)
    an = check(s)
    pr = an.prediction
    return {"G": an.G, "P": pr.P, "p": pr.p, "measured": an.atoms[:, :2], "proof": pr.atoms[:, 1],
            "statement": statement_weights(pr)}


def poincare():
    """ineq:Poincare on [0, 1]: c = 1/b² with tan b = b, optimizer a + cos(b(1 − x)), a = −cos b;
    and the same c from a finite-element eigenproblem (u(0) = 0, ∫u = 0)."""
    b = brentq(lambda t: np.tan(t) - t, np.pi + 0.1, 1.5 * np.pi - 1e-9)
    a = -np.cos(b)
    # FE check: P1 elements on [0, 1], u(0) = 0, constraint ∫u = 0 by projection
    n = 400
    h = 1.0 / n
    K = (np.diag(np.r_[2 * np.ones(n - 1), 1]) - np.diag(np.ones(n - 1), 1) - np.diag(np.ones(n - 1), -1)) / h
    M = (np.diag(np.r_[4 * np.ones(n - 1), 2]) + np.diag(np.ones(n - 1), 1) + np.diag(np.ones(n - 1), -1)) * h / 6
    w = np.r_[np.ones(n - 1) * h, h / 2]                    # ∫u = w·u
    Q, _ = np.linalg.qr(np.c_[w, np.eye(n)[:, : n - 1]])
    Z = Q[:, 1:]                                            # basis of {w·u = 0}
    from scipy.linalg import eigh
    lam = eigh(Z.T @ K @ Z, Z.T @ M @ Z, eigvals_only=True)[0]
    return {"b": float(b), "a": float(a), "c": float(1 / b ** 2), "c_fe": float(1 / lam)}


def double_well(alphas, kind, per_turn=200, starts=None):
    """sec:symmetry Example 2: double well on [0, 1], u(0) = u(1) = 0; free (multistart) and symmetric."""
    x = make_mesh(1.0, per_turn).x
    starts = starts or {"sin(pi x)": np.sin(np.pi * x), "-sin(pi x)": -np.sin(np.pi * x),
                        "sin(2 pi x)": np.sin(2 * np.pi * x), "-sin(2 pi x)": -np.sin(2 * np.pi * x),
                        "1-cos(2 pi x)": 1 - np.cos(2 * np.pi * x), "cos(2 pi x)-1": np.cos(2 * np.pi * x) - 1}
    rows = []
    for alpha in alphas:
        m = make_model("double-well", {"alpha": float(alpha)})
        best = {}
        for sym in (False, True):
            energies = []
            for name, u0 in starts.items():
                u0 = 0.5 * (u0 + u0[::-1]) if sym else u0
                p = Problem(m, make_mesh(1.0, per_turn), u_left=0.0, u_right=0.0,
                            constraints=(Windows(kind),), symmetric=sym)
                s = solve(p, Direct(u0))
                if s.success:
                    energies.append((s.energy, name))
            best[sym] = min(energies)
        rows.append((alpha, best[False][0], best[False][1], best[True][0], best[True][1],
                     2 * np.pi ** 2 + 3 * alpha / 8))
    return rows


def _fig(path, draw):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    draw(ax)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)


def figures_x0_F(arr, spots, out: Path) -> None:
    """x0t.png and FvsT.png: the exact curves (T, x0, F − T/2 in the columns of `arr`), the direct
    solves as markers, the limits as dotted lines; each y range fitted to the data (the text's
    limit 1 of F − T/2 lies far below the data: said in a note, not drawn as a line that empties
    the axes)."""
    def fitted(ax, y):
        y = np.asarray(y, float)
        y = y[np.isfinite(y)]
        lo, hi = float(y.min()), float(y.max())
        pad = 0.08 * (hi - lo or 1.0)
        ax.set_ylim(lo - pad, hi + pad)

    def x0(ax):
        ax.plot(arr[:, 0], arr[:, 1], "k-", label="x0 (exact)")
        ax.plot([s[0] for s in spots], [s[1] for s in spots], "C1o", label="direct solve, 100 per turn")
        ax.axhline(LN, color="C0", ls=":", label=f"limit ln(2+√3) = {LN:.4f}")
        fitted(ax, np.r_[arr[:, 1], [s[1] for s in spots], LN])
        ax.set_xlabel("T, length in turns")
        ax.set_ylabel("x0, start of the contact (turns)")
        ax.legend(fontsize=8, loc="lower right")

    def energy(ax):
        ax.plot(arr[:, 0], arr[:, 2], "k-", label="F − T/2 (exact)")
        ax.plot([s[0] for s in spots], [s[2] for s in spots], "C1o", label="direct solve, 100 per turn")
        ax.axhline(LIMIT, color="C0", ls=":", label=f"limit 2√3 − ln(2+√3) = {LIMIT:.4f}")
        fitted(ax, np.r_[arr[:, 2], [s[2] for s in spots], LIMIT])
        ax.text(0.98, 0.05, "the paper's text says the limit is 1\n(below this range)", transform=ax.transAxes,
                ha="right", va="bottom", fontsize=8, color="C3")
        ax.set_xlabel("T, length in turns")
        ax.set_ylabel("F − T/2 (energy less T/2)")
        ax.legend(fontsize=8, loc="center right")

    _fig(out / "x0t.png", x0)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax, zoom) = plt.subplots(2, 1, figsize=(6.5, 6.0), gridspec_kw={"height_ratios": (1, 1), "hspace": 0.4})
    energy(ax)
    late = arr[:, 0] >= 4.0                 # past the first oscillation: the approach to the limit
    zoom.plot(arr[late, 0], arr[late, 2] - LIMIT, "k-", lw=1.0, label="exact")
    sp = [s for s in spots if s[0] >= 4.0]
    zoom.plot([s[0] for s in sp], [s[2] - LIMIT for s in sp], "C1o", label="direct solve, 100 per turn")
    zoom.axhline(0.0, color="C0", ls=":")
    fitted(zoom, np.r_[arr[late, 2] - LIMIT, [s[2] - LIMIT for s in sp]])
    zoom.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
    zoom.set_xlabel("T, length in turns")
    zoom.set_ylabel("F − T/2 − (2√3 − ln(2+√3))")
    zoom.set_title("zoom, T ≥ 4: the oscillation about the limit", fontsize=9)
    zoom.legend(fontsize=8, loc="lower right")
    fig.savefig(out / "FvsT.png", dpi=130, bbox_inches="tight")
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "docs"))
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    L = []

    t1, tc = regime_thresholds()
    L += ["## Regime thresholds of the simple model", "",
          f"- no contact for T ≤ {t1:.10f} (closed form 2·arccosh(4 sinh ½) = {2 * np.arccosh(4 * np.sinh(0.5)):.10f})",
          f"- one contact point for {t1:.5f} < T < T_c = {tc:.6f}; a contact interval beyond", ""]

    c = compare()
    _fig(out / "compare.png", lambda ax: (ax.plot(c["x"], exact_simple(c["T"]).u(c["x"]), "k-", lw=2, label="exact"),
                                          ax.plot(c["x"], c["u_direct"], "C1--", label="direct, 100/turn"),
                                          ax.set_xlabel("x"), ax.set_ylabel("u"), ax.legend()))
    L += ["## fig:compare — direct against exact, T = 4.91635", "", "![](compare.png)", "",
          "| | exact | direct (100 per turn) |", "|---|---|---|",
          f"| energy | {c['E_exact']:.12f} | {c['E_direct']:.12f} |",
          f"| x0 | {c['x0_exact']:.8f} | {c['x0_direct']:.8f} |",
          f"| max abs u difference | | {c['u_max_diff']:.2e} |", "",
          "atoms (position, weight), exact / direct:", ""]
    for (ze, we), (zd, wd) in zip(c["atoms_exact"], c["atoms_direct"]):
        L.append(f"- {ze:.6f}, {we:.6f} / {zd:.6f}, {wd:.6f}")
    L.append("")

    Ts = np.linspace(2.0, 40.0, 96 if a.quick else 381)
    rows, spots = x0_and_energy_vs_T(Ts, (5.0, 10.0, 20.0) if a.quick else (5.0, 10.0, 20.0, 40.0))
    arr = np.array([r[:3] for r in rows], float)
    figures_x0_F(arr, spots, out)
    e40 = exact_simple(40.0)
    L += ["## fig:x0t and fig:FvsT", "", "![](x0t.png)", "", "![](FvsT.png)", "",
          f"- x0(40) = {e40.x0:.10f} (exact); ln(2+√3) = {LN:.10f}; direct at 100 per turn: "
          + ", ".join(f"T = {T:g}: {x0:.6f}" for T, x0, _ in spots),
          f"- F − T/2 at T = 40: {e40.energy - 20:.10f}; limit 2√3 − ln(2+√3) = {LIMIT:.10f}.",
          "- The text at `fig:FvsT` says the limit is 1, \"the energy of u ≡ 0 on a unit interval\". "
          "Under the stated functional (b = (u+1)²/2) that energy is 1/2, and the computed limit is "
          f"{LIMIT:.6f}, not 1: the text and the functional disagree.", ""]

    mp = misprint()
    L += [f"## The misprint of thm:structure_g_3 — rod coil (configs/rod.yaml), G = {mp['G']:.6f}, P = {mp['P']}, p = {mp['p']:.6f}", "",
          "| position | measured | proof: g1(1 − i/P), g1(i+1)/P | statement: (G − i/P)g1, (G+i)/P·g1 |", "|---|---|---|---|"]
    for (z, w), pw, sw in zip(mp["measured"], mp["proof"], mp["statement"]):
        L.append(f"| {z:.5f} | {w:.6f} | {pw:.6f} | {sw:.6f} |")
    L += ["", f"max |measured − proof| = {np.abs(mp['measured'][:, 1] - mp['proof']).max():.2e}, "
          f"max |measured − statement| = {np.abs(mp['measured'][:, 1] - mp['statement']).max():.2e}.", ""]

    pc = poincare()
    alphas = [20, 35, 40] if a.quick else [10, 15, 20, 25, 30, 32, 35, 38, 40, 42, 45, 50]
    L += ["## sec:symmetry Example 2 — double well on [0, 1], u(0) = u(1) = 0", "",
          f"Poincaré constant (ineq:Poincare): tan b = b gives b = {pc['b']:.6f}, a = −cos b = {pc['a']:.6f}, "
          f"c = 1/b² = {pc['c']:.6f}; finite elements (400 cells): c = {pc['c_fe']:.6f}. "
          f"The claimed window is α ∈ (16π²/5, 2/c] = ({16 * np.pi ** 2 / 5:.3f}, {2 / pc['c']:.3f}].", "",
          "Minimum energy over six starts (±sin πx, ±sin 2πx, ±(1 − cos 2πx)), free and with u(x) = u(1 − x). "
          "The problem is nonconvex; these are the best of the local minima found, not certified global minima.", ""]
    for kind, label in ((">=", "as printed, ∫u ≥ 0"), ("=", "as an equality, ∫u = 0")):
        rows = double_well(alphas, kind)
        L += [f"Constraint {label}:", "", "| α | free | (start) | symmetric | (start, symmetrized) | F(sin 2πx) = 2π² + 3α/8 | free < symmetric |",
              "|---|---|---|---|---|---|---|"]
        for al, ef, sf, es, ss, fs in rows:
            L.append(f"| {al} | {ef:.6f} | {sf} | {es:.6f} | {ss} | {fs:.6f} | {'yes' if ef < es - 1e-8 else 'no'} |")
        L.append("")
    text = "# The paper reproduced\n\nGenerated by `python benchmarks/paper.py`" + (" --quick" if a.quick else "") + \
        " (rodopt's direct solver at 100–200 nodes per turn, the exact simple-model solution, and the structured BVP).\n\n" + "\n".join(L) + "\n"
    (out / "paper.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
