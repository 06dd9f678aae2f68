"""Field checks for the detector's frozen dataclasses; each message names the field and the
allowed range, like the scene model's."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .errors import DetectError


def real(name: str, value: Any, lo: float | None = None, hi: float | None = None, *,
         lo_open: bool = False, hi_open: bool = False, unit: str = "") -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise DetectError(f"{name} must be a number, got {type(value).__name__} {value!r}")
    value = float(value)
    rng = _range(lo, hi, lo_open, hi_open, unit)
    if not math.isfinite(value):
        raise DetectError(f"{name} must be finite{rng}, got {value}")
    if (lo is not None and (value < lo or (lo_open and value == lo))) or \
            (hi is not None and (value > hi or (hi_open and value == hi))):
        raise DetectError(f"{name} must be{rng}, got {value:g}")
    return value


def integer(name: str, value: Any, lo: int | None = None, hi: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise DetectError(f"{name} must be an integer, got {type(value).__name__} {value!r}")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise DetectError(f"{name} must be an integer{_range(lo, hi, False, False, '')}, got {value}")
    return int(value)


def choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise DetectError(f"{name} must be one of {', '.join(map(repr, choices))}, got {value!r}")
    return value


def boolean(name: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise DetectError(f"{name} must be true or false, got {value!r}")
    return bool(value)


def _range(lo, hi, lo_open, hi_open, unit) -> str:
    u = f" {unit}" if unit else ""
    if lo is not None and hi is not None:
        return f" in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}{u}"
    if lo is not None:
        return f" {'>' if lo_open else '>='} {lo:g}{u}"
    if hi is not None:
        return f" {'<' if hi_open else '<='} {hi:g}{u}"
    return ""
