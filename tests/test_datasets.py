"""R2R-CE episode files: real records load untouched, round trips are exact, bad files say what is wrong."""

from __future__ import annotations

import gzip
import json
from pathlib import Path
from typing import Any

import pytest
from episode_files import REAL, raw_episodes, write_gz

from evals.datasets import (
    Episode,
    EpisodeFormatError,
    GroundTruth,
    InstructionVocab,
    load_dataset,
    load_episodes,
    load_ground_truth,
    save_episodes,
    save_ground_truth,
    tokenize,
)


def test_real_episodes_load_with_coordinates_untouched() -> None:
    raw = raw_episodes()
    ds = load_dataset(REAL)
    assert len(ds.episodes) == 3
    for ep, rec in zip(ds.episodes, raw["episodes"], strict=True):
        assert ep.episode_id == rec["episode_id"] and ep.trajectory_id == rec["trajectory_id"]
        assert ep.scene_id == rec["scene_id"]
        assert list(ep.start_position) == rec["start_position"]
        assert list(ep.start_rotation) == rec["start_rotation"]
        assert [list(p) for p in ep.reference_path] == rec["reference_path"]
        assert list(ep.goal_position) == rec["goals"][0]["position"]
        assert ep.success_radius_m == 3.0
        assert ep.info.geodesic_distance == rec["info"]["geodesic_distance"]
    first = ds.episodes[0]
    assert first.start_position == (5.582849979400635, -1.6265579462051392, 2.817889928817749)
    assert first.info.geodesic_distance == 10.39185905456543


def test_real_round_trip_is_exact(tmp_path: Path) -> None:
    ds = load_dataset(REAL)
    out = tmp_path / "val_seen.json.gz"
    save_episodes(out, ds.episodes, ds.instruction_vocab)
    assert json.loads(gzip.decompress(out.read_bytes())) == raw_episodes()
    assert load_episodes(out) == list(ds.episodes)


def test_tokenizer_reproduces_r2r_ce_tokens() -> None:
    ds = load_dataset(REAL)
    vocab = ds.instruction_vocab
    assert vocab is not None
    for ep in ds.episodes:
        assert vocab.encode(ep.instruction.instruction_text) == ep.instruction.instruction_tokens
    assert tokenize("Walk past the man's sofa, then stop.") == [
        "walk", "past", "the", "man", "'", "s", "sofa", "then", "stop", ".",
    ]  # fmt: skip


def test_built_vocab_encodes_and_decodes() -> None:
    vocab = InstructionVocab.build(["Turn left at the sofa.", "Stop by the bed."])
    assert vocab.itos[:2] == ("<pad>", "<unk>")
    ids = vocab.encode("Turn left at the bed, then stop.", length=12)
    assert len(ids) == 12 and ids[-1] == 0
    assert vocab.decode(ids) == ["turn", "left", "at", "the", "bed", "<unk>", "stop", "."]


def test_ground_truth_round_trip(tmp_path: Path) -> None:
    gt = {7: GroundTruth.from_actions([(0, 0, 0), (0, 0, -0.25), (0, 0, -0.25)], [1, 2, 0])}
    path = tmp_path / "x_gt.json.gz"
    save_ground_truth(path, gt)
    assert list(json.loads(gzip.decompress(path.read_bytes()))) == ["7"]
    back = load_ground_truth(path)
    assert back == gt and back[7].forward_steps == 1


@pytest.mark.parametrize(
    ("mutate", "index", "field", "words"),
    [
        (lambda d: d["episodes"][1].pop("scene_id"), 1, "scene_id", "Field required"),
        (lambda d: d["episodes"][2]["start_position"].__setitem__(0, "x"), 2, "start_position[0]", "number"),
        (lambda d: d["episodes"][0].__setitem__("start_rotation", [0, 0, 0, 2]), 0, "start_rotation",
         "unit quat"),
        (lambda d: d["episodes"][0]["goals"].clear(), 0, "goals", "at least 1"),
        (lambda d: d["episodes"][1].__setitem__("extra", 1), 1, "extra", "Extra inputs"),
        (lambda d: d["episodes"][0]["info"].__setitem__("geodesic_distance", -1), 0,
         "info.geodesic_distance", "greater than or equal"),
        (lambda d: d["episodes"][0]["instruction"]["instruction_tokens"].__setitem__(3, 99999), 0,
         "instruction.instruction_tokens", "outside the vocabulary"),
    ],
)  # fmt: skip
def test_malformed_episode_names_file_index_and_field(
    tmp_path: Path, mutate: Any, index: int, field: str | None, words: str
) -> None:
    doc = raw_episodes()
    mutate(doc)
    path = write_gz(tmp_path / "bad.json.gz", doc)
    with pytest.raises(EpisodeFormatError) as info:
        load_episodes(path)
    err = info.value
    assert err.episode_index == index and err.field == field
    assert "bad.json.gz" in str(err) and f"episode {index}" in str(err) and words in str(err)


def test_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(EpisodeFormatError, match="no such file"):
        load_episodes(tmp_path / "missing.json.gz")
    (tmp_path / "trunc.json.gz").write_bytes(REAL.read_bytes()[:500])
    with pytest.raises(EpisodeFormatError, match="corrupt gzip"):
        load_episodes(tmp_path / "trunc.json.gz")
    (tmp_path / "bad.json").write_text('{"episodes": [')
    with pytest.raises(EpisodeFormatError, match="not valid JSON"):
        load_episodes(tmp_path / "bad.json")
    write_gz(tmp_path / "nolist.json.gz", {"episodes": {}})
    with pytest.raises(EpisodeFormatError, match="episodes"):
        load_episodes(tmp_path / "nolist.json.gz")
    write_gz(
        tmp_path / "bad_gt.json.gz", {"3": {"locations": [[0, 0, 0]], "forward_steps": 2, "actions": [1, 0]}}
    )
    with pytest.raises(EpisodeFormatError, match="forward_steps is 2"):
        load_ground_truth(tmp_path / "bad_gt.json.gz")


def test_failed_write_leaves_nothing_behind(tmp_path: Path) -> None:
    good = load_episodes(REAL)
    out = tmp_path / "split.json.gz"
    save_episodes(out, good[:1])
    before = out.read_bytes()
    nan_episode = Episode.model_construct(**{**good[0].__dict__, "start_position": (float("nan"), 0.0, 0.0)})
    with pytest.raises(ValueError):
        save_episodes(out, [good[1], nan_episode])
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["split.json.gz"]
