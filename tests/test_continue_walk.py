"""The walk of one branch direction as an iterator over its state, and events as records.

The walk (rodopt.continuation.loop) is a sequence of typed outcomes over a BranchState; the
journal stores that state; the event limit is one check; contact events carry their windows as
fields, and their words are made from them.
"""

import math

import numpy as np
import pytest

from rodopt import Problem, make_mesh, make_model
from rodopt.continuation import BranchState, ContinuationOptions, DomainFamily, Event, follow_branch, parameter_family
from rodopt.continuation.loop import Accepted, Ended, Retried, iterate
from rodopt.continuation.step import make_continuer, start_point


def _bratu(lam):
    return Problem(make_model("custom", {"lam": lam}, a="1", b="-2*lam*exp(u)"), make_mesh(1.0, 20, window=0.5),
                   0.0, 0.0)


def test_the_walk_is_an_iterator_of_typed_outcomes_over_its_state():
    c = make_continuer(_bratu, 0.5, ContinuationOptions(ds=0.1))
    p0 = start_point(c, 0.5, np.zeros(21), None)
    e = np.zeros(p0.z.size)
    e[-1] = 1.0
    p0.t = c.tangent(p0, e)
    c.analyse(p0)
    state = BranchState.start(p0, 0.1)
    outcomes = list(iterate(c, state, 0.5, 4.0))
    assert all(isinstance(o, (Accepted, Retried, Ended)) for o in outcomes)
    assert isinstance(outcomes[-1], Ended) and not any(isinstance(o, Ended) for o in outcomes[:-1])
    # Bratu has its fold at 3.52 inside the range: the branch turns and comes back to λ = 0.5
    assert outcomes[-1].reason == "reached λ = 0.5"
    accepted = [o for o in outcomes if isinstance(o, Accepted)]
    assert state.steps == len(accepted) and state.attempts == len(outcomes)
    assert state.points[0][0] is p0 and state.points[-2][0] is state.point
    assert max(p.lam for p, _, _ in state.points) == pytest.approx(3.521, abs=2e-3)
    assert [state.specials[k].type for _, _, k in state.points if k is not None] == ["fold"]
    # the journal's form of the state reads back to the same counters, step and last change
    back = BranchState.from_json(state.to_json(), state.points[:-1], state.specials)
    assert back.to_json() == state.to_json() and back.point is state.points[-2][0]


def test_the_event_limit_ends_the_walk_at_the_event_that_exceeds_it():
    dom = DomainFamily(Problem(make_model("simple"), make_mesh(3.0, 20)))
    res = follow_branch(dom, 3.6, 3.6, 3.7, direction=+1, options=ContinuationOptions(max_events=2))
    (br,) = res.branches
    assert br.ends[1] == "more than 2 contact events"
    assert len(res.events) == 3 and br.points[-1].kind == "event"
    unlimited = follow_branch(dom, 3.6, 3.6, 3.7, direction=+1)
    assert len(unlimited.events) > 3
    assert [e.param for e in unlimited.events[:3]] == pytest.approx([e.param for e in res.events], abs=1e-12)


def test_events_are_records_and_their_words_are_made_from_them():
    fam = parameter_family(Problem(make_model("simple"), make_mesh(3.0, 20)), "ends")
    res = follow_branch(fam, 2.0, 1.0, 2.0, direction=-1, options=ContinuationOptions(ds=0.1, ds_max=0.3))
    (sp,) = res.events
    ev = sp.event
    assert isinstance(ev, Event) and ev.kind == "regular" and not ev.forks and not ev.turns_back
    assert ev.parameter == sp.param and ev.error == sp.error and ev.windows == sp.windows
    assert [x for _, x in ev.closed] == pytest.approx(list(sp.window_starts))
    assert sp.detail == ev.words()
    assert Event.from_dict(ev.to_dict()) == ev
    # the words follow the fields: a fork and a turn are said when the record has them
    other = ((ev.closed[0][0] + 1, ev.closed[0][1] + 0.05),)
    forked = Event("regular", 1.0, 0.0, closed=ev.closed, forks=(((), other),), turns_back=True)
    k, x = other[0]
    assert forked.words() == (f"window {ev.closed[0][0]} (x = 1) closes; λ turns back here; the branch forks here: "
                              f"another active set goes on as well (window {k} (x = {x:.6g}) closes), not followed")
    jump = Event("non-regular", 1.0, 1e-3, opened=ev.closed, passage="jump", bracket=(0.999, 1.0), located=0.999,
                 jump_energy=4.7e-6)
    assert "energy +4.7e-06 from the predictor's" in jump.words() and jump.words().startswith("window")


