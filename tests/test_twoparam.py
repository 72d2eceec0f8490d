"""Two-parameter continuation (rodopt.twoparam) against curves derived by hand.

Every reference curve is derived in the docstring of its test and computed there from its
formula; the traced discrete curves are compared with it through an error model in the mesh
spacing h whose order is fitted on two or three meshes.
"""

import functools
import math
import sys

import numpy as np
import pytest
from scipy.optimize import brentq

from rodopt import Problem, Windows, make_mesh, make_model
from rodopt.continuation import follow_branch
from rodopt.mesh import window_integrals
from rodopt.twoparam import CurveOptions, EventCurve, phase_diagram, plot_phase_diagram, trace_special_point

T = 3.0


@functools.lru_cache(maxsize=None)
def k_model(k: float):
    """a = 1/2, b = k(u + 1)²/2: the simple model with b scaled (one Model per k, reused)."""
    return make_model("custom", {"k": k}, a="1/2", b="k*(u+1)^2/2")


def k_family(mesh):
    """λ = the common end value c, μ = k."""
    return lambda lam, mu: Problem(k_model(float(mu)), mesh, lam, lam)


def onset(k: float) -> float:
    """The end value c at which contact sets in, for a = 1/2, b = k(u + 1)²/2 on [0, T].

    Without contact −2a u'' + b'(u) = 0 is −u'' + k(u + 1) = 0, so with u(0) = u(T) = c
    u = −1 + (c + 1) cosh(√k (x − T/2)) / cosh(√k T/2): convex and symmetric (c > −1), so
    B(s) = ∫ₛ^{s+1} u is convex and symmetric about (T − 1)/2 and the centre window is the
    first to close.  Its integral is −1 + (c + 1)(2/√k) sinh(√k/2)/cosh(√k T/2), zero at
    c*(k) = √k cosh(√k T/2) / (2 sinh(√k/2)) − 1  (k = 1: cosh(3/2)/(2 sinh ½) − 1 = 1.25718).
    """
    r = math.sqrt(k)
    return r * math.cosh(r * T / 2) / (2 * math.sinh(r / 2)) - 1


def point_to_interval(k: float, length: int = 0) -> float:
    """The end value at which the contact has length L = `length` (0: the point becomes an interval).

    With contact, −u'' + k(u + 1) = g, g = ∫_{x−1}^x f, and B'' = ∫ u'' = k B + k − ∫ g over a
    window.  A single point x0 = (T − 1)/2 carries f = m δ(x0), g = m on [x0, x0 + 1], so
    B''(x0) = k − m: the point is admissible while m ≤ k and becomes an interval at m = k.  An
    interval of integer length L has L + 1 atoms of weight G one apart, g = G on
    (x0, x0 + L + 1), and B = 0 on [x0, x0 + L] forces G = k; then u'' = k u there, and
    u(x0) = u(x0 + 1) with ∫ u = 0 over each window gives u ≡ 0 on (x0, T − x0) (as at m = k
    for the point, L = 0).  On [0, x0], g = 0 and u(x0) = u'(x0) = 0: u = −1 + cosh(√k (x − x0)),
    so c = cosh(√k x0) − 1 with x0 = (T − 1 − L)/2.  L = 0: the point → interval curve
    (k = 1, T = 3: cosh 1 − 1 = 0.5431); L = 1: where P changes from 1 to 2.
    """
    return math.cosh(math.sqrt(k) * (T - 1 - length) / 2) - 1


def _at(curve: EventCurve, mu: float) -> int:
    (k,) = np.flatnonzero(np.isclose(curve.mu, mu, rtol=0, atol=1e-12))
    return int(k)


