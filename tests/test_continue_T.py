"""Continuation in the domain length T (rodopt.continuation.DomainFamily): a new shift-closed mesh for
each T, followed cell by cell of the mesh, against closed forms and independent solves.

For T in a cell (c h, (c + 1) h) the mesh has the nodes k h and T − k h (k = 0 … c) in a fixed
order, alternating, with cells δ and h − δ (δ = T − c h); at T = c h they coincide in pairs.  Every
reference below is derived in its test's docstring and computed there from its formula.
"""

import math
import re

import numpy as np
import pytest
from scipy.optimize import brentq

import rodopt
from rodopt import Problem, make_mesh, make_model
from rodopt.cli import main
from rodopt.continuation import CELL_EDGE, ContinuationOptions, DomainFamily, follow_branch, parameter_family
from rodopt.continuation.families import CellFamily
from rodopt.io import read_branches, read_special_points
from rodopt.mesh import window_integrals, window_matrix

#: λ₁* = 8 / sinh² s with s tanh s = 1: the Bratu fold on [0, 1] (derived in tests/test_continuation.py).
S_FOLD = brentq(lambda s: s * math.tanh(s) - 1.0, 0.5, 2.0)
LAM1 = 8.0 / math.sinh(S_FOLD) ** 2

LAM = 0.1
T_STAR = math.sqrt(LAM1 / LAM)          # 5.9277573…


def bratu_T(per_turn: int, T: float = 5.6) -> DomainFamily:
    """−u'' = λ eᵘ (a = 1, b = −2λeᵘ) on [0, T], u = 0 at both ends, windows of one turn (they stay
    open: u > 0), λ = 0.1, as a family in T."""
    model = make_model("custom", {"lam": LAM}, a="1", b="-2*lam*exp(u)")
    return DomainFamily(Problem(model, make_mesh(T, per_turn), 0.0, 0.0))


def test_inside_a_cell_the_family_is_smooth_and_its_T_derivative_exact():
    """Inside a cell the node count, the order and the windows stay; W is affine in T (the nodes
    T − k h move at rate 1, the nodes k h stay), and ∂G/∂T, computed exactly, is the central
    difference of G in T to the difference's O(d²)."""
    dom = bratu_T(20)
    h = dom.h
    fam = CellFamily(dom, 110, ContinuationOptions())           # T in (5.5, 5.55)
    T1, T2 = 5.51, 5.54
    p1, p2 = dom(T1), dom(T2)
    assert p1.mesh.n == p2.mesh.n == fam.N == 2 * 111 and np.array_equal(p1.mesh.pairs, p2.mesh.pairs)
    assert np.array_equal(fam.dxdT, np.arange(fam.N) % 2)          # k h, T − (c − k) h, k h, …
    assert np.allclose(np.diff(p1.mesh.x), np.where(np.arange(fam.N - 1) % 2, h - 0.01, 0.01), atol=1e-12)
    for T in (T1, T2):
        W = window_matrix(dom(T).mesh.x, fam.pairs)
        assert abs(fam.W_at(T) - W).max() < 1e-14
    assert fam.admits(5.5 + CELL_EDGE * h / 2) and not fam.admits(5.5 + CELL_EDGE * h / 8)
    rng = np.random.default_rng(0)
    A = np.arange(3, fam.M, 7)
    T, d = 5.527, 2e-6
    x = dom(T).mesh.x
    v = np.sin(np.pi * x[1:-1] / T) + 0.01 * rng.standard_normal(fam.n)
    f = rng.random(A.size)
    exact = fam.r_lam(v, f, T, A)
    fd = (fam.residual(v, f, T + d, A)[0] - fam.residual(v, f, T - d, A)[0]) / (2 * d)
    # the difference's truncation (d/ℓ)² ~ 1e-8 of the 1/ℓ terms, its rounding eps |G| / d
    assert np.abs(exact - fd).max() <= 1e-7 * np.abs(exact).max()
    with pytest.raises(RuntimeError, match="outside the cell"):
        fam.residual(v, f, 5.56, A)


