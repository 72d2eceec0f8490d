"""Thick rods: the pairwise distance condition between turns (rodopt.thickness).

Small meshes (20–40 per turn); each solve of the rod coil takes well under a second.
"""

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from rodopt import Problem, SolverOptions, Windows, make_mesh, make_model, solve
from rodopt.mesh import primitive
from rodopt.thickness import (THIN_THEOREM_NOT_APPLICABLE, Thickness, ThicknessContinuation, analyze_thickness,
                              band_half_width, closest_partners, gap_bound, group_atoms, helix_closest,
                              helix_min_slope, min_distance, zeta_at)
from rodopt.transcribe import transcribe

ROOT = Path(__file__).resolve().parents[1]
ROD = make_model("rod", {"r": 2.0, "alpha": 0.5})


def coil(d, per_turn=30, model="pairwise", **kw):
    mesh = make_mesh(6.0, per_turn)
    p = Problem(ROD, mesh, constraints=(Windows(), Thickness(d, 2.0, model=model)), bounds=(-3, 3))
    return p, solve(p, ThicknessContinuation(**kw))


@pytest.fixture(scope="module")
def thin30():
    return solve(Problem(ROD, make_mesh(6.0, 30), bounds=(-3, 3)))


@pytest.fixture(scope="module")
def thick30():
    return coil(0.1)


# ---- refused values ------------------------------------------------------------------

@pytest.mark.parametrize("d", [0, 0.0, -0.1, 2, 2.0, 2.5, math.nan, math.inf, -math.inf, True, "0.1", None])
def test_bad_thickness_is_refused_naming_the_key(d):
    with pytest.raises(ValueError, match=r"constraint\.thickness:"):
        Thickness(d)


def test_thicker_than_the_cylinder_is_refused_with_the_reason():
    with pytest.raises(ValueError, match="cylinder's diameter"):
        Thickness(2.0, radius=2.0)


def test_bad_model_is_refused_naming_the_key():
    with pytest.raises(ValueError, match=r"constraint\.thickness_model: must be one of pairwise, parallel"):
        Thickness(0.1, model="tube")


# ---- the rows are exact for piecewise-linear u ------------------------------------------

def test_zeta_between_nodes_is_the_integral_of_the_piecewise_linear_u():
    rng = np.random.default_rng(1)
    mesh = make_mesh(3.3, 20)
    u = rng.normal(size=mesh.n)
    y = rng.uniform(0, mesh.T, 200)
    fine = np.unique(np.concatenate([np.linspace(0, mesh.T, 400001), mesh.x]))
    uf = np.interp(fine, mesh.x, u)
    exact = np.interp(y, fine, primitive(fine, uf))            # trapezoid on 400 000 cells
    assert np.abs(zeta_at(mesh.x, u, primitive(mesh.x, u), y) - exact).max() < 1e-9


def test_transcribed_rows_are_zeta_at_the_partner_minus_zeta_at_the_node():
    rng = np.random.default_rng(2)
    mesh = make_mesh(4.0, 20)
    i = rng.integers(0, 50, 30)
    y = mesh.x[i] + 1 + rng.uniform(-0.01, 0.01, 30)
    con = Thickness(0.1, partners=(i, y))
    p = Problem(ROD, mesh, constraints=(Windows(), con))
    tr = transcribe(p)
    u = 0.3 + rng.normal(scale=0.2, size=mesh.n)
    g = tr.A @ tr.pack(u)
    rows = g[tr.rows["thickness"]]
    zeta = primitive(mesh.x, u)
    ii, yy, t = con.pairs(mesh)
    assert np.allclose(rows, zeta_at(mesh.x, u, zeta, yy) - zeta[ii], rtol=0, atol=1e-13)
    # lower bounds c(t)/2π, c(t) = √(δ² − 4 sin²(πt))
    assert np.allclose(tr.lbg[tr.rows["thickness"]], np.sqrt(0.01 - 4 * np.sin(np.pi * t) ** 2) / (2 * np.pi))


