"""Atomic writes, the netCDF round trip, status messages, the feasibility re-check."""

import json

import numpy as np
import pytest

from dataclasses import replace

from rodopt import Problem, Result, SolverOptions, load, make_mesh, make_model, save, solve
from rodopt.io import atomic_path, solution_dataset, summary, write_json
from rodopt.solve import checked


def test_atomic_path_leaves_nothing_when_the_writer_fails(tmp_path):
    target = tmp_path / "f.json"
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []


def test_atomic_write_replaces_the_old_file_whole(tmp_path):
    target = tmp_path / "s.json"
    write_json(target, {"a": 1})
    write_json(target, {"a": 2, "x": float("nan"), "arr": np.arange(3)})
    assert json.loads(target.read_text()) == {"a": 2, "x": None, "arr": [0, 1, 2]}
    assert [p.name for p in tmp_path.iterdir()] == ["s.json"]


def test_netcdf_round_trip(tmp_path):
    sol = solve(Problem(make_model("simple"), make_mesh(3.3, 20)))
    back = load(save(sol, tmp_path / "s.nc"))
    for k in ("x", "u", "zeta", "window_start", "window_end", "B", "force"):
        assert np.array_equal(getattr(back, k), getattr(sol, k))
    assert back.energy == sol.energy and back.result is sol.result and back.per_turn == 20
    assert summary(back)["contact"] == summary(sol)["contact"]


def test_load_refuses_foreign_and_newer_files(tmp_path):
    bad = tmp_path / "x.nc"
    bad.write_bytes(b"not a netcdf file")
    with pytest.raises(ValueError, match="cannot read"):
        load(bad)
    with pytest.raises(ValueError, match="no solution file"):
        load(tmp_path / "missing.nc")
    sol = solve(Problem(make_model("simple"), make_mesh(2.0, 10)))
    ds = solution_dataset(sol)
    ds.attrs["rodopt_format_version"] = 99
    ds.to_netcdf(tmp_path / "new.nc", engine="h5netcdf")
    with pytest.raises(ValueError, match=r"written by rodopt 0\.2\.0\.dev0 \(format 99\)"):
        load(tmp_path / "new.nc")


def test_every_result_has_advice():
    for r in Result:
        assert len(r.message) > 20
    assert "max_iter" in Result.MAX_ITER.message and "bounds" in Result.INVALID_NUMBER.message


def test_feasibility_recheck_catches_a_planted_violation():
    p = Problem(make_model("simple"), make_mesh(4.0, 20))
    sol = solve(p)
    assert sol.success and checked(p, sol).success
    u = sol.u.copy()
    u[30:35] = -5.0                                  # a dent: some windows go negative
    dented = checked(p, replace(sol, u=u, zeta=np.concatenate([[0], np.cumsum(np.diff(sol.x) * (u[1:] + u[:-1]) / 2)])))
    assert dented.result is Result.FEASIBILITY_CHECK_FAILED and dented.B.min() < 0


def test_max_iter_failure_keeps_the_last_iterate():
    sol = solve(Problem(make_model("simple"), make_mesh(6.0, 20)), SolverOptions(max_iter=3))
    assert sol.result is Result.MAX_ITER and not sol.success
    assert sol.iterations == 3 and np.all(np.isfinite(sol.u)) and sol.u[0] == 1.0
