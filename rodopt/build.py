"""From a validated :class:`~rodopt.config.Config` to what solves it: a Problem, a Method and SolverOptions.

Everything here checks what needs more than the schema, before anything is solved
or written: the model is sampled (a(u) > 0, finite values), IPOPT options are tried,
the estimated memory is compared with the machine's, a box or a length that no u
can meet is refused, and a start file is read and matched to the model.  Each
failure is a :class:`~rodopt.config.ConfigError` naming the key and the value.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import Config, ConfigError
from .corrector import default_method
from .diagnostics import assess_end_state
from .constraints import CONSTRAINTS, Windows
from .io import load
from .mesh import make_mesh
from .methods import Exact, FromSimple, Homotopy, Method, Multistart, Warm
from .models import ModelError, make_model
from .solve import SolverOptions, validate_ipopt_options
from .thickness import Thickness, ThicknessContinuation
from .transcribe import Problem

__all__ = ["Setup", "build", "build_problem", "InfeasibleError", "check_memory", "STARTS", "CHECK_MARGIN",
           "continuation_family", "continuation_keys", "check_continuation_key", "with_value", "MESH_KEYS",
           "ENDS_KEY", "continuation_family2", "check_continuation_keys2", "config_value"]

#: Named starts of ``solver.initial_guess`` (besides a solution.nc path).
STARTS = ("constant", "simple", "homotopy")

#: a(u) is sampled on the end values ± this margin (and within solver.bounds) before solving.
CHECK_MARGIN = 10.0

#: Peak memory of a solve: about this much per node plus a base (measured, simple model, 100
#: per turn: 121 MB at 2001 nodes, 480 MB at 50001, 807 MB at 100001 → ~7 kB per node; the
#: contact analysis needs more, so twice that is budgeted).
BYTES_PER_NODE = 14e3
BASE_BYTES = 150e6


from .errors import InfeasibleError  # noqa: E402  (rodopt.errors; importable here as before)


@dataclass(frozen=True)
class Setup:
    """What a configuration asks for: the problem, the method and the solver controls."""

    problem: Problem
    method: Method
    options: SolverOptions


def check_memory(T: float, per_turn: int) -> None:
    """Refuse a mesh whose estimated peak memory exceeds this machine's, before building it."""
    nodes = 2 * T * per_turn + 1          # the shift-closed mesh has up to two node families
    need = BASE_BYTES + BYTES_PER_NODE * nodes
    try:
        have = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return
    if need > have:
        raise ConfigError(f"mesh.per_turn: {per_turn} per turn over T = {T:g} is up to {nodes:.3g} nodes, "
                          f"about {need / 1e9:.3g} GB ({BYTES_PER_NODE / 1e3:g} kB per node, measured), more "
                          f"than this machine's {have / 1e9:.3g} GB; lower mesh.per_turn or domain.T")


def _check_box(cfg: Config, mesh, hi: float) -> None:
    """Refuse a box under which no u meets the windows (before IPOPT is called)."""
    if cfg.constraint.kind == "none" or not mesh.pairs.size:
        return
    ends = (cfg.domain.u_left, cfg.domain.u_right)
    # u ≤ hi < 0 makes every window integral negative; u ≤ 0 with B ≥ 0 forces u ≡ 0 on
    # the windows, which cover [0, T], so the ends would have to be 0 as well.
    if hi < 0 or (hi == 0 and any(e != 0 for e in ends)):
        raise InfeasibleError(f"solver.bounds: upper bound {hi} leaves no u with ∫u ≥ 0 over every "
                              f"window (end values {ends[0]}, {ends[1]})")


