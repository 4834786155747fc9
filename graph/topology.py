"""Editable topology: the whole graph as data that a researcher can change, check and rerun.

- **Nodes** are functions marked with :func:`node` with what they declare: the state keys they read
  and write, the state keys among their reads that an earlier node of the same subgraph run must
  have written (``fresh``), the typed step values they take from and give to the other nodes of the
  step (``takes`` / ``gives``, see :class:`graph.context.StepData`) and the signals they may end
  their subgraph run with (``emits``). The builder holds every node to its declaration at run time:
  a node sees only the state keys it declared, may write only those it declared, and reads or gives
  only the step values it declared.
- **Subgraphs** are named chains of nodes. ``entry`` is the subgraph an episode starts with; a
  subgraph without a route ends the episode.
- **Routes** are tables: after subgraph ``S`` its router (:func:`router`, whose outputs are
  declared) turns the signal the run of ``S`` ended with into an outcome, and the route maps every
  outcome to the subgraph that runs next. Nodes never name a subgraph; they only say what happened
  (``"failure"``, ``"stop"``...), so removing recovery is one line of data.

- **The node library** (:class:`NodeLibrary`) is what a topology's names resolve to: the nodes and
  routers of an explicit list of modules (``graph.nodes.default_library()``: the paper's; a
  caller adds its own with :meth:`NodeLibrary.with_modules`). ``build_graph`` and
  :func:`check_topology` take it as an argument; nothing registers itself by being imported.

:func:`check_topology` checks all of that before anything is compiled; ``lgvln graph check`` prints
its problems. A topology file (TOML or YAML) edits the default topology and may name ``plugins``:
modules (importable from the file's directory or ``sys.path``) whose ``@node`` functions and
``router`` declarations join the library (:meth:`NodeLibrary.with_plugins`).
"""

from __future__ import annotations

import difflib
import importlib
import sys
import tomllib
import typing
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

from langgraph.types import RetryPolicy

NodeFn = Callable[..., Any]

#: state keys the builder writes itself: the subgraph in progress, the signal of this run (None at
#: its start) and the (subgraph, signal) that routed to it
GRAPH_KEYS = frozenset({"phase", "signal", "came_from"})


@dataclass(frozen=True)
class NodeSpec:
    """A declared node (:func:`node`): the function and what it declares (see the module docstring)."""

    name: str
    fn: NodeFn
    reads: frozenset[str]
    writes: frozenset[str]
    retry: RetryPolicy | None = None
    doc: str = ""
    fresh: frozenset[str] = frozenset()
    requires: frozenset[str] = frozenset()
    takes: frozenset[str] = frozenset()
    gives: frozenset[str] = frozenset()
    emits: frozenset[str] = frozenset()
    module: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "module": self.module,
            "doc": self.doc,
            "reads": sorted(self.reads),
            "writes": sorted(self.writes),
            "fresh": sorted(self.fresh),
            "requires": sorted(self.requires),
            "takes": sorted(self.takes),
            "gives": sorted(self.gives),
            "emits": sorted(self.emits),
        }


#: the attribute of a node function that holds its NodeSpec (set by :func:`node`)
_SPEC_ATTR = "__lgvln_node__"


def node_spec(fn: object) -> NodeSpec | None:
    """The declaration :func:`node` attached to ``fn`` (None for any other object)."""
    spec = getattr(fn, _SPEC_ATTR, None)
    return spec if isinstance(spec, NodeSpec) else None


