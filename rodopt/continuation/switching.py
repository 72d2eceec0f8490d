"""The driver: both halves of the start's branch, branch switching, the assembly of the result."""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Callable

import numpy as np

from ..solve import SolverOptions
from ..transcribe import Problem
from .options import THRESHOLDS as TH
from .options import ContinuationOptions
from .records import Branch, ContinuationResult, Located, SpecialPoint
from .step import Continuer, Pt, make_continuer, start_point
from .loop import follow
from .journal import Journal, decode_half, decode_point, encode_point, half_name


def switch_task(problem_at: Callable[[float], Problem], lam0: float, lam_lo: float, lam_hi: float,
                options: ContinuationOptions, payload: tuple, journal=None, name: str = "") -> dict:
    """Both halves of the branch switched onto at one bifurcation point, as a task for another process.

    Parameters
    ----------
    problem_at, lam0, options
        The family of :func:`follow_branch` (λ₀ gives its reference problem).
    lam_lo, lam_hi : float
        The range.
    payload : tuple
        The bifurcation point as :func:`follow_branch` sends it (its point and critical mode).
    journal : rodopt.io.ProgressFolder, optional
        The journal: the halves are stored as they are followed (``<name>+``, ``<name>-``) and
        resumed from there.
    name : str

    Returns
    -------
    dict
        ``{'halves': {sign: (records, reason)}, 'resumed': n}``: the points of each half that
        started, in :func:`follow_branch`'s encoding, and how many were read back from `journal`.
    """
    c = make_continuer(problem_at, lam0, options)
    jr = Journal(journal) if journal is not None else None
    _, _, sp_, _ = decode_point(c, *payload)
    halves = switch_halves(c, sp_, lam_lo, lam_hi, jr, name)
    out = {sign: ([encode_point(c, p, kind, specials[si] if si is not None else None) for p, kind, si in pts], reason)
           for sign, (pts, specials, reason) in halves.items()}
    return {"halves": out, "resumed": jr.restored if jr is not None else 0}


# ---- the driver -------------------------------------------------------------------------

