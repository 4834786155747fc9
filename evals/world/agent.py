"""The kinematic agent: a 0.1 m cylinder moving on the navigable grid with sliding collisions.

There is no physics. A FORWARD move is cut into sub-steps of at most a quarter cell; a sub-step
that would leave the navigable grid (the cylinder would overlap a wall or furniture) keeps only its
component along the blocking surface (walls and furniture are axis-aligned, so that is its x or z
component, the larger one tried first), and stops when neither component is free. The move
counts as a collision when any sub-step was blocked, as Habitat's ``collided`` flag does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from evals.world.navigation import NavigableGrid


@dataclass(frozen=True)
class MoveResult:
    x: float
    z: float
    collided: bool


def slide_move(grid: NavigableGrid, x: float, z: float, dx: float, dz: float) -> MoveResult:
    """Moves the agent centre from ``(x, z)`` by ``(dx, dz)`` metres, sliding (see the module docstring)."""
    dist = math.hypot(dx, dz)
    if dist == 0.0:
        return MoveResult(x, z, False)
    n = max(1, math.ceil(dist / (grid.resolution_m / 4.0)))
    sx, sz = dx / n, dz / n
    collided = False
    for _ in range(n):
        if grid.is_navigable(x + sx, z + sz):
            x, z = x + sx, z + sz
            continue
        collided = True
        tries = ((sx, 0.0), (0.0, sz)) if abs(sx) >= abs(sz) else ((0.0, sz), (sx, 0.0))
        for tx, tz in tries:
            if (tx or tz) and grid.is_navigable(x + tx, z + tz):
                x, z = x + tx, z + tz
                break
        else:
            break
    return MoveResult(x, z, collided)


def forward_vector(yaw_rad: float) -> tuple[float, float]:
    """World ``(dx, dz)`` of the agent's forward direction (``-z`` at yaw 0, Habitat)."""
    return (-math.sin(yaw_rad), -math.cos(yaw_rad))


def heading_yaw(dx: float, dz: float) -> float:
    """Yaw whose forward vector ``(-sin, -cos)`` points along ``(dx, dz)`` (the inverse of
    :func:`forward_vector`)."""
    return math.atan2(-dx, -dz)
