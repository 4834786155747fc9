"""The typed, JSON-serialisable result of instruction decomposition (paper §Instruction Decomposition).

Every phrase carries its character span ``[start, end)`` into the ORIGINAL instruction string, and
``ParsedInstruction`` checks on construction that each span's text is exactly that slice — which is
also how output from a language model is held to the instruction it was given.

Heading convention of direction constraints: the heading change ``delta_psi_deg`` is accumulated
from the heading at the start of the sub-instruction, positive counter-clockwise seen from above
(about Habitat's world +y axis), so a LEFT turn is positive and a RIGHT turn negative. A turn is
satisfied when ``min_deg <= delta_psi_deg <= max_deg``; with ``either_sign`` (turn around) when
``min_deg <= |delta_psi_deg| <= max_deg``. The intervals come from ``InstructionConfig``.
"""

from __future__ import annotations

from typing import Annotated, Literal, Self

from pydantic import BaseModel, ConfigDict, Field, model_validator

PARSED_SCHEMA_VERSION: Literal[1] = 1


class InstructionError(ValueError):
    """An instruction cannot be decomposed (base of the parser's errors)."""


class EmptyInstructionError(InstructionError):
    """The instruction is empty or holds no word at all."""


class ModelOutputError(InstructionError):
    """A language model's answer did not validate against the schema, after every retry."""


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class CharSpan(_Frozen):
    """A phrase and its half-open character span ``[start, end)`` in the original instruction."""

    text: str = Field(min_length=1)
    start: int = Field(ge=0)
    end: int = Field(gt=0)

    @model_validator(mode="after")
    def _ordered(self) -> Self:
        if self.end - self.start != len(self.text):
            raise ValueError(f"span [{self.start}, {self.end}) does not have the length of {self.text!r}")
        return self


ObjectRelation = Literal["approach", "pass", "move_away", "approach_then_move_away", "stop_at"]
LocationMode = Literal["enter", "exit", "inside", "visited", "traverse"]
TurnDirection = Literal["left", "right", "around"]
MotionDirection = Literal["forward", "left", "right"]
QualifierRelation = Literal["near", "in", "with"]


class Qualifier(_Frozen):
    """A phrase attached to a landmark that says WHICH instance is meant: ``near`` another object
    ("the lamp by the window", "next to the sink"), ``in`` a region ("the plant in the kitchen",
    "the door of the bedroom"), or, for a region or for an object through its region, ``with`` an
    object inside it ("the bedroom with the purple bed"). ``region`` is True when ``head`` names a
    region (then ``head`` is its compound name, e.g. "living room")."""

    relation: QualifierRelation
    phrase: CharSpan  # e.g. "the window"
    head: str = Field(min_length=1)  # e.g. "window", "living room"
    attributes: tuple[str, ...] = ()  # e.g. ("purple",)
    region: bool = False


class ObjectConstraint(_Frozen):
    """An open-vocabulary object and the spatial relation the agent must reach to it."""

    kind: Literal["object"] = "object"
    phrase: CharSpan  # the whole noun phrase, e.g. "the round wooden table"
    head: str = Field(min_length=1)  # the head noun, e.g. "table"
    attributes: tuple[str, ...] = ()  # modifiers of the head, e.g. ("round", "wooden")
    relation: ObjectRelation
    qualifiers: tuple[Qualifier, ...] = ()  # which instance: "by the window", "in the kitchen"


class LocationConstraint(_Frozen):
    """A semantic region and the region event asked for (Appendix, location constraints)."""

    kind: Literal["location"] = "location"
    phrase: CharSpan  # e.g. "the hallway"
    region: str = Field(min_length=1)  # head of the region phrase, e.g. "hallway"
    mode: LocationMode
    qualifiers: tuple[Qualifier, ...] = ()  # which instance: "with the purple bed"


class TurnConstraint(_Frozen):
    """An explicit change of heading, evaluated from orientation only (Appendix, turn constraints)."""

    kind: Literal["turn"] = "turn"
    trigger: CharSpan  # the words asking for the turn, e.g. "turn slightly left"
    direction: TurnDirection
    min_deg: float
    max_deg: float
    either_sign: bool = False  # turn around: the sign of the heading change is free

    @model_validator(mode="after")
    def _interval(self) -> Self:
        if not self.min_deg <= self.max_deg:
            raise ValueError("turn interval must have min_deg <= max_deg")
        return self

    def satisfied_by(self, delta_psi_deg: float) -> bool:
        """Whether an accumulated heading change (degrees, + = left) meets this turn."""
        value = abs(delta_psi_deg) if self.either_sign else delta_psi_deg
        return self.min_deg <= value <= self.max_deg


