"""The runtime table of ``lgvln report`` (graph/README.md §1; evals/report.py, Table runtime):
milliseconds per module and step from the traces of the mono graph agent, beside the paper's
figures."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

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
