"""Compiles a :class:`~graph.topology.Topology` into the LangGraph parent graph, with the nodes and
routers of an explicit :class:`~graph.topology.NodeLibrary` (``graph.nodes.default_library()``).

Default granularity (``"step"``): the parent graph has one node per subgraph, each a compiled
subgraph with ``checkpointer=False``, so the checkpointer writes one checkpoint per decision step
and a resume re-runs at most one step. ``"node"`` inlines every subgraph node into the parent so
each node gets its own checkpoint (for debugging; a resume then rewinds to the start of the step).
After each subgraph the parent routes with the topology's table: the subgraph's router turns the
run's ``signal`` into an outcome, the table names the next subgraph; a subgraph without a route
ends the episode.

Every node runs inside a wrapper that

- finds the run's :class:`~graph.context.RunContext` (``runtime.context``, or a
  :class:`ContextProvider` for a graph served without one, e.g. by the Agent Server);
- at the start of a subgraph run, brings the context to the state it starts from when it is not
  there already (a resume, a fork, LangGraph time travel, another thread): the map from the state's
  manifest, the environment's agent state, the registration pipeline (:func:`prepare_context`); then
  clears the step values and sets ``phase`` / ``signal`` / ``came_from``;
- holds the node to its declaration: it sees only the state keys it reads, may return only the
  keys it writes and the signals it emits, and reads or gives only its declared step values;
- makes the context's tracer the active one (``graph.tracing.using``: every tool call goes to
  it) and opens the trace spans episode -> step -> subgraph -> node around the node on it.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from collections.abc import Callable, Hashable, Mapping
from typing import Any, Literal, Protocol

from langgraph.checkpoint.base import BaseCheckpointSaver
from langgraph.graph import END, START, StateGraph
from langgraph.graph.state import CompiledStateGraph
from langgraph.runtime import Runtime
from langgraph.types import Command

from graph import tracing
from graph.context import RunCaches, RunContext
from graph.state import STATE_KEYS, AgentState
from graph.topology import NodeLibrary, NodeSpec, Topology, TopologyError, check_topology

Granularity = Literal["step", "node"]


class ContextProvider(Protocol):
    """Makes (or finds) the run context of a graph run that was not handed one (a served graph:
    the Agent Server passes only JSON-like settings as the context)."""

    def __call__(self, state: Mapping[str, Any], runtime: Runtime[Any]) -> RunContext: ...


class UndeclaredStateError(TopologyError):
    """A node read or wrote a state key, or set a signal, that its ``@node`` does not declare."""


class _StateView(dict):  # type: ignore[type-arg]
    """The state as one node sees it: only the keys it declares reading."""

    __slots__ = ("_spec",)

    def __init__(self, state: Mapping[str, Any], spec: NodeSpec) -> None:
        super().__init__({k: state[k] for k in spec.reads if k in state})
        self._spec = spec

    def __missing__(self, key: str) -> Any:
        if key in self._spec.reads:
            raise KeyError(key)
        raise UndeclaredStateError(
            f"node {self._spec.name} reads state key {key!r} without declaring it (@node(reads=...))"
        )

    def get(self, key: str, default: Any = None) -> Any:
        if key not in self._spec.reads:
            self.__missing__(key)
        return super().get(key, default)

    def __contains__(self, key: object) -> bool:
        if key not in self._spec.reads:
            self.__missing__(str(key))
        return super().__contains__(key)


def state_digest(thread: str | None, values: Mapping[str, Any]) -> str:
    """What identifies a state a context can be at: the thread and a digest of the state's values."""
    doc = json.dumps({k: values[k] for k in sorted(values) if k in STATE_KEYS}, sort_keys=True, default=repr)
    return f"{thread}:{hashlib.blake2b(doc.encode(), digest_size=16).hexdigest()}"


def prepare_context(ctx: RunContext, values: Mapping[str, Any] | None) -> None:
    """Restores what a state refers to but does not contain: the Rust map (from the manifest hash),
    the environment's agent state (images then re-render) and the registration pipeline."""
    from graph.mapstore import restore_map
    from graph.nodes.pipeline_state import restore_geometry_state

    ctx.step.clear()
    ctx.caches = RunCaches()
    ctx.synced = None
    manifest = values.get("map_manifest") if values else None
    restore_map(ctx, ctx.store, manifest)
    env_state = (values.get("env_state") if values else None) or ctx.start_env_state
    if env_state:
        ctx.env.set_agent_state(env_state)
    if values and values.get("geometry_state"):
        restore_geometry_state(ctx, values)  # type: ignore[arg-type]


