"""OpenTelemetry export of the tool-call spans (otel extra), checked with the SDK's in-memory exporter:
names, attributes, timing and error status; configuration from the environment; a real episode
whose every traced call is exported."""

from __future__ import annotations

import http.server
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

pytest.importorskip("opentelemetry.sdk", reason="the otel extra is not installed")

from opentelemetry.proto.collector.trace.v1.trace_service_pb2 import ExportTraceServiceRequest
from opentelemetry.sdk.trace import TracerProvider
from opentelemetry.sdk.trace.export import SimpleSpanProcessor
from opentelemetry.sdk.trace.export.in_memory_span_exporter import InMemorySpanExporter
from opentelemetry.trace import StatusCode

from graph import tracing


@pytest.fixture
def exported() -> Iterator[InMemorySpanExporter]:
    """OTel export into memory for the test, and the process tracer restored afterwards."""
    exporter = InMemorySpanExporter()
    provider = TracerProvider()
    provider.add_span_processor(SimpleSpanProcessor(exporter))
    previous = tracing.get_tracer()
    tracing.configure_otel(provider=provider)
    try:
        yield exporter
    finally:
        tracing.disable_otel()
        tracing.set_tracer(previous)


def test_spans_are_exported_with_their_attributes(exported: InMemorySpanExporter) -> None:
    mem = tracing.MemoryRecorder()
    tracing.set_tracer(tracing.Tracer([mem]))

    def boom(x: int) -> int:
        raise ValueError(f"bad {x}")

    with tracing.scope(episode="ep-7", step=3, subgraph="navigation", node="fuse_map"):
        tracing.call("rust_tools.GlobalMap.integrate", np.sum, np.zeros((4, 3), np.float32))
        with pytest.raises(ValueError, match="bad 5"):
            tracing.call("perception.detect", boom, 5)
    spans = exported.get_finished_spans()
    assert [s.name for s in spans] == ["rust_tools.GlobalMap.integrate", "perception.detect"]
    ok, err = spans
    assert ok.attributes is not None and err.attributes is not None
    assert ok.attributes["lgvln.episode"] == "ep-7"
    assert ok.attributes["lgvln.step"] == 3
    assert ok.attributes["lgvln.subgraph"] == "navigation"
    assert ok.attributes["lgvln.node"] == "fuse_map"
    assert ok.attributes["lgvln.tool"] == "rust_tools.GlobalMap.integrate"
    assert tuple(ok.attributes["lgvln.inputs"]) == ("float32[4, 3]",)  # type: ignore[arg-type]
    assert ok.status.status_code == StatusCode.UNSET and "lgvln.error" not in ok.attributes
    assert err.status.status_code == StatusCode.ERROR
    assert err.attributes["lgvln.error"] == "ValueError: bad 5"
    # the same times as the recorded spans
    for otel, span in zip(spans, mem.spans, strict=True):
        assert otel.start_time == int(span.started_unix_s * 1e9)
        assert otel.end_time is not None and otel.start_time is not None
        assert abs((otel.end_time - otel.start_time) / 1e6 - span.duration_ms) < 1e-3
        assert otel.attributes is not None and otel.attributes["lgvln.duration_ms"] == span.duration_ms


