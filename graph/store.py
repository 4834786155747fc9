"""The checkpoint store: LangGraph's own checkpointer plus a content-addressed blob store beside it.

Large arrays never enter LangGraph state (graph/README.md §4). Map tiles and other arrays are stored here as
``hash -> bytes`` (hex BLAKE3-256 of the raw bytes, the hash the Rust map already computes for its
tiles), written once however many checkpoints refer to them; the state keeps only the hash of a
small JSON manifest. Blobs of 512 bytes or more are zstd-compressed (level 1) when that saves
space. A blob that is a new version of an earlier one (a map tile after a step, the tile manifest)
can be stored as a delta: the base's hash and the zstd of the changed 32-bit words' wrapping
differences with a bit mask of them (for other lengths: zstd with the base as its dictionary), so
the unchanged bytes cost almost nothing; reading it follows the chain of bases down to a whole blob
(the writer keeps chains short, see ``graph.mapstore``) and checks the result against its hash like
any blob. Checkpoints are compressed too (:class:`StrictSerializer`). Nothing is pickled: the
checkpoint serializer refuses pickle and the blobs are plain bytes whose layout the reader checks.

A store is safe to open whoever wrote it (checkpoint files are shared: that is what resume and fork
are for). The agent's state holds only JSON-like values, so :class:`StrictSerializer` reads plain
msgpack and nothing else: a msgpack extension (which LangGraph's own serializer would turn into an
import and a call, e.g. of ``os.system``), a pickle or a JSON-constructor row is a one-line
:class:`StoreError` naming the thread and the checkpoint, and nothing of it runs.

One process runs a thread at a time: :meth:`CheckpointStoreBase.lease` takes the thread's lease in
the store (table ``lgvln_leases``) for as long as the thread runs, renewing a heartbeat. A second
process gets a :class:`ThreadBusyError` naming the holder (pid, host). A lease whose holder died
(SIGKILL, power loss) does not block: on the same host the holder's process is looked up (pid and
start time), from another host a heartbeat older than :data:`LEASE_EXPIRY_S` is stale.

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
import os
import socket
import sqlite3
import threading
import time
import urllib.parse
import uuid
from abc import ABC, abstractmethod
from collections.abc import AsyncIterator, Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import asynccontextmanager, contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, Self

import numpy as np
import ormsgpack
import zstandard
from langchain_core.runnables import RunnableConfig
from langgraph.checkpoint.base import BaseCheckpointSaver, CheckpointTuple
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
CREATE TABLE IF NOT EXISTS lgvln_leases (
    thread TEXT PRIMARY KEY,
    token TEXT NOT NULL,
    pid INTEGER NOT NULL,
    host TEXT NOT NULL,
    process TEXT NOT NULL,
    acquired_unix_s REAL NOT NULL,
    heartbeat_unix_s REAL NOT NULL
);
"""
_PG_SCHEMA = (
    "CREATE TABLE IF NOT EXISTS lgvln_blobs (hash TEXT PRIMARY KEY, size BIGINT NOT NULL, "
    "codec SMALLINT NOT NULL, data BYTEA NOT NULL)",
    "CREATE TABLE IF NOT EXISTS lgvln_meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)",
    "CREATE TABLE IF NOT EXISTS lgvln_leases (thread TEXT PRIMARY KEY, token TEXT NOT NULL, "
    "pid BIGINT NOT NULL, host TEXT NOT NULL, process TEXT NOT NULL, "
    "acquired_unix_s DOUBLE PRECISION NOT NULL, heartbeat_unix_s DOUBLE PRECISION NOT NULL)",
)
#: the tables of an LG-VLN SQLite store (LangGraph's two, then ours)
_OUR_TABLES = frozenset({"checkpoints", "writes", "lgvln_blobs", "lgvln_meta", "lgvln_leases"})
#: 2: BLAKE3 content addresses and a codec column (1 was blake2b + zlib)
SCHEMA_VERSION = "2"

