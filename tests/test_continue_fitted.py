"""``rodopt continue --param domain.T`` on the structure-fitted system: the continuum's events only.

The simple model (a = ½, b = (u + 1)²/2, u = 1 at both ends) in T.  Its continuum has, for T ≥ 2.5,
exactly these structure changes (closed forms, derived in the paper's section 9 and in
rodopt.exact): contact sets in at a point at T_on = 2 arccosh(4 sinh ½) (the centred window of
the unconstrained u = −1 + 2 cosh(x − T/2)/cosh(T/2) closes), the point becomes an interval at
T_c = 1 + 2 ln(2 + √3), and the interval's P = ⌈L⌉ grows by one at each T_c + k (L = T − T_c).
On a fixed mesh every atom hops from node to node as T moves (tens of mesh events per unit of
T); on the fitted system the atoms move with T, and the events are these and nothing else,
each O(h²) from its closed form.
"""

import math

import numpy as np
import pytest

import rodopt
from rodopt import Problem, make_mesh, make_model
from rodopt.cli import main
from rodopt.continuation import DomainFamily, Event
from rodopt.fitted_continuation import continue_in_T, fitted_scope
from rodopt.io import read_branches, read_continuation, read_special_points

T_ON = 2 * math.acosh(4 * math.sinh(0.5))
T_C = 1 + 2 * math.log(2 + math.sqrt(3))

SIMPLE = "model: {name: simple}\ndomain: {T: 2.5}\nmesh: {per_turn: 50}\n"


def _closed(ev: Event) -> float:
    """The continuum's T of a fitted event, from its fields."""
    if ev.change == "onset":
        return T_ON
    if ev.change == "split":
        return T_C
    return T_C + ev.P_before


def _expected(T_to: float) -> list[tuple[str, int, int]]:
    """(change, P before, P after) of every continuum event in [2.5, T_to]."""
    out = [("onset", 0, 1), ("split", 1, 1)]
    k = 1
    while T_C + k < T_to:
        out.append(("p_change", k, k + 1))
        k += 1
    return out


def test_rodopt_continue_in_T_writes_the_continuum_s_events_and_the_plot(tmp_path, capsys):
    """50 per turn, T from 2.5 to 6: exit 0; the four continuum events (onset, point → interval,
    P 1 → 2, P 2 → 3) and no other, each within 1e-4 of its closed form and within twice its stated
    error; each a point of kind 'event' in branches.csv; between the events every point has the
    structure of the continuum at its T (no contact before the onset, P = 1 + the changes of P
    passed); every point certified and stable; ``rodopt plot`` draws it; the same command again
    solves nothing."""
    cfg = tmp_path / "simple.yaml"
    cfg.write_text(SIMPLE)
    out = tmp_path / "out"
    args = ["continue", str(cfg), "--param", "domain.T", "--from", "2.5", "--to", "6", "--out", str(out)]
    assert main(args) == 0
    printed = capsys.readouterr().out
    rows, sps, rec = read_branches(out), read_special_points(out), read_continuation(out)
    assert rec["summary"]["system"] == "fitted" and rec["summary"]["reached"]
    assert [s["type"] for s in sps] == ["event"] * 4
    assert rec["summary"]["special_points"] == {"fold": 0, "bifurcation": 0, "event": 4}
    exact = [T_ON, T_C, T_C + 1, T_C + 2]
    for s, x in zip(sps, exact):
        assert abs(s["param"] - x) < 1e-4 and abs(s["param"] - x) <= 2 * s["error"], (s, x)
        assert rows[s["point"]]["kind"] == "event" and rows[s["point"]]["param"] == s["param"]
        assert f"domain.T = {s['param']:.10g}" in printed
    T = np.array([r["param"] for r in rows])
    assert T[0] == 2.5 and T[-1] == 6.0 and np.all(np.diff(T) > 0)
    assert all(r["certified"] and r["stable"] and r["morse_index"] == 0 for r in rows)
    for r in rows:
        if r["kind"] == "event":
            continue
        if r["param"] < T_ON:
            assert r["case"] == "none" and r["atoms"] == 0
        elif r["param"] > T_C:
            assert r["case"] == "interval" and r["P"] == 1 + sum(r["param"] > x for x in exact[2:])
    capsys.readouterr()
    assert main(["plot", str(out)]) == 0 and (out / "bifurcation.png").stat().st_size > 1000
    again = rodopt.continue_branch(rodopt.config.Config.from_yaml(cfg), "domain.T", 2.5, 6, out)
    assert not again.solved and again.special_points == sps


