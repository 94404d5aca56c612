"""Validation of agent parameters: they arrive from the CLI as key=value (ints, floats or strings)."""
from __future__ import annotations

import math


def as_float(name: str, value, lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v < lo or v > hi or (lo_open and v == lo):
        bound = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"
        raise ValueError(f"{name} must be a finite number in {bound}, got {value!r}")
    return v


def as_int(name: str, value, lo: int = 1) -> int:
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an integer, got {value!r}") from None
    if not math.isfinite(f) or f != int(f) or int(f) < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {value!r}")
    return int(f)


def as_choice(name: str, value, choices) -> str:
    v = str(value)
    if v not in choices:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, choices))}, got {value!r}")
    return v


def as_bool(name: str, value) -> bool:
    if isinstance(value, bool):
        return value
    s = str(value).strip().lower()
    if s in ("1", "true", "yes", "on", "1.0"):
        return True
    if s in ("0", "false", "no", "off", "0.0"):
        return False
    raise ValueError(f"{name} must be a boolean (0/1, true/false), got {value!r}")
