"""rodopt against peer solvers on the *same* discretization of the simple model (a convex QP).

Run:  python benchmarks/peers.py [--quick | --goal] [--repeat 3] --out DIR
      (the peers need `pip install '.[bench]'`: cvxpy, clarabel, osqp, piqp)

The QP: variables w = [u, ζ]; objective the discrete energy F_h (a = 1/2 times the P1
stiffness plus the P1 mass form of (u+1)²/2, exact for the two-point Gauss rule rodopt
uses); equalities ζ_0 = 0, the ζ recursion, the end values; inequalities ζ_j − ζ_i ≥ 0
on the window pairs of the shift-closed mesh.  Every solver gets these matrices (SLSQP
and trust-constr, being dense, the reduced form in u with dense window rows).

Solvers: rodopt (rodopt.solve, its default cold path: for this convex QP up to 25 000
nodes FromCoarse, below; "+polish" IPOPT with the KKT polish of the multipliers), rodopt-ipopt
(IPOPT alone on the fine mesh, the path of every other model), rodopt-coarse (rodopt.corrector.FromCoarse: IPOPT on a mesh of a quarter of the nodes,
then the active-set corrector onto the fine mesh, which returns the exact discrete KKT
point with a certificate), Clarabel (its own Python API, tol 1e-10, and through cvxpy),
PIQP (its sparse LDLᵀ KKT solver at its default eps_abs 1e-8, eps_rel 1e-9, and "piqp-1e-10"
at 1e-10; its multistage KKT solver took 43–56 s at T = 20, 100 per turn, against 0.2 s),
OSQP (eps 1e-8, polished), scipy SLSQP and trust-constr (small sizes only, capped by
--cap seconds of iterations), the structured BVP (rodopt.bvp, started from the
analysis of the rodopt solution, as `rodopt verify` does) and a naive CasADi/IPOPT
formulation with one dense SX row per window.

Rows: solver, T, per_turn, nodes, seconds (median of --repeat, build + solve), iterations,
status, energy_error (|F − F_exact|, rodopt.exact), atom_position_error (largest distance
of an exact atom to the nearest atom of the solver's multipliers, where it returns them).
Writes DIR/peers.csv, DIR/peers.md and DIR/peers.png (time against nodes, log-log).
``--goal`` runs the sizes of the issue's goal (T = 20 at 100 and 400 per turn, T = 100 at 100
per turn) for rodopt, rodopt-ipopt, PIQP (both tolerances), Clarabel and OSQP.
"""

from __future__ import annotations

import argparse
import csv
import statistics
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from rodopt import Problem, SolverOptions, make_mesh, make_model
from rodopt.exact import exact_simple
from rodopt.mesh import window_matrix
from rodopt.solve import solve_problem

SIMPLE = make_model("simple")


# ---- the QP of the discretization ------------------------------------------------

def qp(T: float, per_turn: int):
    """(mesh, P, q, const, A_eq, b_eq, A_in) with F_h(u) = ½ wᵀPw + qᵀw + const over w = [u, ζ]."""
    m = make_mesh(T, per_turn)
    N, h = m.n, np.diff(m.x)
    k = np.arange(N - 1)
    # a ∫u'² with a = 1/2: stiffness / h · 1/2 ;  ½∫(u+1)²: ½ (u+1)ᵀ M (u+1), M the P1 mass
    rows = np.r_[k, k, k + 1, k + 1]
    cols = np.r_[k, k + 1, k, k + 1]
    K = sp.coo_matrix((np.r_[1 / h, -1 / h, -1 / h, 1 / h], (rows, cols)), shape=(N, N)).tocsr()
    M = sp.coo_matrix((np.r_[h / 3, h / 6, h / 6, h / 3], (rows, cols)), shape=(N, N)).tocsr()
    Pu = K + M                                   # F = ½uᵀ(2·½K)u + ½(u+1)ᵀM(u+1)
    one = np.ones(N)
    P = sp.block_diag([Pu, sp.csr_matrix((N, N))]).tocsc()
    q = np.r_[M @ one, np.zeros(N)]
    const = 0.5 * one @ (M @ one)
    # equalities: recursion, ζ_0 = 0, u_0 = u_N = 1
    R = sp.hstack([sp.coo_matrix((np.r_[-0.5 * h, -0.5 * h], (np.r_[k, k], np.r_[k, k + 1])), shape=(N - 1, N)),
                   sp.coo_matrix((np.r_[np.ones(N - 1), -np.ones(N - 1)], (np.r_[k, k], np.r_[k + 1, k])),
                                 shape=(N - 1, N))])
    E = sp.coo_matrix((np.ones(3), ([0, 1, 2], [N, 0, N - 1])), shape=(3, 2 * N))
    A_eq = sp.vstack([R, E]).tocsc()
    b_eq = np.r_[np.zeros(N - 1), 0.0, 1.0, 1.0]
    Mw = m.pairs.shape[0]
    A_in = sp.coo_matrix((np.r_[np.ones(Mw), -np.ones(Mw)],
                          (np.r_[np.arange(Mw), np.arange(Mw)], np.r_[N + m.pairs[:, 1], N + m.pairs[:, 0]])),
                         shape=(Mw, 2 * N)).tocsc()
    return m, P, q, const, A_eq, b_eq, A_in


