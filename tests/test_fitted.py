"""The structure-fitted discretization: atoms and weights O(h²), smooth in T, refusals that say why."""

import numpy as np
import pytest

import rodopt
from rodopt import FitError, Problem, fit, make_mesh, make_model, solve
from rodopt.exact import exact_simple
from rodopt.analysis import measure
from rodopt.fitted import fit_pieces

SIMPLE = make_model("simple")
ROD = make_model("rod", {"r": 2.0, "alpha": 0.5})


def _slope(n, err):
    """Fitted order p in err ~ n^-p."""
    return -np.polyfit(np.log(n), np.log(err), 1)[0]


def _fitted(model, T, n):
    p = Problem(model, make_mesh(T, n))
    return fit(solve(p), p)


@pytest.mark.parametrize("T", [3.9, 7.3])
def test_simple_model_atoms_and_weights_converge_like_h2_against_the_exact_solution(T):
    ex = exact_simple(T)
    A = np.asarray(ex.atoms)
    A = A[np.argsort(A[:, 0])]
    ns = np.array([20, 40, 80])
    dx, dw = [], []
    for n in ns:
        fd = _fitted(SIMPLE, T, n)
        assert fd.structure() == [("interval", int(np.ceil(ex.L)))]
        assert fd.atoms.shape[0] == A.shape[0]
        dx.append(np.abs(fd.atoms[:, 0] - A[:, 0]).max())
        dw.append(np.abs(fd.atoms[:, 1] - A[:, 1]).max())
        assert fd.min_weight > 0 and fd.violation < 1e-10
        assert fd.residual["offsets"] < 1e-9 and fd.residual["windows"] < 1e-9
    assert 1.7 < _slope(ns, dx) < 2.4, dx
    assert 1.7 < _slope(ns, dw) < 2.4, dw
    assert dx[-1] < 2e-5 and dw[-1] < 2e-5


def test_a_single_contact_point_is_one_atom_with_its_weight_O_h2():
    T = 3.2
    ex = exact_simple(T)
    assert ex.regime == "point"
    ns = np.array([20, 40, 80])
    dw = []
    for n in ns:
        fd = _fitted(SIMPLE, T, n)
        assert fd.structure() == [("point", 1)]
        assert fd.atoms[0, 0] == pytest.approx((T - 1) / 2, abs=1e-9)
        dw.append(abs(fd.atoms[0, 1] - ex.atoms[0][1]))
    assert 1.7 < _slope(ns, dw) < 2.4, dw


def test_rod_atoms_converge_like_h2_by_their_differences():
    T = 6.0
    ns = np.array([20, 40, 80, 160])
    fits = [_fitted(ROD, T, n) for n in ns]
    assert all(f.structure() == [("interval", 5)] for f in fits)
    dpos = [np.abs(a.atoms[:, 0] - b.atoms[:, 0]).max() for a, b in zip(fits, fits[1:])]
    dw = [np.abs(a.atoms[:, 1] - b.atoms[:, 1]).max() for a, b in zip(fits, fits[1:])]
    # successive differences of an O(h^2) quantity shrink like h^2 (Richardson: the finest
    # difference over 3 estimates the finest mesh's error)
    assert 1.6 < _slope(ns[1:], dpos) < 2.5, dpos
    assert 1.6 < _slope(ns[1:], dw) < 2.5, dw
    assert dpos[-1] / 3 < 2e-5 and fits[-1].min_weight > 0
    # mirror symmetry of the rod with equal ends, kept by the fitted mesh
    pc = fits[-1].pieces[0]
    assert pc.x0 + pc.x1 == pytest.approx(T - 1, abs=1e-8)


def test_fitted_positions_follow_T_smoothly_where_the_uniform_mesh_hops():
    # a chain of fits in T keeps the fitted mesh's division (no node appears or vanishes) until a
    # cell leaves [h/1.5, 1.5 h]: the error against the exact x0 is then smooth in T with small
    # jumps at the re-divisions, where the uniform mesh's x0 (its atoms on nodes) jumps by O(h^2)
    # at every step
    n, Ts = 50, np.linspace(6.0, 6.2, 41)
    p0 = Problem(SIMPLE, make_mesh(Ts[0], n))
    prev = fit(solve(p0), p0)
    err, err_uniform, remeshed = [], [], 0
    for T in Ts:
        pieces = [(pc.x0, pc.x1 + (T - prev.T), pc.P, pc.kind) for pc in prev.pieces]
        p = Problem(SIMPLE, make_mesh(T, n))
        prev = fit_pieces(p, pieces, (prev.solution.x, prev.solution.u), counts=prev.counts)
        remeshed += prev.remeshed
        ex = exact_simple(T)
        err.append(prev.pieces[0].x0 - ex.x0)
        err_uniform.append(measure(p, solve(p)).x0 - ex.x0)
    err, err_uniform = np.array(err), np.array(err_uniform)
    assert np.abs(err).max() < 3e-5
    assert 0 < remeshed < 20
    d2, d2_uniform = np.abs(np.diff(err, 2)).max(), np.abs(np.diff(err_uniform, 2)).max()
    assert d2 < 0.3 * np.abs(err).max(), d2
    assert d2 < 0.1 * d2_uniform, (d2, d2_uniform)


def test_refusals_name_the_reason():
    p = Problem(SIMPLE, make_mesh(2.5, 20))
    with pytest.raises(FitError, match="no contact"):
        fit(solve(p), p)
    ps = Problem(SIMPLE, make_mesh(6.0, 20), symmetric=True)
    with pytest.raises(FitError, match="symmetric"):
        fit(solve(ps), ps)
    pe = Problem(SIMPLE, make_mesh(6.0, 20), constraints=(rodopt.Windows("="),))
    with pytest.raises(FitError, match=">= 0"):
        fit(solve(pe), pe)


@pytest.mark.parametrize("event, k", [("p_change", 1), ("p_change", 6), ("onset", 0), ("split", 0)])
def test_the_continuum_events_are_solved_for_to_O_h2(event, k):
    from rodopt.exact import p_change_thresholds, regime_thresholds
    from rodopt.fitted import fit_event
    onset, tc = regime_thresholds()
    exact = {"p_change": p_change_thresholds(6)[k - 1] if k else None, "onset": onset, "split": tc}[event]
    start = {"p_change": exact - 0.3, "onset": 3.1, "split": 3.3}[event]
    ns, err = np.array([25, 50, 100]), []
    for n in ns:
        p = Problem(SIMPLE, make_mesh(start, n))
        s = solve(p)
        x0 = measure(p, s).x0
        # the event's T from the anchors (x0 and the right margin T - x1 stay); the point's own T
        T0 = x0 + k + (start - measure(p, s).x1) if event == "p_change" else start
        ev = fit_event(p, event, x0, max(k, 1), T0, (s.x, s.u))
        err.append(ev.T - exact)
        if event == "p_change":
            # at a change of P the structure theorem's integer case: P + 1 atoms one window apart,
            # all of weight G = 1 (the simple model's G)
            assert ev.atoms.shape[0] == k + 1 and np.allclose(ev.atoms[:, 1], 1.0, atol=1e-3)
            assert np.allclose(np.diff(ev.atoms[:, 0]), 1.0, atol=1e-12)
        elif event == "onset":
            assert abs(ev.atoms[0, 1]) < 1e-9
        else:
            assert ev.atoms[0, 1] == pytest.approx(1.0, abs=1e-3)     # the two atoms of weight g1 = 1/2 merged
    err = np.abs(err)
    assert err[-1] < 1e-4, err
    assert 1.5 < _slope(ns, err) < 2.6, err
