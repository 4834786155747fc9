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

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from evals.nav_executors import run_processes, run_ray
from evals.nav_run import (
    AGENTS,
    GRAPH_AGENTS,
    VARIANTS,
    AgentName,
    Executor,
    NavEvalError,
    NavRun,
    config_for,
    first_episodes,
    identity_digest,
    load_world,
    select_episodes,
    thread_identity,
    topology_for_run,
)
from evals.rundir import (
    DEFAULT_DB_FILE,
    EPISODES_FILE,
    SUMMARY_FILE,
    EpisodeRecord,
    RecordWriter,
    claim_run_dir,
    latest_records,
    read_records,
    write_json,
)
from evals.stats import rate_intervals, wilson_interval

__all__ = [
    "AGENTS",
    "GRAPH_AGENTS",
    "VARIANTS",
    "AgentName",
    "Executor",
    "NavEvalError",
    "NavEvalResult",
    "NavRun",
    "config_for",
    "evaluate",
    "first_episodes",
    "identity_digest",
    "load_world",
    "run_nav_eval",
    "select_episodes",
    "summarize",
    "thread_identity",
    "topology_for_run",
]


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
                run_ray(run, episodes, todo, db_path, workers, ray_address)
                if executor == "ray"
                else run_processes(run, episodes, todo, db_path, workers)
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
