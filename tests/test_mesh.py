import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rodopt import make_mesh, make_model
from rodopt.mesh import MERGE_TOL
from rodopt.transcribe import Problem, transcribe


def window_error(m):
    return np.abs(m.x[m.pairs[:, 1]] - m.x[m.pairs[:, 0]] - m.window).max()


def test_windows_exact_at_paper_T():
    m = make_mesh(4.91635, 100)
    assert window_error(m) < 1e-13
    # every node that can start a window does, and no other does
    starts = set(m.pairs[:, 0].tolist())
    can = set(np.flatnonzero(m.x <= m.T - 1 + 1e-12).tolist())
    assert starts == can
    assert np.all(np.diff(m.x) > 0) and m.x[0] == 0 and m.x[-1] == 4.91635


@st.composite
def mesh_cases(draw):
    """(T, per_turn, window); half of them with T within 1e-6 h of a multiple of h, which a
    uniform draw of T almost never gives."""
    per_turn, window = draw(st.integers(2, 60)), draw(st.sampled_from([1.0, 0.5, 1.3]))
    T = draw(st.floats(0.05, 12.0))
    if draw(st.booleans()):
        h = window / max(1, round(per_turn * window))
        T = max(1, round(T / h)) * h + draw(st.floats(-1e-6, 1e-6)) * h
    return T, per_turn, window


@settings(max_examples=80, deadline=None)
@given(case=mesh_cases())
def test_windows_exact_and_mesh_symmetric(case):
    T, per_turn, window = case
    m = make_mesh(T, per_turn, window)
    assert np.all(np.diff(m.x) > 0)
    assert m.is_symmetric()
    if T < window:
        assert m.pairs.shape[0] == 0
    else:
        assert m.window_slack == window_error(m)
        gap = abs(T / m.h - round(T / m.h)) * m.h        # distance of T to a multiple of h
        if gap > MERGE_TOL * m.h:
            assert window_error(m) < 1e-12 * max(1, T)
        else:                                           # twins merged: only the end windows move
            assert window_error(m) <= gap + 1e-12 * max(1, T)
            inner = (m.pairs[:, 0] > 0) & (m.pairs[:, 1] < m.n - 1)
            err = np.abs(m.x[m.pairs[inner, 1]] - m.x[m.pairs[inner, 0]] - window)
            assert err.size == 0 or err.max() < 1e-12 * max(1, T)
            assert m.cells.min() > 0.5 * m.h
        # all window starts in [0, T - w] that are nodes are used
        n_start = np.count_nonzero(m.x <= T - window + MERGE_TOL * m.h)
        assert m.pairs.shape[0] == n_start


def test_window_rows_have_two_nonzeros():
    p = Problem(make_model("simple"), make_mesh(7.3, 30))
    tr = transcribe(p)
    W = tr.A[tr.window_rows]
    assert W.shape[0] == p.mesh.pairs.shape[0] > 0
    nnz = np.diff(W.indptr)
    assert np.all(nnz == 2)
    assert np.allclose(np.sort(W.data.reshape(-1, 2), axis=1), [-1, 1])


def test_symmetric_reduction_keeps_window_rows_two_nonzero():
    tr = transcribe(Problem(make_model("simple"), make_mesh(4.91635, 20), symmetric=True))
    assert np.all(np.diff(tr.A[tr.window_rows].indptr) == 2)
    assert tr.n_v == (tr.problem.mesh.n + 1) // 2


@pytest.mark.parametrize("bad", [dict(T=0), dict(T=-1), dict(T=float("nan")), dict(per_turn=1),
                                 dict(per_turn=2.5), dict(window=0)])
def test_bad_mesh_arguments_name_the_key(bad):
    args = dict(T=3.0, per_turn=10, window=1.0) | bad
    with pytest.raises(ValueError, match=r"^(domain\.T|mesh\.per_turn|constraint\.window):"):
        make_mesh(**args)


def test_window_matrix_gives_the_window_integrals():
    from rodopt.mesh import window_integrals, window_matrix
    m = make_mesh(4.91635, 23)
    u = np.random.default_rng(0).normal(size=m.n)
    W = window_matrix(m.x, m.pairs)
    assert W.shape == (m.pairs.shape[0], m.n)
    assert np.abs(W @ u - window_integrals(m.x, u, m.pairs)).max() < 1e-13


@pytest.mark.parametrize("T0", [1.0, 5.0])
@pytest.mark.parametrize("d", [-1e-7, 1e-7, 1e-6])
def test_T_a_hair_from_a_cell_boundary_solves_like_the_boundary(T0, d):
    from rodopt import solve
    ref = solve(dict(model=dict(name="simple"), domain=dict(T=T0), mesh=dict(per_turn=100)))
    s = solve(dict(model=dict(name="simple"), domain=dict(T=T0 + d), mesh=dict(per_turn=100)))
    assert s.success and "Acceptable" not in s.status, s.status
    m, m0 = make_mesh(T0 + d, 100), make_mesh(T0, 100)
    assert m.n == m0.n and m.window_slack <= abs(d) * (1 + 1e-6)
    # the energy moves like the boundary's own dF/dT (a few units) times d, not more
    assert abs(s.energy - ref.energy) < 10 * abs(d)
