"""The visible parts of each furniture category: boxes, cylinders and ellipsoids in the object frame.

An object's frame is centred on its bounding box; ``x`` is its width, ``y`` up, ``z`` its depth with
the front at ``+z`` (see :mod:`evals.world.house`). Parts stay inside the bounding box (up to a
few millimetres of trim, and a faucet above a sink), so the collision footprint is what the camera sees.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from evals.world.spec import COLOURS, FurnitureObject

Shape = Literal["box", "cylinder", "ellipsoid"]
RGB = tuple[float, float, float]


@dataclass(frozen=True)
class Part:
    """One geom: ``centre`` in the object frame; ``half`` half-extents (cylinders: radius, half height).

    Cylinders stand along ``y``; ``axis_z`` lays one along ``z`` (a washing-machine door). Glass is
    drawn opaque (frosted), so depth and segmentation agree with what the RGB shows.
    """

    shape: Shape
    centre: tuple[float, float, float]
    half: tuple[float, float, float]
    rgb: RGB
    material: str
    axis_z: bool = False
    alpha: float = 1.0
    emission: float = 0.0


def _shade(rgb: RGB, k: float) -> RGB:
    return (min(1.0, rgb[0] * k), min(1.0, rgb[1] * k), min(1.0, rgb[2] * k))


_WHITE = COLOURS["white"]
_BLACK = COLOURS["black"]
_METAL = COLOURS["silver"]
_DARK = COLOURS["dark grey"]


class _Builder:
    def __init__(self, obj: FurnitureObject) -> None:
        self.obj = obj
        self.w, self.h, self.d = obj.size
        self.hx, self.hy, self.hz = self.w / 2.0, self.h / 2.0, self.d / 2.0
        self.rgb = COLOURS[obj.colour]
        self.mat = obj.material
        self.parts: list[Part] = []

    def box(
        self,
        x0: float,
        y0: float,
        z0: float,
        x1: float,
        y1: float,
        z1: float,
        rgb: RGB | None = None,
        material: str | None = None,
        alpha: float = 1.0,
        emission: float = 0.0,
    ) -> None:
        """A box given by corners measured from the bounding box's min corner (metres)."""
        cx, cy, cz = (x0 + x1) / 2.0 - self.hx, (y0 + y1) / 2.0 - self.hy, (z0 + z1) / 2.0 - self.hz
        half = (abs(x1 - x0) / 2.0, abs(y1 - y0) / 2.0, abs(z1 - z0) / 2.0)
        self.parts.append(
            Part(
                "box",
                (cx, cy, cz),
                half,
                rgb or self.rgb,
                material or self.mat,
                alpha=alpha,
                emission=emission,
            )
        )

    def cyl(
        self,
        x: float,
        z: float,
        y0: float,
        y1: float,
        radius: float,
        rgb: RGB | None = None,
        material: str | None = None,
    ) -> None:
        """A vertical cylinder at ``(x, z)`` (from the min corner) from ``y0`` to ``y1``."""
        centre = (x - self.hx, (y0 + y1) / 2.0 - self.hy, z - self.hz)
        self.parts.append(
            Part("cylinder", centre, (radius, (y1 - y0) / 2.0, 0.0), rgb or self.rgb, material or self.mat)
        )

    def ellipsoid(
        self, x: float, y: float, z: float, rx: float, ry: float, rz: float, rgb: RGB, mat: str
    ) -> None:
        self.parts.append(Part("ellipsoid", (x - self.hx, y - self.hy, z - self.hz), (rx, ry, rz), rgb, mat))

    def legs(
        self, top_y: float, t: float = 0.05, rgb: RGB | None = None, material: str | None = None
    ) -> None:
        w, d = self.w, self.d
        for x0, z0 in ((0.0, 0.0), (w - t, 0.0), (0.0, d - t), (w - t, d - t)):
            self.box(x0, 0.0, z0, x0 + t, top_y, z0 + t, rgb, material)

    def handle(self, x: float, y: float, length: float = 0.12, vertical: bool = False) -> None:
        d = self.d
        if vertical:
            self.box(x - 0.01, y - length / 2, d - 0.001, x + 0.01, y + length / 2, d, _METAL, "metal")
        else:
            self.box(x - length / 2, y - 0.01, d - 0.001, x + length / 2, y + 0.01, d, _METAL, "metal")


