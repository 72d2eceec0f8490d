"""Typed provenance: the path a solution took and whether its multipliers are exact, never read off its name."""

from dataclasses import replace

import h5py
import numpy as np
import pytest

import rodopt
from rodopt import Direct, Exact, Problem, SolverOptions, SolvePath, make_mesh, make_model
from rodopt.analysis import measure
from rodopt.corrector import Corrector

SIMPLE = make_model("simple")


def _p(T, n=40):
    return Problem(SIMPLE, make_mesh(T, n))


@pytest.fixture(scope="module")
def chain():
    prev = Direct().solve(_p(6.0), SolverOptions())
    sol = Corrector(prev).solve(_p(6.1), SolverOptions())
    return prev, sol


def test_each_route_records_its_path_and_the_kind_of_its_multipliers(chain):
    prev, sol = chain
    assert prev.path is SolvePath.IPOPT and not prev.exact_multipliers and prev.discrete
    assert sol.success and sol.method == "corrector"
    assert sol.path is SolvePath.CORRECTOR and sol.exact_multipliers
    # a corrector that cannot take the step (no previous point) falls back to the cold method
    cold = Corrector(None).solve(_p(6.1), SolverOptions())
    assert cold.success and cold.path is SolvePath.COLD and not cold.exact_multipliers
    ex = Exact().solve(_p(6.1))
    assert ex.path is SolvePath.CLOSED_FORM and not ex.discrete


def test_the_analysis_keys_the_polish_on_the_flag_not_on_the_name(chain):
    prev, sol = chain
    p = _p(6.1)
    # renamed, the corrector's point is still taken as it is: no Newton step of the polish
    an = measure(p, replace(sol, method="renamed"))
    assert an.kkt.iterations == 0 and np.array_equal(an.kkt.force, sol.force)
    # IPOPT's point under the corrector's name is polished (its multipliers are IPOPT's)
    ip = Direct().solve(p, SolverOptions())
    an = measure(p, replace(ip, method="corrector"))
    assert an.kkt.iterations >= 1
    assert an.kkt.residual_after["max"] < an.kkt.residual_before["max"]


def test_the_path_survives_a_file_and_an_old_file_s_follows_from_its_method(chain, tmp_path):
    _, sol = chain
    f = rodopt.save(sol, tmp_path / "s.nc") or tmp_path / "s.nc"
    back = rodopt.load(f)
    assert back.path is SolvePath.CORRECTOR and back.exact_multipliers and back.method == "corrector"
    # an older file has the method only
    for method, path, exact in (("corrector", SolvePath.CORRECTOR, True), ("corrector→cold", SolvePath.COLD, False),
                                ("coarse→corrector→ipopt", SolvePath.CORRECTOR_IPOPT, False),
                                ("exact", SolvePath.CLOSED_FORM, False), ("homotopy", SolvePath.IPOPT, False)):
        with h5py.File(f, "a") as h:
            for a in ("solve_path", "exact_multipliers"):
                if a in h.attrs:
                    del h.attrs[a]
            h.attrs["method"] = method
        old = rodopt.load(f)
        assert (old.path, old.exact_multipliers) == (path, exact), method


def test_summary_json_states_the_path(tmp_path):
    import json
    cfg = rodopt.Config.from_dict({"domain": {"T": 4.5}, "mesh": {"per_turn": 30}})
    rodopt.run(cfg, tmp_path)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["method"] == "direct" and s["solve_path"] == "ipopt" and s["exact_multipliers"] is False
