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
import math
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from evals import stats
from evals.compare import CompareError, difference_vs
from evals.metrics import aggregate
from evals.rundir import OUTCOMES, EpisodeRecord, RunData, find_runs, run_dir_name


class ReportError(ValueError):
    """Runs that cannot be read or started: a bad record, a missing evaluation runner."""


# ---- what the tables hold -----------------------------------------------------------------------


@dataclass(frozen=True)
class Entry:
    """One row of a table: the run it reads (profile None: any profile, mono preferred)."""

    label: str
    agent: str
    profile: str | None
    variant: str = "default"
    note: str = ""

    def start_profile(self) -> str | None:
        """The profile a missing run starts with: the entry's; the frontier baseline maps with the
        default (mono) geometry; the other baselines have none."""
        return self.profile or ("mono" if self.agent == "frontier" else None)


SENSES = {
    "lgvln/mono": "RGB (emulated monocular depth, own pose by registration) + simulator labels",
    "lgvln/hybrid": "RGB (emulated monocular depth) + simulator pose + simulator labels",
    "lgvln/oracle": "simulator depth + pose + segmentation",
    "frontier": "the graph's map and planner from {profile} geometry, no language",
    "forward": "collision flag only (no vision, no language)",
    "random": "nothing (VLN-CE action prior)",
    "follower": "privileged shortest path (simulator geodesic field and pose)",
}


def senses(agent: str, profile: str | None) -> str:
    """What an agent perceives, for the main table's sensing column."""
    if agent == "lgvln":
        return SENSES.get(f"lgvln/{profile}", f"profile {profile}")
    text = SENSES.get(agent, "")
    return text.format(profile=profile or "its")


MAIN_ENTRIES = (
    Entry("LG-VLN (mono)", "lgvln", "mono"),
    Entry("LG-VLN (oracle)", "lgvln", "oracle"),
    Entry("frontier", "frontier", None),
    Entry("forward", "forward", None),
    Entry("random", "random", None),
    Entry("follower", "follower", None),
)
ABLATION_ENTRIES = (
    Entry("Full LG-VLN", "lgvln", "mono", "default", "1.0 / 1.0"),
    Entry("w/o descriptor value", "lgvln", "mono", "beta_a=0", "0.0 / 1.0"),
    Entry("w/o relevance value", "lgvln", "mono", "beta_b=0", "1.0 / 0.0"),
)
GEOMETRY_ENTRIES = (
    Entry("Oracle", "lgvln", "oracle", "default", "GT depth / GT pose"),
    Entry("Hybrid", "lgvln", "hybrid", "default", "Pred. depth / GT pose"),
    Entry("Ours (mono)", "lgvln", "mono", "default", "Pred. depth / Pred. pose"),
)
ALL_ENTRIES = (*MAIN_ENTRIES, *ABLATION_ENTRIES, *GEOMETRY_ENTRIES)
#: the navigation tables: their entries and the row every other row is compared with
TABLES: dict[str, tuple[tuple[Entry, ...], str]] = {
    "main_results": (MAIN_ENTRIES, "LG-VLN (mono)"),
    "ablation": (ABLATION_ENTRIES, "Full LG-VLN"),
    "geometry_ablation": (GEOMETRY_ENTRIES, "Ours (mono)"),
}

#: the paper's numbers (R2R-CE val-unseen, 550 episodes) beside ours: SR, SPL, OSR, NE
PAPER_NAV: dict[tuple[str, str | None, str], dict[str, float]] = {
    ("lgvln", "mono", "default"): {"sr": 21.3, "spl": 12.1, "osr": 29.5, "ne_m": 7.85},
    ("lgvln", "oracle", "default"): {"sr": 24.9, "spl": 17.7, "ne_m": 6.80},
    ("lgvln", "hybrid", "default"): {"sr": 24.2, "spl": 15.2, "ne_m": 7.04},
    ("lgvln", "mono", "beta_a=0"): {"sr": 3.0, "spl": 2.1, "osr": 7.8, "ne_m": 8.70},
    ("lgvln", "mono", "beta_b=0"): {"sr": 12.0, "spl": 9.3, "osr": 16.2, "ne_m": 8.92},
}


