"""Measure instruction decomposition on real human annotations (FGR2R segments, LAR2R landmarks).

Boundaries
    FGR2R (Hong et al., 2020) splits each R2R instruction into sub-instructions, stored as a
    Python-literal string of lower-cased, lemmatised token lists (``new_instructions``). We align
    those tokens to the raw instruction's ``\\w+|[^\\w\\s]`` tokens (a global alignment that accepts
    equal words, lemma-like prefixes and one-edit typos) and take the raw token index where every
    sub-instruction after the first begins. A predicted sub-instruction begins at the first word
    token at or after its start character. A predicted boundary matches a gold one when their token
    indices differ by at most ``tolerance_tokens`` (one-to-one, in order); precision, recall and F1
    are micro-averaged over instructions, and the right-count share is the fraction of instructions
    whose predicted number of sub-instructions equals FGR2R's.

Landmarks
    LAR2R (Landmark-Action R2R) marks landmark spans as token indices under the same regex
    tokenisation of the raw instruction, per viewpoint of the path; the gold set of an instruction is
    the union of its spans. Scores count word tokens except articles (``ARTICLES``; punctuation is
    never counted): recall is the share of gold tokens covered by a predicted landmark span,
    precision the share of predicted tokens that are gold, both micro-averaged. This is the reading
    of "content words, ignoring articles" that reproduces the issue's noun-chunk baseline (about
    0.70 recall at 0.69 precision here). A stricter variant that also ignores every closed-class
    word (prepositions, pronouns, conjunctions, auxiliaries: ``FUNCTION_WORDS``) is reported beside
    it as ``landmarks_open_class``.
"""

from __future__ import annotations

import ast
import json
import re
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from graph.instructions import CharSpan
from graph.instructions.nlp import load_full_pipeline

TOKEN_RE = re.compile(r"\w+|[^\w\s]")


def _words(text: str) -> frozenset[str]:
    return frozenset(text.split())


#: tokens never counted by the landmark scores
ARTICLES: frozenset[str] = frozenset({"a", "an", "the"})

#: closed-class words ignored by the stricter landmark variant
FUNCTION_WORDS: frozenset[str] = _words(
    "a an the this that these those your you my its it their his her our which who what there "
    "here of in on at to into onto by near next from with without through toward towards past "
    "behind beside between under over above below around across along beyond inside outside "
    "within off out up down before after until till once for about against among upon via and "
    "or but nor so then than as if while when where be is are was were am been being will would "
    "can could should shall may might must do does did have has had"
)

#: how many token positions a predicted boundary may be off by and still count
DEFAULT_TOLERANCE_TOKENS = 1


class DataFormatError(ValueError):
    """An annotation file does not have the expected structure."""


@dataclass(frozen=True)
class Token:
    text: str
    start: int
    end: int


def regex_tokens(text: str) -> list[Token]:
    """The ``\\w+|[^\\w\\s]`` tokenisation LAR2R's indices refer to, with character offsets."""
    return [Token(m.group(0), m.start(), m.end()) for m in TOKEN_RE.finditer(text)]


# --------------------------------------------------------------------------- FGR2R


@dataclass(frozen=True)
class SegmentedInstruction:
    """One instruction with its human segmentation as raw-token start indices."""

    path_id: int
    instruction_index: int
    instruction: str
    gold_starts: tuple[int, ...]  # raw token index where sub-instruction k >= 1 begins
    n_segments: int


def _similar(raw: str, lemma: str) -> bool:
    if raw == lemma:
        return True
    if len(raw) >= 3 and len(lemma) >= 3 and raw[:3] == lemma[:3]:
        return True  # using/use, stairs/stair, entering/enter
    return {raw, lemma} in ({"an", "a"}, {"are", "be"}, {"is", "be"}, {"was", "be"}, {"were", "be"})


def align_tokens(raw: Sequence[str], lemmas: Sequence[str]) -> list[int | None]:
    """For each lemma, the index of the raw token it aligns to (None if unaligned).

    Global alignment maximising the number of similar pairs (unit gap cost 0), then ties broken
    toward the diagonal; O(len(raw) * len(lemmas)).
    """
    n, m = len(raw), len(lemmas)
    score = [[0] * (m + 1) for _ in range(n + 1)]
    for i in range(1, n + 1):
        row, prev = score[i], score[i - 1]
        ri = raw[i - 1]
        for j in range(1, m + 1):
            best = prev[j] if prev[j] > row[j - 1] else row[j - 1]
            if _similar(ri, lemmas[j - 1]) and prev[j - 1] + 1 > best:
                best = prev[j - 1] + 1
            row[j] = best
    out: list[int | None] = [None] * m
    i, j = n, m
    while i > 0 and j > 0:
        if _similar(raw[i - 1], lemmas[j - 1]) and score[i][j] == score[i - 1][j - 1] + 1:
            out[j - 1] = i - 1
            i, j = i - 1, j - 1
        elif score[i - 1][j] >= score[i][j - 1]:
            i -= 1
        else:
            j -= 1
    return out


