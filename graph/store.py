"""The checkpoint database: LangGraph's SqliteSaver plus a content-addressed blob store in one file.

Large arrays never enter LangGraph state (DESIGN §4). Map tiles and other arrays are stored here as
``hash -> zlib-compressed bytes`` (blake2b of the raw bytes), written once however many checkpoints
refer to them; the state keeps only the hash of a small JSON manifest. Nothing is pickled: the
checkpoint serializer refuses pickle and the blobs are plain bytes whose layout the reader checks.
"""

from __future__ import annotations

import hashlib
import json
import sqlite3
import zlib
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from langgraph.checkpoint.serde.jsonplus import JsonPlusSerializer
from langgraph.checkpoint.sqlite import SqliteSaver

_SQLITE_MAGIC = b"SQLite format 3\x00"
_BLOB_SCHEMA = """
CREATE TABLE IF NOT EXISTS lgvln_blobs (
    hash TEXT PRIMARY KEY,
    size INTEGER NOT NULL,
    data BLOB NOT NULL
);
CREATE TABLE IF NOT EXISTS lgvln_meta (
    key TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
"""
SCHEMA_VERSION = "1"


class StoreError(RuntimeError):
    """The database cannot be used: not SQLite, corrupt, foreign, or a missing blob."""


def blob_hash(data: bytes) -> str:
    """Content address of raw bytes (hex blake2b, 128 bit)."""
    return hashlib.blake2b(data, digest_size=16).hexdigest()


def _check_file(path: Path) -> None:
    if not path.exists():
        return
    if path.is_dir():
        raise StoreError(f"{path} is a directory, not a checkpoint database")
    size = path.stat().st_size
    if size == 0:
        return
    with path.open("rb") as fh:
        head = fh.read(len(_SQLITE_MAGIC))
    if head != _SQLITE_MAGIC:
        raise StoreError(f"{path} is not an SQLite database (bad header); refusing to touch it")


class CheckpointStore:
    """One SQLite file holding LangGraph checkpoints and the content-addressed blobs they refer to.

    Use as a context manager or call :meth:`close`. ``saver`` is the LangGraph checkpointer to pass
    to ``compile(checkpointer=...)``.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        _check_file(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self.conn = sqlite3.connect(str(self.path), check_same_thread=False, isolation_level=None)
            self.conn.execute("PRAGMA journal_mode=WAL")
            self.conn.execute("PRAGMA synchronous=NORMAL")
            status = self.conn.execute("PRAGMA quick_check").fetchone()
            if status is None or status[0] != "ok":
                raise StoreError(f"{self.path} failed SQLite's integrity check: {status}")
            self._check_foreign_tables()
            self.conn.executescript(_BLOB_SCHEMA)
            self.conn.execute(
                "INSERT OR IGNORE INTO lgvln_meta(key, value) VALUES ('schema_version', ?)", (SCHEMA_VERSION,)
            )
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{self.path} is not a usable checkpoint database: {exc}") from exc
        version = self.meta("schema_version")
        if version != SCHEMA_VERSION:
            raise StoreError(f"{self.path} has store schema {version}, this version reads {SCHEMA_VERSION}")
        serde = JsonPlusSerializer(pickle_fallback=False)
        self.saver = SqliteSaver(self.conn, serde=serde)
        # the saver's lock guards the shared connection for our blob writes too
        self.lock = self.saver.lock
        self.saver.setup()

    def _check_foreign_tables(self) -> None:
        ours = {"checkpoints", "writes", "lgvln_blobs", "lgvln_meta"}
        rows = self.conn.execute("SELECT name FROM sqlite_master WHERE type='table'").fetchall()
        tables = {r[0] for r in rows}
        foreign = tables - ours - {"sqlite_sequence"}
        if tables and foreign:
            raise StoreError(
                f"{self.path} holds tables that are not LG-VLN checkpoints ({', '.join(sorted(foreign))}); "
                "use another --db file"
            )

    # ---- metadata -------------------------------------------------------------------------------
    def meta(self, key: str) -> str | None:
        row = self.conn.execute("SELECT value FROM lgvln_meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else str(row[0])

    def set_meta(self, key: str, value: str) -> None:
        with self.lock:
            self.conn.execute("INSERT OR REPLACE INTO lgvln_meta(key, value) VALUES (?, ?)", (key, value))

    # ---- blobs ----------------------------------------------------------------------------------
    def put_blob(self, data: bytes, digest: str | None = None) -> str:
        """Stores bytes under their content hash (once) and returns the hash."""
        digest = digest or blob_hash(data)
        with self.lock:
            self.conn.execute(
                "INSERT OR IGNORE INTO lgvln_blobs(hash, size, data) VALUES (?, ?, ?)",
                (digest, len(data), zlib.compress(data, 1)),
            )
        return digest

    def put_blobs(self, items: Iterable[tuple[str, bytes]]) -> None:
        """Stores many ``(hash, bytes)`` pairs in one transaction."""
        with self.lock, self.transaction():
            self.conn.executemany(
                "INSERT OR IGNORE INTO lgvln_blobs(hash, size, data) VALUES (?, ?, ?)",
                ((h, len(d), zlib.compress(d, 1)) for h, d in items),
            )

    def get_blob(self, digest: str) -> bytes:
        row = self.conn.execute("SELECT size, data FROM lgvln_blobs WHERE hash = ?", (digest,)).fetchone()
        if row is None:
            raise StoreError(f"blob {digest} is missing from {self.path}")
        try:
            data = zlib.decompress(row[1])
        except zlib.error as exc:
            raise StoreError(f"blob {digest} in {self.path} is corrupt: {exc}") from exc
        if len(data) != row[0] or blob_hash(data) != digest:
            raise StoreError(f"blob {digest} in {self.path} does not match its hash")
        return data

    def has_blob(self, digest: str) -> bool:
        return self.conn.execute("SELECT 1 FROM lgvln_blobs WHERE hash = ?", (digest,)).fetchone() is not None

    def put_json(self, value: Any) -> str:
        """Stores a JSON document (sorted keys, so equal values share a hash)."""
        return self.put_blob(json.dumps(value, sort_keys=True, separators=(",", ":")).encode())

    def get_json(self, digest: str) -> Any:
        return json.loads(self.get_blob(digest))

    def blob_bytes(self) -> int:
        row = self.conn.execute("SELECT COALESCE(SUM(LENGTH(data)), 0) FROM lgvln_blobs").fetchone()
        return int(row[0])

    @contextmanager
    def transaction(self) -> Iterator[None]:
        self.conn.execute("BEGIN")
        try:
            yield
        except BaseException:
            self.conn.execute("ROLLBACK")
            raise
        self.conn.execute("COMMIT")

    def threads(self) -> list[str]:
        rows = self.conn.execute("SELECT DISTINCT thread_id FROM checkpoints ORDER BY thread_id").fetchall()
        return [str(r[0]) for r in rows]

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> CheckpointStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
