"""Energy densities a(u), b(u) of Problem (A): presets and safe custom expressions.

A :class:`Model` holds two callables that accept CasADi symbols *or* NumPy
arrays and act elementwise, so the transcription can apply them to a whole
vector of nodal values at once (no per-node Python loop) and post-processing can
evaluate them on plain arrays.  Derivatives are never written by hand: they come
from CasADi's algorithmic differentiation (:meth:`Model.derivatives`).

Custom models are parsed by a small recursive-descent parser into a flat list of
operations, evaluated with a stack on CasADi symbols or arrays; nothing is ever passed
to ``eval``.  Expressions are bounded in length and nesting (:data:`MAX_EXPRESSION_TOKENS`,
:data:`MAX_NESTING`), and parameter names may not shadow ``u``, ``pi`` or a function.
"""

from __future__ import annotations

import functools
import math
import operator
import re
from dataclasses import dataclass, field
from functools import cached_property
from typing import Callable

import casadi as ca
import numpy as np

__all__ = ["Model", "ModelFamily", "ModelError", "make_model", "parse_expression", "PRESETS"]


from .errors import ModelError  # noqa: E402  (rodopt.errors; importable here as before)


Density = Callable[[object], object]


@dataclass(frozen=True)
class Model:
    """The integrand a(u)u'^2 + b(u) of the energy.

    Parameters
    ----------
    name : str
        Preset name (``simple``, ``rod``, ``double-well``) or ``custom``.
    params : dict
        Numeric parameters, already baked into `a` and `b`.
    a, b : callable
        Elementwise densities; accept CasADi SX/MX or NumPy arrays.

    family : ModelFamily, optional
        The expressions of `a` and `b` with the parameters as inputs, shared by every model
        :func:`make_model` builds from the same preset or expressions and parameter names
        (None for a model built by hand, a blend or an effective model).

    Whether the energy is a quadratic form (:attr:`quadratic`) or known to be
    convex (:attr:`convex`) is decided from the symbolic expressions, not from
    the name.  The derivative functions are built once per model and cached
    (a model is immutable, so they never go stale).
    """

    name: str
    params: dict = field(default_factory=dict)
    a: Density = field(default=None, repr=False, compare=False)
    b: Density = field(default=None, repr=False, compare=False)
    family: "ModelFamily | None" = field(default=None, repr=False, compare=False)

    @cached_property
    def _symbolic(self) -> tuple[ca.SX, dict[str, ca.SX]]:
        """u and the SX expressions ``a, da, dda, b, db, ddb`` of it (built once)."""
        u = ca.SX.sym("u")
        a, b = self.a(u), self.b(u)
        da, db = ca.jacobian(a, u), ca.jacobian(b, u)
        dda, ddb = ca.jacobian(da, u), ca.jacobian(db, u)
        return u, dict(a=a, da=da, dda=dda, b=b, db=db, ddb=ddb)

    @cached_property
    def _functions(self) -> dict[str, ca.Function]:
        u, ex = self._symbolic
        return {k: ca.Function(k, [u], [e]) for k, e in ex.items()}

    def derivatives(self) -> dict[str, ca.Function]:
        """CasADi functions ``a, da, dda, b, db, ddb`` of one scalar u (AD, not by hand; cached)."""
        return dict(self._functions)

    @cached_property
    def quadratic(self) -> bool:
        """a constant and b quadratic (found symbolically): the discrete energy is a quadratic form.

        A kink (``abs``, ``sign``, …) is not quadratic: b = u² − 3 abs(u) has b'' = 2 wherever it
        exists, and CasADi's b'' of it is that constant.
        """
        u, ex = self._symbolic
        if any(_has_kink(self._functions[k]) for k in ("a", "b")):
            return False
        return not (ca.depends_on(ex["a"], u) or ca.depends_on(ex["ddb"], u))

    @cached_property
    def convex(self) -> bool:
        """Known convex energy, found symbolically: a(u) a positive constant and b quadratic
        with a constant b'' ≥ 0.  The discrete problem is then a convex program (the solver
        uses Mehrotra's predictor-corrector).  False means "not known", not "nonconvex".

        A kink (``abs``) is refused: b = u² − 3|u| has b'' = 2 wherever it exists but is
        not convex.
        """
        if not self.quadratic or any(_has_kink(self._functions[k]) for k in ("a", "b")):
            return False
        with np.errstate(all="ignore"):
            a0 = float(self._functions["a"](0.0))
            c = float(self._functions["ddb"](0.0))
        return bool(a0 > 0 and math.isfinite(a0) and c >= 0 and math.isfinite(c))

    def blend(self, other: "Model", s: float) -> "Model":
        """The homotopy model a_s = (1 − s) a + s a_other, b_s likewise (its convexity is
        decided symbolically like any model's: at s = 0 it is that of `self`)."""
        s = float(s)
        return Model(f"{self.name}->{other.name}@{s:g}", {**self.params, **other.params, "s": s},
                     lambda u: (1 - s) * self.a(u) + s * other.a(u),
                     lambda u: (1 - s) * self.b(u) + s * other.b(u))

    def evaluate(self, which: str, u: np.ndarray) -> np.ndarray:
        """Evaluate ``a``, ``da``, ``dda``, ``b``, ``db`` or ``ddb`` on a NumPy array."""
        u = np.asarray(u, dtype=float)
        if u.size == 0:
            return np.zeros(u.shape)
        if self.family is not None:
            return self.family.evaluate(which, u, self.family.values(self))
        # map(n) (cached by CasADi) is several times faster than letting the scalar
        # function broadcast over a 1 x n row itself
        f = self._functions[which].map(u.size)
        return np.asarray(f(u.reshape(1, -1))).reshape(u.shape)

    def check(self, lo: float, hi: float, samples: int = 2001) -> None:
        """Sample a(u), b(u) on [lo, hi]; raise :class:`ModelError` if a ≤ 0 or a value is not finite.

        A minimizer can only be expected when a(u) stays above some a0 > 0 (the
        energy then controls ∫u'²); where `a` changes sign the discrete energy is
        unbounded below, so such a model is refused before IPOPT runs.
        """
        u = np.linspace(lo, hi, samples)
        for which in ("a", "b"):
            with np.errstate(all="ignore"):
                v = self.evaluate(which, u)
            bad = ~np.isfinite(v)
            if bad.any():
                raise ModelError(f"model.{which}: {which}(u) is not finite at u = {u[bad][0]:.6g} "
                                 f"(sampled range [{lo:g}, {hi:g}])")
        av = self.evaluate("a", u)
        if (av <= 0).any():
            k = int(np.argmax(av <= 0))
            raise ModelError(f"model.a: a(u) must be positive, but a({u[k]:.6g}) = {av[k]:.6g} "
                             f"(sampled range [{lo:g}, {hi:g}])")


