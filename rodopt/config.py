"""Configuration: YAML → pydantic v2, with errors that name the key and the bad value."""

from __future__ import annotations

import difflib
import math
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

__all__ = ["Config", "ConfigError", "load_yaml", "apply_sets", "parse_set"]


class ConfigError(ValueError):
    """A configuration that cannot be used; the message names the key and the value."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class ModelConfig(_Strict):
    """``model``: preset name and parameters, or custom expressions.

    ``a`` and ``b`` are expression strings; a finite number (``a: 1``, ``--set model.a=2``)
    is taken as the constant expression it writes, and stored as that string.
    """

    name: str = "simple"
    params: dict[str, float] = Field(default_factory=dict)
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

    T: float = Field(gt=0)
    u_left: float = 1.0
    u_right: float = 1.0


class ConstraintConfig(_Strict):
    """``constraint``: windows as ``>=`` (Problem (A)), ``=``, or ``none`` (unconstrained);
    optionally the rod's length L = 2πr ∫ √(1+u²) or shortening σ = 2πr ∫ (√(1+u²) − u)
    (r = ``model.params.r``, 1 for models without it)."""

    kind: Literal[">=", "=", "none"] = ">="
    window: float = Field(1.0, gt=0)
    length: float | None = Field(None, gt=0)
    shortening: float | None = Field(None, gt=0)

    @model_validator(mode="after")
    def _one_integral(self):
        if self.length is not None and self.shortening is not None:
            raise ValueError(f"constraint.length: give length or shortening, not both "
                             f"(got length {self.length}, shortening {self.shortening})")
        return self


class MeshConfig(_Strict):
    """``mesh``: nodes per unit of x (one turn)."""

    per_turn: int = Field(100, ge=2, le=100_000)


class SolverConfig(_Strict):
    """``solver``: method, tolerances, start, bounds, symmetry, IPOPT pass-through."""

    method: Literal["direct", "exact"] = "direct"
    tol: float = Field(1e-10, gt=0)
    max_iter: int = Field(3000, ge=1)
    initial_guess: str = "constant"
    bounds: tuple[float | None, float | None] | None = None
    symmetric: bool = False
    refine_check: bool = False
    multistart: int = Field(0, ge=0, le=1000)
    seed: int = 0
    homotopy_steps: int = Field(10, ge=1, le=10_000)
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
# YAML with duplicate-key detection
# ---------------------------------------------------------------------------

class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that refuses a mapping with a repeated key (PyYAML keeps the last silently)."""


def _construct_mapping(loader, node, deep=False):
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise ConfigError(f"{key}: duplicate key in YAML (line {key_node.start_mark.line + 1})")
        seen.add(key)
    return loader.construct_mapping(node, deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def load_yaml(path: str | Path) -> dict:
    """Parse a YAML config file into a dict; raise :class:`ConfigError` on any problem."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"config: cannot read {str(path)!r}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"config: {str(path)!r} is not UTF-8 text") from None
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError(f"config: {str(path)!r} is not valid YAML{where}: "
                          f"{getattr(exc, 'problem', None) or exc}") from None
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
        raise ConfigError(f"--set: expected KEY=VALUE with a dotted KEY, got {item!r}")
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError:
        # '=' and '>=' (constraint.kind) are not YAML; a bare word without brackets or
        # quotes is taken as the string it is, anything else is a typo worth reporting
        if any(c in raw for c in "[]{}'\"") or not raw.strip():
            raise ConfigError(f"--set {key}: cannot parse value {raw!r} as a YAML scalar or list") from None
        value = raw.strip()
    if isinstance(value, dict):
        raise ConfigError(f"--set {key}: value must be a scalar or a list, got {raw!r}")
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


def _format_errors(exc: ValidationError, data: dict) -> str:
    lines = []
    for err in exc.errors():
        loc = [p for p in err["loc"] if not isinstance(p, str) or not p.startswith("function-")]
        key = ".".join(str(p) for p in loc) or "config"
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            parent = _section_model(loc[:-1])
            valid = list(parent.model_fields) if parent else []
            close = difflib.get_close_matches(str(loc[-1]), valid, n=1)
            hint = f"; did you mean {'.'.join(map(str, loc[:-1] + close))!r}?" if close else \
                   (f"; valid keys: {', '.join(valid)}" if valid else "")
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
        lines.append(f"{key}: {msg} (got {_lookup(data, loc)!r})")
    return "\n".join(lines)
