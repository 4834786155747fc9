"""``lgvln episodes generate`` and ``lgvln episodes info``: R2R-CE episode files."""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm

from evals.datasets.generate import SPLITS, EpisodeGenerationError, Split, generate_split
from evals.datasets.instructions import WrittenInstruction, fgr2r_record, lar2r_record
from evals.datasets.r2r_ce import (
    Episode,
    EpisodeFormatError,
    load_dataset,
    load_ground_truth,
    save_episodes,
    save_ground_truth,
    split_paths,
    tokenize,
)

_DEFAULT_OUT = Path(__file__).resolve().parents[2] / "runs" / "episodes"


def _stats(values: Sequence[float]) -> dict[str, float]:
    return {
        "mean": statistics.fmean(values),
        "median": statistics.median(values),
        "min": min(values),
        "max": max(values),
    }


def _gt_path(path: Path) -> Path | None:
    name = path.name
    for suffix in (".json.gz", ".json"):
        if name.endswith(suffix) and not name.endswith("_gt" + suffix):
            cand = path.with_name(name[: -len(suffix)] + "_gt" + suffix)
            return cand if cand.exists() else None
    return None


def episode_file_info(path: Path) -> dict[str, Any]:
    """Counts and length statistics of an episode file (and of its ``_gt`` file when beside it)."""
    ds = load_dataset(path)
    eps = ds.episodes
    if not eps:
        raise EpisodeFormatError(path, "the file holds no episodes")
    words = [len(tokenize(e.instruction.instruction_text)) for e in eps]
    sentences = [max(1, e.instruction.instruction_text.count(".")) for e in eps]
    info: dict[str, Any] = {
        "file": str(path),
        "episodes": len(eps),
        "trajectories": len({e.trajectory_id for e in eps}),
        "scenes": len({e.scene_id for e in eps}),
        "vocab_size": ds.instruction_vocab.num_vocab if ds.instruction_vocab else None,
        "geodesic_distance_m": _stats([e.info.geodesic_distance for e in eps]),
        "instruction_words": _stats(words),
        "instruction_sentences": _stats(sentences),
        "reference_path_points": _stats([len(e.reference_path) for e in eps]),
    }
    gt_path = _gt_path(path)
    if gt_path is not None:
        gt = load_ground_truth(gt_path)
        missing = [e.episode_id for e in eps if e.episode_id not in gt]
        if missing:
            raise EpisodeFormatError(gt_path, f"no ground truth for episode ids {missing[:5]}")
        info["ground_truth"] = {
            "file": str(gt_path),
            "actions": _stats([len(gt[e.episode_id].actions) for e in eps]),
            "forward_steps": _stats([gt[e.episode_id].forward_steps for e in eps]),
        }
    return info


def segmentation_paths(directory: Path, split: str) -> tuple[Path, Path]:
    """``({dir}/{split}_fgr2r.json, {dir}/{split}_lar2r.json)``: the generated instructions'
    sub-instructions (Fine-Grained R2R format) and landmark tokens (LAR2R format)."""
    return directory / f"{split}_fgr2r.json", directory / f"{split}_lar2r.json"


def write_segmentation(
    fgr2r_path: Path, lar2r_path: Path, episodes: Sequence[Episode], written: Mapping[int, WrittenInstruction]
) -> None:
    """The ground truth of the generated instructions, readable by ``lgvln eval instructions``
    (``--fgr2r`` / ``--lar2r``): one record per episode, its ``path_id`` the episode id."""
    fg = [fgr2r_record(e.episode_id, [written[e.episode_id]]) for e in episodes]
    la = {str(e.episode_id): lar2r_record([written[e.episode_id]]) for e in episodes}
    for path, doc in ((fgr2r_path, fg), (lar2r_path, la)):
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(doc))
        tmp.replace(path)


def _print_info(info: dict[str, Any]) -> None:
    for key, value in info.items():
        if isinstance(value, dict):
            if "mean" in value:
                shown = "  ".join(f"{k} {v:.2f}" for k, v in value.items())
                print(f"{key:24s} {shown}")
            else:
                _print_info({f"{key}.{k}": v for k, v in value.items()})
        else:
            print(f"{key:24s} {value}")


def _cmd_info(args: argparse.Namespace) -> int:
    try:
        info = episode_file_info(Path(args.file))
    except EpisodeFormatError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        _print_info(info)
    return 0


def _cmd_generate(args: argparse.Namespace) -> int:
    split: Split = args.split
    out = Path(args.out)
    with tqdm(total=args.houses, desc=f"{split} houses", unit="house", disable=args.json) as bar:
        try:
            result = generate_split(
                split, args.houses, args.per_house, first_house=args.first_house, seed=args.seed,
                progress=bar.update,
            )  # fmt: skip
        except (EpisodeGenerationError, ValueError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    episodes_path, gt_path = split_paths(out, split)
    houses_dir = out / "houses"
    houses_dir.mkdir(parents=True, exist_ok=True)
    for house in result.houses:
        house.save(houses_dir / f"{house.scene_id}.json")
    save_ground_truth(gt_path, result.ground_truth)
    fgr2r_path, lar2r_path = segmentation_paths(out, split)
    write_segmentation(fgr2r_path, lar2r_path, result.episodes, result.written)
    save_episodes(episodes_path, result.episodes, result.vocab)
    summary = {
        "split": split,
        "episodes_file": str(episodes_path),
        "ground_truth_file": str(gt_path),
        "sub_instructions_file": str(fgr2r_path),
        "landmarks_file": str(lar2r_path),
        "houses_dir": str(houses_dir),
        "houses": len(result.houses),
        "episodes": len(result.episodes),
        "skipped_house_seeds": {str(k): v for k, v in result.skipped.items()},
    }
    if args.json:
        print(json.dumps(summary))
    else:
        for k, v in summary.items():
            print(f"{k:18s} {v}")
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser("episodes", help="generate and inspect R2R-CE episode files")
    inner = p.add_subparsers(dest="episodes_command", metavar="SUBCOMMAND", required=True)

    g = inner.add_parser(
        "generate",
        help="generate R2R-CE episodes with instructions in procedural houses",
        description="Writes DIR/{split}.json.gz, DIR/{split}_gt.json.gz, DIR/houses/house_NNNNNN.json (the "
        "scenes: episode files are read with the house specs beside them) and the instructions' "
        "ground-truth segmentation DIR/{split}_fgr2r.json and landmarks DIR/{split}_lar2r.json "
        "(score a parser on them with lgvln eval instructions --fgr2r ... --lar2r ...).",
    )
    g.add_argument("--split", choices=SPLITS, required=True, help="split (chooses the house seed range)")
    g.add_argument("--houses", type=int, default=10, help="number of houses (default 10)")
    g.add_argument("--per-house", type=int, default=5, help="episodes per house (default 5)")
    g.add_argument("--first-house", type=int, default=0, help="index of the first house in the split's range")
    g.add_argument("--seed", type=int, default=0, help="seed of the episode draws (default 0)")
    g.add_argument("--out", default=str(_DEFAULT_OUT), help="output directory (default runs/episodes)")
    g.add_argument("--json", action="store_true", help="print the summary as JSON (no progress bar)")
    g.set_defaults(func=_cmd_generate)

    i = inner.add_parser(
        "info",
        help="counts and length statistics of an episode file (generated or real R2R-CE)",
        description="Reads FILE ({split}.json.gz) and, when present beside it, {split}_gt.json.gz.",
    )
    i.add_argument("file", help="episode file, .json.gz or .json")
    i.add_argument("--json", action="store_true", help="print JSON")
    i.set_defaults(func=_cmd_info)
