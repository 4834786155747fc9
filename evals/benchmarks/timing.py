"""Timing helpers shared by the benchmark cases: medians of thread CPU time and wall time."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def median_ms(fn: Callable[[], T], repeats: int, warmup: int = 1) -> tuple[float, T]:
    """Median wall time of ``fn()`` in milliseconds over ``repeats`` calls after ``warmup`` calls,
    and the result of the last call."""
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    result = fn()
    for _ in range(warmup - 1):
        result = fn()
    times: list[float] = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times), result
