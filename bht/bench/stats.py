"""Summaries shared by every benchmark: each figure is the median of repeated runs with min/max."""

from __future__ import annotations

import statistics
from collections.abc import Iterable, Sequence

import numpy as np


def spread(values: Iterable[float], digits: int = 2) -> dict[str, float]:
    """``{"median", "min", "max"}`` of one figure measured in repeated runs."""
    v = [float(x) for x in values]
    if not v:
        raise ValueError("spread() of no runs")
    return {
        "median": round(statistics.median(v), digits),
        "min": round(min(v), digits),
        "max": round(max(v), digits),
    }


def percentiles_us(
    seconds: Sequence[float] | np.ndarray, qs: Sequence[float] = (50, 99)
) -> dict[str, float]:
    """Percentiles of durations given in seconds, in microseconds: ``{"p50_us": .., "p99_us": ..}``."""
    us = 1e6 * np.asarray(seconds, dtype=float)
    return {f"p{q:g}_us": float(np.percentile(us, q)) for q in qs}


def over_runs(runs: Sequence[dict[str, float]], digits: int = 2) -> dict[str, dict[str, float]]:
    """Per key, the spread over runs of dicts with the same keys (e.g. several percentiles_us)."""
    return {k: spread((r[k] for r in runs), digits) for k in runs[0]}