CODEC_RAW = 0
CODEC_ZSTD = 1
#: payload = the base blob's 32-byte BLAKE3 digest + zstd(data XOR base), base of the same length
CODEC_XOR_ZSTD = 2
#: payload = the base's digest + zstd(mask + planes): ``data`` and its base (same length, a multiple
#: of 4) as little-endian u32 words, ``mask`` one bit per word that differs (``np.packbits``), then
#: the differing words' wrapping differences ``new - base`` as four byte planes (all low bytes
#: first). A map tile's floats change by a few ulps of their bit pattern, so the planes above the
#: lowest are mostly 0 or 0xFF, which XOR of the bit patterns does not give (``lgvln bench store``)
CODEC_DIFF_ZSTD = 3
#: payload = the base's digest + zstd of ``data`` with the base as its (raw content) dictionary:
#: a delta against a base of another length (the map manifest after a new tile: JSON whose text
#: shifts, which neither word differences nor XOR can follow)
CODEC_ZSTD_DICT = 4
_DELTA_CODECS = (CODEC_XOR_ZSTD, CODEC_DIFF_ZSTD, CODEC_ZSTD_DICT)
_DIGEST_BYTES = 32
#: longest chain of deltas a read follows (writers keep theirs far shorter); guards a corrupt store
MAX_DELTA_DEPTH = 64
#: blobs shorter than this are stored as they are (compression would cost more than it saves)
COMPRESS_MIN_BYTES = 512
#: the largest decompressed checkpoint payload read (a state is a few KB; a crafted frame must not
#: claim gigabytes)
MAX_CHECKPOINT_BYTES = 64 * 1024 * 1024
ZSTD_LEVEL = 1
#: level of :data:`CODEC_DIFF_ZSTD` deltas: on map tiles 3 is 2 % smaller than 1 for the same time
DIFF_ZSTD_LEVEL = 3

_POSTGRES_SCHEMES = ("postgresql://", "postgres://")


#: a lease whose heartbeat is older than this is stale when its holder runs on another host
LEASE_EXPIRY_S = 60.0
#: how often the holder of a lease renews its heartbeat
LEASE_HEARTBEAT_S = 10.0


class StoreError(RuntimeError):
    """The database cannot be used: not a store, corrupt, foreign, unreachable, or a missing blob."""


class ThreadBusyError(StoreError):
    """Another live process holds the thread's lease."""


# ---- the checkpoint serializer ------------------------------------------------------------------


class RefusedValueError(StoreError):
    """A stored value the strict serializer does not read; the savers add the thread and checkpoint."""

    def __init__(self, what: str, payload: bytes) -> None:
        super().__init__(what)
        self.what = what
        self.payload = payload


#: the (module, name) headed extension codes of LangGraph's msgpack encoding (jsonplus.py, 0-5)
_NAMED_EXTENSIONS = range(6)
#: LangGraph's extension code of a numpy array (jsonplus.py EXT_NUMPY_ARRAY)
_NUMPY_EXTENSION = 6


def _describe_extension(code: int, data: bytes) -> str:
    """What a msgpack extension asks for, read without running anything."""
    what = f"a msgpack extension (code {code})"
    if code == _NUMPY_EXTENSION:
        try:
            dtype, shape = ormsgpack.unpackb(data)[:2]
            return f"{what}: a numpy array of dtype {str(dtype)[:16]} and shape {tuple(shape)}"
        except (ValueError, TypeError):
            return f"{what}: a numpy array"
    if code in _NAMED_EXTENSIONS:
        try:
            inner = ormsgpack.unpackb(data, ext_hook=lambda _c, _d: None)
        except ValueError:
            return what
        if isinstance(inner, list | tuple) and len(inner) >= 2 and all(isinstance(x, str) for x in inner[:2]):
            return f"{what} naming {inner[0][:60]}.{inner[1][:60]}"
    return what


class _NotPlainError(Exception):
    """A msgpack payload that is not plain: ``what`` it holds instead."""

    def __init__(self, what: str) -> None:
        super().__init__(what)
        self.what = what


