"""Property-based and fuzz tests: random valid configs, the mirror symmetry, hostile input files."""

import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rodopt import Config, Problem, make_mesh, make_model, solve
from rodopt import build_problem, run
from rodopt.config import ConfigError, apply_sets, load_yaml
from rodopt.models import ModelError, parse_expression
from rodopt.solution import IPOPT_STATUS, Result
from rodopt.sweep import expand

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted((ROOT / "configs").glob("*.yaml"))
#: Fuzz examples per test: time-boxed to ~15 s in the default run; RODOPT_FUZZ=20 runs 20× longer.
FUZZ = max(1, int(float(os.environ.get("RODOPT_FUZZ", "1")) * 100))

MODELS = st.one_of(
    st.just({"name": "simple"}),
    st.builds(lambda r, a: {"name": "rod", "params": {"r": r, "alpha": a}},
              st.floats(1.2, 4.0), st.floats(0.05, 2.0)),
    st.builds(lambda a: {"name": "double-well", "params": {"alpha": a}}, st.floats(0.0, 5.0)),
)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(model=MODELS, T=st.floats(0.3, 6.0), per_turn=st.integers(4, 24),
       ends=st.tuples(st.floats(-0.5, 1.5), st.floats(-0.5, 1.5)))
def test_random_valid_configs_solve_or_fail_with_a_documented_status(model, T, per_turn, ends):
    cfg = Config.from_dict({"model": model, "domain": {"T": T, "u_left": ends[0], "u_right": ends[1]},
                            "mesh": {"per_turn": per_turn}, "solver": {"max_iter": 400}})
    with tempfile.TemporaryDirectory() as out:
        sol, an = run(cfg, out)              # never raises
        files = sorted(p.name for p in Path(out).iterdir())
    assert files == [".rodopt-run.json", "solution.nc", "summary.json"]
    assert isinstance(sol.result, Result) and sol.result.message
    if not sol.success:
        assert sol.status in IPOPT_STATUS or sol.result is Result.ERROR
    else:
        # what a success claims, recomputed: the windows hold, and the polished point is a
        # KKT point of the discrete problem
        assert np.all(np.isfinite(sol.u)) and an is not None
        assert sol.B.size == 0 or sol.B.min() >= -1e-8 * max(1.0, float(np.abs(sol.zeta).max()))
        assert an.kkt.residual_after["max"] <= 1e-5, an.kkt.residual_after
        assert sol.u[0] == pytest.approx(ends[0]) and sol.u[-1] == pytest.approx(ends[1])


@settings(max_examples=20, deadline=None)
@given(T=st.floats(0.4, 8.0), per_turn=st.integers(4, 40),
       ends=st.tuples(st.floats(-0.3, 1.5), st.floats(-0.3, 1.5)))
def test_energy_is_invariant_under_the_mirror_with_swapped_end_values(T, per_turn, ends):
    # x → T − x maps the (symmetric) shift-closed mesh and its windows onto themselves, so
    # the convex problem with (a, b) is the mirror image of the one with (b, a)
    mesh = make_mesh(T, per_turn)
    one = solve(Problem(make_model("simple"), mesh, u_left=ends[0], u_right=ends[1]))
    two = solve(Problem(make_model("simple"), mesh, u_left=ends[1], u_right=ends[0]))
    assert one.success and two.success
    assert one.energy == pytest.approx(two.energy, rel=1e-8, abs=1e-9)
    assert np.abs(one.u - two.u[::-1]).max() < 1e-5


# ---- fuzz: hostile bytes and mutated shipped files never raise anything but ConfigError ----

def _load_or_refuse(data: bytes):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "c.yaml"
        path.write_bytes(data)
        try:
            raw = load_yaml(path)
            if isinstance(raw, dict) and "sweep" in raw:
                expand(raw)
                return
            cfg = Config.from_yaml(path)
        except ConfigError as exc:
            assert str(exc) and "Traceback" not in str(exc)
            return
    if cfg.domain.T * cfg.mesh.per_turn <= 2e4:             # build small ones (model sampling, box)
        try:
            build_problem(cfg)
        except ConfigError:
            pass


