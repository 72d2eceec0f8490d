"""Following one direction of a branch: the state of the walk and its step.

The walk is an iterator (:func:`iterate`) over a :class:`BranchState` — the last accepted point
with its tangent, the next step size, the counts and the last change of the active set — whose
one step (:func:`step`) tries the next point and returns what happened as a typed outcome
(:class:`Accepted`, :class:`Retried`, :class:`Ended`).  :func:`follow` runs it to its end; the
journal (:mod:`rodopt.continuation.journal`) stores the state with each point, so that an
interrupted walk goes on from it as if it had never stopped.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Iterator

import numpy as np

from ..console import checkpoint
from .events import convex_hop, locate_event, natural_pass, new_set, strong_weak_sets
from .options import THRESHOLDS as TH
from .records import BranchState, Event, LastChange, Located, changes, window_words
from .stability import mirror_class, nodal_mode
from .step import Continuer, Pt

if TYPE_CHECKING:
    from .journal import Half


@dataclass(frozen=True)
class Accepted:
    """A step that gave a new current point: ``'regular'``, ``'event'``, ``'passage'`` (an event passed
    by a natural-parameter step) or ``'crossed'`` (a cell boundary of the mesh, in T)."""

    kind: str


@dataclass(frozen=True)
class Retried:
    """A step refused; the state's step was halved."""

    why: str


#: End reasons of a half that walked to where it was meant to: the boundary of the range (possibly
#: clipped, which its note says) or nowhere (the start is the range's end in that direction).
REACHED_PREFIX, NOT_WALKED = "reached λ = ", ("start", "λ₀ is the end of the range")


def reached_end(reason: str) -> bool:
    """Whether a half's end reason (:attr:`Branch.ends`) is the end of its range, not a limit or a failure.

    A half that reached the range's boundary (``'reached λ = …'``) or did not walk (``'start'``: the
    start is that end of the range) reached it; one that stopped at the point limit, the step limit,
    an escape, an invalid model (also a range clipped before an invalid model: ``'reached λ = …; the
    range …'``), a non-regular event or a stall did not.
    """
    reason = str(reason or "")
    if reason in NOT_WALKED:
        return True
    return reason.startswith(REACHED_PREFIX) and ";" not in reason


@dataclass(frozen=True)
class Ended:
    """The walk ends, for `reason` (the branch's end reason)."""

    reason: str


def iterate(c: Continuer, state: BranchState, lam_lo: float, lam_hi: float,
            half: "Half | None" = None) -> Iterator:
    """The outcomes of the walk's steps from `state` (which they update) up to its end.

    With `half`, the state is stored at the top of each iteration, its one consistent point: the
    last accepted point, and the step the next iteration takes."""
    o = c.o
    while state.steps < o.max_steps:
        if half is not None:
            half.save(c, state.points, state.specials, state.to_json())
        c.report(state.points, state.specials, state.point.lam)
        checkpoint()                        # a requested stop: the state before this step is stored
        out = step(c, state, lam_lo, lam_hi)
        yield out
        if isinstance(out, Ended):
            return
        if state.events > o.max_events:
            yield Ended(f"more than {o.max_events} contact events")
            return
    yield Ended(f"{o.max_steps} steps (the point limit, max_steps) at λ = {state.point.lam:.10g}")


def follow(c: Continuer, p0: Pt | None, lam_lo: float, lam_hi: float, half: "Half | None" = None):
    """Follow from p0 (with its tangent) until the range ends, a step limit or a failure.

    With `half` (its journal) every accepted point is stored as the loop reaches it, and a half
    the journal holds unfinished goes on from its last stored point (p0 unused) with the loop's
    state of then: the same steps follow as if it had never stopped.

    Returns (points, specials, reason): points as (point, kind, index into specials or None).
    """
    if half is not None and half.resume is not None:
        state = half.resume
        c.analyse(state.point)
    else:
        c.analyse(p0)
        state = BranchState.start(p0, c.o.ds)
    c.enter(state.point)
    reason = ""
    for out in iterate(c, state, lam_lo, lam_hi, half):
        if isinstance(out, Ended):
            reason = out.reason
    pts, specials = state.points, state.specials
    if half is not None:
        half.finish(c, pts, specials, reason)
    c.done[0] += len(pts)
    for s in specials:
        c.done[1][s.type] = c.done[1].get(s.type, 0) + 1
    c.report([], [], pts[-1][0].lam)
    return pts, specials, reason


