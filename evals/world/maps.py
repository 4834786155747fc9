"""A grid of top-down house maps, one column per layout family (``lgvln world maps``)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from evals.world.house import generate_house
from evals.world.layouts import LAYOUT_FAMILIES, family_for_seed
from evals.world.topdown import render_topdown

#: house seeds ``lgvln world maps`` looks at (the first of a split) before giving up on filling a row
SEARCH_SEEDS = 200


def _caption(img: NDArray[np.uint8], text: str) -> NDArray[np.uint8]:
    (tw, _), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
    width = max(img.shape[1], tw + 12)
    out = np.full((img.shape[0] + 24, width, 3), 255, dtype=np.uint8)
    cv2.putText(out, text, (6, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (20, 20, 20), 1, cv2.LINE_AA)
    out[24:, : img.shape[1]] = img
    return out


def _pad(img: NDArray[np.uint8], h: int, w: int) -> NDArray[np.uint8]:
    out = np.full((h, w, 3), 255, dtype=np.uint8)
    out[: img.shape[0], : img.shape[1]] = img
    return out


def family_map_grid(
    seeds: Sequence[int], per_family: int, out: Path, pixels_per_m: float = 20.0
) -> dict[str, Any]:
    """Writes ``out`` (PNG): ``per_family`` houses of each family, the first ones of ``seeds`` in
    their order (``lgvln world maps``: a split's first :data:`SEARCH_SEEDS` house seeds), each map
    captioned with its scene id and family; returns what was drawn."""
    chosen: list[tuple[str, int]] = []
    for fam in LAYOUT_FAMILIES:
        chosen.extend((fam, s) for s in [s for s in seeds if family_for_seed(s) == fam][:per_family])
    tiles = []
    drawn = []
    for family, seed in chosen:
        house = generate_house(seed)
        img = render_topdown(house, pixels_per_m=pixels_per_m, object_labels=False)
        tiles.append((family, _caption(img, f"{house.scene_id}  {family}")))
        drawn.append({"scene_id": house.scene_id, "family": family, "rooms": len(house.rooms)})
    h = max(t.shape[0] for _, t in tiles)
    w = max(t.shape[1] for _, t in tiles)
    columns = []
    for fam in LAYOUT_FAMILIES:
        col = [_pad(t, h + 8, w + 8) for f, t in tiles if f == fam]
        col += [_pad(np.zeros((0, 0, 3), np.uint8), h + 8, w + 8)] * (per_family - len(col))
        columns.append(np.vstack(col))
    grid = np.hstack(columns)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), cv2.cvtColor(grid, cv2.COLOR_RGB2BGR)):
        raise OSError(f"cannot write {out}")
    return {
        "out": str(out),
        "houses": drawn,
        "size_px": [int(grid.shape[1]), int(grid.shape[0])],
    }