def test_the_band_is_where_the_sine_alone_does_not_separate():
    d = 0.3
    ts = band_half_width(d)
    assert 4 * math.sin(math.pi * ts) ** 2 == pytest.approx(d * d)
    # pairs beyond the band are at least d apart whatever their height difference
    t = np.linspace(ts, 0.5, 100)
    assert np.all(2 * np.abs(np.sin(np.pi * t)) >= d - 1e-15)


# ---- the uniform helix, a known answer ---------------------------------------------------

def test_helix_minimal_pitch_matches_the_tight_helix_literature():
    # Przybyl & Pieranski, Eur. Phys. J. E 4, 445 (2001): at helix radius r = 2D the pitch
    # cannot be made smaller than about 1.003 D
    c = helix_min_slope(0.5)
    assert 2 * math.pi * c / 0.5 == pytest.approx(1.003, abs=5e-4)
    # Maritan et al., Nature 406, 287 (2000): the optimal helix (turn distance equal to twice
    # the curvature radius r(1 + c²)) has pitch/radius 2.512
    from scipy.optimize import brentq
    c = brentq(lambda c: helix_closest(c)[1] - 2 * (1 + c * c), 0.2, 0.45, xtol=1e-14)
    assert 2 * math.pi * c == pytest.approx(2.512, abs=1e-3)


def test_closest_point_of_the_next_turn_is_short_of_a_whole_turn():
    c = 0.1
    s, D = helix_closest(c)
    assert s < 1 and math.sin(2 * math.pi * (1 - s)) == pytest.approx(2 * math.pi * c * c * s, rel=1e-12)
    grid = np.linspace(0.9, 1.1, 200001)
    brute = np.sqrt(4 * np.sin(np.pi * grid) ** 2 + (2 * np.pi * c * grid) ** 2)
    assert D == pytest.approx(brute.min(), rel=1e-9) and s == pytest.approx(grid[np.argmin(brute)], abs=2e-6)


@pytest.mark.parametrize("d", [0.05, 0.3, 1.0])
def test_the_constraint_reproduces_the_helix(d):
    c = helix_min_slope(d)
    s, _ = helix_closest(c)
    mesh = make_mesh(4.0, 25)
    th = Thickness(d)
    tol = 1e-12
    assert th.violation(mesh, np.full(mesh.n, c * (1 + 1e-7))) == 0.0
    assert th.violation(mesh, np.full(mesh.n, c)) <= tol
    assert th.violation(mesh, np.full(mesh.n, c * (1 - 1e-6))) > 1e3 * tol
    i, y, _ = closest_partners(mesh.x, np.full(mesh.n, c), d)
    inside = y < mesh.T - 1e-9                                 # bands cut by the end of the rod aside
    assert np.allclose((y - mesh.x[i])[inside], s, atol=1e-8)  # the partner is the helix's closest point
    assert min_distance(mesh.x, np.full(mesh.n, c), d)["min_distance"] == pytest.approx(d, rel=1e-9)
    # a stiff rod that would rather have u small, with ends at the tight pitch: the tight helix,
    # up to what the ends of the band change (measured: 0.6–2e-4 c)
    p = Problem(make_model("custom", {}, a="10", b="u"), mesh, u_left=c, u_right=c, constraints=(Windows(), th))
    sol = solve(p, ThicknessContinuation())
    assert sol.success
    assert np.abs(sol.u - c).max() <= 1e-3 * c
    assert sol.constraints["thickness"]["min_distance"] == pytest.approx(d, abs=1e-6)


def test_the_parallel_approximation_agrees_for_parallel_turns():
    # for u ≡ c the parallel-strand gap 2πB ≥ δ√(1 + c²) and the pairwise condition give the
    # same least slope up to O(δ⁵): the helix's chord against the unrolled strand distance
    for d, agree in ((0.1, 1e-11), (0.3, 1e-8), (1.0, 1e-4)):
        flat = d / math.sqrt(4 * math.pi ** 2 - d * d)
        assert abs(flat - helix_min_slope(d)) <= agree * d
    mesh = make_mesh(4.0, 25)
    c = helix_min_slope(0.3)
    par = Thickness(0.3, model="parallel")
    assert par.violation(mesh, np.full(mesh.n, c * (1 + 1e-6))) == 0.0
    assert par.violation(mesh, np.full(mesh.n, c * (1 - 1e-6))) > 0.0


