"""Topology as data: route tables checked against their routers' outputs, reads in execution order,
typed step values, plugins from topology files, clear errors; and the property that an edit which
passes ``graph check`` never fails at run time for a topology reason."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from evals.agent import library_for
from evals.cli import main
from evals.datasets.r2r_ce import Episode
from evals.world.env import HouseEnv
from graph.nodes import default_topology
from graph.topology import Topology, TopologyError, check_topology, load_topology

#: the paper's nodes and the baselines' (what a run's topology may name without plugins)
LIBRARY = library_for(default_topology())


def _problems(topo: Topology) -> str:
    return " | ".join(check_topology(topo, LIBRARY))


def test_the_shipped_topologies_are_valid() -> None:
    root = Path(__file__).parent.parent / "graph" / "topologies"
    for f in ("no_recovery.toml", "verify_stop.toml"):
        topo = load_topology(root / f, default_topology())
        assert check_topology(topo, LIBRARY) == [], f
    nr = load_topology(root / "no_recovery.toml", default_topology())
    assert "recovery" not in nr.reachable(LIBRARY) and nr.routes["navigation"].on["failure"] == "termination"
    vs = load_topology(root / "verify_stop.toml", default_topology())
    assert vs.routes["navigation"].on["stop"] == "verification"


def test_a_route_must_map_every_outcome_of_its_router(tmp_path: Path) -> None:
    # the example: recovery left out of the navigation route
    topo = default_topology().route(
        "navigation", {"continue": "navigation", "stop": "termination", "budget": "termination"}
    )
    assert "omits outcome 'failure' of router after_navigation" in _problems(topo)
    topo = default_topology().route(
        "navigation",
        {
            "continue": "navigation",
            "failure": "recovery",
            "stop": "termination",
            "budget": "termination",
            "flying": "recovery",
        },
    )
    assert "maps 'flying', which router after_navigation never returns" in _problems(topo)
    old = tmp_path / "old.toml"
    old.write_text('[routes.navigation]\ntargets = ["navigation", "termination"]\n')
    with pytest.raises(TopologyError, match=r"old format.*continue, failure, stop, budget"):
        load_topology(old, default_topology())


def test_reads_are_checked_in_execution_order() -> None:
    topo = default_topology()
    topo.subgraphs["navigation"] = ["observe", "geometry", "fuse_map", "act", "plan", "monitor", "commit_map"]
    text = _problems(topo)
    assert (
        "navigation.act reads 'pending_action' of this run before any node of navigation writes it "
        "(written by plan" in text
    )
    topo.subgraphs["navigation"] = ["observe", "fuse_map", "geometry", "plan", "act", "monitor", "commit_map"]
    assert (
        "navigation.fuse_map takes step value 'frame' before any node of navigation gives it "
        "(given by geometry" in _problems(topo)
    )
    # constraint tracking needs its trackers started by the initial orientation
    topo = default_topology().remove("initialization", "initial_orientation")
    assert (
        "track_constraints reads 'constraint_states', which no node writes before it on every path"
        in _problems(topo)
    )
    # a loop of subgraphs that never acts would never spend the budget
    assert "take no action" in _problems(
        default_topology().remove("navigation", "act").remove("recovery", "recovery_execute")
    )
    # removing perception is a valid ablation: its step value is optional
    assert check_topology(default_topology().remove("navigation", "perceive"), LIBRARY) == []


def test_signals_must_be_outputs_of_the_router() -> None:
    topo = default_topology()
    topo.subgraphs["recovery"] = [*topo.subgraphs["recovery"][:-1], "monitor", "commit_map_recovery"]
    assert (
        "recovery.monitor may end the run with signal 'failure', which router after_recovery does not return"
        in _problems(topo)
    )


def test_bad_anchor_lists_the_valid_names(tmp_path: Path) -> None:
    with pytest.raises(
        TopologyError, match=r"navigation has no node 'planner' \(its nodes: observe, geometry"
    ):
        default_topology().insert_before("navigation", "planner", "record_failure")
    f = tmp_path / "bad.toml"
    f.write_text('[[insert]]\nsubgraph = "navigation"\nbefore = "planner"\nnode = "record_failure"\n')
    assert main(["graph", "check", "--topology", str(f)]) == 2


PLUGIN = '''
from graph.topology import node


@node("count_steps", reads={"failure_log", "step"}, writes={"failure_log"})
def count_steps(state, runtime):
    """Logs every decision step (a researcher's probe)."""
    return {"failure_log": [*state["failure_log"], {"step": state["step"], "events": ["probe"]}][-64:]}
'''


def test_plugin_nodes_from_a_topology_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "my_probe_nodes.py").write_text(PLUGIN)
    topo_file = tmp_path / "probe.toml"
    topo_file.write_text(
        textwrap.dedent(
            """
            plugins = ["my_probe_nodes"]
            [[insert]]
            subgraph = "navigation"
            after = "monitor"
            node = "count_steps"
            """
        )
    )
    assert main(["graph", "check", "--topology", str(topo_file), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] and "count_steps" in report["topology"]["subgraphs"]["navigation"]
    assert report["topology"]["plugins"] == ["my_probe_nodes"]
    assert main(["graph", "nodes", "--topology", str(topo_file), "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert (
        rows["count_steps"]["subgraphs"] == ["navigation"]
        and rows["count_steps"]["module"] == "my_probe_nodes"
    )
    assert rows["count_steps"]["doc"] == "Logs every decision step (a researcher's probe)."
    assert rows["plan"]["emits"] == ["stop"] and rows["geometry"]["gives"] == ["frame"]
    assert main(["graph", "show", "--topology", str(topo_file), "--format", "json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    nav = next(r for r in shown["routes"] if r["after"] == "navigation")
    assert nav["router"] == "after_navigation" and nav["outputs"] == ["continue", "failure", "stop", "budget"]
    missing = tmp_path / "missing.yaml"
    missing.write_text("plugins: [no_such_plugin_module]\n")
    assert main(["graph", "check", "--topology", str(missing)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "plugin 'no_such_plugin_module' cannot be imported" in err[0]


# ---- the property: what passes the check runs -----------------------------------------------------

SUBGRAPH_NAMES = ("instruction", "initialization", "navigation", "recovery", "termination")


@st.composite
def edits(draw: st.DrawFn) -> Topology:
    """A random sequence of the edits a researcher makes: remove, insert, move a node, reroute."""
    topo = default_topology()
    names = sorted(n for n in LIBRARY.nodes if not n.startswith("frontier"))
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["remove", "insert", "swap", "reroute"]))
        sg = draw(st.sampled_from(SUBGRAPH_NAMES))
        chain = topo.subgraphs[sg]
        if kind == "remove" and len(chain) > 1:
            chain.pop(draw(st.integers(0, len(chain) - 1)))
        elif kind == "insert":
            chain.insert(draw(st.integers(0, len(chain))), draw(st.sampled_from(names)))
        elif kind == "swap" and len(chain) > 1:
            i = draw(st.integers(0, len(chain) - 2))
            chain[i], chain[i + 1] = chain[i + 1], chain[i]
        elif kind == "reroute" and sg in topo.routes:
            route = topo.routes[sg]
            outcome = draw(st.sampled_from(sorted(route.on)))
            topo = topo.route(sg, {**route.on, outcome: draw(st.sampled_from(SUBGRAPH_NAMES))})
    return topo


@pytest.fixture(scope="module")
def world() -> tuple[HouseEnv, list[Episode]]:
    from evals.agent import RunSpec, load_run_episodes
    from evals.world.env import WorldConfig
    from graph.config import AgentConfig

    episodes = load_run_episodes(RunSpec(episode_id=1))
    env = HouseEnv(episodes=episodes, config=WorldConfig.from_agent_config(AgentConfig()))
    return env, episodes


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(topo=edits())
def test_edits_that_pass_the_check_run(
    topo: Topology, world: tuple[HouseEnv, list[Episode]], tmp_path_factory: pytest.TempPathFactory
) -> None:
    from langgraph.errors import GraphRecursionError

    from evals.agent import RunSpec, build_runner
    from graph.store import open_store

    if check_topology(topo, LIBRARY):
        return  # refused before any run: what the check is for
    env, episodes = world
    db = tmp_path_factory.mktemp("prop") / "p.db"
    with open_store(str(db)) as store:
        runner, ep = build_runner(
            RunSpec(episode_id=1, profile="oracle", max_actions=3),
            store,
            episodes=episodes,
            env=env,
            topology=topo,
        )
        try:
            out = runner.graph.invoke(
                __import__("graph.state", fromlist=["initial_state"]).initial_state(
                    "1", ep.instruction.instruction_text, 1
                ),
                {"configurable": {"thread_id": "p"}, "recursion_limit": 400},
                context=runner.ctx,
            )
        except GraphRecursionError:
            return  # the check does not prove that an episode ends (e.g. without the monitor's budget stop)
    assert out["done"] is True


def test_the_library_holds_the_nodes_of_its_modules_only(tmp_path: Path) -> None:
    """Nodes come from the modules a library is made of; importing a module registers nothing, and
    one name declared by two functions is refused."""
    import types

    from graph.nodes import default_library
    from graph.topology import NodeLibrary, node

    mod = types.ModuleType("probe_nodes")

    @node("probe_library_node", reads={"step"})
    def probe(state: object, runtime: object) -> dict[str, object]:
        return {}

    mod.probe = probe  # type: ignore[attr-defined]
    assert "probe_library_node" not in default_library().nodes
    lib = default_library().with_modules(mod)
    assert lib.nodes["probe_library_node"].fn is probe and "probe_nodes" in lib.modules
    assert lib.routers.keys() == default_library().routers.keys() and "plan" in lib.nodes
    topo = default_topology().insert_after("navigation", "monitor", "probe_library_node")
    assert check_topology(topo, lib) == []
    assert "is not in the node library" in " | ".join(check_topology(topo, default_library()))
    other = types.ModuleType("other_nodes")

    @node("probe_library_node", reads={"step"})
    def clash(state: object, runtime: object) -> dict[str, object]:
        return {}

    other.clash = clash  # type: ignore[attr-defined]
    with pytest.raises(ValueError, match="declared twice"):
        lib.with_modules(other)
    assert NodeLibrary().nodes == {}
