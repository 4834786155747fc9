"""VLN-CE metrics on hand-computed cases, and exact DTW against a plain dynamic programme."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from evals.datasets import Episode
from evals.metrics import (
    aggregate,
    append_jsonl,
    dedupe_consecutive,
    dtw,
    evaluate_episode,
    ndtw,
    path_length,
    read_jsonl,
)


def euclid(a: Sequence[float], b: Sequence[float]) -> float:
    return float(np.linalg.norm(np.subtract(a, b)))


def manhattan_xz(a: Sequence[float], b: Sequence[float]) -> float:
    return abs(a[0] - b[0]) + abs(a[2] - b[2])


def make_episode(
    goal: tuple[float, float, float], geodesic_m: float, ref: list[tuple[float, float, float]]
) -> Episode:
    return Episode.model_validate(
        {
            "episode_id": 5,
            "trajectory_id": 2,
            "scene_id": "house_000001",
            "start_position": (0.0, 0.0, 0.0),
            "start_rotation": (0.0, 0.0, 0.0, 1.0),
            "info": {"geodesic_distance": geodesic_m},
            "goals": [{"position": goal, "radius": 3.0}],
            "instruction": {"instruction_text": "go", "instruction_tokens": [2]},
            "reference_path": ref,
        },
        strict=False,
    )


def walk(waypoints: list[tuple[float, float, float]], step_m: float = 0.25) -> np.ndarray:
    """Positions along straight segments in FORWARD-sized steps (start included)."""
    out = [np.asarray(waypoints[0], dtype=float)]
    for a, b in itertools.pairwise(waypoints):
        a_, b_ = np.asarray(a, float), np.asarray(b, float)
        n = round(np.linalg.norm(b_ - a_) / step_m)
        out.extend(a_ + (b_ - a_) * k / n for k in range(1, n + 1))
    return np.array(out)


def test_straight_line_to_the_goal_is_perfect() -> None:
    ep = make_episode((0, 0, -5), 5.0, [(0, 0, 0), (0, 0, -5)])
    pos = walk([(0, 0, 0), (0, 0, -5)])
    pos = np.vstack([pos, pos[-1]])  # the STOP keeps the position
    actions = [1] * 20 + [0]
    m = evaluate_episode(ep, pos, actions, euclid)
    assert (m.success, m.oracle_success, m.spl, m.distance_to_goal) == (1.0, 1.0, 1.0, 0.0)
    assert m.path_length == pytest.approx(5.0)
    assert m.steps_taken == 21 and m.collisions == 0
    # the default reference is the reference path in 0.25 m steps: the walk itself
    assert m.ndtw == 1.0 and m.sdtw == 1.0
    # against the bare 2-point reference, points 0..10 warp to the start and 11..20 to the goal:
    # DTW = 0.25 * (0 + 1 + ... + 10) + 0.25 * (9 + 8 + ... + 0) = 0.25 * 100 = 25
    sparse = evaluate_episode(ep, pos, actions, euclid, reference=[(0, 0, 0), (0, 0, -5)])
    assert sparse.ndtw == pytest.approx(math.exp(-25.0 / (2 * 3.0)))
    assert sparse.sdtw == sparse.ndtw


def test_detour_lowers_spl_and_turns_do_not_count() -> None:
    ep = make_episode((0, 0, -4), 4.0, [(0, 0, 0), (0, 0, -4)])
    pos = walk([(0, 0, 0), (3, 0, 0), (3, 0, -4), (0, 0, -4)])  # 3 + 4 + 3 = 10 m
    pos = np.vstack([pos[:1], pos[:1], pos, pos[-1]])  # two turns in place first, STOP last
    actions = [2, 2] + [1] * 40 + [0]
    m = evaluate_episode(ep, pos, actions, euclid, collisions=[False, True] + [False] * 41)
    assert m.path_length == pytest.approx(10.0)
    assert m.spl == pytest.approx(0.4)
    assert m.success == 1.0 and m.collisions == 1 and m.steps_taken == 43


def test_success_radius_is_strict_and_stop_is_required() -> None:
    ep = make_episode((0, 0, -5), 5.0, [(0, 0, 0), (0, 0, -5)])
    for stop_z, success in ((-2.1, 1.0), (-2.0, 0.0)):  # 2.9 m from the goal succeeds, 3.0 m fails
        pos = np.array([(0, 0, 0), (0, 0, stop_z), (0, 0, stop_z)])
        m = evaluate_episode(ep, pos, [1, 0], euclid)
        assert m.success == success and m.oracle_success == success
        assert m.spl == pytest.approx(success * 5.0 / 5.0)
    at_goal = np.array([(0, 0, 0), (0, 0, -5)])
    m = evaluate_episode(ep, at_goal, [1], euclid)  # out of actions without STOP
    assert (m.success, m.oracle_success, m.spl, m.sdtw) == (0.0, 1.0, 0.0, 0.0)


def test_oracle_success_and_error_use_the_geodesic_callable() -> None:
    ep = make_episode((4, 0, -4), 8.0, [(0, 0, 0), (4, 0, -4)])
    # geodesic = Manhattan distance in x-z (as if walls forced axis-aligned paths). The walk passes
    # (3, 0, -4), 1 m from the goal, then stops at (0, 0, -4), 4 m away: OSR but not SR.
    pos = np.array([(0, 0, 0), (3, 0, -4), (0, 0, -4), (0, 0, -4)])
    m = evaluate_episode(ep, pos, [1, 1, 0], manhattan_xz)
    assert (m.success, m.oracle_success, m.distance_to_goal) == (0.0, 1.0, 4.0)
    # a point 2.5 m away in a straight line but 3.5 m around the wall is not within 3 m
    pos2 = np.array([(0, 0, 0), (2.5, 0, -3.0), (2.5, 0, -3.0)])
    m2 = evaluate_episode(ep, pos2, [1, 0], manhattan_xz)
    assert euclid((2.5, 0, -3.0), (4, 0, -4)) < 3.0 and m2.distance_to_goal == pytest.approx(2.5)
    assert m2.success == 1.0
    pos3 = np.array([(0, 0, 0), (1.5, 0, -3.0), (1.5, 0, -3.0)])
    m3 = evaluate_episode(ep, pos3, [1, 0], manhattan_xz)
    assert euclid((1.5, 0, -3.0), (4, 0, -4)) < 3.0 and m3.distance_to_goal == pytest.approx(3.5)
    assert m3.success == 0.0 and m3.oracle_success == 0.0


def test_dtw_by_hand() -> None:
    # cost [[0, 2], [1, 1], [2, 0]] -> D [[0, 2], [1, 1], [3, 1]]
    assert dtw([(0, 0, 0), (1, 0, 0), (2, 0, 0)], [(0, 0, 0), (2, 0, 0)]) == pytest.approx(1.0)
    assert dtw([(0, 0, 0)], [(1, 0, 0), (2, 0, 0)]) == pytest.approx(3.0)
    # cost [[1, 3], [1, 1]] (3-4-5 diagonals are not needed): D [[1, 4], [2, 2]]
    assert dtw([(0, 0, 0), (0, 0, 2)], [(1, 0, 0), (1, 0, 2)]) == pytest.approx(2.0)
    # a detour the warp cannot skip: Q = 0,5,0 vs R = 0,0 -> D[2,1] = 0 + min(5, 5, 5) = 5
    assert dtw([(0, 0, 0), (5, 0, 0), (0, 0, 0)], [(0, 0, 0), (0, 0, 0)]) == pytest.approx(5.0)
    assert ndtw([(0, 0, 0), (1, 0, 0), (2, 0, 0)], [(0, 0, 0), (2, 0, 0)], 3.0) == pytest.approx(
        math.exp(-1.0 / 6.0)
    )


def naive_dtw(q: np.ndarray, r: np.ndarray) -> float:
    d = np.full((len(q) + 1, len(r) + 1), np.inf)
    d[0, 0] = 0.0
    for i in range(1, len(q) + 1):
        for j in range(1, len(r) + 1):
            c = float(np.linalg.norm(q[i - 1] - r[j - 1]))
            d[i, j] = c + min(d[i - 1, j], d[i, j - 1], d[i - 1, j - 1])
    return float(d[-1, -1])


coords = st.floats(-20, 20, allow_nan=False, allow_infinity=False)
seqs = st.lists(st.tuples(coords, st.just(0.0), coords), min_size=1, max_size=12)


@settings(max_examples=150, deadline=None)
@given(seqs, seqs)
def test_dtw_matches_plain_dynamic_programme(
    q: list[tuple[float, float, float]], r: list[tuple[float, float, float]]
) -> None:
    qa, ra = np.array(q), np.array(r)
    expected = naive_dtw(qa, ra)
    assert dtw(qa, ra) == pytest.approx(expected, rel=1e-9, abs=1e-9)
    assert dtw(ra, qa) == pytest.approx(expected, rel=1e-9, abs=1e-9)
    assert dtw(qa, qa) == pytest.approx(0.0, abs=1e-9)
    assert 0.0 < ndtw(qa, ra, 3.0) <= 1.0


def test_dedupe_and_path_length() -> None:
    pts = [(0, 0, 0), (0, 0, 0), (1, 0, 0), (1, 0, 0), (1, 0, 1)]
    assert dedupe_consecutive(pts).tolist() == [[0, 0, 0], [1, 0, 0], [1, 0, 1]]
    assert path_length(pts) == pytest.approx(2.0)


def test_jsonl_round_trip_and_means(tmp_path: Path) -> None:
    ep = make_episode((0, 0, -5), 5.0, [(0, 0, 0), (0, 0, -5)])
    good = evaluate_episode(ep, [(0, 0, 0), (0, 0, -5), (0, 0, -5)], [1, 0], euclid)
    bad = evaluate_episode(ep, [(0, 0, 0), (0, 0, 5), (0, 0, 5)], [1, 0], euclid)
    out = tmp_path / "m" / "episodes.jsonl"
    append_jsonl(out, good)
    append_jsonl(out, bad)
    back = read_jsonl(out)
    assert back == [good, bad]
    agg = aggregate(back)
    assert agg["episodes"] == 2 and agg["success"] == 0.5 and agg["spl"] == 0.5
    assert agg["distance_to_goal"] == pytest.approx(5.0) and agg["path_length"] == pytest.approx(5.0)
    with out.open("a") as fh:
        fh.write('{"episode_id": 1}\n')
    with pytest.raises(ValueError, match="line 3"):
        read_jsonl(out)


def test_bad_input_is_named() -> None:
    ep = make_episode((0, 0, -5), 5.0, [(0, 0, 0), (0, 0, -5)])
    with pytest.raises(ValueError, match="one more row than actions"):
        evaluate_episode(ep, [(0, 0, 0)], [1, 0], euclid)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        evaluate_episode(ep, [(0, 0)], [], euclid)
    with pytest.raises(ValueError, match="one flag per action"):
        evaluate_episode(ep, [(0, 0, 0), (0, 0, 0)], [0], euclid, collisions=[True, False])
    with pytest.raises(ValueError, match="no episode records"):
        aggregate([])
