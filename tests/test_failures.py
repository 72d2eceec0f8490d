"""Failures and interruptions: IPOPT's failure statuses, sweeps that fail or are killed."""

import csv
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import rodopt
from rodopt.cli import main
from rodopt.solution import IPOPT_STATUS, Result
from rodopt.sweep import run_sweep


def read_csv(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


# ---- IPOPT failure statuses ---------------------------------------------------
# Each case provokes a real failure: b = −u⁴ is unbounded below (IPOPT stops at
# max_iter with |u| ~ 1e9, long before its own divergence test at 1e20); a = √(144 − u²)
# is finite on the sampled range [−9, 11] but NaN past |u| = 12, where −u⁴ drives u; a
# shortening of 0.001 of a rod held to 0.4 ≤ u ≤ 0.6 is infeasible.
FAILURES = {
    "diverging": ("model: {name: custom, a: '1', b: '-u^4'}\ndomain: {T: 6}\nmesh: {per_turn: 20}\n"
                  "solver: {max_iter: 200}\n", "Maximum_Iterations_Exceeded", Result.DIVERGING),
    "invalid_number": ("model: {name: custom, a: 'sqrt(144 - u^2)', b: '-u^4'}\ndomain: {T: 6}\n"
                       "mesh: {per_turn: 20}\nsolver: {max_iter: 300}\n", "Invalid_Number_Detected",
                       Result.INVALID_NUMBER),
    "infeasible": ("model: {name: rod, params: {r: 2, alpha: 0.5}}\ndomain: {T: 3, u_left: 0.5, u_right: 0.5}\n"
                   "mesh: {per_turn: 20}\nconstraint: {shortening: 0.001}\nsolver: {bounds: [0.4, 0.6]}\n",
                   "Infeasible_Problem_Detected", Result.INFEASIBLE),
}


@pytest.mark.parametrize("case", FAILURES)
def test_ipopt_failure_exit_1_with_status_message_and_last_iterate(tmp_path, capsys, case):
    text, status, result = FAILURES[case]
    (tmp_path / "c.yaml").write_text(text)
    out = tmp_path / "out"
    assert main(["solve", str(tmp_path / "c.yaml"), "--out", str(out)]) == 1
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err and "WARNING" not in captured.err    # CasADi's NaN warnings are off
    assert f"FAILED: {status}" in captured.err and result.message in captured.err
    s = json.loads((out / "summary.json").read_text())
    assert s["success"] is False and s["status"] == status and s["message"] == result.message
    last = rodopt.load(out / "solution.nc")
    assert not last.success and last.result is result and last.iterations > 0
    assert np.all(np.isfinite(last.u))
    assert sorted(p.name for p in out.iterdir()) == [".rodopt-run.json", "solution.nc", "summary.json"]


def test_every_failure_status_says_what_to_try():
    # every IPOPT status rodopt maps, and an unknown one, ends in a Result whose message
    # names a next step (a config key to change or a restart)
    statuses = [*IPOPT_STATUS, "User_Requested_Stop", "Some_Future_Status"]
    for status in statuses:
        res = IPOPT_STATUS.get(status, Result.ERROR)
        if res.ok:
            continue
        assert any(k in res.message for k in ("solver.", "constraint.", "initial guess", "coarser")), (status, res)
    assert {r for r in Result if not r.ok} <= set(IPOPT_STATUS.values()) | {Result.ERROR, Result.FEASIBILITY_CHECK_FAILED}


# ---- sweeps --------------------------------------------------------------------

def test_sweep_records_a_failed_point_and_goes_on(tmp_path):
    # max_iter 9: T = 2 and 2.5 (no contact) converge in 8 IPOPT iterations, T = 4 and 5 need 13+
    # (cold: the warm path's active-set corrector would not need IPOPT at all)
    data = {"domain": {"T": 2}, "mesh": {"per_turn": 20}, "solver": {"max_iter": 9},
            "sweep": {"T": [2.0, 2.5, 4.0, 5.0]}}
    out = tmp_path / "s"
    lines = []
    rows = run_sweep(data, out, log=lines.append, events=False, warm=False)
    assert [r["success"] for r in rows] == [True, True, False, False]
    assert [r["status"] for r in rows][2:] == ["Maximum_Iterations_Exceeded"] * 2
    assert [r["case"] for r in rows][2:] == ["failed", "failed"]
    table = read_csv(out / "sweep.csv")
    assert len(table) == 4 and [t["success"] for t in table] == ["True", "True", "False", "False"]
    for r in rows:                                   # every point stored, failures marked
        sol = rodopt.load(out / "points" / f"{r['id']}.nc")
        assert sol.success == r["success"] and np.all(np.isfinite(sol.u))
    assert "4 points, 2 failed" in lines[-1]
    # the command line says so by its exit code
    (tmp_path / "s.yaml").write_text(json.dumps(data))
    assert main(["sweep", str(tmp_path / "s.yaml"), "--out", str(out), "--no-events", "--cold"]) == 1


SWEEP = "domain: {T: 3}\nmesh: {per_turn: 40}\nsweep: {T: {start: 3.0, stop: 7.5, step: 0.5}}\n"   # 10 points


def _kill_when(cmd, out, ready, timeout=90):
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + timeout
    while time.time() < deadline and not ready(out):
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()


def _points(out):
    return sorted((out / "points").glob("*.nc")) if (out / "points").exists() else []


@pytest.mark.parametrize("moment", ["first point", "third point", "ninth point", "events"])
def test_sweep_killed_at_any_moment_resumes_with_every_point_once(tmp_path, moment):
    spec = tmp_path / "sweep.yaml"
    spec.write_text(SWEEP)
    out = tmp_path / "s"
    cmd = [sys.executable, "-m", "rodopt.cli", "sweep", str(spec), "--out", str(out)]
    if moment == "events":
        ready = lambda o: (o / "sweep.csv").exists()                    # points done, bisection running
    else:
        n = {"first point": 0, "third point": 2, "ninth point": 8}[moment]
        ready = lambda o: (o / "points").exists() and len(_points(o)) >= n
    if moment != "events":
        cmd.append("--no-events")
    _kill_when(cmd, out, ready)
    before = {p.name for p in _points(out)}
    assert len(before) < 10 or moment == "events"
    assert not (out / "events.json").exists()
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    table = read_csv(out / "sweep.csv")
    assert len(table) == 10 and len({t["id"] for t in table}) == 10
    assert sorted(float(t["T"]) for t in table) == list(np.arange(3.0, 7.51, 0.5))
    assert {p.name for p in _points(out)} == {f"{t['id']}.nc" for t in table}
    assert before <= {p.name for p in _points(out)}
    if moment == "events":                            # the bisection ran again, to the end
        assert json.loads((out / "events.json").read_text())["events"]


def test_a_truncated_point_file_is_recomputed(tmp_path):
    data = {"domain": {"T": 3}, "mesh": {"per_turn": 20}, "sweep": {"T": [3.0, 3.5, 4.0]}}
    out = tmp_path / "s"
    first = run_sweep(data, out, log=lambda s: None, events=False)
    victim = out / "points" / f"{first[1]['id']}.nc"
    victim.write_bytes(victim.read_bytes()[: victim.stat().st_size // 2])     # a torn write
    with pytest.raises(ValueError, match="cannot read"):
        rodopt.load(victim)
    again = run_sweep(data, out, log=lambda s: None, events=False)
    assert [r["energy"] for r in again] == pytest.approx([r["energy"] for r in first], abs=1e-12)
    assert rodopt.load(victim).success