@dataclass(frozen=True, eq=False)
class ModelFamily:
    """The densities of a preset or of custom expressions with their parameters left free.

    Every :class:`Model` that :func:`make_model` builds from the same preset (or the same
    expressions) and the same parameter names shares one family, whatever the values.
    Functions compiled from :meth:`densities` with the parameters as a CasADi input serve the
    whole family: a continuation in a model parameter then builds its cell functions once,
    not once per value (:func:`rodopt.transcribe.cell_derivatives_family`).

    Attributes
    ----------
    key : tuple
        What identifies the family (preset name or expressions, parameter names); hashable.
    names : tuple of str
        The parameters, in the order of :meth:`values`.
    """

    key: tuple
    names: tuple
    _build: Callable = field(repr=False)
    _maps: dict = field(default_factory=dict, repr=False)
    _state: dict = field(default_factory=dict, repr=False)

    def densities(self, p: dict):
        """(a, b) with the parameters taken from `p` (name → number or CasADi symbol)."""
        return self._build(p)

    @cached_property
    def _functions(self) -> dict[str, ca.Function]:
        """``a, da, dda, b, db, ddb`` as CasADi functions of (u, p), p the values of :attr:`names`."""
        u, p = ca.SX.sym("u"), ca.SX.sym("p", len(self.names))
        a, b = self.densities({k: p[i] for i, k in enumerate(self.names)})
        a, b = a(u), b(u)
        da, db = ca.jacobian(a, u), ca.jacobian(b, u)
        ex = dict(a=a, da=da, dda=ca.jacobian(da, u), b=b, db=db, ddb=ca.jacobian(db, u))
        return {k: ca.Function(k, [u, p], [e]) for k, e in ex.items()}

    def evaluate(self, which: str, u: np.ndarray, values: np.ndarray) -> np.ndarray:
        """:meth:`Model.evaluate` for the model with parameter values `values` (one function per
        family and size, not per model)."""
        # maps of 2^k values, the input padded: a sweep samples its model on a new number of nodes
        # at every point, and a map per size cost more than evaluating it
        n = 1 << max(0, (u.size - 1).bit_length())
        key = (which, n)
        hit = self._maps.get(key)
        if hit is None:
            if len(self._maps) > 64:
                self._maps.clear()
            f = self._functions[which].map(f"{which}_{n}", "serial", n, [1], [])
            # evaluated in place through a buffer: converting to and from DM cost more than the call
            buf, run = f.buffer()
            x, p, out = np.empty(n), np.empty(len(self.names)), np.zeros(n)
            buf.set_arg(0, memoryview(x))
            buf.set_arg(1, memoryview(p))
            if f.nnz_out(0):                # else structurally zero (a'(u) of a constant a): stays 0
                buf.set_res(0, memoryview(out))
            hit = self._maps[key] = (f, buf, run, x, p, out)
        _, _, run, x, p, out = hit
        flat = u.ravel()
        x[:flat.size] = flat
        x[flat.size:] = flat[0]
        p[:] = values
        run()
        return out[:flat.size].copy().reshape(u.shape)

    def agrees(self, params: dict, a: Density, b: Density) -> bool:
        """Whether the family's functions give the densities `a`, `b` of the values `params`
        (sampled; decided once per family, on its first model).

        A preset whose code needs numbers (``float`` or ``math.sqrt`` of a parameter: on a
        CasADi symbol the first is NaN, the second raises) cannot serve as a family; its models
        then get none and are evaluated one by one.
        """
        ok = self._state.get("agrees")
        if ok is None:
            u = np.array([-2.0, -0.7, 0.0, 0.3, 1.0, 2.5])
            vals = np.array([params[k] for k in self.names], float)
            try:
                with np.errstate(all="ignore"):
                    ok = all(np.allclose(self.evaluate(w, u, vals), np.asarray(f(u), float) + 0.0 * u,
                                         rtol=1e-12, atol=1e-300, equal_nan=True) for w, f in (("a", a), ("b", b)))
            except Exception:       # noqa: BLE001  (any failure means: evaluate per model instead)
                ok = False
            self._state["agrees"] = ok
        return ok

    def values(self, model: "Model") -> np.ndarray:
        """`model`'s parameter values in the order of :attr:`names`."""
        return np.array([model.params[k] for k in self.names], float)


