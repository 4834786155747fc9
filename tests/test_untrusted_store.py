"""A checkpoint store is shared between people (issue 12): opening one runs no code, refusing one
changes nothing in it, and one process at a time runs a thread.

- A checkpoint whose value is a msgpack extension naming ``os.system`` (LangGraph's own
  serializer would import and call it), a pickle row, or such a value in a task write is a one-line
  error naming the thread and the checkpoint, on ``lgvln history`` and on ``lgvln resume``; the
  command it names never runs (the payloads are built here, in the test).
- A foreign SQLite file is refused before anything is written to it (no WAL switch, no tables).
- A thread's lease: a second process is refused naming the holder; the lease of a killed
  (SIGKILL) holder, or of a silent one on another host, does not block; two real resumes at once
  do not fork the thread; a resume replaces the trace spans of the attempt it continues.
- The thread commands' bad inputs are one line each: a fork's ``--set`` checked against the
  state's types (and a failed fork leaves no thread), a cut-off trace line, a bad ``--episode``,
  a start inside a wall.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import pickle
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from collections import Counter
from datetime import datetime
from pathlib import Path
from typing import Any

import ormsgpack
import pytest
import zstandard
from checkpoint_rows import checkpoint_ids

from evals.agent import trace_file
from evals.cli import main
from graph import tracing
from graph.store import LEASE_EXPIRY_S, CheckpointStore, StoreError

THREAD = "t"
RUN = ["--episode", "1", "--profile", "oracle", "--max-actions", "6"]


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished thread ``t`` (with its trace) in its own database, run through the CLI."""
    db = tmp_path_factory.mktemp("store") / "runs.db"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["run", *RUN, "--thread", THREAD, "--db", str(db), "--json"]) == 0
    return db


def _copy(src: Path, dst: Path) -> Path:
    shutil.copy(src, dst)
    traces = trace_file(src, THREAD)
    if traces.exists():
        target = trace_file(dst, THREAD)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(traces, target)
    return dst


def _cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    capsys.readouterr()
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def _error_line(err: str) -> str:
    """The command's error: exactly one ``lgvln: error:`` line (progress bars aside)."""
    lines = [ln for ln in err.splitlines() if ln.startswith("lgvln: error:")]
    assert len(lines) == 1, err
    assert "Traceback" not in err, err
    return lines[0]


# ---- no code runs ------------------------------------------------------------------------------


def _ext(code: int, marker: Path) -> ormsgpack.Ext:
    """A msgpack extension of LangGraph's encoding asking for ``os.system("touch <marker>")``."""
    cmd = f"touch {marker}"
    inner = {
        0: ["os", "system", cmd],  # constructor, one argument
        1: ["os", "system", [cmd]],  # constructor, positional arguments
        2: ["os", "system", {"command": cmd}],  # constructor, keyword arguments
        5: ["os", "system", {"command": cmd}, "model_validate_json"],  # a pydantic v2 model
    }[code]
    return ormsgpack.Ext(code, ormsgpack.packb(inner))


def _craft_checkpoint(db: Path, index: int, channel: str, value: Any) -> str:
    """Replaces one channel of the ``index``-th checkpoint by ``value``; returns its id."""
    cid = checkpoint_ids(db, THREAD)[index]
    with sqlite3.connect(db) as conn:
        cp = _stored_checkpoint(conn, cid)
        cp["channel_values"][channel] = value
        raw = ormsgpack.packb(cp)
        # written as the store writes a checkpoint of this size: zstd-compressed msgpack
        conn.execute(
            "UPDATE checkpoints SET type = 'msgpack+zstd', checkpoint = ? "
            "WHERE thread_id = ? AND checkpoint_id = ?",
            (zstandard.compress(raw), THREAD, cid),
        )
    return cid


def _stored_checkpoint(conn: sqlite3.Connection, cid: str) -> dict[str, Any]:
    """The checkpoint row as stored (plain or zstd-compressed msgpack), decoded without the store."""
    kind, blob = conn.execute(
        "SELECT type, checkpoint FROM checkpoints WHERE thread_id = ? AND checkpoint_id = ?", (THREAD, cid)
    ).fetchone()
    if kind == "msgpack+zstd":
        blob = zstandard.decompress(blob)
    out: dict[str, Any] = ormsgpack.unpackb(blob)
    return out


