"""Exact resume at every kind of cut a SIGKILL can leave in the SQLite store, made deterministic.

A killed process leaves the checkpoints up to some N and, when it died between storing a task's
writes and the checkpoint after it, those writes too (LangGraph stores a task's writes against the
checkpoint the task started from). The kill tests in test_graph_resume.py hit such moments only by
chance; here a finished run's store is truncated to each moment and resumed in-process, which must
end exactly like the uninterrupted run.
"""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path
from typing import Any

import pytest
from checkpoint_rows import checkpoint_ids

from evals.agent import RunSpec, build_runner, spec_of_thread
from evals.commands.run import _summary
from graph.runner import due_nodes, thread_config
from graph.store import open_store

THREAD = "t"


def _start(db: Path, granularity: str) -> dict[str, Any]:
    spec = RunSpec(episode_id=1, profile="oracle", granularity=granularity, max_actions=8)  # type: ignore[arg-type]
    with open_store(str(db)) as store:
        runner, ep = build_runner(spec, store)
        text = ep.instruction.instruction_text
        out = runner.start(THREAD, str(ep.episode_id), text, int(ep.episode_id), {"spec": spec.to_json()})
        return _summary(THREAD, dict(out))


def _cut(src: Path, dst: Path, n: int, with_head_writes: bool) -> None:
    """The store as a kill after the ``n``-th checkpoint leaves it."""
    shutil.copy(src, dst)
    head = checkpoint_ids(src, THREAD)[n - 1]
    with sqlite3.connect(dst) as conn:
        conn.execute("DELETE FROM checkpoints WHERE thread_id = ? AND checkpoint_id > ?", (THREAD, head))
        op = ">" if with_head_writes else ">="
        conn.execute(f"DELETE FROM writes WHERE thread_id = ? AND checkpoint_id {op} ?", (THREAD, head))


def _resume(db: Path) -> dict[str, Any]:
    with open_store(str(db)) as store:
        runner, _ = build_runner(spec_of_thread(store, THREAD), store)
        return _summary(THREAD, dict(runner.resume(THREAD)))


@pytest.fixture(scope="module", params=["step", "node"])
def finished(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> tuple[Path, dict[str, Any]]:
    db = tmp_path_factory.mktemp(f"ref-{request.param}") / "ref.db"
    return db, _start(db, request.param)


def _cuts(db: Path) -> list[int]:
    """The input checkpoint, the first step, and one step's checkpoints in the middle (per node:
    one cut before each node of that step)."""
    n = len(checkpoint_ids(db, THREAD))
    mid = n // 2
    return sorted({1, 2, 3, *range(mid, min(n, mid + 10))})


def test_a_cut_with_stored_writes_looks_unfinished(
    finished: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    db, _ = finished
    cut = tmp_path / "cut.db"
    _cut(db, cut, len(checkpoint_ids(db, THREAD)) // 2, with_head_writes=True)
    with open_store(str(cut)) as store:
        runner, _ = build_runner(spec_of_thread(store, THREAD), store)
        snap = runner.graph.get_state(thread_config(THREAD))
    # LangGraph's own `next` forgets a task whose writes are stored; the runner must not
    assert due_nodes(snap)


def test_every_cut_resumes_exactly(finished: tuple[Path, dict[str, Any]], tmp_path: Path) -> None:
    db, reference = finished
    assert reference["steps"] == 8 or reference["outcome"] != "budget_exhausted"
    bad = []
    for n in _cuts(db):
        for with_writes in (True, False):
            cut = tmp_path / f"cut-{n}-{int(with_writes)}.db"
            _cut(db, cut, n, with_writes)
            got = _resume(cut)
            if (got["actions"], got["metrics"], got["outcome"]) != (
                reference["actions"],
                reference["metrics"],
                reference["outcome"],
            ):
                bad.append((n, with_writes, got["actions"], got["outcome"]))
    assert not bad, f"reference {reference['actions']}: {bad}"