#: One family per key, so that a cache keyed by the family finds it again.
_FAMILIES: dict = {}


def _family(key: tuple, names: tuple, build: Callable, params: dict, a: Density, b: Density) -> ModelFamily | None:
    """The family of `key` (one object per key), or None where it does not give `a`, `b`."""
    fam = _FAMILIES.get(key)
    if fam is None:
        if len(_FAMILIES) > 256:
            _FAMILIES.clear()
        fam = _FAMILIES[key] = ModelFamily(key, names, build)
    return fam if fam.agrees(params, a, b) else None


#: CasADi operations with a kink or a jump: second derivatives by AD miss them
_KINKS = frozenset(getattr(ca, op) for op in (
    "OP_FABS", "OP_SIGN", "OP_FMIN", "OP_FMAX", "OP_FLOOR", "OP_CEIL", "OP_FMOD", "OP_REMAINDER",
    "OP_IF_ELSE_ZERO", "OP_COPYSIGN", "OP_LT", "OP_LE", "OP_EQ", "OP_NE", "OP_NOT", "OP_AND", "OP_OR"))


def _has_kink(f: ca.Function) -> bool:
    """Whether the SX function `f` uses an operation that is not smooth (abs, sign, min, ...)."""
    return any(f.instruction_id(k) in _KINKS for k in range(f.n_instructions()))


