"""Baselines of ``lgvln eval nav``: the agents the graph is compared against (issue 8).

- ``random``: VLN-CE's random baseline (:class:`evals.world.follower.RandomAgent`, seeded per episode).
- ``forward``: always FORWARD; after a collision it turns a random number of turns (1 to half a
  circle) in a random direction, then goes forward again. It never calls STOP by itself.
- ``follower``: :class:`evals.world.follower.ShortestPathFollower` on the simulator's geodesic
  field, the upper bound.
- ``frontier``: language-blind frontier exploration (like VLFM without its value map) built from the
  SAME parts as our agent: the perception profile's geometry (initial scan, metric scale,
  registration), the Rust global map (``graph.mapstore.new_map``) and its FMM planner. It is a
  topology of the graph itself (:func:`frontier_topology`) whose navigation step is
  ``observe -> geometry -> fuse_map -> frontier_plan -> act -> frontier_monitor -> commit_map``:
  checkpoints, resume and the episode record are exactly the graph agent's.

The first three run on the :class:`evals.world.env.HouseEnv` directly (:func:`run_simple_episode`)
and, like the graph, end without STOP once the action budget (``AgentConfig.actions.max_actions``) is used up.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from langgraph.runtime import Runtime
from numpy.typing import NDArray

import graph
import rust_tools
from evals.world.env import HouseEnv
from evals.world.follower import RandomAgent, ShortestPathFollower
from graph import tracing
from graph.context import RunContext
from graph.env import ACTION_CODES, FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from graph.nodes import default_topology
from graph.nodes.common import pose_xz_yaw
from graph.state import AgentState
from graph.topology import Topology, load_topology, node

SimpleAgentName = Literal["random", "forward", "follower"]
SIMPLE_AGENTS: tuple[SimpleAgentName, ...] = ("random", "forward", "follower")


# ---- agents on the environment -------------------------------------------------------------------


class ForwardAgent:
    """FORWARD until a collision, then a random number of turns in a random direction (seeded)."""

    def __init__(self, env: HouseEnv, seed: int) -> None:
        self.env = env
        self.rng = np.random.default_rng(seed)
        self._turns: list[int] = []
        self._n_headings = max(2, round(360.0 / env.config.turn_deg))

    def act(self) -> int:
        state = self.env.get_agent_state()
        if not self._turns and state.collided and state.collided[-1] and state.actions[-1] == FORWARD:
            k = int(self.rng.integers(1, self._n_headings // 2 + 1))
            turn = TURN_LEFT if self.rng.random() < 0.5 else TURN_RIGHT
            self._turns = [turn] * k
        if self._turns:
            return self._turns.pop()
        return FORWARD


@dataclass(frozen=True)
class SimpleResult:
    """One finished episode of a simple baseline."""

    actions: list[int]
    positions: list[tuple[float, float, float]]
    metrics: dict[str, Any]
    #: "stop" (the agent called STOP) or "budget" (the budget ran out and STOP was issued for it)
    outcome: Literal["stop", "budget"]


def _seed(run_seed: int, episode_id: int) -> int:
    """One seed per (run, episode): the same actions whatever worker runs the episode."""
    return int(np.random.SeedSequence([run_seed, episode_id]).generate_state(1)[0])


def run_simple_episode(
    env: HouseEnv, agent: SimpleAgentName, episode_id: int, max_actions: int, seed: int = 0
) -> SimpleResult:
    """Runs ``agent`` on episode ``episode_id`` of ``env`` for at most ``max_actions`` actions before STOP."""
    if max_actions <= 0:
        raise ValueError(f"max_actions must be positive, got {max_actions}")
    env.reset(options={"episode_id": episode_id})
    policy: RandomAgent | ForwardAgent | ShortestPathFollower
    if agent == "random":
        policy = RandomAgent(_seed(seed, episode_id))
    elif agent == "forward":
        policy = ForwardAgent(env, _seed(seed, episode_id))
    elif agent == "follower":
        policy = ShortestPathFollower(env)
    else:
        raise ValueError(f"unknown simple agent {agent!r}; known: {', '.join(SIMPLE_AGENTS)}")
    outcome: Literal["stop", "budget"] = "budget"
    done = False
    while not done:
        state = env.get_agent_state()
        # out of budget: the episode ends without STOP (see ActionConfig.budget_spent)
        if len(state.actions) >= max_actions:
            break
        action = policy.act()
        if action == STOP:
            outcome = "stop"
        _, _, terminated, truncated, _ = env.step(action)
        done = bool(terminated or truncated)
    final = env.get_agent_state()
    return SimpleResult(
        actions=list(final.actions),
        positions=list(final.positions),
        metrics=env.episode_metrics().model_dump(mode="json"),
        outcome=outcome,
    )


# ---- frontier exploration as a graph topology ---------------------------------------------------


def _one_hot(shape: tuple[int, int], cell: tuple[int, int]) -> NDArray[np.bool_]:
    out = np.zeros(shape, dtype=bool)
    out[cell] = True
    return out


@dataclass(frozen=True)
class FrontierChoice:
    """The nearest reachable frontier and the action towards it (window cells, world metres)."""

    frontier_xz: tuple[float, float] | None
    goal_xz: tuple[float, float] | None
    path_length_m: float | None
    action: str | None  # "FORWARD" | "TURN_LEFT" | "TURN_RIGHT", None when no frontier is left


def nearest_frontier(
    world_map: rust_tools.GlobalMap,
    agent_xz: tuple[float, float],
    yaw_rad: float,
    *,
    window_cells: int,
    d_safe_m: float,
    snap_radius_m: float,
    min_distance_m: float,
    horizon_m: float,
    turn_tolerance_deg: float,
    previous_xz: tuple[float, float] | None = None,
) -> FrontierChoice:
    """Nearest (geodesic) frontier of the safe reachable region farther than ``min_distance_m``,
    and the discrete action of the FMM descent towards it (Habitat yaw, world metres).

    A frontier cell is a safe-region cell with an unknown 4-neighbour (``rust_tools.frontiers``);
    distances are Fast Marching geodesics through the safe region; ties go to the first cell in
    row-major order, so the choice is deterministic. The agent commits to its target: while a
    frontier cell lies within ``min_distance_m`` of ``previous_xz`` (the last target) and is still
    farther than ``min_distance_m`` from the agent, the nearest such cell stays the target (without
    this, turning towards a target reveals cells that move the nearest frontier behind the agent,
    and it spins in place). No safe seed cell (nothing mapped around the agent yet) gives
    ``TURN_LEFT`` to look for free space, like the graph's planner.
    """
    res = world_map.resolution_m
    win = world_map.local_window(agent_xz, window_cells)
    agent = win.world_to_window(*agent_xz)
    if agent is None:
        raise ValueError(f"agent at {agent_xz} is outside its own window")
    mask, seed = rust_tools.safe_region(
        win.navigable, win.occupied, agent, d_safe_m=d_safe_m, resolution_m=res, snap_radius_m=snap_radius_m
    )
    if seed is None:
        return FrontierChoice(None, None, None, "TURN_LEFT")
    cells = np.argwhere(rust_tools.frontiers(mask, win.known))
    if len(cells) == 0:
        return FrontierChoice(None, None, None, None)
    shape = (int(mask.shape[0]), int(mask.shape[1]))
    from_agent = rust_tools.fmm_distance(mask, _one_hot(shape, seed), res)
    d = from_agent[cells[:, 0], cells[:, 1]]
    ok = np.isfinite(d) & (d > min_distance_m)
    if not ok.any():
        return FrontierChoice(None, None, None, None)
    i = int(np.flatnonzero(ok)[np.argmin(d[ok])])
    if previous_xz is not None:
        prev = win.world_to_window(*previous_xz)
        if prev is not None:
            gap_m = np.hypot(cells[:, 0] - prev[0], cells[:, 1] - prev[1]) * res
            near = ok & (gap_m <= min_distance_m)
            if near.any():
                i = int(np.flatnonzero(near)[np.argmin(gap_m[near])])
    target = (int(cells[i, 0]), int(cells[i, 1]))
    to_target = rust_tools.fmm_distance(mask, _one_hot(shape, target), res, stop_at=seed)
    stg = rust_tools.short_term_goal(to_target, seed, horizon_m / res)
    frontier_xz = win.window_to_world(*target)
    if stg is None:
        return FrontierChoice(frontier_xz, None, float(d[i]), "TURN_LEFT")
    goal_xz = win.window_to_world(*stg[0])
    action, _ = rust_tools.discrete_action(agent_xz, yaw_rad, goal_xz, turn_tolerance_deg)
    return FrontierChoice(frontier_xz, goal_xz, float(d[i]), action)


@node(
    "frontier_plan",
    reads={"T_body_to_world", "step", "waypoint"},
    writes={"waypoint", "short_term_goal", "pending_action"},
    emits={"stop"},
)
def frontier_plan(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Frontier baseline: the next action towards the nearest reachable frontier; STOP when none is left."""
    ctx = runtime.context
    m = ctx.config.mapping
    x, z, yaw = pose_xz_yaw(state["T_body_to_world"])
    wp = state.get("waypoint")
    previous_xz = None if wp is None else (float(wp[0]), float(wp[1]))
    choice = tracing.call(
        "baselines.nearest_frontier",
        nearest_frontier,
        ctx.world_map,
        (x, z),
        yaw,
        window_cells=m.local_window_cells,
        d_safe_m=m.d_safe_m,
        snap_radius_m=m.snap_radius_m,
        # a frontier within the waypoint arrival distance counts as reached
        min_distance_m=m.d_wp_m,
        horizon_m=m.planning_horizon_m,
        turn_tolerance_deg=m.turn_tolerance_deg,
        previous_xz=previous_xz,
    )
    if choice.action is None:
        return {"pending_action": STOP, "signal": "stop", "waypoint": None, "short_term_goal": None}
    return {
        "pending_action": ACTION_CODES[choice.action],
        "waypoint": None if choice.frontier_xz is None else list(choice.frontier_xz),
        "short_term_goal": None if choice.goal_xz is None else list(choice.goal_xz),
    }