def test_bratu_fold_in_T_is_second_order_in_the_cells():
    """The Bratu fold in T: −u'' = λ eᵘ on [0, T] is, with x = T s, −u_ss = λT² eᵘ on [0, 1], so with λ
    fixed the fold is at λ T*² = λ₁*, T* = √(λ₁*/λ) = 5.9277573 for λ = 0.1, T* ≈ 6 windows.

    The discrete fold moves by the P1 error of the energy, Σ over the cells of ℓ³/12 ∫ u''² / ℓ: the
    mean of ℓ² over x.  On the shift-closed mesh of T the cells alternate δ and h − δ, δ = T − ⌊T/h⌋ h,
    so that mean is h_eff² = (δ³ + (h − δ)³)/h (h² when δ → 0, h²/4 at δ = h/2), and the offset is
    C h_eff² with the C of a uniform mesh: from the λ-fold on [0, 1], λ_h* − λ₁* = 2.9 h² (the offset
    tests/test_continuation.py measures), scaled (spacing h/T, λ T² = λ₁* + 2.9 (h/T)²):
    T_h* − T* = 2.9 h²/(2 λ₁* T*) = 0.0696 h².  Each branch starts at T = 5.6, a cell boundary of every
    mesh (merged nodes), climbs to the fold and comes back down to 5.6 on the upper branch: Morse
    index 0 then 1, through some 10–25 cells each way.
    """
    C_model = 2.9 / (2 * LAM1 * T_STAR)
    errors, heff2, hs = [], [], []
    for per_turn in (10, 20, 40):
        dom = bratu_T(per_turn)
        res = follow_branch(dom, 5.6, 5.6, 6.2, np.zeros(dom(5.6).mesh.n), direction=+1,
                            options=ContinuationOptions(ds=0.1))
        (br,) = res.branches
        assert [s.type for s in res.special_points] == ["fold"]
        fold = res.folds[0]
        assert fold.error <= res.options.locate_tol and fold.symmetry == "symmetric"
        assert all(p.certified for p in br.points) and not res.events
        assert all(p.B.min() > 0 and p.n_active == 0 for p in br.points)
        k = fold.point
        assert np.all(br.morse_index[:k] == 0) and np.all(br.morse_index[k + 1:] == 1)
        assert br.stable[:k].all() and not br.stable[k + 1:].any()
        assert br.param[0] == 5.6 and br.param[-1] == 5.6 and br.ends[1] == "reached λ = 5.6"
        assert br.points[0].u.max() < br.points[-1].u.max()
        # each point on its own mesh: that of its T
        for p in br.points:
            assert p.mesh.T == p.param and p.u.size == make_mesh(p.param, per_turn).n
        cells = {math.floor(p.param / dom.h) for p in br.points}
        assert len(cells) >= (6.2 - 5.6) / 2 / dom.h - 1
        h = dom.h
        delta = fold.param - math.floor(fold.param / h) * h
        assert CELL_EDGE * h < delta < h - CELL_EDGE * h                   # inside a cell
        errors.append(fold.param - T_STAR)
        heff2.append((delta ** 3 + (h - delta) ** 3) / h)
        hs.append(h)
    e, he2, h = np.array(errors), np.array(heff2), np.array(hs)
    assert np.all(e > 0) and np.all(e <= 0.075 * h ** 2)
    C = e / he2
    assert np.all(np.abs(C / C_model - 1) < 0.03), C / C_model      # measured: 0.9852 on all three
    assert np.ptp(C) <= 1e-3 * C.mean(), C                              # one constant: the model's shape
    order = np.log(e[:-1] / e[1:]) / np.log(np.sqrt(he2[:-1] / he2[1:]))
    assert np.all(np.abs(order - 2) < 0.01), order                     # measured: 1.9999, 2.0000


