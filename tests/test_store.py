"""The checkpoint database: content-addressed blobs beside LangGraph checkpoints, and bad files."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from graph.store import CheckpointStore, StoreError, blob_hash


def test_blobs_are_content_addressed_and_deduplicated(tmp_path: Path) -> None:
    with CheckpointStore(tmp_path / "a.db") as store:
        h1 = store.put_blob(b"tile" * 1000)
        h2 = store.put_blob(b"tile" * 1000)
        assert h1 == h2 == blob_hash(b"tile" * 1000)
        assert store.get_blob(h1) == b"tile" * 1000
        n = store.conn.execute("SELECT COUNT(*) FROM lgvln_blobs").fetchone()[0]
        assert n == 1
        doc = {"b": [1, 2], "a": "x"}
        assert store.get_json(store.put_json(doc)) == doc
        assert store.put_json({"a": "x", "b": [1, 2]}) == store.put_json(doc)
    # reopening sees the same data
    with CheckpointStore(tmp_path / "a.db") as store:
        assert store.has_blob(h1)


def test_missing_and_tampered_blobs_raise(tmp_path: Path) -> None:
    with CheckpointStore(tmp_path / "a.db") as store:
        with pytest.raises(StoreError, match="missing"):
            store.get_blob("0" * 32)
        h = store.put_blob(b"hello world")
        store.conn.execute("UPDATE lgvln_blobs SET data = ? WHERE hash = ?", (b"garbage", h))
        with pytest.raises(StoreError, match="corrupt"):
            store.get_blob(h)


def test_refuses_non_sqlite_and_foreign_databases(tmp_path: Path) -> None:
    junk = tmp_path / "junk.db"
    junk.write_bytes(b"this is not a database at all" * 10)
    with pytest.raises(StoreError, match="not an SQLite database"):
        CheckpointStore(junk)
    assert junk.read_bytes() == b"this is not a database at all" * 10  # untouched
    foreign = tmp_path / "foreign.db"
    conn = sqlite3.connect(foreign)
    conn.execute("CREATE TABLE customers (id INTEGER)")
    conn.commit()
    conn.close()
    with pytest.raises(StoreError, match="not LG-VLN checkpoints"):
        CheckpointStore(foreign)
    with pytest.raises(StoreError, match="directory"):
        CheckpointStore(tmp_path)


def test_truncated_database_is_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "t.db"
    with CheckpointStore(path) as store:
        for i in range(200):
            store.put_blob(bytes([i % 251]) * 5000 + i.to_bytes(4, "little"))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])
    for suffix in ("-wal", "-shm"):
        Path(str(path) + suffix).unlink(missing_ok=True)
    with pytest.raises(StoreError):
        store = CheckpointStore(path)
        for row in store.conn.execute("SELECT hash FROM lgvln_blobs"):
            store.get_blob(row[0])
