"""The run of ``lgvln eval nav`` (graph/README.md §1; evals/nav_eval.py): what identifies it
(:class:`NavRun`, the digest of its threads), the agents and the named variants, its configuration
(the variant's overrides, then ``--set``, applied by ``graph.config.apply_overrides``) and topology,
and its world (the episodes and the digests of their houses)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from evals.datasets.r2r_ce import Episode

AgentName = Literal["lgvln", "random", "forward", "frontier", "follower"]
AGENTS: tuple[AgentName, ...] = ("lgvln", "random", "forward", "frontier", "follower")
GRAPH_AGENTS = ("lgvln", "frontier")
Executor = Literal["process", "ray"]

#: the named ablations of the graph agent: configuration overrides and/or a topology
VARIANTS: dict[str, str] = {
    "default": "the paper's graph and configuration",
    "no_recovery": "graph/topologies/no_recovery.toml: a detected failure ends the episode as unrecoverable "
    "(the recovery subgraph is never entered)",
    "no_hysteresis": "waypoint hysteresis off (mapping.hysteresis_margin = 0)",
    "no_scheduling": "semantic perception at every step that changes the pose (tau_p, tau_psi ~ 0)",
    "beta_a=0": "no descriptor (CleanDIFT) term in the value map (perception.beta_a = 0)",
    "beta_b=0": "no image-text (BLIP-2) term in the value map (perception.beta_b = 0)",
}
_VARIANT_OVERRIDES: dict[str, tuple[str, ...]] = {
    "default": (),
    "no_recovery": (),
    "no_hysteresis": ("mapping.hysteresis_margin=0.0",),
    # the smallest positive thresholds: every translation or rotation triggers perception
    "no_scheduling": ("perception.tau_p_m=1e-9", "perception.tau_psi_deg=1e-9"),
    "beta_a=0": ("perception.beta_a=0.0",),
    "beta_b=0": ("perception.beta_b=0.0",),
}


class NavEvalError(ValueError):
    """An evaluation that cannot run as asked: bad override, foreign output directory, bad records."""


# ---- the run ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class NavRun:
    """What identifies one evaluation run (one output directory)."""

    agent: AgentName
    profile: str = "mono"
    variant: str = "default"
    overrides: tuple[str, ...] = ()
    split: str = "val_unseen"
    houses: int = 2
    per_house: int = 3
    episodes: str | None = None
    episode_seed: int = 0
    max_actions: int | None = None
    topology: str | None = None  # a topology file editing the graph agent (plugins allowed)
    parser: str = "rules"  # instruction parser of the graph agent: rules | llm | hybrid
    model: str | None = None  # provider:name of the chat model for llm / hybrid

    def __post_init__(self) -> None:
        if self.agent not in AGENTS:
            raise NavEvalError(f"unknown agent {self.agent!r}; known: {', '.join(AGENTS)}")
        if self.variant not in VARIANTS:
            raise NavEvalError(f"unknown variant {self.variant!r}; known: {', '.join(VARIANTS)}")
        if self.agent != "lgvln" and (self.variant != "default" or self.overrides):
            raise NavEvalError(f"variants and --set apply to the graph agent 'lgvln', not to {self.agent!r}")
        if self.max_actions is not None and self.max_actions <= 0:
            raise NavEvalError(f"max_actions must be positive, got {self.max_actions}")
        if self.agent != "lgvln" and (self.topology or self.parser != "rules"):
            raise NavEvalError(
                f"--topology and --parser apply to the graph agent 'lgvln', not to {self.agent!r}"
            )
        if self.topology and self.variant != "default":
            raise NavEvalError("--topology edits the default graph; it cannot be combined with --variant")
        if self.parser != "rules" and not self.model:
            raise NavEvalError(f"--parser {self.parser} needs --model provider:name")
        config_for(self)  # unknown or invalid overrides fail here, before any work

    @property
    def uses_graph(self) -> bool:
        return self.agent in GRAPH_AGENTS

    @property
    def variant_key(self) -> str:
        """The variant as recorded: the name, with ``--set`` overrides appended (sorted)."""
        sets = ",".join(sorted(self.overrides))
        if not sets:
            return self.variant
        return sets if self.variant == "default" else f"{self.variant}+{sets}"

    def run_dict(self) -> dict[str, Any]:
        """The ``run`` object of every record and of the summary; ``split`` names the episode
        file (its file name) when the episodes come from one."""
        return {
            "agent": self.agent,
            "profile": self.profile if self.agent in GRAPH_AGENTS else None,
            "variant": self.variant_key,
            "split": Path(self.episodes).name if self.episodes else self.split,
        }

    def identity(self) -> dict[str, Any]:
        """Everything that changes the results (kept in ``run.json``; ``--limit`` is not part of it)."""
        return {
            "run": self.run_dict(),
            "episodes": self.episodes,
            "houses": None if self.episodes else self.houses,
            "per_house": None if self.episodes else self.per_house,
            "episode_seed": self.episode_seed,
            "max_actions": self.max_actions,
            **({"topology": _topology_digest(self.topology)} if self.topology else {}),
            **({"parser": self.parser, "model": self.model} if self.parser != "rules" else {}),
        }

    def thread(self, episode_id: int, digest: str) -> str:
        """The thread of one episode: ``<agent>/<variant>/<digest>/<episode_id>``, ``digest`` the
        short hash of :func:`thread_identity` (``--set`` overrides live in the digest, so the name
        and the trace file named after it stay short)."""
        return f"{self.agent}/{self.variant}/{digest}/{episode_id}"


#: hex digits of the run digest in a thread name (48 bits)
THREAD_DIGEST_CHARS = 12


def thread_identity(run: NavRun, config: Any, topology: Any) -> dict[str, Any]:
    """Everything that defines a graph run's episodes: agent, profile, variant and overrides, the
    whole resolved configuration (budget included), the topology, and the episodes (a file by its
    path and content hash, a generated split by its parameters)."""
    from graph.store import blob_hash

    if run.episodes:
        try:
            data = Path(run.episodes).read_bytes()
        except OSError as exc:
            raise NavEvalError(f"cannot read {run.episodes}: {exc.strerror or exc}") from None
        episodes: dict[str, Any] = {"file": run.episodes, "blake3": blob_hash(data)}
    else:
        episodes = {
            "split": run.split,
            "houses": run.houses,
            "per_house": run.per_house,
            "episode_seed": run.episode_seed,
        }
    return {
        "agent": run.agent,
        "profile": run.profile,
        "variant": run.variant,
        "overrides": sorted(run.overrides),
        "max_actions": run.max_actions,
        "config": config.model_dump(mode="json"),
        "topology": topology.as_dict(),
        "episodes": episodes,
    }


def identity_digest(identity: dict[str, Any]) -> str:
    from graph.store import blob_hash, json_bytes

    return blob_hash(json_bytes(identity))[:THREAD_DIGEST_CHARS]


def _topology_digest(path: str) -> dict[str, str]:
    """A topology file as a run's identity: its name and a digest of its text."""
    import hashlib

    from graph.topology import TopologySource

    src = TopologySource.read(path)
    return {
        "file": Path(path).name,
        "blake2b": hashlib.blake2b(src.text.encode(), digest_size=12).hexdigest(),
    }


