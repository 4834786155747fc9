"""What the graph needs from an environment: the small protocol the world (MuJoCo houses, Habitat,
a real robot) is adapted to. ``graph`` never imports ``evals``; an adapter there wraps the
gymnasium env and is handed to the graph through the runtime context.

Frames (graph/README.md §6): world y up; the camera looks along -z at identity; ``T_cam_to_world`` maps
camera coordinates to world coordinates; depth is metric distance along the optical axis.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

#: VLN-CE discrete actions: the one home of their codes and names (the planner, the records and the
#: environments in ``evals`` all use these)
STOP, FORWARD, TURN_LEFT, TURN_RIGHT = 0, 1, 2, 3
ACTION_NAMES: dict[int, str] = {
    STOP: "STOP",
    FORWARD: "FORWARD",
    TURN_LEFT: "TURN_LEFT",
    TURN_RIGHT: "TURN_RIGHT",
}
#: name -> code (the inverse of ``ACTION_NAMES``)
ACTION_CODES: dict[str, int] = {name: code for code, name in ACTION_NAMES.items()}


@dataclass
class Observation:
    """One observation. Only ``rgb`` is always present; the rest only in profiles allowed to see it.

    - ``rgb``: uint8 (H, W, 3).
    - ``depth_m``: float32 (H, W) simulator depth in metres (oracle/hybrid profiles only).
    - ``T_cam_to_world``: float64 (4, 4) simulator camera pose (oracle/hybrid profiles only).
    - ``instance_ids``: int32 (H, W) simulator instance id per pixel, -1 for none (oracle semantics).
    - ``instances``: id -> {"category", "room", "attributes"...} for the ids in ``instance_ids``.
    - ``collided``: the last action hit an obstacle (the only proprioceptive signal).
    """

    rgb: NDArray[np.uint8]
    depth_m: NDArray[np.float32] | None = None
    T_cam_to_world: NDArray[np.float64] | None = None
    instance_ids: NDArray[np.int32] | None = None
    instances: dict[int, dict[str, Any]] = field(default_factory=dict)
    collided: bool = False


class NavEnvironment(Protocol):
    """An environment the graph can drive and resume."""

    def observe(self, *, semantic: bool = False) -> Observation:
        """The observation at the current agent state (rendering segmentation only if asked)."""
        ...

    def act(self, action: int, *, scan: bool = False) -> Observation:
        """Executes one discrete action and returns the new observation. ``scan`` turns in place
        outside the action budget and the metrics (the initial panoramic scan)."""
        ...

    def get_agent_state(self) -> dict[str, Any]:
        """A JSON-like snapshot of the agent (position, rotation, counters) for checkpoints."""
        ...

    def set_agent_state(self, state: dict[str, Any]) -> None:
        """Restores a snapshot taken by :meth:`get_agent_state`."""
        ...

    def metrics(self) -> dict[str, Any]:
        """The environment's own episode metrics so far (empty when it has none, e.g. a robot)."""
        ...
