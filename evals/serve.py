"""The agent served by LangGraph: ``langgraph.json`` names graph ``lgvln`` -> :func:`make_graph`, so
``langgraph dev`` (the ``serve`` extra: langgraph-cli with its in-memory runtime) and LangGraph
Studio open it, and the LangGraph SDK drives it.

A run's input is a small JSON object naming the episode as ``lgvln run`` does::

    {"split": "val_seen", "episode": 1, "profile": "oracle", "max_actions": 8}

(``episodes``: an R2R-CE file instead of the generated split). Run-time settings come through
LangGraph's context (:class:`ServeSettings`: ``parser``, ``model``, configuration ``overrides``).
The final state holds ``action_history``, ``done`` and the episode ``record``.

The Agent Server owns persistence: the graph is compiled without a checkpointer (the server
refuses one, langchain-ai/langgraph issue 5790) and the map tiles go to the store LangGraph hands
the nodes (``runtime.store``, through :class:`graph.store.LangGraphBlobStore`). The episode's world
is built in the server process the first time a thread needs it and kept for a few threads; a
thread that another process started, or a fork, brings it to its checkpoint first (the graph does
that at every subgraph start, see ``graph.builder``).
"""

from __future__ import annotations

import json
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, NotRequired

from langgraph.runtime import Runtime
from typing_extensions import TypedDict

from graph.builder import build_graph
from graph.context import RunContext
from graph.nodes import default_library, default_topology
from graph.state import initial_state
from graph.store import LangGraphBlobStore

#: worlds kept alive in one server process (each holds a house renderer)
MAX_WORLDS = 4


class EpisodeRequest(TypedDict):
    """The input of a served run (the ``lgvln run`` options of the same names)."""

    episode: int
    split: NotRequired[str]
    profile: NotRequired[str]
    max_actions: NotRequired[int | None]
    episodes: NotRequired[str | None]


@dataclass
class ServeSettings:
    """Run-time settings of a served run (LangGraph context): the instruction parser and
    configuration overrides (``section.key=value``, as ``lgvln eval nav --set``)."""

    parser: str = "rules"
    model: str | None = None
    overrides: list[str] = field(default_factory=list)


_WORLDS: OrderedDict[str, RunContext] = OrderedDict()


def _settings(runtime: Runtime[Any]) -> ServeSettings:
    c = runtime.context
    if isinstance(c, ServeSettings):
        return c
    if isinstance(c, dict):
        return ServeSettings(**{k: v for k, v in c.items() if k in ServeSettings.__dataclass_fields__})
    return ServeSettings()


def _context(request: dict[str, Any], runtime: Runtime[Any]) -> RunContext:
    from evals.agent import RunSpec, build_context
    from graph.config import AgentConfig, apply_overrides

    settings = _settings(runtime)
    thread = runtime.execution_info.thread_id if runtime.execution_info is not None else None
    key = json.dumps([thread, request, settings.__dict__], sort_keys=True, default=str)
    ctx = _WORLDS.get(key)
    if ctx is not None:
        _WORLDS.move_to_end(key)
        return ctx
    if runtime.store is None:
        raise RuntimeError("the served graph needs the store LangGraph hands the nodes (runtime.store)")
    spec = RunSpec(
        episode_id=int(request["episode"]),
        split=str(request.get("split") or "val_unseen"),
        profile=str(request.get("profile") or "mono"),
        episodes=request.get("episodes"),
        max_actions=request.get("max_actions"),
        parser=settings.parser,
        model=settings.model,
    )
    config = apply_overrides(AgentConfig(), settings.overrides) if settings.overrides else None
    ctx, _ = build_context(spec, LangGraphBlobStore(runtime.store), config=config)
    _WORLDS[key] = ctx
    while len(_WORLDS) > MAX_WORLDS:
        _WORLDS.popitem(last=False)
    return ctx


def _provider(state: Any, runtime: Runtime[Any]) -> RunContext:
    request = state.get("request")
    if not request:
        raise RuntimeError("this thread's state names no episode request")
    return _context(request, runtime)


def start_episode(state: dict[str, Any], runtime: Runtime[Any]) -> dict[str, Any]:
    """Reads the request, builds the episode's world and returns the state it starts from."""
    request = {k: state.get(k) for k in ("episode", "split", "profile", "max_actions", "episodes")}
    if request["episode"] is None:
        raise ValueError(
            'the input names no episode, e.g. {"split": "val_seen", "episode": 1, "profile": "oracle"}'
        )
    ctx = _context(request, runtime)
    ep = ctx.env.episode  # type: ignore[attr-defined]
    start = dict(initial_state(str(ep.episode_id), ep.instruction.instruction_text, int(ep.episode_id)))
    return {**start, "request": request}


def make_graph(config: Any = None) -> Any:
    """The graph factory ``langgraph.json`` names (compiled without a checkpointer: the server's)."""
    return build_graph(
        default_topology(),
        default_library(),
        None,
        provider=_provider,
        context_schema=ServeSettings,
        start=("episode", start_episode, EpisodeRequest),
    )
