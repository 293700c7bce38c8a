"""Summaries over seeds and instances: mean, spread and the 95% confidence interval of the mean."""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from aoi_opt.policy import mean_ci

__all__ = ["summary", "relative_gap_pct"]


def summary(values: Iterable[float]) -> dict[str, float]:
    """``n``, ``mean``, ``std`` (ddof 1), ``ci95`` (Student-t half-width), ``min``, ``max``.

    Non-finite and missing values are dropped; an empty input gives ``n = 0`` and nan
    elsewhere; one value gives nan ``std`` and ``ci95``.
    """
    x = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if x.size == 0:
        nan = math.nan
        return {"n": 0, "mean": nan, "std": nan, "ci95": nan, "min": nan, "max": nan}
    mean, ci = mean_ci(x)
    return {
        "n": int(x.size),
        "mean": mean,
        "std": float(x.std(ddof=1)) if x.size > 1 else math.nan,
        "ci95": ci,
        "min": float(x.min()),
        "max": float(x.max()),
    }


def relative_gap_pct(value: float, optimum: float) -> float:
    """``100 (value - optimum) / |optimum|``: positive above the optimum, negative for a bound."""
    if optimum == 0:
        return 0.0 if value == optimum else math.inf
    return 100.0 * (value - optimum) / abs(optimum)