def follow_branch(problem_at: Callable[[float], Problem], lam0: float, lam_min: float, lam_max: float,
                  start=None, *, options: ContinuationOptions | None = None, direction: int = 0,
                  max_branches: int = 1, solver: SolverOptions | None = None,
                  progress: Callable[[dict], None] | None = None, journal=None,
                  switch_runner: Callable | None = None) -> ContinuationResult:
    """Follow the branch of KKT points through the solution at λ₀, and the branches it meets.

    Parameters
    ----------
    problem_at : callable
        λ ↦ :class:`~rodopt.transcribe.Problem` on one fixed mesh (:func:`parameter_family` builds
        it for an end value or a preset model's parameter), or a :class:`DomainFamily`: λ is then
        the domain length T, each T on its own mesh, followed cell by cell of the mesh (module
        notes; the range above the mesh spacing h).  On a fixed mesh the problems may carry one
        length or shortening constraint (the same kind at every λ; its value or radius may move
        with λ): its tension is then continued with the branch and reported in each point's
        ``constraints``; not with a :class:`DomainFamily`.
    lam0 : float
        The start; ``lam_min ≤ lam0 ≤ lam_max``.
    lam_min, lam_max : float
        The range of λ: a branch stops where it leaves it (its last point on the bound) and
        goes on around the folds inside it.
    start : Solution, ndarray or None
        The point to start from: a solution at λ₀ (an interior-point solution's multipliers are
        polished first), nodal values (Newton at λ₀ from them), or None (IPOPT at λ₀ with
        `solver`).
    options : ContinuationOptions, optional
    direction : int
        +1 towards increasing λ, −1 decreasing, 0 both ways (the two halves make one branch).
    max_branches : int
        At most this many branches in the result (1: no branch switching).  The bifurcation
        points are switched at in the order they are found while there is room; each switch
        gives one branch through the point, its two halves (± the critical mode) followed
        away from it.
    solver : SolverOptions, optional
        IPOPT's options for the start from None.
    progress : callable, optional
        Called as the branches are followed (at every step attempt) with a dict: ``points``
        (accepted so far, all branches), ``special_points`` and ``types`` (their number, and
        by type, as located so far, before duplicates are merged), ``param`` (λ of the last
        point) and ``branch`` (the branch being followed).  ``rodopt continue`` prints its
        progress lines from it.
    journal : rodopt.io.ProgressFolder, optional
        Where every accepted point is stored as it is accepted, one file per point and half of a
        branch (``0+``, ``0-``: the start's halves; ``s<k>+``, ``s<k>-``: the halves switched
        onto at special point k), each written atomically.  Given the folder of an interrupted
        call with the same arguments, the halves that ended are read back and an unfinished one
        goes on from its last stored point with its stored tangent, step and counters: the
        result is the one of a call never interrupted (``resumed`` counts the points read
        back).  The caller makes sure the folder belongs to the same problem and arguments
        (:func:`rodopt.api.continue_branch` keys it by its run key).  (The file work is the
        folder's: this module writes no file itself.)
    switch_runner : callable, optional
        Follow the branch switches in other processes: ``switch_runner(tasks)`` yields
        ``(name, switch_task(problem_at, lam0, lam_min, lam_max, options, payload, journal, name))``
        for every ``(name, payload)`` of `tasks`, in any order, with :func:`switch_task` in
        processes that rebuild `problem_at` themselves.  The switches the serial order is about
        to make (while there is room) go out as one batch; the bifurcation points found on the
        new branches make the next.  Branches, their numbers and the special points are those of
        the serial run.  :func:`rodopt.api.continue_branch` builds it from a configuration
        (``workers``, ``scheduler``).

    Returns
    -------
    ContinuationResult

    Examples
    --------
    The classical Bratu fold, −u'' = λ eᵘ on [0, 1] with u = 0 at the ends (a = 1,
    b = −2λeᵘ; windows of half a turn that stay open):

    >>> from rodopt import Problem, make_mesh, make_model
    >>> mesh = make_mesh(1.0, 40, window=0.5)
    >>> bratu = lambda lam: Problem(make_model("custom", {"lam": lam}, a="1", b="-2*lam*exp(u)"), mesh, 0.0, 0.0)
    >>> res = follow_branch(bratu, 0.5, 0.5, 4.0, np.zeros(mesh.n), direction=+1)
    >>> print(f"{res.folds[0].param:.4f}")      # λ* = 3.5138 for −u'' = λeᵘ; the offset is 2.9 h²
    3.5156
    """
    t_start = time.perf_counter()
    o = options or ContinuationOptions()
    if not (lam_min <= lam0 <= lam_max):
        raise ValueError(f"continuation: λ₀ = {lam0!r} is outside [{lam_min!r}, {lam_max!r}]")
    c = make_continuer(problem_at, lam0, o)
    c.progress = progress
    p0 = start_point(c, float(lam0), start, solver)
    # where the model stops being valid on the start's range of u, the range is clipped (with a note);
    # along the branch, the walk refuses points where it is not valid on theirs
    requested = (lam_min, lam_max)
    notes: list = []
    for d in (+1, -1):
        if direction * d < 0:
            continue
        bound, note = c.valid_bound(lam0, lam_max if d > 0 else lam_min, p0.u)
        if note:
            notes.append(note)
            c.clipped[bound] = note
        lam_min, lam_max = (lam_min, bound) if d > 0 else (bound, lam_max)
    jr = Journal(journal) if journal is not None else None
    e_lam = np.zeros(p0.z.size)
    e_lam[-1] = 1.0
    halves = {}
    for d in ([+1, -1] if direction == 0 else [int(np.sign(direction))]):
        half = jr.half(half_name("0", d), c) if jr is not None else None
        if half is not None and half.done is not None:
            halves[d] = half.done
            continue
        if half is not None and half.resume is not None:
            halves[d] = follow(c, None, lam_min, lam_max, half)
            continue
        q = Pt(p0.z.copy(), p0.A, p0.e, p0.g, p0.H, p0.u, p0.its, fam=p0.fam)
        q.t = c.tangent(q, d * e_lam)
        if q.t is None:
            raise RuntimeError(f"continuation start: the bordered system is singular at λ = {lam0:g} "
                               "(a fold or a bifurcation point: start elsewhere)")
        if (d > 0 and lam0 >= lam_max) or (d < 0 and lam0 <= lam_min):
            c.analyse(q)
            halves[d] = ([(q, "start", None)], [], "λ₀ is the end of the range")
        else:
            halves[d] = follow(c, q, lam_min, lam_max, half)
    builder = Builder(c, o)
    builder.add_branch(halves.get(-1), halves.get(+1), parent=None, origin=None)
    # ---- branch switching --------------------------------------------------------
    # The serial order decides everything (which bifurcation is switched at, the branch numbers):
    # with a `switch_runner` the switches this loop is about to make are computed ahead in other
    # processes, a batch at a time, and the loop consumes them in its own order.
    ahead: dict = {}
    while len(builder.branches) < max_branches:
        # a branch that escapes (runs off to infinity) is switched at nowhere: its bifurcations are numbers
        # of the rounding of a model far beyond its scale
        todo = [k for k, s in enumerate(builder.specials) if s.type == "bifurcation" and k not in builder.tried
                and k not in builder.escaped]
        if not todo:
            break
        k = todo[0]
        builder.tried.add(k)
        if builder.duplicate(k):
            continue
        c.branch = len(builder.branches)
        if k not in ahead:
            batch = [k]
            if switch_runner is not None:
                # the next ones the loop would switch at while there is room: not duplicates of a
                # switched point nor of one in the batch (if that one fails, a later batch has it)
                for j in todo[1:]:
                    if len(batch) >= max_branches - len(builder.branches):
                        break
                    if not builder.duplicate(j) and not any(builder.same(j, i) for i in batch):
                        batch.append(j)
            ahead.update(switch_batch(c, builder, batch, lam_min, lam_max, jr, switch_runner))
        got = ahead.pop(k)
        if got is not None:
            builder.add_branch(*got, parent=builder.specials[k].branch, origin=k)
    return replace(builder.result(*requested, time.perf_counter() - t_start, jr.restored if jr is not None else 0),
                   notes=tuple(notes))


