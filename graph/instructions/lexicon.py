"""Word lists of the rule-based parser: navigation verbs, connectives, relations, regions, directions.

All entries are lower-case lemmas (or fixed inflections listed explicitly); the parser matches
tokens against them after lower-casing and a conservative one-edit typo correction.
"""

from __future__ import annotations


def word_set(text: str) -> frozenset[str]:
    """The set of whitespace-separated words of a string."""
    return frozenset(text.split())


#: verbs that start a navigation step, lemma -> the inflections seen in R2R (lemma included)
NAV_VERBS: dict[str, tuple[str, ...]] = {
    "walk": ("walk", "walks", "walked", "walking"),
    "go": ("go", "goes", "going", "went", "gone"),
    "head": ("head", "heads", "headed", "heading"),
    "move": ("move", "moves", "moved", "moving"),
    "turn": ("turn", "turns", "turned", "turning"),
    "take": ("take", "takes", "took", "taking"),
    "make": ("make", "makes", "made", "making"),
    "stop": ("stop", "stops", "stopped", "stopping"),
    "wait": ("wait", "waits", "waited", "waiting"),
    "stand": ("stand", "stands", "standing"),
    "stay": ("stay", "stays", "staying"),
    "continue": ("continue", "continues", "continued", "continuing"),
    "proceed": ("proceed", "proceeds", "proceeding"),
    "exit": ("exit", "exits", "exited", "exiting"),
    "leave": ("leave", "leaves", "leaving"),
    "enter": ("enter", "enters", "entered", "entering"),
    "pass": ("pass", "passes", "passed", "passing"),
    "cross": ("cross", "crosses", "crossed", "crossing"),
    "climb": ("climb", "climbs", "climbed", "climbing"),
    "descend": ("descend", "descends", "descending"),
    "ascend": ("ascend", "ascends", "ascending"),
    "follow": ("follow", "follows", "following"),
    "veer": ("veer", "veers", "veering"),
    "bear": ("bear",),
    "keep": ("keep", "keeps", "keeping"),
    "step": ("step", "steps", "stepping"),
    "travel": ("travel", "travels", "traveling", "travelling"),
    "approach": ("approach", "approaches", "approaching"),
    "reach": ("reach", "reaches", "reaching"),
    "face": ("face", "faces", "facing"),
    "pause": ("pause", "pauses"),
    "halt": ("halt",),
    "come": ("come", "comes", "coming"),
    "start": ("start", "starts", "starting"),
    "begin": ("begin", "begins", "beginning"),
    "curve": ("curve", "curves"),
    "navigate": ("navigate", "navigates"),
    "finish": ("finish", "finishes"),
    "remain": ("remain", "remains"),
    "circle": ("circle",),
    "jog": ("jog",),
    "run": ("run",),
    "hang": ("hang",),
    "round": ("round",),
    "use": ("use",),
    "pivot": ("pivot", "pivots"),
    "rotate": ("rotate", "rotates"),
    "swing": ("swing",),
    "hook": ("hook",),
    "get": ("get",),
    "end": ("end",),
    "stroll": ("stroll", "strolls", "strolling"),
    "wander": ("wander", "wanders", "wandering"),
    "cut": ("cut",),
}

#: inflection -> lemma
VERB_FORMS: dict[str, str] = {form: lemma for lemma, forms in NAV_VERBS.items() for form in forms}

#: imperative (base) forms that can open a clause without a connective
CLAUSE_VERBS: frozenset[str] = word_set(
    "walk go head move turn take make stop wait stand stay continue proceed exit leave enter "
    "pass cross climb descend ascend follow veer bear keep step travel approach face pause halt "
    "come start begin curve navigate jog pivot rotate stroll wander"
)

#: verbs whose clause is only a change of heading when followed by a direction
TURN_VERBS: frozenset[str] = word_set("turn take make veer bear go head hook swing pivot rotate")

#: verbs meaning "stop here" (the destination of a stop-at relation)
STOP_VERBS: frozenset[str] = word_set("stop wait stand stay pause halt remain finish end")

#: sequential connectives that may open a new sub-instruction
CONNECTIVES: frozenset[str] = word_set("and then but so")

#: words that open a subordinate clause whose following comma does not split
SUBORDINATORS: frozenset[str] = word_set(
    "when once after as if before upon while at from with in inside on near by past through"
)

#: tokens that end a sentence
SENTENCE_END: frozenset[str] = frozenset(".!?;")

DIRECTIONS: frozenset[str] = word_set(
    "left right around forward forwards straight ahead back backward backwards"
)

#: words that may sit between a turn verb and its direction ("turn slightly to your left")
TURN_FILLERS: frozenset[str] = word_set(
    "a an the slightly slight sharp sharply hard immediate immediately quick quickly full your "
    "to towards toward yourself 90 ninety degrees degree"
)

#: degree words that make a turn slight / sharp
SLIGHT_WORDS: frozenset[str] = word_set("slightly slight bit little half")
SHARP_WORDS: frozenset[str] = word_set("sharp sharply hard")

