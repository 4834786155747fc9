"""The markdown of ``lgvln report`` (graph/README.md §1; evals/report.py): the report's JSON
rendered as tables."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

from evals import stats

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