def build_problem(cfg: Config) -> Problem:
    """The :class:`Problem` of a validated configuration (model sampled, mesh built, constraints checked).

    Raises
    ------
    ConfigError
    """
    m, d, s, c = cfg.model, cfg.domain, cfg.solver, cfg.constraint
    try:
        model = make_model(m.name, m.params, m.a, m.b)
        lo, hi = s.bounds or (None, None)
        lo = -np.inf if lo is None else lo
        hi = np.inf if hi is None else hi
        ends = (d.u_left, d.u_right)
        model.check(max(lo, min(ends) - CHECK_MARGIN), min(hi, max(ends) + CHECK_MARGIN))
    except ModelError as exc:
        raise ConfigError(str(exc)) from None
    check_memory(d.T, cfg.mesh.per_turn)
    try:
        mesh = make_mesh(d.T, cfg.mesh.per_turn, c.window)
        validate_ipopt_options(s.ipopt)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    _check_box(cfg, mesh, hi)
    radius = float(m.params.get("r", 1.0))
    constraints = [] if c.kind == "none" else [Windows(c.kind)]
    for key, cls in CONSTRAINTS.items():
        value = getattr(c, key)
        if value is not None:
            con = cls(float(value), radius)
            why = con.check(mesh, radius)
            if why:
                raise ConfigError(why)
            constraints.append(con)
    if c.thickness is not None:
        if c.kind != ">=":
            raise ConfigError(f"constraint.thickness: a thick rod needs windows '>=' (the order of the turns), "
                              f"not kind {c.kind!r}")
        try:
            constraints.append(Thickness(c.thickness, radius, model=c.thickness_model))
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
    return Problem(model=model, mesh=mesh, u_left=d.u_left, u_right=d.u_right, constraints=tuple(constraints),
                   bounds=(lo, hi), symmetric=s.symmetric)


def _start(cfg: Config, problem: Problem) -> Method:
    """The method for ``solver.initial_guess``: a named start or a solution file of the same model."""
    guess = cfg.solver.initial_guess
    if guess == "constant":
        return default_method(problem)
    if guess == "simple":
        return FromSimple()
    if guess == "homotopy":
        return Homotopy(cfg.solver.homotopy_steps)
    if not Path(guess).is_file():
        raise ConfigError(f"solver.initial_guess: no such file {guess!r} (use one of "
                          f"{', '.join(STARTS)} or a solution.nc)")
    try:
        prev = load(guess)
    except ValueError as exc:
        raise ConfigError(f"solver.initial_guess: {exc}") from None
    prev_model = prev.config.get("model", {}).get("name")
    if prev_model is not None and prev_model != problem.model.name:
        raise ConfigError(f"solver.initial_guess: {str(guess)!r} is a solution of model "
                          f"{prev_model!r}, not {problem.model.name!r}")
    return Warm(prev)


def build(cfg: Config) -> Setup:
    """The :class:`Setup` (problem, method, options) of a validated configuration.

    Raises
    ------
    ConfigError
    """
    problem = build_problem(cfg)
    s = cfg.solver
    options = SolverOptions(tol=s.tol, max_iter=s.max_iter, ipopt=dict(s.ipopt))
    if s.method == "exact":
        if cfg.constraint.thickness is not None:
            raise ConfigError("solver.method: 'exact' is the thin simple model; it does not take constraint.thickness")
        return Setup(problem, Exact(), options)
    method = _start(cfg, problem)
    if s.multistart:
        label = "initial guess: " + s.initial_guess
        method = Multistart(s.multistart, s.seed, method, refine=s.refine_check, label=label,
                            assess=assess_end_state)
    if cfg.constraint.thickness is not None:
        # a thick rod from the thin solution, pairing each node with its closest partners
        method = ThicknessContinuation(start=method)
    return Setup(problem, method, options)


def convex(cfg: Config) -> bool:
    """Whether the configured problem is a convex program, without building its mesh."""
    m, c = cfg.model, cfg.constraint
    return bool(make_model(m.name, m.params, m.a, m.b).convex and c.length is None and c.shortening is None
                and (c.thickness is None or c.thickness_model == "pairwise"))


# ---------------------------------------------------------------------------
# continuation: a configuration key as a one-parameter family of problems
# ---------------------------------------------------------------------------

