"""MuJoCo rendering of the houses: metric z-depth against known planes, labels against the spec, culling."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest

from evals.world import navigation as nav
from evals.world.house import generate_house
from evals.world.render import HouseRenderer, fovy_from_hfov
from evals.world.spec import HALF_T, HouseSpec

SEED = 0  # a small open-plan house (5 rooms, wide archways between its living, dining and kitchen)


@pytest.fixture(scope="module")
def house() -> HouseSpec:
    return generate_house(SEED)


@pytest.fixture(scope="module")
def renderer(house: HouseSpec) -> Iterator[HouseRenderer]:
    r = HouseRenderer(house)
    yield r
    r.close()


def _poses(house: HouseSpec, n: int, seed: int) -> list[tuple[np.ndarray, float]]:
    grid = nav.navigable_grid(house)
    rng = np.random.default_rng(seed)
    return [(nav.sample_navigable_point(grid, rng), float(rng.uniform(-math.pi, math.pi))) for _ in range(n)]


def _backproject(depth: np.ndarray, pos: np.ndarray, yaw: float, cam_h: float, hfov_deg: float) -> np.ndarray:
    """World points (H, W, 3) of a z-depth image from a camera at ``pos + (0, cam_h, 0)``, yaw about +y."""
    h, w = depth.shape
    f = 0.5 * w / math.tan(math.radians(hfov_deg) / 2.0)
    u = np.arange(w) + 0.5 - w / 2.0
    v = np.arange(h) + 0.5 - h / 2.0
    uu, vv = np.meshgrid(u, v)
    x_cam = uu / f * depth
    y_cam = -vv / f * depth
    z_cam = -depth
    c, s = math.cos(yaw), math.sin(yaw)
    wx = c * x_cam + s * z_cam + pos[0]
    wz = -s * x_cam + c * z_cam + pos[2]
    wy = y_cam + pos[1] + cam_h
    return np.stack([wx, wy, wz], axis=-1)


def test_fovy_conversion() -> None:
    assert fovy_from_hfov(90.0, 224, 224) == pytest.approx(90.0)
    # a 2:1 image with 90 deg across sees atan(0.5) * 2 vertically
    assert fovy_from_hfov(90.0, 200, 100) == pytest.approx(math.degrees(2 * math.atan(0.5)))


def test_frame_shapes_and_types(renderer: HouseRenderer, house: HouseSpec) -> None:
    pos, yaw = _poses(house, 1, 0)[0]
    frame = renderer.render(pos, yaw, depth=True, semantic=True)
    assert frame.rgb.shape == (224, 224, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth is not None and frame.depth.shape == (224, 224) and frame.depth.dtype == np.float32
    assert frame.semantic is not None and frame.semantic.dtype == np.int32
    assert frame.rgb.std() > 10.0  # not a blank image
    only_rgb = renderer.render(pos, yaw, depth=False)
    assert only_rgb.depth is None and only_rgb.semantic is None
    np.testing.assert_array_equal(only_rgb.rgb, frame.rgb)


def test_depth_is_metric_z_depth_on_floor_and_ceiling(renderer: HouseRenderer, house: HouseSpec) -> None:
    """Pixels labelled floor back-project to y = 0 and ceiling pixels to the wall height; z-depth
    (not ray length) is what makes a horizontal plane come out flat across the whole image."""
    checked = 0
    for pos, yaw in _poses(house, 10, 1):
        frame = renderer.render(pos, yaw, depth=True, semantic=True)
        assert frame.depth is not None and frame.semantic is not None
        cats = renderer.instance_category(frame.semantic)
        pts = _backproject(frame.depth, pos, yaw, renderer.camera_height_m, renderer.hfov_deg)
        floor, ceiling = cats == "floor", cats == "ceiling"
        if floor.sum() <= 100 or ceiling.sum() <= 100:
            continue  # facing a wardrobe or a wall from up close
        # ignore the pixels on label borders (depth and labels are sampled at the same pixel centres,
        # but an edge pixel may mix a floor fragment with a wall's depth)
        np.testing.assert_allclose(np.median(pts[floor][:, 1]), 0.0, atol=2e-3)
        np.testing.assert_allclose(np.median(pts[ceiling][:, 1]), house.wall_height, atol=2e-3)
        assert np.quantile(np.abs(pts[floor][:, 1]), 0.95) < 0.01
        assert np.quantile(np.abs(pts[ceiling][:, 1] - house.wall_height), 0.95) < 0.01
        checked += 1
    assert checked >= 6


def test_depth_of_a_facing_wall(renderer: HouseRenderer, house: HouseSpec) -> None:
    """Facing a wall square on from a known distance, the centre pixel's depth is that distance."""
    grid = nav.navigable_grid(house)
    room = max(house.rooms, key=lambda r: r.area_m2)
    ix0, iz0, ix1, _ = room.interior
    # stand 1.5 m from the north wall's inner face, looking north (-z, yaw 0)
    for x in np.linspace(ix0 + 0.5, ix1 - 0.5, 9):
        z = iz0 + 1.5
        if not grid.is_navigable(x, z):
            continue
        frame = renderer.render((x, 0.0, z), 0.0, depth=True, semantic=True)
        assert frame.depth is not None and frame.semantic is not None
        centre = frame.semantic[112, 112]
        if centre == 0 or renderer.instances[centre - 1].category != "wall":
            continue
        if renderer.instances[centre - 1].room != room.index:
            continue  # a wall of another room, seen through an opening
        assert frame.depth[111:113, 111:113].mean() == pytest.approx(1.5, abs=5e-3)
        assert abs((room.z0 + HALF_T) - (z - 1.5)) < 1e-9
        return
    pytest.skip("no clear view of the north wall in this house")