def step(c: Continuer, s: BranchState, lam_lo: float, lam_hi: float):
    """One iteration of the walk from ``s.point``: the next point, an event, a passage, or the end."""
    o = c.o
    p0 = s.point
    s.attempts += 1
    if s.attempts > 4 * o.max_steps + 50:
        return Ended(f"stalled at λ = {p0.lam:.10g} (a cascade of contact events the steps do not resolve)")
    if o.step.exhausted(s.ds):
        if c.invalid is not None:
            lam_bad, why = c.invalid
            return Ended(f"invalid model past λ = {p0.lam:.10g}: at λ = {lam_bad:.10g} on the branch's range of u, "
                         f"{why}")
        if c.escaped:
            return Ended(f"escape at λ = {p0.lam:.10g}: the branch runs to max |u| = {c.escaped:.8g} > "
                         f"u_max = {c.escape_limit:.8g}")
        q = convex_hop(c, p0, lam_lo, lam_hi, s.points, s.specials,
                       f"the arclength steps fell below ds_min = {o.ds_min:g} (events closer together "
                       "than the steps resolve)")
        if q is None:
            return Ended(f"the step fell below ds_min = {o.ds_min:g} at λ = {p0.lam:.10g}")
        s.events += 1
        s.ds = o.ds
        s.advance(q)
        return Accepted("passage")
    c.escaped = 0.0
    c.invalid = None
    hop = c.hop(p0, s.ds, lam_lo, lam_hi)
    if hop is not None:
        # continuation in T: a step towards a boundary of the mesh's cell ends at its edge, and from
        # there the point is carried onto the next cell's mesh (TContinuer.hop)
        what, got = hop
        if what == "stop":
            return Ended(got)
        if what == "end":
            s.points.append((got, "end", None))
            return Ended(f"reached λ = {got.lam:g}")
        if what == "crossed":
            q, sp_, s.ds = got
            s.add(q, sp_.type if sp_ is not None else "regular", sp_)
            s.point, s.last_change = q, None        # its windows are numbered on the old mesh; no step counted
            return Accepted("crossed")
        s.ds = got                      # "ds": the step that ends at the edge of the cell
    p1 = c.step_to(p0, s.ds, tangent=True)
    if p1 is None or o.step.turned(c.dot(p1.t, p0.t, p0.A)):
        s.ds *= 0.5
        return Retried("no corrector point" if p1 is None else "the tangent turned too sharply")
    fault = c.model_fault(p1.lam, float(p1.u.min()), float(p1.u.max()))
    if fault is not None:
        c.invalid = (p1.lam, fault)
        s.ds *= 0.5
        return Retried("the model is not valid at the step's end")
    c.analyse(p1)
    if s.ds > 4 * o.ds_min and index_jump(c, p0, p1):
        # more than one crossing of an eigenvalue in the step (or one that detect cannot locate): a
        # smaller step separates them, so that the special points found do not depend on the step
        s.ds *= 0.5
        return Retried("the Morse index changes by more than one crossing in the step")
    out_of_range = p1.lam > lam_hi or p1.lam < lam_lo
    drop, enter = c.violations(p1)
    if drop.size or enter.size:
        got = _event(c, s, p1, drop, enter, lam_lo, lam_hi)
        if got is not None:
            return got
    if not detect(c, p0, p1, s.ds, lam_lo, lam_hi, s.points, s.specials, strict=s.ds > 4 * o.ds_min):
        s.ds *= 0.5
        return Retried("a special point in the step could not be located to its tolerance")
    if out_of_range:
        bound = lam_hi if p1.lam > lam_hi else lam_lo
        q, _, _ = c.locate(p0, p1, s.ds, lambda r: r.lam - bound, tangent=True)
        if abs(q.lam - bound) > TH.unlocated * o.locate_tol * max(1.0, abs(bound)) and s.ds > 4 * o.ds_min:
            s.ds *= 0.5             # the corrector failed inside the step: the end is not where the range ends
            return Retried("the end of the range could not be located in the step")
        c.analyse(q)
        s.points.append((q, "end", None))
        note = c.clipped.get(bound)
        return Ended(f"reached λ = {bound:g}" + (f"; {note}" if note else ""))
    s.points.append((p1, "regular", None))
    s.advance(p1, s.last_change)
    s.ds = o.step.after(s.ds, p1.its)
    return Accepted("regular")


