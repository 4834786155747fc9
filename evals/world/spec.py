"""The house spec: rooms, doors, windows, wall pieces and furniture of one house as a frozen,
JSON-able pydantic model, with the world's constants, colour and material names and scene ids.

- :class:`HouseSpec`: ``spec.save(path)`` / ``HouseSpec.load(path)`` write and read JSON
  (``to_json`` / ``from_json`` for strings); :func:`evals.world.house.load_verified` also checks that
  the seed still rebuilds the stored house.
- :func:`scene_id_for_seed` / :func:`seed_from_scene_id`: ``"house_000123" <-> 123``.
- :func:`houses_dir_for` ``(episodes_path)``: the ``houses/`` directory beside an episode file.

Frames and units (Habitat's): metres; world ``y`` is up, the floor is ``y = 0``; the floor plan lives
in ``x`` (map column) and ``z`` (map row). A room is the axis-aligned box ``[x0, x1] x [z0, z1]``
between wall centre lines. Furniture has a pose ``(position, yaw_rad)``: ``position`` is the centre
of its bounding box in the world, ``size`` its full extents along its local ``(x, y, z)`` (width,
height, depth), its front faces local ``+z``, and ``yaw_rad`` (a multiple of 90 deg) turns it about
world ``+y``, so the front faces world ``(sin yaw, 0, cos yaw)``.

Scenes are assets: an episode file's houses are the spec files beside it
(``houses/house_NNNNNN.json``, see :func:`evals.world.house.house_from_scene_id`); the generator
only creates specs, and a spec keeps loading, rendering and navigating the same when the generator
changes (``generator_version`` says which generator wrote it).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, ValidationError

from evals.world.layouts import LayoutFamily, RoomKind

#: version of the generator; stored in the JSON so that a spec from another version is detected.
#: 2: two-row corridor houses only; 3: layout families (:mod:`evals.world.layouts`)
GENERATOR_VERSION = 3

Edge = Literal["north", "south", "west", "east"]
"""A room edge: north is ``z = z0``, south ``z = z1``, west ``x = x0``, east ``x = x1``."""

WALL_THICKNESS_M = 0.10
WALL_HEIGHT_M = 2.6
DOOR_HEIGHT_M = 2.1
SINGLE_DOOR_M = 0.9
DOUBLE_DOOR_M = 1.6
WINDOW_SILL_M = 0.9
WINDOW_TOP_M = 2.1
#: a free zone this deep in front of each door (both sides) holds no furniture
DOOR_CLEARANCE_M = 1.0
#: objects reaching below this height block the agent (its body is a 0.1 m cylinder up to here)
AGENT_BODY_HEIGHT_M = 1.5
HALF_T = WALL_THICKNESS_M / 2.0

#: colour names and their linear RGB in [0, 1]
COLOURS: dict[str, tuple[float, float, float]] = {
    "white": (0.92, 0.92, 0.90),
    "black": (0.08, 0.08, 0.09),
    "grey": (0.50, 0.50, 0.52),
    "dark grey": (0.27, 0.27, 0.29),
    "beige": (0.84, 0.76, 0.62),
    "brown": (0.45, 0.29, 0.16),
    "dark brown": (0.28, 0.17, 0.09),
    "red": (0.72, 0.14, 0.13),
    "orange": (0.88, 0.48, 0.16),
    "yellow": (0.92, 0.80, 0.25),
    "green": (0.25, 0.55, 0.27),
    "olive": (0.47, 0.49, 0.20),
    "teal": (0.12, 0.50, 0.52),
    "blue": (0.17, 0.33, 0.72),
    "navy": (0.10, 0.14, 0.36),
    "light blue": (0.56, 0.72, 0.88),
    "purple": (0.45, 0.25, 0.58),
    "pink": (0.90, 0.60, 0.68),
    "cream": (0.95, 0.91, 0.80),
    "silver": (0.75, 0.76, 0.78),
}
#: material names (each maps to a procedural texture in the renderer)
MATERIALS: tuple[str, ...] = (
    "wood",
    "fabric",
    "leather",
    "metal",
    "plastic",
    "ceramic",
    "glass",
    "marble",
    "stone",
    "wicker",
    "carpet",
    "tile",
    "wallpaper",
    "plaster",
    "parquet",
)


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Room(_Frozen):
    """A room: the box between its wall centre lines, with its surfaces' looks."""

    index: int
    kind: RoomKind
    name: str
    x0: float
    z0: float
    x1: float
    z1: float
    floor_material: str
    floor_colour: str
    wall_material: str
    wall_colour: str

    @property
    def interior(self) -> tuple[float, float, float, float]:
        """``(x0, z0, x1, z1)`` of the free floor inside the wall skins."""
        return (self.x0 + HALF_T, self.z0 + HALF_T, self.x1 - HALF_T, self.z1 - HALF_T)

    @property
    def center_xz(self) -> tuple[float, float]:
        return ((self.x0 + self.x1) / 2.0, (self.z0 + self.z1) / 2.0)

    @property
    def area_m2(self) -> float:
        return (self.x1 - self.x0) * (self.z1 - self.z0)


class Door(_Frozen):
    """A doorway (an opening without a leaf) between ``rooms[0]`` and ``rooms[1]``.

    ``axis`` is the direction of the wall it sits in: ``"x"`` for a wall of constant ``z``.
    ``position`` is the opening's centre on the wall centre line ``(x, z)``.
    """

    rooms: tuple[int, int]
    position: tuple[float, float]
    width: float
    axis: Literal["x", "z"]
    #: ``"opening"``: a wide archway without casing between two parts of an open plan
    kind: Literal["single", "double", "opening"]