def test_the_simple_model_in_T_contact_onset_events_and_independent_solves():
    """The simple model (a = ½, b = (u + 1)²/2, u = 1 at both ends) from T = 2.5 to 3.5.

    Unconstrained, u = −1 + 2 cosh(x − T/2)/cosh(T/2), and the centred window's B = −1 + 4 sinh(½)/
    cosh(T/2) vanishes at T_c = 2 arccosh(4 sinh ½) = 2.7287: contact sets in there.  The discrete
    onset is where the smallest B of the discrete unconstrained solution (on the mesh of T) reaches
    0, found here by bisection on independent solves; the event must be that T to its location
    tolerance, and T_c to O(h²).  The problem is convex, so every point is the unique minimizer:
    rodopt.solve at the same T has the same energy (IPOPT to its barrier error), T never turns back,
    and the contact is mirror symmetric.
    """
    dom = DomainFamily(Problem(make_model("simple"), make_mesh(2.5, 20), 1.0, 1.0))
    h = dom.h
    res = follow_branch(dom, 2.5, 2.5, 3.5, direction=+1, options=ContinuationOptions(ds=0.1))
    (br,) = res.branches
    assert br.ends[1] == "reached λ = 3.5" and not res.folds and not res.bifurcations
    assert all(p.certified and p.stable for p in br.points)
    assert np.all(np.diff(br.param) > 0)
    onset = res.events[0]
    # a window and its mirror image close
    assert onset.event.opened == () and len(onset.event.closed_windows) == 2 == len(onset.windows)
    (k, x), (k2, x2) = onset.event.closed
    assert x + x2 + dom.window == pytest.approx(onset.param, abs=1e-9)

    def min_B(T):
        p = dom(T)
        u = rodopt.solve(p.unconstrained()).u
        return window_integrals(p.mesh.x, u, p.windows).min()

    T_on = brentq(min_B, 2.6, 2.9, xtol=1e-13)
    assert onset.param == pytest.approx(T_on, abs=1e-9) and onset.error <= res.options.locate_tol
    T_c = 2 * math.acosh(4 * math.sinh(0.5))
    assert 0 < onset.param - T_c < 0.5 * h ** 2
    assert all(p.n_active == 0 for p in br.points if p.param < onset.param - 1e-9)
    assert all(p.n_active > 0 for p in br.points if p.param > onset.param + 1e-9)
    for e in res.events:
        assert e.error <= max(res.options.locate_tol, 3 * CELL_EDGE * h)
    for p in br.points[::max(1, len(br.points) // 6)] + [br.points[-1]]:
        ref = rodopt.solve(dom(p.param))
        assert ref.success and p.energy == pytest.approx(ref.energy, rel=1e-7)
        assert np.abs(p.u - ref.u).max() < 1e-5
        s = np.sort(p.mesh.x[p.windows[p.active, 0]])
        assert np.allclose(s, np.sort(p.param - 1.0 - s), atol=1e-9)


def test_a_start_inside_a_cell_followed_both_ways_is_continuous_across_the_boundaries():
    """From T = 5.8123 (inside a cell) both ways: one branch, its halves meeting at the start, every
    point within the cell it belongs to, F_h continuous along it (across the cell boundaries too: the
    carried point is the same solution, CELL_EDGE h further), and the same fold as from 5.6."""
    dom = bratu_T(20, 5.8123)
    res = follow_branch(dom, 5.8123, 5.75, 6.0, direction=0, options=ContinuationOptions(ds=0.1))
    (br,) = res.branches
    T, F = br.param, br.energy
    start = int(np.argmin(np.abs(br.s)))
    assert T[start] == 5.8123 and br.ends == ("reached λ = 5.75", "reached λ = 5.75")
    assert np.all(np.diff(T[:start]) > 0)                    # the lower half, followed backwards
    assert np.max(np.abs(np.diff(F)) / np.maximum(np.abs(np.diff(T)), 1e-12)) < 2.0     # |dF/dT| bounded
    h = dom.h
    for p in br.points:
        d = p.param - math.floor(p.param / h) * h
        assert min(d, h - d) >= 0.25 * CELL_EDGE * h or p.kind == "end"
    ref = follow_branch(bratu_T(20), 5.6, 5.6, 6.2, np.zeros(dom(5.6).mesh.n), direction=+1,
                        options=ContinuationOptions(ds=0.1))
    assert res.folds[0].param == pytest.approx(ref.folds[0].param, abs=1e-8)


BRATU_T = """model: {name: custom, params: {lam: 0.1}, a: "1", b: "-2*lam*exp(u)"}
domain: {T: 5.6, u_left: 0, u_right: 0}
constraint: {window: 1}
mesh: {per_turn: 20}
"""


def test_rodopt_continue_in_domain_T_writes_the_branch_and_the_fold(tmp_path, capsys):
    """``rodopt continue CONFIG --param domain.T``: exit 0, branches.csv with param = T, the fold in
    special_points.json, Morse index 0 → 1 across it; the point files are solutions on the mesh of
    their own T (``rodopt check`` takes them); the Python API gives the same branch."""
    cfg = tmp_path / "bratu.yaml"
    cfg.write_text(BRATU_T)
    out = tmp_path / "out"
    assert main(["continue", str(cfg), "--param", "domain.T", "--from", "5.6", "--to", "6.2", "--out", str(out),
                 "--max-branches", "1"]) == 0
    rows = read_branches(out)
    (sp,) = read_special_points(out)
    assert sp["type"] == "fold" and sp["error"] <= sp["tolerance"]
    assert 0 < sp["param"] - T_STAR < 0.075 * 0.05 ** 2
    k = sp["point"]
    assert rows[k]["kind"] == "fold" and rows[0]["param"] == rows[-1]["param"] == 5.6
    assert all(r["morse_index"] == 0 and r["stable"] for r in rows[:k])
    assert all(r["morse_index"] == 1 and not r["stable"] for r in rows[k + 1:])
    assert max(r["param"] for r in rows) == pytest.approx(sp["param"], abs=1e-9)
    for r in (rows[1], rows[k], rows[-2]):
        sol = rodopt.load(out / r["file"])
        assert sol.config["domain"]["T"] == r["param"] and sol.x[-1] == r["param"]
        assert np.array_equal(sol.x, make_mesh(r["param"], 20).x) and sol.energy == r["energy"]
    capsys.readouterr()
    assert main(["check", str(out / rows[k]["file"])]) == 0
    run = rodopt.continue_branch(rodopt.config.Config.from_yaml(cfg), "domain.T", 5.6, 6.2, max_branches=1)
    assert run.special_points[0]["param"] == pytest.approx(sp["param"], abs=1e-12)
    assert [r["param"] for r in run.rows] == pytest.approx([r["param"] for r in rows], abs=1e-12)


@pytest.mark.parametrize("args, words", [
    (["--from", "0.01", "--to", "6"], ["--from/--to", "domain.T", "h = 0.05", "0.01"]),
    (["--from", "5.6", "--to", "-1"], ["domain.T", "-1", "--to"]),
    (["--from", "5.6", "--to", "5.6"], ["--from/--to", "empty"]),
])
def test_bad_ranges_in_domain_T_exit_2_naming_the_key_and_value(tmp_path, capsys, args, words):
    cfg = tmp_path / "b.yaml"
    cfg.write_text(BRATU_T)
    out = tmp_path / "never"
    assert main(["continue", str(cfg), "--param", "domain.T", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err
    assert "Traceback" not in err and not out.exists()


def test_parameter_family_T_is_a_domain_family():
    p = Problem(make_model("simple"), make_mesh(3.0, 20))
    fam = parameter_family(p, "T")
    assert isinstance(fam, DomainFamily)
    assert fam(3.02).mesh.n == 122 and fam(3.0).mesh.n == 61 and fam(3.02).model is p.model


def test_an_interrupted_run_in_domain_T_resumes_to_the_same_files(tmp_path):
    """Ctrl-C in the middle of a branch in T (the points stored in progress/ each know their cell of
    the mesh), the same command again: the files of a run never interrupted, fewer points solved."""
    from resume_helpers import interrupted_after, same_run as _same_run, solves
    cfg = tmp_path / "bratu.yaml"
    cfg.write_text(BRATU_T)
    args = ["continue", str(cfg), "--param", "domain.T", "--from", "5.6", "--to", "6.2", "--max-branches", "1"]
    ref, out = tmp_path / "ref", tmp_path / "out"
    with solves() as full:
        assert main([*args, "--out", str(ref)]) == 0
    with interrupted_after(15):
        assert main([*args, "--out", str(out)]) == 130
    assert (out / "progress").is_dir() and not (out / "branches.csv").exists()
    with solves() as rest:
        assert main([*args, "--out", str(out)]) == 0
    _same_run(out, ref)
    assert rest[0] < full[0]


def test_equality_windows_are_refused_in_T(tmp_path, capsys):
    """At each cell boundary two windows come together; as equalities their multipliers would grow
    without bound (the branch has no finite length across a boundary): refused, naming the key."""
    with pytest.raises(ValueError, match="equality windows"):
        DomainFamily(Problem(make_model("simple"), make_mesh(3.0, 20), constraints=(rodopt.Windows("="),)))
    cfg = tmp_path / "eq.yaml"
    cfg.write_text("model: {name: simple}\ndomain: {T: 3}\nconstraint: {kind: '='}\nmesh: {per_turn: 20}\n")
    assert main(["continue", str(cfg), "--param", "domain.T", "--from", "3", "--to", "4",
                 "--out", str(tmp_path / "never")]) == 2
    err = capsys.readouterr().err
    assert "constraint.kind" in err and "domain.T" in err and "'='" in err and not (tmp_path / "never").exists()


def _dw_hessian(T: float, alpha: float, per_turn: int) -> np.ndarray:
    """The Hessian of F_h at u ≡ 0 for a = 1, b = α(1 − u²)² on the mesh of T, by hand: each cell of
    length ℓ adds 2/ℓ [[1, −1], [−1, 1]] (∫ u'² with u linear) and b''(0) ℓ/6 [[2, 1], [1, 2]] (two-point
    Gauss is exact for the quadratic b''(0) u²/2), b''(0) = −4α; the free nodes' block."""
    x = make_mesh(T, per_turn).x
    n = x.size
    H = np.zeros((n, n))
    for k, ell in enumerate(np.diff(x)):
        H[k:k + 2, k:k + 2] += 2 / ell * np.array([[1, -1], [-1, 1]]) - 4 * alpha * ell / 6 * np.array([[2, 1], [1, 2]])
    return H[1:-1, 1:-1]


def test_double_well_bifurcations_in_T_and_branch_switching():
    """a = 1, b = α(1 − u²)², u = 0 at both ends, no windows, α = 5: u ≡ 0 for every T, and its
    second variation ∫ 2v'² − 4αv² on sin(kπx/T) is 2(kπ/T)² − 4α: branches bifurcate at
    T_k = kπ/√(2α) (0.99346, 1.98692), in the class of sin(kπx/T) under x → T − x (symmetric for odd
    k).  On the mesh of each T the threshold is where the k-th eigenvalue of the Hessian built by
    hand from the cells (:func:`_dw_hessian`) crosses 0 — continuous in T across the cells, found by
    bisection — and T_k to O(h²).  The switched branches start there; the first is the minimizer."""
    alpha, per_turn = 5.0, 20
    dom = DomainFamily(Problem(make_model("double-well", {"alpha": alpha}), make_mesh(0.6, per_turn), 0.0, 0.0,
                               constraints=()))
    res = follow_branch(dom, 0.6, 0.6, 2.3, np.zeros(dom(0.6).mesh.n), direction=+1, max_branches=3,
                        options=ContinuationOptions(ds=0.1))
    bif = res.bifurcations
    assert [b.branch for b in bif] == [0, 0] and [b.symmetry for b in bif] == ["symmetric", "antisymmetric"]
    h = dom.h
    for k, b in zip((1, 2), bif):
        T_kh = brentq(lambda T: np.linalg.eigvalsh(_dw_hessian(T, alpha, per_turn))[k - 1], 0.7 * k, 1.2 * k,
                      xtol=1e-13)
        assert b.param == pytest.approx(T_kh, abs=1e-8) and b.error <= res.options.locate_tol
        assert 0 < b.param - k * math.pi / math.sqrt(2 * alpha) < 0.5 * h ** 2
    trivial, first, second = res.branches
    assert all(np.abs(p.u).max() < 1e-12 for p in trivial.points) and trivial.morse_index[-1] == 2
    assert first.origin == 0 and second.origin == 1
    assert all(p.morse_index == 0 for p in first.points if p.kind != "bifurcation")
    assert all(p.morse_index == 1 for p in second.points if p.kind != "bifurcation")
    end = lambda br: min((p for p in br.points if p.param == pytest.approx(2.3)), key=lambda p: p.energy)
    assert end(first).energy < end(second).energy < end(trivial).energy


def test_a_non_regular_event_in_T_is_passed_by_a_natural_parameter_step():
    """The simple model at 20 per turn in its contact-interval regime: near T = 5.36 a dozen windows
    (pairs about to merge at a cell boundary, and their mirror images)
    close together and no active set lets every one go the right way — the branch used to end
    there.  Away from a fold T parametrizes the branch, so a step in T itself crosses it; the
    problem is convex, so the branch is the minimizer and every point, the ones past the events
    included, is rodopt.solve's at the same T (IPOPT to its barrier error)."""
    dom = DomainFamily(Problem(make_model("simple"), make_mesh(5.3, 20), 1.0, 1.0))
    res = follow_branch(dom, 5.3, 5.3, 5.42, direction=+1, options=ContinuationOptions(ds=0.1))
    (br,) = res.branches
    assert br.ends[1] == "reached λ = 5.42"
    passed = [e for e in res.events if e.passage == "natural"]
    assert len(passed) >= 1
    for e in passed:
        lo, hi = e.bracket
        assert 0 < hi - lo == pytest.approx(e.error) and hi == pytest.approx(e.param)
        assert e.event.passage == "natural" == e.to_dict()["passage"] and e.event.bracket == e.bracket
        assert e.event.kind in ("non-regular", "convex") and e.event.jump_energy is None
        assert e.detail == e.event.words()
    assert all(p.certified and p.stable for p in br.points) and np.all(np.diff(br.param) > 0)
    after = [br.points[e.point] for e in passed]
    for p in after + br.points[::max(1, len(br.points) // 4)] + [br.points[-1]]:
        ref = rodopt.solve(dom(p.param))
        assert ref.success and p.energy == pytest.approx(ref.energy, rel=1e-7)


#: The rod (r = 2, α = ½) in T at 50 per turn, from its coil at T = 3.  At this mesh its branch is
#: a sequence of smooth pieces joined at contact events a few 1e-3 apart in T (atoms crossing
#: nodes); which windows change first at such an event, whether a second active set is admissible
#: there (a fork) and where a piece ends in a corner depend on rounding: two machines with the same
#: code and package versions took different paths.  The two tests below assert what holds on every
#: path.
ROD_T = (3.0, 3.102, 50)


@pytest.fixture(scope="module")
def rod_in_T():
    T0, T1, n = ROD_T
    rod = Problem(make_model("rod", {"r": 2.0, "alpha": 0.5}), make_mesh(T0, n))
    return follow_branch(DomainFamily(rod), T0, T0, T1, rodopt.solve(rod), direction=+1)


@pytest.mark.slow                   # 4-6 s each: CI runs them with -m slow
def test_every_contact_event_and_fork_of_the_rod_in_T_is_a_change_at_windows_at_zero_and_a_convex_problem_has_none(
        rod_in_T):
    """Whatever path rounding takes: every point of the rod's branch is a certified KKT point whose
    energy an independent solve from it reproduces; at every event the windows that change (and
    those of any other admissible set reported as a fork) have B = 0 at the located point, the
    opening ones with no force left; the events are ordered along the branch; the branch reaches
    its end or stops at a non-regular event, and says which.  A convex problem's active set is
    unique, so the simple model's events never report a fork."""
    res = rod_in_T
    (br,) = res.branches
    assert all(p.certified for p in br.points)
    assert np.all(np.diff(br.param) > 0)
    end = br.ends[1]
    assert end == f"reached λ = {ROD_T[1]:g}" or end.startswith("a non-regular contact event at λ = "), end
    T0, T1, n = ROD_T
    for p in br.points[:: max(1, len(br.points) // 6)] + [br.points[-1]]:
        prob = Problem(make_model("rod", {"r": 2.0, "alpha": 0.5}), make_mesh(p.param, n))
        ref = rodopt.solve(prob, rodopt.Warm(p.u))
        assert ref.success and ref.energy == pytest.approx(p.energy, rel=1e-8, abs=1e-10)
    events = [e for e in res.events if e.type == "event"]
    assert 3 <= len(events) <= 60 and np.all(np.diff([e.param for e in events]) >= 0)
    scale = float(np.abs(br.points[0].force).max())
    for e in events:
        pt = br.points[e.point]
        assert pt.param == pytest.approx(e.param, abs=1e-12) and T0 < e.param <= T1
        ev = e.event
        forks = [k for opened, closed in ev.forks for k, _ in opened + closed]
        changed = list(ev.windows) + forks
        assert changed and np.abs(pt.B[changed]).max() <= 1e-7, e.detail
        opening = [k for k, _ in ev.opened]
        assert np.abs(pt.force[opening]).max(initial=0.0) <= 1e-6 * scale, e.detail
        # the words say what the record holds
        assert ("forks" in e.detail) == bool(ev.forks)
    simple = Problem(make_model("simple"), make_mesh(2.6, 20), 1.0, 1.0)
    res = follow_branch(DomainFamily(simple), 2.6, 2.6, 3.2, rodopt.solve(simple), direction=+1)
    assert res.events and not any(e.event.forks for e in res.events if e.type == "event")


@pytest.mark.slow                   # 4-6 s each: CI runs them with -m slow
def test_max_jump_takes_the_rod_past_where_its_piece_ends_by_recorded_jumps(tmp_path, capsys, rod_in_T):
    """Where the piece followed from T = 3 ends without a continuation, --max-jump steps onto the
    nearby KKT point: an event with passage "jump" whose bracket starts where the plain run
    ended, every point certified, and the run reaches its end.  A negative value is refused
    naming the option, with no result written."""
    cfg = tmp_path / "rod.yaml"
    cfg.write_text("model: {name: rod, params: {r: 2.0, alpha: 0.5}}\ndomain: {T: 3.09}\nmesh: {per_turn: 50}\n")
    assert main(["continue", str(cfg), "--param", "domain.T", "--from", "3.09", "--to", "3.0975",
                 "--max-jump", "-1", "--out", str(tmp_path / "bad")]) == 2
    assert "--max-jump" in capsys.readouterr().err and not (tmp_path / "bad" / "branches.csv").exists()
    T0, T1, n = ROD_T
    out = tmp_path / "jump"
    cfg.write_text(f"model: {{name: rod, params: {{r: 2.0, alpha: 0.5}}}}\ndomain: {{T: {T0}}}\nmesh: {{per_turn: {n}}}\n")
    assert main(["continue", str(cfg), "--param", "domain.T", "--from", str(T0), "--to", str(T1),
                 "--max-jump", "1e-4", "--max-branches", "1", "--out", str(out)]) == 0
    rows = read_branches(out)
    assert max(r["param"] for r in rows) == pytest.approx(T1) and all(r["certified"] for r in rows)
    jumps = [s for s in read_special_points(out) if s.get("passage") == "jump"]
    for s in jumps:
        lo, hi = s["bracket"]
        assert T0 < lo < hi <= s["param"] + 1e-12 < T1 and hi - lo <= 1e-2 and "jump" in s["detail"]
    (plain,) = rod_in_T.branches
    if plain.ends[1].startswith("a non-regular contact event"):
        # the plain run stopped where the first jump starts
        stop = float(re.match(r"a non-regular contact event at λ = ([0-9.]+)", plain.ends[1]).group(1))
        assert jumps and min(s["bracket"][0] for s in jumps) == pytest.approx(stop, abs=1e-6)
    else:
        assert not jumps


def test_a_convex_branch_in_T_never_turns_back_and_goes_on_where_events_crowd():
    """The simple model at 20 per turn from T = 5.7, deep in its contact-interval regime: a
    degenerate event there used to turn the branch back (to its start), and further on the
    events came closer than ds_min.  A convex problem has one KKT point per T, so its branch is
    a graph over T: it goes on, by natural-parameter steps where the rates do not resolve an
    event or the steps stall, and every point is rodopt.solve's."""
    dom = DomainFamily(Problem(make_model("simple"), make_mesh(5.7, 20), 1.0, 1.0))
    res = follow_branch(dom, 5.7, 5.7, 5.72, direction=+1, options=ContinuationOptions(max_steps=2000))
    (br,) = res.branches
    assert br.ends[1] == "reached λ = 5.72" and np.all(np.diff(br.param) >= 0)
    assert any(e.passage == "natural" for e in res.events)
    for p in br.points[::max(1, len(br.points) // 5)] + [br.points[-1]]:
        ref = rodopt.solve(dom(p.param))
        assert ref.success and p.energy == pytest.approx(ref.energy, rel=1e-7)
