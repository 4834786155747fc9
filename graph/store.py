"""The checkpoint store: LangGraph's own checkpointer plus a content-addressed blob store beside it.

Large arrays never enter LangGraph state (graph/README.md §4). Map tiles and other arrays are stored here as
``hash -> bytes`` (hex BLAKE3-256 of the raw bytes, the hash the Rust map already computes for its
tiles), written once however many checkpoints refer to them; the state keeps only the hash of a
small JSON manifest. Blobs of 512 bytes or more are zstd-compressed (level 1) when that saves
space. A blob that is a new version of an earlier one of the same length (a map tile after a step)
can be stored as a delta: the base's hash and the zstd of the XOR of the two byte strings, so the
unchanged bytes cost almost nothing; reading it follows the chain of bases down to a whole blob
(the writer keeps chains short, see ``graph.mapstore``) and checks the result against its hash like
any blob. Checkpoints are compressed too (:class:`ZstdSerializer`). Nothing is pickled: the
checkpoint serializer refuses pickle and the blobs are plain bytes whose layout the reader checks.

Blobs are written synchronously, in one transaction per call, by the node that produced them, so
they are stored before the task's writes and the checkpoint that name them: whenever the process
dies, no checkpoint refers to a blob that is not in the store. (An earlier background writer with
a flush barrier before each checkpoint made no measurable difference in ``lgvln bench graph``.)

Two backends share one interface, :class:`CheckpointStoreBase`, and one opener, :func:`open_store`:

- a file path: :class:`CheckpointStore`, one SQLite file (LangGraph's ``SqliteSaver``), the default;
- a ``postgresql://`` URL: :class:`PostgresStore` (LangGraph's ``PostgresSaver``, the ``postgres``
  extra), a server store many workers can share.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import urllib.parse
from abc import ABC, abstractmethod
from collections.abc import AsyncIterator, Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import asynccontextmanager, contextmanager
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import zstandard
from langgraph.checkpoint.base import BaseCheckpointSaver
from langgraph.checkpoint.serde.base import SerializerProtocol
from langgraph.checkpoint.serde.jsonplus import JsonPlusSerializer
from langgraph.checkpoint.sqlite import SqliteSaver

import rust_tools

_SQLITE_MAGIC = b"SQLite format 3\x00"
_BLOB_SCHEMA = """
CREATE TABLE IF NOT EXISTS lgvln_blobs (
    hash TEXT PRIMARY KEY,
    size INTEGER NOT NULL,
    codec INTEGER NOT NULL,
    data BLOB NOT NULL
);
CREATE TABLE IF NOT EXISTS lgvln_meta (
    key TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
"""
_PG_SCHEMA = (
    "CREATE TABLE IF NOT EXISTS lgvln_blobs (hash TEXT PRIMARY KEY, size BIGINT NOT NULL, "
    "codec SMALLINT NOT NULL, data BYTEA NOT NULL)",
    "CREATE TABLE IF NOT EXISTS lgvln_meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)",
)
#: 2: BLAKE3 content addresses and a codec column (1 was blake2b + zlib)
SCHEMA_VERSION = "2"

CODEC_RAW = 0
CODEC_ZSTD = 1
#: payload = the base blob's 32-byte BLAKE3 digest + zstd(data XOR base), base of the same length
CODEC_XOR_ZSTD = 2
_DIGEST_BYTES = 32
#: longest chain of deltas a read follows (writers keep theirs far shorter); guards a corrupt store
MAX_DELTA_DEPTH = 64
#: blobs shorter than this are stored as they are (compression would cost more than it saves)
COMPRESS_MIN_BYTES = 512
ZSTD_LEVEL = 1

_POSTGRES_SCHEMES = ("postgresql://", "postgres://")


class StoreError(RuntimeError):
    """The database cannot be used: not a store, corrupt, foreign, unreachable, or a missing blob."""


def blob_hash(data: bytes) -> str:
    """Content address of raw bytes: hex BLAKE3-256 (the map tiles' own hash)."""
    return rust_tools.blake3_hex(data)


def json_bytes(value: Any) -> bytes:
    """Canonical JSON (sorted keys, no spaces), so equal values share a content address."""
    return json.dumps(value, sort_keys=True, separators=(",", ":")).encode()


#: ``blob hash -> (base hash, base bytes)``: the blobs of a write to store as deltas
Bases = Mapping[str, tuple[str, bytes]]


def _xor(a: bytes, b: bytes) -> bytes:
    return np.bitwise_xor(np.frombuffer(a, np.uint8), np.frombuffer(b, np.uint8)).tobytes()


def encode_blob(data: bytes, base: tuple[str, bytes] | None = None) -> tuple[int, bytes]:
    """``(codec, payload)``: a delta against ``base = (hash, bytes)`` when one of the same length is
    given, else zstd for blobs it shrinks, else the raw bytes."""
    if base is not None and len(base[1]) == len(data):
        return CODEC_XOR_ZSTD, bytes.fromhex(base[0]) + zstandard.compress(_xor(data, base[1]), ZSTD_LEVEL)
    if len(data) < COMPRESS_MIN_BYTES:
        return CODEC_RAW, data
    packed = zstandard.compress(data, ZSTD_LEVEL)
    return (CODEC_ZSTD, packed) if len(packed) < len(data) else (CODEC_RAW, data)


def decode_blob(digest: str, size: int, codec: int, payload: bytes, where: str) -> bytes:
    """The raw bytes of a stored whole (not delta) blob, checked against its size and content hash."""
    if codec == CODEC_RAW:
        data = payload
    elif codec == CODEC_ZSTD:
        data = _unzstd(digest, payload, size, where)
    else:
        raise StoreError(f"blob {digest} in {where} has unknown codec {codec}")
    _check(digest, size, data, where)
    return data


def _unzstd(digest: str, payload: bytes, size: int, where: str) -> bytes:
    try:
        return zstandard.decompress(payload, max_output_size=size)
    except zstandard.ZstdError as exc:
        raise StoreError(f"blob {digest} in {where} is corrupt: {exc}") from exc


def _check(digest: str, size: int, data: bytes, where: str) -> None:
    if len(data) != size or blob_hash(data) != digest:
        raise StoreError(f"blob {digest} in {where} is corrupt: it does not match its hash")


#: ``(size, codec, payload)`` of a stored blob, or None
BlobRow = tuple[int, int, bytes]


def read_blob(digest: str, read_row: Callable[[str], BlobRow | None], where: str) -> bytes:
    """The raw bytes of a blob, following its chain of deltas down to a whole blob: that one is
    checked against its hash, the deltas' XORs are applied to it in one buffer, and the result is
    checked against ``digest`` (a corrupt link anywhere fails that check)."""
    deltas: list[tuple[str, int, bytes]] = []
    cur = digest
    while True:
        row = read_row(cur)
        if row is None:
            via = "" if cur == digest else f" (the base of a delta of blob {digest})"
            raise StoreError(f"blob {cur}{via} is missing from {where}")
        size, codec, payload = row
        if codec != CODEC_XOR_ZSTD:
            break
        if len(deltas) >= MAX_DELTA_DEPTH:
            raise StoreError(f"blob {digest} in {where}: delta chain longer than {MAX_DELTA_DEPTH}")
        deltas.append((cur, size, payload))
        cur = payload[:_DIGEST_BYTES].hex()
    data = decode_blob(cur, size, codec, payload, where)
    if not deltas:
        return data
    acc = np.frombuffer(data, np.uint8).copy()
    for d, dsize, dpayload in reversed(deltas):
        x = _unzstd(d, dpayload[_DIGEST_BYTES:], dsize, where)
        if len(x) != len(acc):
            raise StoreError(f"blob {d} in {where} is corrupt: its base has another length")
        np.bitwise_xor(acc, np.frombuffer(x, np.uint8), out=acc)
    out = acc.tobytes()
    _check(digest, deltas[0][1], out, where)
    return out


class CheckpointStoreBase(ABC):
    """What the runner and the nodes need of a store: the LangGraph checkpointer (``saver``, to pass
    to ``compile(checkpointer=...)``), content-addressed blobs and string metadata.

    Use as a context manager or call :meth:`close`. Every method is safe to call while the graph's
    background thread writes checkpoints: both go through ``lock`` (the saver's own lock).
    """

    saver: BaseCheckpointSaver[Any]
    lock: threading.Lock
    #: where the store lives, for messages (a path, or a URL without its password)
    location: str

    # ---- backend primitives ---------------------------------------------------------------------
    @abstractmethod
    def _write_blobs(self, rows: Sequence[tuple[str, int, int, bytes]]) -> None:
        """Inserts ``(hash, size, codec, payload)`` rows in one transaction, keeping existing ones."""

    @abstractmethod
    def _read_blob(self, digest: str) -> BlobRow | None:
        """``(size, codec, payload)`` of a blob as stored (a delta's payload names its base), or None."""

    @abstractmethod
    def meta(self, key: str) -> str | None: ...

    @abstractmethod
    def set_meta(self, key: str, value: str) -> None: ...

    @abstractmethod
    def has_blob(self, digest: str) -> bool: ...

    @abstractmethod
    def blob_bytes(self) -> int:
        """Stored (compressed) bytes of all blobs."""

    @abstractmethod
    def threads(self) -> list[str]:
        """Thread ids that have checkpoints, sorted."""

    @abstractmethod
    def close(self) -> None: ...

    # ---- blobs ----------------------------------------------------------------------------------
    def put_blob(self, data: bytes, digest: str | None = None) -> str:
        """Stores bytes under their content hash (once) and returns the hash."""
        digest = digest or blob_hash(data)
        self.put_blobs([(digest, data)])
        return digest

    def put_blobs(self, items: Iterable[tuple[str, bytes]], bases: Bases | None = None) -> None:
        """Stores many ``(hash, bytes)`` pairs in one transaction, those named in ``bases`` as
        deltas against their base (which must be stored already). The hashes are the callers'
        (e.g. the map's tile hashes); :meth:`get_blob` checks them on every read."""
        batch = list(items)
        if batch:
            bases = bases or {}
            self._write_blobs([(d, len(b), *encode_blob(b, bases.get(d))) for d, b in batch])

    def get_blob(self, digest: str) -> bytes:
        return read_blob(digest, self._read_blob, self.location)

    def put_json(self, value: Any) -> str:
        """Stores a JSON document (sorted keys, so equal values share a hash)."""
        return self.put_blob(json_bytes(value))

    def get_json(self, digest: str) -> Any:
        return json.loads(self.get_blob(digest))

    def _check_schema_version(self) -> None:
        version = self.meta("schema_version")
        if version != SCHEMA_VERSION:
            raise StoreError(
                f"{self.location} has store schema {version}, this version reads {SCHEMA_VERSION}"
            )

    def __enter__(self) -> CheckpointStoreBase:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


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


class CheckpointStore(CheckpointStoreBase):
    """One SQLite file holding LangGraph checkpoints and the content-addressed blobs they refer to
    (WAL journal, ``synchronous=NORMAL``)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.location = str(self.path)
        _check_file(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self.conn = sqlite3.connect(str(self.path), check_same_thread=False, isolation_level=None)
            self.saver = SqliteSaver(self.conn, serde=checkpoint_serde())
            # the saver's lock guards the shared connection for our blob writes too
            self.lock = self.saver.lock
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
            self._check_schema_version()
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{self.path} is not a usable checkpoint database: {exc}") from exc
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

    def meta(self, key: str) -> str | None:
        with self.lock:
            row = self.conn.execute("SELECT value FROM lgvln_meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else str(row[0])

    def set_meta(self, key: str, value: str) -> None:
        with self.lock:
            self.conn.execute("INSERT OR REPLACE INTO lgvln_meta(key, value) VALUES (?, ?)", (key, value))

    def _write_blobs(self, rows: Sequence[tuple[str, int, int, bytes]]) -> None:
        try:
            with self.lock, self.transaction():
                self.conn.executemany(
                    "INSERT OR IGNORE INTO lgvln_blobs(hash, size, codec, data) VALUES (?, ?, ?, ?)", rows
                )
        except sqlite3.Error as exc:
            raise StoreError(f"writing blobs to {self.location} failed: {exc}") from exc

    def _read_blob(self, digest: str) -> tuple[int, int, bytes] | None:
        with self.lock:
            row = self.conn.execute(
                "SELECT size, codec, data FROM lgvln_blobs WHERE hash = ?", (digest,)
            ).fetchone()
        return None if row is None else (int(row[0]), int(row[1]), bytes(row[2]))

    def has_blob(self, digest: str) -> bool:
        with self.lock:
            row = self.conn.execute("SELECT 1 FROM lgvln_blobs WHERE hash = ?", (digest,)).fetchone()
        return row is not None

    def blob_bytes(self) -> int:
        with self.lock:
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
        with self.lock:
            rows = self.conn.execute(
                "SELECT DISTINCT thread_id FROM checkpoints ORDER BY thread_id"
            ).fetchall()
        return [str(r[0]) for r in rows]

    def close(self) -> None:
        self.conn.close()


def _redact(url: str) -> str:
    """The URL without its password (for messages)."""
    parts = urllib.parse.urlsplit(url)
    if parts.password is None:
        return url
    host = parts.hostname or ""
    netloc = f"{parts.username}@{host}" if parts.username else host
    if parts.port is not None:
        netloc += f":{parts.port}"
    return urllib.parse.urlunsplit(parts._replace(netloc=netloc))


class PostgresStore(CheckpointStoreBase):
    """Checkpoints in PostgreSQL through LangGraph's ``PostgresSaver``; blobs and metadata in the
    tables ``lgvln_blobs`` / ``lgvln_meta`` of the same database (one connection, autocommit).
    Needs the ``postgres`` extra (langgraph-checkpoint-postgres, psycopg)."""

    def __init__(self, url: str, connect_timeout_s: int = 10) -> None:
        self.location = _redact(url)
        try:
            import psycopg
            from langgraph.checkpoint.postgres import PostgresSaver
            from psycopg.rows import dict_row
        except ImportError as exc:
            raise StoreError(
                f"{self.location}: a PostgreSQL store needs the postgres extra "
                "(pip install 'lg-vln[postgres]')"
            ) from exc
        self._db_error: type[Exception] = psycopg.Error
        try:
            self.conn: psycopg.Connection[dict[str, Any]] = psycopg.Connection.connect(
                url,
                autocommit=True,
                prepare_threshold=0,
                row_factory=dict_row,
                connect_timeout=connect_timeout_s,
            )
        except psycopg.Error as exc:
            raise StoreError(
                f"cannot connect to the checkpoint server {self.location}: {exc}".strip()
            ) from exc
        try:
            saver = PostgresSaver(self.conn, serde=checkpoint_serde())
            self.saver = saver
            self.lock = saver.lock
            self.saver.setup()
            with self.lock:
                for stmt in _PG_SCHEMA:
                    self.conn.execute(stmt)
                self.conn.execute(
                    "INSERT INTO lgvln_meta(key, value) VALUES ('schema_version', %s) ON CONFLICT DO NOTHING",
                    (SCHEMA_VERSION,),
                )
            self._check_schema_version()
        except psycopg.Error as exc:
            self.conn.close()
            raise StoreError(f"{self.location} is not a usable checkpoint database: {exc}") from exc
        except StoreError:
            self.conn.close()
            raise

    @contextmanager
    def _errors(self) -> Iterator[None]:
        try:
            yield
        except self._db_error as exc:
            raise StoreError(f"checkpoint server {self.location}: {exc}") from exc

    def meta(self, key: str) -> str | None:
        with self.lock, self._errors():
            row = self.conn.execute("SELECT value FROM lgvln_meta WHERE key = %s", (key,)).fetchone()
        return None if row is None else str(row["value"])

    def set_meta(self, key: str, value: str) -> None:
        with self.lock, self._errors():
            self.conn.execute(
                "INSERT INTO lgvln_meta(key, value) VALUES (%s, %s) "
                "ON CONFLICT (key) DO UPDATE SET value = EXCLUDED.value",
                (key, value),
            )

    def _write_blobs(self, rows: Sequence[tuple[str, int, int, bytes]]) -> None:
        with self.lock, self._errors(), self.conn.transaction(), self.conn.cursor() as cur:
            cur.executemany(
                "INSERT INTO lgvln_blobs(hash, size, codec, data) VALUES (%s, %s, %s, %s) "
                "ON CONFLICT (hash) DO NOTHING",
                rows,
            )

    def _read_blob(self, digest: str) -> tuple[int, int, bytes] | None:
        with self.lock, self._errors():
            row = self.conn.execute(
                "SELECT size, codec, data FROM lgvln_blobs WHERE hash = %s", (digest,)
            ).fetchone()
        return None if row is None else (int(row["size"]), int(row["codec"]), bytes(row["data"]))

    def has_blob(self, digest: str) -> bool:
        with self.lock, self._errors():
            row = self.conn.execute("SELECT 1 AS one FROM lgvln_blobs WHERE hash = %s", (digest,)).fetchone()
        return row is not None

    def blob_bytes(self) -> int:
        with self.lock, self._errors():
            row = self.conn.execute("SELECT COALESCE(SUM(LENGTH(data)), 0) AS n FROM lgvln_blobs").fetchone()
        return 0 if row is None else int(row["n"])

    def threads(self) -> list[str]:
        with self.lock, self._errors():
            rows = self.conn.execute(
                "SELECT DISTINCT thread_id FROM checkpoints ORDER BY thread_id"
            ).fetchall()
        return [str(r["thread_id"]) for r in rows]

    def close(self) -> None:
        self.conn.close()


def is_server_url(url_or_path: str) -> bool:
    """Whether ``--db`` names a PostgreSQL server (``postgresql://`` / ``postgres://``)."""
    return url_or_path.startswith(_POSTGRES_SCHEMES)


def open_store(url_or_path: str) -> CheckpointStoreBase:
    """The store a ``--db`` value names: a ``postgresql://user:pw@host:port/db`` URL opens a
    :class:`PostgresStore`, anything else is the path of an SQLite :class:`CheckpointStore`
    (created when missing). Raises :class:`StoreError` when it cannot be used."""
    if is_server_url(url_or_path):
        return PostgresStore(url_or_path)
    return CheckpointStore(url_or_path)


# ---- other homes of the blobs and async savers ---------------------------------------------------


class BlobStore(Protocol):
    """What the nodes need of a store: content-addressed blobs (map tiles, value caches). A
    :class:`CheckpointStoreBase` is one; under the Agent Server, which owns the checkpoints, the
    store LangGraph hands the nodes is another (:class:`LangGraphBlobStore`)."""

    location: str

    def put_blob(self, data: bytes, digest: str | None = None) -> str: ...

    def put_blobs(self, items: Iterable[tuple[str, bytes]], bases: Bases | None = None) -> None: ...

    def get_blob(self, digest: str) -> bytes: ...

    def get_json(self, digest: str) -> Any: ...


class LangGraphBlobStore:
    """Blobs in a LangGraph ``BaseStore`` (``runtime.store``: the Agent Server's, or an
    ``InMemoryStore``): namespace ``("lgvln", "blobs")``, key the content hash, value
    ``{"size", "codec", "data"}`` with the payload base64-encoded (store values are JSON)."""

    NAMESPACE = ("lgvln", "blobs")

    def __init__(self, store: Any) -> None:
        self.store = store
        self.location = f"LangGraph store {type(store).__name__}"

    def put_blob(self, data: bytes, digest: str | None = None) -> str:
        digest = digest or blob_hash(data)
        self.put_blobs([(digest, data)])
        return digest

    def put_blobs(self, items: Iterable[tuple[str, bytes]], bases: Bases | None = None) -> None:
        import base64

        bases = bases or {}
        for digest, data in items:
            codec, payload = encode_blob(data, bases.get(digest))
            value = {"size": len(data), "codec": codec, "data": base64.b64encode(payload).decode("ascii")}
            self.store.put(self.NAMESPACE, digest, value, index=False)

    def get_blob(self, digest: str) -> bytes:
        return read_blob(digest, self._read_row, self.location)

    def _read_row(self, digest: str) -> BlobRow | None:
        import base64

        item = self.store.get(self.NAMESPACE, digest)
        if item is None:
            return None
        v = item.value
        return int(v["size"]), int(v["codec"]), base64.b64decode(v["data"])

    def get_json(self, digest: str) -> Any:
        return json.loads(self.get_blob(digest))


class ZstdSerializer(SerializerProtocol):
    """LangGraph's ``JsonPlusSerializer`` (no pickle) whose msgpack payloads of
    :data:`COMPRESS_MIN_BYTES` or more are zstd-compressed (type tag ``msgpack+zstd``) when that
    saves space: a checkpoint holds the whole state (pose and waypoint histories, parsed
    instruction, constraint states), about 12 KB per step of msgpack that compresses ~3x. Payloads
    under other tags, and stores written before, read as they are."""

    TAG = "msgpack"
    ZTAG = "msgpack+zstd"

    def __init__(self) -> None:
        self.inner = JsonPlusSerializer(pickle_fallback=False)

    def dumps_typed(self, obj: Any) -> tuple[str, bytes]:
        tag, data = self.inner.dumps_typed(obj)
        if tag == self.TAG and len(data) >= COMPRESS_MIN_BYTES:
            packed = zstandard.compress(data, ZSTD_LEVEL)
            if len(packed) < len(data):
                return self.ZTAG, packed
        return tag, data

    def loads_typed(self, data: tuple[str, bytes]) -> Any:
        tag, payload = data
        if tag == self.ZTAG:
            try:
                payload = zstandard.decompress(payload)
            except zstandard.ZstdError as exc:
                raise StoreError(f"a checkpoint payload is corrupt: {exc}") from exc
            tag = self.TAG
        return self.inner.loads_typed((tag, payload))


def checkpoint_serde() -> ZstdSerializer:
    """The serializer of every saver of ours (no pickle, large payloads compressed)."""
    return ZstdSerializer()


@asynccontextmanager
async def async_saver(url_or_path: str) -> AsyncIterator[BaseCheckpointSaver[Any]]:
    """LangGraph's async saver on the database of :func:`open_store` (``AsyncSqliteSaver`` on the
    SQLite file, ``AsyncPostgresSaver`` on a server URL), for ``astream`` / ``ainvoke``; the blobs
    stay in the sync store (nodes are sync functions LangGraph runs in its thread pool)."""
    if is_server_url(url_or_path):
        try:
            from langgraph.checkpoint.postgres.aio import AsyncPostgresSaver
        except ImportError as exc:
            raise StoreError("an async PostgreSQL saver needs the postgres extra") from exc
        async with AsyncPostgresSaver.from_conn_string(url_or_path, serde=checkpoint_serde()) as pg:
            await pg.setup()
            yield pg
        return
    import aiosqlite
    from langgraph.checkpoint.sqlite.aio import AsyncSqliteSaver

    _check_file(Path(url_or_path))
    async with aiosqlite.connect(url_or_path) as conn:
        saver = AsyncSqliteSaver(conn, serde=checkpoint_serde())
        await saver.setup()
        yield saver
