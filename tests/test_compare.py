"""``lgvln compare`` and the intervals of ``lgvln eval nav``: real runs of the baselines over the same
generated episodes, paired by episode id and scene; runs over other episodes are refused."""

from __future__ import annotations

import contextlib
import io
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.stats import binomtest

from evals.cli import main
from evals.compare import CompareError, compare_runs, load_run_dir, render_text
from evals.datasets.r2r_ce import save_episodes
from evals.nav_eval import NavRun, evaluate
from evals.rundir import EPISODES_FILE, RUN_FILE, SUMMARY_FILE, read_records

HOUSES, PER_HOUSE, MAX_ACTIONS = 2, 2, 60


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("compare")
    out = {}
    for agent in ("follower", "random", "forward"):
        run = NavRun(agent, houses=HOUSES, per_house=PER_HOUSE, max_actions=MAX_ACTIONS)
        evaluate(run, root / agent, progress=False)
        out[agent] = root / agent
    return out


def _metrics(run_dir: Path) -> dict[int, dict[str, Any]]:
    return {r.episode_id: r.metrics.model_dump() for r in read_records(run_dir / EPISODES_FILE)}


def _cli(*args: str) -> tuple[int, str]:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(list(args))
    return code, buf.getvalue()


def test_summary_carries_an_interval_for_every_rate(runs: dict[str, Path]) -> None:
    summary = json.loads((runs["random"] / SUMMARY_FILE).read_text())
    ci = summary["ci95"]
    assert set(ci) == {"sr", "osr", "spl", "ndtw", "sdtw", "ne_m"}
    m = _metrics(runs["random"])
    n = len(m)
    assert all(v["episodes"] == n == summary["episodes"] for v in ci.values())
    for key, rec_key in (("sr", "success"), ("osr", "oracle_success")):
        k = int(sum(x[rec_key] for x in m.values()))
        ref = binomtest(k, n).proportion_ci(method="wilson")
        assert ci[key]["method"] == "wilson"
        assert (ci[key]["low"], ci[key]["high"]) == pytest.approx((ref.low, ref.high))
        assert ci[key]["estimate"] == pytest.approx(summary[key])
    ne = [x["distance_to_goal"] for x in m.values()]
    assert ci["ne_m"]["method"] == "bootstrap" and ci["ne_m"]["estimate"] == pytest.approx(summary["ne_m"])
    assert min(ne) <= ci["ne_m"]["low"] <= summary["ne_m"] <= ci["ne_m"]["high"] <= max(ne)
    # a rerun (nothing left to run) rewrites the same summary: the bootstrap is seeded
    run = NavRun("random", houses=HOUSES, per_house=PER_HOUSE, max_actions=MAX_ACTIONS)
    assert evaluate(run, runs["random"], progress=False).summary["ci95"] == ci


def test_compare_pairs_the_episodes_of_two_runs(runs: dict[str, Path]) -> None:
    result = compare_runs(load_run_dir(runs["random"]), load_run_dir(runs["follower"]))
    ma, mb = _metrics(runs["random"]), _metrics(runs["follower"])
    ids = sorted(ma)
    assert result["episodes"] == len(ids) == HOUSES * PER_HOUSE and result["only_a"] == []
    sa = np.array([ma[i]["success"] for i in ids])
    sb = np.array([mb[i]["success"] for i in ids])
    t = result["success_table"]
    assert t["both"] == int(np.sum((sa == 1) & (sb == 1)))
    assert t["a_only"] == int(np.sum((sa == 1) & (sb == 0)))
    assert t["b_only"] == int(np.sum((sa == 0) & (sb == 1)))
    assert t["neither"] == int(np.sum((sa == 0) & (sb == 0)))
    discordant = t["a_only"] + t["b_only"]
    assert discordant > 0  # the privileged follower reaches goals the random agent does not
    assert t["mcnemar_p"] == pytest.approx(binomtest(t["a_only"], discordant, 0.5).pvalue)
    assert [f["episode_id"] for f in result["flipped"]] == [
        i for i in ids if sa[ids.index(i)] != sb[ids.index(i)]
    ]
    for f in result["flipped"]:
        assert f["a"]["success"] == bool(ma[f["episode_id"]]["success"])
        assert f["b"]["success"] == bool(mb[f["episode_id"]]["success"])
    for key, rec_key in (("sr", "success"), ("spl", "spl"), ("ne_m", "distance_to_goal")):
        d = result["metrics"][key]
        diff = np.mean([mb[i][rec_key] - ma[i][rec_key] for i in ids])
        assert d["difference"]["estimate"] == pytest.approx(diff)
        assert d["difference"]["low"] <= diff <= d["difference"]["high"]
        assert d["difference"]["method"] == "paired bootstrap"
    assert result["metrics"]["sr"]["within_noise"] == (t["mcnemar_p"] >= 0.05)
    # the same pair the other way round: every difference changes sign
    back = compare_runs(load_run_dir(runs["follower"]), load_run_dir(runs["random"]))
    for key in ("spl", "ne_m"):
        there = result["metrics"][key]["difference"]
        assert back["metrics"][key]["difference"]["estimate"] == pytest.approx(-there["estimate"])
    assert back["success_table"]["a_only"] == t["b_only"]
    text = render_text(result)
    assert "McNemar exact p" in text and f"Flipped episodes ({len(result['flipped'])})" in text


