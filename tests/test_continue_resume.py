"""``rodopt continue`` interrupted and resumed, and its branch switches on worker processes.

The reference is one uninterrupted serial run of the double well (configs/double-well.yaml at 20
nodes per turn, α from 1 to 30, three branches: u ≡ 0 with its two bifurcations at the discrete
α₁ and α₂, and the two branches switched onto there).  An interrupted run resumed with the same
command, and a run with two workers, must write the same files; the resumed one must solve fewer
points than the reference.
"""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

import rodopt.api
import rodopt.runs
import rodopt.continuation
import rodopt.continuation.step
from rodopt.cli import main
from rodopt.io import read_arrays, read_branches, read_continuation, read_special_points

from resume_helpers import files as _files, interrupted_after, same_run as _same_run, solves

DOUBLE_WELL = """model: {name: double-well, params: {alpha: 1}}
domain: {T: 1, u_left: 0, u_right: 0}
mesh: {per_turn: 20}
"""
DW_ARGS = ["--param", "model.params.alpha", "--from", "1", "--to", "30", "--max-branches", "3"]

SIMPLE = "model: {name: simple}\ndomain: {T: 3}\nmesh: {per_turn: 20}\n"
SIMPLE_ARGS = ["--param", "domain.ends", "--from", "2", "--to", "1", "--ds", "0.1"]

RESULTS = ("branches.csv", "special_points.json", "continuation.json")


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("dw")
    cfg = tmp / "dw.yaml"
    cfg.write_text(DOUBLE_WELL)
    out = tmp / "ref"
    with solves() as n:
        assert main(["continue", str(cfg), *DW_ARGS, "--out", str(out)]) == 0
    sps = read_special_points(out)
    assert [(s["type"], s["branch"], s["switched"]) for s in sps] == [("bifurcation", 0, [1]), ("bifurcation", 0, [2])]
    return cfg, out, n[0]


def test_an_interrupted_run_goes_on_from_its_last_point_and_ends_as_one_never_interrupted(reference, tmp_path,
                                                                                         capsys):
    """Ctrl-C on the first switched branch (branch 0 has 65 points, ended), a torn last file,
    then the same command: the stored points are read back, not solved again."""
    cfg, ref, fresh = reference
    out = tmp_path / "o"
    with solves() as before, interrupted_after(90):
        assert main(["continue", str(cfg), *DW_ARGS, "--out", str(out)]) == 130
    files = _files(out)
    assert not set(RESULTS) & set(files) and not any(f.startswith("points/") for f in files)
    assert {"progress/journal.json", "progress/start.npz", "progress/0+/end.json"} <= set(files)
    assert not any(f.endswith(".tmp") for f in files)
    stored = sorted((out / "progress").glob("*/*.npz"))
    assert len(stored) >= 90 and all(read_arrays(f) for f in stored)     # each whole (written, then renamed)
    # a file cut short (as by a writer that did not rename) counts as not written: that point is redone
    last = max((out / "progress" / "s0+").glob("*.npz"))
    last.write_bytes(last.read_bytes()[:200])
    capsys.readouterr()
    with solves() as after:
        assert main(["continue", str(cfg), *DW_ARGS, "--out", str(out)]) == 0
    assert "resuming the unfinished run" in capsys.readouterr().out
    _same_run(out, ref)
    resumed = read_continuation(out)["summary"]["resumed_points"]
    assert len(stored) - 2 <= resumed <= len(stored) - 1
    assert read_continuation(ref)["summary"]["resumed_points"] == 0
    # fewer solves than the whole run; together the two runs did the work once, and the few steps
    # the interruption and the torn file cut short
    assert after[0] < fresh - 80 and fresh <= before[0] + after[0] <= fresh + 6, (before[0], after[0], fresh)


