"""Editable topology: nodes come from a registry with declared reads and writes; the topology of each
subgraph is data (Python or a TOML/YAML file) that a researcher can change and re-check.

A subgraph is an ordered chain of registered nodes. A node may end its subgraph early by returning
``Command(goto=END)`` (it declares that with ``may_exit=True``). Between subgraphs the parent graph
routes with typed routers (``graph.routing``). ``check_topology`` validates a topology before it is
compiled: every node and route target exists, every read is written upstream or by the initial
state, and termination is reachable from every subgraph.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from langgraph.types import RetryPolicy

SUBGRAPHS = ("initialization", "navigation", "recovery", "termination")

NodeFn = Callable[..., Any]


@dataclass(frozen=True)
class NodeSpec:
    """A registered node: the function and the state keys it reads and writes."""

    name: str
    fn: NodeFn
    reads: frozenset[str]
    writes: frozenset[str]
    retry: RetryPolicy | None = None
    may_exit: bool = False
    doc: str = ""


REGISTRY: dict[str, NodeSpec] = {}


def node(
    name: str,
    *,
    reads: Iterable[str] = (),
    writes: Iterable[str] = (),
    retry: RetryPolicy | None = None,
    may_exit: bool = False,
) -> Callable[[NodeFn], NodeFn]:
    """Registers a node function under ``name`` with its declared reads and writes."""

    def deco(fn: NodeFn) -> NodeFn:
        if name in REGISTRY and REGISTRY[name].fn is not fn:
            raise ValueError(f"node {name!r} is registered twice")
        REGISTRY[name] = NodeSpec(
            name=name,
            fn=fn,
            reads=frozenset(reads),
            writes=frozenset(writes),
            retry=retry,
            may_exit=may_exit,
            doc=(fn.__doc__ or "").strip().split("\n")[0],
        )
        return fn

    return deco


@dataclass(frozen=True)
class ParentRoute:
    """After ``source`` finishes, the parent router named ``router`` picks one of ``targets``."""

    source: str
    router: str
    targets: tuple[str, ...]


@dataclass
class Topology:
    """The whole graph as data: node chains per subgraph and the parent routes."""

    subgraphs: dict[str, list[str]]
    routes: dict[str, ParentRoute] = field(default_factory=dict)

    def copy(self) -> Topology:
        return Topology({k: list(v) for k, v in self.subgraphs.items()}, dict(self.routes))

    def insert_before(self, subgraph: str, anchor: str, name: str) -> Topology:
        """A copy with node ``name`` inserted before ``anchor`` in ``subgraph``."""
        out = self.copy()
        chain = out.subgraphs[subgraph]
        chain.insert(chain.index(anchor), name)
        return out

    def remove(self, subgraph: str, name: str) -> Topology:
        out = self.copy()
        out.subgraphs[subgraph].remove(name)
        return out

    def as_dict(self) -> dict[str, Any]:
        return {
            "subgraphs": {k: list(v) for k, v in self.subgraphs.items()},
            "routes": {k: {"router": r.router, "targets": list(r.targets)} for k, r in self.routes.items()},
        }


class TopologyError(ValueError):
    """A topology that cannot be compiled; the message lists every problem found."""


def _as_str_list(value: Any, where: str) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise TopologyError(f"{where} must be a list of node names")
    return list(value)


def topology_from_mapping(data: Mapping[str, Any], base: Topology) -> Topology:
    """Applies a mapping like the TOML/YAML file format to ``base``.

    Format: ``[subgraphs] navigation = ["observe", ...]`` replaces a chain; ``[insert]`` lists
    ``{subgraph, before, node}`` entries; ``[remove]`` lists ``{subgraph, node}``; ``[routes.X]``
    sets ``router`` and ``targets`` of the parent route after subgraph X.
    """
    topo = base.copy()
    for name, chain in dict(data.get("subgraphs", {})).items():
        topo.subgraphs[str(name)] = _as_str_list(chain, f"subgraphs.{name}")
    for entry in list(data.get("insert", [])):
        try:
            topo = topo.insert_before(str(entry["subgraph"]), str(entry["before"]), str(entry["node"]))
        except (KeyError, ValueError) as exc:
            raise TopologyError(f"bad insert entry {entry!r}: {exc}") from exc
    for entry in list(data.get("remove", [])):
        try:
            topo = topo.remove(str(entry["subgraph"]), str(entry["node"]))
        except (KeyError, ValueError) as exc:
            raise TopologyError(f"bad remove entry {entry!r}: {exc}") from exc
    for source, spec in dict(data.get("routes", {})).items():
        targets = tuple(_as_str_list(spec.get("targets"), f"routes.{source}.targets"))
        topo.routes[str(source)] = ParentRoute(str(source), str(spec.get("router", "")), targets)
    return topo


def load_topology(path: str | Path, base: Topology) -> Topology:
    """Reads a topology edit from a ``.toml``, ``.yaml`` or ``.yml`` file."""
    p = Path(path)
    if not p.is_file():
        raise TopologyError(f"topology file {p} does not exist")
    text = p.read_text()
    data: Any
    if p.suffix == ".toml":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise TopologyError(f"{p}: invalid TOML: {exc}") from exc
    elif p.suffix in (".yaml", ".yml"):
        import yaml

        try:
            data = yaml.safe_load(text) or {}
        except yaml.YAMLError as exc:
            raise TopologyError(f"{p}: invalid YAML: {exc}") from exc
    else:
        raise TopologyError(f"{p}: topology files are .toml, .yaml or .yml")
    if not isinstance(data, dict):
        raise TopologyError(f"{p}: the top level must be a table/mapping")
    return topology_from_mapping(data, base)


def check_topology(
    topo: Topology,
    initial_keys: Iterable[str],
    routers: Mapping[str, Any],
    registry: Mapping[str, NodeSpec] | None = None,
) -> list[str]:
    """Returns the list of problems (empty when the topology is valid)."""
    reg = REGISTRY if registry is None else registry
    problems: list[str] = []
    for sg in SUBGRAPHS:
        if sg not in topo.subgraphs:
            problems.append(f"subgraph {sg!r} is missing")
        elif not topo.subgraphs[sg]:
            problems.append(f"subgraph {sg!r} has no nodes")
    for sg, chain in topo.subgraphs.items():
        if sg not in SUBGRAPHS:
            problems.append(f"unknown subgraph {sg!r} (known: {', '.join(SUBGRAPHS)})")
        if len(set(chain)) != len(chain):
            problems.append(f"subgraph {sg!r} lists a node twice")
        for n in chain:
            if n not in reg:
                problems.append(f"{sg}: node {n!r} is not registered")
    # reads must be written upstream: by the initial state, by an earlier node of the same chain,
    # or by any node of any subgraph (state persists across steps and subgraphs)
    written_anywhere = set(initial_keys)
    for chain in topo.subgraphs.values():
        for n in chain:
            if n in reg:
                written_anywhere |= reg[n].writes
    for sg, chain in topo.subgraphs.items():
        for n in chain:
            spec = reg.get(n)
            if spec is None:
                continue
            missing = spec.reads - written_anywhere
            if missing:
                problems.append(f"{sg}.{n} reads {sorted(missing)} which no node or initial state writes")
    for sg in SUBGRAPHS:
        if sg == "termination":
            continue
        route = topo.routes.get(sg)
        if route is None:
            problems.append(f"no parent route after {sg!r}")
            continue
        if route.router not in routers:
            problems.append(f"route after {sg!r} uses unknown router {route.router!r}")
        for t in route.targets:
            if t not in SUBGRAPHS:
                problems.append(f"route after {sg!r} targets unknown subgraph {t!r}")
    # termination reachable from every subgraph
    edges = {sg: set(r.targets) for sg, r in topo.routes.items()}
    for sg in SUBGRAPHS:
        seen, todo = {sg}, [sg]
        while todo:
            cur = todo.pop()
            for nxt in edges.get(cur, ()):
                if nxt not in seen:
                    seen.add(nxt)
                    todo.append(nxt)
        if "termination" not in seen:
            problems.append(f"termination is not reachable from {sg!r}")
    return problems
