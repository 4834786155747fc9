"""Instruction decomposition (paper §Instruction Decomposition): rule parser, schema, metrics, CLI."""

from __future__ import annotations

import gzip
import json
from collections.abc import Sequence
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from evals import instructions_eval as ev
from evals.cli import main
from graph.config import InstructionConfig
from graph.instructions import (
    CharSpan,
    EmptyInstructionError,
    InstructionError,
    LocationConstraint,
    MotionConstraint,
    ObjectConstraint,
    ParsedInstruction,
    RuleParser,
    SubInstruction,
    TurnConstraint,
)
from graph.instructions.nlp import normalise

DATA = Path(__file__).parent / "data"
FGR2R = DATA / "fgr2r_val_seen_2paths.json"
LAR2R = DATA / "lar2r_val_seen_2paths.json"
R2R_CE = DATA / "r2r_ce_val_seen_3.json.gz"
EXAMPLE = "Walk past the sofa and turn left into the hallway, then stop at the bathroom door."


@pytest.fixture(scope="module")
def parser() -> RuleParser:
    return RuleParser()


def _real_instructions() -> list[str]:
    return [t for rec in json.loads(FGR2R.read_text()) for t in rec["instructions"]]


def _check_spans(p: ParsedInstruction) -> None:
    text = p.instruction
    last = 0
    for sub in p.sub_instructions:
        assert text[sub.start : sub.end] == sub.text
        assert sub.start >= last
        last = sub.end
        for span in sub.spans():
            assert text[span.start : span.end] == span.text
            assert sub.start <= span.start < span.end <= sub.end
    for lm in p.landmarks:
        assert text[lm.start : lm.end] == lm.text


# --------------------------------------------------------------------------- the rule parser


def test_example_decomposition(parser: RuleParser) -> None:
    p = parser.parse(EXAMPLE)
    assert [s.text for s in p.sub_instructions] == [
        "Walk past the sofa",
        "and turn left into the hallway",
        "then stop at the bathroom door",
    ]
    first, second, third = (s.constraints for s in p.sub_instructions)
    assert first == (
        ObjectConstraint(phrase=CharSpan(text="the sofa", start=10, end=18), head="sofa", relation="pass"),
    )
    turn = next(c for c in second if isinstance(c, TurnConstraint))
    assert (turn.direction, turn.min_deg, turn.max_deg) == ("left", 60.0, 120.0)
    loc = next(c for c in second if isinstance(c, LocationConstraint))
    assert (loc.region, loc.mode) == ("hallway", "enter")
    obj = next(c for c in third if isinstance(c, ObjectConstraint))
    assert (obj.head, obj.attributes, obj.relation) == ("door", ("bathroom",), "stop_at")
    assert p.destination is not None and p.destination.text == "the bathroom door"
    assert [lm.text for lm in p.landmarks] == ["the sofa", "the hallway", "at the bathroom door"]
    _check_spans(p)


def test_turn_intervals_follow_the_config(parser: RuleParser) -> None:
    cfg = InstructionConfig()

    def turns(text: str) -> list[TurnConstraint]:
        p = parser.parse(text)
        return [c for s in p.sub_instructions for c in s.constraints if isinstance(c, TurnConstraint)]

    (right,) = turns("Turn right and walk down the hall.")
    assert (right.min_deg, right.max_deg) == (-cfg.turn_max_deg, -cfg.turn_min_deg)
    assert right.satisfied_by(-90.0) and not right.satisfied_by(90.0) and not right.satisfied_by(-30.0)
    (slight,) = turns("Turn slightly left at the table.")
    assert (slight.min_deg, slight.max_deg) == (cfg.turn_slight_min_deg, cfg.turn_slight_max_deg)
    (around,) = turns("Turn around and exit the room.")
    assert around.either_sign and around.satisfied_by(-180.0) and around.satisfied_by(170.0)
    assert not around.satisfied_by(90.0)
    (numeric,) = turns("turn 45 degrees to your right")
    assert (numeric.min_deg, numeric.max_deg) == (-75.0, -15.0)


