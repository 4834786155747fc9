"""The checkpoint database: content-addressed blobs beside LangGraph checkpoints, and bad files."""

from __future__ import annotations

import sqlite3
from pathlib import Path
from types import SimpleNamespace
from typing import Any, TypedDict

import numpy as np
import pytest
import zstandard
from langchain_core.runnables import RunnableConfig

from graph.context import RunCaches
from graph.store import CheckpointStore, StoreError, blob_hash, json_bytes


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


def test_codecs_small_raw_large_zstd(tmp_path: Path) -> None:
    from graph.store import CODEC_RAW, CODEC_ZSTD, COMPRESS_MIN_BYTES

    with CheckpointStore(tmp_path / "c.db") as store:
        small = store.put_blob(b"s" * (COMPRESS_MIN_BYTES - 1))
        large = store.put_blob(b"tile" * 4000)
        noise = store.put_blob(np.random.default_rng(0).bytes(4096))  # incompressible: kept raw
        codec = dict(store.conn.execute("SELECT hash, codec FROM lgvln_blobs").fetchall())
        assert codec[small] == CODEC_RAW and codec[large] == CODEC_ZSTD and codec[noise] == CODEC_RAW
        stored = store.conn.execute(
            "SELECT LENGTH(data) FROM lgvln_blobs WHERE hash = ?", (large,)
        ).fetchone()
        assert stored[0] < 16000 // 10
        assert store.get_blob(large) == b"tile" * 4000
        store.conn.execute("UPDATE lgvln_blobs SET codec = 7 WHERE hash = ?", (small,))
        with pytest.raises(StoreError, match="unknown codec"):
            store.get_blob(small)


def test_older_schema_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "old.db"
    with CheckpointStore(path) as store:
        store.set_meta("schema_version", "1")
    with pytest.raises(StoreError, match="store schema 1"):
        CheckpointStore(path)


def test_open_store_picks_the_backend(tmp_path: Path) -> None:
    from graph.store import CheckpointStoreBase, is_server_url, open_store

    with open_store(str(tmp_path / "x.db")) as store:
        assert isinstance(store, CheckpointStore) and isinstance(store, CheckpointStoreBase)
        assert store.location == str(tmp_path / "x.db")
    assert is_server_url("postgresql://u@h/db") and is_server_url("postgres://h/db")
    assert not is_server_url(str(tmp_path / "postgresql.db"))


def test_commit_map_writes_changed_tiles_and_the_manifest_once(tmp_path: Path) -> None:
    import rust_tools
    from graph.config import AgentConfig
    from graph.mapstore import commit_map, new_map, restore_map

    with CheckpointStore(tmp_path / "m.db") as store:
        # a context holder with the three things commit_map uses (store, caches, world map)
        ctx = SimpleNamespace(
            store=store, caches=RunCaches(), world_map=new_map(AgentConfig()), config=AgentConfig()
        )
        rng = np.random.default_rng(1)
        pts = rng.uniform(-4, 4, (3000, 3)).astype(np.float32)
        pts[:, 1] = 0.0
        ctx.world_map.integrate(pts, np.ones(3000, np.float32), 0.0)
        first = commit_map(ctx)  # type: ignore[arg-type]
        n_tiles = ctx.world_map.tile_count
        assert store.conn.execute("SELECT COUNT(*) FROM lgvln_blobs").fetchone()[0] == n_tiles + 1
        assert commit_map(ctx) == first  # type: ignore[arg-type]  # unchanged: same manifest, nothing new
        assert store.conn.execute("SELECT COUNT(*) FROM lgvln_blobs").fetchone()[0] == n_tiles + 1
        ctx.world_map.integrate(np.array([[0.01, 0.0, 0.01]], np.float32), np.ones(1, np.float32), 0.0)
        second = commit_map(ctx)  # type: ignore[arg-type]
        assert second is not None and second != first
        assert store.conn.execute("SELECT COUNT(*) FROM lgvln_blobs").fetchone()[0] == n_tiles + 3
        tiles = store.get_json(second)["tiles"]
        assert len(tiles) == n_tiles and all(store.has_blob(h) for h in tiles.values())
        # restoring the manifest gives the same map, bit for bit
        want = [t[1] for t in ctx.world_map.snapshot_all()]
        restore_map(ctx, store, first)  # type: ignore[arg-type]
        assert [t[1] for t in ctx.world_map.snapshot_all()] != want
        restore_map(ctx, store, second)  # type: ignore[arg-type]
        assert [t[1] for t in ctx.world_map.snapshot_all()] == want
        # a manifest naming a tampered tile is refused
        h = next(iter(tiles.values()))
        store.conn.execute("UPDATE lgvln_blobs SET data = ?, codec = 0 WHERE hash = ?", (b"x" * 10, h))
        with pytest.raises(StoreError):
            restore_map(ctx, store, second)  # type: ignore[arg-type]
        assert isinstance(ctx.world_map, rust_tools.GlobalMap)


