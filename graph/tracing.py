"""The one traced wrapper every tool and model call goes through, and the span tree of an episode.

Spans nest episode -> decision step -> subgraph -> node -> tool / LLM call (the builder opens the
structural ones around every node, ``graph.builder``; a node whose work holds several steps, such as
recovery's panorama, opens one step span per inner step with :func:`inner_step`). Every span of a
thread carries the same trace id (:func:`trace_id_of`, derived from the thread id, so a resumed
episode stays one trace); each has its own span id and its parent's.

A :class:`Span` records one call: where it happened (episode, step, subgraph, node, taken from
the ambient :func:`scope`), which tool ran, a short summary of its inputs (array shapes and
dtypes, a digest of bytes, short reprs of scalars), how long it took, a summary of the result
and the error if it raised. Spans go to every recorder of the active :class:`Tracer`: an
in-memory :class:`MemoryRecorder` (bounded, with per-tool statistics) and a :class:`JsonlRecorder`
writing one JSON object per line.

Which tracer is active: a graph run has one tracer, its context's (``RunContext.tracer``); the
builder makes it the active one around every node (:func:`using`), so the module functions below
(:func:`call`, :func:`llm_call`, :func:`traced`, :func:`inner_step`), which code without the
context uses (perception backends, parsers), reach it. Outside any run they reach the process's
default tracer (:func:`get_tracer` / :func:`set_tracer`: by default one in-memory recorder).

Usage::

    with tracing.scope(episode="ep-1", step=3, subgraph="navigation", node="register"):
        reg = tracing.call("rust_tools.ransac_sim3", rust_tools.ransac_sim3, src, dst)

The wrapper costs a few microseconds per call; tracing never changes a call's result, and an
exception raised by the wrapped function is recorded and re-raised unchanged. A recorder that
fails (a closed file, an unreachable exporter) is reported once with a warning and never breaks
the call.

OpenTelemetry: when the user configures an OTLP endpoint (the standard environment variable
``OTEL_EXPORTER_OTLP_ENDPOINT`` or ``OTEL_EXPORTER_OTLP_TRACES_ENDPOINT``, or
:func:`configure_otel` / ``lgvln run --otel-endpoint``), every span is also exported as an OTel
span through an :class:`OtelRecorder` (the ``otel`` extra): same name (the tool), start and end
time, attributes ``lgvln.episode``, ``lgvln.step``, ``lgvln.subgraph``, ``lgvln.node``,
``lgvln.tool``, ``lgvln.inputs`` (shapes / digests), ``lgvln.duration_ms``, ``lgvln.result`` and
``lgvln.error``, and an error status when the call raised. LangSmith accepts OTLP, so it is one
such endpoint (see the README).
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import functools
import hashlib
import json
import os
import random
import threading
import time
import warnings
import weakref
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import IO, Any, ParamSpec, Protocol, TypeVar

import numpy as np

P = ParamSpec("P")
R = TypeVar("R")

_MAX_REPR = 80


@dataclasses.dataclass(frozen=True, slots=True)
class TraceScope:
    """Where a call happens; every field is optional."""

    episode: str | None = None
    step: int | None = None
    subgraph: str | None = None
    node: str | None = None


#: span kinds: the structural ones the builder opens, then the calls inside nodes
SPAN_KINDS = ("episode", "step", "subgraph", "node", "tool", "llm")
CALL_KINDS = ("tool", "llm")


@dataclasses.dataclass(frozen=True, slots=True)
class Span:
    """One span. ``started_unix_s`` is wall-clock time; ``duration_ms`` is monotonic. ``tool`` is the
    span's name (the tool of a call, ``node`` / ``subgraph`` names, ``step N``, ``episode ...``);
    ``kind`` one of :data:`SPAN_KINDS`; ``attrs`` extra attributes (an LLM call's model and tokens)."""

    tool: str
    episode: str | None
    step: int | None
    subgraph: str | None
    node: str | None
    inputs: tuple[str, ...]
    started_unix_s: float
    duration_ms: float
    result: str | None
    error: str | None
    kind: str = "tool"
    trace_id: str | None = None
    span_id: str | None = None
    parent_id: str | None = None
    attrs: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.error is None

    @property
    def is_call(self) -> bool:
        """A tool or LLM call (what ``lgvln trace --summary`` and the runtime tables count)."""
        return self.kind in CALL_KINDS

    def to_json(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["inputs"] = list(self.inputs)
        d["attrs"] = dict(self.attrs)
        return d


_IDS = random.Random()  # span ids only: never the agent's seeded generators


def new_span_id() -> str:
    return f"{_IDS.getrandbits(64):016x}"


def trace_id_of(thread: str) -> str:
    """The trace id (32 hex digits) of every span of a thread: the same in every process."""
    return hashlib.blake2b(thread.encode("utf-8"), digest_size=16).hexdigest()


@dataclasses.dataclass
class OpenSpan:
    """A structural span that is still open (see :meth:`Tracer.open`)."""

    kind: str
    name: str
    span_id: str
    parent_id: str | None
    scope: TraceScope
    started_unix_s: float
    t0: float
    attrs: dict[str, Any]


class Recorder(Protocol):
    """Receives every finished span (a recorder may also have ``opened(span)``, called with the
    :class:`OpenSpan` of a structural span when it starts, before its children)."""

    def record(self, span: Span) -> None: ...


@dataclasses.dataclass(frozen=True, slots=True)
class ToolStats:
    """Per-tool aggregate of the spans a :class:`MemoryRecorder` has seen."""

    tool: str
    calls: int
    errors: int
    total_ms: float
    min_ms: float
    max_ms: float

    @property
    def mean_ms(self) -> float:
        return self.total_ms / self.calls if self.calls else 0.0


class MemoryRecorder:
    """Keeps the last ``capacity`` spans and running per-tool statistics over all of them."""

    def __init__(self, capacity: int = 10_000) -> None:
        if capacity <= 0:
            raise ValueError(f"capacity must be > 0, got {capacity}")
        self._spans: deque[Span] = deque(maxlen=capacity)
        self._stats: dict[str, list[float]] = {}  # tool -> [calls, errors, total, min, max]
        self._lock = threading.Lock()

    def record(self, span: Span) -> None:
        with self._lock:
            self._spans.append(span)
            if not span.is_call:
                return
            s = self._stats.get(span.tool)
            if s is None:
                self._stats[span.tool] = [
                    1,
                    0 if span.ok else 1,
                    span.duration_ms,
                    span.duration_ms,
                    span.duration_ms,
                ]
            else:
                s[0] += 1
                s[1] += 0 if span.ok else 1
                s[2] += span.duration_ms
                s[3] = min(s[3], span.duration_ms)
                s[4] = max(s[4], span.duration_ms)

    @property
    def spans(self) -> list[Span]:
        with self._lock:
            return list(self._spans)

    def stats(self) -> dict[str, ToolStats]:
        with self._lock:
            return {
                tool: ToolStats(tool, int(s[0]), int(s[1]), s[2], s[3], s[4])
                for tool, s in self._stats.items()
            }

    def clear(self) -> None:
        with self._lock:
            self._spans.clear()
            self._stats.clear()


class JsonlRecorder:
    """Appends one JSON object per span to ``path`` (line-buffered; call :meth:`close` at the end)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: IO[str] | None = self.path.open("a", encoding="utf-8", buffering=1)
        self._lock = threading.Lock()

    def record(self, span: Span) -> None:
        line = json.dumps(span.to_json(), separators=(",", ":"))
        with self._lock:
            if self._fh is None:
                raise ValueError(f"JsonlRecorder for {self.path} is closed")
            self._fh.write(line + "\n")

    def drop_after(self, unix_s: float) -> int:
        """Removes the spans that started at or after ``unix_s`` (the work of a killed attempt past
        the checkpoint a resume starts from, which the resume runs again) and a torn last line;
        returns how many spans were dropped. The file is rewritten atomically."""
        with self._lock:
            if self._fh is None:
                raise ValueError(f"JsonlRecorder for {self.path} is closed")
            self._fh.close()
            try:
                spans = _span_lines(self.path)  # every line checked; a torn last one skipped
                keep = [line for line, sp in spans if sp.started_unix_s < unix_s]
                tmp = self.path.with_name(self.path.name + ".tmp")
                with tmp.open("w", encoding="utf-8") as fh:
                    fh.writelines(line + "\n" for line in keep)
                tmp.replace(self.path)
            finally:
                self._fh = self.path.open("a", encoding="utf-8", buffering=1)
        return len(spans) - len(keep)

    def close(self) -> None:
        with self._lock:
            if self._fh is not None:
                self._fh.close()
                self._fh = None

    def __enter__(self) -> JsonlRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class TraceFileError(ValueError):
    """A trace file that is not a :class:`JsonlRecorder` file (a broken line before the last)."""


def read_jsonl(path: str | Path) -> list[Span]:
    """Reads the spans a :class:`JsonlRecorder` wrote. A last line without its newline (the
    process was killed while writing it) is skipped; any other bad line is a :class:`TraceFileError`."""
    return [span for _, span in _span_lines(Path(path))]


def tool_summary(spans: list[Span]) -> dict[str, dict[str, Any]]:
    """Per tool of the call spans: call count, total, p50 and p95 milliseconds (``lgvln trace
    --summary`` and the report's runtime table, the paper's Table runtime)."""
    by_tool: dict[str, list[float]] = {}
    for s in spans:
        if not s.is_call:
            continue
        by_tool.setdefault(s.tool, []).append(float(s.duration_ms))
    return {
        tool: {
            "count": len(ms),
            "total_ms": float(np.sum(ms)),
            "p50_ms": float(np.percentile(ms, 50)),
            "p95_ms": float(np.percentile(ms, 95)),
        }
        for tool, ms in by_tool.items()
    }


def _span_lines(p: Path) -> list[tuple[str, Span]]:
    """``(line, span)`` of every span line of a trace file (see :func:`read_jsonl`)."""
    lines = p.read_text(encoding="utf-8", errors="replace").split("\n")
    if lines and lines[-1]:
        lines.pop()  # cut off by a kill: the span was never completely written
    out = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            d = json.loads(line)
            d["inputs"] = tuple(d["inputs"])
            out.append((line, Span(**{k: v for k, v in d.items() if k in _SPAN_FIELDS})))
        except (ValueError, TypeError, KeyError) as exc:
            raise TraceFileError(f"{p}:{n}: not a trace span ({type(exc).__name__}: {exc})"[:300]) from None
    return out


_SPAN_FIELDS = frozenset(f.name for f in dataclasses.fields(Span))


def summarize(value: object) -> str:
    """A short, cheap description of a value: arrays by dtype and shape, bytes by digest."""
    if isinstance(value, np.ndarray):
        return f"{value.dtype}{list(value.shape)}"
    if isinstance(value, bytes | bytearray | memoryview):
        raw = bytes(value)
        return f"bytes[{len(raw)}]#{hashlib.blake2b(raw, digest_size=6).hexdigest()}"
    if value is None or isinstance(value, bool | int | float):
        return repr(value)
    if isinstance(value, str):
        return repr(value if len(value) <= _MAX_REPR else value[: _MAX_REPR - 3] + "...")
    if isinstance(value, list | tuple):
        inner = ",".join(summarize(v) for v in value[:4])
        more = ",..." if len(value) > 4 else ""
        return f"{type(value).__name__}[{len(value)}]({inner}{more})"
    if isinstance(value, Mapping):
        return f"{type(value).__name__}[{len(value)}]"
    shape = getattr(value, "shape", None)
    if shape is not None and not callable(shape):
        return f"{type(value).__name__}{list(shape)}"
    summary = getattr(value, "trace_summary", None)
    if callable(summary):
        return str(summary())
    return type(value).__name__


class Tracer:
    """Times calls and hands the spans to its recorders. Disabled tracers add almost nothing."""

    def __init__(self, recorders: list[Recorder] | None = None, enabled: bool = True) -> None:
        self.recorders: list[Recorder] = list(recorders or [])
        self.enabled = enabled
        self._failed_recorders: set[int] = set()
        #: the open structural spans, outermost first (nodes run one at a time; LangGraph may run
        #: them on different threads, so this lives here rather than in a context variable)
        self.stack: list[OpenSpan] = []
        self.trace_id: str | None = None
        self.thread: str | None = None
        self._lock = threading.RLock()

    # ---- structural spans -----------------------------------------------------------------------
    def open(self, kind: str, name: str, scope: TraceScope | None = None, **attrs: Any) -> OpenSpan:
        """Opens a span under the innermost open one."""
        with self._lock:
            parent = self.stack[-1].span_id if self.stack else None
            sp = OpenSpan(
                kind,
                name,
                new_span_id(),
                parent,
                scope or _SCOPE.get(),
                time.time(),
                time.perf_counter(),
                attrs,
            )
            self.stack.append(sp)
        if self.enabled:
            for r in self.recorders:
                opened = getattr(r, "opened", None)
                if opened is not None:
                    try:
                        opened(sp, self.trace_id)
                    except Exception as exc:
                        self._recorder_failed(r, exc)
        return sp

    def close(self, span: OpenSpan, error: str | None = None) -> None:
        """Closes ``span`` and every span opened inside it that is still open."""
        with self._lock:
            if span not in self.stack:
                return
            while self.stack:
                top = self.stack.pop()
                self._finish(top, error if top is span else None)
                if top is span:
                    break

    def close_kinds(self, kinds: tuple[str, ...], error: str | None = None) -> None:
        """Closes the innermost open spans while they are of one of ``kinds``."""
        with self._lock:
            while self.stack and self.stack[-1].kind in kinds:
                self._finish(self.stack.pop(), error)

    def close_all(self, error: str | None = None) -> None:
        with self._lock:
            while self.stack:
                self._finish(self.stack.pop(), error)

    def innermost(self, kind: str) -> OpenSpan | None:
        with self._lock:
            return next((s for s in reversed(self.stack) if s.kind == kind), None)

    def begin_thread(self, thread: str | None) -> None:
        """The spans that follow belong to ``thread`` (its trace id); another thread's open spans
        are closed first."""
        with self._lock:
            if thread != self.thread:
                self.close_all("interrupted: another thread started")
                self.thread = thread
                self.trace_id = trace_id_of(thread) if thread is not None else f"{_IDS.getrandbits(128):032x}"

    def _finish(self, sp: OpenSpan, error: str | None) -> None:
        if not self.enabled or not self.recorders:
            return
        sc = sp.scope
        span = Span(
            tool=sp.name,
            episode=sc.episode,
            step=sc.step,
            subgraph=sc.subgraph,
            node=sc.node,
            inputs=(),
            started_unix_s=sp.started_unix_s,
            duration_ms=(time.perf_counter() - sp.t0) * 1e3,
            result=None,
            error=error,
            kind=sp.kind,
            trace_id=self.trace_id,
            span_id=sp.span_id,
            parent_id=sp.parent_id,
            attrs=dict(sp.attrs),
        )
        self._deliver(span)

    def call(self, tool: str, fn: Callable[P, R], /, *args: P.args, **kwargs: P.kwargs) -> R:
        """Runs ``fn(*args, **kwargs)`` and records a span named ``tool``."""
        if not self.enabled or not self.recorders:
            return fn(*args, **kwargs)
        sc = _SCOPE.get()
        inputs = tuple(summarize(a) for a in args) + tuple(f"{k}={summarize(v)}" for k, v in kwargs.items())
        started = time.time()
        t0 = time.perf_counter()
        try:
            out = fn(*args, **kwargs)
        except BaseException as exc:
            self._emit(tool, sc, inputs, started, t0, None, f"{type(exc).__name__}: {exc}"[:500])
            raise
        self._emit(tool, sc, inputs, started, t0, summarize(out), None)
        return out

    def llm_call(self, model: str, fn: Callable[P, R], /, *args: P.args, **kwargs: P.kwargs) -> R:
        """Runs a chat model call ``fn(*args, **kwargs)`` and records an ``llm`` span with the model
        name, the latency and the token counts the reply reports (LangChain ``usage_metadata``)."""
        if not self.enabled or not self.recorders:
            return fn(*args, **kwargs)
        sc = _SCOPE.get()
        started = time.time()
        t0 = time.perf_counter()
        attrs: dict[str, Any] = {"model": model}
        try:
            out = fn(*args, **kwargs)
        except BaseException as exc:
            self._emit(
                "llm." + model, sc, (), started, t0, None, f"{type(exc).__name__}: {exc}"[:500], "llm", attrs
            )
            raise
        usage = getattr(out, "usage_metadata", None) or {}
        for key in ("input_tokens", "output_tokens", "total_tokens"):
            if key in usage:
                attrs[key] = int(usage[key])
        self._emit(
            "llm." + model, sc, (), started, t0, summarize(getattr(out, "content", out)), None, "llm", attrs
        )
        return out

    def _emit(
        self,
        tool: str,
        sc: TraceScope,
        inputs: tuple[str, ...],
        started: float,
        t0: float,
        result: str | None,
        error: str | None,
        kind: str = "tool",
        attrs: Mapping[str, Any] | None = None,
    ) -> None:
        with self._lock:
            parent = self.stack[-1].span_id if self.stack else None
        span = Span(
            tool=tool,
            episode=sc.episode,
            step=sc.step,
            subgraph=sc.subgraph,
            node=sc.node,
            inputs=inputs,
            started_unix_s=started,
            duration_ms=(time.perf_counter() - t0) * 1e3,
            result=result,
            error=error,
            kind=kind,
            trace_id=self.trace_id,
            span_id=new_span_id(),
            parent_id=parent,
            attrs=dict(attrs or {}),
        )
        self._deliver(span)

    def _deliver(self, span: Span) -> None:
        for r in self.recorders:
            try:
                r.record(span)
            except Exception as exc:  # a broken recorder must not break the traced call
                self._recorder_failed(r, exc)

    def _recorder_failed(self, recorder: Recorder, exc: Exception) -> None:
        """Warns once per recorder whose ``record`` raised (e.g. a closed JSONL file)."""
        if id(recorder) not in self._failed_recorders:
            self._failed_recorders.add(id(recorder))
            warnings.warn(
                f"trace recorder {type(recorder).__name__} failed ({exc}); its spans are dropped",
                RuntimeWarning,
                stacklevel=4,
            )


# TraceScope is a frozen dataclass, so sharing the default instance is safe
_SCOPE: contextvars.ContextVar[TraceScope] = contextvars.ContextVar(
    "lgvln_trace_scope",
    default=TraceScope(),  # noqa: B039
)
#: the tracer of calls made outside any run (set_tracer); a run's own tracer is active inside it
_DEFAULT = Tracer([MemoryRecorder()])
_ACTIVE: contextvars.ContextVar[Tracer | None] = contextvars.ContextVar("lgvln_tracer", default=None)


class TracingConfigError(RuntimeError):
    """Trace export was asked for but cannot be set up (e.g. the otel extra is missing)."""


#: instrumentation scope name of the exported spans
OTEL_SCOPE = "lgvln.graph.tracing"


def _otel_attributes(span: Span | OpenSpan) -> dict[str, Any]:
    if isinstance(span, OpenSpan):
        sc = span.scope
        attrs = {"lgvln.kind": span.kind, **{f"lgvln.{k}": v for k, v in span.attrs.items() if v is not None}}
        optional = {
            "lgvln.episode": sc.episode,
            "lgvln.step": sc.step,
            "lgvln.subgraph": sc.subgraph,
            "lgvln.node": sc.node,
        }
        attrs.update({k: v for k, v in optional.items() if v is not None})
        return attrs
    attrs = {
        "lgvln.kind": span.kind,
        "lgvln.tool": span.tool,
        "lgvln.inputs": list(span.inputs),
        "lgvln.duration_ms": span.duration_ms,
        **{f"lgvln.{k}": v for k, v in span.attrs.items() if v is not None},
    }
    if span.kind == "llm":  # the OpenTelemetry GenAI names, which LangSmith reads
        attrs["gen_ai.request.model"] = span.attrs.get("model", "")
        for ours, theirs in (
            ("input_tokens", "gen_ai.usage.input_tokens"),
            ("output_tokens", "gen_ai.usage.output_tokens"),
        ):
            if ours in span.attrs:
                attrs[theirs] = span.attrs[ours]
    optional = {
        "lgvln.episode": span.episode,
        "lgvln.step": span.step,
        "lgvln.subgraph": span.subgraph,
        "lgvln.node": span.node,
        "lgvln.result": span.result,
        "lgvln.error": span.error,
    }
    attrs.update({k: v for k, v in optional.items() if v is not None})
    return attrs


class OtelRecorder:
    """Exports every span as an OpenTelemetry span (needs the ``otel`` extra).

    ``provider``: an SDK ``TracerProvider`` to export through (tests pass one with an in-memory
    exporter); without it, a provider with a batching OTLP/HTTP exporter is made: ``endpoint`` is
    the collector's base URL (``/v1/traces`` is appended), else the standard ``OTEL_EXPORTER_OTLP_*``
    environment variables apply (endpoint, headers, timeout); the service name is ``lgvln`` unless
    ``OTEL_SERVICE_NAME`` says otherwise. The provider flushes at interpreter exit.
    """

    def __init__(self, provider: Any = None, endpoint: str | None = None) -> None:
        try:
            from opentelemetry.sdk.resources import Resource
            from opentelemetry.sdk.trace import TracerProvider
            from opentelemetry.sdk.trace.export import BatchSpanProcessor
            from opentelemetry.trace import Status, StatusCode
        except ImportError as exc:
            raise TracingConfigError(
                "OpenTelemetry export needs the otel extra (pip install 'lg-vln[otel]')"
            ) from exc
        self._status, self._error_code = Status, StatusCode.ERROR
        if provider is None:
            try:
                from opentelemetry.exporter.otlp.proto.http.trace_exporter import OTLPSpanExporter
            except ImportError as exc:
                raise TracingConfigError(
                    "OTLP export needs opentelemetry-exporter-otlp-proto-http (the otel extra)"
                ) from exc
            service = {} if os.environ.get("OTEL_SERVICE_NAME") else {"service.name": "lgvln"}
            provider = TracerProvider(resource=Resource.create(service))
            url = endpoint.rstrip("/") + "/v1/traces" if endpoint else None
            provider.add_span_processor(BatchSpanProcessor(OTLPSpanExporter(endpoint=url)))
        self.provider = provider
        self._tracer = provider.get_tracer(OTEL_SCOPE)
        # an episode's root spans take the episode's trace id (trace_id_of), in every process
        ids = getattr(self._tracer, "id_generator", None)
        self._ids: _EpisodeIdGenerator | None = None
        if ids is not None:
            self._ids = _EpisodeIdGenerator(ids)
            self._tracer.id_generator = self._ids
        from opentelemetry import trace as _trace

        self._trace_api = _trace
        self._open: dict[str, Any] = {}  # our span id -> the live OTel span
        self._lock = threading.Lock()

    def _parent_context(self, parent_id: str | None) -> Any:
        with self._lock:
            parent = self._open.get(parent_id) if parent_id is not None else None
        return None if parent is None else self._trace_api.set_span_in_context(parent)

    def opened(self, span: OpenSpan, trace_id: str | None) -> None:
        """A structural span starts: it becomes a live OTel span, the parent of what follows."""
        ctx = self._parent_context(span.parent_id)
        if ctx is None and self._ids is not None and trace_id is not None:
            self._ids.next_trace_id = int(trace_id, 16)
        otel = self._tracer.start_span(
            span.name,
            context=ctx,
            attributes=_otel_attributes(span),
            start_time=int(span.started_unix_s * 1e9),
        )
        with self._lock:
            self._open[span.span_id] = otel

    def record(self, span: Span) -> None:
        start_ns = int(span.started_unix_s * 1e9)
        end_ns = start_ns + int(span.duration_ms * 1e6)
        with self._lock:
            live = self._open.pop(span.span_id, None) if span.span_id is not None else None
        if live is not None:  # the end of a structural span
            if span.error is not None:
                live.set_status(self._status(self._error_code, span.error))
            live.end(end_time=end_ns)
            return
        ctx = self._parent_context(span.parent_id)
        if ctx is None and self._ids is not None and span.trace_id is not None:
            self._ids.next_trace_id = int(span.trace_id, 16)
        otel = self._tracer.start_span(
            span.tool, context=ctx, attributes=_otel_attributes(span), start_time=start_ns
        )
        if span.error is not None:
            otel.set_status(self._status(self._error_code, span.error))
        otel.end(end_time=end_ns)

    def flush(self, timeout_ms: int = 30_000) -> bool:
        """Exports what is buffered; False when it did not finish in time."""
        return bool(self.provider.force_flush(timeout_ms))

    def shutdown(self) -> None:
        self.provider.shutdown()


class _EpisodeIdGenerator:
    """The SDK's id generator, except that a root span takes the trace id it is told (once)."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.next_trace_id: int | None = None

    def generate_span_id(self) -> int:
        return int(self.inner.generate_span_id())

    def generate_trace_id(self) -> int:
        tid, self.next_trace_id = self.next_trace_id, None
        return int(self.inner.generate_trace_id()) if tid is None else tid

    def is_trace_id_random(self) -> bool:
        return False  # derived from the thread id (trace_id_of)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


_OTEL: OtelRecorder | None = None


def otel_requested() -> bool:
    """Whether the environment asks for OTLP export (an OTLP endpoint is set, the SDK not disabled)."""
    if os.environ.get("OTEL_SDK_DISABLED", "").strip().lower() == "true":
        return False
    return bool(
        os.environ.get("OTEL_EXPORTER_OTLP_TRACES_ENDPOINT") or os.environ.get("OTEL_EXPORTER_OTLP_ENDPOINT")
    )


def configure_otel(provider: Any = None, endpoint: str | None = None) -> OtelRecorder:
    """Turns OpenTelemetry export on for this process (see :class:`OtelRecorder`); the current and
    every later tracer installed with :func:`set_tracer` or made active with :func:`using` exports
    its spans. Replaces (and shuts down) a previous configuration."""
    global _OTEL
    previous, _OTEL = _OTEL, OtelRecorder(provider, endpoint)
    if previous is not None:
        _detach(previous)
        previous.shutdown()
    _attach_otel(get_tracer())
    return _OTEL


def otel_recorder() -> OtelRecorder | None:
    """The process's OTel recorder, made from the environment on first use when it asks for one."""
    if _OTEL is None and otel_requested():
        configure_otel()
    return _OTEL


def disable_otel() -> None:
    """Stops exporting: flushes and shuts the recorder down and detaches it from the tracer."""
    global _OTEL
    if _OTEL is None:
        return
    _detach(_OTEL)
    _OTEL.shutdown()
    _OTEL = None


#: the tracers the OTel recorder was attached to (it leaves them all when export stops)
_WITH_OTEL: weakref.WeakSet[Tracer] = weakref.WeakSet()


def _detach(rec: OtelRecorder) -> None:
    for t in list(_WITH_OTEL):
        t.recorders[:] = [r for r in t.recorders if r is not rec]
    _WITH_OTEL.clear()


def _attach_otel(tracer: Tracer) -> None:
    rec = otel_recorder()
    if rec is not None and not any(r is rec for r in tracer.recorders):
        tracer.recorders.append(rec)
        _WITH_OTEL.add(tracer)


def get_tracer() -> Tracer:
    """The active tracer: the running graph's (``RunContext.tracer``, see :func:`using`), else the
    process's default (by default one in-memory recorder)."""
    return _ACTIVE.get() or _DEFAULT


def set_tracer(tracer: Tracer) -> Tracer:
    """Installs ``tracer`` as the process's default (calls outside any run) and returns the
    previous one. When OpenTelemetry export is configured (:func:`configure_otel` or the
    ``OTEL_EXPORTER_OTLP_*`` environment), the tracer also gets the process's :class:`OtelRecorder`."""
    global _DEFAULT
    _attach_otel(tracer)
    previous, _DEFAULT = _DEFAULT, tracer
    return previous


@contextlib.contextmanager
def using(tracer: Tracer) -> Iterator[Tracer]:
    """Makes ``tracer`` (a run's ``RunContext.tracer``) the active one for the calls inside; it
    gets the OTel recorder when export is configured, as :func:`set_tracer` does."""
    _attach_otel(tracer)
    token = _ACTIVE.set(tracer)
    try:
        yield tracer
    finally:
        _ACTIVE.reset(token)


def current_scope() -> TraceScope:
    return _SCOPE.get()


@contextlib.contextmanager
def scope(**fields: Any) -> Iterator[TraceScope]:
    """Sets episode / step / subgraph / node for the calls inside; unspecified fields are inherited."""
    new = dataclasses.replace(_SCOPE.get(), **fields)
    token = _SCOPE.set(new)
    try:
        yield new
    finally:
        _SCOPE.reset(token)


def call(tool: str, fn: Callable[P, R], /, *args: P.args, **kwargs: P.kwargs) -> R:
    """Runs ``fn`` through the active tracer (see :meth:`Tracer.call`)."""
    return get_tracer().call(tool, fn, *args, **kwargs)


def llm_call(model: str, fn: Callable[P, R], /, *args: P.args, **kwargs: P.kwargs) -> R:
    """Runs a chat model call through the active tracer (see :meth:`Tracer.llm_call`)."""
    return get_tracer().llm_call(model, fn, *args, **kwargs)


def inner_step(step: int) -> None:
    """Inside a node whose work holds several decision steps (recovery's panorama): the calls that
    follow belong to step ``step``. Closes the node's previous inner step span and opens this one;
    the node's span closes the last one."""
    t = get_tracer()
    t.close_kinds(("step",))  # only inner steps sit above a node span
    sc = dataclasses.replace(_SCOPE.get(), step=step)
    _SCOPE.set(sc)  # the node's scope context is reset when the node returns
    t.open("step", f"step {step}", sc, step=step, inner=True)


def traced(tool: str) -> Callable[[Callable[P, R]], Callable[P, R]]:
    """Decorator form of :func:`call`; looks the tracer up at call time."""

    def wrap(fn: Callable[P, R]) -> Callable[P, R]:
        @functools.wraps(fn)
        def inner(*args: P.args, **kwargs: P.kwargs) -> R:
            return get_tracer().call(tool, fn, *args, **kwargs)

        return inner

    return wrap
