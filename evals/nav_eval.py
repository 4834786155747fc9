"""``lgvln eval nav``: parallel, resumable navigation evaluation of the graph, its ablations and the
baselines (issue 8).

Output (the contract ``lgvln report`` reads), in ``--out DIR``, one (agent, profile, variant) per DIR:

- ``episodes.jsonl``: one JSON object per episode run, appended whole and fsynced (the format and
  its one reader and writer are :mod:`evals.rundir`); a later line of an episode replaces an earlier
  one. A write that cannot be completed (a full disk) is undone and fails the command; a last line
  cut short by a kill is dropped on the next run.
- ``summary.json``: ``episodes``, ``sr``, ``spl``, ``osr`` (fractions in [0, 1]), ``ne_m`` (mean final
  geodesic distance to the goal, m), ``ndtw``, ``sdtw``, ``steps_mean`` (actions incl. STOP),
  ``sec_per_episode`` (mean worker seconds per episode; a resumed episode counts only the time of
  its resumed part), ``errors`` and ``error_episodes`` (episodes whose run raised; their records
  say why) and ``run``; means over the selected episodes, in episode-id order, so the numbers do
  not depend on the worker count. ``lgvln eval nav`` exits with status 1 when an episode errored.
  ``ci95``: per rate (``sr``, ``osr``, ``spl``, ``ndtw``, ``sdtw``, ``ne_m``) the estimate, its 95 %
  interval (``low``, ``high``), the episode count and the method (Wilson for SR / OSR, seeded
  bootstrap of the mean for the others; :mod:`evals.stats`).
- ``run.json``: everything that identifies the run (agent, profile, variant, episodes, budget) and
  its ``world`` (:func:`load_world`: digests of the episodes as loaded and of their houses' specs);
  rerunning into a DIR of another run, or of the same command over another world (an edited
  episode file, another generator version), is an error.
- graph agents (``lgvln`` and its variants, ``frontier``): checkpoints in ``--db`` (default
  ``DIR/checkpoints.sqlite``), one thread per episode named ``<agent>/<variant>/<digest>/<episode_id>``
  where the digest covers everything that defines the run (:func:`thread_identity`: agent, profile,
  variant, overrides, budget and the whole resolved configuration, topology, episodes); the full
  identity is in the thread's metadata and checked before a thread is resumed, so runs sharing one
  ``--db`` never reuse each other's episodes. Traces go beside the database
  (:func:`evals.agent.trace_file`).

Resume: a rerun skips the episodes that finished (an ``error`` record is not finished: the episode
is run again); a graph episode with checkpoints continues from its last one
(``EpisodeRunner.resume``, exact), a simple baseline reruns (it is deterministic and takes a
fraction of a second).

Workers (``--workers W``) are spawned processes; each builds its :class:`HouseEnv` once and keeps the
house's renderer across the episodes of that house (episodes are handed out one house at a time).
Every episode seeds itself from its id, so its actions do not depend on W or on what ran before in
the process. ``--executor ray`` sends episodes as Ray tasks instead; each task opens the checkpoint
store from its URL or path (:func:`open_checkpoint_store`), so any worker can resume any episode.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import queue
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from evals.datasets.r2r_ce import Episode
from evals.metrics import EpisodeMetrics
from evals.rundir import (
    DEFAULT_DB_FILE,
    EPISODES_FILE,
    SUMMARY_FILE,
    EpisodeRecord,
    Outcome,
    RecordWriter,
    RunInfo,
    claim_run_dir,
    latest_records,
    read_records,
    write_json,
)
from evals.stats import rate_intervals, wilson_interval
from graph.env import ACTION_NAMES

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


def open_checkpoint_store(url_or_path: str) -> Any:
    """The checkpoint store of a URL or path: ``graph.store.open_store`` when the store module has
    it (server stores such as Postgres for many machines), else the SQLite :class:`CheckpointStore`."""
    import graph.store

    opener: Callable[[str], Any] | None = getattr(graph.store, "open_store", None)
    if opener is not None:
        return opener(url_or_path)
    return graph.store.CheckpointStore(url_or_path)


# ---- one episode --------------------------------------------------------------------------------


def episode_record(
    run: NavRun,
    episode: Episode,
    actions: Sequence[int],
    positions: Sequence[Sequence[float]],
    metrics: EpisodeMetrics | dict[str, Any],
    outcome: Outcome,
    sec: float,
    *,
    error: str | None = None,
    subs_done: int | None = None,
    subs_total: int | None = None,
    recoveries: int | None = None,
    thread: str | None = None,
) -> EpisodeRecord:
    """One line of ``episodes.jsonl`` (:class:`evals.rundir.EpisodeRecord`)."""
    return EpisodeRecord(
        run=RunInfo.model_validate(run.run_dict()),
        episode_id=int(episode.episode_id),
        scene_id=episode.scene_id,
        instruction=episode.instruction.instruction_text,
        actions=[ACTION_NAMES[int(a)] for a in actions],
        trajectory=[[float(c) for c in p] for p in positions],
        metrics=EpisodeMetrics.model_validate(metrics),
        outcome=outcome,
        error=error,
        subs_done=subs_done,
        subs_total=subs_total,
        recoveries=recoveries,
        thread=thread,
        sec=round(float(sec), 4),
    )


_GRAPH_OUTCOMES: dict[str, Outcome] = {
    "instruction_complete": "stop",
    "stopped": "stop",
    "budget_exhausted": "budget",
    "unrecoverable": "unrecoverable",
}


@dataclass
class Worker:
    """What one worker process builds once and reuses across episodes."""

    run: NavRun
    episodes: list[Episode]
    db: str
    config: Any = None
    topology: Any = None
    env: Any = None
    store: Any = None
    by_id: dict[int, Episode] = field(default_factory=dict)
    #: what defines this run's threads (:func:`thread_identity`) and its short digest
    identity: dict[str, Any] = field(default_factory=dict)
    digest: str = ""

    def __post_init__(self) -> None:
        from evals.world.env import HouseEnv, WorldConfig
        from evals.world.spec import houses_dir_for

        self.config = config_for(self.run)
        if self.run.max_actions is not None:
            actions = self.config.actions.model_copy(update={"max_actions": self.run.max_actions})
            self.config = self.config.model_copy(update={"actions": actions})
        self.by_id = {e.episode_id: e for e in self.episodes}
        houses = houses_dir_for(self.run.episodes) if self.run.episodes else None
        self.env = HouseEnv(
            episodes=self.episodes, config=WorldConfig.from_agent_config(self.config), houses_dir=houses
        )
        if self.run.uses_graph:
            self.topology = topology_for_run(self.run)
            self.identity = thread_identity(self.run, self.config, self.topology)
            self.digest = identity_digest(self.identity)
            self.store = open_checkpoint_store(self.db)

    def thread(self, episode_id: int) -> str:
        return self.run.thread(episode_id, self.digest)

    def close(self) -> None:
        if self.store is not None:
            self.store.close()
            self.store = None
        if self.env is not None:
            self.env.close()

    def episode(self, episode_id: int) -> EpisodeRecord:
        """Runs (or resumes) one episode and returns its record; failures become an ``error`` record."""
        ep = self.by_id[episode_id]
        t0 = time.perf_counter()
        try:
            if self.run.uses_graph:
                return self._graph_episode(ep, t0)
            return self._simple_episode(ep, t0)
        except Exception as exc:  # one broken episode must not end the evaluation: it is recorded
            return self._error_record(ep, f"{type(exc).__name__}: {exc}", time.perf_counter() - t0)

    def _simple_episode(self, ep: Episode, t0: float) -> EpisodeRecord:
        from evals.baselines import run_simple_episode

        agent: Any = self.run.agent
        res = run_simple_episode(
            self.env, agent, ep.episode_id, self.config.actions.max_actions, seed=self.run.episode_seed
        )
        return episode_record(
            self.run, ep, res.actions, res.positions, res.metrics, res.outcome, time.perf_counter() - t0
        )

    def _graph_episode(self, ep: Episode, t0: float) -> EpisodeRecord:
        from evals.agent import RunSpec, build_runner, trace_file
        from graph.runner import due_nodes, load_thread_meta, thread_config

        run = self.run
        spec = RunSpec(
            episode_id=ep.episode_id,
            profile=run.profile,
            episodes=run.episodes,
            split=run.split,
            houses=run.houses,
            per_house=run.per_house,
            episode_seed=run.episode_seed,
            max_actions=run.max_actions,
            topology=run.topology,
            parser=run.parser,
            model=run.model,
        )
        thread = self.thread(ep.episode_id)
        runner, _ = build_runner(
            spec,
            self.store,
            config=self.config,
            episodes=self.episodes,
            trace_path=trace_file(self.db, thread),
            env=self.env,
            topology=self.topology,
        )
        try:
            snap = runner.graph.get_state(thread_config(thread))
            if snap.values or due_nodes(snap):  # a thread killed after its input checkpoint has no values
                self._check_thread(thread, load_thread_meta(self.store, thread))
                out = runner.resume(thread)
            else:
                meta = {"spec": spec.to_json(), "nav_run": run.identity(), "run_identity": self.identity}
                text = ep.instruction.instruction_text
                out = runner.start(thread, str(ep.episode_id), text, int(ep.episode_id), meta)
        finally:
            for rec in runner.ctx.tracer.recorders:
                close = getattr(rec, "close", None)
                if close is not None:
                    close()
        record = out.get("record") or {}
        env_state = out.get("env_state") or {}
        if not record or "metrics" not in record:
            raise RuntimeError(f"thread {thread} ended without an episode record")
        outcome = str(record.get("outcome"))
        mapped = _GRAPH_OUTCOMES.get(outcome, "error")
        language = run.agent == "lgvln"
        return episode_record(
            run,
            ep,
            env_state.get("actions", []),
            env_state.get("positions", []),
            record["metrics"],
            mapped,
            time.perf_counter() - t0,
            error=None if mapped != "error" else f"agent outcome {outcome}",
            subs_done=int(record["sub_instructions_done"]) if language else None,
            subs_total=int(record["sub_instructions"]) if language else None,
            recoveries=int(record["recovery_attempts"]) if language else None,
            thread=thread,
        )

    def _check_thread(self, thread: str, meta: dict[str, Any]) -> None:
        """A thread to resume must belong to this run (its digest could collide, or the database
        could have been edited): the stored identity equals this run's."""
        stored = meta.get("run_identity")
        if stored == self.identity:
            return
        if not isinstance(stored, dict):
            raise NavEvalError(f"thread {thread} in {self.db} has no run identity; use another --db")
        keys = sorted(k for k in set(stored) | set(self.identity) if stored.get(k) != self.identity.get(k))
        raise NavEvalError(
            f"thread {thread} in {self.db} belongs to another run (it differs in {', '.join(keys)}); "
            "use another --db"
        )

    def _error_record(self, ep: Episode, error: str, sec: float) -> EpisodeRecord:
        env = self.env
        try:
            current = env.episode.episode_id
        except RuntimeError:  # no episode started yet
            current = None
        if current != ep.episode_id:
            env.reset(options={"episode_id": ep.episode_id})
        state = env.get_agent_state()
        return episode_record(
            self.run,
            ep,
            state.actions,
            state.positions,
            env.episode_metrics(),
            "error",
            sec,
            error=error,
            thread=self.thread(ep.episode_id) if self.run.uses_graph else None,
        )