def test_a_failed_blob_write_is_a_store_error(tmp_path: Path) -> None:
    store = CheckpointStore(tmp_path / "f.db")
    store.conn.close()  # every write now fails
    with pytest.raises(StoreError):
        store.put_blobs([(blob_hash(b"x" * 600), b"x" * 600)])
    store.close()


def test_delta_blobs_round_trip_and_refuse_bad_bases(tmp_path: Path) -> None:
    from graph.store import CODEC_DIFF_ZSTD, MAX_DELTA_DEPTH

    rng = np.random.default_rng(3)
    base = rng.integers(0, 256, 20_000, dtype=np.uint8).tobytes()
    new = bytearray(base)
    new[100:140] = bytes(40)  # a small change of an incompressible blob
    with CheckpointStore(tmp_path / "d.db") as store:
        hb = store.put_blob(base)
        hn = blob_hash(bytes(new))
        store.put_blobs([(hn, bytes(new))], {hn: (hb, base)})
        codec, stored = store.conn.execute(
            "SELECT codec, LENGTH(data) FROM lgvln_blobs WHERE hash = ?", (hn,)
        ).fetchone()
        assert codec == CODEC_DIFF_ZSTD and stored < 200  # the base is 20 000 bytes
        assert store.get_blob(hn) == bytes(new)
        # a tampered base fails the delta's own hash check too
        store.conn.execute("UPDATE lgvln_blobs SET data = ?, codec = 0 WHERE hash = ?", (bytes(20_000), hb))
        with pytest.raises(StoreError, match="corrupt"):
            store.get_blob(hn)
        store.conn.execute("DELETE FROM lgvln_blobs WHERE hash = ?", (hb,))
        with pytest.raises(StoreError, match="missing"):
            store.get_blob(hn)
        # a delta that names itself as its base (a corrupt store) ends at the depth guard
        payload = bytes.fromhex(hn) + zstandard.compress(bytes(20_000))
        store.conn.execute("UPDATE lgvln_blobs SET data = ? WHERE hash = ?", (payload, hn))
        with pytest.raises(StoreError, match="delta chain"):
            store.get_blob(hn)
        assert MAX_DELTA_DEPTH < 1000  # below Python's recursion limit