def match(entry: Entry, runs: Sequence[RunData]) -> RunData | None:
    """The run an entry reads: same agent and variant, and the entry's profile (any when None,
    the mono run preferred, then the profile-free one, then the first in name order)."""
    same = [r for r in runs if r.run.agent == entry.agent and r.run.variant == entry.variant]
    if entry.profile is not None:
        same = [r for r in same if r.run.profile == entry.profile]
    if not same:
        return None
    rank = {"mono": 0, None: 1}
    return sorted(same, key=lambda r: (rank.get(r.run.profile, 2), r.name))[0]


# ---- tables -------------------------------------------------------------------------------------


def metrics_of(records: Iterable[EpisodeRecord]) -> dict[str, float]:
    """Means of the records' metrics (:func:`evals.metrics.aggregate`) in the table's keys."""
    agg = aggregate(r.metrics for r in records)
    return {
        "episodes": agg["episodes"],
        "sr": agg["success"],
        "spl": agg["spl"],
        "osr": agg["oracle_success"],
        "ne_m": agg["distance_to_goal"],
        "ndtw": agg["ndtw"],
        "sdtw": agg["sdtw"],
        "steps_mean": agg["steps_taken"],
        "path_length_m": agg["path_length"],
    }


@dataclass
class Table:
    """One table: rows of metrics over a common episode set, and notes on what was missing."""

    name: str
    rows: list[dict[str, Any]] = field(default_factory=list)
    episode_ids: list[int] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    reference: str | None = None  # the row the others are compared with (its label)

    def to_json(self) -> dict[str, Any]:
        return {
            "rows": self.rows,
            "episode_ids": self.episode_ids,
            "notes": self.notes,
            "reference": self.reference,
        }


def episode_set_note(found: Sequence[tuple[Entry, RunData]], common: set[tuple[int, str]]) -> list[str]:
    """Notes for the runs whose episode sets differ from the common set."""
    sets = {e.label: r.episode_keys for e, r in found}
    if len({frozenset(s) for s in sets.values()}) <= 1:
        return []
    notes = [
        f"episode sets differ: the table uses the {len(common)} episodes common to all rows "
        f"({', '.join(f'{label}: {len(s)}' for label, s in sets.items())})"
    ]
    for label, s in sets.items():
        extra = sorted(s - common)
        if extra:
            shown = ", ".join(f"{i} ({scene})" for i, scene in extra[:10]) + (
                " ..." if len(extra) > 10 else ""
            )
            notes.append(f"{label}: {len(extra)} episode(s) not in every run left out ({shown})")
    return notes


def build_table(
    name: str, entries: Sequence[Entry], runs: Sequence[RunData], reference: str | None = None
) -> Table:
    """Rows of ``entries`` read from ``runs`` over the episodes every found run finished, each with
    its 95 % intervals (``ci95``); with ``reference`` (an entry's label) every other row also has its
    paired difference from that row (``difference``, :func:`evals.compare.difference_vs`)."""
    table = Table(name, reference=reference)
    found = []
    for e in entries:
        r = match(e, runs)
        if r is None:
            table.notes.append(
                f"{e.label}: no run of agent {e.agent!r} profile {e.profile} variant {e.variant!r}"
            )
            continue
        found.append((e, r))
        twins = [x for x in runs if x.key == r.key and x is not r]
        if twins:
            dirs = ", ".join(str(x.path) for x in [r, *twins])
            table.notes.append(
                f"{e.label}: {len(twins) + 1} runs of {r.name} ({dirs}); the row reads {r.path}"
            )
    if not found:
        return table
    common = set.intersection(*(r.episode_keys for _, r in found))
    table.notes.extend(episode_set_note(found, common))
    splits = sorted({r.run.split for _, r in found})
    if len(splits) > 1:
        table.notes.append(f"the rows come from different splits: {', '.join(splits)}")
    if not common:
        table.notes.append("no episode is common to all rows: each row uses its own episodes")
    table.episode_ids = sorted(i for i, _ in common)
    used: dict[str, tuple[RunData, list[EpisodeRecord]]] = {}
    for e, r in found:
        recs = [x for x in r.records if (x.episode_id, x.scene_id) in common] if common else r.records
        row: dict[str, Any] = {
            "label": e.label,
            "agent": r.run.agent,
            "profile": r.run.profile,
            "variant": r.run.variant,
            "run": str(r.path),
            "senses": senses(r.run.agent, r.run.profile),
            "setting": e.note,
            **metrics_of(recs),
            "ci95": stats.rate_intervals([x.metrics.model_dump() for x in recs]),
        }
        paper = PAPER_NAV.get((e.agent, e.profile, e.variant))
        if paper is not None:
            row["paper"] = paper
        table.rows.append(row)
        used[e.label] = (r, recs)
    add_differences(table, used)
    return table


