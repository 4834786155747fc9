"""What one worker of ``lgvln eval nav`` does (graph/README.md §1; evals/nav_eval.py): it builds its
house environment, configuration, topology and checkpoint store once (:class:`Worker`) and runs or
resumes one episode at a time into an :class:`evals.rundir.EpisodeRecord`."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from evals.datasets.r2r_ce import Episode
from evals.metrics import EpisodeMetrics
from evals.nav_run import NavEvalError, NavRun, config_for, identity_digest, thread_identity, topology_for_run
from evals.rundir import (
    EpisodeRecord,
    Outcome,
    RunInfo,
)
from graph.env import ACTION_NAMES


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
