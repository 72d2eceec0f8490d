"""Run folders: one kind per folder, written first, refused to every run of another kind (interrupted
runs included), the lock held by ``rodopt solve`` too and named by its holder's kind; sweep.csv's
empty cells the same on a fresh run and a rerun.  Real subprocesses, file hashes before and after."""

import hashlib
import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import yaml

import rodopt.runs
from rodopt.cli import main
from rodopt.errors import FolderKindError
from rodopt.folders import MARKER, RunFolder, folder_kind
from rodopt.io import read_branches, read_sweep_table
from rodopt.sweep import run_sweep

CLI = [sys.executable, "-m", "rodopt.cli"]
SIMPLE = "model: {name: simple}\ndomain: {T: 3}\nmesh: {per_turn: 20}\n"
CONTINUE = ["--param", "domain.ends", "--from", "2", "--to", "1", "--ds", "0.1"]
SWEEP = SIMPLE + "sweep: {T: [3.0, 3.5]}\n"
K_MODEL = 'model: {name: custom, params: {k: 1}, a: "1/2", b: "k*(u+1)^2/2"}\n' \
          "domain: {T: 3, u_left: 4, u_right: 4}\nmesh: {per_turn: 10}\n"
EVENT = ["--event", "onset", "--param", "domain.ends", "--param2", "model.params.k", "--to", "0",
         "--from2", "0.5", "--to2", "2"]


def write(folder: Path, text: str, name: str) -> Path:
    p = folder / name
    p.write_text(text)
    return p


def hashes(folder: Path) -> dict:
    """Every file under `folder` by its relative path: its SHA-256."""
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def run(args, **kw):
    return subprocess.run(CLI + [str(a) for a in args], capture_output=True, text=True, timeout=120, **kw)


def refused(result, *words):
    """Exit 2 with one line naming `words`, no traceback, nothing on stdout (no work done)."""
    assert result.returncode == 2, (result.returncode, result.stderr)
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1, result.stderr
    for w in words:
        assert w in result.stderr, (w, result.stderr)


def interrupted_continuation(tmp_path: Path) -> tuple[Path, Path]:
    """A continuation stopped by Ctrl-C after 3 points: only progress/ (and the marker) in its folder."""
    cfg = write(tmp_path, SIMPLE, "s.yaml")
    out = tmp_path / "cont"
    real = rodopt.runs._ContinuationProgress.__call__

    def stop(self, info):
        if info["points"] >= 3:
            raise KeyboardInterrupt
        real(self, info)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(rodopt.runs._ContinuationProgress, "__call__", stop)
        mp.setattr(rodopt.runs, "CONTINUATION_PROGRESS_SECONDS", 0.0)
        assert main(["continue", str(cfg), *CONTINUE, "--out", str(out)]) == 130
    return cfg, out


@pytest.mark.slow
def test_an_interrupted_and_then_finished_continuation_refuses_a_sweep_and_an_event_run(tmp_path, capsys):
    cfg, out = interrupted_continuation(tmp_path)
    assert (out / "progress").is_dir() and not (out / "branches.csv").exists()
    assert json.loads((out / MARKER).read_text())["kind"] == "continuation"
    before = hashes(out)
    sweep = write(tmp_path, SWEEP, "w.yaml")
    refused(run(["sweep", sweep, "--out", out]), "a continuation folder", "a sweep folder", str(out))
    event = write(tmp_path, K_MODEL, "k.yaml")
    refused(run(["continue", event, *EVENT, "--out", out]), "a continuation folder",
            "a two-parameter curve folder")
    refused(run(["solve", cfg, "--out", out]), "a continuation folder", "a solve folder")
    assert hashes(out) == before                      # nothing written, nothing removed
    # the continuation's own command still resumes it, and finishes
    capsys.readouterr()
    assert main(["continue", str(cfg), *CONTINUE, "--out", str(out)]) == 0
    assert "resuming the unfinished run" in capsys.readouterr().out
    assert not (out / "progress").exists() and read_branches(out)
    done = hashes(out)
    refused(run(["sweep", sweep, "--out", out]), "a continuation folder (", "a sweep folder")
    assert hashes(out) == done and not any(p.name.endswith(".tmp") for p in out.rglob("*"))


