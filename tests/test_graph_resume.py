"""Exact resume: an episode killed with SIGKILL at several moments and resumed from its SQLite
checkpoints ends with the same actions, trajectory and metrics as an uninterrupted run, and its
trace holds every tool call once (the killed attempt's spans of the re-run step are replaced)."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

LGVLN = [sys.executable, "-m", "evals.cli"]
EPISODE = ["--episode", "1", "--max-actions", "24"]


def _run(args: list[str], timeout: float = 600) -> dict[str, Any]:
    out = subprocess.run([*LGVLN, *args], capture_output=True, text=True, timeout=timeout, check=False)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def _checkpoints(db: Path, thread: str) -> int:
    if not db.exists():
        return 0
    try:
        with sqlite3.connect(db, timeout=1) as conn:
            row = conn.execute("SELECT COUNT(*) FROM checkpoints WHERE thread_id = ?", (thread,)).fetchone()
    except sqlite3.OperationalError:
        return 0
    return int(row[0])


def _kill_after(db: Path, thread: str, n_checkpoints: int, extra: list[str]) -> None:
    proc = subprocess.Popen(
        [
            *LGVLN,
            "run",
            *EPISODE,
            "--thread",
            thread,
            "--db",
            str(db),
            "--profile",
            "oracle",
            "--json",
            *extra,
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 600
    try:
        while _checkpoints(db, thread) < n_checkpoints:
            assert proc.poll() is None, "the run finished before it could be killed"
            assert time.monotonic() < deadline
            time.sleep(0.05)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    db = tmp_path_factory.mktemp("ref") / "ref.db"
    out = _run(["run", *EPISODE, "--thread", "ref", "--db", str(db), "--profile", "oracle", "--json"])
    return {**out, "trace_counts": _trace_counts(db, "ref")}


def _trace_counts(db: Path, thread: str) -> dict[str, int]:
    stats = _run(["trace", thread, "--db", str(db), "--summary", "--json"])
    return {tool: int(s["count"]) for tool, s in stats.items()}


@pytest.mark.slow
@pytest.mark.parametrize(("granularity", "kill_at"), [("step", 3), ("step", 15), ("node", 40)])
def test_kill_and_resume_is_exact(
    tmp_path: Path, reference: dict[str, Any], granularity: str, kill_at: int
) -> None:
    db = tmp_path / "k.db"
    _kill_after(db, "k", kill_at, ["--checkpoint-every", granularity])
    assert _checkpoints(db, "k") > 0
    resumed = _run(["resume", "k", "--db", str(db), "--json"])
    assert resumed["actions"] == reference["actions"]
    assert resumed["metrics"] == reference["metrics"]
    assert resumed["outcome"] == reference["outcome"]
    # each call once: a resume only adds the re-render of the observation it starts from
    got, want = _trace_counts(db, "k"), reference["trace_counts"]
    extra = {t: got.get(t, 0) - n for t, n in want.items() if got.get(t, 0) != n}
    assert set(got) == set(want) and extra in ({}, {"env.observe": 1}), extra


def test_reference_run_is_a_real_episode(reference: dict[str, Any]) -> None:
    # an episode ends with STOP unless its budget ran out (then it ends without: no success)
    assert (reference["actions"][-1] == 0) == (reference["outcome"] != "budget_exhausted")
    assert reference["steps"] == 24 or reference["outcome"] != "budget_exhausted"
    assert set(reference["metrics"]) >= {"success", "spl", "ndtw", "distance_to_goal", "path_length"}
