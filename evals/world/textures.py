"""Procedural surface textures (PNG bytes) for the MuJoCo houses.

Each material name of :data:`evals.world.spec.MATERIALS` has a grey-level texture that the
renderer tints with the surface's colour (MuJoCo multiplies a texture by its material's rgba), so a
few textures give every colour. Textures are deterministic (fixed seeds) and rich in local structure
(grain, grout, weave, speckle) so that feature matching and dense descriptors find something to hold.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np
from numpy.typing import NDArray

SIZE_PX = 256

#: metres covered by one repetition of each texture (MuJoCo ``texrepeat`` is its inverse)
TILE_M: dict[str, float] = {
    "wood": 1.0,
    "parquet": 1.2,
    "tile": 1.2,
    "carpet": 0.5,
    "fabric": 0.4,
    "leather": 0.8,
    "wallpaper": 0.8,
    "plaster": 1.5,
    "marble": 1.0,
    "stone": 1.0,
    "metal": 0.6,
    "plastic": 0.8,
    "ceramic": 0.8,
    "glass": 1.0,
    "wicker": 0.3,
}


def _value_noise(rng: np.random.Generator, cells: int, size: int = SIZE_PX) -> NDArray[np.float32]:
    """Smooth noise in [0, 1]: a ``cells`` x ``cells`` random grid upsampled bicubically (tileable)."""
    base = rng.random((cells, cells)).astype(np.float32)
    tiled = np.tile(base, (3, 3))
    up = cv2.resize(tiled, (3 * size, 3 * size), interpolation=cv2.INTER_CUBIC)
    out = up[size : 2 * size, size : 2 * size]
    return np.clip(out, 0.0, 1.0)


def _fbm(rng: np.random.Generator, octaves: tuple[int, ...]) -> NDArray[np.float32]:
    acc = np.zeros((SIZE_PX, SIZE_PX), np.float32)
    weight = 1.0
    total = 0.0
    for cells in octaves:
        acc += weight * _value_noise(rng, cells)
        total += weight
        weight *= 0.5
    return acc / total


def _f32(a: object) -> NDArray[np.float32]:
    return np.asarray(a, dtype=np.float32)


def _grid() -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    v = np.arange(SIZE_PX, dtype=np.float32) / SIZE_PX
    return np.meshgrid(v, v)  # x (columns), y (rows) in [0, 1)


def _wood(rng: np.random.Generator) -> NDArray[np.float32]:
    _, y = _grid()
    turb = _fbm(rng, (4, 8))
    rings = 0.5 + 0.5 * np.sin(2 * math.pi * (12 * y + 2.5 * turb))
    grain = _value_noise(rng, 64) * 0.5 + 0.5 * rng.random((SIZE_PX, SIZE_PX)).astype(np.float32)
    grain = cv2.blur(grain, (9, 1))
    return _f32(0.62 + 0.22 * rings + 0.16 * grain)


def _parquet(rng: np.random.Generator) -> NDArray[np.float32]:
    x, y = _grid()
    wood = _wood(rng)
    rows, cols = 8, 2
    r = np.floor(y * rows).astype(int)
    c = np.floor((x + 0.5 * (r % 2)) * cols).astype(int) % cols
    shade = rng.uniform(0.8, 1.05, size=(rows, cols)).astype(np.float32)[r, c]
    seam = ((y * rows) % 1.0 < 0.04) | (((x + 0.5 * (r % 2)) * cols) % 1.0 < 0.01)
    out = wood * shade
    out[seam] *= 0.55
    return _f32(out)


def _tile(rng: np.random.Generator) -> NDArray[np.float32]:
    x, y = _grid()
    n = 4
    r, c = np.floor(y * n).astype(int), np.floor(x * n).astype(int)
    shade = rng.uniform(0.88, 1.0, size=(n, n)).astype(np.float32)[r, c]
    speckle = 0.92 + 0.08 * rng.random((SIZE_PX, SIZE_PX)).astype(np.float32)
    mottled = 0.9 + 0.1 * _fbm(rng, (8, 16))
    grout = ((x * n) % 1.0 < 0.035) | ((y * n) % 1.0 < 0.035)
    out = shade * speckle * mottled
    out[grout] = 0.55
    return _f32(out)


def _carpet(rng: np.random.Generator) -> NDArray[np.float32]:
    fine = cv2.GaussianBlur(rng.random((SIZE_PX, SIZE_PX)).astype(np.float32), (3, 3), 0.8)
    return _f32(0.62 + 0.25 * fine + 0.13 * _fbm(rng, (6, 12)))


def _fabric(rng: np.random.Generator) -> NDArray[np.float32]:
    x, y = _grid()
    weave = 0.5 + 0.25 * (np.sin(2 * math.pi * 48 * x) + np.sin(2 * math.pi * 48 * y))
    fine = rng.random((SIZE_PX, SIZE_PX)).astype(np.float32)
    return _f32(0.68 + 0.14 * weave + 0.10 * fine + 0.08 * _fbm(rng, (4, 8)))


def _leather(rng: np.random.Generator) -> NDArray[np.float32]:
    pores = cv2.GaussianBlur(rng.random((SIZE_PX, SIZE_PX)).astype(np.float32), (5, 5), 1.5)
    return _f32(0.66 + 0.2 * _fbm(rng, (4, 8, 16)) + 0.14 * pores)


def _wallpaper(rng: np.random.Generator) -> NDArray[np.float32]:
    x, y = _grid()
    stripes = (np.floor(x * 8) % 2).astype(np.float32)
    cx, cy = (x * 4) % 1.0 - 0.5, (y * 4 + 0.5 * (np.floor(x * 4) % 2)) % 1.0 - 0.5
    petals = np.cos(5 * np.arctan2(cy, cx)) * 0.05 + 0.18
    motif = (np.hypot(cx, cy) < petals).astype(np.float32)
    paper = 0.97 + 0.03 * rng.random((SIZE_PX, SIZE_PX)).astype(np.float32)
    return _f32((0.86 + 0.06 * stripes - 0.16 * motif) * paper)


def _plaster(rng: np.random.Generator) -> NDArray[np.float32]:
    fine = rng.random((SIZE_PX, SIZE_PX)).astype(np.float32)
    return _f32(0.8 + 0.12 * _fbm(rng, (4, 8, 16, 32)) + 0.08 * fine)


def _marble(rng: np.random.Generator) -> NDArray[np.float32]:
    x, y = _grid()
    turb = _fbm(rng, (3, 6, 12, 24))
    veins = np.abs(np.sin(2 * math.pi * (2 * x + 1.5 * y + 3.0 * turb)))
    return _f32(0.72 + 0.28 * np.power(veins, 0.3))


def _stone(rng: np.random.Generator) -> NDArray[np.float32]:
    blotch = _fbm(rng, (6, 12, 24))
    fine = rng.random((SIZE_PX, SIZE_PX)).astype(np.float32)
    return _f32(0.6 + 0.3 * blotch + 0.1 * fine)


def _metal(rng: np.random.Generator) -> NDArray[np.float32]:
    brushed = cv2.blur(rng.random((SIZE_PX, SIZE_PX)).astype(np.float32), (31, 1))
    return _f32(0.8 + 0.2 * brushed)


def _smooth(rng: np.random.Generator) -> NDArray[np.float32]:
    return _f32(0.9 + 0.06 * _fbm(rng, (4, 8)) + 0.04 * rng.random((SIZE_PX, SIZE_PX)).astype(np.float32))


def _wicker(rng: np.random.Generator) -> NDArray[np.float32]:
    x, y = _grid()
    n = 8
    checker = ((np.floor(x * n) + np.floor(y * n)) % 2).astype(np.float32)
    strand_x = 0.5 + 0.5 * np.cos(2 * math.pi * y * n * 3)
    strand_y = 0.5 + 0.5 * np.cos(2 * math.pi * x * n * 3)
    weave = np.where(checker > 0, strand_x, strand_y)
    return _f32(0.55 + 0.35 * weave + 0.1 * rng.random((SIZE_PX, SIZE_PX)).astype(np.float32))


_MAKERS = {
    "wood": _wood,
    "parquet": _parquet,
    "tile": _tile,
    "carpet": _carpet,
    "fabric": _fabric,
    "leather": _leather,
    "wallpaper": _wallpaper,
    "plaster": _plaster,
    "marble": _marble,
    "stone": _stone,
    "metal": _metal,
    "plastic": _smooth,
    "ceramic": _smooth,
    "glass": _smooth,
    "wicker": _wicker,
}


@functools.cache
def texture_png(material: str) -> bytes:
    """PNG bytes (RGB, SIZE_PX square) of a material's grey-level texture."""
    if material not in _MAKERS:
        raise ValueError(f"unknown material {material!r}; known: {sorted(_MAKERS)}")
    seed = sum(ord(ch) * (i + 1) for i, ch in enumerate(material))
    grey = np.clip(_MAKERS[material](np.random.default_rng(seed)), 0.0, 1.0)
    img = np.repeat((grey * 255.0 + 0.5).astype(np.uint8)[:, :, None], 3, axis=2)
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise RuntimeError(f"could not encode the {material} texture")
    return bytes(buf.tobytes())
