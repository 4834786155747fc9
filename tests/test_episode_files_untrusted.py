"""Episode files are untrusted input (issue 12): duplicate ids, ids beyond 64 bits, tilted start
rotations and decompression bombs are one-line ``EpisodeFormatError``s, and a fuzzed file (any
JSON, any bytes, any gzip) loads or fails with exactly that error, nothing else."""

from __future__ import annotations

import copy
import gzip
import json
import math
import tempfile
import time
import zlib
from datetime import timedelta
from pathlib import Path
from typing import Any

import pytest
from episode_files import raw_episodes, write_gz
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from evals.datasets import EpisodeFormatError, load_dataset
from evals.datasets.r2r_ce import MAX_INFLATED_BYTES


def test_duplicate_episode_ids_are_refused_naming_them(tmp_path: Path) -> None:
    doc = raw_episodes()
    doc["episodes"][2]["episode_id"] = doc["episodes"][0]["episode_id"]
    with pytest.raises(
        EpisodeFormatError, match=r"duplicate episode_id 1 \(1 ids appear more than once"
    ) as exc:
        load_dataset(write_gz(tmp_path / "dup.json.gz", doc))
    assert "\n" not in str(exc.value)


def test_ids_must_fit_64_bits(tmp_path: Path) -> None:
    doc = raw_episodes()
    doc["episodes"][1]["episode_id"] = 2**70
    with pytest.raises(EpisodeFormatError, match=r"episode 1: field 'episode_id'.*less than or equal to"):
        load_dataset(write_gz(tmp_path / "big.json.gz", doc))
    doc["episodes"][1]["episode_id"] = 2**63 - 1  # the largest id SQLite and msgpack store
    assert load_dataset(write_gz(tmp_path / "ok.json.gz", doc)).episodes[1].episode_id == 2**63 - 1


def test_start_rotation_must_be_yaw_only(tmp_path: Path) -> None:
    doc = raw_episodes()
    h = math.sqrt(0.5)
    doc["episodes"][0]["start_rotation"] = [h, 0.0, 0.0, h]  # roll 90 deg about x: was read as yaw pi
    with pytest.raises(
        EpisodeFormatError, match=r"episode 0: field 'start_rotation'.*about \+y only.*90 deg"
    ):
        load_dataset(write_gz(tmp_path / "roll.json.gz", doc))
    doc["episodes"][0]["start_rotation"] = [0.0, h, 0.0, h]  # yaw 90 deg
    assert load_dataset(write_gz(tmp_path / "yaw.json.gz", doc)).episodes[0].start_rotation[1] == h


def test_an_inflation_bomb_is_refused_at_the_cap(tmp_path: Path) -> None:
    """A gzip that inflates past the cap is refused after reading at most the cap (and fast), not
    after inflating all of it (the issue's 2 MB -> 2 GB file took 61 s and 4.2 GB)."""
    bomb = tmp_path / "bomb.json.gz"
    chunk = b" " * (16 << 20)
    with gzip.open(bomb, "wb", compresslevel=1) as fh:
        fh.write(b'{"episodes": [')
        for _ in range(MAX_INFLATED_BYTES // len(chunk) + 1):
            fh.write(chunk)
        fh.write(b"]}")
    assert bomb.stat().st_size < 2 << 20
    t0 = time.perf_counter()
    with pytest.raises(EpisodeFormatError, match=r"inflates to more than 256 MiB"):
        load_dataset(bomb)
    assert time.perf_counter() - t0 < 30.0


# ---- fuzzing -------------------------------------------------------------------------------------

JSON_LEAF = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=False, allow_infinity=False),
    st.sampled_from([1e308, -1e308, 5e-324, 2**63, -(2**63) - 1]),
    st.text(max_size=20),
)
JSON = st.recursive(
    JSON_LEAF,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)
#: every path of one episode record (dotted keys and list indices)
_EPISODE = raw_episodes()["episodes"][0]


def _paths(doc: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:3]):
            out += _paths(v, (*prefix, i))
    return out


EPISODE_PATHS = [p for p in _paths(_EPISODE) if p]


def _set(doc: Any, path: tuple[Any, ...], value: Any) -> None:
    for key in path[:-1]:
        doc = doc[key]
    doc[path[-1]] = value


FUZZ = settings(
    max_examples=150,
    deadline=timedelta(seconds=2),
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)


def _load(data: bytes, suffix: str) -> None:
    """Loads the bytes as an episode file: an ``EpisodeDataset`` whose invariants hold, or an
    ``EpisodeFormatError`` of one line; any other exception fails the test."""
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"f{suffix}"
        path.write_bytes(data)
        try:
            ds = load_dataset(path)
        except EpisodeFormatError as exc:
            assert str(exc).startswith(str(path)) and "\n" not in str(exc)
            return
    ids = [ep.episode_id for ep in ds.episodes]
    assert len(set(ids)) == len(ids) and all(-(2**63) <= i < 2**63 for i in ids)
    for ep in ds.episodes:
        x, _, z, _ = ep.start_rotation
        assert math.hypot(x, z) < 1e-3
        assert all(math.isfinite(c) for c in ep.start_position)


@FUZZ
@given(
    edits=st.lists(st.tuples(st.sampled_from(EPISODE_PATHS), JSON), min_size=1, max_size=3),
    copies=st.integers(1, 3),
    gz=st.booleans(),
)
def test_fuzzed_episode_records(edits: list[tuple[tuple[Any, ...], Any]], copies: int, gz: bool) -> None:
    episodes = [copy.deepcopy(_EPISODE) for _ in range(copies)]
    for path, value in edits:
        try:
            _set(episodes[0], path, value)
        except (KeyError, IndexError, TypeError):
            continue  # an earlier edit replaced the container
    raw = json.dumps({"episodes": episodes}).encode()
    _load(gzip.compress(raw) if gz else raw, ".json.gz" if gz else ".json")


@FUZZ
@given(doc=JSON, gz=st.booleans())
def test_fuzzed_documents(doc: Any, gz: bool) -> None:
    raw = json.dumps(doc).encode()
    _load(gzip.compress(raw) if gz else raw, ".json.gz" if gz else ".json")


@FUZZ
@given(data=st.binary(max_size=300), gz_header=st.booleans(), cut=st.integers(0, 400))
def test_fuzzed_bytes(data: bytes, gz_header: bool, cut: int) -> None:
    if gz_header:
        # a gzip stream of the bytes, possibly cut short or with its deflate data damaged
        packed = gzip.compress(data)
        data = packed[: max(2, cut)] if cut < len(packed) else packed[:10] + zlib.compress(data)[2:]
    _load(data, ".json.gz")
