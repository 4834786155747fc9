"""A perception backend that raises is retried by the node's policy, then the episode goes on
without semantic evidence (a clean failure in the trace), never a crash."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from evals.agent import RunSpec, build_runner
from graph import tracing
from graph.env import Observation
from graph.store import CheckpointStore


class CrashingSemantics:
    """A hostile backend implementing the detection / relevance / region protocols."""

    name = "crashing"

    def __init__(self) -> None:
        self.calls = 0

    def detect(self, obs: Observation, phrases: Sequence[str]) -> list[Any]:
        self.calls += 1
        raise RuntimeError("detector server went away")

    def relevance(self, obs: Observation, text: str, valid: Any = None) -> Any:
        self.calls += 1
        raise RuntimeError("relevance model crashed")

    def region_probability(self, obs: Observation, region: str) -> float:
        self.calls += 1
        raise RuntimeError("vqa crashed")


def test_crashing_semantic_backend_is_retried_then_skipped(tmp_path: Path) -> None:
    with CheckpointStore(tmp_path / "c.db") as store:
        spec = RunSpec(episode_id=1, profile="oracle", max_actions=6)
        runner, ep = build_runner(spec, store)
        mem = tracing.MemoryRecorder()
        runner.ctx.tracer = tracing.Tracer([mem])
        bad = CrashingSemantics()
        stack = runner.ctx.perception
        stack.detector = stack.relevance_source = stack.region = bad
        out = runner.start(
            "c", str(ep.episode_id), ep.instruction.instruction_text, 1, {"spec": spec.to_json()}
        )
    assert out["done"] and out["record"] is not None
    # the whole budget instead of a crash; out of budget, the episode ends without STOP
    assert out["step"] == 6, "the episode used its whole budget instead of crashing"
    assert out["record"]["metrics"]["steps_taken"] == 6 and out["record"]["metrics"]["success"] == 0.0
    assert bad.calls >= 2
    errors = [s for s in mem.spans if s.error and "crashing" in s.tool]
    assert errors and all("RuntimeError" in (s.error or "") for s in errors)
    assert "RuntimeError" in out["perception_cache"].get("error", "")