def node(
    name: str,
    *,
    reads: Iterable[str] = (),
    writes: Iterable[str] = (),
    fresh: Iterable[str] = (),
    requires: Iterable[str] = (),
    takes: Iterable[str] = (),
    gives: Iterable[str] = (),
    emits: Iterable[str] = (),
    retry: RetryPolicy | None = None,
) -> Callable[[NodeFn], NodeFn]:
    """Registers a node function ``(state, runtime) -> dict`` under ``name``.

    ``reads`` / ``writes``: state keys; ``fresh``: reads that an earlier node of the same subgraph
    run must write (this step's value, not the last step's); ``requires``: reads whose initial value
    the node cannot use, so some node must write them before it on every path from the start;
    ``takes`` / ``gives``: step values
    (:data:`graph.context.STEP_VALUES`); ``emits``: signals the node may set as ``{"signal": ...}``
    (its writes then include ``signal``). The declaration is attached to the function; a
    :class:`NodeLibrary` made from its module finds it."""

    def deco(fn: NodeFn) -> NodeFn:
        emitted = frozenset(emits)
        spec = NodeSpec(
            name=name,
            fn=fn,
            reads=frozenset(reads) | frozenset(fresh) | frozenset(requires),
            writes=frozenset(writes) | ({"signal"} if emitted else frozenset()),
            retry=retry,
            doc=(fn.__doc__ or "").strip().split("\n")[0],
            fresh=frozenset(fresh),
            requires=frozenset(requires),
            takes=frozenset(takes),
            gives=frozenset(gives),
            emits=emitted,
            module=fn.__module__,
        )
        setattr(fn, _SPEC_ATTR, spec)
        return fn

    return deco


# ---- routers ------------------------------------------------------------------------------------


class RouteError(RuntimeError):
    """A subgraph run ended with a signal its router does not declare (a node broke its declaration)."""


@dataclass(frozen=True)
class RouterSpec:
    """A parent router: the outcomes it may return (``outputs``) and the one it returns when no node
    of the subgraph run set a signal (``default``)."""

    name: str
    outputs: tuple[str, ...]
    default: str
    doc: str = ""

    def __call__(self, state: Mapping[str, Any]) -> str:
        signal = state.get("signal") or self.default
        if signal not in self.outputs:
            raise RouteError(
                f"router {self.name} got signal {signal!r}; it returns one of {', '.join(self.outputs)}"
            )
        return str(signal)

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "outputs": list(self.outputs), "default": self.default, "doc": self.doc}


def router(name: str, outputs: Any, default: str, doc: str = "") -> RouterSpec:
    """A router declaration (a module-level name of a module in the library makes it known).
    ``outputs`` is a ``Literal[...]`` type (or a sequence of names)."""
    names = typing.get_args(outputs) if typing.get_origin(outputs) is typing.Literal else tuple(outputs)
    if not names or not all(isinstance(n, str) for n in names):
        raise ValueError(f"router {name!r}: outputs must be a non-empty Literal of names")
    if default not in names:
        raise ValueError(f"router {name!r}: default {default!r} is not one of its outputs {names}")
    return RouterSpec(name, tuple(names), default, doc)


# ---- the node library ---------------------------------------------------------------------------


@dataclass(frozen=True)
class NodeLibrary:
    """The nodes and routers a topology's names resolve to, collected from an explicit list of
    modules: every module-level function marked with :func:`node` and every :class:`RouterSpec`."""

    nodes: Mapping[str, NodeSpec] = field(default_factory=dict)
    routers: Mapping[str, RouterSpec] = field(default_factory=dict)
    modules: tuple[str, ...] = ()

    def with_modules(self, *modules: ModuleType) -> NodeLibrary:
        """This library and the nodes and routers of ``modules``; a name declared twice by different
        functions or routers is an error naming both modules."""
        nodes, routers = dict(self.nodes), dict(self.routers)
        for mod in modules:
            for value in list(vars(mod).values()):
                spec = node_spec(value)
                if spec is not None:
                    old = nodes.get(spec.name)
                    if old is not None and old.fn is not spec.fn:
                        raise ValueError(
                            f"node {spec.name!r} is declared twice ({old.module} and {spec.module})"
                        )
                    nodes[spec.name] = spec
                elif isinstance(value, RouterSpec):
                    prev = routers.get(value.name)
                    if prev is not None and prev is not value:
                        raise ValueError(f"router {value.name!r} is declared twice (in {mod.__name__})")
                    routers[value.name] = value
        names = tuple(dict.fromkeys((*self.modules, *(m.__name__ for m in modules))))
        return NodeLibrary(nodes, routers, names)

    def with_plugins(self, plugins: Iterable[str], search: Iterable[str | Path] = ()) -> NodeLibrary:
        """This library and the modules named by a topology's ``plugins`` (imported, see
        :func:`import_plugins`)."""
        return self.with_modules(*import_plugins(plugins, search))