def add_differences(table: Table, used: dict[str, tuple[RunData, list[EpisodeRecord]]]) -> None:
    """Every row's paired difference from the table's reference row, and a note per row on which
    differences are within noise."""
    if table.reference is None or table.reference not in used:
        if table.reference is not None:
            table.notes.append(f"no {table.reference} row: no differences against it")
        return
    ref_run, ref_recs = used[table.reference]
    for row in table.rows:
        if row["label"] == table.reference:
            continue
        run, recs = used[row["label"]]
        try:
            diff = difference_vs(ref_run, ref_recs, run, recs)
        except CompareError as exc:
            table.notes.append(f"{row['label']}: no paired difference from {table.reference}: {exc}")
            continue
        row["difference"] = diff
        noisy = [m.label for m in stats.METRICS if not diff["metrics"][m.key]["within_noise"]]
        n = diff["episodes"]
        if noisy:
            rest = "" if len(noisy) == len(stats.METRICS) else "; the other differences are within noise"
            table.notes.append(
                f"{row['label']} vs {table.reference} on {n} paired episodes: beyond noise for "
                f"{', '.join(noisy)}{rest}"
            )
        else:
            table.notes.append(
                f"{row['label']} vs {table.reference} on {n} paired episodes: every difference is within "
                "noise (McNemar p >= 0.05 for SR / OSR, 95 % interval containing 0 for the means)"
            )


def outcome_kind(rec: EpisodeRecord) -> str:
    """success (the metric, whatever the outcome: an agent out of budget also ends with STOP), stop
    far from goal, budget, unrecoverable, error (or the unknown outcome named)."""
    if rec.metrics.success > 0:
        return "success"
    if rec.outcome == "stop":
        return "stop far from goal"
    return rec.outcome if rec.outcome in OUTCOMES else f"other: {rec.outcome}"


def failure_detail(rec: EpisodeRecord) -> str:
    """A failed episode's cause in more detail: how it ended, whether it ever came within the
    success radius (oracle success), and how many sub-instructions the agent judged complete."""
    kind = outcome_kind(rec)
    if kind == "error":
        return f"error: {(rec.error or 'unknown')[:60]}"
    near = "passed within the success radius" if rec.metrics.oracle_success > 0 else "never within the radius"
    subs = ""
    if rec.subs_total:
        done = rec.subs_done or 0
        subs = ", all sub-instructions judged done" if done >= rec.subs_total else ", sub-instructions left"
    return f"{kind} ({near}{subs})"


def run_labels(runs: Sequence[RunData]) -> list[str]:
    """A label per run, in order: its name (:attr:`RunData.name`), followed by its directory when
    another run has the same name (two runs of one agent, profile and variant stay two rows)."""
    names = Counter(r.name for r in runs)
    return [r.name if names[r.name] == 1 else f"{r.name} ({r.path})" for r in runs]


