"""Transcription options: symmetry, equality windows, box bounds, window length, no windows."""

import numpy as np
import pytest

from rodopt import Config, Direct, Exact, Problem, SolverOptions, Windows, make_mesh, make_model, solve

SIMPLE = make_model("simple")


def run(T=4.91635, per_turn=30, **kw):
    if "kind" in kw:
        kw["constraints"] = (Windows(kw.pop("kind")),)
    sol = solve(Problem(SIMPLE, make_mesh(T, per_turn, kw.pop("window", 1.0)), **kw))
    assert sol.success, sol.status
    return sol


def test_symmetric_option_gives_the_same_minimizer():
    free, sym = run(), run(symmetric=True)
    assert sym.energy == pytest.approx(free.energy, abs=1e-9)
    assert np.abs(sym.u - sym.u[::-1]).max() == 0.0
    assert np.abs(free.u - sym.u).max() < 1e-5


def test_mirror_invariance_with_swapped_end_values():
    a = run(u_left=1.0, u_right=0.5)
    b = run(u_left=0.5, u_right=1.0)
    assert a.energy == pytest.approx(b.energy, abs=1e-9)
    assert np.abs(a.u - b.u[::-1]).max() < 1e-5


def test_symmetric_needs_equal_end_values():
    with pytest.raises(ValueError, match="solver.symmetric"):
        Problem(SIMPLE, make_mesh(3, 10), u_left=1, u_right=0, symmetric=True)


def test_equality_windows_hold_exactly_and_cost_energy():
    ineq, eq = run(), run(kind="=")
    assert np.abs(eq.B).max() < 1e-9
    assert eq.energy > ineq.energy + 1e-3            # a stronger constraint costs energy
    assert (eq.force < -1e-6).any()                   # equality multipliers take both signs


def test_box_bounds_are_respected_and_active():
    free = run()
    lo = float(free.u.min()) + 0.05
    box = run(bounds=(lo, np.inf))
    assert box.u.min() >= lo - 1e-9
    assert np.isclose(box.u.min(), lo, atol=1e-6) and box.energy > free.energy


def test_window_length_option():
    s = run(T=4.0, per_turn=40, window=0.5)
    assert np.allclose(s.window_end - s.window_start, 0.5, atol=1e-12)
    assert s.B.min() > -1e-9


def test_short_domain_has_no_windows():
    s = run(T=0.6, per_turn=50)
    assert s.window_start.size == 0 and s.force.size == 0
    # u = -1 + 2 cosh(x - T/2)/cosh(T/2) without constraint
    T = 0.6
    assert np.abs(s.u - (-1 + 2 * np.cosh(s.x - T / 2) / np.cosh(T / 2))).max() < 1e-4


def test_unconstrained_minimizer_self_intersects_for_large_T():
    # Corollary cor:contact: without the windows the minimizer has B(u) < 0 somewhere
    cfg = Config.from_dict({"domain": {"T": 6}, "mesh": {"per_turn": 30}, "constraint": {"kind": "none"}})
    s = solve(cfg)
    assert s.success and s.window_start.size == 0
    x = s.x
    zeta = np.concatenate([[0], np.cumsum(np.diff(x) * (s.u[1:] + s.u[:-1]) / 2)])
    B = zeta[30:] - zeta[:-30]
    assert B.min() < -0.1


def test_method_and_options_override_the_config_s_own():
    cfg = Config.from_dict({"domain": {"T": 4.91635}, "mesh": {"per_turn": 30}})
    capped = solve(cfg, options=SolverOptions(max_iter=2))
    assert not capped.success and capped.iterations == 2 and capped.config["solver"]["max_iter"] == 3000
    exact, direct = solve(cfg, Exact()), solve(cfg, Direct())
    assert exact.method == "exact" and direct.method == "direct"
    assert exact.energy == pytest.approx(direct.energy, abs=1e-4) and exact.energy != direct.energy
    with pytest.raises(ValueError, match="simple model"):
        solve(Problem(make_model("rod", {"r": 2.0, "alpha": 0.5}), make_mesh(3.0, 10)), Exact())


def test_quadratic_models_get_a_constant_hessian():
    from rodopt import make_model
    from rodopt.solve import SolverOptions
    assert make_model("simple").quadratic
    assert make_model("custom", {"k": 2.0}, a="3", b="k*(u - 1)^2 + u").quadratic
    assert not make_model("rod", {"r": 2.0, "alpha": 0.5}).quadratic
    assert not make_model("double-well", {"alpha": 1.0}).quadratic
    assert not make_model("custom", {}, a="1 + u^2", b="u^2").quadratic       # a not constant
    o = SolverOptions()
    assert o.ipopt_options(True, True, True)["hessian_constant"] == "yes"
    assert "hessian_constant" not in o.ipopt_options(False, True, False)
    assert "hessian_constant" not in o.ipopt_options(True, False, True)        # a length constraint


def test_importing_rodopt_sets_one_blas_thread_unless_chosen():
    import os
    import subprocess
    import sys
    code = "import os, rodopt; print(os.environ['OMP_NUM_THREADS'])"
    env = {k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS"}
    assert subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True).stdout.strip() == "1"
    env["OMP_NUM_THREADS"] = "2"
    assert subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True).stdout.strip() == "2"


def test_blended_model_interpolates_a_and_b():
    import numpy as np
    from rodopt import make_model
    s, r = make_model("simple"), make_model("rod", {"r": 2.0, "alpha": 0.5})
    m = s.blend(r, 0.25)
    u = np.linspace(-2, 2, 7)
    assert np.allclose(m.evaluate("a", u), 0.75 * s.evaluate("a", u) + 0.25 * r.evaluate("a", u))
    assert np.allclose(m.evaluate("b", u), 0.75 * s.evaluate("b", u) + 0.25 * r.evaluate("b", u))
    assert s.blend(r, 0.0).convex and not m.convex
