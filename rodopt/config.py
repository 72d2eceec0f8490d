"""Configuration: YAML → pydantic v2, with errors that name the key and the bad value."""

from __future__ import annotations

import difflib
import math
import os
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, field_validator,
                      model_validator)

__all__ = ["Config", "ConfigError", "UsageError", "load_yaml", "apply_sets", "parse_set", "check_output_dir",
           "MAX_YAML_BYTES", "MAX_YAML_NODES", "MAX_YAML_DEPTH"]


# the errors live in rodopt.errors (one hierarchy, each with its exit code); importable here too
from .errors import ConfigError, UsageError  # noqa: E402


def _no_bool(v):
    # YAML's true/yes and --set K=true arrive as booleans, which pydantic would take as 1 and 0
    if isinstance(v, bool):
        raise ValueError(f"a boolean is not a number, got {v!r}")
    return v


#: A float or an int field that refuses booleans (``domain.T: true`` is not T = 1).
Num = Annotated[float, BeforeValidator(_no_bool)]
Int = Annotated[int, BeforeValidator(_no_bool)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class ModelConfig(_Strict):
    """``model``: preset name and parameters, or custom expressions.

    ``a`` and ``b`` are expression strings; a finite number (``a: 1``, ``--set model.a=2``)
    is taken as the constant expression it writes, and stored as that string.
    """

    name: str = "simple"
    params: dict[str, Num] = Field(default_factory=dict)
    a: str | None = None
    b: str | None = None

    @field_validator("a", "b", mode="before")
    @classmethod
    def _expression(cls, v):
        if v is None:
            return v
        from .models import expression_text
        return expression_text(v)          # ValueError (bool, list, inf, ...) names the value


class DomainConfig(_Strict):
    """``domain``: length T and end values u(0), u(T)."""

    T: Num = Field(gt=0)
    u_left: Num = 1.0
    u_right: Num = 1.0


class ConstraintConfig(_Strict):
    """``constraint``: windows as ``>=`` (Problem (A)), ``=``, or ``none`` (unconstrained);
    optionally the rod's length L = 2πr ∫ √(1+u²) or shortening σ = 2πr ∫ (√(1+u²) − u)
    (r = ``model.params.r``, 1 for models without it)."""

    kind: Literal[">=", "=", "none"] = ">="
    window: Num = Field(1.0, gt=0)
    length: Num | None = Field(None, gt=0)
    shortening: Num | None = Field(None, gt=0)
    #: rod diameter d in units of the cylinder radius (checked by rodopt.thickness: 0 < d < 2)
    thickness: Num | None = None
    thickness_model: Literal["pairwise", "parallel"] = "pairwise"

    @model_validator(mode="after")
    def _one_integral(self):
        if self.length is not None and self.shortening is not None:
            raise ValueError(f"constraint.length: give length or shortening, not both "
                             f"(got length {self.length}, shortening {self.shortening})")
        return self


class MeshConfig(_Strict):
    """``mesh``: nodes per unit of x (one turn)."""

    per_turn: Int = Field(100, ge=2, le=100_000)


class SolverConfig(_Strict):
    """``solver``: method, tolerances, start, bounds, symmetry, IPOPT pass-through."""

    method: Literal["direct", "exact"] = "direct"
    tol: Num = Field(1e-10, gt=0)
    max_iter: Int = Field(3000, ge=1)
    initial_guess: str = "constant"
    bounds: tuple[Num | None, Num | None] | None = None
    symmetric: bool = False
    refine_check: bool = False
    multistart: Int = Field(0, ge=0, le=1000)
    seed: Int = 0
    homotopy_steps: Int = Field(10, ge=1, le=10_000)
    ipopt: dict[str, Any] = Field(default_factory=dict)

    @field_validator("ipopt")
    @classmethod
    def _scalars(cls, v):
        for k, val in v.items():
            if isinstance(val, bool) or not isinstance(val, (str, int, float)):
                raise ValueError(f"option {k!r} must be a number or a string, got {val!r}")
            if isinstance(val, float) and not math.isfinite(val):
                raise ValueError(f"option {k!r} must be finite, got {val!r}")
        return v

    @field_validator("bounds")
    @classmethod
    def _ordered(cls, v):
        if v is not None and v[0] is not None and v[1] is not None and v[0] > v[1]:
            raise ValueError(f"lower bound {v[0]} is above upper bound {v[1]}")
        return v


class OutputConfig(_Strict):
    """``output``: folder for solution.nc and summary.json."""

    dir: str | None = None


class Config(_Strict):
    """A complete rodopt run.

    Examples
    --------
    >>> cfg = Config.model_validate({"domain": {"T": 20}, "mesh": {"per_turn": 50}})
    >>> cfg.model.name, cfg.domain.T
    ('simple', 20.0)
    """

    model: ModelConfig = Field(default_factory=ModelConfig)
    domain: DomainConfig
    constraint: ConstraintConfig = Field(default_factory=ConstraintConfig)
    mesh: MeshConfig = Field(default_factory=MeshConfig)
    solver: SolverConfig = Field(default_factory=SolverConfig)
    output: OutputConfig = Field(default_factory=OutputConfig)

    @model_validator(mode="after")
    def _consistent(self):
        lo, hi = self.solver.bounds or (None, None)
        for key, val in (("domain.u_left", self.domain.u_left), ("domain.u_right", self.domain.u_right)):
            if (lo is not None and val < lo) or (hi is not None and val > hi):
                raise ValueError(f"{key}: end value {val} is outside solver.bounds [{lo}, {hi}]")
        if self.solver.method == "exact":
            if self.model.name != "simple" or self.constraint.kind != ">=" or self.constraint.window != 1:
                raise ValueError(f"solver.method: 'exact' is the simple model with '>=' windows of length 1, "
                                 f"not model {self.model.name!r}, kind {self.constraint.kind!r}, "
                                 f"window {self.constraint.window}")
            if self.domain.u_left != self.domain.u_right:
                raise ValueError(f"solver.method: 'exact' needs domain.u_left == domain.u_right, got "
                                 f"{self.domain.u_left} and {self.domain.u_right}")
        if self.solver.symmetric and self.domain.u_left != self.domain.u_right:
            raise ValueError(f"solver.symmetric: needs domain.u_left == domain.u_right, got "
                             f"{self.domain.u_left} and {self.domain.u_right}")
        return self

    # ---- construction ------------------------------------------------------
    @classmethod
    def from_dict(cls, data: Any) -> "Config":
        """Validate a nested dict; raise :class:`ConfigError` with key and value."""
        if not isinstance(data, dict):
            raise ConfigError(f"config: expected a mapping at the top level, got {type(data).__name__}")
        if "sweep" in data:
            raise ConfigError("sweep: this config has a 'sweep' section; run it with "
                              "`rodopt sweep CONFIG --out DIR` (or drop the section to solve one T)")
        data = without_extensions(data)
        try:
            cfg = cls.model_validate(data)
        except ValidationError as exc:
            raise ConfigError(_format_errors(exc, data)) from None
        # Model names, parameters and expressions are checked by building the model.
        from .models import ModelError, make_model
        try:
            make_model(cfg.model.name, cfg.model.params, cfg.model.a, cfg.model.b)
        except ModelError as exc:
            raise ConfigError(str(exc)) from None
        return cfg

    @classmethod
    def from_yaml(cls, path: str | Path, sets: list[str] | None = None) -> "Config":
        """Read a YAML file, apply ``--set KEY=VALUE`` overrides, validate."""
        data = load_yaml(path)
        if sets:
            data = apply_sets(data, sets)
        return cls.from_dict(data)

    def to_dict(self) -> dict:
        """Plain JSON-able dict of the resolved configuration."""
        return self.model_dump(mode="json")


# ---------------------------------------------------------------------------
# YAML: duplicate keys refused, merge keys supported, size and structure bounded
# ---------------------------------------------------------------------------

#: A config file larger than this is refused unread (configs are a few hundred bytes; a
#: sweep listing MAX_POINTS values of T is about 200 kB).
MAX_YAML_BYTES = 1_000_000
#: … or one with more nodes than this once every alias is expanded (an "alias bomb" of a
#: few hundred bytes expands to 10⁹ nodes) …
MAX_YAML_NODES = 100_000
#: … or nested deeper than this (a config is three levels deep).
MAX_YAML_DEPTH = 50

#: libyaml's parser when PyYAML has it (20× faster on a large file), else the pure-Python one.
_BaseLoader = getattr(yaml, "CSafeLoader", yaml.SafeLoader) if yaml.__with_libyaml__ else yaml.SafeLoader
_MERGE_TAG = "tag:yaml.org,2002:merge"


class _UniqueKeyLoader(_BaseLoader):
    """SafeLoader that refuses a mapping with a repeated key (PyYAML keeps the last silently)
    and supports merge keys (``<<: *base``; the mapping's own keys override merged ones)."""


def _construct_mapping(loader, node, deep=False):
    seen = set()
    for key_node, _ in node.value:
        if key_node.tag == _MERGE_TAG:
            continue
        key = loader.construct_object(key_node, deep=deep)
        try:
            duplicate = key in seen
        except TypeError:           # an unhashable key: construct_mapping reports it
            continue
        if duplicate:
            raise ConfigError(f"{_clip(str(key), 60)}: duplicate key in YAML (line {key_node.start_mark.line + 1})")
        seen.add(key)
    return loader.construct_mapping(node, deep)     # flattens the merge keys first


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def _check_structure(text: str, where: str) -> None:
    """Refuse a YAML text that is too large, too deep or expands (through aliases) to too many nodes.

    One pass over the parser's events, before anything is composed: the expanded size and
    height of every anchored node are recorded, so an alias costs what it expands to.
    """
    if len(text) > MAX_YAML_BYTES:
        raise ConfigError(f"config: {where} has {len(text)} characters, more than the limit of "
                          f"{MAX_YAML_BYTES}; a config is a short file")
    anchors: dict[str, tuple[int, int]] = {}      # name -> (expanded nodes, height) of its node
    stack: list[list] = []                         # open collections: [anchor, nodes, height] so far
    total = 0

    def add(nodes: int, height: int, new: int) -> None:
        """A node of `nodes` expanded nodes and `height` levels under the open collection;
        `new` of them not counted yet (all of an alias's copy, one for a finished collection)."""
        nonlocal total
        total += new
        if total > MAX_YAML_NODES:
            raise ConfigError(f"config: {where} expands to more than {MAX_YAML_NODES} YAML nodes (every use of "
                              f"an alias counts as a copy of its anchor); refused")
        if len(stack) + height > MAX_YAML_DEPTH:
            raise ConfigError(f"config: {where} is nested deeper than the limit of {MAX_YAML_DEPTH} levels")
        if stack:
            stack[-1][1] += nodes
            stack[-1][2] = max(stack[-1][2], height + 1)

    for ev in yaml.parse(text, Loader=_UniqueKeyLoader):
        if isinstance(ev, yaml.CollectionStartEvent):
            if len(stack) + 1 > MAX_YAML_DEPTH:
                raise ConfigError(f"config: {where} is nested deeper than the limit of {MAX_YAML_DEPTH} levels")
            stack.append([ev.anchor, 1, 1])
        elif isinstance(ev, yaml.CollectionEndEvent):
            anchor, nodes, height = stack.pop()
            add(nodes, height, 1)
            if anchor:
                anchors[anchor] = (nodes, height)
        elif isinstance(ev, yaml.ScalarEvent):
            add(1, 1, 1)
            if ev.anchor:
                anchors[ev.anchor] = (1, 1)
        elif isinstance(ev, yaml.AliasEvent):
            if ev.anchor in anchors:
                add(*anchors[ev.anchor], anchors[ev.anchor][0])
            elif any(a == ev.anchor for a, _, _ in stack):
                raise ConfigError(f"config: {where}: alias *{_clip(str(ev.anchor), 40)} refers to a node that "
                                  f"contains it (a recursive structure); refused")
            # an undefined alias: the composer reports it


#: Top-level keys starting with this are ignored (as in docker-compose): a place to define
#: YAML anchors for merge keys, e.g. ``x-solver: &fine {tol: 1e-12}`` and ``solver: {<<: *fine}``.
EXTENSION_PREFIX = "x-"


def without_extensions(data: dict) -> dict:
    """`data` without its top-level extension keys (:data:`EXTENSION_PREFIX`)."""
    return {k: v for k, v in data.items() if not (isinstance(k, str) and k.startswith(EXTENSION_PREFIX))}


def _parse_yaml(text: str, where: str):
    """`text` parsed with :class:`_UniqueKeyLoader` after :func:`_check_structure`."""
    _check_structure(text, where)
    return yaml.load(text, Loader=_UniqueKeyLoader)


def load_yaml(path: str | Path) -> dict:
    """Parse a YAML config file into a dict; raise :class:`ConfigError` on any problem.

    Files above :data:`MAX_YAML_BYTES`, deeper than :data:`MAX_YAML_DEPTH` or expanding to
    more than :data:`MAX_YAML_NODES` nodes are refused before they are built.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_YAML_BYTES:
            raise ConfigError(f"config: {str(path)!r} has {size} bytes, more than the limit of {MAX_YAML_BYTES}; "
                              f"a config is a short file")
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"config: cannot read {str(path)!r}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"config: {str(path)!r} is not UTF-8 text") from None
    try:
        data = _parse_yaml(text, repr(str(path)))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        if "maximum nesting depth" in str(getattr(exc, "problem", None) or exc):
            # PyYAML ≥ 6.0.4 stops deep nesting in its scanner, before rodopt's own count
            raise ConfigError(f"config: {str(path)!r}{where} is nested deeper than the limit of "
                              f"{MAX_YAML_DEPTH} levels") from None
        raise ConfigError(f"config: {str(path)!r} is not valid YAML{where}: "
                          f"{_clip(str(getattr(exc, 'problem', None) or exc), 200)}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"config: {str(path)!r} must hold a mapping, got {type(data).__name__}")
    return data


# ---------------------------------------------------------------------------
# --set KEY=VALUE
# ---------------------------------------------------------------------------

def parse_set(item: str) -> tuple[list[str], Any]:
    """Split ``a.b.c=VALUE`` into the key path and the value parsed as a YAML scalar or list."""
    key, sep, raw = item.partition("=")
    path = key.strip().split(".")
    if not sep or not key.strip() or any(not p for p in path):
        raise ConfigError(f"--set: expected KEY=VALUE with a dotted KEY, got {_short(item)}")
    try:
        value = _parse_yaml(raw, f"--set {_short(key)}") if raw.strip() else None
    except yaml.YAMLError:
        # '=' and '>=' (constraint.kind) are not YAML; a bare word without brackets or
        # quotes is taken as the string it is, anything else is a typo worth reporting
        if any(c in raw for c in "[]{}'\"") or not raw.strip():
            raise ConfigError(f"--set {key}: cannot parse value {_short(raw)} as a YAML scalar or list") from None
        value = raw.strip()
    if isinstance(value, dict):
        raise ConfigError(f"--set {key}: value must be a scalar or a list, got {_short(raw)}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{key}: value must be finite, got {raw!r}")
    return path, value


def apply_sets(data: dict, sets: list[str]) -> dict:
    """Return a copy of `data` with each ``KEY=VALUE`` override applied."""
    import copy
    out = copy.deepcopy(data)
    for item in sets:
        path, value = parse_set(item)
        node = out
        for part in path[:-1]:
            nxt = node.get(part)
            if nxt is None:
                nxt = node[part] = {}
            if not isinstance(nxt, dict):
                raise ConfigError(f"--set {'.'.join(path)}: {part!r} is not a section")
            node = nxt
        node[path[-1]] = value
    return out


def check_output_dir(path: str | Path, key: str = "--out") -> Path:
    """Refuse, before any work, an output folder that cannot be written: an existing file,
    a path under a file, or a folder (or its nearest existing parent) this user cannot write.

    Nothing is created (results appear only when complete).

    Raises
    ------
    UsageError
        Naming `key` and the path.
    """
    import tempfile
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{key}: {str(out)!r} is an existing file, not a folder; give a folder for the results")
    if out.is_symlink() and not out.exists():
        raise UsageError(f"{key}: {str(out)!r} is a broken symbolic link")
    probe = out
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        raise UsageError(f"{key}: cannot create {str(out)!r}: {str(probe)!r} is a file, not a folder")
    why = None
    if not os.access(probe, os.W_OK | os.X_OK):
        why = "permission denied"
    else:
        try:                       # what access() cannot see: read-only mounts, ACLs, quotas
            fd, name = tempfile.mkstemp(prefix=".rodopt-probe-", dir=probe)
            os.close(fd)
            os.unlink(name)
        except OSError as exc:
            why = exc.strerror or str(exc)
    if why:
        target = f"{str(out)!r}" if probe == out else f"{str(out)!r} (its parent {str(probe)!r})"
        raise UsageError(f"{key}: cannot write to {target}: {why}")
    return out


# ---------------------------------------------------------------------------
# Error messages
# ---------------------------------------------------------------------------

def _lookup(data, loc):
    node = data
    for part in loc:
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, (list, tuple)) and isinstance(part, int) and part < len(node):
            node = node[part]
        else:
            return None
    return node


def _section_model(loc) -> type[BaseModel] | None:
    model: Any = Config
    for part in loc:
        field = getattr(model, "model_fields", {}).get(part)
        if field is None:
            return None
        model = field.annotation
        if not (isinstance(model, type) and issubclass(model, BaseModel)):
            return None
    return model


#: At most this many problems are listed, each value shown in at most this many characters.
MAX_ERRORS, MAX_VALUE_CHARS = 10, 120


def _clip(text: str, limit: int = MAX_VALUE_CHARS) -> str:
    """`text` cut to `limit` characters, saying how long it was."""
    return text if len(text) <= limit else f"{text[:limit]}… ({len(text)} characters)"


def _short(value, limit: int = MAX_VALUE_CHARS) -> str:
    """repr of `value` cut to `limit` characters (a value can be a 10⁶-element list)."""
    return _clip(repr(value), limit)


def _format_errors(exc: ValidationError, data: dict) -> str:
    lines = []
    errors = exc.errors()
    if len(errors) > MAX_ERRORS:
        errors, more = errors[:MAX_ERRORS], len(errors) - MAX_ERRORS
    else:
        more = 0
    for err in errors:
        loc = [p for p in err["loc"] if not isinstance(p, str) or not p.startswith("function-")]
        key = ".".join(str(p)[:60] for p in loc) or "config"
        msg = _clip(err["msg"].removeprefix("Value error, "), 400)
        if err["type"] == "extra_forbidden":
            parent = _section_model(loc[:-1])
            valid = list(parent.model_fields) if parent else []
            close = difflib.get_close_matches(str(loc[-1]), valid, n=1)
            hint = f"; did you mean {'.'.join(map(str, loc[:-1] + close))!r}?" if close else \
                   (f"; valid keys: {', '.join(valid)}" if valid else "")
            if len(loc) == 1:
                hint += f" (top-level keys starting with {EXTENSION_PREFIX!r} are ignored: a place for YAML anchors)"
            lines.append(f"{key}: unknown key{hint}")
            continue
        if err["type"] == "missing":
            lines.append(f"{key}: required key is missing")
            continue
        if msg.split(":", 1)[0] in ("domain.u_left", "domain.u_right", "solver.symmetric", "solver.method"):
            lines.append(msg)
            continue
        if "got" in msg:            # our own validators already echo the value
            lines.append(f"{key}: {msg}")
            continue
        lines.append(f"{key}: {msg} (got {_short(_lookup(data, loc))})")
    if more:
        lines.append(f"… and {more} more problems")
    return "\n".join(lines)
