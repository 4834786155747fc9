"""The server checkpoint store (postgres extra) against a real PostgreSQL server: a throwaway
cluster in a temporary directory, blobs and metadata, and an episode killed with SIGKILL, resumed
and inspected (history, trace) through ``--db postgresql://...`` exactly as with SQLite.

Skipped only when the postgres extra itself is not installed; missing server binaries or a
server that does not start are failures with the reason."""

from __future__ import annotations

import json
import os
import pwd
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("psycopg", reason="the postgres extra is not installed")
pytest.importorskip("langgraph.checkpoint.postgres", reason="the postgres extra is not installed")

import psycopg

from graph.store import PostgresStore, StoreError, blob_hash, open_store

LGVLN = [sys.executable, "-m", "evals.cli"]
EPISODE = ["--episode", "1", "--max-actions", "12", "--profile", "oracle"]
#: Debian installs server binaries per major version here (not on PATH)
DEBIAN_PG_ROOT = Path("/usr/lib/postgresql")


def _bindir() -> Path:
    candidates = []
    if os.environ.get("LGVLN_PG_BINDIR"):
        candidates.append(Path(os.environ["LGVLN_PG_BINDIR"]))
    on_path = shutil.which("initdb")
    if on_path:
        candidates.append(Path(on_path).parent)
    candidates += sorted(DEBIAN_PG_ROOT.glob("*/bin"), key=lambda p: int(p.parent.name), reverse=True)
    for c in candidates:
        if (c / "initdb").is_file() and (c / "pg_ctl").is_file():
            return c
    pytest.fail(
        "PostgreSQL server binaries (initdb, pg_ctl) not found: install the Debian package postgresql "
        "(.ci/bootstrap.sh does) or point LGVLN_PG_BINDIR at their directory"
    )


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def pg_url() -> Iterator[str]:
    """A fresh cluster on a free localhost port, trust auth, stopped and deleted afterwards."""
    bindir = _bindir()
    root = Path(tempfile.mkdtemp(prefix="lgvln-pg-"))
    run_as: list[str] = []
    if os.geteuid() == 0:
        # initdb refuses to run as root: the cluster belongs to the postgres system user
        try:
            pwd.getpwnam("postgres")
        except KeyError:
            pytest.fail("running as root needs the 'postgres' system user (Debian package postgresql)")
        shutil.chown(root, "postgres")
        run_as = ["runuser", "-u", "postgres", "--"]
    data, log, port = root / "data", root / "server.log", _free_port()
    init = subprocess.run(
        [*run_as, str(bindir / "initdb"), "-D", str(data), "-U", "postgres", "--auth=trust", "-E", "UTF8"],
        capture_output=True,
        text=True,
        check=False,
    )
    if init.returncode != 0:
        shutil.rmtree(root, ignore_errors=True)
        pytest.fail(f"initdb failed:\n{init.stderr[-2000:]}")
    opts = f"-p {port} -k {root} -c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=20"
    start = subprocess.run(
        [
            *run_as,
            str(bindir / "pg_ctl"),
            "-D",
            str(data),
            "-l",
            str(log),
            "-w",
            "-t",
            "60",
            "-o",
            opts,
            "start",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    if start.returncode != 0:
        text = log.read_text() if log.exists() else ""
        shutil.rmtree(root, ignore_errors=True)
        pytest.fail(f"the PostgreSQL server did not start:\n{start.stderr[-1000:]}\n{text[-2000:]}")
    try:
        yield f"postgresql://postgres@127.0.0.1:{port}/postgres"
    finally:
        subprocess.run(
            [*run_as, str(bindir / "pg_ctl"), "-D", str(data), "-m", "immediate", "stop"],
            capture_output=True,
            check=False,
        )
        shutil.rmtree(root, ignore_errors=True)


def _fresh_db(pg_url: str, name: str) -> str:
    """A new database on the cluster (each test starts empty)."""
    with psycopg.connect(pg_url, autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}"')
        conn.execute(f'CREATE DATABASE "{name}"')
    return pg_url.rsplit("/", 1)[0] + f"/{name}"


def test_blobs_meta_and_corruption_on_the_server(pg_url: str) -> None:
    url = _fresh_db(pg_url, "blobs")
    with open_store(url) as store:
        assert isinstance(store, PostgresStore)
        data = b"tile" * 1000
        h = store.put_blob(data)
        assert h == blob_hash(data) and store.put_blob(data) == h
        assert store.get_blob(h) == data
        small = store.put_blob(b"x")  # stored raw
        assert store.get_blob(small) == b"x"
        store.put_blobs([(blob_hash(b"a" * 600), b"a" * 600), (blob_hash(b"b"), b"b")])
        assert store.get_blob(blob_hash(b"a" * 600)) == b"a" * 600
        assert store.get_json(store.put_json({"b": 1, "a": [2]})) == {"a": [2], "b": 1}
        store.set_meta("k", "v1")
        store.set_meta("k", "v2")
        assert store.meta("k") == "v2" and store.meta("missing") is None
        assert store.blob_bytes() > 0 and store.threads() == []
        with pytest.raises(StoreError, match="missing"):
            store.get_blob("0" * 64)
        store.conn.execute("UPDATE lgvln_blobs SET data = %s WHERE hash = %s", (b"garbage", h))
        with pytest.raises(StoreError, match="corrupt"):
            store.get_blob(h)
    with open_store(url) as again:  # reopening sees the same data
        assert again.has_blob(small) and again.meta("k") == "v2"


def test_unreachable_server_is_a_clear_error() -> None:
    port = _free_port()  # nothing listens there
    with pytest.raises(StoreError, match=r"cannot connect .*postgres@127\.0\.0\.1") as err:
        PostgresStore(f"postgresql://postgres:secret@127.0.0.1:{port}/x", connect_timeout_s=2)
    assert "secret" not in str(err.value), "the password never appears in messages"


def _cli(args: list[str], cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*LGVLN, *args], capture_output=True, text=True, timeout=timeout, check=False, cwd=cwd
    )


def _json(out: subprocess.CompletedProcess[str]) -> Any:
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def _checkpoints(url: str, thread: str) -> int:
    try:
        with psycopg.connect(url, connect_timeout=2) as conn:
            row = conn.execute("SELECT COUNT(*) FROM checkpoints WHERE thread_id = %s", (thread,)).fetchone()
    except psycopg.Error:
        return 0  # tables not created yet
    return 0 if row is None else int(row[0])


@pytest.mark.slow
def test_episode_killed_and_resumed_through_postgres(pg_url: str, tmp_path: Path) -> None:
    url = _fresh_db(pg_url, "episodes")
    reference = _json(
        _cli(["run", *EPISODE, "--thread", "ref", "--db", str(tmp_path / "ref.db"), "--json"], tmp_path)
    )
    proc = subprocess.Popen(
        [*LGVLN, "run", *EPISODE, "--thread", "k", "--db", url, "--json"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        cwd=tmp_path,
    )
    deadline = time.monotonic() + 600
    try:
        while _checkpoints(url, "k") < 4:
            assert proc.poll() is None, "the run ended before it could be killed"
            assert time.monotonic() < deadline
            time.sleep(0.05)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    resumed = _json(_cli(["resume", "k", "--db", url, "--json"], tmp_path))
    assert resumed["actions"] == reference["actions"]
    assert resumed["metrics"] == reference["metrics"]
    history = _json(_cli(["history", "k", "--db", url, "--json"], tmp_path))["checkpoints"]
    assert len(history) >= reference["steps"] and history[-1]["node"] is None
    assert [r["step"] for r in history] == sorted(r["step"] for r in history)
    with open_store(url) as store:
        assert store.threads() == ["k"]
        assert json.loads(store.meta("thread:k") or "{}")["spec"]["episode_id"] == 1
    # a server store's traces go under runs/, named after the database (no credentials)
    traces = list((tmp_path / "runs").glob("*episodes*/k.jsonl"))
    assert traces and traces[0].stat().st_size > 0


_HOLDER = """
import sys, time
from graph.store import open_store
store = open_store(sys.argv[1])
with store.lease(sys.argv[2]):
    print("held", flush=True)
    time.sleep(600)
"""


def test_leases_on_the_server(pg_url: str) -> None:
    """One process runs a thread (issue 12): refused naming the holder, a killed holder's lease is
    free again, another host's lease expires with its heartbeat."""
    import socket

    from graph.store import LEASE_EXPIRY_S, ThreadBusyError

    url = _fresh_db(pg_url, "leases")
    open_store(url).close()
    holder = subprocess.Popen([sys.executable, "-c", _HOLDER, url, "t"], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        with open_store(url) as store, pytest.raises(ThreadBusyError) as busy, store.lease("t"):
            pass
        assert f"being run by pid {holder.pid} on host {socket.gethostname()}" in str(busy.value)
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    with open_store(url) as store:
        assert isinstance(store, PostgresStore)
        with store.lease("t"):  # the dead holder does not block
            row = store.conn.execute("SELECT pid FROM lgvln_leases WHERE thread = 't'").fetchone()
            assert row is not None and row["pid"] == os.getpid()
        count = store.conn.execute("SELECT COUNT(*) AS n FROM lgvln_leases").fetchone()
        assert count is not None and count["n"] == 0
        for age_s, refused in ((1.0, True), (LEASE_EXPIRY_S + 5.0, False)):
            now = time.time()
            store.conn.execute(
                "INSERT INTO lgvln_leases VALUES ('u', 'tok', 4242, 'elsewhere.example', '', %s, %s) "
                "ON CONFLICT (thread) DO UPDATE SET heartbeat_unix_s = EXCLUDED.heartbeat_unix_s",
                (now - age_s, now - age_s),
            )
            if refused:
                with (
                    pytest.raises(ThreadBusyError, match=r"pid 4242 on host elsewhere\.example"),
                    store.lease("u"),
                ):
                    pass
            else:
                with store.lease("u"):
                    pass


def test_a_crafted_checkpoint_on_the_server_runs_nothing(
    pg_url: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A checkpoint blob replaced by a msgpack extension naming os.system (built here): history and
    resume refuse it in one line naming the thread and checkpoint; the command never runs."""
    import ormsgpack

    from evals.cli import main

    monkeypatch.chdir(tmp_path)  # a server store's traces go under ./runs
    url = _fresh_db(pg_url, "crafted")
    assert (
        main(
            [
                "run",
                "--episode",
                "1",
                "--profile",
                "oracle",
                "--max-actions",
                "2",
                "--thread",
                "t",
                "--db",
                url,
            ]
        )
        == 0
    )
    marker = tmp_path / "PWNED"
    evil = ormsgpack.packb(ormsgpack.Ext(1, ormsgpack.packb(["os", "system", [f"touch {marker}"]])))
    with psycopg.connect(url, autocommit=True) as conn:
        n = conn.execute(
            "UPDATE checkpoint_blobs SET blob = %s WHERE thread_id = 't' AND type = 'msgpack'", (evil,)
        ).rowcount
    assert n > 0
    for command in ("history", "resume"):
        capsys.readouterr()
        assert main([command, "t", "--db", url]) == 2
        err = capsys.readouterr().err
        lines = [ln for ln in err.splitlines() if ln.startswith("lgvln: error:")]
        assert len(lines) == 1 and "Traceback" not in err, err
        assert "thread 't', checkpoint " in lines[0] and "naming os.system" in lines[0], lines[0]
        assert not marker.exists()