def _event(c: Continuer, s: BranchState, p1: Pt, drop, enter, lam_lo: float, lam_hi: float):
    """The step to p1 violates windows (`drop`: multipliers of the active set below zero, `enter`: windows
    outside it with B below zero): the contact event between the two points, taken; None when it lies
    outside the range (the step then ends the range as any other)."""
    o = c.o
    p0, ds = s.point, s.ds
    # windows weakly active at p0 that go the wrong way: the event is at p0 itself, and its
    # new set comes from the rates of every weakly active window there
    weak0 = p0.spec["weak"]
    if np.intersect1d(weak0, np.concatenate([drop, enter])).size and not s.changed_here:
        inA = np.isin(weak0, p0.A)
        got = new_set(c, p0, [int(k) for k in weak0[inA]], [int(k) for k in weak0[~inA]])
        if got is not None and (got[1] or got[2]) and not any(v.size for v in c.violations(got[0])):
            q, out, inn = got
            c.analyse(q)
            at = c.starts(q)
            ev = Event("weak", q.lam, 0.0, opened=changes(at, out), closed=changes(at, inn))
            s.add(q, "event", Located("event", q, 0.0, detail=ev.words(), windows=ev.windows, event=ev))
            s.events += 1
            s.advance(q, LastChange(s.steps, np.asarray(out, int), np.asarray(inn, int), q))
            return Accepted("event")
    pe, err, out, inn = locate_event(c, p0, p1, ds, drop, enter)
    d_pe, e_pe = c.violations(pe)
    if np.setdiff1d(d_pe, out).size or np.setdiff1d(e_pe, inn).size or pe is p0:
        # another window crossed inside the step as well: a smaller step sorts them out
        s.ds *= 0.5
        return Retried("more than one window crossed inside the step")
    lc = s.last_change
    if lc is not None and lc.step == s.steps - 1 and pe.s - p0.s <= TH.at_once * ds and (
            np.intersect1d(out, lc.closed).size or np.intersect1d(inn, lc.opened).size):
        q = convex_hop(c, p0, lam_lo, lam_hi, s.points, s.specials, "the window that just changed crosses back at once")
        if q is None:
            return Ended(f"a non-regular contact event at λ = {p0.lam:.10g}: the window that just changed "
                         "crosses back at once (the branch turns at a corner of the complementarity conditions)")
        s.events += 1
        s.ds = o.ds
        s.advance(q)
        return Accepted("passage")
    if not lam_lo <= pe.lam <= lam_hi:
        return None
    forks: list = []
    B_e = c.B(pe)
    zero = TH.fork_zero * o.tol * max(1.0, float(np.abs(pe.u).max()))
    extra = [int(k) for k in np.flatnonzero(np.abs(B_e) <= zero) if k not in pe.A and k not in inn][:TH.fork_windows]
    got = new_set(c, pe, out, inn, forks, extra)
    if got is None:
        return _passage(c, s, pe, out, inn, lam_lo, lam_hi)
    q, out, inn = got
    d_q, e_q = c.violations(q)
    if d_q.size or e_q.size:
        s.ds *= 0.5
        return Retried("the point on the new active set violates a window")
    s.events += 1
    s.ds = min(ds, max(4 * (pe.s - p0.s), 4 * o.ds_min))
    detect(c, p0, pe, pe.s - p0.s, lam_lo, lam_hi, s.points, s.specials)     # before the event
    at = c.starts(q)
    # another admissible set (forks): a nonsmooth branch point; the branch follows the first
    ev = Event("regular", q.lam, err, opened=changes(at, out), closed=changes(at, inn),
               forks=tuple((changes(at, f_out), changes(at, f_in)) for f_out, f_in in forks),
               turns_back=bool(np.sign(q.t[-1]) != np.sign(pe.t[-1])))
    c.analyse(q)
    # the event point as recorded: the located point on the new active set (a KKT point of
    # both sets up to the location error; pe itself carries the crossing's residue)
    s.add(q, "event", Located("event", q, err, detail=ev.words(), windows=ev.windows, event=ev))
    s.advance(q, LastChange(s.steps, np.asarray(out, int), np.asarray(inn, int), q))
    return Accepted("event")


def _passage(c: Continuer, s: BranchState, pe: Pt, out: list, inn: list, lam_lo: float, lam_hi: float):
    """The event at pe that no active set resolves (a corner of the complementarity conditions the LCP
    on the rates does not resolve): away from a fold, a step in λ itself crosses it."""
    p0 = s.point
    fam_e = c.fam
    # folds and bifurcations before the event, on pe's family (the step may leave it)
    pts2, specials2 = list(s.points), list(s.specials)
    detect(c, p0, pe, pe.s - p0.s, lam_lo, lam_hi, pts2, specials2)
    nat = natural_pass(c, pe, s.ds, lam_lo, lam_hi)
    if nat is None:
        at = c.starts(pe)
        words = window_words(changes(at, out), changes(at, inn))
        return Ended(f"a non-regular contact event at λ = {pe.lam:.10g} ({words}): "
                     "no active set lets every window that changes go the right way")
    q, delta, jump_energy, across = nat
    s.points, s.specials = pts2, specials2
    s.events += 1
    next_cell = q.fam is not None and q.fam is not fam_e      # onto the next cell's mesh
    if next_cell:
        out, inn = [], []
    else:
        out = [int(k) for k in np.setdiff1d(pe.A, q.A)]
        inn = [int(k) for k in np.setdiff1d(q.A, pe.A)]
    at = c.starts(q)
    ev = Event("non-regular", q.lam, abs(delta), opened=changes(at, out), closed=changes(at, inn),
               passage="jump" if jump_energy is not None else "natural", bracket=(pe.lam, q.lam), located=pe.lam,
               jump_energy=jump_energy, across=across.event if across is not None else None, next_cell=next_cell)
    s.add(q, "event", Located("event", q, abs(delta), windows=ev.windows, bracket=ev.bracket, passage=ev.passage,
                              detail=ev.words(), event=ev))
    same = q.fam is fam_e or q.fam is None
    s.advance(q, LastChange(s.steps, np.asarray(out, int), np.asarray(inn, int), q) if same else None)
    return Accepted("passage")


