"""Wires one episode of the world to the LangGraph agent: env adapter, perception profile, map,
parser, tracer and checkpoint store. The command line (``lgvln run`` / ``resume`` / ``fork`` /
``history`` / ``trace``) and the evaluation runner build their runners here.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from evals.agent_env import HouseNavEnv
from evals.datasets.r2r_ce import Episode, load_episodes
from evals.world.env import HouseEnv, WorldConfig
from evals.world.house import houses_dir_for
from graph import tracing
from graph.builder import Granularity
from graph.config import AgentConfig
from graph.context import RunContext
from graph.instructions import RuleParser
from graph.mapstore import new_map
from graph.nodes import default_topology
from graph.perception.profiles import build_stack
from graph.runner import EpisodeRunner, load_thread_meta
from graph.store import CheckpointStoreBase
from graph.topology import Topology, load_topology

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
    topology: str | None = None
    granularity: Granularity = "step"
    max_actions: int | None = None  # a shorter action budget than the paper's 150 (tests, demos)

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
    return houses_dir_for(spec.episodes) if spec.episodes else None


def topology_for(spec: RunSpec) -> Topology:
    base = default_topology()
    return base if not spec.topology else load_topology(spec.topology, base)


def build_runner(
    spec: RunSpec,
    store: CheckpointStoreBase,
    config: AgentConfig | None = None,
    episodes: list[Episode] | None = None,
    trace_path: str | Path | None = None,
    rerun_path: str | Path | None = None,
    env: HouseEnv | None = None,
    topology: Topology | None = None,
) -> tuple[EpisodeRunner, Episode]:
    """An :class:`EpisodeRunner` for one episode, with its environment already at the start.

    ``env``: a :class:`HouseEnv` holding the episode to reuse (its renderer is kept while the house
    stays the same; the evaluation runner passes one per worker process); ``topology``: a topology
    object used instead of ``spec.topology`` (evaluation variants and baselines).
    """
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
    if env is None:
        env = HouseEnv(
            episodes=[episode], config=WorldConfig.from_agent_config(config), houses_dir=run_houses_dir(spec)
        )
    nav = HouseNavEnv(
        env,
        episode.episode_id,
        simulator_depth=True,
        simulator_pose=stack.privileged_pose,
        simulator_semantics=stack.needs_segmentation,
    )
    recorders: list[tracing.Recorder] = [tracing.MemoryRecorder()]
    if trace_path is not None:
        recorders.append(tracing.JsonlRecorder(trace_path))
    tracer = tracing.Tracer(recorders)
    tracing.set_tracer(tracer)
    ctx = RunContext(
        config=config,
        env=nav,
        perception=stack,
        world_map=new_map(config),
        tracer=tracer,
        store=store,
        parser=RuleParser(),
    )
    if rerun_path is not None:
        from graph.recording import RerunRecorder

        ctx.recorder = RerunRecorder(rerun_path)
    topo = topology if topology is not None else topology_for(spec)
    return EpisodeRunner(ctx, store, topo, spec.granularity), episode


def trace_file(db: str | Path, thread: str) -> Path:
    """Where a thread's spans are written: ``<db stem>.traces/<thread>.jsonl`` beside the database."""
    p = Path(db)
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in thread)
    return p.with_name(p.name + ".traces") / f"{safe}.jsonl"


def spec_of_thread(store: CheckpointStoreBase, thread: str) -> RunSpec:
    return RunSpec.from_json(load_thread_meta(store, thread)["spec"])