def test_pairwise_and_parallel_coils_differ_by_order_d4():
    dF = {}
    for d in (0.1, 0.3):
        _, a = coil(d)
        _, b = coil(d, model="parallel")
        assert a.success and b.success
        dF[d] = b.energy - a.energy
    assert 0 < dF[0.1] < 1e-6 and 0 < dF[0.3] < 2e-5
    assert math.log(dF[0.3] / dF[0.1]) / math.log(3) == pytest.approx(4, abs=0.6)


# ---- a solve of the coil ------------------------------------------------------------------

def test_the_issue_s_python_form_solves_and_reports(thick30, thin30):
    p, s = thick30
    assert s.success and s.method == "thickness-continuation"
    rep = s.constraints["thickness"]
    assert rep["d"] == 0.1 and rep["diameter"] == pytest.approx(0.2) and rep["pairing"] == "closest"
    assert s.energy - thin30.energy == pytest.approx(0.0404, abs=1e-3)
    assert np.abs(s.u).max() <= 1 + 1e-9                     # the coil, not an escape
    n = np.array([c["direction"] for c in rep["contacts"]])
    assert np.allclose(np.linalg.norm(n, axis=1), 1)
    assert sum(rep["weight_per_turn"]) == pytest.approx(rep["total_weight"])
    assert sum(rep["force_per_turn"]) == pytest.approx(rep["total_force"])
    assert rep["continuation"][0]["d"] == 0 and rep["continuation"][-1]["max_violation"] <= 1e-9


def test_feasibility_recomputed_independently_by_brute_force(thick30):
    p, s = thick30
    x, u = p.mesh.x, s.u
    # ζ on a grid 40× finer than the mesh by the trapezoid rule on the interpolated u, and every
    # pair of grid points at least half a turn apart: nothing from rodopt.thickness is used
    xf = np.unique(np.concatenate([np.linspace(0, p.mesh.T, 40 * 6 * 30 + 1), x]))
    zf = np.concatenate([[0.0], np.cumsum(np.diff(xf) * 0.5 * (np.interp(xf[1:], x, u) + np.interp(xf[:-1], x, u)))])
    best = np.inf
    for k in range(1, xf.size):
        s_ = xf[k:] - xf[:-k]
        if s_.min() > p.mesh.T:
            break
        sel = s_ >= 0.5
        if sel.any():
            D = np.sqrt(4 * np.sin(np.pi * s_[sel]) ** 2 + (2 * np.pi * (zf[k:] - zf[:-k])[sel]) ** 2)
            best = min(best, D.min())
    rep = s.constraints["thickness"]
    # the grid misses the minimum by O(grid²); between nodes the condition is not imposed and
    # dips by what a thin window dips there (7e-5 at 30 per turn, measured)
    assert best >= 0.1 - 1e-4
    assert rep["min_distance"] == pytest.approx(best, abs=2e-6)
    assert rep["min_distance_at_nodes"] >= 0.1 - 1e-9
    assert rep["min_distance_per_turn_apart"]["2"] > rep["min_distance_per_turn_apart"]["1"]


def test_between_nodes_the_deficit_is_the_thin_windows_own(thick30, thin30):
    p, s = thick30
    xs = np.linspace(0, p.mesh.T - 1, 60001)
    z = thin30.zeta
    dip = -2 * np.pi * (zeta_at(p.mesh.x, thin30.u, z, xs + 1) - zeta_at(p.mesh.x, thin30.u, z, xs)).min()
    deficit = s.constraints["thickness"]["distance_deficit"]
    assert 0 < deficit <= 2 * dip


def test_total_force_is_the_derivative_of_the_energy_in_d(thick30):
    _, s = thick30
    lo, hi = coil(0.099)[1], coil(0.101)[1]
    fd = (hi.energy - lo.energy) / 0.002
    assert s.constraints["thickness"]["total_force"] == pytest.approx(fd, rel=2e-3)


