"""Continuation with exact windows (rodopt.continuation) against answers derived by hand.

Every reference value below is derived in the docstring of its test, computed there from its
formula (nothing is copied from a run), and compared with an error model in the mesh spacing h.
"""

import json
import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

from rodopt import Problem, SolverOptions, Windows, make_mesh, make_model
from rodopt.continuation import (ContinuationOptions, follow_branch, mirror_class, parameter_family,
                                 stability)
from rodopt.solve import solve_problem

from closed_forms import face_threshold, fem_alpha


def bratu_family(mesh):
    """−u'' = λ eᵘ: with a = 1 the Euler–Lagrange equation of ∫ a u'² + b is −2u'' + b'(u) = 0,
    so b = −2λ eᵘ."""
    return lambda lam: Problem(make_model("custom", {"lam": lam}, a="1", b="-2*lam*exp(u)"), mesh, 0.0, 0.0)


def test_bratu_fold_is_located_to_second_order_in_h():
    """The classical Bratu fold, with windows of half a turn that stay open.

    −u'' = λ eᵘ on [0, 1], u(0) = u(1) = 0 has the solutions u = −2 ln[cosh(θ(x − ½)/2) / cosh(θ/4)]
    (u'' = −(θ²/2) sech², eᵘ = cosh²(θ/4) sech²), with λ = θ² / (2 cosh²(θ/4)).  λ(θ) is largest
    where d/dθ [θ / cosh(θ/4)] = 0, i.e. s tanh s = 1 with s = θ/4; there s = coth s, so
    λ* = 8 s²/cosh² s = 8 / sinh² s = 3.5138307191…  The solutions are positive, so every window
    B = ∫ₓ^{x+½} u > 0 stays open: the problem is the unconstrained one.  The discrete problem is
    P1 Galerkin with Gauss quadrature: the fold moves by O(h²).
    """
    s = brentq(lambda s: s * math.tanh(s) - 1.0, 0.5, 2.0)
    lam_star = 8.0 / math.sinh(s) ** 2
    errors, hs = [], []
    for per_turn in (20, 40, 80):
        mesh = make_mesh(1.0, per_turn, window=0.5)
        res = follow_branch(bratu_family(mesh), 0.5, 0.5, 4.0, np.zeros(mesh.n), direction=+1,
                            options=ContinuationOptions(ds=0.1))
        (br,) = res.branches
        assert [p.type for p in res.special_points] == ["fold"]
        fold = res.folds[0]
        assert fold.error <= res.options.locate_tol            # the stated location bound
        assert fold.symmetry == "symmetric"                      # the fold mode of a symmetric branch
        assert all(p.certified for p in br.points)
        assert all(p.B.min() > 0 and p.n_active == 0 for p in br.points)     # windows open throughout
        assert not res.events
        # lower branch stable, upper branch a saddle of index 1, both ends at λ = 0.5
        k = fold.point
        assert np.all(br.morse_index[:k] == 0) and np.all(br.morse_index[k + 1:] == 1)
        assert br.stable[:k].all() and not br.stable[k + 1:].any()
        assert br.param[0] == pytest.approx(0.5) and br.param[-1] == pytest.approx(0.5, abs=1e-9)
        assert br.points[-1].u.max() > 2 > br.points[0].u.max()             # the upper branch is the big one
        errors.append(fold.param - lam_star)
        hs.append(mesh.h)
    e, h = np.array(errors), np.array(hs)
    assert np.all(e > 0)
    order = np.log2(e[:-1] / e[1:])
    assert np.all(np.abs(order - 2) < 0.05), order
    C = float(np.mean(e / h ** 2))                               # fit e = C h², then bound the fit
    assert np.all(np.abs(e - C * h ** 2) <= 0.02 * C * h ** 2)
    assert e[-1] < 1e-3


def double_well(mesh, constraints):
    return lambda a: Problem(make_model("double-well", {"alpha": a}), mesh, 0.0, 0.0, constraints=constraints)