@node("frontier_monitor", reads={"step", "signal"}, emits={"budget"})
def frontier_monitor(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Frontier baseline: termination once the action budget is used up (no failure detection)."""
    if state["signal"] is None and runtime.context.config.actions.budget_spent(state["step"]):
        return {"signal": "budget"}
    return {}


def frontier_topology() -> Topology:
    """The frontier baseline as a graph: no instruction parsing, no semantics, no constraints, no
    recovery (a detected failure cannot happen: its monitor only watches the budget)."""
    base = default_topology()
    topo = Topology(
        subgraphs={
            "initialization": ["initial_scan", "initial_orientation", "commit_map_init"],
            "navigation": [
                "observe",
                "geometry",
                "fuse_map",
                "frontier_plan",
                "act",
                "frontier_monitor",
                "commit_map",
            ],
            "termination": list(base.subgraphs["termination"]),
        },
        routes={k: r for k, r in base.routes.items() if k in ("initialization", "navigation")},
        entry="initialization",
    )
    ends = {"failure": "termination", "stop": "termination", "budget": "termination"}
    return topo.route("navigation", {"continue": "navigation", **ends})


#: the topology files shipped with the graph (``graph/topologies``)
TOPOLOGIES_DIR = Path(graph.__file__).parent / "topologies"


def no_recovery_topology() -> Topology:
    """The graph without recovery (``graph/topologies/no_recovery.toml``): a detected navigation
    failure goes straight to termination and ends the episode as unrecoverable."""
    return load_topology(TOPOLOGIES_DIR / "no_recovery.toml", default_topology())
