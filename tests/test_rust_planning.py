"""Bindings of rust_tools' planning: Fast Marching distance, safe region, SLIC, local planner."""

from __future__ import annotations

import numpy as np
import pytest
import skfmm

import rust_tools
from graph.config import MappingConfig

MAP = MappingConfig().map_params()
SAFE = {"d_safe_m": 0.25, "resolution_m": 0.05, "snap_radius_m": 0.5}

PLAN = MappingConfig().plan_params()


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
    full = rust_tools.fmm_distance(trav, src, 0.05)
    early = rust_tools.fmm_distance(trav, src, 0.05, stop_at=(10, 12))
    assert early[10, 12] == pytest.approx(full[10, 12])
    assert np.isinf(early[49, 49])
    fin = np.isfinite(early)
    np.testing.assert_allclose(early[fin], full[fin])
    cut = rust_tools.fmm_distance(trav, src, 0.05, max_distance_m=1.0)
    assert np.array_equal(np.isfinite(cut), full <= 1.0)


def test_fmm_non_contiguous_views_and_order_one() -> None:
    trav, src = _room_with_pillars(64, seed=2)
    a = rust_tools.fmm_distance(np.asfortranarray(trav), src[:, :], 0.05, order=1)
    b = rust_tools.fmm_distance(trav.copy(), src.copy(), 0.05, order=1)
    np.testing.assert_array_equal(a, b)
    big_t = np.repeat(trav, 2, axis=1)[:, ::2]
    np.testing.assert_array_equal(rust_tools.fmm_distance(big_t, src, 0.05, order=1), b)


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
        rust_tools.fmm_distance(trav, src, **{"resolution_m": 0.05, **kwargs})  # type: ignore[arg-type]


def _corridor_map() -> tuple[np.ndarray, np.ndarray]:
    occ = np.zeros((80, 80), dtype=bool)
    occ[40, :60] = True  # a wall with a gap at columns >= 60
    occ[:, 0] = occ[:, -1] = occ[0, :] = occ[-1, :] = True
    nav = ~occ
    return nav, occ


def test_safe_region_clearance_matches_scipy_edt() -> None:
    from scipy import ndimage

    nav, occ = _corridor_map()
    region, seed = rust_tools.safe_region(
        nav, occ, (20, 20), d_safe_m=0.25, resolution_m=0.05, snap_radius_m=0.5
    )
    assert seed == (20, 20) and region.dtype == np.bool_
    clearance = ndimage.distance_transform_edt(~occ)
    assert np.all(clearance[region] > 5.0)
    # everything with clearance > 5 cells on the agent's side of the wall (4-connected) is in
    labels, _ = ndimage.label(nav & (clearance > 5.0))
    assert np.array_equal(region, labels == labels[20, 20])
    # both sides are connected through the gap
    assert region[60, 20]
    known = np.ones_like(nav)
    known[10:15, 10:15] = False
    front = rust_tools.frontiers(region, known)
    assert front.any() and np.all(region[front])
    assert np.all(~front[20:30, 20:30])


def test_semantic_slic_components_are_connected_and_inside() -> None:
    from scipy import ndimage

    nav, occ = _corridor_map()
    region, _ = rust_tools.safe_region(nav, occ, (20, 20), **SAFE)
    value = np.zeros(nav.shape, np.float32)
    value[50:, :] = 0.9
    feats = np.zeros((80, 80, 2), np.float32)
    feats[..., 0] = 1.0
    params = PLAN.replace(slic_step_cells=12, a_min_cells=20)
    labels, cands = rust_tools.semantic_slic(region, value, params, feats)
    assert labels.dtype == np.int32 and cands
    for i, (cell, score, area) in enumerate(cands):
        comp = labels == i
        assert comp.sum() == area >= 20
        assert np.all(region[comp]) and comp[cell]
        _, n = ndimage.label(comp, structure=np.ones((3, 3)))
        assert n == 1
        assert score == pytest.approx(float(value[comp].mean()), abs=1e-5)
    best = max(cands, key=lambda c: c[1])
    assert best[0][0] >= 50


