"""The graph runs the way LangGraph runs graphs: ``stream(..., subgraphs=True)``, ``astream`` on the
async SQLite saver, nodes on LangGraph's worker threads (rendering from any thread), plain LangGraph
time travel; the LLM parser on an episode (LangChain's fake chat model) checkpointed so that a
resume never calls it again; one OpenTelemetry trace per episode with its hierarchy."""

from __future__ import annotations

import asyncio
import json
import threading
from pathlib import Path
from typing import Any

import pytest

from evals.agent import Agent, build_agent
from graph import tracing
from graph.instructions.llm import LLMParser
from graph.store import async_saver, open_store

EPISODE = {"episode": 1, "profile": "oracle", "max_actions": 4}


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> list[int]:
    """The actions of an uninterrupted ``invoke``."""
    with open_store(str(tmp_path_factory.mktemp("ref") / "r.db")) as store:
        agent = build_agent(store=store, **EPISODE)  # type: ignore[arg-type]
        out = agent.graph.invoke(agent.input(), agent.config("r"), context=agent.context)
    assert out["done"]
    return list(out["action_history"])


def test_stream_with_subgraphs_on_worker_threads(tmp_path: Path, reference: list[int]) -> None:
    threads: set[str] = set()
    with open_store(str(tmp_path / "s.db")) as store:
        agent = build_agent(store=store, **EPISODE)  # type: ignore[arg-type]
        env = agent.context.env
        observe = env.observe

        def spy(**kw: Any) -> Any:
            threads.add(threading.current_thread().name)
            return observe(**kw)

        env.observe = spy  # type: ignore[method-assign]
        namespaces = []
        for ns, update in agent.graph.stream(
            agent.input(), agent.config("s"), context=agent.context, subgraphs=True, stream_mode="updates"
        ):
            namespaces.append((ns, next(iter(update))))
        final = agent.graph.get_state(agent.config("s")).values
    inner = [n for ns, n in namespaces if ns]
    assert {"parse_instruction", "initial_scan", "observe", "geometry", "act", "finalize"} <= set(inner)
    assert final["action_history"] == reference
    assert threads, "observations were rendered"


def test_astream_on_the_async_saver_in_the_thread_pool(tmp_path: Path, reference: list[int]) -> None:
    db = str(tmp_path / "a.db")

    async def run(agent_store: Any) -> tuple[list[str], dict[str, Any]]:
        async with async_saver(db) as saver:
            agent = build_agent(store=agent_store, checkpointer=saver, **EPISODE)  # type: ignore[arg-type]
            seen = []
            async for chunk in agent.graph.astream(agent.input(), agent.config("a"), context=agent.context):
                seen.append(next(iter(chunk)))
            state = await agent.graph.aget_state(agent.config("a"))
            return seen, state.values

    with open_store(db) as store:
        seen, values = asyncio.run(run(store))
    assert seen[0] == "instruction" and seen[-1] == "termination"
    assert values["action_history"] == reference


def test_plain_langgraph_time_travel_replays_exactly(tmp_path: Path, reference: list[int]) -> None:
    with open_store(str(tmp_path / "t.db")) as store:
        agent: Agent = build_agent(store=store, **EPISODE)  # type: ignore[arg-type]
        cfg = agent.config("t")
        agent.graph.invoke(agent.input(), cfg, context=agent.context)
        history = list(agent.graph.get_state_history(cfg))
        mid = next(s for s in history if s.values.get("phase") == "navigation" and s.values.get("step") == 2)
        # LangGraph's own replay from an old checkpoint: the graph restores map and world itself
        again = agent.graph.invoke(None, mid.config, context=agent.context)
        assert again["action_history"] == reference
        # and a fork into a new thread with LangGraph's update_state
        forked = agent.graph.update_state(
            agent.config("t-fork"), {**mid.values, "signal": "failure"}, as_node="navigation"
        )
        out = agent.graph.invoke(None, forked, context=agent.context)
    assert out["done"] and out["recoveries"] >= 1  # recovery_attempts may have been reset by progress
    assert out["action_history"][:2] == reference[:2]


