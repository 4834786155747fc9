"""``evals.stats``: Wilson intervals and McNemar p-values equal scipy's; the bootstrap intervals are
reproducible, paired, and equal hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import binomtest

from evals import stats


@pytest.mark.parametrize("n", [1, 2, 5, 30, 200, 550])
def test_wilson_interval_equals_scipy(n: int) -> None:
    for k in sorted({0, 1, n // 3, n // 2, n - 1, n}):
        ref = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        iv = stats.wilson_interval(k, n)
        assert iv.estimate == k / n and iv.n == n and iv.method == "wilson"
        assert iv.low == pytest.approx(ref.low, abs=1e-12), (k, n)
        assert iv.high == pytest.approx(ref.high, abs=1e-12), (k, n)
    # another confidence level is not silently the 95 % one
    ref90 = binomtest(8, 30).proportion_ci(confidence_level=0.90, method="wilson")
    iv90 = stats.wilson_interval(8, 30, confidence=0.90)
    assert (iv90.low, iv90.high) == pytest.approx((ref90.low, ref90.high), abs=1e-12)


def test_wilson_interval_of_the_issues_example() -> None:
    # SR 26.7 % on 30 episodes: "roughly 14-44 %"
    iv = stats.wilson_interval(8, 30)
    assert (round(100 * iv.low, 1), round(100 * iv.high, 1)) == (14.2, 44.4)
    empty = stats.wilson_interval(0, 0)
    assert empty.n == 0 and math.isnan(empty.low) and math.isnan(empty.high)
    with pytest.raises(ValueError):
        stats.wilson_interval(4, 3)


@pytest.mark.parametrize("a_only", range(0, 13))
def test_mcnemar_exact_equals_scipy_on_the_discordant_pairs(a_only: int) -> None:
    for b_only in range(0, 13):
        if a_only + b_only == 0:
            assert stats.mcnemar_exact(0, 0) == 1.0
            continue
        ref = binomtest(a_only, a_only + b_only, 0.5, alternative="two-sided").pvalue
        assert stats.mcnemar_exact(a_only, b_only) == pytest.approx(ref, rel=1e-12, abs=1e-15)


def test_mcnemar_of_the_issues_example_and_large_counts() -> None:
    # the same SR twice, 7 episodes only under one run, 7 only under the other: no evidence at all
    assert stats.mcnemar_exact(7, 7) == 1.0
    assert stats.mcnemar_exact(0, 6) == pytest.approx(2 / 64)
    ref = binomtest(180, 180 + 240, 0.5).pvalue
    assert stats.mcnemar_exact(180, 240) == pytest.approx(ref, rel=1e-9)


def test_success_table_counts_the_four_cells() -> None:
    a = [1, 1, 0, 0, 1, 0, 0]
    b = [1, 0, 1, 1, 1, 0, 1]
    t = stats.success_table(a, b)
    assert (t.both, t.a_only, t.b_only, t.neither, t.n) == (2, 1, 3, 1, 7)
    assert t.p_value == pytest.approx(binomtest(1, 4, 0.5).pvalue)
    with pytest.raises(ValueError):
        stats.success_table([1, 0], [1])
    with pytest.raises(ValueError):
        stats.success_table([0.5], [1])


def test_paired_bootstrap_equals_the_hand_computed_distribution() -> None:
    # per-episode differences b - a = [1, 1, 0, 0]: a resample's mean is K / 4 with K ~ Binomial(4, 1/2),
    # P(0, 1/4, 1/2, 3/4, 1) = (1, 4, 6, 4, 1) / 16. The 10 % quantile falls in the mass at 1/4
    # (P(<= 0) = 0.0625 < 0.1 < 0.3125 = P(<= 1/4)), the 90 % quantile in the mass at 3/4.
    a = [0.0, 0.0, 1.0, 1.0]
    b = [1.0, 1.0, 1.0, 1.0]
    iv = stats.paired_bootstrap_interval(a, b, confidence=0.80)
    assert iv.estimate == 0.5 and iv.n == 4 and iv.method == "paired bootstrap"
    assert (iv.low, iv.high) == (0.25, 0.75)
    # at 95 % the 2.5 % and 97.5 % quantiles are in the masses at 0 and 1 (P(0) = P(1) = 0.0625)
    iv95 = stats.paired_bootstrap_interval(a, b)
    assert (iv95.low, iv95.high) == (0.0, 1.0)
    # the resampled means have the hand-computed law: mean 1/2, sd sqrt(1/4 / 4) = 1/4
    means = stats.bootstrap_means([1.0, 1.0, 0.0, 0.0])
    assert float(means.mean()) == pytest.approx(0.5, abs=0.01)
    assert float(means.std()) == pytest.approx(0.25, abs=0.01)
    shares = [float(np.mean(means == k / 4)) for k in range(5)]
    assert shares == pytest.approx([1 / 16, 4 / 16, 6 / 16, 4 / 16, 1 / 16], abs=0.015)


def test_paired_bootstrap_keeps_the_pairs_together() -> None:
    # B is A plus 0.2 on every episode: the paired difference has no spread, whatever A's spread is;
    # an unpaired resampling of the two runs would give an interval about 0.9 wide
    a = [0.1, 0.9, 0.5, 0.3, 0.7, 0.0, 0.8]
    b = [x + 0.2 for x in a]
    iv = stats.paired_bootstrap_interval(a, b)
    assert iv.estimate == pytest.approx(0.2)
    assert (iv.low, iv.high) == pytest.approx((0.2, 0.2))
    unpaired = stats.bootstrap_mean_interval(b).high - stats.bootstrap_mean_interval(a).low
    assert unpaired > 0.4
    with pytest.raises(ValueError):
        stats.paired_bootstrap_interval([1.0, 2.0], [1.0])


def test_bootstrap_is_seeded_and_covers_the_mean() -> None:
    rng = np.random.default_rng(3)
    v = rng.exponential(4.0, size=30)
    first, again = stats.bootstrap_mean_interval(v), stats.bootstrap_mean_interval(v)
    assert first == again  # the same records give the same interval
    other = stats.bootstrap_mean_interval(v, seed=1)
    assert (other.low, other.high) != (first.low, first.high)
    assert first.low < float(v.mean()) < first.high
    # the width is about that of the normal interval 2 * 1.96 * sd / sqrt(n)
    normal = 2 * 1.96 * float(v.std()) / math.sqrt(v.size)
    assert first.high - first.low == pytest.approx(normal, rel=0.15)
    one = stats.bootstrap_mean_interval([2.5])
    assert (one.estimate, one.low, one.high) == (2.5, 2.5, 2.5)
    assert math.isnan(stats.bootstrap_mean_interval([]).low)


def test_rate_intervals_use_wilson_for_proportions_and_bootstrap_for_means() -> None:
    metrics = [
        {"success": s, "oracle_success": o, "spl": p, "ndtw": d, "sdtw": s * d, "distance_to_goal": ne}
        for s, o, p, d, ne in [
            (1.0, 1.0, 0.8, 0.7, 1.2),
            (0.0, 1.0, 0.0, 0.4, 5.0),
            (0.0, 0.0, 0.0, 0.2, 9.0),
        ]
    ]
    ci = stats.rate_intervals(metrics)
    assert set(ci) == {"sr", "osr", "spl", "ndtw", "sdtw", "ne_m"}
    assert ci["sr"]["method"] == "wilson" and ci["spl"]["method"] == "bootstrap"
    ref = binomtest(2, 3).proportion_ci(method="wilson")
    assert (ci["osr"]["low"], ci["osr"]["high"]) == pytest.approx((ref.low, ref.high))
    assert all(v["episodes"] == 3 for v in ci.values())
    assert ci["ne_m"]["estimate"] == pytest.approx((1.2 + 5.0 + 9.0) / 3)
    with pytest.raises(ValueError, match="0 or 1"):
        stats.rate_interval([0.5, 1.0], "proportion")