def failure_causes(runs: Sequence[RunData]) -> dict[str, dict[str, Any]]:
    """Per run (keyed by :func:`run_labels`): how its episodes ended (success, STOP far from the
    goal, budget, unrecoverable, error) and the failed episodes' detailed causes (:func:`failure_detail`)."""
    out: dict[str, dict[str, Any]] = {}
    for label, r in zip(run_labels(runs), runs, strict=True):
        kinds = Counter(outcome_kind(rec) for rec in r.records)
        details = Counter(failure_detail(rec) for rec in r.records if outcome_kind(rec) != "success")
        out[label] = {"episodes": len(r.records), **dict(kinds), "details": dict(details.most_common())}
    return out


def biggest_failures(causes: dict[str, dict[str, Any]], prefix: str = "lgvln-", top: int = 3) -> list[str]:
    """The most frequent detailed failure causes over the graph agent's runs, most frequent first."""
    total: Counter[str] = Counter()
    for name, c in causes.items():
        if name.startswith(prefix):
            total.update(c["details"])
    return [f"{k}: {v}" for k, v in total.most_common(top)]


# ---- runtime ------------------------------------------------------------------------------------

#: the paper's modules (Table runtime) and the traced tools that are ours for each
RUNTIME_MODULES: tuple[tuple[str, tuple[str, ...], str], ...] = (
    ("depth + points (VGGT row)", ("geometry.",), "every frame"),
    ("Sim(3) registration + scale", ("perception.register", "perception.ground_scale"), "every frame"),
    ("dense descriptor (CleanDIFT row)", ("descriptor.",), "every frame"),
    ("detection + segmentation (Grounding DINO + SAM 2 row)", ("detect.",), "perception events"),
    ("image-text relevance (BLIP-2 ITM row)", ("relevance.", "region."), "perception events"),
    (
        "value fusion + reprojection",
        ("graph.value_fusion", "rust_tools.reproject_depth"),
        "perception events",
    ),
    (
        "map fusion + planning (GTM + FMM row)",
        ("rust_tools.GlobalMap.integrate", "rust_tools.GlobalMap.plan"),
        "every step",
    ),
    ("world render + step", ("env.",), "every step"),
)
PAPER_RUNTIME_MS = {
    "depth + points (VGGT row)": "178",
    "dense descriptor (CleanDIFT row)": "179",
    "detection + segmentation (Grounding DINO + SAM 2 row)": "602",
    "image-text relevance (BLIP-2 ITM row)": "52-72",
    "map fusion + planning (GTM + FMM row)": "86",
}


def runtime_table(trace_files: Sequence[Path]) -> dict[str, Any]:
    """Per tool (``lgvln trace --summary``'s table over all threads) and per paper module."""
    from graph import tracing

    spans = [s for f in trace_files for s in tracing.read_jsonl(f)]
    per_tool = tracing.tool_summary(spans)
    steps = len({(s.episode, s.step) for s in spans if s.subgraph == "navigation"})
    modules = []
    for label, prefixes, when in RUNTIME_MODULES:
        tools = [t for t in per_tool if t.startswith(prefixes)]
        calls = sum(per_tool[t]["count"] for t in tools)
        total = sum(per_tool[t]["total_ms"] for t in tools)
        modules.append(
            {
                "module": label,
                "tools": sorted(tools),
                "when": when,
                "calls": calls,
                "total_ms": total,
                "ms_per_call": total / calls if calls else None,
                "ms_per_step": total / steps if steps else None,
                "paper_ms": PAPER_RUNTIME_MS.get(label),
            }
        )
    return {"threads": len(trace_files), "navigation_steps": steps, "modules": modules, "tools": per_tool}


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


# ---- starting missing runs ----------------------------------------------------------------------


@dataclass(frozen=True)
class StartOptions:
    """How missing runs are started: the episodes (generated split) and the worker processes."""

    split: str = "val_unseen"
    houses: int = 2
    per_house: int = 3
    workers: int = 1
    max_actions: int | None = None


#: starts one (agent, profile, variant) run into a directory; the default calls evals.nav_eval
Starter = Callable[[Entry, Path, StartOptions], None]


