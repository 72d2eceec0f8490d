"""Long contact intervals: the polished measure keeps the exact solution's atoms, at a KKT residual below the solver's.

The default run stays at T ≤ 100 (the chain-copied start, the shadow merge, the cases that
broke before); T = 200, 500 and 1000 at 100 per turn are ``-m slow`` (solves of 7, 19 and
35 s on two cores).
"""

import time

import numpy as np
import pytest

import rodopt
from rodopt import Problem, SolverOptions, make_mesh, make_model
from rodopt.analysis import certify, compare_with_theorem, measure
from rodopt.contact import ATOM_GAP, find_atoms
from rodopt.exact import exact_simple
from rodopt.kkt import polish
from rodopt.solve import solve_problem
from rodopt.tolerances import Tolerances

SIMPLE = make_model("simple")


def solved(T, per_turn, model=SIMPLE):
    p = Problem(model, make_mesh(T, per_turn))
    s = solve_problem(p, SolverOptions())
    assert s.success
    return p, s


def assert_matches_exact(p, s, an, ex):
    """The issue's bounds: 2P atoms, atoms of ≥ 5 % of the heaviest weight within h, diffuse ≤ 1e-3."""
    h = p.mesh.h
    assert an.kkt.converged
    assert an.atoms.shape[0] == ex.atoms.shape[0]
    heavy = ex.atoms[:, 1] >= 0.05 * ex.atoms[:, 1].max()
    assert np.abs(an.atoms[heavy, 0] - ex.atoms[heavy, 0]).max() < h
    assert np.abs(an.atoms[:, 1] - ex.atoms[:, 1]).max() < h * ex.atoms[:, 1].max()
    assert an.diffuse_mass <= 1e-3 * an.force.sum()
    # the polished point is a better KKT point than the interior point it came from
    assert an.kkt.residual_after["max"] <= an.kkt.residual_before["max"]
    theory = compare_with_theorem(p, an)
    assert all(c.passed for c in theory.values() if c.applicable), \
        {k: (c.error, c.tolerance) for k, c in theory.items() if c.applicable and not c.passed}
    assert certify(p, s, an).passed


def test_first_atom_at_x0_is_kept_at_50_per_turn():
    # T = 9.75, 50 per turn: X0 (weight 0.89) and Y0 (0.127) are 5.5 h apart; the old satellite
    # rule (a quarter of the neighbour within 6 h) merged them into one wide run, counted
    # diffuse (2.03 of the mass), and the theory checks failed
    an = rodopt.analyze(rodopt.solve({"domain": {"T": 9.75}, "mesh": {"per_turn": 50}}))
    ex = exact_simple(9.75)
    assert an.atoms.shape[0] == ex.atoms.shape[0] == 14
    assert an.atoms[0, 0] == pytest.approx(ex.x0, abs=0.02) and ex.x0 == pytest.approx(1.31, abs=0.01)
    assert an.diffuse_mass <= 1e-3 * an.force.sum()
    assert an.passed


@pytest.mark.parametrize("T", [9.5, 9.75, 10.0, 10.5, 10.75, 11.0])
def test_number_of_turns_P_is_the_exact_one_at_50_per_turn(T):
    # a sweep over these showed "P 5 -> 7" at 9.75 and "P 6 -> 8" at 10.75 from the lost atom
    p, s = solved(T, 50)
    an = measure(p, s)
    assert an.prediction is not None and an.prediction.P == exact_simple(T).atoms.shape[0] // 2


@pytest.mark.parametrize("model, T", [(SIMPLE, 20.0), (SIMPLE, 4.91635), (SIMPLE, 3.3),
                                      ("cubic", 5.0), ("cubic", 3.5)])
def test_an_atoms_weight_is_its_whole_run(model, T):
    # the weight of an atom is all the polished force of its windows (a Dirac between nodes
    # sits on two to four windows), and atoms + diffuse mass account for all of the force
    if model == "cubic":
        s = rodopt.solve({"model": {"name": "custom", "a": "1/2", "b": "(u+1)^2/2 - 0.3*u^3"},
                          "domain": {"T": T}, "mesh": {"per_turn": 100}})
        an = rodopt.analyze(s, unconstrained=False)
        starts, h = s.window_start, 1.0 / 100
    else:
        p, s = solved(T, 100, model)
        an = measure(p, s)
        starts, h = s.window_start, p.mesh.h
    f = an.force
    assert an.atoms.shape[0] >= 1
    for x, w, width in an.atoms:
        lo, hi = x - width - ATOM_GAP * h, x + width + ATOM_GAP * h
        near = (starts >= lo) & (starts <= hi)
        assert w == pytest.approx(f[near].sum(), rel=1e-9)
    assert an.atoms[:, 1].sum() + an.diffuse_mass == pytest.approx(np.abs(f).sum(), rel=1e-9)