def test_double_well_without_the_constraint_bifurcations_morse_index_and_branch_switching():
    """a = 1, b = α(1 − u²)² on [0, 1], u(0) = u(1) = 0, no windows.

    u ≡ 0 solves −2u'' + b'(u) = 0 for every α.  Its second variation is
    δ²F[v] = ∫ 2v'² + b''(0) v² with b''(0) = −4α: on sin kπx the eigenvalue (in L²) is
    2(kπ)² − 4α, so a branch bifurcates at α_k = (kπ)²/2 (4.93, 19.74, 44.41, …), in the class
    of sin kπx under x → 1 − x: symmetric for odd k, antisymmetric for even k.  Between α_2 and
    α_3 the trivial branch is a saddle of Morse index 2; the bifurcating branches are pitchforks
    (u → −u maps solutions to solutions), the first one is the minimizer (F < F(0) = α) and the
    second a saddle of index 1.
    """
    mesh = make_mesh(1.0, 40)
    h = mesh.h
    res = follow_branch(double_well(mesh, ()), 1.0, 1.0, 25.0, np.zeros(mesh.n), direction=+1, max_branches=3,
                        options=ContinuationOptions(ds=0.2, ds_max=1.0))
    bif = res.bifurcations
    assert [b.branch for b in bif] == [0, 0]
    for k, b in zip((1, 2), bif):
        assert b.param == pytest.approx(fem_alpha(k, h), abs=1e-7)          # the discrete threshold itself
        err, model = b.param - (k * math.pi) ** 2 / 2, (k * math.pi) ** 4 * h ** 2 / 24
        assert abs(err - model) <= 0.02 * model                          # and its O(h²) offset
        assert b.error <= res.options.locate_tol
    assert [b.symmetry for b in bif] == ["symmetric", "antisymmetric"]
    trivial = res.branches[0]
    a = trivial.param
    assert np.all(np.abs(trivial.energy - a) <= 1e-12 * a)                   # F(0) = α
    expected = (a > fem_alpha(1, h)).astype(int) + (a > fem_alpha(2, h))
    regular = np.array([p.kind != "bifurcation" for p in trivial.points])
    assert np.array_equal(trivial.morse_index[regular], expected[regular])
    assert trivial.morse_index[-1] == 2                                       # α = 25: a saddle of index 2
    # the smallest eigenvalues of the trivial branch against 2(kπ)² − 4α.  rodopt's pencil is
    # (2K − 4αM, lumped mass h I); all three matrices are diagonal on sin kπx, so with θ = kπh the
    # discrete eigenvalue is 4(1 − cos θ)/h² − 4α(2 + cos θ)/3
    # = 2(kπ)² − 4α + h²(kπ)²(4α − (kπ)²)/6 + O(h⁴)
    last = trivial.points[-1]
    alpha = last.param
    for k in (1, 2, 3):
        th = k * math.pi * h
        mu = last.stability.eigenvalues[k - 1]
        assert mu == pytest.approx(4 * (1 - math.cos(th)) / h ** 2 - 4 * alpha * (2 + math.cos(th)) / 3, abs=1e-8)
        model = h ** 2 * (k * math.pi) ** 2 * (4 * alpha - (k * math.pi) ** 2) / 6
        assert abs(mu - (2 * (k * math.pi) ** 2 - 4 * alpha) - model) <= 0.05 * abs(model)
    # branch switching: a pitchfork at each point, both halves (u and −u)
    first, second = res.branches[1], res.branches[2]
    assert (first.origin, second.origin) == (0, 1) and first.parent == second.parent == 0
    assert bif[0].switched == (1,) and bif[1].switched == (2,)
    for br, index in ((first, 0), (second, 1)):
        assert all(p.certified for p in br.points)
        away = np.abs(br.param - br.points[int(np.argmin(np.abs(br.s)))].param) > 0.5
        assert np.all(br.morse_index[away] == index)
        assert np.all(br.energy[away] < br.param[away])                     # below the trivial branch
        assert br.param[0] == pytest.approx(25.0) and br.param[-1] == pytest.approx(25.0)   # both halves to the end
        ends = (br.points[0].u, br.points[-1].u)
        assert np.allclose(ends[0], -ends[1], atol=1e-8)                    # the two halves are u and −u
    assert first.stable[np.abs(first.param - 25) < 1e-9].all()
    assert first.energy[0] < second.energy[0] < 25.0                         # minimizer below the saddle
    zero = np.zeros(mesh.n)                                  # (a symmetric base: classify the solutions themselves)
    assert mirror_class(mesh.x, zero, first.points[-1].u) == "symmetric"
    assert mirror_class(mesh.x, zero, second.points[-1].u) == "antisymmetric"


