"""The navigation tables of ``lgvln report`` (graph/README.md §1; evals/report.py): which runs fill
which row (the paper's entries and what each agent senses), per-row metrics over the episodes common
to a table, paired differences, and how the episodes ended (failure causes)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from evals import stats
from evals.compare import CompareError, difference_vs
from evals.metrics import aggregate
from evals.rundir import OUTCOMES, EpisodeRecord, RunData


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
