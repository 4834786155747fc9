"""How ``lgvln eval nav`` runs its episodes (graph/README.md §1; evals/nav_eval.py): in this
process, in spawned worker processes handed one house at a time, or as Ray tasks; each yields the
records as they finish."""

from __future__ import annotations

import json
import multiprocessing as mp
import queue
from collections.abc import Iterable, Sequence
from typing import Any

from evals.datasets.r2r_ce import Episode
from evals.nav_run import NavEvalError, NavRun
from evals.nav_worker import Worker, open_checkpoint_store
from evals.rundir import (
    EpisodeRecord,
)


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


def run_processes(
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


def run_ray(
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
