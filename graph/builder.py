"""Compiles a :class:`~graph.topology.Topology` into the LangGraph parent graph.

Default granularity (``"step"``): the parent graph has one node per subgraph, each a compiled
subgraph with ``checkpointer=False``, so the checkpointer writes one checkpoint per decision step
and a resume re-runs at most one step. ``"node"`` inlines every subgraph node into the parent so
each node gets its own checkpoint (for debugging; a resume then rewinds to the start of the step).
"""

from __future__ import annotations

import itertools
from typing import Any, Literal

from langgraph.checkpoint.base import BaseCheckpointSaver
from langgraph.graph import END, START, StateGraph
from langgraph.graph.state import CompiledStateGraph
from langgraph.runtime import Runtime

from graph import tracing
from graph.context import RunContext
from graph.routing import ROUTERS
from graph.state import STATE_KEYS, AgentState
from graph.topology import REGISTRY, SUBGRAPHS, Topology, TopologyError, check_topology

Granularity = Literal["step", "node"]


def _scoped(subgraph: str, name: str, fn: Any) -> Any:
    """The node function run inside a tracing scope naming episode, step, subgraph and node."""

    def run(state: AgentState, runtime: Runtime[RunContext]) -> Any:
        with tracing.scope(episode=state["episode_id"], step=state["step"], subgraph=subgraph, node=name):
            return fn(state, runtime)

    run.__name__ = name
    run.__doc__ = fn.__doc__
    return run


def _add_registered(
    builder: StateGraph[Any, Any, Any, Any], subgraph: str, name: str, node_name: str
) -> None:
    spec = REGISTRY[name]
    builder.add_node(node_name, _scoped(subgraph, name, spec.fn), retry_policy=spec.retry)


def build_subgraph(topo: Topology, subgraph: str) -> CompiledStateGraph[Any, Any, Any, Any]:
    """One subgraph as a chain of its registered nodes, compiled without checkpoints of its own."""
    chain = topo.subgraphs[subgraph]
    b: StateGraph[AgentState, RunContext, AgentState, AgentState] = StateGraph(
        AgentState, context_schema=RunContext
    )
    for n in chain:
        _add_registered(b, subgraph, n, n)
    b.add_edge(START, chain[0])
    for a, c in itertools.pairwise(chain):
        b.add_edge(a, c)
    b.add_edge(chain[-1], END)
    return b.compile(checkpointer=False, name=subgraph)


def validate(topo: Topology) -> None:
    problems = check_topology(topo, STATE_KEYS, ROUTERS)
    if problems:
        raise TopologyError("invalid topology:\n  " + "\n  ".join(problems))


def build_graph(
    topo: Topology,
    checkpointer: BaseCheckpointSaver[Any] | None,
    granularity: Granularity = "step",
) -> CompiledStateGraph[Any, Any, Any, Any]:
    """The parent graph: initialization -> navigation <-> recovery -> termination."""
    validate(topo)
    b: StateGraph[AgentState, RunContext, AgentState, AgentState] = StateGraph(
        AgentState, context_schema=RunContext
    )
    first: dict[str, str] = {}
    last: dict[str, str] = {}
    for sg in SUBGRAPHS:
        if granularity == "step":
            b.add_node(sg, build_subgraph(topo, sg))
            first[sg] = last[sg] = sg
        else:
            chain = topo.subgraphs[sg]
            names = [f"{sg}.{n}" for n in chain]
            for n, qualified in zip(chain, names, strict=True):
                _add_registered(b, sg, n, qualified)
            for a, c in itertools.pairwise(names):
                b.add_edge(a, c)
            first[sg], last[sg] = names[0], names[-1]
    b.add_edge(START, first["initialization"])
    for sg in SUBGRAPHS:
        if sg == "termination":
            b.add_edge(last[sg], END)
            continue
        route = topo.routes[sg]
        router = ROUTERS[route.router]
        b.add_conditional_edges(last[sg], router, {t: first[t] for t in route.targets})
    return b.compile(checkpointer=checkpointer, name="lgvln")