# ---------------------------------------------------------------------------
# Elementwise operations that work on CasADi symbols and on NumPy arrays alike
# ---------------------------------------------------------------------------

def _is_casadi(x) -> bool:
    return isinstance(x, (ca.SX, ca.MX, ca.DM))


def _op(cafun, npfun):
    return lambda x: cafun(x) if _is_casadi(x) else npfun(x)


_FUNCTIONS: dict[str, Callable] = {
    "sqrt": _op(ca.sqrt, np.sqrt), "exp": _op(ca.exp, np.exp), "log": _op(ca.log, np.log),
    "sin": _op(ca.sin, np.sin), "cos": _op(ca.cos, np.cos), "tanh": _op(ca.tanh, np.tanh),
    "abs": _op(ca.fabs, np.abs),
}
_CONSTANTS = {"pi": math.pi}


def _ieee(op):
    """`op` with IEEE results on two constants: Python floats raise on 1/0 and 10^400
    and go complex on (−2)^0.5, where NumPy gives inf and nan (found by the fuzz test)."""
    def combine(a, b):
        if isinstance(a, float) and isinstance(b, float):
            with np.errstate(all="ignore"):
                return float(op(np.float64(a), np.float64(b)))
        return op(a, b)
    return combine


_ADDITIVE = {"+": operator.add, "-": operator.sub}
_MULTIPLICATIVE = {"*": operator.mul, "/": _ieee(operator.truediv)}
_POWER = _ieee(operator.pow)


# ---------------------------------------------------------------------------
# Presets
# ---------------------------------------------------------------------------

def _simple(p):
    return (lambda u: 0.5 + 0.0 * u), (lambda u: 0.5 * (u + 1) ** 2)


def _rod(p):
    r, alpha = p["r"], p["alpha"]
    sq = _FUNCTIONS["sqrt"]

    def a(u):
        return 1.0 / (4 * math.pi ** 2 * (1 + u ** 2) ** 2.5)

    def b(u):
        s = sq(1 + u ** 2)
        return 1.0 / (r ** 2 * s ** 3) - alpha * (s - u) / s

    return a, b


def _double_well(p):
    alpha = p["alpha"]
    return (lambda u: 1.0 + 0.0 * u), (lambda u: alpha * (1 - u ** 2) ** 2)


#: preset name -> (required parameters with a range check and its wording, constructor)
PRESETS: dict[str, tuple[dict[str, tuple[Callable[[float], bool], str]], Callable]] = {
    "simple": ({}, _simple),
    "rod": ({"r": (lambda v: v > 0, "the cylinder radius must be > 0"),
             "alpha": (lambda v: True, "")}, _rod),
    "double-well": ({"alpha": (lambda v: True, "")}, _double_well),
}


def expression_text(value) -> str:
    """A custom density as expression text: strings as they are, finite numbers as their
    literal (``1`` → ``'1'``, ``0.5`` → ``'0.5'``); raise ValueError for anything else."""
    if isinstance(value, str):
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"expected an expression string or a number, got {value!r}")
    try:
        finite, shown = math.isfinite(value), repr(value)
    except OverflowError:           # an int beyond float range
        finite, shown = False, f"an integer of {len(str(abs(value)))} digits"
    if not finite:
        raise ValueError(f"must be a finite number or an expression string, got {shown}")
    return str(value) if isinstance(value, int) else repr(float(value))