def test_thin_limit_energy_atoms_and_forces(thin30):
    mesh = make_mesh(6.0, 30)
    ub = 0.5 * (thin30.u[mesh.pairs[:, 0]] + thin30.u[mesh.pairs[:, 1]])
    slope0 = float(np.sum(thin30.force * np.sqrt(1 + ub ** 2)) / (2 * np.pi))
    f = thin30.force
    thin_atoms = np.array([a["x"] for a in group_atoms(thin30.window_start, thin30.window_end, f, f, mesh.h)[0]])
    assert thin_atoms.size == 10
    rows = []
    for d in (0.004, 0.008):
        p, s = coil(d)
        rep = s.constraints["thickness"]
        rows.append((d, s.energy - thin30.energy, rep))
        assert len(rep["atoms"]) == 10
        xa = np.array([a["x"] for a in rep["atoms"]])
        assert np.abs(xa - thin_atoms).max() <= 0.1 * mesh.h
        assert rep["total_weight"] == pytest.approx(thin30.force.sum(), rel=20 * d)
    (d1, f1, _), (d2, f2, _) = rows
    assert f1 / d1 == pytest.approx(slope0, rel=2e-3)
    # F − F_thin − slope0·d is of second order in d
    assert math.log((f2 - slope0 * d2) / (f1 - slope0 * d1)) / math.log(2) == pytest.approx(2, abs=0.2)


def test_analysis_says_the_thin_theorem_does_not_apply_and_measures_instead(thick30):
    p, s = thick30
    an = analyze_thickness(p, s)
    assert an["thin_theorem"] == {"applicable": False, "reason": THIN_THEOREM_NOT_APPLICABLE}
    assert "constraint.thickness" in THIN_THEOREM_NOT_APPLICABLE
    assert an["feasible"] and an["atom_count"] == 10 and an["spread_fraction"] < 0.02
    # the turns touch from the first atom to the last (at 30 per turn a few nodes between
    # X_0 and Y_0 stand off by 2e-5, more than the contact gap)
    cs = an["contact_intervals"]
    assert 0.35 < cs[0][0] < 0.45 and 4.55 < cs[-1][1] < 4.65
    assert an["local_condition"] < 0.1
    at = an["atom_test"]
    assert at["status"] == "Solve_Succeeded" and at["rows"] >= 10 and abs(at["energy_change"]) < 1e-6


def test_band_pairing_reports_its_error_and_the_closest_pairing_has_none():
    p, s = coil(0.3, per_turn=20, pairing="band")
    rep = s.constraints["thickness"]
    assert rep["pairing"] == "band"
    miss = 0.3 - rep["min_distance_at_nodes"]                 # the band misses the closest points
    assert 1e-6 < miss <= gap_bound(0.3, 1 / 20)
    assert not s.success and s.result.value == "feasibility_check_failed"
    p, s = coil(0.3, per_turn=20)
    assert s.success and s.constraints["thickness"]["min_distance_at_nodes"] >= 0.3 - 1e-9


# ---- the shipped configuration -------------------------------------------------------------

#: measured with the closest pairing, tol 1e-10 (casadi 3.8.2): F_thin + 0.04037
THICK_ROD_ENERGY = -1.30144991555


def _thick_setup(path):
    """The thick-rod configuration as a problem and a method, with or without the config wiring."""
    from rodopt import Config, ConfigError, build
    try:
        cfg = Config.from_yaml(path)
        setup = build(cfg)
        if setup.problem.constraint("thickness") is not None:
            return setup.problem, setup.method, setup.options
    except (ConfigError, ValueError):
        pass
    # not wired yet: read what the file says and build the problem here
    data = yaml.safe_load(Path(path).read_text())
    assert set(data) == {"model", "domain", "mesh", "constraint", "solver"}
    assert set(data["constraint"]) == {"thickness", "thickness_model"} and set(data["solver"]) == {"bounds"}
    m = data["model"]
    model = make_model(m["name"], m["params"])
    mesh = make_mesh(float(data["domain"]["T"]), int(data["mesh"]["per_turn"]))
    con = Thickness(data["constraint"]["thickness"], float(m["params"].get("r", 1.0)),
                    model=data["constraint"]["thickness_model"])
    p = Problem(model, mesh, constraints=(Windows(), con), bounds=tuple(float(b) for b in data["solver"]["bounds"]))
    return p, ThicknessContinuation(), SolverOptions()