def atom_error(mesh, force, exact) -> float | None:
    """Largest |position − exact| of the atoms, each multiplier assigned to its nearest exact atom.

    The same rule for every solver (rodopt's raw IPOPT multipliers included, not its
    polish): interior-point multipliers keep a tail around each atom, and a gap-based
    clustering would judge the tails rather than the positions.
    """
    if force is None:
        return None
    f = np.clip(np.asarray(force, float), 0, None)
    starts = mesh.x[mesh.pairs[:, 0]]
    z = exact.atoms[:, 0]
    near = np.argmin(np.abs(starts[:, None] - z[None, :]), axis=1)
    err = 0.0
    for k, zk in enumerate(z):
        sel = (near == k) & (np.abs(starts - zk) < 0.25)
        mass = f[sel].sum()
        if mass <= 0:
            return float("inf")
        err = max(err, abs(float(starts[sel] @ f[sel]) / mass - zk))
    return err


# ---- the solvers: each returns (seconds, iterations, status, energy, force or None) ---

def run_rodopt(T, n, cap):
    """rodopt's default cold path (:func:`rodopt.corrector.default_method`: FromCoarse up to 25 000 nodes)."""
    import rodopt
    t0 = time.perf_counter()
    s = rodopt.solve(Problem(SIMPLE, make_mesh(T, n)), SolverOptions())
    return time.perf_counter() - t0, s.iterations, s.status, s.energy, s.force


def run_rodopt_ipopt(T, n, cap):
    """IPOPT alone on the fine mesh (rodopt's path for models that are not a convex QP)."""
    t0 = time.perf_counter()
    s = solve_problem(Problem(SIMPLE, make_mesh(T, n)), SolverOptions())
    return time.perf_counter() - t0, s.iterations, s.status, s.energy, s.force


def run_rodopt_polished(T, n, cap):
    """rodopt as a user gets it from `rodopt solve`: the solve plus the KKT polish of the multipliers."""
    from rodopt.kkt import energy_derivatives, polish
    t0 = time.perf_counter()
    p = Problem(SIMPLE, make_mesh(T, n))
    s = solve_problem(p, SolverOptions())
    k = polish(p, s.u, s.force, s.tolerances)
    energy = energy_derivatives(p, k.u)[0] if k.converged else s.energy    # the polished point's F_h
    return time.perf_counter() - t0, s.iterations, s.status + ("" if k.converged else " (polish failed)"), \
        energy, k.force


def run_rodopt_coarse(T, n, cap):
    """rodopt's two-level cold solve: IPOPT on a quarter of the nodes, then the corrector (exact KKT point)."""
    from rodopt.corrector import FromCoarse
    t0 = time.perf_counter()
    s, st = FromCoarse().solve_with_stats(Problem(SIMPLE, make_mesh(T, n)), SolverOptions())
    return time.perf_counter() - t0, st.linear_solves, f"{s.status} ({s.method})", s.energy, s.force


