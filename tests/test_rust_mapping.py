"""Bindings of rust_tools' Global Top-Down Map: fusion, windows, motion marks, snapshots, bad input."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

import rust_tools
from graph.config import MappingConfig

MAP = MappingConfig().map_params()


def _frame(rng: np.random.Generator, n: int = 2000) -> tuple[np.ndarray, np.ndarray]:
    pts = rng.uniform(-3.0, 3.0, size=(n, 3)).astype(np.float32)
    pts[: n // 2, 1] = 0.0  # floor
    pts[n // 2 :, 1] = rng.uniform(0.3, 1.2, size=n - n // 2)  # obstacles
    pts[n // 2 :, 0] = rng.uniform(1.0, 1.1, size=n - n // 2)  # a wall at x in [1.0, 1.1]
    return pts, rng.uniform(0.2, 1.0, size=n).astype(np.float32)


def test_integrate_and_window_layers() -> None:
    m = rust_tools.GlobalMap(MAP.replace(feature_dim=4, tile_size=32))
    rng = np.random.default_rng(0)
    pts, conf = _frame(rng)
    feats = rng.normal(size=(len(pts), 4)).astype(np.float32)
    vals = np.where(pts[:, 2] < 0.0, 0.9, 0.1).astype(np.float32)
    stats = m.integrate(pts, conf, 0.0, values=vals, features=feats)
    assert stats.points_ground == 1000 and stats.points_obstacle == 1000
    assert m.tile_count > 0
    bounds = m.bounds
    assert bounds is not None and bounds[0] <= -3.0 and bounds[1] <= -3.0
    assert bounds[2] >= 3.0 and bounds[3] >= 3.0
    w = m.local_window((0.0, 0.0), 160, with_features=True)
    assert w.size == 160 and w.origin_cell == (-80, -80)
    nav, occ, known = w.navigable, w.occupied, w.known
    assert nav.shape == (160, 160) and nav.dtype == np.bool_
    assert not np.any(nav & occ)
    # the wall column is occupied, cells never observed are unknown
    row, col = w.world_to_window(1.05, 0.5) or (0, 0)
    assert occ[row, col]
    far = w.world_to_window(-3.9, -3.9) or (0, 0)
    assert not known[far]
    feats_w = w.features
    assert feats_w is not None and feats_w.shape == (160, 160, 4)
    norms = np.linalg.norm(feats_w[known], axis=-1)
    assert np.allclose(norms[norms > 0], 1.0, atol=1e-5)
    # value fusion: cells at z < 0 carry the high value
    val = w.value
    r_neg, c_neg = w.world_to_window(-1.0, -1.5) or (0, 0)
    r_pos, c_pos = w.world_to_window(-1.0, 1.5) or (0, 0)
    if known[r_neg, c_neg] and known[r_pos, c_pos]:
        assert val[r_neg, c_neg] > val[r_pos, c_pos]
    assert w.window_to_world(80, 80) == (0.0, 0.0)
    assert m.world_to_cell(0.26, -0.51) == (-10, 5)
    assert m.cell_to_world(-10, 5) == pytest.approx((0.25, -0.5))


def test_float64_points_equal_float32_points() -> None:
    rng = np.random.default_rng(1)
    pts, conf = _frame(rng, 500)
    a, b = rust_tools.GlobalMap(MAP), rust_tools.GlobalMap(MAP)
    a.integrate(pts, conf, 0.0)
    b.integrate(pts.astype(np.float64), conf.astype(np.float64), 0.0)
    assert [t[1] for t in a.snapshot_all()] == [t[1] for t in b.snapshot_all()]


def test_blocked_motion_and_attenuation() -> None:
    m = rust_tools.GlobalMap(MAP)
    floor = np.array(
        [[x, 0.0, z] for x in np.arange(-1, 1, 0.05) for z in np.arange(-1, 1, 0.05)], np.float32
    )
    m.integrate(floor, np.ones(len(floor), np.float32), 0.0, values=np.full(len(floor), 0.8, np.float32))
    assert (
        m.mark_blocked_motion((0.0, 0.0), 0.0, near_m=0.1, far_m=0.35, half_width_m=0.1, logodds=2.0) > 0
    )  # yaw 0 faces -z
    w = m.local_window((0.0, 0.0), 40)
    ahead = w.world_to_window(0.0, -0.2) or (0, 0)
    behind = w.world_to_window(0.0, 0.2) or (0, 0)
    assert w.occupied[ahead] and not w.navigable[ahead]
    assert w.navigable[behind]
    before = w.value[behind]
    m.attenuate_semantics(0.5)
    after = m.local_window((0.0, 0.0), 40)
    assert after.value[behind] == pytest.approx(0.5 * before)
    assert after.traversability[behind] == w.traversability[behind]


def test_snapshot_restore_roundtrip_and_corruption() -> None:
    rng = np.random.default_rng(2)
    m = rust_tools.GlobalMap(MAP.replace(feature_dim=3, tile_size=16))
    for _ in range(3):
        pts, conf = _frame(rng, 800)
        m.integrate(pts, conf, 0.0, features=rng.normal(size=(800, 3)).astype(np.float32))
    first = m.snapshot_changed()
    assert len(first) == m.tile_count and m.snapshot_changed() == []
    m.integrate(np.array([[0.0, 0.0, 0.0]], np.float32), np.ones(1, np.float32), 0.0)
    second = m.snapshot_changed()
    assert [k for k, _, _ in second] == [(0, 0)]
    latest = {k: (h, b) for k, h, b in first + second}
    fresh = rust_tools.GlobalMap(MAP.replace(feature_dim=3, tile_size=16))
    fresh.restore([(k, h, b) for k, (h, b) in latest.items()])
    assert fresh.snapshot_all() == m.snapshot_all()
    key, digest, data = m.snapshot_all()[0]
    corrupt = bytearray(data)
    corrupt[40] ^= 0xFF
    with pytest.raises(rust_tools.SnapshotError):
        fresh.restore([(key, digest, bytes(corrupt))], replace=False)
    with pytest.raises(rust_tools.SnapshotError):
        fresh.restore([(key, "zz" * 32, data)], replace=False)
    with pytest.raises(rust_tools.SnapshotError):
        rust_tools.GlobalMap(MAP.replace(feature_dim=2, tile_size=16)).restore([(key, digest, data)])
    assert fresh.snapshot_all() == m.snapshot_all()


@pytest.mark.parametrize(
    ("points", "conf", "error"),
    [
        (np.zeros((5, 2), np.float32), np.ones(5, np.float32), rust_tools.ShapeError),
        (np.zeros((0, 3), np.float32), np.ones(0, np.float32), rust_tools.ShapeError),
        (np.zeros((5, 3), np.int64), np.ones(5, np.float32), rust_tools.ShapeError),
        (np.zeros((5, 3), np.float32), np.ones(4, np.float32), rust_tools.ShapeError),
        (np.full((5, 3), np.nan, np.float32), np.ones(5, np.float32), rust_tools.InvalidValueError),
        (np.zeros((5, 3), np.float32), -np.ones(5, np.float32), rust_tools.InvalidValueError),
    ],
)
def test_integrate_bad_inputs(points: np.ndarray, conf: np.ndarray, error: type) -> None:
    with pytest.raises(error):
        rust_tools.GlobalMap(MAP).integrate(points, conf, 0.0)


def test_bad_construction_and_arguments() -> None:
    with pytest.raises(rust_tools.InvalidValueError):
        rust_tools.GlobalMap(MAP.replace(lambda_occ=0.0))
    with pytest.raises(rust_tools.InvalidValueError):
        rust_tools.GlobalMap(MAP.replace(resolution_m=float("nan")))
    m = rust_tools.GlobalMap(MAP.replace(feature_dim=2))
    with pytest.raises(rust_tools.ShapeError):
        m.integrate(
            np.zeros((3, 3), np.float32), np.ones(3, np.float32), 0.0, features=np.zeros((3, 5), np.float32)
        )
    with pytest.raises(rust_tools.InvalidValueError):
        m.attenuate_semantics(2.0)
    with pytest.raises(rust_tools.InvalidValueError):
        m.local_window((float("nan"), 0.0), 10)
    with pytest.raises(rust_tools.InvalidValueError):
        m.mark_blocked_motion((0.0, 0.0), float("inf"), near_m=0.1, far_m=0.35, half_width_m=0.1, logodds=2.0)


# ---- integrate_pixels: selection, floor values and the blind-zone disk in one call ---------------


def _reference_fusion(
    m: rust_tools.GlobalMap,
    points_hw3: np.ndarray,
    conf_hw: np.ndarray,
    select: np.ndarray,
    floor_y: float,
    semantics: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
    disk: tuple[float, float, int, float],
) -> rust_tools.IntegrateStats:
    """The numpy glue integrate_pixels replaced (graph.nodes.frames.fuse before it moved to Rust)."""
    pts = points_hw3[select]
    conf = conf_hw[select].astype(np.float32)
    vals = None
    if semantics is not None:
        values, value_conf, floor = semantics
        vals = np.where(floor[select], values[select], 0.0).astype(np.float32)
        conf = np.maximum(conf * np.where(floor[select], value_conf[select], 1.0), 1e-3).astype(np.float32)
    cx, cz, n, disk_conf = disk
    g = np.arange(-n, n + 1, dtype=np.float32)
    di, dj = np.meshgrid(g, g)
    keep = di**2 + dj**2 <= n * n
    offsets = np.stack([dj[keep], di[keep]], axis=1) * m.resolution_m
    blind = np.empty((len(offsets), 3), dtype=np.float32)
    blind[:, 0] = offsets[:, 0] + np.float32(cx)
    blind[:, 1] = floor_y
    blind[:, 2] = offsets[:, 1] + np.float32(cz)
    pts = np.concatenate([pts, blind])
    conf = np.concatenate([conf, np.full(len(blind), disk_conf, np.float32)])
    if vals is not None:
        vals = np.concatenate([vals, np.zeros(len(blind), np.float32)])
    return m.integrate(pts, conf, floor_y, vals)


def _pixel_frame(seed: int, h: int, w: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    pts = np.stack(
        [rng.uniform(-2, 2, (h, w)), rng.uniform(-0.3, 1.5, (h, w)), rng.uniform(-2, 2, (h, w))], axis=-1
    ).astype(np.float32)
    select = rng.uniform(size=(h, w)) < 0.7
    pts[~select] = np.nan
    return {
        "points": pts,
        "conf": rng.uniform(0.0, 1.0, (h, w)).astype(np.float32),
        "select": select,
        "values": rng.uniform(0.0, 1.0, (h, w)).astype(np.float32),
        "value_conf": np.where(rng.uniform(size=(h, w)) < 0.2, 0.0, rng.uniform(0, 1, (h, w))).astype(
            np.float32
        ),
        "floor": np.abs(pts[..., 1]) <= 0.1,
    }


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("with_values", [False, True])
def test_integrate_pixels_equals_the_numpy_glue_bit_for_bit(seed: int, with_values: bool) -> None:
    f = _pixel_frame(seed, 24 + seed, 31)
    disk = (0.35 + 0.05 * seed, -0.6, 3 + seed % 3, 0.1)
    ref = rust_tools.GlobalMap(MAP.replace(tile_size=16))
    rust = rust_tools.GlobalMap(MAP.replace(tile_size=16))
    for k in range(3):  # successive frames, so the decay and running means are compared too
        g = _pixel_frame(seed * 10 + k, 24 + seed, 31) if k else f
        semk = (g["values"], g["value_conf"], g["floor"]) if with_values else None
        a = _reference_fusion(ref, g["points"], g["conf"], g["select"], 0.0, semk, disk)
        values, value_conf, floor = semk if semk else (None, None, None)
        b = rust.integrate_pixels(
            g["points"], g["conf"], g["select"], 0.0, values, value_conf, floor, floor_disk=disk
        )
        assert a == b
    assert [t[1] for t in ref.snapshot_all()] == [t[1] for t in rust.snapshot_all()]


def test_integrate_pixels_bad_inputs() -> None:
    f = _pixel_frame(0, 8, 9)
    m = rust_tools.GlobalMap(MAP)
    with pytest.raises(rust_tools.ShapeError, match="match select"):
        m.integrate_pixels(f["points"][:, :-1], f["conf"], f["select"], 0.0)
    with pytest.raises(rust_tools.ShapeError, match="dtype bool"):
        m.integrate_pixels(f["points"], f["conf"], f["select"].astype(np.uint8), 0.0)
    with pytest.raises(rust_tools.InvalidValueError, match="all or none"):
        m.integrate_pixels(f["points"], f["conf"], f["select"], 0.0, values=f["values"])
    with pytest.raises(rust_tools.InvalidValueError, match="not finite"):
        m.integrate_pixels(f["points"], f["conf"], np.ones_like(f["select"]), 0.0)  # NaN points selected
    with pytest.raises(rust_tools.InvalidValueError, match="radius"):
        m.integrate_pixels(f["points"], f["conf"], f["select"], 0.0, floor_disk=(0.0, 0.0, 10_000, 0.1))
    assert m.tile_count == 0
    # a float64 confidence equals its float32 cast
    a, b = rust_tools.GlobalMap(MAP), rust_tools.GlobalMap(MAP)
    a.integrate_pixels(f["points"], f["conf"], f["select"], 0.0)
    b.integrate_pixels(f["points"], f["conf"].astype(np.float64), f["select"], 0.0)
    assert [t[1] for t in a.snapshot_all()] == [t[1] for t in b.snapshot_all()]


def test_blake3_hex_is_the_tile_hash() -> None:
    m = rust_tools.GlobalMap(MAP)
    m.integrate(np.zeros((1, 3), np.float32), np.ones(1, np.float32), 0.0)
    (_, tile_hash, data) = m.snapshot_all()[0]
    assert rust_tools.blake3_hex(bytes(data)) == tile_hash
    assert rust_tools.blake3_hex(b"") == "af1349b9f5f9a1a6a0404dea36dcc9499bcb25c9adc112b7cc9a93cae41f3262"


def test_the_occupancy_threshold_reaches_the_map_and_its_windows() -> None:
    """``mapping.occ_threshold_logodds`` (graph.mapstore.new_map) decides what is an obstacle: a
    weak hit (confidence 0.3, log-odds 0.255) blocks at the default 0, not at 0.3."""
    from graph.config import AgentConfig
    from graph.mapstore import new_map

    pts = np.array([[0.0, 0.02, 0.0], [0.0, 0.9, 0.0]], np.float32)
    conf = np.array([1.0, 0.3], np.float32)
    seen = []
    for th in (0.0, 0.3):
        cfg = AgentConfig()
        cfg = cfg.model_copy(update={"mapping": cfg.mapping.model_copy(update={"occ_threshold_logodds": th})})
        m = new_map(cfg)
        m.integrate(pts, conf, 0.0)
        w = m.local_window((0.0, 0.0), 20)
        cell = w.world_to_window(0.0, 0.0) or (0, 0)
        assert w.occupancy_logodds[cell] == pytest.approx(0.255)
        seen.append((bool(w.occupied[cell]), bool(w.navigable[cell])))
    assert seen == [(True, False), (False, True)]
    with pytest.raises(ValueError, match="occ_threshold_logodds"):
        rust_tools.GlobalMap(MAP.replace(occ_threshold_logodds=-1.0))


def test_window_owns_its_cell_conversions() -> None:
    """``window_to_world_array`` is ``window_to_world`` on many cells (inside the window or not),
    ``world_to_window_float`` is ``world_to_window`` before rounding and inverts both, all on the
    window's own cell size (the map's f32 resolution, not the config's 0.05)."""
    m = rust_tools.GlobalMap(MAP.replace(resolution_m=0.1))
    w = m.local_window((1.23, -4.56), 21)
    rng = np.random.default_rng(0)
    cells = rng.integers(-30, 50, size=(40, 2)).astype(np.int64)
    cells[:4] = [[0, 0], [20, 20], [0, 20], [10, 10]]
    xz = w.window_to_world_array(cells)
    assert xz.shape == (40, 2) and xz.dtype == np.float64
    for (r, c), (x, z) in zip(cells[:4], xz[:4], strict=True):
        assert (x, z) == w.window_to_world(int(r), int(c))
    for (r, c), (x, z) in zip(cells, xz, strict=True):
        rf, cf = w.world_to_window_float(float(x), float(z))
        assert (rf, cf) == pytest.approx((r, c), abs=1e-6)
    for x, z in rng.uniform(-2.0, 4.0, size=(50, 2)) + np.array([1.23 - 1.0, -4.56 - 1.0]):
        rf, cf = w.world_to_window_float(float(x), float(z))
        inside = 0 <= round(rf) < 21 and 0 <= round(cf) < 21
        assert w.world_to_window(float(x), float(z)) == ((round(rf), round(cf)) if inside else None)
    res = w.resolution_m
    assert res == float(np.float32(0.1)) and res != 0.1
    _, c0 = w.origin_cell
    assert w.window_to_world_array(np.array([[3, 5]], np.int64))[0, 0] == (c0 + 5) * res
    bad: Any
    for bad in (np.zeros((3, 3), np.int64), np.zeros((3, 2), np.float64)):
        with pytest.raises(rust_tools.ShapeError):
            w.window_to_world_array(bad)