def test_thick_rod_config_solves_to_its_pinned_energy():
    p, method, options = _thick_setup(ROOT / "configs" / "thick-rod.yaml")
    s = solve(p, method, options)
    assert s.success, (s.status, s.message)
    assert s.energy == pytest.approx(THICK_ROD_ENERGY, abs=1e-8)
    rep = s.constraints["thickness"]
    assert rep["d"] == 0.1 and rep["radius"] == 2.0 and rep["model"] == "pairwise"
    assert rep["min_distance"] >= 0.1 - 1e-6 and len(rep["atoms"]) == 10
    assert rep["pitch"] == pytest.approx(0.1, rel=1e-3)


@pytest.mark.parametrize("d", ["0", "-0.1", "2", "2.5", "true", ".nan"])
def test_bad_thickness_in_a_config_exits_2_naming_the_key(tmp_path, capsys, d):
    from rodopt.cli import main
    cfg = tmp_path / "c.yaml"
    cfg.write_text("model: {name: rod, params: {r: 2.0, alpha: 0.5}}\ndomain: {T: 3}\nmesh: {per_turn: 20}\n")
    out = tmp_path / "o"
    assert main(["solve", str(cfg), "--set", f"constraint.thickness={d}", "--out", str(out)]) == 2
    assert "constraint.thickness" in capsys.readouterr().err
    assert not out.exists()


# ---- the contact forces of a thick rod: pairs x ↔ y, in the outputs, the printout, the figures ----

def _centre_line(x, u, pts, r=1.0):
    """X(s)/r at the points s, with ζ integrated here from the nodal u (trapezoid of the linear
    interpolant up to s: exact for piecewise-linear u); nothing from rodopt.thickness."""
    z = np.concatenate([[0.0], np.cumsum(np.diff(x) * 0.5 * (u[1:] + u[:-1]))])
    pts = np.asarray(pts, float)
    j = np.clip(np.searchsorted(x, pts, side="right") - 1, 0, x.size - 2)
    zp = z[j] + (pts - x[j]) * 0.5 * (u[j] + np.interp(pts, x, u))
    return r * np.stack([np.cos(2 * np.pi * pts), np.sin(2 * np.pi * pts), 2 * np.pi * zp], -1)


def test_pair_directions_and_distances_recomputed_independently(thick30):
    p, s = thick30
    an = analyze_thickness(p, s, test_atoms=False)
    c = an["contacts"]
    assert an["contact_count"] == len(c) > an["atom_count"] == 10
    x, y = np.array([q["x"] for q in c]), np.array([q["y"] for q in c])
    w = np.array([q["weight"] for q in c])
    v = _centre_line(p.mesh.x, s.u, y) - _centre_line(p.mesh.x, s.u, x)
    D = np.linalg.norm(v, axis=1)
    n = np.array([q["direction"] for q in c])
    assert np.allclose(n, v / D[:, None], rtol=0, atol=1e-9)        # unit vectors along X(y) − X(x)
    assert np.allclose([q["distance"] for q in c], D, rtol=0, atol=1e-12)
    # every pair is at distance d: the heavy ones exactly (active rows), the light ones off by
    # what complementarity lets an interior point leave (w (D − d) ≈ μ)
    assert D.min() >= 0.1 - 1e-9
    assert np.abs(D - 0.1)[w >= 1e-2 * w.max()].max() <= 1e-6
    assert (w * (D - 0.1)).max() <= 1e-9
    # the partner is on the next turn, within the band t* of a whole turn, and pushed upwards
    assert np.abs(y - x - 1).max() <= band_half_width(0.1) and n[:, 2].min() > 0.99
    for a in an["atoms"]:
        assert np.linalg.norm(a["direction"]) == pytest.approx(1, abs=1e-12) and a["direction"][2] > 0.99
        # between nodes the distance dips by the discretization error only
        assert an["min_distance"] - 1e-12 <= a["distance"] <= 0.1 + 1e-6
        assert a["rows"] >= 1 and 0 < a["y"] - a["x"] - 1 + band_half_width(0.1)


