"""Hostile conditions, one test (or a few) per row of the robustness issue.

Signals are sent to real subprocesses, pipes are closed early, two real processes share a
folder and workers are killed; the rest are hostile inputs.  Waits poll for files and
output markers (never fixed sleeps alone), with generous timeouts for a loaded 2-core
machine.
"""

import csv
import json
import os
import re
import pty
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import rodopt
from rodopt.cli import main
from rodopt.sweep import run_sweep

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "rodopt.cli"]
SMALL = "model: {name: simple}\ndomain: {T: 4.91635}\nmesh: {per_turn: 20}\n"
#: about 30 s of IPOPT (664 iterations): long enough to be interrupted mid-solve
LONG = "model: {name: rod, params: {r: 2, alpha: 0.5}}\ndomain: {T: 12}\nmesh: {per_turn: 200}\n"
#: 10 points at 80 per turn, 0.1-0.3 s each (cut into 8 segments on 2 workers: the model is convex)
# each point diagnosed with a 2x refined solve: slow enough that a signal or a kill lands while
# points remain (without it the simple model's points take ~30 ms since the corrector)
SLOW_SWEEP = ("domain: {T: 3}\nmesh: {per_turn: 80}\nsolver: {refine_check: true}\n"
              "sweep: {T: {start: 3.0, stop: 7.5, step: 0.5}}\n")
N_SLOW = 10


