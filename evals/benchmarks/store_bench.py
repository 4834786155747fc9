"""``lgvln bench store``: what one episode costs the checkpoint store, and a fork from its middle.

One real episode (generated house, oracle profile by default) runs with the SQLite store. Ours is
that store as written: map tiles and manifests as deltas against their previous version
(``graph.mapstore``). The reference beside it, in the same process, is the same store with every
delta rewritten as its whole blob (zstd, what the store wrote before deltas), so both hold exactly
the same checkpoints and blob contents; both copies are vacuumed before they are measured.

From the middle of the episode: the map restore (manifest -> Rust map) timed on both stores, and a
fork (``EpisodeRunner.fork`` with no edits) run to the end, whose actions must equal the
uninterrupted run's (``fork_same_actions``).
"""

from __future__ import annotations

import shutil
import sqlite3
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from evals.agent import RunSpec, build_runner
from evals.commands.run import _summary
from graph.mapstore import load_map
from graph.runner import thread_config
from graph.store import CODEC_DIFF_ZSTD, CODEC_XOR_ZSTD, CODEC_ZSTD_DICT, CheckpointStore, encode_blob

THREAD = "bench"
#: the codecs of a blob stored as a delta against another
_DELTAS = f"({CODEC_XOR_ZSTD}, {CODEC_DIFF_ZSTD}, {CODEC_ZSTD_DICT})"


def _table_bytes(db: Path) -> dict[str, float]:
    with sqlite3.connect(db) as conn:

        def one(sql: str) -> float:
            return float(conn.execute(sql).fetchone()[0] or 0)

        return {
            "checkpoint_bytes": one("SELECT SUM(LENGTH(checkpoint) + LENGTH(metadata)) FROM checkpoints"),
            "writes_bytes": one("SELECT SUM(LENGTH(value)) FROM writes"),
            "blob_bytes": one("SELECT SUM(LENGTH(data)) FROM lgvln_blobs"),
            "delta_blobs": one(f"SELECT COUNT(*) FROM lgvln_blobs WHERE codec IN {_DELTAS}"),
            "blobs": one("SELECT COUNT(*) FROM lgvln_blobs"),
        }


def _vacuumed_bytes(db: Path) -> int:
    with sqlite3.connect(db) as conn:
        conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        conn.execute("VACUUM")
        conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")  # in WAL mode VACUUM writes to the log
    return db.stat().st_size


def _whole_copy(store: CheckpointStore, src: Path, dst: Path) -> None:
    """``src`` with every delta blob stored whole (the reference store)."""
    shutil.copy(src, dst)
    rows = store.conn.execute(f"SELECT hash FROM lgvln_blobs WHERE codec IN {_DELTAS}").fetchall()
    with sqlite3.connect(dst) as conn:
        for (digest,) in rows:
            codec, payload = encode_blob(store.get_blob(str(digest)))
            conn.execute(
                "UPDATE lgvln_blobs SET codec = ?, data = ? WHERE hash = ?", (codec, payload, digest)
            )


def _restore_ms(runner: Any, db: Path, manifest: str, repeats: int) -> float:
    with CheckpointStore(db) as store:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            load_map(runner.ctx.config, store, manifest)
            times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def run_store_bench(max_actions: int = 150, episode_id: int = 1, profile: str = "oracle") -> dict[str, Any]:
    """Bytes per step and per episode (ours, reference, ratio), restore and fork from the middle."""
    with tempfile.TemporaryDirectory() as tmp:
        db, ref_db = Path(tmp) / "ours.db", Path(tmp) / "reference.db"
        spec = RunSpec(episode_id=episode_id, profile=profile, max_actions=max_actions)
        store = CheckpointStore(db)
        try:
            runner, ep = build_runner(spec, store)
            t0 = time.perf_counter()
            text, seed = ep.instruction.instruction_text, int(ep.episode_id)
            out = runner.start(THREAD, str(ep.episode_id), text, seed, {"spec": spec.to_json()})
            episode_s = time.perf_counter() - t0
            done = _summary(THREAD, dict(out))
            steps = max(1, int(done["steps"] or 0))
            store.conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
            written = db.stat().st_size
            rows = [r for r in runner.history(THREAD) if r.subgraph == "navigation"]
            mid = rows[len(rows) // 2]
            snap = runner.graph.get_state(thread_config(THREAD, mid.checkpoint_id))
            manifest = str(snap.values["map_manifest"])
            _whole_copy(store, db, ref_db)
            t0 = time.perf_counter()
            forked = _summary("fork", dict(runner.fork(THREAD, mid.checkpoint_id, {}, "fork")))
            fork_s = time.perf_counter() - t0
        finally:
            store.close()
        ref_tables = _table_bytes(ref_db)
        restore_ours = _restore_ms(runner, db, manifest, 5)
        restore_ref = _restore_ms(runner, ref_db, manifest, 5)
        # the fork's thread is not part of the episode: drop it before measuring the episode
        with sqlite3.connect(db) as conn:
            conn.execute("DELETE FROM checkpoints WHERE thread_id = 'fork'")
            conn.execute("DELETE FROM writes WHERE thread_id = 'fork'")
        ours_tables = _table_bytes(db)
        ours_bytes, ref_bytes = _vacuumed_bytes(db), _vacuumed_bytes(ref_db)
    return {
        "profile": profile,
        "steps": float(steps),
        "episode_s": episode_s,
        "db_bytes_as_written": float(written),
        "ours_bytes_per_episode": float(ours_bytes),
        "ref_bytes_per_episode": float(ref_bytes),
        "ratio": ref_bytes / ours_bytes,
        "ours_bytes_per_step": ours_bytes / steps,
        "ref_bytes_per_step": ref_bytes / steps,
        **{f"ours_{k}": v for k, v in ours_tables.items()},
        **{f"ref_{k}": v for k, v in ref_tables.items() if k in ("blob_bytes", "delta_blobs")},
        "fork_step": float(mid.step),
        "ours_restore_ms": restore_ours,
        "ref_restore_ms": restore_ref,
        "fork_s": fork_s,
        "fork_same_actions": float(forked["actions"] == done["actions"]),
        "fork_same_outcome": float(forked["outcome"] == done["outcome"]),
    }
