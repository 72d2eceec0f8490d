"""The house: a new constraint or method is one class; multipliers are read by name; errors are told apart."""

import ast
import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

import rodopt
from rodopt import Direct, Length, Method, Problem, SolverOptions, Warm, Windows, make_mesh, make_model, solve
from rodopt.cli import main
from rodopt.constraints import Constraint, Rows
from rodopt.transcribe import transcribe

ROOT = Path(__file__).resolve().parents[1]
SIMPLE = make_model("simple")


@dataclass(frozen=True)
class Mean(Constraint):
    """∫₀ᵀ u = value: one linear row ζ_N = value, written here as a user would write a new constraint."""

    value: float
    name = "mean"

    def apply(self, layout, offset, w, u):
        A = sp.csr_matrix(([1.0], ([0], [layout.zeta(layout.mesh.n - 1)])), shape=(1, layout.n_w))
        return [Rows("mean", np.array([self.value]), np.array([self.value]), A=A)]

    def invert(self, mesh, u, lam):
        return {"value": self.value, "multiplier": -float(lam["mean"][0])}


def test_a_new_constraint_is_one_class_and_its_multiplier_is_read_by_name():
    mesh = make_mesh(5.0, 30)
    sols = {v: solve(Problem(SIMPLE, mesh, constraints=(Windows(), Mean(v)))) for v in (1.499, 1.5, 1.501)}
    assert all(s.success for s in sols.values())
    s = sols[1.5]
    assert s.zeta[-1] == pytest.approx(1.5, abs=1e-9)
    # the multiplier is dF*/d(value), whatever position the row has
    fd = (sols[1.501].energy - sols[1.499].energy) / 0.002
    assert s.constraints["mean"]["multiplier"] == pytest.approx(fd, rel=1e-4)
    assert abs(fd) > 0.01


def test_row_names_of_the_transcription():
    mesh = make_mesh(4.0, 20)
    tr = transcribe(Problem(make_model("rod", {"r": 2.0, "alpha": 0.5}), mesh,
                            constraints=(Windows(), Length(60.0, radius=2.0))))
    sizes = {k: v.stop - v.start for k, v in tr.rows.items()}
    assert sizes == {"zeta": mesh.n - 1, "windows": len(mesh.pairs), "length.value": 1,
                     "length.recursion": mesh.n - 1}
    assert tr.lbg[tr.rows["length.value"]] == pytest.approx([60.0])
    assert np.all(np.isinf(tr.ubg[tr.window_rows]))


