import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rodopt import make_mesh, make_model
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


@settings(max_examples=60, deadline=None)
@given(T=st.floats(0.05, 12.0), per_turn=st.integers(2, 60), window=st.sampled_from([1.0, 0.5, 1.3]))
def test_windows_exact_and_mesh_symmetric(T, per_turn, window):
    m = make_mesh(T, per_turn, window)
    assert np.all(np.diff(m.x) > 0)
    assert m.is_symmetric()
    if T < window:
        assert m.pairs.shape[0] == 0
    else:
        assert window_error(m) < 1e-12 * max(1, T)
        # all window starts in [0, T - w] that are nodes are used
        n_start = np.count_nonzero(m.x <= T - window + 1e-9 * m.h)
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
