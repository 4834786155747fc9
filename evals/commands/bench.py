"""``lgvln bench CASE``: benchmarks that run beside a reference in the same process and print ratios.

Each case is a sub-command of ``bench``; add one with ``_add_case``.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from typing import Any


def _print(result: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(result, indent=2))
        return
    for key, value in result.items():
        print(f"{key:44s} {value:.4g}" if isinstance(value, float) else f"{key:44s} {value}")


def _cmd_world(args: argparse.Namespace) -> int:
    from evals.world.bench import run_world_bench

    _print(run_world_bench(houses=args.houses, steps=args.steps, seed=args.seed), args.json)
    return 0


def _cmd_perception(args: argparse.Namespace) -> int:
    from evals.perception_bench import run_perception_bench

    _print(run_perception_bench(repeat=args.repeat, seed=args.seed), args.json)
    return 0


def _add_case(cases: Any, name: str, help_text: str, func: Callable[[argparse.Namespace], int]) -> Any:
    p = cases.add_parser(name, help=help_text, description=help_text)
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=func)
    return p


def register(sub: Any) -> None:
    p = sub.add_parser("bench", help="benchmarks with a reference run side by side")
    cases = p.add_subparsers(dest="case", metavar="CASE", required=True)
    w = _add_case(
        cases,
        "world",
        "house env throughput: steps/s with RGB + depth, segmentation cost, reset time "
        "(reference: mujoco.Renderer on the same scenes)",
        _cmd_world,
    )
    w.add_argument("--houses", type=int, default=2, help="generated val_unseen houses to use")
    w.add_argument("--steps", type=int, default=300, help="env steps to time")
    w.add_argument("--seed", type=int, default=0, help="episode and action seed")
    pc = _add_case(
        cases,
        "perception",
        "time per call of the perception backends (descriptor, emulated depth, ground plane, Sim(3) "
        "RANSAC, grounding, oracle detection) beside scikit-image / Open3D / uncached references",
        _cmd_perception,
    )
    pc.add_argument("--repeat", type=int, default=10, help="calls per timing (best of 3)")
    pc.add_argument("--seed", type=int, default=0, help="episode seed")
