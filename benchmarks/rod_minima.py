"""Every minimum a multistart finds for the shipped rod configs, with its flags.

Run:  python benchmarks/rod_minima.py [--starts 8] [--seed 0] [--out DIR]

For configs/rod.yaml and configs/paper-rod.yaml: the configured start plus
``--starts`` smooth random ones (solver.multistart), each end state with its energy,
u range, number of atoms, degenerate flag (and first reason), smallest reduced-Hessian
eigenvalue and local_min; then the same with a homotopy start.  With ``--out`` the
chosen solution of each config is written there with its 3D figure (rod3d.png/pdf).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rodopt import Config
from rodopt import analyze, build, solve, write_results

HERE = Path(__file__).resolve().parent.parent / "configs"


def _fmt(v, spec):
    width = int("".join(ch for ch in spec.split(".")[0] if ch.isdigit()) or 0)
    return f"{'—':>{width}}" if v is None else format(v, spec)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", help="write each config's chosen solution and rod3d figure here")
    a = ap.parse_args(argv)
    for name in ("rod.yaml", "paper-rod.yaml"):
        base = Config.from_yaml(HERE / name).to_dict()
        for start in ("constant", "homotopy"):
            base["solver"].update(multistart=a.starts if start == "constant" else 0, seed=a.seed,
                                  initial_guess=start)
            cfg = Config.from_dict(base)
            problem, sol = build(cfg).problem, solve(cfg)
            print(f"\n{name}, start {start}" + (f" + {a.starts} perturbed (seed {a.seed})" if start == "constant" else ""))
            print(f"{'energy':>12} {'ok':>3} {'u min':>10} {'u max':>10} {'|u|max':>10} {'atoms':>5} "
                  f"{'degen':>5} {'min eig':>10} {'local':>5} {'starts':>6}  reason")
            if start == "constant":
                minima = sol.info["multistart"]["minima"]      # the records as summary.json has them
            else:
                an = analyze(sol, problem) if sol.success else None
                d = an.diagnostics.__dict__ if an else {}
                minima = [{"energy": sol.energy, "success": sol.success, "u_max_abs": float(abs(sol.u).max()),
                           "atoms": len(an.atoms) if an else None, "degenerate": d.get("degenerate"),
                           "reasons": d.get("reasons", []), "min_reduced_hessian_eig": d.get("min_reduced_hessian_eig"),
                           "local_min": d.get("local_min"), "starts": ["homotopy"], "u_min": float(sol.u.min()),
                           "u_max": float(sol.u.max())}]
                lost = sol.info["start"]["contact_lost_at"]
                print(f"  homotopy: contact lost at s = {lost}" if lost is not None else "  homotopy: contact kept")
            for m in minima:
                print(f"{m['energy']:>12.6f} {'y' if m['success'] else 'n':>3} {_fmt(m.get('u_min'), '10.4g')} "
                      f"{_fmt(m.get('u_max'), '10.4g')} {m['u_max_abs']:>10.4g} {_fmt(m['atoms'], '5d')} "
                      f"{'y' if m['degenerate'] else 'n':>5} {_fmt(m['min_reduced_hessian_eig'], '10.3g')} "
                      f"{'—' if m['local_min'] is None else str(m['local_min']):>5} {len(m['starts']):>6}  {(m['reasons'] or [''])[0][:70]}")
            if a.out and start == "constant":
                out = Path(a.out) / name.removesuffix(".yaml")
                an = analyze(sol, problem) if sol.success else None
                write_results(out, sol, an)
                if an is not None:
                    from rodopt.plot import plot_3d
                    for p in plot_3d(sol, an, out / "rod3d"):
                        print(f"wrote {p}")


if __name__ == "__main__":
    main()
