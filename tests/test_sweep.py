"""Sweeps: same results as independent cold solves, resume, events, bad sweep specs, dask (kills:
test_failures and test_hostile)."""

import csv
import math
import re

import numpy as np
import pytest

from rodopt import Config, solve
from rodopt.cli import main
from rodopt.sweep import expand, run_sweep

SPEC = {"domain": {"T": 3}, "mesh": {"per_turn": 30},
        "sweep": {"T": {"start": 3.0, "stop": 5.25, "step": 0.25}}}       # 10 points


def read_csv(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_sweep_matches_independent_cold_solves(tmp_path):
    rows = run_sweep(SPEC, tmp_path / "s", workers=2, log=lambda s: None, events=False)
    assert len(rows) == 10 and all(r["success"] for r in rows)
    for r in rows:
        cold = solve(Config.from_dict({"domain": {"T": r["T"]}, "mesh": {"per_turn": 30}}))
        assert r["energy"] == pytest.approx(cold.energy, abs=1e-9)
    table = read_csv(tmp_path / "s" / "sweep.csv")
    assert [float(t["T"]) for t in table] == [r["T"] for r in rows]
    assert {t["P"] for t in table} >= {"1", "2"}                            # the interval grows
    assert len(list((tmp_path / "s" / "points").glob("*.nc"))) == 10


def test_rerun_skips_finished_points(tmp_path):
    out = tmp_path / "s"
    run_sweep(SPEC, out, log=lambda s: None, events=False)
    mtimes = {p.name: p.stat().st_mtime_ns for p in (out / "points").glob("*.nc")}
    rows = run_sweep(SPEC, out, log=lambda s: None, events=False)
    assert len(rows) == 10
    assert {p.name: p.stat().st_mtime_ns for p in (out / "points").glob("*.nc")} == mtimes


@pytest.mark.parametrize("sweep, message", [
    ({"T": {"start": 3, "stop": 2, "step": 0.5}}, "sweep.T: need finite values with step > 0"),
    ({"T": {"start": 3, "stop": 40, "step": 1e-9}}, "sweep.T: {start: 3, stop: 40, step: 1e-09} is 3.7e+10 values"),
    ({"T": [3, "abc"]}, "sweep.T: expected numbers"),
    ({"T": [3], "per_turn": 50}, "sweep.per_turn: expected a list"),
    ({"T": []}, "sweep.T: expected a non-empty list"),
    ({"T": [3], "when": 1}, "sweep.when: unknown key"),
    ({"T": [-1.0]}, "domain.T"),
])
def test_bad_sweep_specs(sweep, message):
    from rodopt.config import ConfigError
    with pytest.raises(ConfigError, match=re.escape(message)):
        expand({"domain": {"T": 3}, "sweep": sweep})


def test_sweep_cli_bad_config_exit_2(tmp_path, capsys):
    c = tmp_path / "c.yaml"
    c.write_text("domain: {T: 3}\n")
    assert main(["sweep", str(c), "--out", str(tmp_path / "o")]) == 2
    assert "sweep: a sweep config needs" in capsys.readouterr().err


def test_events_contact_onset_and_point_to_interval(tmp_path):
    import json
    from rodopt.exact import regime_thresholds
    t1, tc = regime_thresholds()
    spec = {"domain": {"T": 3}, "mesh": {"per_turn": 100}, "sweep": {"T": [2.5, 3.0, 4.0]}}
    run_sweep(spec, tmp_path / "e", log=lambda s: None)
    ev = json.loads((tmp_path / "e" / "events.json").read_text())["events"]
    kinds = [e["event"] for e in ev]
    assert kinds == ["onset of contact", "single point → interval"]
    onset, split = ev
    # both solved for on the fitted system (a point of weight 0; a point with B' = B'' = 0):
    # O(h^2), measured 9.3e-5 and 2.1e-5 at 100 per turn (on the uniform mesh the split was
    # resolved only to O(h): 3.6392 at 200 per turn against 3.6339)
    assert onset["located_by"] == split["located_by"] == "fitted"
    assert abs(onset["T"] - t1) < 2e-4 and abs(split["T"] - tc) < 5e-5
    for e, exact in ((onset, t1), (split, tc)):
        assert e["T_low"] <= exact <= e["T_high"] and e["T_high"] - e["T_low"] <= 1e-3


def test_dask_local_cluster_gives_the_same_table_and_survives_a_killed_worker(tmp_path):
    import os
    import signal
    import threading
    import time
    from distributed import Client, LocalCluster
    spec = {"domain": {"T": 3}, "mesh": {"per_turn": 30},
            "sweep": {"T": [3.0, 3.5, 4.0], "per_turn": [20, 30]}}          # two chains
    local = run_sweep(spec, tmp_path / "a", events=False, log=lambda s: None)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            Client(cl) as client:
        remote = run_sweep(spec, tmp_path / "b", events=False, log=lambda s: None, scheduler=cl.scheduler_address)
        assert len(remote) == 6
        assert [(r["T"], r["per_turn"]) for r in remote] == [(r["T"], r["per_turn"]) for r in local]
        assert np.allclose([r["energy"] for r in remote], [r["energy"] for r in local], atol=1e-10)
        # a worker killed mid-sweep (preemption): noted, its task rerun on another, every point once
        pid = next(iter(client.run(os.getpid).values()))
        out, lines = tmp_path / "c", []
        spec = {**spec, "sweep": {"T": [3.0, 3.5, 4.0], "per_turn": [40, 50]}}               # 6 new points

        def kill_one():
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and not list((out / "points").glob("*.nc")):
                time.sleep(0.01)
            os.kill(pid, signal.SIGKILL)

        t = threading.Thread(target=kill_one, daemon=True)
        t.start()
        rows = run_sweep(spec, out, events=False, log=lines.append, scheduler=cl.scheduler_address)
        t.join()
    assert any("left the cluster" in s for s in lines), lines
    assert len(rows) == 6 and len({r["id"] for r in rows}) == 6 and all(r["success"] for r in rows)
    assert sorted(p.stem for p in (out / "points").glob("*.nc")) == sorted(r["id"] for r in rows)


def test_plot_a_sweep(tmp_path):
    out = tmp_path / "s"
    run_sweep({"domain": {"T": 3}, "mesh": {"per_turn": 30}, "sweep": {"T": [3.0, 4.0, 5.0]}}, out,
              events=False, log=lambda s: None)
    assert main(["plot", str(out)]) == 0
    for name in ("x0T", "FvsT", "atom_map"):
        assert (out / f"{name}.png").stat().st_size > 1000 and (out / f"{name}.pdf").is_file()


def test_find_jumps_flags_a_jump_not_a_kink_or_a_smooth_curve():
    from rodopt.sweep import find_jumps
    T = np.arange(3.0, 8.01, 0.25)
    smooth = 0.5 * T + np.exp(-T)
    assert find_jumps(T, smooth) == []
    kink = np.where(T < 5.1, 0.5 * (T - 1), 2.0 + 0.01 * (T - 5.1))         # x0 at point → interval
    assert find_jumps(T, kink) == []
    jump = smooth + np.where(T > 6.1, -0.01, 0.0)                           # another branch after 6.1
    k = find_jumps(T, jump)
    assert k == [int(np.flatnonzero(T < 6.1)[-1])]
    assert find_jumps(T[:3], jump[:3]) == []                                 # too short to tell


def test_rod_continuation_is_much_cheaper_than_cold_and_stays_on_its_branch(tmp_path):
    # rod r = 2, α = 0.5: continued starts need far fewer IPOPT iterations (measured 18
    # against 313-440 per point at 50 per turn); results equal where both find the coil
    spec = {"model": {"name": "rod", "params": {"r": 2.0, "alpha": 0.5}}, "mesh": {"per_turn": 30},
            "sweep": {"T": [5.0, 5.5, 6.0]}}
    warm = run_sweep(spec, tmp_path / "w", workers=2, events=False, log=lambda s: None)
    cold = run_sweep(spec, tmp_path / "c", warm=False, events=False, log=lambda s: None)
    assert [r["warm"] for r in warm] == [False, True, True]                 # one chain, not cut
    assert sum(r["iterations"] for r in warm[1:]) * 4 < sum(r["iterations"] for r in cold[1:])
    assert np.allclose([r["energy"] for r in warm], [r["energy"] for r in cold], atol=1e-7)


def test_rod_events_are_p_changes_continued_along_the_branch(tmp_path):
    import json
    spec = {"model": {"name": "rod", "params": {"r": 2.0, "alpha": 0.5}}, "mesh": {"per_turn": 30},
            "sweep": {"T": [3.0, 3.5, 4.0, 4.5]}}
    run_sweep(spec, tmp_path / "r", log=lambda s: None)
    ev = json.loads((tmp_path / "r" / "events.json").read_text())["events"]
    assert [e["event"] for e in ev] == ["P 2 → 3"]                     # no spurious branch switches
    # L = T − 2 x0 − 1 crosses 1 here (measured 3.854 at 50 per turn)
    assert 3.5 < ev[0]["T"] < 4.0 and ev[0]["T_high"] - ev[0]["T_low"] <= 1e-3


def test_the_event_indicator_crosses_zero_where_the_key_changes():
    from rodopt.sweep import _indicator, _key
    res, w = 0.005, 1.0
    lo, hi = ("interval", 16), ("interval", 17)
    # P = ceil(L - res): the key changes where L = 16 + res, and there the indicator is 0
    for L in (15.9, 16.0, 16.004, 16.006, 16.3):
        c = {"success": True, "case": "interval", "x0": 1.3, "x1": 1.3 + L, "P": math.ceil(L - res)}
        assert np.sign(_indicator(lo, hi, c, res, w)) == (1 if L > 16 + res else -1)
        assert (_key(c) == hi) == (L > 16 + res)
    # onset: the least window integral before, minus the contact mass after
    on = (("none", None), ("point", 1))
    assert _indicator(*on, {"success": True, "case": "none", "min_B": 0.02}, res, w) == 0.02
    assert _indicator(*on, {"success": True, "case": "point", "polished_mass": 0.3, "x0": 1, "x1": 1}, res, w) == -0.3
    # a failed solve has none: the locator bisects
    assert _indicator(lo, ("failed", None), {"success": False}, res, w) is None


def test_the_events_root_extrapolates_each_side_and_takes_the_secant_across_a_narrow_bracket():
    from rodopt.sweep import NARROW, _root
    line = lambda T: 0.99 * (T - 19.6394)                   # noqa: E731
    far = [(19.0, line(19.0), True), (19.5, line(19.5), True), (20.0, line(20.0), False),
           (20.5, line(20.5), False)]
    assert _root(far, 19.5, 20.0) == pytest.approx(19.6394, abs=1e-12)
    # a kink at the root (an onset): each side's slope, never the secant across it
    kink = lambda T: 2.0 * (T - 3.0) if T < 3.0 else 0.5 * (T - 3.0)   # noqa: E731
    s = [(T, kink(T), T < 3.0) for T in (2.0, 2.5, 3.5, 4.0)]
    assert _root(s, 2.5, 3.5) == pytest.approx(3.0, abs=1e-12)
    near = [(3.0 - 0.3 * NARROW, -0.3, True), (3.0 + 0.3 * NARROW, 0.1, False)]
    assert _root(near, near[0][0], near[1][0]) == pytest.approx(near[0][0] + 0.75 * 0.6 * NARROW)
    assert _root([], 1.0, 2.0) is None


def test_a_change_of_P_is_solved_for_on_the_fitted_system_within_1e_4(tmp_path):
    import json
    from rodopt.exact import p_change_thresholds
    run_sweep({"mesh": {"per_turn": 50}, "sweep": {"T": [4.0, 4.5, 5.0, 5.5]}}, tmp_path / "p", log=lambda s: None)
    (e,) = json.loads((tmp_path / "p" / "events.json").read_text())["events"]
    exact = p_change_thresholds(1)[0]                        # T_c + 1 = 4.63392
    assert e["event"] == "P 1 → 2" and e["located_by"] == "fitted" and e["T_bracket"] == [4.5, 5.0]
    # O(h^2) on the fitted system (measured 4.5e-5 at h = 0.02), not O(h) after it as on the uniform mesh
    assert abs(e["T"] - exact) < 1e-4
    # the error estimate from half the resolution is honest: the bracket holds the exact event
    assert e["T_low"] <= exact <= e["T_high"] and abs(e["T"] - exact) <= 2 * e["error"]
    assert abs(e["T_richardson"] - exact) < 0.5 * abs(e["T"] - exact)
    # no trial solves: one fitted solve at each resolution
    assert e["trials"] == 0 and not list((tmp_path / "p" / "trials").glob("*.nc"))


def test_changes_of_P_on_the_fitted_system_converge_like_h2_one_window_apart(tmp_path):
    import json
    from rodopt.exact import p_change_thresholds
    Ts = [4.0 + 0.5 * k for k in range(15)]                       # P 1 -> 2 ... P 7 -> 8
    exact = p_change_thresholds(7)
    err = {}
    for n in (25, 50):
        run_sweep({"mesh": {"per_turn": n}, "sweep": {"T": Ts}}, tmp_path / str(n), log=lambda s: None)
        ev = json.loads((tmp_path / str(n) / "events.json").read_text())["events"]
        assert [e["event"] for e in ev] == [f"P {p} → {p + 1}" for p in range(1, 8)]
        assert all(e["located_by"] == "fitted" for e in ev)
        err[n] = np.array([e["T"] for e in ev]) - exact
        # the structure theorem: the changes one window apart
        assert np.allclose(np.diff([e["T"] for e in ev]), 1.0, atol=1e-4)
    assert np.abs(err[50]).max() < 1e-4
    ratio = np.abs(err[25]) / np.abs(err[50])
    assert 3.0 < np.median(ratio) < 5.5, ratio


def test_the_bisection_still_locates_a_change_of_P_where_the_fitted_system_does_not_apply(tmp_path, monkeypatch):
    import json
    import rodopt.sweep as sweep
    from rodopt.exact import p_change_thresholds
    monkeypatch.setattr(sweep, "_locate_fitted", lambda br, out_dir, previous=None: None)
    run_sweep({"mesh": {"per_turn": 50}, "sweep": {"T": [4.0, 4.5, 5.0, 5.5]}}, tmp_path / "p", log=lambda s: None)
    (e,) = json.loads((tmp_path / "p" / "events.json").read_text())["events"]
    assert e["event"] == "P 1 → 2" and e["T_high"] - e["T_low"] <= 1e-3 and e["T_low"] <= e["T"] <= e["T_high"]
    # bisection from a bracket of 0.5 to 1e-3 takes 9 trials; the indicator's estimates 5
    assert e["trials"] <= 5 == len(list((tmp_path / "p" / "trials").glob("*.nc")))
    # the discrete event on the uniform mesh sits O(h) after the exact one (h = 0.02)
    assert 0 <= e["T"] - p_change_thresholds(1)[0] <= 2 * 0.02


def test_the_next_change_of_P_is_predicted_from_the_ones_before():
    from rodopt.sweep import _hint
    br = lambda p, T: {"kind": "structure", "a": {"T": T, "case": "interval", "P": p, "success": True},  # noqa: E731
                       "b": {"T": T + 0.5, "case": "interval", "P": p + 1, "success": True}, "convex": True}
    # one change before: one window on; two: the last spacing; three: the spacing's
    # difference from the window shrunk by its last ratio (0.003, 0.001 -> 0.000333)
    assert _hint(br(2, 5.5), [((1, 2), 4.64)], None, 1.0)["T"] == pytest.approx(5.64)
    assert _hint(br(3, 6.5), [((1, 2), 4.64), ((2, 3), 5.637)], None, 1.0)["T"] == pytest.approx(6.634)
    h = _hint(br(4, 7.5), [((1, 2), 4.64), ((2, 3), 5.637), ((3, 4), 6.636)], {"left": (0, "a"), "right": None}, 1.0)
    assert h["T"] == pytest.approx(6.636 + 1 - 0.001 / 3)
    assert h["left"] == (0, "a") and "right" not in h            # a start only where there is one
    # the window sets the spacing
    assert _hint(br(2, 3.2), [((1, 2), 2.3)], None, 0.5)["T"] == pytest.approx(2.8)
    # no prediction: the first change, a change that does not follow (P 5 -> 6 after 2 -> 3)
    assert _hint(br(2, 5.5), [], None, 1.0) is None
    assert _hint(br(5, 7.5), [((2, 3), 5.64)], None, 1.0) is None
    assert _hint({**br(2, 5.5), "kind": "jump"}, [((1, 2), 4.64)], None, 1.0) is None


def test_the_changes_of_P_of_a_chain_take_two_trials_each_once_predicted_by_the_bisection(tmp_path, monkeypatch):
    import json
    import rodopt.sweep as sweep
    from rodopt.io import load_point
    monkeypatch.setattr(sweep, "_locate_fitted", lambda br, out_dir, previous=None: None)
    Ts = [4.0 + 0.5 * k for k in range(15)]                       # P 1 -> 2 ... P 7 -> 8
    run_sweep({"mesh": {"per_turn": 50}, "sweep": {"T": Ts}}, tmp_path / "p", log=lambda s: None)
    ev = json.loads((tmp_path / "p" / "events.json").read_text())["events"]
    assert [e["event"] for e in ev] == [f"P {p} → {p + 1}" for p in range(1, 8)]
    assert all(e["T_high"] - e["T_low"] <= 1e-3 and e["T_low"] <= e["T"] <= e["T_high"] for e in ev)
    # the structure theorem: one window apart, to O(h) (h = 0.02)
    assert np.allclose(np.diff([e["T"] for e in ev]), 1.0, atol=0.02)
    trials = [e["trials"] for e in ev]
    assert sum(trials) == len(list((tmp_path / "p" / "trials").glob("*.nc")))
    assert all(n == 2 for n in trials[3:]), trials
    # no trial fell back to IPOPT (the corrector's rounds for trials: TRIAL_ROUNDS)
    assert {load_point(f)[0].method for f in (tmp_path / "p" / "trials").glob("*.nc")} == {"corrector"}


def test_the_rod_s_change_of_P_is_solved_for_on_the_fitted_system_and_converges(tmp_path):
    import json
    ev = {}
    for n in (50, 100):
        run_sweep({"model": {"name": "rod", "params": {"r": 2.0, "alpha": 0.5}}, "mesh": {"per_turn": n},
                   "sweep": {"T": [4.5, 5.0]}}, tmp_path / str(n), log=lambda s: None)
        (e,) = json.loads((tmp_path / str(n) / "events.json").read_text())["events"]
        assert e["event"] == "P 3 → 4" and e["located_by"] == "fitted"
        ev[n] = e
    # O(h^2): the coarse estimate predicts the change between the two resolutions
    # (measured: T = 4.8693406 at 50, 4.8691913 at 100, error estimates 2.1e-4 and 5.0e-5)
    d = abs(ev[50]["T"] - ev[100]["T"])
    assert d < 4e-4 and ev[100]["error"] < 1e-4
    assert abs(ev[50]["T_richardson"] - ev[100]["T_richardson"]) < 0.1 * d
