"""One checked conversion per kind of input value, each failing with one line naming the field.

Every value that comes from outside (a command-line flag, a TOML or JSON file, a study budget,
a policy option) goes through one of these before it is used: an integer field given ``inf``,
``1e400``, ``"abc"`` or ``true``, a list field given a scalar or a string, a number out of its
range, all become a :class:`FieldError` (an :class:`~aoi_opt.errors.AoiOptError`, so the CLI
prints it as one line and exits 2) whose message names the field and what is allowed. A
caller with its own error class (``ScenarioError``, ``RLConfigError``) passes it as ``error``:
any class taking ``(field, message)``.

Examples
--------
>>> as_int(float("1e3"), "horizon", lo=1)
1000
>>> as_int(float("inf"), "horizon", lo=1)
Traceback (most recent call last):
    ...
aoi_opt.errors.FieldError: horizon: got inf; must be an integer >= 1
"""

from __future__ import annotations

import math
from collections.abc import Callable
from numbers import Integral, Real
from typing import Any

from .errors import FieldError

__all__ = [
    "FieldError",
    "as_int",
    "as_float",
    "as_list",
    "as_cell",
    "as_choice",
    "allowed_range",
]


ErrorClass = Callable[[str, str], Exception]


def allowed_range(lo=None, hi=None, lo_open: bool = False) -> str:
    """``"in [lo, hi]"``, ``">= lo"``, ``"> lo"`` or ``"<= hi"``: the range as an error shows it."""
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{lo}, {hi}]"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo}"
    if hi is not None:
        return f"<= {hi}"
    return "finite"


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def as_int(
    value: Any, field: str, lo: int | None = None, hi: int | None = None, error: ErrorClass = None
) -> int:
    """``value`` as an int in ``[lo, hi]``; a whole finite float counts (``1e3`` is 1000).

    Refuses booleans, strings, fractions, non-finite and out-of-range numbers.
    """
    error = error or FieldError
    what = "must be an integer" + ("" if lo is None and hi is None else f" {allowed_range(lo, hi)}")
    if isinstance(value, bool) or not isinstance(value, Real):
        raise error(field, f"got {_show(value)}; {what}")
    if not isinstance(value, Integral):
        if not math.isfinite(value) or not float(value).is_integer():
            raise error(field, f"got {_show(value)}; {what}")
    out = int(value)
    if (lo is not None and out < lo) or (hi is not None and out > hi):
        raise error(field, f"got {out}; {what}")
    return out


def as_float(
    value: Any,
    field: str,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    error: ErrorClass = None,
) -> float:
    """``value`` as a finite float in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``)."""
    error = error or FieldError
    what = "must be a finite number"
    if lo is not None or hi is not None:
        what += f" {allowed_range(lo, hi, lo_open)}"
    if isinstance(value, bool) or not isinstance(value, Real):
        raise error(field, f"got {_show(value)}; {what}")
    try:
        out = float(value)
    except OverflowError:  # an int too large for a float
        raise error(field, f"got {_show(value)}; {what}") from None
    if (
        not math.isfinite(out)
        or (lo is not None and (out <= lo if lo_open else out < lo))
        or (hi is not None and out > hi)
    ):
        raise error(field, f"got {_show(value)}; {what}")
    return out


def as_list(value: Any, field: str, what: str = "a list", error: ErrorClass = None) -> list:
    """``value`` as a list; a scalar, a string or a mapping where a list belongs is refused."""
    error = error or FieldError
    if isinstance(value, (str, bytes, dict)) or not isinstance(value, (list, tuple)):
        raise error(field, f"got {_show(value)}; must be {what}")
    return list(value)


def as_cell(value: Any, field: str, error: ErrorClass = None) -> tuple[int, int]:
    """``value`` as a grid cell ``(i, j)`` of two integers."""
    error = error or FieldError
    pair = as_list(value, field, "a cell [i, j] of two integers", error)
    if len(pair) != 2:
        raise error(field, f"got {_show(value)}; must be a cell [i, j] of two integers")
    return tuple(as_int(x, field, error=error) for x in pair)


def as_choice(value: Any, field: str, allowed: tuple, error: ErrorClass = None):
    """``value`` if it is one of ``allowed``."""
    error = error or FieldError
    if isinstance(value, (list, dict)) or value not in allowed:
        raise error(field, f"got {_show(value)}; allowed: {', '.join(map(repr, allowed))}")
    return value
