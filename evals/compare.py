"""``lgvln compare RUN_A RUN_B``: two evaluation runs on the episodes they share, paired.

Two runs of ``lgvln eval nav`` (two topologies, profiles, variants, ...) over the same episode file
are compared episode by episode: the episodes both finished (matched by episode id and scene), per
rate the difference B - A with a paired bootstrap interval, McNemar's exact test on success, the
2x2 success table and the episodes whose success flipped. Runs over different episode files are
refused: an episode id names the same episode only within one file. The statistics are
:mod:`evals.stats`.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from evals import stats
from evals.rundir import EPISODES_FILE, EpisodeRecord, RunData, load_run


class CompareError(ValueError):
    """Two runs that cannot be compared: no records, different episode files, no shared episode."""


def episode_source(identity: dict[str, Any]) -> dict[str, Any]:
    """What defines a run's episodes in its ``run.json``: the episode file, or the generated split
    (split, houses, episodes per house, generation seed)."""
    run = identity.get("run") or {}
    if identity.get("episodes"):
        return {"episodes": os.path.normpath(str(identity["episodes"]))}
    return {
        "split": run.get("split"),
        "houses": identity.get("houses"),
        "per_house": identity.get("per_house"),
        "episode_seed": identity.get("episode_seed"),
    }


def _same_file(a: str, b: str) -> bool:
    if a == b:
        return True
    pa, pb = Path(a), Path(b)
    return pa.is_file() and pb.is_file() and pa.read_bytes() == pb.read_bytes()


def _describe(source: dict[str, Any]) -> str:
    if "episodes" in source:
        return f"episode file {source['episodes']}"
    return (
        f"generated {source['split']} ({source['houses']} houses x {source['per_house']}, "
        f"seed {source['episode_seed']})"
    )


def check_same_episodes(a: RunData, b: RunData) -> list[str]:
    """Raises :class:`CompareError` when the two runs are over different worlds (the episodes or
    their houses' specs differ, :func:`evals.nav_eval.load_world`; for runs without that digest,
    different episode files or splits); returns notes on what could not be checked."""
    notes = []
    ia, ib = a.identity(), b.identity()
    if ia is not None and ib is not None and ia.get("world") and ib.get("world"):
        wa, wb = ia["world"], ib["world"]
        differ = [k for k in sorted(set(wa) | set(wb)) if wa.get(k) != wb.get(k)]
        if differ:
            what = " and ".join("the episodes" if k == "episodes_blake3" else "the houses" for k in differ)
            raise CompareError(
                f"the runs are over different worlds: {what} of {a.path} ({_describe(episode_source(ia))}) "
                f"and {b.path} ({_describe(episode_source(ib))}) differ; compare runs of one world"
            )
    elif ia is not None and ib is not None:
        old = ", ".join(str(r.path) for r, i in ((a, ia), (b, ib)) if not i.get("world"))
        notes.append(
            f"no world digest in the run.json of {old} (an older run): "
            "the episodes were checked by their source only"
        )
        sa, sb = episode_source(ia), episode_source(ib)
        same = (
            _same_file(sa["episodes"], sb["episodes"]) if "episodes" in sa and "episodes" in sb else sa == sb
        )
        if not same:
            raise CompareError(
                f"the runs are over different episodes: {a.path} over {_describe(sa)}, {b.path} over "
                f"{_describe(sb)}; compare runs of one episode file"
            )
    else:
        missing = ", ".join(str(r.path) for r, i in ((a, ia), (b, ib)) if i is None)
        notes.append(f"no run.json in {missing}: the episodes were checked by split and instruction only")
        if a.run.split != b.run.split:
            raise CompareError(
                f"the runs are over different splits: {a.path} over {a.run.split}, "
                f"{b.path} over {b.run.split}"
            )
    return notes


@dataclass(frozen=True)
class Pairs:
    """The records of two runs on the episodes both finished, in (episode id, scene) order."""

    a: list[EpisodeRecord]
    b: list[EpisodeRecord]
    only_a: list[tuple[int, str]]
    only_b: list[tuple[int, str]]


def pair_records(a: Sequence[EpisodeRecord], b: Sequence[EpisodeRecord]) -> Pairs:
    """Matches records by (episode id, scene id). The same key with another instruction is not the
    same episode: a :class:`CompareError`."""
    by_a = {(r.episode_id, r.scene_id): r for r in a}
    by_b = {(r.episode_id, r.scene_id): r for r in b}
    shared = sorted(set(by_a) & set(by_b))
    for key in shared:
        ra, rb = by_a[key], by_b[key]
        if ra.instruction and rb.instruction and ra.instruction != rb.instruction:
            raise CompareError(
                f"episode {key[0]} ({key[1]}) has different instructions in the two runs: they are over "
                "different episode files"
            )
    return Pairs(
        a=[by_a[k] for k in shared],
        b=[by_b[k] for k in shared],
        only_a=sorted(set(by_a) - set(by_b)),
        only_b=sorted(set(by_b) - set(by_a)),
    )


def compare_records(a: Sequence[EpisodeRecord], b: Sequence[EpisodeRecord]) -> dict[str, Any]:
    """The paired comparison of two runs' records (B - A) on the episodes they share: per rate
    (:data:`evals.stats.METRICS`) both intervals and the difference's; the success table with
    McNemar's p; the flipped episodes."""
    pairs = pair_records(a, b)
    ma = [r.metrics.model_dump() for r in pairs.a]
    mb = [r.metrics.model_dump() for r in pairs.b]
    table = stats.success_table([m["success"] for m in ma], [m["success"] for m in mb])
    flipped = [
        {
            "episode_id": ra.episode_id,
            "scene_id": ra.scene_id,
            "a": _outcome(ra),
            "b": _outcome(rb),
        }
        for ra, rb in zip(pairs.a, pairs.b, strict=True)
        if ra.metrics.success != rb.metrics.success
    ]
    return {
        "episodes": len(pairs.a),
        "only_a": [list(k) for k in pairs.only_a],
        "only_b": [list(k) for k in pairs.only_b],
        "metrics": {m.key: stats.paired_difference(m, ma, mb) for m in stats.METRICS},
        "success_table": table.to_json(),
        "flipped": flipped,
        "method": {
            "confidence": stats.CONFIDENCE,
            "proportions": "Wilson score interval",
            "means": "percentile bootstrap of the mean",
            "difference": "paired percentile bootstrap of the mean difference B - A",
            "resamples": stats.BOOTSTRAP_RESAMPLES,
            "seed": stats.BOOTSTRAP_SEED,
            "success_test": "McNemar exact (two-sided binomial test of the discordant episodes)",
            "within_noise": f"SR, OSR: McNemar p >= {stats.ALPHA:.2f}; the means: the difference's "
            "interval contains 0",
        },
    }