# ---- the topology -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Route:
    """After subgraph ``source``, router ``router`` picks an outcome; ``on`` maps it to a subgraph."""

    source: str
    router: str
    on: Mapping[str, str]

    @property
    def targets(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(self.on.values()))


@dataclass
class Topology:
    """The whole graph as data: node chains per subgraph, the route tables, the entry subgraph and
    the plugin modules its nodes come from."""

    subgraphs: dict[str, list[str]]
    routes: dict[str, Route] = field(default_factory=dict)
    entry: str = "initialization"
    plugins: tuple[str, ...] = ()

    def copy(self) -> Topology:
        return Topology(
            {k: list(v) for k, v in self.subgraphs.items()},
            {k: Route(r.source, r.router, dict(r.on)) for k, r in self.routes.items()},
            self.entry,
            self.plugins,
        )

    def _chain(self, subgraph: str) -> list[str]:
        if subgraph not in self.subgraphs:
            raise TopologyError(f"unknown subgraph {subgraph!r} (subgraphs: {', '.join(self.subgraphs)})")
        return self.subgraphs[subgraph]

    def _index(self, subgraph: str, anchor: str) -> int:
        chain = self._chain(subgraph)
        if anchor not in chain:
            raise TopologyError(f"{subgraph} has no node {anchor!r} (its nodes: {', '.join(chain)})")
        return chain.index(anchor)

    def insert_before(self, subgraph: str, anchor: str, name: str) -> Topology:
        """A copy with node ``name`` inserted before ``anchor`` in ``subgraph``."""
        out = self.copy()
        out.subgraphs[subgraph].insert(out._index(subgraph, anchor), name)
        return out

    def insert_after(self, subgraph: str, anchor: str, name: str) -> Topology:
        """A copy with node ``name`` inserted after ``anchor`` in ``subgraph``."""
        out = self.copy()
        out.subgraphs[subgraph].insert(out._index(subgraph, anchor) + 1, name)
        return out

    def remove(self, subgraph: str, name: str) -> Topology:
        out = self.copy()
        out.subgraphs[subgraph].pop(out._index(subgraph, name))
        return out

    def replace(self, subgraph: str, old: str, new: str) -> Topology:
        """A copy with node ``old`` of ``subgraph`` swapped for ``new`` (same place in the chain)."""
        out = self.copy()
        out.subgraphs[subgraph][out._index(subgraph, old)] = new
        return out

    def route(self, source: str, on: Mapping[str, str], router_name: str | None = None) -> Topology:
        """A copy whose route after ``source`` is ``on`` (outcome -> subgraph); the router stays
        unless ``router_name`` is given."""
        out = self.copy()
        old = out.routes.get(source)
        name = router_name or (old.router if old else "")
        out.routes[source] = Route(source, name, dict(on))
        return out

    def possible_outcomes(self, subgraph: str, library: NodeLibrary) -> list[str]:
        """The outcomes a run of ``subgraph`` can end with: its router's default and the signals its
        nodes may emit (all outputs when the router or a node is not in ``library``)."""
        r = self.routes.get(subgraph)
        if r is None:
            return []
        spec = library.routers.get(r.router)
        nodes = [library.nodes.get(n) for n in self.subgraphs.get(subgraph, [])]
        if spec is None or any(n is None for n in nodes):
            return list(r.on)
        emitted = {spec.default}.union(*(n.emits for n in nodes if n is not None))
        return [o for o in r.on if o in emitted]

    def successors(self, subgraph: str, library: NodeLibrary) -> list[str]:
        r = self.routes.get(subgraph)
        outs = self.possible_outcomes(subgraph, library)
        return [] if r is None else list(dict.fromkeys(r.on[o] for o in outs if r.on[o] in self.subgraphs))

    def reachable(self, library: NodeLibrary) -> list[str]:
        """The subgraphs an episode can enter (following only outcomes that can occur), in order."""
        seen = {self.entry}
        todo = [self.entry]
        while todo:
            for nxt in self.successors(todo.pop(), library):
                if nxt not in seen:
                    seen.add(nxt)
                    todo.append(nxt)
        return [sg for sg in self.subgraphs if sg in seen]

    def as_dict(self) -> dict[str, Any]:
        return {
            "entry": self.entry,
            "plugins": list(self.plugins),
            "subgraphs": {k: list(v) for k, v in self.subgraphs.items()},
            "routes": {k: {"router": r.router, "on": dict(r.on)} for k, r in self.routes.items()},
        }

    def describe(self, library: NodeLibrary) -> dict[str, Any]:
        """The topology as data for ``lgvln graph show --format json``: subgraphs with their nodes,
        routes with their routers, possible outputs and targets."""
        rs = library.routers
        reach = set(self.reachable(library))
        return {
            "entry": self.entry,
            "plugins": list(self.plugins),
            "subgraphs": [
                {
                    "name": sg,
                    "nodes": list(chain),
                    "reachable": sg in reach,
                    "ends_episode": sg not in self.routes,
                }
                for sg, chain in self.subgraphs.items()
            ],
            "routes": [
                {
                    "after": sg,
                    "router": r.router,
                    "outputs": list(rs[r.router].outputs) if r.router in rs else None,
                    "default": rs[r.router].default if r.router in rs else None,
                    "on": dict(r.on),
                }
                for sg, r in self.routes.items()
            ],
        }


