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


def test_ci_tests_the_oldest_allowed_versions_of_every_dependency(root):
    """.ci/lowest.py turns each declared lower bound into a pin, and CI installs with it: a
    dependency without a lower bound would make the oldest allowed versions undefined."""
    import subprocess
    import sys
    import tomllib
    project = tomllib.loads((root / "pyproject.toml").read_text())["project"]
    r = subprocess.run([sys.executable, str(root / ".ci" / "lowest.py"), "test"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    pins = dict(line.split("==") for line in r.stdout.split())
    names = [re.match(r"[A-Za-z0-9_.\-]+", s).group(0) for s in project["dependencies"]
             + project["optional-dependencies"]["test"]]
    assert sorted(pins) == sorted(names) and all(re.fullmatch(r"[0-9][0-9.]*", v) for v in pins.values())
    assert "casadi" in pins and pins["casadi"].startswith("3.8")
    ci = (root / ".ci" / "run").read_text()
    assert ".ci/lowest.py test" in ci and "PIP_CONSTRAINT" in ci
