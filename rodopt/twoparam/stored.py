"""A two-parameter curve read back from its folder (``curve.csv``, ``curve.json``)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import InputFileError
from ..io import CURVE_FILE, read_curve_record, read_curve_table
from .curves import EventCurve

__all__ = ["read_curve"]


def read_curve(path: str | os.PathLike):
    """The curve of a folder written by ``rodopt continue --event`` as an :class:`EventCurve`
    (``curve.csv`` and ``curve.json``, read by :func:`rodopt.io.read_curve_table` and
    :func:`rodopt.io.read_curve_record`; the solutions are not stored: ``u`` has no columns).
    Also importable as ``rodopt.io.read_curve``, its place before 0.2.

    Raises
    ------
    ValueError
        If a file is missing or unreadable, or the table's columns do not match the record's keys.
    """
    path = Path(path)
    folder = path if path.is_dir() else path.parent
    table = read_curve_table(folder)
    rec = read_curve_record(folder)
    key, key2 = rec.get("key"), rec.get("key2")
    if list(table)[:2] != [key2, key]:
        raise InputFileError(f"{str(folder / CURVE_FILE)!r}: columns {list(table)[:2]} do not match curve.json's keys "
                         f"[{key2!r}, {key!r}]")
    s = rec.get("summary", {})
    n = table[key].size
    cost = np.asarray(s.get("cost", [0] * n), int)
    windows = np.asarray(s.get("windows", [-1] * n), int)
    if cost.size != n:
        cost = np.zeros(n, int)
    if windows.size != n:
        windows = np.full(n, -1, int)
    return EventCurve(kind=str(s.get("kind", rec.get("event", ""))), key=key, key2=key2, mu=table[key2],
                      lam=table[key], error=table["error"], energy=table["energy"],
                      tolerance=float(s.get("tolerance", np.nan)), method=str(s.get("method", "")), cost=cost,
                      windows=windows, u=np.zeros((n, 0)), start=int(s.get("start", 0)),
                      ends=tuple(s.get("ends", ("", ""))), detail=str(s.get("detail", "")),
                      seconds=float(s.get("curve_seconds", 0.0)),
                      extra={c: v for c, v in list(table.items())[4:]})
