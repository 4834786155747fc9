"""``lgvln world render``: first-person PNGs (RGB, depth, segmentation) and a top-down house map.

Viewpoints stand in different rooms, near a corner, looking at the room's centre (a photographer's
view of the furniture). The map shows an episode's reference path: one from ``episodes`` if it holds
an episode in this house, else one generated in the house, else a shortest path between two
sampled points. Files are written to a temporary name and renamed, so none is ever half-written.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from evals.datasets.r2r_ce import Episode
from evals.world import navigation as nav
from evals.world.house import house_from_scene_id
from evals.world.render import HouseRenderer, Instance
from evals.world.spec import HouseSpec, scene_id_for_seed
from evals.world.topdown import render_topdown

#: depth colour map range, metres
DEPTH_RANGE_M = 8.0
#: ``(house, seed) -> (N, 3) path or None``: the path of an episode drawn in the house
PathSampler = Callable[[HouseSpec, int], NDArray[np.float64] | None]


def colourise_depth(depth_m: NDArray[np.float32], max_m: float = DEPTH_RANGE_M) -> NDArray[np.uint8]:
    """RGB uint8 of a depth map (turbo colours, near blue, ``max_m`` and beyond dark red)."""
    d = np.asarray(depth_m, dtype=np.float32).squeeze()
    scaled = (np.clip(d / max_m, 0.0, 1.0) * 255.0).astype(np.uint8)
    bgr = cv2.applyColorMap(scaled, cv2.COLORMAP_TURBO)
    out: NDArray[np.uint8] = bgr[:, :, ::-1].copy()
    return out


def colourise_semantic(semantic: NDArray[np.int32]) -> NDArray[np.uint8]:
    """RGB uint8 of instance ids: a fixed pseudo-random colour per id, black for 0 (nothing)."""
    ids = np.asarray(semantic, dtype=np.int64)
    palette_rng = np.random.default_rng(12345)
    n = int(ids.max()) + 1 if ids.size else 1
    palette = palette_rng.integers(40, 256, size=(max(n, 1), 3)).astype(np.uint8)
    palette[0] = 0
    out: NDArray[np.uint8] = palette[ids]
    return out


def _write_png(path: Path, rgb: NDArray[np.uint8]) -> None:
    tmp = path.with_name(path.stem + ".tmp.png")
    if not cv2.imwrite(str(tmp), np.ascontiguousarray(rgb[:, :, ::-1])):
        raise OSError(f"could not write {path}")
    tmp.replace(path)


def viewpoints(house: HouseSpec, grid: nav.NavigableGrid, count: int, seed: int) -> list[tuple[Any, float]]:
    """``count`` (position, yaw) pairs in different rooms, big rooms first, facing the room centre."""
    rng = np.random.default_rng(seed)
    rooms = sorted(house.rooms, key=lambda r: (r.kind == "hallway", -r.area_m2))
    out: list[tuple[Any, float]] = []
    for k in range(count):
        room = rooms[k % len(rooms)]
        mask = grid.reachable & (grid.room_index == room.index) & (grid.clearance_m >= 0.3)
        if not mask.any():
            mask = grid.reachable & (grid.room_index == room.index)
        if not mask.any():
            continue
        rows, cols = np.nonzero(mask)
        cx, cz = room.center_xz
        xs = grid.origin_xz[0] + (cols + 0.5) * grid.resolution_m
        zs = grid.origin_xz[1] + (rows + 0.5) * grid.resolution_m
        far = np.hypot(xs - cx, zs - cz)
        # among the farthest fifth from the centre, a random one
        pick = rng.choice(np.flatnonzero(far >= np.quantile(far, 0.8)))
        x, z = float(xs[pick]), float(zs[pick])
        yaw = math.atan2(-(cx - x), -(cz - z))
        out.append((np.array([x, 0.0, z]), yaw))
    return out


def _episode_path(
    house: HouseSpec, episodes: Sequence[Episode] | None, seed: int, sample_path: PathSampler | None
) -> tuple[Any, str]:
    for ep in episodes or ():
        if ep.scene_id == house.scene_id:
            return np.array(ep.reference_path), f"reference path of episode {ep.episode_id}"
    sampled = None if sample_path is None else sample_path(house, seed)
    if sampled is not None:
        return sampled, "reference path of a generated episode"
    grid = nav.navigable_grid(house)
    rng = np.random.default_rng(seed)
    a, b = nav.sample_navigable_point(grid, rng), nav.sample_navigable_point(grid, rng)
    return nav.shortest_path(grid, a, b), "shortest path between two sampled points"


def render_house_views(
    seed: int,
    out_dir: Path,
    views: int = 4,
    episodes: Sequence[Episode] | None = None,
    width: int = 224,
    height: int = 224,
    houses_dir: Path | None = None,
    sample_path: PathSampler | None = None,
) -> dict[str, Any]:
    """Writes the PNGs and the house JSON into ``out_dir``; returns what was written. The house is
    its spec file in ``houses_dir`` when there is one, else generated from ``seed``. The map's path
    is an episode's of ``episodes`` in this house, else ``sample_path(house, seed)`` (``lgvln world
    render`` passes :func:`evals.datasets.generate.sample_reference_path`), else a shortest path."""
    house = house_from_scene_id(scene_id_for_seed(seed), houses_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    grid = nav.navigable_grid(house)
    written: list[str] = []
    spec_path = out_dir / f"{house.scene_id}.json"
    house.save(spec_path)
    written.append(spec_path.name)
    poses = viewpoints(house, grid, views, seed)
    instances: list[Instance]
    with HouseRenderer(house, width, height) as renderer:
        instances = renderer.instances
        for i, (pos, yaw) in enumerate(poses):
            frame = renderer.render(pos, yaw, depth=True, semantic=True)
            assert frame.depth is not None and frame.semantic is not None
            for kind, img in (
                ("rgb", frame.rgb),
                ("depth", colourise_depth(frame.depth)),
                ("semantic", colourise_semantic(frame.semantic)),
            ):
                name = f"view{i:02d}_{kind}.png"
                _write_png(out_dir / name, img)
                written.append(name)
    path, path_source = _episode_path(house, episodes, seed, sample_path)
    top = render_topdown(house, path, grid)
    ppm = 48.0
    x0, z0 = house.bounds_xz[0] - 0.5, house.bounds_xz[1] - 0.5
    for i, (pos, yaw) in enumerate(poses):
        p = (round((pos[0] - x0) * ppm), round((pos[2] - z0) * ppm))
        tip = (round(p[0] - 18 * math.sin(yaw)), round(p[1] - 18 * math.cos(yaw)))
        cv2.arrowedLine(top, p, tip, (30, 60, 200), 2, tipLength=0.4)
        cv2.putText(top, str(i), (p[0] + 4, p[1] - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (30, 60, 200), 1)
    _write_png(out_dir / "map.png", top)
    written.append("map.png")
    return {
        "scene_id": house.scene_id,
        "rooms": [r.name for r in house.rooms],
        "objects": len(house.objects),
        "instances": len(instances),
        "path": path_source,
        "path_length_m": nav.path_length(np.asarray(path, dtype=np.float64)),
        "views": [
            {
                "position": [float(v) for v in pos],
                "yaw_rad": float(yaw),
                "room": house.rooms[grid.room_at(pos[0], pos[2])].name,
            }
            for pos, yaw in poses
        ],
        "out": str(out_dir),
        "files": written,
    }
