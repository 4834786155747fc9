"""Top-down house maps: rooms coloured by kind and labelled, walls, doors, windows, furniture, a path."""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from evals.world.layouts import RoomKind
from evals.world.navigation import NavigableGrid
from evals.world.spec import COLOURS, HouseSpec

#: fill colour (RGB) of each room kind on the map
KIND_COLOURS: dict[RoomKind, tuple[int, int, int]] = {
    "bedroom": (186, 210, 240),
    "bathroom": (170, 230, 225),
    "kitchen": (250, 222, 170),
    "living room": (205, 235, 180),
    "dining room": (245, 200, 190),
    "office": (220, 200, 240),
    "hallway": (225, 225, 225),
    "laundry room": (240, 240, 190),
    "entryway": (215, 190, 165),
}


def _to_px(x: float, z: float, origin: tuple[float, float], ppm: float) -> tuple[int, int]:
    return (round((x - origin[0]) * ppm), round((z - origin[1]) * ppm))


def render_topdown(
    house: HouseSpec,
    path_xyz: NDArray[np.float64] | Sequence[Sequence[float]] | None = None,
    grid: NavigableGrid | None = None,
    pixels_per_m: float = 48.0,
    labels: bool = True,
    object_labels: bool = True,
) -> NDArray[np.uint8]:
    """An RGB uint8 map of ``house``; image x is world x, image y is world z (row from z).

    ``path_xyz`` (N, 3) is drawn as a red polyline from a green start to a red goal; ``grid`` shades
    the cells the agent cannot reach; ``labels`` names the rooms and (with ``object_labels``) the
    larger furniture.
    """
    x0, z0, x1, z1 = house.bounds_xz
    margin = 0.5
    origin = (x0 - margin, z0 - margin)
    w = math.ceil((x1 - x0 + 2 * margin) * pixels_per_m)
    h = math.ceil((z1 - z0 + 2 * margin) * pixels_per_m)
    img = np.full((h, w, 3), 250, dtype=np.uint8)
    ppm = pixels_per_m
    for room in house.rooms:
        cv2.rectangle(
            img,
            _to_px(room.x0, room.z0, origin, ppm),
            _to_px(room.x1, room.z1, origin, ppm),
            KIND_COLOURS[room.kind],
            thickness=-1,
        )
    if grid is not None:
        blocked = ~grid.reachable & (grid.room_index >= 0)
        rows, cols = np.nonzero(blocked)
        for r, c in zip(rows.tolist(), cols.tolist(), strict=True):
            cx, cz = grid.cell_to_world(r, c)
            px, pz = _to_px(cx, cz, origin, ppm)
            half = max(1, round(grid.resolution_m * ppm / 2))
            sub = img[max(0, pz - half) : pz + half, max(0, px - half) : px + half]
            sub[:] = (sub.astype(np.uint16) * 3 // 4).astype(np.uint8)
    for obj in sorted(house.objects, key=lambda o: o.position[1] - o.size[1] / 2.0):
        fx0, fz0, fx1, fz1 = obj.footprint()
        colour = tuple(int(255 * c) for c in COLOURS[obj.colour])
        p0, p1 = _to_px(fx0, fz0, origin, ppm), _to_px(fx1, fz1, origin, ppm)
        if obj.category == "rug":
            overlay = img.copy()
            cv2.rectangle(overlay, p0, p1, colour, thickness=-1)
            img[:] = cv2.addWeighted(overlay, 0.45, img, 0.55, 0)
            continue
        cv2.rectangle(img, p0, p1, colour, thickness=-1)
        cv2.rectangle(img, p0, p1, (60, 60, 60) if obj.blocks else (140, 140, 140), thickness=1)
        # the front edge, so orientation is visible
        fx, fz = math.sin(obj.yaw_rad), math.cos(obj.yaw_rad)
        cx, _, cz = obj.position
        hx, hz = (fx1 - fx0) / 2.0, (fz1 - fz0) / 2.0
        tip = _to_px(cx + fx * hx, cz + fz * hz, origin, ppm)
        cv2.line(img, _to_px(cx, cz, origin, ppm), tip, (40, 40, 40), 1)
    for wall in house.walls:
        if wall.min[1] > 0.0 and wall.max[1] >= house.wall_height:  # lintels: draw nothing
            continue
        colour = (30, 30, 30) if wall.min[1] == 0.0 else (90, 90, 90)
        cv2.rectangle(
            img,
            _to_px(wall.min[0], wall.min[2], origin, ppm),
            _to_px(wall.max[0], wall.max[2], origin, ppm),
            colour,
            thickness=-1,
        )
    for win in house.windows:
        _opening_line(img, win.position, win.width, win.axis, origin, ppm, (90, 170, 255), 3)
    if house.front_door is not None:
        fd = house.front_door
        _opening_line(img, fd.position, fd.width, fd.axis, origin, ppm, (150, 75, 20), 4)
    for door in house.doors:
        _opening_line(img, door.position, door.width, door.axis, origin, ppm, (255, 255, 255), 2)
    if labels:
        for room in house.rooms:
            cx, cz = room.center_xz
            box_px = ((room.x1 - room.x0) * ppm - 10, (room.z1 - room.z0) * ppm - 10)
            scale, lines, upright = _fit_label(room.name, box_px)
            if upright:
                _room_label(img, lines, _to_px(cx, cz, origin, ppm), scale)
            else:  # a narrow room (a hallway): the name reads bottom to top along it
                (px0, pz0), (px1, pz1) = (
                    _to_px(room.x0, room.z0, origin, ppm),
                    _to_px(room.x1, room.z1, origin, ppm),
                )
                region = np.ascontiguousarray(np.rot90(img[pz0:pz1, px0:px1], k=-1))
                _room_label(region, lines, (region.shape[1] // 2, region.shape[0] // 2), scale)
                img[pz0:pz1, px0:px1] = np.rot90(region, k=1)
        for obj in house.objects if object_labels else ():
            if obj.blocks and obj.category not in ("chair", "nightstand"):
                cx, _, cz = obj.position
                _label(img, obj.category, _to_px(cx, cz, origin, ppm), 0.3, (50, 50, 50))
    if path_xyz is not None and len(path_xyz) > 0:
        pts = np.asarray(path_xyz, dtype=np.float64)
        path_px = [_to_px(float(p[0]), float(p[2]), origin, ppm) for p in pts]
        cv2.polylines(img, [np.array(path_px, dtype=np.int32)], False, (220, 30, 30), 2, cv2.LINE_AA)
        cv2.circle(img, path_px[0], 6, (20, 170, 40), -1)
        cv2.circle(img, path_px[-1], 6, (220, 30, 30), -1)
    return img


def _opening_line(
    img: NDArray[np.uint8],
    pos: tuple[float, float],
    width: float,
    axis: str,
    origin: tuple[float, float],
    ppm: float,
    colour: tuple[int, int, int],
    thickness: int,
) -> None:
    x, z = pos
    a = (x - width / 2.0, z) if axis == "x" else (x, z - width / 2.0)
    b = (x + width / 2.0, z) if axis == "x" else (x, z + width / 2.0)
    cv2.line(img, _to_px(*a, origin, ppm), _to_px(*b, origin, ppm), colour, thickness)


#: room-name font scales, largest first: a name that does not fit its room at 0.5 is broken onto two
#: lines, then drawn smaller (small rooms on small-scale maps)
_ROOM_LABEL_SCALES = (0.5, 0.45, 0.4, 0.35, 0.3)


def _line_height(scale: float) -> int:
    (_, th), base = cv2.getTextSize("Hg", cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    return th + base + 1


def _fits(lines: list[str], scale: float, box_px: tuple[float, float]) -> bool:
    width = max(cv2.getTextSize(t, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0][0] for t in lines)
    return width <= box_px[0] and _line_height(scale) * len(lines) <= box_px[1]


def _fit_label(text: str, box_px: tuple[float, float]) -> tuple[float, list[str], bool]:
    """How ``text`` is drawn in a room of ``box_px`` (width, height) pixels: font scale, lines and
    whether upright. The largest scale at which it fits upright on one line, else on two (split at
    the middle space), down to the next-to-smallest scale; then turned along the room on one line
    (a hallway); then upright at the smallest scale; the smallest two-line form when nothing fits."""
    words = text.split(" ")
    splits = [[text]]
    if len(words) > 1:
        mid = min(
            range(1, len(words)), key=lambda k: abs(len(" ".join(words[:k])) - len(" ".join(words[k:])))
        )
        splits.append([" ".join(words[:mid]), " ".join(words[mid:])])
    for scale in _ROOM_LABEL_SCALES[:-1]:
        for lines in splits:
            if _fits(lines, scale, box_px):
                return scale, lines, True
    if box_px[1] > box_px[0]:
        for scale in _ROOM_LABEL_SCALES:
            if _fits([text], scale, (box_px[1], box_px[0])):
                return scale, [text], False
    smallest = _ROOM_LABEL_SCALES[-1]
    for lines in splits:
        if _fits(lines, smallest, box_px):
            return smallest, lines, True
    return smallest, splits[-1], True


def _room_label(img: NDArray[np.uint8], lines: list[str], centre: tuple[int, int], scale: float) -> None:
    step = _line_height(scale)
    for i, line in enumerate(lines):
        dy = round((i - (len(lines) - 1) / 2) * step)
        _label(img, line, (centre[0], centre[1] + dy), scale, (20, 20, 20))


def _label(
    img: NDArray[np.uint8], text: str, centre: tuple[int, int], scale: float, colour: tuple[int, int, int]
) -> None:
    (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    org = (centre[0] - tw // 2, centre[1] + th // 2)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 3, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)