@pytest.mark.parametrize("code", [0, 1, 2, 5])
def test_a_crafted_extension_runs_nothing_on_history(
    finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], code: int
) -> None:
    db = _copy(finished, tmp_path / "evil.db")
    marker = tmp_path / "PWNED"
    cid = _craft_checkpoint(db, len(checkpoint_ids(db, THREAD)) // 2, "phase", _ext(code, marker))
    status, _, err = _cli(["history", THREAD, "--db", str(db)], capsys)
    line = _error_line(err)
    assert status == 2 and not marker.exists()
    assert f"thread '{THREAD}', checkpoint {cid}" in line and "naming os.system" in line


def test_a_crafted_extension_runs_nothing_on_resume(
    finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = _copy(finished, tmp_path / "evil.db")
    marker = tmp_path / "PWNED"
    cid = _craft_checkpoint(db, -1, "phase", _ext(1, marker))
    status, _, err = _cli(["resume", THREAD, "--db", str(db)], capsys)
    line = _error_line(err)
    assert status == 2 and not marker.exists()
    assert f"checkpoint {cid}" in line and "msgpack extension (code 1) naming os.system" in line


def test_a_crafted_task_write_runs_nothing(
    finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = _copy(finished, tmp_path / "evil.db")
    marker = tmp_path / "PWNED"
    with sqlite3.connect(db) as conn:
        cid, task, idx = conn.execute(
            "SELECT checkpoint_id, task_id, idx FROM writes WHERE thread_id = ? AND type = 'msgpack' LIMIT 1",
            (THREAD,),
        ).fetchone()
        conn.execute(
            "UPDATE writes SET value = ? "
            "WHERE thread_id = ? AND checkpoint_id = ? AND task_id = ? AND idx = ?",
            (ormsgpack.packb(_ext(0, marker)), THREAD, cid, task, idx),
        )
    status, _, err = _cli(["history", THREAD, "--db", str(db)], capsys)
    assert status == 2 and not marker.exists()
    assert f"checkpoint {cid}" in _error_line(err)


class _Evil:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Any, tuple[str]]:
        return (os.system, (f"touch {self.marker}",))


def test_a_pickle_row_is_refused(finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    db = _copy(finished, tmp_path / "evil.db")
    marker = tmp_path / "PWNED"
    cid = checkpoint_ids(db, THREAD)[-1]
    with sqlite3.connect(db) as conn:
        conn.execute(
            "UPDATE checkpoints SET type = 'pickle', checkpoint = ? "
            "WHERE thread_id = ? AND checkpoint_id = ?",
            (pickle.dumps(_Evil(marker)), THREAD, cid),
        )
    for command in ("history", "resume"):
        status, _, err = _cli([command, THREAD, "--db", str(db)], capsys)
        line = _error_line(err)
        assert status == 2 and not marker.exists()
        assert f"checkpoint {cid}" in line and "a pickle" in line, line


# ---- refusing changes nothing ------------------------------------------------------------------


def _foreign(path: Path, schema: str) -> bytes:
    conn = sqlite3.connect(path)
    conn.executescript(schema)
    conn.commit()
    conn.close()
    return path.read_bytes()


@pytest.mark.parametrize(
    "schema",
    [
        "CREATE TABLE customers (id INTEGER, name TEXT); INSERT INTO customers VALUES (1, 'a');",
        # another app's table that happens to be called checkpoints
        "CREATE TABLE checkpoints (id INTEGER PRIMARY KEY, saved_at TEXT); "
        "INSERT INTO checkpoints VALUES (1, 'x');",
    ],
)
def test_a_foreign_sqlite_file_is_refused_untouched(tmp_path: Path, schema: str) -> None:
    path = tmp_path / "other.db"
    before = _foreign(path, schema)
    with pytest.raises(StoreError, match="use another --db file") as exc:
        CheckpointStore(path)
    assert "\n" not in str(exc.value)
    assert path.read_bytes() == before, "the refused file was modified"
    assert not Path(f"{path}-wal").exists()
    with sqlite3.connect(path) as conn:
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "delete"
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    assert not any(t.startswith("lgvln_") or t == "writes" for t in tables), tables


# ---- one process runs a thread -----------------------------------------------------------------

_HOLDER = """
import sys, time
from graph.store import open_store
store = open_store(sys.argv[1])
with store.lease(sys.argv[2]):
    print("held", flush=True)
    time.sleep(600)
"""


def test_a_second_process_is_refused_and_a_killed_holder_does_not_block(
    finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = _copy(finished, tmp_path / "lease.db")
    holder = subprocess.Popen(
        [sys.executable, "-c", _HOLDER, str(db), THREAD], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        status, _, err = _cli(["resume", THREAD, "--db", str(db), "--json"], capsys)
        line = _error_line(err)
        assert status == 2
        assert f"is being run by pid {holder.pid} on host {socket.gethostname()}" in line, line
    finally:
        holder.send_signal(signal.SIGKILL)  # dies holding the lease
        holder.wait()
    with sqlite3.connect(db) as conn:
        assert conn.execute("SELECT pid FROM lgvln_leases WHERE thread = ?", (THREAD,)).fetchone() == (
            holder.pid,
        )
    status, out, err = _cli(["resume", THREAD, "--db", str(db), "--json"], capsys)
    assert status == 0, err
    assert json.loads(out.strip().splitlines()[-1])["thread"] == THREAD
    with sqlite3.connect(db) as conn:
        assert conn.execute("SELECT COUNT(*) FROM lgvln_leases").fetchone() == (0,), "released after the run"


def test_a_lease_from_another_host_expires_with_its_heartbeat(
    finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = _copy(finished, tmp_path / "host.db")
    with CheckpointStore(db):
        pass  # creates the lease table
    for age_s, refused in ((1.0, True), (LEASE_EXPIRY_S + 5.0, False)):
        now = time.time()
        with sqlite3.connect(db) as conn:
            conn.execute(
                "INSERT OR REPLACE INTO lgvln_leases VALUES (?, 'tok', 4242, 'elsewhere.example', '', ?, ?)",
                (THREAD, now - age_s, now - age_s),
            )
        status, _, err = _cli(["resume", THREAD, "--db", str(db)], capsys)
        if refused:
            assert status == 2 and "pid 4242 on host elsewhere.example" in _error_line(err)
        else:
            assert status == 0, err


def _cut(src: Path, dst: Path, n: int) -> str:
    """The store and trace as a kill just before the ``n + 1``-th checkpoint leaves them: the
    checkpoints up to the ``n``-th, and every span that had ended by then (those of the step that
    was running included, which the resume runs again). Returns the id of the ``n``-th checkpoint."""
    _copy(src, dst)
    ids = checkpoint_ids(src, THREAD)
    head = ids[n - 1]
    with sqlite3.connect(dst) as conn:
        kill_at = float("inf")
        if n < len(ids):
            kill_at = datetime.fromisoformat(_stored_checkpoint(conn, ids[n])["ts"]).timestamp()
        conn.execute("DELETE FROM checkpoints WHERE thread_id = ? AND checkpoint_id > ?", (THREAD, head))
        conn.execute("DELETE FROM writes WHERE thread_id = ? AND checkpoint_id >= ?", (THREAD, head))
    path = trace_file(dst, THREAD)
    lines = [ln for ln in path.read_text().splitlines() if ln]
    ended = [
        ln
        for ln in lines
        if (lambda d: d["started_unix_s"] + d["duration_ms"] / 1e3)(json.loads(ln)) <= kill_at
    ]
    path.write_text("".join(ln + "\n" for ln in ended))
    return head


def _span_counts(db: Path) -> Counter[tuple[Any, ...]]:
    return Counter((s.tool, s.step, s.subgraph, s.node) for s in tracing.read_jsonl(trace_file(db, THREAD)))


def _assert_traced_once(db: Path, reference: Path) -> None:
    """Every span of the uninterrupted run, once: none lost, none doubled. A resume re-renders
    the observation it starts from (images are not checkpointed), one ``env.observe`` the
    uninterrupted run did not need; that is the only span allowed beyond the reference."""
    got, want = _span_counts(db), _span_counts(reference)
    assert not want - got, f"lost spans: {want - got}"
    extra = got - want
    assert sum(extra.values()) <= 1 and all(k[0] == "env.observe" for k in extra), f"doubled spans: {extra}"


def test_a_resume_replaces_the_spans_of_the_attempt_it_continues(
    finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    n = len(checkpoint_ids(finished, THREAD))
    for k in (1, n // 2):
        db = tmp_path / f"cut{k}.db"
        _cut(finished, db, k)
        killed = _span_counts(db)
        assert not killed - _span_counts(finished) and (k == 1 or sum(killed.values()) > 0)
        status, _, err = _cli(["resume", THREAD, "--db", str(db), "--json"], capsys)
        assert status == 0, err
        _assert_traced_once(db, finished)


#: ``lgvln resume`` whose lease, once taken, is held until a file appears: the first of two
#: resumes is paused inside its lease (after the resume has started running the thread), so the
#: second starts while the first certainly runs, however loaded the machine is
_PAUSED_RESUME = """
import sys, time
from contextlib import contextmanager
from pathlib import Path

import graph.store
from evals.cli import main

held, go = Path(sys.argv[1]), Path(sys.argv[2])
take = graph.store.CheckpointStoreBase.lease

@contextmanager
def paused_lease(self, thread):
    with take(self, thread):
        held.touch()
        while not go.exists():
            time.sleep(0.01)
        yield

graph.store.CheckpointStoreBase.lease = paused_lease
sys.exit(main(sys.argv[3:]))
"""


def test_two_resumes_at_once_do_not_fork_the_thread(finished: Path, tmp_path: Path) -> None:
    """The issue's case: two ``lgvln resume`` of one interrupted thread running together. One
    runs it to the end, the other is refused naming the first; no checkpoint gets two children and
    every span is traced once."""
    db = tmp_path / "two.db"
    _cut(finished, db, 3)
    held, go = tmp_path / "held", tmp_path / "go"
    resume = ["resume", THREAD, "--db", str(db), "--json"]
    first = subprocess.Popen(
        [sys.executable, "-c", _PAUSED_RESUME, str(held), str(go), *resume],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 600
        while not held.exists():
            assert first.poll() is None, first.communicate()
            assert time.monotonic() < deadline, "the first resume never took the lease"
            time.sleep(0.05)
        second = subprocess.run(
            [sys.executable, "-m", "evals.cli", *resume], capture_output=True, text=True, timeout=600
        )
        go.touch()
        out, err = first.communicate(timeout=600)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    assert first.returncode == 0, err
    assert json.loads(out.strip().splitlines()[-1])["thread"] == THREAD
    assert second.returncode == 2, (second.stdout, second.stderr)
    assert f"is being run by pid {first.pid}" in _error_line(second.stderr)
    with sqlite3.connect(db) as conn:
        forks = conn.execute(
            "SELECT parent_checkpoint_id, COUNT(*) FROM checkpoints "
            "WHERE thread_id = ? AND checkpoint_ns = '' GROUP BY parent_checkpoint_id HAVING COUNT(*) > 1",
            (THREAD,),
        ).fetchall()
        assert conn.execute("SELECT COUNT(*) FROM lgvln_leases").fetchone() == (0,), "released after the run"
    assert forks == [], "a checkpoint with two children: the thread forked"
    _assert_traced_once(db, finished)


# ---- one-line errors of the thread commands ----------------------------------------------------


def _threads(db: Path) -> tuple[set[str], set[str]]:
    with sqlite3.connect(db) as conn:
        cps = {r[0] for r in conn.execute("SELECT DISTINCT thread_id FROM checkpoints")}
        meta = {r[0] for r in conn.execute("SELECT key FROM lgvln_meta WHERE key LIKE 'thread:%'")}
    return cps, meta


@pytest.mark.parametrize(
    ("assignment", "match"),
    [
        ('step="abc"', "step: Input should be a valid integer"),
        ("step=1.5", "step: Input should be a valid integer"),
        ('signal="flying"', "signal 'flying' is no outcome of the route after navigation"),
        ('phase="recovery"', "phase is written by the graph itself"),
        ("T_body_to_world=[1, 2]", "a pose is 8 numbers"),
        ("T_body_to_world=[1, 0, 0, 0, 2, 0, 0, 0]", "unit norm"),
        ('done="yes"', "done: Input should be a valid boolean"),
        (
            'env_state={"x": 1}',
            "the forked state cannot be restored (['env_state']): AgentState.episode_id: Field required",
        ),
    ],
)
def test_a_bad_fork_is_one_line_and_leaves_no_thread(
    finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], assignment: str, match: str
) -> None:
    db = _copy(finished, tmp_path / "fork.db")
    code, out, _ = _cli(["history", THREAD, "--db", str(db), "--json"], capsys)
    assert code == 0
    rows = json.loads(out.strip().splitlines()[-1])["checkpoints"]
    mid = next(r for r in rows if r["subgraph"] == "navigation" and r["step"] >= 2)
    before = _threads(db)
    argv = ["fork", THREAD, "--checkpoint", mid["checkpoint_id"], "--set", assignment, "--thread", "f"]
    status, _, err = _cli([*argv, "--db", str(db)], capsys)
    line = _error_line(err)
    assert status == 2 and match in line, line
    assert _threads(db) == before, "a failed fork left a thread behind"


def test_a_cut_off_trace_line_is_dropped_and_a_broken_one_is_one_line(
    finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = _copy(finished, tmp_path / "trace.db")
    path = trace_file(db, THREAD)
    code, whole, _ = _cli(["trace", THREAD, "--db", str(db), "--summary", "--json"], capsys)
    assert code == 0
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines) + lines[-1][: len(lines[-1]) // 2])  # killed mid-span
    code, cut, err = _cli(["trace", THREAD, "--db", str(db), "--summary", "--json"], capsys)
    assert code == 0, err
    assert json.loads(cut) == json.loads(whole)
    path.write_text("".join(lines[:3]) + "{broken\n" + "".join(lines[3:]))
    code, _, err = _cli(["trace", THREAD, "--db", str(db), "--summary"], capsys)
    assert code == 2 and f"{path}:4: not a trace span" in _error_line(err)


@pytest.mark.parametrize(("episode", "match"), [("abc", "is an integer, got 'abc'"), (str(2**70), "64-bit")])
def test_a_bad_episode_id_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], episode: str, match: str
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["run", "--episode", episode, "--thread", "x", "--db", str(tmp_path / "x.db")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err
    assert not (tmp_path / "x.db").exists()


def test_a_start_inside_a_wall_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import gzip

    from evals.datasets.r2r_ce import load_episodes
    from evals.world.env import HouseEnv

    with contextlib.redirect_stdout(io.StringIO()):
        args = ["episodes", "generate", "--split", "val_unseen", "--houses", "1", "--per-house", "1"]
        assert main([*args, "--out", str(tmp_path), "--json"]) == 0
    src = tmp_path / "val_unseen.json.gz"
    ep = load_episodes(src)[0]
    env = HouseEnv(episodes=[ep])
    env.reset(options={"episode_id": ep.episode_id})
    x, _, z = ep.start_position
    wall_x = next(x + 0.05 * i for i in range(1, 400) if not env.grid.is_navigable(x + 0.05 * i, z))
    env.close()
    doc = json.loads(gzip.decompress(src.read_bytes()))
    doc["episodes"][0]["start_position"][0] = wall_x
    src.write_bytes(gzip.compress(json.dumps(doc).encode()))
    argv = ["run", "--episodes", str(src), "--episode", str(ep.episode_id), "--thread", "w"]
    status, _, err = _cli([*argv, "--profile", "oracle", "--db", str(tmp_path / "w.db")], capsys)
    line = _error_line(err)
    assert status == 2 and "is inside a wall or furniture" in line, line
