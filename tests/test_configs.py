"""Every shipped configuration solves, pinned to its measured result (regression)."""

import numpy as np
import pytest

from rodopt import Config, make_model, solve

# energy measured with rodopt 0.1.0 (casadi 3.8.2); features that must hold
PINNED = {
    "simple.yaml": 12.147037635973968,       # contact interval ≈ [1.31, 17.69]
    "rod.yaml": -1.3418178820046225,         # coil in contact, |u| ≤ 1
    "paper-rod.yaml": 0.08186775803713332,   # nearly axial rod at a critical point of b, no contact
    "double-well.yaml": 15.775297913735068,  # positive bump, window inactive
    "custom.yaml": 13.036304065098372,       # convex custom model, contact interval [0.9, 8.1]
    "thick-rod.yaml": -1.30144991555,        # the rod coil at thickness d = 0.1 r (closest pairing)
    "bratu.yaml": -1.0218957440002165,       # the Bratu problem at lam = 0.5, u > 0: no window closed
    "onset.yaml": 22.640959303111767,        # b = k(u+1)^2/2 with ends 4: no contact
}


def test_every_config_is_pinned(root):
    names = sorted(p.name for p in (root / "configs").glob("*.yaml") if not p.name.startswith("sweep-"))
    assert names == sorted(PINNED)


@pytest.mark.parametrize("name, n_points, sets", [
    ("sweep-simple.yaml", 149, ["sweep.T=[3.0, 20.0]", "mesh.per_turn=50"]),
    ("sweep-rod.yaml", 11, ["sweep.T=[5.5, 6.0]"]),
])
def test_sweep_configs_expand_and_run_shortened(root, tmp_path, name, n_points, sets):
    from rodopt.config import apply_sets, load_yaml
    from rodopt.sweep import expand, run_sweep
    data = load_yaml(root / "configs" / name)
    assert len(expand(data)) == n_points                     # every point is a valid config
    rows = run_sweep(apply_sets(data, sets), tmp_path / "s", events=False, log=lambda s: None)
    assert all(r["success"] for r in rows) and all(r["atoms"] >= 1 for r in rows)


@pytest.fixture(scope="module")
def solved(root):
    return {name: solve(Config.from_yaml(root / "configs" / name)) for name in PINNED}


@pytest.mark.parametrize("name", sorted(PINNED))
def test_config_solves_to_pinned_energy(solved, name):
    s = solved[name]
    assert s.success, (s.status, s.message)
    assert s.energy == pytest.approx(PINNED[name], rel=1e-8, abs=1e-9)


def test_simple_config_contact(solved):
    s = solved["simple.yaml"]
    (a, b), = s.contact_intervals()
    assert 1.25 < a < 1.35 and 17.65 < b < 17.75
    assert s.force.sum() == pytest.approx(17.3652, rel=1e-4)


def test_rod_config_is_a_clean_coil_in_contact(solved):
    s = solved["rod.yaml"]
    assert np.abs(s.u).max() <= 1.0 + 1e-9
    assert len(s.contact_intervals()) == 1 and s.force.sum() > 1.0


def test_paper_rod_config_escapes_to_an_axial_rod(solved):
    s = solved["paper-rod.yaml"]
    assert s.force.sum() < 1e-6 and s.contact_intervals() == []
    # the interior plateau sits at a local minimum of b (b' = 0, b'' > 0), u ≈ 18.8
    umax = float(s.u.max())
    m = make_model("rod", {"r": 1.0, "alpha": 1 / (2 * np.pi)})
    assert 18 < umax < 20
    assert abs(m.evaluate("db", np.array([umax]))[0]) < 1e-6 and m.evaluate("ddb", np.array([umax]))[0] > 0


def test_double_well_config(solved):
    s = solved["double-well.yaml"]
    assert s.u.max() == pytest.approx(0.989, abs=2e-3) and s.B.min() > 0.5


def test_custom_config_is_convex_and_in_contact(root, solved):
    m = Config.from_yaml(root / "configs" / "custom.yaml").model
    assert make_model(m.name, m.params, m.a, m.b).convex          # decided symbolically, not by name
    s = solved["custom.yaml"]
    (a, b), = s.contact_intervals()
    assert a == pytest.approx(0.9, abs=0.02) and b == pytest.approx(8.1, abs=0.02)
    assert s.force.sum() > 1.0 and np.abs(s.u).max() <= 1.0 + 1e-9


def test_numeric_custom_densities_match_the_simple_preset():
    base = {"domain": {"T": 6}, "mesh": {"per_turn": 50}}
    custom = Config.from_dict({**base, "model": {"name": "custom", "a": 0.5, "b": "(u+1)^2/2"}})
    assert custom.model.a == "0.5" and custom.to_dict()["model"]["a"] == "0.5"
    s, c = solve(Config.from_dict(base)), solve(custom)
    assert s.success and c.success
    assert c.energy == pytest.approx(s.energy, rel=0, abs=1e-12)


@pytest.mark.parametrize("name", ["bratu.yaml", "onset.yaml"])
def test_the_continuation_guide_configs_start_without_contact(solved, name):
    """The guide's Bratu fold and two-parameter onset start where no window is closed (u > 0)."""
    s = solved[name]
    assert s.u[1:-1].min() > 0 and s.B.min() > 0.01 and s.force.max() < 1e-8