def start_with_nav_eval(entry: Entry, out: Path, opts: StartOptions) -> None:
    """Runs the missing entry with ``lgvln eval nav``'s entry point, in this process."""
    try:
        from evals import nav_eval
    except ImportError as exc:
        raise ReportError(
            f"cannot start the missing run {entry.label}: evals.nav_eval is unavailable ({exc})"
        ) from None
    run = getattr(nav_eval, "run_nav_eval", None)
    if run is None:
        raise ReportError("evals.nav_eval has no run_nav_eval(...) entry point to start missing runs with")
    run(
        agent=entry.agent,
        profile=entry.start_profile() or "mono",  # ignored by the profile-free baselines
        variant=entry.variant,
        split=opts.split,
        houses=opts.houses,
        per_house=opts.per_house,
        workers=opts.workers,
        out=out,
        max_actions=opts.max_actions,
    )


def missing_entries(runs: Sequence[RunData]) -> list[Entry]:
    """The distinct table entries no run answers."""
    out: list[Entry] = []
    seen = set()
    for e in ALL_ENTRIES:
        key = (e.agent, e.profile, e.variant)
        if key in seen:
            continue
        seen.add(key)
        if match(e, runs) is None:
            out.append(e)
    return out


def ensure_runs(
    root: Path, opts: StartOptions, starter: Starter | None, log: Callable[[str], None]
) -> list[RunData]:
    """The runs under ``root``, after starting every missing entry with ``starter`` (when given)."""
    runs = find_runs(root)
    if starter is None:
        return runs
    for e in missing_entries(runs):
        out = root / run_dir_name(e.agent, e.start_profile(), e.variant)
        log(f"starting {e.label} ({e.agent}, profile {e.start_profile()}, {e.variant}) into {out}")
        starter(e, out, opts)
    return find_runs(root)


# ---- the report ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class ReportOptions:
    out: Path
    runs: Path | None = None
    start: StartOptions = StartOptions()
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


# ---- markdown -----------------------------------------------------------------------------------


def _pct(v: Any) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100.0 * float(v):.1f}"


def _num(v: Any, digits: int = 2) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{float(v):.{digits}f}"


def _md_table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def _paper(row: dict[str, Any], key: str) -> str:
    p = row.get("paper") or {}
    return "-" if key not in p else (f"{p[key]:.2f}" if key == "ne_m" else f"{p[key]:.1f}")


def _ci(row: dict[str, Any], key: str) -> str:
    """`` [low, high]`` of a row's 95 % interval in the table's units ('' when there is none)."""
    iv = (row.get("ci95") or {}).get(key)
    if iv is None or math.isnan(iv["low"]):
        return ""
    fmt = _num if key == "ne_m" else _pct
    return f" [{fmt(iv['low'])}, {fmt(iv['high'])}]"


#: the differences a table row shows against its reference (all of them are in report.json)
DIFFERENCE_COLUMNS = ("sr", "spl", "ne_m")


def _difference_cell(row: dict[str, Any]) -> str:
    diff = row.get("difference")
    if diff is None:
        return "-"
    from evals.compare import format_interval, format_p

    by_key = {m.key: m for m in stats.METRICS}
    parts = []
    for key in DIFFERENCE_COLUMNS:
        d = diff["metrics"][key]
        text = f"{by_key[key].label} {format_interval(by_key[key], d['difference'], signed=True)}"
        if "mcnemar_p" in d:
            text += f" (McNemar p {format_p(d['mcnemar_p'])})"
        parts.append(text)
    beyond = [by_key[k].label for k in DIFFERENCE_COLUMNS if not diff["metrics"][k]["within_noise"]]
    return ", ".join(parts) + (f": beyond noise for {', '.join(beyond)}" if beyond else ": within noise")


