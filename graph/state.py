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

import math
from typing import Any, NotRequired, TypedDict, get_type_hints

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
    # trackers of the later sub-instructions watched while the active one runs (graph.following),
    # by sub-instruction index
    watch: dict[str, dict[str, Any]]
    # what the planner is committed to beyond the semantic waypoint (graph.explore): an exploration
    # frontier or a target approach, {"mode", "xz", "since" (step), "sub" (index)}, or None
    commitment: dict[str, Any] | None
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
    recovery_attempts: int  # consecutive attempts without progress in between (R_max bounds them)
    recoveries: NotRequired[int]  # every attempt of the episode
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
        watch={},
        commitment=None,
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
        recoveries=0,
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


#: state keys holding a Sim(3) pose ``[s, qx, qy, qz, qw, tx, ty, tz]``
POSE_KEYS = frozenset({"T_body_to_world"})


def validate_updates(updates: dict[str, Any]) -> dict[str, Any]:
    """``updates`` (e.g. of a fork) checked against the state's types: each value must be of its
    key's declared type, strictly (a string is not an int, a phase outside its ``Literal`` is
    refused), and a pose is 8 finite numbers with a positive scale and a unit quaternion. Returns
    the validated values; raises ``ValueError`` (one line) naming the first bad key."""
    from pydantic import TypeAdapter, ValidationError

    hints = get_type_hints(AgentState)
    out: dict[str, Any] = {}
    for key, value in updates.items():
        if key not in hints:
            raise ValueError(f"unknown state key {key!r}")
        try:
            checked = TypeAdapter(hints[key]).validate_python(value, strict=True)
        except ValidationError as exc:
            err = exc.errors()[0]
            where = "".join(f"[{p}]" for p in err["loc"])
            raise ValueError(f"{key}{where}: {err['msg']} (got {value!r:.60})") from None
        if key in POSE_KEYS:
            _check_pose(key, checked)
        out[key] = checked
    return out


def _check_pose(key: str, pose: list[float]) -> None:
    if len(pose) != 8:
        raise ValueError(f"{key}: a pose is 8 numbers [s, qx, qy, qz, qw, tx, ty, tz], got {len(pose)}")
    if not all(math.isfinite(v) for v in pose):
        raise ValueError(f"{key}: every number of a pose must be finite")
    if pose[0] <= 0.0:
        raise ValueError(f"{key}: the scale s must be > 0, got {pose[0]}")
    norm = math.sqrt(sum(v * v for v in pose[1:5]))
    if abs(norm - 1.0) > 1e-6:
        raise ValueError(f"{key}: the quaternion must have unit norm, its norm is {norm:.6g}")