def _piqp(eps_abs, eps_rel):
    def run(T, n, cap):
        import piqp
        t0 = time.perf_counter()
        m, P, q, c, A_eq, b_eq, A_in = qp(T, n)
        s = piqp.SparseSolver()
        s.settings.verbose = False
        s.settings.eps_abs, s.settings.eps_rel = eps_abs, eps_rel
        s.settings.max_iter = 400
        s.settings.kkt_solver = piqp.KKTSolver.sparse_ldlt
        # min ½wᵀPw + qᵀw  s.t.  A_eq w = b_eq,  0 ≤ A_in w ≤ ∞ (PIQP reads the upper triangle of P)
        s.setup(sp.triu(P).tocsc(), q, A_eq.tocsc(), b_eq, A_in.tocsc(), np.zeros(A_in.shape[0]),
                np.full(A_in.shape[0], np.inf))
        status = s.solve()
        w = np.asarray(s.result.x)
        return time.perf_counter() - t0, s.result.info.iter, str(status).split(".")[-1], \
            0.5 * w @ (P @ w) + q @ w + c, np.asarray(s.result.z_l)
    return run


def run_clarabel(T, n, cap):
    import clarabel
    t0 = time.perf_counter()
    m, P, q, c, A_eq, b_eq, A_in = qp(T, n)
    A = sp.vstack([A_eq, -A_in]).tocsc()          # Clarabel: A w + s = b, s in the cones
    b = np.r_[b_eq, np.zeros(A_in.shape[0])]
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = 1e-10
    st.max_iter = 400
    st.time_limit = cap
    solver = clarabel.DefaultSolver(sp.triu(P).tocsc(), q, A, b,
                                    [clarabel.ZeroConeT(A_eq.shape[0]), clarabel.NonnegativeConeT(A_in.shape[0])], st)
    r = solver.solve()
    w = np.asarray(r.x)
    z = np.asarray(r.z)[A_eq.shape[0]:]
    return time.perf_counter() - t0, r.iterations, str(r.status), 0.5 * w @ (P @ w) + q @ w + c, z


def run_cvxpy_clarabel(T, n, cap):
    """The same QP written in cvxpy and handed to Clarabel (what a cvxpy user would do)."""
    import cvxpy as cp
    t0 = time.perf_counter()
    m, P, q, c, A_eq, b_eq, A_in = qp(T, n)
    w = cp.Variable(P.shape[0])
    prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(w, cp.psd_wrap(P)) + q @ w), [A_eq @ w == b_eq, A_in @ w >= 0])
    try:
        prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10, max_iter=400,
                   time_limit=cap)
    except cp.error.SolverError as exc:
        return time.perf_counter() - t0, -1, f"error: {exc}"[:40], float("nan"), None
    it = prob.solver_stats.num_iters if prob.solver_stats else -1
    z = prob.constraints[1].dual_value
    return time.perf_counter() - t0, it, prob.status, float(prob.value) + c if prob.value is not None else \
        float("nan"), z


def run_osqp(T, n, cap):
    import osqp
    t0 = time.perf_counter()
    m, P, q, c, A_eq, b_eq, A_in = qp(T, n)
    A = sp.vstack([A_eq, A_in]).tocsc()
    lo = np.r_[b_eq, np.zeros(A_in.shape[0])]
    hi = np.r_[b_eq, np.full(A_in.shape[0], np.inf)]
    s = osqp.OSQP()
    s.setup(sp.triu(P).tocsc(), q, A, lo, hi, verbose=False, eps_abs=1e-8, eps_rel=1e-8, max_iter=100_000,
            polishing=True, time_limit=cap)
    r = s.solve()
    w = np.asarray(r.x)
    y = np.asarray(r.y)[A_eq.shape[0]:]
    return time.perf_counter() - t0, r.info.iter, r.info.status, 0.5 * w @ (P @ w) + q @ w + c, -y


def _reduced(T, n):
    """Dense reduced form in the interior u: F(u) = ½uᵀHu + gᵀu + c, windows C u + d ≥ 0."""
    m, P, q, c, A_eq, b_eq, A_in = qp(T, n)
    N = m.n
    Pu = P[:N, :N].toarray()
    qu = q[:N]
    free = np.arange(1, N - 1)
    # window i: ∫ u over [x_i, x_j] by trapezoids (dense, as SLSQP wants it), ends fixed at 1
    W = window_matrix(m.x, m.pairs).toarray()
    fixed = np.zeros(N)
    fixed[[0, -1]] = 1.0
    H = Pu[np.ix_(free, free)]
    g = qu[free] + Pu[np.ix_(free, [0, N - 1])] @ np.ones(2)
    c0 = 0.5 * fixed @ Pu @ fixed + qu @ fixed + c
    C, d = W[:, free], W @ fixed
    return m, H, g, c0, C, d


