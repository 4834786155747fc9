"""An optional check before STOP (not in the paper's graph; ``graph/topologies/verify_stop.toml``
routes navigation's ``stop`` through it).

``verify_stop`` looks at the current view for the destination object before the STOP stands: when
the detector finds it (or the instruction names none, or the budget is spent) the STOP is
``confirmed``; otherwise the node turns once to look further (one action of the budget), drops the
last target estimate so perception localises it again, and the episode goes back to navigation
(``rejected``). After a full circle of rejections the STOP is confirmed anyway.
"""

from __future__ import annotations

from typing import Any

from langgraph.runtime import Runtime

from graph import tracing
from graph.context import RunContext
from graph.env import TURN_LEFT
from graph.nodes.common import execute, pending_commands
from graph.state import AgentState, bounded
from graph.topology import node

REJECTED = "stop_rejected"


@node(
    "verify_stop",
    reads={
        "vocabulary",
        "failure_log",
        "step",
        "action_history",
        "geometry_state",
        "targets",
        "sub_instructions",
    },
    writes={
        "failure_log",
        "env_state",
        "step",
        "action_history",
        "last_outcome",
        "geometry_state",
        "targets",
    },
    emits={"confirmed", "rejected"},
)
def verify_stop(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Confirms a STOP when the destination object is in view; else turns once and keeps looking."""
    ctx = runtime.context
    phrases = list(state["vocabulary"][-1].get("objects", [])) if state["vocabulary"] else []
    rejections = sum(1 for e in state["failure_log"] if REJECTED in e.get("events", []))
    full_circle = round(360.0 / ctx.config.actions.turn_deg)
    if not phrases or rejections >= full_circle or ctx.config.actions.budget_spent(state["step"]):
        return {"signal": "confirmed"}
    obs = tracing.call("env.observe", ctx.env.observe, semantic=ctx.perception.needs_segmentation)
    if ctx.perception.detect(obs, phrases[-1:]):
        return {"signal": "confirmed"}
    seen = execute(ctx, TURN_LEFT)
    ctx.caches.next_obs = seen
    last = str(len(state["sub_instructions"]) - 1)
    return {
        "signal": "rejected",
        "failure_log": bounded(state["failure_log"], {"step": state["step"], "events": [REJECTED]}),
        "env_state": ctx.env.get_agent_state(),
        "step": state["step"] + 1,
        "action_history": bounded(state["action_history"], TURN_LEFT),
        "last_outcome": {"action": TURN_LEFT, "collided": bool(seen.collided)},
        "geometry_state": {**state["geometry_state"], "pending_actions": pending_commands(ctx)},
        "targets": {k: v for k, v in state["targets"].items() if k != last},
    }