def test_folders_of_an_older_rodopt_are_recognised_by_their_files(tmp_path):
    """No marker (written before it existed): the kind is read off the files, as before."""
    cases = {"curve": ["curve.csv"], "continuation": ["progress/journal.json"], "sweep": ["sweep.csv"],
             "solve": ["solution.nc"]}
    for kind, files in cases.items():
        folder = tmp_path / kind
        for f in files:
            (folder / f).parent.mkdir(parents=True, exist_ok=True)
            (folder / f).write_text("x")
        assert folder_kind(folder) == (kind, files[0].split("/")[0] + ("/" if "/" in files[0] else ""))
        for other in cases:
            if other != kind:
                with pytest.raises(FolderKindError, match=f"is a .*, not a .*{other}"):
                    RunFolder(folder, other).check()
    (tmp_path / "killed" / "points").mkdir(parents=True)
    (tmp_path / "killed" / "points" / "0_3.nc").write_text("x")
    assert folder_kind(tmp_path / "killed") == ("continuation", "points/")
    (tmp_path / "killed" / "points" / "0_3.nc").rename(tmp_path / "killed" / "points" / "a1b2c3.nc")
    assert folder_kind(tmp_path / "killed") == ("sweep", "points/")
    # a marker alone (a run killed before its first file) holds nothing: any run may start there
    (tmp_path / "bare").mkdir()
    (tmp_path / "bare" / MARKER).write_text('{"kind": "sweep"}')
    assert folder_kind(tmp_path / "bare") is None


@pytest.mark.slow
def test_a_sweep_folder_refuses_a_solve_and_a_continuation(tmp_path):
    out = tmp_path / "sw"
    run_sweep(yaml.safe_load(SWEEP), out, events=False, log=lambda s: None)
    before = hashes(out)
    assert json.loads((out / MARKER).read_text())["kind"] == "sweep"
    cfg = write(tmp_path, SIMPLE, "s.yaml")
    r = run(["solve", cfg, "--out", out])
    refused(r, "a sweep folder (", "not a solve folder")
    assert r.stdout == ""                             # refused before the "solving" line
    refused(run(["continue", cfg, *CONTINUE, "--out", out]), "a sweep folder", "a continuation folder")
    assert hashes(out) == before


HOLD = textwrap.dedent("""
    import sys, time
    from rodopt.folders import RunFolder
    from rodopt.workers import folder_lock
    with RunFolder(sys.argv[1], sys.argv[2]).hold(lambda p: folder_lock(p, print)):
        print("held", flush=True)
        time.sleep(120)
""")


@pytest.mark.slow
def test_solve_respects_a_held_lock_and_the_message_names_the_kind_holding_it(tmp_path):
    cfg = write(tmp_path, SIMPLE, "s.yaml")
    out = tmp_path / "o"
    assert run(["solve", cfg, "--out", out, "--quiet"]).returncode == 0
    before = hashes(out)
    for kind, noun in (("solve", "rodopt solve:"), ("continuation", "rodopt continuation:")):
        folder = out if kind == "solve" else tmp_path / "c"
        holder = subprocess.Popen([sys.executable, "-c", HOLD, str(folder), kind], stdout=subprocess.PIPE, text=True)
        try:
            assert holder.stdout.readline().strip() == "held"
            t0 = time.monotonic()
            second = run(["solve", cfg, "--out", folder, "--quiet"])
            refused(second, f"in use by another {noun}", f"process {holder.pid} on")
            assert time.monotonic() - t0 < 60                     # refused at once, not after the solve
            if kind == "continuation":       # a sweep there: the holder named, not the sweep's own words
                refused(run(["sweep", write(tmp_path, SWEEP, "w.yaml"), "--out", folder]),
                        "in use by another rodopt continuation:")
        finally:
            holder.send_signal(signal.SIGTERM)
            holder.wait(30)
    after = hashes(out)
    assert after.pop(".rodopt.lock", None) and after == before   # the killed holder's lock stays, taken over later


def test_sweep_csv_writes_empty_cells_alike_on_a_fresh_run_and_a_rerun(tmp_path):
    """p (and x0, x1, G, P of a point without contact) is an empty cell both times, never 'nan'."""
    data = {"model": {"name": "simple"}, "domain": {"T": 2}, "mesh": {"per_turn": 10},
            "sweep": {"T": [3.0, 3.6, 4.0]}}
    out = tmp_path / "sw"
    run_sweep(data, out, events=False, log=lambda s: None)
    fresh = (out / "sweep.csv").read_bytes()
    run_sweep(data, out, events=False, log=lambda s: None)      # every point read back from its file
    assert (out / "sweep.csv").read_bytes() == fresh
    text = fresh.decode()
    assert "nan" not in text.lower()
    rows = read_sweep_table(out)
    assert len(rows) == 3 and any(r["case"] == "point" and r["p"] is None for r in rows)
    assert any(r["case"] == "interval" and r["p"] > 0 for r in rows)