# ---- the summary -------------------------------------------------------------------------------


def summarize(run: NavRun, records: Sequence[EpisodeRecord]) -> dict[str, Any]:
    """The summary of the records (episode-id order; every mean over the same episodes); an
    ``error`` record counts with the metrics of where it stopped, and in ``errors``."""
    recs = sorted(records, key=lambda r: r.episode_id)
    errored = [r.episode_id for r in recs if r.outcome == "error"]
    metrics = [r.metrics.model_dump() for r in recs]
    n = len(recs)

    def mean(key: str) -> float:
        return float(sum(float(m[key]) for m in metrics) / n) if n else math.nan

    return {
        "episodes": n,
        "sr": mean("success"),
        "spl": mean("spl"),
        "osr": mean("oracle_success"),
        "ne_m": mean("distance_to_goal"),
        "ndtw": mean("ndtw"),
        "sdtw": mean("sdtw"),
        "steps_mean": mean("steps_taken"),
        "sec_per_episode": float(sum(r.sec for r in recs) / n) if n else math.nan,
        "errors": len(errored),
        "error_episodes": errored,
        "ci95": rate_intervals(metrics),
        "run": run.run_dict(),
    }


# ---- executors ----------------------------------------------------------------------------------


def house_groups(episodes: Sequence[Episode]) -> list[list[int]]:
    """Episode ids grouped by house in first-appearance order (a worker keeps one house loaded)."""
    groups: dict[str, list[int]] = {}
    for ep in episodes:
        groups.setdefault(ep.scene_id, []).append(ep.episode_id)
    return list(groups.values())


