"""The rod's contact phase diagram in the (α, T) plane, by continuation in T at several α.

Run:  python benchmarks/phase_diagram_rod.py [--per-turn 25] [--alpha 0.1 0.2 …] [--csv F] [--png F]

The rod r = 2, ends u = 1, T ∈ [3, 10].  At each α of the list (default 0.1, 0.15, …, 1.0):

1. the state at T = 3 is solved twice on the uniform mesh — from the default start and by the
   homotopy from the simple model — and classified: ``coil`` (in contact, max |u| ≤ 3.87, the
   model's escape threshold), ``free`` (no contact, |u| within the threshold), ``escape`` (beyond
   it: not a rod);
2. a coil at T = 3 is followed in T to 10 on the structure-fitted system
   (:func:`rodopt.fitted_continuation.continue_in_T`: the atoms move with T, and every change of
   P is solved for at this resolution and at half of it; the printed ± is a third of their
   difference), and the run's end is recorded: T = 10 reached, or where and why the branch stops
   (the Morse index changes — a fold or bifurcation — or the fitted structure fails);
3. without a coil at T = 3 the default-start branch is followed in T on the fitted system's
   locator (:func:`rodopt.fitted_continuation.follow_T`, ``convex_only=False``) for its onset of
   contact, if it has one before T = 10.

The curves of the diagram are then the events joined over α: the onset T_on(α), each change
P k → k + 1 as T_k(α), and the end of the coil branch T_end(α) where it stops short of 10.  Prints
one table row per α (its events with their error estimates), then each curve; writes the CSV
(one row per event: alpha, event, T, error, T_coarse, T_richardson, x0) and the figure.  The
figure of the gallery (``docs/gallery/phase_diagram_rod.png``) and ``phase_diagram_rod.csv``
beside it are made by the default command; it takes a few minutes on one core.
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np

import rodopt
from rodopt import Problem, make_mesh, make_model
from rodopt.continuation import DomainFamily
from rodopt.fitted import FitError
from rodopt.fitted_continuation import continue_in_T, follow_T

ESCAPE = 3.87        # the rod model's escape threshold: a(u) < 1e-3 a(0) beyond it
T_LO, T_HI = 3.0, 10.0
HERE = Path(__file__).resolve().parent
OUT = HERE.parent / "docs" / "gallery"     # the figure and table of the docs' page


def problem(alpha: float, T: float, n: int) -> Problem:
    return Problem(make_model("rod", {"r": 2.0, "alpha": float(alpha)}), make_mesh(T, n))


def classify(sol) -> str:
    umax = float(np.abs(sol.u).max())
    if not sol.success or umax > ESCAPE:
        return "escape"
    return "coil" if float(sol.force.sum()) > 1e-6 else "free"


def one_alpha(alpha: float, n: int) -> dict:
    t0 = time.perf_counter()
    p3 = problem(alpha, T_LO, n)
    starts = {"default": rodopt.solve(p3), "homotopy": rodopt.solve(p3, rodopt.Homotopy(steps=5))}
    kinds = {k: classify(s) for k, s in starts.items()}
    out = {"alpha": alpha, "kinds": kinds, "events": [], "end": None, "end_reason": "", "onset": None,
           "morse_start": None, "onset_reason": "", "T_start": None}
    coil = next((s for k, s in starts.items() if kinds[k] == "coil"), None)
    if coil is not None:
        T0, start, res = T_LO, coil, None
        for shift in (0.0, 0.15):
            # a start within a cell or two of a change of P (its lattices nearly share a chain) cannot
            # be fitted: the branch is then started a little further on (the change in between missed)
            T0 = T_LO + shift
            if shift:
                start = rodopt.solve(problem(alpha, T0, n), rodopt.Homotopy(steps=5))
                if classify(start) != "coil":
                    break
            try:
                res, _ = continue_in_T(DomainFamily(problem(alpha, T0, n)), T0, T_HI, start)
                break
            except ValueError as exc:
                out["end_reason"] = f"not followed from T = {T0:g}: {exc}"
                out["end"] = T0
        out["T_start"] = T0
        if res is not None:
            for sp in res.special_points:
                ev = sp.event
                out["events"].append({"event": f"P {ev.P_before} -> {ev.P_after}" if ev.change == "p_change"
                                      else ev.change, "T": sp.param, "error": sp.error, "T_coarse": ev.coarse,
                                      "T_richardson": ev.richardson, "x0": ev.x0})
            br = res.branches[0]
            last = br.points[-1].param
            out["end"], out["end_reason"] = (T_HI if br.ends[1].startswith("reached") else last), br.ends[1]
            out["morse_start"] = br.points[0].stability.morse_index
    if kinds["default"] == "free":
        try:
            br = follow_T(p3, T_LO, T_HI, 0.1, convex_only=False, max_events=1, start_solution=starts["default"])
        except (FitError, ValueError, RuntimeError) as exc:
            out["onset_reason"] = f"onset search failed: {exc}"
        else:
            on = [e for e in br.events if e["kind"] == "onset"]
            if on:
                e = on[0]
                out["onset"] = e["T"]
                out["events"].append({"event": "onset", "T": e["T"], "error": e["error"], "T_coarse": e["T_coarse"],
                                      "T_richardson": e["T_richardson"], "x0": e["x0"]})
            out["onset_reason"] = f"onset search along T: {br.reason}"
    if coil is None and kinds["default"] != "free":
        out["end_reason"] = "no rod at T = 3 (both starts escape)"
    out["seconds"] = time.perf_counter() - t0
    return out


def curves(rows: list[dict]) -> dict:
    """Each event name -> (alpha, T, error) arrays over the α where it occurs; plus the branch ends."""
    by: dict = {}
    for r in rows:
        for e in r["events"]:
            by.setdefault(e["event"], []).append((r["alpha"], e["T"], e["error"]))
    out = {k: np.array(v) for k, v in by.items()}
    ends = [(r["alpha"], r["end"], 0.0) for r in rows if r["end"] is not None and r["end"] < T_HI - 1e-9]
    if ends:
        out["coil ends"] = np.array(ends)
    return out


def figure(rows: list[dict], cur: dict, path: Path, n: int) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 5))
    marks = {"coil": ("o", "tab:blue"), "free": ("s", "tab:green"), "escape": ("x", "tab:red")}
    seen = set()
    for r in rows:
        k = "coil" if "coil" in r["kinds"].values() else r["kinds"]["default"]
        m, c = marks[k]
        unstable = k == "coil" and (r["morse_start"] or 0) > 0
        label = "state at T = 3: coil, unstable (Morse index 1)" if unstable else f"state at T = 3: {k}"
        ax.plot(r["alpha"], T_LO, m, color=c, mfc="none" if unstable else c,
                label=label if label not in seen else None)
        seen.add(label)
    for name, a in sorted(cur.items()):
        if name == "coil ends":
            ax.plot(a[:, 0], a[:, 1], "kv", label="stable coil branch from T = 3 stops")
            continue
        style = "r-o" if name == "onset" else "-o"
        ax.errorbar(a[:, 0], a[:, 1], yerr=a[:, 2], fmt=style, ms=3, lw=1, label=name if name == "onset" else
                    "P k → k + 1 (error bar: estimate)" if name.endswith("-> 4") else None)
        ax.annotate(name.replace(" -> ", "→"), (a[-1, 0], a[-1, 1]), fontsize=7, xytext=(3, 0),
                    textcoords="offset points")
    ax.set_xlabel("α")
    ax.set_ylabel("T")
    ax.set_ylim(T_LO - 0.2, T_HI + 0.2)
    ax.set_title(f"rod r = 2, ends 1: changes of P along T ({n} per turn, structure-fitted)")
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-turn", type=int, default=25)
    ap.add_argument("--alpha", type=float, nargs="+",
                    default=sorted([*np.round(np.arange(0.1, 1.0001, 0.05), 3), 0.375, 0.425, 0.475]))
    ap.add_argument("--csv", type=Path, default=OUT / "phase_diagram_rod.csv")
    ap.add_argument("--png", type=Path, default=OUT / "phase_diagram_rod.png")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    rows = []
    for alpha in a.alpha:
        r = one_alpha(alpha, a.per_turn)
        rows.append(r)
        ev = ", ".join(f"{e['event']} {e['T']:.5f}±{e['error']:.1e}" for e in r["events"]) or "no event"
        print(f"α {alpha:.3f}  T=3: default {r['kinds']['default']}, homotopy {r['kinds']['homotopy']}; {ev}; "
              f"coil followed from T = {r['T_start']}, Morse index there {r['morse_start']}; end "
              f"{r['end'] if r['end'] is None else round(r['end'], 5)} ({r['end_reason']}); {r['onset_reason']} "
              f"[{r['seconds']:.1f} s]",
              flush=True)
    cur = curves(rows)
    print(f"\ncurves ({a.per_turn} per turn; error = the estimate against the continuum, from half the resolution):")
    for name, arr in sorted(cur.items()):
        print(f"  {name}: α ∈ [{arr[:, 0].min():.3f}, {arr[:, 0].max():.3f}], {len(arr)} points, "
              f"max error {arr[:, 2].max():.1e}")
        print("    " + "  ".join(f"({x:.3f}, {T:.5f})" for x, T, _ in arr))
    a.csv.parent.mkdir(parents=True, exist_ok=True)
    with open(a.csv, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["alpha", "event", "T", "error", "T_coarse", "T_richardson", "x0", "state_default",
                    "state_homotopy", "branch_start", "morse_index_start", "branch_end", "end_reason"])
        for r in rows:
            evs = r["events"] or [None]
            for e in evs:
                w.writerow([r["alpha"], *(("", "", "", "", "", "") if e is None else
                                          (e["event"], e["T"], e["error"], e["T_coarse"], e["T_richardson"], e["x0"])),
                            r["kinds"]["default"], r["kinds"]["homotopy"], "" if r["T_start"] is None else r["T_start"],
                            "" if r["morse_start"] is None else r["morse_start"], "" if r["end"] is None else r["end"],
                            r["end_reason"]])
    figure(rows, cur, a.png, a.per_turn)
    print(f"wrote {a.csv} and {a.png} ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
