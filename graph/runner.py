"""Runs, resumes, forks and inspects episodes on the compiled graph with a checkpoint store.

A thread is one episode run. Its checkpoints live in the store's SQLite file (LangGraph's own
SqliteSaver); the thread's metadata (which episode, profile, topology) is kept beside them so that
``resume`` can rebuild the environment. What a checkpoint refers to but does not contain (the Rust
map, the environment's agent state, the registration pipeline) is restored by the graph itself at
the start of every subgraph run whose state the context is not at (``graph.builder``), so the
plain LangGraph calls (``invoke(None, config)`` from any checkpoint, ``update_state`` then
``invoke``) resume and fork exactly too; the runner adds the checks and the thread metadata.

One process runs a thread at a time: ``start``, ``resume`` and ``fork`` hold the thread's lease in
the store while they run (:meth:`CheckpointStoreBase.lease`). A resume drops the trace spans the
killed attempt wrote after the checkpoint it resumes from: the steps it runs again are traced once.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from langchain_core.runnables import RunnableConfig
from langgraph.constants import START
from langgraph.types import StateSnapshot

from graph import tracing
from graph.builder import Granularity, build_graph, prepare_context
from graph.context import RunContext
from graph.state import STATE_KEYS, AgentState, initial_state, validate_updates
from graph.store import CheckpointStoreBase, StoreError
from graph.topology import GRAPH_KEYS, NodeLibrary, Topology

#: LangGraph's recursion limit must exceed the number of parent steps of the longest episode
RECURSION_LIMIT = 100_000


class RunError(RuntimeError):
    """A thread that cannot be run, resumed or forked (unknown, finished, or inconsistent)."""


@dataclass(frozen=True)
class HistoryRow:
    """One checkpoint of a thread, oldest first."""

    checkpoint_id: str
    step: int
    subgraph: str | None  # the subgraph that runs next (None when the episode is finished)
    node: str | None  # the node that runs next (per-node granularity) or the subgraph
    sub_instruction: int
    pose: list[float]
    phase: str
    signal: str | None = None  # what the subgraph run that wrote this checkpoint concluded

    def to_json(self) -> dict[str, Any]:
        return {
            "checkpoint_id": self.checkpoint_id,
            "step": self.step,
            "subgraph": self.subgraph,
            "node": self.node,
            "sub_instruction": self.sub_instruction,
            "pose": self.pose,
            "phase": self.phase,
            "signal": self.signal,
        }


def thread_config(thread: str, checkpoint_id: str | None = None) -> RunnableConfig:
    conf: dict[str, Any] = {"thread_id": thread}
    if checkpoint_id is not None:
        conf["checkpoint_id"] = checkpoint_id
    return {"configurable": conf, "recursion_limit": RECURSION_LIMIT}


class EpisodeRunner:
    """The compiled graph bound to one context and one store."""

    def __init__(
        self,
        ctx: RunContext,
        store: CheckpointStoreBase,
        topology: Topology,
        library: NodeLibrary,
        granularity: Granularity = "step",
        inspect: bool = False,
    ) -> None:
        self.ctx = ctx
        self.store = store
        self.topology = topology
        self.library = library
        self.granularity = granularity
        self.graph = build_graph(topology, library, store.saver, granularity, inspect=inspect)

    @classmethod
    def inspector(
        cls,
        store: CheckpointStoreBase,
        topology: Topology,
        library: NodeLibrary,
        granularity: Granularity = "step",
    ) -> EpisodeRunner:
        """A runner for reading threads only (history, state, maps): no context, nodes never run
        (``library``: for the routes' outcomes; plugin nodes need not be in it)."""
        self = cls.__new__(cls)
        self.ctx = None  # type: ignore[assignment]
        self.store = store
        self.topology = topology
        self.library = library
        self.granularity = granularity
        self.graph = build_graph(topology, library, store.saver, granularity, inspect=True)
        return self

    # ---- thread metadata ------------------------------------------------------------------------
    def save_thread_meta(self, thread: str, meta: dict[str, Any]) -> None:
        self.store.set_meta(f"thread:{thread}", json.dumps(meta, sort_keys=True))

    def thread_meta(self, thread: str) -> dict[str, Any]:
        return load_thread_meta(self.store, thread)

    # ---- running --------------------------------------------------------------------------------
    def start(
        self, thread: str, episode_id: str, instruction: str, seed: int, meta: dict[str, Any]
    ) -> AgentState:
        with self.store.lease(thread):
            if self.graph.get_state(thread_config(thread)).values:
                raise RunError(
                    f"thread {thread!r} already exists in {self.store.location}; use resume or a new thread"
                )
            self.save_thread_meta(thread, meta)
            state = initial_state(episode_id, instruction, seed)
            out = self.graph.invoke(state, thread_config(thread), context=self.ctx)
        return _as_state(out)

    def resume(self, thread: str) -> AgentState:
        """Finishes an interrupted thread; a finished thread returns its final state unchanged."""
        with self.store.lease(thread):
            return self._resume(thread)

    def _resume(self, thread: str) -> AgentState:
        snap = self.graph.get_state(thread_config(thread))
        if not snap.values and not due_nodes(snap):
            raise RunError(f"thread {thread!r} has no checkpoints in {self.store.location}")
        if not due_nodes(snap):
            return _as_state(snap.values)
        snap = self._step_boundary(thread, snap)
        self._drop_spans_after(snap)
        if _has_stored_writes(snap):
            # the interrupted step had stored some of its writes: resume from a copy of the
            # checkpoint (LangGraph's fork), where the step runs again in full against the restored
            # environment; resuming in place would hand the stored writes back without re-acting
            snap = self.graph.get_state(self.graph.update_state(snap.config, None, as_node="__copy__"))
        out = self.graph.invoke(None, {**snap.config, "recursion_limit": RECURSION_LIMIT}, context=self.ctx)
        return _as_state(out)

    def fork(self, thread: str, checkpoint_id: str, updates: dict[str, Any], new_thread: str) -> AgentState:
        """Starts ``new_thread`` from a checkpoint of ``thread`` with ``updates`` applied, and runs it."""
        unknown = set(updates) - STATE_KEYS
        if unknown:
            raise RunError(f"unknown state keys {sorted(unknown)}; known: {', '.join(sorted(STATE_KEYS))}")
        owned = sorted(set(updates) & (GRAPH_KEYS - {"signal"}))
        if owned:
            route = self.topology.routes.get(self._fork_subgraph())
            outs = f" ({', '.join(route.on)})" if route else ""
            raise RunError(
                f"{', '.join(owned)} is written by the graph itself; to change where the episode goes "
                f"after the checkpoint, set signal to an outcome of the route after "
                f"{self._fork_subgraph()}{outs}"
            )
        try:
            updates = validate_updates(updates)
        except ValueError as exc:
            raise RunError(f"bad --set: {exc}") from None
        signal = updates.get("signal")
        route = self.topology.routes.get(self._fork_subgraph())
        if signal is not None and route is not None and signal not in route.on:
            raise RunError(
                f"bad --set: signal {signal!r} is no outcome of the route after {self._fork_subgraph()} "
                f"({', '.join(route.on)})"
            )
        with self.store.lease(new_thread):
            return self._fork(thread, checkpoint_id, updates, new_thread)

    def _fork(self, thread: str, checkpoint_id: str, updates: dict[str, Any], new_thread: str) -> AgentState:
        if self.graph.get_state(thread_config(new_thread)).values:
            raise RunError(f"thread {new_thread!r} already exists; pick a new --thread")
        snap = self.graph.get_state(thread_config(thread, checkpoint_id))
        if not snap.values:
            raise RunError(f"checkpoint {checkpoint_id!r} of thread {thread!r} not found")
        snap = self._step_boundary(thread, snap)
        due = due_nodes(snap)
        if not due:
            raise RunError("that checkpoint is the end of the episode; fork from an earlier one")
        values = {**self._values_before_tasks(snap), **updates}
        if due[0].split(".")[0] in (self.topology.entry, "initialization") or not values.get(
            "sub_instructions"
        ):
            raise RunError("that checkpoint precedes navigation; start a new thread instead of forking")
        # everything that can refuse the forked state runs before the new thread is written: the
        # restoration the graph does at its first node (map, environment, registration pipeline)
        try:
            with tracing.using(self.ctx.tracer):
                prepare_context(self.ctx, values)
        except (ValueError, TypeError, KeyError) as exc:
            raise RunError(
                f"the forked state cannot be restored ({sorted(updates)}): {_first_line(exc)}"
            ) from None
        parent = {"thread": thread, "checkpoint_id": checkpoint_id}
        meta = {**self.thread_meta(thread), "forked_from": parent}
        self.save_thread_meta(new_thread, meta)
        fork_cfg = thread_config(new_thread)
        fork_cfg["metadata"] = {"forked_from": parent}  # LangGraph keeps it in the checkpoint's metadata
        cfg = self.graph.update_state(fork_cfg, values, as_node=self._fork_source())
        out = self.graph.invoke(None, {**cfg, "recursion_limit": RECURSION_LIMIT}, context=self.ctx)
        return _as_state(out)

    # ---- inspection -----------------------------------------------------------------------------
    def history(self, thread: str) -> list[HistoryRow]:
        snaps = list(self.graph.get_state_history(thread_config(thread)))
        if not snaps:
            raise RunError(f"thread {thread!r} has no checkpoints in {self.store.location}")
        rows = []
        for s in reversed(snaps):
            if not s.values:
                continue
            v = s.values
            due = due_nodes(s)
            nxt = due[0] if due else None
            sub = nxt.split(".")[0] if nxt else None
            rows.append(
                HistoryRow(
                    checkpoint_id=str(s.config["configurable"]["checkpoint_id"]),
                    step=int(v.get("step", 0)),
                    subgraph=sub,
                    node=nxt,
                    sub_instruction=int(v.get("active_index", 0)),
                    pose=list(v.get("T_body_to_world", [])),
                    phase=str(v.get("phase", "")),
                    signal=self._outcome(v),
                )
            )
        return rows

    def _outcome(self, values: dict[str, Any]) -> str | None:
        """The outcome the run that wrote a checkpoint ended with (its router's default when no node
        set a signal); None for a subgraph without a route."""
        route = self.topology.routes.get(str(values.get("phase")))
        if route is None:
            return values.get("signal")
        spec = self.library.routers.get(route.router)
        return values.get("signal") or (spec.default if spec else None)

    def snapshots(self, thread: str) -> Iterator[StateSnapshot]:
        return self.graph.get_state_history(thread_config(thread))

    # ---- internals ------------------------------------------------------------------------------
    def _fork_subgraph(self) -> str:
        return "navigation" if "navigation" in self.topology.routes else next(iter(self.topology.routes))

    def _fork_source(self) -> str:
        """The node a fork's state is written as: the end of navigation, whose router sends the
        episode wherever the (edited) signal says, exactly as the uninterrupted run would."""
        sg = self._fork_subgraph()
        if self.granularity == "step":
            return sg
        return f"{sg}.{self.topology.subgraphs[sg][-1]}"

    def _values_before_tasks(self, snap: StateSnapshot) -> AgentState:
        """The state a checkpoint itself holds. ``snap.values`` also has the stored writes of the
        checkpoint's tasks applied (the state after them, while ``snap`` says they are still due)."""
        if not _has_stored_writes(snap):
            return _as_state(snap.values)
        saved = self.store.saver.get_tuple(snap.config)
        if saved is None:
            raise RunError(f"checkpoint {snap.config['configurable'].get('checkpoint_id')} vanished")
        channels = saved.checkpoint["channel_values"]
        return _as_state({k: v for k, v in channels.items() if k in STATE_KEYS})

    def _step_boundary(self, thread: str, snap: StateSnapshot) -> StateSnapshot:
        """With per-node checkpoints, the latest checkpoint at or before ``snap`` where a subgraph
        starts (a resume then re-runs the interrupted step from its first node)."""
        if self.granularity == "step":
            return snap
        starts = {START, *(f"{sg}.{chain[0]}" for sg, chain in self.topology.subgraphs.items() if chain)}
        cur: StateSnapshot | None = snap
        while cur is not None:
            due = due_nodes(cur)
            if not due or due[0] in starts:
                return cur
            parent = cur.parent_config
            cur = self.graph.get_state(parent) if parent else None
        raise RunError(f"thread {thread!r} has no checkpoint at a step boundary")

    def _drop_spans_after(self, snap: StateSnapshot) -> None:
        """Drops the trace spans written after the checkpoint a resume starts from (the killed
        attempt's work past it, which runs again). The checkpoint's time and the spans' come from
        the clock of the process that wrote both."""
        if not snap.created_at:
            return
        cut = datetime.fromisoformat(snap.created_at).timestamp()
        recorders = self.ctx.tracer.recorders
        done: set[int] = set()
        for rec in recorders:
            if isinstance(rec, tracing.JsonlRecorder) and id(rec) not in done:
                done.add(id(rec))
                rec.drop_after(cut)


def _first_line(exc: Exception) -> str:
    """One line of an error: a pydantic validation error by its first field and message."""
    from pydantic import ValidationError

    if isinstance(exc, ValidationError) and exc.errors():
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"])
        more = f" (and {exc.error_count() - 1} more)" if exc.error_count() > 1 else ""
        return f"{exc.title}.{where}: {err['msg']}{more}"
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def due_nodes(snap: StateSnapshot) -> tuple[str, ...]:
    """The nodes a checkpoint still has to run. LangGraph's ``snap.next`` leaves out a task whose
    writes were stored before the process died (the checkpoint after it was not): the thread then
    looks finished while it is not. Its task list still names it; :meth:`EpisodeRunner.resume`
    then runs it again from a copy of the checkpoint, against the environment restored to it."""
    return tuple(t.name for t in snap.tasks) or tuple(snap.next)


def _has_stored_writes(snap: StateSnapshot) -> bool:
    """Whether some task due at the checkpoint finished (or failed) and stored its writes."""
    return any(t.result is not None or t.error is not None for t in snap.tasks)


def load_thread_meta(store: CheckpointStoreBase, thread: str) -> dict[str, Any]:
    raw = store.meta(f"thread:{thread}")
    if raw is None:
        known = ", ".join(store.threads()) or "none"
        raise RunError(f"unknown thread {thread!r} in {store.location} (threads: {known})")
    try:
        meta = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise StoreError(f"metadata of thread {thread!r} is corrupt: {exc}") from exc
    if not isinstance(meta, dict):
        raise StoreError(f"metadata of thread {thread!r} is not an object")
    return meta


def _as_state(values: Any) -> AgentState:
    if not isinstance(values, dict):
        raise RunError(f"graph returned {type(values).__name__}, expected the state mapping")
    return values  # type: ignore[return-value]