def test_segmentation_labels_match_the_spec(renderer: HouseRenderer, house: HouseSpec) -> None:
    """Every pixel of an object lands in that object's box; every wall/floor pixel in its room."""
    objects = {o.id: o for o in house.objects}
    for pos, yaw in _poses(house, 5, 2):
        frame = renderer.render(pos, yaw, depth=True, semantic=True)
        assert frame.depth is not None and frame.semantic is not None
        pts = _backproject(frame.depth, pos, yaw, renderer.camera_height_m, renderer.hfov_deg)
        assert (frame.semantic > 0).mean() > 0.999  # closed house: every pixel hits something
        for iid in np.unique(frame.semantic):
            if iid == 0:
                continue
            inst = renderer.instances[iid - 1]
            mask = frame.semantic == iid
            p = pts[mask]
            assert (renderer.instance_room(frame.semantic)[mask] == inst.room).all()
            if inst.object_id is not None:
                obj = objects[inst.object_id]
                assert obj.category == inst.category and obj.room == inst.room
                fx0, fz0, fx1, fz1 = obj.footprint()
                y0 = obj.position[1] - obj.size[1] / 2.0
                margin = 0.03 + (0.3 if obj.category == "sink" else 0.0)  # the faucet overhangs
                inside = (
                    (p[:, 0] >= fx0 - margin)
                    & (p[:, 0] <= fx1 + margin)
                    & (p[:, 2] >= fz0 - margin)
                    & (p[:, 2] <= fz1 + margin)
                    & (p[:, 1] >= y0 - margin)
                    & (p[:, 1] <= y0 + obj.size[1] + margin + (0.3 if obj.category == "sink" else 0.0))
                )
                assert inside.mean() > 0.97, (inst, inside.mean())
            elif inst.category in ("wall", "floor", "ceiling"):
                room = house.rooms[inst.room]
                inside = (
                    (p[:, 0] >= room.x0 - 0.03)
                    & (p[:, 0] <= room.x1 + 0.03)
                    & (p[:, 2] >= room.z0 - 0.03)
                    & (p[:, 2] <= room.z1 + 0.03)
                )
                assert inside.mean() > 0.97, (inst, inside.mean())


def test_view_culling_changes_nothing(house: HouseSpec, renderer: HouseRenderer) -> None:
    with HouseRenderer(house, cull=False) as full:
        for pos, yaw in _poses(house, 8, 3):
            a = renderer.render(pos, yaw, depth=True, semantic=True)
            b = full.render(pos, yaw, depth=True, semantic=True)
            np.testing.assert_array_equal(a.rgb, b.rgb)
            np.testing.assert_array_equal(a.semantic, b.semantic)
            assert a.depth is not None and b.depth is not None
            np.testing.assert_allclose(a.depth, b.depth, atol=1e-5)
            assert renderer.geoms_drawn <= full.geoms_drawn


def test_textures_give_local_structure(renderer: HouseRenderer, house: HouseSpec) -> None:
    """Walls and floors are textured: plenty of gradient energy inside single surfaces."""
    pos, yaw = _poses(house, 1, 4)[0]
    frame = renderer.render(pos, yaw, depth=False, semantic=True)
    assert frame.semantic is not None
    grey = frame.rgb.astype(np.float64).mean(axis=2)
    gx = np.abs(np.diff(grey, axis=1))[:-1, :]
    gy = np.abs(np.diff(grey, axis=0))[:, :-1]
    sem = frame.semantic
    same = (sem[:-1, :-1] == sem[:-1, 1:]) & (sem[:-1, :-1] == sem[1:, :-1])
    textured = (gx + gy)[same] > 2.0
    assert textured.mean() > 0.15


def test_bad_camera_is_rejected(house: HouseSpec) -> None:
    with pytest.raises(ValueError, match="bad camera"):
        HouseRenderer(house, hfov_deg=200.0)


def test_several_live_renderers_keep_metric_depth(house: HouseSpec) -> None:
    """A renderer created while another is alive (an evaluation worker that runs one episode after
    another) must see the same depth as one alone: MuJoCo's reverse-z set-up happens only in the
    first OpenGL context of a process, so renderers share it."""
    other = generate_house(house.seed + 1)
    cx, cz = house.rooms[0].center_xz
    ox, oz = other.rooms[0].center_xz
    with HouseRenderer(house) as a:
        alone = a.render((cx, 0.0, cz), 0.3).depth
        with HouseRenderer(other) as b:
            b_depth = b.render((ox, 0.0, oz), 0.3).depth
            again = a.render((cx, 0.0, cz), 0.3).depth
        with HouseRenderer(house) as c:
            fresh = c.render((cx, 0.0, cz), 0.3).depth
    assert alone is not None and b_depth is not None and again is not None and fresh is not None
    # a room seen from its centre is nowhere near the 50 m far plane
    assert float(np.median(b_depth)) < 10.0
    np.testing.assert_array_equal(again, alone)
    np.testing.assert_array_equal(fresh, alone)