def test_llm_parser_drives_an_episode_and_a_resume_never_calls_it(tmp_path: Path) -> None:
    from langchain_core.language_models.fake_chat_models import GenericFakeChatModel
    from langchain_core.messages import AIMessage

    from evals.agent import RunSpec, load_run_episodes

    ep = next(e for e in load_run_episodes(RunSpec(episode_id=1)) if e.episode_id == 1)
    sentence = ep.instruction.instruction_text.strip().split(".")[0]
    text = json.dumps({"sub_instructions": [{"text": sentence}], "destination": None})
    usage = {"input_tokens": 120, "output_tokens": 30, "total_tokens": 150}
    model = GenericFakeChatModel(messages=iter([AIMessage(content=text, usage_metadata=usage)]))
    mem = tracing.MemoryRecorder()
    with open_store(str(tmp_path / "l.db")) as store:
        agent = build_agent(store=store, parser=model, **EPISODE)  # type: ignore[arg-type]
        agent.context.tracer.recorders.append(mem)
        cfg = agent.config("l")
        out = agent.graph.invoke(agent.input(), cfg, context=agent.context)
        assert out["done"] and out["sub_instructions"][0]["text"] == sentence
        parser = agent.context.parser
        assert isinstance(parser, LLMParser)
        calls = parser.calls
        llm = [s for s in mem.spans if s.kind == "llm"]
        assert len(llm) == 1 and llm[0].attrs["input_tokens"] == 120 and llm[0].attrs["output_tokens"] == 30
        assert llm[0].node == "parse_instruction" and llm[0].duration_ms >= 0
        # replay from the checkpoint after the instruction subgraph: the model is not asked again
        history = list(agent.graph.get_state_history(cfg))
        after_parse = next(s for s in history if s.values.get("phase") == "instruction")
        agent.graph.invoke(None, after_parse.config, context=agent.context)
        assert parser.calls == calls == 1


def test_otel_export_keeps_the_episode_hierarchy(tmp_path: Path) -> None:
    pytest.importorskip("opentelemetry.sdk")
    from opentelemetry.sdk.trace import TracerProvider
    from opentelemetry.sdk.trace.export import SimpleSpanProcessor
    from opentelemetry.sdk.trace.export.in_memory_span_exporter import InMemorySpanExporter

    exporter = InMemorySpanExporter()
    provider = TracerProvider()
    provider.add_span_processor(SimpleSpanProcessor(exporter))
    previous = tracing.get_tracer()
    try:
        with open_store(str(tmp_path / "o.db")) as store:
            tracing.configure_otel(provider=provider)
            agent = build_agent(store=store, **EPISODE)  # type: ignore[arg-type]
            tracing._attach_otel(agent.context.tracer)
            agent.graph.invoke(agent.input(), agent.config("o"), context=agent.context)
    finally:
        tracing.disable_otel()
        tracing.set_tracer(previous)
    spans = exporter.get_finished_spans()
    assert len({s.context.trace_id for s in spans}) == 1, "one trace per episode"
    assert f"{spans[0].context.trace_id:032x}" == tracing.trace_id_of("o")
    by_id = {s.context.span_id: s for s in spans}
    kind = {s.context.span_id: (s.attributes or {}).get("lgvln.kind") for s in spans}
    roots = [s for s in spans if s.parent is None]
    assert [kind[r.context.span_id] for r in roots] == ["episode"]
    want = {"step": "episode", "subgraph": "step", "node": "subgraph", "tool": "node"}
    for s in spans:
        k = kind[s.context.span_id]
        if k in want and s.parent is not None:
            assert kind[s.parent.span_id] in (want[k], "step"), (k, s.name)
            assert s.parent.span_id in by_id
    nodes = {s.name for s in spans if kind[s.context.span_id] == "node"}
    assert {"parse_instruction", "observe", "monitor", "commit_map", "finalize"} <= nodes
