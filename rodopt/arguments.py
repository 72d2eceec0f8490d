"""Argument checks of the public API: a TypeError or ValueError naming the function, the argument,
what it accepts and what it got, before any work (instead of an AttributeError or a CasADi
RuntimeError from deep inside)."""

from __future__ import annotations

import math
import numbers

__all__ = ["got", "require", "real", "number", "integer", "flag", "pair"]


def got(value) -> str:
    """What a message says was passed: the type, and the value when it is short."""
    text = repr(value)
    return type(value).__name__ + (f" {text}" if len(text) <= 40 and value is not None else "")


def require(value, types, where: str, name: str, accepts: str, none: bool = False):
    """`value` if it is an instance of `types` (or None with `none`), else TypeError."""
    if (none and value is None) or isinstance(value, types):
        return value
    raise TypeError(f"{where}: {name} must be {accepts}, got {got(value)}")


def real(value, where: str, name: str, none: bool = False):
    """A real number (not a bool) of any value (its range checked by the caller); else TypeError."""
    if (none and value is None) or (isinstance(value, numbers.Real) and not isinstance(value, bool)):
        return value
    raise TypeError(f"{where}: {name} must be a real number" + (" (or None)" if none else "") + f", got {got(value)}")


def number(value, where: str, name: str, *, positive: bool = False, nonnegative: bool = False,
           none: bool = False):
    """A finite real number (not a bool), positive or non-negative when asked; else TypeError/ValueError."""
    if none and value is None:
        return value
    sign = " > 0" if positive else " ≥ 0" if nonnegative else ""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{where}: {name} must be a real number{sign}, got {got(value)}")
    v = float(value)
    if not math.isfinite(v) or (positive and v <= 0) or (nonnegative and v < 0):
        raise ValueError(f"{where}: {name} must be a finite real number{sign}, got {value!r}")
    return value


def integer(value, where: str, name: str, *, minimum: int | None = None, none: bool = False):
    """An integer (not a bool) of at least `minimum`; else TypeError/ValueError."""
    if none and value is None:
        return value
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{where}: {name} must be an integer" + (f" ≥ {minimum}" if minimum is not None else "")
                        + f", got {got(value)}")
    if minimum is not None and value < minimum:
        raise ValueError(f"{where}: {name} must be an integer ≥ {minimum}, got {value!r}")
    return value


def flag(value, where: str, name: str, none: bool = False):
    """True or False (or None with `none`); else TypeError."""
    if (none and value is None) or isinstance(value, bool):
        return value
    raise TypeError(f"{where}: {name} must be True or False" + (" (or None)" if none else "") + f", got {got(value)}")


def pair(value, where: str, name: str, none: bool = False):
    """Two finite real numbers (a range ``(a, b)``) as a tuple; else TypeError/ValueError."""
    if none and value is None:
        return value
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or not hasattr(value, "__iter__"):
        raise TypeError(f"{where}: {name} must be a pair of numbers (a, b), got {got(value)}")
    if len(value) != 2:
        raise ValueError(f"{where}: {name} must be a pair of numbers (a, b), got {len(value)} values {tuple(value)!r}")
    return tuple(number(v, where, f"{name}[{k}]") for k, v in enumerate(value))