class Window(_Frozen):
    """A window in an exterior wall of ``room``: opening from ``sill`` to ``top`` metres above the floor."""

    room: int
    position: tuple[float, float]
    width: float
    axis: Literal["x", "z"]
    sill: float
    top: float


class FrontDoor(_Frozen):
    """The closed entrance door of the house (drawn in an exterior wall; not passable)."""

    room: int
    position: tuple[float, float]
    width: float
    axis: Literal["x", "z"]


class WallPiece(_Frozen):
    """An axis-aligned box of wall (one room's half-thickness skin), ``min``/``max`` corners ``(x, y, z)``."""

    room: int
    min: tuple[float, float, float]
    max: tuple[float, float, float]


class FurnitureObject(_Frozen):
    """One piece of furniture or decoration; see the module docstring for the pose convention."""

    id: int
    category: str
    colour: str
    material: str
    room: int
    position: tuple[float, float, float]
    yaw_rad: float
    size: tuple[float, float, float]
    #: the agent cannot pass through it (it reaches below the agent's body height and is not flat)
    blocks: bool
    #: the wall it stands against or hangs on, if any
    against: Edge | None = None

    def footprint(self) -> tuple[float, float, float, float]:
        """World ``(x0, z0, x1, z1)`` of the object's floor footprint (yaw is a multiple of 90 deg)."""
        quarter = round(self.yaw_rad / (math.pi / 2.0)) % 2
        wx, wz = (self.size[0], self.size[2]) if quarter == 0 else (self.size[2], self.size[0])
        x, _, z = self.position
        return (x - wx / 2.0, z - wz / 2.0, x + wx / 2.0, z + wz / 2.0)

    @property
    def description(self) -> str:
        """``"blue fabric armchair"``."""
        return f"{self.colour} {self.material} {self.category}"


class HouseSpec(_Frozen):
    """A generated house: everything the renderer, the navigable grid and episode generation need."""

    seed: int
    generator_version: int = GENERATOR_VERSION
    #: the layout family of the floor plan (generator version 2 wrote corridor houses only, without
    #: this field)
    family: LayoutFamily = "corridor"
    wall_height: float = WALL_HEIGHT_M
    rooms: tuple[Room, ...]
    doors: tuple[Door, ...]
    windows: tuple[Window, ...]
    front_door: FrontDoor | None
    walls: tuple[WallPiece, ...]
    objects: tuple[FurnitureObject, ...]

    @property
    def scene_id(self) -> str:
        return scene_id_for_seed(self.seed)

    @property
    def bounds_xz(self) -> tuple[float, float, float, float]:
        """``(x0, z0, x1, z1)`` of the outer wall centre lines."""
        return (
            min(r.x0 for r in self.rooms),
            min(r.z0 for r in self.rooms),
            max(r.x1 for r in self.rooms),
            max(r.z1 for r in self.rooms),
        )

    def room_at(self, x: float, z: float) -> int | None:
        """Index of the room whose box contains ``(x, z)``, or None outside the house."""
        for r in self.rooms:
            if r.x0 <= x <= r.x1 and r.z0 <= z <= r.z1:
                return r.index
        return None

    def objects_in(self, room: int) -> list[FurnitureObject]:
        return [o for o in self.objects if o.room == room]

    def to_json(self) -> str:
        return self.model_dump_json(indent=1)

    @classmethod
    def from_json(cls, text: str) -> HouseSpec:
        return cls.model_validate_json(text)

    def save(self, path: str | Path) -> None:
        """Writes the JSON atomically (a temporary file renamed into place)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(self.to_json())
        tmp.replace(path)

    @classmethod
    def load(cls, path: str | Path) -> HouseSpec:
        """Reads a spec (``HouseSpecError`` naming the file and the problem when it is not one).

        A spec is the scene: it loads, renders and navigates the same whatever the generator of
        today does (:func:`evals.world.house.load_verified` also checks it against the generator).
        """
        p = Path(path)
        try:
            text = p.read_text()
        except OSError as exc:
            raise HouseSpecError(f"{p}: cannot read the house spec: {exc.strerror or exc}") from None
        try:
            spec = cls.from_json(text)
        except ValidationError as exc:
            err = exc.errors()[0]
            where = ".".join(str(part) for part in err["loc"])
            more = f" (and {exc.error_count() - 1} more problems)" if exc.error_count() > 1 else ""
            raise HouseSpecError(
                f"{p}: not a house spec: {where + ': ' if where else ''}{err['msg']}{more}"
            ) from None
        return spec


class HouseSpecError(ValueError):
    """A house spec file that cannot be read or is not a spec (one line: the file and the problem)."""


# ---- scene ids ------------------------------------------------------------------------------

_SCENE_RE = re.compile(r"^house_(\d{1,9})$")


def scene_id_for_seed(seed: int) -> str:
    """``123 -> "house_000123"``."""
    if seed < 0:
        raise ValueError(f"house seed must be >= 0, got {seed}")
    return f"house_{seed:06d}"


def seed_from_scene_id(scene_id: str) -> int:
    """``"house_000123" -> 123``; a path-like id (``".../house_000123.json"``) is accepted too."""
    stem = Path(scene_id).stem if scene_id.endswith(".json") else Path(scene_id).name
    m = _SCENE_RE.match(stem)
    if m is None:
        raise ValueError(f"unknown scene {scene_id!r}: generated houses are named 'house_NNNNNN'")
    return int(m.group(1))


def houses_dir_for(episodes_path: str | Path) -> Path:
    """Where the scenes of an episode file live: ``houses/`` beside it."""
    return Path(episodes_path).parent / "houses"