def test_backward_motion_becomes_turn_around_then_forward(parser: RuleParser) -> None:
    p = parser.parse("Walk backwards two steps and stop.")
    kinds = [(type(c).__name__, getattr(c, "direction", None)) for c in p.sub_instructions[0].constraints]
    assert kinds[:2] == [("TurnConstraint", "around"), ("MotionConstraint", "forward")]


def test_relative_motion_is_not_a_turn(parser: RuleParser) -> None:
    p = parser.parse("Move left past the piano, then continue forward to the window.")
    cs = [c for s in p.sub_instructions for c in s.constraints]
    motions = [c.direction for c in cs if isinstance(c, MotionConstraint)]
    assert motions == ["left", "forward"]
    assert not any(isinstance(c, TurnConstraint) for c in cs)


def test_a_turn_at_a_landmark_reaches_the_landmark_first(parser: RuleParser) -> None:
    from graph.constraints import execution_order

    def kinds(text: str) -> list[tuple[str, str | None]]:
        (sub,) = parser.parse(text).sub_instructions
        return [
            (type(c).__name__, getattr(c, "relation", None) or getattr(c, "mode", None))
            for c in (sub.constraints[i] for i in execution_order(sub))
        ]

    # the door / kitchen is where the turn happens: reached first, not a stop after turning
    assert kinds("Make a left at the door") == [("ObjectConstraint", "approach"), ("TurnConstraint", None)]
    assert kinds("Turn right at the kitchen") == [("LocationConstraint", "enter"), ("TurnConstraint", None)]
    # otherwise text order: a turn, then a goal
    assert kinds("Turn left and walk to the door") == [
        ("TurnConstraint", None),
        ("ObjectConstraint", "approach"),
    ]


def test_verbs_are_not_landmarks_and_a_locative_qualifier_stays_with_its_object(parser: RuleParser) -> None:
    def objects(text: str) -> list[tuple[str, str]]:
        return [
            (c.head, c.phrase.text)
            for s in parser.parse(text).sub_instructions
            for c in s.constraints
            if isinstance(c, ObjectConstraint)
        ]

    # "under the window" says which desk: one target, not a second one to stop at
    assert objects("Then halt next to the white desk under the window.") == [
        ("desk", "the white desk under the window")
    ]
    assert objects("Wait by the silver fridge beside the counter.") == [
        ("fridge", "the silver fridge beside the counter")
    ]
    # verbs the tagger reads as nouns never become objects to reach
    assert objects("From there come to a stop by the blue armchair.") == [("armchair", "the blue armchair")]
    assert objects("After that head along the hallway. Move to the right through the doorway.") == [
        ("doorway", "the doorway")
    ]


def _entities(parser: RuleParser, text: str) -> list[ObjectConstraint | LocationConstraint]:
    return [
        c
        for s in parser.parse(text).sub_instructions
        for c in s.constraints
        if isinstance(c, ObjectConstraint | LocationConstraint)
    ]


def test_qualifiers_say_which_instance(parser: RuleParser) -> None:
    (wardrobe,) = _entities(
        parser, "Stop in front of the dark brown wardrobe in the bedroom with the purple bed."
    )
    assert isinstance(wardrobe, ObjectConstraint)
    # the head moved to the complement of "front of": its modifiers are the object's attributes
    assert (wardrobe.head, wardrobe.attributes, wardrobe.relation) == (
        "wardrobe",
        ("dark", "brown"),
        "stop_at",
    )
    assert [(q.relation, q.head, q.attributes, q.region) for q in wardrobe.qualifiers] == [
        ("in", "bedroom", (), True),
        ("with", "bed", ("purple",), False),
    ]
    (room,) = _entities(parser, "Go into the bedroom with the navy bed.")
    assert isinstance(room, LocationConstraint)
    assert (room.region, room.mode) == ("bedroom", "enter")
    assert [(q.relation, q.head, q.attributes) for q in room.qualifiers] == [("with", "bed", ("navy",))]
    (plant,) = _entities(parser, "Then wait near the green plant in the living room.")
    assert [(q.relation, q.head, q.region) for q in plant.qualifiers] == [("in", "living room", True)]
    (door,) = _entities(parser, "Walk into the doorway that is next to the short lamp.")
    assert [(q.relation, q.head, q.attributes) for q in door.qualifiers] == [("near", "lamp", ("short",))]
    # where, not which: the part of a place and a side are no qualifiers
    (lamp,) = _entities(parser, "Stop by the lamp in the corner on your left.")
    assert lamp.qualifiers == ()