def test_onset_curve_in_a_parameter_of_b_is_second_order_in_h():
    """The onset curve c*(k) of :func:`onset`, traced by the extended system (G = 0, B_j = 0).

    The discrete problem is P1 Galerkin with Gauss quadrature (exact for this quadratic b), so
    the discrete onset moves by C(k) h² (1 + O(h²)): the order is fitted at k = 0.5, 1, 2 on
    three meshes, and along the whole curve C(k) of the coarse meshes agrees with the finest
    one's up to that relative O(h²).
    """
    curves, hs = [], []
    for per_turn in (10, 20, 40):
        mesh = make_mesh(T, per_turn)
        c = trace_special_point(k_family(mesh), "onset", (0.0, 4.0), (0.5, 2.0), lam0=4.0, mu0=1.0, direction=-1,
                                key="domain.ends", key2="model.params.k")
        assert c.kind == "onset" and c.method == "extended" and c.mu[c.start] == 1.0
        assert c.ends == ("reached μ = 0.5", "reached μ = 2")
        assert np.all(np.diff(c.mu) > 0) and c.mu[0] == pytest.approx(0.5, abs=1e-12)
        assert np.all(c.error <= c.tolerance) and c.tolerance <= 1e-9
        centre = int(np.flatnonzero(np.isclose(mesh.x[mesh.pairs[:, 0]], 1.0))[0])
        assert np.all(c.windows == centre)                           # the centre window closes
        for u in c.u:                                                # and no window is violated
            B = window_integrals(mesh.x, u, mesh.pairs)
            assert abs(B[centre]) < 1e-12 and B.min() > -1e-12
        curves.append(c)
        hs.append(mesh.h)
    h = np.array(hs)
    for k in (0.5, 1.0, 2.0):
        e = np.array([c.lam[_at(c, k)] - onset(k) for c in curves])
        assert np.all(e < 0)
        order = np.log2(e[:-1] / e[1:])
        assert np.all(np.abs(order - 2) < 0.05), (k, order)
        assert abs(e[-1]) < 0.1 * h[-1] ** 2
    fine = curves[-1]
    C_fine = (fine.lam - np.array([onset(k) for k in fine.mu])) / h[-1] ** 2
    for c, hh in zip(curves[:-1], h[:-1]):
        C = (c.lam - np.array([onset(k) for k in c.mu])) / hh ** 2
        assert np.all(np.abs(C - np.interp(c.mu, fine.mu, C_fine)) <= 5 * hh ** 2 * np.abs(C)), C
    table = curves[0].table()
    assert list(table) == ["model.params.k", "domain.ends", "error", "energy"]
    assert all(v.shape == curves[0].mu.shape for v in table.values())


def bratu2(mesh):
    """−u'' = λ e^{μu}: the Euler–Lagrange equation −2u'' + b'(u) = 0 of a = 1 with b = −2λ e^{μu}/μ."""
    return lambda lam, mu: Problem(make_model("custom", {"lam": lam, "mu": mu}, a="1", b="-2*lam*exp(mu*u)/mu"),
                                   mesh, 0.0, 0.0)


def bratu_fold() -> float:
    """λ* = 8/sinh² s with s tanh s = 1, the fold of −u'' = λeᵘ on [0, 1] (see test_continuation)."""
    s = brentq(lambda s: s * math.tanh(s) - 1.0, 0.5, 2.0)
    return 8.0 / math.sinh(s) ** 2


@pytest.mark.slow
def test_bratu_fold_curve_is_the_scaled_fold():
    """The fold of −u'' = λ e^{μu} on [0, 1], u = 0 at the ends, for μ ∈ [0.5, 2].

    v = μu solves −v'' = (λμ) eᵛ, so the fold lies at λ*(μ) = λ*(1)/μ = 3.5138307191/μ.  The
    scaling is exact for the discrete problem too: F(u) = ∫ u'² − 2λ e^{μu}/μ = μ⁻² ∫ v'² − 2(λμ)eᵛ,
    and the midpoint rule (a = 1) and the Gauss rule for b map the same way, so λ*_h(μ) μ and
    F_h μ² are constant along the discrete curve, and λ*_h(1) − λ* = O(h²) (fitted on three meshes).
    The solutions are positive: the windows of half a turn stay open.
    """
    lam_star = bratu_fold()
    e, hs = [], []
    for per_turn in (10, 20, 40):
        mesh = make_mesh(1.0, per_turn, window=0.5)
        c = trace_special_point(bratu2(mesh), "fold", (0.5, 8.0), (0.5, 2.0), lam0=0.5, mu0=1.0,
                                start=np.zeros(mesh.n))
        assert c.kind == "fold" and c.method == "extended"
        assert c.ends == ("reached μ = 0.5", "reached μ = 2") and len(c) >= 8
        assert np.all(c.error <= c.tolerance)
        scaled = c.lam * c.mu
        assert np.allclose(scaled, scaled[c.start], rtol=1e-9, atol=0)
        assert np.allclose(c.energy * c.mu ** 2, c.energy[c.start], rtol=1e-9, atol=0)
        assert all(window_integrals(mesh.x, u, mesh.pairs).min() > 0 for u in c.u)
        e.append(scaled[c.start] - lam_star)
        hs.append(mesh.h)
    e, h = np.array(e), np.array(hs)
    assert np.all(e > 0)
    order = np.log2(e[:-1] / e[1:])
    assert np.all(np.abs(order - 2) < 0.05), order
    assert e[-1] < 3.5 * h[-1] ** 2


