"""Contact events: locating the first window that changes, the new active set, forks, natural-parameter passages."""

from __future__ import annotations

import itertools
import math
from typing import TYPE_CHECKING

import numpy as np

from ..mesh import primitive
from ..models import ModelError
from ..solution import Result, Solution
from ..solve import SolverOptions
from .options import THRESHOLDS as TH
from .records import Event, Located, Stability, changes
from .families import CellFamily, FrozenFamily, lu_solve
from .stability import mirror_class

if TYPE_CHECKING:
    from .step import TContinuer
from .step import Continuer, Pt, settle


def strong_weak_sets(p: Pt) -> tuple:
    return (p.spec["strong"].tobytes(), p.spec["weak"].tobytes())


def locate_event(c: Continuer, p0: Pt, p1: Pt, ds: float, drop, enter):
    """Locate the first window that changes between p0 and p1; (located point, error, opened, closed).

    Windows that cross at the located point too (mirror images cross together) change with it:
    those whose own crossing, interpolated from the located point towards p1, lies at it.  A
    window already past its crossing at the located point crossed earlier: it is located
    instead.
    """
    fam = c.fam

    def value(q, closes, w):
        return float((fam.W_at(q.lam)[w] @ q.u)[0]) if closes else float(q.f_all(fam.M)[w])
    cands = [(0, int(i)) for i in drop] + [(1, int(j)) for j in enter]
    end, sigma = p1, ds
    for _ in range(6):
        theta = []
        for closes, w in cands:
            v0, v1 = value(p0, closes, w), value(end, closes, w)
            theta.append(v0 / (v0 - v1) if v1 < 0 and v0 != v1 else np.inf)
        closes, w = cands[int(np.argmin(theta))]
        pe, err, _ = c.locate(p0, end, sigma, lambda q: value(q, closes, w), tangent=True, prefer="before")
        t = c.tols(pe)
        fe = pe.f_all(fam.M)
        tol_f, tol_b = t.multiplier_sign(float(np.abs(fe).max())), t.feasibility
        earlier = [(cl, k) for cl, k in cands
                   if (cl, k) != (closes, w) and value(pe, cl, k) < -(tol_b if cl else tol_f)]
        if not earlier or pe is p0:
            break
        end, sigma = pe, pe.s - p0.s
    out, inn = [], []
    sym = mirror_class(fam.x, pe.u, np.ones(fam.N)) == "symmetric"
    lead = {w, int(fam.mirror[w])} if sym and fam.mirror[w] >= 0 else {w}
    for cl, k in cands:
        ve, v1 = value(pe, cl, k), value(p1, cl, k)
        at = (cl == closes and k in lead) or (v1 < 0 and (ve <= 0 or ve / (ve - v1) <= TH.cross_together))
        if at:
            (inn if cl else out).append(k)
    if sym:                                  # a mirror-symmetric point: images change together
        out += [int(fam.mirror[k]) for k in out if (0, int(fam.mirror[k])) in cands]
        inn += [int(fam.mirror[k]) for k in inn if (1, int(fam.mirror[k])) in cands]
    return pe, err, sorted(set(out)), sorted(set(inn))


#: Subsets of the windows changing at one event tried (smallest first), before all of them together.
EVENT_TRIALS = 64