#: prepositions -> (object relation, location mode) they suggest for the following phrase
PREP_RELATIONS: dict[str, tuple[str, str]] = {
    "past": ("pass", "traverse"),
    "by": ("pass", "traverse"),
    "beyond": ("pass", "traverse"),
    "through": ("pass", "traverse"),
    "across": ("pass", "traverse"),
    "along": ("pass", "traverse"),
    "down": ("pass", "traverse"),
    "up": ("pass", "traverse"),
    "around": ("pass", "traverse"),
    "into": ("approach", "enter"),
    "in": ("stop_at", "inside"),
    "inside": ("stop_at", "inside"),
    "within": ("stop_at", "inside"),
    "to": ("approach", "enter"),
    "toward": ("approach", "enter"),
    "towards": ("approach", "enter"),
    "onto": ("approach", "enter"),
    "at": ("stop_at", "inside"),
    "near": ("stop_at", "inside"),
    "beside": ("stop_at", "inside"),
    "on": ("stop_at", "inside"),
    "under": ("stop_at", "inside"),
    "between": ("stop_at", "inside"),
    "behind": ("stop_at", "inside"),
    "before": ("stop_at", "inside"),
    "outside": ("stop_at", "exit"),
    "from": ("move_away", "exit"),
    "out": ("move_away", "exit"),
    "away": ("move_away", "exit"),
    "off": ("move_away", "exit"),
}

#: verbs whose direct object gets a fixed relation / mode
VERB_RELATIONS: dict[str, tuple[str, str]] = {
    "exit": ("move_away", "exit"),
    "leave": ("move_away", "exit"),
    "enter": ("approach", "enter"),
    "pass": ("pass", "traverse"),
    "cross": ("pass", "traverse"),
    "climb": ("pass", "traverse"),
    "descend": ("pass", "traverse"),
    "ascend": ("pass", "traverse"),
    "follow": ("pass", "traverse"),
    "approach": ("approach", "enter"),
    "reach": ("approach", "enter"),
    "face": ("approach", "visited"),
}

#: head nouns that name a region (a location constraint) rather than an object; a doorway, an
#: opening or an arch is a thing one passes through (an object a detector finds), not a room
REGION_NOUNS: frozenset[str] = word_set(
    "room bedroom bathroom kitchen hallway hall corridor hallways halls lounge office study "
    "closet area foyer lobby entryway entrance landing porch patio balcony garage basement "
    "attic laundry living dining stairway stairwell staircase stairs stair steps floor level "
    "deck yard garden courtyard den library gym nursery pantry washroom restroom "
    "spa sauna terrace veranda space corner alcove nook loft mezzanine passage passageway "
    "walkway aisle atrium hallway outside outdoors house building "
    "gallery theater theatre bar lounge studio workshop cellar suite wing section"
)

#: noun-phrase heads that are directions or vague places, never landmarks
NON_LANDMARK_HEADS: frozenset[str] = word_set(
    "left right way side front back middle center centre end top bottom direction turn feet "
    "spot place position veer "
    "foot degrees degree meters metres inches couple few bit lot one ones you it them there "
    "here other others time"
)

#: heads that stay landmarks only with an "of" complement ("the end of the hallway")
RELATIONAL_HEADS: frozenset[str] = word_set(
    "side front back middle center centre end top bottom edge foot base"
)

#: region nouns that name a part of a place, not a room: "in the corner" says where, not which
PLACE_PARTS: frozenset[str] = word_set(
    "floor level corner area space section side steps stairs stair stairway stairwell staircase "
    "landing aisle walkway passage passageway wing nook alcove outside outdoors"
)

#: articles and possessives dropped from the attributes of an object
ARTICLES: frozenset[str] = word_set("a an the this that these those your my its their his her our")

#: closed-class English words (never typo-corrected; the lemma index holds only open classes)
CLOSED_CLASS: frozenset[str] = word_set(
    "a an the this that these those your you my me mine its it their them they his him her hers "
    "our us we i he she which who whom whose what when where why how there here of in on at to "
    "into onto by near next from with without through toward towards past behind beside besides "
    "between under over above below around across along beyond inside outside within off out up "
    "down before after until till once for about against among upon via and or but nor so then "
    "than as if while whilst be is are was were am been being will would can could should shall "
    "may might must do does did done have has had not no yes all any each every some both "
    "either neither few many much more most less least other another such own same just only "
    "also very too again ever never now soon yet still even already almost quite rather enough "
    "thus hence whether though although unless since because else one ones something anything "
    "nothing everything someone anyone nobody everybody oneself yourself yourselves itself "
    "themselves dont don isnt aren ll ve re im youll youre theres thats lets"
)

#: words the tagger may read as nouns that never head a landmark
#: ("come to a stop by", "after that head to the left", "take a stroll", "move to the right")
NOT_NOUNS: frozenset[str] = word_set(
    "outside inside way head stop stroll curve move wander walk past away indoors"
)
