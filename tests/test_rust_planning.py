"""Bindings of rust_tools' planning: Fast Marching distance, safe region, SLIC, local planner."""

from __future__ import annotations

import numpy as np
import pytest
import skfmm

import rust_tools


def _room_with_pillars(n: int = 96, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    trav = np.ones((n, n), dtype=bool)
    for _ in range(12):
        r, c = rng.integers(0, n - 10, size=2)
        trav[r : r + rng.integers(2, 10), c : c + rng.integers(2, 10)] = False
    src = np.zeros_like(trav)
    trav[n // 2 - 2 : n // 2 + 3, n // 2 - 2 : n // 2 + 3] = True
    src[n // 2, n // 2] = True
    return trav, src


def test_fmm_matches_scikit_fmm_within_one_cell() -> None:
    trav, src = _room_with_pillars()
    ours = rust_tools.fmm_distance(trav, src, 0.05)
    assert ours.dtype == np.float32 and ours.shape == trav.shape
    ref = skfmm.distance(np.ma.MaskedArray(np.where(src, 0.0, 1.0), ~trav), dx=0.05)
    ref_filled = np.ma.filled(ref.astype(np.float64), np.inf)
    assert np.array_equal(np.isfinite(ours), np.isfinite(ref_filled))
    both = np.isfinite(ours)
    assert np.max(np.abs(ours[both] - ref_filled[both])) < 0.05
    assert np.all(np.isinf(ours[~trav]))


def test_fmm_free_space_is_euclidean_and_exact_on_axes() -> None:
    n = 81
    trav = np.ones((n, n), dtype=bool)
    src = np.zeros_like(trav)
    src[40, 40] = True
    d = rust_tools.fmm_distance(trav, src, 0.1)
    rr, cc = np.mgrid[0:n, 0:n]
    euclid = 0.1 * np.hypot(rr - 40, cc - 40)
    assert np.max(np.abs(d - euclid)) < 0.1
    np.testing.assert_allclose(d[40, :], euclid[40, :], atol=0.035)


def test_fmm_wall_with_gap_is_a_detour() -> None:
    trav = np.ones((60, 60), dtype=bool)
    trav[30, :50] = False
    src = np.zeros_like(trav)
    src[10, 5] = True
    d = rust_tools.fmm_distance(trav, src, 1.0)
    detour = np.hypot(30 - 10, 49.5 - 5) + np.hypot(50 - 30, 49.5 - 5)
    assert d[50, 5] >= detour - 1.0
    assert np.isinf(d[30, 10])


def test_fmm_early_exit_and_cutoff() -> None:
    trav = np.ones((50, 50), dtype=bool)
    src = np.zeros_like(trav)
    src[0, 0] = True
    full = rust_tools.fmm_distance(trav, src)
    early = rust_tools.fmm_distance(trav, src, stop_at=(10, 12))
    assert early[10, 12] == pytest.approx(full[10, 12])
    assert np.isinf(early[49, 49])
    fin = np.isfinite(early)
    np.testing.assert_allclose(early[fin], full[fin])
    cut = rust_tools.fmm_distance(trav, src, max_distance_m=1.0)
    assert np.array_equal(np.isfinite(cut), full <= 1.0)


def test_fmm_non_contiguous_views_and_order_one() -> None:
    trav, src = _room_with_pillars(64, seed=2)
    a = rust_tools.fmm_distance(np.asfortranarray(trav), src[:, :], order=1)
    b = rust_tools.fmm_distance(trav.copy(), src.copy(), order=1)
    np.testing.assert_array_equal(a, b)
    big_t = np.repeat(trav, 2, axis=1)[:, ::2]
    np.testing.assert_array_equal(rust_tools.fmm_distance(big_t, src, order=1), b)


@pytest.mark.parametrize(
    ("trav", "src", "kwargs", "error"),
    [
        (np.ones((4, 4), bool), np.ones((4, 5), bool), {}, rust_tools.ShapeError),
        (np.ones((4, 4), np.uint8), np.ones((4, 4), bool), {}, rust_tools.ShapeError),
        (np.ones((4,), bool), np.ones((4,), bool), {}, rust_tools.ShapeError),
        (np.ones((0, 4), bool), np.ones((0, 4), bool), {}, rust_tools.ShapeError),
        (
            np.ones((4, 4), bool),
            np.ones((4, 4), bool),
            {"resolution_m": float("nan")},
            rust_tools.InvalidValueError,
        ),
        (np.ones((4, 4), bool), np.ones((4, 4), bool), {"resolution_m": -1.0}, rust_tools.InvalidValueError),
        (np.ones((4, 4), bool), np.ones((4, 4), bool), {"order": 3}, rust_tools.InvalidValueError),
        (np.ones((4, 4), bool), np.ones((4, 4), bool), {"stop_at": (4, 0)}, rust_tools.InvalidValueError),
    ],
)
def test_fmm_bad_inputs(trav: np.ndarray, src: np.ndarray, kwargs: dict[str, object], error: type) -> None:
    with pytest.raises(error):
        rust_tools.fmm_distance(trav, src, **kwargs)  # type: ignore[arg-type]