def test_word_and_xor_deltas_chain_exactly_and_refuse_a_body_that_does_not_fit(tmp_path: Path) -> None:
    """Word-difference deltas (lengths that are a multiple of 4) and XOR deltas (other lengths, and
    rows written before word deltas existed) read back bit for bit along one chain; wrapping
    differences (a word going down, or across 2**32) come back too."""
    import zstandard

    from graph.store import CODEC_DIFF_ZSTD, CODEC_XOR_ZSTD, ZSTD_LEVEL, encode_blob

    rng = np.random.default_rng(11)
    versions = [rng.integers(0, 2**32, 5_000, dtype=np.uint32)]
    for _ in range(5):
        v = versions[-1].copy()
        cells = rng.choice(v.size, 300, replace=False)
        v[cells] += rng.integers(-(2**31), 2**31, 300).astype(np.int64).astype(np.uint32)
        versions.append(v)
    blobs = [v.astype("<u4").tobytes() for v in versions]
    digests = [blob_hash(b) for b in blobs]
    with CheckpointStore(tmp_path / "w.db") as store:
        store.put_blob(blobs[0])
        for i in range(1, len(blobs)):
            store.put_blobs([(digests[i], blobs[i])], {digests[i]: (digests[i - 1], blobs[i - 1])})
        # one link written the old way: XOR of the bytes
        old = bytes.fromhex(digests[2]) + zstandard.compress(
            np.bitwise_xor(versions[3], versions[2]).astype("<u4").tobytes(), ZSTD_LEVEL
        )
        store.conn.execute(
            "UPDATE lgvln_blobs SET codec = ?, data = ? WHERE hash = ?", (CODEC_XOR_ZSTD, old, digests[3])
        )
        sql = "SELECT codec FROM lgvln_blobs WHERE hash = ?"
        codecs = [store.conn.execute(sql, (d,)).fetchone()[0] for d in digests[1:]]
        diff, xor = CODEC_DIFF_ZSTD, CODEC_XOR_ZSTD
        assert codecs == [diff, diff, xor, diff, diff]
        for d, b in zip(digests, blobs, strict=True):
            assert store.get_blob(d) == b
        # a body whose mask names more words than it carries is corrupt, not a wrong blob
        bad = bytes.fromhex(digests[4]) + zstandard.compress(b"\xff" * 700)
        store.conn.execute("UPDATE lgvln_blobs SET data = ? WHERE hash = ?", (bad, digests[5]))
        with pytest.raises(StoreError, match="corrupt"):
            store.get_blob(digests[5])
    # other lengths (the manifest, which grows with the map): zstd with the base as dictionary
    from graph.store import CODEC_ZSTD_DICT

    doc = json_bytes({"tiles": {f"{i},0": blob_hash(bytes([i])) for i in range(40)}, "version": 2})
    grown = json_bytes({"tiles": {f"{i},0": blob_hash(bytes([i])) for i in range(41)}, "version": 2})
    codec, payload = encode_blob(grown, (blob_hash(doc), doc))
    assert codec == CODEC_ZSTD_DICT and len(payload) < 200 < len(grown) // 10
    with CheckpointStore(tmp_path / "m.db") as store:
        store.put_blob(doc)
        store.put_blobs([(blob_hash(grown), grown)], {blob_hash(grown): (blob_hash(doc), doc)})
        assert store.get_blob(blob_hash(grown)) == grown
        store.conn.execute("UPDATE lgvln_blobs SET data = ? WHERE hash = ?", (payload[:-5], blob_hash(grown)))
        with pytest.raises(StoreError, match="corrupt"):
            store.get_blob(blob_hash(grown))


def test_committed_maps_are_deltas_and_restore_exactly_at_every_step(tmp_path: Path) -> None:
    from graph.config import AgentConfig
    from graph.mapstore import DELTA_CHAIN, commit_map, new_map, restore_map
    from graph.store import CODEC_DIFF_ZSTD, CODEC_XOR_ZSTD

    rng = np.random.default_rng(5)
    with CheckpointStore(tmp_path / "m.db") as store:
        ctx = SimpleNamespace(
            store=store, caches=RunCaches(), world_map=new_map(AgentConfig()), config=AgentConfig()
        )
        steps: list[tuple[str, list[str]]] = []
        for i in range(DELTA_CHAIN + 6):  # past one chain, so a tile is stored whole again
            pts = rng.uniform(-1.5, 1.5, (400, 3)).astype(np.float32)
            pts[:, 1] = 0.0 if i % 3 else 0.6  # floor, and now and then an obstacle band
            ctx.world_map.integrate(pts, np.ones(400, np.float32), 0.0)
            digest = commit_map(ctx)  # type: ignore[arg-type]
            assert digest is not None
            steps.append((digest, [t[1] for t in ctx.world_map.snapshot_all()]))
        tiles = store.get_json(steps[-1][0])["tiles"]
        marks = ",".join("?" * len(tiles))
        rows = store.conn.execute(
            f"SELECT codec, size, LENGTH(data) FROM lgvln_blobs WHERE hash IN ({marks})", list(tiles.values())
        ).fetchall()
        assert rows and all(size > 100_000 for _, size, _ in rows)
        counts = dict(
            store.conn.execute("SELECT codec, COUNT(*) FROM lgvln_blobs WHERE size > 100000 GROUP BY codec")
        )
        n_tiles = len(tiles)
        # the first version and every (DELTA_CHAIN + 1)-th one whole, all others deltas
        assert counts[CODEC_DIFF_ZSTD] == n_tiles * (len(steps) - 2)
        for digest, want in steps:  # every step's map comes back bit for bit
            restore_map(ctx, store, digest)  # type: ignore[arg-type]
            assert [t[1] for t in ctx.world_map.snapshot_all()] == want
        # after a restore the next version of each tile is stored whole (its chain is not known)
        restore_map(ctx, store, steps[3][0])  # type: ignore[arg-type]
        ctx.world_map.integrate(np.array([[0.2, 0.0, 0.2]], np.float32), np.ones(1, np.float32), 0.0)
        fork = commit_map(ctx)  # type: ignore[arg-type]
        assert fork is not None
        changed = [h for h in store.get_json(fork)["tiles"].values() if h not in steps[3][1]]
        assert changed and all(
            store.conn.execute("SELECT codec FROM lgvln_blobs WHERE hash = ?", (h,)).fetchone()[0]
            not in (CODEC_XOR_ZSTD, CODEC_DIFF_ZSTD)
            for h in changed
        )
        want = [t[1] for t in ctx.world_map.snapshot_all()]
        restore_map(ctx, store, fork)  # type: ignore[arg-type]
        assert [t[1] for t in ctx.world_map.snapshot_all()] == want