def _unpack_plain(payload: bytes) -> Any:
    """Decodes plain msgpack; a msgpack extension (or undecodable bytes) is :class:`_NotPlainError`
    naming it, before anything is imported or called."""
    found: list[str] = []

    def refuse(code: int, raw: bytes) -> Any:
        found.append(_describe_extension(code, raw))
        raise ValueError("refused")

    try:
        return ormsgpack.unpackb(payload, ext_hook=refuse, option=ormsgpack.OPT_NON_STR_KEYS)
    except ValueError as exc:  # ormsgpack.MsgpackDecodeError is a ValueError
        raise _NotPlainError(found[0] if found else f"undecodable msgpack ({exc})") from None


class UnstorableValueError(StoreError):
    """A value written to a checkpoint that this store would refuse to read back (a msgpack
    extension: a numpy array, an object by module and name); raised when it is written, by the node
    that wrote it, not when a later resume reads it."""


class StrictSerializer(JsonPlusSerializer):
    """LangGraph's serializer for writing; for reading, plain msgpack (and null / bytes) only.

    The agent's state holds only JSON-like values, so the allow-list of types is empty: any msgpack
    extension (a constructor or method call by module and name, a numpy array, ...), a pickle or a
    ``json`` row with LangChain constructors is refused with :class:`RefusedValueError` before
    anything is imported or called.
    """

    def __init__(self) -> None:
        super().__init__(pickle_fallback=False, allowed_json_modules=None, allowed_msgpack_modules=None)

    #: the type tag of a msgpack payload stored zstd-compressed (a checkpoint holds the whole state,
    #: about 12 KB of msgpack per step that compresses about 3x)
    ZTAG = "msgpack+zstd"

    def dumps_typed(self, obj: Any) -> tuple[str, bytes]:
        tag, data = super().dumps_typed(obj)
        if tag == "msgpack":
            self._check_plain(data)
        if tag == "msgpack" and len(data) >= COMPRESS_MIN_BYTES:
            packed = zstandard.compress(data, ZSTD_LEVEL)
            if len(packed) < len(data):
                return self.ZTAG, packed
        return tag, data

    @staticmethod
    def _check_plain(data: bytes) -> None:
        """Refuses to write what :meth:`loads_typed` would refuse to read: a msgpack extension."""
        try:
            _unpack_plain(data)
        except _NotPlainError as exc:
            raise UnstorableValueError(
                f"a checkpoint value holds {exc.what}; checkpoints hold "
                "JSON-like values only (dict, list, str, number, bool, None, bytes): keep arrays and objects "
                "out of the state (graph/README.md section 4)"
            ) from None

    def loads_typed(self, data: tuple[str, bytes]) -> Any:
        type_, stored = data
        payload = stored
        if type_ in ("null", "bytes", "bytearray"):
            return super().loads_typed(data)
        if type_ == self.ZTAG:
            try:
                size = zstandard.frame_content_size(stored)
                if size < 0 or size > MAX_CHECKPOINT_BYTES:
                    raise RefusedValueError(
                        f"a compressed payload of unknown or excessive size ({size} bytes)", bytes(stored)
                    )
                payload = zstandard.ZstdDecompressor().decompress(stored)
            except zstandard.ZstdError as exc:
                raise RefusedValueError(f"a corrupt compressed payload ({exc})", bytes(stored)) from None
            type_ = "msgpack"
        if type_ != "msgpack":
            kind = "a pickle" if type_ == "pickle" else f"a value of serialization type {type_[:40]!r}"
            raise RefusedValueError(f"{kind} (this store writes plain msgpack only)", bytes(stored))
        try:
            return _unpack_plain(payload)
        except _NotPlainError as exc:
            raise RefusedValueError(exc.what, bytes(stored)) from None


def _refusal(location: str, thread: Any, checkpoint: Any, exc: RefusedValueError) -> StoreError:
    return StoreError(
        f"{location}: thread {thread!r}, checkpoint {checkpoint}: refusing to load {exc.what}; "
        "LG-VLN checkpoints hold only JSON-like values (was this store written by someone else?)"
    )


#: the thread and checkpoint of a stored value (a checkpoint row, else a task write)
_LOCATE_SQL = (
    "SELECT thread_id, checkpoint_id FROM checkpoints WHERE checkpoint = ? UNION ALL "
    "SELECT thread_id, checkpoint_id FROM writes WHERE value = ? LIMIT 1"
)