def test_prepositions_and_adverbs_the_tagger_reads_as_nouns_start_no_landmark(parser: RuleParser) -> None:
    # LAR2R (val_seen): "Walk past art piece", "walk away [from the closet]", "Go indoors"
    def marks(text: str) -> list[str]:
        return [lm.text for lm in parser.parse(text).landmarks]

    assert marks("Walk past art piece. Make right at the sofa.") == ["art piece", "at the sofa"]
    assert marks("Walk away from the closet, past the sinks.") == ["from the closet", "the sinks"]
    assert marks("Walk down the hallway walk past the chair.") == ["the hallway", "the chair"]
    assert marks("Go indoors and stop by the table.") == ["by the table"]


def test_discourse_openers_and_walked_distances(parser: RuleParser) -> None:
    # "After that" opens the sentence: "wait" is its verb (the tagger reads it as a noun)
    (sofa,) = _entities(parser, "After that wait next to the blue sofa by the window.")
    assert isinstance(sofa, ObjectConstraint)
    assert (sofa.head, sofa.relation, [q.head for q in sofa.qualifiers]) == ("sofa", "stop_at", ["window"])
    # "to" after a walk's path is where the walk goes: a landmark of its own; a door keeps its room
    heads = [(c.phrase.text, c.kind) for c in _entities(parser, "Walk down the hall to the kitchen.")]
    assert heads == [("the hall", "location"), ("the kitchen", "location")]
    assert [c.phrase.text for c in _entities(parser, "Wait at the door to the bathroom.")] == [
        "the door to the bathroom"
    ]
    # a distance walked is no landmark; stairs climbed are
    assert _entities(parser, "Take two steps and stop.") == []
    assert [c.phrase.text for c in _entities(parser, "Go up two steps and stop.")] == ["two steps"]


def test_location_modes(parser: RuleParser) -> None:
    p = parser.parse("Exit the bedroom. Walk through the kitchen. Wait inside the bathroom.")
    modes = [
        (c.region, c.mode)
        for s in p.sub_instructions
        for c in s.constraints
        if isinstance(c, LocationConstraint)
    ]
    assert modes == [("bedroom", "exit"), ("kitchen", "traverse"), ("bathroom", "inside")]


def test_robust_to_case_punctuation_and_typos(parser: RuleParser) -> None:
    plain = [s.text.lower().strip(",. ") for s in parser.parse(EXAMPLE).sub_instructions]
    for variant in (
        EXAMPLE.lower(),
        EXAMPLE.upper(),
        "walk past the sofa and turn left into the hallway then stop at the bathroom door",
        "wlak past teh sofa adn turn left into the hallway, then stop at the bathroom door.",
    ):
        p = parser.parse(variant)
        _check_spans(p)
        assert len(p.sub_instructions) == 3, variant
        if "wlak" not in variant:
            assert [s.text.lower().strip(",. ") for s in p.sub_instructions] == plain
    assert normalise("wlak") == "walk" and normalise("teh") == "the" and normalise("wall") == "wall"
    assert normalise("when") == "when"  # a closed-class word is never "corrected"


def test_missing_punctuation_still_splits_at_verbs(parser: RuleParser) -> None:
    p = parser.parse("walk past the sofa turn left into the hallway stop at the door")
    assert [s.text for s in p.sub_instructions] == [
        "walk past the sofa",
        "turn left into the hallway",
        "stop at the door",
    ]


def test_leading_subordinate_clause_stays_with_its_step(parser: RuleParser) -> None:
    p = parser.parse("When you reach the stairs, turn right and wait by the plant.")
    assert p.sub_instructions[0].text.startswith("When you reach the stairs, turn right")