def _thread_of(runtime: Runtime[Any]) -> str | None:
    info = runtime.execution_info
    return None if info is None else info.thread_id


def _wrap(
    topo: Topology, subgraph: str, index: int, spec: NodeSpec, provider: ContextProvider | None
) -> Callable[[AgentState, Runtime[Any]], Any]:
    chain = topo.subgraphs[subgraph]
    first, last = index == 0, index == len(chain) - 1
    ends_episode = subgraph not in topo.routes
    allowed = spec.writes

    def run(state: AgentState, runtime: Runtime[Any]) -> Any:
        if isinstance(runtime.context, RunContext):
            ctx = runtime.context
        elif provider is not None:
            ctx = provider(state, runtime)
        else:
            raise TopologyError("this graph needs a RunContext as its context (graph.context.RunContext)")
        with tracing.using(ctx.tracer):  # the run's one tracer, where every tool call goes
            return run_node(ctx, state, runtime)

    def run_node(ctx: RunContext, state: AgentState, runtime: Runtime[Any]) -> Any:
        thread = _thread_of(runtime)
        tracer = ctx.tracer
        entry: dict[str, Any] = {}
        if first:
            if ctx.synced != state_digest(thread, state):
                prepare_context(ctx, state)
            ctx.synced = None  # in flight until the run's last node returns
            ctx.step.clear()
            prev = state.get("phase")
            entry = {
                "phase": subgraph,
                "signal": None,
                "came_from": None if prev in (None, "start") else [str(prev), state.get("signal")],
            }
            state = {**state, **entry}  # type: ignore[typeddict-item]
            tracer.begin_thread(thread)
            tracer.close_kinds(("node", "subgraph", "step"), "interrupted")  # a step cut short earlier
            ep = str(state.get("episode_id"))
            if tracer.innermost("episode") is None:
                tracer.open(
                    "episode",
                    f"episode {ep}",
                    tracing.TraceScope(episode=ep),
                    thread=thread,
                    resumed=prev not in (None, "start"),
                )
            sc = tracing.TraceScope(episode=ep, step=int(state.get("step", 0)))
            tracer.open("step", f"step {sc.step}", sc, step=sc.step)
            tracer.open("subgraph", subgraph, tracing.TraceScope(sc.episode, sc.step, subgraph))
        step_span = tracer.innermost("step")  # the decision step of this run: the step it started at
        step = int(step_span.attrs["step"]) if step_span is not None else int(state.get("step", 0))
        sc = tracing.TraceScope(str(state.get("episode_id")), step, subgraph, spec.name)
        node_span = tracer.open("node", spec.name, sc)
        ctx.step.node = spec
        try:
            with tracing.scope(episode=sc.episode, step=sc.step, subgraph=subgraph, node=spec.name):
                out = spec.fn(_StateView(state, spec), runtime.override(context=ctx))
        except BaseException as exc:
            tracer.close(node_span, f"{type(exc).__name__}: {exc}"[:500])
            raise
        finally:
            ctx.step.node = None
        tracer.close(node_span)
        update = out.update if isinstance(out, Command) else out
        update = dict(update or {})
        bad = set(update) - allowed
        if bad:
            raise UndeclaredStateError(
                f"node {spec.name} wrote {sorted(bad)} without declaring it (@node(writes=...))"
            )
        sig = update.get("signal")
        if sig is not None and sig not in spec.emits:
            raise UndeclaredStateError(
                f"node {spec.name} set signal {sig!r}; it declares "
                f"{sorted(spec.emits) or 'none'} (@node(emits=...))"
            )
        update = {**entry, **update}
        exits = last or (isinstance(out, Command) and out.goto == END)
        if exits:
            ctx.synced = state_digest(thread, {**state, **update})
            tracer.close_kinds(("subgraph",))
            tracer.close_kinds(("step",))
            if ends_episode:
                tracer.close_kinds(("episode",))
        if isinstance(out, Command):
            return Command(graph=out.graph, update=update, resume=out.resume, goto=out.goto)
        return update

    run.__name__ = spec.name
    run.__doc__ = spec.fn.__doc__
    return run