def test_double_well_with_the_window_constraint_one_sided_and_face_bifurcations():
    """The same double well with the one window ∫₀¹ u ≥ 0 (T = 1, window 1).

    u ≡ 0 is a degenerate KKT point: B = 0 and f = 0 (the window is weakly active), so its
    critical cone is the half-space {∫v ≥ 0}.  Since δ²F is even, it is negative on that cone as
    soon as it is negative anywhere: u ≡ 0 is unstable past α_1 (sin πx, ∫ > 0), even while the
    Morse index on the face {∫v = 0} is still 0.  At α_1 only the half u ≈ +ε sin πx is feasible
    (a one-sided bifurcation); at α_2 the antisymmetric branch keeps ∫u = 0 exactly (both halves,
    the window weakly active along it); on the face a symmetric mode crosses at α = k²/2
    (:func:`face_threshold`), whose branch holds the window closed with f > 0 on one side only.
    The global minimizer is the symmetric bump (F below every other branch, the window open): in
    this reading there is no symmetry breaking, in the paper's window (16π²/5, 2/c] or elsewhere.
    """
    mesh = make_mesh(1.0, 40)
    h = mesh.h
    res = follow_branch(double_well(mesh, (Windows(),)), 1.0, 1.0, 42.0, np.zeros(mesh.n), direction=+1,
                        max_branches=4, options=ContinuationOptions(ds=0.2, ds_max=1.0))
    bif = res.bifurcations
    assert [(b.space, b.symmetry) for b in bif] == [("P", "symmetric"), ("P", "antisymmetric"),
                                                    ("face", "symmetric")]
    assert bif[0].param == pytest.approx(fem_alpha(1, h), abs=1e-7)
    assert bif[1].param == pytest.approx(fem_alpha(2, h), abs=1e-7)
    assert bif[2].param == pytest.approx(face_threshold(h), abs=1e-7)       # the discrete face threshold
    # its O(h²) offset from k²/2: (h²/24) ∫v''² / ∫v² for the P1 eigenvalue error, halved for α
    k = 2 * brentq(lambda y: math.tan(y) - y, 4.0, 4.6)
    v = lambda x: math.cos(k * (x - 0.5)) - math.cos(k / 2)                 # noqa: E731
    ratio = k ** 4 * quad(lambda x: math.cos(k * (x - 0.5)) ** 2, 0, 1)[0] / quad(lambda x: v(x) ** 2, 0, 1)[0]
    model = h ** 2 / 24 * ratio
    assert abs(bif[2].param - face_threshold() - model) <= 0.02 * model
    trivial = res.branches[0]
    assert all(p.stability.n_weak == 1 and p.n_active == 0 and p.certified for p in trivial.points)
    # at the bifurcation itself the critical eigenvalue is 0 and its sign rounding's: judged away from it
    past, before = trivial.param > bif[0].param + 1e-6, trivial.param < bif[0].param - 1e-6
    assert not trivial.stable[past].any() and trivial.stable[before].all() and before.any() and past.any()
    between = past & (trivial.param < fem_alpha(2, h))
    assert np.all(trivial.morse_index[between] == 1)
    assert np.all([p.stability.face_index == 0 for p, b in zip(trivial.points, between) if b])
    assert np.all([p.stability.cone_exact and p.stability.cone_min < 0 for p, b in zip(trivial.points, past) if b])
    bump, anti, face = res.branches[1], res.branches[2], res.branches[3]
    # one-sided: the bump has one half, with ∫u > 0 and the window open
    assert bump.ends[0] == "start" and bump.points[0].kind == "bifurcation"
    assert all(p.B[0] > 0 for p in bump.points[1:]) and bump.stable[1:].all()
    # the antisymmetric branch: both halves, the window weakly active (B = 0, f = 0) along it
    assert anti.param[0] == pytest.approx(42.0) and anti.param[-1] == pytest.approx(42.0)
    assert all(abs(p.B[0]) < 1e-12 and p.force[0] == 0 and p.morse_index == 1 for p in anti.points
               if p.kind != "bifurcation")
    # the face branch: the window closed and pushing (f > 0) on its one admissible side, a saddle
    assert face.ends[0] == "start"
    assert all(p.force[0] > 0 and p.morse_index == 1 and not p.stable for p in face.points[1:])
    # at α = 42 (all branches end there): the symmetric bump is the lowest, and stable
    ends = {b.id: b.points[-1] for b in res.branches}
    assert all(p.param == pytest.approx(42.0) for p in ends.values())
    best = min(ends.values(), key=lambda p: p.energy)
    assert best is ends[1] and best.stable and mirror_class(mesh.x, np.zeros(mesh.n), best.u) == "symmetric"
    assert ends[1].energy < ends[2].energy < ends[3].energy < 42.0


