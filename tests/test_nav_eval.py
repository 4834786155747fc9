"""``lgvln eval nav``: records, baselines, overrides, resume after a kill, worker-count determinism, Ray."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import rust_tools
from evals.agent import library_for
from evals.baselines import frontier_topology, nearest_frontier, no_recovery_topology
from evals.cli import main
from evals.metrics import EpisodeMetrics
from evals.nav_eval import (
    NavEvalError,
    NavRun,
    config_for,
    evaluate,
)
from evals.rundir import EPISODES_FILE, SUMMARY_FILE, RunDirError, read_records
from graph.config import AgentConfig, ConfigOverrideError, MappingConfig, apply_overrides
from graph.topology import check_topology

MAP = MappingConfig().map_params()

RECORD_KEYS = {
    "run",
    "episode_id",
    "scene_id",
    "instruction",
    "actions",
    "trajectory",
    "metrics",
    "outcome",
    "error",
    "subs_done",
    "subs_total",
    "recoveries",
    "thread",
    "sec",
}
SUMMARY_KEYS = {
    "episodes",
    "sr",
    "spl",
    "osr",
    "ne_m",
    "ndtw",
    "sdtw",
    "steps_mean",
    "sec_per_episode",
    "errors",
    "error_episodes",
    "ci95",
    "run",
}
#: a graph thread: <agent>/<variant>/<12 hex digits of the run identity>/<episode id>
THREAD_RE = r"(lgvln|frontier)/[^/]+/[0-9a-f]{12}/\d+"
#: a tiny graph run: two houses, one episode each, four actions after the initial scan
GRAPH_OPTS = ["--houses", "2", "--per-house", "1", "--max-actions", "4", "--profile", "oracle"]


def _records(out: Path) -> dict[int, dict[str, Any]]:
    return {r.episode_id: r.model_dump(mode="json") for r in read_records(out / EPISODES_FILE)}


def _no_time(summary: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in summary.items() if k != "sec_per_episode"}


def _check_record(rec: dict[str, Any], max_actions: int) -> None:
    assert set(rec) == RECORD_KEYS
    EpisodeMetrics.model_validate(rec["metrics"])
    assert set(rec["actions"]) <= {"STOP", "FORWARD", "TURN_LEFT", "TURN_RIGHT"}
    # STOP ends an episode; one that ran out of budget ends without it (VLN-CE: no success)
    assert "STOP" not in rec["actions"][:-1]
    assert (rec["actions"][-1] == "STOP") == (rec["outcome"] == "stop")
    assert len(rec["actions"]) <= max_actions
    assert len(rec["trajectory"]) == len(rec["actions"]) + 1
    assert rec["metrics"]["steps_taken"] == len(rec["actions"])
    assert rec["outcome"] in ("stop", "budget", "unrecoverable", "error")
    assert (rec["error"] is None) == (rec["outcome"] != "error")
    steps = np.diff(np.array(rec["trajectory"]), axis=0)
    assert np.all(np.linalg.norm(steps, axis=1) <= 0.25 + 1e-6)  # one FORWARD is 0.25 m at most
    assert math.isclose(
        rec["metrics"]["path_length"], float(np.linalg.norm(steps, axis=1).sum()), rel_tol=1e-6
    )


def _cli(args: list[str], **kw: Any) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "evals.cli", "eval", "nav", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


# ---- configuration ------------------------------------------------------------------------------


def test_set_overrides_apply_and_fail_clearly() -> None:
    cfg = apply_overrides(
        AgentConfig(), ["perception.beta_a=0.25", "backends.emulated_depth.drift_sigma=0.5"]
    )
    assert cfg.perception.beta_a == 0.25 and cfg.backends.emulated_depth.drift_sigma == 0.5
    assert cfg.perception.beta_b == AgentConfig().perception.beta_b
    with pytest.raises(ConfigOverrideError, match="no section 'percepton'"):
        apply_overrides(AgentConfig(), ["percepton.beta_a=0"])
    with pytest.raises(ConfigOverrideError, match=r"no key 'beta_c'.*beta_a"):
        apply_overrides(AgentConfig(), ["perception.beta_c=0"])
    with pytest.raises(ConfigOverrideError, match=r"perception\.beta_a"):
        apply_overrides(AgentConfig(), ["perception.beta_a=-1"])  # the field requires >= 0
    with pytest.raises(ConfigOverrideError, match=r"section\.key=value"):
        apply_overrides(AgentConfig(), ["beta_a"])
    with pytest.raises(NavEvalError, match="graph agent"):
        NavRun(agent="random", variant="beta_a=0")
    assert (
        main(["eval", "nav", "--agent", "lgvln", "--set", "mapping.nope=1", "--out", "/nonexistent/x"]) == 2
    )


def test_variants_change_what_they_name() -> None:
    base = AgentConfig()
    assert config_for(NavRun("lgvln", variant="beta_a=0")).perception.beta_a == 0.0
    assert config_for(NavRun("lgvln", variant="beta_b=0")).perception.beta_b == 0.0
    assert config_for(NavRun("lgvln", variant="no_hysteresis")).mapping.hysteresis_margin == 0.0
    sched = config_for(NavRun("lgvln", variant="no_scheduling")).perception
    assert sched.tau_p_m < 1e-6 and sched.tau_psi_deg < 1e-6
    assert config_for(NavRun("lgvln", profile="hybrid")).backends.profile == "hybrid"
    assert (
        config_for(NavRun("lgvln")).model_dump()
        == base.model_copy(
            update={"backends": base.backends.model_copy(update={"profile": "mono"})}
        ).model_dump()
    )
    run = NavRun("lgvln", variant="beta_a=0", overrides=("perception.eta=0.5",))
    assert run.variant_key == "beta_a=0+perception.eta=0.5" and run.thread(7, "0123456789ab") == (
        "lgvln/beta_a=0/0123456789ab/7"
    )
    for topo in (frontier_topology(), no_recovery_topology()):
        assert check_topology(topo, library_for(topo)) == []
    # navigation failures go straight to termination: recovery is never entered
    assert no_recovery_topology().routes["navigation"].on["failure"] == "termination"
    assert "recovery" not in no_recovery_topology().reachable(library_for(no_recovery_topology()))


# ---- the frontier planner -----------------------------------------------------------------------


def _corridor_map(closed: bool) -> rust_tools.GlobalMap:
    """Floor x in [-1, 3), z in [-0.5, 0.5) between two walls at z = +-0.55 (and end walls if closed)."""
    m = rust_tools.GlobalMap(MAP)
    X, Z = np.meshgrid(np.arange(-1.0, 3.0, 0.02), np.arange(-0.5, 0.5, 0.02))
    parts = [np.stack([X.ravel(), np.zeros(X.size), Z.ravel()], 1)]
    WX, WY = np.meshgrid(np.arange(-1.2, 3.2, 0.02), np.arange(0.3, 1.2, 0.1))
    parts += [np.stack([WX.ravel(), WY.ravel(), np.full(WX.size, zc)], 1) for zc in (-0.55, 0.55)]
    if closed:
        EZ, EY = np.meshgrid(np.arange(-0.6, 0.6, 0.02), np.arange(0.3, 1.2, 0.1))
        parts += [np.stack([np.full(EZ.size, xc), EY.ravel(), EZ.ravel()], 1) for xc in (-1.05, 3.05)]
    pts = np.concatenate(parts).astype(np.float32)
    for _ in range(3):
        m.integrate(pts, np.ones(len(pts), np.float32), 0.0)
    return m


def test_nearest_frontier_turns_then_goes_and_commits() -> None:
    kw: dict[str, Any] = dict(
        window_cells=200,
        d_safe_m=0.25,
        snap_radius_m=0.5,
        min_distance_m=0.25,
        horizon_m=1.0,
        turn_tolerance_deg=15,
    )
    m = _corridor_map(closed=False)
    # the open ends are the frontiers; the near one (x = -1) is 1 m away, to the agent's left at yaw 0
    c = nearest_frontier(m, (0.0, 0.0), 0.0, **kw)
    assert c.frontier_xz is not None and c.frontier_xz[0] == pytest.approx(-1.0, abs=0.05)
    assert c.path_length_m == pytest.approx(1.0, abs=0.1) and c.action == "TURN_LEFT"
    # facing -x (yaw +90 deg, Habitat): straight ahead
    assert nearest_frontier(m, (0.0, 0.0), math.pi / 2, **kw).action == "FORWARD"
    # committed to the far end: it stays the target, and the way there is behind the agent
    far = nearest_frontier(m, (0.0, 0.0), math.pi / 2, previous_xz=(2.95, 0.0), **kw)
    assert far.frontier_xz is not None and far.frontier_xz[0] == pytest.approx(3.0, abs=0.05)
    assert far.action in ("TURN_LEFT", "TURN_RIGHT") and far.path_length_m == pytest.approx(3.0, abs=0.15)
    # a closed room has no frontier left: the baseline stops
    assert nearest_frontier(_corridor_map(closed=True), (0.0, 0.0), 0.0, **kw).action is None


# ---- baselines and records ----------------------------------------------------------------------


def test_baselines_record_like_the_graph(tmp_path: Path) -> None:
    summaries = {}
    for agent in ("follower", "random", "forward"):
        run = NavRun(agent, houses=2, per_house=2, max_actions=120)
        res = evaluate(run, tmp_path / agent, workers=1, progress=False)
        recs = _records(tmp_path / agent)
        assert len(recs) == 4 and res.ran == 4
        for rec in recs.values():
            _check_record(rec, 120)
            assert rec["run"] == {
                "agent": agent,
                "profile": None,
                "variant": "default",
                "split": "val_unseen",
            }
            assert rec["thread"] is None and rec["subs_done"] is None
        summary = json.loads((tmp_path / agent / SUMMARY_FILE).read_text())
        assert set(summary) == SUMMARY_KEYS and summary == res.summary and summary["episodes"] == 4
        summaries[agent] = (summary, recs)
    follower, f_recs = summaries["follower"]
    assert follower["sr"] == 1.0 and all(r["outcome"] == "stop" for r in f_recs.values())
    for agent in ("random", "forward"):
        s, _ = summaries[agent]
        assert s["sr"] <= 0.25 and s["ne_m"] > follower["ne_m"] + 1.0
    _, fw = summaries["forward"]
    assert all(r["outcome"] == "budget" and len(r["actions"]) == 120 for r in fw.values())
    assert all(r["metrics"]["success"] == 0.0 for r in fw.values())


def test_frontier_runs_on_the_graph(tmp_path: Path) -> None:
    run = NavRun("frontier", profile="oracle", houses=1, per_house=1, max_actions=6)
    res = evaluate(run, tmp_path, workers=1, progress=False)
    (rec,) = _records(tmp_path).values()
    _check_record(rec, 6)
    assert re.fullmatch(THREAD_RE, rec["thread"]) and rec["thread"].startswith("frontier/default/")
    assert rec["thread"].endswith(f"/{rec['episode_id']}") and rec["outcome"] in ("budget", "stop")
    assert rec["run"]["profile"] == "oracle" and res.summary["episodes"] == 1
    with sqlite3.connect(tmp_path / "checkpoints.sqlite") as db:
        threads = {r[0] for r in db.execute("SELECT DISTINCT thread_id FROM checkpoints")}
    assert threads == {rec["thread"]}


def test_truncated_last_line_is_dropped_and_rerun(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = NavRun("follower", houses=1, per_house=3, max_actions=40)
    first = evaluate(run, tmp_path, workers=1, progress=False)
    path = tmp_path / EPISODES_FILE
    lines = path.read_bytes().splitlines(keepends=True)
    path.write_bytes(b"".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2])  # killed mid-write
    again = evaluate(run, tmp_path, workers=1, progress=False)
    assert "incomplete last line" in capsys.readouterr().err
    assert again.ran == 1 and again.skipped == 2
    assert _no_time(again.summary) == _no_time(first.summary)
    assert len(read_records(path)) == 3
    path.write_bytes(b"{not json\n" + path.read_bytes())
    with pytest.raises(RunDirError, match=r"episodes.jsonl:1: not an episode record"):
        evaluate(run, tmp_path, workers=1, progress=False)


def test_a_directory_holds_one_run(tmp_path: Path) -> None:
    evaluate(NavRun("follower", houses=1, per_house=1, max_actions=20), tmp_path, progress=False)
    with pytest.raises(RunDirError, match=r"holds another run.*random"):
        evaluate(NavRun("random", houses=1, per_house=1, max_actions=20), tmp_path, progress=False)
    with pytest.raises(RunDirError, match="max_actions"):
        evaluate(NavRun("follower", houses=1, per_house=1, max_actions=30), tmp_path, progress=False)


# ---- the graph agent: worker counts, kill and resume --------------------------------------------


@pytest.fixture(scope="module")
def graph_reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], dict[int, Any]]:
    """An uninterrupted CLI run with two worker processes (one house each): the reference the killed
    and resumed one-worker run must reproduce, action for action."""
    out = tmp_path_factory.mktemp("graph_ref")
    proc = _cli([*GRAPH_OPTS, "--workers", "2", "--out", str(out), "--json"])
    stdout, stderr = proc.communicate(timeout=900)
    assert proc.returncode == 0, stderr
    summary = json.loads(stdout)
    assert summary == json.loads((out / SUMMARY_FILE).read_text())
    return summary, _records(out)


def test_graph_records(graph_reference: tuple[dict[str, Any], dict[int, Any]]) -> None:
    summary, recs = graph_reference
    assert set(summary) == SUMMARY_KEYS and summary["episodes"] == 2
    assert summary["run"] == {
        "agent": "lgvln",
        "profile": "oracle",
        "variant": "default",
        "split": "val_unseen",
    }
    assert len({r["scene_id"] for r in recs.values()}) == 2
    for rec in recs.values():
        assert rec["error"] is None, rec["error"]
        _check_record(rec, 4)
        assert re.fullmatch(THREAD_RE, rec["thread"]) and rec["thread"].endswith(f"/{rec['episode_id']}")
        assert rec["subs_total"] is not None and rec["subs_total"] > 0 and rec["recoveries"] is not None


def _checkpoints(db: Path) -> int:
    if not db.exists():
        return 0
    try:
        with sqlite3.connect(db, timeout=1.0) as conn:
            return int(conn.execute("SELECT COUNT(*) FROM checkpoints").fetchone()[0])
    except sqlite3.Error:
        return 0


def test_kill_the_process_group_and_rerun_with_one_worker(
    graph_reference: tuple[dict[str, Any], dict[int, Any]], tmp_path: Path
) -> None:
    summary, recs = graph_reference
    args = [*GRAPH_OPTS, "--workers", "1", "--out", str(tmp_path), "--json"]
    proc = _cli(args, start_new_session=True)
    deadline = time.monotonic() + 240
    # kill inside the first episode's navigation: initialization done, some steps checkpointed
    while _checkpoints(tmp_path / "checkpoints.sqlite") < 5 and proc.poll() is None:
        assert time.monotonic() < deadline, "the run never reached navigation"
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate()
    assert not (tmp_path / SUMMARY_FILE).exists()
    killed_with = len(read_records(tmp_path / EPISODES_FILE))
    assert killed_with < 2
    rerun = _cli(args)
    stdout, stderr = rerun.communicate(timeout=900)
    assert rerun.returncode == 0, stderr
    assert _no_time(json.loads(stdout)) == _no_time(summary)
    after = _records(tmp_path)
    assert {k: r["actions"] for k, r in after.items()} == {k: r["actions"] for k, r in recs.items()}
    assert {k: r["metrics"] for k, r in after.items()} == {k: r["metrics"] for k, r in recs.items()}


# ---- Ray ----------------------------------------------------------------------------------------


def test_ray_executor_matches_the_process_executor(tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    run = NavRun("follower", houses=1, per_house=3, max_actions=40)
    local = evaluate(run, tmp_path / "local", workers=1, progress=False)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        dist = evaluate(run, tmp_path / "ray", workers=2, executor="ray", progress=False)
    finally:
        ray.shutdown()
    assert _no_time(dist.summary) == _no_time(local.summary)
    a, b = _records(tmp_path / "local"), _records(tmp_path / "ray")
    assert {k: r["actions"] for k, r in a.items()} == {k: r["actions"] for k, r in b.items()}


def test_nav_is_listed_with_help_and_json(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["eval", "--help"])
    assert exc.value.code == 0 and "nav" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["eval", "nav", "--help"])
    text = capsys.readouterr().out
    for option in ("--json", "--workers", "--executor", "--variant", "--set", "--db", "--out", "no_recovery"):
        assert option in text