class MotionConstraint(_Frozen):
    """A displacement relative to the heading at the start of the sub-instruction (eq. motion_angle_app)."""

    kind: Literal["motion"] = "motion"
    trigger: CharSpan  # e.g. "continue forward"
    direction: MotionDirection


Constraint = Annotated[
    ObjectConstraint | LocationConstraint | TurnConstraint | MotionConstraint, Field(discriminator="kind")
]


def locates_turn(
    text: str, text_start: int, turn: TurnConstraint, c: ObjectConstraint | LocationConstraint
) -> bool:
    """Whether ``c`` says where ``turn`` happens ("turn left *at* the door"): only "at" stands
    between the turn's trigger and the landmark. ``text`` starts at offset ``text_start`` of the
    instruction the spans index."""
    if turn.trigger.end > c.phrase.start:
        return False
    return text[turn.trigger.end - text_start : c.phrase.start - text_start].strip().lower() == "at"


#: words between a turn and its landmark that make the landmark where the turn leads
#: ("turn left into the bedroom", "make a right through the doorway")
_INTO_WORDS = frozenset({"into", "through", "onto", "to", "towards", "toward", "in to"})


def turn_leads_into(
    text: str, text_start: int, turn: TurnConstraint, c: ObjectConstraint | LocationConstraint
) -> bool:
    """Whether ``turn`` leads into the landmark ``c`` ("turn left into the bedroom"): only "into",
    "through", "onto" or "to(wards)" stand between the turn's trigger and the landmark. The turn then
    happens where the landmark is entered, not where the agent stands: it says on which side the
    landmark lies."""
    if turn.trigger.end > c.phrase.start:
        return False
    between = text[turn.trigger.end - text_start : c.phrase.start - text_start].strip().lower()
    return between in _INTO_WORDS


class SubInstruction(_Frozen):
    """One step of the instruction with its span and its completion constraints (eq. subinstruction_done)."""

    text: str = Field(min_length=1)
    start: int = Field(ge=0)
    end: int = Field(gt=0)
    constraints: tuple[Constraint, ...] = ()
    landmarks: tuple[CharSpan, ...] = ()

    def spans(self) -> list[CharSpan]:
        out = list(self.landmarks)
        for c in self.constraints:
            if isinstance(c, ObjectConstraint | LocationConstraint):
                out.append(c.phrase)
                out.extend(q.phrase for q in c.qualifiers)
            else:
                out.append(c.trigger)
        return out


class ParsedInstruction(_Frozen):
    """The ordered sub-instructions of one instruction, its landmarks and its final destination."""

    schema_version: Literal[1] = PARSED_SCHEMA_VERSION
    instruction: str
    sub_instructions: tuple[SubInstruction, ...] = Field(min_length=1)
    landmarks: tuple[CharSpan, ...] = ()
    destination: CharSpan | None = None
    parser: str = Field(min_length=1)  # which parser produced it, e.g. "rules/1"

    @model_validator(mode="after")
    def _spans_index_the_instruction(self) -> Self:
        text = self.instruction
        last_end = 0
        for sub in self.sub_instructions:
            _check_span(text, sub.text, sub.start, sub.end)
            if sub.start < last_end:
                raise ValueError("sub-instructions overlap or are out of order")
            last_end = sub.end
            for span in sub.spans():
                _check_span(text, span.text, span.start, span.end)
                if not (sub.start <= span.start and span.end <= sub.end):
                    raise ValueError(f"phrase {span.text!r} lies outside its sub-instruction")
        for span in self.landmarks:
            _check_span(text, span.text, span.start, span.end)
        if self.destination is not None:
            _check_span(text, self.destination.text, self.destination.start, self.destination.end)
        return self


def _check_span(text: str, phrase: str, start: int, end: int) -> None:
    if end > len(text) or text[start:end] != phrase:
        raise ValueError(f"span [{start}, {end}) is not {phrase!r} in the instruction")
