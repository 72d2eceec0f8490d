"""The rod's changes of P in T on the structure-fitted system (``benchmarks/phase_diagram_rod.py``).

On a contact interval [x0, T − 1 − x0] the end pieces [0, x0] and [T − 1 − x0, T] solve the same
problem whatever T is (their data are the end value and u(x0) = u(x0 + 1), B(x0) = 0), so the
interval grows by exactly one turn per turn of T and its P changes at T = k + c(α), one constant
per α.  On the fitted system this holds to the discretization's error at each change: the
consecutive changes are 1 apart within their error estimates, which are O(h²).
"""

import pytest

import rodopt
from rodopt import Problem, make_mesh, make_model
from rodopt.continuation import DomainFamily
from rodopt.fitted_continuation import continue_in_T


@pytest.mark.slow
def test_the_rod_s_changes_of_p_are_one_turn_apart_at_two_loads():
    """α = 0.6 and 0.9, 25 per turn, T from 3 to 5.2: the events are P 2 → 3 and P 3 → 4 and nothing
    else, 1 apart within the sum of their error estimates (each below 3e-3), the branch stable at
    every point between them (at an event the face's index is computed, not the cone's); the larger load's changes come earlier (c(0.9) < c(0.6), by more than the errors)."""
    first = {}
    for alpha in (0.6, 0.9):
        p = Problem(make_model("rod", {"r": 2.0, "alpha": alpha}), make_mesh(3.0, 25))
        start = rodopt.solve(p)
        res, _ = continue_in_T(DomainFamily(p), 3.0, 5.2, start)
        evs = [(sp.event.change, sp.event.P_before, sp.event.P_after, sp.param, sp.error) for sp in res.special_points]
        assert [e[:3] for e in evs] == [("p_change", 2, 3), ("p_change", 3, 4)], evs
        (_, _, _, T1, e1), (_, _, _, T2, e2) = evs
        assert max(e1, e2) < 3e-3 and abs(T2 - T1 - 1) <= e1 + e2, evs
        pts = res.branches[0].points
        assert pts[-1].param >= 5.2 - 1e-9 and all(q.stability.morse_index == 0 for q in pts if q.kind != "event")
        first[alpha] = (T1, e1)
    assert first[0.6][0] - first[0.9][0] > first[0.6][1] + first[0.9][1] + 0.05