def _inspection_node(name: str) -> Callable[..., Any]:
    def never(state: Any) -> Any:
        raise TopologyError(f"node {name!r} belongs to a graph built for inspection only")

    return never


def _add(
    b: StateGraph[Any, Any, Any, Any],
    topo: Topology,
    library: NodeLibrary,
    sg: str,
    i: int,
    node_name: str,
    provider: ContextProvider | None,
    inspect: bool,
) -> None:
    n = topo.subgraphs[sg][i]
    if inspect:
        b.add_node(node_name, _inspection_node(n))
        return
    spec = library.nodes[n]
    fn: Any = _wrap(topo, sg, i, spec, provider)
    b.add_node(node_name, fn, retry_policy=spec.retry)


def build_subgraph(
    topo: Topology,
    library: NodeLibrary,
    subgraph: str,
    provider: ContextProvider | None = None,
    inspect: bool = False,
) -> CompiledStateGraph[Any, Any, Any, Any]:
    """One subgraph as a chain of its library nodes, compiled without checkpoints of its own."""
    chain = topo.subgraphs[subgraph]
    b: StateGraph[AgentState, Any, AgentState, AgentState] = StateGraph(AgentState)
    for i, n in enumerate(chain):
        _add(b, topo, library, subgraph, i, n, provider, inspect)
    b.add_edge(START, chain[0])
    for a, c in itertools.pairwise(chain):
        b.add_edge(a, c)
    b.add_edge(chain[-1], END)
    return b.compile(checkpointer=False, name=subgraph)


def validate(topo: Topology, library: NodeLibrary) -> None:
    problems = check_topology(topo, library)
    if problems:
        raise TopologyError("invalid topology:\n  " + "\n  ".join(problems))


def build_graph(
    topo: Topology,
    library: NodeLibrary,
    checkpointer: BaseCheckpointSaver[Any] | None = None,
    granularity: Granularity = "step",
    *,
    provider: ContextProvider | None = None,
    context_schema: type[Any] | None = RunContext,
    inspect: bool = False,
    start: tuple[str, Callable[..., Any], type[Any]] | None = None,
) -> CompiledStateGraph[Any, Any, Any, Any]:
    """The parent graph of ``topo`` with the nodes and routers of ``library`` (validated first).

    ``checkpointer``: LangGraph's saver (None for a graph whose runtime brings its own, such as the
    Agent Server). ``provider``: makes the run context when the graph is not handed a RunContext.
    ``inspect``: a graph of the same shape whose nodes never run, for reading a thread's history
    without its plugins or its environment (no validation). ``start``: ``(name, fn, input_schema)``
    of a node before the entry subgraph that turns the graph's input into the episode's first state
    (the served graph's episode request).
    """
    if not inspect:
        validate(topo, library)
    b: StateGraph[AgentState, Any, Any, AgentState] = StateGraph(
        AgentState, context_schema=context_schema, input_schema=start[2] if start else None
    )
    first: dict[str, str] = {}
    last: dict[str, str] = {}
    reachable = topo.reachable(library)
    for sg in reachable:
        if granularity == "step":
            b.add_node(sg, build_subgraph(topo, library, sg, provider, inspect))
            first[sg] = last[sg] = sg
        else:
            names = [f"{sg}.{n}" for n in topo.subgraphs[sg]]
            for i, qualified in enumerate(names):
                _add(b, topo, library, sg, i, qualified, provider, inspect)
            for a, c in itertools.pairwise(names):
                b.add_edge(a, c)
            first[sg], last[sg] = names[0], names[-1]
    if start is not None:
        b.add_node(start[0], start[1], input_schema=start[2])
        b.add_edge(START, start[0])
        b.add_edge(start[0], first[topo.entry])
    else:
        b.add_edge(START, first[topo.entry])
    for sg in reachable:
        route = topo.routes.get(sg)
        if route is None:
            b.add_edge(last[sg], END)
            continue
        router_fn: Any = _inspection_node(route.router) if inspect else library.routers[route.router]
        # outcomes that cannot occur may lead to subgraphs that were never built (Topology.reachable)
        path_map: dict[Hashable, str] = {o: first[t] for o, t in route.on.items() if t in first}
        b.add_conditional_edges(last[sg], router_fn, path_map)
    return b.compile(checkpointer=checkpointer, name="lgvln")
