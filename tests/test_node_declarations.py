"""Each node's ``@node`` declarations against what it actually touches (graph/README.md §2, §4).

Two short episodes run with a checking wrapper around every node that logs the state keys it
reads and writes and the step values it takes and gives: a plain oracle episode that ends by
itself, and a mono episode (our odometry) with a monitor that fires at once, so it recovers
through every level and its sub-instructions stall. Every logged access must be declared; every
declared read, write, take and give of a node that ran must happen in one of them, or be listed
below as what only a situation they do not meet makes (and such an entry that does happen fails
too, so the tables hold only what is still unmet). A node that reads an undeclared state key or
step value fails its run."""

from __future__ import annotations

import dataclasses
import sys
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from langgraph.types import Command

from graph import builder
from graph.config import AgentConfig
from graph.context import StepData, StepDataError
from graph.nodes import default_library
from graph.state import initial_state
from graph.topology import NodeLibrary, NodeSpec, node

#: declared reads the two audited episodes do not touch: each is read only in a situation they do
#: not meet (a node that ran but never met it must still declare the read); an entry that is read
#: after all fails the test, so the table holds only what is still unmet
CONDITIONAL_READS: dict[str, set[str]] = {
    "perceive": {"episode_id"},  # a failing semantic backend
    "plan": {"targets", "pose_history", "action_history"},  # the end of the instruction, no waypoint
    "refine_target": {"came_from"},  # neither complete nor out of budget
}
#: declared writes the two audited episodes do not make, each written only in a situation they do
#: not meet (checked like CONDITIONAL_READS)
CONDITIONAL_WRITES: dict[str, set[str]] = {
    "parse_instruction": {"outcome"},  # an instruction that cannot be parsed
    "initial_scan": {"outcome"},  # no valid metric scale
    "monitor": {"recovery_attempts", "recovery_level"},  # progress after a recovery
}
#: declared step values a short oracle episode does not take
CONDITIONAL_TAKES: dict[str, set[str]] = {"plan": {"frame"}}  # only when recording


class _Log:
    def __init__(self) -> None:
        self.reads: dict[str, set[str]] = defaultdict(set)
        self.step: dict[str, set[tuple[str, str]]] = defaultdict(set)
        self.ran: set[str] = set()
        self.writes: dict[str, set[str]] = defaultdict(set)


def _audit_view(log: _Log) -> type[builder._StateView]:
    class AuditView(builder._StateView):
        __slots__ = ()

        def __init__(self, state: Any, spec: Any) -> None:
            super().__init__(state, spec)
            log.ran.add(spec.name)

        def _touch(self, key: object) -> None:
            log.reads[self._spec.name].add(str(key))

        def __getitem__(self, key: str) -> Any:
            self._touch(key)
            return super().__getitem__(key)

        def get(self, key: str, default: Any = None) -> Any:
            self._touch(key)
            return super().get(key, default)

        def __contains__(self, key: object) -> bool:
            self._touch(key)
            return super().__contains__(key)

        def __iter__(self) -> Iterator[str]:  # a copy (dict(state), {**state}) touches every key
            for k in dict.keys(self):
                self._touch(k)
            return super().__iter__()

        def keys(self) -> Any:
            for k in dict.keys(self):
                self._touch(k)
            return super().keys()

        def items(self) -> Any:
            for k in dict.keys(self):
                self._touch(k)
            return super().items()

    return AuditView


@pytest.fixture
def audit(monkeypatch: pytest.MonkeyPatch) -> _Log:
    log = _Log()
    monkeypatch.setattr(builder, "_StateView", _audit_view(log))
    get, set_ = StepData._get, StepData._set

    def logged_get(self: StepData, name: str) -> Any:
        if self.node is not None:
            log.step[self.node.name].add(("takes", name))
        return get(self, name)

    def logged_set(self: StepData, name: str, value: Any) -> None:
        if self.node is not None:
            log.step[self.node.name].add(("gives", name))
        set_(self, name, value)

    monkeypatch.setattr(StepData, "_get", logged_get)
    monkeypatch.setattr(StepData, "_set", logged_set)
    return log


def _recording_writes(library: NodeLibrary, log: _Log) -> NodeLibrary:
    """``library`` with every node function wrapped to log the state keys its update writes."""

    def recorded(spec: NodeSpec) -> NodeSpec:
        def fn(state: Any, runtime: Any) -> Any:
            out = spec.fn(state, runtime)
            update = out.update if isinstance(out, Command) else out
            log.writes[spec.name].update(update or {})
            return out

        return dataclasses.replace(spec, fn=fn)

    return NodeLibrary({n: recorded(s) for n, s in library.nodes.items()}, library.routers, library.modules)


