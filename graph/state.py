"""The agent's LangGraph state: small, JSON-like, checkpointed once per decision step (graph/README.md §4).

Only plain Python values live here (str, int, float, bool, lists, dicts of those): the checkpoint
serializer then needs neither pickle nor class imports, and a checkpoint stays a few KB. Arrays live
in the Rust map (referenced by ``map_manifest``), in the blob store (referenced by hashes), or are
re-rendered from the environment on resume.

Poses are Sim(3) as 8 numbers ``[s, qx, qy, qz, qw, tx, ty, tz]`` (``Sim3.to_params`` flattened).
Horizontal positions are ``[x, z]`` in metres in the world frame (y up). Headings are ``yaw_rad``
about +y, 0 looking along -z (Habitat).
"""

from __future__ import annotations

from typing import Any, NotRequired, TypedDict

#: bounded history lengths (entries); histories are persistent but must not grow with the episode
HISTORY_LIMIT = 64


class AgentState(TypedDict):
    """Everything the graph carries between decision steps. Keys marked transient may be cleared."""

    # ---- episode (persistent) -------------------------------------------------------------------
    episode_id: str
    instruction: str
    seed: int
    # ---- routing (written by the graph builder, see graph.topology) ----------------------------
    phase: str  # the subgraph in progress (the last one that started)
    signal: str | None  # what this subgraph run concluded (None: its router's default); the route
    #                     table maps it to the next subgraph
    came_from: list[str] | None  # [subgraph, signal] that routed to the subgraph in progress
    # what a served run was asked for (evals.serve: episode, split, profile, ...), so that any
    # process can rebuild the episode's world from the thread alone
    request: NotRequired[dict[str, Any] | None]
    # parsed instruction: list of SubInstruction JSON documents (graph.instructions schema)
    sub_instructions: list[dict[str, Any]]
    destination: NotRequired[str | None]
    active_index: int
    # per sub-instruction constraint progress (object support, region states, turn references)
    constraint_states: list[dict[str, Any]]
    region_states: dict[str, dict[str, Any]]
    targets: dict[str, list[float]]  # sub-instruction index -> world [x, z] of its localised target
    # per sub-instruction: detector phrases, region phrases and the relevance query (aligned entities)
    vocabulary: list[dict[str, Any]]
    # ---- geometry (persistent) ------------------------------------------------------------------
    T_body_to_world: list[float]
    s0: float | None
    scale_estimates: list[float]
    map_manifest: str | None
    frame_index: int  # frames given to the geometry backend so far (seeds its per-frame noise)
    geometry_state: dict[str, Any]  # what the registration pipeline needs to resume exactly
    # ---- histories (persistent, bounded) --------------------------------------------------------
    pose_history: list[list[float]]  # [x, z, yaw_rad] per step
    waypoint_history: list[list[float]]  # [x, z, wp_x, wp_z] per waypoint decision
    action_history: list[int]
    waypoint_progress: list[float]  # geodesic metres to the unchanged active waypoint, per step
    failure_log: list[dict[str, Any]]  # what each recovery was triggered by (optional node)
    # ---- control (persistent) -------------------------------------------------------------------
    step: int  # actions taken inside the budget (the initial scan is outside it)
    scan_steps: int
    stagnation: int
    recovery_level: int
    recovery_attempts: int
    perception_cache: dict[str, Any]
    env_state: dict[str, Any]
    last_outcome: dict[str, Any]
    done: bool
    outcome: NotRequired[str | None]
    record: NotRequired[dict[str, Any] | None]
    # ---- transient ------------------------------------------------------------------------------
    waypoint: NotRequired[list[float] | None]
    short_term_goal: NotRequired[list[float] | None]
    pending_action: NotRequired[int | None]
    recovery_control: NotRequired[dict[str, Any] | None]


TRANSIENT_KEYS = ("waypoint", "short_term_goal", "pending_action", "recovery_control")
IDENTITY_POSE = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]


def initial_state(episode_id: str, instruction: str, seed: int) -> AgentState:
    """The state a new episode starts from."""
    return AgentState(
        episode_id=episode_id,
        instruction=instruction,
        seed=seed,
        phase="start",
        signal=None,
        came_from=None,
        sub_instructions=[],
        destination=None,
        active_index=0,
        constraint_states=[],
        vocabulary=[],
        region_states={},
        targets={},
        T_body_to_world=list(IDENTITY_POSE),
        s0=None,
        scale_estimates=[],
        map_manifest=None,
        frame_index=0,
        geometry_state={},
        pose_history=[],
        waypoint_history=[],
        action_history=[],
        waypoint_progress=[],
        failure_log=[],
        step=0,
        scan_steps=0,
        stagnation=0,
        recovery_level=0,
        recovery_attempts=0,
        perception_cache={},
        env_state={},
        last_outcome={},
        done=False,
        outcome=None,
        record=None,
        waypoint=None,
        short_term_goal=None,
        pending_action=None,
        recovery_control=None,
    )


def bounded(history: list[Any], item: Any, limit: int = HISTORY_LIMIT) -> list[Any]:
    """A new list with ``item`` appended, keeping the last ``limit`` entries."""
    out = [*history, item]
    return out[-limit:]


STATE_KEYS = frozenset(AgentState.__annotations__)
