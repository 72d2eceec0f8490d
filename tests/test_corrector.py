"""The active-set corrector along T-chains (rodopt.corrector): same answers as IPOPT, certified, or a fallback."""

import numpy as np
import pytest

from rodopt import Problem, SolverOptions, make_mesh, make_model
from rodopt.analysis import certify, measure
from rodopt.constraints import Length, Windows
from rodopt.corrector import Corrector, FromCoarse, correct, map_active, previous_active, stretch_active
from rodopt.exact import regime_thresholds
from rodopt.kkt import kkt_residual
from rodopt.solve import solve_problem

SIMPLE = make_model("simple")


def _problem(T, n=50, model=SIMPLE):
    return Problem(model, make_mesh(T, n))


def _certified(problem, sol):
    an = measure(problem, sol)
    cert = certify(problem, sol, an)
    assert cert.passed, {k: (c.error, c.tolerance) for k, c in cert.checks.items() if c.passed is False}


def _rel(a, b):
    return abs(a - b) / abs(b)


def test_chain_matches_cold_ipopt_and_is_certified():
    prev = solve_problem(_problem(6.0), SolverOptions())
    for T in (6.5, 7.0, 7.5):
        p = _problem(T)
        sol, st = Corrector(prev).solve_with_stats(p, SolverOptions())
        cold = solve_problem(p, SolverOptions())
        assert sol.method == "corrector" and st.path == "corrector" and st.reason is None
        assert st.linear_solves <= 3
        assert _rel(sol.energy, cold.energy) <= 1e-9
        # the exact discrete KKT point: below IPOPT's interior point by its barrier error, never above
        assert sol.energy <= cold.energy + 1e-12 * abs(cold.energy)
        res = kkt_residual(p, sol.u, sol.force)
        assert res["primal"] <= 1e-9 and res["dual"] <= 1e-9 and res["complementarity"] <= 1e-12
        _certified(p, sol)
        prev = sol


def test_mapped_active_set_is_kept_at_long_T():
    """Observation 1: along T with windows indexed by (family, index) the active set is invariant."""
    p0 = _problem(20.0)
    prev, _ = correct(p0, solve_problem(p0, SolverOptions()))
    p = _problem(20.5)
    sol, st = correct(p, prev)
    assert sol is not None and st.rounds == 0 and st.linear_solves == 1
    assert np.array_equal(map_active(prev, p), previous_active(sol))


@pytest.mark.parametrize("Ts", [(4.5, 5.0), (3.5, regime_thresholds(1.0)[1] + 0.05)],
                         ids=["P change", "point to interval"])
def test_across_an_event_corrects_or_falls_back(Ts):
    """Across a change of P or the point → interval change at T_c: a changed active set or a fallback, never
    a wrong answer."""
    prev = solve_problem(_problem(Ts[0]), SolverOptions())
    before = previous_active(correct(_problem(Ts[0]), prev)[0])
    p = _problem(Ts[1])
    sol, st = Corrector(prev).solve_with_stats(p, SolverOptions())
    ref = solve_problem(p, SolverOptions(tol=1e-12))
    assert sol.success and st.path in ("corrector", "corrector→ipopt", "corrector→cold")
    assert _rel(sol.energy, ref.energy) <= 1e-9
    if st.path == "corrector":
        assert previous_active(sol).sum() != before.sum()        # the atoms changed
        _certified(p, sol)


def test_fallback_to_ipopt_when_the_rounds_run_out():
    prev = solve_problem(_problem(4.0), SolverOptions())
    p = _problem(4.5)
    sol, st = Corrector(prev, max_rounds=0).solve_with_stats(p, SolverOptions())
    assert st.path == sol.method == "corrector→ipopt" and "rounds" in st.reason
    assert sol.success and st.ipopt_iterations == sol.iterations
    assert _rel(sol.energy, solve_problem(p, SolverOptions()).energy) <= 1e-12


def test_problems_it_does_not_handle_go_to_ipopt():
    prev = solve_problem(_problem(6.0), SolverOptions())
    p = Problem(SIMPLE, make_mesh(6.5, 50), symmetric=True)
    sol, st = Corrector(prev).solve_with_stats(p, SolverOptions())
    assert sol.method == "corrector→ipopt" and "symmetric" in st.reason and sol.success
    with_length = Problem(SIMPLE, make_mesh(6.5, 50), constraints=(Windows(), Length(7.0)))
    assert "no other constraint" in correct(with_length, prev)[1].reason


def test_nonconvex_rod_step_has_a_second_order_certificate():
    rod = make_model("rod", {"r": 2.0, "alpha": 0.5})
    prev = solve_problem(_problem(3.5, 25, rod), SolverOptions())
    p = _problem(4.0, 25, rod)
    sol, st = Corrector(prev).solve_with_stats(p, SolverOptions())
    warm = solve_problem(p, SolverOptions().warm(p), guess=prev)
    assert st.path == "corrector", st.reason
    assert _rel(sol.energy, warm.energy) <= 1e-8
    _certified(p, sol)