def test_bad_inputs_give_clear_errors_or_one_honest_segment(parser: RuleParser) -> None:
    for empty in ("", "   ", "...", "\n\t!?"):
        with pytest.raises(EmptyInstructionError):
            parser.parse(empty)
    with pytest.raises(TypeError):
        parser.parse(None)  # type: ignore[arg-type]
    with pytest.raises(InstructionError):
        RuleParser(InstructionConfig(max_instruction_chars=10)).parse("walk to the door and stop")
    odd = parser.parse("The quick brown fox jumps over the lazy dog")
    assert len(odd.sub_instructions) == 1 and odd.sub_instructions[0].text == odd.instruction
    _check_spans(odd)
    for text in ("stop", "42", "left left left left", "and and and then then"):
        _check_spans(parser.parse(text))


def test_very_long_and_repeated_instructions(parser: RuleParser) -> None:
    long_text = " ".join(_real_instructions() * 8)  # ~ 48 instructions, ~ 5000 characters
    p = parser.parse(long_text)
    _check_spans(p)
    assert len(p.sub_instructions) > 100
    repeated = parser.parse("walk walk walk walk to the the the door door and stop stop")
    _check_spans(repeated)


def test_deterministic_and_batch_equals_single(parser: RuleParser) -> None:
    texts = _real_instructions()
    batch = parser.parse_many(texts)
    assert batch == parser.parse_many(texts)
    assert batch == [parser.parse(t) for t in texts]
    assert [b.model_dump_json() for b in batch] == [RuleParser().parse(t).model_dump_json() for t in texts]


_VOCAB = (
    "walk go turn left right and then the a door hallway kitchen stop wait past into , . ! room "
    "slightly around backwards table UNTIL once after Straight 90 degrees wlak teh é ß"
)
_WORDS = st.sampled_from(_VOCAB.split(" "))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    words=st.lists(_WORDS, min_size=1, max_size=40),
    seps=st.lists(st.sampled_from([" ", "  ", "\n", ""]), min_size=40),
)
def test_spans_always_index_the_original_text(parser: RuleParser, words: list[str], seps: list[str]) -> None:
    text = "".join(w + s for w, s in zip(words, seps, strict=False))
    try:
        p = parser.parse(text)
    except EmptyInstructionError:
        assert not any(c.isalnum() for c in text)
        return
    _check_spans(p)
    assert ParsedInstruction.model_validate_json(p.model_dump_json()) == p


# --------------------------------------------------------------------------- the schema


def test_schema_rejects_spans_that_do_not_index_the_text() -> None:
    good = SubInstruction(text="walk", start=0, end=4)
    ParsedInstruction(instruction="walk home", sub_instructions=(good,), parser="t")
    with pytest.raises(ValidationError):
        ParsedInstruction(
            instruction="walk home",
            sub_instructions=(SubInstruction(text="home", start=0, end=4),),
            parser="t",
        )
    with pytest.raises(ValidationError):
        CharSpan(text="abc", start=0, end=2)
    with pytest.raises(ValidationError):
        ParsedInstruction(instruction="walk home", sub_instructions=(), parser="t")
    with pytest.raises(ValidationError):
        TurnConstraint(
            trigger=CharSpan(text="turn", start=0, end=4), direction="left", min_deg=90, max_deg=60
        )
    with pytest.raises(ValidationError):
        ObjectConstraint.model_validate(
            {"phrase": {"text": "x", "start": 0, "end": 1}, "head": "x", "relation": "teleport"}
        )


def test_schema_round_trips_through_json(parser: RuleParser) -> None:
    p = parser.parse(EXAMPLE)
    data = json.loads(p.model_dump_json())
    assert data["schema_version"] == 1
    assert {c["kind"] for s in data["sub_instructions"] for c in s["constraints"]} == {
        "object",
        "turn",
        "location",
    }
    assert ParsedInstruction.model_validate(data) == p


# --------------------------------------------------------------------------- metrics on real records


