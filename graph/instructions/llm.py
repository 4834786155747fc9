"""Instruction decomposition with any LangChain chat model, and the paper's hybrid mode.

``LLMParser`` asks a chat model (anything implementing langchain-core's ``BaseChatModel``) for the
sub-instructions and their constraints; ``HybridParser`` first lets the rule parser propose the
segments and asks the model only to normalise them and to extract the entities (paper §Semantics-
Guided Sub-instruction Decomposition).

Safety: the instruction is untrusted. It reaches the model only as a JSON string inside the user
turn (the system prompt and the output schema are fixed by the template and this module), and the
model's answer is data: parsed as JSON, validated against ``LLMDecomposition`` (unknown fields are
rejected), and every phrase must be found verbatim in the instruction, which yields the character
spans. Nothing from either is executed. An answer that fails validation is retried, with the
validation error, up to ``InstructionConfig.llm_max_attempts`` times, then ``ModelOutputError``.

Answers are cached by (instruction, prompt name/version, model id) in a small SQLite file.
"""

from __future__ import annotations

import hashlib
import json
import re
import sqlite3
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

from langchain_core.exceptions import OutputParserException
from langchain_core.language_models import BaseChatModel
from langchain_core.messages import AIMessage, BaseMessage, HumanMessage, SystemMessage
from langchain_core.output_parsers import PydanticOutputParser
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from graph import tracing
from graph.config import InstructionConfig
from graph.instructions.prompts import PromptTemplate, load_prompt
from graph.instructions.rules import RuleParser
from graph.instructions.schema import (
    CharSpan,
    Constraint,
    EmptyInstructionError,
    LocationConstraint,
    LocationMode,
    ModelOutputError,
    MotionConstraint,
    ObjectConstraint,
    ObjectRelation,
    ParsedInstruction,
    SubInstruction,
    TurnConstraint,
)

DECOMPOSITION_PROMPT = ("instruction_decomposition", 1)
HYBRID_PROMPT = ("instruction_hybrid", 1)


# --------------------------------------------------------------------------- what the model returns


