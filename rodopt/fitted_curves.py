"""Two-parameter curves with T as a key, on the structure-fitted system.

Why.  :func:`rodopt.twoparam.trace_special_point` runs on one fixed mesh, so it cannot move T;
and on the uniform shift-closed mesh the contact structure changes at every node an atom
crosses, so a curve of the continuum's events would be a staircase with O(h) steps.  On the
structure-fitted system (:mod:`rodopt.fitted`) an onset, a point → interval change or a change
of P is one square system with T as an unknown (:func:`rodopt.fitted.fit_event`), O(h²) from the
continuum's event and smooth in the model's parameters.

What.  :func:`trace_fitted_event` locates the event along T at the start value p₀ of the other
parameter (:func:`rodopt.fitted_continuation.follow_T`, convex problems), then follows it by
natural continuation in that parameter: each point one ``fit_event`` started from a secant
prediction (T and x0 from the last two points; u, the atoms' forces and the offsets' Jacobian
from the last point), and the same solve at half the resolution, from which the error estimate
against the continuum, ``abs(T − T_coarse) / 3`` (the measured order is 2), and Richardson's value
``T + (T − T_coarse) / 3`` (where the half-resolution solve does not converge, two thirds or twice
the resolution, with the factor 1 / ((n / n_c)² − 1); a point whose guess from the last point
fails is tried again from a uniform solve at its predicted T).  The step grows by ``CurveOptions.grow`` after a success and halves
after a failure, down to ``ds_min``.  Every point is checked after the fact: atoms' weights not
negative (the onset's, 0 by construction, aside), the windows between the atoms not violated
beyond O(h³).

Either key may be T: with T as KEY (λ) the curve is T*(p) over p ∈ range of KEY2; with T as KEY2
(μ) the event is located along T over KEY2's range at KEY = its start value and followed in KEY
over its range, stopping where T leaves KEY2's range (the curve is traced as a graph over the
parameter either way; its stated error is then the T estimate times ``abs(dp/dT)`` from the
curve's own secant).

Scope: that of :func:`rodopt.fitted_continuation.follow_T` for the location (a convex problem,
equal end values, windows only, T increasing or decreasing along KEY) and of
:func:`rodopt.fitted.fit_event` for the curve: the events ``'onset'``, ``'interval'`` and
``'p-change'`` (the first met along T); no folds or bifurcations (a convex problem has none).
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Callable

import numpy as np

from .fitted import FitError, fit_event
from .fitted_continuation import follow_T
from .mesh import make_mesh
from .transcribe import Problem
from .twoparam import CurveOptions, EventCurve

__all__ = ["FITTED_EVENTS", "trace_fitted_event"]

#: The events a fitted curve follows, and fit_event's name of each.
FITTED_EVENTS = {"onset": "onset", "interval": "split", "p-change": "p_change"}

#: follow_T's names of the events (its FittedBranch.events[...]["event"]).
_FOLLOW_NAMES = {"onset": "onset of contact", "interval": "single point → interval"}

#: The windows between a fitted event's atoms may dip by the discretization's O(h³): a point whose
#: violation exceeds VIOLATION · h³ · max(1, max|u|), or whose weights are below −WEIGHT_TOL, is
#: not the event of a minimizer (the structure assumed is wrong there) and ends the curve.
VIOLATION, WEIGHT_TOL = 1.0, 1e-8


def _located(problem_at: Callable, event: str, p0: float, T_from: float, T_to: float, dT: float,
             name: str | None = None, convex_only: bool = True):
    """The first `event` along T from T_from towards T_to at p₀ (follow_T's event record) or None;
    with `name` the event of that follow_T name (e.g. ``'P 3 → 4'``)."""
    lo, hi = min(T_from, T_to), max(T_from, T_to)
    want = None if name is not None or T_to < T_from else {"onset": 1, "interval": 2, "p-change": 3}[event]
    br = follow_T(problem_at(p0, lo), lo, hi, dT, max_events=want, convex_only=convex_only)
    match = [e for e in br.events if (e["event"] == name if name is not None else
                                      e["event"].startswith("P ") if event == "p-change" else
                                      e["event"] == _FOLLOW_NAMES[event])]
    if not match:
        return None, br
    return (match[0] if T_to >= T_from else match[-1]), br


def _event_P(record: dict, event: str) -> int:
    return int(record["event"].split()[1]) if event == "p-change" else 1


def _solve_point(problem_at, kind: str, p: float, T: float, x0: float, P: int, guess, jac: dict, tol: float):
    """fit_event at p (from T, x0 and `guess`) at the problem's resolution and at a second one:
    half of it, else two thirds, else twice it (the rod's fitted KKT Newton fails at 25 and 33
    per turn for α ∈ [0.515, 0.54], P 2 → 3, and converges at 50)."""
    from .corrector import default_method
    fine_p = problem_at(p, T)
    n = fine_p.mesh.per_turn
    fine = fit_event(fine_p, kind, x0, P, T, guess, tol=tol, jacobian=jac.get("fine"))
    tries = tuple(dict.fromkeys((max(2, n // 2), max(2, (2 * n) // 3), 2 * n)))
    for k, n_c in enumerate(tries):
        coarse_p = replace(problem_at(p, fine.T), mesh=make_mesh(fine.T, n_c, fine_p.mesh.window))
        try:
            coarse = fit_event(coarse_p, kind, fine.pieces[0].x0, P, fine.T, (fine.solution.x, fine.solution.u),
                               tol=tol, jacobian=jac.get("coarse") if k == 0 else None)
            break
        except FitError:
            # from the fine solution the coarse KKT Newton may fail for a nonconvex energy: u
            # from the coarse uniform mesh's own solve
            uni = default_method(coarse_p).solve(coarse_p)
            try:
                if not uni.success:
                    raise FitError(f"the coarse uniform solve failed ({uni.status})")
                coarse = fit_event(coarse_p, kind, fine.pieces[0].x0, P, fine.T, (uni.x, uni.u), tol=tol)
                break
            except FitError:
                if n_c == tries[-1]:
                    raise
    jac["fine"] = fine.jacobian
    jac["coarse"] = coarse.jacobian if n_c == max(2, n // 2) else None
    return fine, coarse, n_c


def _bad(fd, kind: str) -> str:
    """Why the fitted event `fd` is not an event of the minimizers ('' if it is)."""
    h = fd.problem.mesh.h
    if kind != "onset" and fd.min_weight < -WEIGHT_TOL:
        return f"an atom's weight is negative ({fd.min_weight:.3g})"
    if fd.violation > VIOLATION * h ** 3 * max(1.0, float(np.abs(fd.solution.u).max())):
        return f"a window between the atoms is violated by {fd.violation:.2g}"
    return ""


def trace_fitted_event(problem_at: Callable[[float, float], Problem], event: str, p_range, T_range, p0: float,
                       T_from: float, T_to: float, *, key: str = "domain.T", key2: str = "mu",
                       T_is_key: bool = True, options: CurveOptions | None = None, dT: float = 0.1,
                       tol: float = 1e-11, name: str | None = None, convex_only: bool = True) -> EventCurve:
    """Trace a contact event in the (p, T) plane on the structure-fitted system.

    Parameters
    ----------
    problem_at : callable
        (p, T) ↦ :class:`~rodopt.transcribe.Problem` on the uniform shift-closed mesh of T (its
        nodes per turn the resolution; half of it gives the error estimate).
    event : {'onset', 'interval', 'p-change'}
        The first of its kind met along T.
    p_range, T_range : (float, float)
        The curve stays in them (it ends where it leaves one).
    p0 : float
        The parameter's value at which the event is located along T.
    T_from, T_to : float
        The event is searched along T from T_from towards T_to (either way).
    key, key2 : str
        The names of λ and μ in the curve (:class:`~rodopt.twoparam.EventCurve`): with
        `T_is_key` λ is T and μ the parameter, else λ is the parameter and μ is T.
    options : CurveOptions, optional
        ``ds``, ``ds_min``, ``ds_max`` (fractions of the width of `p_range`), ``grow`` and
        ``max_points`` apply.
    dT : float
        follow_T's step in T while locating.
    tol : float
        Of the fitted system's equations (:func:`rodopt.fitted.fit_event`).
    name : str, optional
        Take the located event of this follow_T name (``'P 3 → 4'``) instead of the first of its kind.
    convex_only : bool
        follow_T's: False lets a nonconvex problem be located (follow_T's steps are then the
        uniform corrector's, refitted); the located event is solved again from a uniform solve
        at its T and must come back to the same T (within 10 times its error estimate), else the
        location fails.

    Returns
    -------
    EventCurve
        ``method='fitted'``; ``error`` the estimate against the continuum; the :attr:`extra`
        columns ``x0``, ``T_coarse``, ``per_turn_coarse``, ``T_richardson``, ``error_T``;
        ``cost`` the KKT solves per point (both resolutions).

    Raises
    ------
    RuntimeError
        No such event along T at p₀, or its fitted system does not converge there.

    Examples
    --------
    The onset of b = (u + c)²/2 (a = ½, ends 1) over c ∈ [0.5, 2] (closed form
    2 arccosh(2 (1 + c) sinh(½) / c)):

    >>> import numpy as np
    >>> from rodopt import Problem, make_mesh, make_model
    >>> at = lambda c, T: Problem(make_model("custom", {"c": c}, a="1/2", b="(u+c)^2/2"),
    ...                           make_mesh(T, 50), 1.0, 1.0)
    >>> curve = trace_fitted_event(at, "onset", (0.5, 2.0), (1.5, 5.0), 1.0, 1.5, 5.0, key2="c")
    >>> exact = 2 * np.arccosh(2 * (1 + curve.mu) * np.sinh(0.5) / curve.mu)
    >>> bool(np.abs(curve.lam - exact).max() < 1e-4)
    True
    """
    t_start = time.perf_counter()
    opts = options or CurveOptions()
    if event not in FITTED_EVENTS:
        raise ValueError(f"trace_fitted_event: event {event!r}; on the fitted system: {', '.join(FITTED_EVENTS)}")
    kind = FITTED_EVENTS[event]
    p_lo, p_hi = sorted(map(float, p_range))
    T_lo, T_hi = sorted(map(float, T_range))
    M = p_hi - p_lo
    try:
        rec, br = _located(problem_at, event, p0, T_from, T_to, dT, name, convex_only)
    except FitError as exc:
        raise RuntimeError(f"the {event} could not be located along T from {T_from:g} to {T_to:g} at {p0:g}: "
                           f"{exc}") from None
    if rec is None:
        raise RuntimeError(f"no {event} along T from {T_from:g} towards {T_to:g} at {p0:g} (the search ended: "
                           f"{br.reason}; events met: {[e['event'] for e in br.events] or 'none'})")
    P = _event_P(rec, event)
    # the event again, with its solution kept (follow_T keeps the record only): u from the
    # uniform mesh's solve at the located T
    from .corrector import default_method
    p_at = problem_at(p0, rec["T"])
    sol = default_method(p_at).solve(p_at)
    jac: dict = {}
    try:
        fine, coarse, n_c = _solve_point(problem_at, kind, p0, rec["T"], rec["x0"], P, (sol.x, sol.u), jac, tol)
    except FitError as exc:
        raise RuntimeError(f"the fitted {event} at {p0:g} did not converge from T = {rec['T']:.8g}: {exc}") from None
    if abs(fine.T - rec["T"]) > max(10 * rec["error"], 1e-8):
        # a nonconvex problem's uniform solve may be on another branch (the same event comes back
        # within O(h²), not exactly: the fitted mesh's arcs are divided as at the T guess)
        raise RuntimeError(f"the fitted {event} at {p0:g} came back at T = {fine.T:.10g}, not at the located "
                           f"{rec['T']:.10g}")
    first = _row(p0, fine, coarse, n_c)
    detail = (f"{rec['event']} at T = {fine.T:.10g} ({key2 if T_is_key else key} = {p0:g}), fitted at "
              f"{fine.problem.mesh.per_turn} and {n_c} per turn; located by follow_T")
    halves = {}
    for sign in (-1, +1):
        if (sign < 0 and p0 <= p_lo) or (sign > 0 and p0 >= p_hi):
            halves[sign] = ([], "the start is the end of the range")
            continue
        rows, reason = [], f"{opts.max_points} points"
        hist = [first]
        local = dict(jac)
        dp = opts.ds * M
        why = ""
        while len(rows) < opts.max_points:
            if dp < opts.ds_min * M:
                reason = f"the fitted event did not converge near {hist[-1]['p']:.8g} ({why})"
                break
            last = hist[-1]
            p = min(max(last["p"] + sign * dp, p_lo), p_hi)
            if len(hist) >= 2:
                q = hist[-2]
                slope_T = (last["T"] - q["T"]) / (last["p"] - q["p"])
                slope_x = (last["x0"] - q["x0"]) / (last["p"] - q["p"])
            else:
                slope_T = slope_x = 0.0
            T_pred = last["T"] + slope_T * (p - last["p"])
            x0_pred = last["x0"] + slope_x * (p - last["p"])
            fd = last["fitted"]
            guess = (fd.solution.x, fd.solution.u, fd.atoms[:, 1])
            f_ = None
            for attempt in ("chain", "uniform"):
                try:
                    if attempt == "uniform":
                        # the last point's u failed as a guess (a nonconvex energy's KKT Newton has a
                        # small basin: the rod at α = 0.5148, P 2 → 3): u from a solve of the uniform
                        # mesh at the predicted T
                        from .corrector import default_method
                        pp = problem_at(p, T_pred)
                        uni = default_method(pp).solve(pp)
                        if not uni.success:
                            break
                        guess, local = (uni.x, uni.u), {}
                    f_, c_, n_c = _solve_point(problem_at, kind, p, T_pred, x0_pred, P, guess, local, tol)
                    why = _bad(f_, kind)
                    break
                except FitError as exc:
                    f_, why = None, str(exc)
            if f_ is None:
                dp *= 0.5
                local = dict(jac)
                continue
            if why:
                reason = f"the structure does not hold at {p:.8g}: {why}"
                break
            row = _row(p, f_, c_, n_c)
            if not T_lo <= row["T"] <= T_hi:
                reason = f"T left [{T_lo:g}, {T_hi:g}] (T = {row['T']:.8g} at {p:.8g})"
                break
            rows.append(row)
            hist.append(row)
            if p in (p_lo, p_hi):
                reason = f"reached {p:g}, the end of the range"
                break
            dp = min(dp * opts.grow, opts.ds_max * M)
        halves[sign] = (rows, reason)
    rows = list(reversed(halves[-1][0])) + [first] + halves[+1][0]
    p = np.array([r["p"] for r in rows])
    T = np.array([r["T"] for r in rows])
    err_T = np.array([r["error"] for r in rows])
    if T_is_key:
        mu, lam, err = p, T, err_T
    else:
        # the T estimate as an error in p at fixed T, by the curve's own slope dp/dT
        slope = np.gradient(p, T) if p.size > 1 else np.full(1, np.nan)
        mu, lam, err = T, p, err_T * np.abs(slope)
    extra = {"x0": np.array([r["x0"] for r in rows]), "T_coarse": np.array([r["T_coarse"] for r in rows]),
             "per_turn_coarse": np.array([r["per_turn_coarse"] for r in rows], float),
             "T_richardson": np.array([r["T_richardson"] for r in rows]), "error_T": err_T}
    return EventCurve(
        kind=event, key=key, key2=key2, mu=mu, lam=lam, error=err, energy=np.array([r["energy"] for r in rows]),
        tolerance=tol, method="fitted", cost=np.array([r["cost"] for r in rows], int),
        windows=np.full(len(rows), -1, int), u=np.zeros((len(rows), 0)), start=len(halves[-1][0]),
        ends=(halves[-1][1], halves[+1][1]), detail=detail, seconds=time.perf_counter() - t_start, extra=extra,
        fitted=tuple(r["fitted"] for r in rows))


def _row(p: float, fine, coarse, n_c: int) -> dict:
    # O(h²): T_h = T* + C h², so T − T* ≈ (T − T_coarse) / ((n / n_c)² − 1): 3 at half the
    # resolution, −3/4 at twice it (the second solve is then the finer one)
    q = (fine.problem.mesh.per_turn / n_c) ** 2 - 1.0
    return {"p": float(p), "T": fine.T, "x0": fine.pieces[0].x0, "T_coarse": coarse.T, "per_turn_coarse": n_c,
            "error": abs(fine.T - coarse.T) / abs(q), "T_richardson": fine.T + (fine.T - coarse.T) / q,
            "energy": fine.energy, "cost": fine.kkt_solves + coarse.kkt_solves, "fitted": fine}


# ---- the configuration's curves (rodopt.api.trace_event with domain.T as a key) --------------

def check_fitted_keys(cfg, key: str, key2: str, event: str, method: str) -> None:
    """Refuse what a fitted curve cannot trace (``rodopt continue --event`` with ``domain.T``).

    One key is ``domain.T``, the other any key a two-parameter continuation takes
    (:func:`rodopt.build.check_continuation_key`); the event one of :data:`FITTED_EVENTS`; the
    method ``'auto'``; the problem in the fitted discretization's scope (``'>='`` windows alone,
    no ``solver.symmetric``) and convex (the location along T is a natural continuation).

    Raises
    ------
    ConfigError
    """
    from .build import T_KEY, build_problem, check_continuation_key
    from .config import ConfigError
    if key == key2:
        raise ConfigError(f"--param2 {key2}: the same key as --param; a two-parameter continuation needs two "
                          f"different keys")
    t_opt, o_opt = ("--param", "--param2") if key == T_KEY else ("--param2", "--param")
    other = key2 if key == T_KEY else key
    check_continuation_key(cfg, T_KEY, t_opt, mesh=True)
    check_continuation_key(cfg, other, o_opt, mesh=False)
    if event not in FITTED_EVENTS:
        raise ConfigError(f"--event {event}: with {T_KEY} as a key the curve runs on the structure-fitted system, "
                          f"which traces the contact events {', '.join(FITTED_EVENTS)} (a {event} needs one "
                          f"fixed mesh: continue in two other keys)")
    if method != "auto":
        raise ConfigError(f"--method {method}: with {T_KEY} as a key the curve runs on the structure-fitted system "
                          f"(method auto only)")
    problem = build_problem(cfg)
    if problem.kind != ">=" or [c.name for c in problem.constraints if c.name != "windows"] or problem.symmetric:
        raise ConfigError(f"{o_opt} {other}: a curve in {T_KEY} runs on the structure-fitted system, which needs "
                          f"the window constraint B(u) >= 0 alone and no solver.symmetric")
    if not problem.convex:
        raise ConfigError(f"model {cfg.model.name!r}: a curve in {T_KEY} locates its event by a natural "
                          f"continuation in T, which needs a convex problem (this one is not)")


def fitted_family2(cfg, key: str, key2: str):
    """``problem_at2(λ, μ)`` of the keys `key` (λ) and `key2` (μ), one of them ``domain.T``: the
    problem of the other key's value on the uniform shift-closed mesh of T (the configuration's
    nodes per turn and window)."""
    from .build import T_KEY, continuation_family
    other = key2 if key == T_KEY else key
    family = continuation_family(cfg, other)
    base = family(float(_value(cfg, other)))
    n, w = base.mesh.per_turn, base.mesh.window

    def problem_at2(lam: float, mu: float) -> Problem:
        p, T = (mu, lam) if key == T_KEY else (lam, mu)
        return replace(family(float(p)), mesh=make_mesh(float(T), n, w))

    return problem_at2


def _value(cfg, key):
    from .build import config_value
    return config_value(cfg, key)


def trace_config_curve(problem_at2, event: str, key: str, key2: str, range_, range2, mu0: float,
                       options: CurveOptions | None = None) -> EventCurve:
    """The curve of :func:`rodopt.api.trace_event` with ``domain.T`` as KEY or KEY2.

    With T as KEY the event is located along T from ``range_[0]`` towards ``range_[1]`` at
    KEY2 = μ₀ and followed over KEY2 ∈ `range2` (the curve T*(KEY2)).  With T as KEY2 it is
    located along T over `range2` (from its lower end up) at KEY = ``range_[0]``, and followed in
    KEY over `range_` while T stays in `range2` (the curve KEY*(T), traced as a graph over KEY).
    """
    from .build import T_KEY
    if key == T_KEY:
        at = lambda p, T: problem_at2(T, p)          # noqa: E731
        return trace_fitted_event(at, event, range2, range_, mu0, range_[0], range_[1], key=key, key2=key2,
                                  T_is_key=True, options=options)
    at = lambda p, T: problem_at2(p, T)              # noqa: E731
    return trace_fitted_event(at, event, range_, range2, range_[0], min(range2), max(range2), key=key, key2=key2,
                              T_is_key=False, options=options)