#: Keys that change the mesh.  One-parameter continuation follows ``domain.T`` (cell by cell of the
#: shift-closed mesh, :class:`rodopt.continuation.DomainFamily`); the others, and ``domain.T`` in a
#: two-parameter continuation, are refused.
MESH_KEYS = ("domain.T", "constraint.window", "mesh.per_turn")

#: The mesh key one-parameter continuation follows.
T_KEY = "domain.T"

#: The pseudo-key for both end values at once.
ENDS_KEY = "domain.ends"

#: The integral constraints' values, continuation keys when the configuration has that constraint.
INTEGRAL_KEYS = ("constraint.length", "constraint.shortening")


def _config_keys() -> dict[str, bool]:
    """Every key of :class:`~rodopt.config.Config` (dotted) → whether it holds one number."""
    import types
    import typing

    def number(a) -> bool:
        if a in (float, int):
            return True
        if typing.get_origin(a) is typing.Annotated:
            return number(typing.get_args(a)[0])
        if typing.get_origin(a) in (typing.Union, types.UnionType):
            args = [x for x in typing.get_args(a) if x is not type(None)]
            return len(args) == 1 and number(args[0])
        return False

    def walk(model, prefix=""):
        for name, f in model.model_fields.items():
            a = f.annotation
            if isinstance(a, type) and hasattr(a, "model_fields"):
                yield from walk(a, f"{prefix}{name}.")
            else:
                yield prefix + name, number(a)

    return dict(walk(Config))


def _param_names(cfg: Config) -> list[str]:
    from .models import PRESETS
    m = cfg.model
    return sorted(m.params) if m.name == "custom" else sorted(PRESETS[m.name][0]) if m.name in PRESETS else []


def continuation_keys(cfg: Config, mesh: bool = True) -> list[str]:
    """The keys of `cfg` that :func:`continuation_family` accepts (`mesh` False: without
    ``domain.T``, for a two-parameter continuation, which runs on one fixed mesh)."""
    c = cfg.constraint
    integral = [k for k in INTEGRAL_KEYS if getattr(c, k.split(".", 1)[1]) is not None]
    return ([f"model.params.{n}" for n in _param_names(cfg)] + ["domain.u_left", "domain.u_right", ENDS_KEY]
            + integral + ([T_KEY] if mesh and not integral else []))


