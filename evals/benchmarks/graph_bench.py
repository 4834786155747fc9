"""``lgvln bench graph``: what the LangGraph machinery costs per decision step.

One real episode (oracle profile, generated house) runs with the SQLite store in each
checkpoint granularity. Per navigation step: the wall time between the step's parent updates,
minus the time inside traced tool and perception calls (the union of their spans, so nested
spans count once) = the graph overhead (LangGraph scheduling, state merging, checkpoint writes,
our glue, the map commit). Checkpoint sizes come from the checkpoint table; database bytes per
step include the content-addressed map tiles and value caches.

The reference run beside it, in the same process: the LangGraph floor, the same parent graph and
navigation chain (same node count, retry policies, granularity, SQLite store and a real state of the
episode) with nodes that only rewrite the keys they declare. ``overhead - floor`` is what our own
code adds per step; the ratio ``overhead / floor`` is printed with it.
"""

from __future__ import annotations

import itertools
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from langgraph.graph import END, START, StateGraph

from evals.agent import RunSpec, build_runner
from graph import tracing
from graph.runner import thread_config
from graph.state import AgentState, initial_state
from graph.store import CheckpointStore


def _union_ms(intervals: list[tuple[float, float]]) -> float:
    total, end = 0.0, -1.0
    for a, b in sorted(intervals):
        if b <= end:
            continue
        total += b - max(a, end)
        end = b
    return total * 1e3


def run_graph_case(granularity: str, max_actions: int, episode_id: int = 1) -> dict[str, Any]:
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
        runner.ctx.tracer = tracer
        state = initial_state(str(ep.episode_id), ep.instruction.instruction_text, ep.episode_id)
        chain = runner.topology.subgraphs["navigation"]
        last_node = "navigation" if granularity == "step" else f"navigation.{chain[-1]}"
        marks: list[float] = []
        cfg = thread_config("bench")
        for chunk in runner.graph.stream(state, cfg, context=runner.ctx, stream_mode="updates"):
            if last_node in chunk or any(k.startswith("initialization") for k in chunk):
                marks.append(time.time())
        # tool and model calls only: the node / step spans cover the whole step
        spans = [(s.started_unix_s, s.started_unix_s + s.duration_ms / 1e3) for s in mem.spans if s.is_call]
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
        final_state = runner.graph.get_state(cfg).values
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
        "final_state": final_state,
    }


def _rewrite_node(keys: frozenset[str]) -> Any:
    def run(state: AgentState) -> dict[str, Any]:
        return {k: state[k] for k in keys if k in state}  # type: ignore[literal-required]

    return run


def _floor_graph(chain: list[str], granularity: str, steps: int, store: CheckpointStore) -> Any:
    """The navigation loop of ``steps`` steps with no-op nodes (see the module docstring)."""
    from graph.nodes import default_library

    library = default_library()

    def last(state: AgentState) -> dict[str, Any]:
        return {"step": state["step"] + 1}

    def route(state: AgentState) -> str:
        return END if state["step"] >= steps else "loop"

    parent: StateGraph[AgentState, None, AgentState, AgentState] = StateGraph(AgentState)
    target: StateGraph[AgentState, None, AgentState, AgentState] = parent
    if granularity == "step":
        target = StateGraph(AgentState)
    names = [f"navigation.{n}" for n in chain]
    for n, name in zip(chain, names, strict=True):
        spec = library.nodes[n]
        target.add_node(name, _rewrite_node(spec.writes), retry_policy=spec.retry)
    target.add_node("navigation.end", last)
    for a, b in itertools.pairwise([*names, "navigation.end"]):
        target.add_edge(a, b)
    if granularity == "step":
        target.add_edge(START, names[0])
        target.add_edge("navigation.end", END)
        parent.add_node("navigation", target.compile(checkpointer=False))
        first, end = "navigation", "navigation"
    else:
        first, end = names[0], "navigation.end"
    parent.add_edge(START, first)
    parent.add_conditional_edges(end, route, {"loop": first, END: END})
    return parent.compile(checkpointer=store.saver)


def run_floor_case(granularity: str, state: AgentState, steps: int) -> float:
    """Median ms per step of the no-op navigation loop from ``state`` (a real episode state)."""
    chain = _navigation_chain()
    with tempfile.TemporaryDirectory() as tmp:
        store = CheckpointStore(Path(tmp) / "floor.db")
        graph = _floor_graph(chain, granularity, int(state["step"]) + steps, store)
        last_node = "navigation" if granularity == "step" else "navigation.end"
        marks = [time.time()]
        cfg = thread_config("floor")
        for chunk in graph.stream(state, cfg, stream_mode="updates"):
            if last_node in chunk:
                marks.append(time.time())
        store.close()
    per = [(b - a) * 1e3 for a, b in itertools.pairwise(marks)][1:]
    return statistics.median(per) if per else float("nan")


def _navigation_chain() -> list[str]:
    from graph.nodes import default_topology

    return list(default_topology().subgraphs["navigation"])


def run_graph_bench(max_actions: int = 40) -> dict[str, Any]:
    """The default (one checkpoint per step) mode at the top level, per-node mode under ``per_node``;
    each with the LangGraph floor measured right after it."""
    out: dict[str, Any] = {"machine_load_1min_start": os.getloadavg()[0], "cpus": os.cpu_count()}
    for granularity, key in (("step", None), ("node", "per_node")):
        case: dict[str, Any] = run_graph_case(granularity, max_actions)
        state = case.pop("final_state")
        # the floor is measured right after the real run, on the same (shared) machine
        floor = run_floor_case(granularity, state, int(case["steps"]))
        case["langgraph_floor_ms_per_step"] = floor
        case["own_code_ms_per_step"] = case["overhead_ms_per_step"] - floor
        case["overhead_over_floor"] = case["overhead_ms_per_step"] / floor
        if key is None:
            out.update(case)
        else:
            out[key] = case
    return out