def test_checkpoint_payloads_are_compressed_and_old_ones_still_read() -> None:
    from graph.store import checkpoint_serde

    serde = checkpoint_serde()
    state = {"pose_history": [[0.1 * i, 0.0, 0.2 * i] for i in range(200)], "step": 7}
    tag, data = serde.dumps_typed(state)
    from langgraph.checkpoint.serde.jsonplus import JsonPlusSerializer

    plain_tag, plain = JsonPlusSerializer(pickle_fallback=False).dumps_typed(state)
    assert (tag, plain_tag) == ("msgpack+zstd", "msgpack") and len(data) < len(plain) / 2
    assert serde.loads_typed((tag, data)) == state
    assert serde.loads_typed((plain_tag, plain)) == state  # stores written before read as they are
    assert serde.dumps_typed({"step": 7})[0] == "msgpack"  # small payloads stay plain
    with pytest.raises(StoreError, match="corrupt"):
        serde.loads_typed(("msgpack+zstd", b"not zstd"))
    import zstandard

    from graph.store import MAX_CHECKPOINT_BYTES

    bomb = zstandard.compress(b"\0" * (MAX_CHECKPOINT_BYTES + 1))  # a few KB claiming 64 MiB + 1
    with pytest.raises(StoreError, match="excessive size"):
        serde.loads_typed(("msgpack+zstd", bomb))


def test_store_bench_episode_forks_exactly_from_delta_tiles() -> None:
    """A short real episode: its tiles are stored as deltas, the store is smaller than the same
    store with whole tiles, and a fork from the middle repeats the episode's actions."""
    from evals.benchmarks.store_bench import run_store_bench

    out = run_store_bench(max_actions=10)
    assert out["ours_delta_blobs"] > 0 and out["ref_delta_blobs"] == 0
    assert out["ours_blob_bytes"] < out["ref_blob_bytes"]
    assert out["ratio"] > 1.0
    assert out["fork_same_actions"] == 1.0 and out["fork_same_outcome"] == 1.0


def test_a_value_the_store_would_not_read_back_is_refused_when_written(tmp_path: Path) -> None:
    """A node that puts a numpy array into the state fails at that step, naming the array, instead
    of writing a checkpoint that every later resume refuses; what was checkpointed before reads."""
    from langgraph.graph import END, START, StateGraph

    from graph.store import UnstorableValueError, checkpoint_serde

    with pytest.raises(UnstorableValueError, match="numpy"):
        checkpoint_serde().dumps_typed({"depth_m": np.zeros((2, 2), np.float32)})

    class State(TypedDict):
        step: int
        pose: Any

    graph = StateGraph(State)
    graph.add_node("fine", lambda s: {"step": s["step"] + 1, "pose": [0.0, 1.0]})
    graph.add_node("array", lambda s: {"step": s["step"] + 1, "pose": np.zeros(3)})
    graph.add_edge(START, "fine")
    graph.add_edge("fine", "array")
    graph.add_edge("array", END)
    thread: RunnableConfig = {"configurable": {"thread_id": "t"}}
    with CheckpointStore(tmp_path / "s.db") as store:
        app = graph.compile(checkpointer=store.saver)
        with pytest.raises(UnstorableValueError, match=r"numpy\.ndarray|numpy"):
            app.invoke({"step": 0, "pose": None}, thread)
        assert app.get_state(thread).values == {"step": 1, "pose": [0.0, 1.0]}
