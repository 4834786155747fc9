"""The termination subgraph: final-target refinement and the episode record.

STOP is issued only when the last sub-instruction is complete and the agent is within the
final-target distance of its target (decided in navigation), or when the action budget ends.
"""

from __future__ import annotations

import math
from typing import Any

from langgraph.runtime import Runtime

from graph import tracing
from graph.context import RunContext
from graph.env import STOP
from graph.nodes.common import pose_xz_yaw
from graph.state import AgentState
from graph.topology import node


@node(
    "refine_target",
    reads={"sub_instructions", "outcome", "active_index", "step", "came_from"},
    writes={"outcome"},
)
def refine_target(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Names why the episode ends: instruction complete at the target, budget, or an earlier failure."""
    ctx = runtime.context
    if state.get("outcome"):
        return {}
    n = len(state["sub_instructions"])
    if n and state["active_index"] >= n:
        return {"outcome": "instruction_complete"}
    if ctx.config.actions.budget_spent(state["step"]):
        return {"outcome": "budget_exhausted"}
    if (state["came_from"] or ["", ""])[1] == "failure":  # a failure routed straight here (no recovery)
        return {"outcome": "unrecoverable"}
    return {"outcome": "stopped"}


@node(
    "finalize",
    reads={
        "outcome",
        "step",
        "T_body_to_world",
        "sub_instructions",
        "targets",
        "episode_id",
        "scan_steps",
        "active_index",
        "constraint_states",
        "recovery_attempts",
        "recoveries",
    },
    writes={"done", "record", "env_state", "pending_action"},
)
def finalize(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Calls STOP (unless the budget ran out: the episode then ends without it, see
    ``ActionConfig.budget_spent``) and writes the episode record (actions, trajectory, the
    environment's metrics)."""
    ctx = runtime.context
    if state.get("outcome") != "budget_exhausted":
        tracing.call("env.act", ctx.env.act, STOP)
    x, z, yaw = pose_xz_yaw(state["T_body_to_world"])
    env_state = ctx.env.get_agent_state()
    n = len(state["sub_instructions"])
    tgt = state["targets"].get(str(n - 1)) if n else None
    record = {
        "episode_id": state["episode_id"],
        "outcome": state.get("outcome"),
        "steps": state["step"],
        "scan_steps": state["scan_steps"],
        # sub-instructions ended other than by being given up (graph.following)
        "sub_instructions_done": sum(
            1 for t in state["constraint_states"][: state["active_index"]] if t.get("outcome") != "stalled"
        ),
        "sub_instructions": n,
        "sub_outcomes": [t.get("outcome") for t in state["constraint_states"]],
        # every recovery of the episode (recovery_attempts only counts the last run without progress)
        "recovery_attempts": state.get("recoveries", state["recovery_attempts"]),
        "final_pose_xz_yaw": [x, z, yaw],
        "target_distance_m": None if tgt is None else math.hypot(x - tgt[0], z - tgt[1]),
        "metrics": ctx.env.metrics(),
    }
    return {"done": True, "record": record, "env_state": env_state, "pending_action": None}
