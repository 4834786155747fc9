"""Angles: the one wrap of a heading difference (radians), used by the graph and by ``evals``.

(``graph/perception/registration.py`` keeps an identical ``wrap_angle`` until its owners move it
here; ``tests/test_graph_logic.py`` checks the two agree bit for bit.)
"""

from __future__ import annotations

import math


def wrap_angle_rad(a_rad: float) -> float:
    """``a_rad`` wrapped to [-pi, pi) (pi itself only by rounding, for inputs a hair below -pi)."""
    return (a_rad + math.pi) % (2.0 * math.pi) - math.pi