class TopologyError(ValueError):
    """A topology that cannot be compiled or loaded; the message says what and where."""


# ---- files --------------------------------------------------------------------------------------


def _as_str_list(value: Any, where: str) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise TopologyError(f"{where} must be a list of names")
    return list(value)


def import_plugins(plugins: Iterable[str], search: Iterable[str | Path] = ()) -> list[ModuleType]:
    """Imports every plugin module (whose nodes and routers :meth:`NodeLibrary.with_plugins` adds);
    ``search``: directories tried first (a topology file's own directory). A plugin that cannot be
    imported is a one-line :class:`TopologyError` naming it."""
    for d in search:
        p = str(Path(d).resolve())
        if Path(p).is_dir() and p not in sys.path:
            sys.path.insert(0, p)
    out = []
    for name in plugins:
        try:
            out.append(importlib.import_module(name))
        except Exception as exc:
            raise TopologyError(f"plugin {name!r} cannot be imported: {type(exc).__name__}: {exc}") from None
    return out


def topology_from_mapping(
    data: Mapping[str, Any], base: Topology, search: Iterable[str | Path] = (), load_plugins: bool = True
) -> Topology:
    """Applies a mapping like the TOML/YAML file format to ``base``.

    Format: ``plugins = ["my_nodes"]`` imports modules; ``entry = "initialization"`` sets the entry
    subgraph; ``[subgraphs] navigation = ["observe", ...]`` replaces (or adds) a chain; ``[[insert]]``
    lists ``{subgraph, before | after, node}``; ``[[remove]]`` lists ``{subgraph, node}``;
    ``[[replace]]`` lists ``{subgraph, node, with}``; ``[routes.X]`` replaces the route after X:
    ``router`` (default: the base route's) and ``on = {outcome = subgraph, ...}`` naming a subgraph
    for every outcome of the router.
    """
    unknown = set(data) - {"plugins", "entry", "subgraphs", "insert", "remove", "replace", "routes"}
    if unknown:
        raise TopologyError(
            f"unknown top-level keys {sorted(unknown)} "
            "(known: plugins, entry, subgraphs, insert, remove, replace, routes)"
        )
    topo = base.copy()
    plugins = tuple(_as_str_list(data.get("plugins", []), "plugins"))
    if load_plugins:
        import_plugins(plugins, search)
    topo.plugins = tuple(dict.fromkeys((*base.plugins, *plugins)))
    if "entry" in data:
        topo.entry = str(data["entry"])
    for name, chain in dict(data.get("subgraphs", {})).items():
        topo.subgraphs[str(name)] = _as_str_list(chain, f"subgraphs.{name}")
    for kind in ("insert", "remove", "replace"):
        for entry in list(data.get(kind, [])):
            if not isinstance(entry, Mapping):
                raise TopologyError(f"bad {kind} entry {entry!r}: expected a table")
            try:
                sg, name = str(entry["subgraph"]), str(entry["node"])
                if kind == "remove":
                    topo = topo.remove(sg, name)
                elif kind == "replace":
                    topo = topo.replace(sg, name, str(entry["with"]))
                elif "before" in entry:
                    topo = topo.insert_before(sg, str(entry["before"]), name)
                elif "after" in entry:
                    topo = topo.insert_after(sg, str(entry["after"]), name)
                else:
                    raise TopologyError("an insert needs 'before' or 'after'")
            except KeyError as exc:
                raise TopologyError(f"bad {kind} entry {dict(entry)!r}: missing {exc}") from None
            except TopologyError as exc:
                raise TopologyError(f"bad {kind} entry {dict(entry)!r}: {exc}") from None
    for source, spec in dict(data.get("routes", {})).items():
        if not isinstance(spec, Mapping):
            raise TopologyError(f"routes.{source} must be a table")
        old = topo.routes.get(str(source))
        if "targets" in spec:
            outs = ", ".join(old.on) if old else "..."  # the outcomes the base route maps
            raise TopologyError(
                f"routes.{source}: 'targets' is the old format; a route maps every outcome of its "
                f"router to a subgraph: on = {{...}} with {outs}"
            )
        # YAML 1.1 reads a bare `on:` key as the boolean true
        on = spec.get("on", spec.get(True))
        if not isinstance(on, Mapping) or not all(isinstance(v, str) for v in on.values()):
            raise TopologyError(f"routes.{source}.on must be a table outcome = subgraph")
        name = str(spec.get("router", old.router if old else ""))
        topo.routes[str(source)] = Route(str(source), name, {str(k): str(v) for k, v in on.items()})
    return topo