def index_jump(c: Continuer, p0: Pt, p1: Pt) -> bool:
    """Whether the step from p0 to p1 changes the Morse index on P or on the face by more than one: more
    than one eigenvalue crossing in the step, which a smaller step separates (:func:`detect` locates one
    crossing per index change)."""
    s0, s1 = c.analyse(p0), c.analyse(p1)
    return abs(s1.morse_index - s0.morse_index) > 1 or abs(s1.face_index - s0.face_index) > 1


def detect(c: Continuer, p0: Pt, p1: Pt, ds: float, lam_lo: float, lam_hi: float, pts: list,
           specials: list, strict: bool = False) -> bool:
    """Folds and bifurcation points between p0 and p1 (one active set), located and appended.

    With `strict`, a point whose location stopped short of its tolerance (the corrector failing inside
    the bracket: a step far too long) appends nothing and returns False: the step is to be retried
    smaller.  Returns True otherwise."""
    fam = c.fam
    lim = TH.unlocated * c.o.locate_tol
    s0, s1 = c.analyse(p0), c.analyse(p1)
    if p0.t[-1] != 0 and np.sign(p0.t[-1]) != np.sign(p1.t[-1]):
        q, err, _ = c.locate(p0, p1, ds, lambda r: float(r.t[-1]), tangent=True, kind="fold")
        if strict and err > lim * max(1.0, abs(q.lam)):
            return False
        c.analyse(q, vectors=True)
        mu, V = q.spec["P"]
        j = int(np.argmin(np.abs(mu))) if mu.size else 0
        mode = nodal_mode(V[:, j]) if mu.size else None
        if lam_lo <= q.lam <= lam_hi:
            specials.append(Located(
                "fold", q, err, detail=f"dλ/ds changes sign; Morse index {s0.morse_index} → {s1.morse_index}",
                symmetry=mirror_class(fam.x, q.u, mode, fam.mass) if mode is not None else None,
                eigenvalue=float(mu[j]) if mu.size else None, space="P", mode=mode))
            pts.append((q, "fold", len(specials) - 1))
        return True
    if strong_weak_sets(p0) != strong_weak_sets(p1):
        return True
    found = []
    for space, key, i0, i1 in (("P", "P", s0.morse_index, s1.morse_index),
                               ("face", "L", s0.face_index, s1.face_index)):
        if i0 == i1 or (space == "face" and s0.n_weak == 0 and s1.n_weak == 0):
            continue
        for idx in range(min(i0, i1), max(i0, i1)):
            if idx >= min(p0.spec["mu" + key].size, p1.spec["mu" + key].size):
                continue                             # (the sparse path keeps the smallest few only)

            def phi(r, idx=idx, key=key):
                c.analyse(r)
                return float(r.spec["mu" + key][idx])
            q, err, (qa, qb) = c.locate(p0, p1, ds, phi, tangent=True)
            if not lam_lo <= q.lam <= lam_hi:
                continue
            if strict and err > lim * max(1.0, abs(q.lam)):
                return False
            c.analyse(q, vectors=True)
            mu, V = q.spec[key]
            mode = nodal_mode(V[:, idx])
            S = q.spec["strong"]
            new_A = S if space == "P" else np.union1d(S, q.spec["weak"]).astype(int)
            found.append((q.s, Located(
                "bifurcation", q, err,
                detail=f"eigenvalue {idx} crosses zero on {'P' if space == 'P' else 'the face'} (index {i0} → {i1})",
                symmetry=mirror_class(fam.x, q.u, mode, fam.mass), eigenvalue=float(mu[idx]), space=space,
                mode=mode, old_tangent=qa.t if qa.t is not None else p0.t, new_A=new_A)))
    # a crossing on P whose mode lies in the face changes both indices at one point: one bifurcation, on P
    on_P = [sp_ for _, sp_ in found if sp_.space == "P"]
    found = [(sq, sp_) for sq, sp_ in found if sp_.space == "P" or not any(
        abs(sp_.pt.lam - q.pt.lam) <= max(10 * c.o.locate_tol, 2 * (sp_.error + q.error)) for q in on_P)]
    for _, sp_ in sorted(found, key=lambda x: x[0]):
        specials.append(sp_)
        pts.append((sp_.pt, "bifurcation", len(specials) - 1))
    return True