def _scipy(method):
    def run(T, n, cap):
        from scipy.optimize import LinearConstraint, minimize
        t0 = time.perf_counter()
        m, H, g, c0, C, d = _reduced(T, n)
        u0 = np.ones(H.shape[0])
        deadline = time.perf_counter() + cap

        def f(u):
            if time.perf_counter() > deadline:
                raise TimeoutError
            return 0.5 * u @ H @ u + g @ u

        opts = {"maxiter": 2000}
        try:
            if method == "SLSQP":
                r = minimize(f, u0, jac=lambda u: H @ u + g, method="SLSQP", options=opts,
                             constraints=[{"type": "ineq", "fun": lambda u: C @ u + d, "jac": lambda u: C}])
                force = None
            else:
                r = minimize(f, u0, jac=lambda u: H @ u + g, hess=lambda u: H, method="trust-constr",
                             constraints=[LinearConstraint(C, -d, np.inf)], options={**opts, "gtol": 1e-10})
                force = np.asarray(r.v[0]) if getattr(r, "v", None) else None
            status = ("converged" if r.success else f"failed: {r.message}")[:40]
            return time.perf_counter() - t0, int(r.nit), status, float(r.fun + c0), force
        except TimeoutError:
            return time.perf_counter() - t0, -1, f"time cap {cap:g} s", float("nan"), None
    return run


def run_bvp(T, n, cap):
    from rodopt.api import check
    from rodopt.bvp import solve_structured
    p = Problem(SIMPLE, make_mesh(T, n))
    s = solve_problem(p, SolverOptions())
    an = check(s, p)                                       # the start, not timed
    t0 = time.perf_counter()
    b = solve_structured(SIMPLE, T, 1.0, 1.0, an.x0, an.G, s.x, an.kkt.u)
    return time.perf_counter() - t0, -1, "converged" if b.success else b.message[:40], b.energy, None


def run_naive_casadi(T, n, cap):
    import casadi as ca
    t0 = time.perf_counter()
    m, H, g, c0, C, d = _reduced(T, n)
    u = ca.SX.sym("u", H.shape[0])
    f = 0.5 * ca.dot(u, ca.mtimes(ca.DM(H), u)) + ca.dot(ca.DM(g), u)
    rows = ca.vertcat(*[ca.dot(ca.DM(C[i]), u) + d[i] for i in range(C.shape[0])])   # dense window rows
    S = ca.nlpsol("naive", "ipopt", {"x": u, "f": f, "g": rows},
                  {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-10,
                                                   "bound_relax_factor": 0.0, "max_cpu_time": cap}})
    r = S(x0=np.ones(H.shape[0]), lbg=0.0, ubg=np.inf)
    st = S.stats()
    return time.perf_counter() - t0, st["iter_count"], st["return_status"], float(r["f"]) + c0, \
        -np.asarray(r["lam_g"]).ravel()


SOLVERS = {"rodopt": run_rodopt, "rodopt-ipopt": run_rodopt_ipopt, "rodopt+polish": run_rodopt_polished, "rodopt-coarse": run_rodopt_coarse,
           "clarabel": run_clarabel, "cvxpy-clarabel": run_cvxpy_clarabel, "piqp": _piqp(1e-8, 1e-9),
           "piqp-1e-10": _piqp(1e-10, 1e-10), "osqp": run_osqp, "slsqp": _scipy("SLSQP"),
           "trust-constr": _scipy("trust-constr"), "bvp": run_bvp, "casadi-dense": run_naive_casadi}

#: (solver, T, per_turn) of each run
QUICK = [(s, 6.0, 20) for s in SOLVERS] + [(s, 20.0, 50) for s in ("rodopt", "rodopt+polish", "rodopt-coarse",
                                                                   "clarabel", "piqp", "osqp", "bvp", "casadi-dense")] + \
        [(s, 20.0, 100) for s in ("rodopt", "rodopt+polish", "rodopt-coarse", "clarabel", "cvxpy-clarabel", "piqp",
                                  "osqp", "bvp")]
FULL = QUICK + [(s, 20.0, n) for n in (200, 400) for s in ("rodopt", "rodopt+polish", "rodopt-coarse", "clarabel",
                                                             "piqp", "osqp", "bvp")] + \
    [("casadi-dense", 20.0, 100)]
