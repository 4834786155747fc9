"""The graph's command line: run, history, fork, trace, graph check/show and the bad inputs."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest

from evals.cli import main
from graph.nodes import default_topology

RUN = ["--episode", "1", "--profile", "oracle", "--max-actions", "10"]


@pytest.fixture(scope="module")
def episode(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, object]]:
    db = tmp_path_factory.mktemp("cli") / "runs.db"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["run", *RUN, "--thread", "t1", "--db", str(db), "--json"]) == 0
    return db, json.loads(buf.getvalue().strip().splitlines()[-1])


def _json(capsys: pytest.CaptureFixture[str], argv: list[str], code: int = 0) -> object:
    assert main(argv) == code
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_cli_makes_idle_openmp_threads_sleep(monkeypatch: pytest.MonkeyPatch) -> None:
    """libgomp spins idle threads by default (issue 18: a fifth of an episode's CPU); the CLI sets
    the passive policy before any command imports torch, and an explicit setting wins."""
    import os

    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    with pytest.raises(SystemExit):
        main(["--help"])
    assert os.environ["OMP_WAIT_POLICY"] == "PASSIVE"
    monkeypatch.setenv("OMP_WAIT_POLICY", "ACTIVE")
    with pytest.raises(SystemExit):
        main(["--help"])
    assert os.environ["OMP_WAIT_POLICY"] == "ACTIVE"


def test_run_prints_actions_and_metrics(episode: tuple[Path, dict[str, object]]) -> None:
    _, out = episode
    assert out["thread"] == "t1" and out["episode_id"] == "1"
    actions = out["actions"]
    # a short budget (RUN): the episode stops, or runs out of actions and ends without STOP
    assert isinstance(actions, list) and len(actions) <= 10 and 0 not in actions[:-1]
    metrics = out["metrics"]
    assert isinstance(metrics, dict) and {"success", "spl", "ndtw", "distance_to_goal"} <= set(metrics)


def test_history_has_one_checkpoint_per_step(
    episode: tuple[Path, dict[str, object]], capsys: pytest.CaptureFixture[str]
) -> None:
    db, out = episode
    doc = _json(capsys, ["history", "t1", "--db", str(db), "--json"])
    assert isinstance(doc, dict) and doc["forked_from"] is None
    rows = doc["checkpoints"]
    steps = [r["step"] for r in rows]
    assert steps == sorted(steps) and steps[-1] == out["steps"]
    nav = [r for r in rows if r["subgraph"] == "navigation"]
    assert len({r["step"] for r in nav}) == len(nav), "one checkpoint per decision step"
    assert rows[-1]["node"] is None and rows[0]["subgraph"] == "instruction"
    ran = [r for r in rows if r["phase"] == "navigation"]
    assert ran and {r["signal"] for r in ran} <= {"continue", "failure", "stop", "budget"}
    conn = sqlite3.connect(db)
    sizes = [r[0] for r in conn.execute("SELECT LENGTH(checkpoint) FROM checkpoints WHERE thread_id='t1'")]
    assert max(sizes) < 32 * 1024, "checkpoints stay small: arrays live in the blob store"


def test_fork_with_changed_state_runs_a_new_thread(
    episode: tuple[Path, dict[str, object]], capsys: pytest.CaptureFixture[str]
) -> None:
    db, out = episode
    doc = _json(capsys, ["history", "t1", "--db", str(db), "--json"])
    assert isinstance(doc, dict)
    rows = doc["checkpoints"]
    mid = next(r for r in rows if r["subgraph"] == "navigation" and r["step"] == 3)
    forked = _json(
        capsys,
        [
            "fork",
            "t1",
            "--checkpoint",
            mid["checkpoint_id"],
            "--set",
            'signal="failure"',
            "--thread",
            "t2",
            "--db",
            str(db),
            "--json",
        ],
    )
    assert isinstance(forked, dict) and forked["thread"] == "t2"
    actions = forked["actions"]
    assert isinstance(actions, list) and isinstance(out["actions"], list)
    assert actions[:3] == out["actions"][:3], "the fork shares the history before the checkpoint"
    assert actions != out["actions"], "forcing a recovery changes what happens next"
    # the original thread is untouched
    again = _json(capsys, ["resume", "t1", "--db", str(db), "--json"])
    assert isinstance(again, dict) and again["actions"] == out["actions"]
    # the fork records its parent, and history shows it
    child = _json(capsys, ["history", "t2", "--db", str(db), "--json"])
    assert isinstance(child, dict)
    assert child["forked_from"] == {"thread": "t1", "checkpoint_id": mid["checkpoint_id"]}
    assert "recovery" in {r["phase"] for r in child["checkpoints"]}
    # the graph writes phase itself: setting it is refused with what to do instead
    assert (
        main(
            [
                "fork",
                "t1",
                "--checkpoint",
                mid["checkpoint_id"],
                "--set",
                'phase="recovery"',
                "--thread",
                "t3",
                "--db",
                str(db),
            ]
        )
        == 2
    )
    assert "set signal" in capsys.readouterr().err


def test_trace_lists_tool_calls(
    episode: tuple[Path, dict[str, object]], capsys: pytest.CaptureFixture[str]
) -> None:
    db, _ = episode
    stats = _json(capsys, ["trace", "t1", "--db", str(db), "--summary", "--json"])
    assert isinstance(stats, dict)
    for tool in ("rust_tools.GlobalMap.plan", "rust_tools.GlobalMap.integrate_pixels", "env.act"):
        assert stats[tool]["count"] > 0 and stats[tool]["p95_ms"] >= stats[tool]["p50_ms"]
    spans = _json(capsys, ["trace", "t1", "--db", str(db), "--step", "2", "--json"])
    assert isinstance(spans, list) and spans and all(s["step"] >= 2 for s in spans)
    assert {s["subgraph"] for s in spans if s["kind"] != "step"} <= {"navigation", "recovery", "termination"}
    # one trace: episode -> step -> subgraph -> node -> tool call, a span for every node
    every = _json(capsys, ["trace", "t1", "--db", str(db), "--json"])
    assert isinstance(every, list)
    assert len({s["trace_id"] for s in every}) == 1
    by_id = {s["span_id"]: s for s in every}
    roots = [s for s in every if s["parent_id"] is None]
    assert [r["kind"] for r in roots] == ["episode"]
    parent_kind = {"step": "episode", "subgraph": "step", "node": "subgraph", "tool": "node"}
    for s in every:
        if s["kind"] in parent_kind and s["parent_id"] is not None:
            assert by_id[s["parent_id"]]["kind"] == parent_kind[s["kind"]], s
    step2 = {s["tool"] for s in spans if s["kind"] == "node" and s["step"] == 2}
    assert step2 == set(default_topology().subgraphs["navigation"])
    assert main(["trace", "t1", "--db", str(db), "--step", "2"]) == 0
    tree = capsys.readouterr().out
    assert "navigation.observe" in tree and "navigation.commit_map" in tree and "env.act" in tree


def test_rerun_recording_has_the_step_entities(tmp_path: Path) -> None:
    rrd = tmp_path / "ep.rrd"
    db = tmp_path / "r.db"
    assert (
        main(["run", *RUN[:4], "--max-actions", "3", "--thread", "r", "--db", str(db), "--rerun", str(rrd)])
        == 0
    )
    data = rrd.read_bytes()
    assert data[:4] == b"RRF2", "a rerun recording file"
    for entity in (
        b"camera/rgb",
        b"camera/depth",
        b"world/points",
        b"world/camera",
        b"map/layers",
        b"map/slic",
        b"world/trajectory",
    ):
        assert entity in data, entity


def test_bad_inputs_give_clear_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "missing.db"
    assert main(["resume", "nope", "--db", str(missing)]) == 2
    assert "does not exist" in capsys.readouterr().err
    junk = tmp_path / "junk.db"
    junk.write_bytes(b"not a database" * 100)
    assert main(["history", "x", "--db", str(junk)]) == 2
    assert "not an SQLite database" in capsys.readouterr().err
    assert junk.read_bytes() == b"not a database" * 100
    empty = tmp_path / "empty.db"
    assert main(["run", *RUN[:2], "--episode", "999999", "--thread", "x", "--db", str(empty)]) == 2
    assert "unknown episode" in capsys.readouterr().err


def test_unknown_thread_and_checkpoint(
    episode: tuple[Path, dict[str, object]], capsys: pytest.CaptureFixture[str]
) -> None:
    db, _ = episode
    assert main(["resume", "no-such-thread", "--db", str(db)]) == 2
    assert "unknown thread" in capsys.readouterr().err
    assert main(["fork", "t1", "--checkpoint", "bogus", "--thread", "t9", "--db", str(db)]) == 2
    assert "not found" in capsys.readouterr().err
    assert (
        main(
            [
                "fork",
                "t1",
                "--checkpoint",
                "bogus",
                "--set",
                "no_such_key=1",
                "--thread",
                "t9",
                "--db",
                str(db),
            ]
        )
        == 2
    )
    assert "unknown state keys" in capsys.readouterr().err


def test_graph_check_and_show(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["graph", "check"]) == 0
    edit = tmp_path / "edit.toml"
    edit.write_text('[[insert]]\nsubgraph = "recovery"\nbefore = "recovery_level"\nnode = "record_failure"\n')
    report = _json(capsys, ["graph", "check", "--topology", str(edit), "--json"])
    assert isinstance(report, dict) and report["ok"]
    assert report["topology"]["subgraphs"]["recovery"][0] == "record_failure"
    broken = tmp_path / "broken.yaml"
    broken.write_text(
        "subgraphs:\n  navigation: [observe, not_a_node]\nroutes:\n  recovery:\n    router: after_recovery\n"
        "    on: {recovered: recovery, retry: recovery, unrecoverable: recovery, budget: recovery}\n"
    )
    report = _json(capsys, ["graph", "check", "--topology", str(broken), "--json"], code=1)
    assert isinstance(report, dict) and not report["ok"]
    text = " ".join(report["problems"])
    assert "not_a_node" in text and "is reachable from 'recovery'" in text
    assert main(["graph", "show", "--format", "mermaid"]) == 0
    assert "flowchart TD" in capsys.readouterr().out
    png = tmp_path / "g.png"
    assert main(["graph", "show", "--format", "png", "--out", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(
    ("group", "subs"),
    [
        ("bench", {"tools", "graph", "store", "world", "perception"}),
        ("eval", {"instructions", "depth", "pose"}),
    ],
)
def test_command_groups_list_every_subcommand(
    group: str, subs: set[str], capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main([group, "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for sub in subs:
        assert sub in text
        with pytest.raises(SystemExit):
            main([group, sub, "--help"])
        assert "--json" in capsys.readouterr().out
