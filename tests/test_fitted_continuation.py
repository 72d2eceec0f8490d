"""Continuation in T on the fitted system: exactly the continuum's events, each O(h²) from its closed form."""

import numpy as np
import pytest

from rodopt import FitError, Problem, make_mesh, make_model
from rodopt.exact import p_change_thresholds, regime_thresholds
from rodopt.fitted_continuation import follow_T

SIMPLE = make_model("simple")


def _exact():
    onset, tc = regime_thresholds()
    out = {"onset of contact": onset, "single point → interval": tc}
    out.update({f"P {k} → {k + 1}": T for k, T in enumerate(p_change_thresholds(10), start=1)})
    return out


def test_the_simple_model_in_T_meets_the_continuum_s_events_and_nothing_else():
    exact = _exact()
    err = {}
    for n in (50, 100):
        br = follow_T(Problem(SIMPLE, make_mesh(2.5, n)), 2.5, 6.0, 0.1)
        assert br.reason == "reached T_stop" and br.reached == pytest.approx(6.0)
        # onset, point -> interval, P 1 -> 2, P 2 -> 3: the continuum's four, no mesh event
        assert [e["event"] for e in br.events] == ["onset of contact", "single point → interval", "P 1 → 2",
                                                   "P 2 → 3"]
        e = np.array([ev["T"] - exact[ev["event"]] for ev in br.events])
        est = np.array([ev["error"] for ev in br.events])
        assert np.all(np.abs(e) <= 2 * est), (e, est)          # the estimates are honest
        err[n] = np.abs(e)
        # every point carries the structure of the continuum at its T
        for pt in br.points:
            if pt["structure"] == "interval":
                assert (pt["P"] - 1) < pt["L"] <= pt["P"] and pt["min_weight"] > 0
    assert err[100].max() < 1e-4
    assert np.all((3.0 < err[50] / err[100]) & (err[50] / err[100] < 5.5)), err     # O(h^2)


def test_follow_T_refuses_a_nonconvex_problem_and_a_backward_range():
    rod = Problem(make_model("rod", {"r": 2.0, "alpha": 0.5}), make_mesh(3.0, 20))
    with pytest.raises(FitError, match="convex"):
        follow_T(rod, 3.0, 4.0)
    with pytest.raises(ValueError, match="T_start < T_stop"):
        follow_T(Problem(SIMPLE, make_mesh(3.0, 20)), 4.0, 3.0)
