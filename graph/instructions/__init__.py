"""Instruction decomposition and constraint extraction (paper §Instruction Decomposition).

``RuleParser`` is the deterministic offline default; ``LLMParser`` and ``HybridParser`` use any
LangChain chat model with the versioned prompts in ``prompts/``. All return ``ParsedInstruction``.
"""

from graph.instructions.llm import HybridParser, LLMParser, ParseCache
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
    SubInstruction,
    TurnConstraint,
)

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
    "RuleParser",
    "SubInstruction",
    "TurnConstraint",
    "load_prompt",
]