def parse_topology_text(text: str, fmt: str, where: str = "topology") -> dict[str, Any]:
    """The mapping of a topology file's text (``fmt``: ``toml`` or ``yaml``)."""
    data: Any
    if fmt == "toml":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise TopologyError(f"{where}: invalid TOML: {exc}") from None
    elif fmt == "yaml":
        import yaml

        try:
            data = yaml.safe_load(text) or {}
        except yaml.YAMLError as exc:
            raise TopologyError(f"{where}: invalid YAML: {exc}") from None
    else:
        raise TopologyError(f"{where}: topology files are .toml, .yaml or .yml")
    if not isinstance(data, dict):
        raise TopologyError(f"{where}: the top level must be a table/mapping")
    return data


@dataclass(frozen=True)
class TopologySource:
    """A topology file as a thread records it: its text, format and where it was read from, so a
    resume, fork, history or trace rebuilds the same topology without the file."""

    text: str
    fmt: str
    path: str

    @staticmethod
    def read(path: str | Path) -> TopologySource:
        p = Path(path)
        if not p.is_file():
            raise TopologyError(f"topology file {p} does not exist")
        fmt = {".toml": "toml", ".yaml": "yaml", ".yml": "yaml"}.get(p.suffix)
        if fmt is None:
            raise TopologyError(f"{p}: topology files are .toml, .yaml or .yml")
        return TopologySource(p.read_text(), fmt, str(p.resolve()))

    def load(self, base: Topology, load_plugins: bool = True) -> Topology:
        data = parse_topology_text(self.text, self.fmt, self.path)
        return topology_from_mapping(data, base, [Path(self.path).parent], load_plugins)

    def to_json(self) -> dict[str, str]:
        return {"text": self.text, "format": self.fmt, "path": self.path}

    @staticmethod
    def from_json(d: Mapping[str, Any]) -> TopologySource:
        return TopologySource(str(d["text"]), str(d["format"]), str(d.get("path", "topology")))


def load_topology(path: str | Path, base: Topology) -> Topology:
    """Reads a topology edit from a ``.toml``, ``.yaml`` or ``.yml`` file (importing its plugins)."""
    return TopologySource.read(path).load(base)


# ---- the check ----------------------------------------------------------------------------------


