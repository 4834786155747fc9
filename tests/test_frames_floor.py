"""Per-frame floor rescaling of a frame's world points (graph.nodes.frames.floor_rescale)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

import rust_tools
from graph.config import AgentConfig
from graph.nodes.frames import MAX_FLOOR_RESCALE, floor_rescale

H = W = 224
F = (W / 2) / np.tan(np.radians(45.0))  # hfov 90 deg


def _rays() -> NDArray[np.float64]:
    """Camera-frame ray directions with unit z-depth (Habitat camera: -z forward, y up)."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64) + 0.5
    return np.stack([(u - W / 2) / F, -(v - H / 2) / F, -np.ones_like(u)], axis=-1)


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
    assert floor_rescale(cfg, world, select, conf, T, 0) == 1.0
    # a big table top in front of visible floor: the floor below it rules the plane out
    world, select, conf, T = _scene(cfg, 1.0, table_rows=(int(0.55 * H), int(0.85 * H)), table_m=0.2)
    assert floor_rescale(cfg, world, select, conf, T, 0) in (1.0, pytest.approx(1.0, rel=1e-3))


def test_no_floor_no_change() -> None:
    cfg = AgentConfig()
    world, select, conf, T = _scene(cfg, 1.4)
    select[H // 2 :] = False  # the lower rows are not usable
    assert floor_rescale(cfg, world, select, conf, T, 0) == 1.0


def test_a_right_scale_is_left_alone() -> None:
    cfg = AgentConfig()
    world, select, conf, T = _scene(cfg, 1.01)  # within the floor's own unevenness
    assert floor_rescale(cfg, world, select, conf, T, 0) == 1.0