def test_integrate_pixels_weighs_a_hit_along_its_ray_by_its_range_error() -> None:
    """One obstacle pixel at 1 m and one at 5 m along +x, rays from the origin, no free space: with
    range_sigma_rel each hit keeps 0.85 in its cell; along x the cells beyond 1.32 sigma of it
    (sigma = 0.07 r) lose 0.85 min(1, -g(u)), g the normal-vs-uniform log-likelihood ratio
    1 - u^2 / 1.7456 (both sides of the hit, to 3 sigma), the cells nearer change not, the far
    window five times as wide; with 0 (exact depth) each stays in its cell."""

    def occ_along_x(sigma_rel: float, x_m: float) -> NDArray[np.float64]:
        m = rust_tools.GlobalMap(MAP.replace(tile_size=16, free_margin_rel=0.99))
        pts = np.array([[[x_m, 0.8, 0.0]]], np.float32)
        m.integrate_pixels(
            pts,
            np.ones((1, 1), np.float32),
            np.ones((1, 1), bool),
            0.0,
            ray_origin=(0.0, 1.25, 0.0),
            range_sigma_rel=sigma_rel,
        )
        w = m.local_window((x_m, 0.0), 80)
        occ: NDArray[np.float64] = np.asarray(w.occupancy_logodds, np.float64)
        assert np.abs(np.delete(occ, 40, axis=0)).max() == 0.0, "evidence off the ray"
        row: NDArray[np.float64] = occ[40]
        return row

    for x_m in (1.0, 5.0):
        exact = occ_along_x(0.0, x_m)
        assert np.count_nonzero(exact) == 1 and exact[40] == pytest.approx(0.85)
        along = occ_along_x(0.07, x_m)
        sigma_cells = 0.07 * x_m / 0.05
        u = (np.arange(80) - 40) / sigma_cells
        inside = np.abs(u) <= 3.0
        g = 1.0 - u**2 / 1.7456418720467648
        want = np.where(u == 0.0, 0.85, 0.85 * np.clip(g, -1.0, 0.0))
        np.testing.assert_allclose(along[inside], want[inside], atol=1e-5)
        assert np.all(along[~inside] == 0.0)
    assert np.count_nonzero(occ_along_x(0.07, 5.0) < 0) > 4 * np.count_nonzero(occ_along_x(0.07, 1.0) < 0) - 2
    m = rust_tools.GlobalMap(MAP)
    one = np.ones((1, 1), np.float32)
    with pytest.raises(rust_tools.InvalidValueError, match="range_sigma_rel"):
        m.integrate_pixels(
            np.array([[[1.0, 0.8, 0.0]]], np.float32),
            one,
            np.ones((1, 1), bool),
            0.0,
            ray_origin=(0.0, 1.25, 0.0),
            range_sigma_rel=0.5,
        )