def _check_param_name(k) -> None:
    """A custom model's parameter must be a name an expression can use, and shadow nothing:
    ``pi`` as a parameter would silently replace π, ``u`` the variable, ``exp`` a function."""
    if not isinstance(k, str) or not _NAME.fullmatch(k):
        raise ModelError(f"model.params: parameter name {str(k)[:40]!r} is not a name (letters, digits "
                         f"and _, not starting with a digit), so no expression can use it")
    shadows = ("the variable u" if k == "u" else f"the constant {k} = {_CONSTANTS[k]:.6g}" if k in _CONSTANTS
               else f"the function {k}()" if k in _FUNCTIONS else None)
    if shadows:
        raise ModelError(f"model.params.{k}: the name {k!r} is {shadows} in expressions; "
                         f"a parameter may not shadow it, choose another name")


def make_model(name: str, params: dict | None = None, a: str | float | None = None,
               b: str | float | None = None) -> Model:
    """Build a :class:`Model` from a preset name or from custom expressions.

    Parameters
    ----------
    name : {'simple', 'rod', 'double-well', 'custom'}
    params : dict, optional
        Parameters; presets check names and ranges, ``custom`` makes them
        available by name inside the expressions.
    a, b : str or number, optional
        Expressions in ``u`` and the parameters (``custom`` only); a number is a
        constant density.

    Examples
    --------
    >>> m = make_model("custom", {"k": 2.0}, a="1/2", b="k*(u+1)^2/2")
    >>> float(m.b(1.0))
    4.0
    """
    for k, v in (params or {}).items():
        if isinstance(v, bool):
            raise ModelError(f"model.params.{k}: a boolean is not a number (got {v!r})")
    params = {k: float(v) for k, v in (params or {}).items()}
    for k, v in params.items():
        if not math.isfinite(v):
            raise ModelError(f"model.params.{k}: must be finite (got {v!r})")
    if name == "custom":
        for k in params:
            _check_param_name(k)
        if a is None or b is None:
            missing = "model.a" if a is None else "model.b"
            raise ModelError(f"{missing}: a custom model needs both 'a' and 'b' expressions")
        programs = {}
        for key, value in (("model.a", a), ("model.b", b)):
            try:
                programs[key] = _compile(expression_text(value), tuple(params), key)
            except ModelError:
                raise
            except ValueError as exc:
                raise ModelError(f"{key}: {exc}") from None
        pa, pb = programs["model.a"], programs["model.b"]
        names = tuple(params)
        fa, fb = _bind(pa, dict(params)), _bind(pb, dict(params))
        family = _family(("custom", expression_text(a), expression_text(b), names), names,
                         lambda p: (_bind(pa, p), _bind(pb, p)), params, fa, fb)
        return Model(name, params, fa, fb, family)
    if name not in PRESETS:
        raise ModelError(f"model.name: unknown model {name!r}; valid: "
                         + ", ".join([*PRESETS, "custom"]))
    if a is not None or b is not None:
        raise ModelError(f"model.a/model.b: expressions are only allowed with name 'custom', not {name!r}")
    required, build = PRESETS[name]
    for k in params:
        if k not in required:
            raise ModelError(f"model.params.{k}: unknown parameter for model {name!r}"
                             + (f"; valid: {', '.join(required)}" if required else " (it takes none)"))
    for k, (ok, why) in required.items():
        if k not in params:
            raise ModelError(f"model.params.{k}: required by model {name!r}")
        if not math.isfinite(params[k]) or not ok(params[k]):
            raise ModelError(f"model.params.{k}: {why or 'must be finite'} (got {params[k]!r})")
    fa, fb = build(params)
    names = tuple(sorted(params))
    return Model(name, params, fa, fb, _family((name, names), names, build, params, fa, fb))


# ---------------------------------------------------------------------------
# Safe expression parser: + - * / ^, unary minus, parentheses, calls, names
# ---------------------------------------------------------------------------

