"""Generated R2R-CE episodes: splits, geometry of goals and paths, the ground-truth follower,
instructions, and the ``lgvln episodes`` commands."""

from __future__ import annotations

import ast
import itertools
import json
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from evals.cli import main
from evals.datasets import load_dataset, load_ground_truth, tokenize
from evals.datasets.generate import (
    HouseEpisodeSampler,
    generate_split,
    house_seeds,
    quat_xyzw_to_yaw,
    resample_reference,
    route_facts,
    yaw_to_quat_xyzw,
)
from evals.datasets.instructions import (
    CLAUSE_KINDS,
    ROOM_HERE,
    ROOM_NEXT,
    describe_route,
    fgr2r_record,
    lar2r_record,
    route_events,
    world_vocab,
)
from evals.metrics import evaluate_episode
from evals.world import navigation as nav
from evals.world.agent import heading_yaw
from evals.world.house import generate_house
from evals.world.paths import path_turns, room_runs
from evals.world.spec import seed_from_scene_id
from graph.angles import wrap_angle_rad

REAL = Path(__file__).parent / "data" / "r2r_ce_val_seen_3.json.gz"


@pytest.fixture(scope="module")
def val_unseen():  # type: ignore[no-untyped-def]
    return generate_split("val_unseen", 2, 3)


def test_split_seed_ranges() -> None:
    train, seen = set(house_seeds("train", 50)), set(house_seeds("val_seen", 10))
    unseen, test = set(house_seeds("val_unseen", 50)), set(house_seeds("test", 50))
    assert seen <= train
    assert not (train & unseen) and not (train & test) and not (unseen & test)
    with pytest.raises(ValueError, match="unknown split"):
        house_seeds("dev", 1)  # type: ignore[arg-type]


def test_episodes_follow_the_schema_and_the_house(val_unseen) -> None:  # type: ignore[no-untyped-def]
    assert len(val_unseen.episodes) == 6 and len(val_unseen.houses) == 2
    houses = {h.scene_id: h for h in val_unseen.houses}
    for ep in val_unseen.episodes:
        house = houses[ep.scene_id]
        assert seed_from_scene_id(ep.scene_id) in house_seeds("val_unseen", 100)
        assert 5.0 <= ep.info.geodesic_distance <= 20.0
        assert ep.goals[0].radius == 3.0
        assert ep.reference_path[0] == ep.start_position and ep.reference_path[-1] == ep.goal_position
        steps = np.linalg.norm(np.diff(np.array(ep.reference_path), axis=0), axis=1)
        assert steps.max() <= 2.0 * 4 / 3 + 0.06 and steps.min() > 0.6  # ~2 m; a short last leg merges
        grid = nav.navigable_grid(house)
        geo = nav.geodesic_distance(grid, ep.start_position, ep.goal_position)
        assert geo == pytest.approx(ep.info.geodesic_distance, abs=1e-4)
        assert grid.room_at(ep.start_position[0], ep.start_position[2]) != grid.room_at(
            ep.goal_position[0], ep.goal_position[2]
        )


def test_ground_truth_replays_habitat_actions_and_succeeds(val_unseen) -> None:  # type: ignore[no-untyped-def]
    houses = {h.scene_id: h for h in val_unseen.houses}
    for ep in val_unseen.episodes:
        gt = val_unseen.ground_truth[ep.episode_id]
        grid = nav.navigable_grid(houses[ep.scene_id])
        yaw = quat_xyzw_to_yaw(ep.start_rotation)
        locs = np.array(gt.locations)
        assert len(locs) == len(gt.actions) and gt.actions[-1] == 0 and 0 not in gt.actions[:-1]
        assert tuple(locs[0]) == ep.start_position
        for i, a in enumerate(gt.actions[:-1]):
            step = locs[i + 1] - locs[i]
            if a == 1:  # FORWARD 0.25 m along (-sin yaw, 0, -cos yaw)
                assert step == pytest.approx([-0.25 * math.sin(yaw), 0.0, -0.25 * math.cos(yaw)], abs=1e-9)
                assert grid.is_navigable(locs[i + 1][0], locs[i + 1][2])
            else:
                assert np.all(step == 0.0)
                yaw += math.radians(30.0) if a == 2 else -math.radians(30.0)
        assert np.linalg.norm(locs[-1] - np.array(ep.goal_position)) < 0.25
        positions = np.vstack([locs, locs[-1]])

        def geodesic(a: object, b: object, grid: nav.NavigableGrid = grid) -> float:
            return nav.geodesic_distance(grid, a, b)  # type: ignore[arg-type]

        m = evaluate_episode(ep, positions, gt.actions, geodesic)
        assert m.success == 1.0 and m.spl > 0.9 and m.ndtw > 0.8
        exact = evaluate_episode(ep, positions, gt.actions, geodesic, reference=gt.locations)
        assert exact.ndtw == 1.0 and exact.sdtw == 1.0


