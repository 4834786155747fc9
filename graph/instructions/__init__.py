"""Instruction decomposition and constraint extraction (paper §Instruction Decomposition).

``RuleParser`` is the deterministic offline default; ``LLMParser`` and ``HybridParser`` use any
LangChain chat model with the versioned prompts in ``prompts/``. All return ``ParsedInstruction``.
The LLM side (and langchain-core with it) is imported on first use.
"""

from typing import TYPE_CHECKING, Any

from graph.instructions.prompts import PromptError, load_prompt
from graph.instructions.rules import RuleParser
from graph.instructions.schema import (
    CharSpan,
    Constraint,
    EmptyInstructionError,
    InstructionError,
    LocationConstraint,
    ModelOutputError,
    MotionConstraint,
    ObjectConstraint,
    ParsedInstruction,
    Qualifier,
    SubInstruction,
    TurnConstraint,
)

if TYPE_CHECKING:
    from graph.instructions.llm import HybridParser, LLMParser, ParseCache

_LAZY = {"HybridParser", "LLMParser", "ParseCache"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from graph.instructions import llm

        return getattr(llm, name)
    raise AttributeError(f"module 'graph.instructions' has no attribute {name!r}")


__all__ = [
    "CharSpan",
    "Constraint",
    "EmptyInstructionError",
    "HybridParser",
    "InstructionError",
    "LLMParser",
    "LocationConstraint",
    "ModelOutputError",
    "MotionConstraint",
    "ObjectConstraint",
    "ParseCache",
    "ParsedInstruction",
    "PromptError",
    "Qualifier",
    "RuleParser",
    "SubInstruction",
    "TurnConstraint",
    "load_prompt",
]
