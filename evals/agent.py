"""Wires one episode of the world to the LangGraph agent: env adapter, perception profile, map,
parser, tracer and checkpoint store. The command line (``lgvln run`` / ``resume`` / ``fork`` /
``history`` / ``trace``) and the evaluation runner build their runners here.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from evals.datasets.r2r_ce import Episode, load_episodes
from graph import tracing
from graph.builder import Granularity
from graph.config import AgentConfig
from graph.context import RunContext
from graph.instructions import RuleParser
from graph.mapstore import new_map
from graph.nodes import default_library, default_topology
from graph.runner import EpisodeRunner, load_thread_meta
from graph.store import CheckpointStoreBase
from graph.topology import NodeLibrary, Topology, TopologyError, TopologySource, load_topology

if TYPE_CHECKING:  # the world is imported when a runner is built, not to read a thread's history
    from evals.world.env import HouseEnv

PARSERS = ("rules", "llm", "hybrid")

#: the embedded default: generated val_unseen houses (seed range of that split)
DEFAULT_SPLIT = "val_unseen"
DEFAULT_HOUSES = 2
DEFAULT_PER_HOUSE = 3


class AgentSetupError(ValueError):
    """A run that cannot be set up: unknown episode, bad episode file, bad topology."""


@dataclass(frozen=True)
class RunSpec:
    """Everything needed to rebuild a thread's world and agent (kept in the thread metadata)."""

    episode_id: int
    profile: str = "mono"
    episodes: str | None = None
    split: str = DEFAULT_SPLIT
    houses: int = DEFAULT_HOUSES
    per_house: int = DEFAULT_PER_HOUSE
    episode_seed: int = 0
    topology: str | None = None  # the topology file given (a path, kept for messages)
    granularity: Granularity = "step"
    max_actions: int | None = None  # a shorter action budget than the paper's 150 (tests, demos)
    #: the topology file's text, format and path as read when the thread started
    #: (graph.topology.TopologySource.to_json): a resume needs neither the file nor a flag
    topology_source: dict[str, str] | None = None
    parser: str = "rules"  # rules | llm | hybrid (graph.instructions)
    model: str | None = None  # provider:name of the chat model for llm / hybrid

    def __post_init__(self) -> None:
        if self.parser not in PARSERS:
            raise AgentSetupError(f"unknown parser {self.parser!r}; known: {', '.join(PARSERS)}")
        if self.parser != "rules" and not self.model:
            raise AgentSetupError(f"--parser {self.parser} needs --model provider:name")
        if self.topology and self.topology_source is None:
            object.__setattr__(self, "topology_source", TopologySource.read(self.topology).to_json())

    def to_json(self) -> dict[str, Any]:
        return dict(self.__dict__)

    @staticmethod
    def from_json(d: dict[str, Any]) -> RunSpec:
        keys = RunSpec.__dataclass_fields__
        return RunSpec(**{k: v for k, v in d.items() if k in keys})


def load_run_episodes(spec: RunSpec) -> list[Episode]:
    """The episodes of a spec: a file, or the generated split (deterministic from its seed)."""
    if spec.episodes:
        return list(load_episodes(spec.episodes))
    from evals.datasets.generate import generate_split

    return list(generate_split(spec.split, spec.houses, spec.per_house, seed=spec.episode_seed).episodes)  # type: ignore[arg-type]


def run_houses_dir(spec: RunSpec) -> Path | None:
    """Where the scenes of a spec's episodes are: ``houses/`` beside its episode file (None for the
    generated split, whose houses the generator makes)."""
    from evals.world.spec import houses_dir_for

    return houses_dir_for(spec.episodes) if spec.episodes else None


def topology_for(spec: RunSpec, load_plugins: bool = True) -> Topology:
    """The spec's topology: the default, edited by the recorded topology file (its plugins imported
    unless ``load_plugins`` is False: a graph built only to read a thread's history)."""
    base = default_topology()
    if spec.topology_source is not None:
        return TopologySource.from_json(spec.topology_source).load(base, load_plugins)
    return base if not spec.topology else load_topology(spec.topology, base)


def library_for(topo: Topology, load_plugins: bool = True) -> NodeLibrary:
    """The nodes and routers a run's topology may name: the paper's (``graph.nodes``), the
    baselines' (``evals.baselines``) and the modules the topology names as ``plugins`` (not
    imported when ``load_plugins`` is False: a graph built only to read a thread's history)."""
    import evals.baselines

    library = default_library().with_modules(evals.baselines)
    return library.with_plugins(topo.plugins) if load_plugins else library