def check_continuation_key(cfg: Config, key: str, option: str = "--param", mesh: bool = True,
                           two_parameter: bool = False) -> None:
    """Refuse a key (or a configuration) continuation cannot follow, with a message naming the key.

    Supported: ``model.params.NAME`` (a preset's parameter or one of a custom model's
    ``params``), ``domain.u_left``, ``domain.u_right``, ``domain.ends`` (both end values) and,
    with `mesh` (a one-parameter continuation), ``domain.T``: its mesh changes with T and the
    branch is followed cell by cell of the shift-closed mesh
    (:class:`rodopt.continuation.DomainFamily`).  The other keys that change the mesh
    (``mesh.*``, ``constraint.window``; ``domain.T`` without `mesh`) are refused with the
    advice to sweep them; so are unknown keys and keys that do not hold one number.  With a
    length or shortening constraint its value (``constraint.length``, ``constraint.shortening``)
    is a key too.  Whether the configuration's problem can be followed at all (a thickness
    constraint, ``solver.bounds``, ``solver.symmetric``, equality windows in T, a length in T or
    in two parameters — `two_parameter`) is the family's to say:
    :func:`rodopt.continuation.family_refusal` gives the reason, reported with the key.

    Raises
    ------
    ConfigError
    """
    import difflib
    valid = continuation_keys(cfg, mesh)
    listed = ", ".join(valid)
    if not isinstance(key, str) or not key:
        raise ConfigError(f"{option}: expected a configuration key such as {valid[0]}, got {key!r}")
    if (key in MESH_KEYS and not (mesh and key == T_KEY)) or (key.startswith("mesh.") and key in _config_keys()):
        how = {"domain.T": "a sweep section with T: {start, stop, step}",
               "mesh.per_turn": "a sweep section with per_turn: [values]"}.get(
            key, f"or solve each value with `rodopt solve CONFIG --set {key}=VALUE`")
        where = ("a two-parameter continuation runs on one fixed mesh" if key == T_KEY else
                 "continuation follows domain.T alone of the keys that change the mesh")
        raise ConfigError(f"{option} {key}: continuation in {key} is not supported: it changes the mesh, and "
                          f"{where}; use `rodopt sweep` ({how}), or continue in one of {listed}")
    if key.startswith("model.params."):
        name = key.split(".", 2)[2]
        if name not in _param_names(cfg):
            names = _param_names(cfg)
            raise ConfigError(f"{option} {key}: model {cfg.model.name!r} has no parameter {name!r}; "
                              + (f"valid: {', '.join('model.params.' + n for n in names)}" if names else
                                 "it takes none (continue in domain.u_left, domain.u_right or domain.ends)"))
    elif key not in valid and not (key == T_KEY and mesh):   # (in T with a length: refused below)
        known = _config_keys()
        if key in known and known[key]:
            why = (f"the configuration has no {key} (set it to continue in its value)" if key in INTEGRAL_KEYS else
                   "continuation does not follow it (a thickness, the windows' kind)"
                   if key.startswith("constraint.") else
                   "it is a control of the solver, not a parameter of the problem")
            raise ConfigError(f"{option} {key}: continuation in {key} is not supported: {why}; valid keys: {listed}")
        if key in known or key in ("model", "domain", "constraint", "mesh", "solver", "output", "model.params"):
            raise ConfigError(f"{option} {key}: not a scalar number, so not a continuation parameter; valid keys: "
                              f"{listed}")
        close = difflib.get_close_matches(key, valid + [k for k in known if known[k]], n=1)
        raise ConfigError(f"{option} {key}: unknown key" + (f"; did you mean {close[0]!r}?" if close else "")
                          + f" (valid keys: {listed})")
    # what the configuration's problem asks of continuation: the family's own statement
    from .continuation import family_refusal
    why = family_refusal(build_problem(cfg), in_T=key == T_KEY and mesh, two_parameter=two_parameter)
    if why is not None:
        raise ConfigError(f"{why} ({option} {key})")


def with_value(cfg: Config, key: str, value: float) -> Config:
    """`cfg` with the continuation key `key` set to `value` (both end values for ``domain.ends``).

    Raises
    ------
    ConfigError
        When the configuration is not valid at `value` (e.g. a cylinder radius ≤ 0).
    """
    data = cfg.to_dict()
    value = float(value)
    if key == ENDS_KEY:
        data["domain"]["u_left"] = data["domain"]["u_right"] = value
    elif key.startswith("model.params."):
        data["model"]["params"][key.split(".", 2)[2]] = value
    else:
        section, name = key.split(".", 1)
        data[section][name] = value
    return Config.from_dict(data)