def _worker_main(run: NavRun, episodes: list[Episode], db: str, tasks: Any, results: Any) -> None:
    """A spawned worker: builds its :class:`Worker` once, runs house groups until the sentinel."""
    try:
        worker = Worker(run, episodes, db)
    except Exception as exc:
        results.put(("fatal", f"worker setup failed: {type(exc).__name__}: {exc}"))
        return
    try:
        while True:
            group = tasks.get()
            if group is None:
                break
            for eid in group:
                results.put(("record", worker.episode(eid)))
    finally:
        worker.close()


def _run_processes(
    run: NavRun, episodes: list[Episode], todo: list[Episode], db: str, workers: int
) -> Iterable[EpisodeRecord]:
    if workers == 1:
        worker = Worker(run, episodes, db)
        try:
            for ep in todo:
                yield worker.episode(ep.episode_id)
        finally:
            worker.close()
        return
    if run.uses_graph:
        # create the database and its schema once, here: workers opening a new SQLite file at the
        # same moment race on its setup ("database is locked")
        open_checkpoint_store(db).close()
    ctx = mp.get_context("spawn")
    tasks = ctx.Queue()
    results = ctx.Queue()
    groups = house_groups(todo)
    for g in groups:
        tasks.put(g)
    n = min(workers, len(groups))
    for _ in range(n):
        tasks.put(None)
    procs = [
        ctx.Process(target=_worker_main, args=(run, episodes, db, tasks, results), daemon=True)
        for _ in range(n)
    ]
    for p in procs:
        p.start()
    try:
        remaining = len(todo)
        while remaining:
            try:
                kind, payload = results.get(timeout=1.0)
            except queue.Empty:
                if not any(p.is_alive() for p in procs):
                    raise NavEvalError("every worker process exited before the evaluation finished") from None
                continue
            if kind == "fatal":
                raise NavEvalError(str(payload))
            remaining -= 1
            yield payload
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(timeout=10)
        for q in (tasks, results):
            q.close()
            q.join_thread()