def topology_for_file(path: str) -> Topology:
    """The default topology edited by a topology file (its plugins imported)."""
    return load_topology(path, default_topology())


def make_parser(spec: RunSpec, parser: Any = None) -> Any:
    """The instruction parser of a run: ``parser`` when given (a parser, or any LangChain chat model,
    used as ``spec.parser`` says: llm, or hybrid), else the one the spec names."""
    from langchain_core.language_models import BaseChatModel

    if parser is not None and not isinstance(parser, BaseChatModel):
        return parser
    if parser is None and spec.parser == "rules":
        return RuleParser()
    from graph.instructions.llm import HybridParser, LLMParser, build_chat_model

    if parser is None:
        try:
            parser = build_chat_model(str(spec.model))
        except ValueError as exc:
            raise AgentSetupError(str(exc)) from None
    if spec.parser == "hybrid":
        return HybridParser(parser, model_name=spec.model)
    return LLMParser(parser, model_name=spec.model)


def build_runner(
    spec: RunSpec,
    store: CheckpointStoreBase,
    config: AgentConfig | None = None,
    episodes: list[Episode] | None = None,
    trace_path: str | Path | None = None,
    rerun_path: str | Path | None = None,
    env: HouseEnv | None = None,
    topology: Topology | None = None,
    parser: Any = None,
    library: NodeLibrary | None = None,
) -> tuple[EpisodeRunner, Episode]:
    """An :class:`EpisodeRunner` for one episode, with its environment already at the start.

    ``env``: a :class:`HouseEnv` holding the episode to reuse (its renderer is kept while the house
    stays the same; the evaluation runner passes one per worker process); ``topology``: a topology
    object used instead of ``spec.topology`` (evaluation variants and baselines); ``parser``: an
    instruction parser or a LangChain chat model (see :func:`make_parser`); ``library``: the nodes
    and routers the topology names (default :func:`library_for` the topology).
    """
    ctx, episode = build_context(spec, store, config, episodes, trace_path, rerun_path, env, parser)
    topo = topology if topology is not None else topology_for(spec)
    lib = library if library is not None else library_for(topo)
    return EpisodeRunner(ctx, store, topo, lib, spec.granularity), episode


def build_context(
    spec: RunSpec,
    store: Any,
    config: AgentConfig | None = None,
    episodes: list[Episode] | None = None,
    trace_path: str | Path | None = None,
    rerun_path: str | Path | None = None,
    env: HouseEnv | None = None,
    parser: Any = None,
) -> tuple[RunContext, Episode]:
    """The :class:`RunContext` of one episode (world at its start, perception, map, tracer, parser);
    ``store`` is where the map tiles go (a checkpoint store or any ``graph.store.BlobStore``)."""
    from evals.agent_env import HouseNavEnv
    from evals.world.env import HouseEnv, WorldConfig
    from graph.perception.profiles import build_stack

    config = config or AgentConfig()
    if spec.max_actions is not None:
        config = config.model_copy(
            update={"actions": config.actions.model_copy(update={"max_actions": spec.max_actions})}
        )
    episodes = episodes if episodes is not None else load_run_episodes(spec)
    by_id = {e.episode_id: e for e in episodes}
    if spec.episode_id not in by_id:
        some = ", ".join(str(e) for e in sorted(by_id)[:10])
        raise AgentSetupError(f"unknown episode {spec.episode_id}; the episodes here are {some}, ...")
    episode = by_id[spec.episode_id]
    config = config.model_copy(
        update={"backends": config.backends.model_copy(update={"profile": spec.profile})}
    )
    stack = build_stack(config, episode_seed=episode.episode_id)
    try:
        if env is None:
            env = HouseEnv(
                episodes=[episode],
                config=WorldConfig.from_agent_config(config),
                houses_dir=run_houses_dir(spec),
            )
        nav = HouseNavEnv(
            env,
            episode.episode_id,
            simulator_depth=True,
            simulator_pose=stack.privileged_pose,
            simulator_semantics=stack.needs_segmentation,
        )
    except ValueError as exc:  # the episode does not fit its house (a start inside a wall, ...)
        raise AgentSetupError(str(exc)) from None
    recorders: list[tracing.Recorder] = [tracing.MemoryRecorder()]
    if trace_path is not None:
        recorders.append(tracing.JsonlRecorder(trace_path))
    tracer = tracing.Tracer(recorders)  # the run's one tracer, active in its nodes (graph.builder)
    ctx = RunContext(
        config=config,
        env=nav,
        perception=stack,
        world_map=new_map(config),
        tracer=tracer,
        store=store,
        parser=make_parser(spec, parser),
        start_env_state=nav.get_agent_state(),
    )
    if rerun_path is not None:
        from graph.recording import RerunRecorder

        ctx.recorder = RerunRecorder(rerun_path)
    return ctx, episode