def test_select_goal_and_action() -> None:
    cands = [((2.0, 0.0), 0.5), ((0.0, 3.0), 0.9)]
    s = rust_tools.select_waypoint(cands, (0.0, 0.0), PLAN)
    assert s.index == 1 and s.reason == "best"
    kept = rust_tools.select_waypoint(cands, (0.0, 0.0), PLAN, previous=((2.0, 0.0), 0.88, True, False))
    assert kept.reason == "kept_previous"
    loop = rust_tools.select_waypoint(cands, (0.0, 0.0), PLAN, history=[((0.1, 0.0), (0.0, 3.1))])
    assert loop.index == 0 and loop.suppressed == 1
    # yaw 0 faces -z; positive heading error turns left (towards -x)
    assert rust_tools.discrete_action((0.0, 0.0), 0.0, (0.0, -1.0), 15.0)[0] == "FORWARD"
    assert rust_tools.discrete_action((0.0, 0.0), 0.0, (-1.0, 0.0), 15.0)[0] == "TURN_LEFT"
    assert rust_tools.discrete_action((0.0, 0.0), 0.0, (1.0, -0.2), 15.0)[0] == "TURN_RIGHT"
    trav = np.ones((30, 30), bool)
    src = np.zeros_like(trav)
    src[0, 0] = True
    d = rust_tools.fmm_distance(trav, src, 0.05)
    goal = rust_tools.short_term_goal(d, (20, 20), 5.0)
    assert goal is not None and d[goal[0]] < d[20, 20] and goal[1] >= 5.0


def test_plan_step_on_a_map() -> None:
    m = rust_tools.GlobalMap(MAP)
    xs, zs = np.meshgrid(np.arange(-3, 3, 0.04), np.arange(-3, 3, 0.04))
    wall = (np.abs(zs) < 0.05) & (xs < 1.5)
    pts = np.stack([xs, np.where(wall, 0.8, 0.0), zs], -1).reshape(-1, 3).astype(np.float32)
    vals = np.where(pts[:, 2] < -1.0, 0.9, 0.1).astype(np.float32)
    m.integrate(pts, np.ones(len(pts), np.float32), 0.0, values=vals)
    win = m.local_window((-1.0, 1.5), 200)
    params = MappingConfig().plan_params()
    out = rust_tools.plan_step(win, (-1.0, 1.5), 0.0, params)
    assert out.action in {"FORWARD", "TURN_LEFT", "TURN_RIGHT"}
    wp = out.selection.xz
    assert wp is not None and wp[1] < -1.0
    assert out.distance_m is not None and out.distance_m.dtype == np.float32 and out.fmm_settled > 0
    assert out.distance_m.shape == (200, 200) and out.labels is not None and out.region is not None
    assert int(out.region.sum()) == out.region_area and out.region[out.region_seed or (0, 0)]
    assert set(out.stage_ms) == {"region", "slic", "select", "fmm", "goal"}
    assert out.selection.xz == wp and len(out.candidates) == int(out.labels.max()) + 1
    again = rust_tools.plan_step(win, (-1.0, 1.5), 0.0, params, previous=(wp, False))
    assert again.selection.reason == "kept_previous"
    with pytest.raises(rust_tools.InvalidValueError):
        rust_tools.plan_step(win, (50.0, 50.0), 0.0, params)


def test_planner_bad_inputs() -> None:
    nav, occ = _corridor_map()
    with pytest.raises(rust_tools.ShapeError):
        rust_tools.safe_region(nav, occ[:10], (1, 1), **SAFE)
    with pytest.raises(rust_tools.ShapeError):
        rust_tools.safe_region(nav.astype(np.uint8), occ, (1, 1), **SAFE)
    with pytest.raises(rust_tools.InvalidValueError):
        rust_tools.safe_region(nav, occ, (100, 1), **SAFE)
    with pytest.raises(rust_tools.ShapeError):
        rust_tools.semantic_slic(nav, np.zeros((80, 80), np.float64), PLAN)
    with pytest.raises(rust_tools.InvalidValueError):
        rust_tools.semantic_slic(nav, np.full((80, 80), np.nan, np.float32), PLAN)
    with pytest.raises(rust_tools.InvalidValueError):
        rust_tools.discrete_action((0.0, float("nan")), 0.0, (1.0, 1.0), 15.0)
    with pytest.raises(rust_tools.InvalidValueError):
        rust_tools.select_waypoint([((float("inf"), 0.0), 1.0)], (0.0, 0.0), PLAN)
    with pytest.raises(rust_tools.InvalidValueError):
        rust_tools.short_term_goal(np.zeros((4, 4), np.float32), (9, 9), 3.0)