def rate_set(c: Continuer, pe: Pt, cands: list, sign: float):
    """The active set of the directional derivative at the event pe with dλ = sign, or None.

    The rates (du, df) of the KKT point solve the linearized KKT system with dλ fixed, in
    which the windows that stay active are equalities and each candidate (a multiplier or a
    B at zero) is a complementarity pair: its B-rate ≥ 0, its f-rate ≥ 0, one of them zero.
    A primal active-set loop on the candidates (drop the most negative f-rate, else add the
    most negative B-rate; one linear solve each) finds it; for a convex problem it is
    unique.  Returns the candidates held closed, or None (no admissible rates, or cycling).
    """
    fam = c.fam
    n = fam.n
    cand = sorted({k for _, k in cands})
    keep = np.setdiff1d(pe.A, cand)                      # strongly active: stay closed
    lam = pe.lam
    dends = fam.dends(lam)
    W, dW = fam.W_at(lam), fam.dW(lam)
    # where the windows move with λ (in T), a B-rate has the part (∂W/∂λ) u dλ as well
    dWu = dW @ pe.u if dW is not None else np.zeros(fam.M)
    work = set(int(k) for k in np.intersect1d(pe.A, cand))
    seen = set()
    f_all = pe.f_all(fam.M)
    for _ in range(4 * len(cand) + 10):
        key = tuple(sorted(work))
        if key in seen:
            return None
        seen.add(key)
        A = np.union1d(keep, list(work)).astype(int)
        v, f = pe.z[:n], f_all[A]
        rl = fam.r_lam(v, f, lam, A)
        x = lu_solve(fam.jacobian(pe.H, A, lam=lam), -sign * rl)
        if x is None:
            return None
        du = np.concatenate([[dends[0] * sign], x[:n], [dends[1] * sign]])
        df = dict(zip(A.tolist(), x[n:].tolist()))
        scale = TH.rate_zero * max(1.0, float(np.abs(x).max()))
        f_rate = {k: df[k] for k in work}
        B_rate = {k: float((W[k] @ du)[0]) + float(dWu[k]) * sign for k in cand if k not in work}
        neg = min(f_rate.items(), key=lambda kv: kv[1], default=(None, 0.0))
        vio = min(B_rate.items(), key=lambda kv: kv[1], default=(None, 0.0))
        if neg[1] < -scale and neg[1] <= vio[1]:
            work.discard(neg[0])
        elif vio[1] < -scale:
            work.add(vio[0])
        else:
            return sorted(work)
    return None


def new_set(c: Continuer, pe: Pt, out: list, inn: list, forks: list | None = None, extra: list = ()):
    """The active set after the event at pe, and the point on it with its oriented tangent.

    The candidates (windows whose multiplier reaches 0 and windows whose B reaches 0 at pe)
    can change together or in part (a degenerate event: several crossings at one point).  The
    new set is that of the directional derivative (:func:`rate_set`), with λ going on as
    before or, if that has no admissible rates, turning back; failing that, subsets of the
    candidates are tried, smallest first and mirror images together, for one whose branch lets
    every changed window go the right way (a window that closed takes force, one that opened
    opens) while every candidate left as it was stays admissible.  (point, opened, closed) or
    None when nothing works.

    With a list `forks`, for a problem not known convex, the sets that open the same windows
    and close other windows at zero instead (`extra`, mirror images together; at most
    :data:`FORK_TRIALS`) are tried too, and each admissible one going on in λ the same way is
    appended as (opened, closed): the branch forks at the event.  Why: a nonconvex
    problem's rates can admit two sets — the rod in T at 50 per turn, T = 3.096943: closing
    windows 77 and 132, or 73 and 136; the continuation followed the first, whose piece ends
    at a corner at 3.0999, while the other goes on (the sweeps' chain), and nothing said so.
    A convex problem's set is unique.  `extra`: inactive windows at zero at pe that did not
    cross (their B within rounding of 0), tried as closing instead of, or with, the first set's.
    """
    fam = c.fam
    cands = [(0, k) for k in out] + [(1, k) for k in inn]
    tries = []
    # a convex problem has one KKT point per λ: its branch never turns back (the simple model in T
    # from 5.7 at 20 per turn turned back at a degenerate event at 5.7023 and ran back to its start)
    convex = convex_at(fam, pe.lam)
    ahead = np.sign(pe.t[-1]) or 1.0
    for sign in ((ahead,) if convex else (ahead, -ahead)):
        held = rate_set(c, pe, cands, sign)
        if held is not None:
            tries.append([(0, k) for k in out if k not in held] + [(1, k) for k in inn if k in held])
    # mirror images change together when the point is mirror symmetric: enumerate orbits
    orbits, seen = [], set()
    sym = mirror_class(fam.x, pe.u, np.ones(fam.N)) == "symmetric"
    for cl, k in cands:
        if (cl, k) in seen:
            continue
        orb = [(cl, k)]
        m = int(fam.mirror[k]) if sym else -1
        if m >= 0 and m != k and (cl, m) in cands:
            orb.append((cl, m))
        seen.update(orb)
        orbits.append(orb)
    subsets = (list(itertools.chain(*s)) for r in range(1, len(orbits) + 1)
               for s in itertools.combinations(orbits, r))
    tries += list(itertools.islice(subsets, EVENT_TRIALS)) + [cands]
    weak = None
    for sub in tries:
        got = try_set(c, pe, cands, sub)
        if got is None:
            continue
        q, A_new, opened, closed, rates, must = got
        if convex and np.sign(q.t[-1]) != ahead:
            continue
        if np.all(rates >= 0) and np.any(must > 0):
            if forks is not None and not convex:
                mirror = fam.mirror if sym else None
                orbits_x = sorted({tuple(sorted({k} | ({int(mirror[k])} if mirror is not None and
                                                     int(mirror[k]) in extra else set()))) for k in extra})
                # the same windows open, others close instead: a set closing more is, as measured, the
                # next event a moment later (T = 3.080175 → 3.080175 + 5e-8 on the rod), no fork
                kept = [(0, k) for k in opened]
                other_sets(c, pe, cands + [(1, k) for k in extra], [kept + [(1, k) for k in E] for E in orbits_x],
                            q, A_new, forks)
            return q, sorted(opened), sorted(closed)
        if weak is None and np.all(rates >= 0):
            weak = (q, sorted(opened), sorted(closed))
    # None goes the right way at a positive rate, but one set lets none go the wrong way: a window that
    # changes at rate 0.  In T, the two windows of a pair that nearly coincide at the end of a cell of
    # the mesh, both closed inside a contact interval: one of them opens, and its B stays 0 to first
    # order (B of the pair differs by ε (ū at one end − ū at the other), and u is periodic there).
    return weak