def test_double_well_with_the_equality_reading_breaks_symmetry_at_the_antisymmetric_threshold():
    """The reading ∫u = 0 (what the paper's Poincaré argument uses): u ≡ 0 holds the window with f = 0.

    On the face {∫v = 0} sin πx is excluded, so the trivial branch is stable up to α_2 (2π²,
    antisymmetric: the exactly antisymmetric branch has ∫u = 0 and f = 0), and the next
    threshold is the symmetric k²/2 = 2/c.  Past α_2 the minimizer is the antisymmetric branch:
    symmetry breaks at 2π² ≈ 19.74, well below the paper's sufficient window (16π²/5, 2/c].
    """
    mesh = make_mesh(1.0, 40)
    h = mesh.h
    res = follow_branch(double_well(mesh, (Windows("="),)), 1.0, 1.0, 45.0, np.zeros(mesh.n), direction=+1,
                        max_branches=3, options=ContinuationOptions(ds=0.2, ds_max=1.0))
    bif = res.bifurcations
    assert [b.symmetry for b in bif] == ["antisymmetric", "symmetric"]
    assert bif[0].param == pytest.approx(fem_alpha(2, h), abs=1e-7)
    assert bif[1].param == pytest.approx(face_threshold(h), abs=1e-7)
    trivial, anti, sym = res.branches
    below = trivial.param < fem_alpha(2, h)
    assert trivial.stable[below].all() and not trivial.stable[~below].any()
    away = np.abs(anti.param - bif[0].param) > 0.5
    assert anti.stable[away].all() and np.all(anti.energy[away] < anti.param[away])
    # the symmetric face branch: a saddle
    assert all(p.morse_index == 1 for p in sym.points if p.kind != "bifurcation")
    assert anti.points[-1].energy < sym.points[-1].energy < 45.0


def test_contact_onset_and_release_in_the_end_values():
    """The simple model on T = 3 with both end values λ: where contact sets in.

    Unconstrained, −u'' + u + 1 = 0 with u(0) = u(T) = λ gives u = −1 + (λ + 1) cosh(x − T/2)/cosh(T/2),
    convex and symmetric, so the smallest window is the centred one:
    B = −1 + (λ + 1) · 2 sinh(½)/cosh(T/2), which vanishes at λ_c = cosh(T/2)/(2 sinh ½) − 1 = 1.25718.
    Going down in λ, the window at x = (T − 1)/2 = 1 closes there; going up from contact it opens
    at the same λ.  The discrete B is that of a P1 Galerkin solution: the event moves by O(h²).
    """
    T = 3.0
    lam_c = math.cosh(T / 2) / (2 * math.sinh(0.5)) - 1
    errors = []
    for per_turn in (20, 40):
        mesh = make_mesh(T, per_turn)
        fam = parameter_family(Problem(make_model("simple"), mesh), "ends")
        down = follow_branch(fam, 2.0, 1.0, 2.0, direction=-1, options=ContinuationOptions(ds=0.1, ds_max=0.3))
        (ev,) = down.events
        assert ev.window_starts == (pytest.approx(1.0),) and ev.event.kind == "regular"
        assert ev.event.opened == () and ev.event.closed_windows == ev.windows
        assert ev.event.closed[0][1] == pytest.approx(1.0) and ev.event.parameter == ev.param
        assert ev.detail == ev.event.words() == f"window {ev.windows[0]} (x = 1) closes"
        assert ev.error <= down.options.locate_tol
        up = follow_branch(fam, 1.0, 1.0, 2.0, direction=+1, options=ContinuationOptions(ds=0.1, ds_max=0.3))
        (back,) = up.events
        assert back.windows == ev.windows and back.event.opened_windows == ev.windows and back.event.closed == ()
        assert back.param == pytest.approx(ev.param, abs=1e-8)
        for res in (down, up):
            assert all(p.certified and p.stable for p in res.branches[0].points)
        errors.append(ev.param - lam_c)
    e = np.array(errors)
    assert abs(np.log2(e[0] / e[1]) - 2) < 0.05 and abs(e[1]) < 1e-4


