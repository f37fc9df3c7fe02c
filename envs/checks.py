"""Checks of configuration values, raised where a value enters (construction or config time).

Every message reads ``"<key> must be <rule>, got <value>; <what to do>"``.
"""

from __future__ import annotations

import math
import numbers
from typing import Any


def interval(
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> str:
    """Rule text of an interval (``None`` = unbounded): ``" > 0"``, ``" in (0, 1]"``, ``""``."""
    if low is None and high is None:
        return ""
    if high is None:
        return f" {'>' if low_open else '>='} {low:g}"
    if low is None:
        return f" {'<' if high_open else '<='} {high:g}"
    return f" in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"


def check_number(
    key: str,
    value: Any,
    fix: str,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """``value`` as a float if it is a finite real number (not a bool) in the interval from
    ``low`` to ``high`` (``None`` = unbounded, ``*_open`` excludes that end); else ValueError
    ``"<key> must be a finite number <interval>, got <value>; <fix>"``."""
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
    if ok and low is not None:
        ok = value > low if low_open else value >= low
    if ok and high is not None:
        ok = value < high if high_open else value <= high
    if not ok:
        rule = interval(low, high, low_open=low_open, high_open=high_open)
        raise ValueError(f"{key} must be a finite number{rule}, got {value!r}; {fix}")
    return float(value)


def check_int(key: str, value: Any, low: int, fix: str) -> int:
    """``value`` as an int if it is an integer (not a bool or a float) ``>= low``; else
    ValueError ``"<key> must be an int >= <low>, got <value>; <fix>"``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low:
        raise ValueError(f"{key} must be an int >= {low}, got {value!r}; {fix}")
    return int(value)