@pytest.mark.parametrize("T, per_turn", [(20.0, 100), (100.0, 100), (20.0, 200), (4.91635, 100)])
def test_the_polished_residual_is_below_the_solvers(T, per_turn):
    p, s = solved(T, per_turn)
    t = Tolerances.for_solution(s.tol, s.x, s.u, s.zeta, h=p.mesh.h)
    k = polish(p, s.u, s.force, t)
    assert k.converged
    assert k.residual_after["max"] <= k.residual_before["max"]
    assert k.residual_after["primal"] <= t.polish_exact and k.residual_after["dual"] <= t.polish_exact_multiplier(1.0)


def test_T100_few_rounds_and_the_exact_atoms():
    # the start copies the end turns' atoms along the shift chains; the old start (IPOPT's
    # large multipliers) took 44 rounds here
    p, s = solved(100.0, 100)
    an = measure(p, s)
    assert len(an.kkt.active_set_changes) <= 10
    assert_matches_exact(p, s, an, exact_simple(100.0))


def test_shadows_join_their_atom_and_close_atoms_stay_apart():
    h = 0.01
    starts = np.round(np.arange(0, 5, h), 10)
    f = np.zeros(starts.size)

    def put(x, w):
        f[int(round(x / h))] += w

    put(1.00, 0.6), put(1.01, 0.4)               # a heavy atom on two windows
    put(1.12, 2e-4), put(1.13, 2e-4)             # its shadow 11 h away, 4e-4 of it
    put(2.00, 0.5), put(2.01, 0.39)              # X0 ...
    put(2.07, 0.127)                             # ... and Y0, 1/7 of it, 6 h away: two atoms
    put(3.50, 4.2e-4)                            # a lone light atom (a family's last): an atom
    put(4.00, 1e-6)                              # noise far from everything: diffuse
    atoms, diffuse = find_atoms(starts, f, h)
    assert atoms.shape[0] == 4
    assert atoms[0, 1] == pytest.approx(1.0004)
    assert atoms[1, 1] == pytest.approx(0.89) and atoms[2, 1] == pytest.approx(0.127)
    assert atoms[3, 0] == pytest.approx(3.50) and atoms[3, 1] == pytest.approx(4.2e-4)
    assert diffuse == pytest.approx(1e-6)
    # interior-point multipliers (a wide run) are no atom
    wide = np.exp(-((starts - 2.5) / 0.2) ** 2)
    atoms, diffuse = find_atoms(starts, wide, h)
    assert atoms.shape[0] == 0 and diffuse == pytest.approx(wide[wide > 1e-12 * wide.max()].sum())


def test_no_contact_and_a_single_point_stay_as_they_were():
    p, s = solved(2.5, 50)                       # no contact: nothing to polish into
    an = measure(p, s)
    assert an.kkt.converged and an.atoms.shape[0] == 0 and an.force.sum() == 0
    p, s = solved(3.3, 100)                      # one atom on a node: one window
    an = measure(p, s)
    assert an.kkt.converged and an.atoms.shape[0] == 1 and np.count_nonzero(an.force) == 1


@pytest.mark.slow
@pytest.mark.parametrize("T", [200.0, 500.0, 1000.0])
def test_long_domains_at_100_per_turn(T):
    # before: T = 500 gave 1292 atoms for 994 and g off 1.4 %, T = 1000 2168 for 1994 with
    # 45 % diffuse, and the analysis cost more than the solve (44 rounds of O(N))
    p, s = solved(T, 100)
    t0 = time.perf_counter()
    an = measure(p, s)
    seconds = time.perf_counter() - t0
    assert_matches_exact(p, s, an, exact_simple(T))
    assert seconds <= s.solve_seconds