_RAY_WORKER: dict[str, Worker] = {}


def _ray_episode(run: NavRun, episodes: list[Episode], db: str, episode_id: int) -> EpisodeRecord:
    """A Ray task: one episode, with the worker process's :class:`Worker` built once and reused."""
    key = json.dumps([run.identity(), run.variant_key, db])
    worker = _RAY_WORKER.get(key)
    if worker is None:
        for old in _RAY_WORKER.values():
            old.close()
        _RAY_WORKER.clear()
        worker = _RAY_WORKER[key] = Worker(run, episodes, db)
    return worker.episode(episode_id)


def _run_ray(
    run: NavRun, episodes: list[Episode], todo: list[Episode], db: str, workers: int, address: str | None
) -> Iterable[EpisodeRecord]:
    try:
        import ray
    except ImportError:
        raise NavEvalError(
            "--executor ray needs the 'distributed' extra (pip install 'lg-vln[distributed]')"
        ) from None
    if not ray.is_initialized():
        if address:
            ray.init(address=address)
        else:
            ray.init(num_cpus=workers)
    task = ray.remote(num_cpus=1)(_ray_episode)
    eps_ref = ray.put(episodes)
    pending = [task.remote(run, eps_ref, db, ep.episode_id) for ep in todo]
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        for ref in done:
            yield ray.get(ref)