def test_pair_forces_balance_the_elastic_forces(thick30):
    # the KKT stationarity of the reduced problem in nodal u: dE/du_k = Σ_p w_p ∂(ζ(y_p) − ζ(x_p))/∂u_k,
    # and ∂ζ(y)/∂u_k is the integral of the hat function φ_k over [0, y]
    from rodopt.transcribe import cell_derivatives
    p, s = thick30
    x, u = p.mesh.x, s.u
    cell = cell_derivatives(ROD)
    grad = np.zeros(x.size)
    for k in range(x.size - 1):
        g = np.array(cell(u[k], u[k + 1], x[k + 1] - x[k])[1]).ravel()
        grad[k:k + 2] += g

    def hats(a, b):
        out = np.zeros(x.size)
        for j in range(x.size - 1):
            lo, hi = max(a, x[j]), min(b, x[j + 1])
            if hi > lo:
                h = x[j + 1] - x[j]
                ta, tb = (lo - x[j]) / h, (hi - x[j]) / h
                out[j + 1] += h * (tb ** 2 - ta ** 2) / 2
                out[j] += h * (tb - ta) - h * (tb ** 2 - ta ** 2) / 2
        return out

    rep = s.constraints["thickness"]
    load = sum(q["weight"] * hats(q["x"], q["y"]) for q in rep["contacts"])
    res = np.abs(grad - load)[1:-1]                 # the ends are fixed
    # the rows lighter than the contacts (the tail) each move a node by at most weight · h
    bound = p.mesh.h * rep["tail_weight"] + 1e-8
    assert res.max() <= bound
    assert np.abs(grad[1:-1]).max() > 100 * bound    # the forces carry the elastic load, not nothing
    heaviest = max(rep["atoms"], key=lambda a: a["weight"])
    without = sum(q["weight"] * hats(q["x"], q["y"]) for q in rep["contacts"]
                  if abs(q["x"] - heaviest["x"]) > 3 * p.mesh.h)
    assert np.abs(grad - without)[1:-1].max() > 10 * bound


def test_force_per_turn_is_the_rows_forces_along_the_distance(thick30):
    p, s = thick30
    an = analyze_thickness(p, s, test_atoms=False)
    c = an["contacts"]
    x, y, w = (np.array([q[k] for q in c]) for k in ("x", "y", "weight"))
    t = y - x - 1
    F = w * 0.1 / (2 * np.pi * np.sqrt(0.01 - 4 * np.sin(np.pi * t) ** 2))     # F_p = w_p δ / (2π c(t))
    assert np.allclose([q["force"] for q in c], F, rtol=1e-12, atol=0)
    turn = np.floor(x).astype(int)
    assert np.allclose(an["force_per_turn"], np.bincount(turn, F, minlength=6), rtol=1e-12, atol=1e-15)
    assert np.allclose(an["weight_per_turn"], np.bincount(turn, w, minlength=6), rtol=1e-12, atol=1e-15)
    assert sum(an["force_per_turn"]) == pytest.approx(an["total_force"], rel=1e-12)
    assert sum(a["force"] for a in an["atoms"]) <= an["total_force"] * (1 + 1e-12)
    # even over the contact interval, nothing on the last turn (it touches none after it)
    ft = np.array(an["force_per_turn"])
    assert np.ptp(ft[:5]) <= 2e-3 * ft[:5].mean() and ft[5] == 0


def test_pair_load_is_the_weight_of_the_pairs_covering_each_point():
    from rodopt.thickness import pair_load
    rng = np.random.default_rng(4)
    x = make_mesh(4.0, 10).x
    a = rng.uniform(0, 3, 40)
    b = a + rng.uniform(0.9, 1.1, 40).clip(max=4 - a)
    w = rng.uniform(0, 1, 40)
    g = pair_load(x, a, b, w)
    fine = (x[:-1, None] + np.diff(x)[:, None] * (np.arange(2000)[None, :] + 0.5) / 2000)
    brute = ((fine[..., None] >= a) & (fine[..., None] <= b)).astype(float) @ w
    assert np.allclose(g, brute.mean(1), atol=2e-3)
    # for window rows (y = x + 1) it is the thin rod's g(s) = f([s − 1, s])
    xs = x[x <= 3 + 1e-12]
    f = rng.uniform(0, 1, xs.size)
    thin = np.array([f[(xs <= m) & (xs + 1 >= m)].sum() for m in 0.5 * (x[1:] + x[:-1])])
    inside = np.abs(np.subtract.outer(0.5 * (x[1:] + x[:-1]), np.r_[xs, xs + 1])).min(1) > 1e-9
    assert np.allclose(pair_load(x, xs, xs + 1, f)[inside], thin[inside])