def test_the_events_are_records_with_their_closed_forms_and_a_range_either_way():
    """The API's result: each event a SpecialPoint whose Event record (kind 'fitted') names the
    change and the P on either side; its error is a third of the difference from the coarse
    solve, and Richardson's value is closer to the closed form.  Followed from 6 down to 2.5 the
    same events in the reverse order, the branch ordered from its start (30 per turn)."""
    fam = DomainFamily(Problem(make_model("simple"), make_mesh(2.5, 30)))
    up, _ = continue_in_T(fam, 2.5, 5.0)
    down, problem_at = continue_in_T(fam, 5.0, 2.5)
    evs = [s.event for s in up.events]
    assert [(e.kind, e.change, e.P_before, e.P_after) for e in evs] == [("fitted", *c) for c in _expected(5.0)]
    for s, e in zip(up.events, evs):
        assert e.parameter == s.param and e.error == pytest.approx(abs(e.parameter - e.coarse) / 3)
        assert e.coarse_per_turn == 15
        assert abs(e.richardson - _closed(e)) < abs(e.parameter - _closed(e))
        assert Event.from_dict(e.to_dict()) == e
    assert [s.param for s in down.events] == pytest.approx([s.param for s in up.events][::-1], abs=1e-9)
    (br,) = down.branches
    assert br.points[0].param == 5.0 and br.points[-1].param == 2.5 and br.ends == ("start", "reached λ = 2.5")
    assert np.all(np.diff(br.s) > 0) and all(p.dparam_ds == -1 for p in br.points)
    # each point's problem is that of its own fitted mesh
    p = br.points[10]
    assert problem_at(p.param).mesh is p.mesh and p.mesh.x[-1] == pytest.approx(p.param)


def test_an_interrupted_fitted_run_resumes_to_the_same_files(tmp_path):
    from resume_helpers import interrupted_after, same_run as _same_run
    cfg = tmp_path / "simple.yaml"
    cfg.write_text(SIMPLE.replace("50", "30"))
    args = ["continue", str(cfg), "--param", "domain.T", "--from", "2.5", "--to", "4"]
    ref, out = tmp_path / "ref", tmp_path / "out"
    assert main([*args, "--out", str(ref)]) == 0
    with interrupted_after(10):
        assert main([*args, "--out", str(out)]) == 130
    assert (out / "progress").is_dir() and not (out / "branches.csv").exists()
    assert main([*args, "--out", str(out)]) == 0
    _same_run(out, ref)


def test_what_the_fitted_continuation_does_not_take_goes_on_the_mesh_of_each_T():
    """Nonconvex energies (folds, bifurcations), unequal ends, no windows: the arclength
    continuation cell by cell of the mesh; fitted_scope says why."""
    simple = Problem(make_model("simple"), make_mesh(3.0, 20))
    assert fitted_scope(simple) is None
    assert "convex" in fitted_scope(Problem(make_model("rod", {"r": 2.0, "alpha": 0.5}), make_mesh(3.0, 20)))
    assert "end values" in fitted_scope(Problem(make_model("simple"), make_mesh(3.0, 20), 1.0, 0.5))
    assert "window" in fitted_scope(simple.unconstrained())
    with pytest.raises(ValueError, match="convex"):
        continue_in_T(DomainFamily(Problem(make_model("rod", {"r": 2.0, "alpha": 0.5}), make_mesh(3.0, 20))), 3, 4)


@pytest.mark.slow
def test_the_simple_model_from_2_5_to_20_meets_exactly_the_18_events_converging_like_h2():
    """The issue's target: T from 2.5 to 20 at 100 and at 50 per turn reaches 20 with exactly the 18
    continuum events (onset, point → interval, P 1 → 2 … 16 → 17), each within 1e-4 of its
    closed form at both resolutions; the errors shrink like h² (ratio 4 per halving of h)."""
    err = {}
    for n in (50, 100):
        cfg = {"model": {"name": "simple"}, "domain": {"T": 2.5}, "mesh": {"per_turn": n}}
        run = rodopt.continue_branch(cfg, "domain.T", 2.5, 20)
        assert run.reached and run.record["summary"]["system"] == "fitted"
        res = run.result
        assert not res.folds and not res.bifurcations
        evs = [s.event for s in res.events]
        assert [(e.change, e.P_before, e.P_after) for e in evs] == _expected(20.0)
        assert len(evs) == 18
        e = np.array([ev.parameter - _closed(ev) for ev in evs])
        assert np.abs(e).max() < 1e-4
        assert np.all(np.abs(e) <= 2 * np.array([ev.error for ev in evs]))
        err[n] = np.abs(e)
    ratio = err[50] / err[100]
    assert np.all((3.0 < ratio) & (ratio < 5.5)), ratio


ROD = {"model": {"name": "rod", "params": {"r": 2.0, "alpha": 0.5}}, "domain": {"T": 3.0}}


def _rod_run(n: int):
    run = rodopt.continue_branch({**ROD, "mesh": {"per_turn": n}}, "domain.T", 3.0, 10.0)
    assert run.reached and run.record["summary"]["system"] == "fitted", run.record["summary"]["branch_ends"]
    return run