def difference_vs(
    reference: RunData, ref_records: Sequence[EpisodeRecord], run: RunData, records: Sequence[EpisodeRecord]
) -> dict[str, Any]:
    """A table row's paired difference against the table's reference row (``lgvln report``): the
    row minus the reference on their shared episodes, per rate the difference's interval and
    whether it is within noise; the success table; the ids of the flipped episodes. Runs over
    different episode files are a :class:`CompareError`."""
    check_same_episodes(reference, run)
    full = compare_records(ref_records, records)
    return {
        "episodes": full["episodes"],
        "metrics": {
            k: {key: v[key] for key in ("difference", "within_noise", "mcnemar_p") if key in v}
            for k, v in full["metrics"].items()
        },
        "success_table": full["success_table"],
        "flipped": [[f["episode_id"], f["scene_id"]] for f in full["flipped"]],
    }


def _outcome(rec: EpisodeRecord) -> dict[str, Any]:
    return {
        "success": bool(rec.metrics.success > 0),
        "outcome": rec.outcome,
        "distance_to_goal_m": rec.metrics.distance_to_goal,
    }


def _run_json(r: RunData) -> dict[str, Any]:
    return {"path": str(r.path), "name": r.name, "run": r.run.model_dump(), "episodes": len(r.records)}


def load_run_dir(path: Path) -> RunData:
    """A run directory of ``lgvln eval nav``; one without records is a :class:`CompareError`."""
    if not path.is_dir():
        raise CompareError(f"{path} is not a directory (expected an `lgvln eval nav --out` directory)")
    if not (path / EPISODES_FILE).exists():
        raise CompareError(f"{path} has no {EPISODES_FILE}: not an `lgvln eval nav --out` directory")
    run = load_run(path)
    if run is None:
        raise CompareError(f"{path}/{EPISODES_FILE} holds no finished episode yet")
    return run