def test_every_threshold_is_a_documented_field_and_none_is_a_literal_in_the_code():
    """The continuation's small thresholds live in options.Thresholds, each with its reason (a ``#:`` line)."""
    import ast
    import dataclasses
    from pathlib import Path

    import rodopt.continuation as pkg
    from rodopt.continuation.options import THRESHOLDS, Thresholds

    folder = Path(pkg.__file__).parent
    src = (folder / "options.py").read_text().splitlines()
    (cls,) = [n for n in ast.parse("\n".join(src)).body if isinstance(n, ast.ClassDef) and n.name == "Thresholds"]
    fields = [n for n in cls.body if isinstance(n, ast.AnnAssign)]
    assert {f.target.id for f in fields} == {f.name for f in dataclasses.fields(Thresholds)}
    undocumented = [f.target.id for f in fields if not src[f.lineno - 2].strip().startswith("#:")]
    assert undocumented == [] and len(fields) >= 20
    assert all(getattr(THRESHOLDS, f.name) > 0 for f in dataclasses.fields(Thresholds))
    # no literal below 1e-2 inside a function of the package: a threshold is a named field
    literals = [(p.name, n.lineno, n.value) for p in sorted(folder.glob("*.py"))
                for f in ast.walk(ast.parse(p.read_text())) if isinstance(f, ast.FunctionDef)
                for n in ast.walk(f) if isinstance(n, ast.Constant) and isinstance(n.value, float)
                and 0 < abs(n.value) < 1e-2]
    assert literals == []


@pytest.mark.parametrize("ds", [50.0, 1e6])
def test_the_special_points_do_not_depend_on_the_step(ds):
    """The double well with its window (a = 1, b = α(1 − u²)², T = 1, 60 per turn) along α ∈ [1, 60]: four
    bifurcations of the trivial branch, three on P and one on the face, each changing an index by one.  A
    first step of 50 or 1e6 crosses several of them at once; the walk retries it smaller and finds the
    points of a step of 1, each with its own index change (before the fix, 3 of 4, each "index 0 → 3")."""
    fam = parameter_family(Problem(make_model("double-well", {"alpha": 1.0}), make_mesh(1.0, 60), 0.0, 0.0),
                           "model.params.alpha")
    runs = {d: follow_branch(fam, 1.0, 1.0, 60.0, direction=+1, options=ContinuationOptions(ds=d, ds_max=max(0.5, d)))
            for d in (1.0, ds)}
    ref, got = runs[1.0], runs[ds]
    assert len(ref.bifurcations) == 4 and [b.space for b in ref.bifurcations] == ["P", "P", "face", "P"]
    assert [b.param for b in got.bifurcations] == pytest.approx([b.param for b in ref.bifurcations], abs=1e-8)
    assert [b.space for b in got.bifurcations] == [b.space for b in ref.bifurcations]
    assert all(b.error <= got.options.locate_tol for b in got.bifurcations)
    br = got.branches[0]
    assert br.ends[1] == "reached λ = 60" and br.param[-1] == 60.0
    for b in got.bifurcations:       # one eigenvalue crosses at each: its index changes by one there
        before, after = br.points[b.point - 1].stability, br.points[b.point + 1].stability
        k0, k1 = (before.morse_index, after.morse_index) if b.space == "P" else (before.face_index, after.face_index)
        assert k1 - k0 == 1


def _k_family():
    from rodopt.build import continuation_family
    from rodopt.config import Config
    cfg = Config.from_dict({"model": {"name": "custom", "params": {"k": 1.0}, "a": "k/2", "b": "k*(u+1)^2/2"},
                            "domain": {"T": 3.0}, "mesh": {"per_turn": 20}})
    return continuation_family(cfg, "model.params.k")