def test_re_location_finds_the_same_discrete_folds_at_the_cost_of_a_branch_per_point():
    """method='relocate' (a follow_branch window per μ around the secant prediction) finds the
    discrete folds λ*_h(1)/μ of :func:`test_bratu_fold_curve_is_the_scaled_fold` to its location
    tolerance; each point costs a short branch of corrector points."""
    mesh = make_mesh(1.0, 10, window=0.5)
    rel = trace_special_point(bratu2(mesh), "fold", (0.5, 8.0), (0.9, 1.1), lam0=0.5, mu0=1.0,
                              start=np.zeros(mesh.n), options=CurveOptions(ds=0.25, ds_max=0.5), method="relocate")
    assert rel.method == "relocate" and rel.ends == ("reached μ = 0.9", "reached μ = 1.1") and len(rel) >= 3
    assert np.allclose(rel.lam * rel.mu, rel.lam[rel.start], rtol=1e-8, atol=0)
    assert np.all(rel.error <= rel.tolerance)
    assert np.all(rel.cost[np.arange(len(rel)) != rel.start] >= 5)


def fem_alpha(k: int, h: float) -> float:
    """The k-th discrete threshold of the double well with a = 1 (see test_continuation):
    (6/h²)(1 − cos kπh)/(2 + cos kπh)/2 = (kπ)²/2 · (1 + (kπh)²/12 + O(h⁴))."""
    c = math.cos(k * math.pi * h)
    return 3.0 / h ** 2 * (1 - c) / (2 + c)


@pytest.mark.parametrize("constraints, k, symmetry", [((), 1, "sign"), ((Windows("="),), 2, "mirror")])
def test_double_well_bifurcation_curve_in_the_stiffness(constraints, k, symmetry):
    """a = c, b = α(1 − u²)² on [0, 1], u = 0 at the ends: λ = α, μ = c.

    u ≡ 0 is a solution for all (α, c); its second variation ∫ 2c v'² − 4α v² vanishes on sin kπx
    at α_k(c) = c (kπ)²/2.  Discretely the Hessian is 2cK − 4αM, so α_k,h(c) = c · α_k,h(1)
    exactly (:func:`fem_alpha`), and α_k,h(c) − α_k(c) = c (kπ)⁴ h²/24 + O(h⁴).  Without windows
    the first bifurcation is k = 1, a pitchfork breaking u → −u (the mode sin πx is mirror
    symmetric); in the reading ∫₀¹u = 0 sin πx is excluded and the first is k = 2, breaking
    x → 1 − x.  Traced on Fix(S) × Fix(−S) for that symmetry S.
    """
    errs, hs = [], []
    for per_turn in (10, 20):
        mesh = make_mesh(1.0, per_turn)
        h = mesh.h

        def at2(alpha, c, mesh=mesh):
            return Problem(make_model("custom", {"alpha": alpha, "c": c}, a="c", b="alpha*(1-u^2)^2"), mesh,
                           0.0, 0.0, constraints=constraints)
        cv = trace_special_point(at2, "bifurcation", (1.0, 60.0), (0.5, 2.0), lam0=1.0, mu0=1.0,
                                 start=np.zeros(mesh.n))
        assert cv.kind == "bifurcation" and cv.method == "extended" and f"S: {symmetry}" in cv.detail
        assert cv.ends == ("reached μ = 0.5", "reached μ = 2")
        assert np.all(np.abs(cv.lam - cv.mu * fem_alpha(k, h)) <= 1e-8 * cv.lam)
        assert np.all(cv.error <= cv.tolerance) and np.all(np.abs(cv.u) < 1e-12)
        err = cv.lam - cv.mu * (k * math.pi) ** 2 / 2
        model = cv.mu * (k * math.pi) ** 4 * h ** 2 / 24
        assert np.all(np.abs(err - model) <= 0.03 * model)
        errs.append(err[cv.start])
        hs.append(h)
    assert abs(math.log2(errs[0] / errs[1]) - 2) < 0.05