@pytest.mark.slow
def test_a_killed_run_with_two_workers_resumes_serially_to_the_same_files(reference, tmp_path):
    """SIGKILL to the command and its worker processes while branches are followed on them; the
    same command without --workers finishes it: the journal does not depend on the workers."""
    cfg, ref, _ = reference
    out = tmp_path / "o"
    code = "import sys; from rodopt.cli import main; sys.exit(main(sys.argv[1:]))"
    proc = subprocess.Popen([sys.executable, "-c", code, "continue", str(cfg), *DW_ARGS, "--out", str(out),
                             "--workers", "2"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)        # its own process group: the workers die with it
    try:
        deadline = time.monotonic() + 60
        while len(list((out / "progress").glob("s*/*.npz"))) < 20:
            assert proc.poll() is None, "the run ended before it could be killed"
            assert time.monotonic() < deadline
            time.sleep(0.02)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(10)
    assert proc.returncode == -signal.SIGKILL
    files = _files(out)
    assert not set(RESULTS) & set(files)
    assert all(read_arrays(f) for f in (out / "progress").glob("*/*.npz"))
    (out / "progress" / "s0+" / ".000999.npz.x.tmp").write_bytes(b"torn")     # a temporary left by the kill
    assert main(["continue", str(cfg), *DW_ARGS, "--out", str(out)]) == 0
    _same_run(out, ref)
    assert read_continuation(out)["summary"]["resumed_points"] >= 65 + 20
    assert not [f for f in _files(out) if f.endswith(".tmp") or f.endswith(".lock")]


def test_the_progress_of_another_run_is_refused_and_left_as_it_is(tmp_path, capsys):
    cfg = tmp_path / "s.yaml"
    cfg.write_text(SIMPLE)
    out = tmp_path / "o"
    with interrupted_after(3):
        assert main(["continue", str(cfg), *SIMPLE_ARGS, "--out", str(out)]) == 130
    before = _files(out)
    assert "progress/journal.json" in before and not set(RESULTS) & set(before)
    capsys.readouterr()
    other = ["--param", "domain.ends", "--from", "2", "--to", "0.9", "--ds", "0.1"]
    assert main(["continue", str(cfg), *other, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "unfinished continuation of another run" in err and "run that command again" in err
    assert _files(out) == before
    # its own command finishes it; the other run is then refused as a finished run of another key
    assert main(["continue", str(cfg), *SIMPLE_ARGS, "--out", str(out)]) == 0
    assert read_continuation(out)["complete"] and not (out / "progress").exists()
    finished = _files(out)
    assert main(["continue", str(cfg), *other, "--out", str(out)]) == 2
    assert "holds the finished continuation of another run" in capsys.readouterr().err
    assert _files(out) == finished


@pytest.mark.slow
def test_two_workers_give_the_branches_and_special_points_of_the_serial_run(reference, tmp_path, capsys):
    """The two bifurcation points of u ≡ 0 are switched at on two worker processes at once; the
    branches keep the serial numbers (by the order of their bifurcation points)."""
    cfg, ref, _ = reference
    out = tmp_path / "o"
    capsys.readouterr()
    assert main(["continue", str(cfg), *DW_ARGS, "--out", str(out), "--workers", "2"]) == 0
    assert "2 branch switches at once on 2 worker process(es)" in capsys.readouterr().out
    _same_run(out, ref)
    assert read_continuation(out)["summary"]["workers"] == 2
    # the library call, no folder: the same, and --workers is no part of the run key
    run = rodopt.api.continue_branch(cfg, "model.params.alpha", 1, 30, max_branches=3, workers=2)
    cols = ("branch", "point", "param", "energy", "stable", "morse_index", "kind", "special", "s")
    assert [tuple(r[k] for k in cols) for r in run.rows] == [tuple(r[k] for k in cols) for r in read_branches(ref)]
    assert run.record["run_key"] == read_continuation(ref)["run_key"]


@pytest.mark.slow
def test_the_branch_switches_go_out_in_the_serial_order_while_there_is_room():
    """follow_branch with a switch runner: the batch is the next switches the serial loop would
    make (two, with room for two more branches, of the three bifurcation points), and the result
    is the serial one."""
    import numpy as np
    from rodopt import Problem, make_mesh, make_model
    from rodopt.continuation import ContinuationOptions, follow_branch, switch_task
    mesh = make_mesh(1.0, 20)

    def family(a):
        return Problem(make_model("double-well", {"alpha": a}), mesh, 0.0, 0.0, constraints=())
    opts = ContinuationOptions(ds=0.2, ds_max=2.0)
    batches = []

    def runner(tasks):
        batches.append([name for name, _ in tasks])
        for name, payload in reversed(tasks):           # in any order
            yield name, switch_task(family, 1.0, 1.0, 60.0, opts, payload, None, name)
    kw = dict(direction=+1, max_branches=3, options=opts)
    serial = follow_branch(family, 1.0, 1.0, 60.0, np.zeros(mesh.n), **kw)
    res = follow_branch(family, 1.0, 1.0, 60.0, np.zeros(mesh.n), switch_runner=runner, **kw)
    assert batches == [["s0", "s1"]]
    assert [s.switched for s in res.special_points] == [s.switched for s in serial.special_points] == [(1,), (2,), ()]
    assert [(b.parent, b.origin, b.ends, len(b.points)) for b in res.branches] == \
        [(b.parent, b.origin, b.ends, len(b.points)) for b in serial.branches]
    for b, c in zip(serial.branches, res.branches):
        assert all(np.array_equal(p.u, q.u) and p.stable == q.stable for p, q in zip(b.points, c.points))
    assert json.dumps([s.to_dict() for s in res.special_points]) == json.dumps([s.to_dict() for s in serial.special_points])
