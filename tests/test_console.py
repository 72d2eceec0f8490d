"""Terminal output for a person: messages that degrade to ASCII, a printing error that never costs a
result, a sweep's output in a few dozen lines, and the one line of a solve that replaces a result."""

import csv
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from rodopt.cli import main
from rodopt.console import MAX_LINE, SafeStream, ascii_form, event_line

CLI = [sys.executable, "-m", "rodopt.cli"]
SIMPLE = "model: {name: simple}\ndomain: {T: 3}\nmesh: {per_turn: 20}\n"
#: 13 cheap points with an onset, a point -> interval change and P 1 -> 2 among them (~1 s)
SMALL_SWEEP = "model: {name: simple}\nmesh: {per_turn: 10}\nsweep:\n  T: {start: 3, stop: 6, step: 0.25}\n"
#: the 149 points of configs/sweep-simple.yaml (T = 3 ... 40 by 0.25) at 10 per turn: 37 events
SWEEP_149 = "model: {name: simple}\nmesh: {per_turn: 10}\nsweep:\n  T: {start: 3, stop: 40, step: 0.25}\n"


def write(tmp_path, text, name="c.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


# ---- the ASCII forms ---------------------------------------------------------------------------

def test_every_sign_has_an_ascii_form_and_what_the_encoding_holds_stays():
    text = "T = 4.63 ± 6e-4; P 1 → 2; α ≤ 0.5 … ζ ≥ 0, |u|max ≈ 1, x² − 1, ū"
    plain = ascii_form(text)
    assert plain.isascii()
    assert plain == "T = 4.63 +- 6e-4; P 1 -> 2; alpha <= 0.5 ... zeta >= 0, |u|max ~ 1, x^2 - 1, u"
    # cp1252 holds ± and ², not →, α, ≤: only those are replaced
    mixed = ascii_form(text, "cp1252")
    mixed.encode("cp1252")
    assert "±" in mixed and "x²" in mixed and "->" in mixed and "alpha" in mixed and "<=" in mixed


def test_a_stream_that_cannot_encode_gets_the_ascii_form_and_a_failing_one_never_raises():
    raw = io.BytesIO()
    stream = io.TextIOWrapper(raw, encoding="ascii", write_through=True)
    safe = SafeStream(stream)
    safe.write("event P 1 → 2 at T = 4.6 ± 1e-3\n")
    assert raw.getvalue() == b"event P 1 -> 2 at T = 4.6 +- 1e-3\n"

    class Gone(io.StringIO):
        def write(self, text):
            raise OSError(5, "Input/output error")          # a terminal that was closed

    dead = SafeStream(Gone())
    assert dead.write("x\n") == 2 and dead.broken
    dead.write("y\n")                                        # silent from then on


def run_cli(args, tmp_path, encoding):
    env = {**os.environ, "PYTHONIOENCODING": encoding}
    proc = subprocess.run(CLI + args, cwd=tmp_path, env=env, capture_output=True, timeout=300)
    return proc.returncode, proc.stdout.decode(encoding), proc.stderr.decode(encoding)


@pytest.mark.parametrize("encoding", ["ascii", "cp1252"])
def test_solve_on_a_terminal_that_cannot_encode_writes_everything(tmp_path, encoding):
    code, out, err = run_cli(["solve", str(write(tmp_path, SIMPLE)), "--out", "res"], tmp_path, encoding)
    assert (code, err) == (0, "")
    assert {"solution.nc", "summary.json"} <= {p.name for p in (tmp_path / "res").iterdir()}
    assert "certificate passed" in out and "wrote" in out.splitlines()[-4]


@pytest.mark.parametrize("encoding", ["ascii", "cp1252"])
def test_continue_on_a_terminal_that_cannot_encode_writes_its_final_files(tmp_path, encoding):
    """The issue's case: '±' in the event line was an internal error after all the work, and the
    final files were never written."""
    cfg = write(tmp_path, SIMPLE)
    code, out, err = run_cli(["continue", str(cfg), "--param", "domain.ends", "--from", "2", "--to", "1",
                              "--ds", "0.1", "--out", "res"], tmp_path, encoding)
    assert (code, err) == (0, "")
    res = tmp_path / "res"
    assert {"branches.csv", "special_points.json", "continuation.json"} <= {p.name for p in res.iterdir()}
    assert not (res / "progress").exists() and not (res / "rodopt-error.log").exists()
    event = next(ln for ln in out.splitlines() if ln.lstrip().startswith("event"))
    assert ("+-" if encoding == "ascii" else "±") in event
    # said after the files are written: the last lines name them
    assert "wrote" in out.splitlines()[-2] and "continuation.json" in out.splitlines()[-2]


@pytest.mark.parametrize("encoding", ["ascii", "cp1252"])
def test_sweep_on_a_terminal_that_cannot_encode_writes_the_table_and_the_events(tmp_path, encoding):
    code, out, err = run_cli(["sweep", str(write(tmp_path, SMALL_SWEEP)), "--out", "res"], tmp_path, encoding)
    assert (code, err) == (0, "")
    res = tmp_path / "res"
    with open(res / "sweep.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 13
    events = json.loads((res / "events.json").read_text(encoding="utf-8"))["events"]
    assert any("→" in e["event"] for e in events)                  # the file keeps the real signs
    assert "P 1 -> 2" in out and "→" not in out


# ---- a sweep's output ----------------------------------------------------------------------

def test_a_sweep_prints_its_progress_and_a_summary_verbose_every_point(tmp_path, capsys):
    cfg = write(tmp_path, SMALL_SWEEP)
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "a")]) == 0
    lines = capsys.readouterr().out.splitlines()
    events = json.loads((tmp_path / "a" / "events.json").read_text(encoding="utf-8"))["events"]
    assert len(events) >= 2
    assert max(len(ln.replace(str(tmp_path / "a"), "DIR")) for ln in lines) <= MAX_LINE
    # at most a line at every tenth of the points, each event once, in its own line
    assert sum("points done" in ln for ln in lines) <= 10
    assert [ln for ln in lines if ln.startswith("  ") and " T = " in ln] == [event_line(e) for e in events]
    assert lines[-1].startswith("sweep: 13 points, 0 failed") and lines[-2].endswith("sweep.csv and events.json")
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "b"), "--verbose"]) == 0
    verbose = capsys.readouterr().out.splitlines()
    assert sum(ln.startswith("  T = ") for ln in verbose) == 13       # a line per point
    assert sum(ln.startswith("event ") for ln in verbose) == len(events)


