"""Long continuations in T through non-regular contact events: how far they get, and against what.

Runs the rod (r = 2, α = ½, 50 per turn) from T = 3 and the simple model (20 per turn, both ends
at 1) from T = 2.5, each continued in domain.T with the library's options (steps and events
unlimited), and prints a table: where each branch ends and why, points, seconds, the contact
events and how many were passed by natural-parameter steps, and the relative energy difference
to an independent reference at a few T on the branch — the sweeps' corrector chained along the
branch's own points for the rod (its reference branch), rodopt.solve for the convex simple model.

Usage: ``python benchmarks/continue_long.py [--rod-to 10] [--simple-to 8] [--max-jump 0]``.
"""

import argparse
import time

import numpy as np

import rodopt
from rodopt import Problem, SolverOptions, make_mesh, make_model
from rodopt.continuation import ContinuationOptions, DomainFamily, follow_branch
from rodopt.api import as_config
from rodopt.build import continuation_family
from rodopt.corrector import correct


def run(name, dom, a, b, opts, reference):
    t0 = time.perf_counter()
    res = follow_branch(dom, a, a, b, direction=+1, options=opts)
    sec = time.perf_counter() - t0
    br = res.branches[0]
    passed = [e for e in res.events if e.passage]
    errs = reference(res, br)
    print(f"{name:7s} T {a:g} → {br.param.max():.6g}  points {len(br.points):5d}  {sec:7.1f} s  events "
          f"{len(res.events):4d}  passed {len(passed):3d} ({', '.join(sorted({e.passage for e in passed})) or '-'})  "
          f"Morse max {int(br.morse_index.max())}  max rel ΔF {max(errs) if errs else float('nan'):.1e}")
    print(f"        ends: {br.ends[1][:160]}")


def rod_reference(dom):
    def ref(res, br):
        prev, errs = res.solution(br.points[0]), []
        for p in br.points[1:]:
            sol, _ = correct(dom(p.param), prev, SolverOptions(tol=1e-10))
            if sol is None:
                continue
            errs.append(abs(sol.energy - p.energy) / abs(p.energy))
            prev = sol
        return errs
    return ref


def simple_reference(dom):
    def ref(res, br):
        pts = br.points[::max(1, len(br.points) // 10)] + [br.points[-1]]
        return [abs(rodopt.solve(dom(p.param)).energy - p.energy) / abs(p.energy) for p in pts]
    return ref


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rod-to", type=float, default=10.0)
    ap.add_argument("--simple-to", type=float, default=8.0)
    ap.add_argument("--max-jump", type=float, default=0.0)
    args = ap.parse_args()
    opts = ContinuationOptions(max_steps=10 ** 6, max_events=10 ** 6, max_jump=args.max_jump)
    simple = DomainFamily(Problem(make_model("simple"), make_mesh(2.5, 20), 1.0, 1.0))
    run("simple", simple, 2.5, args.simple_to, ContinuationOptions(ds=0.1, max_steps=10 ** 6, max_events=10 ** 6,
                                                                    max_jump=args.max_jump), simple_reference(simple))
    cfg = {"model": {"name": "rod", "params": {"r": 2.0, "alpha": 0.5}}, "domain": {"T": 3}, "mesh": {"per_turn": 50}}
    rod = continuation_family(as_config(cfg), "domain.T")      # the family `rodopt continue` builds
    run("rod", rod, 3.0, args.rod_to, opts, rod_reference(rod))


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
