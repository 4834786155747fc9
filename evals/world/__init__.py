"""The embedded world: procedural houses, their navigable grids, MuJoCo rendering, the gymnasium env.

- :mod:`evals.world.house`: seeded house generator and its JSON spec (``HouseSpec``);
  :mod:`evals.world.furniture`: its furniture catalogue;
- :mod:`evals.world.navigation`: navigable grid (0.05 m, agent radius 0.1 m), FMM geodesics, paths;
  :mod:`evals.world.paths`: points along a path, the rooms it passes, its turns;
- :mod:`evals.world.render`: MuJoCo offscreen RGB + depth (one pass) and instance segmentation;
  :mod:`evals.world.parts` (furniture geometry), :mod:`evals.world.textures` (procedural textures);
- :mod:`evals.world.env`: ``LGVLN-House-v0``; :mod:`evals.world.agent`: sliding kinematic agent;
- :mod:`evals.world.follower`: shortest-path follower and random agent;
- :mod:`evals.world.topdown`, :mod:`evals.world.views`: maps and ``lgvln world render``;
  :mod:`evals.world.bench`: ``lgvln bench world``.

The world knows the R2R-CE episode format (:mod:`evals.datasets.r2r_ce`) and nothing else of
:mod:`evals.datasets`: episode generation and instructions build on the world, and the env takes
its episodes from the caller (``tests/test_foundation.py`` checks the import graph).

Importing this package registers the gymnasium environment ``LGVLN-House-v0``.
"""

from __future__ import annotations

import gymnasium

ENV_ID = "LGVLN-House-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="evals.world.env:HouseEnv")
