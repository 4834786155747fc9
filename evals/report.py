"""``lgvln report``: the paper's tables (§Experiments) from real evaluation runs, as markdown and JSON.

A run is one directory written by ``lgvln eval nav --out DIR`` (one agent, profile and variant):
``episodes.jsonl`` (one record per finished episode), ``summary.json``, the graph agent's SQLite
checkpoints and, beside them, the JSONL traces of every thread (``<db>.traces/<thread>.jsonl``).
A report root holds several run directories (``ROOT/<agent>-<profile>-<variant>/``).

Tables (every number is a mean over the per-episode records of the episodes common to the rows
of that table; when the runs' episode sets differ the table says so):

* main results (Table main_results): SR / SPL / OSR / NE / nDTW / sDTW per agent, with what each
  agent senses;
* fusion ablation (Table ablation): beta_a / beta_b = 1/1, 0/1, 1/0 of the mono graph agent;
* geometry ablation (Table geometry_ablation): the oracle, hybrid and mono profiles;
* runtime per module (Table runtime) from the traces of the mono graph agent;
* depth and pose (Tables depth_metrics, depth_metrics_decomp, pose_metrics) from
  :mod:`evals.perception_eval` on a few val_seen episodes;
* failure causes: per agent, how its episodes ended (outcome and success of the records).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from evals.report_markdown import render_markdown
from evals.report_runtime import runtime_table
from evals.report_start import Starter, StartOptions, ensure_runs, missing_entries, start_with_nav_eval
from evals.report_tables import (
    MAIN_ENTRIES,
    TABLES,
    Entry,
    ReportError,
    biggest_failures,
    build_table,
    failure_causes,
    match,
)

__all__ = [
    "MAIN_ENTRIES",
    "Entry",
    "ReportError",
    "ReportOptions",
    "StartOptions",
    "Starter",
    "build_report",
    "build_table",
    "ensure_runs",
    "failure_causes",
    "missing_entries",
    "perception_tables",
    "render_markdown",
    "runtime_table",
    "start_with_nav_eval",
]


# ---- depth and pose -----------------------------------------------------------------------------


def perception_tables(episodes: int, max_frames: int, seed: int = 0) -> dict[str, Any]:
    """``lgvln eval depth`` and ``lgvln eval pose`` on ``episodes`` val_seen episodes."""
    import rust_tools
    from evals.perception_eval import (
        PAPER_DEPTH,
        PAPER_POSE,
        evaluate_depth,
        evaluate_pose,
        rendered_episodes,
    )
    from graph.config import AgentConfig

    config = AgentConfig()
    eps = list(rendered_episodes("val_seen", episodes, config, max_frames, seed))
    out: dict[str, Any] = {"split": "val_seen", "max_frames": max_frames}
    for key, fn in (("depth", evaluate_depth), ("pose", evaluate_pose)):
        try:
            out[key] = fn(eps, config)
        except (rust_tools.RustToolsError, ValueError) as exc:
            # e.g. too few frames for a Sim(3) alignment: the other tables still get written
            out[key] = {"error": f"{type(exc).__name__}: {exc}"}
    return {**out, "paper_depth": PAPER_DEPTH, "paper_pose": PAPER_POSE}


# ---- the report ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class ReportOptions:
    out: Path
    runs: Path | None = None
    start: StartOptions = field(default_factory=StartOptions)
    start_missing: bool = True
    perception_episodes: int = 2
    perception_frames: int = 30
    figures: bool = True
    navi_steps: tuple[int, ...] = (20,)
    trajectory_episodes: int = 4

    @property
    def root(self) -> Path:
        return self.runs if self.runs is not None else self.out / "runs"


def import_models_before_gl() -> None:
    """Imports torch's model stack before any OpenGL context exists in the process: the report
    renders frames (depth tables, figures) and then builds graph agents, whose sentence embedder
    imports transformers; in that order triton's lazy import crashes the interpreter (see
    tests/conftest.py)."""
    import sentence_transformers  # noqa: F401
    import transformers.modeling_utils  # noqa: F401


def build_report(
    opts: ReportOptions, starter: Starter | None = start_with_nav_eval, log: Callable[[str], None] = print
) -> dict[str, Any]:
    """Finds (and starts) the runs, computes every table, draws the figures, writes report.md/json."""
    import_models_before_gl()
    runs = ensure_runs(opts.root, opts.start, starter if opts.start_missing else None, log)
    if not runs:
        raise ReportError(
            f"no runs under {opts.root} (episodes.jsonl files); run `lgvln eval nav` or drop --no-start"
        )
    tables = {
        name: build_table(name, entries, runs, reference) for name, (entries, reference) in TABLES.items()
    }
    report: dict[str, Any] = {
        "root": str(opts.root),
        "runs": [{"name": r.name, "path": str(r.path), "episodes": len(r.records)} for r in runs],
        **{k: t.to_json() for k, t in tables.items()},
    }
    lg = match(Entry("", "lgvln", "mono"), runs) or next((r for r in runs if r.run.agent == "lgvln"), None)
    report["runtime"] = {
        "run": None if lg is None else lg.name,
        **runtime_table([] if lg is None else lg.trace_files()),
    }
    causes = failure_causes(runs)
    report["failure_causes"] = causes
    report["biggest_failures"] = biggest_failures(causes)
    if opts.perception_episodes > 0:
        log(f"depth and pose on {opts.perception_episodes} val_seen episodes ...")
        report["perception"] = perception_tables(opts.perception_episodes, opts.perception_frames)
    if opts.figures:
        from evals.figures import FigureOptions, draw_report_figures

        figure_opts = FigureOptions(
            out=opts.out,
            split=opts.start.split,
            houses=opts.start.houses,
            per_house=opts.start.per_house,
            navi_steps=opts.navi_steps,
            trajectory_episodes=opts.trajectory_episodes,
        )
        report["figures"] = draw_report_figures(runs, lg, figure_opts, log)
    opts.out.mkdir(parents=True, exist_ok=True)
    (opts.out / "report.json").write_text(
        json.dumps(report, indent=2, allow_nan=True) + "\n", encoding="utf-8"
    )
    (opts.out / "report.md").write_text(render_markdown(report), encoding="utf-8")
    return report