def test_a_long_rod_is_stretched_from_a_short_one_to_the_same_exact_point():
    # T = 250 at 100 per turn: above STRETCH_ABOVE, so FromCoarse solves T = 100 and stretches it;
    # the coarse start on the whole rod (stretch_above=None) is an independent path to the same
    # point: a strictly convex QP has one KKT point
    p = _problem(250.0, 100)
    sol, st = FromCoarse().solve_with_stats(p, SolverOptions())
    assert sol.method == "coarse→corrector" and st.path == "coarse→corrector", st.reason
    assert st.stretched_from == pytest.approx(100.0)
    ref, rst = FromCoarse(stretch_above=None).solve_with_stats(p, SolverOptions())
    assert rst.path == "coarse→corrector" and rst.stretched_from is None, rst.reason
    # both certified at the solver tolerance; u to the certificate's accuracy (measured 6e-8: the
    # satellites near the ends are carried by other windows of the same atoms)
    assert _rel(sol.energy, ref.energy) <= 1e-12
    assert np.abs(sol.u - ref.u).max() <= 1e-6
    assert sol.force.sum() == pytest.approx(ref.force.sum(), rel=1e-8)
    _certified(p, sol)
    # the stretched start is wrong only near the ends: in the middle half every window carrying
    # 1 % of the largest multiplier is in it (the exact point adds light third windows, 1e-3 of it)
    short = FromCoarse().solve(_problem(100.0, 100), SolverOptions())
    start = stretch_active(short, p)
    x = p.mesh.x[p.windows[:, 0]]
    mid = (x > 0.25 * p.mesh.T) & (x < 0.75 * p.mesh.T)
    heavy = mid & (sol.force >= 1e-2 * sol.force.max())
    assert heavy.sum() >= 2 * 120 and np.all(start[heavy])
    with pytest.raises(ValueError, match="whole windows"):
        stretch_active(short, _problem(250.5, 100))


def test_from_coarse_is_the_fine_discrete_minimum():
    p = _problem(10.0, 100)
    sol, st = FromCoarse().solve_with_stats(p, SolverOptions())
    assert sol.method == "coarse→corrector" and st.path == "coarse→corrector"
    assert _rel(sol.energy, solve_problem(p, SolverOptions(tol=1e-12)).energy) <= 1e-10
    _certified(p, sol)


@pytest.mark.slow
def test_the_corrector_rounds_do_not_grow_with_the_length():
    # FromCoarse from 25 per turn onto 100 per turn at T = 25 … 200 (2 501 – 20 001 nodes):
    # each round closes every violated window it copies along its shift chain and re-brackets
    # every atom with a negative multiplier, so the rounds do not follow the length (the
    # corrector's earlier rules: 2, 1, 13, 32 rounds; these: 8, 1, 15, 13, and 8, 1, 10, 13 before a
    # change of rounding in the factorization: the exact rules decide at 1e-11)
    rounds = {}
    for T in (25.0, 50.0, 100.0, 200.0):
        p = _problem(T, 100)
        sol, st = FromCoarse().solve_with_stats(p, SolverOptions())
        assert st.path == "coarse→corrector", (T, st.reason)
        assert st.stretched_from is None
        rounds[T] = st.rounds
        assert st.linear_solves <= st.rounds + 1
    assert max(rounds.values()) <= 20, rounds
    assert rounds[200.0] <= rounds[100.0] + 8, rounds          # (the earlier rules: 13 → 32)


def test_the_kkt_matrix_built_by_columns_is_the_sorted_one_and_solves():
    """Windows sorted by end: the column-wise assembly equals the entry-by-entry one; any order still solves."""
    from rodopt.corrector import _along_x, _along_x_sorted, _factor
    from rodopt.kkt import energy_derivatives, window_entries

    p = _problem(12.3, 40)
    N, x = p.mesh.n, p.mesh.x
    Hc = energy_derivatives(p, np.zeros(N))[2].tocsr()[1:-1, 1:-1].tocoo()
    rng = np.random.default_rng(3)
    for active in (np.ones(p.windows.shape[0], bool), rng.random(p.windows.shape[0]) < 0.3):
        pairs = p.windows[active]
        (Ka, pa), (Kb, pb) = _along_x(Hc, pairs, (x, None), N), _along_x_sorted(Hc, pairs, x, N)
        Ka.sum_duplicates()
        assert np.array_equal(pa, pb)
        assert abs(Ka - Kb).max() == 0.0 and Ka.nnz == Kb.nnz
    # the KKT system itself, in both window orders: [[H, Wᵀ], [W, 0]] [v; y] = b
    pairs = p.windows[rng.random(p.windows.shape[0]) < 0.15]
    n, m = N - 2, pairs.shape[0]
    wr, wc, wv = window_entries(x, pairs)
    W = np.zeros((m, n))
    W[wr, wc] = wv
    K = np.block([[Hc.toarray(), W.T], [W, np.zeros((m, m))]])
    b = rng.standard_normal(n + m)
    for order in (np.arange(m), rng.permutation(m)):          # sorted ends, then any order
        solve = _factor(Hc, pairs[order], (x, None), N)
        sol = solve(np.concatenate([b[:n], b[n:][order]]))
        v, y = sol[:n], np.empty(m)
        y[order] = sol[n:]
        assert np.abs(K @ np.concatenate([v, y]) - b).max() <= 1e-8 * np.abs(K).max() * max(1.0, np.abs(sol).max())
