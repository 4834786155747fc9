"""``lgvln eval nav`` under faults (issue 12): results are never silently wrong, no record is lost.

- A store on a full disk (a file-size limit, ``RLIMIT_FSIZE``, set on the real process): the
  episode's record says ``error``, the summary counts it, the command exits 1; the rerun retries
  the episode and finishes it.
- A record that cannot be written whole is not written at all, and the command says so.
- Runs sharing one ``--db`` never reuse each other's threads; a thread whose stored identity is not
  the run's is a clear error.
- Duplicate episode ids, a read-only ``--out`` (also of ``lgvln report``) are one-line errors; the
  summary of an episode file names the file.
"""

from __future__ import annotations

import contextlib
import gzip
import io
import json
import resource
import sqlite3
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from evals.agent import trace_file
from evals.cli import main
from evals.nav_eval import (
    NavRun,
    config_for,
    identity_digest,
    thread_identity,
    topology_for_run,
)
from evals.rundir import EPISODES_FILE, SUMMARY_FILE, read_records

#: one graph episode, two actions after the initial scan
GRAPH = ["--houses", "1", "--per-house", "1", "--profile", "oracle"]


def _limit_file_size(max_bytes: int) -> Any:
    def apply() -> None:  # runs in the child before exec: the store's files cannot grow past this
        resource.setrlimit(resource.RLIMIT_FSIZE, (max_bytes, resource.RLIM_INFINITY))

    return apply


def _nav(args: list[str], max_file_bytes: int | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "evals.cli", "eval", "nav", *args],
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
        preexec_fn=None if max_file_bytes is None else _limit_file_size(max_file_bytes),
    )


def _error_lines(err: str) -> list[str]:
    assert "Traceback" not in err, err
    return [ln for ln in err.splitlines() if ln.startswith("lgvln: error:")]


def _records(out: Path) -> dict[int, dict[str, Any]]:
    return {r.episode_id: r.model_dump(mode="json") for r in read_records(out / EPISODES_FILE)}


def _nav_here(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, dict[str, Any]]:
    """``lgvln eval nav ARGS --json`` in this process: exit status and summary."""
    capsys.readouterr()
    code = main(["eval", "nav", *args])
    out, err = capsys.readouterr()
    assert "Traceback" not in err, err
    return code, json.loads(out.strip().splitlines()[-1])


