"""The house stands: packages import, the extension's error tree and Sim(3) path work, the CLI answers."""

from __future__ import annotations

import argparse
import ast
import json
import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

import rust_tools
from evals.cli import build_parser, main


def _random_sim3(rng: np.random.Generator) -> rust_tools.Sim3:
    q = rng.normal(size=4)
    return rust_tools.Sim3(
        float(rng.uniform(0.3, 3.0)), list(q / np.linalg.norm(q)), list(rng.normal(size=3))
    )


def test_packages_import_in_one_process() -> None:
    out = subprocess.run(
        [sys.executable, "-c", "import rust_tools, graph, evals; print(rust_tools.__version__)"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip() == rust_tools.__version__


def test_graph_does_not_import_evals() -> None:
    code = "import sys, graph, graph.config; assert not any(m.startswith('evals') for m in sys.modules)"
    subprocess.run([sys.executable, "-c", code], check=True)


REPO = Path(__file__).resolve().parents[1]


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def import_graph(root: Path = REPO) -> dict[str, set[str]]:
    """Module -> the modules of ``graph`` and ``evals`` it imports, read from the source: imports
    inside functions count (they run), imports under ``if TYPE_CHECKING:`` do not (they never run).
    ``from a.b import c`` is an edge to ``a.b.c`` when that is a module, else to ``a.b``."""
    mods: dict[str, Path] = {}
    for pkg in ("graph", "evals"):
        for p in (root / pkg).rglob("*.py"):
            parts = list(p.relative_to(root).with_suffix("").parts)
            mods[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p

    def owner(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    edges: dict[str, set[str]] = defaultdict(set)
    for mod, path in mods.items():
        stack: list[ast.AST] = [ast.parse(path.read_text())]
        while stack:
            node = stack.pop()
            if isinstance(node, ast.If) and _is_type_checking(node.test):
                stack.extend(node.orelse)
                continue
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [
                    f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in mods else node.module
                    for a in node.names
                ]
            for name in names:
                target = owner(name)
                if target is not None and target != mod:
                    edges[mod].add(target)
            stack.extend(ast.iter_child_nodes(node))
    return {m: edges[m] for m in mods}


def circles(edges: dict[str, set[str]]) -> list[frozenset[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[frozenset[str]] = []
    for root in edges:
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(edges.get(w, ())))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = set()
                while True:
                    x = stack.pop()
                    on_stack.discard(x)
                    comp.add(x)
                    if x == v:
                        break
                if len(comp) > 1:
                    out.append(frozenset(comp))
    return out


def test_circle_finder_finds_a_circle() -> None:
    edges = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert circles(edges) == [frozenset({"a", "b", "c"})]
    assert circles({"a": {"b"}, "b": set()}) == []


def test_import_graph_has_no_circles() -> None:
    assert [sorted(c) for c in circles(import_graph())] == []


def test_world_reads_only_the_episode_format_of_datasets() -> None:
    """The world <-> datasets circle stays gone: episode generation and instructions build on the
    world (houses, grids, paths); the world knows only the R2R-CE episode format, which knows no
    world."""
    edges = import_graph()
    up = sorted(
        (a, b)
        for a, bs in edges.items()
        for b in bs
        if a.startswith("evals.world") and b.startswith("evals.datasets") and b != "evals.datasets.r2r_ce"
    )
    assert up == []
    assert not any(b.startswith("evals.world") for b in edges["evals.datasets.r2r_ce"])
    assert "evals.world.house" in edges["evals.datasets.generate"]  # the graph is read at all


def test_subgraphs_share_the_step_stages_through_decision() -> None:
    """The recovery panorama and the initial scan use the decision step's stages from
    graph.nodes.decision, not from the navigation subgraph's module; the stages know no subgraph."""
    edges = import_graph()
    assert "graph.nodes.decision" in edges["graph.nodes.recovery"]
    assert "graph.nodes.decision" in edges["graph.nodes.navigation"]
    subgraphs = {"graph.nodes.navigation", "graph.nodes.recovery"}
    for mod in ("graph.nodes.recovery", "graph.nodes.initialization", "graph.nodes.decision"):
        assert edges[mod] & (subgraphs - {mod}) == set()


def test_rust_bindings_have_no_circles() -> None:
    """The binding modules of rust_tools/src/py use each other one way: ``arrays`` (every numpy
    argument reader), ``params`` (``PlanParams``) and ``outcomes`` (result objects) at the
    bottom, ``planning`` may take a ``mapping`` window; read from their ``crate::py::`` paths."""
    py = REPO / "rust_tools" / "src" / "py"
    edges = {
        f.stem: {u for u in re.findall(r"crate::py::(\w+)", f.read_text()) if u != f.stem}
        for f in py.glob("*.rs")
        if f.stem != "mod"
    }
    assert edges["mapping"] >= {"arrays", "outcomes", "params"}
    assert circles(edges) == []
    assert edges["arrays"] == set() and edges["outcomes"] == set() and edges["params"] == set()


def test_exception_tree() -> None:
    for cls in (rust_tools.ShapeError, rust_tools.InvalidValueError, rust_tools.DegenerateInputError):
        assert issubclass(cls, rust_tools.RustToolsError)
        assert issubclass(cls, ValueError)
    assert issubclass(rust_tools.SnapshotError, rust_tools.RustToolsError)
    assert not issubclass(rust_tools.SnapshotError, ValueError)
    assert rust_tools.RustToolsError.__module__ == "rust_tools._core"


def test_sim3_matrix_compose_inverse() -> None:
    rng = np.random.default_rng(3)
    a, b = _random_sim3(rng), _random_sim3(rng)
    pts = rng.normal(size=(20, 3))
    np.testing.assert_allclose((a @ b).apply(pts), a.apply(b.apply(pts)), atol=1e-12)
    np.testing.assert_allclose((a @ a.inverse()).matrix(), np.eye(4), atol=1e-12)
    m = a.matrix()
    np.testing.assert_allclose(m[:3, :3], a.scale * a.rotation, atol=1e-12)
    np.testing.assert_allclose(rust_tools.Sim3.from_matrix(m).matrix(), m, atol=1e-12)
    s, q, t = a.to_params()
    np.testing.assert_allclose(rust_tools.Sim3(s, q, t).matrix(), m, atol=1e-12)
    assert q[3] >= 0.0


def test_umeyama_recovers_transform_through_python() -> None:
    rng = np.random.default_rng(7)
    truth = _random_sim3(rng)
    src = rng.uniform(-4, 4, size=(100, 3))
    fit = rust_tools.umeyama_sim3(src, truth.apply(src))
    np.testing.assert_allclose(fit.matrix(), truth.matrix(), atol=1e-9)


def test_umeyama_weights_silence_an_outlier() -> None:
    rng = np.random.default_rng(8)
    truth = _random_sim3(rng)
    src = rng.uniform(-4, 4, size=(30, 3))
    dst = truth.apply(src)
    dst[0] += 100.0
    w = np.ones(30)
    w[0] = 0.0
    np.testing.assert_allclose(rust_tools.umeyama_sim3(src, dst, w).matrix(), truth.matrix(), atol=1e-9)
    assert not np.allclose(rust_tools.umeyama_sim3(src, dst).matrix(), truth.matrix(), atol=1e-3)


@pytest.mark.parametrize(
    ("src", "dst", "weights", "error"),
    [
        (np.zeros((5, 2)), np.zeros((5, 2)), None, rust_tools.ShapeError),
        (np.ones((5, 3)), np.ones((4, 3)), None, rust_tools.ShapeError),
        (np.full((5, 3), np.nan), np.ones((5, 3)), None, rust_tools.InvalidValueError),
        (np.eye(3), np.eye(3), np.array([1.0, -1.0, 1.0]), rust_tools.InvalidValueError),
        (np.zeros((0, 3)), np.zeros((0, 3)), None, rust_tools.DegenerateInputError),
        (
            np.outer(np.arange(6.0), [1, 2, 3]),
            np.outer(np.arange(6.0), [1, 2, 3]),
            None,
            rust_tools.DegenerateInputError,
        ),
    ],
)
def test_umeyama_bad_input_raises_clear_errors(
    src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None, error: type[Exception]
) -> None:
    with pytest.raises(error):
        rust_tools.umeyama_sim3(src, dst, weights)


def test_sim3_rejects_bad_parameters() -> None:
    with pytest.raises(rust_tools.InvalidValueError):
        rust_tools.Sim3(0.0)
    with pytest.raises(rust_tools.InvalidValueError):
        rust_tools.Sim3(1.0, [0.0, 0.0, 0.0, 0.0])
    with pytest.raises(rust_tools.ShapeError):
        rust_tools.Sim3.from_matrix(np.eye(3))
    bad = np.eye(4)
    bad[0, 1] = 0.5
    with pytest.raises(rust_tools.InvalidValueError):
        rust_tools.Sim3.from_matrix(bad)


def test_every_subcommand_has_help(capsys: pytest.CaptureFixture[str]) -> None:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert sub.choices is not None
    names = list(sub.choices)
    assert {"version", "doctor", "demo"} <= set(names)
    for name in names:
        with pytest.raises(SystemExit) as exc:
            main([name, "--help"])
        assert exc.value.code == 0
        assert "usage: lgvln" in capsys.readouterr().out


def test_version_and_doctor_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["version", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["rust_tools"] == rust_tools.__version__
    assert main(["doctor", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    for key in ("python", "rust_tools", "langgraph", "mujoco", "torch", "extras", "render_backends"):
        assert key in report
    assert report["langgraph"] is not None and report["langgraph"].startswith("1.")
    assert any(report["render_backends"].values()), "no MuJoCo render backend works"


def test_console_script_is_installed() -> None:
    exe = subprocess.run(
        [sys.executable, "-m", "evals.cli", "--help"], capture_output=True, text=True, check=True
    )
    assert "doctor" in exe.stdout
