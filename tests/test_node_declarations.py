"""Each node's ``@node`` declarations against what it actually touches (graph/README.md §3).

A short episode runs with a checking wrapper around every node that logs the state keys it reads
and the step values it takes and gives; every logged access must be declared, and every declared
state read of a node that ran must be touched (or be listed below as a read that only some
situations make). A node that reads an undeclared state key or step value fails its run."""

from __future__ import annotations

import sys
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from graph import builder
from graph.context import StepData, StepDataError
from graph.nodes import default_library
from graph.state import initial_state
from graph.topology import node

#: declared reads a short oracle episode does not touch: each is read only in a situation it does
#: not meet (a node that ran but never met it must still declare the read)
CONDITIONAL_READS: dict[str, set[str]] = {
    "geometry": {"env_state"},  # when a frame becomes the odometry reference (mono)
    "initial_scan": {"active_index"},  # the value cache of an earlier perception event
    "monitor": {"T_body_to_world", "recovery_attempts"},  # after a recovery
    "perceive": {"episode_id"},  # a failing semantic backend
    "plan": {"targets", "pose_history", "action_history"},  # the end of the instruction, no waypoint
    "refine_target": {"came_from"},  # neither complete nor out of budget
    "track_constraints": {"perception_cache"},  # a stalled sub-instruction re-grounded
}
#: declared step values a short oracle episode does not take
CONDITIONAL_TAKES: dict[str, set[str]] = {"plan": {"frame"}}  # only when recording


class _Log:
    def __init__(self) -> None:
        self.reads: dict[str, set[str]] = defaultdict(set)
        self.step: dict[str, set[tuple[str, str]]] = defaultdict(set)
        self.ran: set[str] = set()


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


def _run_episode(tmp_path: Path, topology: Any = None, max_actions: int = 14) -> dict[str, Any]:
    from evals.agent import RunSpec, build_runner
    from graph.store import open_store

    library = default_library().with_modules(sys.modules[__name__])  # with the probes below
    with open_store(str(tmp_path / "d.db")) as store:
        runner, ep = build_runner(
            RunSpec(episode_id=1, profile="oracle", max_actions=max_actions),
            store,
            topology=topology,
            library=library,
        )
        out: dict[str, Any] = runner.graph.invoke(
            initial_state("1", ep.instruction.instruction_text, 1),
            {"configurable": {"thread_id": "decl"}, "recursion_limit": 400},
            context=runner.ctx,
        )
    return out


def test_every_node_touches_what_it_declares(audit: _Log, tmp_path: Path) -> None:
    out = _run_episode(tmp_path)
    assert out["done"] is True
    assert {"parse_instruction", "initial_scan", "observe", "plan", "act", "finalize"} <= audit.ran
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
        taken = {v for verb, v in audit.step[name] if verb == "takes"}
        for value in sorted(spec.takes - taken - CONDITIONAL_TAKES.get(name, set())):
            problems.append(f"{name} declares taking step value {value!r} but never took it")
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
