"""``lgvln report``: the paper's tables and figures from the runs under a root (starting missing ones)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def _steps(text: str) -> tuple[int, ...]:
    try:
        steps = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated step numbers, got {text!r}") from None
    if not steps or min(steps) < 0:
        raise argparse.ArgumentTypeError(f"expected non-negative step numbers, got {text!r}")
    return steps


def _positive(text: str) -> int:
    v = int(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {v}")
    return v


def _non_negative(text: str) -> int:
    v = int(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be zero or positive, got {v}")
    return v


def cmd_report(args: argparse.Namespace) -> int:
    from evals.figures import FigureError
    from evals.nav_eval import NavEvalError
    from evals.report import ReportError, ReportOptions, StartOptions, build_report
    from evals.rundir import RunDirError, check_writable_dir

    opts = ReportOptions(
        out=Path(args.out),
        runs=None if args.runs is None else Path(args.runs),
        start=StartOptions(args.split, args.houses, args.per_house, args.workers, args.max_actions),
        start_missing=not args.no_start,
        perception_episodes=args.perception_episodes,
        perception_frames=args.perception_frames,
        figures=not args.no_figures,
        navi_steps=args.navi_steps,
        trajectory_episodes=args.trajectory_episodes,
    )
    log = (lambda msg: print(msg, file=sys.stderr)) if args.json else print
    try:
        check_writable_dir(opts.out)  # before the work, not after it
        report = build_report(opts, log=log)
    except (ReportError, RunDirError, FigureError, FileNotFoundError, NavEvalError) as exc:
        print(f"lgvln: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(report, allow_nan=True))
    else:
        print((opts.out / "report.md").read_text(encoding="utf-8"))
        print(f"written: {opts.out / 'report.md'}, {opts.out / 'report.json'}")
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser(
        "report",
        help="the paper's tables and figures from evaluation runs (starting the missing ones)",
        description="Find `lgvln eval nav` runs under --runs (default OUT/runs), start any the tables need "
        "and do not find, and write OUT/report.md, OUT/report.json and OUT/figures/*.png: main results, "
        "fusion and geometry ablations, runtime per module from the traces, depth and pose, failure causes, "
        "Fig. NAVI, a depth example and trajectory plots.",
    )
    p.add_argument("--out", required=True, help="report directory")
    p.add_argument("--runs", help="root of the run directories (default OUT/runs)")
    p.add_argument(
        "--split",
        default="val_unseen",
        choices=("train", "val_seen", "val_unseen", "test"),
        help="split of missing runs (default %(default)s)",
    )
    p.add_argument("--houses", type=_positive, default=2, help="houses of missing runs (default %(default)s)")
    p.add_argument("--per-house", type=_positive, default=3, help="episodes per house (default %(default)s)")
    p.add_argument("--workers", type=_positive, default=1, help="worker processes of missing runs")
    p.add_argument("--max-actions", type=_positive, help="action budget of missing runs (default: 150)")
    p.add_argument("--no-start", action="store_true", help="report only the runs found; start nothing")
    p.add_argument(
        "--perception-episodes",
        type=_non_negative,
        default=2,
        help="val_seen episodes of the depth and pose tables (0: skip them; default %(default)s)",
    )
    p.add_argument(
        "--perception-frames",
        type=_positive,
        default=30,
        help="frames per perception episode (default %(default)s)",
    )
    p.add_argument(
        "--navi-steps", type=_steps, default=(20,), help="Fig. NAVI steps, e.g. 10,20 (default 20)"
    )
    p.add_argument("--trajectory-episodes", type=_non_negative, default=4, help="trajectory plots to draw")
    p.add_argument("--no-figures", action="store_true", help="write the tables only")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=cmd_report)