# ---- the command --------------------------------------------------------------------------------


@dataclass(frozen=True)
class NavEvalResult:
    summary: dict[str, Any]
    ran: int
    skipped: int
    out: Path


def evaluate(
    run: NavRun,
    out: str | Path,
    *,
    db: str | None = None,
    workers: int = 1,
    limit: int | None = None,
    executor: Executor = "process",
    ray_address: str | None = None,
    progress: bool = True,
) -> NavEvalResult:
    """Evaluates ``run`` into ``out``, resuming what a killed earlier call left (see the module doc)."""
    from tqdm import tqdm

    if workers <= 0:
        raise NavEvalError(f"--workers must be positive, got {workers}")
    out_dir = Path(out)
    all_episodes, world = load_world(run)
    claim_run_dir(out_dir, {**run.identity(), "world": world})
    db_path = db or str(out_dir / DEFAULT_DB_FILE)
    episodes = first_episodes(all_episodes, limit)
    wanted = {e.episode_id for e in episodes}
    jsonl = out_dir / EPISODES_FILE
    finished = latest_records(read_records(jsonl, repair=True))
    done = {r.episode_id: r for r in finished if r.episode_id in wanted}
    # an episode whose run raised (a full disk, a lost server) is not finished: it runs again
    todo = [e for e in episodes if e.episode_id not in done or done[e.episode_id].outcome == "error"]
    done = {k: r for k, r in done.items() if r.outcome != "error"}
    bar = tqdm(
        total=len(episodes),
        initial=len(done),
        desc=f"{run.agent}/{run.variant_key}",
        unit="ep",
        file=sys.stderr,
        disable=not progress,
        dynamic_ncols=True,
    )
    successes = sum(r.metrics.success for r in done.values())

    def _sr() -> str:
        """SR with its Wilson 95 % interval over the episodes finished so far."""
        iv = wilson_interval(round(successes), len(done))
        return "SR -" if not done else f"SR {iv.estimate:.3f} [{iv.low:.2f}, {iv.high:.2f}] n={iv.n}"

    bar.set_postfix_str(_sr())
    writer = RecordWriter(jsonl)
    try:
        if todo:
            stream = (
                _run_ray(run, episodes, todo, db_path, workers, ray_address)
                if executor == "ray"
                else _run_processes(run, episodes, todo, db_path, workers)
            )
            for rec in stream:
                writer.write(rec)
                done[rec.episode_id] = rec
                successes += rec.metrics.success
                bar.update(1)
                bar.set_postfix_str(_sr())
    finally:
        writer.close()
        bar.close()
    summary = summarize(run, [done[e.episode_id] for e in episodes])
    write_json(out_dir / SUMMARY_FILE, summary)
    return NavEvalResult(summary, ran=len(todo), skipped=len(episodes) - len(todo), out=out_dir)


def run_nav_eval(
    *,
    agent: str,
    out: str | Path,
    profile: str = "mono",
    variant: str = "default",
    overrides: Sequence[str] = (),
    split: str = "val_unseen",
    houses: int = 2,
    per_house: int = 3,
    episodes: str | None = None,
    seed: int = 0,
    max_actions: int | None = None,
    workers: int = 1,
    limit: int | None = None,
    db: str | None = None,
    executor: Executor = "process",
    ray_address: str | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """``lgvln eval nav`` as a function of its options (for ``lgvln report``); returns the summary."""
    run = NavRun(
        agent=agent,  # type: ignore[arg-type]
        profile=profile,
        variant=variant,
        overrides=tuple(overrides),
        split=split,
        houses=houses,
        per_house=per_house,
        episodes=episodes,
        episode_seed=seed,
        max_actions=max_actions,
    )
    result = evaluate(
        run,
        out,
        db=db,
        workers=workers,
        limit=limit,
        executor=executor,
        ray_address=ray_address,
        progress=progress,
    )
    return result.summary