def test_goal_sits_by_the_named_object() -> None:
    house = generate_house(100_002)
    sampler = HouseEpisodeSampler(house)
    rng = np.random.default_rng(4)
    for _ in range(3):
        draft = sampler.draw(rng)
        x0, z0, x1, z1 = draft.goal_object.footprint()
        gx, _, gz = draft.goal_xyz
        dist = math.hypot(max(x0 - gx, gx - x1, 0.0), max(z0 - gz, gz - z1, 0.0))
        assert 0.2 - 0.03 <= dist <= 1.0 + 0.03
        same = [
            o for o in house.objects_in(draft.goal_object.room) if o.category == draft.goal_object.category
        ]
        assert sum(o.colour == draft.goal_object.colour for o in same) == 1


def test_generation_is_deterministic_and_val_seen_differs_from_train() -> None:
    a = generate_split("val_seen", 1, 2)
    b = generate_split("val_seen", 1, 2)
    train = generate_split("train", 1, 2)
    assert a.episodes == b.episodes and a.ground_truth == b.ground_truth
    assert a.houses[0] == train.houses[0]
    assert {e.start_position for e in a.episodes}.isdisjoint({e.start_position for e in train.episodes})


def test_instructions_read_like_r2r(val_unseen) -> None:  # type: ignore[no-untyped-def]
    vocab = world_vocab()
    assert val_unseen.vocab == vocab
    for ep in val_unseen.episodes:
        text = ep.instruction.instruction_text
        sentences = [s for s in re.split(r"\.\s*", text) if s]
        assert 1 <= len(sentences) <= 4, text
        assert all(s[0].isupper() for s in sentences)
        assert vocab.UNK_INDEX not in ep.instruction.instruction_tokens, text
        assert vocab.decode(ep.instruction.instruction_tokens) == tokenize(text)
        assert re.search(r"(stop|wait|stand|halt|finish|end|goal)", text.lower())


def test_at_least_30_distinct_phrasings_per_clause_kind() -> None:
    for kind, phrasings in CLAUSE_KINDS.items():
        assert len(set(phrasings)) >= 30, kind
        assert all(p == p.lower() for p in phrasings), kind


def test_turn_directions_follow_habitat_yaw() -> None:
    # facing -z then turning to -x is a left turn (yaw grows); to +x a right turn
    left = np.array([[0, 0, 0], [0, 0, -3], [-3, 0, -3]], dtype=float)
    right = np.array([[0, 0, 0], [0, 0, -3], [3, 0, -3]], dtype=float)
    [(arc_l, ang_l)] = path_turns(left)
    [(arc_r, ang_r)] = path_turns(right)
    assert arc_l == pytest.approx(3.0) and ang_l == pytest.approx(math.pi / 2)
    assert arc_r == pytest.approx(3.0) and ang_r == pytest.approx(-math.pi / 2)
    assert path_turns(np.array([[0, 0, 0], [0, 0, -3], [0.3, 0, -6]], dtype=float)) == []  # ~6 deg
    assert heading_yaw(-1.0, 0.0) == pytest.approx(math.pi / 2)
    for yaw in np.linspace(-3.1, 3.1, 13):
        assert wrap_angle_rad(quat_xyzw_to_yaw(yaw_to_quat_xyzw(float(yaw))) - yaw) == pytest.approx(
            0.0, abs=1e-9
        )


def test_reference_resampling_and_room_runs() -> None:
    path = np.array([[0, 0, 0], [0, 0, -10]], dtype=float)
    one_room = resample_reference(path, lambda x, z: 0, 2.0)
    assert [p[2] for p in one_room] == pytest.approx([0, -2, -4, -6, -8, -10], abs=0.051)
    two_rooms = resample_reference(path, lambda x, z: 0 if z > -3.0 else 1, 2.0)
    assert any(abs(p[2] + 3.0) < 0.06 for p in two_rooms)  # a waypoint where the room changes
    arcs = np.arange(0, 5, 0.1)
    rooms = [0] * 20 + [1] * 3 + [2] * 27  # a 0.3 m clip of room 1 is no visit
    assert [r for r, _, _ in room_runs(rooms, arcs)] == [0, 2]


