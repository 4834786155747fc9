"""The real R2R-CE episode file the dataset tests start from, and writing edited copies of it."""

from __future__ import annotations

import gzip
import json
from pathlib import Path
from typing import Any

REAL = Path(__file__).parent / "data" / "r2r_ce_val_seen_3.json.gz"


def raw_episodes() -> dict[str, Any]:
    """The real file's JSON document."""
    doc: dict[str, Any] = json.loads(gzip.decompress(REAL.read_bytes()))
    return doc


def write_gz(path: Path, doc: Any) -> Path:
    """``doc`` as a gzipped JSON file at ``path``."""
    path.write_bytes(gzip.compress(json.dumps(doc).encode()))
    return path