def write(tmp_path, text, name="c.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def wait_for(pred, timeout=90.0, every=0.02):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(every)
    return False


def stored(out):
    return sorted(p.name for p in (out / "points").glob("*.nc")) if (out / "points").is_dir() else []


def table(out):
    with open(out / "sweep.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def snapshot(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def workers_of(pid):
    """Pids of the multiprocessing workers (not the resource tracker) whose parent is `pid`."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            cmd = (d / "cmdline").read_bytes()
        except (OSError, ValueError, IndexError):
            continue
        if ppid == pid and b"--multiprocessing-fork" in cmd and b"resource_tracker" not in cmd:
            out.append(int(d.name))
    return out


def gone(pid):
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return True
    return state in ("Z", "X")


def run_on_pty(cmd, send_when, sig=signal.SIGINT, timeout=120):
    """Run `cmd` with stdin, stdout and stderr on a pseudo-terminal; send `sig` once
    `send_when(output so far)`; return (exit code, output, seconds from the signal to the exit)."""
    master, slave = pty.openpty()
    proc = subprocess.Popen(cmd, stdin=slave, stdout=slave, stderr=slave, close_fds=True)
    os.close(slave)
    buf, sent, deadline = b"", None, time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.05)
            if ready:
                try:
                    chunk = os.read(master, 4096)
                except OSError:          # EIO: the child closed the terminal (exited)
                    chunk = b""
                if not chunk:
                    break
                buf += chunk
            if sent is None and send_when(buf):
                sent = time.monotonic()
                proc.send_signal(sig)
            if not ready and proc.poll() is not None:
                break
        proc.wait(timeout=30)
        return proc.returncode, buf.decode(errors="replace"), time.monotonic() - sent if sent else None
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)


def earlier_result(tmp_path):
    """A results folder holding an earlier, finished solve."""
    out = tmp_path / "out"
    assert main(["solve", str(write(tmp_path, SMALL, "small.yaml")), "--out", str(out), "--quiet"]) == 0
    return out, snapshot(out)


# ---- Ctrl-C (SIGINT) and SIGTERM during `rodopt solve` ------------------------------

def test_ctrl_c_during_solve_exits_130_and_leaves_the_earlier_result(tmp_path):
    # on a terminal: the heartbeat shows the solve running, then Ctrl-C
    out, before = earlier_result(tmp_path)
    code, text, latency = run_on_pty(CLI + ["solve", str(write(tmp_path, LONG)), "--out", str(out)],
                                     lambda b: b"IPOPT iteration" in b)
    assert code == 130, text
    assert "rodopt: interrupted" in text and "Traceback" not in text and "WARNING" not in text
    assert "NonIpopt" not in text and "User_Requested_Stop" not in text
    assert latency < 15                                   # measured 0.15-0.3 s: the next IPOPT iteration
    assert snapshot(out) == before                       # no new, partial or temporary file


def test_sigterm_during_solve_exits_143(tmp_path):
    # a batch scheduler's stop, without a terminal (no heartbeat: test_heartbeat_on_a_terminal_unless_quiet)
    out, before = earlier_result(tmp_path)
    proc = subprocess.Popen(CLI + ["solve", str(write(tmp_path, LONG)), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().startswith("rodopt: solving")
    time.sleep(1.5)                    # building takes 0.1-0.3 s: IPOPT is iterating now
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stderr
    assert stderr == "rodopt: terminated (SIGTERM)\n"
    # nothing after the start's lines (the second may sit in the buffer readline filled)
    assert stdout in ("", f"  replaces the earlier result in {out} (solution.nc, summary.json) once written\n")
    assert snapshot(out) == before


def test_an_interrupted_solve_in_the_api_raises_keyboardinterrupt(tmp_path):
    # the library maps CasADi's swallowed Ctrl-C too: no Solution with a status is returned
    cfg = rodopt.Config.from_dict({"model": {"name": "rod", "params": {"r": 2, "alpha": 0.5}},
                                   "domain": {"T": 12}, "mesh": {"per_turn": 200}})
    timer = threading.Timer(1.5, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        rodopt.solve(cfg)
    timer.join()
    assert time.monotonic() - t0 < 15


# ---- SIGINT / SIGTERM during `rodopt sweep` ------------------------------------------

@pytest.mark.parametrize("sig, workers, code, word", [
    (signal.SIGINT, 2, 130, "interrupted"),
    (signal.SIGTERM, 1, 143, "terminated"),
], ids=["SIGINT-2-workers", "SIGTERM-1-worker"])
def test_signal_during_sweep_stops_workers_writes_the_table_and_resumes(tmp_path, sig, workers, code, word):
    # to the whole process group, as Ctrl-C on a terminal and most batch schedulers send it
    spec = write(tmp_path, SLOW_SWEEP)
    out = tmp_path / "s"
    proc = subprocess.Popen(CLI + ["sweep", str(spec), "--out", str(out), "--workers", str(workers), "--no-events"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    assert wait_for(lambda: len(stored(out)) >= 5)       # half: the rerun below has little left to do
    pool = workers_of(proc.pid)
    assert len(pool) == (2 if workers == 2 else 0)
    os.killpg(proc.pid, sig)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == code, stderr
    assert f"rodopt: {word}" in stderr and "Traceback" not in stderr + stdout
    assert f"sweep: {word};" in stdout and "run the same command again to resume" in stdout
    assert wait_for(lambda: all(gone(p) for p in pool), timeout=10)          # workers stopped
    assert not (out / ".rodopt.lock").exists()
    done = stored(out)
    rows = table(out)                                    # the finished points, each once
    assert sorted(f"{r['id']}.nc" for r in rows) == done and len(done) < N_SLOW
    mtimes = {n: (out / "points" / n).stat().st_mtime_ns for n in done}
    again = run_sweep(rodopt.config.load_yaml(spec), out, log=lambda s: None, events=False)
    assert len(again) == N_SLOW and len({r["id"] for r in again}) == N_SLOW
    assert stored(out) == sorted(f"{r['id']}.nc" for r in table(out)) and len(table(out)) == N_SLOW
    assert {n: (out / "points" / n).stat().st_mtime_ns for n in done} == mtimes   # not solved again


# ---- output piped into `head` --------------------------------------------------------

def test_solve_piped_into_head_finishes_and_writes_its_files(tmp_path):
    out = tmp_path / "o"
    proc = subprocess.Popen(CLI + ["solve", str(ROOT / "configs" / "simple.yaml"), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout.readline().startswith(b"rodopt: solving")
    proc.stdout.close()                                    # `| head -1`
    stderr = proc.communicate(timeout=120)[1].decode()
    assert proc.returncode == 0 and stderr == ""
    assert json.loads((out / "summary.json").read_text())["success"]


def test_sweep_piped_into_head_finishes_with_table_and_events(tmp_path):
    spec = write(tmp_path, "domain: {T: 3}\nmesh: {per_turn: 30}\nsweep: {T: [2.5, 2.75, 3.0]}\n")
    out = tmp_path / "s"
    proc = subprocess.Popen(CLI + ["sweep", str(spec), "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT)              # `2>&1 | head -1`
    assert proc.stdout.readline().startswith(b"sweep: 3 points")
    proc.stdout.close()
    assert proc.wait(timeout=120) == 0
    assert len(table(out)) == 3 and len(stored(out)) == 3
    assert [e["event"] for e in rodopt.io.read_events(out)][:1] == ["onset of contact"]


# ---- a worker process killed mid-sweep -----------------------------------------------

def test_a_killed_worker_is_replaced_and_every_point_is_solved_once(tmp_path):
    out = tmp_path / "s"
    killed = []

    def kill_one():                                     # preemption, the OOM killer
        if wait_for(lambda: len(stored(out)) >= 1 and workers_of(os.getpid()), timeout=120, every=0.01):
            killed.append(workers_of(os.getpid())[0])
            os.kill(killed[0], signal.SIGKILL)

    t = threading.Thread(target=kill_one, daemon=True)
    t.start()
    lines = []
    got = run_sweep(rodopt.config.load_yaml(write(tmp_path, SLOW_SWEEP)), out, workers=2, events=False,
                    log=lines.append)
    t.join()
    # the loss is named by a signal: SIGKILL, or SIGTERM when the pool's own termination of the
    # other worker is what rodopt sees first (a race since the points got fast: CI once)
    assert killed and any(re.search(r"a worker process was lost \(killed by SIG(KILL|TERM)\)", s) for s in lines), lines
    assert len(got) == N_SLOW
    rows = table(out)
    assert len(rows) == N_SLOW and len({r["id"] for r in rows}) == N_SLOW
    assert stored(out) == sorted(f"{r['id']}.nc" for r in rows)
    assert sorted(float(r["T"]) for r in rows) == list(np.arange(3.0, 7.51, 0.5))


def test_with_every_worker_gone_a_clear_error_and_a_resumable_folder(tmp_path):
    spec = write(tmp_path, "domain: {T: 3}\nmesh: {per_turn: 40}\nsweep: {T: [3.0, 3.5, 4.0, 4.5]}\n")
    out = tmp_path / "s"
    proc = subprocess.Popen(CLI + ["sweep", str(spec), "--out", str(out), "--workers", "2", "--no-events"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stop = threading.Event()

    def killer():                                   # every worker, as soon as it appears
        while not stop.is_set():
            for pid in workers_of(proc.pid):
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            time.sleep(0.01)

    t = threading.Thread(target=killer, daemon=True)
    t.start()
    try:
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        stop.set()
        t.join()
    assert proc.returncode == 1, stderr
    assert "worker processes died 3 times in a row" in stderr and "resumes the sweep" in stderr
    assert "Traceback" not in stderr and "internal error" not in stderr
    assert (out / "sweep.csv").exists() and not (out / ".rodopt.lock").exists()
    rows = run_sweep(rodopt.config.load_yaml(spec), out, log=lambda s: None, events=False)
    assert len(rows) == 4 and len(table(out)) == 4


# A dask worker killed mid-sweep: tests/test_sweep.py, on the cluster of the dask test there
# (test_dask_local_cluster_gives_the_same_table_and_survives_a_killed_worker).


class _Future:
    def __init__(self, error=None):
        self.error = error

    def done(self):
        return self.error is not None

    def result(self):
        raise self.error


class _EmptyCluster:
    """A dask Client whose workers are all gone (a preempted cluster): nothing ever finishes."""

    error = None

    def __init__(self, address):
        self.cancelled = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def submit(self, fn, *args, pure=False):
        return _Future(self.error)

    def nthreads(self):
        return {}

    def cancel(self, futures):
        self.cancelled += futures


@pytest.mark.parametrize("error", [None, "KilledWorker"])
def test_a_dask_cluster_without_workers_gives_a_clear_error_and_a_resumable_folder(tmp_path, monkeypatch, error):
    import distributed
    import rodopt.sweep as sweep

    class KilledWorker(Exception):
        pass

    cluster = type("Cluster", (_EmptyCluster,), {"error": KilledWorker("task lost 3 times") if error else None})
    monkeypatch.setattr(distributed, "Client", cluster)
    monkeypatch.setattr(rodopt.workers, "DASK_NO_WORKERS_SECONDS", 0.5)
    spec = {"domain": {"T": 3}, "mesh": {"per_turn": 20}, "sweep": {"T": [3.0, 3.5]}}
    out = tmp_path / "d"
    lines = []
    t0 = time.monotonic()
    with pytest.raises(sweep.WorkersLost, match="has had no worker for 0.5 s" if not error else
                       "lost with every dask worker that ran it"):
        run_sweep(spec, out, events=False, log=lines.append, scheduler="tcp://nowhere:8786")
    assert time.monotonic() - t0 < 10
    assert "run the same command again to resume" in lines[-1] and not (out / ".rodopt.lock").exists()
    assert table(out) == []
    assert len(run_sweep(spec, out, events=False, log=lambda s: None)) == 2       # resumed locally


# ---- two `rodopt sweep` on one folder ------------------------------------------------

def test_a_second_sweep_on_the_same_folder_refuses_and_a_stale_lock_is_taken_over(tmp_path):
    spec = write(tmp_path, LONG.replace("domain: {T: 12}", "domain: {T: 3}") + "sweep: {T: [12.0]}\n")   # one 30 s point
    out = tmp_path / "s"
    first = subprocess.Popen(CLI + ["sweep", str(spec), "--out", str(out), "--no-events"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    lock = out / ".rodopt.lock"

    def held():
        try:
            return json.loads(lock.read_text()).get("pid") == first.pid
        except (OSError, ValueError):
            return False

    try:
        assert wait_for(held)
        t0 = time.monotonic()
        second = subprocess.run(CLI + ["sweep", str(spec), "--out", str(out), "--no-events"],
                                capture_output=True, text=True, timeout=60)
        took = time.monotonic() - t0
        assert second.returncode == 2, second.stderr
        assert str(out) in second.stderr and f"process {first.pid} on" in second.stderr
        assert "Traceback" not in second.stderr and second.stdout == ""        # it did no work
        assert took < 30 and first.poll() is None                              # measured 1-2 s, start-up
    finally:
        first.kill()                                       # dies holding the lock: a stale lock file
        first.wait()
    assert lock.exists() and json.loads(lock.read_text())["pid"] == first.pid
    lines = []
    rows = run_sweep({"domain": {"T": 3}, "mesh": {"per_turn": 20}, "sweep": {"T": [3.0, 3.5]}}, out,
                     log=lines.append, events=False)
    assert len(rows) == 2
    assert any("took over the lock" in s and str(first.pid) in s and "no longer running" in s for s in lines)
    assert not lock.exists()


# ---- rerun of a finished sweep ---------------------------------------------------------

def test_rerun_of_a_finished_sweep_solves_nothing(tmp_path, monkeypatch):
    import rodopt.sweep as sweep
    spec = {"domain": {"T": 3}, "mesh": {"per_turn": 50}, "sweep": {"T": [2.5, 3.0, 4.0]}}     # two events
    out = tmp_path / "e"
    t0 = time.perf_counter()
    first = run_sweep(spec, out, log=lambda s: None)
    first_seconds = time.perf_counter() - t0
    events = (out / "events.json").read_bytes()
    evs = json.loads(events)["events"]
    # each event either solved for on the fitted system (no trial solve) or bisected (stored trials)
    assert len(evs) == 2 and all(e.get("located_by") == "fitted" for e in evs) or list((out / "trials").glob("*.nc"))
    solves = []
    real = sweep._solve_point
    monkeypatch.setattr(sweep, "_solve_point", lambda *a: solves.append(a) or real(*a))
    lines = []
    t0 = time.perf_counter()
    again = run_sweep(spec, out, log=lines.append)
    rerun_seconds = time.perf_counter() - t0
    assert solves == [] and rodopt.io.jsonable(again) == rodopt.io.jsonable(first)
    assert any("events.json was written; reused" in s for s in lines)
    assert "0 point(s) and 0 event trial(s) solved" in lines[-1]
    assert (out / "events.json").read_bytes() == events
    assert rerun_seconds <= 0.05 * first_seconds + 1.0, (rerun_seconds, first_seconds)
    # events.json gone (or its inputs record): located again (the bisection replays its stored
    # trials; the fitted system solves again, the same numbers), no point solved
    (out / "events.json").unlink()
    lines.clear()
    run_sweep(spec, out, log=lines.append)
    assert solves == [] and "0 point(s) and 0 event trial(s) solved" in lines[-1]
    assert json.loads((out / "events.json").read_bytes()) == json.loads(events)


# ---- --out an existing file, or not writable -------------------------------------------

@pytest.mark.parametrize("command", ["solve", "sweep"])
@pytest.mark.parametrize("where", ["a file", "under a file", "not writable"])
def test_out_that_cannot_be_written_exit_2_before_any_work(tmp_path, capsys, monkeypatch, command, where):
    import rodopt.api
    import rodopt.sweep

    def no_work(*a, **k):
        raise AssertionError("work started")

    monkeypatch.setattr(rodopt.api, "build", no_work)
    monkeypatch.setattr(rodopt.sweep, "_run_locked", no_work)
    blocker = tmp_path / "results.txt"
    blocker.write_text("not a folder")
    out = {"a file": blocker, "under a file": blocker / "sub", "not writable": tmp_path / "ro" / "out"}[where]
    if where == "not writable":                      # (root ignores modes: the access check is what decides)
        (tmp_path / "ro").mkdir()
        real = os.access
        monkeypatch.setattr(rodopt.config.os, "access",
                            lambda p, m, *a, **k: False if Path(p) == tmp_path / "ro" else real(p, m, *a, **k))
    text = SMALL if command == "solve" else SMALL + "sweep: {T: [3.0, 3.5]}\n"
    t0 = time.perf_counter()
    assert main([command, str(write(tmp_path, text)), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert time.perf_counter() - t0 < 5
    assert err.startswith("rodopt: --out: ") and str(out) in err and "Traceback" not in err
    assert blocker.read_text() == "not a folder" and not (tmp_path / "ro" / "out").exists()


# ---- YAML: alias bomb, size, depth, recursion, merge keys --------------------------------

def bomb(levels=9, width=9):
    lines = ["  a0: &a0 [" + ", ".join(["1"] * width) + "]"]
    for i in range(1, levels):
        lines.append(f"  a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]")
    return ("domain: {T: 3}\nmodel:\n  name: custom\n  a: '1'\n  b: 'u^2'\n  params:\n"
            + "\n".join("  " + s for s in lines) + "\n")


#: Run a command from a small interpreter and report its exit code, peak memory (kB), time
#: and stderr: measured from pytest itself, the peak would include the forked pytest image.
MEASURE = ("import os, subprocess, sys, time\n"
           "t = time.monotonic()\n"
           "p = subprocess.Popen(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)\n"
           "err = p.stderr.read()\n"
           "_, status, usage = os.wait4(p.pid, 0)\n"
           "print(os.waitstatus_to_exitcode(status), usage.ru_maxrss, time.monotonic() - t)\n"
           "sys.stderr.write(err.decode())\n")


def measured(cmd):
    r = subprocess.run([sys.executable, "-c", MEASURE] + cmd, capture_output=True, text=True, timeout=120)
    code, rss, seconds = r.stdout.split()
    return int(code), int(rss), float(seconds), r.stderr


def test_yaml_alias_bomb_exit_2_fast_small_and_with_a_bounded_message(tmp_path):
    # 9^9 = 3.9e8 leaves in 400 bytes: before, 10.4 s, 1.2 GB and a 358 MB message
    import tracemalloc
    path = write(tmp_path, bomb())
    tracemalloc.start()
    t0 = time.perf_counter()
    with pytest.raises(rodopt.ConfigError, match="expands to more than 100000 YAML nodes"):
        rodopt.config.load_yaml(path)
    took = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert took < 1.0 and peak < 10e6                     # measured ~3 ms and ~0.3 MB
    _, base_rss, startup, _ = measured(CLI + ["--version"])         # the interpreter and imports alone
    code, rss, seconds, err = measured(CLI + ["solve", str(path), "--out", str(tmp_path / "o")])
    assert code == 2 and seconds < startup + 1.0, (seconds, startup)
    assert rss < base_rss + 50_000, (rss, base_rss)       # kB: no more than the start-up (~105 MB) needs
    assert len(err) < 500 and err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("text, message", [
    ("domain: {T: 3}\nx-pad: '" + "p" * 1_100_000 + "'\n", "more than the limit of 1000000"),
    ("domain: {T: 3}\nmodel: {params: " + "[" * 5000 + "]" * 5000 + "}\n", "nested deeper than the limit of 50"),
    ("x-a: &a [[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]\n"
     "domain: {T: 3}\nmodel: {params: {k: [[[[[[[[[[[[*a]]]]]]]]]]]]}}\n", "nested deeper than the limit of 50"),
    ("domain: &d {T: 3, x: *d}\n", "recursive structure"),
    ("x-r: &r [1, *r]\ndomain: {T: 3}\n", "recursive structure"),
    ("domain: {T: 3}\n? [1, 2]\n: 3\n", "found unhashable key"),          # was an internal error (TypeError)
], ids=["1.1 MB", "5000 brackets", "deep through an alias", "recursive mapping", "recursive list", "list as key"])
def test_yaml_too_large_too_deep_or_recursive_is_refused(tmp_path, capsys, text, message):
    t0 = time.perf_counter()
    assert main(["solve", str(write(tmp_path, text)), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err) < 700 and "Traceback" not in err
    assert time.perf_counter() - t0 < 3.0


def test_yaml_merge_keys_are_supported(tmp_path, capsys):
    text = ("x-ends: &ends {u_left: 1, u_right: 1}\n"
            "x-fine: &fine {per_turn: 30}\n"
            "domain:\n  <<: *ends\n  T: 4.91635\n  u_right: 1.0\n"
            "mesh: {<<: [*fine]}\n"
            "solver: &s {tol: 1.0e-10}\n")
    out = tmp_path / "o"
    assert main(["solve", str(write(tmp_path, text)), "--out", str(out), "--quiet"]) == 0
    cfg = rodopt.load(out / "solution.nc").config
    assert cfg["domain"] == {"T": 4.91635, "u_left": 1.0, "u_right": 1.0} and cfg["mesh"]["per_turn"] == 30
    # the mapping's own keys still may not repeat
    assert main(["solve", str(write(tmp_path, "x-e: &e {T: 3}\ndomain: {<<: *e, T: 4, T: 5}\n")), "--out",
                 str(out)]) == 2
    assert "T: duplicate key in YAML" in capsys.readouterr().err


# ---- long or deep expressions --------------------------------------------------------------

@pytest.mark.parametrize("b, limit", [
    ("+".join(["u^2"] * 2000), "longer than the limit of 2000 tokens"),
    ("(" * 3000 + "u" + ")" * 3000, "longer than the limit of 2000 tokens"),
    ("(" * 60 + "u" + ")" * 60, "nested deeper than the limit of 50 levels"),
    ("u^2" + "^1" * 60, "nested deeper than the limit of 50 levels"),
    ("-" * 60 + "u", "nested deeper than the limit of 50 levels"),
    ("sqrt(" * 60 + "u^2" + ")" * 60, "nested deeper than the limit of 50 levels"),
    ("u" + " " * 10_000, "more than the limit of 10000"),
], ids=["2000 terms", "3000 parentheses", "60 parentheses", "u^1^1...", "60 signs", "60 calls", "10001 characters"])
def test_long_or_deep_expressions_exit_2_naming_the_limit(tmp_path, capsys, b, limit):
    text = f"model: {{name: custom, a: '1', b: '{b}'}}\ndomain: {{T: 3}}\n"
    assert main(["solve", str(write(tmp_path, text)), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"model.b: " in err and limit in err and "Traceback" not in err and len(err) < 500


def test_expressions_at_the_limits_evaluate_without_recursion():
    import casadi as ca
    from rodopt.models import parse_expression
    u = np.linspace(-2, 2, 5)
    deep = parse_expression("(" * 49 + "u+1" + ")" * 49, {})
    assert np.allclose(deep(u), u + 1)
    long = parse_expression("+".join(["u"] * 1000), {})        # 1999 tokens, 999 additions
    assert np.allclose(long(u), 1000 * u)
    x = ca.SX.sym("x")
    assert float(ca.Function("f", [x], [long(x)])(0.5)) == pytest.approx(500)


# ---- parameters that shadow names ------------------------------------------------------------

@pytest.mark.parametrize("name, what", [("pi", "the constant pi"), ("u", "the variable u"),
                                        ("exp", "the function exp()"), ("sqrt", "the function sqrt()")])
def test_a_parameter_that_shadows_a_name_is_refused(tmp_path, capsys, name, what):
    # before, params {pi: 3} silently replaced π (energy 7.7263 for 10.6448)
    text = f"model: {{name: custom, params: {{{name}: 3}}, a: '1/2', b: '(u+1)^2/2 + pi'}}\ndomain: {{T: 20}}\n"
    assert main(["solve", str(write(tmp_path, text)), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"model.params.{name}: the name '{name}' is {what}" in err and not (tmp_path / "o").exists()


# ---- a boolean is not a number ---------------------------------------------------------------

@pytest.mark.parametrize("text, sets, key", [
    (SMALL, ["domain.T=true"], "domain.T"),
    (SMALL, ["mesh.per_turn=yes"], "mesh.per_turn"),
    (SMALL, ["solver.max_iter=false"], "solver.max_iter"),
    (SMALL, ["solver.bounds=[true, null]"], "solver.bounds.0"),
    ("model: {name: custom, params: {k: true}, a: '1', b: 'k*u^2'}\ndomain: {T: 3}\n", [], "model.params.k"),
])
def test_a_boolean_is_not_a_number(tmp_path, capsys, text, sets, key):
    args = ["solve", str(write(tmp_path, text)), "--out", str(tmp_path / "o")]
    for s in sets:
        args += ["--set", s]
    assert main(args) == 2
    assert f"{key}: a boolean is not a number" in capsys.readouterr().err


def test_a_boolean_sweep_value_is_not_a_number():
    from rodopt.config import ConfigError
    from rodopt.sweep import expand
    with pytest.raises(ConfigError, match="sweep.T: expected numbers"):
        expand({"domain": {"T": 3}, "sweep": {"T": [3.0, True]}})


# ---- broken solution files --------------------------------------------------------------------

def _broken(ds, case):
    ds = ds.copy(deep=True)
    if case == "no config":
        del ds.attrs["config"]
    elif case == "config not JSON":
        ds.attrs["config"] = "{not json"
    elif case == "window moved":
        ds["window_end"].values[3] += 0.37
    elif case == "window off the mesh":
        ds["window_start"].values[5] = 99.0
        ds["window_end"].values[5] = 100.0
    elif case == "windows missing":
        ds = ds.isel(window=slice(0, 10))
    elif case == "nodes out of order":
        ds["x"].values[[3, 4]] = ds["x"].values[[4, 3]]
    elif case == "no energy":
        del ds.attrs["energy"]
    elif case == "format 0":
        ds.attrs["rodopt_format_version"] = 0
    elif case == "format abc":
        ds.attrs["rodopt_format_version"] = "abc"
    return ds


@pytest.fixture(scope="module")
def good_dataset(tmp_path_factory):
    import xarray as xr
    d = tmp_path_factory.mktemp("good")
    assert main(["solve", str(write(d, SMALL)), "--out", str(d / "o"), "--quiet"]) == 0
    with xr.open_dataset(d / "o" / "solution.nc", engine="h5netcdf") as ds:
        ds.load()
    return ds


BROKEN = {
    "no config": "attribute 'config' is missing",
    "config not JSON": "attribute 'config' is not JSON",
    "window moved": "does not start and end on nodes",
    "window off the mesh": "does not start and end on nodes",
    "windows missing": "it has 10 windows where the mesh of its config has",
    "nodes out of order": "not a finite, strictly increasing sequence",
    "no energy": "attribute 'energy' is missing",
    "format 0": "format version 0; rodopt's formats start at 1",
    "format abc": "format version 'abc' is not an integer",
}


@pytest.mark.parametrize("case, command", [(c, "check") for c in BROKEN] + [("no config", "plot"),
                                                                            ("window moved", "verify")])
def test_a_broken_solution_file_exit_2_not_a_valid_rodopt_file(tmp_path, capsys, good_dataset, case, command):
    _broken(good_dataset, case).to_netcdf(tmp_path / "bad.nc", engine="h5netcdf")
    assert main([command, str(tmp_path / "bad.nc")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"rodopt: not a valid rodopt file: '{tmp_path / 'bad.nc'}': ") and BROKEN[case] in err, err
    assert "Traceback" not in err and err.count("\n") == 1


# ---- a bug stays an internal error --------------------------------------------------------------

def test_a_bug_inside_the_solve_exits_1_with_one_line_and_a_log(tmp_path, capsys, monkeypatch):
    import importlib
    solve = importlib.import_module("rodopt.solve")        # the module, not the function rodopt.solve

    def broken(*a, **k):
        raise IndexError("index 7 is out of bounds (planted)")

    monkeypatch.setattr(solve, "checked", broken)
    out = tmp_path / "o"
    assert main(["solve", str(write(tmp_path, SMALL)), "--out", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "internal error (IndexError" in err[0] and "config error" not in err[0]
    assert "Traceback" in (out / "rodopt-error.log").read_text()


# ---- the heartbeat -----------------------------------------------------------------------------

def test_heartbeat_on_a_terminal_unless_quiet(tmp_path, capsys, monkeypatch):
    import rodopt.cli as cli
    monkeypatch.setattr(cli, "HEARTBEAT_SECONDS", 0.0)        # every iteration
    cfg = str(write(tmp_path, SMALL))
    for quiet, tty, expect in ((False, True, True), (True, True, False), (False, False, False)):
        monkeypatch.setattr(sys.stderr, "isatty", lambda: tty)
        assert main(["solve", cfg, "--out", str(tmp_path / "o")] + (["--quiet"] if quiet else [])) == 0
        err = capsys.readouterr().err
        assert ("IPOPT iteration 1: objective" in err) is expect, (quiet, tty, err)
        if expect:
            assert "infeasibility" in err


def test_the_progress_hook_is_off_by_default_and_reports_iterations():
    from rodopt.solve import _PROGRESS, reporting
    assert _PROGRESS.get() is None
    seen = []
    p = rodopt.Problem(rodopt.make_model("simple"), rodopt.make_mesh(4.0, 20))
    with reporting(seen.append):
        sol = rodopt.solve(p)
    assert _PROGRESS.get() is None and sol.success
    assert [it.iteration for it in seen] == list(range(sol.iterations + 1))
    assert seen[-1].objective == pytest.approx(sol.energy, rel=1e-9)
    assert seen[0].infeasibility >= 0 and seen[-1].infeasibility <= 1e-8