def _seating(b: _Builder, arm: float) -> None:
    w, h, d = b.w, b.h, b.d
    seat_h = 0.45 * h
    b.box(0, 0.08, 0, w, seat_h, d)  # base
    b.box(arm, seat_h, 0.22 * d, w - arm, seat_h + 0.1, d, _shade(b.rgb, 1.12))  # cushion
    b.box(0, 0.08, 0, w, h, 0.22 * d)  # back
    b.box(0, 0.08, 0, arm, 0.68 * h, d)  # arms
    b.box(w - arm, 0.08, 0, w, 0.68 * h, d)
    for x in (0.05, w - 0.05):
        for z in (0.05, d - 0.05):
            b.cyl(x, z, 0.0, 0.08, 0.025, _DARK, "wood")


def _sofa(b: _Builder) -> None:
    _seating(b, 0.16)
    # seat cushions split in two or three
    n = 3 if b.w > 2.0 else 2
    for i in range(1, n):
        x = 0.16 + i * (b.w - 0.32) / n
        b.box(x - 0.005, 0.45 * b.h + 0.1, 0.22 * b.d, x + 0.005, 0.45 * b.h + 0.101, b.d, _shade(b.rgb, 0.7))


def _armchair(b: _Builder) -> None:
    _seating(b, 0.14)