class _StrictSqliteSaver(SqliteSaver):
    """``SqliteSaver`` whose refused values name their thread and checkpoint."""

    def __init__(self, conn: sqlite3.Connection, location: str) -> None:
        super().__init__(conn, serde=StrictSerializer())
        self.location = location

    def _located(self, exc: RefusedValueError, config: RunnableConfig | None) -> StoreError:
        conf = (config or {}).get("configurable", {})
        thread, checkpoint = conf.get("thread_id"), conf.get("checkpoint_id")
        with self.lock:
            row = self.conn.execute(_LOCATE_SQL, (exc.payload, exc.payload)).fetchone()
        if row is not None:
            thread, checkpoint = row
        return _refusal(self.location, thread, checkpoint, exc)

    def get_tuple(self, config: RunnableConfig) -> CheckpointTuple | None:
        try:
            return super().get_tuple(config)
        except RefusedValueError as exc:
            raise self._located(exc, config) from None

    def list(
        self,
        config: RunnableConfig | None,
        *,
        filter: dict[str, Any] | None = None,
        before: RunnableConfig | None = None,
        limit: int | None = None,
    ) -> Iterator[CheckpointTuple]:
        try:
            yield from super().list(config, filter=filter, before=before, limit=limit)
        except RefusedValueError as exc:
            raise self._located(exc, config) from None


# ---- thread leases ------------------------------------------------------------------------------


def _boot_id() -> str:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return ""


