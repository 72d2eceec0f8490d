"""Helpers for the tests of interrupted and resumed continuations (shared by several test modules)."""

from contextlib import contextmanager
from pathlib import Path

import pytest

import rodopt.continuation.step
import rodopt.runs
from rodopt.io import read_branches, read_continuation, read_special_points


@contextmanager
def solves():
    """Count the corrector solves (every point, trial and location step is one)."""
    count = [0]
    real = rodopt.continuation.step.Continuer.correct

    def counted(self, *a, **k):
        count[0] += 1
        return real(self, *a, **k)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(rodopt.continuation.step.Continuer, "correct", counted)
        yield count


@contextmanager
def interrupted_after(points: int):
    """Ctrl-C once the progress callback reports `points` accepted points."""
    real = rodopt.runs._ContinuationProgress.__call__

    def stop(self, info):
        if info["points"] >= points:
            raise KeyboardInterrupt
        real(self, info)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(rodopt.runs._ContinuationProgress, "__call__", stop)
        yield


def files(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}


def same_run(out: Path, ref: Path) -> None:
    """The files of `out` are those of `ref`: every row of branches.csv, every special point."""
    assert read_branches(out) == read_branches(ref)
    assert read_special_points(out) == read_special_points(ref)
    a, b = read_continuation(out)["summary"], read_continuation(ref)["summary"]
    assert a["branch_ends"] == b["branch_ends"] and a["special_points"] == b["special_points"]
    assert sorted(f for f in files(out) if f.startswith("points/")) == \
        sorted(f for f in files(ref) if f.startswith("points/"))
    assert not (out / "progress").exists()