def _nav_section(
    title: str, table: dict[str, Any], sensing: bool, setting: str | None, versus: str | None = None
) -> list[str]:
    lines = [f"## {title}", ""]
    n = len(table["episode_ids"])
    lines.append(
        f"This table stands on {n} episodes (common to its rows). SR, SPL, OSR, nDTW, sDTW in %, NE in "
        "metres; 95 % intervals in square brackets (Wilson for SR and OSR, seeded bootstrap for the "
        "means); paper values (550 episodes) in parentheses."
    )
    if versus and any(r["label"] == table.get("reference") for r in table["rows"]):
        lines.append(
            f"Differences are row - {table['reference']} on the paired episodes, with a paired bootstrap "
            "95 % interval, and McNemar's exact test for SR and OSR; 'within noise' when the test does "
            "not reject (p >= 0.05) or, for the means, when the interval contains 0."
        )
    lines.append("")
    header = ["agent", *([setting] if setting else []), *(["senses"] if sensing else [])]
    header += ["episodes", "SR", "SPL", "OSR", "NE m", "nDTW", "sDTW"]
    if versus:
        header.append(f"difference vs {versus}, 95 % CI")
    rows = []
    for r in table["rows"]:
        cells = [r["label"], *([r["setting"]] if setting else []), *([r["senses"]] if sensing else [])]
        cells += [
            f"{int(r['episodes'])}",
            f"{_pct(r['sr'])}{_ci(r, 'sr')} ({_paper(r, 'sr')})",
            f"{_pct(r['spl'])}{_ci(r, 'spl')} ({_paper(r, 'spl')})",
            f"{_pct(r['osr'])}{_ci(r, 'osr')} ({_paper(r, 'osr')})",
            f"{_num(r['ne_m'])}{_ci(r, 'ne_m')} ({_paper(r, 'ne_m')})",
            f"{_pct(r['ndtw'])}{_ci(r, 'ndtw')}",
            f"{_pct(r['sdtw'])}{_ci(r, 'sdtw')}",
        ]
        if versus:
            cells.append("reference" if r["label"] == table.get("reference") else _difference_cell(r))
        rows.append(cells)
    lines += _md_table(header, rows)
    lines += [""] + [f"- {note}" for note in table["notes"]]
    return [*lines, ""]


def _runtime_section(rt: dict[str, Any]) -> list[str]:
    lines = ["## Runtime per module (Table runtime)", ""]
    if not rt["threads"]:
        return [*lines, "No traces found (the runtime table needs the mono graph agent's run).", ""]
    lines.append(
        f"From {rt['threads']} traced threads of run {rt['run']} ({rt['navigation_steps']} navigation steps)."
    )
    lines.append("")
    rows = [
        [
            m["module"],
            m["when"],
            str(m["calls"]),
            _num(m["ms_per_call"]),
            _num(m["ms_per_step"]),
            m["paper_ms"] or "-",
        ]
        for m in rt["modules"]
    ]
    lines += _md_table(["module", "runs on", "calls", "ms/call", "ms/step", "paper ms/call"], rows)
    lines += ["", "Per tool:", ""]
    tools = sorted(rt["tools"].items(), key=lambda kv: -kv[1]["total_ms"])
    lines += _md_table(
        ["tool", "count", "total ms", "p50 ms", "p95 ms"],
        [
            [t, str(s["count"]), _num(s["total_ms"], 1), _num(s["p50_ms"]), _num(s["p95_ms"])]
            for t, s in tools
        ],
    )
    return [*lines, ""]


def _perception_section(p: dict[str, Any]) -> list[str]:
    return _depth_section(p) + _pose_section(p)