def test_bifurcation_curve_with_a_pushing_equality_window():
    """−u'' = λ e^{μu} on [0, 1] with ∫₀¹ u = 0 (one '=' window): u ≡ 0 holds it with f = −2λ ≠ 0.

    (−2u'' + b'(u) = g with g = f on [0, 1] and b'(0) = −2λ.)  On the face ∫v = 0 the second
    variation ∫ 2v'² + b''(0) v², b''(0) = −2λμ, first vanishes on the antisymmetric sin 2πx
    (the symmetric face mode comes at (8.99)² ≫ (2π)²), at λμ = (2π)²: the curve 4π²/μ.
    Discretely 2K − 2λμM on sin 2πx (whose window row vanishes by symmetry), so
    λ_h μ = 2 α_2,h(1) (:func:`fem_alpha`) exactly.  Traced on the mirror's Fix(S) × Fix(−S),
    with the multiplier in the unknowns.
    """
    mesh = make_mesh(1.0, 10)
    at2 = (lambda lam, mu: Problem(make_model("custom", {"lam": lam, "mu": mu}, a="1", b="-2*lam*exp(mu*u)/mu"),
                                   mesh, 0.0, 0.0, constraints=(Windows("="),)))
    cv = trace_special_point(at2, "bifurcation", (20.0, 90.0), (0.8, 1.25), lam0=30.0, mu0=1.0,
                             start=np.zeros(mesh.n), options=CurveOptions(ds=0.25, ds_max=0.5))
    assert cv.method == "extended" and "S: mirror" in cv.detail
    assert cv.ends == ("reached μ = 0.8", "reached μ = 1.25")
    assert np.all(np.abs(cv.lam * cv.mu - 2 * fem_alpha(2, mesh.h)) <= 1e-9 * cv.lam * cv.mu)
    assert 0 < 2 * fem_alpha(2, mesh.h) - 4 * math.pi ** 2 < 4 * math.pi ** 2 * (2 * math.pi * mesh.h) ** 2 / 11


@pytest.mark.parametrize("name, length", [("interval", 0), ("p-change", 1)])
def test_structure_curves_are_first_order_in_h(name, length):
    """The point → interval curve (L = 0) and the P: 1 → 2 curve (L = 1) of :func:`point_to_interval`.

    These are changes of the contact structure, located by bisection in λ per μ (re-location):
    the discrete measure shows an interval once its atoms are more than the length resolution
    (a few h) apart, so the discrete curves sit O(h) from the continuum's, λ_h − λ = C(k) h.
    """
    e, hs = {}, []
    for per_turn in (10, 20):
        mesh = make_mesh(T, per_turn)
        lam0 = 0.9 if name == "interval" else 0.3           # in the point, resp. the P = 1 region
        c = trace_special_point(k_family(mesh), name, (-0.5, 4.0), (0.5, 2.0), lam0=lam0, mu0=1.0, direction=-1,
                                options=CurveOptions(ds=0.25, ds_max=0.25))
        assert c.kind == name and c.method == "relocate"
        assert c.ends == ("reached μ = 0.5", "reached μ = 2")
        assert np.all(c.error <= c.tolerance) and c.tolerance <= 1e-6
        assert np.all(c.cost > 0)
        for k in (0.5, 1.0, 2.0):
            e.setdefault(k, []).append(c.lam[_at(c, k)] - point_to_interval(k, length))
        assert np.all(np.abs(c.lam - [point_to_interval(k, length) for k in c.mu]) < 4 * mesh.h)
        hs.append(mesh.h)
    for k, ek in e.items():
        assert ek[0] < 0 and ek[1] < 0
        assert abs(math.log2(ek[0] / ek[1]) - 1) < 0.1, (k, ek)