#: At most this many further candidate sets are tried for a fork at an event (:func:`new_set`).
FORK_TRIALS = 8


def try_set(c: Continuer, pe: Pt, cands: list, sub: list):
    """The windows of `sub` changed at the event pe: (q, A_new, opened, closed, rates, must), or None.

    q is the corrected point on the new set A_new with its tangent, oriented so that the windows
    that changed go the right way if either orientation lets them; `rates` are the rates of the
    changed windows and of the candidates left as they were (each ≥ 0 when admissible), `must`
    those of the changed ones alone.
    """
    if not sub:
        return None
    opened = [k for cl, k in sub if cl == 0]
    closed = [k for cl, k in sub if cl == 1]
    A_new = np.union1d(np.setdiff1d(pe.A, opened), closed).astype(int)
    t_new = c.remap(pe.t, pe.A, A_new)
    q = c.correct(c.remap(pe.z, pe.A, A_new), t_new, 0.0, A_new)
    if q is None:
        return None
    q.s = pe.s
    q.t = c.tangent(q, t_new)
    if q.t is None:
        return None
    rest_open = [k for cl, k in cands if cl == 0 and (cl, k) not in sub]     # still active, f = 0
    rest_closed = [k for cl, k in cands if cl == 1 and (cl, k) not in sub]   # still inactive, B = 0
    rates = c.event_rates(q, closed + rest_open, opened + rest_closed)
    must = np.r_[rates[:len(closed)], rates[len(closed) + len(rest_open): len(closed) + len(rest_open)
                                             + len(opened)]]
    if np.all(rates <= 0) and np.any(must < 0):
        q.t, rates, must = -q.t, -rates, -must
    return q, A_new, opened, closed, rates, must


