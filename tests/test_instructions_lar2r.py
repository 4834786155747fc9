"""Rule-parser landmark conventions checked against instructions written by people (LAR2R).

Each case is a real R2R val_seen instruction with its LAR2R landmark tokens, copied into
``tests/data/lar2r_val_seen_cases.json`` (sources in ``tests/data/README.md``). A test names the
landmark span the parser must produce and checks that every word of it is a human-marked landmark
token, so a rule that drifted from the annotation convention fails here.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from evals import instructions_eval as ev
from evals.cli import main
from graph.instructions import LocationConstraint, ObjectConstraint, ParsedInstruction, RuleParser

CASES = Path(__file__).parent / "data" / "lar2r_val_seen_cases.json"


@pytest.fixture(scope="module")
def parser() -> RuleParser:
    return RuleParser()


def _case(path_id: int, index: int) -> tuple[str, frozenset[int]]:
    for rec in json.loads(CASES.read_text()):
        if (rec["path_id"], rec["instruction_index"]) == (path_id, index):
            return rec["instruction"], frozenset(rec["landmark_tokens"])
    raise KeyError((path_id, index))


def _landmarks(parser: RuleParser, path_id: int, index: int) -> tuple[ParsedInstruction, frozenset[int]]:
    text, gold = _case(path_id, index)
    return parser.parse(text), gold


def _assert_marked(parsed: ParsedInstruction, gold: frozenset[int], span_text: str) -> None:
    """``span_text`` is one of the parser's landmarks and all its words are LAR2R landmark tokens."""
    spans = [lm for lm in parsed.landmarks if lm.text == span_text]
    assert spans, f"{span_text!r} not in {[lm.text for lm in parsed.landmarks]}"
    tokens = ev.covered_tokens(parsed.instruction, spans)
    words = {i for i in tokens if ev.is_content(ev.regex_tokens(parsed.instruction)[i].text)}
    assert words <= gold


def test_a_pronoun_complement_belongs_to_its_landmark(parser: RuleParser) -> None:
    parsed, gold = _landmarks(parser, 1242, 2)
    _assert_marked(parsed, gold, "the large round dining table behind you")
    table = [c for s in parsed.sub_instructions for c in s.constraints if isinstance(c, ObjectConstraint)]
    assert table[0].head == "table"  # the complement extends the span, not the object
    parsed, gold = _landmarks(parser, 6854, 0)
    _assert_marked(parsed, gold, "the wall with holes in it")
    # "before you reach ..." is a clause, not a complement
    before = parser.parse("Stop beside the column before you reach the door.")
    assert [lm.text for lm in before.landmarks] == ["beside the column"]


def test_what_a_landmark_faces_belongs_to_it(parser: RuleParser) -> None:
    parsed, gold = _landmarks(parser, 4334, 0)
    _assert_marked(parsed, gold, "in front of the couch facing the doors leading outside")
    couch = [c for s in parsed.sub_instructions for c in s.constraints if isinstance(c, ObjectConstraint)]
    assert [c.head for c in couch] == ["couch"]


def test_outside_after_a_landmark_belongs_to_it(parser: RuleParser) -> None:
    parsed, gold = _landmarks(parser, 1358, 2)
    _assert_marked(parsed, gold, "by the round table outside")
    parsed, gold = _landmarks(parser, 2828, 2)
    _assert_marked(parsed, gold, "the middle doors leading outside")
    # "outside" before where the walk goes next is the walk's, and "go outside" names no landmark
    later = parser.parse("Go through the double doors outside to the patio. Then go outside.")
    assert [lm.text for lm in later.landmarks] == ["the double doors", "the patio"]


def test_a_bound_short_of_which_the_agent_stops_is_no_landmark(parser: RuleParser) -> None:
    parsed, gold = _landmarks(parser, 5104, 2)
    assert [lm.text for lm in parsed.landmarks] == ["the office"]  # LAR2R marks only that one
    # the constraint keeps the rug: the agent needs it to know where to stop
    constraints = [c for s in parsed.sub_instructions for c in s.constraints]
    assert [c.head for c in constraints if isinstance(c, ObjectConstraint)] == ["rug"]
    parsed, gold = _landmarks(parser, 2034, 1)
    assert "the chairs" not in [lm.text for lm in parsed.landmarks]
    _assert_marked(parsed, gold, "the table")
    _assert_marked(parsed, gold, "the house")
    # "before" bounds only the phrase it governs
    two = parser.parse("Walk past the sofa and turn left before entering the kitchen.")
    assert [lm.text for lm in two.landmarks] == ["the sofa"]


