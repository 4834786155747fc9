"""Reference agents for the house env: a shortest-path follower (an oracle) and a random agent.

:class:`ShortestPathFollower` is greedy on the goal's geodesic distance field: each step it looks at
the position one FORWARD step would reach (with sliding collisions) along each of the headings its
turns can reach, and picks the heading whose landing cell is nearest the goal (ties keep the
current heading). If that is the current heading it moves, else it turns the shorter way towards
it. It calls STOP once the goal is within ``stop_distance_m`` or no heading gets closer. It reads
the simulator's ground truth (pose, field), so it bounds what an agent can score.

:class:`RandomAgent` draws actions from VLN-CE's random-baseline distribution (the action frequencies
of the R2R training split: 68 % forward, 15 % each turn, 2 % stop).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from evals.world.agent import forward_vector, slide_move
from evals.world.env import HouseEnv
from graph.env import FORWARD, STOP, TURN_LEFT, TURN_RIGHT

#: VLN-CE random baseline: P(STOP), P(FORWARD), P(LEFT), P(RIGHT)
RANDOM_ACTION_PROBS = (0.02, 0.68, 0.15, 0.15)


class ShortestPathFollower:
    """Greedy descent of the geodesic distance field with the discrete actions; see the module docstring."""

    def __init__(self, env: HouseEnv, stop_distance_m: float = 0.3, min_progress_m: float = 0.02) -> None:
        self.env = env
        self.stop_distance_m = stop_distance_m
        self.min_progress_m = min_progress_m

    def _distance(self, x: float, z: float) -> float:
        grid = self.env.grid
        row, col = grid.world_to_cell(x, z)
        return float(self.env.goal_field[row, col]) if grid.inside(row, col) else math.inf

    def act(self) -> int:
        env = self.env
        state = env.get_agent_state()
        x, _, z = state.position
        here = self._distance(x, z)
        if here <= self.stop_distance_m:
            return STOP
        turn = math.radians(env.config.turn_deg)
        n_headings = max(1, round(2.0 * math.pi / turn))
        step = env.config.forward_m
        best_k, best_d = 0, math.inf
        for k in range(n_headings):
            # k turns to the left (k > n/2 means turning right is shorter)
            offset = k if k <= n_headings // 2 else k - n_headings
            dx, dz = forward_vector(state.start_yaw_rad + (state.heading_steps + offset) * turn)
            moved = slide_move(env.grid, x, z, dx * step, dz * step)
            d = self._distance(moved.x, moved.z) + (0.01 if moved.collided else 0.0)
            if d < best_d - 1e-6:
                best_k, best_d = offset, d
        if best_d > here - self.min_progress_m:
            return STOP
        if best_k == 0:
            return FORWARD
        return TURN_LEFT if best_k > 0 else TURN_RIGHT


class RandomAgent:
    """Seeded random actions with VLN-CE's random-baseline frequencies."""

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def act(self) -> int:
        return int(self.rng.choice(4, p=RANDOM_ACTION_PROBS))


def run_episode(env: HouseEnv, agent: ShortestPathFollower | RandomAgent, **reset: Any) -> dict[str, Any]:
    """Runs one episode to its end; returns the final ``info`` (with ``info["metrics"]``)."""
    env.reset(**reset)
    while True:
        _, _, terminated, truncated, info = env.step(agent.act())
        if terminated or truncated:
            return info