def other_sets(c: Continuer, pe: Pt, cands: list, rest: list, q0: Pt, A0: np.ndarray, forks: list) -> None:
    """The admissible sets among `rest` other than A0 whose branch goes on in λ as q0's: appended to `forks`."""
    d0 = np.sign(q0.t[-1])
    seen = {A0.tobytes()}
    for sub in rest[:FORK_TRIALS]:
        opened = [k for cl, k in sub if cl == 0]
        closed = [k for cl, k in sub if cl == 1]
        A_new = np.union1d(np.setdiff1d(pe.A, opened), closed).astype(int)
        if not sub or A_new.tobytes() in seen:
            continue
        seen.add(A_new.tobytes())
        got = try_set(c, pe, cands, sub)
        if got is not None and np.all(got[4] >= 0) and np.any(got[5] > 0) and np.sign(got[0].t[-1]) == d0:
            forks.append((sorted(opened), sorted(closed)))


#: A non-regular event is passed by a natural-parameter step only where ``|dλ/ds|`` of the tangent
#: exceeds this in the norm of (u, λ) (lumped mass on u; the multipliers left out): there λ
#: parametrizes the branch, and a solve at fixed λ past the event finds it again; nearer a fold the
#: solve at fixed λ may land on the other half or on nothing.
NATURAL_SLOPE = 0.1

#: Halvings of the natural-parameter step δ before the branch ends at the event.
NATURAL_HALVINGS = 4


def as_solution(c: Continuer, p: Pt) -> Solution:
    """p as a :class:`~rodopt.solution.Solution` on its family's mesh at its λ (the corrector's start)."""
    fam = c.fam_of(p)
    x = fam.x_at(p.lam)
    return Solution(x=x, u=p.u, zeta=primitive(x, p.u), window_start=fam.starts_at(p.lam),
                    window_end=x[fam.pairs[:, 1]], B=c.B(p), force=p.f_all(fam.M), energy=float(p.e),
                    result=Result.SUCCESS, status="", iterations=0, build_seconds=0.0, solve_seconds=0.0,
                    tol=c.o.tol, per_turn=fam.mesh.per_turn)


def natural_solve(c: Continuer, pe: Pt, lam1: float, u_pred: np.ndarray) -> Pt | None:
    """The certified KKT point at λ = lam1 next to pe: active-set rounds from the predictor on pe's set
    (:func:`settle`), else the sweeps' corrector (:func:`rodopt.corrector.correct`) from pe, its point
    settled on this family (the same z layout as every other point of the branch)."""
    fam = c.fam
    try:
        return settle(c, lam1, u_pred, pe.f_all(fam.M), A0=pe.A)
    except (RuntimeError, ModelError, FloatingPointError):
        pass
    from ..corrector import correct
    try:
        sol, _ = correct(fam.problem(lam1), as_solution(c, pe), SolverOptions(tol=c.o.tol))
        if sol is None:
            return None
        return settle(c, lam1, np.asarray(sol.u, float), np.asarray(sol.force, float))
    except (RuntimeError, ModelError, FloatingPointError, ValueError):
        return None