@st.composite
def mutated(draw):
    text = draw(st.sampled_from(SHIPPED)).read_bytes()
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(text)))
        op = draw(st.sampled_from(["delete", "insert", "replace"]))
        chunk = draw(st.sampled_from([b":", b"{", b"}", b"[", b"]", b"-", b"\n", b" ", b"'", b'"', b"0", b"-1",
                                      b"1e999", b".nan", b"*", b"&a", b"!!python/object:os.system", b"\xff",
                                      b"per_turn", b"T", b"u", b"^", b"(", b"sweep", b"\t"]))
        n = draw(st.integers(1, 6))
        text = (text[:i] + text[i + n:] if op == "delete" else text[:i] + chunk + text[i:] if op == "insert"
                else text[:i] + chunk + text[i + len(chunk):])
    return text


@settings(max_examples=3 * FUZZ, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=mutated())
def test_fuzz_mutated_shipped_configs(data):
    _load_or_refuse(data)


@settings(max_examples=2 * FUZZ, deadline=None)
@given(data=st.binary(max_size=400))
def test_fuzz_random_bytes_as_config(data):
    _load_or_refuse(data)


@settings(max_examples=2 * FUZZ, deadline=None)
@given(sets=st.lists(st.text(alphabet="abcdmnoprstuT_.=[]{},:-0123456789 e", max_size=30), max_size=3))
def test_fuzz_set_overrides(sets):
    base = load_yaml(ROOT / "configs" / "simple.yaml")
    try:
        Config.from_dict(apply_sets(base, sets))
    except ConfigError as exc:
        assert str(exc)


TOKENS = ["u", "alpha", "r", "pi", "1", "2.5", "1e3", "1e999", "+", "-", "*", "/", "^", "(", ")", "sqrt", "exp",
          "log", "sin", "tanh", "abs", " ", ",", ".", "__import__", "lambda", "os", "=", "[", "'", "e"]


@settings(max_examples=5 * FUZZ, deadline=None)
@given(parts=st.lists(st.sampled_from(TOKENS), min_size=0, max_size=12) | st.lists(st.characters(), max_size=12))
def test_fuzz_expression_parser(parts):
    text = "".join(parts)
    try:
        f = parse_expression(text, {"alpha": 0.5, "r": 2.0}, key="model.a")
    except ModelError as exc:
        assert str(exc).startswith("model.a")
        return
    with np.errstate(all="ignore"):
        v = np.asarray(f(np.linspace(-2, 2, 5)), float)       # evaluates elementwise, whatever the values
    assert v.shape in ((5,), ())


# ---- fuzz: YAML structure (anchors, aliases, merge keys, nesting) ----------------------------

KEYS = ["T", "u_left", "per_turn", "name", "params", "r", "alpha", "tol", "kind", "x", "<<"]
SCALARS = ["1", "2.5", "-1", "true", "null", "'u'", "simple", "'>='", "1e999", ".nan", "[]", "{}"]


