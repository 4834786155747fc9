"""Intervals and paired tests for navigation rates: how far a number on N episodes can be trusted.

Pure functions of numbers (numpy for the resampling), used alike by ``lgvln eval nav`` (the
intervals of ``summary.json``), ``lgvln compare`` (paired differences of two runs) and
``lgvln report`` (the tables' intervals and the differences against a reference row).

* Proportions (SR, OSR): the Wilson score interval (Wilson 1927), the interval scipy's
  ``binomtest(...).proportion_ci(method="wilson")`` gives, without continuity correction.
* Means (SPL, nDTW, sDTW, NE): the percentile bootstrap of the mean, resampling episodes with a
  seeded generator, so the same records always give the same interval.
* Paired differences of two runs on the same episodes: the percentile bootstrap of the mean of the
  per-episode differences (episodes resampled, the two runs' values kept together).
* Success of two runs on the same episodes: McNemar's exact test, the two-sided binomial test of
  the discordant pairs (episodes that succeeded in one run only) against p = 1/2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from statistics import NormalDist
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: the confidence of every interval we report
CONFIDENCE = 0.95
#: bootstrap resamples; the Monte-Carlo error of a 2.5 % quantile is then well under a tenth of
#: the interval's width for the episode counts we run (30 - 550)
BOOTSTRAP_RESAMPLES = 10_000
#: the fixed seed of every bootstrap (reproducible intervals)
BOOTSTRAP_SEED = 0
#: significance level of "within noise": a difference whose test does not reject at this level
ALPHA = 1.0 - CONFIDENCE

Kind = Literal["proportion", "mean"]
Method = Literal["wilson", "bootstrap", "paired bootstrap"]


@dataclass(frozen=True)
class Metric:
    """One navigation rate: its key in summaries and tables, in the episode records, its kind."""

    key: str
    record_key: str
    kind: Kind
    label: str
    percent: bool  # shown in % (fractions in [0, 1]); False: shown in its unit


#: every rate we report, in table order (metric definitions: :mod:`evals.metrics`)
METRICS: tuple[Metric, ...] = (
    Metric("sr", "success", "proportion", "SR", True),
    Metric("osr", "oracle_success", "proportion", "OSR", True),
    Metric("spl", "spl", "mean", "SPL", True),
    Metric("ndtw", "ndtw", "mean", "nDTW", True),
    Metric("sdtw", "sdtw", "mean", "sDTW", True),
    Metric("ne_m", "distance_to_goal", "mean", "NE m", False),
)


@dataclass(frozen=True)
class Interval:
    """An estimate with its interval over ``n`` episodes (NaN bounds when ``n`` is 0)."""

    estimate: float
    low: float
    high: float
    n: int
    method: Method
    confidence: float = CONFIDENCE

    def contains(self, value: float) -> bool:
        return self.low <= value <= self.high

    def to_json(self) -> dict[str, Any]:
        return {
            "estimate": self.estimate,
            "low": self.low,
            "high": self.high,
            "episodes": self.n,
            "method": self.method,
            "confidence": self.confidence,
        }


def _z(confidence: float) -> float:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    return NormalDist().inv_cdf(0.5 + confidence / 2.0)


def _values(values: ArrayLike, name: str = "values") -> NDArray[np.float64]:
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be finite")
    return v


def wilson_interval(successes: int, n: int, confidence: float = CONFIDENCE) -> Interval:
    """The Wilson score interval of ``successes`` out of ``n`` (no continuity correction)."""
    if n < 0 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n, got {successes} of {n}")
    if n == 0:
        return Interval(math.nan, math.nan, math.nan, 0, "wilson", confidence)
    z = _z(confidence)
    p = successes / n
    z2n = z * z / n
    centre = (p + z2n / 2.0) / (1.0 + z2n)
    half = z / (1.0 + z2n) * math.sqrt(p * (1.0 - p) / n + z2n / (4.0 * n))
    # the exact bounds at 0 and n (rounding would put them a hair off)
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return Interval(p, low, high, n, "wilson", confidence)


def _percentile_interval(means: NDArray[np.float64], confidence: float) -> tuple[float, float]:
    tail = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(means, [tail, 1.0 - tail])
    return float(lo), float(hi)


def bootstrap_means(
    values: ArrayLike, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED
) -> NDArray[np.float64]:
    """The means of ``resamples`` resamples (with replacement, same size) of ``values``."""
    v = _values(values)
    if v.size == 0:
        raise ValueError("cannot bootstrap zero values")
    if resamples <= 0:
        raise ValueError(f"resamples must be positive, got {resamples}")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, v.size, size=(resamples, v.size))
    means: NDArray[np.float64] = v[idx].mean(axis=1)
    return means


def bootstrap_mean_interval(
    values: ArrayLike,
    confidence: float = CONFIDENCE,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> Interval:
    """The mean of ``values`` with its seeded percentile-bootstrap interval."""
    v = _values(values)
    _z(confidence)
    if v.size == 0:
        return Interval(math.nan, math.nan, math.nan, 0, "bootstrap", confidence)
    lo, hi = _percentile_interval(bootstrap_means(v, resamples, seed), confidence)
    return Interval(float(v.mean()), lo, hi, int(v.size), "bootstrap", confidence)


def paired_bootstrap_interval(
    a: ArrayLike,
    b: ArrayLike,
    confidence: float = CONFIDENCE,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> Interval:
    """The mean difference ``b - a`` of paired values (``a[i]``, ``b[i]`` on the same episode) with
    its percentile-bootstrap interval: episodes are resampled, each keeps both its values."""
    va, vb = _values(a, "a"), _values(b, "b")
    if va.shape != vb.shape:
        raise ValueError(f"paired values need equal lengths, got {va.size} and {vb.size}")
    d = vb - va
    iv = bootstrap_mean_interval(d, confidence, resamples, seed)
    return Interval(iv.estimate, iv.low, iv.high, iv.n, "paired bootstrap", confidence)


def rate_interval(values: ArrayLike, kind: Kind, confidence: float = CONFIDENCE) -> Interval:
    """The interval of a rate over episodes: Wilson for 0/1 proportions, bootstrap for means."""
    v = _values(values)
    if kind == "mean":
        return bootstrap_mean_interval(v, confidence)
    if not np.all((v == 0.0) | (v == 1.0)):
        raise ValueError("a proportion's values must be 0 or 1")
    return wilson_interval(int(v.sum()), int(v.size), confidence)


def mcnemar_exact(a_only: int, b_only: int) -> float:
    """Two-sided p-value of McNemar's exact test: ``a_only`` episodes succeeded in run A only,
    ``b_only`` in run B only; under "the runs are equally good" each discordant episode is a fair
    coin. ``min(1, 2 P(X <= min(a_only, b_only)))`` with X ~ Binomial(a_only + b_only, 1/2), exact in
    integers; 1 without discordant pairs."""
    if a_only < 0 or b_only < 0:
        raise ValueError(f"discordant counts must be non-negative, got {a_only}, {b_only}")
    n = a_only + b_only
    if n == 0:
        return 1.0
    k = min(a_only, b_only)
    tail = sum(math.comb(n, i) for i in range(k + 1))
    return min(1.0, 2.0 * float(tail / 2**n))


@dataclass(frozen=True)
class SuccessTable:
    """The 2x2 success table of two runs on the same episodes."""

    both: int
    a_only: int
    b_only: int
    neither: int

    @property
    def n(self) -> int:
        return self.both + self.a_only + self.b_only + self.neither

    @property
    def p_value(self) -> float:
        """McNemar's exact test (:func:`mcnemar_exact`)."""
        return mcnemar_exact(self.a_only, self.b_only)

    def to_json(self) -> dict[str, Any]:
        return {
            "both": self.both,
            "a_only": self.a_only,
            "b_only": self.b_only,
            "neither": self.neither,
            "mcnemar_p": self.p_value,
        }


