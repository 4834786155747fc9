"""Per-frame floor rescaling of a frame's world points (graph.nodes.frames.floor_rescale)."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any, cast

import cv2
import numpy as np
import pytest
from camera_rays import H, W
from camera_rays import rays as _rays
from numpy.typing import NDArray

import rust_tools
from graph.config import AgentConfig
from graph.nodes.frames import (
    MAX_FLOOR_RESCALE,
    FrameProducts,
    _needs_floor_check,
    _world_points,
    floor_rescale,
    fuse,
    fusion_select,
)


def _scene(
    cfg: AgentConfig, depth_factor: float, table_rows: tuple[int, int] | None = None, table_m: float = 0.5
) -> tuple[NDArray[np.float32], NDArray[np.bool_], NDArray[np.float32], rust_tools.Sim3]:
    """A level camera at h_cam over an empty floor (a far wall 6 m ahead above the horizon), the
    depth off by ``depth_factor``; optionally a table top ``table_m`` above the floor seen in the
    image rows ``table_rows``."""
    h = cfg.camera.height_m
    rays = _rays()
    down = -rays[..., 1]
    depth = np.where(down > 1e-6, h / np.maximum(down, 1e-6), 6.0)
    depth = np.minimum(depth, 6.0)
    if table_rows is not None:
        r0, r1 = table_rows
        top = (h - table_m) / np.maximum(down, 1e-6)
        depth[r0:r1] = np.where(down[r0:r1] > 1e-6, top[r0:r1], depth[r0:r1])
    pts_cam = rays * (depth * depth_factor)[..., None]
    M = np.eye(4)
    M[:3, 3] = [1.0, h, -2.0]
    T = rust_tools.Sim3.from_matrix(M, 1e-9)
    world = T.apply(pts_cam.reshape(-1, 3)).reshape(H, W, 3).astype(np.float32)
    select = np.ones((H, W), bool)
    conf = np.ones((H, W), np.float32)
    return world, select, conf, T


@pytest.mark.parametrize("factor", [1.0, 1.3, 2.5])
def test_a_too_far_floor_is_pulled_back(factor: float) -> None:
    cfg = AgentConfig()
    world, select, conf, T = _scene(cfg, factor)
    k = floor_rescale(cfg, world, select, conf, T, 0)
    assert k == pytest.approx(1.0 / factor, rel=1e-3)
    # scaled about the camera centre, the floor points return to the floor
    c = np.asarray(T.translation, np.float32)
    fixed = c + np.float32(k) * (world - c)
    floor = fixed[H // 2 + 30 :, :, 1]  # nearer than the wall
    assert np.abs(floor).max() < 1e-3


@pytest.mark.parametrize("factor", [0.9, 0.6])
def test_a_near_floor_is_pushed_out(factor: float) -> None:
    cfg = AgentConfig()
    world, select, conf, T = _scene(cfg, factor)
    assert floor_rescale(cfg, world, select, conf, T, 0) == pytest.approx(1 / factor, rel=1e-3)


def test_a_table_top_is_not_taken_for_the_floor() -> None:
    cfg = AgentConfig()
    # only the table is seen in the lower rows: it would need k = 1.25 / 0.55 > MAX_FLOOR_RESCALE
    world, select, conf, T = _scene(cfg, 1.0, table_rows=(H // 2, H), table_m=0.7)
    assert cfg.camera.height_m / (cfg.camera.height_m - 0.7) > MAX_FLOOR_RESCALE
    assert floor_rescale(cfg, world, select, conf, T, 0) is None
    # a big table top in front of visible floor: the floor below it rules the plane out
    world, select, conf, T = _scene(cfg, 1.0, table_rows=(int(0.55 * H), int(0.85 * H)), table_m=0.2)
    assert floor_rescale(cfg, world, select, conf, T, 0) in (None, pytest.approx(1.0, rel=1e-3))


def test_no_floor_no_scale_check() -> None:
    cfg = AgentConfig()
    world, select, conf, T = _scene(cfg, 1.4)
    select[H // 2 :] = False  # the lower rows are not usable
    assert floor_rescale(cfg, world, select, conf, T, 0) is None


def test_a_right_scale_is_left_alone() -> None:
    cfg = AgentConfig()
    world, select, conf, T = _scene(cfg, 1.01)  # within the floor's own unevenness
    assert floor_rescale(cfg, world, select, conf, T, 0) == 1.0


class _Map:
    def __init__(self) -> None:
        self.calls = 0

    def integrate_pixels(self, *args: Any, **kwargs: Any) -> SimpleNamespace:
        self.calls += 1
        return SimpleNamespace(as_dict=lambda: {"cells_updated": 1})


def _fake_ctx(profile_uses_odometry: bool, s0: float | None) -> Any:
    geometry = SimpleNamespace(s0=s0)
    perception = SimpleNamespace(uses_odometry=profile_uses_odometry, geometry=geometry)
    return SimpleNamespace(config=AgentConfig(), perception=perception, world_map=_Map())


def test_only_scale_free_depth_with_the_simulator_pose_is_checked() -> None:
    assert _needs_floor_check(_fake_ctx(False, 0.8))  # hybrid
    assert not _needs_floor_check(_fake_ctx(False, None))  # oracle: metric depth, no s0
    assert not _needs_floor_check(_fake_ctx(True, 0.8))  # mono: the registration follows the scale


@pytest.mark.parametrize("enabled", [False, True])
def test_a_rejected_frame_is_fused_once_its_floor_checked_its_scale(enabled: bool) -> None:
    """mono: a frame the registration rejected keeps the commanded motion's pose; with
    mapping.fuse_dead_reckoned its depth (here 30 % too far) is rescaled by its floor and fused,
    without the floor it stays out; a frame whose backend failed never is."""
    cfg = AgentConfig()
    cfg = cfg.model_copy(update={"mapping": cfg.mapping.model_copy(update={"fuse_dead_reckoned": enabled})})
    world, select, conf, T = _scene(cfg, 1.3)
    h = cfg.camera.height_m
    depth = np.linalg.norm(world - np.asarray(T.translation, np.float32), axis=-1)
    pts_cam = T.inverse().apply(world.reshape(-1, 3).astype(np.float64)).reshape(H, W, 3).astype(np.float32)

    def frame(**kw: Any) -> Any:
        base = {
            "frame_index": 7,
            "depth": depth,
            "confidence": conf,
            "points_cam": pts_cam,
            "valid": select,
            "T_cam_to_world": T,
            "fusion_ok": False,
            "scale_valid": True,
            "registration": object(),
            "error": None,
            "range_sigma_rel": 0.07,
        }
        return SimpleNamespace(**{**base, **kw})

    ctx = _fake_ctx(True, 0.8)
    ctx.config = cfg
    fp = _world_points(ctx, cast(Any, None), frame())
    assert fp.usable is enabled and fp.scale_checked
    if enabled:
        assert fp.depth_rescale == pytest.approx(1 / 1.3, rel=1e-3)
        floor = fp.points_world[H // 2 + 30 :, :, 1] - (float(T.translation[1]) - h)
        assert np.abs(floor).max() < 1e-3
        assert fuse(ctx, fp, None, None)["fused"] is True
    no_floor = select.copy()
    no_floor[H // 2 :] = False
    fp = _world_points(ctx, cast(Any, None), frame(valid=no_floor))
    assert not fp.scale_checked if enabled else fp.scale_checked and not fp.usable
    assert fuse(ctx, fp, None, None) == {"fused": False}
    failed = _world_points(ctx, cast(Any, None), frame(registration=None, error="backend failed"))
    assert not failed.usable
    registered = _world_points(ctx, cast(Any, None), frame(fusion_ok=True))
    assert registered.usable and registered.depth_rescale == 1.0  # registered: the scale is followed


def test_an_unchecked_frame_is_not_fused() -> None:
    cfg = AgentConfig()
    world, select, conf, T = _scene(cfg, 1.0)
    frame = SimpleNamespace(confidence=conf, range_sigma_rel=0.0)
    fp = FrameProducts(cast(Any, None), frame, T, world, select, select, 0.0, True, scale_checked=False)
    ctx = _fake_ctx(False, 0.8)
    assert fuse(ctx, fp, None, None) == {"fused": False}
    assert ctx.world_map.calls == 0
    fp.scale_checked = True
    assert fuse(ctx, fp, None, None)["fused"] is True
    assert ctx.world_map.calls == 1


def test_fusion_keeps_far_low_confidence_points_above_the_bound() -> None:
    """Selection is an absolute confidence floor, not a per-frame quantile: with confidence falling
    with range, the far pixels above tau_geo are all kept (they weigh less in the map)."""
    tau = AgentConfig().registration.tau_geo
    depth = np.tile(np.linspace(0.5, 9.0, W, dtype=np.float32), (H, 1))
    conf = (1.0 / (1.0 + (depth / 4.0) ** 2)).astype(np.float32)
    valid = np.ones((H, W), bool)
    valid[:, :3] = False
    sel = fusion_select(depth, valid, conf, tau)
    assert np.array_equal(sel, valid & (conf >= tau))
    assert sel[:, -1].all() and conf[0, -1] < np.percentile(conf, 25)  # the far column stays
    depth[0, 10] = np.nan
    assert not fusion_select(depth, valid, conf, tau)[0, 10]


def _map_ctx(cfg: AgentConfig) -> Any:
    from graph.mapstore import new_map

    return SimpleNamespace(config=cfg, world_map=new_map(cfg))


def _occupied(ctx: Any, x: float, z: float) -> bool:
    win = ctx.world_map.local_window((x, z), 8)
    cell = win.world_to_window(x, z)
    return bool(win.occupied[cell])


def test_a_phantom_obstacle_fades_and_a_real_wall_stays() -> None:
    """Flying pixels fused once leave a phantom obstacle; later frames that see the far wall
    through it clear it with their free-space rays, while the wall seen every frame stays."""
    cfg = AgentConfig()
    world, select, conf, T = _scene(cfg, 1.0)  # camera at (1, h, -2) facing -z, wall 6 m ahead
    frame = SimpleNamespace(confidence=conf, range_sigma_rel=0.0)
    phantom = world.copy()
    rays = _rays()[H // 2 - 20 : H // 2 - 10, W // 2 - 5 : W // 2 + 5]
    c = np.asarray(T.translation, np.float32)
    phantom[H // 2 - 20 : H // 2 - 10, W // 2 - 5 : W // 2 + 5] = c + 3.0 * rays.astype(np.float32)
    px, pz = 1.0, -5.0  # 3 m ahead of the camera
    wx, wz = 1.2, -8.0  # the wall (x = 1.0 falls between two pixel columns at 6 m)
    ctx = _map_ctx(cfg)
    fuse(ctx, FrameProducts(cast(Any, None), frame, T, phantom, select, select, 0.0, True), None, None)
    assert _occupied(ctx, px, pz)
    for _ in range(4):
        out = fuse(
            ctx, FrameProducts(cast(Any, None), frame, T, world, select, select, 0.0, True), None, None
        )
        assert out["cells_freed"] > 0
    assert not _occupied(ctx, px, pz)
    assert _occupied(ctx, wx, wz)
    win = ctx.world_map.local_window((px, pz), 8)
    assert win.occupancy_logodds[win.world_to_window(px, pz)] < 0.0  # now evidence of free space
    # without the rays (the map before free-space evidence) the phantom would stay for good
    m = _map_ctx(cfg).world_map
    for pts in [phantom] + [world] * 4:
        m.integrate_pixels(pts, conf, select, 0.0)
    assert m.local_window((px, pz), 8).occupied[m.local_window((px, pz), 8).world_to_window(px, pz)]


def test_depth_jumps_flag_mixed_edges_not_planes() -> None:
    from graph.nodes.frames import depth_jumps

    jump = 0.06  # the threshold the filter was measured with (off by default, see MappingConfig)
    cfg = AgentConfig()
    h = cfg.camera.height_m
    down = -_rays()[..., 1]
    # a floor seen at grazing angles (rows below the horizon) and a far wall: planes only
    depth = np.minimum(np.where(down > 1e-6, h / np.maximum(down, 1e-6), 6.0), 6.0).astype(np.float32)
    valid = np.ones((H, W), bool)
    floor_rows = slice(H // 2 + 25, H - 4)  # floor nearer than the wall
    assert not depth_jumps(depth, valid, jump)[floor_rows, 4:-4].any()
    assert not depth_jumps(depth, valid, jump)[10 : H // 2 - 10, 4:-4].any()
    # a box at 2 m in front of the wall, its edge smoothed as a network's: the mixed band is flagged
    box = depth.copy()
    box[40:100, 60:120] = 2.0
    smooth = np.asarray(cv2.GaussianBlur(box, (0, 0), 1.5), np.float32)
    flags = depth_jumps(smooth, valid, jump)
    mixed = (smooth > 2.4) & (smooth < 5.0)
    mixed[:, :55] = mixed[:, 125:] = False
    mixed[:35] = mixed[105:] = False
    assert flags[mixed].mean() > 0.9
    assert not flags[50:90, 70:110].any()  # the box's face
    # the same box with exact (sharp) edges: every pixel is on one side, nothing is mixed, and a
    # 2 px wide post in front of the wall is kept whole
    sharp = box.copy()
    sharp[30:100, 150:152] = 1.5
    flags = depth_jumps(sharp, valid, jump)
    assert not flags[10:-10, 10:-10].any()
    # next to invalid pixels (no depth): not a jump by itself
    valid[0:5] = False
    assert not depth_jumps(depth, valid, jump)[5, 4:-4].any()
