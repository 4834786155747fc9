"""Starting the runs a report is missing (graph/README.md §1; evals/report.py): which of the paper's
entries have no run directory and the ``lgvln eval nav`` run that fills one."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from evals.report_tables import ALL_ENTRIES, Entry, ReportError, match
from evals.rundir import RunData, find_runs, run_dir_name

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