def test_onset_follows_the_window_that_closes_first_when_the_ends_differ():
    """The simple model with u(0) = λ, u(T) = μ: the first window to close moves with μ.

    Unconstrained, −u'' + u + 1 = 0 gives u = −1 + [(λ + 1) sinh(T − x) + (μ + 1) sinh x]/sinh T, and
    B(s) = −1 + [(λ + 1)(cosh(T − s) − cosh(T − s − 1)) + (μ + 1)(cosh(s + 1) − cosh s)]/sinh T.
    Restricted to the mesh's window starts s_i, the onset is where min_i B(s_i) = 0 (brentq in λ);
    the discrete onset is that up to the O(h²) error of the P1 solution.  The curve is the
    envelope of the windows' crossing curves: the traced window changes along it, and each
    point is checked against a one-parameter location at its μ.
    """
    model = make_model("simple")

    def reference(mu, starts):
        def gap(lam):
            return min(-1 + ((lam + 1) * (math.cosh(T - s) - math.cosh(T - s - 1))
                             + (mu + 1) * (math.cosh(s + 1) - math.cosh(s))) / math.sinh(T) for s in starts)
        return brentq(gap, -0.99, 10.0, xtol=1e-14)
    for per_turn in (10, 20):
        mesh = make_mesh(T, per_turn)
        at2 = (lambda lam, mu, mesh=mesh: Problem(model, mesh, lam, mu))
        c = trace_special_point(at2, "onset", (-0.5, 6.0), (0.0, 3.0), lam0=6.0, mu0=1.0, direction=-1)
        assert c.ends == ("reached μ = 0", "reached μ = 3")
        starts = mesh.x[mesh.pairs[:, 0]]
        moved = starts[c.windows]
        assert len(set(c.windows.tolist())) >= 5 and np.all(np.diff(moved) <= 1e-12)   # moves left as μ grows
        e = c.lam - np.array([reference(m, starts) for m in c.mu])
        assert np.all(np.abs(e) <= mesh.h ** 2)
        for i in (1, len(c) // 2, len(c) - 2):
            res = follow_branch(lambda lam, m=c.mu[i]: at2(lam, m), 6.0, c.lam[i] - 0.2, 6.0, direction=-1)
            first = min(res.events, key=lambda s: abs(s.s))
            assert first.param == pytest.approx(c.lam[i], abs=1e-8)
            assert c.windows[i] in first.windows


def test_phase_diagram_is_labelled_between_the_curves(tmp_path):
    """The grid's labels change across the traced curves: none above the onset, a point between
    the onset and the interval curve, an interval of P = 1 down to the P-change, P = 2 below."""
    mesh = make_mesh(T, 10)
    fam = k_family(mesh)
    opts = CurveOptions(ds=0.25, ds_max=0.25)
    on = trace_special_point(fam, "onset", (0.0, 4.0), (0.5, 2.0), lam0=4.0, mu0=1.0, direction=-1)
    iv = trace_special_point(fam, "interval", (0.0, 4.0), (0.5, 2.0), lam0=0.9, mu0=1.0, direction=-1, options=opts)
    pc = trace_special_point(fam, "p-change", (-0.5, 4.0), (0.5, 2.0), lam0=0.3, mu0=1.0, direction=-1,
                             options=opts)
    pd = phase_diagram([on, iv, pc], fam, (0.0, 3.5), (0.5, 2.0), n_lam=15, n_mu=7)
    assert pd.labels.shape == (15, 7) and pd.solves == 15 * 7
    assert set(pd.regions) == {"none", "point", "interval P=1", "interval P=2"}
    margin = 0.02                    # the curves' linear interpolation between points (and their O(1e-7) errors)
    checked = 0
    for j, m in enumerate(pd.mu):
        bounds = [on.lam_at(m), iv.lam_at(m), pc.lam_at(m)]
        for i, lam in enumerate(pd.lam):
            if min(abs(lam - b) for b in bounds) < margin:
                continue
            expected = ("none" if lam > bounds[0] else "point" if lam > bounds[1] else
                        "interval P=1" if lam > bounds[2] else "interval P=2")
            assert pd.labels[i, j] == expected, (m, lam, pd.labels[i, j])
            checked += 1
    assert checked > 0.8 * pd.labels.size
    table = pd.table()
    assert list(table)[:3] == ["mu", "lam", "label"] and all(len(v) == pd.labels.size for v in table.values())
    import matplotlib
    matplotlib.use("Agg")
    ax = plot_phase_diagram(pd)
    assert len(ax.lines) == 3
    ax.figure.savefig(tmp_path / "phase.png")
    assert (tmp_path / "phase.png").stat().st_size > 0


def test_the_module_does_not_import_matplotlib_and_bad_requests_are_refused():
    import subprocess
    out = subprocess.run([sys.executable, "-c", "import sys, rodopt.twoparam; print('matplotlib' in sys.modules)"],
                         capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
    mesh = make_mesh(T, 10)
    fam = k_family(mesh)
    with pytest.raises(ValueError, match="kind 'cusp'"):
        trace_special_point(fam, "cusp", (0.0, 4.0), (0.5, 2.0))
    with pytest.raises(ValueError, match="event 'touch'"):
        trace_special_point(fam, "event", (0.0, 4.0), (0.5, 2.0), event="touch")
    with pytest.raises(ValueError, match="outside the ranges"):
        trace_special_point(fam, "onset", (0.0, 4.0), (0.5, 2.0), lam0=5.0)
    with pytest.raises(RuntimeError, match="no fold"):          # the problem is convex: λ never turns
        trace_special_point(fam, "fold", (1.5, 3.0), (0.5, 2.0), lam0=1.5, mu0=1.0)
    c = EventCurve("onset", "x", "x", np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1), 1e-9, "extended",
                   np.zeros(1, int), np.zeros(1, int), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="must differ"):
        c.table()