def test_a_branch_stops_before_the_model_stops_being_valid_and_the_range_is_clipped_with_a_note():
    """a = k/2 is no model for k ≤ 0 (a(u) must be positive).  Continued from k = 1 towards −1 the branch
    ends before k = 0, saying why, and the range is clipped where the model stops being valid on the
    start's range of u (before, the end reason named a contact event at k = 2.2e-11)."""
    fam = _k_family()
    res = follow_branch(fam, 1.0, -1.0, 1.0, direction=-1)
    (br,) = res.branches
    assert np.all(br.param > 0) and all(p.certified for p in br.points)
    assert br.ends[0].startswith("invalid model") and "a(u) must be positive" in br.ends[0]
    (note,) = res.notes
    assert note.startswith("the range is clipped at λ = ") and "model.a" in note
    clipped = float(note.split("λ = ")[1].split(":")[0])
    assert 0 < clipped < 1e-9 and min(br.param) < 1e-3
    assert res.param_range == (-1.0, 1.0)               # the requested range, as before
    # a range where the model is valid everywhere: no note, the end of the range reached
    ok = follow_branch(fam, 1.0, 0.5, 1.0, direction=-1)
    assert ok.notes == () and ok.branches[0].ends[0] == "reached λ = 0.5"


def _escaping_family():
    from rodopt.build import continuation_family
    from rodopt.config import Config
    cfg = Config.from_dict({"model": {"name": "custom", "params": {"lam": 0.0}, "a": "1/2", "b": "-lam*exp(u)"},
                            "domain": {"T": 1.0, "u_left": 0.0, "u_right": 0.0}, "constraint": {"kind": "none"},
                            "mesh": {"per_turn": 50}})
    return continuation_family(cfg, "model.params.lam")


def test_a_branch_that_runs_off_to_infinity_ends_as_an_escape_and_is_switched_at_nowhere():
    """Bratu's branch −u''/2 = λeᵘ from λ = 0: past its fold at λ ≈ 3.515 it runs off (u ~ ln(1/λ) as
    λ → 0).
    Before, it followed max |u| to 330 and λ to 4e-138 for its 400 steps.  Now it ends where b has grown
    1e12-fold over its values near the end values (max |u| = 1 + ln 1e12 = 28.6), with the reason
    "escape", and no branch is switched onto."""
    from rodopt.continuation.families import growth_bound

    fam = _escaping_family()
    res = follow_branch(fam, 0.0, 0.0, 4.0, np.zeros(51), direction=+1, max_branches=4)
    (br,) = res.branches
    assert br.ends[1].startswith("escape") and not res.bifurcations
    (fold,) = res.folds
    assert fold.param == pytest.approx(3.515, abs=2e-3)
    bound = growth_bound(fam(1.0).model, (0.0, 0.0))
    assert bound == pytest.approx(1 + math.log(1e12), rel=1e-2)
    u_abs = np.abs(br.u).max(axis=1)
    assert u_abs.max() <= bound and u_abs.max() > 0.9 * bound and len(br.points) < 100
    # a bound of one's own is the bound
    own = follow_branch(fam, 0.0, 0.0, 4.0, np.zeros(51), direction=+1, options=ContinuationOptions(u_max=5.0))
    assert own.branches[0].ends[1].startswith("escape") and np.abs(own.branches[0].u).max() <= 5.0


def test_no_branch_is_switched_onto_at_a_bifurcation_of_a_half_that_escapes():
    """The assembly marks the special points of a half whose end reason is an escape; follow_branch's
    switching skips them (their λ and mode are numbers of a model far beyond its scale)."""
    from types import SimpleNamespace

    from rodopt.continuation import BranchPoint, Stability
    from rodopt.continuation.records import Located
    from rodopt.continuation.switching import Builder

    stab = Stability(np.zeros(1), 0, np.zeros(1), 0, 0.0, True, 0, 0, True)

    class Recorder:
        def record(self, p, kind):
            return BranchPoint(param=p.lam, s=p.s, u=p.u, force=np.zeros(0), B=np.zeros(0),
                               active=np.zeros(0, bool), energy=0.0, dparam_ds=1.0, stability=stab,
                               certified=True, kind=kind)

        def starts(self, p):
            return np.zeros(0)

    def half(reason):
        pts = [SimpleNamespace(lam=lam, s=lam, u=np.full(3, lam)) for lam in (0.0, 1.0, 2.0)]
        bif = Located("bifurcation", pts[1], 0.0)
        return [(pts[0], "start", None), (pts[1], "bifurcation", 0), (pts[2], "regular", None)], [bif], reason

    b = Builder(Recorder(), ContinuationOptions())
    b.add_branch(None, half("reached λ = 2"), parent=None, origin=None)
    b.add_branch(None, half("escape at λ = 2: the branch runs to max |u| = 30 > u_max = 28.8"), parent=None,
                 origin=None)
    assert [s.type for s in b.specials] == ["bifurcation", "bifurcation"] and b.escaped == {1}
