"""The continuation guide's commands run as written on the shipped configurations, and print the
lines the guide shows (numbers within a tolerance; ``…`` stands for any text)."""

import re
import shlex
from pathlib import Path

import pytest

from rodopt.cli import main

ROOT = Path(__file__).resolve().parents[1]
GUIDE = ROOT / "docs" / "user_guide" / "continuation.rst"
NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def _blocks() -> list[tuple[str, list[str]]]:
    """(command, expected lines) of each ``$ rodopt`` line in the guide's console blocks."""
    out, block = [], False
    for line in GUIDE.read_text(encoding="utf-8").splitlines():
        if line.startswith(".. code-block:: console"):
            block = True
            continue
        if block and line and not line.startswith(" "):
            block = False
        if not block:
            continue
        text = line[3:] if line.startswith("   ") else line.strip()
        if text.startswith("$ rodopt "):
            out.append((text[2:], []))
        elif text.strip() and text.strip() != "…" and out:
            out[-1][1].append(text.rstrip())
    return out


def _pattern(expected: str) -> tuple[re.Pattern, list[float]]:
    """A regex matching `expected` with its numbers captured and ``…`` as any text, and those numbers."""
    parts, numbers, pos = [], [], 0
    for m in re.finditer(NUMBER + "|…", expected):
        parts.append(re.escape(expected[pos:m.start()]))
        if m.group() == "…":
            parts.append(".*?")
        else:
            parts.append(f"({NUMBER})")
            numbers.append(float(m.group()))
        pos = m.end()
    parts.append(re.escape(expected[pos:]))
    return re.compile("".join(parts)), numbers


COMMANDS = _blocks()


def test_the_guide_opens_with_four_commands_and_their_plots():
    runs = [c for c, _ in COMMANDS if c.startswith("rodopt continue")]
    plots = [c for c, _ in COMMANDS if c.startswith("rodopt plot")]
    assert len(runs) == 4 and len(plots) == 4
    assert all(shlex.split(c)[2].startswith("configs/") and (ROOT / shlex.split(c)[2]).is_file() for c in runs)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("guide")
    (tmp / "configs").symlink_to(ROOT / "configs", target_is_directory=True)
    return tmp


#: What each continue command printed, run once in the shared folder (any test order).
_RUNS: dict = {}


def _run_once(command: str, workdir, capsys) -> tuple[int, list[str]]:
    if command not in _RUNS:
        capsys.readouterr()
        code = main(shlex.split(command)[1:])
        _RUNS[command] = code, capsys.readouterr().out.splitlines()
    return _RUNS[command]


@pytest.mark.parametrize("k", range(len(COMMANDS)), ids=[c.split(" --")[0][7:] for c, _ in COMMANDS])
def test_a_guide_command_runs_and_prints_what_the_guide_shows(k, workdir, capsys, monkeypatch):
    command, expected = COMMANDS[k]
    monkeypatch.chdir(workdir)
    if command.startswith("rodopt plot"):                  # its run is the command before it
        run = COMMANDS[k - 1][0]
        assert run.startswith("rodopt continue") and _run_once(run, workdir, capsys)[0] == 0
        code = main(shlex.split(command)[1:])
        printed = capsys.readouterr().out.splitlines()
    else:
        code, printed = _run_once(command, workdir, capsys)
    assert code == 0, command
    for line in expected:
        pattern, numbers = _pattern(line.strip())
        hits = [m for m in map(pattern.search, printed) if m]
        assert hits, f"{command}: no line like {line.strip()!r}"
        got = [[float(g) for g in m.groups()] for m in hits]
        assert any(g == pytest.approx(numbers, rel=1e-6, abs=1e-6) for g in got), \
            f"{command}: {line.strip()!r}; printed {[m.group() for m in hits]}"
    if command.startswith("rodopt plot"):
        folder = workdir / shlex.split(command)[2]
        assert any((folder / f).stat().st_size > 1000 for f in ("bifurcation.png", "curve.png")
                   if (folder / f).exists())