def natural_pass(c: Continuer, pe: Pt, ds: float, lam_lo: float, lam_hi: float):
    """Cross a contact event the rates do not resolve by a step in λ itself: (point, δ) or None.

    At the located event pe no active set lets every changing window go the right way (the
    LCP on the rates has no admissible solution, and no subset of the candidates does): a
    corner of the complementarity conditions where several windows change in an order the
    first-order rates do not see (the rod in T at 50 per turn, T = 3.0999: 16 windows closing
    together in four mirrored groups).  Away from a fold (``|dλ/ds|`` > :data:`NATURAL_SLOPE`)
    λ parametrizes the branch, so the point at λ_e + δ (δ the λ-extent of the current step,
    along the travel, inside the range and, in T, inside the cell) is solved with λ fixed from
    the tangent's predictor, its active set found by rounds (:func:`natural_solve`).  It
    continues the branch when it is certified, lies within half the step of the predictor in
    u, its energy is that of the predictor to a quarter of the predicted change (plus 1e-9
    relative), and its Morse index is that of pe; its tangent keeps the sign of dλ/ds.  A
    failed step is halved :data:`NATURAL_HALVINGS` times before giving up.
    """
    fam = c.fam
    if pe.t is None or isinstance(fam, FrozenFamily):
        return None
    tl = float(pe.t[-1])
    n = fam.n
    # the slope of λ against u alone: the multipliers' part of the tangent is large in a contact
    # interval (the simple model in T at 20 per turn, T = 5.349: dλ/ds = 0.062 with it, 0.7 without)
    # and says nothing of a fold
    if abs(tl) <= NATURAL_SLOPE * math.sqrt(float(fam.mf @ pe.t[:n] ** 2) + tl ** 2):
        return None
    d = 1.0 if tl > 0 else -1.0
    room = (lam_hi - pe.lam) if d > 0 else (pe.lam - lam_lo)
    if isinstance(fam, CellFamily):            # the point must be on this cell's mesh
        room = min(room, (fam.hi - fam.edge - pe.lam) if d > 0 else (pe.lam - fam.lo - fam.edge))
    delta = min(abs(ds * tl), room)
    if isinstance(fam, CellFamily) and delta < 0.5 * abs(ds * tl):
        # the event sits at the edge of the cell (where windows come together in pairs): the step in
        # T goes onto the next cell's mesh
        got = natural_across(c, pe, d, abs(ds * tl), lam_lo, lam_hi)
        if got is not None or not delta > TH.natural_min * max(1.0, abs(pe.lam)):
            return got
    if not delta > TH.natural_min * max(1.0, abs(pe.lam)):
        return None
    st_e = c.analyse(pe)
    f_e = pe.f_all(fam.M)[pe.A]
    jump = None                                 # the nearest point in λ that is no continuation
    for _ in range(NATURAL_HALVINGS + 1):
        lam1 = pe.lam + d * delta
        sigma = delta / abs(tl)
        v_pred = pe.z[:n] + sigma * pe.t[:n]
        try:
            u_pred = fam.full_u(v_pred, lam1)
            e_pred = float(fam.residual(v_pred, f_e, lam1, pe.A)[1])
        except (ModelError, RuntimeError, FloatingPointError):
            delta *= 0.5
            continue
        q = natural_solve(c, pe, lam1, u_pred)
        ok = q is not None and natural_continues(c, pe, q, st_e, u_pred, e_pred, sigma) and \
            natural_shrinks(c, pe, q, u_pred, d, delta, tl)
        if ok and natural_tangent(c, pe, q, d, delta):
            return q, d * delta, None, None
        if q is not None and not ok and c.o.max_jump > 0 and c.certify(q)[0] and \
                c.analyse(q).morse_index == st_e.morse_index and \
                abs(q.e - e_pred) <= c.o.max_jump * max(1.0, abs(pe.e)):
            jump = (q, d * delta, q.e - e_pred)
        delta *= 0.5
    if jump is not None and natural_tangent(c, pe, jump[0], d, abs(jump[1])):
        return jump[0], jump[1], jump[2], None
    return None