def continuation_family(cfg: Config, key: str):
    """``problem_at(λ)`` for the configuration key `key`, on the mesh of `cfg`.

    `key` is ``model.params.NAME`` (a preset's or a custom model's parameter: the model is
    rebuilt with the parameter at λ, expressions and the other parameters as configured),
    ``domain.u_left``, ``domain.u_right``, ``domain.ends`` (both end values) or ``domain.T``.
    The key and the configuration are checked once (:func:`check_continuation_key`) and the
    problem of `cfg` is built once (:func:`build_problem`: model sampled, mesh built);
    ``problem_at`` then only replaces the model or the end values, so every problem has the
    same mesh and windows.  For presets and end values it is
    :func:`rodopt.continuation.parameter_family`.  For ``domain.T`` it is a
    :class:`rodopt.continuation.DomainFamily`: the problem of `cfg` on the shift-closed mesh of
    each T (same model, end values, nodes per turn and window), which
    :func:`rodopt.continuation.follow_branch` follows cell by cell of the mesh.  With a length or
    shortening constraint, `key` may also be ``constraint.length`` / ``constraint.shortening``
    (the constraint's value is λ), and a model parameter rebuilds the constraint as well (its
    radius is ``model.params.r``, as :func:`build_problem` takes it); ``domain.T`` is refused.

    Raises
    ------
    ConfigError

    Examples
    --------
    >>> cfg = Config.from_dict({"model": {"name": "double-well", "params": {"alpha": 1}},
    ...                         "domain": {"T": 1, "u_left": 0, "u_right": 0}, "mesh": {"per_turn": 20}})
    >>> problem_at = continuation_family(cfg, "model.params.alpha")
    >>> problem_at(30.0).model.params
    {'alpha': 30.0}
    >>> continuation_family(cfg, "domain.T")(1.5).mesh.T
    1.5
    """
    from dataclasses import replace
    from .continuation import parameter_family
    check_continuation_key(cfg, key)
    problem = build_problem(cfg)
    if problem.integrals:
        return _integral_family(cfg, key, problem)
    if key == T_KEY:
        return parameter_family(problem, "T")
    if key in ("domain.u_left", "domain.u_right", ENDS_KEY):
        return parameter_family(problem, key.split(".", 1)[1])
    m = cfg.model
    if m.name != "custom":
        return parameter_family(problem, key)
    name = key.split(".", 2)[2]
    params = dict(m.params)

    def problem_at(lam: float) -> Problem:
        return replace(problem, model=make_model("custom", {**params, name: float(lam)}, m.a, m.b))

    return problem_at


def _integral_family(cfg: Config, key: str, problem: Problem):
    """``problem_at(λ)`` of a configuration with a length or shortening constraint (checked, built once).

    For ``constraint.length`` / ``constraint.shortening`` the constraint's value is λ; for an end
    value only the ends change; for a model parameter the model is rebuilt and so is the
    constraint, whose radius is ``model.params.r`` as :func:`build_problem` takes it (1 without).
    """
    from dataclasses import replace
    con = problem.integrals[0]

    def with_constraint(p: Problem, **changes) -> Problem:
        return replace(p, constraints=tuple(replace(c, **changes) if c is con else c for c in p.constraints))

    if key in INTEGRAL_KEYS:
        return lambda lam: with_constraint(problem, value=float(lam))
    if key in ("domain.u_left", "domain.u_right", ENDS_KEY):
        from .continuation import parameter_family
        return parameter_family(problem, key.split(".", 1)[1])
    m = cfg.model
    name = key.split(".", 2)[2]
    params = dict(m.params) if m.name == "custom" else dict(problem.model.params)

    def problem_at(lam: float) -> Problem:
        new = {**params, name: float(lam)}
        model = make_model("custom", new, m.a, m.b) if m.name == "custom" else make_model(m.name, new)
        radius = float({**dict(m.params), name: float(lam)}.get("r", 1.0))
        return with_constraint(replace(problem, model=model), radius=radius)

    return problem_at


def config_value(cfg: Config, key: str) -> float:
    """The value of the continuation key `key` in `cfg` (for ``domain.ends`` the common end value).

    Raises
    ------
    ConfigError
        For ``domain.ends`` when the two end values differ.
    """
    d = cfg.domain
    if key == ENDS_KEY:
        if d.u_left != d.u_right:
            raise ConfigError(f"{key}: the configuration's end values differ (u_left = {d.u_left:g}, u_right = "
                              f"{d.u_right:g}); give the start value of {key} explicitly")
        return float(d.u_left)
    if key in ("domain.u_left", "domain.u_right", T_KEY):
        return float(getattr(d, key.split(".", 1)[1]))
    if key in INTEGRAL_KEYS:
        return float(getattr(cfg.constraint, key.split(".", 1)[1]))
    name = key.split(".", 2)[2]
    if name in cfg.model.params:
        return float(cfg.model.params[name])
    return float(build_problem(cfg).model.params[name])


