"""The default, deterministic and offline parser: spaCy tags plus navigation rules.

Segmentation (paper §Semantics-Guided Sub-instruction Decomposition): candidate boundaries are
sentence ends; sequential connectives (and, then, but, so) and commas that introduce a new
navigation verb; and a navigation verb in imperative position after a phrase (text without
punctuation). A comma closing a leading subordinate clause ("When the hall ends, turn right") is no
boundary. A clause that only changes heading ("turn left") or only stops is then merged with the
clause that follows it in the same sentence, since it does not move the agent to a new place.

Constraints per sub-instruction: turns (with the heading interval of ``InstructionConfig``),
relative motions (backward becomes turn around + forward), and one object or location constraint
per landmark noun phrase with the relation / region mode asked by its verb or preposition.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from graph.config import InstructionConfig
from graph.instructions import lexicon as lx
from graph.instructions.lexicon import word_set as _words
from graph.instructions.nlp import COMPOUND_HEADS, Tok, tokenize
from graph.instructions.schema import (
    CharSpan,
    Constraint,
    EmptyInstructionError,
    InstructionError,
    LocationConstraint,
    MotionConstraint,
    ObjectConstraint,
    ParsedInstruction,
    Qualifier,
    SubInstruction,
    TurnConstraint,
    locates_turn,
)

RULES_VERSION = "rules/1"

#: adverbs skipped between a connective and its verb ("and then immediately turn")
_SKIP_AFTER_CONNECTIVE = _words("then and , also immediately just finally now again next quickly")
#: words before an imperative verb that show it is not a new clause ("you will walk", "to walk")
_NOT_CLAUSE_BEFORE = _words(
    "to will you i we can not 'll should must might would could please and then or but so ' s"
)
_NP_POS = frozenset({"DET", "ADJ", "NUM", "NOUN", "PROPN"})
_NP_TAIL_POS = frozenset({"NOUN", "PROPN"})
_QUANTITY = _words("one two three four five six seven eight nine ten few couple several")
_MEASURES = _words("feet foot meters metres inches yards degrees")
_ATTACH_PREPS = _words("on of with in by near next to and under beside above below")
_TRAILING_DIRECTIONS = _words("ahead")
_PRE_NP_ADVERBS = _words("just directly right immediately straight slightly")
_STATIC_PREPS = _words("at in on by near beside behind between under above inside with")
_POSE_VERBS = _words("standing facing looking taking starting leading")
#: how far back (tokens) the rules look for a verb of the same step
_WINDOW = 40
_LEADING_ADVERBS = _words("just right immediately now")
_TO_OR_DIRECTION = lx.DIRECTIONS | {"to"}
_LOCATIVE_PREPS = _words("behind between beside near under above")
_LANDMARK_PREPS = _STATIC_PREPS | _words("onto towards toward from outside")
#: prepositions whose complement says which instance a landmark is, and how
_QUALIFIER_PREPS: dict[str, str] = {
    **dict.fromkeys(("by", "near", "next", "beside", "under", "above", "below", "on"), "near"),
    **dict.fromkeys(("in", "inside"), "in"),
    "with": "with",
    "of": "in",  # "the door of the bedroom" (only with a region: see _qualifiers)
}


# --------------------------------------------------------------------------- segmentation


def _is_imperative_verb(tok: Tok) -> bool:
    if tok.norm not in lx.CLAUSE_VERBS:
        return False
    if tok.norm in COMPOUND_HEADS and tok.tag == "NN":
        return False  # "the tv stand in the living room" (graph.instructions.nlp)
    # a tagger that reads "turn" or "walk" as a noun after "the"/"a" is right there
    return tok.pos not in {"DET", "ADP"} and tok.tag not in {"NNS"}


def _verb_after(toks: Sequence[Tok], i: int, stop: int) -> bool:
    j = i + 1
    while j < stop and toks[j].norm in _SKIP_AFTER_CONNECTIVE:
        j += 1
    return j < stop and _is_imperative_verb(toks[j]) and toks[j - 1].norm != "to"


def _sentences(toks: Sequence[Tok]) -> list[tuple[int, int]]:
    out: list[tuple[int, int]] = []
    start = 0
    for i, t in enumerate(toks):
        ends = t.text in lx.SENTENCE_END or (t.text == "," and _comma_is_sentence_like(toks, i))
        if ends and any(x.is_word for x in toks[start : i + 1]):
            out.append((start, i + 1))
            start = i + 1
    if start < len(toks):
        if any(x.is_word for x in toks[start:]) or not out:
            out.append((start, len(toks)))
        else:
            out[-1] = (out[-1][0], len(toks))
    return out


def _comma_is_sentence_like(toks: Sequence[Tok], i: int) -> bool:
    # a comma followed by an upper-case imperative behaves like a full stop ("..., Walk straight")
    return i + 1 < len(toks) and toks[i + 1].text[:1].isupper() and _is_imperative_verb(toks[i + 1])


def _clause_starts(toks: Sequence[Tok], lo: int, hi: int) -> list[int]:
    starts = [lo]
    first = lo
    while first < hi - 1 and toks[first].norm in _LEADING_ADVERBS:
        first += 1
    # a leading subordinate clause or place phrase ("When the hall ends,", "In the hallway")
    # belongs to the step that follows it
    pending_subordinate = toks[first].norm in lx.SUBORDINATORS
    for i in range(lo + 1, hi):
        t, prev = toks[i], toks[i - 1]
        if t.norm in lx.CONNECTIVES and prev.norm not in lx.CONNECTIVES:
            if pending_subordinate and t.norm == "then":
                pending_subordinate = False  # "If you see the table then turn right"
            elif _verb_after(toks, i, hi) and _seen_word(toks, lo, i):
                starts.append(i)
                pending_subordinate = False
            continue
        if not _is_imperative_verb(t) or prev.norm in lx.CONNECTIVES:
            continue
        if prev.text == ",":
            if pending_subordinate:
                pending_subordinate = False
            elif _seen_word(toks, lo, i):
                starts.append(i)
        elif (
            prev.is_word
            and prev.norm not in _NOT_CLAUSE_BEFORE
            and prev.pos in {"NOUN", "PROPN", "ADJ", "ADV", "NUM"}
        ):
            if pending_subordinate:
                pending_subordinate = False
            elif _seen_word(toks, lo, i) and (t.tag == "VB" or _takes_complement(toks, i, hi)):
                starts.append(i)
    return starts


def _takes_complement(toks: Sequence[Tok], i: int, hi: int) -> bool:
    """A navigation verb the tagger read as a noun, followed by what verbs take ("sofa turn left")."""
    nxt = toks[i + 1] if i + 1 < hi else None
    if nxt is None:
        return False
    return nxt.norm in {"left", "right", "around"} or (toks[i].norm in lx.STOP_VERBS and nxt.pos == "ADP")


def _seen_word(toks: Sequence[Tok], lo: int, i: int) -> bool:
    """Whether the clause before token ``i`` holds a verb or a content word (is not empty).

    Looks at most ``_WINDOW`` tokens back, which keeps parsing linear in the instruction length.
    """
    return any(t.is_word and t.norm not in lx.CONNECTIVES for t in toks[max(lo, i - _WINDOW) : i])


def _is_turn_only(toks: Sequence[Tok]) -> bool:
    """A clause too small to be its own step: two words ("turn left", "walk forward", "stop there"),
    or a plain turn with one degree adverb ("turn slightly left")."""
    words = [t for t in toks if t.is_word and t.norm not in lx.CONNECTIVES]
    if len(words) <= 2:
        return True
    if len(words) == 3 and words[0].norm in lx.TURN_VERBS:
        degree = lx.SLIGHT_WORDS | lx.SHARP_WORDS | {"around", "immediately"}
        return any(w.norm in degree for w in words) and any(w.norm in lx.DIRECTIONS for w in words)
    return False


def segment(toks: Sequence[Tok]) -> list[tuple[int, int]]:
    """Token ranges ``[lo, hi)`` of the sub-instructions."""
    out: list[tuple[int, int]] = []
    for lo, hi in _sentences(toks):
        starts = [*_clause_starts(toks, lo, hi), hi]
        clauses = [(a, b) for a, b in itertools.pairwise(starts) if a < b]
        merged: list[tuple[int, int]] = []
        carry: int | None = None
        for k, (a, b) in enumerate(clauses):
            a = carry if carry is not None else a
            carry = None
            if k + 1 < len(clauses) and _is_turn_only(toks[a:b]):
                carry = a
                continue
            merged.append((a, b))
        out.extend(merged)
    return out


# --------------------------------------------------------------------------- phrases


@dataclass(frozen=True)
class NounPhrase:
    lo: int  # first token of the landmark phrase (a leading preposition when it belongs to it)
    core_lo: int  # first token of the noun phrase itself (its determiner if any)
    hi: int  # one past the head
    head: int  # token index of the head noun (of the complement for "the end of the hallway")
    ext_hi: int  # one past the attached complements ("on the left", "of the room")
    #: first token of the run whose modifiers describe the head: the complement's own run when the
    #: head moved there ("in front of the dark brown wardrobe": "the dark brown wardrobe")
    attr_lo: int = -1
    #: attached complements as (preposition token, run start, run end): "by the window"
    attachments: tuple[tuple[int, int, int], ...] = ()


def _np_core(toks: Sequence[Tok], lo: int, hi: int) -> list[tuple[int, int]]:
    """Maximal determiner-adjective-noun runs ending in a noun, within [lo, hi)."""
    runs: list[tuple[int, int]] = []
    i = lo
    while i < hi:
        if not _np_token(toks, i, lo, hi):
            i += 1
            continue
        j = i + 1
        while j < hi and _np_token(toks, j, lo, hi) and not (toks[j].pos == "DET" and j > i):
            j += 1
        end = j
        while end > i and not _np_tail(toks[end - 1], toks[end] if end < hi else None):
            end -= 1
        if end > i:
            runs.append((i, end))
        i = j
    return runs


def _np_tail(t: Tok, nxt: Tok | None = None) -> bool:
    if t.norm in {"left", "right"}:
        return nxt is not None and nxt.norm == "of"
    return (t.pos in _NP_TAIL_POS or t.norm in lx.REGION_NOUNS) and t.norm not in lx.NOT_NOUNS


#: two-word openers after which a sentence's verb follows ("After that wait by the sofa")
_OPENER_PAIRS = frozenset({("after", "that"), ("after", "this"), ("from", "there"), ("from", "here")})


def _clause_initial(toks: Sequence[Tok], i: int, lo: int) -> bool:
    if i == lo or toks[i - 1].norm in lx.CONNECTIVES or not toks[i - 1].is_word:
        return True
    return i - 2 >= lo and (toks[i - 2].norm, toks[i - 1].norm) in _OPENER_PAIRS


def _np_token(toks: Sequence[Tok], i: int, lo: int, hi: int) -> bool:
    t = toks[i]
    if t.norm in lx.NOT_NOUNS:
        return False
    if t.norm in lx.VERB_FORMS and (t.tag in {"VB", "VBP"} or _clause_initial(toks, i, lo)):
        return False  # "Exit the room", "Walk past": the verb read as a noun at the clause start
    if t.norm in {"left", "right"}:
        # "the left side" (adjective); "the left of the table" (relational); "the left" alone is a direction
        nxt = toks[i + 1] if i + 1 < hi else None
        return nxt is not None and (
            nxt.norm == "of"
            or (nxt.pos in _NP_TAIL_POS and nxt.norm not in lx.NON_LANDMARK_HEADS)
            or (nxt.norm == "side" and i + 2 < hi and toks[i + 2].norm == "of")  # "the left side of the bed"
        )
    if t.text in {"-", "'"} or t.tag == "POS" or (t.norm == "s" and i > lo and toks[i - 1].text == "'"):
        return lo < i < hi - 1
    if t.pos in _NP_POS or t.norm in lx.REGION_NOUNS:
        return True
    # participles used as modifiers: "the closed door", "sliding glass doors"
    return (
        t.tag in {"VBN", "VBG"} and i + 1 < hi and toks[i + 1].pos in _NP_POS and t.norm not in lx.VERB_FORMS
    )


#: heads of a distance walked ("take two steps", "walk a few paces"): a measure, not stairs
_STEP_MEASURES = _words("step steps pace paces stride strides")
_MEASURE_VERBS = _words("take walk move go step walking taking moving")


def _walked_distance(toks: Sequence[Tok], a: int, b: int, lo: int) -> bool:
    """Distances walked ("take two steps", "walk a few steps"): quantity words and a step noun after a motion
    verb are how far to go. "go up two steps" (stairs) keeps its preposition and stays a landmark."""
    if toks[b - 1].norm not in _STEP_MEASURES or a - 1 < lo or toks[a - 1].norm not in _MEASURE_VERBS:
        return False
    return all(t.norm in _QUANTITY | {"a", "an", "of", "more", "another"} for t in toks[a : b - 1])


def noun_phrases(toks: Sequence[Tok], lo: int, hi: int) -> list[NounPhrase]:
    """Landmark noun phrases of the token range, with their attached complements."""
    cores: list[tuple[int, int]] = []
    for a, b in _np_core(toks, lo, hi):
        head = toks[b - 1].norm
        side_of = head in {"left", "right"} and b < hi and toks[b].norm == "of"
        if head in lx.ARTICLES or (
            head in lx.NON_LANDMARK_HEADS and head not in lx.RELATIONAL_HEADS and not side_of
        ):
            continue
        if b - a >= 1 and toks[a].norm in _QUANTITY and head in _MEASURES:
            continue
        if _walked_distance(toks, a, b, lo):
            continue
        if toks[b - 1].norm in {"left", "right"} and not (b < hi and toks[b].norm == "of"):
            continue
        cores.append((a, b))
    nps = [_with_preposition(toks, np, lo) for np in _attach(toks, cores, hi)]
    # a phrase before any verb of its step ("At the top of the stairs, turn left") is scenery
    # far more often than the landmark the step is about; "With the sofa on your left" is kept
    # so is one that only describes the agent's pose ("standing", "facing", "looking at")
    cue = goal_cue(toks, lo, hi)
    return [
        np
        for np in nps
        if (_verb_before(toks, lo, np.lo) or toks[np.lo].norm == "with" or (cue is not None and np.lo >= cue))
        and not _after_pose_verb(toks, lo, np.lo)
    ]


#: nouns that open a goal statement ("Your goal is next to the bed", "The destination is the sofa")
_GOAL_NOUNS = frozenset({"goal", "destination", "target", "endpoint"})


def goal_cue(toks: Sequence[Tok], lo: int, hi: int) -> int | None:
    """One past the cue of a goal statement in [lo, hi): "goal/destination is", "you are done/finished
    when", "you will end (up)"; ``None`` when the step states no goal. A goal statement has no
    motion verb, yet its landmarks are where the agent must stop."""
    for k in range(lo, min(hi - 1, lo + _WINDOW)):
        w, nxt = toks[k].norm, toks[k + 1].norm
        if w in _GOAL_NOUNS and nxt in {"is", "will", "being", "lies"}:
            return k + 2
        if w in {"done", "finished", "complete"} and nxt in {"when", "once", "if", "at", "by", "near", "in"}:
            return k + 1
    return None


def _after_pose_verb(toks: Sequence[Tok], lo: int, i: int) -> bool:
    start = max(lo, i - _WINDOW) - 1
    v = next((k for k in range(i - 1, start, -1) if toks[k].pos in {"VERB", "AUX"}), None)
    return v is not None and toks[v].norm in _POSE_VERBS


def _verb_before(toks: Sequence[Tok], lo: int, i: int) -> bool:
    return any(t.norm in lx.VERB_FORMS for t in toks[max(lo, i - _WINDOW) : i])


def _attach(toks: Sequence[Tok], cores: list[tuple[int, int]], hi: int) -> list[NounPhrase]:
    """Merge "NP of/on/with/to/and NP" chains and "on the left" / "ahead" into one landmark phrase."""
    out: list[NounPhrase] = []
    k = 0
    while k < len(cores):
        a, b = cores[k]
        ext, head, attr_lo = b, b - 1, a
        attachments: list[tuple[int, int, int]] = []
        k += 1
        while ext < hi:
            j = ext
            if toks[j].norm in _TRAILING_DIRECTIONS:
                ext = j + 1
                continue
            if toks[j].norm == "straight" and j + 1 < hi and toks[j + 1].norm == "ahead":
                ext = j + 2
                continue
            if toks[j].norm in {"that", "which"} or (
                toks[j].norm == "you" and j + 1 < hi and toks[j + 1].norm == "see"
            ):
                ext = _relative_clause_end(toks, j, hi)
                inner = [c for c in cores[k:] if c[0] < ext]
                attachments.extend(_relative_clause_qualifiers(toks, j, inner))
                while k < len(cores) and cores[k][0] < ext:
                    k += 1
                continue
            outside_end = _outside_complement(toks, j, hi)
            if outside_end is not None:
                ext = outside_end
                continue
            pronoun_end = _pronoun_complement(toks, j, hi)
            if pronoun_end is not None:
                ext = pronoun_end
                continue
            from_next = toks[j].norm == "from" and k < len(cores) and cores[k][0] == j + 1
            if (
                from_next
                and toks[head].norm in _STAIR_PARTS
                and toks[cores[k][1] - 1].norm in {"top", "bottom"}
            ):
                ext = cores[k][1]  # "the second step from the top": which step, counted from where
                k += 1
                continue
            if toks[j].norm not in _ATTACH_PREPS | {"facing"}:
                break
            jj = j + 1
            if toks[j].norm == "next" and jj < hi and toks[jj].norm == "to":
                jj += 1
            direction = _direction_np(toks, jj, hi)
            if direction is not None and toks[j].norm in {"on", "to"}:
                ext = direction
                continue
            if toks[j].norm == "to" and toks[head].norm not in _PASSAGES:
                break  # "down the hall to the kitchen": where the walk goes, a landmark of its own
            if k < len(cores) and cores[k][0] == jj:
                if toks[head].norm in lx.RELATIONAL_HEADS | {"left", "right"} and toks[j].norm == "of":
                    head, attr_lo = cores[k][1] - 1, cores[k][0]
                else:
                    attachments.append((j, cores[k][0], cores[k][1]))
                ext = cores[k][1]
                k += 1
                continue
            break
        if toks[head].norm in lx.RELATIONAL_HEADS | {"left", "right"}:
            continue  # "the end", "the middle" without a complement
        out.append(NounPhrase(a, a, b, head, ext, attr_lo, tuple(attachments)))
    return out


_LEADING_WORDS = _words("leading going opening")
_STAIR_PARTS = _words("step steps stair stairs")


def _outside_complement(toks: Sequence[Tok], j: int, hi: int) -> int | None:
    """One past "outside" that belongs to the landmark before it, starting at j, or None: "the doors
    leading outside", "the doorway to the outside", "the round table outside." (at the end of the
    clause). Human annotators (LAR2R) mark it as part of the landmark; "go outside" (a verb's
    adverb) is no landmark."""
    k = j
    if toks[k].norm in _LEADING_WORDS:
        k += 1
    if k < hi and toks[k].norm == "to":
        k += 1
        if k < hi and toks[k].norm == "the":
            k += 1
    if k >= hi or toks[k].norm != "outside":
        return None
    if k == j and k + 1 < hi and toks[k + 1].is_word:
        return None  # "the doors outside to the patio": where the walk goes next
    return k + 1


#: pronouns that end a landmark's locative complement ("the table behind you", "the wall with holes in it")
_OBJECT_PRONOUNS = _words("you it them")
_PRONOUN_PREPS = _words("behind in on of near beside above below under")


def _pronoun_complement(toks: Sequence[Tok], j: int, hi: int) -> int | None:
    """One past "behind you" / "in front of you" / "in it" starting at j, or None.

    The complement locates the landmark relative to the agent or to the landmark itself, and
    human annotators (LAR2R) mark it as part of the landmark."""
    k = j
    if toks[k].norm == "in" and k + 2 < hi and toks[k + 1].norm == "front" and toks[k + 2].norm == "of":
        k += 2
    elif toks[k].norm == "front" and k + 1 < hi and toks[k + 1].norm == "of":
        k += 1  # the "in front" already attached to the phrase
    if toks[k].norm not in _PRONOUN_PREPS:
        return None
    if toks[k].norm == "of" and k == j:
        return None  # "the top of it" is not a place
    if k + 1 < hi and toks[k + 1].norm in _OBJECT_PRONOUNS:
        return k + 2
    return None


def _relative_clause_qualifiers(
    toks: Sequence[Tok], j: int, inner: Sequence[tuple[int, int]]
) -> list[tuple[int, int, int]]:
    """Qualifying complements inside a relative clause ("the doorway that is next to the lamp")."""
    out = []
    for a, b in inner:
        p = a - 1
        if p > j and toks[p].norm == "to" and toks[p - 1].norm == "next":
            p -= 1
        if p > j and toks[p].norm in _QUALIFIER_PREPS:
            out.append((p, a, b))
    return out


def _relative_clause_end(toks: Sequence[Tok], j: int, hi: int) -> int:
    """One past a relative clause opened at j ("that leads to the kitchen"), ended by punctuation or
    by a connective before a navigation verb."""
    k = j + 1
    while k < hi and toks[k].is_word and not (toks[k].norm in lx.CONNECTIVES and _verb_after(toks, k, hi)):
        k += 1
    return k


def _with_preposition(toks: Sequence[Tok], np: NounPhrase, lo: int) -> NounPhrase:
    """Let the landmark start at its preposition where R2R's landmark annotation puts it there:
    after a stop or turn verb ("wait by the plants"), for multi-word prepositions ("in front of")
    and when the verb already has its complement ("walk through the door towards a chair")."""
    j = np.core_lo - 1
    while j >= lo and toks[j].norm in _PRE_NP_ADVERBS:
        j -= 1
    if j < lo:
        return np
    w, multi = toks[j].norm, False
    if w == "of" and j - 2 >= lo and toks[j - 1].norm == "front" and toks[j - 2].norm == "in":
        j, multi = j - 2, True
    elif w == "to" and j - 1 >= lo and toks[j - 1].norm in {"next", "close"}:
        j, multi = j - 1, True
    elif w == "of" and j - 1 >= lo and toks[j - 1].norm == "outside":
        j, w = j - 1, "outside"  # "stop outside of the office" reads as "outside the office"
    elif w == "from" and j - 1 >= lo and toks[j - 1].norm == "away":
        multi = True  # "walk away from the closet": LAR2R marks "from the closet", "away" is the motion
    relational_side = toks[np.core_lo + (toks[np.core_lo].pos == "DET")].norm in {"left", "right"}
    if relational_side and w in {"on", "at", "of"}:
        return dataclasses.replace(np, lo=j)
    if j == lo and w == "with":
        return dataclasses.replace(np, lo=j)  # "With the sofa on your left, ..."
    if w not in _LANDMARK_PREPS and not multi:
        return np
    verb_at = next(
        (v for v in range(j - 1, max(lo, j - _WINDOW) - 1, -1) if toks[v].norm in lx.VERB_FORMS), None
    )
    verb = lx.VERB_FORMS[toks[verb_at].norm] if verb_at is not None else None
    static = w in _STATIC_PREPS or multi
    complement_before = verb_at is not None and any(_np_tail(t) for t in toks[verb_at + 1 : j])
    if (
        multi
        or w in _LOCATIVE_PREPS
        or verb in lx.STOP_VERBS
        or (verb in lx.TURN_VERBS and static)
        or (complement_before and static)
    ):
        return dataclasses.replace(np, lo=j)
    return np


#: words between "the/your" and a side that say how far to that side
_SIDE_DEGREES = _words("immediate immediately slight far hard sharp")


def _direction_np(toks: Sequence[Tok], j: int, hi: int) -> int | None:
    """End of "the/your left|right" starting at j, or None."""
    if j < hi and toks[j].norm in {"the", "your", "my"}:
        j += 1
    if j < hi and toks[j].norm in _SIDE_DEGREES:
        j += 1  # "to your immediate left", "on the far right"
    if j < hi and toks[j].norm in {"left", "right"} and not (j + 1 < hi and toks[j + 1].norm == "of"):
        return j + 1
    return None


#: words between "before" and the phrase it bounds: "before you reach", "before getting to"
_BEFORE_FILLERS = _words("you i reach reaching get getting to pass passing hit hitting enter entering the")


def _short_of(toks: Sequence[Tok], lo: int, np: NounPhrase) -> bool:
    """Whether the phrase is where the agent stops or turns *before* arriving ("stop before the
    rug", "turn left before you reach the kitchen"): a bound it does not reach. Human annotators
    (LAR2R) mark what the agent reaches or passes as landmarks, and not these; the constraint keeps
    the phrase (the agent still needs it to know where to stop)."""
    j = np.lo - 1
    steps = 0
    while j >= lo and toks[j].norm in _BEFORE_FILLERS | _PRE_NP_ADVERBS and steps < 4:
        j, steps = j - 1, steps + 1
    return j >= lo and toks[j].norm == "before"


def _turn_setting(toks: Sequence[Tok], lo: int, np: NounPhrase) -> bool:
    """Whether the phrase is the region a turn happens in ("make a left in the hallway", "turn
    right in the foyer"): the agent is already there, so it is the turn's setting, not a landmark
    to reach, and human annotators (LAR2R) leave it unmarked. The location constraint stays."""
    p = np.core_lo - 1
    if p - 1 < lo or toks[p].norm not in {"in", "inside", "within"} or toks[p + 1].norm == "front":
        return False  # "turn right in front of the sign": the sign is reached
    q = p - 1
    while q > lo and toks[q].norm in {"again", "immediately", "slightly", "here", "there"}:
        q -= 1
    if toks[q].norm not in {"left", "right"}:
        return False
    return any(lx.VERB_FORMS.get(t.norm) in lx.TURN_VERBS for t in toks[max(lo, q - 3) : q])


def _marks_landmark(toks: Sequence[Tok], lo: int, np: NounPhrase) -> bool:
    """Whether a noun phrase of the step starting at ``lo`` is one of the instruction's landmark
    spans (every phrase still gives its constraint)."""
    return not _short_of(toks, lo, np) and not _turn_setting(toks, lo, np)


def _span(text: str, toks: Sequence[Tok], lo: int, hi: int) -> CharSpan:
    start, end = toks[lo].start, toks[hi - 1].end
    return CharSpan(text=text[start:end], start=start, end=end)


# --------------------------------------------------------------------------- constraints


def _turn_interval(cfg: InstructionConfig, direction: str, words: Sequence[str]) -> tuple[float, float]:
    if direction == "around":
        return cfg.turn_around_min_deg, cfg.turn_around_max_deg
    degrees = next((float(w) for w in words if w.isdigit()), None)
    if "ninety" in words:
        degrees = 90.0
    if degrees is not None:
        lo, hi = max(0.0, degrees - cfg.turn_numeric_tolerance_deg), degrees + cfg.turn_numeric_tolerance_deg
    elif any(w in lx.SLIGHT_WORDS for w in words):
        lo, hi = cfg.turn_slight_min_deg, cfg.turn_slight_max_deg
    elif any(w in lx.SHARP_WORDS for w in words):
        lo, hi = cfg.turn_sharp_min_deg, cfg.turn_sharp_max_deg
    else:
        lo, hi = cfg.turn_min_deg, cfg.turn_max_deg
    return (lo, hi) if direction == "left" else (-hi, -lo)


def _directions(text: str, toks: Sequence[Tok], lo: int, hi: int, cfg: InstructionConfig) -> list[Constraint]:
    out: list[Constraint] = []
    i = lo
    while i < hi:
        t = toks[i]
        verb = lx.VERB_FORMS.get(t.norm)
        if verb is None:
            i += 1
            continue
        j = i + 1
        while (
            j < hi
            and (toks[j].norm in lx.TURN_FILLERS or toks[j].norm.isdigit())
            and toks[j].norm not in _TO_OR_DIRECTION
        ):
            j += 1
        if j < hi and toks[j].norm == "to":
            j += 1
            while j < hi and toks[j].norm in {"the", "your"}:
                j += 1
        if j >= hi or toks[j].norm not in lx.DIRECTIONS:
            i += 1
            continue
        word = toks[j].norm
        words = [x.norm for x in toks[i : j + 1]]
        trigger = _span(text, toks, i, j + 1)
        if (
            verb in lx.TURN_VERBS
            and verb not in {"go", "head"}
            and word in {"left", "right", "around", "back"}
        ):
            direction = "around" if word in {"around", "back"} else word
            lo_deg, hi_deg = _turn_interval(cfg, direction, words)
            out.append(
                TurnConstraint(
                    trigger=trigger,
                    direction=direction,
                    min_deg=lo_deg,
                    max_deg=hi_deg,
                    either_sign=direction == "around",
                )
            )
        elif word in {"back", "backward", "backwards"}:
            # paper: backward motion is normalised into a turn around followed by forward motion
            lo_deg, hi_deg = _turn_interval(cfg, "around", words)
            out.append(
                TurnConstraint(
                    trigger=trigger, direction="around", min_deg=lo_deg, max_deg=hi_deg, either_sign=True
                )
            )
            out.append(MotionConstraint(trigger=trigger, direction="forward"))
        elif word in {"left", "right"}:
            out.append(MotionConstraint(trigger=trigger, direction=word))
        elif word in {"forward", "forwards", "straight", "ahead"}:
            out.append(MotionConstraint(trigger=trigger, direction="forward"))
        i = j + 1
    return out


def _governor(toks: Sequence[Tok], lo: int, np_lo: int) -> tuple[str, str] | None:
    """(relation, mode) asked by the preposition or verb in front of a noun phrase."""
    j = np_lo - 1
    while j >= lo and toks[j].pos in {"ADV", "PART"} and toks[j].norm not in lx.PREP_RELATIONS:
        j -= 1
    if j < lo:
        return None
    w = toks[j].norm
    prev = toks[j - 1].norm if j - 1 >= lo else ""
    if w == "of" and prev in {"out", "outside"}:
        return lx.PREP_RELATIONS["out"]
    if w == "of" and prev == "front":
        return ("stop_at", "inside")
    if w == "to" and prev in {"next", "close"}:
        return ("stop_at", "inside")
    if w == "from" and prev == "away":
        return lx.PREP_RELATIONS["away"]
    if w in lx.PREP_RELATIONS:
        return lx.PREP_RELATIONS[w]
    verb = lx.VERB_FORMS.get(w)
    if verb is not None and verb in lx.VERB_RELATIONS:
        return lx.VERB_RELATIONS[verb]
    return None


#: things one walks through rather than towards or away from
_PASSAGES = frozenset(
    {"door", "doors", "doorway", "doorways", "opening", "archway", "arch", "entrance", "exit", "gate"}
)


def _region_name(toks: Sequence[Tok], np: NounPhrase) -> str:
    """The region a location constraint names: the head with its compound modifiers ("living room",
    "laundry room", "master bedroom"), without determiners or attached complements. The head alone
    ("room") would ground to every room of a house."""
    k = np.head
    while k - 1 >= np.core_lo and toks[k - 1].is_word and toks[k - 1].pos not in {"DET", "ADP", "PRON"}:
        if toks[k - 1].norm in lx.ARTICLES:
            break
        k -= 1
    return " ".join(t.norm for t in toks[k : np.head + 1])


def _entity_constraints(
    text: str, toks: Sequence[Tok], lo: int, hi: int, nps: Iterable[NounPhrase]
) -> list[Constraint]:
    first_stop = next((k for k in range(lo, hi) if lx.VERB_FORMS.get(toks[k].norm) in lx.STOP_VERBS), None)
    if first_stop is None:
        first_stop = goal_cue(toks, lo, hi)
    stops = first_stop is not None
    out: list[Constraint] = []
    for np in nps:
        head_tok = toks[np.head]
        gov = _governor(toks, lo, np.core_lo)
        relation, mode = gov if gov is not None else ("approach", "enter")
        before_stop = first_stop is not None and first_stop <= np.core_lo
        if stops and before_stop and relation in {"approach", "pass"}:
            relation, mode = "stop_at", "inside"
        if relation == "move_away" and head_tok.norm in _PASSAGES:
            # "head out the door": one leaves a room through a door, not away from it
            relation = "pass"
        phrase = _span(text, toks, np.core_lo, np.ext_hi)
        quals = _qualifiers(text, toks, np)
        if head_tok.norm in lx.REGION_NOUNS:
            region = _region_name(toks, np)
            out.append(LocationConstraint(phrase=phrase, region=region, mode=mode, qualifiers=quals))
        else:
            attr_lo = np.attr_lo if np.attr_lo >= 0 else np.core_lo
            attrs = _modifiers(toks, attr_lo, np.head)
            out.append(
                ObjectConstraint(
                    phrase=phrase, head=head_tok.norm, attributes=attrs, relation=relation, qualifiers=quals
                )
            )
    return _merge_approach_then_leave(out)


def _modifiers(toks: Sequence[Tok], lo: int, head: int) -> tuple[str, ...]:
    """The words of a run before its head, without articles and punctuation: its attributes."""
    return tuple(t.norm for t in toks[lo:head] if t.is_word and t.norm not in lx.ARTICLES)


def _qualifiers(text: str, toks: Sequence[Tok], np: NounPhrase) -> tuple[Qualifier, ...]:
    """The attached complements that say which instance the landmark is ("the plant in the
    kitchen", "the lamp by the window", "the bedroom with the purple bed"). Parts of a place
    ("in the corner", "on the floor") and directions say where, not which: they are left out."""
    out: list[Qualifier] = []
    for p, a, b in np.attachments:
        relation = _QUALIFIER_PREPS.get(toks[p].norm)
        head = b - 1
        if relation is None or toks[head].norm in lx.PLACE_PARTS | lx.NON_LANDMARK_HEADS:
            continue
        is_region = toks[head].norm in lx.REGION_NOUNS
        if toks[p].norm == "of" and not is_region:
            continue  # "the edge of the bed" is a part, not an instance choice
        if relation == "in" and not is_region:
            relation = "near"  # "the chair in front of the desk", "the lamp in the corner"
        name = _region_name(toks, NounPhrase(a, a, b, head, b)) if is_region else toks[head].norm
        attrs = () if is_region else _modifiers(toks, a, head)
        out.append(
            Qualifier(
                relation=relation,
                phrase=_span(text, toks, a, b),
                head=name,
                attributes=attrs,
                region=is_region,
            )
        )
    return tuple(out)


def _merge_approach_then_leave(cs: list[Constraint]) -> list[Constraint]:
    """An object first approached then left in one step becomes approach_then_move_away."""
    out: list[Constraint] = []
    for c in cs:
        if isinstance(c, ObjectConstraint) and c.relation == "move_away":
            k = next(
                (
                    k
                    for k, o in enumerate(out)
                    if isinstance(o, ObjectConstraint) and o.head == c.head and o.relation == "approach"
                ),
                None,
            )
            if k is not None:
                out[k] = out[k].model_copy(update={"relation": "approach_then_move_away"})
                continue
        out.append(c)
    return out


def _turns_at_landmarks(
    text: str, directions: list[Constraint], entities: list[Constraint]
) -> list[Constraint]:
    """Directions, then entities. A landmark that says where a turn happens ("turn left at the
    door", "make a right at the kitchen") is reached (approach / enter), not a place to stop: the
    turn follows it (``graph.constraints.execution_order`` puts it before the turn)."""
    out = list(directions)
    turns = [t for t in directions if isinstance(t, TurnConstraint)]
    for c in entities:
        at_turn = isinstance(c, ObjectConstraint | LocationConstraint) and any(
            locates_turn(text, 0, t, c) for t in turns
        )
        if at_turn and isinstance(c, ObjectConstraint):
            c = c.model_copy(update={"relation": "approach"})
        elif at_turn and isinstance(c, LocationConstraint):
            c = c.model_copy(update={"mode": "enter"})
        out.append(c)
    return out


# --------------------------------------------------------------------------- the parser


def _trim(toks: Sequence[Tok], lo: int, hi: int) -> tuple[int, int]:
    """Drop punctuation at the edges of a segment (words only at both ends)."""
    while lo < hi and not toks[lo].is_word:
        lo += 1
    while hi > lo and not toks[hi - 1].is_word:
        hi -= 1
    return lo, hi


class RuleParser:
    """Deterministic, offline decomposition with spaCy tags and navigation rules.

    Thread-safe and stateless apart from the process-wide cached spaCy pipeline.
    """

    name = RULES_VERSION

    def __init__(self, config: InstructionConfig | None = None, batch_size: int = 256) -> None:
        self.config = config or InstructionConfig()
        self.batch_size = batch_size

    def parse(self, instruction: str) -> ParsedInstruction:
        return self.parse_many([instruction])[0]

    def parse_many(self, instructions: Sequence[str]) -> list[ParsedInstruction]:
        """Parse many instructions in batches; raises EmptyInstructionError for a text without words."""
        for text in instructions:
            if not isinstance(text, str):
                raise TypeError(f"an instruction must be a str, not {type(text).__name__}")
            if not any(c.isalnum() for c in text):
                raise EmptyInstructionError("the instruction holds no word")
        if any(len(t) > self.config.max_instruction_chars for t in instructions):
            raise InstructionError(
                f"an instruction is longer than max_instruction_chars={self.config.max_instruction_chars}"
            )
        tokens = tokenize(instructions, batch_size=self.batch_size)
        return [self._parse_tokens(text, toks) for text, toks in zip(instructions, tokens, strict=True)]

    def boundaries(self, instruction: str, toks: Sequence[Tok]) -> list[tuple[int, int]]:
        return [r for r in (_trim(toks, a, b) for a, b in segment(toks)) if r[0] < r[1]]

    def _parse_tokens(self, text: str, toks: Sequence[Tok]) -> ParsedInstruction:
        ranges = self.boundaries(text, toks)
        if not ranges:  # words without any usable token run: one honest segment
            lo, hi = _trim(toks, 0, len(toks))
            ranges = [(lo, hi) if lo < hi else (0, len(toks))]
        subs: list[SubInstruction] = []
        all_landmarks: list[CharSpan] = []
        for lo, hi in ranges:
            nps = noun_phrases(toks, lo, hi)
            landmarks = [_span(text, toks, np.lo, np.ext_hi) for np in nps if _marks_landmark(toks, lo, np)]
            constraints = _turns_at_landmarks(
                text,
                _directions(text, toks, lo, hi, self.config),
                _entity_constraints(text, toks, lo, hi, nps),
            )
            span = _span(text, toks, lo, hi)
            subs.append(
                SubInstruction(
                    text=span.text,
                    start=span.start,
                    end=span.end,
                    constraints=tuple(constraints),
                    landmarks=tuple(landmarks),
                )
            )
            all_landmarks.extend(landmarks)
        return ParsedInstruction(
            instruction=text,
            sub_instructions=tuple(subs),
            landmarks=tuple(all_landmarks),
            destination=_destination(subs),
            parser=self.name,
        )


def _destination(subs: Sequence[SubInstruction]) -> CharSpan | None:
    """The phrase of the last sub-instruction the agent should end at (stop_at first, else the last one)."""
    for sub in reversed(subs):
        entities = [c for c in sub.constraints if isinstance(c, ObjectConstraint | LocationConstraint)]
        if not entities:
            continue
        stop = [
            c
            for c in entities
            if (isinstance(c, ObjectConstraint) and c.relation == "stop_at")
            or (isinstance(c, LocationConstraint) and c.mode == "inside")
        ]
        return (stop or entities)[-1].phrase
    return None