def test_tube_is_the_rod_s_diameter_around_the_centre_line():
    from rodopt.plot import tube_surface
    rng = np.random.default_rng(5)
    x = make_mesh(3.0, 20).x
    u = rng.normal(scale=0.5, size=x.size)
    s_ = np.linspace(0.01, 2.99, 300)
    us = np.interp(s_, x, u)
    centre = _centre_line(x, u, s_, r=2.0)
    X, Y, Z = tube_surface(s_, centre[:, 2] / (2 * np.pi * 2.0), us, 2.0, 0.3, around=12)
    P = np.stack([X, Y, Z], -1) - centre[:, None, :]
    assert X.shape == (300, 13)
    assert np.allclose(np.linalg.norm(P, axis=-1), 0.15)               # diameter 0.3 around X(s)
    h = 1e-6                                                            # the tangent by differences
    tan = _centre_line(x, u, s_ + h, 2.0) - _centre_line(x, u, s_ - h, 2.0)
    tan /= np.linalg.norm(tan, axis=1, keepdims=True)
    assert np.abs(np.einsum("nkc,nc->nk", P, tan)).max() <= 1e-6       # each ring normal to the rod


@pytest.fixture(scope="module")
def thick_cli(tmp_path_factory):
    """``rodopt solve configs/thick-rod.yaml`` on a coarse mesh (30 per turn): the output folder and the printout."""
    import contextlib
    import io

    from rodopt.cli import main
    out = tmp_path_factory.mktemp("thick") / "o"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["solve", str(ROOT / "configs" / "thick-rod.yaml"), "--set", "mesh.per_turn=30",
                     "--out", str(out)])
    return code, out, buf.getvalue()


def test_solve_prints_the_thick_contacts(thick_cli):
    import json
    code, out, text = thick_cli
    assert code == 0
    s = json.loads((out / "summary.json").read_text())
    t = s["thickness"]
    assert "contact none" not in text and "contact mass" not in text
    assert f"{t['atom_count']} contacts x -> y" in text and t["atom_count"] == 10
    for a in t["atoms"]:                             # every atom named with its x, y and weight
        assert f"x {a['x']:9.6f} -> y {a['y']:9.6f}   weight {a['weight']:.6g}" in text
    assert f"min distance between turns {t['min_distance']:.6g} r against d = 0.1 r" in text
    assert "force per turn " + " ".join(f"{v:.4g}" for v in t["force_per_turn"]) in text


def test_summary_json_carries_the_pair_forces_with_stable_keys(thick_cli):
    import json

    from rodopt.thickness import ANALYSIS_KEYS, ATOM_KEYS, CONTACT_KEYS
    _, out, _ = thick_cli
    s = json.loads((out / "summary.json").read_text())
    t = s["thickness"]
    assert set(ANALYSIS_KEYS) <= set(t)
    assert all(set(ATOM_KEYS) <= set(a) for a in t["atoms"]) and t["atoms"]
    assert all(set(CONTACT_KEYS) <= set(c) for c in t["contacts"]) and t["contacts"]
    assert t["min_distance"] == s["constraint"]["thickness"]["min_distance"] and 0.0999 < t["min_distance"] < 0.1
    assert t["total_force"] == pytest.approx(sum(t["force_per_turn"]))
    assert t["radius"] == 2.0 and t["diameter"] == pytest.approx(0.2)
    # the first round's keys of the solver's own report stay
    assert {"contacts", "atoms", "total_weight", "total_force", "weight_per_turn", "force_per_turn",
            "min_distance", "distance_deficit"} <= set(s["constraint"]["thickness"])


