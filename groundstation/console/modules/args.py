"""Argument checks shared by the console modules (each failure a :class:`UsageError` of one line)."""

from __future__ import annotations

import math
from collections.abc import Sequence

from groundstation.console.registry import UsageError

__all__ = ["arg_count", "number"]


def arg_count(words: Sequence[str], lo: int, hi: int | None = None) -> None:
    """``lo <= len(words) <= hi`` (``hi`` None: ``lo`` exactly)."""
    hi = lo if hi is None else hi
    n = len(words)
    if not lo <= n <= hi:
        want = f"{lo}" if lo == hi else f"{lo} to {hi}"
        raise UsageError(f"wrong number of arguments: {n} given, {want} expected")


def number(name: str, word: str, lo: float | None = None, hi: float | None = None, *, open_lo: bool = False) -> float:
    """``word`` as a finite number within [lo, hi] (``open_lo``: > lo), named ``name`` in the error."""
    try:
        v = float(word)
    except ValueError:
        raise UsageError(f"{name} must be a number, got {word!r}") from None
    if not math.isfinite(v):
        raise UsageError(f"{name} must be finite, got {word!r}")
    if lo is not None and (v <= lo if open_lo else v < lo):
        raise UsageError(f"{name} must be {'>' if open_lo else '>='} {lo:g}, got {v:g}")
    if hi is not None and v > hi:
        raise UsageError(f"{name} must be <= {hi:g}, got {v:g}")
    return v