def gold_segment_starts(instruction: str, segments: Sequence[Sequence[str]]) -> tuple[int, ...] | None:
    """Raw token indices where FGR2R's sub-instructions 1.. begin, or None if they do not align."""
    tokens = regex_tokens(instruction)
    raw = [t.text.lower() for t in tokens]
    flat = [w.lower() for seg in segments for w in seg]
    owner = [k for k, seg in enumerate(segments) for _ in seg]
    aligned = align_tokens(raw, flat)
    words = sum(1 for t in raw if t[0].isalnum() or t[0] == "_")
    if not flat or sum(a is not None for a in aligned) < 0.8 * max(len(flat), words):
        return None
    starts: list[int] = []
    for k in range(1, len(segments)):
        idx = [a for a, o in zip(aligned, owner, strict=True) if o == k and a is not None]
        if not idx:
            return None
        starts.append(idx[0])
    if starts != sorted(starts):
        return None
    return tuple(starts)


def _literal_segments(text: str) -> list[list[list[str]]]:
    # FGR2R stores Python literals; parse them with ast.literal_eval, never eval
    value = ast.literal_eval(text)
    if not isinstance(value, list) or not all(
        isinstance(seg, list) and all(isinstance(t, str) for t in seg) for inst in value for seg in inst
    ):
        raise DataFormatError("new_instructions is not a list of lists of token lists")
    return value


def load_fgr2r(path: Path) -> tuple[list[SegmentedInstruction], int]:
    """FGR2R records with aligned gold boundaries, and how many instructions failed to align."""
    data = json.loads(path.read_text(encoding="utf-8"))
    if not isinstance(data, list):
        raise DataFormatError(f"{path}: expected a list of FGR2R paths")
    out: list[SegmentedInstruction] = []
    skipped = 0
    for item in data:
        try:
            raws, segs_all, path_id = item["instructions"], item["new_instructions"], int(item["path_id"])
        except (KeyError, TypeError, ValueError) as exc:
            raise DataFormatError(f"{path}: record without instructions/new_instructions/path_id") from exc
        segs_list = _literal_segments(segs_all)
        skipped += max(0, len(raws) - len(segs_list))
        for idx, (raw, segs) in enumerate(zip(raws, segs_list, strict=False)):
            starts = gold_segment_starts(raw, segs)
            if starts is None:
                skipped += 1
                continue
            out.append(SegmentedInstruction(path_id, idx, raw, starts, len(segs)))
    return out, skipped


def in_half(path_id: int, half: str) -> bool:
    """Whether a path is in ``half``: "all", "even" (the tuning half of the rules) or "odd" (held out)."""
    if half == "all":
        return True
    if half not in {"even", "odd"}:
        raise ValueError(f"unknown half {half!r}")
    return (path_id % 2 == 0) == (half == "even")


def predicted_starts(instruction: str, segment_starts_char: Sequence[int]) -> tuple[int, ...]:
    """Raw token indices of predicted sub-instructions 1.. (first word token at/after each start)."""
    tokens = regex_tokens(instruction)
    out: list[int] = []
    for start in segment_starts_char[1:]:
        idx = next(
            (
                i
                for i, t in enumerate(tokens)
                if t.start >= start and (t.text[0].isalnum() or t.text[0] == "_")
            ),
            len(tokens),
        )
        out.append(idx)
    return tuple(out)


def match_boundaries(pred: Sequence[int], gold: Sequence[int], tolerance: int) -> int:
    """Number of one-to-one, order-preserving matches with |pred - gold| <= tolerance."""
    i = j = matched = 0
    while i < len(pred) and j < len(gold):
        if abs(pred[i] - gold[j]) <= tolerance:
            matched, i, j = matched + 1, i + 1, j + 1
        elif pred[i] < gold[j]:
            i += 1
        else:
            j += 1
    return matched