def test_bench_tools_cases_report_side_by_side() -> None:
    from evals.commands.bench import run_tool_cases

    results, skipped = run_tool_cases(["fmm", "step"], seed=0, repeats=1)
    assert not skipped
    for case in ("fmm", "step"):
        for key in ("ours_ms", "ref_ms", "ratio"):
            assert results[f"{case}.{key}"] > 0.0
    assert results["fmm.max_abs_diff_m"] < 0.05 and results["fmm.same_reach"] == 1.0
    # the safe region has the same definition in both: exact EDT + 4-connected component
    assert results["step.region_iou"] == 1.0 and results["step.region_cells"] > 1000
    assert results["step.fmm_settled"] > 0
    # the frame fused on its pixel grid, without and with free-space rays (the rays add work)
    assert results["step.ours_integrate_pixels_ms"] > 0.0
    assert results["step.ours_integrate_rays_ms"] > 0.0


def test_bench_cli_json(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from evals.cli import main

    assert main(["bench", "tools", "--cases", "fmm", "--repeats", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"fmm.ours_ms", "fmm.ref_ms", "fmm.ratio", "fmm.max_abs_diff_m"} <= set(out)


def test_plan_params_carry_every_mapping_setting() -> None:
    """``MappingConfig.plan_params()`` copies each planning setting of the section (non-default
    values, so a setting left at a default would show), is cached per configuration, and
    ``replace`` changes exactly the settings it names."""
    names = {"horizon_m": "planning_horizon_m", "window_cells": "local_window_cells"}
    fields = [n for n in dir(rust_tools.PlanParams) if not n.startswith("_") and n != "replace"]
    assert len(fields) == 14
    cfg = MappingConfig().model_copy(
        update={names.get(f, f): getattr(MappingConfig(), names.get(f, f)) + 3 for f in fields}
    )
    p = cfg.plan_params()
    for f in fields:
        assert getattr(p, f) == getattr(cfg, names.get(f, f)), f
    assert cfg.plan_params() is p and MappingConfig().plan_params() != p
    q = p.replace(d_safe_m=0.1)
    assert q.d_safe_m == 0.1 and q.replace(d_safe_m=p.d_safe_m) == p
    assert all(getattr(q, f) == getattr(p, f) for f in fields if f != "d_safe_m")
    with pytest.raises(AttributeError):
        p.d_safe_m = 1.0  # type: ignore[misc]


def test_plan_params_reach_the_planner() -> None:
    """A wider safety margin shrinks the region: ``plan_step`` and ``GlobalMap.plan`` use the
    parameters they are given, and agree on the same map."""
    m = rust_tools.GlobalMap(MAP)
    xs, zs = np.meshgrid(np.arange(-3, 3, 0.04), np.arange(-3, 3, 0.04))
    wall = (np.abs(zs) < 0.05) & (xs < 1.5)
    pts = np.stack([xs, np.where(wall, 0.8, 0.0), zs], -1).reshape(-1, 3).astype(np.float32)
    m.integrate(pts, np.ones(len(pts), np.float32), 0.0)
    base = MappingConfig().plan_params().replace(window_cells=200)
    areas = []
    for d_safe_m in (0.1, 0.5):
        p = base.replace(d_safe_m=d_safe_m)
        on_map = m.plan((-1.0, 1.5), 0.0, p)
        on_window = rust_tools.plan_step(m.local_window((-1.0, 1.5), 200), (-1.0, 1.5), 0.0, p)
        assert on_map.region_area == on_window.region_area
        assert on_map.selection.xz == on_window.selection.xz
        assert on_map.region is None and on_map.labels is None and on_map.distance_m is None
        areas.append(on_map.region_area)
    assert areas[0] > areas[1] > 0