def natural_across(c: "TContinuer", pe: Pt, d: float, want: float, lam_lo: float, lam_hi: float):
    """The natural-parameter step of :func:`natural_pass` onto the next cell of the mesh in T: pe carried
    over the boundary (:meth:`TContinuer.land`) to T1 = b ± δ, δ from `want` halved down to the edge."""
    fam0 = c.fam
    h, edge = c.dom.h, fam0.edge
    b = fam0.hi if d > 0 else fam0.lo
    cell = fam0.cell + (1 if d > 0 else -1)
    if cell < 1:
        return None
    st_e = c.analyse(pe)
    delta = min(max(want, 2 * edge), h - 2 * edge)
    for _ in range(NATURAL_HALVINGS + 1):
        T1 = b + d * max(delta, edge)
        if not lam_lo <= T1 <= lam_hi:
            delta *= 0.5
            continue
        c.fam, c.predicted = fam0, None
        got = c.land(pe, c.family_for(("cell", cell)), T1)
        if got is not None and (got[1] is None or got[1].type == "event") and c.predicted is not None:
            q, sp_ = got
            fam1, _, zp, A1 = c.predicted
            n1 = fam1.n
            try:
                e_pred = float(fam1.residual(zp[:n1], zp[n1:-1], T1, A1)[1])
            except (ModelError, RuntimeError, FloatingPointError):
                e_pred = math.nan
            sigma = abs(T1 - pe.lam) / abs(float(pe.t[-1]))
            c.fam = fam1
            u_pred = fam1.full_u(zp[:n1], T1)
            if natural_continues(c, pe, q, st_e, u_pred, e_pred, sigma) and np.sign(q.t[-1]) == d and \
                    across_shrinks(c, pe, q, u_pred, b + d * max(0.5 * delta, edge), fam0, cell):
                c.fam = fam1
                if isinstance(fam0, CellFamily):
                    fam0.clear()
                return q, T1 - pe.lam, None, sp_
        delta *= 0.5
        if delta < edge:
            break
    c.fam = fam0
    return None


def across_shrinks(c: "TContinuer", pe: Pt, q: Pt, u_pred, T_half: float, fam0, cell: int) -> bool:
    """:func:`natural_shrinks` for a step onto the next cell: the landing at `T_half` (nearer the
    boundary) must lie nearer its predictor than q does (at most :data:`NATURAL_SHRINK` of it)."""
    fam1 = c.fam
    if convex_at(fam1, float(q.lam)):
        return True
    dist = math.sqrt(float(fam1.mf @ ((q.u - u_pred)[1:-1]) ** 2))
    if T_half == float(q.lam) or dist <= TH.on_predictor * max(1.0, math.sqrt(float(fam1.mf @ q.u[1:-1] ** 2))):
        return True                     # on its predictor, or no nearer landing inside the cell
    c.fam, c.predicted = fam0, None
    got = c.land(pe, c.family_for(("cell", cell)), T_half)
    ok = False
    if got is not None and c.predicted is not None:
        famh, _, zph, _ = c.predicted
        qh = got[0]
        ok = math.sqrt(float(famh.mf @ ((qh.u - famh.full_u(zph[:famh.n], T_half))[1:-1]) ** 2)) \
            <= NATURAL_SHRINK * dist
    c.fam = fam1
    return ok


def natural_tangent(c: Continuer, pe: Pt, q: Pt, d: float, delta: float) -> bool:
    """q's tangent with dλ/ds of sign d (pe's), and its arclength from pe; False without a tangent."""
    fam, n = c.fam, c.fam.n
    t_prev = c.remap(pe.t, pe.A, q.A)
    t_prev[n:-1] = 0.0                          # the multiplier part jumps at the event
    t = c.tangent(q, t_prev)
    if t is None or t[-1] == 0.0:
        return False
    q.t = t if np.sign(t[-1]) == d else -t      # the orientation of dλ/ds kept
    du = q.u - pe.u
    q.s = pe.s + math.sqrt(float(fam.mf @ du[1:-1] ** 2) + delta ** 2)
    return True


def convex_hop(c: Continuer, p0: Pt, lam_lo: float, lam_hi: float, pts: list, specials: list, why: str):
    """Past a stall of the arclength steps at p0 for a convex problem: a natural-parameter step, recorded; or None.

    A convex problem has one KKT point per λ, so λ parametrizes its branch: where the steps stall
    (events closer together than ds_min resolves; a window that crosses back at once — the simple
    model in T at 20 per turn stalled at 5.784 and at 7.0899), a certified solve at λ + δ goes on
    from p0 (:func:`natural_pass`), and the passage is an ``event`` with ``passage: "natural"``.
    """
    if p0.t is None or not convex_at(c.fam, p0.lam):
        return None
    fam_e = c.fam
    nat = natural_pass(c, p0, c.o.ds, lam_lo, lam_hi)
    if nat is None or nat[0].lam == p0.lam:
        return None
    q, delta, _, _ = nat
    same = q.fam is fam_e or q.fam is None
    out = [int(k) for k in np.setdiff1d(p0.A, q.A)] if same else []
    inn = [int(k) for k in np.setdiff1d(q.A, p0.A)] if same else []
    at = c.starts(q)
    ev = Event("convex", q.lam, abs(delta), opened=changes(at, out), closed=changes(at, inn), passage="natural",
               bracket=(p0.lam, q.lam), reason=why)
    specials.append(Located("event", q, abs(delta), windows=ev.windows, bracket=ev.bracket, passage=ev.passage,
                            detail=ev.words(), event=ev))
    pts.append((q, "event", len(specials) - 1))
    return q