def test_no_export_unless_configured(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("OTEL_EXPORTER_OTLP_ENDPOINT", raising=False)
    monkeypatch.delenv("OTEL_EXPORTER_OTLP_TRACES_ENDPOINT", raising=False)
    tracing.disable_otel()
    tracer = tracing.Tracer([tracing.MemoryRecorder()])
    previous = tracing.set_tracer(tracer)
    try:
        assert tracing.otel_recorder() is None
        assert not any(isinstance(r, tracing.OtelRecorder) for r in tracer.recorders)
    finally:
        tracing.set_tracer(previous)


class _Collector(http.server.BaseHTTPRequestHandler):
    """A minimal OTLP/HTTP collector: keeps each request's path, headers and decoded spans."""

    received: ClassVar[list[tuple[str, dict[str, str], ExportTraceServiceRequest]]] = []

    def do_POST(self) -> None:
        body = self.rfile.read(int(self.headers["Content-Length"]))
        req = ExportTraceServiceRequest()
        req.ParseFromString(body)
        self.received.append((self.path, {k.lower(): v for k, v in self.headers.items()}, req))
        self.send_response(200)
        self.send_header("Content-Type", "application/x-protobuf")
        self.end_headers()

    def log_message(self, *args: object) -> None:
        pass


def test_environment_endpoint_exports_over_otlp_http(monkeypatch: pytest.MonkeyPatch) -> None:
    server = http.server.HTTPServer(("127.0.0.1", 0), _Collector)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    monkeypatch.setenv("OTEL_EXPORTER_OTLP_ENDPOINT", f"http://127.0.0.1:{server.server_port}")
    monkeypatch.setenv("OTEL_EXPORTER_OTLP_HEADERS", "x-api-key=abc,Langsmith-Project=demo")
    monkeypatch.delenv("OTEL_SERVICE_NAME", raising=False)
    tracing.disable_otel()
    tracer = tracing.Tracer([tracing.MemoryRecorder()])
    previous = tracing.set_tracer(tracer)
    try:
        rec = tracing.otel_recorder()
        assert rec is not None and any(r is rec for r in tracer.recorders)
        with tracing.scope(episode="ep-1", step=2, subgraph="navigation", node="plan"):
            tracing.call("rust_tools.GlobalMap.plan", sum, [1, 2])
        assert rec.flush(10_000)
    finally:
        tracing.disable_otel()
        tracing.set_tracer(previous)
        server.shutdown()
    assert _Collector.received, "nothing reached the collector"
    path, headers, req = _Collector.received[-1]
    assert path == "/v1/traces"
    assert headers["x-api-key"] == "abc" and headers["langsmith-project"] == "demo"
    (resource_spans,) = req.resource_spans
    service = {a.key: a.value.string_value for a in resource_spans.resource.attributes}["service.name"]
    assert service == "lgvln"
    (span,) = [s for ss in resource_spans.scope_spans for s in ss.spans]
    assert span.name == "rust_tools.GlobalMap.plan"
    attrs = {a.key: a.value for a in span.attributes}
    assert attrs["lgvln.step"].int_value == 2 and attrs["lgvln.node"].string_value == "plan"
    monkeypatch.setenv("OTEL_SDK_DISABLED", "true")
    assert not tracing.otel_requested()


@pytest.mark.slow
def test_every_span_of_an_episode_is_exported(exported: InMemorySpanExporter, tmp_path: Path) -> None:
    from evals.agent import RunSpec, build_runner
    from graph.store import open_store

    default = [r for r in tracing.get_tracer().recorders if isinstance(r, tracing.MemoryRecorder)]
    before = [len(r.spans) for r in default]
    with open_store(str(tmp_path / "o.db")) as store:
        runner, ep = build_runner(RunSpec(episode_id=1, profile="oracle", max_actions=4), store)
        runner.start("t", str(ep.episode_id), ep.instruction.instruction_text, ep.episode_id, {})
    # the run's one tracer is its context's (active in its nodes, with the OTel recorder attached);
    # the process default received nothing of the run
    mem = next(r for r in runner.ctx.tracer.recorders if isinstance(r, tracing.MemoryRecorder))
    assert [len(r.spans) for r in default] == before
    spans = mem.spans
    otel = exported.get_finished_spans()
    assert len(spans) > 20 and len(otel) == len(spans)
    assert [s.name for s in otel] == [s.tool for s in spans]
    tools = {s.name for s in otel}
    assert {"env.observe", "rust_tools.GlobalMap.integrate_pixels"} <= tools
    steps = {s.attributes["lgvln.step"] for s in otel if s.attributes and "lgvln.step" in s.attributes}
    assert len(steps) >= 3
    subgraphs = {s.attributes.get("lgvln.subgraph") for s in otel if s.attributes}
    assert {"initialization", "navigation"} <= subgraphs


def test_a_failing_recorder_never_breaks_the_call(tmp_path: Path) -> None:
    jsonl = tracing.JsonlRecorder(tmp_path / "t.jsonl")
    jsonl.close()  # every record() now raises
    mem = tracing.MemoryRecorder()
    tracer = tracing.Tracer([jsonl, mem])
    with pytest.warns(RuntimeWarning, match="JsonlRecorder failed"):
        assert tracer.call("tool", sum, [1, 2]) == 3
    assert tracer.call("tool", sum, [3, 4]) == 7  # warned once only
    assert [s.result for s in mem.spans] == ["3", "7"], "the other recorders still get every span"