@dataclass
class BoundaryScore:
    predicted: int = 0
    gold: int = 0
    matched: int = 0
    instructions: int = 0
    right_count: int = 0

    def add(self, pred: Sequence[int], gold: Sequence[int], tolerance: int) -> None:
        self.predicted += len(pred)
        self.gold += len(gold)
        self.matched += match_boundaries(pred, gold, tolerance)
        self.instructions += 1
        self.right_count += int(len(pred) == len(gold))

    def as_dict(self) -> dict[str, float | int]:
        p = self.matched / self.predicted if self.predicted else 0.0
        r = self.matched / self.gold if self.gold else 0.0
        f1 = 2 * p * r / (p + r) if p + r else 0.0
        share = self.right_count / self.instructions if self.instructions else 0.0
        return {
            "precision": p,
            "recall": r,
            "f1": f1,
            "right_count_share": share,
            "instructions": self.instructions,
            "gold_boundaries": self.gold,
            "predicted_boundaries": self.predicted,
        }


# --------------------------------------------------------------------------- LAR2R


@dataclass(frozen=True)
class LandmarkInstruction:
    path_id: int
    instruction_index: int
    instruction: str
    gold_tokens: frozenset[int]  # regex-token indices inside a gold landmark span


def load_lar2r(path: Path, texts: dict[tuple[int, int], str]) -> list[LandmarkInstruction]:
    """LAR2R landmark token sets keyed to the raw instructions in ``texts`` ((path_id, index) -> text)."""
    data = json.loads(path.read_text(encoding="utf-8"))
    if not isinstance(data, dict):
        raise DataFormatError(f"{path}: expected an object keyed by path_id")
    out: list[LandmarkInstruction] = []
    for pid_text, views in data.items():
        if not isinstance(views, dict):
            raise DataFormatError(f"{path}: path {pid_text} is not an object")
        pid = int(pid_text)
        gold: dict[int, set[int]] = {}
        for view, per_instruction in views.items():
            if view == "id" or not isinstance(per_instruction, dict):
                continue
            for idx_text, ann in per_instruction.items():
                spans = ann.get("landmark", []) if isinstance(ann, dict) else []
                gold.setdefault(int(idx_text), set()).update(int(i) for i in spans)
        for idx in sorted(gold):
            if (pid, idx) in texts:
                out.append(LandmarkInstruction(pid, idx, texts[(pid, idx)], frozenset(gold[idx])))
    return out


def is_content(token: str, ignored: frozenset[str] = ARTICLES) -> bool:
    return (token[0].isalnum() or token[0] == "_") and token.lower() not in ignored


def covered_tokens(instruction: str, spans: Iterable[CharSpan]) -> set[int]:
    """Regex-token indices whose characters overlap any of the character spans."""
    tokens = regex_tokens(instruction)
    out: set[int] = set()
    for span in spans:
        out.update(i for i, t in enumerate(tokens) if t.start < span.end and t.end > span.start)
    return out


@dataclass
class LandmarkScore:
    ignored: frozenset[str] = ARTICLES
    predicted: int = 0
    gold: int = 0
    hit_gold: int = 0
    hit_pred: int = 0

    def add(self, instruction: str, pred_tokens: set[int], gold_tokens: Iterable[int]) -> None:
        tokens = regex_tokens(instruction)
        content = {i for i, t in enumerate(tokens) if is_content(t.text, self.ignored)}
        g = set(gold_tokens) & content
        p = pred_tokens & content
        self.gold += len(g)
        self.predicted += len(p)
        self.hit_gold += len(g & p)
        self.hit_pred += len(p & g)

    def as_dict(self) -> dict[str, float | int]:
        r = self.hit_gold / self.gold if self.gold else 0.0
        p = self.hit_pred / self.predicted if self.predicted else 0.0
        return {"recall": r, "precision": p, "gold_tokens": self.gold, "predicted_tokens": self.predicted}


# --------------------------------------------------------------------------- running a method


@dataclass(frozen=True)
class Prediction:
    """What a method proposes for one instruction: sub-instruction start characters and landmarks.

    ``None`` marks a part the method does not predict (a baseline of one kind only).
    """

    segment_starts: tuple[int, ...] | None
    landmarks: tuple[CharSpan, ...] | None = None


Method = Callable[[Sequence[str]], list[Prediction]]


