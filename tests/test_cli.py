"""The command line end to end: outputs, --set, exit codes, atomic writes."""

import json
import subprocess
import sys

import numpy as np
import pytest

import rodopt
from rodopt.cli import main


def write(tmp_path, text, name="c.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


SMALL = "model: {name: simple}\ndomain: {T: 4.91635}\nmesh: {per_turn: 20}\n"


def test_solve_writes_solution_and_summary(tmp_path, capsys):
    cfg = write(tmp_path, SMALL)
    out = tmp_path / "out"
    assert main(["solve", str(cfg), "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    for key in ("success", "status", "message", "energy", "T", "per_turn", "nodes", "iterations",
                "build_seconds", "solve_seconds", "u_max_abs"):
        assert key in s
    assert s["success"] is True and s["T"] == 4.91635 and s["per_turn"] == 20
    assert s["contact"]["total_mass"] > 1 and len(s["contact"]["intervals"]) == 1
    sol = rodopt.load(out / "solution.nc")
    assert sol.energy == pytest.approx(s["energy"], rel=0, abs=0)
    assert sol.config["domain"]["T"] == 4.91635 and sol.success
    assert sorted(p.name for p in out.iterdir()) == [".rodopt-run.json", "solution.nc", "summary.json"]   # no temp files
    assert "solved" in capsys.readouterr().out


def test_netcdf_has_cf_attributes(tmp_path):
    import xarray as xr
    out = tmp_path / "o"
    main(["solve", str(write(tmp_path, SMALL)), "--out", str(out), "--quiet"])
    with xr.open_dataset(out / "solution.nc", engine="h5netcdf") as ds:
        for v in ("x", "u", "zeta", "window_start", "force", "B"):
            assert ds[v].attrs["long_name"] and "units" in ds[v].attrs
        assert json.loads(ds.attrs["config"])["mesh"]["per_turn"] == 20


def test_set_overrides_keys(tmp_path):
    out = tmp_path / "o"
    assert main(["solve", str(write(tmp_path, SMALL)), "--out", str(out), "--quiet",
                 "--set", "domain.T=3.3", "--set", "mesh.per_turn=30", "--set", "solver.bounds=[-2, null]"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["T"] == 3.3 and s["per_turn"] == 30 and s["nodes"] == rodopt.make_mesh(3.3, 30).n


# The bad-input catalogue of the hardening issue: each case exits 2 with one message that
# names the key (and the value where there is one), no traceback, no output directory.
@pytest.mark.parametrize("text, sets, message", [
    ("domain: {T: -1}\n", [], "domain.T: Input should be greater than 0 (got -1)"),
    ("domain: {T: 0}\n", [], "domain.T: Input should be greater than 0 (got 0)"),
    ("domain: {T: .inf}\n", [], "domain.T: Input should be a finite number (got inf)"),
    ("domain: {T: 2}\nmodel: {name: rod, params: {r: .nan, alpha: 1}}\n", [], "model.params.r: Input should be a finite number (got nan)"),
    ("domain: {T: 2}\nmodel: {name: double-well, params: {alpha: .inf}}\n", [], "model.params.alpha: Input should be a finite number (got inf)"),
    ("domain: {T: 2, u_left: .nan}\n", [], "domain.u_left: Input should be a finite number (got nan)"),
    ("domain: {T: 2}\nmesh: {per_turn: 1}\n", [], "mesh.per_turn: Input should be greater than or equal to 2 (got 1)"),
    ("domain: {T: 2}\nmodel: {name: rod, params: {r: 1}}\n", [], "model.params.alpha: required by model 'rod'"),
    ("domain: {T: 2}\nmodel: {name: custom, a: '1 +* u', b: 'u'}\n", [], "model.a: unexpected '*' at position 3 in '1 +* u'"),
    ("domain: {T: 2}\nmodel: {name: custom, a: '1', b: 'log(u)'}\n", [], "model.b: b(u) is not finite at u = -9"),
    ("domain: {T: 2}\nmodel: {name: custom, a: '1', b: '__import__(\"os\")'}\n", [], "model.b: unexpected character"),
    ("domain: {T: 2, u_right: -3}\nsolver: {bounds: [-1, 1]}\n", [], "domain.u_right: end value -3.0 is outside"),
    ("domain: {T: 2}\n", ["domain.u_left=abc"], "domain.u_left: Input should be a valid number"),
    ("mesh: {per_turn: 20}\n", [], "domain: required key is missing"),
    ("domain: {T: 2}\nmesh: {per_tun: 3}\n", [], "mesh.per_tun: unknown key; did you mean 'mesh.per_turn'?"),
    ("domain: {T: 2}\nmodel: {name: rood}\n", [], "model.name: unknown model 'rood'; valid: simple, rod, double-well, custom"),
    ("domain: {T: 2}\nmodel: {name: rod, params: {r: 0, alpha: 1}}\n", [], "model.params.r"),
    ("domain: {T: 2}\nmodel: {name: custom, a: '1', b: 'u*zz'}\n", [], "unknown name 'zz'"),
    ("domain: {T: 2}\nmodel: {name: custom, a: '1 - u^2', b: 'u^2'}\n", [], "model.a: a(u) must be positive"),
    ("domain: {T: 2}\nsolver: {tol: 0}\n", [], "solver.tol: Input should be greater than 0 (got 0)"),
    ("domain: {T: 2}\nsolver: {max_iter: 0}\n", [], "solver.max_iter: Input should be greater than or equal to 1 (got 0)"),
    ("domain: {T: 2}\nsolver: {ipopt: {no_such_option: 1}}\n", [], "solver.ipopt.no_such_option: unknown IPOPT option"),
    ("domain: {T: 2}\nsolver: {ipopt: {mu_strategy: fast}}\n", [], "solver.ipopt.mu_strategy: value refused"),
    ("domain: {T: 2}\nsolver: {bounds: [1, -1]}\n", [], "solver.bounds"),
    ("domain: {T: 2, u_left: 3}\nsolver: {bounds: [-1, 1]}\n", [], "domain.u_left: end value 3.0 is outside"),
    ("domain: {T: 2}\ndomain: {T: 3}\n", [], "domain: duplicate key"),
    ("domain: {T: 2\n", [], "not valid YAML"),
    ("domain: {T: 2}\n", ["domain.T"], "--set: expected KEY=VALUE"),
    ("domain: {T: 2}\n", ["domain.T=[1,"], "cannot parse value"),
    ("domain: {T: 2}\n", ["domain.T=.nan"], "domain.T"),
    ("domain: {T: 2}\nsolver: {initial_guess: nowhere.nc}\n", [], "solver.initial_guess: no such file"),
    ("domain: {T: 2}\nsolver: {initial_guess: '{tmp}/junk.nc'}\n", [], "solver.initial_guess: cannot read"),
    ("domain: {T: 2}\nsolver: {initial_guess: '{tmp}/foreign.nc'}\n", [], "is not a rodopt solution file"),
    ("domain: {T: 100000}\nmesh: {per_turn: 100000}\n", [], "mesh.per_turn: 100000 per turn over T = 100000 is up to 2e+10 nodes"),
])
def test_bad_config_exit_2_names_key_and_writes_nothing(tmp_path, capsys, text, sets, message):
    import xarray as xr
    (tmp_path / "junk.nc").write_bytes(b"\x89HDF not really")                     # corrupt
    xr.Dataset({"q": ("n", np.arange(3.0))}).to_netcdf(tmp_path / "foreign.nc", engine="h5netcdf")
    out = tmp_path / "out"
    args = ["solve", str(write(tmp_path, text.replace("{tmp}", str(tmp_path)))), "--out", str(out)]
    for s in sets:
        args += ["--set", s]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not out.exists()


def test_infeasible_box_exit_3_before_ipopt(tmp_path, capsys):
    out = tmp_path / "out"
    cfg = write(tmp_path, "domain: {T: 3, u_left: -1.5, u_right: -1.5}\nsolver: {bounds: [-2, -1]}\n")
    assert main(["solve", str(cfg), "--out", str(out)]) == 3
    assert "solver.bounds" in capsys.readouterr().err and not out.exists()


def test_solver_failure_exit_1_writes_files_marked_unsuccessful(tmp_path):
    out = tmp_path / "out"
    cfg = write(tmp_path, SMALL + "solver: {max_iter: 2}\n")
    assert main(["solve", str(cfg), "--out", str(out), "--quiet"]) == 1
    s = json.loads((out / "summary.json").read_text())
    assert s["success"] is False and s["status"] == "Maximum_Iterations_Exceeded"
    assert "max_iter" in s["message"]
    last = rodopt.load(out / "solution.nc")
    assert not last.success and last.iterations == 2 and np.all(np.isfinite(last.u))


def test_restart_from_a_previous_solution(tmp_path):
    out1, out2 = tmp_path / "a", tmp_path / "b"
    cfg = write(tmp_path, SMALL)
    main(["solve", str(cfg), "--out", str(out1), "--quiet"])
    cold = json.loads((out1 / "summary.json").read_text())
    assert main(["solve", str(cfg), "--out", str(out2), "--quiet", "--set",
                 f"solver.initial_guess={out1 / 'solution.nc'}", "--set", "mesh.per_turn=40"]) == 0
    warm = json.loads((out2 / "summary.json").read_text())
    assert warm["energy"] == pytest.approx(cold["energy"], abs=1e-3)


def test_initial_guess_from_another_model_is_refused(tmp_path, capsys):
    out1 = tmp_path / "a"
    main(["solve", str(write(tmp_path, SMALL)), "--out", str(out1), "--quiet"])
    rod = write(tmp_path, f"model: {{name: rod, params: {{r: 2, alpha: 0.5}}}}\ndomain: {{T: 3}}\n"
                          f"solver: {{initial_guess: {out1 / 'solution.nc'}}}\n", "rod.yaml")
    assert main(["solve", str(rod), "--out", str(tmp_path / "b")]) == 2
    assert "solution of model 'simple', not 'rod'" in capsys.readouterr().err


def test_console_script_runs(tmp_path):
    exe = [sys.executable, "-m", "rodopt.cli"]
    r = subprocess.run(exe + ["solve", str(write(tmp_path, SMALL)), "--out", str(tmp_path / "o"), "--quiet"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout == ""
    r = subprocess.run(exe + ["frobnicate"], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr


CUSTOM = "model: {name: custom, a: 1, b: '(u+1)^2/2'}\ndomain: {T: 4.91635}\nmesh: {per_turn: 20}\n"


def test_custom_densities_may_be_numbers_also_through_set(tmp_path):
    cfg = write(tmp_path, CUSTOM)
    assert main(["solve", str(cfg), "--out", str(tmp_path / "a"), "--quiet"]) == 0
    assert main(["solve", str(cfg), "--out", str(tmp_path / "b"), "--quiet", "--set", "model.a=2"]) == 0
    one, two = (json.loads((tmp_path / d / "summary.json").read_text()) for d in "ab")
    assert rodopt.load(tmp_path / "b" / "solution.nc").config["model"]["a"] == "2"
    assert two["energy"] > one["energy"] + 1e-3                # a stiffer rod costs more


@pytest.mark.parametrize("text, sets", [
    ("model: {name: custom, a: true, b: 'u^2'}\ndomain: {T: 2}\n", []),
    (CUSTOM, ["model.a=yes"]),
])
def test_boolean_density_is_refused_naming_the_key(tmp_path, capsys, text, sets):
    out = tmp_path / "out"
    args = ["solve", str(write(tmp_path, text)), "--out", str(out)]
    for s in sets:
        args += ["--set", s]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "model.a: expected an expression string or a number, got True" in err and "Traceback" not in err
    assert not out.exists()


def test_scheduler_without_distributed_exit_2_with_install_hint(tmp_path, capsys, monkeypatch):
    import importlib.util
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a, **k: None if name.split(".")[0] == "distributed" else real(name, *a, **k))
    cfg = write(tmp_path, "model: {name: simple}\nmesh: {per_turn: 20}\nsweep: {T: [3.0, 3.5]}\n")
    out = tmp_path / "s"
    assert main(["sweep", str(cfg), "--out", str(out), "--scheduler", "tcp://127.0.0.1:1"]) == 2
    err = capsys.readouterr().err
    assert "rodopt: --scheduler needs dask.distributed: pip install 'rodopt[cluster]'" in err
    assert "Traceback" not in err and not out.exists()