class _Answer(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class LLMObject(_Answer):
    phrase: str = Field(min_length=1, description="the object's noun phrase, copied verbatim")
    head: str = Field(min_length=1, description="its head noun, e.g. 'table'")
    attributes: list[str] = Field(default_factory=list, description="modifiers such as colour or size")
    relation: ObjectRelation


class LLMLocation(_Answer):
    phrase: str = Field(min_length=1, description="the region's phrase, copied verbatim")
    region: str = Field(min_length=1, description="the region's head noun, e.g. 'kitchen'")
    mode: LocationMode


class LLMTurn(_Answer):
    trigger: str = Field(min_length=1, description="the words asking for the turn, copied verbatim")
    direction: Literal["left", "right", "around"]
    degree: Literal["plain", "slight", "sharp"] = "plain"
    angle_deg: float | None = Field(None, gt=0.0, le=360.0, description="an explicit angle, if given")


class LLMMotion(_Answer):
    trigger: str = Field(min_length=1, description="the words asking for the motion, copied verbatim")
    direction: Literal["forward", "left", "right", "backward"]


class LLMSubInstruction(_Answer):
    text: str = Field(min_length=1, description="the sub-instruction, copied verbatim from the instruction")
    objects: list[LLMObject] = Field(default_factory=list)
    locations: list[LLMLocation] = Field(default_factory=list)
    turns: list[LLMTurn] = Field(default_factory=list)
    motions: list[LLMMotion] = Field(default_factory=list)
    landmarks: list[str] = Field(default_factory=list, description="landmark phrases, copied verbatim")


class LLMDecomposition(_Answer):
    """The model's answer; converted to ``ParsedInstruction`` once every phrase is found verbatim."""

    sub_instructions: list[LLMSubInstruction] = Field(min_length=1)
    destination: str | None = Field(None, description="the final goal phrase, copied verbatim")


# --------------------------------------------------------------------------- answer -> ParsedInstruction


def _find(text: str, phrase: str, lo: int, hi: int) -> CharSpan:
    """The first occurrence of ``phrase`` in ``text[lo:hi]`` (exact, then case/space-insensitive)."""
    idx = text.find(phrase, lo, hi)
    if idx < 0:
        words = [re.escape(w) for w in phrase.split()]
        if not words:
            raise ValueError("an empty phrase")
        m = re.compile(r"\s+".join(words), re.IGNORECASE).search(text, lo, hi)
        if m is None:
            raise ValueError(f"{phrase!r} is not a verbatim part of the instruction")
        return CharSpan(text=m.group(0), start=m.start(), end=m.end())
    return CharSpan(text=text[idx : idx + len(phrase)], start=idx, end=idx + len(phrase))


def _turn(cfg: InstructionConfig, turn: LLMTurn, trigger: CharSpan) -> TurnConstraint:
    if turn.direction == "around":
        return TurnConstraint(
            trigger=trigger,
            direction="around",
            min_deg=cfg.turn_around_min_deg,
            max_deg=cfg.turn_around_max_deg,
            either_sign=True,
        )
    if turn.angle_deg is not None:
        lo = max(0.0, turn.angle_deg - cfg.turn_numeric_tolerance_deg)
        hi = turn.angle_deg + cfg.turn_numeric_tolerance_deg
    elif turn.degree == "slight":
        lo, hi = cfg.turn_slight_min_deg, cfg.turn_slight_max_deg
    elif turn.degree == "sharp":
        lo, hi = cfg.turn_sharp_min_deg, cfg.turn_sharp_max_deg
    else:
        lo, hi = cfg.turn_min_deg, cfg.turn_max_deg
    lo_deg, hi_deg = (lo, hi) if turn.direction == "left" else (-hi, -lo)
    return TurnConstraint(trigger=trigger, direction=turn.direction, min_deg=lo_deg, max_deg=hi_deg)


def to_parsed(
    instruction: str, answer: LLMDecomposition, cfg: InstructionConfig, parser_name: str
) -> ParsedInstruction:
    """Locate every phrase of the answer in the instruction; ValueError if one is not there."""
    subs: list[SubInstruction] = []
    cursor = 0
    for sub in answer.sub_instructions:
        span = _find(instruction, sub.text.strip(), cursor, len(instruction))
        cursor = span.end
        lo, hi = span.start, span.end
        constraints: list[Constraint] = []
        for turn in sub.turns:
            constraints.append(_turn(cfg, turn, _find(instruction, turn.trigger, lo, hi)))
        for motion in sub.motions:
            trigger = _find(instruction, motion.trigger, lo, hi)
            if motion.direction == "backward":
                # paper: backward motion is normalised into a turn around followed by forward motion
                constraints.append(_turn(cfg, LLMTurn(trigger=motion.trigger, direction="around"), trigger))
                constraints.append(MotionConstraint(trigger=trigger, direction="forward"))
            else:
                constraints.append(MotionConstraint(trigger=trigger, direction=motion.direction))
        for obj in sub.objects:
            constraints.append(
                ObjectConstraint(
                    phrase=_find(instruction, obj.phrase, lo, hi),
                    head=obj.head.lower(),
                    attributes=tuple(a.lower() for a in obj.attributes),
                    relation=obj.relation,
                )
            )
        for loc in sub.locations:
            constraints.append(
                LocationConstraint(
                    phrase=_find(instruction, loc.phrase, lo, hi), region=loc.region.lower(), mode=loc.mode
                )
            )
        landmarks = tuple(_find(instruction, phrase, lo, hi) for phrase in sub.landmarks)
        subs.append(
            SubInstruction(
                text=span.text, start=lo, end=hi, constraints=tuple(constraints), landmarks=landmarks
            )
        )
    destination = None
    if answer.destination:
        destination = _find(instruction, answer.destination, 0, len(instruction))
    return ParsedInstruction(
        instruction=instruction,
        sub_instructions=tuple(subs),
        landmarks=tuple(lm for s in subs for lm in s.landmarks),
        destination=destination,
        parser=parser_name,
    )


# --------------------------------------------------------------------------- cache


class ParseCache:
    """``(instruction, prompt key, model id) -> ParsedInstruction`` in one SQLite table.

    Values are JSON re-validated on read, never code; ``path=None`` keeps the cache in memory.
    """

    def __init__(self, path: Path | None = None) -> None:
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(str(path) if path is not None else ":memory:", check_same_thread=False)
        self._lock = threading.Lock()
        with self._lock:
            self._db.execute("CREATE TABLE IF NOT EXISTS parses (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
            self._db.commit()

    @staticmethod
    def key(instruction: str, prompt_key: str, model_id: str) -> str:
        blob = json.dumps([instruction, prompt_key, model_id], ensure_ascii=False)
        return hashlib.sha256(blob.encode("utf-8")).hexdigest()

    def get(self, key: str) -> ParsedInstruction | None:
        with self._lock:
            row = self._db.execute("SELECT value FROM parses WHERE key = ?", (key,)).fetchone()
        if row is None:
            return None
        try:
            return ParsedInstruction.model_validate_json(row[0])
        except ValidationError:
            return None  # a stale or damaged entry is a miss

    def put(self, key: str, value: ParsedInstruction) -> None:
        with self._lock:
            self._db.execute(
                "INSERT OR REPLACE INTO parses (key, value) VALUES (?, ?)", (key, value.model_dump_json())
            )
            self._db.commit()

    def __len__(self) -> int:
        with self._lock:
            return int(self._db.execute("SELECT COUNT(*) FROM parses").fetchone()[0])

    def close(self) -> None:
        with self._lock:
            self._db.close()


def model_id(model: BaseChatModel) -> str:
    """A stable name of a chat model for the cache key: its type plus its model name if it has one."""
    name = getattr(model, "model_name", None) or getattr(model, "model", None)
    return f"{model._llm_type}:{name}" if isinstance(name, str) and name else model._llm_type


# --------------------------------------------------------------------------- the parsers


_OUTPUT_PARSER: PydanticOutputParser[LLMDecomposition] = PydanticOutputParser(
    pydantic_object=LLMDecomposition
)


def _system_content(template: PromptTemplate) -> str:
    # the schema comes from this module, never from the instruction or the model
    return f"{template.system.rstrip()}\n\n{_OUTPUT_PARSER.get_format_instructions()}"


def _answer_text(message: BaseMessage) -> str:
    content = message.content
    if isinstance(content, str):
        return content
    return "".join(part if isinstance(part, str) else str(part.get("text", "")) for part in content)


def parse_answer(text: str) -> LLMDecomposition:
    """The model's text as an ``LLMDecomposition`` (langchain-core's Pydantic output parser: JSON,
    optionally in a code fence, validated with unknown fields rejected)."""
    return _OUTPUT_PARSER.parse(text)


class LLMParser:
    """Decompose with a LangChain chat model; validated, retried and cached (see module docstring)."""

    prompt_name, prompt_version = DECOMPOSITION_PROMPT

    def __init__(
        self,
        model: BaseChatModel,
        config: InstructionConfig | None = None,
        cache: ParseCache | None = None,
        prompts: Path | None = None,
        model_name: str | None = None,
    ) -> None:
        self.model = model
        self.config = config or InstructionConfig()
        self.cache = cache if cache is not None else ParseCache(None)
        self.template = load_prompt(self.prompt_name, self.prompt_version, prompts)
        self.model_id = model_name or model_id(model)
        self.calls = 0  # model invocations made, for tests and reports

    @property
    def name(self) -> str:
        return f"{self.template.key}@{self.model_id}"

    def parse_many(self, instructions: Sequence[str]) -> list[ParsedInstruction]:
        return [self.parse(text) for text in instructions]

    def parse(self, instruction: str) -> ParsedInstruction:
        if not isinstance(instruction, str):
            raise TypeError(f"an instruction must be a str, not {type(instruction).__name__}")
        if not any(c.isalnum() for c in instruction):
            raise EmptyInstructionError("the instruction holds no word")
        key = ParseCache.key(instruction, self.template.key, self.model_id)
        cached = self.cache.get(key)
        if cached is not None:
            return cached
        result = self._ask(instruction, self._proposals(instruction))
        self.cache.put(key, result)
        return result

    def _proposals(self, instruction: str) -> tuple[str, ...]:
        return ()

    def messages(self, instruction: str, proposals: tuple[str, ...] = ()) -> list[BaseMessage]:
        """System prompt, few-shot turns, then the instruction as JSON data."""
        out: list[BaseMessage] = [SystemMessage(content=_system_content(self.template))]
        for ex in self.template.examples:
            out.append(HumanMessage(content=self.template.user_content(ex.instruction, ex.proposed_segments)))
            out.append(AIMessage(content=json.dumps(ex.output, ensure_ascii=False)))
        out.append(HumanMessage(content=self.template.user_content(instruction, proposals)))
        return out

    def _ask(self, instruction: str, proposals: tuple[str, ...]) -> ParsedInstruction:
        messages = self.messages(instruction, proposals)
        errors: list[str] = []
        for _ in range(self.config.llm_max_attempts):
            self.calls += 1
            reply = tracing.llm_call(self.model_id, self.model.invoke, messages)
            text = _answer_text(reply)
            try:
                return to_parsed(instruction, parse_answer(text), self.config, self.name)
            except (OutputParserException, ValidationError, ValueError) as exc:
                error = _short_error(exc)
                errors.append(error)
                messages = [
                    *messages,
                    AIMessage(content=text),
                    HumanMessage(
                        content=f"That answer is invalid: {error}\n"
                        "Answer again with one JSON object that follows the schema; copy phrases verbatim."
                    ),
                ]
        raise ModelOutputError(
            f"{self.model_id} gave no valid decomposition in {self.config.llm_max_attempts} attempts: "
            + " | ".join(errors)
        )


def _short_error(exc: Exception) -> str:
    if isinstance(exc, OutputParserException) and isinstance(exc.__cause__, ValidationError):
        exc = exc.__cause__
    if isinstance(exc, ValidationError):
        parts = [f"{'.'.join(str(p) for p in e['loc']) or 'answer'}: {e['msg']}" for e in exc.errors()[:5]]
        return "; ".join(parts)
    return str(exc)[:300]


class HybridParser(LLMParser):
    """The paper's hybrid: rule-proposed boundaries, LLM-normalised segments and entities."""

    prompt_name, prompt_version = HYBRID_PROMPT

    def __init__(
        self,
        model: BaseChatModel,
        config: InstructionConfig | None = None,
        cache: ParseCache | None = None,
        prompts: Path | None = None,
        model_name: str | None = None,
        rules: RuleParser | None = None,
    ) -> None:
        super().__init__(model, config, cache, prompts, model_name)
        self.rules = rules or RuleParser(self.config)

    def _proposals(self, instruction: str) -> tuple[str, ...]:
        return tuple(s.text for s in self.rules.parse(instruction).sub_instructions)


def build_chat_model(spec: str, **kwargs: Any) -> BaseChatModel:
    """A provider chat model from ``provider:model`` (openai, anthropic, ollama; the `llm` extra)."""
    provider, _, name = spec.partition(":")
    if not name:
        raise ValueError(f"model spec {spec!r} is not provider:model")
    modules = {
        "openai": ("langchain_openai", "ChatOpenAI"),
        "anthropic": ("langchain_anthropic", "ChatAnthropic"),
        "ollama": ("langchain_ollama", "ChatOllama"),
    }
    if provider not in modules:
        raise ValueError(f"unknown provider {provider!r}; choose one of {sorted(modules)}")
    module_name, cls_name = modules[provider]
    try:
        import importlib

        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"{module_name} is not installed; install the `llm` extra") from exc
    model: BaseChatModel = getattr(module, cls_name)(model=name, temperature=0, **kwargs)
    return model
