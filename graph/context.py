"""The runtime context handed to every node (LangGraph ``context_schema``): configuration, the
environment, perception, the Rust map, the checkpoint store, the tracer, the step values the nodes
of one subgraph run hand each other (:class:`StepData`) and what the nodes keep between steps
(:class:`RunCaches`).

Nothing here is checkpointed. Whatever a node needs from the context after a resume is either
rebuilt deterministically (the map from the state's manifest, images by re-rendering the
environment at the agent state kept in the graph state) or recomputed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from graph.config import AgentConfig
from graph.env import NavEnvironment, Observation
from graph.tracing import Tracer

if TYPE_CHECKING:
    import rust_tools
    from graph.instructions.schema import ParsedInstruction
    from graph.mapstore import _Version as MapVersion
    from graph.nodes.frames import FrameProducts, Perception, ValueCache
    from graph.perception.profiles import PerceptionStack
    from graph.perception.registration import FrameRecord
    from graph.store import BlobStore
    from graph.topology import NodeSpec


class StepDataError(RuntimeError):
    """A node read or gave a step value it does not declare, or read one no earlier node gave."""


@dataclass(frozen=True)
class StepValue:
    """A declared step value: its type (for documentation and ``lgvln graph nodes``) and whether a
    node that takes it needs an earlier node of the step to have given it (``required``) or copes
    with its absence (an optional value reads as None when nobody gave it)."""

    type_name: str
    required: bool
    doc: str


#: what the nodes of one subgraph run hand each other (never checkpointed: a resume re-runs the
#: whole step); nodes declare them with ``@node(takes=..., gives=...)``
STEP_VALUES: dict[str, StepValue] = {
    "obs": StepValue("graph.env.Observation", True, "the observation at the current agent state"),
    "frame": StepValue(
        "graph.nodes.frames.FrameProducts", True, "the step's frame reconstructed and registered in the world"
    ),
    "perception": StepValue(
        "graph.nodes.frames.Perception | None",
        False,
        "the semantic perception event of this step, if one ran",
    ),
}


class StepData:
    """The typed step values of one subgraph run (:data:`STEP_VALUES`), cleared when a subgraph run
    starts. A node reads and gives only what it declares; reading a required value that no earlier
    node gave is a :class:`StepDataError` (``lgvln graph check`` finds it before any run)."""

    def __init__(self) -> None:
        self._values: dict[str, Any] = {}
        self.node: NodeSpec | None = None  # the node running now (set by the builder)

    def clear(self) -> None:
        self._values.clear()

    def _declared(self, name: str, attr: str) -> None:
        spec = self.node
        if spec is not None and name not in getattr(spec, attr):
            verb = "reads" if attr == "takes" else "gives"
            raise StepDataError(
                f"node {spec.name} {verb} step value {name!r} without declaring it (@node({attr}=...))"
            )

    def _get(self, name: str) -> Any:
        self._declared(name, "takes")
        if name not in self._values:
            if STEP_VALUES[name].required:
                who = self.node.name if self.node is not None else "a reader"
                raise StepDataError(
                    f"{who} takes step value {name!r}, which no earlier node of this step gave"
                )
            return None
        return self._values[name]

    def _set(self, name: str, value: Any) -> None:
        self._declared(name, "gives")
        self._values[name] = value

    def peek(self, name: str) -> Any:
        """A step value or None, for observers outside the nodes (figures, recordings)."""
        return self._values.get(name)

    @property
    def obs(self) -> Observation:
        out: Observation = self._get("obs")
        return out

    @obs.setter
    def obs(self, value: Observation) -> None:
        self._set("obs", value)

    @property
    def frame(self) -> FrameProducts:
        out: FrameProducts = self._get("frame")
        return out

    @frame.setter
    def frame(self, value: FrameProducts) -> None:
        self._set("frame", value)

    @property
    def perception(self) -> Perception | None:
        out: Perception | None = self._get("perception")
        return out

    @perception.setter
    def perception(self, value: Perception | None) -> None:
        self._set("perception", value)


class InstructionParser(Protocol):
    """What ``parse_instruction`` needs of a parser (graph.instructions: rules, LLM, hybrid)."""

    def parse(self, instruction: str) -> ParsedInstruction: ...


class StepRecorder(Protocol):
    """What receives every navigation step when recording (graph.recording.RerunRecorder, the
    figure capture of evals.figures): the frame, the plan and its local window."""

    def log_step(
        self,
        step: int,
        fp: FrameProducts,
        plan: rust_tools.PlanOutcome | None,
        window: rust_tools.LocalWindow,
        height_m: float,
    ) -> None: ...

    def close(self) -> None: ...


@dataclass
class RunCaches:
    """What nodes keep in memory between steps, never checkpointed: each field is either restored
    from the state by :func:`graph.builder.prepare_context` (which starts from a fresh one) or
    recomputed when missing, so a resume behaves like the uninterrupted run."""

    #: the observation the last action returned (``act``, recovery, ``verify_stop``), taken by the
    #: next step's ``observe`` instead of rendering again
    next_obs: Observation | None = None
    #: failed semantic perception calls per (episode, step), for the node's retry budget
    perceive_attempts: dict[tuple[str, int], int] = field(default_factory=dict)
    #: the initial scan's relevance score and registered heading per scan heading, for
    #: ``initial_orientation`` (the same subgraph run)
    scan_scores: list[float] = field(default_factory=list)
    scan_headings_rad: list[float] | None = None
    #: the last stored value cache (its blob hash and decoded content), which the next perception
    #: event reprojects
    value_prev: tuple[str, ValueCache] | None = None
    #: the half-resolution camera the value cache is reprojected with
    half_camera: rust_tools.PinholeCamera | None = None
    #: the odometry reference frame the last exported geometry state refers to
    odometry_ref: FrameRecord | None = None
    #: the map manifest of the last commit and the stored version of each tile (graph.mapstore)
    map_manifest: dict[str, str] = field(default_factory=dict)
    map_versions: dict[str, MapVersion] = field(default_factory=dict)


@dataclass
class RunContext:
    """Everything a node may use besides the state."""

    config: AgentConfig
    env: NavEnvironment
    perception: PerceptionStack
    world_map: rust_tools.GlobalMap
    tracer: Tracer
    store: BlobStore | None = None  # where map tiles and value caches go (content-addressed)
    parser: InstructionParser | None = None  # needed by parse_instruction only
    recorder: StepRecorder | None = None  # when recording (--rerun, figures)
    step: StepData = field(default_factory=StepData)
    caches: RunCaches = field(default_factory=RunCaches)
    #: the thread and state digest this context was left at by the last finished subgraph run
    #: (None while a run is in flight); another value at a run's start makes the builder restore
    #: the map, environment and registration pipeline to the state first (graph.runner.prepare)
    synced: str | None = None
    #: the environment's agent state at the episode's start (what a state without one restores)
    start_env_state: dict[str, Any] | None = None

    def rng(self, seed: int, step: int, salt: int) -> np.random.Generator:
        """The generator for one random choice: a pure function of (episode seed, step, purpose), so
        a resumed step draws exactly what the uninterrupted run drew (graph/README.md §4)."""
        return np.random.default_rng([seed, step, salt])
