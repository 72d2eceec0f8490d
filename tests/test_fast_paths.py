"""The short cuts a sweep point takes give the same answers as the long way round."""

import numpy as np
import pytest
import xarray as xr

import rodopt
from rodopt.build import build_problem
from rodopt.config import Config
from rodopt import Problem, SolverOptions, make_mesh, make_model
from rodopt.analysis import measure
from rodopt.api import _quadratic_minimizer, measure_contact, unconstrained_min_window
from rodopt.corrector import Corrector
from rodopt.kkt import polish
from rodopt.io import analysis_summary, load, solution_dataset, write_solution
from rodopt.mesh import window_integrals
from rodopt.solve import solve_problem
from rodopt.tolerances import Tolerances

SIMPLE = make_model("simple")


def solved(T, per_turn=100):
    p = Problem(SIMPLE, make_mesh(T, per_turn))
    return p, solve_problem(p, SolverOptions())


@pytest.mark.parametrize("T", [4.0, 20.0])
def test_the_unconstrained_minimizer_of_a_quadratic_model_is_one_linear_solve(T):
    p, s = solved(T)
    free = solve_problem(p.unconstrained(), SolverOptions(max_iter=500))
    u = _quadratic_minimizer(p.unconstrained(), s.u)
    assert u is not None and np.abs(u - free.u).max() < 1e-8
    B_ipopt = float(window_integrals(free.x, free.u, p.mesh.pairs, free.zeta).min())
    assert unconstrained_min_window(p, s) == pytest.approx(B_ipopt, abs=1e-8) and B_ipopt < -0.4


@pytest.mark.slow
def test_a_model_flagged_quadratic_that_is_not_falls_back_to_ipopt():
    # |u - 0.5| is not quadratic (a kink that u crosses): the Newton step leaves a gradient
    p = build_problem(Config.from_dict({"model": {"name": "custom", "a": "1/2", "b": "(u+1)^2/2 + abs(u - 0.5)"},
                                        "domain": {"T": 6.0}, "mesh": {"per_turn": 40}}))
    s = solve_problem(p, SolverOptions())
    assert s.u.min() < 0.5 < s.u.max()
    assert _quadratic_minimizer(p.unconstrained(), s.u) is None


def test_the_fast_writer_writes_the_dataset_xarray_writes(tmp_path):
    """The hand-written HDF5 file is a netCDF-4 file: netCDF-C (the netCDF4 package), xarray
    with either engine and h5netcdf read back the dataset xarray itself writes — dimensions,
    variables, values, variable and global attributes.  Files are compared as files, not by one
    library version's private HDF5 layout."""
    netCDF4 = pytest.importorskip("netCDF4")
    s = rodopt.solve({"domain": {"T": 6.0}, "mesh": {"per_turn": 40}})
    an = rodopt.analyze(s)
    ref_ds = solution_dataset(s, an, {"k": 1})
    ref_ds.to_netcdf(tmp_path / "ref.nc", engine="h5netcdf")
    write_solution(tmp_path / "new.nc", s, an, {"k": 1})
    for engine in ("h5netcdf", "netcdf4"):
        with xr.open_dataset(tmp_path / "ref.nc", engine=engine) as a, \
                xr.open_dataset(tmp_path / "new.nc", engine=engine) as b:
            assert a.load().identical(b.load()), engine
            assert all(np.isnan(b[k].encoding["_FillValue"]) for k in b.data_vars), engine
    assert load(tmp_path / "new.nc").energy == s.energy

    def contents(path):
        # what netCDF-C itself sees: dimensions, each variable's dimensions, dtype, values and
        # attributes, and the global attributes
        with netCDF4.Dataset(path) as nc:
            nc.set_auto_mask(False)
            dims = {k: len(d) for k, d in nc.dimensions.items()}
            var = {k: (v.dimensions, v.dtype.str, np.asarray(v[:]), {a: v.getncattr(a) for a in v.ncattrs()})
                   for k, v in nc.variables.items()}
            return dims, var, {a: nc.getncattr(a) for a in nc.ncattrs()}
    d_ref, v_ref, g_ref = contents(tmp_path / "ref.nc")
    d_new, v_new, g_new = contents(tmp_path / "new.nc")
    assert d_new == d_ref and sorted(v_new) == sorted(v_ref)
    assert d_new == {d: n for d, n in ref_ds.sizes.items()}
    for k, (dims, dtype, values, attrs) in v_ref.items():
        nd, nt, nv, na = v_new[k]
        assert nd == dims and nt == dtype, k
        np.testing.assert_array_equal(nv, values, err_msg=k)
        assert sorted(na) == sorted(attrs) and all(np.all(na[a] == attrs[a]) or (np.all(np.isnan(na[a]))
                                                   and np.all(np.isnan(attrs[a]))) for a in attrs), k
    # the global attributes (the run's records); _NCProperties names the writing library, not content
    assert {a: g_new[a] for a in g_new if a != "_NCProperties"} == {a: g_ref[a] for a in g_ref if a != "_NCProperties"}


