"""Reading the checkpoint rows of a SQLite checkpoint store directly (the resume and untrusted-store
tests cut and edit them)."""

from __future__ import annotations

import sqlite3
from pathlib import Path


def checkpoint_ids(db: Path, thread: str) -> list[str]:
    """The ids of ``thread``'s top-level checkpoints in ``db``, oldest first."""
    with sqlite3.connect(db) as conn:
        rows = conn.execute(
            "SELECT checkpoint_id FROM checkpoints WHERE thread_id = ? AND checkpoint_ns = '' "
            "ORDER BY checkpoint_id",
            (thread,),
        ).fetchall()
    return [str(r[0]) for r in rows]
