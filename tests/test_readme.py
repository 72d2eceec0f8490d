"""The README's Quick start and Python examples are what CI and users run."""

import re

import pytest


def _quick_start(text):
    sec = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```[a-z]*\n(.*?)```", sec, re.S)


def test_quick_start_has_one_block_of_two_commands(root):
    blocks = _quick_start((root / "README.md").read_text())
    assert len(blocks) == 1
    cmds = [c for c in blocks[0].splitlines() if c.strip()]
    assert len(cmds) == 2
    assert re.fullmatch(r"pip install \. && rodopt solve (configs/\S+\.yaml)", cmds[0])
    assert (root / cmds[0].split()[-1]).is_file()
    assert "[test]" in cmds[1] and "pytest" in cmds[1]


def test_ci_runs_exactly_the_readme_test_command(root):
    test_cmd = [c for c in _quick_start((root / "README.md").read_text())[0].splitlines() if c.strip()][1]
    ci = (root / ".ci" / "run").read_text().splitlines()
    assert test_cmd in ci


@pytest.mark.parametrize("index", [0, 1])
def test_python_examples_run(root, tmp_path, monkeypatch, index):
    text = (root / "README.md").read_text()
    api = text.split("## Python API", 1)[1].split("\n## ", 1)[0]
    code = re.findall(r"```python\n(.*?)```", api, re.S)[index]
    monkeypatch.chdir(tmp_path)
    (tmp_path / "configs").symlink_to(root / "configs")
    exec(compile(code, f"README python block {index}", "exec"), {})
