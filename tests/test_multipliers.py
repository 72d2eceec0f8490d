"""Sign and scale of the window multipliers: dF/dε of the perturbed windows ζ_j − ζ_i ≥ ε."""

import numpy as np
import pytest

from rodopt import Problem, SolverOptions, make_mesh, make_model
from rodopt.solve import solve_problem
from rodopt.transcribe import transcribe

OPTS = SolverOptions(tol=1e-12)


def _setup(T, per_turn=40):
    p = Problem(make_model("simple"), make_mesh(T, per_turn))
    tr = transcribe(p)
    return p, tr, solve_problem(p, OPTS, transcription=tr)


def _perturbed(p, tr, rows, eps):
    lbg = tr.lbg.copy()
    lbg[rows] = eps
    sol = solve_problem(p, OPTS, transcription=tr, lbg=lbg)
    assert sol.success, sol.status
    return sol


def test_single_window_sensitivity_at_a_contact_point():
    # T = 3.3: one contact point; the atom sits on one window, so that window's
    # multiplier is the derivative of the energy with respect to its bound.
    p, tr, base = _setup(3.3)
    k = int(np.argmax(base.force))
    assert base.force[k] > 0.5
    for eps in (1e-5, -1e-5):
        pert = _perturbed(p, tr, tr.window_rows.start + k, eps)
        slope = (pert.energy - base.energy) / eps
        # tightening raises F at the rate f_k, relaxing lowers it at the same rate
        assert slope == pytest.approx(base.force[k], rel=1e-3)


def test_total_mass_is_the_sensitivity_to_shifting_every_window():
    # T = 6: a contact interval (degenerate active set), so single windows have kinks;
    # shifting all windows by ε has derivative Σ f_k.
    p, tr, base = _setup(6.0)
    assert base.force.sum() > 1.0
    for eps in (1e-6, -1e-6):
        pert = _perturbed(p, tr, tr.window_rows, eps)
        assert (pert.energy - base.energy) / eps == pytest.approx(base.force.sum(), rel=1e-4)


def test_forces_are_nonnegative_and_vanish_on_loose_windows():
    p, tr, base = _setup(6.0)
    assert base.force.min() > -1e-10
    k = int(np.argmax(base.B))           # the loosest window
    assert base.B[k] > 1e-2 and base.force[k] < 1e-9
    pert = _perturbed(p, tr, tr.window_rows.start + k, 1e-4)
    assert pert.energy == pytest.approx(base.energy, abs=1e-11)
