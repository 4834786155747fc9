"""Event-driven semantic perception (paper Appendix perception_failure).

Geometry runs every step; open-vocabulary perception only when it is expected to add information:
at episode start, after a sub-instruction change, after recovery, when the cache belongs to another
sub-instruction, after moving ``tau_p`` or turning ``tau_psi`` since the last semantic update, or
when the current constraint decision is ambiguous.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

from graph.config import PerceptionConfig

Reason = Literal["initial", "sub_instruction", "recovery", "stale_cache", "moved", "turned", "ambiguous"]


@dataclass(frozen=True)
class ScheduleDecision:
    due: bool
    reason: Reason | None


def perception_due(
    cache: dict[str, Any],
    *,
    active_index: int,
    position_xz: tuple[float, float],
    yaw_rad: float,
    accumulated_turn_rad: float,
    force: bool,
    ambiguous: bool,
    cfg: PerceptionConfig,
) -> ScheduleDecision:
    """Whether semantic perception must run now, and why.

    ``cache`` is the perception-cache metadata of the state: ``{"active_index", "x", "z", "yaw_rad"}``
    of the last semantic update (empty before the first). ``accumulated_turn_rad`` is the absolute
    heading change summed over the steps since that update (so a left-right wiggle still counts).
    """
    if not cache:
        return ScheduleDecision(True, "initial")
    if force:
        return ScheduleDecision(True, "recovery")
    if cache.get("active_index") != active_index:
        return ScheduleDecision(True, "sub_instruction")
    moved = math.hypot(position_xz[0] - float(cache["x"]), position_xz[1] - float(cache["z"]))
    if moved >= cfg.tau_p_m:
        return ScheduleDecision(True, "moved")
    if accumulated_turn_rad >= math.radians(cfg.tau_psi_deg) - 1e-9:
        return ScheduleDecision(True, "turned")
    if ambiguous:
        return ScheduleDecision(True, "ambiguous")
    return ScheduleDecision(False, None)
