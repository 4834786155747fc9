"""Typed parent routers: after each subgraph, where the episode goes next (paper eq. graph_transition)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal

from graph.state import AgentState

AfterInit = Literal["navigation", "termination"]
AfterNavigation = Literal["navigation", "recovery", "termination"]
AfterRecovery = Literal["navigation", "recovery", "termination"]


def route_after_initialization(state: AgentState) -> AfterInit:
    """Navigation once parsing, scale and the initial scan are valid; otherwise terminate."""
    return "termination" if state["done"] or state["phase"] == "termination" else "navigation"


def route_after_navigation(state: AgentState) -> AfterNavigation:
    """Keep stepping; recovery when the failure monitor asks for it; termination at STOP or budget."""
    phase = state["phase"]
    if state["done"] or phase == "termination":
        return "termination"
    if phase == "recovery":
        return "recovery"
    return "navigation"


def route_after_recovery(state: AgentState) -> AfterRecovery:
    """Back to navigation on success, the next level on failure, termination when unrecoverable."""
    phase = state["phase"]
    if state["done"] or phase == "termination":
        return "termination"
    if phase == "recovery":
        return "recovery"
    return "navigation"


ROUTERS: dict[str, Callable[[AgentState], Any]] = {
    "after_initialization": route_after_initialization,
    "after_navigation": route_after_navigation,
    "after_recovery": route_after_recovery,
}