def config_for(run: NavRun) -> Any:
    """The :class:`AgentConfig` of a run: defaults, the variant's overrides, then ``--set``; a bad
    override is a :class:`NavEvalError` naming what is allowed."""
    from graph.config import AgentConfig, ConfigOverrideError, apply_overrides

    try:
        config = apply_overrides(AgentConfig(), (*_VARIANT_OVERRIDES[run.variant], *run.overrides))
        return apply_overrides(config, [f"backends.profile={json.dumps(run.profile)}"])
    except ConfigOverrideError as exc:
        raise NavEvalError(str(exc)) from None


def topology_for_run(run: NavRun) -> Any:
    from evals.baselines import frontier_topology, no_recovery_topology
    from graph.nodes import default_topology

    if run.agent == "frontier":
        return frontier_topology()
    if run.variant == "no_recovery":
        return no_recovery_topology()
    if run.topology:
        from evals.agent import topology_for_file

        return topology_for_file(run.topology)
    return default_topology()


def load_world(run: NavRun) -> tuple[list[Episode], dict[str, str | None]]:
    """The run's episodes in file / generation order, and what fixes its world: the digest of the
    episodes as loaded (``episodes_blake3``) and of the house specs of their scenes
    (``houses_blake3``; None when the scenes are no generated houses, e.g. a Habitat dataset). Two
    runs with the same world ran over the same episodes in the same houses, however the episodes
    were named (a path, a split) and whatever the generator's version was."""
    from evals.datasets.generate import generate_split
    from evals.datasets.r2r_ce import load_episodes
    from evals.world.house import house_from_scene_id
    from evals.world.spec import houses_dir_for
    from graph.store import blob_hash, json_bytes

    specs: list[Any] | None
    if run.episodes:
        episodes = list(load_episodes(run.episodes))
        scenes = sorted({e.scene_id for e in episodes})
        specs = None
        if all(_is_generated_house(s) for s in scenes):
            specs = [house_from_scene_id(s, houses_dir_for(run.episodes)) for s in scenes]
    else:
        split = generate_split(run.split, run.houses, run.per_house, seed=run.episode_seed)  # type: ignore[arg-type]
        episodes, specs = list(split.episodes), list(split.houses)
    world: dict[str, str | None] = {
        "episodes_blake3": blob_hash(json_bytes([e.model_dump(mode="json") for e in episodes])),
        "houses_blake3": None
        if specs is None
        else blob_hash(json_bytes([s.model_dump(mode="json") for s in specs])),
    }
    return episodes, world


def _is_generated_house(scene_id: str) -> bool:
    from evals.world.spec import seed_from_scene_id

    try:
        seed_from_scene_id(scene_id)
    except ValueError:
        return False
    return True


def first_episodes(episodes: list[Episode], limit: int | None) -> list[Episode]:
    """The first ``limit`` of a run's episodes (all when ``limit`` is None)."""
    if limit is not None:
        if limit <= 0:
            raise NavEvalError(f"--limit must be positive, got {limit}")
        episodes = episodes[:limit]
    if not episodes:
        raise NavEvalError("no episodes to evaluate")
    return episodes


def select_episodes(run: NavRun, limit: int | None = None) -> list[Episode]:
    """The run's episodes in file / generation order, the first ``limit`` of them."""
    return first_episodes(load_world(run)[0], limit)