def test_compare_cli_text_json_and_errors(
    runs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out = _cli("compare", str(runs["forward"]), str(runs["follower"]), "--json")
    assert code == 0
    data = json.loads(out)
    assert data["a"]["run"]["agent"] == "forward" and data["b"]["run"]["agent"] == "follower"
    assert set(data["metrics"]) == {"sr", "osr", "spl", "ndtw", "sdtw", "ne_m"}
    code, out = _cli("compare", str(runs["forward"]), str(runs["follower"]))
    assert code == 0 and "shared episodes" in out and "B - A" in out
    capsys.readouterr()
    assert main(["compare", str(tmp_path / "nothing"), str(runs["follower"])]) == 2
    err = capsys.readouterr().err
    assert err.startswith("lgvln: error:") and "not a directory" in err and err.count("\n") == 1
    with pytest.raises(SystemExit) as exc:
        main(["compare", "--help"])
    assert exc.value.code == 0 and "--json" in capsys.readouterr().out


def test_runs_over_other_episodes_are_refused(runs: dict[str, Path], tmp_path: Path) -> None:
    # other generated episodes (3 per house): run.json says so
    other = NavRun("follower", houses=HOUSES, per_house=PER_HOUSE + 1, max_actions=MAX_ACTIONS)
    evaluate(other, tmp_path / "other", progress=False)
    with pytest.raises(CompareError, match="different worlds: the episodes of"):
        compare_runs(load_run_dir(runs["random"]), load_run_dir(tmp_path / "other"))
    # without run.json, an episode with the same id and scene but another instruction is another episode
    copy = tmp_path / "copy"
    shutil.copytree(runs["follower"], copy)
    (copy / RUN_FILE).unlink()
    lines = (copy / EPISODES_FILE).read_text().splitlines()
    rec = json.loads(lines[0])
    rec["instruction"] = "walk to the kitchen and stop"
    (copy / EPISODES_FILE).write_text("\n".join([json.dumps(rec), *lines[1:]]) + "\n")
    with pytest.raises(CompareError, match="different instructions"):
        compare_runs(load_run_dir(runs["random"]), load_run_dir(copy))
    # the same records over fewer episodes pair on the shared ones
    (copy / EPISODES_FILE).write_text("\n".join(lines[1:]) + "\n")
    result = compare_runs(load_run_dir(runs["random"]), load_run_dir(copy))
    assert result["episodes"] == len(lines) - 1 and len(result["only_a"]) == 1
    assert any("no run.json" in n for n in result["notes"])


def test_runs_are_paired_by_their_world_not_by_how_the_episodes_were_named(
    runs: dict[str, Path], tmp_path: Path
) -> None:
    """A run over an episode file holding the generated episodes is over the same world as the run
    of the generated split; the same file edited in place (same path) is another world, both for
    ``compare`` and for a rerun into the first run's directory."""
    from evals.datasets.generate import generate_split
    from evals.rundir import RunDirError

    split = generate_split("val_unseen", HOUSES, PER_HOUSE)
    path = tmp_path / "episodes.json"
    save_episodes(path, split.episodes, split.vocab)
    evaluate(
        NavRun("forward", episodes=str(path), max_actions=MAX_ACTIONS), tmp_path / "file", progress=False
    )
    result = compare_runs(load_run_dir(runs["follower"]), load_run_dir(tmp_path / "file"))
    assert result["episodes"] == HOUSES * PER_HOUSE and result["notes"] == []
    # the file edited where it is: one start moved by 1 cm
    first = split.episodes[0]
    moved = first.model_copy(
        update={"start_position": (first.start_position[0] + 0.01, *first.start_position[1:])}
    )
    save_episodes(path, (moved, *split.episodes[1:]), split.vocab)
    with pytest.raises(RunDirError, match="world"):
        evaluate(
            NavRun("forward", episodes=str(path), max_actions=MAX_ACTIONS), tmp_path / "file", progress=False
        )
    evaluate(
        NavRun("forward", episodes=str(path), max_actions=MAX_ACTIONS), tmp_path / "edited", progress=False
    )
    with pytest.raises(CompareError, match="different worlds: the episodes of"):
        compare_runs(load_run_dir(tmp_path / "file"), load_run_dir(tmp_path / "edited"))