def test_figures_of_a_thick_rod_draw_the_tube_and_one_force_per_atom(thick_cli, tmp_path):
    import rodopt
    from rodopt.plot import figure_3d, figure_fg, figure_forces, plot_all
    _, out, _ = thick_cli
    sol = rodopt.load(out / "solution.nc")
    an = rodopt.analyze(sol)
    t = an.thickness
    atoms = t["atoms"]
    fig = figure_3d(sol, an)
    axes3d = [ax for ax in fig.axes if ax.name == "3d"]
    assert len(axes3d) == 2
    X = lambda q: _centre_line(sol.x, sol.u, [q], r=2.0)[0]        # noqa: E731
    for ax in axes3d:
        assert [c.get_gid() for c in ax.collections].count("tube") == 1
        forces = [ln for ln in ax.get_lines() if ln.get_gid() == "force"]
        assert len(forces) == len(atoms) == 10
        for ln, a in zip(forces, atoms):                            # X(x) → X(y), d r long
            ends = np.array(ln.get_data_3d()).T
            assert np.allclose(ends, [X(a["x"]), X(a["y"])], atol=1e-9)
            assert np.linalg.norm(ends[1] - ends[0]) == pytest.approx(0.1 * 2.0, abs=2e-4)
    bars = [c for c in figure_forces(sol, an).axes[0].collections if c.get_gid() == "atoms"]
    assert len(bars) == 1 and len(bars[0].get_segments()) == len(atoms)
    def texts(f):
        return [o.get_text() for o in f.findobj(match=lambda o: hasattr(o, "get_text"))]

    assert "no contact" not in texts(figure_fg(sol, an))
    # without contacts the figures say so (and draw no force)
    from dataclasses import replace
    bare = replace(an, thickness={**t, "atoms": [], "contacts": [], "atom_count": 0})
    for f in (figure_fg(sol, bare), figure_forces(sol, bare), figure_3d(sol, bare)):
        assert "no contact" in texts(f)
        assert not [ln for ax in f.axes for ln in ax.get_lines() if ln.get_gid() == "force"]
    paths = plot_all(sol, an, tmp_path, three_d=True)
    assert {p.name for p in paths} == {f"{n}.{e}" for n in ("fg", "forces", "rod3d") for e in ("png", "pdf")}


def test_the_distance_between_nodes_is_judged_against_the_pairings_discretization_error():
    # a short steep rod: the condition holds at every node, the fine resampling dips below d
    # between them, by less than the gap bound pi^2 (1 + max u^2) h^2 / (2 d)
    from rodopt import Config
    from rodopt.api import analyze
    cfg = Config.from_dict({"model": {"name": "rod", "params": {"r": 2.0, "alpha": 0.5}},
                            "domain": {"T": 1.3, "u_left": 3, "u_right": 3}, "mesh": {"per_turn": 30},
                            "constraint": {"thickness": 0.1}})
    from rodopt import solve as solve_config
    sol = solve_config(cfg)
    t = analyze(sol).thickness
    assert t["feasible"]
    assert t["min_distance"] < 0.1 * (1 - 0.01)                          # below d between the nodes
    h = 1.0 / 30
    bound = math.pi ** 2 * (1 + np.abs(sol.u).max() ** 2) * h ** 2 / (2 * 0.1)
    assert t["distance_tolerance"] == pytest.approx(bound)
    # the bound (0.55 r) exceeds d = 0.1 r here: d − bound < 0, a check that cannot fail, so it does
    # not apply (with the reason) and neither passes nor fails
    assert bound > 0.1
    assert t["feasible_between_nodes"] is None
    assert t["between_nodes_check"]["applicable"] is False and "cannot fail" in t["between_nodes_check"]["reason"]
    # on a finer mesh the bound falls below d and the check applies
    fine = solve_config(Config.from_dict({**cfg.to_dict(), "mesh": {"per_turn": 120}}))
    tf = analyze(fine).thickness
    assert tf["distance_tolerance"] < 0.1 and tf["between_nodes_check"]["applicable"]
    assert tf["feasible_between_nodes"] == (tf["min_distance"] >= 0.1 - tf["distance_tolerance"])
    assert tf["feasible_between_nodes"]
