"""The furniture catalogue of the generated houses: per room kind, the templates the placer in
:mod:`evals.world.house` draws from, and the piece that defines each room kind.

A template gives a category, ``(w, h, d)`` size ranges in metres (``w`` along the wall it stands
against), a placement rule (:data:`Placement`: against a ``wall``, in the ``center``, in a
``corner``, ``beside`` / ``around`` / ``on`` its ``parent`` piece, or ``hang`` on a wall with its
centre ``lift`` metres up), the materials and colours to draw from, a count range and the
probability that the room gets it at all. Placement itself (overlaps, door zones, windows) is
:mod:`evals.world.house`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from evals.world.layouts import RoomKind

Placement = Literal["wall", "center", "corner", "beside", "around", "on", "hang"]


@dataclass(frozen=True)
class Template:
    category: str
    size: tuple[tuple[float, float], tuple[float, float], tuple[float, float]]  # (w, h, d) ranges
    placement: Placement
    materials: tuple[str, ...]
    colours: tuple[str, ...]
    count: tuple[int, int] = (1, 1)
    parent: str | None = None  # category this one goes beside / around / on
    probability: float = 1.0
    lift: float = 0.0  # bottom height for hanging objects (centre height for "hang")


_WOODS = ("brown", "dark brown", "beige", "white", "black")
_SOFT = (
    "grey",
    "blue",
    "beige",
    "green",
    "red",
    "navy",
    "teal",
    "brown",
    "cream",
    "purple",
    "yellow",
    "orange",
)
_APPL = ("white", "silver", "black", "grey")
_ART = ("red", "blue", "yellow", "green", "orange", "purple", "teal", "pink")

_T = Template
TEMPLATES: dict[RoomKind, tuple[Template, ...]] = {
    "living room": (
        _T("sofa", ((1.8, 2.4), (0.8, 0.9), (0.85, 0.95)), "wall", ("fabric", "leather"), _SOFT),
        _T("tv stand", ((1.2, 1.8), (0.45, 0.55), (0.4, 0.5)), "wall", ("wood",), _WOODS),
        _T("tv", ((1.0, 1.4), (0.6, 0.8), (0.06, 0.08)), "on", ("plastic",), ("black",), parent="tv stand"),
        _T("armchair", ((0.8, 0.95), (0.8, 0.95), (0.8, 0.9)), "wall", ("fabric", "leather"), _SOFT, (1, 2)),
        _T("coffee table", ((0.9, 1.2), (0.4, 0.45), (0.5, 0.7)), "center", ("wood", "glass"), _WOODS),
        _T("rug", ((2.0, 2.8), (0.01, 0.01), (1.5, 2.0)), "center", ("carpet",), _SOFT),
        _T("bookshelf", ((0.8, 1.2), (1.8, 2.0), (0.3, 0.38)), "wall", ("wood",), _WOODS, probability=0.8),
        _T("plant", ((0.4, 0.55), (0.9, 1.4), (0.4, 0.55)), "corner", ("ceramic",), ("green",), (1, 2)),
        _T("floor lamp", ((0.35, 0.45), (1.5, 1.7), (0.35, 0.45)), "corner", ("metal",), ("black", "silver")),
        _T(
            "piano",
            ((1.4, 1.55), (1.2, 1.3), (0.55, 0.62)),
            "wall",
            ("wood",),
            ("black", "dark brown", "white"),
            probability=0.35,
        ),
        _T("painting", ((0.6, 1.2), (0.5, 0.9), (0.03, 0.04)), "hang", ("wood",), _ART, (1, 2), lift=1.6),
    ),
    "bedroom": (
        _T("bed", ((1.4, 1.8), (0.95, 1.1), (2.0, 2.1)), "wall", ("wood", "fabric"), _SOFT),
        _T("nightstand", ((0.45, 0.55), (0.5, 0.6), (0.4, 0.45)), "beside", ("wood",), _WOODS, (2, 2), "bed"),
        _T(
            "table lamp",
            ((0.25, 0.3), (0.45, 0.55), (0.25, 0.3)),
            "on",
            ("ceramic", "metal"),
            _SOFT,
            parent="nightstand",
        ),
        _T("wardrobe", ((1.0, 1.6), (1.9, 2.1), (0.55, 0.62)), "wall", ("wood",), _WOODS),
        _T("dresser", ((0.9, 1.3), (0.8, 0.95), (0.45, 0.5)), "wall", ("wood",), _WOODS, probability=0.7),
        _T(
            "mirror",
            ((0.5, 0.7), (0.8, 1.1), (0.03, 0.04)),
            "hang",
            ("glass",),
            ("silver",),
            probability=0.5,
            lift=1.45,
        ),
        _T("rug", ((1.6, 2.2), (0.01, 0.01), (1.2, 1.6)), "center", ("carpet",), _SOFT, probability=0.6),
        _T("painting", ((0.5, 1.0), (0.4, 0.8), (0.03, 0.04)), "hang", ("wood",), _ART, lift=1.6),
        _T(
            "plant",
            ((0.35, 0.45), (0.6, 1.0), (0.35, 0.45)),
            "corner",
            ("ceramic",),
            ("green",),
            probability=0.5,
        ),
    ),
    "kitchen": (
        _T(
            "counter",
            ((1.6, 2.4), (0.9, 0.92), (0.6, 0.62)),
            "wall",
            ("marble", "wood", "stone"),
            _APPL + _WOODS,
        ),
        _T("sink", ((0.8, 1.0), (0.9, 0.92), (0.6, 0.62)), "wall", ("metal",), ("silver", "white")),
        _T("stove", ((0.6, 0.76), (0.9, 0.92), (0.6, 0.62)), "wall", ("metal",), _APPL),
        _T("fridge", ((0.7, 0.9), (1.75, 1.9), (0.65, 0.72)), "wall", ("metal",), _APPL),
        _T(
            "cabinet",
            ((0.8, 1.2), (0.7, 0.8), (0.35, 0.4)),
            "hang",
            ("wood",),
            (*_WOODS, "white"),
            lift=1.85,
        ),
        _T("table", ((1.0, 1.3), (0.74, 0.76), (0.7, 0.85)), "center", ("wood",), _WOODS, probability=0.6),
        _T("chair", ((0.42, 0.48), (0.85, 0.95), (0.45, 0.5)), "around", ("wood",), _WOODS, (2, 4), "table"),
        _T(
            "plant",
            ((0.25, 0.35), (0.4, 0.6), (0.25, 0.35)),
            "corner",
            ("ceramic",),
            ("green",),
            probability=0.4,
        ),
    ),
    "dining room": (
        _T(
            "dining table",
            ((1.5, 2.0), (0.74, 0.76), (0.9, 1.0)),
            "center",
            ("wood", "glass", "marble"),
            _WOODS,
        ),
        _T(
            "chair",
            ((0.42, 0.48), (0.85, 0.95), (0.45, 0.5)),
            "around",
            ("wood", "fabric"),
            _WOODS + _SOFT,
            (4, 6),
            "dining table",
        ),
        _T("cabinet", ((1.2, 1.8), (0.8, 0.9), (0.45, 0.5)), "wall", ("wood",), _WOODS),
        _T("painting", ((0.8, 1.4), (0.6, 0.9), (0.03, 0.04)), "hang", ("wood",), _ART, lift=1.6),
        _T("plant", ((0.4, 0.55), (0.9, 1.4), (0.4, 0.55)), "corner", ("ceramic", "wicker"), ("green",)),
        _T("rug", ((2.2, 3.0), (0.01, 0.01), (1.8, 2.2)), "center", ("carpet",), _SOFT, probability=0.4),
    ),
    "office": (
        _T("desk", ((1.2, 1.6), (0.74, 0.76), (0.6, 0.75)), "wall", ("wood", "metal"), _WOODS),
        _T(
            "office chair",
            ((0.55, 0.65), (0.95, 1.1), (0.55, 0.65)),
            "around",
            ("fabric", "leather"),
            ("black", "grey", "blue"),
            parent="desk",
        ),
        _T("bookshelf", ((0.8, 1.2), (1.8, 2.0), (0.3, 0.38)), "wall", ("wood",), _WOODS, (1, 2)),
        _T(
            "table lamp",
            ((0.2, 0.28), (0.4, 0.5), (0.2, 0.28)),
            "on",
            ("metal",),
            ("black", "silver", "green"),
            parent="desk",
        ),
        _T(
            "armchair",
            ((0.8, 0.9), (0.8, 0.9), (0.8, 0.9)),
            "corner",
            ("leather", "fabric"),
            _SOFT,
            probability=0.5,
        ),
        _T("plant", ((0.35, 0.45), (0.7, 1.1), (0.35, 0.45)), "corner", ("ceramic",), ("green",)),
        _T("painting", ((0.5, 0.9), (0.4, 0.7), (0.03, 0.04)), "hang", ("wood",), _ART, lift=1.6),
    ),
    "bathroom": (
        _T("toilet", ((0.38, 0.42), (0.75, 0.8), (0.65, 0.72)), "wall", ("ceramic",), ("white",)),
        _T("sink", ((0.6, 0.8), (0.85, 0.9), (0.45, 0.5)), "wall", ("ceramic", "marble"), ("white", "cream")),
        _T(
            "mirror",
            ((0.5, 0.7), (0.6, 0.8), (0.03, 0.04)),
            "hang",
            ("glass",),
            ("silver",),
            lift=1.55,
            parent="sink",
        ),
        _T(
            "bathtub",
            ((1.5, 1.7), (0.55, 0.6), (0.7, 0.8)),
            "wall",
            ("ceramic",),
            ("white",),
            probability=0.6,
        ),
        _T("shower", ((0.85, 0.95), (2.0, 2.0), (0.85, 0.95)), "corner", ("glass",), ("light blue",)),
        _T(
            "towel rack",
            ((0.5, 0.6), (0.9, 1.0), (0.15, 0.2)),
            "wall",
            ("metal",),
            ("silver",),
            probability=0.6,
        ),
    ),
    "laundry room": (
        _T(
            "washing machine",
            ((0.6, 0.62), (0.85, 0.88), (0.6, 0.62)),
            "wall",
            ("metal",),
            ("white", "silver"),
        ),
        _T(
            "dryer",
            ((0.6, 0.62), (0.85, 0.88), (0.6, 0.62)),
            "wall",
            ("metal",),
            ("white", "silver"),
            probability=0.7,
        ),
        _T("cabinet", ((0.8, 1.2), (1.8, 2.0), (0.4, 0.5)), "wall", ("wood",), (*_WOODS, "white")),
        _T(
            "laundry basket",
            ((0.4, 0.5), (0.5, 0.6), (0.35, 0.45)),
            "corner",
            ("wicker", "plastic"),
            ("beige", "white", "blue"),
        ),
        _T("sink", ((0.5, 0.6), (0.85, 0.9), (0.45, 0.5)), "wall", ("ceramic",), ("white",), probability=0.5),
    ),
    "entryway": (
        _T("bench", ((1.0, 1.3), (0.45, 0.5), (0.38, 0.45)), "wall", ("wood",), _WOODS),
        _T("shoe rack", ((0.7, 0.9), (0.5, 0.8), (0.3, 0.35)), "wall", ("wood", "metal"), _WOODS),
        _T("coat rack", ((0.4, 0.5), (1.7, 1.8), (0.4, 0.5)), "corner", ("wood", "metal"), _WOODS),
        _T("mirror", ((0.5, 0.7), (0.9, 1.2), (0.03, 0.04)), "hang", ("glass",), ("silver",), lift=1.5),
        _T(
            "plant",
            ((0.35, 0.45), (0.7, 1.1), (0.35, 0.45)),
            "corner",
            ("ceramic",),
            ("green",),
            probability=0.7,
        ),
        _T("rug", ((1.0, 1.4), (0.01, 0.01), (0.7, 1.0)), "center", ("carpet",), _SOFT),
    ),
    "hallway": (
        _T("painting", ((0.6, 1.0), (0.5, 0.8), (0.03, 0.04)), "hang", ("wood",), _ART, (1, 3), lift=1.6),
        _T(
            "plant",
            ((0.35, 0.45), (0.7, 1.1), (0.35, 0.45)),
            "corner",
            ("ceramic",),
            ("green",),
            probability=0.7,
        ),
        _T("cabinet", ((0.8, 1.1), (0.8, 0.9), (0.3, 0.35)), "wall", ("wood",), _WOODS, probability=0.5),
    ),
}

#: every furniture category the generator can place
CATEGORIES: tuple[str, ...] = tuple(sorted({t.category for ts in TEMPLATES.values() for t in ts}))

#: the piece that makes a room what it is; a plan where one does not fit is drawn again
DEFINING_PIECES: dict[RoomKind, str] = {
    "bedroom": "bed",
    "bathroom": "toilet",
    "living room": "sofa",
    "kitchen": "counter",
    "dining room": "dining table",
    "office": "desk",
}
