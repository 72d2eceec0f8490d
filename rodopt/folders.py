"""Run folders: which kind of run a results folder holds, and the guards every run applies to it.

A run of ``rodopt solve``, ``sweep``, ``continue`` or ``continue --event`` writes its folder's
kind first (:data:`MARKER`, ``{"kind": …}``), before any result, under the folder's lock
(:func:`rodopt.workers.folder_lock`).  A run of another kind is refused on that folder — exit 2,
the message naming both kinds — also when the run there was interrupted before its first
table (a continuation with only ``progress/``, a sweep with only ``points/``), so that the
command which started a folder is always the one that resumes it.  A folder written before
the marker existed is recognised by its files (:data:`EVIDENCE`), as it always was.

:class:`RunFolder` is the one implementation: the kind check, the lock, the marker, the record
of a finished run (its run key) and of another run, and removing a folder that a run created
and left empty.
"""

from __future__ import annotations

import json
import re
from contextlib import contextmanager, nullcontext
from pathlib import Path

from .errors import FolderKindError

__all__ = ["MARKER", "KINDS", "EVIDENCE", "RunFolder", "folder_kind", "marked_kind", "kind_name"]

#: The file naming a folder's kind, written first by every run.
MARKER = ".rodopt-run.json"
#: Version of the marker's layout (``schema_version``).
MARKER_VERSION = 1

#: The kinds of run folder: kind -> (what the folder is called, the command that writes and resumes it).
KINDS: dict[str, tuple[str, str]] = {
    "solve": ("a solve folder", "rodopt solve"),
    "sweep": ("a sweep folder", "rodopt sweep"),
    "continuation": ("a continuation folder", "rodopt continue"),
    "curve": ("a two-parameter curve folder", "rodopt continue --event"),
}

#: How a folder without the marker (written by an older rodopt, or a run killed before it) is
#: recognised: the first kind with one of its files there, in this order.
EVIDENCE: tuple[tuple[str, str], ...] = (
    ("curve", "curve.json"), ("curve", "curve.csv"),
    ("continuation", "continuation.json"), ("continuation", "branches.csv"),
    ("continuation", "special_points.json"), ("continuation", "progress/"),
    ("sweep", "sweep.csv"), ("sweep", "events.json"), ("sweep", "trials/"),
    ("solve", "solution.nc"), ("solve", "summary.json"),
)

#: A continuation's point files (``points/<branch>_<point>.nc``); a sweep's are named by a hash.
_CONTINUATION_POINT = re.compile(r"\d+_\d+\.nc")


def kind_name(kind: str) -> str:
    """'a sweep folder' for 'sweep'; an unknown kind by its name."""
    return KINDS[kind][0] if kind in KINDS else f"a folder of kind {kind!r}"


def marked_kind(path) -> str | None:
    """The kind the marker of folder `path` names, or None (no marker, or one that cannot be read):
    the kind of the run holding the folder's lock, which wrote it first."""
    return _marker(Path(path))