def _known(name: str, known: Iterable[str]) -> str:
    names = sorted(known)
    close = difflib.get_close_matches(name, names, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"(known: {', '.join(names)}){hint}"


def check_topology(topo: Topology, library: NodeLibrary) -> list[str]:
    """Every problem that would make the topology fail at run time with the nodes and routers of
    ``library`` (empty when it is valid).

    Checked: the entry and every node exist; every route names a known router and maps each of its
    outputs (and nothing else) to a known subgraph; every signal a node may emit is an output of its
    subgraph's router; an episode-ending subgraph (no route) is reachable from every subgraph an
    episode can enter and writes ``done``; reads and writes are state keys; ``fresh`` reads are
    written, and required step values given, by an earlier node of the same subgraph run; step
    values are declared (:data:`graph.context.STEP_VALUES`)."""
    from graph.context import STEP_VALUES
    from graph.state import STATE_KEYS

    reg, rts = library.nodes, library.routers
    problems: list[str] = []
    if topo.entry not in topo.subgraphs:
        problems.append(f"entry subgraph {topo.entry!r} does not exist {_known(topo.entry, topo.subgraphs)}")
    for sg, chain in topo.subgraphs.items():
        if not chain:
            problems.append(f"subgraph {sg!r} has no nodes")
        if len(set(chain)) != len(chain):
            problems.append(f"subgraph {sg!r} lists a node twice")
        for n in chain:
            if n not in reg:
                problems.append(f"{sg}: node {n!r} is not in the node library {_known(n, reg)}")
    # routes: a table for every outcome of the router
    for sg, route in topo.routes.items():
        if sg not in topo.subgraphs:
            problems.append(f"route after unknown subgraph {sg!r} {_known(sg, topo.subgraphs)}")
            continue
        spec = rts.get(route.router)
        if spec is None:
            problems.append(
                f"route after {sg!r} uses unknown router {route.router!r} {_known(route.router, rts)}"
            )
            continue
        for out in spec.outputs:
            if out not in route.on:
                problems.append(
                    f"route after {sg!r} omits outcome {out!r} of router {spec.name} "
                    f"(it must map each of: {', '.join(spec.outputs)})"
                )
        for out, target in route.on.items():
            if out not in spec.outputs:
                problems.append(
                    f"route after {sg!r} maps {out!r}, which router {spec.name} never returns "
                    f"(outputs: {', '.join(spec.outputs)})"
                )
            if target not in topo.subgraphs:
                problems.append(
                    f"route after {sg!r} targets unknown subgraph {target!r} {_known(target, topo.subgraphs)}"
                )
        for n in topo.subgraphs[sg]:
            ns = reg.get(n)
            for sig in sorted(ns.emits - set(spec.outputs)) if ns else ():
                problems.append(
                    f"{sg}.{n} may end the run with signal {sig!r}, which router {spec.name} does not "
                    f"return (outputs: {', '.join(spec.outputs)})"
                )
    # the episode ends: from every reachable subgraph an ending subgraph is reachable
    reach = topo.reachable(library) if topo.entry in topo.subgraphs else []
    ends = [sg for sg in reach if sg not in topo.routes]
    if reach and not ends:
        problems.append("no subgraph ends the episode (every reachable subgraph has a route)")
    for sg in reach:
        seen, todo = {sg}, [sg]
        while todo:
            for nxt in topo.successors(todo.pop(), library):
                if nxt not in seen:
                    seen.add(nxt)
                    todo.append(nxt)
        if ends and not any(e in seen for e in ends):
            problems.append(f"no episode-ending subgraph ({', '.join(ends)}) is reachable from {sg!r}")
    # a loop of subgraphs must take actions: the budget counts them (``step``)
    acting = {sg for sg in reach if any("step" in reg[n].writes for n in topo.subgraphs[sg] if n in reg)}
    idle = [sg for sg in reach if sg not in acting]
    for sg in idle:
        seen, todo = set(), [sg]
        while todo:
            for nxt in topo.successors(todo.pop(), library):
                if nxt in idle and nxt not in seen:
                    seen.add(nxt)
                    todo.append(nxt)
        if sg in seen:
            problems.append(
                f"{sg!r} can loop back to itself through subgraphs that take no action (no node writes "
                "'step'): the action budget would never end the episode"
            )
    for sg in ends:
        if not any("done" in reg[n].writes for n in topo.subgraphs[sg] if n in reg):
            problems.append(f"subgraph {sg!r} ends the episode but none of its nodes writes 'done'")
    problems += _check_produced(topo, library, reach)
    # declarations, in execution order within each subgraph run
    for sg, chain in topo.subgraphs.items():
        written: set[str] = set()
        given: set[str] = set()
        for n in chain:
            ns = reg.get(n)
            if ns is None:
                continue
            for key in sorted((ns.reads | ns.writes) - STATE_KEYS):
                problems.append(f"{sg}.{n} declares {key!r}, which is not a state key")
            for key in sorted(ns.fresh - written):
                later = [m for m in chain[chain.index(n) + 1 :] if m in reg and key in reg[m].writes]
                where = f" (written by {', '.join(later)}, which runs after it)" if later else ""
                problems.append(
                    f"{sg}.{n} reads {key!r} of this run before any node of {sg} writes it{where}"
                )
            for value in sorted((ns.takes | ns.gives) - set(STEP_VALUES)):
                problems.append(f"{sg}.{n} declares step value {value!r} {_known(value, STEP_VALUES)}")
            own = ns.gives  # a node may read back what it gave itself
            for value in sorted(
                v for v in ns.takes - given - own if v in STEP_VALUES and STEP_VALUES[v].required
            ):
                later = [m for m in chain[chain.index(n) + 1 :] if m in reg and value in reg[m].gives]
                where = f" (given by {', '.join(later)}, which runs after it)" if later else ""
                problems.append(
                    f"{sg}.{n} takes step value {value!r} before any node of {sg} gives it{where}"
                )
            written |= ns.writes
            given |= ns.gives
    return problems


def _check_produced(topo: Topology, library: NodeLibrary, reach: list[str]) -> list[str]:
    """A node's ``requires`` need a writer before it on every path from the start (a
    must-be-written data flow over the node graph, routes included)."""
    from graph.state import STATE_KEYS

    reg = library.nodes
    if not reach or any(n not in reg for sg in reach for n in topo.subgraphs[sg]):
        return []
    nodes = [(sg, i) for sg in reach for i in range(len(topo.subgraphs[sg]))]
    preds: dict[tuple[str, int], list[tuple[str, int]]] = {n: [] for n in nodes}
    for sg in reach:
        chain = topo.subgraphs[sg]
        for i in range(1, len(chain)):
            preds[(sg, i)].append((sg, i - 1))
        for nxt in topo.successors(sg, library):  # a subgraph run always reaches its last node
            preds[(nxt, 0)].append((sg, len(chain) - 1))
    initial: set[str] = set()
    out = {n: set(STATE_KEYS) for n in nodes}
    changed = True
    while changed:
        changed = False
        for n in nodes:
            sg, i = n
            ins = [out[p] for p in preds[n]]
            if n == (topo.entry, 0):
                ins.append(initial)
            inn = set.intersection(*ins) if ins else set(initial)
            new = inn | reg[topo.subgraphs[sg][i]].writes
            if new != out[n]:
                out[n] = new
                changed = True
    problems = []
    for sg, i in nodes:
        spec = reg[topo.subgraphs[sg][i]]
        ins = [out[p] for p in preds[(sg, i)]] + ([initial] if (sg, i) == (topo.entry, 0) else [])
        inn = set.intersection(*ins) if ins else set(initial)
        for key in sorted(spec.requires - inn):
            writers = sorted(
                {
                    f"{s}.{n}"
                    for s, c in topo.subgraphs.items()
                    for n in c
                    if n in reg and key in reg[n].writes
                }
            )
            problems.append(
                f"{sg}.{spec.name} reads {key!r}, which no node writes before it on every path "
                "from the start "
                f"(it cannot use the initial value; written by: {', '.join(writers) or 'nothing'})"
            )
    return problems
