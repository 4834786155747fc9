"""``lgvln bench graph``: what the LangGraph machinery costs per decision step.

One real episode (oracle profile, generated house) runs with the SQLite store in each
checkpoint granularity. Per navigation step: the wall time between the step's parent updates,
minus the time inside traced tool and perception calls (the union of their spans, so nested
spans count once) = the graph overhead (LangGraph scheduling, state merging, checkpoint writes,
our glue). Checkpoint sizes come from the checkpoint table; database bytes per step include the
content-addressed map tiles and value caches.
"""

from __future__ import annotations

import itertools
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from evals.agent import RunSpec, build_runner
from graph import tracing
from graph.runner import thread_config
from graph.state import initial_state
from graph.store import CheckpointStore


def _union_ms(intervals: list[tuple[float, float]]) -> float:
    total, end = 0.0, -1.0
    for a, b in sorted(intervals):
        if b <= end:
            continue
        total += b - max(a, end)
        end = b
    return total * 1e3


def run_graph_case(granularity: str, max_actions: int, episode_id: int = 1) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "bench.db"
        store = CheckpointStore(db)
        spec = RunSpec(
            episode_id=episode_id,
            profile="oracle",
            max_actions=max_actions,
            granularity="node" if granularity == "node" else "step",
        )
        runner, ep = build_runner(spec, store)
        mem = tracing.MemoryRecorder(capacity=1_000_000)
        tracer = tracing.Tracer([mem])
        tracing.set_tracer(tracer)
        runner.ctx.tracer = tracer
        runner._prepare(None)
        state = initial_state(str(ep.episode_id), ep.instruction.instruction_text, ep.episode_id)
        chain = runner.topology.subgraphs["navigation"]
        last_node = "navigation" if granularity == "step" else f"navigation.{chain[-1]}"
        marks: list[float] = []
        cfg = thread_config("bench")
        for chunk in runner.graph.stream(state, cfg, context=runner.ctx, stream_mode="updates"):
            if last_node in chunk or any(k.startswith("initialization") for k in chunk):
                marks.append(time.time())
        spans = [(s.started_unix_s, s.started_unix_s + s.duration_ms / 1e3) for s in mem.spans]
        over = []
        for a, b in itertools.pairwise(marks):
            inside = [(max(x, a), min(y, b)) for x, y in spans if y > a and x < b]
            over.append((b - a) * 1e3 - _union_ms(inside))
        sizes = [
            int(r[0])
            for r in store.conn.execute(
                "SELECT LENGTH(checkpoint) + LENGTH(metadata) FROM checkpoints WHERE thread_id = 'bench'"
            )
        ]
        store.conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        steps = max(1, len(marks) - 1)
        db_bytes = db.stat().st_size
        store.close()
    return {
        "overhead_ms_per_step": statistics.median(over) if over else float("nan"),
        "overhead_ms_p95": sorted(over)[int(0.95 * (len(over) - 1))] if over else float("nan"),
        "checkpoint_bytes_median": float(statistics.median(sizes)) if sizes else float("nan"),
        "checkpoints": float(len(sizes)),
        "db_bytes_per_step": db_bytes / steps,
        "steps": float(steps),
    }


def run_graph_bench(max_actions: int = 40) -> dict[str, Any]:
    """The default (one checkpoint per step) mode at the top level, per-node mode under ``per_node``."""
    out: dict[str, Any] = run_graph_case("step", max_actions)
    out["per_node"] = run_graph_case("node", max_actions)
    return out