def _marker(path: Path) -> str | None:
    """The kind the marker names, or None (no marker, or one that cannot be read)."""
    try:
        data = json.loads((path / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    kind = data.get("kind") if isinstance(data, dict) else None
    return kind if isinstance(kind, str) and kind else None


def folder_kind(path) -> tuple[str, str] | None:
    """(kind, what shows it) of the run in folder `path`, or None (no folder, or no run there).

    The marker decides; without one, the folder's files (:data:`EVIDENCE`), and a ``points/``
    folder alone by its file names (a killed run that wrote no table yet).
    """
    path = Path(path)
    if not path.is_dir():
        return None
    kind = _marker(path)
    if kind is not None:
        try:        # a marker alone (a run killed before its first file) holds nothing to keep
            alone = all(p.name == MARKER or p.name.startswith(".") and p.name.endswith((".tmp", ".lock"))
                        for p in path.iterdir())
        except OSError:
            alone = False
        return None if alone else (kind, MARKER)
    for kind, name in EVIDENCE:
        if (path / name.rstrip("/")).is_dir() if name.endswith("/") else (path / name).is_file():
            return kind, name
    points = path / "points"
    names = [f.name for f in points.glob("*.nc")] if points.is_dir() else []
    if names:
        return ("continuation" if all(_CONTINUATION_POINT.fullmatch(n) for n in names) else "sweep"), "points/"
    return None


class RunFolder:
    """The output folder of one run of kind `kind` (:data:`KINDS`).

    Parameters
    ----------
    path : path
        The folder (need not exist).
    kind : str
        The kind of this run.
    key : str
        How messages name the folder's option (``--out``).
    """

    def __init__(self, path, kind: str, key: str = "--out"):
        if kind not in KINDS:
            raise ValueError(f"RunFolder: kind {kind!r}; expected one of {', '.join(KINDS)}")
        self.path, self.kind, self.key = Path(path), kind, key

    def __repr__(self) -> str:
        return f"RunFolder({str(self.path)!r}, {self.kind!r})"

    def check(self) -> None:
        """Refuse a folder holding a run of another kind.

        Raises
        ------
        FolderKindError
            Naming the folder, its kind (and the file that shows it) and this run's kind.
        """
        found = folder_kind(self.path)
        if found is None or found[0] == self.kind:
            return
        other, evidence = found
        command = KINDS[other][1] if other in KINDS else "the rodopt that wrote it"
        raise FolderKindError(
            f"{self.key} {str(self.path)!r} is {kind_name(other)} ({evidence}), not {kind_name(self.kind)}: "
            f"{KINDS[self.kind][1]} does not write into it (only {command} resumes that run); give a folder "
            f"of its own")

    def claim(self) -> bool:
        """Write the marker (the folder must exist) unless it names this kind already; True when written."""
        if _marker(self.path) == self.kind:
            return False
        from .io import write_json
        write_json(self.path / MARKER, {"schema_version": MARKER_VERSION, "kind": self.kind})
        return True

    @contextmanager
    def hold(self, lock=None, clean=None):
        """Hold the folder for the block: create it, take ``lock(path)`` (a context manager, e.g.
        :func:`rodopt.workers.folder_lock`; none: no lock), check its kind again under the lock,
        call ``clean(path)`` (what killed writers left), write the marker, then run the block.

        A folder the block leaves without a result — only the marker this run wrote — loses the
        marker again, and the folder too when this run created it (a failed start, an interrupt).
        """
        self.check()
        created = not self.path.exists()
        wrote = False
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            with (lock(self.path) if lock is not None else nullcontext()):
                self.check()
                if clean is not None:
                    clean(self.path)
                wrote = self.claim()
                yield self
        finally:
            self._release(created, wrote)

    def _release(self, created: bool, wrote: bool) -> None:
        try:
            left = [p.name for p in self.path.iterdir()] if self.path.is_dir() else []
        except OSError:
            return
        if wrote and left == [MARKER]:
            try:
                (self.path / MARKER).unlink()
                left = []
            except OSError:
                pass
        if created and not left:
            try:
                self.path.rmdir()
            except OSError:
                pass

    def record(self, read):
        """``read(path)``: the run record in the folder, or None when it is missing or unreadable."""
        try:
            return read(self.path)
        except ValueError:
            return None

    def finished(self, run_key: str, read):
        """The record of the finished run of `run_key` here (``complete`` true), else None."""
        rec = self.record(read)
        return rec if isinstance(rec, dict) and rec.get("complete") and rec.get("run_key") == run_key else None

    def other_run(self, run_key: str, read):
        """The record of a finished run of another run key here, which a new run must not overwrite."""
        rec = self.record(read)
        return rec if isinstance(rec, dict) and rec.get("complete") and rec.get("run_key") != run_key else None