def test_fgr2r_alignment_matches_hand_reading() -> None:
    segmented, skipped = ev.load_fgr2r(FGR2R)
    assert skipped == 0 and len(segmented) == 6
    starts = {(s.path_id, s.instruction_index): s.gold_starts for s in segmented}
    # read off by hand from the raw tokens (\w+|[^\w\s]) and the FGR2R token lists
    assert starts == {
        (5593, 0): (4, 10),
        (5593, 1): (10, 22),
        (5593, 2): (6, 14),
        (711, 0): (4, 9),
        (711, 1): (15, 22),
        (711, 2): (4, 14),
    }


def test_new_instructions_are_parsed_as_literals_never_evaluated(tmp_path: Path) -> None:
    record = json.loads(FGR2R.read_text())[:1]
    record[0]["new_instructions"] = "__import__('os').system('echo pwned')"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(record))
    with pytest.raises(ValueError):
        ev.load_fgr2r(bad)


def test_boundary_matching_within_one_token() -> None:
    assert ev.match_boundaries((4, 10), (4, 10), 1) == 2
    assert ev.match_boundaries((5, 11), (4, 10), 1) == 2
    assert ev.match_boundaries((6,), (4,), 1) == 0
    assert ev.match_boundaries((4, 5), (4,), 1) == 1  # one-to-one
    score = ev.BoundaryScore()
    score.add((4, 7), (4,), 1)
    score.add((), (3,), 1)
    d = score.as_dict()
    assert (d["precision"], d["recall"], d["right_count_share"]) == (0.5, 0.5, 0.0)


def test_punctuation_baseline_edge_cases() -> None:
    assert ev.punctuation_baseline_starts("walk to the door") == (0,)
    assert ev.punctuation_baseline_starts("Go down the stairs and then turn right.") == (0, 23)
    assert ev.punctuation_baseline_starts("stop.") == (0,)


def test_punctuation_baseline_numbers_by_hand() -> None:
    segmented, _ = ev.load_fgr2r(FGR2R)
    report = ev.evaluate_method("punct", ev.punctuation_baseline, segmented, [])
    # predicted (hand): (4,10) (10,13,22) (6,14,20) (4,9) (15,17,22) (4,7,14,15): 17 boundaries,
    # all 12 gold ones matched, right count for 2 of 6
    b = report.boundaries
    assert (b["predicted_boundaries"], b["gold_boundaries"]) == (17, 12)
    assert b["precision"] == pytest.approx(12 / 17) and b["recall"] == 1.0
    assert b["f1"] == pytest.approx(2 * (12 / 17) / (1 + 12 / 17))
    assert b["right_count_share"] == pytest.approx(2 / 6)
    assert report.landmarks == {}


def test_lar2r_gold_and_landmark_scores() -> None:
    segmented, _ = ev.load_fgr2r(FGR2R)
    texts = {(s.path_id, s.instruction_index): s.instruction for s in segmented}
    landmarked = {(x.path_id, x.instruction_index): x for x in ev.load_lar2r(LAR2R, texts)}
    x = landmarked[(711, 2)]
    # union of the viewpoints' spans: "the bathroom", "the hallway", "at the second door on the right"
    assert x.gold_tokens == frozenset({1, 2, 11, 12, 17, 18, 19, 20, 21, 22, 23})
    text = x.instruction
    spans = [
        CharSpan(text=t, start=text.index(t), end=text.index(t) + len(t))
        for t in ("the bathroom", "second door")
    ]
    score = ev.LandmarkScore()
    score.add(text, ev.covered_tokens(text, spans), x.gold_tokens)
    # content tokens (articles ignored): bathroom hallway at second door on right -> 7 gold, 3 hit
    assert score.as_dict() == {"recall": 3 / 7, "precision": 1.0, "gold_tokens": 7, "predicted_tokens": 3}
    strict = ev.LandmarkScore(ev.FUNCTION_WORDS)
    strict.add(text, ev.covered_tokens(text, spans), x.gold_tokens)
    assert strict.as_dict()["gold_tokens"] == 5  # "at" and "on" are closed-class