def test_a_walk_through_many_contact_events_matches_independent_solves():
    """From the onset down to λ = 0.2 the atoms of the contact interval walk across the nodes:
    tens of events, some degenerate (the whole interior of the interval closing at once, mirror
    images together).  The problem is convex, so each point is the unique minimizer: IPOPT from
    scratch must agree, and λ never turns back."""
    mesh = make_mesh(3.0, 20)
    fam = parameter_family(Problem(make_model("simple"), mesh), "ends")
    res = follow_branch(fam, 2.0, 0.2, 2.0, direction=-1, options=ContinuationOptions(ds=0.1, ds_max=0.3))
    (br,) = res.branches
    assert br.ends[0] == "reached λ = 0.2"
    assert len(res.events) >= 10
    assert all(p.certified and p.stable for p in br.points)
    assert np.all(np.diff(br.param) >= -1e-12) and not res.folds
    for p in br.points[:: max(1, len(br.points) // 8)]:
        ref = solve_problem(fam(p.param), SolverOptions(tol=1e-12))
        assert ref.success and p.energy == pytest.approx(ref.energy, abs=1e-9)
        assert np.abs(p.u - ref.u).max() < 1e-5
    # the contact is mirror symmetric throughout: window [s, s + 1] closed with [T − 1 − s, T − s]
    starts = res.mesh.x[res.windows[:, 0]]
    for p in br.points:
        s = np.sort(starts[p.active])
        assert np.allclose(s, np.sort(3.0 - 1.0 - s), atol=1e-9)


def test_records_and_the_stability_of_a_point_as_a_solution():
    mesh = make_mesh(1.0, 20)
    res = follow_branch(double_well(mesh, (Windows(),)), 1.0, 1.0, 8.0, np.zeros(mesh.n), direction=+1,
                        max_branches=2, options=ContinuationOptions(ds=0.3, ds_max=1.0))
    table = res.table()
    total = sum(len(b.points) for b in res.branches)
    assert {"branch", "param", "energy", "stable", "morse_index", "n_active", "kind"} <= set(table)
    assert all(len(v) == total for v in table.values())
    assert set(table["branch"].tolist()) == {0, 1}
    json.dumps([s.to_dict() for s in res.special_points])           # plain JSON
    p = res.branches[1].points[-1]
    sol = res.solution(p)
    assert sol.success and sol.method == "continuation" and sol.energy == p.energy
    st = stability(double_well(mesh, (Windows(),))(p.param), sol)
    assert st.morse_index == p.morse_index and st.eigenvalues[0] == pytest.approx(p.stability.eigenvalues[0])
    with pytest.raises(ValueError, match="not a preset"):
        parameter_family(bratu_family(mesh)(1.0), "model.params.lam")
    with pytest.raises(ValueError, match="fixed mesh"):
        follow_branch(lambda a: Problem(make_model("simple"), make_mesh(1.0 + a, 20)), 0.0, 0.0, 1.0,
                      np.ones(make_mesh(1.0, 20).n))