def _bed(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    wood = COLOURS["dark brown"] if b.obj.colour not in ("brown", "dark brown") else COLOURS["beige"]
    b.box(0, 0.1, 0.08, w, 0.35, d, wood, "wood")  # frame
    b.box(0.03, 0.35, 0.1, w - 0.03, 0.55, d - 0.02, _WHITE, "fabric")  # mattress
    b.box(0.0, 0.5, 0.45 * d, w, 0.57, d, b.rgb, "fabric")  # blanket
    b.box(0, 0, 0, w, h, 0.08, wood, "wood")  # headboard
    for i in range(2 if w > 1.2 else 1):
        x0 = 0.1 + i * (w / 2.0) if w > 1.2 else 0.2
        b.box(
            x0,
            0.55,
            0.14,
            x0 + (w / 2.0 - 0.2 if w > 1.2 else w - 0.4),
            0.67,
            0.5,
            _shade(_WHITE, 0.95),
            "fabric",
        )
    for x in (0.02, w - 0.02):
        for z in (0.1, d - 0.02):
            b.box(x - 0.02, 0.0, z - 0.04, x + 0.02, 0.1, z, wood, "wood")


def _drawers(b: _Builder, n: int, y0: float = 0.06) -> None:
    w, h, d = b.w, b.h, b.d
    b.box(0, y0, 0, w, h, d - 0.02)  # body
    b.box(0.0, 0.0, 0.04, w, y0, d - 0.06, _DARK, "wood")  # plinth
    step = (h - y0 - 0.04) / n
    for i in range(n):
        ya = y0 + 0.02 + i * step
        b.box(0.02, ya + 0.01, d - 0.02, w - 0.02, ya + step - 0.01, d, _shade(b.rgb, 1.1))
        b.handle(w / 2.0, ya + step / 2.0)


def _nightstand(b: _Builder) -> None:
    _drawers(b, 2)


def _dresser(b: _Builder) -> None:
    _drawers(b, 3)


def _cabinet(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    floor = b.obj.position[1] - h / 2.0 < 0.05
    y0 = 0.06 if floor else 0.0
    b.box(0, y0, 0, w, h, d - 0.02)
    if floor:
        b.box(0.0, 0.0, 0.04, w, y0, d - 0.06, _DARK, "wood")
    n = max(1, round(w / 0.5))
    for i in range(n):
        xa = i * w / n
        b.box(xa + 0.015, y0 + 0.02, d - 0.02, xa + w / n - 0.015, h - 0.02, d, _shade(b.rgb, 1.1))
        b.handle(xa + (w / n - 0.06 if i % 2 == 0 else 0.06), h * 0.5 if floor else 0.1, 0.1, vertical=True)


def _wardrobe(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    b.box(0, 0.05, 0, w, h, d - 0.02)
    b.box(0.0, 0.0, 0.04, w, 0.05, d - 0.06, _DARK, "wood")
    for xa, xb in ((0.01, w / 2.0 - 0.005), (w / 2.0 + 0.005, w - 0.01)):
        b.box(xa, 0.07, d - 0.02, xb, h - 0.03, d, _shade(b.rgb, 1.08))
    b.handle(w / 2.0 - 0.05, h * 0.52, 0.3, vertical=True)
    b.handle(w / 2.0 + 0.05, h * 0.52, 0.3, vertical=True)


_BOOK_COLOURS = ("red", "blue", "green", "yellow", "navy", "cream", "orange", "teal", "purple", "black")


def _bookshelf(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    t = 0.025
    b.box(0, 0, 0, w, h, 0.01)  # back
    b.box(0, 0, 0, t, h, d)
    b.box(w - t, 0, 0, w, h, d)
    n = 5
    for i in range(n + 1):
        y = i * (h - t) / n
        b.box(t, y, 0, w - t, y + t, d)
    # books: a deterministic pattern from the object id
    k = b.obj.id * 7 + 3
    for i in range(n):
        y = i * (h - t) / n + t
        shelf_h = (h - t) / n - t
        x = t + 0.01
        while x < w - t - 0.06:
            k = (k * 1103515245 + 12345) % (2**31)
            bw = 0.025 + (k % 5) * 0.008
            bh = shelf_h * (0.6 + ((k >> 4) % 4) * 0.09)
            if (k >> 9) % 7 == 0:
                x += 0.08  # a gap
                continue
            colour = COLOURS[_BOOK_COLOURS[(k >> 12) % len(_BOOK_COLOURS)]]
            b.box(x, y, 0.03, min(x + bw, w - t - 0.005), y + bh, d - 0.03, colour, "plastic")
            x += bw + 0.003


def _table(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    b.box(0, h - 0.04, 0, w, h, d)
    b.legs(h - 0.04, 0.05 if w > 1.0 else 0.04)


def _coffee_table(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    glass = b.mat == "glass"
    b.box(0, h - 0.03, 0, w, h, d)
    frame = COLOURS["dark brown"] if glass else b.rgb
    b.legs(h - 0.03, 0.04, frame, "wood")
    b.box(0.04, 0.12, 0.04, w - 0.04, 0.14, d - 0.04, frame, "wood")  # lower shelf


def _desk(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    b.box(0, h - 0.04, 0, w, h, d)
    b.box(0, 0, 0, 0.04, h - 0.04, d)
    b.box(w - 0.45, 0, 0.02, w, h - 0.04, d)  # drawer pedestal
    for i in range(3):
        ya = 0.05 + i * (h - 0.12) / 3
        b.box(
            w - 0.44, ya + 0.01, d - 0.002, w - 0.01, ya + (h - 0.12) / 3 - 0.01, d + 0.0, _shade(b.rgb, 1.1)
        )
    b.box(0.04, h - 0.5, 0, w - 0.45, h - 0.04, 0.03)  # modesty panel


def _chair(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    seat = 0.46
    b.box(0, seat - 0.05, 0, w, seat, d)
    b.legs(seat - 0.05, 0.035)
    b.box(0, seat, 0, w, h, 0.04)
    if b.mat == "fabric":
        b.box(0.02, seat, 0.05, w - 0.02, seat + 0.04, d - 0.02, _shade(b.rgb, 1.1))


def _office_chair(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    seat = 0.5
    cx, cz = w / 2.0, d / 2.0
    b.box(cx - 0.3, 0.0, cz - 0.02, cx + 0.3, 0.05, cz + 0.02, _DARK, "metal")
    b.box(cx - 0.02, 0.0, cz - 0.3, cx + 0.02, 0.05, cz + 0.3, _DARK, "metal")
    b.cyl(cx, cz, 0.05, seat - 0.06, 0.03, _METAL, "metal")
    b.box(0.03, seat - 0.08, 0.05, w - 0.03, seat, d - 0.03)
    b.box(0.06, seat + 0.05, 0.02, w - 0.06, h, 0.07)
    b.box(cx - 0.03, seat - 0.05, 0.02, cx + 0.03, seat + 0.05, 0.05, _DARK, "metal")


def _tv(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    b.box(0, 0.08, 0, w, h, d)
    b.box(0.02, 0.1, d - 0.002, w - 0.02, h - 0.02, d, (0.05, 0.07, 0.12), "glass", emission=0.05)
    b.box(w / 2.0 - 0.15, 0.0, 0.0, w / 2.0 + 0.15, 0.02, d, _DARK, "metal")
    b.box(w / 2.0 - 0.03, 0.02, d / 2.0 - 0.01, w / 2.0 + 0.03, 0.1, d / 2.0 + 0.01, _DARK, "metal")


def _tv_stand(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    b.box(0, 0.05, 0, w, h, d)
    b.box(0.02, 0.0, 0.04, w - 0.02, 0.05, d - 0.04, _DARK, "wood")
    b.box(0.03, 0.08, d - 0.002, w / 2.0 - 0.01, h - 0.03, d, _shade(b.rgb, 0.75))
    b.box(w / 2.0 + 0.01, 0.08, d - 0.002, w - 0.03, h - 0.03, d, _shade(b.rgb, 0.75))


def _plant(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    pot_h = min(0.35, 0.32 * h)
    pot_rgb = COLOURS["white"] if b.obj.id % 3 == 0 else COLOURS["orange"] if b.obj.id % 3 == 1 else _DARK
    b.cyl(w / 2, d / 2, 0.0, pot_h, 0.38 * min(w, d), _shade(pot_rgb, 0.9), "ceramic")
    leaf = COLOURS["green"]
    b.cyl(w / 2, d / 2, pot_h, pot_h + 0.25 * (h - pot_h), 0.015, COLOURS["brown"], "wood")
    fy = pot_h + 0.6 * (h - pot_h)
    b.ellipsoid(w / 2, fy, d / 2, w / 2 - 0.01, (h - pot_h) * 0.4, d / 2 - 0.01, leaf, "fabric")
    b.ellipsoid(
        w * 0.4, fy + 0.1 * h, d * 0.55, w * 0.3, (h - pot_h) * 0.28, d * 0.3, _shade(leaf, 1.25), "fabric"
    )


def _floor_lamp(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    b.cyl(w / 2, d / 2, 0.0, 0.03, 0.15, b.rgb, "metal")
    b.cyl(w / 2, d / 2, 0.03, h - 0.3, 0.015, b.rgb, "metal")
    b.cyl(w / 2, d / 2, h - 0.32, h, min(w, d) / 2 - 0.01, COLOURS["cream"], "fabric")


def _table_lamp(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    b.cyl(w / 2, d / 2, 0.0, 0.5 * h, 0.3 * min(w, d), b.rgb, b.mat)
    b.cyl(w / 2, d / 2, 0.5 * h, h, min(w, d) / 2 - 0.005, COLOURS["cream"], "fabric")


def _rug(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    b.box(0, 0, 0, w, h, d)
    b.box(0.12, h, 0.12, w - 0.12, h + 0.0005, d - 0.12, _shade(b.rgb, 0.75))
    b.box(0.2, h + 0.0005, 0.2, w - 0.2, h + 0.001, d - 0.2, _shade(b.rgb, 1.15))


def _piano(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    b.box(0, 0, 0, w, h, 0.35 * d)  # upright body
    b.box(0, 0.6, 0.35 * d, w, 0.72, d)  # keybed
    b.box(0.05, 0.72, 0.35 * d, w - 0.05, 0.74, d - 0.02, _WHITE, "plastic")  # keys
    n = int((w - 0.1) / 0.035)
    for i in range(n):
        if i % 7 in (0, 1, 3, 4, 5):
            x = 0.05 + i * 0.035 + 0.024
            b.box(x, 0.74, 0.35 * d, x + 0.018, 0.755, 0.35 * d + 0.09, _BLACK, "plastic")
    b.box(0, 0, 0.35 * d, 0.05, 0.6, d)
    b.box(w - 0.05, 0, 0.35 * d, w, 0.6, d)


def _bench(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    b.box(0, h - 0.05, 0, w, h, d)
    b.box(0, 0, 0, 0.05, h - 0.05, d)
    b.box(w - 0.05, 0, 0, w, h - 0.05, d)
    b.box(0.05, 0.1, 0.05, w - 0.05, 0.12, d - 0.05)


def _shoe_rack(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    b.box(0, 0, 0, 0.03, h, d)
    b.box(w - 0.03, 0, 0, w, h, d)
    for i in range(3):
        y = 0.05 + i * (h - 0.08) / 2
        b.box(0.03, y, 0, w - 0.03, y + 0.02, d)
    shoe = COLOURS["black"] if b.obj.id % 2 else COLOURS["brown"]
    for i in range(int((w - 0.1) / 0.2)):
        b.box(0.06 + i * 0.2, 0.07, 0.03, 0.16 + i * 0.2, 0.15, d - 0.02, shoe, "leather")


def _coat_rack(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    b.cyl(w / 2, d / 2, 0.0, 0.03, min(w, d) / 2 - 0.01, b.rgb, b.mat)
    b.cyl(w / 2, d / 2, 0.03, h, 0.02, b.rgb, b.mat)
    coat = COLOURS["navy"] if b.obj.id % 2 else COLOURS["olive"]
    b.box(w / 2 - 0.18, h - 0.9, d / 2 + 0.02, w / 2 + 0.02, h - 0.1, d / 2 + 0.12, coat, "fabric")


def _fridge(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    b.box(0, 0, 0, w, h, d - 0.03)
    b.box(0.005, 0.02, d - 0.03, w - 0.005, 0.62 * h - 0.005, d, _shade(b.rgb, 1.05))
    b.box(0.005, 0.62 * h + 0.005, d - 0.03, w - 0.005, h - 0.01, d, _shade(b.rgb, 1.05))
    b.handle(w - 0.08, 0.62 * h - 0.25, 0.3, vertical=True)
    b.handle(w - 0.08, 0.62 * h + 0.2, 0.2, vertical=True)


def _stove(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    b.box(0, 0, 0, w, h - 0.03, d)
    b.box(0, h - 0.03, 0, w, h, d, _BLACK, "glass")
    for x, z in ((0.28, 0.3), (0.72, 0.3), (0.28, 0.72), (0.72, 0.72)):
        b.cyl(x * w, z * d, h, h + 0.005, 0.09, _DARK, "metal")
    b.box(0.06, 0.12, d - 0.002, w - 0.06, h - 0.2, d, (0.1, 0.1, 0.12), "glass")
    b.handle(w / 2.0, h - 0.15, w - 0.2)


def _counter(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    top_rgb = COLOURS["white"] if b.mat == "marble" else COLOURS["dark grey"] if b.mat == "stone" else b.rgb
    body = COLOURS["white"] if b.obj.colour in ("black", "dark brown") else b.rgb
    b.box(0, 0.08, 0, w, h - 0.04, d - 0.03, body, "wood")
    b.box(0.0, 0.0, 0.04, w, 0.08, d - 0.08, _DARK, "wood")
    b.box(0, h - 0.04, 0, w, h, d, top_rgb, b.mat)
    n = max(1, round(w / 0.6))
    for i in range(n):
        xa = i * w / n
        b.box(xa + 0.01, 0.1, d - 0.03, xa + w / n - 0.01, h - 0.06, d - 0.005, _shade(body, 1.08), "wood")
        b.handle(xa + w / n / 2.0, h - 0.14, 0.14)


def _sink(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    cabinet = COLOURS["white"] if b.mat == "metal" else COLOURS["beige"]
    b.box(0, 0.08, 0, w, h - 0.04, d - 0.03, cabinet, "wood")
    b.box(0, 0.0, 0.04, w, 0.08, d - 0.08, _DARK, "wood")
    top = COLOURS["grey"] if b.mat == "metal" else b.rgb
    b.box(0, h - 0.04, 0, w, h, d, top, "stone" if b.mat == "metal" else b.mat)
    b.box(0.12, h, 0.12, w - 0.12, h + 0.006, d - 0.08, _shade(b.rgb, 0.85), b.mat)  # basin rim
    b.box(0.17, h + 0.006, 0.17, w - 0.17, h + 0.008, d - 0.13, _shade(b.rgb, 0.6), b.mat)  # basin
    b.cyl(w / 2.0, 0.06, h, h + 0.25, 0.015, _METAL, "metal")  # faucet
    b.box(w / 2.0 - 0.015, h + 0.22, 0.06, w / 2.0 + 0.015, h + 0.25, 0.2, _METAL, "metal")
    b.box(0.02, 0.12, d - 0.03, w / 2.0 - 0.01, h - 0.07, d, _shade(cabinet, 1.06), "wood")
    b.box(w / 2.0 + 0.01, 0.12, d - 0.03, w - 0.02, h - 0.07, d, _shade(cabinet, 1.06), "wood")


def _toilet(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    b.box(0, 0.4, 0, w, h, 0.2)  # tank
    b.box(0.1, 0.0, 0.15, w - 0.1, 0.35, d - 0.2)  # pedestal
    b.ellipsoid(
        w / 2.0, 0.36, 0.2 + (d - 0.2) / 2.0, w / 2.0 - 0.01, 0.05, (d - 0.2) / 2.0 - 0.01, b.rgb, b.mat
    )
    b.box(0.02, 0.41, 0.21, w - 0.02, 0.43, d - 0.01, _shade(b.rgb, 0.96))  # seat
    b.box(w / 2.0 - 0.04, h - 0.01, 0.05, w / 2.0 + 0.04, h, 0.1, _METAL, "metal")


def _bathtub(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    t = 0.07
    b.box(0, 0, 0, w, 0.1, d)
    b.box(0, 0, 0, w, h, t)
    b.box(0, 0, d - t, w, h, d)
    b.box(0, 0, 0, t, h, d)
    b.box(w - t, 0, 0, w, h, d)
    b.box(t, 0.1, t, w - t, 0.14, d - t, (0.72, 0.85, 0.92), "glass")  # a little water
    b.cyl(0.15, d / 2.0, h, h + 0.12, 0.015, _METAL, "metal")


def _shower(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    b.box(0, 0, 0, w, 0.08, d, _WHITE, "ceramic")
    glass = (0.75, 0.88, 0.95)
    b.box(0, 0.08, d - 0.01, w, h, d, glass, "glass")
    b.box(w - 0.01, 0.08, 0, w, h, d - 0.01, glass, "glass")
    b.box(0.0, h - 0.03, d - 0.02, w, h, d, _METAL, "metal")
    b.cyl(0.08, 0.08, 0.08, h - 0.1, 0.012, _METAL, "metal")
    b.cyl(0.2, 0.2, h - 0.12, h - 0.1, 0.07, _METAL, "metal")


def _washer(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    b.box(0, 0, 0, w, h, d - 0.01)
    b.box(0.01, h - 0.12, d - 0.012, w - 0.01, h - 0.02, d, _shade(b.rgb, 0.9))
    b.parts.append(
        Part("cylinder", (0.0, -0.05, b.hz - 0.004), (0.2, 0.006, 0.0), _DARK, "glass", axis_z=True)
    )
    b.parts.append(
        Part(
            "cylinder",
            (0.0, -0.05, b.hz - 0.002),
            (0.15, 0.006, 0.0),
            (0.25, 0.3, 0.38),
            "glass",
            axis_z=True,
        )
    )


def _laundry_basket(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    b.box(0, 0, 0, w, h, d)
    b.box(0.03, h, 0.03, w - 0.03, h + 0.0, d - 0.03, _shade(b.rgb, 0.6))
    b.box(0.05, h - 0.1, 0.05, w - 0.05, h - 0.02, d - 0.05, COLOURS["light blue"], "fabric")


def _towel_rack(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    b.box(0, 0, d / 2 - 0.01, 0.02, h, d / 2 + 0.01, _METAL, "metal")
    b.box(w - 0.02, 0, d / 2 - 0.01, w, h, d / 2 + 0.01, _METAL, "metal")
    b.box(0, h - 0.03, d / 2 - 0.01, w, h - 0.01, d / 2 + 0.01, _METAL, "metal")
    towel = COLOURS["teal"] if b.obj.id % 2 else COLOURS["cream"]
    b.box(0.05, h - 0.55, 0.0, w - 0.05, h - 0.01, d, towel, "fabric")


def _painting(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    frame = COLOURS["dark brown"] if b.obj.id % 2 else COLOURS["black"]
    b.box(0, 0, 0, w, h, d, frame, "wood")
    b.box(0.04, 0.04, d, w - 0.04, h - 0.04, d + 0.001, _WHITE, "plaster")
    # an abstract picture: a few coloured blocks, deterministic per object
    k = b.obj.id * 31 + 11
    palette = ("red", "blue", "yellow", "green", "orange", "purple", "teal", "pink", "navy", "cream")
    b.box(0.06, 0.06, d + 0.001, w - 0.06, h - 0.06, d + 0.002, b.rgb, "fabric")
    for _ in range(4):
        k = (k * 1103515245 + 12345) % (2**31)
        x0 = 0.06 + (k % 100) / 100.0 * (w - 0.3)
        y0 = 0.06 + ((k >> 7) % 100) / 100.0 * (h - 0.3)
        colour = COLOURS[palette[(k >> 14) % len(palette)]]
        b.box(
            x0,
            y0,
            d + 0.002,
            min(w - 0.06, x0 + 0.1 + (k >> 3) % 20 / 100.0),
            min(h - 0.06, y0 + 0.1 + (k >> 5) % 20 / 100.0),
            d + 0.003,
            colour,
            "fabric",
        )


def _mirror(b: _Builder) -> None:
    w, h, d = b.w, b.h, b.d
    b.box(0, 0, 0, w, h, d, COLOURS["beige"], "wood")
    b.box(0.03, 0.03, d, w - 0.03, h - 0.03, d + 0.001, (0.78, 0.84, 0.88), "metal", emission=0.1)


_BUILDERS: dict[str, Callable[[_Builder], None]] = {
    "sofa": _sofa,
    "armchair": _armchair,
    "bed": _bed,
    "nightstand": _nightstand,
    "dresser": _dresser,
    "cabinet": _cabinet,
    "wardrobe": _wardrobe,
    "bookshelf": _bookshelf,
    "table": _table,
    "dining table": _table,
    "coffee table": _coffee_table,
    "desk": _desk,
    "chair": _chair,
    "office chair": _office_chair,
    "tv": _tv,
    "tv stand": _tv_stand,
    "plant": _plant,
    "floor lamp": _floor_lamp,
    "table lamp": _table_lamp,
    "rug": _rug,
    "piano": _piano,
    "bench": _bench,
    "shoe rack": _shoe_rack,
    "coat rack": _coat_rack,
    "fridge": _fridge,
    "stove": _stove,
    "counter": _counter,
    "sink": _sink,
    "toilet": _toilet,
    "bathtub": _bathtub,
    "shower": _shower,
    "washing machine": _washer,
    "dryer": _washer,
    "laundry basket": _laundry_basket,
    "towel rack": _towel_rack,
    "painting": _painting,
    "mirror": _mirror,
}


def object_parts(obj: FurnitureObject) -> list[Part]:
    """The geoms of one object in its own frame (``KeyError`` for an unknown category)."""
    b = _Builder(obj)
    _BUILDERS[obj.category](b)
    return b.parts
