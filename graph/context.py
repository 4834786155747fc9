"""The runtime context handed to every node (LangGraph ``context_schema``): configuration, the
environment, perception, the Rust map, the checkpoint store and the tracer.

Nothing here is checkpointed. Whatever a node needs from the context after a resume is either
rebuilt deterministically (the map from the state's manifest, images by re-rendering the
environment at the agent state kept in the graph state) or recomputed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from graph.config import AgentConfig
from graph.env import NavEnvironment, Observation
from graph.tracing import Tracer

if TYPE_CHECKING:
    from graph.store import CheckpointStoreBase


@dataclass
class StepScratch:
    """Arrays passed between the nodes of one decision step; cleared by the first node of a step.

    Only valid within one step, which a resume always re-runs from its beginning."""

    obs: Observation | None = None
    values: dict[str, Any] = field(default_factory=dict)

    def clear(self) -> None:
        self.obs = None
        self.values.clear()


@dataclass
class RunContext:
    """Everything a node may use besides the state."""

    config: AgentConfig
    env: NavEnvironment
    perception: Any  # graph.perception.profiles.PerceptionStack (Any keeps this module light)
    world_map: Any  # rust_tools.GlobalMap
    tracer: Tracer
    store: CheckpointStoreBase | None = None
    parser: Any = None  # graph.instructions parser with .parse(text) -> ParsedInstruction
    recorder: Any = None  # graph.recording.RerunRecorder when --rerun is given
    scratch: StepScratch = field(default_factory=StepScratch)
    caches: dict[str, Any] = field(default_factory=dict)

    def rng(self, seed: int, step: int, salt: int) -> np.random.Generator:
        """The generator for one random choice: a pure function of (episode seed, step, purpose), so
        a resumed step draws exactly what the uninterrupted run drew (DESIGN §4)."""
        return np.random.default_rng([seed, step, salt])