def check_continuation_keys2(cfg: Config, key: str, key2: str) -> None:
    """Refuse a pair of keys a two-parameter continuation cannot follow (``--param KEY --param2 KEY2``).

    Each is checked by :func:`check_continuation_key` (the message names ``--param`` or
    ``--param2`` and the key: a key that changes the mesh, such as ``domain.T``, is refused for
    either); the two must differ and must not set the same value (``domain.ends`` with
    ``domain.u_left`` or ``domain.u_right``).

    Raises
    ------
    ConfigError
    """
    check_continuation_key(cfg, key, "--param", mesh=False, two_parameter=True)
    check_continuation_key(cfg, key2, "--param2", mesh=False, two_parameter=True)
    if key == key2:
        raise ConfigError(f"--param2 {key2}: the same key as --param; a two-parameter continuation needs two "
                          f"different keys (valid: {', '.join(continuation_keys(cfg, mesh=False))})")
    if ENDS_KEY in (key, key2) and {key, key2} & {"domain.u_left", "domain.u_right"}:
        other = key if key != ENDS_KEY else key2
        raise ConfigError(f"--param2 {key2}: {ENDS_KEY} sets {other} too (both end values); continue in "
                          f"domain.u_left and domain.u_right instead")


def continuation_family2(cfg: Config, key: str, key2: str):
    """``problem_at2(λ, μ)`` for the configuration keys `key` (λ) and `key2` (μ), on the mesh of `cfg`.

    The two-parameter version of :func:`continuation_family`: the keys are checked once
    (:func:`check_continuation_keys2`), the problem of `cfg` is built once, and
    ``problem_at2`` replaces the model (rebuilt with the parameters at λ, μ, one Model per
    distinct value kept in a bounded cache) and the end values; every problem has the same mesh
    and windows.

    Raises
    ------
    ConfigError

    Examples
    --------
    >>> cfg = Config.from_dict({"model": {"name": "custom", "params": {"k": 1}, "a": "1/2",
    ...                                   "b": "k*(u+1)^2/2"}, "domain": {"T": 3}, "mesh": {"per_turn": 10}})
    >>> at2 = continuation_family2(cfg, "domain.ends", "model.params.k")
    >>> p = at2(2.0, 0.5)
    >>> (p.u_left, p.u_right, p.model.params)
    (2.0, 2.0, {'k': 0.5})
    """
    import functools
    from dataclasses import replace
    check_continuation_keys2(cfg, key, key2)
    problem = build_problem(cfg)
    m = cfg.model
    base = dict(m.params) if m.name == "custom" else dict(problem.model.params)
    names = [k.split(".", 2)[2] if k.startswith("model.params.") else None for k in (key, key2)]

    @functools.lru_cache(maxsize=1024)
    def model_at(values: tuple):
        params = {**base, **dict(values)}
        return make_model("custom", params, m.a, m.b) if m.name == "custom" else make_model(m.name, params)

    def problem_at2(lam: float, mu: float) -> Problem:
        vals = (float(lam), float(mu))
        changes = {}
        given = tuple((n, v) for n, v in zip(names, vals) if n is not None)
        if given:
            changes["model"] = model_at(given)
        for k, v in zip((key, key2), vals):
            if k == ENDS_KEY:
                changes["u_left"] = changes["u_right"] = v
            elif k in ("domain.u_left", "domain.u_right"):
                changes[k.split(".", 1)[1]] = v
        return replace(problem, **changes)

    return problem_at2


def as_config(obj) -> Config:
    """A :class:`Config` from a Config, a dict or a YAML path."""
    if isinstance(obj, Config):
        return obj
    if isinstance(obj, dict):
        return Config.from_dict(obj)
    if isinstance(obj, (str, Path)):
        return Config.from_yaml(obj)
    raise TypeError(f"expected a Problem, Config, dict or YAML path, got {type(obj).__name__}")


def solve_config(cfg: Config, problem: Problem, method: Method, options: SolverOptions):
    """Solve a built configuration: the method's solution, carrying the configuration and versions."""
    # The configuration was validated whole by `build`: an exception from here on is not a
    # configuration error (the CLI reports it as an internal error).
    from dataclasses import replace
    from ._version import versions
    return replace(method.solve(problem, options), config=cfg.to_dict(), versions=versions())