#: 5·10⁴ and 10⁵ nodes: rodopt's default path (IPOPT there), its coarse path and PIQP
LARGE = [(s, T, 100) for T in (500.0, 1000.0) for s in ("rodopt", "rodopt-coarse", "piqp")]
#: the sizes of the single-solve goal, every fast peer
GOAL = [(s, T, n) for T, n in ((20.0, 100), (20.0, 400), (100.0, 100))
        for s in ("rodopt", "rodopt-ipopt", "piqp", "piqp-1e-10", "clarabel", "osqp")]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--goal", action="store_true", help="T = 20 at 100 and 400 per turn, T = 100 at 100 per turn")
    ap.add_argument("--large", action="store_true", help="T = 500 and 1000 at 100 per turn (10⁵ nodes)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cap", type=float, default=60.0, help="seconds allowed per scipy/CasADi-dense run")
    ap.add_argument("--out", required=True)
    ap.add_argument("--only", help="comma-separated solvers to run (default all of the list)")
    ap.add_argument("--per-turn", type=int, help="only this resolution (T = 20)")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    exact = {}
    print(f"{'solver':<14} {'T':>5} {'n/turn':>6} {'nodes':>6} {'seconds':>9} {'iters':>6} "
          f"{'energy err':>11} {'atom err':>9}  status", flush=True)
    runs_list = GOAL if a.goal else LARGE if a.large else QUICK if a.quick else FULL
    if a.per_turn:
        runs_list = [(s, 20.0, a.per_turn) for s in SOLVERS]
    if a.only:
        keep = a.only.split(",")
        runs_list = [r for r in runs_list if r[0] in keep]
    for name, T, n in runs_list:
        ex = exact.setdefault(T, exact_simple(T))
        runs = []
        for _ in range(a.repeat):
            runs.append(SOLVERS[name](T, n, a.cap))
            if runs[-1][0] > 10:           # a slow run is not repeated (median of one)
                break
        sec = statistics.median(r[0] for r in runs)
        _, it, status, energy, force = runs[-1]
        mesh = make_mesh(T, n)
        row = {"solver": name, "T": T, "per_turn": n, "nodes": mesh.n, "seconds": round(sec, 4),
               "iterations": it, "status": status, "energy_error": abs(energy - ex.energy),
               "atom_position_error": atom_error(mesh, force, ex)}
        rows.append(row)
        ae = "—" if row["atom_position_error"] is None else f"{row['atom_position_error']:.2e}"
        print(f"{name:<14} {T:>5g} {n:>6} {mesh.n:>6} {sec:>9.3f} {it:>6} {row['energy_error']:>11.4e} "
              f"{ae:>9}  {status}", flush=True)
    with open(out / "peers.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    md = ["| solver | T | per turn | nodes | seconds | iterations | energy error | atom error | status |",
          "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        ae = "—" if r["atom_position_error"] is None else f"{r['atom_position_error']:.1e}"
        md.append(f"| {r['solver']} | {r['T']:g} | {r['per_turn']} | {r['nodes']} | {r['seconds']:.3f} | "
                  f"{r['iterations']} | {r['energy_error']:.4e} | {ae} | {r['status']} |")
    # ratios at T = 20 against rodopt
    base = {(r["T"], r["per_turn"]): r["seconds"] for r in rows if r["solver"] == "rodopt"}
    md.append("")
    for r in rows:
        if r["solver"] != "rodopt" and (r["T"], r["per_turn"]) in base:
            md.append(f"- {r['solver']} / rodopt at T = {r['T']:g}, {r['per_turn']} per turn: "
                      f"{r['seconds'] / base[(r['T'], r['per_turn'])]:.1f}× the time")
    (out / "peers.md").write_text("\n".join(md) + "\n")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4))
    for name in SOLVERS:
        pts = sorted((r["nodes"], r["seconds"]) for r in rows if r["solver"] == name)
        if pts:
            ax.loglog(*zip(*pts), "o-", label=name)
    ax.set_xlabel("nodes")
    ax.set_ylabel("seconds (build + solve)")
    ax.legend(fontsize=8)
    fig.savefig(out / "peers.png", dpi=150, bbox_inches="tight")
    print(f"wrote {out / 'peers.csv'}, {out / 'peers.md'}, {out / 'peers.png'}")


if __name__ == "__main__":
    main()
