"""The operating system's refusals are the user's environment, not bugs in rodopt: exit 2 with one
line naming the path and the system's reason, before expensive work where it can be seen, the earlier
files kept; files read back that are truncated or edited are not valid rodopt files (exit 2) and a
rerun rebuilds them; the internal-error log never follows a planted link.  Real subprocesses."""

import hashlib
import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest

import rodopt.analysis
from rodopt.cli import main
from rodopt.errors import ConfigError, EnvironmentFault, InputFileError, RodoptError, UsageError, environment_fault
from rodopt.io import read_branches

CLI = [sys.executable, "-m", "rodopt.cli"]
SIMPLE = "model: {name: simple}\ndomain: {T: 4}\nmesh: {per_turn: 20}\n"
CONTINUE = ["--param", "domain.ends", "--from", "2", "--to", "1", "--ds", "0.1"]


def hashes(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def run(args, **kw):
    return subprocess.run(CLI + [str(a) for a in args], capture_output=True, text=True, timeout=180, **kw)


def one_line(result, code, *words):
    assert result.returncode == code, (result.returncode, result.stderr)
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])


def test_the_errors_are_one_hierarchy_with_their_exit_codes_and_keep_their_old_bases():
    from rodopt.build import InfeasibleError
    from rodopt.config import ConfigError as C, UsageError as U
    from rodopt.fitted import FitError
    from rodopt.models import ModelError
    from rodopt.runs import ContinuationStartError, TraceError
    from rodopt.workers import FolderBusy, WorkersLost
    assert C is ConfigError and U is UsageError
    codes = {ConfigError: 2, UsageError: 2, InputFileError: 2, FolderBusy: 2, InfeasibleError: 3, ModelError: 2,
             ContinuationStartError: 1, TraceError: 1, WorkersLost: 1, FitError: 1, EnvironmentFault: 2}
    for cls, code in codes.items():
        assert issubclass(cls, RodoptError) and cls.exit_code == code, cls
    assert issubclass(ConfigError, ValueError) and issubclass(InputFileError, ValueError)
    assert issubclass(ModelError, ValueError) and issubclass(FitError, ValueError)
    assert issubclass(TraceError, RuntimeError) and issubclass(WorkersLost, RuntimeError)
    assert issubclass(FolderBusy, UsageError) and issubclass(EnvironmentFault, OSError)
    full = environment_fault(OSError(28, "No space left on device"), "/data/x.nc", "cannot write")
    assert str(full) == "cannot write '/data/x.nc': No space left on device" and full.exit_code == 2
    # h5py's errors carry the errno in their text only; a bug's OSError is not the environment's
    h5 = environment_fault(OSError("Unable to extend file properly, errno = 27, error message = 'file too large'"),
                           "/d/s.nc")
    assert h5 is not None and str(h5).endswith("File too large")
    assert environment_fault(OSError(9, "Bad file descriptor")) is None


def _limit(kib: int):
    def preexec():
        resource.setrlimit(resource.RLIMIT_FSIZE, (kib * 1024, resource.RLIM_INFINITY))
    return preexec


@pytest.mark.slow
def test_the_file_size_limit_exits_2_naming_the_file_and_keeps_the_earlier_results(tmp_path):
    """Under ``ulimit -f 20`` the solve segfaulted (exit 139) after eight h5py tracebacks."""
    cfg = tmp_path / "c.yaml"
    cfg.write_text(SIMPLE)
    out = tmp_path / "o"
    assert run(["solve", cfg, "--out", out, "--quiet"]).returncode == 0
    before = hashes(out)
    assert (out / "solution.nc").stat().st_size > 20 * 1024
    r = run(["solve", cfg, "--out", out, "--quiet", "--set", "domain.T=5"], preexec_fn=_limit(20))
    one_line(r, 2, f"cannot write {str(out / 'solution.nc')!r}", "File too large")
    assert hashes(out) == before and not [p for p in out.iterdir() if p.name.endswith(".tmp")]
    # a fresh folder: nothing is left there but what the run could finish (no temporaries)
    fresh = tmp_path / "fresh"
    one_line(run(["solve", cfg, "--out", fresh, "--quiet"], preexec_fn=_limit(20)), 2, "File too large")
    assert not fresh.exists() or not [p for p in fresh.rglob("*") if p.name.endswith(".tmp")]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only folder: the refusal cannot be made")