@st.composite
def yaml_structures(draw):
    """A config with anchors whose values use earlier anchors (aliases, merge keys, repeats
    that multiply), wrapped in brackets to a random depth, in random sections."""
    anchors, lines = [], []
    for i in range(draw(st.integers(0, 6))):
        kind = draw(st.sampled_from(["list", "map", "scalar"]))
        refs = [f"*{a}" for a in anchors]
        items = draw(st.lists(st.sampled_from(refs + SCALARS) if refs else st.sampled_from(SCALARS),
                              min_size=0, max_size=draw(st.integers(0, 12))))
        if kind == "list":
            value = "[" + ", ".join(items) + "]"
        elif kind == "map":
            maps = [r for r in refs if r.startswith("*m")]
            merge = [f"<<: {draw(st.sampled_from(maps))}"] if maps and draw(st.booleans()) else []
            value = "{" + ", ".join(merge + [f"{draw(st.sampled_from(KEYS[:-1]))}{k}: {v}"
                                             for k, v in enumerate(items)]) + "}"
        else:
            value = draw(st.sampled_from(SCALARS))
        name = f"{kind[0]}{i}"
        anchors.append(name)
        lines.append(f"x-{name}: &{name} {value}")
    depth = draw(st.integers(0, 80))
    refs = [f"*{a}" for a in anchors] + SCALARS
    for section in draw(st.lists(st.sampled_from(["domain", "model", "mesh", "solver", "sweep", "x-y"]),
                                 unique=True, max_size=4)):
        key = draw(st.sampled_from(KEYS))
        value = draw(st.sampled_from(refs))
        if key == "<<":
            value = draw(st.sampled_from([f"*{a}" for a in anchors if a.startswith("m")] or ["{}"]))
        body = "[" * depth + value + "]" * depth if draw(st.booleans()) else value
        lines.append(f"{section}: {{T: 3, {key}: {body}}}" if section == "domain" else f"{section}: {{{key}: {body}}}")
    return ("\n".join(lines) + "\n").encode()


@settings(max_examples=3 * FUZZ, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=yaml_structures())
def test_fuzz_yaml_anchors_aliases_merge_keys_and_nesting(data):
    import time
    t0 = time.perf_counter()
    _load_or_refuse(data)                      # never anything but ConfigError: no RecursionError, no blow-up
    assert time.perf_counter() - t0 < 5.0


def test_yaml_alias_chains_are_refused_by_their_expanded_size():
    # every level doubles (anchor i expands to 2^(i+2) - 1 nodes, the document to about
    # 2^(n+2)): the limit of 100000 nodes falls between 14 and 15 levels
    def chain(n):
        lines = ["x-a0: &a0 [1, 1]"] + [f"x-a{i}: &a{i} [*a{i - 1}, *a{i - 1}]" for i in range(1, n)]
        return "\n".join(lines) + "\ndomain: {T: 3}\n"
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "c.yaml"
        path.write_text(chain(14))
        assert load_yaml(path)["domain"] == {"T": 3}
        path.write_text(chain(15))
        with pytest.raises(ConfigError, match="expands to more than 100000 YAML nodes"):
            load_yaml(path)


# ---- fuzz: expression depth and length -------------------------------------------------------

def _nest(draw, inner: str, depth: int) -> str:
    for _ in range(depth):
        kind = draw(st.sampled_from(["paren", "neg", "call", "pow", "plus"]))
        inner = {"paren": f"({inner})", "neg": f"-{inner}", "call": f"tanh({inner})",
                 "pow": f"{inner}^1" if not inner.endswith("^1") else f"({inner})^1", "plus": f"+{inner}"}[kind]
    return inner


@st.composite
def deep_expressions(draw):
    depth = draw(st.integers(0, 120))
    terms = draw(st.integers(1, 1200))
    leaf = draw(st.sampled_from(["u", "k", "2.5", "pi", "u^2"]))
    body = _nest(draw, leaf, depth)
    return "+".join([body] + ["u"] * (terms - 1)) if draw(st.booleans()) else body, depth


@settings(max_examples=2 * FUZZ, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=deep_expressions())
def test_fuzz_expression_depth_and_length(case):
    import casadi as ca
    text, depth = case
    try:
        f = parse_expression(text, {"k": 2.0}, key="model.b")
    except ModelError as exc:
        msg = str(exc)
        assert msg.startswith("model.b") and len(msg) < 400
        assert "limit" in msg                    # only the limits refuse these well-formed texts
        return
    assert depth <= 50 or text.count("(") <= 50
    with np.errstate(all="ignore"):
        v = np.asarray(f(np.linspace(-2, 2, 5)), float)
    assert v.shape == (5,)
    x = ca.SX.sym("x")
    ca.Function("f", [x], [f(x)])                # CasADi builds it too (no recursion either)