@pytest.mark.slow
def test_the_rod_in_T_from_3_to_10_has_the_same_events_at_50_and_100_per_turn_converging_like_h2():
    """The rod (r = 2, α = ½) from its coil at T = 3 to 10, at 50 and at 100 per turn, without
    --max-jump: reaches 10 on the fitted system at both; the same events at both (P 2 → 3 …
    8 → 9, one per turn of T), no fold, bifurcation, fork or jump; the event positions converge
    like h² (the 50-per-turn run's own half-resolution values, at 25 per turn, three meshes:
    (T₂₅ − T₅₀) / (T₅₀ − T₁₀₀) ≈ 4); every regular point a certified stable minimizer whose
    energy an independent solve on the same fitted discretization reproduces (a uniform solve
    at that T warm-started from the point, refitted)."""
    from rodopt.fitted import fit
    runs = {n: _rod_run(n) for n in (50, 100)}
    evs = {n: [s.event for s in r.result.special_points] for n, r in runs.items()}
    for n, r in runs.items():
        assert all(s.type == "event" for s in r.result.special_points)
        assert [(e.kind, e.change, e.P_before, e.P_after) for e in evs[n]] == \
            [("fitted", "p_change", k, k + 1) for k in range(2, 9)]
        assert not any(e.passage or e.forks for e in evs[n])
    T50, T100 = (np.array([e.parameter for e in evs[n]]) for n in (50, 100))
    assert np.all(np.abs(np.diff(T100) - 1.0) < 1e-5)           # one window apart, as the structure says
    T25 = np.array([e.coarse if e.coarse_per_turn == 25 else np.nan for e in evs[50]])
    ok = ~np.isnan(T25)
    assert ok.sum() >= 5
    ratio = (T25[ok] - T50[ok]) / (T50[ok] - T100[ok])
    assert np.all((3.0 < ratio) & (ratio < 5.5)), ratio
    model = make_model("rod", {"r": 2.0, "alpha": 0.5})
    for n, r in runs.items():
        pts = [p for p in r.result.branches[0].points if p.kind != "event"]
        assert all(p.certified and p.stable and p.morse_index == 0 for p in pts)
        for p in pts[::12] + [pts[-1]]:
            prob = Problem(model, make_mesh(p.param, n))
            sol = rodopt.solve(prob, rodopt.Warm(np.interp(prob.mesh.x, p.mesh.x, p.u)))
            assert sol.success
            ref = fit(sol, prob).energy
            assert ref == pytest.approx(p.energy, rel=1e-9, abs=1e-12), (n, p.param)


def test_the_rod_from_its_coil_goes_on_the_fitted_system_and_keeps_its_branch():
    """A nonconvex energy in contact at the start: the branch through the start on the fitted
    system (T increasing), its one event in [3, 4] the change P 2 → 3 (about 3.8691, the
    100-per-turn value; the stated error covers the 50-per-turn one), every point but the event's
    a certified minimizer (Morse index 0 on the null space of the atoms' windows).  Decreasing T, a
    start without contact or --max-jump go cell by cell of the mesh."""
    p = Problem(make_model("rod", {"r": 2.0, "alpha": 0.5}), make_mesh(3.0, 50))
    start = rodopt.solve(p)
    res, _ = continue_in_T(DomainFamily(p), 3.0, 4.0, start)
    (br,) = res.branches
    assert br.ends == ("start", "reached λ = 4")
    (ev,) = [s.event for s in res.events]
    assert (ev.change, ev.P_before, ev.P_after) == ("p_change", 2, 3)
    assert abs(ev.parameter - 3.86919) <= 2 * ev.error and ev.error < 5e-4
    assert all(q.certified and q.morse_index == 0 for q in br.points if q.kind != "event")
    assert "smaller T" in fitted_scope(p, start, increasing=False)
    # Bratu, -u'' = 0.1 e^u on [0, 5.6], u = 0 at both ends: its windows stay open (u > 0)
    bratu = Problem(make_model("custom", {"lam": 0.1}, a="1", b="-2*lam*exp(u)"), make_mesh(5.6, 20), 0.0, 0.0)
    assert "not in contact" in fitted_scope(bratu, rodopt.solve(bratu))


def test_a_start_whose_contact_point_sits_on_an_end_chain_is_the_uniform_point_and_the_branch_leaves_it():
    """T = 3: the contact point (T − 1)/2 = 1 lies on the chain of the domain's ends, where the
    fitted mesh cannot move it; the start is the uniform mesh's point (certified by its solve) and
    the fitted branch goes on half a cell further, with the continuum's events after it."""
    fam = DomainFamily(Problem(make_model("simple"), make_mesh(3.0, 30)))
    res, problem_at = continue_in_T(fam, 3.0, 5.0, dT=0.25)
    (br,) = res.branches
    first = br.points[0]
    assert first.param == 3.0 and first.kind == "start" and first.mesh.n == fam(3.0).mesh.n and first.certified
    assert first.force.max() > 0                         # in contact, on the uniform mesh
    assert br.points[1].param == pytest.approx(3.0 + 0.5 / 30)
    assert [(s.event.change, s.event.P_after) for s in res.events] == [("split", 1), ("p_change", 2)]
    assert br.ends == ("start", "reached λ = 5")