def convex_at(fam, lam: float) -> bool:
    """Whether the family's problem at λ is known convex (one KKT point: no other branch to jump to)."""
    try:
        return bool(fam.problem(lam).convex)
    except Exception:  # a family without problems, or a λ it cannot build: not known
        return False


#: A natural-parameter step continues the branch only if its distance from the predictor
#: shrinks to at most this fraction when the step is halved (a kink: 1/2, smooth: 1/4).
NATURAL_SHRINK = 0.75


def natural_shrinks(c: Continuer, pe: Pt, q: Pt, u_pred, d: float, delta: float, tl: float) -> bool:
    """Whether q's distance from the predictor shrinks with the step: a continuation, not a jump.

    Why: the distance test of :func:`natural_continues` scales with the step, so a jump onto
    another KKT point nearer than half the step passed as a continuation (the rod in T at 50
    per turn, T = 3.0999: 0.0034 in L² from the predictor at every δ from 7e-5 to 4e-6, the
    energy 4.7e-6 above; a step of 0.008 let it through).  The point at δ/2 is solved too; on a
    branch through the event its distance from its predictor is at most half (a kink) or a
    quarter (smooth) of q's, a jump's does not shrink.  A point on its predictor to 1e-7
    (relative) passes without the second solve, and so does any point of a convex problem: its
    KKT point is unique, so the certified point at λ_e + δ is the branch (the simple model in T
    near a cell boundary, T = 5.3489 at 20 per turn: the distance did not halve there, the tiny
    cells moving the discrete solution fast, yet the point is rodopt.solve's).
    """
    fam = c.fam
    n = fam.n
    if convex_at(fam, pe.lam):
        return True
    dist = math.sqrt(float(fam.mf @ ((q.u - u_pred)[1:-1]) ** 2))
    if dist <= TH.on_predictor * max(1.0, math.sqrt(float(fam.mf @ pe.u[1:-1] ** 2))):
        return True
    half = 0.5 * delta
    lam_h = pe.lam + d * half
    v_h = pe.z[:n] + (half / abs(tl)) * pe.t[:n]
    try:
        u_h = fam.full_u(v_h, lam_h)
    except (ModelError, RuntimeError, FloatingPointError):
        return False
    qh = natural_solve(c, pe, lam_h, u_h)
    if qh is None or not c.certify(qh)[0]:
        return False
    return math.sqrt(float(fam.mf @ ((qh.u - u_h)[1:-1]) ** 2)) <= NATURAL_SHRINK * dist


def natural_continues(c: Continuer, pe: Pt, q: Pt, st_e: Stability, u_pred, e_pred: float,
                       sigma: float) -> bool:
    """Whether q (λ fixed past the event at pe) is the branch of pe: see :func:`natural_pass`."""
    fam = c.fam
    if not c.certify(q)[0]:
        return False
    du = (q.u - u_pred)[1:-1]
    if math.sqrt(float(fam.mf @ du ** 2)) > TH.natural_distance * sigma:
        return False
    if abs(q.e - e_pred) > TH.natural_energy * abs(e_pred - pe.e) + TH.energy_slack * max(1.0, abs(pe.e)):
        return False
    st = c.analyse(q)
    return st.morse_index == st_e.morse_index
