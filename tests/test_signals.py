"""A signal at any moment of a solve, a sweep and a continuation (real subprocesses, real signals).

Whatever the moment: the exit is 130 (SIGINT) or 143 (SIGTERM) once rodopt's handlers are in
place, or 0 for a run that had finished its work (before they are in place, or after its last
line once the interpreter's teardown has removed them, the interpreter's own answer: death by the
signal, with the folder as it was or complete);
every file is either as it was or complete (no temporary left, every table and record readable);
and the same command run again finishes the work with the uninterrupted run's results.

The fast tests stop each command once, at a marker of its output; the slow ones at 20 evenly
spaced moments of a measured uninterrupted run (start-up, workers starting, the last point,
writing, shutdown), SIGINT and SIGTERM in turn.
"""

import json
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from rodopt.cli import main
from rodopt.io import (load, read_branches, read_continuation, read_events, read_special_points,
                       read_sweep_table)

CLI = [sys.executable, "-m", "rodopt.cli"]
#: the earlier result a solve may replace (another T: told apart from the new one)
EARLIER = "model: {name: simple}\ndomain: {T: 3}\nmesh: {per_turn: 20}\n"
SOLVE = "model: {name: simple}\ndomain: {T: 20}\nmesh: {per_turn: 100}\n"
#: 13 points, each diagnosed with a refined solve (slow enough for a signal to land among them),
#: an onset, a change point -> interval and P 1 -> 2 to locate
SWEEP = ("model: {name: simple}\nmesh: {per_turn: 10}\nsolver: {refine_check: true}\n"
         "sweep:\n  T: {start: 3, stop: 6, step: 0.25}\n")
BRATU = """model: {name: custom, params: {lam: 0.5}, a: "1", b: "-2*lam*exp(u)"}
domain: {T: 1, u_left: 0, u_right: 0}
constraint: {window: 0.5}
mesh: {per_turn: 20}
"""
ARGS = {
    "solve": lambda cfg, out: ["solve", str(cfg), "--out", str(out)],
    "sweep": lambda cfg, out: ["sweep", str(cfg), "--out", str(out), "--workers", "2"],
    "sweep1": lambda cfg, out: ["sweep", str(cfg), "--out", str(out)],          # one process: cheaper
    "continue": lambda cfg, out: ["continue", str(cfg), "--param", "model.params.lam", "--from", "0.5", "--to", "3",
                                  "--max-branches", "1", "--ds", "0.1", "--out", str(out)],
}
CONFIG = {"solve": SOLVE, "sweep": SWEEP, "sweep1": SWEEP, "continue": BRATU}
STOPPED = {signal.SIGINT: 130, signal.SIGTERM: 143}


def temporaries(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.name.endswith(".tmp"))


def snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()} \
        if folder.is_dir() else {}


def readable(folder: Path) -> None:
    """Every table and record rodopt reads back parses, and every solution file loads."""
    if (folder / "sweep.csv").exists():
        read_sweep_table(folder / "sweep.csv")
    if (folder / "events.json").exists():
        read_events(folder / "events.json")
    if (folder / "branches.csv").exists():
        read_branches(folder)
    if (folder / "special_points.json").exists():
        read_special_points(folder)
    if (folder / "continuation.json").exists():
        read_continuation(folder)
    if (folder / "summary.json").exists():
        json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    for nc in sorted(folder.rglob("*.nc")):
        load(nc)


def result(command: str, out: Path):
    """What an uninterrupted run leaves: compared with a rerun's."""
    if command == "solve":
        return json.loads((out / "summary.json").read_text(encoding="utf-8"))["energy"]
    if command.startswith("sweep"):
        rows = read_sweep_table(out / "sweep.csv")
        return ([r["id"] for r in rows], np.array([r["energy"] for r in rows], float),
                [(e["event"], e["T"]) for e in read_events(out / "events.json")])
    rows = read_branches(out)
    return np.array([r["param"] for r in rows], float), np.array([r["energy"] for r in rows], float)