@dataclass
class Agent:
    """The agent for one episode, as LangGraph objects: ``graph`` (compiled with the store's
    checkpointer), its ``context``, and the episode. Run it with any LangGraph call, e.g.
    ``agent.graph.stream(agent.input(), agent.config("t1"), context=agent.context, subgraphs=True)``."""

    graph: Any
    context: RunContext
    episode: Episode
    store: CheckpointStoreBase

    def input(self) -> dict[str, Any]:
        """The state the episode starts from."""
        from graph.state import initial_state

        ep = self.episode
        return dict(initial_state(str(ep.episode_id), ep.instruction.instruction_text, int(ep.episode_id)))

    def config(self, thread: str, checkpoint_id: str | None = None) -> Any:
        """The run config of a thread (optionally at one of its checkpoints)."""
        from graph.runner import thread_config

        return thread_config(thread, checkpoint_id)


def build_agent(
    episode: int = 1,
    *,
    store: CheckpointStoreBase,
    split: str = DEFAULT_SPLIT,
    profile: str = "mono",
    episodes: str | None = None,
    max_actions: int | None = None,
    topology: Topology | str | None = None,
    parser: Any = None,
    checkpointer: Any = None,
    library: NodeLibrary | None = None,
) -> Agent:
    """The Python API: the agent of one episode on ``store`` (``graph.store.open_store(path_or_url)``).

    ``topology``: a :class:`Topology` (e.g. ``default_topology().replace("navigation", "plan",
    "my_plan")``) or a topology file; ``parser``: ``"rules"``, an instruction parser, or any
    LangChain chat model (decomposition as ``llm``); ``checkpointer``: another LangGraph saver on
    the same database (``graph.store.async_saver`` for ``astream``), default the store's own;
    ``library``: the nodes and routers the topology names (default :func:`library_for` it)."""
    from graph.builder import build_graph

    spec = RunSpec(
        episode_id=episode,
        split=split,
        profile=profile,
        episodes=episodes,
        max_actions=max_actions,
        topology=topology if isinstance(topology, str) else None,
    )
    ctx, ep = build_context(spec, store, parser=None if parser == "rules" else parser)
    topo = topology if isinstance(topology, Topology) else topology_for(spec)
    lib = library if library is not None else library_for(topo)
    graph = build_graph(topo, lib, checkpointer if checkpointer is not None else store.saver)
    return Agent(graph, ctx, ep, store)


#: longest trace file stem (file systems allow 255 bytes per name, with ".jsonl")
MAX_TRACE_NAME = 200


def trace_file(db: str | Path, thread: str) -> Path:
    """Where a thread's spans are written: ``<db stem>.traces/<thread>.jsonl`` beside the database.
    A name too long for a file system (a run with many ``--set`` overrides) keeps its first
    characters and gets a hash of the whole thread name instead of the rest."""
    p = Path(db)
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in thread)
    if len(safe) > MAX_TRACE_NAME:
        digest = hashlib.blake2b(thread.encode(), digest_size=8).hexdigest()
        safe = f"{safe[: MAX_TRACE_NAME - len(digest) - 1]}-{digest}"
    return p.with_name(p.name + ".traces") / f"{safe}.jsonl"


def spec_of_thread(store: CheckpointStoreBase, thread: str) -> RunSpec:
    meta = load_thread_meta(store, thread)
    if "spec" not in meta:
        raise AgentSetupError(f"thread {thread!r} was not started by lgvln run / eval nav (no run spec)")
    return RunSpec.from_json(meta["spec"])


def inspect_runner(store: CheckpointStoreBase, thread: str) -> EpisodeRunner:
    """A runner that reads a thread's checkpoints without building its world, perception or plugins
    (``lgvln history``, ``lgvln map``): the graph has the thread's recorded shape, its nodes never run."""
    spec = spec_of_thread(store, thread)
    try:
        topo = topology_for(spec, load_plugins=False)
    except TopologyError as exc:
        raise AgentSetupError(f"the topology recorded for thread {thread!r} cannot be read: {exc}") from None
    return EpisodeRunner.inspector(store, topo, library_for(topo, load_plugins=False), spec.granularity)
