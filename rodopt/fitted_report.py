"""The contact force of a solve as the structure-fitted refit reports it (``contact.fitted`` of summary.json).

Why.  On the uniform shift-closed mesh the atoms of f sit on nodes (or split over two): the
positions ``rodopt solve`` measured are O(h) quantized, O(h²) only on average.  The refit on the
structure-fitted mesh (:func:`rodopt.fitted.fit`) puts them on nodes that move with the solution,
O(h²) in positions and weights, for a few sparse KKT solves: measured 0.02–0.3 of the solve's time
(docs/user_guide/fitted.rst).  Its error is estimated by the same structure fitted at half the
resolution (:func:`rodopt.fitted.fit_pieces`, no second solve): abs(fine − coarse) / 3, the
measured order being 2.

The record says when the refit does not apply (a constraint other than the windows, a symmetric
reduction, no contact, a piece at a change of P, the exact method's continuum solution) or is
not a solution (an atom of negative weight, a window between atoms violated beyond the
discretization's O(h³): the structure read off the uniform solve is not the solution's), and,
from its measured time, whether it cost less than the solve itself (``cheaper``).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from .fitted import FitError, fit, fit_pieces
from .mesh import make_mesh
from .solution import Solution
from .transcribe import Problem

__all__ = ["fitted_contact"]

#: A refit whose smallest weight is below −WEIGHT_TOL, or whose windows dip below
#: −VIOLATION · h³ · max(1, max|u|), is not a solution (its structure is not the solution's).
WEIGHT_TOL, VIOLATION = 1e-8, 1.0


def _not(reason: str) -> dict:
    return {"applies": False, "used": False, "reason": reason}


def fitted_contact(problem: Problem, sol: Solution) -> dict:
    """The fitted refit of `sol`: its atoms, contact set and error estimate, as a JSON-ready dict.

    Parameters
    ----------
    problem : Problem
        The problem `sol` solves (on its uniform shift-closed mesh).
    sol : Solution

    Returns
    -------
    dict
        ``applies`` (False: ``reason`` says why, nothing else); ``used`` (the refit is a
        solution: its atoms are the ones to report; else ``reason``); ``atoms`` [[position,
        weight], …] in increasing x; ``pieces`` [{x0, x1, P, kind}]; ``x0``, ``x1`` (first and last
        window start in contact); ``energy``, ``violation``, ``min_weight``; ``error``: the
        estimates ``positions``, ``weights`` (largest over the atoms), ``x0``, ``x1`` and
        ``per_turn_coarse`` (None with ``error_reason`` when the half-resolution fit fails);
        ``seconds`` (both fits), ``solve_seconds``, ``cost_ratio`` and ``cheaper``.

    Examples
    --------
    >>> import rodopt
    >>> p = rodopt.Problem(rodopt.make_model("simple"), rodopt.make_mesh(7.3, 50))
    >>> rec = fitted_contact(p, rodopt.solve(p))
    >>> rec["used"], [pc["P"] for pc in rec["pieces"]], rec["error"]["positions"] < 1e-4
    (True, [4], True)
    """
    if not sol.success:
        return _not("the solve was not successful")
    if not sol.discrete:
        return _not("the exact method's solution is the continuum's (nothing to refit)")
    if not sol.force.size or not np.any(sol.force > 0):
        return _not("no contact")
    t0 = time.perf_counter()
    try:
        fd = fit(sol, problem)
    except FitError as exc:
        return _not(str(exc))
    h = fd.problem.mesh.h
    rec = {"applies": True, "used": True, "reason": "",
           "atoms": [[float(a), float(w)] for a, w in fd.atoms],
           "pieces": [{"x0": pc.x0, "x1": pc.x1, "P": pc.P, "kind": pc.kind} for pc in fd.pieces],
           "x0": fd.pieces[0].x0, "x1": fd.pieces[-1].x1, "energy": fd.energy, "violation": fd.violation,
           "min_weight": fd.min_weight}
    if fd.min_weight < -WEIGHT_TOL:
        rec.update(used=False, reason=f"an atom's weight is negative ({fd.min_weight:.3g}): the structure read off "
                                      f"the uniform solve is not the solution's")
    elif fd.violation > VIOLATION * h ** 3 * max(1.0, float(np.abs(fd.solution.u).max())):
        rec.update(used=False, reason=f"a window between the atoms is violated by {fd.violation:.2g}")
    n_c = max(2, problem.mesh.per_turn // 2)
    err = None
    try:
        coarse = fit_pieces(replace(problem, mesh=make_mesh(problem.mesh.T, n_c, problem.mesh.window)),
                            [(pc.x0, pc.x1, pc.P, pc.kind) for pc in fd.pieces],
                            (fd.solution.x, fd.solution.u, fd.atoms[:, 1], fd.atoms[:, 0]))
        if coarse.atoms.shape != fd.atoms.shape:
            raise FitError("the half-resolution fit has another number of atoms")
        d = np.abs(fd.atoms - coarse.atoms) / 3.0
        err = {"positions": float(d[:, 0].max()), "weights": float(d[:, 1].max()),
               "x0": abs(fd.pieces[0].x0 - coarse.pieces[0].x0) / 3.0,
               "x1": abs(fd.pieces[-1].x1 - coarse.pieces[-1].x1) / 3.0, "per_turn_coarse": n_c}
    except FitError as exc:
        rec["error_reason"] = f"the half-resolution fit failed: {exc}"
    seconds = time.perf_counter() - t0
    ratio = seconds / sol.solve_seconds if sol.solve_seconds > 0 else float("inf")
    rec.update(error=err, seconds=seconds, solve_seconds=sol.solve_seconds, cost_ratio=ratio,
               cheaper=bool(ratio < 1.0))
    return rec


def fitted_line(rec: dict | None) -> str | None:
    """One line for ``rodopt solve``'s printout (None when there is no record)."""
    if rec is None:
        return None
    if not rec["applies"]:
        return f"  fitted refit: does not apply ({rec['reason']})"
    if not rec["used"]:
        return f"  fitted refit: not a solution ({rec['reason']}); the atoms above stand"
    pcs = ", ".join(f"[{p['x0']:.8f}, {p['x1']:.8f}] P {p['P']}" if p["kind"] == "interval" else
                    f"point {p['x0']:.8f}" for p in rec["pieces"])
    e = rec["error"]
    est = (f"error ≈ {e['positions']:.1e} in positions, {e['weights']:.1e} in weights (half resolution)"
           if e is not None else rec.get("error_reason", "no error estimate"))
    cost = f"{rec['cost_ratio']:.2f}× the solve" + ("" if rec["cheaper"] else ", more than the solve itself")
    return f"  fitted: contact {pcs}, {len(rec['atoms'])} atoms; {est}; refit {cost}"
