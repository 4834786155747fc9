"""Seeded procedural houses: rooms, doors, windows, wall pieces and furniture as a JSON-able spec.

Public API (kept small and stable; other modules build on it):

- :func:`generate_house` ``(seed) -> HouseSpec``: the same seed gives the identical house, on any
  machine (numpy PCG64 draws, every length rounded to 1 mm).
- :func:`load_verified` ``(path) -> HouseSpec``: a spec file that must equal what this generator
  builds from its seed.
- :func:`house_from_scene_id` ``(scene_id, houses_dir=None)``: the house an R2R-CE ``scene_id`` names:
  its spec file in ``houses_dir`` when there is one, else generated; a clear error otherwise.

The spec, its frames and units are :mod:`evals.world.spec`. The generator's parts: the floor plan
(:mod:`evals.world.floorplan`: rooms, doors, windows), the wall pieces around its openings
(:mod:`evals.world.walls`) and the furniture placement (:mod:`evals.world.placement`).

Layout: a floor plan of one of the layout families of :mod:`evals.world.layouts` (a straight
corridor, an L/T-shaped hallway, an open plan without hallway, rooms reached through rooms, a
central foyer): axis-aligned room boxes, doors, double doors and wide archways between rooms that
share a wall, windows and the front door in outside walls. Furniture is placed by room-kind
templates (:mod:`evals.world.furniture`: against walls, beds with nightstands, chairs around
tables, lamps on nightstands, paintings on walls) and never inside a door's clearance zone; the
generator checks with the navigable grid that every room and every door stays reachable.

Scenes are assets: an episode file's houses are the spec files beside it
(``houses/house_NNNNNN.json``, see :func:`house_from_scene_id`); ``generate_house`` only creates
specs, and a spec keeps loading, rendering and navigating the same when the generator changes
(``generator_version`` says which generator wrote it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from evals.world.floorplan import build_layout
from evals.world.layouts import (
    LAYOUT_FAMILIES as LAYOUT_FAMILIES,
)
from evals.world.layouts import (
    ROOM_KINDS as ROOM_KINDS,
)
from evals.world.layouts import Rng as _Rng
from evals.world.layouts import family_for_seed
from evals.world.placement import furnish, unfurnished_rooms
from evals.world.spec import (
    GENERATOR_VERSION,
    WALL_HEIGHT_M,
    HouseSpec,
    HouseSpecError,
    scene_id_for_seed,
    seed_from_scene_id,
)
from evals.world.walls import wall_pieces


def house_from_scene_id(scene_id: str, houses_dir: str | Path | None = None) -> HouseSpec:
    """The house a ``scene_id`` names: its spec file ``houses_dir/<scene_id>.json`` when there is
    one (the scene as it was written), else generated from the seed by today's generator.
    ``ValueError`` naming the scene when it is no generated house."""
    seed = seed_from_scene_id(scene_id)
    if houses_dir is not None:
        path = Path(houses_dir) / f"{scene_id_for_seed(seed)}.json"
        if path.is_file():
            spec = HouseSpec.load(path)
            if spec.seed != seed:
                raise HouseSpecError(f"{path}: holds the house of seed {spec.seed}, not {scene_id}")
            return spec
    return generate_house(seed)


def load_verified(path: str | Path) -> HouseSpec:
    """The spec in ``path`` (:meth:`HouseSpec.load`), which must also equal
    ``generate_house(spec.seed)``: only a spec written by this generator version can."""
    p = Path(path)
    spec = HouseSpec.load(p)
    if spec.generator_version != GENERATOR_VERSION:
        raise HouseSpecError(
            f"{p}: written by generator version {spec.generator_version}; this is version "
            f"{GENERATOR_VERSION}, which builds other houses from the same seed "
            "(load it with HouseSpec.load)"
        )
    if generate_house(spec.seed) != spec:
        raise HouseSpecError(f"{p}: house spec differs from generate_house({spec.seed})")
    return spec


#: plans drawn at most per house (the last one is kept even when a defining piece is missing)
_HOUSE_DRAWS = 8


def generate_house(seed: int) -> HouseSpec:
    """The house of ``seed`` (any int >= 0): same seed, identical spec (and JSON)."""
    if not isinstance(seed, int | np.integer) or isinstance(seed, bool):
        raise TypeError(f"house seed must be an int, got {type(seed).__name__}")
    if seed < 0:
        raise ValueError(f"house seed must be >= 0, got {seed}")
    rng = _Rng(int(seed))
    for _ in range(_HOUSE_DRAWS):
        family, layout = build_layout(rng, family_for_seed(int(seed)))
        walls = wall_pieces(layout, WALL_HEIGHT_M)
        objects = furnish(rng, layout, walls, WALL_HEIGHT_M, int(seed))
        if not unfurnished_rooms(layout, objects):
            break
    return layout.spec(int(seed), walls, objects, family=family)