def test_the_side_of_an_object_is_its_landmark(parser: RuleParser) -> None:
    parsed, gold = _landmarks(parser, 7280, 0)
    _assert_marked(parsed, gold, "the left side of the bed")
    bed = [c for s in parsed.sub_instructions for c in s.constraints if isinstance(c, ObjectConstraint)]
    assert bed[0].head == "bed" and bed[0].relation == "pass"
    # "the left side" without an object is a direction
    assert [lm.text for lm in parser.parse("Walk to the left side and stop.").landmarks] == []


def test_a_step_counted_from_the_top_or_bottom_is_one_landmark(parser: RuleParser) -> None:
    parsed, gold = _landmarks(parser, 5614, 0)
    _assert_marked(parsed, gold, "on the second stair from the bottom")
    parsed, gold = _landmarks(parser, 1942, 1)
    _assert_marked(parsed, gold, "on the fourth stair from the top")
    # a walk away from a landmark stays two phrases
    away = parser.parse("Walk down the stairs from the kitchen.")
    assert [lm.text for lm in away.landmarks] == ["the stairs", "the kitchen"]


def test_the_region_a_turn_happens_in_is_no_landmark_span(parser: RuleParser) -> None:
    parsed, gold = _landmarks(parser, 4884, 1)
    texts = [lm.text for lm in parsed.landmarks]
    assert "in the foyer" not in texts and texts[:2] == ["the massage room", "the hall"]
    # the location constraint stays: the follower still knows where the turn happens
    regions = [
        c.region for s in parsed.sub_instructions for c in s.constraints if isinstance(c, LocationConstraint)
    ]
    assert "foyer" in regions
    parsed, gold = _landmarks(parser, 3250, 2)
    assert "in the hallway" not in [lm.text for lm in parsed.landmarks]
    _assert_marked(parsed, gold, "the bedroom straight ahead")
    # a turn in front of a landmark reaches it; a walk in a region is no turn
    front = parser.parse("Turn right in front of the sign. Walk in the hallway.")
    assert [lm.text for lm in front.landmarks] == ["in front of the sign", "the hallway"]


def test_a_side_with_a_degree_belongs_to_its_landmark(parser: RuleParser) -> None:
    parsed, gold = _landmarks(parser, 2684, 2)
    _assert_marked(parsed, gold, "the bathroom to your immediate left")
    far = parser.parse("Enter the doorway on the far right.")
    assert [lm.text for lm in far.landmarks] == ["the doorway on the far right"]


def test_the_tuning_and_held_out_halves_split_by_path_id(capsys: pytest.CaptureFixture[str]) -> None:
    assert [ev.in_half(p, "even") for p in (0, 1, 2, 711)] == [True, False, True, False]
    assert [ev.in_half(p, "odd") for p in (0, 1, 2, 711)] == [False, True, False, True]
    assert all(ev.in_half(p, "all") for p in (0, 1, 711))
    with pytest.raises(ValueError):
        ev.in_half(1, "first")
    data = Path(__file__).parent / "data"
    args = ["eval", "instructions", "--fgr2r", str(data / "fgr2r_val_seen_2paths.json")]
    args += ["--lar2r", str(data / "lar2r_val_seen_2paths.json"), "--json"]
    counts = {}
    for half in ("all", "even", "odd"):  # both copied paths (5593, 711) are odd
        assert main([*args, "--paths", half]) == 0
        result = json.loads(capsys.readouterr().out)
        counts[half] = (result["fgr2r_instructions"], result["lar2r_instructions"])
    assert counts == {"all": (6, 6), "even": (0, 0), "odd": (6, 6)}


def test_a_possessive_stays_inside_its_landmark(parser: RuleParser) -> None:
    parsed, gold = _landmarks(parser, 4884, 1)
    _assert_marked(parsed, gold, "near the women's locker room door")
    objects = [c for s in parsed.sub_instructions for c in s.constraints if isinstance(c, ObjectConstraint)]
    assert [c.head for c in objects] == ["door"]  # not a landmark "the women" of its own
    assert "women" in objects[0].attributes