def _run_episode(
    tmp_path: Path,
    topology: Any = None,
    max_actions: int = 14,
    *,
    profile: str = "oracle",
    config: AgentConfig | None = None,
    log: _Log | None = None,
) -> dict[str, Any]:
    from evals.agent import RunSpec, build_runner
    from graph.store import open_store

    library = default_library().with_modules(sys.modules[__name__])  # with the probes below
    if log is not None:
        library = _recording_writes(library, log)
    with open_store(str(tmp_path / f"{profile}.db")) as store:
        runner, ep = build_runner(
            RunSpec(episode_id=1, profile=profile, max_actions=max_actions),
            store,
            config=config,
            topology=topology,
            library=library,
        )
        out: dict[str, Any] = runner.graph.invoke(
            initial_state("1", ep.instruction.instruction_text, 1),
            {"configurable": {"thread_id": "decl"}, "recursion_limit": 400},
            context=runner.ctx,
        )
    return out


#: a configuration that meets situations a plain short episode does not: every indicator of the
#: monitor fires at once (a turn in place revisits, any forward is ineffective), so recovery
#: starts at the first steps; a sub-instruction stalls (re-grounded, then skipped) after one step
_FAILURE = {
    "stagnation_threshold": 1,
    "window_steps": 2,
    "recurrence_min_gap_steps": 1,
    "oscillation_count": 1,
    "ineffective_forward_count": 1,
    "min_forward_ratio": 1.0,
}
EAGER = AgentConfig().model_copy(
    update={
        "failure": AgentConfig().failure.model_copy(update=_FAILURE),
        "following": AgentConfig().following.model_copy(update={"stall_steps": 1}),
    }
)


def test_every_node_touches_what_it_declares(audit: _Log, tmp_path: Path) -> None:
    out = _run_episode(tmp_path, log=audit)
    assert out["done"] is True
    # a mono episode (our odometry) that recovers and stalls meets most of the conditional reads
    _run_episode(tmp_path, max_actions=36, profile="mono", config=EAGER, log=audit)
    assert {"parse_instruction", "initial_scan", "observe", "plan", "act", "finalize"} <= audit.ran
    assert {"recovery_level", "recovery_execute", "recovery_check"} <= audit.ran, "the eager run recovers"
    problems = []
    for name in sorted(audit.ran):
        spec = default_library().nodes[name]
        for key in sorted(audit.reads[name] - spec.reads):
            problems.append(f"{name} reads undeclared state key {key!r}")
        for verb, value in sorted(audit.step[name]):
            if value not in (spec.takes if verb == "takes" else spec.gives):
                problems.append(f"{name} {verb} undeclared step value {value!r}")
        for key in sorted(spec.reads - audit.reads[name] - CONDITIONAL_READS.get(name, set())):
            problems.append(f"{name} declares reading {key!r} but never read it")
        for key in sorted(audit.reads[name] & CONDITIONAL_READS.get(name, set())):
            problems.append(f"{name} read {key!r}: no longer a conditional read, drop it from the table")
        taken = {v for verb, v in audit.step[name] if verb == "takes"}
        for value in sorted(spec.takes - taken - CONDITIONAL_TAKES.get(name, set())):
            problems.append(f"{name} declares taking step value {value!r} but never took it")
        given = {v for verb, v in audit.step[name] if verb == "gives"}
        for value in sorted(spec.gives - given):
            problems.append(f"{name} declares giving step value {value!r} but never gave it")
        written = audit.writes[name]
        for key in sorted(spec.writes - written - {"signal"} - CONDITIONAL_WRITES.get(name, set())):
            problems.append(f"{name} declares writing {key!r} but never wrote it")
        for key in sorted(written & CONDITIONAL_WRITES.get(name, set())):
            problems.append(f"{name} wrote {key!r}: no longer a conditional write, drop it from the table")
    assert not problems, "\n".join(problems)


@node("peek_undeclared", reads={"step"})
def _peek_undeclared(state: Any, runtime: Any) -> dict[str, Any]:
    """Reads a state key it does not declare."""
    state["instruction"]
    return {}


@node("probe_undeclared", reads={"step"})
def _probe_undeclared(state: Any, runtime: Any) -> dict[str, Any]:
    """Asks whether the state holds a key it does not declare."""
    _ = "waypoint" in state
    return {}


@node("take_undeclared", reads={"step"})
def _take_undeclared(state: Any, runtime: Any) -> dict[str, Any]:
    """Takes a step value it does not declare."""
    _ = runtime.context.step.obs
    return {}


@pytest.mark.parametrize(
    ("name", "error", "message"),
    [
        ("peek_undeclared", builder.UndeclaredStateError, "reads state key 'instruction'"),
        ("probe_undeclared", builder.UndeclaredStateError, "reads state key 'waypoint'"),
        ("take_undeclared", StepDataError, "reads step value 'obs'"),
    ],
)
def test_a_node_touching_what_it_does_not_declare_fails(
    name: str, error: type[Exception], message: str, tmp_path: Path
) -> None:
    from graph.nodes import default_topology

    topo = default_topology().insert_after("navigation", "observe", name)
    with pytest.raises(error, match=message):
        _run_episode(tmp_path, topo, max_actions=2)
