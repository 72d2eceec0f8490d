"""The point files of a continuation in T on the structure-fitted system.

Each point of ``rodopt continue --param domain.T`` past the contact onset lives on a
:func:`rodopt.mesh.lattice_mesh` (the atoms' lattices are chains of nodes), not on the uniform mesh
its config builds.  Its file stores the residues and counts of that mesh (``mesh_kind``,
``mesh_lattice_residues``, ``mesh_lattice_counts``); ``rodopt check`` and ``rodopt plot`` build it
again from them and analyse the point on it, and refuse a file whose nodes are not the mesh its
attributes describe.
"""

import math

import h5py
import numpy as np
import pytest

from rodopt.cli import main
from rodopt.io import load, read_branches
from rodopt.mesh import lattice_mesh, make_mesh

T_ON = 2 * math.acosh(4 * math.sinh(0.5))
T_C = 1 + 2 * math.log(2 + math.sqrt(3))

SIMPLE = "model: {name: simple}\ndomain: {T: 2.5}\nmesh: {per_turn: 20}\n"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """The simple model in T from 2.5 to 4 at 20 per turn: no contact, a point, an interval."""
    tmp = tmp_path_factory.mktemp("fitted_io")
    cfg = tmp / "simple.yaml"
    cfg.write_text(SIMPLE)
    out = tmp / "out"
    assert main(["continue", str(cfg), "--param", "domain.T", "--from", "2.5", "--to", "4",
                 "--out", str(out)]) == 0
    return out


def _point(run, which):
    rows = read_branches(run)
    return next(run / r["file"] for r in rows if which(r))


def test_the_fitted_points_are_checked_and_plotted_on_their_own_mesh(run, capsys, tmp_path):
    """Every point past the onset: its file describes a lattice mesh, which is not the uniform mesh of
    its config (all but at most two of them) and which lattice_mesh builds again node for node; ``rodopt check`` passes the
    certificate and every applicable theorem check on it (exit 0); a point with a contact interval
    is measured as one (2 atoms, G = 1 within 1e-6: the interval's case of the theorem); ``rodopt
    plot`` draws a point."""
    rows = read_branches(run)
    fitted = [r for r in rows if r["param"] > T_ON + 1e-3]
    assert len(fitted) >= 5
    off_grid = 0
    for r in fitted:
        path = run / r["file"]
        with h5py.File(path, "r") as f:
            assert f.attrs["mesh_kind"] == "lattice"
            res, counts = np.asarray(f.attrs["mesh_lattice_residues"]), np.asarray(f.attrs["mesh_lattice_counts"])
        sol = load(path)
        T = r["param"]
        uniform = make_mesh(T, 20)
        # (a point whose lattices fall on the uniform grid, x0 = 0.4 at T = 2.8, has its nodes)
        off_grid += uniform.n != sol.x.size or np.abs(uniform.x - sol.x).max() > 1e-6
        mesh = lattice_mesh(T, 20, res, 1.0, tuple(int(c) for c in counts))[0]
        assert mesh.n == sol.x.size and np.abs(mesh.x - sol.x).max() <= 1e-12 * T
        capsys.readouterr()
        assert main(["check", str(path)]) == 0, r
        printed = capsys.readouterr().out
        assert "all checks passed" in printed, printed
        if T > T_C + 0.05:
            assert "2 atoms" in printed and "G = 1.000000" in printed, printed
    assert off_grid >= len(fitted) - 2
    # the uniform points before the onset carry no lattice
    with h5py.File(run / rows[0]["file"], "r") as f:
        assert "mesh_kind" not in f.attrs
    last = tmp_path / "last.nc"
    last.write_bytes((run / fitted[-1]["file"]).read_bytes())
    assert main(["plot", str(last)]) == 0
    assert (tmp_path / "last" / "forces.png").stat().st_size > 1000


@pytest.mark.parametrize("edit, words", [
    ({"drop": True}, "are not the mesh of its config"),
    ({"mesh_lattice_counts": "shift"}, "structure-fitted mesh"),
    ({"mesh_kind": "spline"}, "'mesh_kind' is 'spline'"),
    ({"mesh_lattice_counts": "neg"}, "positive integers"),
])
def test_a_point_whose_nodes_are_not_its_described_mesh_is_refused(run, tmp_path, capsys, edit, words):
    """Without its lattice attributes, with other counts (one cell moved from an arc to the next),
    an unknown mesh kind or a count below 1: exit 2 and the message says what is wrong."""
    src = _point(run, lambda r: r["param"] > T_C + 0.2)
    path = tmp_path / "point.nc"
    path.write_bytes(src.read_bytes())
    with h5py.File(path, "r+") as f:
        if edit.get("drop"):
            for k in ("mesh_kind", "mesh_lattice_residues", "mesh_lattice_counts"):
                del f.attrs[k]
        elif edit.get("mesh_kind"):
            f.attrs["mesh_kind"] = edit["mesh_kind"]
        else:
            c = np.asarray(f.attrs["mesh_lattice_counts"]).copy()
            if edit["mesh_lattice_counts"] == "shift":
                c[0] += 1
                c[1] -= 1
            else:
                c[0] = 0
            f.attrs["mesh_lattice_counts"] = c
    capsys.readouterr()
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err, err