def test_rule_parser_on_copied_records(parser: RuleParser) -> None:
    segmented, _ = ev.load_fgr2r(FGR2R)
    texts = {(s.path_id, s.instruction_index): s.instruction for s in segmented}
    landmarked = ev.load_lar2r(LAR2R, texts)

    def method(batch: Sequence[str]) -> list[ev.Prediction]:
        return [
            ev.Prediction(tuple(s.start for s in p.sub_instructions), p.landmarks)
            for p in parser.parse_many(batch)
        ]

    ours = ev.evaluate_method("rules", method, segmented, landmarked)
    base = ev.evaluate_method("punct", ev.punctuation_baseline, segmented, landmarked)
    # every gold boundary of these six is found and nothing else: the count is right for all six
    assert ours.boundaries["f1"] == 1.0 and ours.boundaries["right_count_share"] == 1.0
    assert ours.boundaries["f1"] > base.boundaries["f1"]
    by_text = {p.instruction: p for p in parser.parse_many([x.instruction for x in landmarked])}
    lm_711_2 = [lm.text for lm in by_text[texts[(711, 2)]].landmarks]
    assert lm_711_2 == ["the bathroom", "the hallway", "at the second door on the right"]


# --------------------------------------------------------------------------- the commands


def test_parse_command_pretty_and_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["parse", EXAMPLE]) == 0
    out = capsys.readouterr().out
    assert "1. [0:18] Walk past the sofa" in out and "relation=stop_at" in out
    assert main(["parse", EXAMPLE, "--json"]) == 0
    parsed = ParsedInstruction.model_validate_json(capsys.readouterr().out)
    assert len(parsed.sub_instructions) == 3
    assert main(["parse", "..."]) == 1
    assert "no word" in capsys.readouterr().err


@pytest.mark.parametrize(("source", "id_key", "count"), [(FGR2R, "path_id", 6), (R2R_CE, "episode_id", 3)])
def test_parse_r2r_file_writes_one_row_per_instruction(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], source: Path, id_key: str, count: int
) -> None:
    out = tmp_path / "out.jsonl"
    assert main(["parse", "--r2r", str(source), "--out", str(out), "--json", "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["instructions"] == count and summary["errors"] == 0 and summary["instructions_per_s"] > 0
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(rows) == count
    for r in rows:
        assert set(r) == {id_key, "instruction_index", "instruction", "sub_instructions", "landmarks"}
        for s in r["sub_instructions"]:
            assert r["instruction"][s["start"] : s["end"]] == s["text"]
            assert isinstance(s["constraints"], list)
        for lm in r["landmarks"]:
            assert r["instruction"][lm["start"] : lm["end"]] == lm["text"]
    if id_key == "episode_id":
        with gzip.open(source, "rt") as fh:
            episodes = json.load(fh)["episodes"]
        assert [r["episode_id"] for r in rows] == [e["episode_id"] for e in episodes]


def test_parse_file_with_an_empty_instruction_keeps_going(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = tmp_path / "r2r.json"
    src.write_text(json.dumps([{"path_id": 1, "instructions": ["Walk to the door.", "  ", "Turn left."]}]))
    out = tmp_path / "o.jsonl"
    assert main(["parse", "--r2r", str(src), "--out", str(out), "--quiet"]) == 0
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert [bool(r["sub_instructions"]) for r in rows] == [True, False, True]
    assert "error" in rows[1]
    assert "1 errors" in capsys.readouterr().out


def test_eval_instructions_command(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", "instructions", "--fgr2r", str(FGR2R), "--lar2r", str(LAR2R), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    names = [m["method"] for m in result["methods"]]
    assert names == ["rules/1", "baseline: punctuation + and/then", "baseline: spaCy noun chunks"]
    rules, punct, chunks = result["methods"]
    assert rules["boundaries"]["f1"] == 1.0
    assert punct["boundaries"]["precision"] == pytest.approx(12 / 17)
    assert chunks["boundaries"] == {} and 0.0 < chunks["landmarks"]["recall"] <= 1.0
    assert main(["eval", "instructions", "--fgr2r", str(FGR2R), "--lar2r", str(LAR2R)]) == 0
    text = capsys.readouterr().out
    assert "bnd F1" in text and "x spaCy's full pipeline" in text
    assert main(["eval", "instructions", "--fgr2r", "missing.json", "--lar2r", str(LAR2R)]) == 2
