"""``lgvln world render`` and ``lgvln world run``: look at a generated house, run reference agents."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def _cmd_render(args: argparse.Namespace) -> int:
    from evals.datasets.r2r_ce import EpisodeFormatError, load_episodes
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
    result = render_house_views(args.house, out, views=args.views, episodes=episodes)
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


def _cmd_run(args: argparse.Namespace) -> int:
    import gymnasium

    import evals.world  # noqa: F401  (registers the env)
    from evals.metrics import aggregate
    from evals.world.env import ENV_ID, HouseEnv
    from evals.world.follower import RandomAgent, ShortestPathFollower, run_episode

    kwargs: dict[str, Any] = {"split": args.split, "houses": args.houses, "per_house": args.per_house}
    if args.episodes is not None:
        kwargs = {"episodes_path": args.episodes}
    env = gymnasium.make(ENV_ID, **kwargs)
    inner = env.unwrapped
    assert isinstance(inner, HouseEnv)
    agent = ShortestPathFollower(inner) if args.agent == "follower" else RandomAgent(args.seed)
    records = []
    for ep in inner.episodes[: args.limit] if args.limit else inner.episodes:
        info = run_episode(inner, agent, options={"episode_id": ep.episode_id})
        records.append(info["metrics"])
    env.close()
    summary = {"agent": args.agent, **aggregate(records)}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        for k, v in summary.items():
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
    r.add_argument("--episodes", help="an R2R-CE {split}.json.gz whose episode in this house gives the path")
    r.add_argument("--json", action="store_true", help="print what was written as JSON")
    r.set_defaults(func=_cmd_render)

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