@pytest.mark.slow
def test_a_sweep_of_149_points_prints_at_most_60_lines(tmp_path, capsys):
    """The issue's count: configs/sweep-simple.yaml printed 189 lines (one per point, 37 events)."""
    assert main(["sweep", str(write(tmp_path, SWEEP_149)), "--out", str(tmp_path / "s")]) == 0
    lines = capsys.readouterr().out.splitlines()
    n_events = len(json.loads((tmp_path / "s" / "events.json").read_text(encoding="utf-8"))["events"])
    assert n_events > 30
    assert len(lines) <= 60 and max(len(ln.replace(str(tmp_path / "s"), "DIR")) for ln in lines) <= MAX_LINE
    assert any("more, every one in" in ln for ln in lines)


# ---- solve into a folder with a result -----------------------------------------------------

def test_solve_replacing_an_earlier_result_says_so_in_one_line(tmp_path, capsys):
    cfg, out = write(tmp_path, SIMPLE), tmp_path / "res"
    assert main(["solve", str(cfg), "--out", str(out)]) == 0
    first = capsys.readouterr().out.splitlines()
    assert not any("earlier result" in ln for ln in first)
    assert main(["solve", str(cfg), "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("rodopt: solving")
    assert [ln for ln in lines if "earlier result" in ln] == [
        f"  replaces the earlier result in {out} (solution.nc, summary.json) once written"]
    assert lines[1] == f"  replaces the earlier result in {out} (solution.nc, summary.json) once written"
    assert main(["solve", str(cfg), "--out", str(out), "--quiet"]) == 0
    assert capsys.readouterr().out == ""


def test_progress_asks_for_the_bar_also_off_a_terminal(tmp_path, capsys):
    cfg = write(tmp_path, SMALL_SWEEP)
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "p"), "--progress", "--no-events"]) == 0
    out, err = capsys.readouterr()
    assert "13/13" in err and "points done" not in out              # the bar instead of the lines
    assert out.splitlines()[-1].startswith("sweep: 13 points, 0 failed")