@pytest.mark.slow
def test_plot_and_verify_into_an_unwritable_folder_exit_2_before_any_work(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(SIMPLE)
    out = tmp_path / "o"
    assert run(["solve", cfg, "--out", out, "--quiet"]).returncode == 0
    before = hashes(out)
    out.chmod(0o555)
    try:
        for command in ("plot", "verify"):
            r = run([command, out])
            one_line(r, 2, str(out), "permission denied")
            assert "BVP" not in r.stdout                    # refused before the structured solve
    finally:
        out.chmod(0o755)
    assert hashes(out) == before


@pytest.mark.slow
def test_a_truncated_branches_csv_is_not_a_valid_file_and_the_same_command_rebuilds_it(tmp_path, capsys):
    cfg = tmp_path / "s.yaml"
    cfg.write_text(SIMPLE)
    out = tmp_path / "cont"
    assert main(["continue", str(cfg), *CONTINUE, "--out", str(out)]) == 0
    rows = read_branches(out)
    text = (out / "branches.csv").read_text()
    (out / "branches.csv").write_text(text[:len(text) * 2 // 3])              # cut mid-row
    with pytest.raises(InputFileError, match="not a valid rodopt file"):
        read_branches(out)
    one_line(run(["plot", out]), 2, "branches.csv", "not a valid rodopt file")
    assert not (out / "bifurcation.png").exists()
    r = run(["continue", cfg, *CONTINUE, "--out", out])
    assert r.returncode == 0, r.stderr
    assert read_branches(out) == rows and (out / "branches.csv").read_text() == text
    # an edited cell (a word where a number belongs) is refused the same way
    (out / "branches.csv").write_text(text.replace("True", "yes", 1))
    one_line(run(["plot", out]), 2, "not a valid rodopt file", "line 2")


@pytest.mark.slow
def test_a_truncated_sweep_csv_or_events_json_is_not_a_valid_file_and_a_rerun_rebuilds_it(tmp_path):
    cfg = tmp_path / "w.yaml"
    cfg.write_text("model: {name: simple}\ndomain: {T: 3}\nmesh: {per_turn: 10}\nsweep: {T: [3.0, 3.6, 4.0]}\n")
    out = tmp_path / "sw"
    assert run(["sweep", cfg, "--out", out]).returncode == 0
    before = hashes(out)
    for name in ("sweep.csv", "events.json"):
        good = (out / name).read_text()
        (out / name).write_text(good[:len(good) // 2])
        one_line(run(["plot", out]), 2, name, "not a valid rodopt file")
        assert run(["sweep", cfg, "--out", out]).returncode == 0             # rebuilt from the point files
        assert hashes(out) == before, name


def test_the_internal_error_log_never_follows_a_planted_link(tmp_path, capsys, monkeypatch):
    """A link planted where the log goes (the output folder, the temporary folder) is not followed:
    the file it points to keeps its bytes; the log is a new file of a unique name."""
    precious = tmp_path / "precious.txt"
    precious.write_text("precious")
    out = tmp_path / "o"
    out.mkdir()
    (out / "rodopt-error.log").symlink_to(precious)
    temp = tmp_path / "tmp"
    temp.mkdir()
    (temp / "rodopt-error.log").symlink_to(precious)
    monkeypatch.setattr("tempfile.tempdir", str(temp))
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "state"))

    def broken(*a, **k):
        raise FloatingPointError("planted")
    monkeypatch.setattr(rodopt.analysis, "polish", broken)
    cfg = tmp_path / "c.yaml"
    cfg.write_text(SIMPLE)
    assert main(["solve", str(cfg), "--out", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err.strip()
    assert precious.read_text() == "precious"
    logs = list((tmp_path / "state" / "rodopt").glob("rodopt-error-*.log"))
    assert len(logs) == 1 and str(logs[0]) in err and "FloatingPointError" in logs[0].read_text()
    assert oct(logs[0].stat().st_mode & 0o777) == oct(0o600)
    # no state folder either (XDG_STATE_HOME under a file): a unique name in the temporary folder
    monkeypatch.setenv("XDG_STATE_HOME", str(precious / "state"))
    assert main(["solve", str(cfg), "--out", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err.strip()
    logs = list(temp.glob("rodopt-error-*.log"))
    assert len(logs) == 1 and str(logs[0]) in err and precious.read_text() == "precious"
