"""``lgvln bench``: micro-benchmarks that run ours and a reference side by side in one process.

``lgvln bench tools`` covers the Rust tools: ``fmm`` (fmm_distance vs scikit-fmm), ``ransac``
(ransac_sim3 vs Open3D, from ``evals.benchmarks.ransac_case``) and ``step`` (one whole
mapping-and-planning step vs the numpy/scipy/scikit-fmm/scikit-image reference). Each case is a
function returning flat ``{key: float}``; the JSON output prefixes the keys with the case name
(``fmm.ratio``). ``lgvln bench graph`` measures the LangGraph overhead per step and ``lgvln bench
store`` the checkpoint store's bytes per step and episode (map deltas vs whole tiles). Other groups
add their own subcommand with a ``_register_NAME(bench_sub)``
function listed in ``SUBCOMMANDS``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
from collections.abc import Callable
from typing import Any

CaseFn = Callable[[int, int], dict[str, float]]


def _fmm_case(seed: int, repeats: int) -> dict[str, float]:
    from evals.benchmarks.fmm_case import run_fmm_case

    return run_fmm_case(seed=seed, repeats=repeats)


def _ransac_case(seed: int, repeats: int) -> dict[str, float]:
    from evals.benchmarks import ransac_case

    result: dict[str, float] = ransac_case.run_ransac_case(seed=seed, repeats=repeats)
    return result


def _step_case(seed: int, repeats: int) -> dict[str, float]:
    from evals.benchmarks.step_case import run_step_case

    return run_step_case(seed=seed, repeats=repeats)


#: case name -> (function, module that must exist for the case to run)
TOOL_CASES: dict[str, tuple[CaseFn, str]] = {
    "fmm": (_fmm_case, "evals.benchmarks.fmm_case"),
    "ransac": (_ransac_case, "evals.benchmarks.ransac_case"),
    "step": (_step_case, "evals.benchmarks.step_case"),
}


def run_tool_cases(names: list[str], seed: int, repeats: int) -> tuple[dict[str, float], dict[str, str]]:
    """Runs the named cases; returns (flat ``case.key`` results, ``case`` -> reason skipped)."""
    results: dict[str, float] = {}
    skipped: dict[str, str] = {}
    for name in names:
        fn, module = TOOL_CASES[name]
        if importlib.util.find_spec(module) is None:
            skipped[name] = f"{module} is not available yet"
            continue
        for key, value in fn(seed, repeats).items():
            results[f"{name}.{key}"] = float(value)
    return results, skipped


def _print_table(results: dict[str, float], skipped: dict[str, str]) -> None:
    cases: dict[str, dict[str, float]] = {}
    for key, value in results.items():
        case, _, field = key.partition(".")
        cases.setdefault(case, {})[field] = value
    for case, fields in cases.items():
        head = f"{case}: ours {fields['ours_ms']:.2f} ms, reference {fields['ref_ms']:.2f} ms"
        print(f"{head}, ratio {fields['ratio']:.1f}x")
        for field, value in fields.items():
            if field not in {"ours_ms", "ref_ms", "ratio"}:
                print(f"  {field:28s} {value:.4g}")
    for case, reason in skipped.items():
        print(f"{case}: skipped ({reason})")


def _cmd_tools(args: argparse.Namespace) -> int:
    names = args.cases or list(TOOL_CASES)
    results, skipped = run_tool_cases(names, args.seed, args.repeats)
    if args.json:
        out: dict[str, Any] = dict(results)
        if skipped:
            out["skipped"] = skipped
        print(json.dumps(out, indent=2))
    else:
        _print_table(results, skipped)
    return 0


def _register_tools(bench_sub: Any) -> None:
    p = bench_sub.add_parser(
        "tools",
        help="rust_tools vs reference implementations: fmm, ransac, step",
        description="Runs ours and a reference on identical inputs in one process and prints "
        "per-case median times, the ratio (reference / ours) and accuracy.",
    )
    p.add_argument("--cases", nargs="+", choices=sorted(TOOL_CASES), help="cases to run (default: all)")
    p.add_argument("--repeats", type=int, default=9, help="timed repetitions per case (median reported)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the generated inputs")
    p.add_argument("--json", action="store_true", help="print flat JSON (keys like fmm.ratio)")
    p.set_defaults(func=_cmd_tools)


#: one function per ``lgvln bench`` subcommand; other groups append theirs here
SUBCOMMANDS: list[Callable[[Any], None]] = [_register_tools]


def register(sub: Any) -> None:
    p = sub.add_parser("bench", help="micro-benchmarks: ours vs a reference, side by side")
    bench_sub = p.add_subparsers(dest="bench_command", metavar="BENCH", required=True)
    for add in SUBCOMMANDS:
        add(bench_sub)


def _cmd_graph(args: argparse.Namespace) -> int:
    from evals.benchmarks.graph_bench import run_graph_bench

    out = run_graph_bench(max_actions=args.max_actions)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    for mode, d in (("step (default)", out), ("per_node", out["per_node"])):
        print(
            f"{mode:15s} overhead {d['overhead_ms_per_step']:.2f} ms/step (p95 {d['overhead_ms_p95']:.2f}), "
            f"checkpoint {d['checkpoint_bytes_median'] / 1024:.1f} KB median, "
            f"{d['db_bytes_per_step'] / 1024:.1f} KB of database per step, "
            f"{int(d['checkpoints'])} checkpoints; LangGraph floor {d['langgraph_floor_ms_per_step']:.2f} "
            f"ms/step (overhead / floor {d['overhead_over_floor']:.2f})"
        )
    return 0


def _register_graph(bench_sub: Any) -> None:
    p = bench_sub.add_parser(
        "graph",
        help="LangGraph overhead per decision step and checkpoint sizes, per step vs per node",
        description="Runs one real episode per checkpoint granularity with the SQLite store and "
        "reports the graph overhead per step (wall time minus traced tool time), checkpoint sizes and "
        "database growth.",
    )
    p.add_argument("--max-actions", type=int, default=40, help="action budget of the benchmark episode")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_cmd_graph)


SUBCOMMANDS.append(_register_graph)


def _cmd_store(args: argparse.Namespace) -> int:
    from evals.benchmarks.store_bench import run_store_bench

    out = run_store_bench(max_actions=args.max_actions, episode_id=args.episode, profile=args.profile)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    steps = out["steps"]
    print(
        f"store per episode ({out['profile']}, {steps:.0f} steps): "
        f"ours {out['ours_bytes_per_episode'] / 1e6:.2f} MB, "
        f"reference (whole tiles) {out['ref_bytes_per_episode'] / 1e6:.2f} MB, ratio {out['ratio']:.1f}x; "
        f"per step {out['ours_bytes_per_step'] / 1024:.1f} KB vs {out['ref_bytes_per_step'] / 1024:.1f} KB"
    )
    print(
        f"fork at step {out['fork_step']:.0f}: map restore {out['ours_restore_ms']:.1f} ms "
        f"(reference {out['ref_restore_ms']:.1f} ms), fork to the end {out['fork_s']:.1f} s, "
        f"same actions {bool(out['fork_same_actions'])}"
    )
    return 0


def _register_store(bench_sub: Any) -> None:
    p = bench_sub.add_parser(
        "store",
        help="checkpoint store bytes per step and episode, map deltas vs whole tiles; fork from the middle",
        description="Runs one real episode with the SQLite store and reports its bytes per step and per "
        "episode beside the same store with whole tiles (the reference), the map restore time on both from "
        "the middle of the episode, and a fork from there that must repeat the episode's actions.",
    )
    p.add_argument("--max-actions", type=int, default=150, help="action budget (default: the paper's 150)")
    p.add_argument("--episode", type=int, default=1, help="generated episode id")
    p.add_argument("--profile", choices=["oracle", "mono"], default="oracle", help="perception profile")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_cmd_store)


SUBCOMMANDS.append(_register_store)


def _print_flat(result: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(result, indent=2))
        return
    for key, value in result.items():
        print(f"{key:44s} {value:.4g}" if isinstance(value, float) else f"{key:44s} {value}")


def _cmd_world(args: argparse.Namespace) -> int:
    from evals.datasets.generate import generate_split
    from evals.world.bench import run_world_bench

    if args.houses <= 0:
        raise ValueError(f"houses must be positive, got {args.houses}")
    episodes = generate_split("val_unseen", args.houses, 2, seed=args.seed).episodes
    _print_flat(run_world_bench(episodes, steps=args.steps, seed=args.seed), args.json)
    return 0


def _register_world(bench_sub: Any) -> None:
    text = (
        "house env throughput: steps/s with RGB + depth, segmentation cost, reset time "
        "(reference: mujoco.Renderer on the same scenes)"
    )
    p = bench_sub.add_parser("world", help=text, description=text)
    p.add_argument("--houses", type=int, default=2, help="generated val_unseen houses to use")
    p.add_argument("--steps", type=int, default=300, help="env steps to time")
    p.add_argument("--seed", type=int, default=0, help="episode and action seed")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_cmd_world)


def _cmd_perception(args: argparse.Namespace) -> int:
    from evals.perception_bench import run_perception_bench

    _print_flat(run_perception_bench(repeat=args.repeat, seed=args.seed), args.json)
    return 0


def _register_perception(bench_sub: Any) -> None:
    text = (
        "time per call of the perception backends (descriptor, emulated depth, ground plane, Sim(3) "
        "RANSAC, grounding, oracle detection) beside scikit-image / Open3D / uncached references"
    )
    p = bench_sub.add_parser("perception", help=text, description=text)
    p.add_argument("--repeat", type=int, default=10, help="calls per timing (best of 3)")
    p.add_argument("--seed", type=int, default=0, help="episode seed")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_cmd_perception)


SUBCOMMANDS.extend([_register_world, _register_perception])