def same(command: str, a, b) -> None:
    if command == "solve":
        assert b == pytest.approx(a, rel=1e-9)
    elif command.startswith("sweep"):
        assert b[0] == a[0]
        np.testing.assert_allclose(b[1], a[1], rtol=1e-7)
        assert [e for e, _ in b[2]] == [e for e, _ in a[2]]
        np.testing.assert_allclose([t for _, t in b[2]], [t for _, t in a[2]], atol=2e-3)
    else:
        assert len(b[0]) == len(a[0])
        np.testing.assert_allclose(b[0], a[0], atol=1e-8)
        np.testing.assert_allclose(b[1], a[1], rtol=1e-8)


def prepare(command: str, tmp: Path) -> tuple[Path, Path]:
    """The config and the output folder of one run; a solve's folder holds an earlier result."""
    cfg = tmp / f"{command}.yaml"
    cfg.write_text(CONFIG[command])
    out = tmp / "out"
    if command == "solve":
        earlier = tmp / "earlier.yaml"
        earlier.write_text(EARLIER)
        assert main(["solve", str(earlier), "--out", str(out), "--quiet"]) == 0
    return cfg, out


class Run:
    """A CLI subprocess whose stdout is read as it comes."""

    def __init__(self, args):
        self.t0 = time.monotonic()
        self.proc = subprocess.Popen(CLI + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self.seen: list[float] = []             # when each line arrived
        self.err: list[str] = []
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()
        self.err_reader = threading.Thread(target=lambda: self.err.extend(iter(self.proc.stderr.readline, "")),
                                           daemon=True)
        self.err_reader.start()

    def _read(self):
        for line in iter(self.proc.stdout.readline, ""):
            self.seen.append(time.monotonic())
            self.lines.append(line)

    def wait_for(self, marker: str, timeout: float = 120) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and self.proc.poll() is None:
            if any(marker in ln for ln in list(self.lines)):
                return True
            time.sleep(0.01)
        return any(marker in ln for ln in list(self.lines))

    def finish(self, timeout: float = 180) -> tuple[int, str]:
        self.proc.wait(timeout=timeout)
        self.reader.join(30)
        self.err_reader.join(30)
        self.proc.stdout.close()
        self.proc.stderr.close()
        return self.proc.returncode, "".join(self.err)


def judge(command: str, sig, code: int, err: str, out: Path, before: dict, reference, rerun_args,
          started: bool = True, finished: bool = False) -> str:
    """The checks after one signal: what the exit was ('stopped', 'finished', 'default').

    `started`: rodopt had printed its first line (its handlers are in place from before it);
    `finished`: and its last line (the command has returned)."""
    assert temporaries(out) == [] if out.is_dir() else True, temporaries(out)
    if code not in (0, STOPPED[sig]):
        # the interpreter's own answer: before rodopt's handlers are in place (death by the signal,
        # Python's KeyboardInterrupt while the package is imported, a fatal error while Python
        # imports its site module), nothing of rodopt's ran; after its last line, in the
        # interpreter's teardown (Python has removed its handlers), the work is complete
        if not finished:
            assert not started and snapshot(out) == before, (code, err)
        else:
            assert code == -sig and err == "", (code, err)
            same(command, reference, result(command, out))
        assert main(rerun_args) == 0
        same(command, reference, result(command, out))
        return "default"
    assert err.count("\n") <= 1 and "Traceback" not in err and "Warning" not in err, err
    readable(out) if out.is_dir() else None
    if command == "solve":
        # the pair as it was, or the complete new one
        now = snapshot(out)
        pair = {k: now.get(k) for k in ("solution.nc", "summary.json")}
        if pair != {k: before.get(k) for k in pair}:
            assert result("solve", out) == pytest.approx(reference, rel=1e-9)
    if code == STOPPED[sig]:
        kind = "stopped"
        assert err.rstrip().endswith("interrupted" if sig == signal.SIGINT else "terminated (SIGTERM)"), err
    else:
        kind = "finished"
    assert main(rerun_args) == 0
    same(command, reference, result(command, out))
    return kind


def reference_run(command: str, tmp: Path):
    """The uninterrupted run: its wall time, the span from its first to its last line (its work,
    rodopt's handlers in place) and its result."""
    cfg, out = prepare(command, tmp)
    t0 = time.monotonic()
    run = Run(ARGS[command](cfg, out))
    code, err = run.finish()
    assert code == 0, err
    return time.monotonic() - t0, run.seen[-1] - run.seen[0], result(command, out)


# ---- fast: one signal per command, at a marker of its output ---------------------------------

FAST = [("solve", signal.SIGTERM, "rodopt: solving"),
        ("sweep1", signal.SIGINT, "points done"),
        ("sweep1", signal.SIGTERM, "locating"),
        ("continue", signal.SIGTERM, "start solved")]


@pytest.fixture(scope="module")
def references(tmp_path_factory):
    """The uninterrupted runs' results (in this process), one per command, computed once."""
    done = {}

    def get(command):
        if command not in done:
            tmp = tmp_path_factory.mktemp(f"ref-{command}")
            cfg, out = prepare(command, tmp)
            assert main(ARGS[command](cfg, out)) == 0
            done[command] = result(command, out)
        return done[command]
    return get


@pytest.mark.parametrize("command, sig, marker", FAST, ids=[f"{c}-{s.name}-{m.split()[0]}" for c, s, m in FAST])
def test_a_signal_mid_run_stops_it_cleanly_and_the_same_command_finishes(tmp_path, references, command, sig, marker):
    reference = references(command)
    cfg, out = prepare(command, tmp_path)
    before = snapshot(out)
    run = Run(ARGS[command](cfg, out))
    assert run.wait_for(marker), run.lines
    run.proc.send_signal(sig)
    code, err = run.finish()
    kind = judge(command, sig, code, err, out, before, reference, ARGS[command](cfg, out))
    assert kind == "stopped", (code, err)


# ---- slow: 20 evenly spaced moments -----------------------------------------------------------

MOMENTS = 20


@pytest.mark.slow
@pytest.mark.parametrize("command", ["solve", "sweep", "continue"])
def test_a_signal_at_any_of_20_moments_leaves_every_file_as_it_was_or_complete(tmp_path, command):
    ref_dir = tmp_path / "ref"
    ref_dir.mkdir()
    seconds, work, reference = reference_run(command, ref_dir)
    kinds = []
    for k in range(MOMENTS):
        sig = (signal.SIGINT, signal.SIGTERM)[k % 2]
        tmp = tmp_path / f"m{k}"
        tmp.mkdir()
        cfg, out = prepare(command, tmp)
        before = snapshot(out)
        run = Run(ARGS[command](cfg, out))
        if k % 2 == 0:
            # from the start-up to a little past the uninterrupted run's end (its shutdown)
            time.sleep(max(0.0, run.t0 + seconds * 1.1 * (k + 0.5) / MOMENTS - time.monotonic()))
        else:
            # within the work: from the first line (the start-up's length varies with the load)
            # over the span of the reference's lines
            run.wait_for("")
            time.sleep(work * (k - 1) / MOMENTS)
        sent = time.monotonic() if run.proc.poll() is None else None
        if sent is not None:
            run.proc.send_signal(sig)
        code, err = run.finish()
        # rodopt's handlers are in place from before its first line to after its last: a signal
        # sent in between is answered by rodopt (a stop, or the finished run's 0)
        started = sent is None or (len(run.seen) > 0 and run.seen[0] < sent)
        finished = sent is None or (len(run.seen) > 0 and run.seen[-1] < sent)
        kind = judge(command, sig, code, err, out, before, reference, ARGS[command](cfg, out), started, finished)
        kinds.append((round(sent - run.t0, 2) if sent else None, kind))
        shutil.rmtree(tmp)
    print(command, kinds)                       # (seconds after the start, what the exit was), with -s
    # the moments span the run: some land in its work, and those are real stops
    assert sum(k == "stopped" for _, k in kinds) >= 3, kinds