def test_a_full_store_is_an_error_that_the_rerun_retries_and_runs_share_no_thread(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out_a, out_b = tmp_path / "a", tmp_path / "b"
    db = tmp_path / "shared.sqlite"
    run_a = [*GRAPH, "--max-actions", "2", "--db", str(db), "--out", str(out_a), "--json"]
    # 1. the store cannot grow past 300 kB: the first map blobs of the scan fail to write
    full = _nav(run_a[:-1], max_file_bytes=300_000)  # the text summary
    assert full.returncode == 1, full.stderr[-2000:]
    (line,) = _error_lines(full.stderr)
    assert "1 of 1 episodes raised (episodes 1)" in line and "rerun the same command" in line
    assert "(1 run now, 0 already done, 1 errored)" in full.stdout, full.stdout
    summary = json.loads((out_a / SUMMARY_FILE).read_text())
    assert summary["errors"] == 1 and summary["error_episodes"] == [1]
    (rec,) = _records(out_a).values()
    assert rec["outcome"] == "error" and "StoreError" in rec["error"], rec["error"]
    # 2. space again: the same command retries the episode (an error record is not finished)
    code, summary = _nav_here(run_a, capsys)
    assert code == 0
    assert summary["errors"] == 0 and summary["episodes"] == 1
    (rec_a,) = _records(out_a).values()
    assert rec_a["outcome"] in ("budget", "stop") and rec_a["error"] is None
    assert len(read_records(out_a / EPISODES_FILE)) == 2, "the error record stays, the new one replaces it"
    # 3. another budget on the same --db: its own thread, not the first run's result
    run_b = [*GRAPH, "--max-actions", "3", "--db", str(db), "--out", str(out_b), "--json"]
    code, _ = _nav_here(run_b, capsys)
    assert code == 0
    (rec_b,) = _records(out_b).values()
    assert rec_b["thread"] != rec_a["thread"]
    assert rec_b["metrics"]["steps_taken"] == 3 or rec_b["outcome"] == "stop"
    with sqlite3.connect(db) as conn:
        threads = {r[0] for r in conn.execute("SELECT DISTINCT thread_id FROM checkpoints")}
    assert threads == {rec_a["thread"], rec_b["thread"]}
    assert all(len(trace_file(db, t).name) < 80 for t in threads)
    # 4. a thread whose stored identity is another run's is refused, not resumed
    with sqlite3.connect(db) as conn:
        key = f"thread:{rec_a['thread']}"
        (raw,) = conn.execute("SELECT value FROM lgvln_meta WHERE key = ?", (key,)).fetchone()
        meta = json.loads(raw)
        meta["run_identity"]["max_actions"] = 99
        conn.execute("UPDATE lgvln_meta SET value = ? WHERE key = ?", (json.dumps(meta), key))
    code, _ = _nav_here(
        [*GRAPH, "--max-actions", "2", "--db", str(db), "--out", str(tmp_path / "c"), "--json"], capsys
    )
    assert code == 1
    (rec_c,) = _records(tmp_path / "c").values()
    assert (
        rec_c["outcome"] == "error" and "belongs to another run (it differs in max_actions)" in rec_c["error"]
    )


def test_the_thread_digest_covers_what_defines_the_run(tmp_path: Path) -> None:
    def digest(run: NavRun) -> str:
        return identity_digest(thread_identity(run, config_for(run), topology_for_run(run)))

    base = NavRun("lgvln", profile="mono", max_actions=4)
    seen = {digest(base)}
    variants = [
        NavRun("lgvln", profile="oracle", max_actions=4),
        NavRun("lgvln", profile="mono", max_actions=12),
        NavRun("lgvln", profile="mono", variant="no_recovery", max_actions=4),
        NavRun("lgvln", profile="mono", overrides=("perception.beta_a=0.5",), max_actions=4),
        NavRun("lgvln", profile="mono", max_actions=4, houses=3),
        NavRun("frontier", profile="mono", max_actions=4),
    ]
    for run in variants:
        d = digest(run)
        assert d not in seen, run
        seen.add(d)
    assert digest(NavRun("lgvln", profile="mono", max_actions=4)) == digest(base), "stable"
    # an episode file by its content, not only its name
    f = tmp_path / "eps.json"
    f.write_text('{"episodes": []}')
    first = digest(NavRun("lgvln", episodes=str(f)))
    f.write_text('{"episodes": [] }')
    assert digest(NavRun("lgvln", episodes=str(f))) != first
    # many overrides keep the thread (and its trace file) name short
    many = tuple(f"perception.beta_a={0.1 * i:.1f}" for i in range(1, 9)) + tuple(
        f"mapping.hysteresis_margin={0.01 * i:.2f}" for i in range(1, 9)
    )
    run = NavRun("lgvln", overrides=many)
    thread = run.thread(7, digest(run))
    assert len(trace_file("x.sqlite", thread).name) < 80, thread


_WRITER = """
import json, resource, sys
from pathlib import Path
from evals.metrics import EpisodeMetrics
from evals.rundir import EpisodeRecord, RecordWriter, RunDirError, RunInfo
path = Path(sys.argv[1])
def record(eid, pad):
    m = EpisodeMetrics(episode_id=eid, scene_id="s", success=0.0, oracle_success=0.0, spl=0.0, ndtw=0.0,
                       sdtw=0.0, distance_to_goal=1.0, path_length=0.0, steps_taken=0, collisions=0,
                       geodesic_distance=1.0)
    return EpisodeRecord(run=RunInfo(agent="random"), episode_id=eid, scene_id="s", instruction=pad * 300,
                         metrics=m, outcome="budget")
first, second = record(1, "a"), record(2, "b")
limit = len(first.to_line()) + 150  # room for half the second line
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.RLIM_INFINITY))
w = RecordWriter(path)
w.write(first)
try:
    w.write(second)
except RunDirError as exc:
    print("refused:", exc)
else:
    print("written")
"""


def test_a_record_is_written_whole_or_not_at_all(tmp_path: Path) -> None:
    path = tmp_path / EPISODES_FILE
    out = subprocess.run(
        [sys.executable, "-c", _WRITER, str(path)], capture_output=True, text=True, check=False
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("refused:") and "episode 2" in out.stdout and "\n" not in out.stdout.strip()
    data = path.read_bytes()
    assert data.endswith(b"\n") and data.count(b"\n") == 1, "the cut second line was taken back"
    assert [r.episode_id for r in read_records(path)] == [1]


@pytest.fixture(scope="module")
def episode_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("eps")
    with contextlib.redirect_stdout(io.StringIO()):
        args = ["episodes", "generate", "--split", "val_unseen", "--houses", "1", "--per-house", "2"]
        assert main([*args, "--out", str(d), "--json"]) == 0
    return d / "val_unseen.json.gz"


def test_the_summary_names_the_episode_file(
    episode_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert (
        main(["eval", "nav", "--agent", "follower", "--episodes", str(episode_file), "--out", str(tmp_path)])
        == 0
    )
    text = capsys.readouterr().out
    assert "episodes of val_unseen.json.gz" in text
    assert json.loads((tmp_path / SUMMARY_FILE).read_text())["run"]["split"] == "val_unseen.json.gz"


def test_duplicate_episode_ids_are_refused_by_eval_nav(
    episode_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    doc = json.loads(gzip.decompress(episode_file.read_bytes()))
    doc["episodes"][1]["episode_id"] = doc["episodes"][0]["episode_id"]
    dup = episode_file.parent / "dup.json.gz"
    dup.write_bytes(gzip.compress(json.dumps(doc).encode()))
    assert main(["eval", "nav", "--agent", "follower", "--episodes", str(dup), "--out", str(tmp_path)]) == 2
    (line,) = _error_lines(capsys.readouterr().err)
    assert f"duplicate episode_id {doc['episodes'][0]['episode_id']}" in line


@contextlib.contextmanager
def _read_only_dir(path: Path) -> Iterator[Path]:
    """A directory nobody (root included) can create files in: chmod, or the immutable attribute."""
    path.mkdir()
    immutable = False
    path.chmod(0o555)
    try:
        (path / ".probe").touch()
    except OSError:
        pass
    else:
        (path / ".probe").unlink()
        path.chmod(0o755)
        immutable = (
            subprocess.run(["chattr", "+i", str(path)], capture_output=True, check=False).returncode == 0
        )
        if not immutable:
            pytest.skip("cannot make a read-only directory here (root without chattr)")
    try:
        yield path
    finally:
        if immutable:
            subprocess.run(["chattr", "-i", str(path)], check=True)
        path.chmod(0o755)


def test_a_read_only_out_is_a_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with _read_only_dir(tmp_path / "ro") as ro:
        code = main(
            ["eval", "nav", "--agent", "follower", "--houses", "1", "--per-house", "1", "--out", str(ro)]
        )
        assert code == 2
        (line,) = _error_lines(capsys.readouterr().err)
        assert f"cannot write to {ro}" in line
        code = main(["report", "--out", str(ro), "--no-start", "--runs", str(tmp_path)])
        assert code == 2
        (line,) = _error_lines(capsys.readouterr().err)
        assert f"cannot write to {ro}" in line


def test_trace_file_names_of_long_threads_fit_a_file_system(tmp_path: Path) -> None:
    """A run with many ``--set`` overrides has a thread name longer than a file name may be: its
    trace file keeps the first characters and a hash of the whole name (two such names differ)."""
    from evals.agent import MAX_TRACE_NAME, trace_file

    long_a = "backends.emulated_depth.scale_sigma_0_" * 12 + "1"
    long_b = "backends.emulated_depth.scale_sigma_0_" * 12 + "2"
    a, b = trace_file(tmp_path / "c.sqlite", long_a), trace_file(tmp_path / "c.sqlite", long_b)
    assert len(a.stem) <= MAX_TRACE_NAME and a != b
    a.parent.mkdir(parents=True)
    a.write_text("")  # the file system takes it
    assert trace_file(tmp_path / "c.sqlite", "default/6").name == "default_6.jsonl"
