"""``lgvln report``: tables equal the means of real per-episode records, mismatched episode sets are
flagged, missing runs are started, the figures are PNGs of the expected size.

The runs are real: the shortest-path follower and the random agent through
``evals.world.follower.run_episode``, and one short episode of the graph agent (mono profile) with
checkpoints and traces, each written in the ``lgvln eval nav`` record format.
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from evals.agent import RunSpec, build_runner, trace_file
from evals.cli import main
from evals.datasets.generate import generate_split
from evals.datasets.r2r_ce import Episode
from evals.figures import PANEL_PX, topdown_px, trajectory_figure
from evals.report import (
    MAIN_ENTRIES,
    Entry,
    ReportOptions,
    StartOptions,
    build_report,
    build_table,
    ensure_runs,
    failure_causes,
    missing_entries,
)
from evals.rundir import RunDirError, find_runs, run_dir_name
from evals.world.env import HouseEnv
from evals.world.follower import RandomAgent, ShortestPathFollower, run_episode
from evals.world.house import house_from_scene_id
from evals.world.topdown import render_topdown
from graph.env import ACTION_NAMES
from graph.store import CheckpointStore

HOUSES, PER_HOUSE = 1, 2
LGVLN_ACTIONS = 6


def _record(
    run: dict[str, Any], env_state: dict[str, Any], metrics: dict[str, Any], **extra: Any
) -> dict[str, Any]:
    actions = [int(a) for a in env_state["actions"]]
    return {
        "run": run,
        "episode_id": int(env_state["episode_id"]),
        "scene_id": env_state["scene_id"],
        "instruction": extra.pop("instruction", ""),
        "actions": [ACTION_NAMES[a] for a in actions],
        "trajectory": [list(p) for p in env_state["positions"]],
        "metrics": metrics,
        "outcome": "stop" if actions and actions[-1] == 0 else "budget",
        "error": None,
        "subs_done": None,
        "subs_total": None,
        "recoveries": None,
        "thread": None,
        "sec": 0.0,
        **extra,
    }


def _append(run_dir: Path, record: dict[str, Any]) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    with (run_dir / "episodes.jsonl").open("a", encoding="utf-8") as fh:
        fh.write(json.dumps(record) + "\n")


def baseline_run(root: Path, agent: str, episodes: list[Episode], ids: list[int]) -> Path:
    """Real episodes of the follower or the random agent, written as eval-nav records."""
    run = {"agent": agent, "profile": None, "variant": "default", "split": "val_unseen"}
    out = root / run_dir_name(agent, None, "default")
    env = HouseEnv(episodes=episodes)
    for eid in ids:
        actor = ShortestPathFollower(env) if agent == "follower" else RandomAgent(seed=eid)
        info = run_episode(env, actor, options={"episode_id": eid})
        _append(out, _record(run, env.get_agent_state().model_dump(), info["metrics"].model_dump()))
    return out


def graph_run(root: Path, eid: int) -> Path:
    """One short episode of the graph agent with its checkpoints and trace, as an eval-nav record."""
    run = {"agent": "lgvln", "profile": "mono", "variant": "default", "split": "val_unseen"}
    out = root / run_dir_name("lgvln", "mono", "default")
    out.mkdir(parents=True, exist_ok=True)
    db = out / "checkpoints.sqlite"
    thread = f"default/{eid}"
    spec = RunSpec(
        episode_id=eid, profile="mono", houses=HOUSES, per_house=PER_HOUSE, max_actions=LGVLN_ACTIONS
    )
    t0 = time.perf_counter()
    with CheckpointStore(db) as store:
        runner, ep = build_runner(spec, store, trace_path=trace_file(db, thread))
        text = ep.instruction.instruction_text
        final = dict(runner.start(thread, str(eid), text, eid, {"spec": spec.to_json()}))
    rec = final["record"]
    _append(
        out,
        _record(
            run,
            final["env_state"],
            rec["metrics"],
            instruction=text,
            thread=thread,
            sec=time.perf_counter() - t0,
        ),
    )
    return out


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    r = tmp_path_factory.mktemp("report") / "runs"
    episodes = list(generate_split("val_unseen", HOUSES, PER_HOUSE).episodes)
    ids = [e.episode_id for e in episodes]
    baseline_run(r, "follower", episodes, ids)
    baseline_run(r, "random", episodes, ids)
    graph_run(r, ids[0])  # the graph agent finished one episode only: its episode set differs
    return r


def _mean(run_dir: Path, key: str, ids: set[int] | None = None) -> float:
    recs = [json.loads(line) for line in (run_dir / "episodes.jsonl").read_text().splitlines()]
    vals = [float(r["metrics"][key]) for r in recs if ids is None or r["episode_id"] in ids]
    return float(np.mean(vals))


def test_table_is_the_mean_of_the_records(root: Path) -> None:
    runs = find_runs(root)
    assert {r.name for r in runs} == {"follower-none-default", "random-none-default", "lgvln-mono-default"}
    entries = [e for e in MAIN_ENTRIES if e.agent in ("follower", "random")]
    table = build_table("t", entries, runs)
    assert table.notes == []  # same episodes: nothing to flag
    assert len(table.episode_ids) == HOUSES * PER_HOUSE
    for row in table.rows:
        d = root / run_dir_name(row["agent"], None, "default")
        for col, key in (
            ("sr", "success"),
            ("spl", "spl"),
            ("osr", "oracle_success"),
            ("ne_m", "distance_to_goal"),
        ):
            assert row[col] == pytest.approx(_mean(d, key)), (row["label"], col)
        assert row["ndtw"] == pytest.approx(_mean(d, "ndtw"))
        assert row["sdtw"] == pytest.approx(_mean(d, "sdtw"))
    follower = next(r for r in table.rows if r["agent"] == "follower")
    assert follower["sr"] == 1.0  # the privileged follower reaches every goal of its own generator
    assert "privileged" in follower["senses"]


def test_two_runs_of_one_name_stay_two(root: Path, tmp_path: Path) -> None:
    """Two directories of one agent, profile and variant: two rows of failure causes (not one), and
    a table that reads one of them says which and names the other."""
    copy = tmp_path / "runs"
    shutil.copytree(root, copy)
    again = copy / "again" / run_dir_name("random", None, "default")
    again.mkdir(parents=True)
    lines = (copy / run_dir_name("random", None, "default") / "episodes.jsonl").read_text().splitlines()
    (again / "episodes.jsonl").write_text(lines[0] + "\n")
    runs = find_runs(copy)
    causes = failure_causes(runs)
    randoms = {k: v["episodes"] for k, v in causes.items() if k.startswith("random-none-default")}
    assert sorted(randoms.values()) == [1, len(lines)] and len(causes) == len(runs) == 4
    table = build_table("t", [e for e in MAIN_ENTRIES if e.agent == "random"], runs)
    assert any(n.startswith("random: 2 runs of random-none-default") and str(again) in n for n in table.notes)


def test_mismatched_episode_sets_are_flagged_and_the_common_set_is_used(root: Path) -> None:
    runs = find_runs(root)
    table = build_table("main", MAIN_ENTRIES, runs)
    assert table.episode_ids == [1]
    assert any("episode sets differ" in n for n in table.notes)
    assert any(n.startswith("follower: 1 episode(s) not in every run") for n in table.notes)
    assert any("LG-VLN (oracle): no run" in n for n in table.notes)
    for row in table.rows:
        d = root / run_dir_name(row["agent"], row["profile"], "default")
        assert row["episodes"] == 1
        assert row["sr"] == pytest.approx(_mean(d, "success", {1}))
        assert row["ne_m"] == pytest.approx(_mean(d, "distance_to_goal", {1}))


def test_rows_carry_intervals_and_the_paired_difference_from_the_reference(root: Path) -> None:
    from scipy.stats import binomtest

    runs = find_runs(root)
    entries = [e for e in MAIN_ENTRIES if e.agent in ("follower", "random")]
    table = build_table("t", entries, runs, reference="follower")
    follower, rnd = (next(r for r in table.rows if r["agent"] == a) for a in ("follower", "random"))
    n = HOUSES * PER_HOUSE
    for row in (follower, rnd):
        ci = row["ci95"]
        ref = binomtest(round(row["sr"] * n), n).proportion_ci(method="wilson")
        assert (ci["sr"]["low"], ci["sr"]["high"]) == pytest.approx((ref.low, ref.high))
        assert ci["ne_m"]["episodes"] == n and ci["ne_m"]["low"] <= row["ne_m"] <= ci["ne_m"]["high"]
    assert "difference" not in follower  # the reference row
    diff = rnd["difference"]
    assert diff["episodes"] == n
    assert diff["metrics"]["sr"]["difference"]["estimate"] == pytest.approx(rnd["sr"] - follower["sr"])
    assert diff["metrics"]["ne_m"]["difference"]["estimate"] == pytest.approx(rnd["ne_m"] - follower["ne_m"])
    t = diff["success_table"]
    assert t["a_only"] + t["b_only"] == len(diff["flipped"])
    # two episodes cannot show a difference in SR: at most 2 discordant pairs, McNemar p >= 0.5
    assert diff["metrics"]["sr"]["mcnemar_p"] >= 0.5 and diff["metrics"]["sr"]["within_noise"]
    (note,) = [x for x in table.notes if x.startswith("random vs follower")]
    assert f"on {n} paired episodes" in note
    if "beyond noise for " in note:
        beyond = note.split("beyond noise for ")[1].split(";")[0].split(", ")
        assert "SR" not in beyond and "OSR" not in beyond
    else:
        assert "every difference is within noise" in note


def test_missing_runs_are_started(root: Path, tmp_path: Path) -> None:
    episodes = list(generate_split("val_unseen", HOUSES, PER_HOUSE).episodes)
    started: list[str] = []

    def start_random(entry: Entry, out: Path, opts: StartOptions) -> None:
        # a real run (the random agent) standing in for the eval runner's agents
        started.append(entry.label)
        run = {"agent": entry.agent, "profile": entry.profile, "variant": entry.variant, "split": opts.split}
        env = HouseEnv(episodes=episodes)
        info = run_episode(env, RandomAgent(seed=0), options={"episode_id": 1})
        _append(out, _record(run, env.get_agent_state().model_dump(), info["metrics"].model_dump()))

    local = tmp_path / "runs"
    baseline_run(local, "follower", episodes, [1])
    before = missing_entries(find_runs(local))
    assert "follower" not in {e.agent for e in before} and "lgvln" in {e.agent for e in before}
    runs = ensure_runs(local, StartOptions(), start_random, log=lambda _: None)
    assert sorted(started) == sorted(e.label for e in before)
    assert missing_entries(runs) == []


def test_report_reads_what_eval_nav_writes(tmp_path: Path) -> None:
    from evals.report import start_with_nav_eval

    root = tmp_path / "runs"
    opts = StartOptions(houses=HOUSES, per_house=PER_HOUSE, max_actions=40)
    for agent in ("random", "follower"):
        start_with_nav_eval(Entry(agent, agent, None), root / run_dir_name(agent, None, "default"), opts)
    runs = find_runs(root)
    table = build_table("t", [e for e in MAIN_ENTRIES if e.agent in ("random", "follower")], runs)
    assert table.notes == [] and len(table.rows) == 2
    for row in table.rows:
        summary = json.loads((Path(row["run"]) / "summary.json").read_text())
        for key in ("episodes", "sr", "spl", "osr", "ne_m", "ndtw", "sdtw"):
            assert row[key] == pytest.approx(summary[key]), (row["label"], key)


def _png_shape(path: Path) -> tuple[int, ...]:
    img = cv2.imread(str(path))
    assert img is not None, path
    return tuple(img.shape)


def test_report_writes_tables_and_figures(root: Path, tmp_path: Path) -> None:
    out = tmp_path / "rep"
    opts = ReportOptions(
        out=out,
        runs=root,
        start=StartOptions(houses=HOUSES, per_house=PER_HOUSE),
        start_missing=False,
        perception_episodes=0,
        navi_steps=(2, 4),
        trajectory_episodes=2,
    )
    report = build_report(opts, starter=None, log=lambda _: None)
    on_disk = json.loads((out / "report.json").read_text())
    assert on_disk["main_results"]["episode_ids"] == [1]
    md = (out / "report.md").read_text()
    assert "## Main results" in md and "episode sets differ" in md and "privileged shortest path" in md
    assert "This table stands on 1 episodes" in md and "difference vs LG-VLN (mono), 95 % CI" in md
    assert "| reference |" in md and "McNemar p" in md and "95 % intervals in square brackets" in md
    assert on_disk["main_results"]["reference"] == "LG-VLN (mono)"
    # runtime from the graph run's trace: the map fusion + planning module ran once per step
    rt = report["runtime"]
    assert rt["threads"] == 1 and rt["navigation_steps"] >= 1
    plan = next(m for m in rt["modules"] if m["module"].startswith("map fusion"))
    assert plan["calls"] >= rt["navigation_steps"] and plan["ms_per_call"] > 0
    causes = report["failure_causes"]
    assert causes["follower-none-default"]["success"] == HOUSES * PER_HOUSE
    lg = causes["lgvln-mono-default"]
    assert sum(v for k, v in lg.items() if k not in ("episodes", "details")) == 1
    failed = 1 - lg.get("success", 0)
    assert sum(lg["details"].values()) == failed
    assert len(report["biggest_failures"]) == failed
    figs = report["figures"]
    assert figs["notes"] == [] or all("reference" not in n for n in figs["notes"])
    gap = 6
    navi = out / figs["navi"][0]
    rows = _png_shape(navi)[0] // (PANEL_PX + 44)
    assert rows in (1, 2)
    assert _png_shape(navi) == (rows * (PANEL_PX + 44) + (rows - 1) * gap, 4 * PANEL_PX + 3 * gap, 3)
    assert _png_shape(out / figs["depth"][0]) == (PANEL_PX + 44, 6 * PANEL_PX + 5 * gap, 3)
    assert len(figs["trajectories"]) == 1  # one plot per episode of the graph run
    for f in figs["trajectories"]:
        assert (out / f).stat().st_size > 1000
    # the source database was forked on a copy: it holds the graph run's thread only
    with CheckpointStore(root / "lgvln-mono-default" / "checkpoints.sqlite") as store:
        assert store.threads() == ["default/1"]


def test_fork_capture_reproduces_the_recorded_step(root: Path) -> None:
    from evals.agent import spec_of_thread
    from evals.figures import capture_steps

    db = root / "lgvln-mono-default" / "checkpoints.sqlite"
    (captured,) = capture_steps(db, "default/1", [3])
    assert captured.step == 3 and captured.rgb.shape == (224, 224, 3)
    with CheckpointStore(db) as store:
        runner, _ = build_runner(spec_of_thread(store, "default/1"), store)
        after = next(r for r in runner.history("default/1") if r.step == 4)
    # the forked step saw the agent where the original run's next checkpoint has it
    x, z, _ = captured.agent_xz_yaw
    assert (x, z) == pytest.approx((after.pose[5], after.pose[7]), abs=1e-6)
    assert captured.navigable.shape == captured.occupied.shape
    assert captured.labels is None or captured.labels.shape == captured.navigable.shape


def test_trajectory_plot_draws_on_the_house_map(tmp_path: Path) -> None:
    ep = generate_split("val_unseen", 1, 1).episodes[0]
    house = house_from_scene_id(ep.scene_id)
    ppm = 40.0
    base = render_topdown(house, np.asarray(ep.reference_path), pixels_per_m=ppm)
    sx, _, sz = ep.reference_path[0]
    u, v = topdown_px(house, sx, sz, ppm)
    assert tuple(base[v, u]) == (20, 170, 40)  # render_topdown's start marker is where topdown_px says
    path = [[sx, 0.0, sz], [sx + 1.0, 0.0, sz]]
    f = trajectory_figure(ep, ep.scene_id, {"lgvln-mono-default": path}, tmp_path / "t.png", ppm)
    img = cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2RGB)
    assert img.shape[0] > base.shape[0] and img.shape[1] >= base.shape[1]  # map + legend strip
    u1, v1 = topdown_px(house, sx + 0.5, sz, ppm)
    assert tuple(img[v1, u1]) == (30, 90, 230)  # the agent's colour halfway along its path


def test_cli_json_and_bad_records(root: Path, tmp_path: Path) -> None:
    buf = io.StringIO()
    argv = ["report", "--out", str(tmp_path / "r"), "--runs", str(root), "--no-start", "--no-figures"]
    with contextlib.redirect_stdout(buf):
        assert main([*argv, "--perception-episodes", "0", "--json"]) == 0
    out = json.loads(buf.getvalue())
    assert {"main_results", "ablation", "geometry_ablation", "runtime", "failure_causes"} <= set(out)
    bad = tmp_path / "bad" / "x"
    bad.mkdir(parents=True)
    (bad / "episodes.jsonl").write_text('{"run": {"agent": "random"}, "episode_id": "one"}\n')
    with pytest.raises(RunDirError, match=r"episodes.jsonl:1: not an episode record"):
        find_runs(tmp_path / "bad")
    assert main(["report", "--out", str(tmp_path / "r2"), "--runs", str(tmp_path / "bad"), "--no-start"]) == 2
    assert (
        main(["report", "--out", str(tmp_path / "r3"), "--runs", str(tmp_path / "none"), "--no-start"]) == 2
    )
    with pytest.raises(SystemExit):
        main(["report", "--out", str(tmp_path), "--navi-steps", "x"])
