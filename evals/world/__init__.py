"""The embedded world: procedural houses, their navigable grids, MuJoCo rendering, the gymnasium env.

Importing this package registers the gymnasium environment ``LGVLN-House-v0``.
"""

from __future__ import annotations

import gymnasium

ENV_ID = "LGVLN-House-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="evals.world.env:HouseEnv")