def _process_identity(pid: int) -> str:
    """``<boot id>:<start time>`` of a live process (Linux), ``""`` when unknown or not running."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return ""
    fields = stat[stat.rfind(")") + 2 :].split()
    return f"{_boot_id()}:{fields[19]}" if len(fields) > 19 else ""


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@dataclass(frozen=True)
class LeaseHolder:
    """Who runs a thread: a process (pid, its identity) on a host, and when it last said so."""

    token: str
    pid: int
    host: str
    process: str
    acquired_unix_s: float
    heartbeat_unix_s: float

    @staticmethod
    def mine() -> LeaseHolder:
        now = time.time()
        pid = os.getpid()
        return LeaseHolder(uuid.uuid4().hex, pid, socket.gethostname(), _process_identity(pid), now, now)

    def is_stale(self, now: float) -> bool:
        """Whether the holder is gone: on this host, its process (pid and start time) no longer
        runs; from another host, its heartbeat is older than :data:`LEASE_EXPIRY_S`."""
        if self.host == socket.gethostname():
            if self.process and _process_identity(self.pid) != self.process:
                return True
            if not self.process and not _pid_alive(self.pid):
                return True
            if self.process:
                return False
        return now - self.heartbeat_unix_s > LEASE_EXPIRY_S

    def describe(self, now: float) -> str:
        since = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(self.acquired_unix_s))
        beat = now - self.heartbeat_unix_s
        return f"pid {self.pid} on host {self.host} (since {since}, heartbeat {beat:.0f} s ago)"

    def row(self) -> tuple[str, int, str, str, float, float]:
        return (self.token, self.pid, self.host, self.process, self.acquired_unix_s, self.heartbeat_unix_s)


class _Heartbeat:
    """Renews a held lease every :data:`LEASE_HEARTBEAT_S` until stopped."""

    def __init__(self, store: CheckpointStoreBase, thread: str, token: str) -> None:
        self._stop = threading.Event()
        self._worker = threading.Thread(
            target=self._run, args=(store, thread, token), name=f"lease-{thread}", daemon=True
        )
        self._worker.start()

    def _run(self, store: CheckpointStoreBase, thread: str, token: str) -> None:
        while not self._stop.wait(LEASE_HEARTBEAT_S):
            try:
                store._lease_renew(thread, token, time.time())
            except Exception:  # a failing store shows up in the run itself; the lease just ages
                continue

    def stop(self) -> None:
        self._stop.set()
        self._worker.join()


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


def _word_diff(data: bytes, base: bytes) -> bytes:
    """The :data:`CODEC_DIFF_ZSTD` body (before zstd) of ``data`` against ``base``."""
    new, old = np.frombuffer(data, "<u4"), np.frombuffer(base, "<u4")
    changed = new != old
    at = np.flatnonzero(changed)  # integer indexing: numpy's boolean indexing is ~30x slower here
    diff = (new[at] - old[at]).astype("<u4", copy=False)
    planes: bytes = diff.view(np.uint8).reshape(-1, 4).T.tobytes()
    return np.packbits(changed).tobytes() + planes


def _apply_word_diff(acc: np.ndarray, body: bytes, digest: str, where: str) -> None:
    """Adds a :data:`CODEC_DIFF_ZSTD` body to ``acc`` (the base's bytes, modified in place)."""
    words = acc.view("<u4")
    mask_len = (len(words) + 7) // 8
    if len(body) < mask_len:
        raise StoreError(f"blob {digest} in {where} is corrupt: its delta does not fit its base")
    bits = np.unpackbits(np.frombuffer(body, np.uint8, mask_len)).view(bool)  # flatnonzero is fast on bool
    at = np.flatnonzero(bits[: len(words)])
    n = len(at)
    if len(body) != mask_len + 4 * n:
        raise StoreError(f"blob {digest} in {where} is corrupt: its delta does not fit its base")
    planes = np.frombuffer(body, np.uint8, 4 * n, mask_len).reshape(4, n)
    words[at] += np.ascontiguousarray(planes.T).view("<u4").ravel()


#: a base shorter than this is no dictionary worth the name (zstd wants 8 bytes at least)
_MIN_DICT_BYTES = 64


def _raw_dict(base: bytes) -> zstandard.ZstdCompressionDict:
    return zstandard.ZstdCompressionDict(base, dict_type=zstandard.DICT_TYPE_RAWCONTENT)


def encode_blob(data: bytes, base: tuple[str, bytes] | None = None) -> tuple[int, bytes]:
    """``(codec, payload)``: a delta against ``base = (hash, bytes)`` when one is given (word
    differences for a base of the same length, a multiple of 4; else zstd with the base as its
    dictionary), else zstd for blobs it shrinks, else the raw bytes."""
    if base is not None and len(base[1]) >= _MIN_DICT_BYTES:
        head = bytes.fromhex(base[0])
        if len(base[1]) == len(data) and len(data) % 4 == 0:
            return CODEC_DIFF_ZSTD, head + zstandard.compress(_word_diff(data, base[1]), DIFF_ZSTD_LEVEL)
        packer = zstandard.ZstdCompressor(level=DIFF_ZSTD_LEVEL, dict_data=_raw_dict(base[1]))
        return CODEC_ZSTD_DICT, head + packer.compress(data)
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


def _undict(digest: str, payload: bytes, base: bytes, size: int, where: str) -> bytes:
    try:
        out = zstandard.ZstdDecompressor(dict_data=_raw_dict(base)).decompress(payload, max_output_size=size)
    except zstandard.ZstdError as exc:
        raise StoreError(f"blob {digest} in {where} is corrupt: {exc}") from exc
    if len(out) != size:
        raise StoreError(f"blob {digest} in {where} is corrupt: it does not match its size")
    return out


def _check(digest: str, size: int, data: bytes, where: str) -> None:
    if len(data) != size or blob_hash(data) != digest:
        raise StoreError(f"blob {digest} in {where} is corrupt: it does not match its hash")


#: ``(size, codec, payload)`` of a stored blob, or None
BlobRow = tuple[int, int, bytes]


def read_blob(digest: str, read_row: Callable[[str], BlobRow | None], where: str) -> bytes:
    """The raw bytes of a blob, following its chain of deltas down to a whole blob: that one is
    checked against its hash, the deltas' XORs are applied to it in one buffer, and the result is
    checked against ``digest`` (a corrupt link anywhere fails that check)."""
    deltas: list[tuple[str, int, int, bytes]] = []
    cur = digest
    while True:
        row = read_row(cur)
        if row is None:
            via = "" if cur == digest else f" (the base of a delta of blob {digest})"
            raise StoreError(f"blob {cur}{via} is missing from {where}")
        size, codec, payload = row
        if codec not in _DELTA_CODECS:
            break
        if len(deltas) >= MAX_DELTA_DEPTH:
            raise StoreError(f"blob {digest} in {where}: delta chain longer than {MAX_DELTA_DEPTH}")
        deltas.append((cur, size, codec, payload))
        cur = payload[:_DIGEST_BYTES].hex()
    data = decode_blob(cur, size, codec, payload, where)
    if not deltas:
        return data
    acc = np.frombuffer(data, np.uint8).copy()
    for d, dsize, dcodec, dpayload in reversed(deltas):
        if dcodec == CODEC_ZSTD_DICT:
            acc = np.frombuffer(
                _undict(d, dpayload[_DIGEST_BYTES:], acc.tobytes(), dsize, where), np.uint8
            ).copy()
            continue
        if dsize != len(acc) or (dcodec == CODEC_DIFF_ZSTD and dsize % 4):
            raise StoreError(f"blob {d} in {where} is corrupt: its base has another length")
        if dcodec == CODEC_DIFF_ZSTD:
            # a body is the mask (one bit per word) and at most one u32 per word
            body = _unzstd(d, dpayload[_DIGEST_BYTES:], (dsize // 4 + 7) // 8 + dsize, where)
            _apply_word_diff(acc, body, d, where)
        else:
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

    @abstractmethod
    def _lease_take(self, thread: str, me: LeaseHolder) -> LeaseHolder | None:
        """Atomically: takes the lease when it is free or stale (returns None), else returns its holder."""

    @abstractmethod
    def _lease_renew(self, thread: str, token: str, now: float) -> None: ...

    @abstractmethod
    def _lease_release(self, thread: str, token: str) -> None: ...

    # ---- leases ---------------------------------------------------------------------------------
    @contextmanager
    def lease(self, thread: str) -> Iterator[None]:
        """Holds the thread's lease while the block runs (see the module doc); raises
        :class:`ThreadBusyError` naming the holder when another live process has it."""
        me = LeaseHolder.mine()
        holder = self._lease_take(thread, me)
        if holder is not None:
            raise ThreadBusyError(
                f"thread {thread!r} in {self.location} is being run by {holder.describe(time.time())}; "
                "wait for it to finish or stop that process"
            )
        beat = _Heartbeat(self, thread, me.token)
        try:
            yield
        finally:
            beat.stop()
            # a store that failed keeps a lease that a later run sees as stale
            with suppress(StoreError):
                self._lease_release(thread, me.token)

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

    def __enter__(self) -> Self:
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
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{self.path} is not a usable checkpoint database: {exc}") from exc
        self.saver = _StrictSqliteSaver(self.conn, self.location)  # touches nothing until setup()
        # the saver's lock guards the shared connection for our blob writes too
        self.lock = self.saver.lock
        try:
            # check first (reads only), touch after: a refused file is left exactly as it was
            status = self.conn.execute("PRAGMA quick_check").fetchone()
            if status is None or status[0] != "ok":
                raise StoreError(f"{self.path} failed SQLite's integrity check: {status}")
            self._check_foreign_tables()
            self.conn.execute("PRAGMA journal_mode=WAL")
            self.conn.execute("PRAGMA synchronous=NORMAL")
            self.conn.executescript(_BLOB_SCHEMA)
            self.conn.execute(
                "INSERT OR IGNORE INTO lgvln_meta(key, value) VALUES ('schema_version', ?)", (SCHEMA_VERSION,)
            )
            self._check_schema_version()
            self.saver.setup()
        except sqlite3.DatabaseError as exc:
            self.conn.close()
            raise StoreError(f"{self.path} is not a usable checkpoint database: {exc}") from exc
        except StoreError:
            self.conn.close()
            raise

    def _check_foreign_tables(self) -> None:
        """An empty database, or one of ours: every table is ours and ``lgvln_meta`` exists (a
        database of another app that happens to have a ``checkpoints`` table is not ours)."""
        rows = self.conn.execute("SELECT name FROM sqlite_master WHERE type='table'").fetchall()
        tables = {r[0] for r in rows} - {"sqlite_sequence"}
        foreign = tables - _OUR_TABLES
        if foreign:
            raise StoreError(
                f"{self.path} holds tables that are not LG-VLN checkpoints ({', '.join(sorted(foreign))}); "
                "use another --db file"
            )
        if tables and "lgvln_meta" not in tables:
            raise StoreError(
                f"{self.path} has tables ({', '.join(sorted(tables))}) but no LG-VLN store metadata: "
                "another program's database; use another --db file"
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

    def _lease_take(self, thread: str, me: LeaseHolder) -> LeaseHolder | None:
        try:
            with self.lock, self.transaction("BEGIN IMMEDIATE"):
                row = self.conn.execute(
                    "SELECT token, pid, host, process, acquired_unix_s, heartbeat_unix_s "
                    "FROM lgvln_leases WHERE thread = ?",
                    (thread,),
                ).fetchone()
                if row is not None:
                    holder = LeaseHolder(str(row[0]), int(row[1]), str(row[2]), str(row[3]), row[4], row[5])
                    if not holder.is_stale(time.time()):
                        return holder
                self.conn.execute(
                    "INSERT OR REPLACE INTO lgvln_leases(thread, token, pid, host, process, acquired_unix_s, "
                    "heartbeat_unix_s) VALUES (?, ?, ?, ?, ?, ?, ?)",
                    (thread, *me.row()),
                )
        except sqlite3.Error as exc:
            raise StoreError(
                f"taking the lease of thread {thread!r} in {self.location} failed: {exc}"
            ) from exc
        return None

    def _lease_renew(self, thread: str, token: str, now: float) -> None:
        with self.lock:
            self.conn.execute(
                "UPDATE lgvln_leases SET heartbeat_unix_s = ? WHERE thread = ? AND token = ?",
                (now, thread, token),
            )

    def _lease_release(self, thread: str, token: str) -> None:
        try:
            with self.lock:
                self.conn.execute("DELETE FROM lgvln_leases WHERE thread = ? AND token = ?", (thread, token))
        except sqlite3.Error as exc:
            raise StoreError(f"releasing the lease of thread {thread!r} failed: {exc}") from exc

    @contextmanager
    def transaction(self, begin: str = "BEGIN") -> Iterator[None]:
        self.conn.execute(begin)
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
        location = self.location

        class _StrictPostgresSaver(PostgresSaver):
            """``PostgresSaver`` whose refused values name their thread and checkpoint."""

            def _load_checkpoint_tuple(self, value: Any) -> CheckpointTuple:
                try:
                    return super()._load_checkpoint_tuple(value)
                except RefusedValueError as exc:
                    raise _refusal(location, value["thread_id"], value["checkpoint_id"], exc) from None

        try:
            saver = _StrictPostgresSaver(self.conn, serde=StrictSerializer())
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

    def _lease_take(self, thread: str, me: LeaseHolder) -> LeaseHolder | None:
        cols = "token, pid, host, process, acquired_unix_s, heartbeat_unix_s"
        with self.lock, self._errors(), self.conn.transaction():
            taken = self.conn.execute(
                f"INSERT INTO lgvln_leases(thread, {cols}) VALUES (%s, %s, %s, %s, %s, %s, %s) "
                "ON CONFLICT (thread) DO NOTHING RETURNING token",
                (thread, *me.row()),
            ).fetchone()
            if taken is not None:
                return None
            row = self.conn.execute(
                f"SELECT {cols} FROM lgvln_leases WHERE thread = %s FOR UPDATE", (thread,)
            ).fetchone()
            if row is not None:
                holder = LeaseHolder(
                    str(row["token"]),
                    int(row["pid"]),
                    str(row["host"]),
                    str(row["process"]),
                    float(row["acquired_unix_s"]),
                    float(row["heartbeat_unix_s"]),
                )
                if not holder.is_stale(time.time()):
                    return holder
            # the holder is gone (or released the row meanwhile): the lease is ours
            self.conn.execute(
                f"INSERT INTO lgvln_leases(thread, {cols}) VALUES (%s, %s, %s, %s, %s, %s, %s) "
                "ON CONFLICT (thread) DO UPDATE SET token = EXCLUDED.token, pid = EXCLUDED.pid, "
                "host = EXCLUDED.host, process = EXCLUDED.process, "
                "acquired_unix_s = EXCLUDED.acquired_unix_s, heartbeat_unix_s = EXCLUDED.heartbeat_unix_s",
                (thread, *me.row()),
            )
        return None

    def _lease_renew(self, thread: str, token: str, now: float) -> None:
        with self.lock, self._errors():
            self.conn.execute(
                "UPDATE lgvln_leases SET heartbeat_unix_s = %s WHERE thread = %s AND token = %s",
                (now, thread, token),
            )

    def _lease_release(self, thread: str, token: str) -> None:
        with self.lock, self._errors():
            self.conn.execute("DELETE FROM lgvln_leases WHERE thread = %s AND token = %s", (thread, token))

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


def checkpoint_serde() -> JsonPlusSerializer:
    """The serializer of every saver of ours: :class:`StrictSerializer` (no pickle, no msgpack
    extension, nothing imported or called while reading; large payloads zstd-compressed)."""
    return StrictSerializer()


@asynccontextmanager
async def async_saver(url_or_path: str) -> AsyncIterator[BaseCheckpointSaver[Any]]:
    """LangGraph's async saver on the database of :func:`open_store` (``AsyncSqliteSaver`` on the
    SQLite file, ``AsyncPostgresSaver`` on a server URL), for ``astream`` / ``ainvoke``; the blobs
    stay in the sync store (nodes are sync functions LangGraph runs in its thread pool)."""
    # the checks of the sync store first (a foreign file is refused untouched), and our schema
    open_store(url_or_path).close()
    if is_server_url(url_or_path):
        try:
            from langgraph.checkpoint.postgres.aio import AsyncPostgresSaver
        except ImportError as exc:
            raise StoreError("an async PostgreSQL saver needs the postgres extra") from exc
        location = _redact(url_or_path)

        class _StrictAsyncPostgresSaver(AsyncPostgresSaver):
            async def _load_checkpoint_tuple(self, value: Any) -> CheckpointTuple:
                try:
                    return await super()._load_checkpoint_tuple(value)
                except RefusedValueError as exc:
                    raise _refusal(location, value["thread_id"], value["checkpoint_id"], exc) from None

        async with _StrictAsyncPostgresSaver.from_conn_string(url_or_path, serde=checkpoint_serde()) as pg:
            await pg.setup()
            yield pg
        return
    import aiosqlite
    from langgraph.checkpoint.sqlite.aio import AsyncSqliteSaver

    class _StrictAsyncSqliteSaver(AsyncSqliteSaver):
        """``AsyncSqliteSaver`` whose refused values name their thread and checkpoint."""

        async def _located(self, exc: RefusedValueError, config: RunnableConfig | None) -> StoreError:
            conf = (config or {}).get("configurable", {})
            thread, checkpoint = conf.get("thread_id"), conf.get("checkpoint_id")
            async with self.lock, self.conn.execute(_LOCATE_SQL, (exc.payload, exc.payload)) as cur:
                row = await cur.fetchone()
            if row is not None:
                thread, checkpoint = row
            return _refusal(url_or_path, thread, checkpoint, exc)

        async def aget_tuple(self, config: RunnableConfig) -> CheckpointTuple | None:
            try:
                return await super().aget_tuple(config)
            except RefusedValueError as exc:
                raise await self._located(exc, config) from None

        async def alist(
            self,
            config: RunnableConfig | None,
            *,
            filter: dict[str, Any] | None = None,
            before: RunnableConfig | None = None,
            limit: int | None = None,
        ) -> AsyncIterator[CheckpointTuple]:
            try:
                async for item in super().alist(config, filter=filter, before=before, limit=limit):
                    yield item
            except RefusedValueError as exc:
                raise await self._located(exc, config) from None

    async with aiosqlite.connect(url_or_path) as conn:
        saver = _StrictAsyncSqliteSaver(conn, serde=checkpoint_serde())
        await saver.setup()
        yield saver