def switch_batch(c: Continuer, builder: "Builder", batch: list, lam_lo: float, lam_hi: float,
                  jr: Journal | None, runner) -> dict:
    """{k: what :func:`switch` gives at bifurcation k} for the batch: here, or by `runner` when it
    has two or more switches to make (a switch the journal holds whole is read back here)."""
    todo = [k for k in batch if not (jr is not None and jr.ended(f"s{k}"))]
    remote = todo if runner is not None and len(todo) > 1 else []
    out = {k: switch(c, builder.raw[k], lam_lo, lam_hi, jr, f"s{k}") for k in batch if k not in remote}
    if remote:
        tasks = [(f"s{k}", encode_point(c, builder.raw[k].pt, "bifurcation", builder.raw[k])) for k in remote]
        for name, got in runner(tasks):
            k = int(name[1:])
            if jr is not None:
                jr.restored += got["resumed"]
            halves = {int(sign): decode_half(c, h) for sign, h in got["halves"].items()}
            out[k] = switch_join(c, builder.raw[k], halves)
            c.report([], [], builder.raw[k].pt.lam)
    return out


def switch(c: Continuer, sp_: Located, lam_lo: float, lam_hi: float, jr: Journal | None = None,
            name: str = ""):
    """Both halves of the branch through the bifurcation point `sp_` as (minus, plus); None if neither starts.

    A half is None when its corrector fails or its first point violates a window or a multiplier
    sign (no KKT point of the problem on that side: a one-sided bifurcation).  With a journal `jr`
    the halves are stored (and resumed) as ``<name>+``, ``<name>-``.
    """
    return switch_join(c, sp_, switch_halves(c, sp_, lam_lo, lam_hi, jr, name))


def switch_direction(c: Continuer, sp_: Located) -> tuple:
    """(z*, the new active set, d): the point on the new set and the critical mode with its
    multipliers, orthogonal to the old tangent, of unit norm."""
    c.enter(sp_.pt)
    fam = c.fam
    q = sp_.pt
    A = np.asarray(sp_.new_A, int)
    z_star = c.remap(q.z, q.A, A)
    old = c.remap(sp_.old_tangent, q.A, A)
    phi = sp_.mode[1:-1]
    if getattr(fam, "extra", 0):            # the multipliers include a tension (IntegralContinuer)
        d = c.mode_direction(q, A, phi, sp_.eigenvalue)
    else:
        y = np.zeros(len(A))
        if len(A):
            rhs = q.H[1:-1, 1:-1] @ phi - (sp_.eigenvalue or 0.0) * fam.mf * phi
            y = np.linalg.lstsq(fam.Wf_at(q.lam)[A].toarray().T, rhs, rcond=None)[0]
        d = np.concatenate([phi, y, [0.0]])
    d = d - c.dot(d, old, A) / c.dot(old, old, A) * old
    d = d / math.sqrt(c.dot(d, d, A))
    return z_star, A, d


def switch_halves(c: Continuer, sp_: Located, lam_lo: float, lam_hi: float, jr: Journal | None = None,
                   name: str = "") -> dict:
    """{sign: (points, specials, reason)} of :func:`follow` for each half of the switch that starts,
    its first point the corrector's point at ±ε off z* (read back from the journal when stored)."""
    o = c.o
    z_star, A, d = switch_direction(c, sp_)
    halves = {}
    for sign in (+1, -1):
        half = jr.half(half_name(name, sign), c) if jr is not None else None
        if half is not None and half.done is not None:
            if half.done:
                halves[sign] = half.done
            continue
        if half is not None and half.resume is not None:
            halves[sign] = follow(c, None, lam_lo, lam_hi, half)
            continue
        c.enter(sp_.pt)                 # in T the other half may have left the point's cell
        eps, p1 = o.switch_step, None
        for _ in range(4):
            p1 = c.correct(z_star, sign * d, eps, A)
            if p1 is not None:
                break
            eps *= 0.5
        if p1 is not None:
            drop, enter = c.violations(p1)
            if drop.size or enter.size:
                p1 = None
        if p1 is not None:
            p1.s = eps
            p1.t = c.tangent(p1, sign * d)
        if p1 is None or p1.t is None:
            if half is not None:
                half.unstarted()
            continue
        halves[sign] = follow(c, p1, lam_lo, lam_hi, half)
    return halves