def test_a_corrector_point_is_its_own_polished_measure():
    p, prev = solved(12.0)
    q = Problem(SIMPLE, make_mesh(12.5, 100))
    c = Corrector(prev).solve(q)
    assert c.method == "corrector"
    given = measure(q, c)
    # polishing it anyway: one Newton solve, no change of the active set, the same atoms
    kk = polish(q, c.u, c.force, Tolerances.for_solution(c.tol, c.x, c.u, c.zeta, h=q.mesh.h))
    assert given.kkt.iterations == 0 and kk.converged and not kk.active_set_changes
    assert given.atoms.shape == (18, 3)
    # the windows inside an atom are degenerate: the two active sets differ by a window at some
    # atoms and split its weight differently, within the weights' discretization error
    other = measure(q, c, kkt=kk).atoms
    assert np.abs(given.atoms[:, 0] - other[:, 0]).max() < 0.1 * q.mesh.h
    assert np.abs(given.atoms[:, 1] - other[:, 1]).max() < 1e-3 * given.atoms[:, 1].max()


@pytest.mark.slow
def test_where_the_polish_cycles_the_corrector_measures_and_the_case_is_never_none():
    # one cell before a P change the polish's rounds cycled (400-600 windows in and out) and
    # every atom went to the diffuse mass, which summary.json called case "none"
    # whether the plain polish cycles here depends on rounding; what must hold on every machine:
    # a polish that did not converge never yields a case "none", and the full path resolves it
    p, s = solved(38.625)
    plain = measure(p, s)
    if not plain.kkt.converged:
        assert analysis_summary(plain)["contact"]["case"] == "unresolved"
    else:
        assert analysis_summary(plain)["contact"]["case"] == "interval"
    an = measure_contact(p, s)
    c = analysis_summary(an)["contact"]
    assert an.kkt.converged and c["case"] == "interval" and c["P"] == 35
    assert an.diffuse_mass <= 1e-6 * an.force.sum()
    full = rodopt.analyze(s, p)
    assert full.certificate.passed and full.theory_passed is True
    # X and Y atoms 0.97 h apart: one run of windows each, so the count is not judged, and says why
    ac = full.theory["atom_count"]
    assert not ac.applicable and "closer than" in ac.reason
    assert full.theory["g_values"].applicable and full.theory["g_values"].passed


def test_a_convex_qp_is_solved_from_a_coarse_mesh_and_everything_else_by_ipopt():
    from rodopt.corrector import COARSE_MAX_NODES, FromCoarse, default_method
    from rodopt.methods import Direct
    p = Problem(SIMPLE, make_mesh(20.0, 100))
    assert isinstance(default_method(p), FromCoarse)
    s = rodopt.solve(p)
    ipopt = solve_problem(p, SolverOptions())
    assert s.method == "coarse→corrector" and s.status == "Corrector_Succeeded"
    # the exact discrete KKT point: at or below IPOPT's energy, by IPOPT's own error
    assert -1e-8 <= (s.energy - ipopt.energy) / ipopt.energy <= 1e-12
    assert np.abs(s.u - ipopt.u).max() < 1e-4          # IPOPT's u is off by ~√tol near the contact set
    assert s.force.sum() == pytest.approx(ipopt.force.sum(), rel=1e-6)
    # not a convex QP, a coarse mesh, a box: IPOPT
    rod = Problem(make_model("rod", {"r": 2.0, "alpha": 0.5}), make_mesh(6.0, 100))
    assert isinstance(default_method(rod), Direct)
    assert isinstance(default_method(Problem(SIMPLE, make_mesh(20.0, 40))), Direct)
    # no size cap: a long rod takes the corrector too
    assert COARSE_MAX_NODES is None
    assert isinstance(default_method(Problem(SIMPLE, make_mesh(400.0, 100))), FromCoarse)
    assert isinstance(default_method(Problem(SIMPLE, make_mesh(6.0, 100), bounds=(-2.0, 5.0))), Direct)