def test_sight_mask_blocks_walls_at_eye_height_only() -> None:
    house = generate_house(100_001)
    sampler = HouseEpisodeSampler(house)
    grid, blocked = sampler.grid, sampler.sight.blocked
    for wall in house.walls:
        row, col = grid.world_to_cell((wall.min[0] + wall.max[0]) / 2, (wall.min[2] + wall.max[2]) / 2)
        if wall.min[1] <= 1.25 <= wall.max[1]:
            assert blocked[row, col]
    for door in house.doors:  # the doorway itself stays open at eye height
        assert not blocked[grid.world_to_cell(*door.position)]
    # a line across the wall through a door's centre is clear; shifted along the wall past the
    # door's edge it is blocked (unless another opening happens to be there)
    shifted_blocked = []
    for door in house.doors:
        x, z = door.position
        across = (0.0, 0.6) if door.axis == "x" else (0.6, 0.0)
        along = (door.width / 2 + 0.4, 0.0) if door.axis == "x" else (0.0, door.width / 2 + 0.4)
        assert sampler.sight.visible((x - across[0], z - across[1]), (x + across[0], z + across[1]))
        a = (x + along[0] - across[0], z + along[1] - across[1])
        b = (x + along[0] + across[0], z + along[1] + across[1])
        shifted_blocked.append(not sampler.sight.visible(a, b))
    assert sum(shifted_blocked) >= len(shifted_blocked) // 2


