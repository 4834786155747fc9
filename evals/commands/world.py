"""``lgvln world render | stats | maps | run``: look at generated houses, measure them, run agents."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def _cmd_render(args: argparse.Namespace) -> int:
    from evals.datasets.generate import sample_reference_path
    from evals.datasets.r2r_ce import EpisodeFormatError, load_episodes
    from evals.world.spec import houses_dir_for
    from evals.world.views import render_house_views

    if args.house < 0:
        print(f"error: --house must be >= 0, got {args.house}", file=sys.stderr)
        return 2
    episodes = None
    if args.episodes is not None:
        try:
            episodes = load_episodes(args.episodes)
        except EpisodeFormatError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    out = Path(args.out) if args.out else Path("runs") / "world" / f"house_{args.house:06d}"
    houses_dir = houses_dir_for(args.episodes) if args.episodes is not None else None
    result = render_house_views(
        args.house,
        out,
        views=args.views,
        episodes=episodes,
        houses_dir=houses_dir,
        sample_path=sample_reference_path,
    )
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(
            f"{result['scene_id']}: {len(result['rooms'])} rooms ({', '.join(result['rooms'])}), "
            f"{result['objects']} objects; map shows the {result['path']}"
        )
        for name in result["files"]:
            print(out / name)
    return 0


def _cmd_stats(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from evals.datasets.generate import EpisodeGenerationError, generate_split
    from evals.datasets.r2r_ce import EpisodeFormatError
    from evals.world.stats import world_stats

    if args.episodes is not None:
        try:
            houses, paths, instructions = _file_inputs(Path(args.episodes))
        except (EpisodeFormatError, ValueError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        source: dict[str, Any] = {"episodes_file": args.episodes}
    else:
        if args.houses <= 0 or args.per_house <= 0:
            print("error: --houses and --per-house must be positive", file=sys.stderr)
            return 2
        with tqdm(total=args.houses, desc=f"{args.split} houses", unit="house", disable=args.json) as bar:
            try:
                gen = generate_split(
                    args.split, args.houses, args.per_house, seed=args.seed, progress=bar.update
                )
            except (EpisodeGenerationError, ValueError) as exc:
                print(f"error: {exc}", file=sys.stderr)
                return 2
        houses = list(gen.houses)
        paths = [(e.scene_id, gen.paths[e.episode_id], e.info.geodesic_distance) for e in gen.episodes]
        instructions = [
            (e.instruction.instruction_text, len(gen.written[e.episode_id].sub_instructions))
            for e in gen.episodes
        ]
        source = {"split": args.split, "per_house": args.per_house, "seed": args.seed}
    result = {**source, **world_stats(houses, paths, instructions)}
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    for key, value in result.items():
        if key == "by_family":
            for fam, row in value.items():
                cells = "  ".join(
                    f"{k} {v:.2f}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()
                )
                print(f"  {fam:14s} {cells}")
        elif isinstance(value, dict) and "mean" in value:
            print(f"{key:34s} mean {value['mean']:.2f}  min {value['min']:.2f}  max {value['max']:.2f}")
        elif isinstance(value, float):
            print(f"{key:34s} {value:.3f}")
        else:
            print(f"{key:34s} {value}")
    return 0


def _file_inputs(path: Path) -> tuple[list[Any], list[Any], list[tuple[str, int | None]]]:
    """Houses (the specs beside the file), shortest paths and instructions of an episode file; the
    sub-instruction counts come from its ``{split}_fgr2r.json`` when there is one."""
    import ast

    from evals.datasets.r2r_ce import load_episodes
    from evals.world import navigation as nav
    from evals.world.house import house_from_scene_id
    from evals.world.spec import houses_dir_for

    episodes = load_episodes(path)
    houses_dir = houses_dir_for(path)
    houses = {e.scene_id: house_from_scene_id(e.scene_id, houses_dir) for e in episodes}
    paths = []
    for e in episodes:
        grid = nav.navigable_grid(houses[e.scene_id])
        paths.append(
            (e.scene_id, nav.shortest_path(grid, e.start_position, e.goal_position), e.info.geodesic_distance)
        )
    counts: dict[int, int] = {}
    stem = path.name.split(".")[0]
    seg = path.with_name(f"{stem}_fgr2r.json")
    if seg.is_file():
        for rec in json.loads(seg.read_text()):
            counts[int(rec["path_id"])] = len(ast.literal_eval(rec["new_instructions"])[0])
    instructions = [(e.instruction.instruction_text, counts.get(e.episode_id)) for e in episodes]
    return list(houses.values()), paths, instructions


def _cmd_maps(args: argparse.Namespace) -> int:
    from evals.datasets.generate import house_seeds
    from evals.world.maps import SEARCH_SEEDS, family_map_grid

    if args.per_family <= 0:
        print("error: --per-family must be positive", file=sys.stderr)
        return 2
    out = Path(args.out)
    seeds = house_seeds(args.split, SEARCH_SEEDS)
    grid = family_map_grid(seeds, args.per_family, out, pixels_per_m=args.pixels_per_m)
    result = {"out": grid["out"], "split": args.split, **grid}
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        drawn = ", ".join(f"{h['scene_id']} ({h['family']})" for h in result["houses"])
        print(f"{out}: {drawn}")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    import gymnasium

    import evals.world  # noqa: F401  (registers the env)
    from evals.datasets.generate import generate_split
    from evals.metrics import aggregate
    from evals.world.env import ENV_ID, HouseEnv
    from evals.world.follower import RandomAgent, ShortestPathFollower, run_episode

    kwargs: dict[str, Any] = {"episodes_path": args.episodes}
    if args.episodes is None:
        kwargs = {"episodes": generate_split(args.split, args.houses, args.per_house, seed=0).episodes}
    env = gymnasium.make(ENV_ID, **kwargs)
    inner = env.unwrapped
    assert isinstance(inner, HouseEnv)
    agent = ShortestPathFollower(inner) if args.agent == "follower" else RandomAgent(args.seed)
    records = []
    by_family: dict[str, list[Any]] = {}
    for ep in inner.episodes[: args.limit] if args.limit else inner.episodes:
        info = run_episode(inner, agent, options={"episode_id": ep.episode_id})
        records.append(info["metrics"])
        by_family.setdefault(inner.house.family, []).append(info["metrics"])
    env.close()
    summary = {
        "agent": args.agent,
        **aggregate(records),
        "by_family": {f: aggregate(by_family[f]) for f in sorted(by_family)},
    }
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        for k, v in summary.items():
            if k == "by_family":
                for fam, agg in v.items():
                    shown = "  ".join(
                        f"{m} {agg[m]:.3f}" for m in ("success", "spl", "distance_to_goal") if m in agg
                    )
                    print(f"  {fam:14s} episodes {int(agg['episodes'])}  {shown}")
            else:
                print(f"{k:18s} {v:.4g}" if isinstance(v, float) else f"{k:18s} {v}")
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser("world", help="the embedded house world")
    cmds = p.add_subparsers(dest="world_command", metavar="COMMAND", required=True)

    r = cmds.add_parser(
        "render",
        help="write first-person PNGs (RGB, depth, segmentation) and a top-down map of a house",
    )
    r.add_argument("--house", type=int, required=True, help="house seed (scene house_NNNNNN)")
    r.add_argument("--out", help="output directory (default runs/world/house_NNNNNN)")
    r.add_argument("--views", type=int, default=4, help="number of first-person viewpoints")
    r.add_argument(
        "--episodes",
        help="an R2R-CE {split}.json.gz: its episode in this house gives the path, "
        "the houses/ beside it the house",
    )
    r.add_argument("--json", action="store_true", help="print what was written as JSON")
    r.set_defaults(func=_cmd_render)

    st = cmds.add_parser(
        "stats",
        help="floor plans, paths and instructions of generated houses: layout families, rooms, doors, "
        "hallways, rooms passed and turns per path, words and sub-instructions per instruction",
    )
    st.add_argument("--split", default="val_unseen", choices=("train", "val_seen", "val_unseen", "test"))
    st.add_argument("--houses", type=int, default=50, help="generated houses (default 50)")
    st.add_argument("--per-house", type=int, default=3, help="episodes per house (default 3)")
    st.add_argument("--seed", type=int, default=0, help="seed of the episode draws (default 0)")
    st.add_argument(
        "--episodes", help="measure an R2R-CE {split}.json.gz (and the houses/ beside it) instead"
    )
    st.add_argument("--json", action="store_true", help="print JSON (no progress bar)")
    st.set_defaults(func=_cmd_stats)

    mp = cmds.add_parser(
        "maps", help="write one PNG with a grid of top-down maps, one column per layout family"
    )
    mp.add_argument("--split", default="train", choices=("train", "val_seen", "val_unseen", "test"))
    mp.add_argument("--per-family", type=int, default=2, help="houses per family (default 2)")
    mp.add_argument("--pixels-per-m", type=float, default=20.0, help="map scale (default 20)")
    mp.add_argument("--out", default="runs/world/family_maps.png", help="PNG to write (default %(default)s)")
    mp.add_argument("--json", action="store_true", help="print what was drawn as JSON")
    mp.set_defaults(func=_cmd_maps)

    run = cmds.add_parser("run", help="run the shortest-path follower or the random agent and print metrics")
    run.add_argument("--agent", choices=("follower", "random"), default="follower")
    run.add_argument("--split", default="val_unseen", choices=("train", "val_seen", "val_unseen", "test"))
    run.add_argument("--houses", type=int, default=10, help="generated houses")
    run.add_argument("--per-house", type=int, default=5, help="episodes per house")
    run.add_argument("--episodes", help="an R2R-CE {split}.json.gz of generated-house episodes instead")
    run.add_argument("--limit", type=int, default=0, help="run only the first N episodes (0: all)")
    run.add_argument("--seed", type=int, default=0, help="seed of the random agent")
    run.add_argument("--json", action="store_true", help="print the aggregate metrics as JSON")
    run.set_defaults(func=_cmd_run)