def success_table(a: Sequence[float], b: Sequence[float]) -> SuccessTable:
    """The 2x2 table of paired 0/1 successes."""
    va, vb = _values(a, "a"), _values(b, "b")
    if va.shape != vb.shape:
        raise ValueError(f"paired values need equal lengths, got {va.size} and {vb.size}")
    if not np.all(np.isin(va, (0.0, 1.0)) & np.isin(vb, (0.0, 1.0))):
        raise ValueError("successes must be 0 or 1")
    sa, sb = va == 1.0, vb == 1.0
    return SuccessTable(
        both=int(np.sum(sa & sb)),
        a_only=int(np.sum(sa & ~sb)),
        b_only=int(np.sum(~sa & sb)),
        neither=int(np.sum(~sa & ~sb)),
    )


def rate_intervals(metrics: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per rate of :data:`METRICS` (summary keys): the interval over the episodes' metric dicts
    (``metrics`` of the episode records), as JSON."""
    return {
        m.key: rate_interval([float(x[m.record_key]) for x in metrics], m.kind).to_json() for m in METRICS
    }


def paired_difference(
    metric: Metric, a: Sequence[dict[str, Any]], b: Sequence[dict[str, Any]]
) -> dict[str, Any]:
    """One rate of two runs on the same episodes (``a[i]``, ``b[i]`` one episode's metric dicts):
    both runs' intervals, the difference B - A with its paired bootstrap interval and whether it is
    within noise (proportions, SR and OSR: McNemar's exact test does not reject at :data:`ALPHA`; the
    means: the difference's interval contains 0)."""
    va = [float(x[metric.record_key]) for x in a]
    vb = [float(x[metric.record_key]) for x in b]
    diff = paired_bootstrap_interval(va, vb)
    out: dict[str, Any] = {
        "a": rate_interval(va, metric.kind).to_json(),
        "b": rate_interval(vb, metric.kind).to_json(),
        "difference": diff.to_json(),
    }
    if metric.kind == "proportion":
        table = success_table(va, vb)
        out["mcnemar_p"] = table.p_value
        out["within_noise"] = bool(table.p_value >= ALPHA)
    else:
        out["within_noise"] = bool(diff.n == 0 or diff.contains(0.0))
    return out