def switch_join(c: Continuer, sp_: Located, halves: dict):
    """:func:`switch`'s (minus, plus) from the halves: each starts at the bifurcation point itself."""
    q = sp_.pt
    z_star, A, d = switch_direction(c, sp_)
    fam = c.fam
    out = {}
    for sign in (+1, -1):
        if sign not in halves:
            continue
        pts, specials, reason = halves[sign]
        start = Pt(z_star, A, q.e, q.g, q.H, fam.full_u(z_star[:fam.n], q.lam), 0, fam=fam)
        start.t, start.s = sign * d, 0.0
        c.analyse(start)
        out[sign] = ([(start, "bifurcation", None), (pts[0][0], "regular", None)] + pts[1:], specials, reason)
    if not out:
        return None
    if len(out) == 1:                          # one-sided: the branch starts at the bifurcation point
        return None, next(iter(out.values()))
    return out.get(-1), out.get(+1)


class Builder:
    """Assembles the halves into Branch records with global special-point indices."""

    def __init__(self, c: Continuer, o: ContinuationOptions):
        self.c, self.o = c, o
        self.branches: list = []
        self.specials: list = []      # SpecialPoint
        self.raw: list = []           # Located, in the same order
        self.tried: set = set()
        self.escaped: set = set()     # special points on a half that escapes: not switched at

    def duplicate(self, k: int) -> bool:
        """Whether bifurcation k is one already switched at (same λ and u, reached from another branch)."""
        return any(j != k and self.specials[j].type == "bifurcation" and self.specials[j].switched and self.same(k, j)
                   for j in self.tried)

    def same(self, k: int, j: int) -> bool:
        """Whether special points k and j are one point (λ and u within 1e-6)."""
        a, b = self.specials[k], self.specials[j]
        return abs(a.param - b.param) <= TH.same_point * max(1.0, abs(a.param)) and \
            float(np.abs(a.u - b.u).max()) <= TH.same_point * max(1.0, float(np.abs(a.u).max()))

    def add_branch(self, minus, plus, parent, origin):
        bid = len(self.branches)
        seq: list = []
        ends = ["start", "start"]
        escaping = set()              # ids of the Located records on a half that ends in an escape
        if minus is not None:
            pts, specials, reason = minus
            for p, kind, si in reversed(pts[1:] if plus is not None else pts):
                p.s = -abs(p.s)
                seq.append((p, kind, specials[si] if si is not None else None))
            ends[0] = reason
            if reason.startswith("escape"):
                escaping.update(id(sp_) for sp_ in specials)
        if plus is not None:
            pts, specials, reason = plus
            seq += [(p, kind, specials[si] if si is not None else None) for p, kind, si in pts]
            ends[1] = reason
            if reason.startswith("escape"):
                escaping.update(id(sp_) for sp_ in specials)
        records = []
        for k, (p, kind, raw) in enumerate(seq):
            rec = self.c.record(p, kind)
            if raw is not None:
                if id(raw) in escaping:
                    self.escaped.add(len(self.specials))
                rec = replace(rec, special=len(self.specials))
                self.raw.append(raw)
                self.specials.append(SpecialPoint(
                    type=raw.type, param=p.lam, branch=bid, point=k, s=rec.s, energy=rec.energy, error=raw.error,
                    tolerance=self.o.locate_tol, symmetry=raw.symmetry, eigenvalue=raw.eigenvalue, space=raw.space,
                    mode=raw.mode, u=p.u.copy(), windows=raw.windows,
                    window_starts=tuple(float(self.c.starts(p)[w]) for w in raw.windows), detail=raw.detail,
                    bracket=tuple(float(b) for b in raw.bracket), passage=raw.passage, event=raw.event))
            elif kind == "bifurcation" and origin is not None:
                rec = replace(rec, special=origin)
            records.append(rec)
        if origin is not None:
            sp_ = self.specials[origin]
            self.specials[origin] = replace(sp_, switched=sp_.switched + (bid,))
        self.branches.append(Branch(bid, records, parent, origin, tuple(ends)))

    def result(self, lo, hi, seconds, resumed: int = 0) -> ContinuationResult:
        fam = self.c.result_family()
        return ContinuationResult(self.branches, self.specials, fam.mesh, fam.pairs, (float(lo), float(hi)), self.o,
                                  seconds, resumed)
