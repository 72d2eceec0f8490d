"""Continuation in T on the structure-fitted system: the rod's events only (a prototype for convex problems).

Why.  On a fixed shift-closed mesh every atom of f hops from node to node as T moves, and each
hop is a change of the discrete active set; a continuation there meets tens of events per unit
of T where the continuum has one.  On the fitted system (:mod:`rodopt.fitted`) the atoms are
nodes that move with the solution, so between the continuum's structure changes the fitted
point moves smoothly, and each structure change is solved for directly
(:func:`rodopt.fitted.fit_event`, T an unknown, O(h²)).

What.  :func:`follow_T` steps in T (natural parameter: a convex problem has one point per T, so
there is no fold to go around) with the structure held, each step one :func:`fit_pieces`
started from the previous point (its arcs' division and its offsets' Jacobian kept).  The next
structure change is predicted from the last two points — the contact length L against the
next integer (a change of P), the curvature B''(x0) of a single contact point against 0 (the
point becomes an interval) — and, when it falls within the next step, solved for at once, at
this resolution and at half of it (the error estimate abs(T − T_coarse) / 3; where half does not
converge, at two thirds or at twice the nodes, the estimate abs(T − T_coarse) / abs((n / n_c)² − 1)).
Before the contact
sets in the points are plain solves of the uniform mesh (no atom to fit); the first one in
contact gives the onset, solved for the same way.  Every point is checked after the fact
(weights positive, windows not violated beyond the discretization's O(h³), L within (P − 1, P]):
a structure the predictor missed ends the run with the reason, it is never stepped over.

Scope: Problem (A) of a convex model (one KKT point per T) with equal end values, windows only,
one contact piece, T increasing; the structures none → point → interval with P growing.  Built
on the public API only (:func:`rodopt.solve`, :func:`rodopt.fit`, :func:`rodopt.fitted.fit_pieces`,
:func:`rodopt.fitted.fit_event`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from .fitted import FitError, Fitted, fit, fit_event, fit_pieces, pieces_of
from .solution import Solution
from .mesh import make_mesh
from .transcribe import Problem

__all__ = ["FittedBranch", "follow_T"]

#: A window integral below −VIOLATION · h³ · max(1, |u|) is a violated window (the fitted point
#: leaves the windows between atoms free; they dip by O(h³) at most, measured ≤ 1e-12 here).
VIOLATION = 1.0


@dataclass
class FittedBranch:
    """The points and events of :func:`follow_T`.

    Attributes
    ----------
    points : list of dict
        Per point: ``T``, ``structure`` ('none', 'point', 'interval'; 'uniform' for a start
        in contact that could not be fitted, kept on the uniform mesh), ``P``, ``x0``, ``x1``,
        ``L``, ``energy``, ``min_weight``, ``violation``, and what the point is: ``fit`` (its
        :class:`~rodopt.fitted.Fitted`) or, on the uniform mesh, ``solution`` and ``problem``.
    events : list of dict
        Per event: ``event`` ('onset of contact', 'single point → interval', 'P k → k+1'), ``T``,
        ``T_coarse`` (at ``per_turn_coarse``: half the resolution, else two thirds or twice it),
        ``error`` (abs(T − T_coarse) / abs((n / n_c)² − 1): a third of the difference at half),
        ``T_richardson``, ``x0``, ``kind`` ('onset', 'split', 'p_change'), ``P`` (before a change
        of P; 1 otherwise) and ``fit`` (the fitted point at the event).
    reason : str
        Why the run ended ('reached T_stop' or what went wrong).
    seconds : float
    kkt_solves : int
        KKT solves of the fitted steps and events.
    """

    points: list = field(default_factory=list)
    events: list = field(default_factory=list)
    reason: str = ""
    seconds: float = 0.0
    kkt_solves: int = 0

    @property
    def reached(self) -> float:
        """The last T reached."""
        return self.points[-1]["T"] if self.points else float("nan")


#: A nonconvex problem's event is solved for from at most this far in T (closer steps first).
APPROACH = 0.05


def _record(T: float, fd: Fitted | None, energy: float | None = None, solution=None, problem=None) -> dict:
    # "fit" (a fitted point) or "solution" and "problem" (a uniform one without contact): what a
    # caller writes the point from (:func:`continue_in_T`)
    if fd is None:
        return {"T": T, "structure": "none", "P": 0, "x0": None, "x1": None, "L": None, "energy": energy,
                "min_weight": None, "violation": None, "fit": None, "solution": solution, "problem": problem}
    pc = fd.pieces[0]
    return {"T": fd.T, "structure": pc.kind, "P": pc.P, "x0": pc.x0, "x1": pc.x1, "L": pc.L, "energy": fd.energy,
            "min_weight": fd.min_weight, "violation": fd.violation, "fit": fd, "solution": None, "problem": None}


def _curvature(fd: Fitted) -> float:
    """B''(x0+) of a single contact point on the fitted mesh (the split's indicator)."""
    from .fitted import window_curvature as curv        # the same differences as fit_event's 'split'
    sol = fd.solution
    k = int(np.flatnonzero(sol.force)[0])
    pair = fd.problem.mesh.pairs[k]
    return curv(fd.problem.mesh.x, sol.u, pair)


def _event(problem: Problem, kind: str, x0: float, P: int, T_guess: float, guess, name: str,
           jac: dict) -> tuple[dict, Fitted]:
    """Solve for one event at the problem's resolution and at half of it."""
    def solve(prob, x, T, u, which):
        try:
            return fit_event(prob, kind, x, P, T, u, jacobian=jac.get((kind, which)))
        except FitError:
            if jac.get((kind, which)) is None:
                raise
            # the last event's Jacobian misled Newton (the rod at P 5 → 6 from T = 3, 50 per turn):
            # once more from a fresh one
            jac.pop((kind, which))
            return fit_event(prob, kind, x, P, T, u)
    fine = solve(problem, x0, T_guess, guess, "fine")
    n = problem.mesh.per_turn
    failure = None
    # the second resolution: half (the error estimate a third of the difference); where its Newton
    # does not converge (the rod's P 8 → 9 at 25 per turn), two thirds, then twice the nodes
    for n_c in dict.fromkeys((max(2, n // 2), max(2, round(2 * n / 3)), 2 * n)):
        try:
            coarse = solve(replace(problem, mesh=make_mesh(fine.T, n_c, problem.mesh.window)), fine.pieces[0].x0,
                           fine.T, (fine.solution.x, fine.solution.u), "coarse")
            break
        except FitError as exc:
            failure = exc
            jac.pop((kind, "coarse"), None)
    else:
        raise FitError(f"the event at {fine.T:.10g} could not be solved for at a second resolution: {failure}")
    jac[(kind, "fine")], jac[(kind, "coarse")] = fine.jacobian, coarse.jacobian
    # O(h²): T_n = T* + C/n², so T* − T_n = (T_n − T_c) / ((n / n_c)² − 1)
    scale = (n / n_c) ** 2 - 1.0
    err = abs(fine.T - coarse.T) / abs(scale)
    return ({"event": name, "T": fine.T, "T_coarse": coarse.T, "per_turn_coarse": n_c, "error": err,
             "T_richardson": fine.T + (fine.T - coarse.T) / scale, "x0": fine.pieces[0].x0,
             "kkt_solves": fine.kkt_solves + coarse.kkt_solves, "kind": kind, "P": P, "fit": fine}, fine)


def _clear(T: float, pieces, w: float, h: float) -> bool:
    """Whether every lattice of `pieces` is at least h/2 from the end chains (residues 0, T mod w)."""
    ends = np.array([0.0, T % w])
    for x0, x1, _, _ in pieces:
        for s in {x0 % w, x1 % w}:
            d = np.abs((s - ends + 0.5 * w) % w - 0.5 * w)
            if d.min() < 0.5 * h:
                return False
    return True


def _violated(fd: Fitted) -> bool:
    h = fd.problem.mesh.h
    return fd.violation > VIOLATION * h ** 3 * max(1.0, float(np.abs(fd.solution.u).max()))


def follow_T(problem: Problem, T_start: float, T_stop: float, dT: float = 0.1, *,
             max_points: int = 5000, start: Fitted | None = None, max_events: int | None = None,
             convex_only: bool = True, start_uniform=None, start_solution=None, progress=None) -> FittedBranch:
    """Follow the minimizer of a convex Problem (A) in T on the structure-fitted system.

    Parameters
    ----------
    problem : Problem
        At any T: its model, ends, window and nodes per turn are used (its mesh is rebuilt per T).
    T_start, T_stop : float
        T_start < T_stop.
    dT : float
        The step in T between points (events are solved for wherever they fall, not at steps).
    max_points : int
    start : Fitted, optional
        A fitted point at T_start to start from (no discovery solve); its structure is followed.
    max_events : int, optional
        Stop after this many events (the sweep's locator asks for one).
    start_uniform : Solution, optional
        The uniform-mesh solution `start` was fitted from (a nonconvex problem's steps continue it
        with the corrector and refit).
    convex_only : bool
        Refuse a nonconvex problem (default).  A caller that follows one branch inside a short
        bracket of T, where the branch has no fold (the sweeps' chains), may pass False.
    start_solution : Solution, optional
        The uniform-mesh solution at T_start (its discovery solve is then not repeated).
    progress : callable, optional
        Called with the branch after each point.

    Returns
    -------
    FittedBranch

    Examples
    --------
    >>> import rodopt
    >>> from rodopt.fitted_continuation import follow_T
    >>> p = rodopt.Problem(rodopt.make_model("simple"), rodopt.make_mesh(2.5, 50))
    >>> br = follow_T(p, 2.5, 5.0, 0.1)
    >>> [e["event"] for e in br.events]
    ['onset of contact', 'single point → interval', 'P 1 → 2']
    """
    from .corrector import default_method       # the discovery solves (uniform mesh), as rodopt.solve's

    def solve(p):
        return default_method(p).solve(p)
    from .corrector import Corrector
    if not T_stop > T_start:
        raise ValueError(f"follow_T: needs T_start < T_stop, got {T_start!r} and {T_stop!r}")
    if convex_only and not problem.convex:
        raise FitError("follow_T is a natural-parameter continuation: it needs a convex problem")
    t0 = time.perf_counter()
    n, w = problem.mesh.per_turn, problem.mesh.window
    at = lambda T: replace(problem, mesh=make_mesh(T, n, w))       # noqa: E731
    br = FittedBranch()
    jac: dict = {}
    T = T_start
    fd, uniform = None, None
    if start is not None:
        first, T, p, sol = start, start.T, start.problem, None
        uniform = start_uniform
    # ---- no contact: plain solves of the uniform mesh until the first one in contact
    while start is None:
        p = at(T)
        given = start_solution is not None and T == T_start and np.array_equal(start_solution.x, p.mesh.x)
        sol = start_solution if given else solve(p)
        if not sol.success:
            br.reason = f"the uniform solve failed at T = {T:.6g} ({sol.status})"
            return _done(br, t0)
        if sol.force.size and sol.force.max() > 0:
            try:
                first, uniform = fit(sol, p), sol
                break
            except FitError as exc:
                if not str(exc).startswith("the solution has no contact"):
                    if T == T_start and not br.points and T < T_stop:
                        # a start whose lattice sits on an end chain (the simple model's contact point
                        # at an integer x for an odd T): the uniform mesh's point is the start, and
                        # the fitted branch leaves it half a cell on
                        rec = _record(T, None, sol.energy, sol, p)
                        br.points.append({**rec, "structure": "uniform"})
                        T = min(T + 0.5 * problem.mesh.h, T_stop)
                        continue
                    br.reason = f"the first solve in contact at T = {T:.6g} could not be fitted: {exc}"
                    return _done(br, t0)
                # a multiplier above 0 but no contact piece in the analysis (a window at zero): none yet
        br.points.append(_record(T, None, sol.energy, sol, p))
        if progress is not None:
            progress(br)
        if T >= T_stop:
            br.reason = "reached T_stop"
            return _done(br, t0)
        T = min(T + dT, T_stop)
    kind, P = first.pieces[0].kind, first.pieces[0].P
    if br.points and br.points[-1]["structure"] == "none" and kind == "point":
        ev, _ = _event(p, "onset", first.pieces[0].x0, 1, T, (sol.x, sol.u), "onset of contact", jac)
        if not br.points[-1]["T"] < ev["T"] < T:
            br.reason = f"the onset solved for at {ev['T']:.6g} is outside its bracket"
            return _done(br, t0)
        br.events.append(ev)
        br.kkt_solves += ev["kkt_solves"]
    fd, prev, retries = first, None, 0
    br.points.append(_record(T, fd))
    while T < T_stop and len(br.points) < max_points and (max_events is None or len(br.events) < max_events):
        T_next = min(T + dT, T_stop)
        pc = fd.pieces[0]
        event = None
        # predict the next structure change from the last two points
        if kind == "interval" and prev is not None:
            slope = (pc.L - prev.pieces[0].L) / (fd.T - prev.T)
            # solved for once the next step would bring the two lattices within 3 cells of each
            # other (there the fitted mesh has a cell of the lattices' distance)
            if slope > 0 and pc.L + slope * (T_next - fd.T) >= P * w - 3 * problem.mesh.h:
                event = ("p_change", fd.T + (P * w - pc.L) / slope)
        elif kind == "point" and prev is not None:
            c, c_prev = _curvature(fd), _curvature(prev)
            slope = (c - c_prev) / (fd.T - prev.T)
            if slope < 0 and c + slope * (T_next - fd.T) <= 0:
                event = ("split", fd.T - c / slope)
        if event is not None and not problem.convex and event[1] - fd.T > APPROACH and \
                (event[0] != "p_change" or P * w - pc.L > 5 * problem.mesh.h):
            # a nonconvex energy's event system has a small basin: step closer first
            T_next, event = fd.T + 0.6 * (event[1] - fd.T), None
        if event is not None:
            name = "single point → interval" if event[0] == "split" else f"P {P} → {P + 1}"
            x0_guess = pc.x0
            if prev is not None:
                x0_guess += (pc.x0 - prev.pieces[0].x0) / (fd.T - prev.T) * (event[1] - fd.T)
            last = br.events[-1] if br.events else None
            if event[0] == "p_change" and last is not None and last["event"] == f"P {P - 1} → {P}" and \
                    abs(last["T"] + w - event[1]) < 0.05:
                # the structure theorem: the next change of P one window on, x0 where it was (the
                # rod's and the simple model's to 1e-7): a far better guess than the secant
                event, x0_guess = (event[0], last["T"] + w), last["x0"]
            # u from the last fit; a nonconvex energy's from the uniform corrector's point, whose
            # boundary layers are the solution's own
            guesses = [(fd.solution.x, fd.solution.u)]
            if not problem.convex and uniform is not None:
                guesses.insert(0, (uniform.x, uniform.u))
            if event[0] == "p_change" and not problem.convex:
                # the merged atoms' forces: each event atom x0 + i takes the fit's atoms nearest it
                s = x0_guess + w * np.arange(P + 1)
                near = np.argmin(np.abs(fd.atoms[:, 0][:, None] - s[None, :]), axis=1)
                forces = np.bincount(near, weights=fd.atoms[:, 1], minlength=P + 1)
                guesses = [g + (forces,) for g in guesses]
            failure = None
            for guess in guesses:
                # a nonconvex energy's u from the uniform corrector's point first (its boundary layers
                # are the solution's own), then from the fit (the rod at P 8 → 9, 50 per turn)
                try:
                    ev, at_ev = _event(at(fd.T), event[0], x0_guess, P if event[0] == "p_change" else 1, event[1],
                                       guess, name, jac)
                    failure = None
                    break
                except FitError as exc:
                    failure = exc
            if failure is not None:
                exc = failure
                room = event[0] != "p_change" or P * w - pc.L > 3 * problem.mesh.h
                if problem.convex or retries >= 3 or not room:
                    br.reason = f"{name} near T = {event[1]:.6g} could not be solved for: {exc}"
                    return _done(br, t0)
                # a nonconvex energy's event system from too far: one step halfway closer, then again
                retries += 1
                T_next, event = fd.T + 0.5 * (event[1] - fd.T), None
        if event is not None and ev["T"] >= T_next + dT and T_next < T_stop:
            # predicted too early (a coarse mesh's secant of L): the event lies beyond this step and
            # the next; the step is taken with the structure held, and the event solved for again later
            event = None
        if event is not None:
            if not fd.T < ev["T"] < T_next + dT:
                br.reason = f"{name} solved for at {ev['T']:.6g}, outside [{fd.T:.6g}, {T_next + dT:.6g}]"
                return _done(br, t0)
            br.events.append(ev)
            br.kkt_solves += ev["kkt_solves"]
            # the new structure just past the event: x0 keeps its place, the right margin T − x1 too
            T_new = ev["T"] + 3 * problem.mesh.h
            margin = ev["T"] - (ev["x0"] + (P * w if event[0] == "p_change" else 0.0))
            P = P + 1 if event[0] == "p_change" else 1
            kind = "interval"
            pieces = [(ev["x0"], T_new - margin, P, "interval")]
            retries = 0
            try:
                if problem.convex:
                    fd, prev = fit_pieces(at(T_new), pieces, (at_ev.solution.x, at_ev.solution.u)), None
                else:
                    T_new = ev["T"] + 5 * problem.mesh.h      # (the refit refuses L within 1.5 h of P)
                    uni = Corrector(uniform).solve(at(T_new)) if uniform is not None else solve(at(T_new))
                    if not uni.success:
                        raise FitError(f"the uniform corrector failed ({uni.status})")
                    fd, prev, uniform = fit(uni, at(T_new)), None, uni
            except FitError as exc:
                br.reason = f"the structure after {name} could not be fitted at T = {T_new:.6g}: {exc}"
                return _done(br, t0)
            T = T_new
            br.points.append(_record(T, fd))
            continue
        # a step with the structure held: x0 keeps its place, T − x1 too (a point moves by dT/2);
        # not onto a T where a lattice would sit on an end chain (it could not move there): a
        # cell further on
        for _ in range(4):
            d = T_next - fd.T
            if prev is not None:
                # the lattices' secant from the last two points (x0 drifts with T for the rod)
                q = prev.pieces[0]
                v0, v1 = (pc.x0 - q.x0) / (fd.T - prev.T), (pc.x1 - q.x1) / (fd.T - prev.T)
                pieces = [(pc.x0 + v0 * d, pc.x1 + v1 * d, P, kind)]
            elif kind == "point":
                pieces = [(pc.x0 + d / 2, pc.x0 + d / 2, 1, "point")]
            else:
                pieces = [(pc.x0, pc.x1 + d, P, "interval")]
            if _clear(T_next, pieces, w, problem.mesh.h) or T_next >= T_stop:
                break
            T_next = min(T_next + problem.mesh.h, T_stop)
        try:
            if problem.convex:
                nxt = fit_pieces(at(T_next), pieces, (fd.solution.x, fd.solution.u), counts=fd.counts,
                                 jacobian=fd.jacobian)
            else:
                # a nonconvex energy's fitted system is steep in the offsets (the rod at T = 3.8, 100
                # per turn: dr/dx0 ≈ 250–550, Newton fails 1e-4 from the root): each step is the
                # uniform mesh's corrector from the last uniform point, then its refit
                uni = Corrector(uniform).solve(at(T_next)) if uniform is not None else solve(at(T_next))
                if not uni.success:
                    raise FitError(f"the uniform corrector failed ({uni.status})")
                nxt = fit(uni, at(T_next))
                uniform = uni
        except FitError as exc:
            br.reason = f"the fitted step to T = {T_next:.6g} failed: {exc}"
            return _done(br, t0)
        npc = nxt.pieces[0]
        if nxt.min_weight <= 0 or _violated(nxt) or (kind == "interval" and not (P - 1) * w < npc.L <= P * w):
            br.reason = (f"the structure ({kind}, P = {P}) does not hold at T = {T_next:.6g} and no event was "
                         f"predicted (min weight {nxt.min_weight:.3g}, violation {nxt.violation:.2g}, L = {npc.L:.6g})")
            return _done(br, t0)
        br.kkt_solves += nxt.kkt_solves
        prev, fd, T = fd, nxt, T_next
        br.points.append(_record(T, fd))
        if progress is not None:
            progress(br)
    br.reason = "reached T_stop" if T >= T_stop else \
        f"max_events ({max_events}) reached" if max_events is not None and len(br.events) >= max_events else \
        f"max_points ({max_points}) reached"
    return _done(br, t0)


def _done(br: FittedBranch, t0: float) -> FittedBranch:
    br.seconds = time.perf_counter() - t0
    return br


# ---- ``rodopt continue --param domain.T`` on the fitted system ------------------------------

#: The step in T between the points of :func:`continue_in_T` when no ``ds`` is given (the events
#: are solved for wherever they fall, not at steps; ten points per turn draw the branch).
FITTED_STEP = 0.1

#: :func:`follow_T`'s event names → (:attr:`rodopt.continuation.Event.change`, P before, P after).
_CHANGES = {"onset": ("onset", 0, 1), "split": ("split", 1, 1)}


def fitted_scope(problem: Problem, start=None, increasing: bool = True) -> str | None:
    """Why the continuation in T on the fitted system (:func:`continue_in_T`) does not apply to
    `problem`, or None when it does.

    It applies to Problem (A) with the window inequalities B(u) ≥ 0 alone (no length or
    shortening constraint, no symmetric reduction) and equal end values; to a convex problem (one
    KKT point per T: a natural-parameter continuation in T meets every point, no fold or
    bifurcation can be missed) in either direction; to a nonconvex one (the rod) in increasing T
    from a `start` solution in contact, the branch through it (its points' Morse index is
    watched: where it changes, a fold or bifurcation, the branch ends).

    Parameters
    ----------
    problem : Problem
    start : Solution, optional
        The start's solution on the uniform mesh (needed for a nonconvex problem).
    increasing : bool
        The range runs towards larger T.
    """
    if problem.kind != ">=":
        return "it has no window inequalities B(u) >= 0"
    others = [c.name for c in problem.constraints if c.name != "windows"]
    if others:
        return f"it has the constraint(s) {', '.join(others)} besides the windows"
    if problem.symmetric:
        return "it imposes the mirror symmetry (solver.symmetric)"
    if problem.u_left != problem.u_right:
        return "its end values differ"
    if problem.convex:
        return None
    if not increasing:
        return "its energy is not convex and the range runs towards smaller T"
    try:
        pieces = pieces_of(start, problem) if isinstance(start, Solution) and start.success else []
    except FitError as exc:
        return f"its energy is not convex and its start cannot be fitted ({exc})"
    if not pieces:
        return "its energy is not convex and its start is not in contact (folds and bifurcations need the " \
            "arclength continuation)"
    return None


def _certify(pt: dict, tol: float) -> tuple[bool, tuple]:
    """A fitted point's certificate: its KKT, window and offset residuals within `tol`, its atoms'
    weights positive (zero at an onset), the windows between atoms not violated beyond the
    discretization's O(h³)."""
    fd = pt["fit"]
    if fd is None:
        sol = pt["solution"]
        return bool(sol.success), (() if sol.success else ("solve",))
    failed = [k for k, v in fd.residual.items() if not v <= tol * max(1.0, float(np.abs(fd.solution.u).max()))]
    if not fd.min_weight >= -tol:
        failed.append("weights")
    if _violated(fd):
        failed.append("windows")
    return not failed, tuple(failed)


def continue_in_T(family, T_start: float, T_stop: float, start=None, *, options=None, dT: float | None = None,
                  progress=None):
    """Continue the minimizer of a convex Problem (A) in T on the structure-fitted system, as a
    :class:`~rodopt.continuation.ContinuationResult` (``rodopt continue --param domain.T``).

    :func:`follow_T` over [min, max] of the range: the continuum's events only (onset, single point
    → interval, each change of P), each solved for on the fitted system (T an unknown) at the
    problem's resolution and at half of it.  The result has one branch, its points in order from
    `T_start` (arclength s = |T − T_start|, each point on its own fitted mesh, the events among
    them as points of kind ``'event'``), each point certified on the fitted system (residuals
    within ``options.tol``, weights positive, windows between the atoms not violated beyond
    O(h³)) with its second variation on P (:func:`rodopt.continuation.stability` without the
    face: the windows between the atoms are all weakly active, and for a convex problem P's
    Morse index 0 proves stability); each event a
    :class:`~rodopt.continuation.SpecialPoint` with its :class:`~rodopt.continuation.Event`
    record (kind ``'fitted'``), whose `error` is the estimate |T − T_coarse| / 3 (at half the
    resolution; abs((n / n_c)² − 1) in place of 3 at another) against the
    continuum.

    Parameters
    ----------
    family : DomainFamily
        ``family(T)`` is the problem on the uniform shift-closed mesh of T; in the scope of
        :func:`fitted_scope`.
    T_start, T_stop : float
        The start (``--from``) and the other end (``--to``), either order.
    start : Solution, optional
        The uniform-mesh solution at the lower end of the range (its solve is not repeated).
    options : ContinuationOptions, optional
        ``tol`` (the certificate), ``max_steps`` (at most this many points), ``n_eigs`` and the
        stability's other settings.
    dT : float, optional
        The step between points (default :data:`FITTED_STEP`).
    progress : callable, optional
        Called with ``{'points', 'special_points', 'types', 'branch', 'param'}`` after each point.

    Returns
    -------
    (ContinuationResult, callable)
        The result, and ``problem_at(T)`` of its points: the problem on the fitted mesh of each
        point's T (the uniform one before contact).

    Raises
    ------
    ValueError
        The problem is outside :func:`fitted_scope`.

    Examples
    --------
    >>> import rodopt
    >>> from rodopt.continuation import DomainFamily
    >>> fam = DomainFamily(rodopt.Problem(rodopt.make_model("simple"), rodopt.make_mesh(2.5, 50)))
    >>> res, _ = continue_in_T(fam, 2.5, 5.0)
    >>> [(e.event.change, e.event.P_after, round(e.param, 4)) for e in res.events]
    [('onset', 1, 2.7288), ('split', 1, 3.6339), ('p_change', 2, 4.6339)]
    """
    from .continuation import Branch, BranchPoint, ContinuationOptions, ContinuationResult, Event, SpecialPoint
    from .continuation import stability
    opts = options if options is not None else ContinuationOptions()
    why = fitted_scope(family.problem, start, T_stop > T_start)
    if why is not None:
        raise ValueError(f"the continuation in T on the fitted system does not apply: {why}")
    convex = family.problem.convex
    t0 = time.perf_counter()
    lo, hi = min(T_start, T_stop), max(T_start, T_stop)
    step = FITTED_STEP if dT is None else float(dT)

    def tell(br: FittedBranch) -> None:
        if progress is not None:
            progress({"points": len(br.points) + len(br.events), "special_points": len(br.events),
                      "types": {"event": len(br.events)} if br.events else {}, "branch": 0,
                      "param": br.points[-1]["T"]})
    if convex:
        br = follow_T(family(lo), lo, hi, step, max_points=opts.max_steps, start_solution=start, progress=tell)
    else:
        # the branch through the start (a nonconvex energy has other minima at the same T)
        try:
            first = fit(start, family(T_start))
        except FitError as exc:
            raise ValueError(f"continuation start: the start could not be fitted on the structure-fitted system "
                             f"({exc})") from None
        br = follow_T(family(T_start), T_start, T_stop, step, max_points=opts.max_steps, start=first,
                      start_uniform=start, convex_only=False, progress=tell)
    if not br.points:
        raise ValueError(f"continuation start: the fitted continuation could not start at T = {lo:.10g}: {br.reason}")
    # the events among the points, in T
    entries = [(p["T"], 0, p) for p in br.points] + [(e["T"], 1, e) for e in br.events]
    entries.sort(key=lambda t: (t[0], t[1]))
    if T_start > T_stop:
        entries.reverse()
    sign = 1.0 if T_stop > T_start else -1.0
    points, specials, problems, cut = [], [], {}, None
    for T, is_event, rec in entries:
        if is_event:
            fd = rec["fit"]
            pt = {"fit": fd}
            prob, sol = fd.problem, fd.solution
        else:
            fd = rec["fit"]
            pt = rec
            prob, sol = (fd.problem, fd.solution) if fd is not None else (rec["problem"], rec["solution"])
        ok, failed = _certify(pt, opts.tol)
        # at an event the lattices merge (fewer atoms, fewer strongly active windows): P is larger and
        # a nonconvex energy's Hessian may be negative on it, while the cone (the weakly active windows
        # between the atoms) excludes those directions; there the face and the cone are computed
        st = stability(prob, sol, opts, face=bool(is_event and not convex))
        last = next((q for q in reversed(points) if q.kind != "event"), None)
        if not convex and not is_event and last is not None and st.morse_index != last.stability.morse_index:
            # a fold or a bifurcation between the two points: the natural-parameter steps do not
            # follow it (the arclength continuation cell by cell of the mesh does); the branch ends
            cut = (f"the Morse index changes from {last.stability.morse_index} to {st.morse_index} between "
                   f"λ = {last.param:.10g} and {T:.10g} (a fold or a bifurcation, which the fitted "
                   f"natural-parameter continuation does not follow)")
            break
        problems[float(T)] = prob
        special = None
        if is_event:
            change, P0, P1 = _CHANGES.get(rec["kind"], ("p_change", rec["P"], rec["P"] + 1))
            ev = Event("fitted", float(rec["T"]), float(rec["error"]), change=change, P_before=P0, P_after=P1,
                       x0=float(rec["x0"]), coarse=float(rec["T_coarse"]), coarse_per_turn=int(rec["per_turn_coarse"]),
                       richardson=float(rec["T_richardson"]))
            special = len(specials)
            specials.append(SpecialPoint("event", float(T), 0, len(points), abs(T - T_start), float(sol.energy),
                                         float(rec["error"]), opts.locate_tol, u=sol.u, detail=ev.words(), event=ev))
        kind = "start" if not points else "event" if is_event else "regular"
        points.append(BranchPoint(param=float(T), s=abs(T - T_start), u=sol.u, force=sol.force, B=sol.B,
                                  active=sol.force > 0, energy=float(sol.energy), dparam_ds=sign, stability=st,
                                  certified=ok, failed=failed, newton_iterations=int(sol.iterations), kind=kind,
                                  special=special, mesh=prob.mesh, windows=prob.windows))
    if len(points) > 1 and points[-1].kind == "regular":
        points[-1] = replace(points[-1], kind="end")
    if cut is not None:
        end = cut
    elif br.reason == "reached T_stop":
        end = f"reached λ = {T_stop:.10g}"
    else:
        end = (f"the point limit ({opts.max_steps} points)" if br.reason.startswith("max_points") else br.reason) + \
            f" at λ = {br.reached:.10g}"
        if T_start > T_stop:
            end += f" (followed from the lower end λ = {lo:.10g} upwards: the start was not reached)"
    ends = ("start", end)
    branch = Branch(0, points, ends=ends)
    res = ContinuationResult([branch], specials, points[0].mesh if points else family(T_start).mesh,
                             points[0].windows if points else family(T_start).windows, (lo, hi), opts,
                             seconds=time.perf_counter() - t0)

    def problem_at(T: float) -> Problem:
        got = problems.get(float(T))
        return got if got is not None else family(T)
    return res, problem_at