_TOKEN = re.compile(r"\s*(?:(\d+\.?\d*(?:[eE][+-]?\d+)?|\.\d+(?:[eE][+-]?\d+)?)|([A-Za-z_]\w*)|(\*\*|[-+*/^(),]))")
_NAME = re.compile(r"[A-Za-z_]\w*")

#: Limits of one expression; a longer or deeper one is refused with the limit named.  The
#: parser recurses once per level of nesting (parentheses, calls, powers, signs), so the
#: nesting limit keeps it far from Python's recursion limit; evaluation is a loop over the
#: compiled operations and does not recurse at all.
MAX_EXPRESSION_CHARS = 10_000
MAX_EXPRESSION_TOKENS = 2_000
MAX_NESTING = 50


def _excerpt(text: str, pos: int | None = None, width: int = 60) -> str:
    """`text` quoted, or for a long text the part around `pos` (error messages stay short)."""
    if len(text) <= width:
        return repr(text)
    pos = 0 if pos is None else pos
    lo = max(0, min(pos - width // 2, len(text) - width))
    return (f"{'…' if lo else ''}{text[lo:lo + width]!r}{'…' if lo + width < len(text) else ''}"
            f" ({len(text)} characters)")


def _tokenize(text: str, key: str) -> list[tuple[str, str, int]]:
    tokens, pos = [], 0
    text = text.rstrip()
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m or m.end() == pos:
            raise ModelError(f"{key}: unexpected character {text[pos:].lstrip()[:1]!r} "
                             f"at position {pos} in {_excerpt(text, pos)}")
        num, name, op = m.groups()
        kind = "num" if num is not None else "name" if name is not None else "op"
        tokens.append((kind, num or name or ("^" if op == "**" else op), m.start(m.lastindex)))
        if len(tokens) > MAX_EXPRESSION_TOKENS:
            raise ModelError(f"{key}: expression longer than the limit of {MAX_EXPRESSION_TOKENS} tokens "
                             f"(numbers, names, operators) in {_excerpt(text)}")
        pos = m.end()
    tokens.append(("end", "", len(text)))
    return tokens


def _run(code: tuple, u, params: dict):
    """Evaluate compiled postfix `code` on `u` with a value stack (no recursion, whatever the depth)."""
    stack = []
    push, pop = stack.append, stack.pop
    for op, arg in code:
        if op == "u":
            push(u)
        elif op == "const":
            push(arg)
        elif op == "param":
            push(params[arg])
        elif op == "neg":
            push(-pop())
        elif op == "call":
            push(arg(pop()))
        else:                                   # a binary operation
            right = pop()
            push(arg(pop(), right))
    return pop()


def _bind(program: tuple, params: dict) -> Density:
    """The density of a compiled `program` with its parameters taken from `params`."""
    # Constants must still broadcast like u, so the result always has u's shape.
    return lambda u: _run(program, u, params) + 0.0 * u


def parse_expression(text: str, params: dict[str, float], key: str = "expression") -> Density:
    """Parse an expression in ``u`` and `params` into an elementwise callable.

    Grammar: ``expr := term (('+'|'-') term)*``, ``term := unary (('*'|'/') unary)*``,
    ``unary := '-' unary | power``, ``power := atom ('^' unary)?`` (right
    associative, so ``-u^2 = -(u^2)`` and ``2^-1`` work), ``atom := number | name |
    name '(' expr ')' | '(' expr ')'``.  Names are ``u``, the parameters, ``pi``
    and the functions sqrt, exp, log, sin, cos, tanh, abs.

    The text is compiled into a flat list of operations, evaluated with a stack.  At
    most :data:`MAX_EXPRESSION_CHARS` characters, :data:`MAX_EXPRESSION_TOKENS` tokens
    and :data:`MAX_NESTING` levels of nesting.

    Raises
    ------
    ModelError
        With the key, the offending token and its position, or the limit exceeded.
    """
    if not isinstance(text, str) or not text.strip():
        raise ModelError(f"{key}: expected a non-empty expression string, got {text!r}")
    return _bind(_compile(text, tuple(params), key), dict(params))


@functools.lru_cache(maxsize=256)
def _compile(text: str, names: tuple, key: str) -> tuple:
    """`text` compiled to postfix operations, the parameters `names` left as ``("param", name)``.

    Cached: a continuation in a custom model's parameter builds a model per value from the
    same text, and parsing it each time cost more than using it.
    """
    params = dict.fromkeys(names)
    if not isinstance(text, str) or not text.strip():
        raise ModelError(f"{key}: expected a non-empty expression string, got {text!r}")
    if len(text) > MAX_EXPRESSION_CHARS:
        raise ModelError(f"{key}: expression of {len(text)} characters, more than the limit of "
                         f"{MAX_EXPRESSION_CHARS}")
    toks = _tokenize(text, key)
    i = 0
    depth = 0
    code: list[tuple[str, object]] = []
    emit = code.append

    def peek():
        return toks[i]

    def take(expect=None):
        nonlocal i
        t = toks[i]
        if expect is not None and t[1] != expect:
            found = "end of input" if t[0] == "end" else repr(t[1])
            raise ModelError(f"{key}: expected {expect!r} at position {t[2]} in {_excerpt(text, t[2])}, "
                             f"found {found}")
        i += 1
        return t

    def binary(operand, ops):
        """Left-associative chain ``operand (op operand)*`` for the operators in `ops`."""
        operand()
        while peek()[0] == "op" and peek()[1] in ops:
            combine = ops[take()[1]]
            operand()
            emit(("binary", combine))

    def expr():
        binary(term, _ADDITIVE)

    def term():
        binary(unary, _MULTIPLICATIVE)

    def unary():
        # every nested construct (parentheses, a call, an exponent, a sign) passes here
        nonlocal depth
        depth += 1
        if depth > MAX_NESTING:
            pos = peek()[2]
            raise ModelError(f"{key}: nested deeper than the limit of {MAX_NESTING} levels (parentheses, "
                             f"calls, powers and signs count) at position {pos} in {_excerpt(text, pos)}")
        try:
            if peek()[0] == "op" and peek()[1] in ("-", "+"):
                op = take()[1]
                unary()
                if op == "-":
                    emit(("neg", None))
            else:
                power()
        finally:
            depth -= 1

    def power():
        atom()
        if peek()[0] == "op" and peek()[1] == "^":
            take()
            unary()
            emit(("binary", _POWER))

    def atom():
        kind, val, pos = take()
        if kind == "num":
            emit(("const", float(val)))         # '1e999' is inf: caught where the model is sampled
            return
        if kind == "name":
            if val in _FUNCTIONS:
                take("(")
                expr()
                take(")")
                emit(("call", _FUNCTIONS[val]))
                return
            if peek()[1] == "(" and peek()[0] == "op":
                raise ModelError(f"{key}: unknown function {val!r} at position {pos} in {_excerpt(text, pos)}; "
                                 f"valid: {', '.join(_FUNCTIONS)}")
            if val == "u":
                emit(("u", None))
                return
            if val in params:
                emit(("param", val))
                return
            if val in _CONSTANTS:
                emit(("const", _CONSTANTS[val]))
                return
            known = ["u", *params, *_CONSTANTS]
            raise ModelError(f"{key}: unknown name {val!r} at position {pos} in {_excerpt(text, pos)}; "
                             f"known names: {', '.join(known)}")
        if kind == "op" and val == "(":
            expr()
            take(")")
            return
        found = "end of input" if kind == "end" else repr(val)
        raise ModelError(f"{key}: unexpected {found} at position {pos} in {_excerpt(text, pos)}")

    expr()
    if peek()[0] != "end":
        t = peek()
        raise ModelError(f"{key}: unexpected {t[1]!r} at position {t[2]} in {_excerpt(text, t[2])}")
    return tuple(code)