def compare_runs(a: RunData, b: RunData) -> dict[str, Any]:
    """:func:`compare_records` of two runs over the same episode file, with the runs named."""
    notes = check_same_episodes(a, b)
    result = compare_records(a.records, b.records)
    if result["episodes"] == 0:
        raise CompareError(f"{a.path} and {b.path} share no episode (matched by episode id and scene)")
    if result["only_a"] or result["only_b"]:
        notes.append(
            f"{len(result['only_a'])} episode(s) only in A and {len(result['only_b'])} only in B are left out"
        )
    return {"a": _run_json(a), "b": _run_json(b), **result, "notes": notes}


# ---- text ---------------------------------------------------------------------------------------


def format_value(metric: stats.Metric, value: float) -> str:
    """A rate as shown: percent for fractions, metres for NE."""
    return f"{100.0 * value:.1f}" if metric.percent else f"{value:.2f}"


def format_interval(metric: stats.Metric, iv: dict[str, Any], signed: bool = False) -> str:
    """``estimate [low, high]`` in the metric's display unit."""

    def f(v: float) -> str:
        s = format_value(metric, v)
        if float(s) == 0.0:
            return format_value(metric, 0.0)  # no "-0.0"
        return f"+{s}" if signed and float(s) > 0 else s

    return f"{f(iv['estimate'])} [{f(iv['low'])}, {f(iv['high'])}]"


def summary_intervals_text(ci95: dict[str, dict[str, Any]]) -> str:
    """One line of a summary's ``ci95`` (``lgvln eval nav``'s text output)."""
    n = next(iter(ci95.values()))["episodes"] if ci95 else 0
    parts = [
        f"{m.label.removesuffix(' m')} {format_interval(m, ci95[m.key])}{' %' if m.percent else ' m'}"
        for m in stats.METRICS
        if m.key in ci95
    ]
    return (
        f"95 % intervals over {n} episodes (Wilson for SR / OSR, seeded bootstrap for the means): "
        + ", ".join(parts)
    )


def format_p(p: float) -> str:
    """A p-value with three decimals, small ones in scientific notation (never "0.000")."""
    return f"{p:.3f}" if p >= 0.001 else f"{p:.1e}"


def render_text(result: dict[str, Any]) -> str:
    """The comparison as text (the same numbers as the JSON)."""
    a, b = result["a"], result["b"]
    m = result["method"]
    lines = [
        f"A: {a['name']} ({a['path']}), {a['episodes']} episodes",
        f"B: {b['name']} ({b['path']}), {b['episodes']} episodes",
        f"{result['episodes']} shared episodes (matched by episode id and scene). Rates in %, NE in m; "
        f"{int(100 * m['confidence'])} % intervals: Wilson for SR / OSR, bootstrap for means; B - A: paired "
        f"bootstrap ({m['resamples']} resamples, seed {m['seed']}).",
        "",
    ]
    rows = [["metric", "A", "B", "B - A", ""]]
    for metric in stats.METRICS:
        d = result["metrics"][metric.key]
        verdict = "within noise" if d["within_noise"] else "beyond noise"
        if "mcnemar_p" in d:
            verdict += f" (McNemar p = {format_p(d['mcnemar_p'])})"
        rows.append(
            [
                metric.label,
                format_interval(metric, d["a"]),
                format_interval(metric, d["b"]),
                format_interval(metric, d["difference"], signed=True),
                verdict,
            ]
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    t = result["success_table"]
    lines += [
        "",
        "Success, episode by episode:",
        f"  {'':12} {'B success':>10} {'B failure':>10}",
        f"  {'A success':12} {t['both']:>10} {t['a_only']:>10}",
        f"  {'A failure':12} {t['b_only']:>10} {t['neither']:>10}",
        f"  discordant {t['a_only'] + t['b_only']}: McNemar exact p = {format_p(t['mcnemar_p'])}",
        "",
    ]
    flipped = result["flipped"]
    lines.append(f"Flipped episodes ({len(flipped)}):" if flipped else "No episode flipped.")
    for f in flipped:
        a_text, b_text = _outcome_text(f["a"]), _outcome_text(f["b"])
        lines.append(f"  {f['episode_id']:>6} {f['scene_id']}: A {a_text}; B {b_text}")
    lines += [f"note: {n}" for n in result.get("notes", [])]
    return "\n".join(lines)


def _outcome_text(o: dict[str, Any]) -> str:
    verdict = "success" if o["success"] else "failure"
    return f"{verdict} ({o['outcome']}, {o['distance_to_goal_m']:.2f} m to goal)"