@dataclass(frozen=True)
class CoarseFirst(Method):
    """Solve on a mesh of half the resolution, then warm-start the given mesh from it: one new class."""

    name = "coarse-first"

    def solve(self, problem, options=None):
        coarse = replace(problem, mesh=make_mesh(problem.mesh.T, problem.mesh.per_turn // 2, problem.mesh.window))
        return replace(Warm(Direct().solve(coarse, options)).solve(problem, options), method=self.name)


def test_a_new_method_is_one_class():
    p = Problem(SIMPLE, make_mesh(6.0, 40))
    a, b = solve(p, CoarseFirst()), solve(p)
    assert a.success and a.method == "coarse-first" and b.method == "direct"
    assert a.energy == pytest.approx(b.energy, rel=1e-9)          # convex: one minimizer


def test_internal_error_exits_1_with_one_line_and_the_traceback_in_a_log(tmp_path, capsys, monkeypatch):
    import rodopt.analysis as analysis

    def broken(*a, **k):
        raise FloatingPointError("operands could not be broadcast (planted)")

    monkeypatch.setattr(analysis, "polish", broken)
    cfg = tmp_path / "c.yaml"
    cfg.write_text("domain: {T: 4}\nmesh: {per_turn: 20}\n")
    out = tmp_path / "o"
    assert main(["solve", str(cfg), "--out", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "internal error" in err[0] and "config error" not in err[0]
    log = out / "rodopt-error.log"
    assert str(log) in err[0] and "FloatingPointError" in log.read_text() and "Traceback" in log.read_text()
    assert not (out / "summary.json").exists() and not (out / "solution.nc").exists()


def _module(path: Path) -> str:
    """``continuation.step`` for rodopt/continuation/step.py, ``continuation`` for its __init__.py."""
    parts = list(path.relative_to(ROOT / "rodopt").with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _forwarder(node) -> bool:
    """A module-level ``__getattr__`` (PEP 562): it forwards names that moved to a module above
    (``rodopt.api.continue_branch`` to :mod:`rodopt.runs`) for their old import paths; nothing of
    the module's own calls it."""
    return isinstance(node, ast.FunctionDef) and node.name == "__getattr__"


def _runtime_imports(tree):
    """The ImportFrom nodes of a module, imports under ``if TYPE_CHECKING:`` left out (annotations
    only), and those of a module's forwarder of moved names (:func:`_forwarder`)."""
    todo = [n for n in tree.body if not _forwarder(n)] if isinstance(tree, ast.Module) else [tree]
    while todo:
        node = todo.pop()
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            todo.extend(node.orelse)
            continue
        if isinstance(node, ast.ImportFrom):
            yield node
        todo.extend(ast.iter_child_nodes(node))


def _imports(path: Path) -> set[str]:
    """The rodopt modules `path` imports, as :func:`_module` names them."""
    me = _module(path)
    package = me.split(".") if path.stem == "__init__" else me.split(".")[:-1]
    out = set()
    for node in _runtime_imports(ast.parse(path.read_text())):
        if node.level == 0:
            continue
        base = package[:len(package) - (node.level - 1)] if node.level > 1 else package
        target = ".".join(base + ([node.module] if node.module else []))
        out.add(target)
    return out - {me, ""}


def _modules() -> dict:
    return {_module(p): p for p in (ROOT / "rodopt").rglob("*.py") if _module(p)}


def test_the_package_imports_flow_one_way():
    paths = _modules()
    # a subpackage is one layer: its modules may import each other, but not in a cycle
    for coarse in (False, True):
        name = (lambda m: m.split(".")[0]) if coarse else (lambda m: m)
        mods: dict = {}
        for m, p in paths.items():
            mods.setdefault(name(m), set()).update(name(t) for t in _imports(p))
        for m in mods:
            mods[m].discard(m)
        state = {}

        def visit(m, stack):
            if state.get(m) == "done":
                return
            assert state.get(m) != "open", "import cycle: " + " -> ".join(stack + [m])
            state[m] = "open"
            for n in mods.get(m, ()):
                visit(n, stack + [m])
            state[m] = "done"

        for m in mods:
            visit(m, [])


def _layers() -> dict:
    """The import graph with each subpackage as one node: {layer: layers it imports}."""
    mods: dict = {}
    for m, p in _modules().items():
        mods.setdefault(m.split(".")[0], set()).update(t.split(".")[0] for t in _imports(p))
    return {m: targets - {m} for m, targets in mods.items()}


def _floors(graph: dict) -> tuple[int, list]:
    """The longest import chain of `graph` (acyclic): its length in modules, and the chain, top first."""
    memo: dict = {}

    def chain(m):
        if m not in memo:
            memo[m] = [m] + max((chain(n) for n in graph.get(m, ()) if n in graph), key=len, default=[])
        return memo[m]

    top = max((chain(m) for m in graph), key=len)
    return len(top), top


#: The longest import chain between rodopt's layers (a subpackage counts once) is at most this
#: many modules (17 before the moves listed in docs/architecture.rst, "The import picture").
MAX_FLOORS = 11


def test_the_import_picture_has_at_most_max_floors():
    n, chain = _floors(_layers())
    assert n <= MAX_FLOORS, " -> ".join(chain)
    # the methods stand below the analysis that judges their results (Multistart is given it)
    assert not {"analysis", "diagnostics"} & _layers()["methods"]
    # the floor count itself: a planted chain of four, and a branch that does not lengthen it
    assert _floors({"a": {"b", "d"}, "b": {"c"}, "c": {"d"}, "d": set(), "e": {"d"}}) == (4, ["a", "b", "c", "d"])


#: No module of the package is longer than this (one concept per module).
MAX_MODULE_LINES = 1200


def test_no_module_is_over_1200_lines():
    long = {m: n for m, p in _modules().items() if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES}
    assert long == {}


def _private_imports(tree) -> list[str]:
    """Names with a leading underscore that a module imports from rodopt (its own or another module)."""
    return [a.name for node in _runtime_imports(tree) if node.level or (node.module or "").startswith("rodopt")
            for a in node.names if a.name.startswith("_") and not a.name.startswith("__")]


def test_no_private_name_is_imported_across_modules():
    bad = {m: names for m, p in _modules().items() if (names := _private_imports(ast.parse(p.read_text())))}
    assert bad == {}


def test_moved_names_are_forwarded_from_their_old_paths_and_only_those():
    import rodopt.api
    import rodopt.runs
    assert all(getattr(rodopt.api, n) is getattr(rodopt.runs, n) for n in rodopt.api.RUNS_NAMES)
    with pytest.raises(AttributeError, match="no attribute 'nothing_here'"):
        rodopt.api.nothing_here
    # a forwarder's imports are left out of the picture, any other function's are not
    planted = ast.parse("def __getattr__(n):\n    from .runs import x\ndef f():\n    from .kkt import y\n")
    assert [n.module for n in _runtime_imports(planted)] == ["kkt"]
    forwarders = sorted(m for m, p in _modules().items() if any(_forwarder(n) for n in ast.parse(p.read_text()).body))
    assert forwarders == ["api"]


def test_no_test_module_imports_another():
    """Helpers shared by test modules live in a helper module (tests/closed_forms.py), so that
    running one test file never depends on another's import-time state."""
    tests = {p.stem for p in (ROOT / "tests").glob("test_*.py")}
    bad = {p.name: mods for p in (ROOT / "tests").glob("*.py")
           if (mods := sorted({n.module for n in ast.walk(ast.parse(p.read_text()))
                               if isinstance(n, ast.ImportFrom) and n.module in tests}
                              | {a.name for n in ast.walk(ast.parse(p.read_text())) if isinstance(n, ast.Import)
                                 for a in n.names if a.name in tests}))}
    assert bad == {}


def test_the_architecture_checks_read_the_subpackage_and_catch_planted_faults():
    mods = _modules()
    assert "continuation.step" in mods and "continuation" in mods
    assert {"continuation.families", "continuation.stability", "mesh"} <= _imports(mods["continuation.step"])
    planted = ast.parse("from ..mesh import _private, public\nif TYPE_CHECKING:\n    from .x import _only_typed\n"
                        "def f():\n    from rodopt.kkt import _late\n")
    assert sorted(_private_imports(planted)) == ["_late", "_private"]


def test_every_public_record_is_exported():
    for name in ("Solution", "Analysis", "Check", "Diagnostics", "KKTPoint", "Prediction", "Tolerances",
                 "HomotopyPath", "MultistartRecord", "Minimum", "Problem", "Windows", "Length", "Shortening",
                 "Direct", "Warm", "FromSimple", "Homotopy", "Multistart", "Exact", "analyze", "crosscheck"):
        assert name in rodopt.__all__ and hasattr(rodopt, name), name


#: Names of documents that live outside the repository (spelled in pieces, so that this file
#: does not itself name them).
OUTSIDE = ("MATH" + ".md", "FINDINGS" + ".md", ".." + "/shared")


def test_no_file_names_a_document_outside_the_repository():
    texts = [p for d in ("rodopt", "tests", "docs", "benchmarks", "configs") for p in (ROOT / d).rglob("*")
             if p.is_file() and p.suffix in (".py", ".rst", ".md", ".yaml", ".txt") and "_build" not in p.parts
             and "auto_examples" not in p.parts and p.name != "test_architecture.py"]
    texts.append(ROOT / "README.md")
    bad = [str(p.relative_to(ROOT)) for p in texts
           if any(s in p.read_text(errors="ignore") for s in OUTSIDE)]
    assert bad == []


def test_summary_json_has_one_writer_and_keeps_the_first_round_s_keys(tmp_path):
    cfg = rodopt.Config.from_dict({"domain": {"T": 4.91635}, "mesh": {"per_turn": 30}})
    rodopt.run(cfg, tmp_path)
    s = json.loads((tmp_path / "summary.json").read_text())
    first_round = {"success", "status", "result", "message", "energy", "T", "per_turn", "nodes", "windows",
                   "iterations", "build_seconds", "solve_seconds", "u_max_abs", "B_min", "contact", "versions",
                   "kkt", "theory", "diagnostics"}
    assert first_round <= set(s) and s["schema_version"] == 1
    assert {"total_mass", "intervals", "points", "tolerance", "atoms", "x0", "P", "case"} <= set(s["contact"])
    back = rodopt.load(tmp_path / "solution.nc")
    assert back.energy == s["energy"] and back.method == "direct"


def test_every_subpackage_is_installed():
    """A wheel holds the packages pyproject.toml lists: each subpackage of rodopt must be one of them."""
    import tomllib
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {"rodopt"} | {f"rodopt.{p.parent.name}" for p in (ROOT / "rodopt").glob("*/__init__.py")}
    assert found <= listed and len(found) >= 3
