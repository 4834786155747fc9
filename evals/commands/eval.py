"""``lgvln eval WHAT``: one group for every evaluation command.

Each evaluation is a small function ``add(eval_sub)`` that adds its own sub-parser (with ``--help``
and ``--json``) and sets ``func``; list it in ``EVALUATIONS``. Keep the work itself in the module
that owns it (``evals.commands.<name>`` or ``evals.<name>_eval``) and import it lazily inside the
command so that ``lgvln --help`` stays fast.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any


def _eval_instructions(args: argparse.Namespace) -> int:
    from evals.commands.instructions import cmd_eval_instructions

    return cmd_eval_instructions(args)


def add_instructions(eval_sub: Any) -> None:
    """``lgvln eval instructions``: FGR2R boundaries and LAR2R landmarks (issue 5)."""
    from evals.commands.instructions import add_parser_options
    from evals.instructions_eval import DEFAULT_TOLERANCE_TOKENS

    p = eval_sub.add_parser(
        "instructions",
        help="sub-instruction boundaries vs FGR2R and landmarks vs LAR2R, with two baselines",
        description="Score instruction decomposition on human annotations: boundary precision / "
        "recall / F1 against FGR2R's segmentation and the share of instructions with the right number "
        "of sub-instructions; landmark token recall / precision against LAR2R's spans.",
    )
    p.add_argument("--fgr2r", type=Path, required=True, help="FGR2R file, e.g. FGR2R_val_seen.json")
    p.add_argument("--lar2r", type=Path, required=True, help="LAR2R file, e.g. LAR2R_val_seen.json")
    p.add_argument(
        "--tolerance",
        type=int,
        default=DEFAULT_TOLERANCE_TOKENS,
        help="tokens a boundary may be off by (default: %(default)s)",
    )
    p.add_argument(
        "--paths",
        choices=("all", "even", "odd"),
        default="all",
        help="score only the paths whose path_id is even (the half the rules are tuned on) or odd "
        "(the held-out half); default: %(default)s",
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    add_parser_options(p)
    p.set_defaults(func=_eval_instructions)


def _eval_depth(args: argparse.Namespace) -> int:
    import json

    from evals.perception_eval import evaluate_depth, print_depth_tables, rendered_episodes
    from graph.config import AgentConfig

    if args.agent_trajectories:
        return _agent_trajectories(args, "depth")
    config = AgentConfig()
    episodes = list(rendered_episodes(args.split, args.episodes, config, args.max_frames, args.seed))
    result = evaluate_depth(episodes, config)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print_depth_tables(result)
    return 0


def _eval_pose(args: argparse.Namespace) -> int:
    import json

    from evals.perception_eval import evaluate_pose, print_pose_table, rendered_episodes
    from graph.config import AgentConfig

    if args.agent_trajectories:
        return _agent_trajectories(args, "pose")
    config = AgentConfig()
    episodes = list(rendered_episodes(args.split, args.episodes, config, args.max_frames, args.seed))
    result = evaluate_pose(episodes, config, args.out)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print_pose_table(result)
        if args.out is not None:
            print(f"TUM trajectories written under {args.out}")
    return 0


def _perception_options(p: Any) -> None:
    p.add_argument(
        "--split",
        default="val_seen",
        choices=["train", "val_seen", "val_unseen", "test"],
        help="split of generated episodes (default: %(default)s; the scale terms were calibrated on train)",
    )
    p.add_argument("--episodes", type=int, default=8, help="episodes, one per house (default: %(default)s)")
    p.add_argument("--max-frames", type=int, default=60, help="frames per episode incl. the 12-heading scan")
    p.add_argument("--seed", type=int, default=0, help="episode generation seed")
    p.add_argument("--json", action="store_true", help="print JSON")
    g = p.add_argument_group(
        "agent trajectories",
        "run the graph agent closed-loop instead of following the expert path: every frame of its own "
        "path over the whole episode with the errors it sees, no alignment (evals/drift_eval.py); "
        "--episodes houses x --per-house episodes",
    )
    g.add_argument(
        "--agent-trajectories", action="store_true", help="evaluate on the agent's own trajectories"
    )
    g.add_argument("--per-house", type=int, default=1, help="episodes per house (default: %(default)s)")
    g.add_argument(
        "--profile",
        choices=("mono", "hybrid", "oracle"),
        default="mono",
        help="perception profile (default: %(default)s)",
    )
    g.add_argument(
        "--set", action="append", metavar="SECTION.KEY=VALUE", help="configuration override; repeatable"
    )
    g.add_argument("--series", action="store_true", help="with --json: every frame's drift too")


def _agent_trajectories(args: argparse.Namespace, what: str) -> int:
    import json

    from evals.drift_eval import AgentTrajectories, print_drift, run_agent_trajectories

    run = AgentTrajectories(
        profile=args.profile,
        split=args.split,
        houses=args.episodes,
        per_house=args.per_house,
        seed=args.seed,
        overrides=tuple(args.set or ()),
    )
    summary = run_agent_trajectories(run, with_series=args.series)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print_drift(summary, what)
    return 0


def add_depth(eval_sub: Any) -> None:
    """``lgvln eval depth``: the emulated monocular depth vs simulator depth (issue 6)."""
    p = eval_sub.add_parser(
        "depth",
        help="depth error of the emulated monocular depth (paper Tables depth_metrics, depth_metrics_decomp)",
        description="Render generated episodes (12-heading scan + ground-truth actions), degrade the metric "
        "depth with the emulated monocular error model, fix s0 from ground planes, and report AbsRel, RMSE, "
        "MAE, SILog and Pearson per frame (mean, median, std, quartiles) with s0 and median alignment.",
    )
    _perception_options(p)
    p.set_defaults(func=_eval_depth)


def add_pose(eval_sub: Any) -> None:
    """``lgvln eval pose``: our mono registration pipeline vs simulator poses (issue 6)."""
    p = eval_sub.add_parser(
        "pose",
        help="ATE / RTE of the mono pose pipeline with and without descriptor filtering (Table pose_metrics)",
        description="Run the mono pipeline (emulated depth, ORB + DIS correspondences, descriptor and "
        "confidence filtering, Sim(3) RANSAC) on generated episodes and report ATE RMSE (Sim(3)-aligned) and "
        "RTE RMSE with and without descriptor filtering, and the share of failed registrations.",
    )
    _perception_options(p)
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="write TUM trajectories (timestamp tx ty tz qx qy qz qw) per episode and setting",
    )
    p.set_defaults(func=_eval_pose)


def _eval_nav(args: argparse.Namespace) -> int:
    import json
    import sys

    from evals.agent import AgentSetupError
    from evals.compare import summary_intervals_text
    from evals.datasets.r2r_ce import EpisodeFormatError
    from evals.nav_eval import NavEvalError, NavRun, evaluate
    from graph.store import StoreError
    from graph.topology import TopologyError

    try:
        run = NavRun(
            agent=args.agent,
            profile=args.profile,
            variant=args.variant,
            overrides=tuple(args.set or ()),
            split=args.split,
            houses=args.houses,
            per_house=args.per_house,
            episodes=args.episodes,
            episode_seed=args.seed,
            max_actions=args.max_actions,
            topology=args.topology,
            parser=args.parser,
            model=args.model,
        )
        result = evaluate(
            run,
            args.out,
            db=args.db,
            workers=args.workers,
            limit=args.limit,
            executor=args.executor,
            ray_address=args.ray_address,
        )
    except (
        NavEvalError,
        AgentSetupError,
        EpisodeFormatError,
        StoreError,
        TopologyError,
        FileNotFoundError,
        ValueError,
    ) as exc:
        print(f"lgvln: error: {exc}", file=sys.stderr)
        return 2
    s = result.summary
    if args.json:
        print(json.dumps(s))
        return _errored(s, result.out)
    print(
        f"{s['run']['agent']} ({s['run']['profile'] or '-'}, {s['run']['variant']}) on "
        f"{s['episodes']} episodes of {s['run']['split']}: SR {s['sr']:.3f}  SPL {s['spl']:.3f}  "
        f"OSR {s['osr']:.3f}  "
        f"NE {s['ne_m']:.2f} m  nDTW {s['ndtw']:.3f}  steps {s['steps_mean']:.1f}  "
        f"{s['sec_per_episode']:.2f} s/episode  ({result.ran} run now, {result.skipped} already done, "
        f"{s['errors']} errored)"
    )
    print(summary_intervals_text(s["ci95"]))
    print(f"records in {result.out}/episodes.jsonl, summary in {result.out}/summary.json")
    return _errored(s, result.out)


def _errored(summary: dict[str, Any], out: Path) -> int:
    """Exit status 1, and a line saying which, when some episodes raised (their records say why)."""
    import sys

    ids = summary.get("error_episodes") or []
    if not ids:
        return 0
    shown = ", ".join(str(i) for i in ids[:10]) + (", ..." if len(ids) > 10 else "")
    print(
        f"lgvln: error: {len(ids)} of {summary['episodes']} episodes raised (episodes {shown}); their "
        f"records in {out}/episodes.jsonl say why; rerun the same command to retry them",
        file=sys.stderr,
    )
    return 1


def add_episode_parser_options(p: Any) -> None:
    """``--parser`` / ``--model`` of the commands that run the graph agent on episodes."""
    p.add_argument(
        "--parser",
        choices=("rules", "llm", "hybrid"),
        default="rules",
        help="instruction parser: rules (offline default), llm or hybrid (a chat model, needs --model and "
        "the `llm` extra); its output is checkpointed, a resume never calls the model again",
    )
    p.add_argument(
        "--model", metavar="PROVIDER:NAME", help="chat model for --parser llm|hybrid, e.g. openai:gpt-4o-mini"
    )


def add_nav(eval_sub: Any) -> None:
    """``lgvln eval nav``: parallel, resumable navigation evaluation with baselines (issue 8)."""
    from evals.nav_eval import AGENTS, VARIANTS

    p = eval_sub.add_parser(
        "nav",
        help="SR / SPL / OSR / NE / nDTW of the graph agent, an ablation or a baseline; parallel, resumable",
        description="Run navigation episodes in parallel worker processes (or Ray tasks), one JSON line "
        "per finished episode in OUT/episodes.jsonl and OUT/summary.json. Rerunning the same command after a "
        "kill skips finished episodes and resumes interrupted graph episodes from their checkpoints. "
        "Variants: " + "; ".join(f"{k}: {v}" for k, v in VARIANTS.items()),
    )
    p.add_argument("--agent", choices=AGENTS, default="lgvln", help="agent (default: %(default)s)")
    p.add_argument(
        "--profile",
        choices=("oracle", "hybrid", "mono", "models"),
        default="mono",
        help="perception profile of the graph agents lgvln and frontier (default: %(default)s)",
    )
    p.add_argument(
        "--variant", choices=tuple(VARIANTS), default="default", help="ablation of the graph agent"
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="SECTION.KEY=VALUE",
        help="configuration override of the graph agent (JSON value), e.g. perception.beta_a=0.5; repeatable",
    )
    p.add_argument(
        "--split",
        default="val_unseen",
        choices=["train", "val_seen", "val_unseen", "test"],
        help="split of generated episodes (default: %(default)s)",
    )
    p.add_argument("--houses", type=int, default=2, help="generated houses (default: %(default)s)")
    p.add_argument("--per-house", type=int, default=3, help="episodes per house (default: %(default)s)")
    p.add_argument("--episodes", help="R2R-CE episode file instead of generated houses")
    p.add_argument("--seed", type=int, default=0, help="episode generation (and baseline) seed")
    p.add_argument("--max-actions", type=int, help="action budget (default: the paper's 150)")
    p.add_argument(
        "--topology",
        metavar="FILE",
        help="TOML/YAML file editing the graph agent's topology (plugins allowed)",
    )
    add_episode_parser_options(p)
    p.add_argument("--limit", type=int, help="only the first N episodes")
    p.add_argument("--workers", type=int, default=1, help="parallel workers (default: %(default)s)")
    p.add_argument(
        "--executor", choices=("process", "ray"), default="process", help="worker processes or Ray"
    )
    p.add_argument("--ray-address", help="Ray cluster address (default: start a local Ray)")
    p.add_argument("--db", help="checkpoint store path or URL (default: OUT/checkpoints.sqlite)")
    p.add_argument("--out", type=Path, required=True, help="output directory of this run")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=_eval_nav)


#: the evaluation sub-commands, in the order of ``lgvln eval --help``
EVALUATIONS: list[Callable[[Any], None]] = [add_instructions, add_depth, add_pose, add_nav]


def register(sub: Any) -> None:
    p = sub.add_parser("eval", help="evaluate a part of the system on its benchmark")
    eval_sub = p.add_subparsers(dest="eval_command", metavar="WHAT", required=True)
    for add in EVALUATIONS:
        add(eval_sub)