@dataclass
class MethodReport:
    name: str
    boundaries: dict[str, float | int] = field(default_factory=dict)
    landmarks: dict[str, float | int] = field(default_factory=dict)
    landmarks_open_class: dict[str, float | int] = field(default_factory=dict)
    instructions_per_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "method": self.name,
            "boundaries": self.boundaries,
            "landmarks": self.landmarks,
            "landmarks_open_class": self.landmarks_open_class,
            "instructions_per_s": self.instructions_per_s,
        }


def evaluate_method(
    name: str,
    method: Method,
    segmented: Sequence[SegmentedInstruction],
    landmarked: Sequence[LandmarkInstruction],
    tolerance: int = DEFAULT_TOLERANCE_TOKENS,
) -> MethodReport:
    texts = sorted({s.instruction for s in segmented} | {x.instruction for x in landmarked})
    t0 = time.perf_counter()
    predictions = dict(zip(texts, method(texts), strict=True))
    rate = len(texts) / max(time.perf_counter() - t0, 1e-9)
    report = MethodReport(name, instructions_per_s=rate)
    bscore = BoundaryScore()
    for s in segmented:
        starts = predictions[s.instruction].segment_starts
        if starts is not None:
            bscore.add(predicted_starts(s.instruction, starts), s.gold_starts, tolerance)
    if bscore.instructions:
        report.boundaries = bscore.as_dict()
    lscore, strict = LandmarkScore(), LandmarkScore(FUNCTION_WORDS)
    for x in landmarked:
        spans = predictions[x.instruction].landmarks
        if spans is None:
            continue
        pred = covered_tokens(x.instruction, spans)
        lscore.add(x.instruction, pred, x.gold_tokens)
        strict.add(x.instruction, pred, x.gold_tokens)
    if lscore.gold or lscore.predicted:
        report.landmarks, report.landmarks_open_class = lscore.as_dict(), strict.as_dict()
    return report


# --------------------------------------------------------------------------- baselines

_SPLIT_WORDS = frozenset({"and", "then"})


def punctuation_baseline_starts(instruction: str) -> tuple[int, ...]:
    """Split at every punctuation mark and every "and"/"then" (empty pieces merged away)."""
    tokens = regex_tokens(instruction)
    starts = [0]
    for i, t in enumerate(tokens):
        if not (t.text[0].isalnum() or t.text[0] == "_"):
            if i + 1 < len(tokens):
                starts.append(tokens[i + 1].start)
        elif t.text.lower() in _SPLIT_WORDS:
            starts.append(t.start)
    out = [0]
    bounds = sorted(set(starts))
    ends = [*bounds[2:], len(instruction)]
    for s, nxt in zip(bounds[1:], ends, strict=False):
        before = [t.text.lower() for t in regex_tokens(instruction[out[-1] : s])]
        after = [t.text.lower() for t in regex_tokens(instruction[s:nxt])]
        if _has_word(before) and _has_word(after):
            out.append(s)
    return tuple(out)


def _has_word(tokens: Sequence[str]) -> bool:
    return any(w[0].isalnum() and w not in _SPLIT_WORDS for w in tokens)


def punctuation_baseline(texts: Sequence[str]) -> list[Prediction]:
    return [Prediction(punctuation_baseline_starts(t)) for t in texts]


def noun_chunk_baseline(texts: Sequence[str]) -> list[Prediction]:
    """spaCy's noun chunks (full pipeline with the dependency parser) as landmarks; one segment."""
    nlp = load_full_pipeline()
    out: list[Prediction] = []
    for text, doc in zip(texts, nlp.pipe(texts, batch_size=256), strict=True):
        spans = tuple(
            CharSpan(text=text[c.start_char : c.end_char], start=c.start_char, end=c.end_char)
            for c in doc.noun_chunks
        )
        out.append(Prediction(None, spans))
    return out


def count_errors(method: Method, segmented: Sequence[SegmentedInstruction]) -> dict[str, int]:
    """How the method's segment counts go wrong: too many, too few, or right but misplaced."""
    texts = [s.instruction for s in segmented]
    out = {"too_many": 0, "too_few": 0, "same_count_misplaced": 0}
    for s, p in zip(segmented, method(texts), strict=True):
        pred = predicted_starts(s.instruction, p.segment_starts or (0,))
        if len(pred) > len(s.gold_starts):
            out["too_many"] += 1
        elif len(pred) < len(s.gold_starts):
            out["too_few"] += 1
        elif match_boundaries(pred, s.gold_starts, DEFAULT_TOLERANCE_TOKENS) < len(pred):
            out["same_count_misplaced"] += 1
    return out