def test_cli_generate_and_info(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "eps"
    assert main(["episodes", "generate", "--split", "test", "--houses", "1", "--per-house", "2",
                 "--out", str(out), "--json"]) == 0  # fmt: skip
    summary = json.loads(capsys.readouterr().out)
    assert summary["episodes"] == 2
    ds = load_dataset(out / "test.json.gz")
    gt = load_ground_truth(out / "test_gt.json.gz")
    assert set(gt) == {e.episode_id for e in ds.episodes}
    assert (out / "houses" / f"{ds.episodes[0].scene_id}.json").is_file()
    # the instructions' segmentation, in the formats `lgvln eval instructions` reads
    from evals.instructions_eval import load_fgr2r, load_lar2r

    segmented, skipped = load_fgr2r(Path(summary["sub_instructions_file"]))
    assert skipped == 0 and [s.path_id for s in segmented] == [e.episode_id for e in ds.episodes]
    assert [s.instruction for s in segmented] == [e.instruction.instruction_text for e in ds.episodes]
    texts = {(s.path_id, s.instruction_index): s.instruction for s in segmented}
    landmarked = load_lar2r(Path(summary["landmarks_file"]), texts)
    assert len(landmarked) == 2 and all(x.gold_tokens for x in landmarked)
    assert main(["episodes", "info", str(out / "test.json.gz"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["episodes"] == 2 and info["scenes"] == 1 and "ground_truth" in info
    geo = [e.info.geodesic_distance for e in ds.episodes]
    assert info["geodesic_distance_m"]["max"] == max(geo)
    assert main(["episodes", "info", str(REAL), "--json"]) == 0
    real = json.loads(capsys.readouterr().out)
    assert real["episodes"] == 3 and real["vocab_size"] == 2504
    assert real["geodesic_distance_m"]["max"] == pytest.approx(10.39185905456543)


def test_cli_info_on_a_bad_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('{"episodes": [{"episode_id": "x"}]}')
    assert main(["episodes", "info", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.json" in err and "episode 0" in err and "episode_id" in err


def _draft_and_facts(seed: int = 100_001):  # type: ignore[no-untyped-def]
    house = generate_house(seed)
    sampler = HouseEpisodeSampler(house)
    draft = sampler.draw(np.random.default_rng(7))
    return house, sampler, draft, route_facts(sampler, draft)


def test_instruction_names_the_goal_object_and_often_but_not_always_the_rooms() -> None:
    house = generate_house(100_003)
    sampler = HouseEpisodeSampler(house)
    rng = np.random.default_rng(11)
    named_goal_room, unnamed = 0, 0
    for _ in range(4):
        draft = sampler.draw(rng)
        facts = route_facts(sampler, draft)
        goal_room = house.rooms[sampler.grid.room_at(draft.goal_xyz[0], draft.goal_xyz[2])]
        for k in range(10):
            text = describe_route(facts, np.random.default_rng(k)).text.lower()
            goal = draft.goal_object
            assert f"{goal.colour} " in text and goal.category in text, text
            named_goal_room += goal_room.kind in text
            unnamed += any(f" {g} " in f" {text} " for g in (*ROOM_HERE, *ROOM_NEXT))
    assert 20 <= named_goal_room < 40  # mostly named, not always (a terse "stop by the sofa")
    assert unnamed >= 3  # "leave the room", "go into the next room"


def test_segmentation_is_the_clauses_and_scores_with_the_fgr2r_tools() -> None:
    from evals.instructions_eval import gold_segment_starts, predicted_starts

    _, _, _, facts = _draft_and_facts()
    for k in range(20):
        w = describe_route(facts, np.random.default_rng(k))
        spans = w.sub_instructions
        assert 2 <= len(spans) <= 6 and spans[0][0] == 0
        assert all(a < b <= c for (a, b), (c, _) in itertools.pairwise(spans))
        # between two sub-instructions there is only punctuation and space
        for (_, b), (c, _) in itertools.pairwise(spans):
            assert re.fullmatch(r"[\s.,]*", w.text[b:c]), (w.text, b, c)
        assert re.fullmatch(r"[\s.]*", w.text[spans[-1][1] :])
        record = fgr2r_record(7, [w])
        segs = ast.literal_eval(record["new_instructions"])[0]
        assert len(segs) == len(spans)
        # the FGR2R aligner finds our boundaries exactly where the spans begin
        gold = gold_segment_starts(w.text, segs)
        assert gold == predicted_starts(w.text, [a for a, _ in spans])
        # the goal object is a landmark
        marks = " ".join(w.text[a:b].lower() for a, b in w.landmarks)
        assert facts.goal_object.category in marks
        lar = lar2r_record([w])["route"]["0"]["landmark"]
        assert lar and lar == sorted(lar)


def test_instruction_lengths_are_r2r_like() -> None:
    """Mean 20-32 words and 3-4.5 sub-instructions (R2R: 26.5 words, FGR2R: 3.7 segments), with
    terse and landmark-rich ones among them."""
    words, subs, styles = [], [], set()
    for seed in (1, 2, 3, 4):
        house = generate_house(seed)
        sampler = HouseEpisodeSampler(house)
        rng = np.random.default_rng(seed)
        for _ in range(2):
            facts = route_facts(sampler, sampler.draw(rng))
            for k in range(15):
                w = describe_route(facts, np.random.default_rng(100 * seed + k))
                words.append(len(w.text.split()))
                subs.append(len(w.sub_instructions))
                styles.add(w.style)
    assert 20.0 <= float(np.mean(words)) <= 32.0
    assert 3.0 <= float(np.mean(subs)) <= 4.5
    assert min(words) <= 14 and max(words) >= 40
    assert styles == {"terse", "plain", "rich"}


def test_start_orientation_clause_matches_the_start_heading() -> None:
    _, _, draft, facts = _draft_and_facts()
    first = draft.path_xyz[1] - draft.path_xyz[0]
    heading = heading_yaw(float(first[0]), float(first[2]))

    def orient(yaw: float) -> list[str]:
        events = route_events(replace(facts, start_yaw_rad=yaw), np.random.default_rng(0))
        return [e.slots["turn"] for e in events if e.kind == "orient"]

    assert orient(heading) == [] and orient(heading + 0.3) == []
    assert orient(heading + math.pi) == ["around"]
    # the agent faces 90 deg to the right of the path (yaw smaller): it must turn left
    assert orient(heading - math.pi / 2) == ["left"]
    assert orient(heading + math.pi / 2) == ["right"]


def test_sentence_counts_vary_between_one_and_four() -> None:
    facts = _draft_and_facts()[3]
    counts = {len([s for s in describe_route(facts, np.random.default_rng(i)).text.split(".") if s.strip()])
              for i in range(60)}  # fmt: skip
    assert counts <= {1, 2, 3, 4} and len(counts) >= 3


def test_ground_truth_replays_exactly_in_the_world_env(val_unseen) -> None:  # type: ignore[no-untyped-def]
    gymnasium = pytest.importorskip("gymnasium")
    import evals.world  # noqa: F401  (registers LGVLN-House-v0)

    episodes = list(val_unseen.episodes[:2])
    env = gymnasium.make("LGVLN-House-v0", episodes=episodes)
    try:
        for ep in episodes:
            gt = val_unseen.ground_truth[ep.episode_id]
            env.reset(options={"episode_id": ep.episode_id})
            info: dict[str, object] = {}
            for action in gt.actions:
                _, _, terminated, truncated, info = env.step(action)
                assert not info["collided"]
            assert terminated and not truncated
            state = env.unwrapped.get_agent_state()
            assert [list(p) for p in state.positions[:-1]] == [list(p) for p in gt.locations]
            assert info["success"] == 1.0 and float(info["spl"]) > 0.9  # type: ignore[arg-type]
    finally:
        env.close()