def _depth_section(p: dict[str, Any]) -> list[str]:
    d = p["depth"]
    lines = ["## Depth (Tables depth_metrics, depth_metrics_decomp)", ""]
    if "error" in d:
        return [*lines, f"Not computed: {d['error']}", ""]
    lines += [
        f"Emulated monocular depth on {d['episodes']} {p['split']} episodes, {d['frames']} frames "
        f"(at most {p['max_frames']} per episode; {d['episodes_without_scale']} without a valid s0).",
        "",
    ]
    cols = ("absrel_s0", "rmse_m", "mae_m", "silog", "pearson")
    rows = [[stat, *(_num(d[c][stat], 4) for c in cols)] for stat in ("mean", "median", "std", "p25", "p75")]
    lines += _md_table(["", "AbsRel", "RMSE m", "MAE m", "SILog", "Pearson"], rows)
    lines.append("")
    decomp = ("absrel_s0", "absrel_med", "absrel_s0_near", "absrel_med_near")
    rows = [[stat, *(_num(d[c][stat], 4) for c in decomp)] for stat in ("mean", "median", "p25", "p75")]
    lines += _md_table(["", "AbsRel_s0", "AbsRel_med", "AbsRel_s0 <5 m", "AbsRel_med <5 m"], rows)
    lines += ["", "ours / paper (mean, median):", ""]
    lines += [
        f"- {k}: {_num(d[k]['mean'], 4)} / {ref['mean']:.4f}, {_num(d[k]['median'], 4)} / {ref['median']:.4f}"
        for k, ref in p["paper_depth"].items()
    ]
    from evals.perception_eval import depth_range_warnings

    warnings = depth_range_warnings(d)
    if warnings:
        lines += ["", f"**{warnings[0]}**", "", *(f"- {w.strip()}" for w in warnings[1:])]
    return [*lines, ""]


def _pose_section(p: dict[str, Any]) -> list[str]:
    pose = p["pose"]
    lines = ["## Pose (Table pose_metrics)", ""]
    if "error" in pose:
        return [*lines, f"Not computed: {pose['error']}", ""]
    lines.append(f"Our mono registration on the same {pose['episodes']} episodes.")
    lines.append("")
    rows = []
    for key, label in (("without_filter", "w/o descriptor filter"), ("with_filter", "w/ descriptor filter")):
        r, ref = pose[key], p["paper_pose"][key]
        rows.append(
            [
                label,
                f"{_num(r['ate_rmse_m'], 3)} ({ref['ate_rmse_m']:.3f})",
                f"{_num(r['rte_rmse_m'], 3)} ({ref['rte_rmse_m']:.3f})",
                _pct(r["failed_share"]),
            ]
        )
    lines += _md_table(["mode", "ATE RMSE m (paper)", "RTE RMSE m (paper)", "failed registrations %"], rows)
    return [*lines, ""]


def _failure_section(causes: dict[str, dict[str, Any]], biggest: list[str]) -> list[str]:
    lines = ["## How episodes ended (failure causes)", ""]
    kinds = ["success", "stop far from goal", "budget", "unrecoverable", "error"]
    kinds += sorted({k for c in causes.values() for k in c if k not in (*kinds, "episodes", "details")})
    rows = [[name, str(c["episodes"]), *(str(c.get(k, 0)) for k in kinds)] for name, c in causes.items()]
    lines += _md_table(["run", "episodes", *kinds], rows)
    if biggest:
        lines += ["", "Biggest failure causes of the graph agent (all its runs):", ""]
        lines += [f"{i}. {b}" for i, b in enumerate(biggest, start=1)]
    return [*lines, ""]


def render_markdown(report: dict[str, Any]) -> str:
    """The report as markdown (the same numbers as report.json)."""
    lines = ["# LG-VLN report", "", f"Runs under `{report['root']}`:", ""]
    lines += [f"- {r['name']}: {r['episodes']} episodes ({r['path']})" for r in report["runs"]] or ["- none"]
    lines.append("")
    lines += _nav_section(
        "Main results (Table main_results)", report["main_results"], True, None, "LG-VLN (mono)"
    )
    lines += _nav_section(
        "Fusion ablation (Table ablation)", report["ablation"], False, "beta_a / beta_b", "full"
    )
    lines += _nav_section(
        "Geometry ablation (Table geometry_ablation)",
        report["geometry_ablation"],
        False,
        "depth / pose",
        "mono",
    )
    lines += _runtime_section(report["runtime"])
    if "perception" in report:
        lines += _perception_section(report["perception"])
    lines += _failure_section(report["failure_causes"], report["biggest_failures"])
    figs = report.get("figures") or {}
    if figs:
        lines += ["## Figures", ""]
        for kind, paths in figs.items():
            if kind == "notes":
                continue
            lines += [f"![{kind}]({p})" for p in paths] + [""]
        lines += [f"- note: {n}" for n in figs.get("notes", [])]
        lines.append("")
    return "\n".join(lines)
