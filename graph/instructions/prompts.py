"""Versioned LLM prompt templates, read from the repository's ``prompts/`` folder.

A template is a YAML file ``prompts/<name>/v<N>.yaml`` (loaded with ``yaml.safe_load``: data only)
holding a system prompt, the wrapper of the user turn and few-shot examples; see prompts/README.md.
The folder is found at ``$LGVLN_PROMPTS_DIR`` or next to the ``graph`` package in a source checkout.
"""

from __future__ import annotations

import functools
import json
import os
import re
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

PROMPTS_ENV = "LGVLN_PROMPTS_DIR"
_NAME_RE = re.compile(r"^[a-z][a-z0-9_]*$")


class PromptError(ValueError):
    """A prompt template is missing or malformed."""


class FewShotExample(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    instruction: str = Field(min_length=1)
    proposed_segments: tuple[str, ...] = ()  # hybrid templates only
    output: dict[str, Any]


class PromptTemplate(BaseModel):
    """One version of one prompt: what the model is told, and the worked examples it is shown."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str
    version: int = Field(gt=0)
    description: str
    system: str = Field(min_length=1)
    user_preamble: str = Field(min_length=1)
    examples: tuple[FewShotExample, ...] = ()

    @property
    def key(self) -> str:
        """``name/vN``, the prompt's part of the cache key."""
        return f"{self.name}/v{self.version}"

    def user_content(self, instruction: str, proposed_segments: tuple[str, ...] = ()) -> str:
        """The user turn: the fixed preamble, then the untrusted text as one JSON object.

        JSON encoding keeps the instruction a string value: quotes, braces, newlines or fake
        delimiters in it cannot end the data or start new instructions of their own.
        """
        data: dict[str, Any] = {"instruction": instruction}
        if proposed_segments:
            data["proposed_segments"] = list(proposed_segments)
        return f"{self.user_preamble.rstrip()}\n{json.dumps(data, ensure_ascii=False)}"


def prompts_dir() -> Path:
    env = os.environ.get(PROMPTS_ENV)
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2] / "prompts"


@functools.cache
def _load_cached(path: Path) -> PromptTemplate:
    try:
        raw = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise PromptError(f"cannot read prompt template {path}: {exc}") from exc
    try:
        template = PromptTemplate.model_validate(raw)
    except ValidationError as exc:
        raise PromptError(f"prompt template {path} is malformed: {exc}") from exc
    return template


def load_prompt(name: str, version: int, directory: Path | None = None) -> PromptTemplate:
    """The template ``<directory>/<name>/v<version>.yaml``; its own name and version must agree."""
    if not _NAME_RE.match(name):
        raise PromptError(f"bad prompt name {name!r}")
    path = (directory or prompts_dir()) / name / f"v{version}.yaml"
    if not path.is_file():
        raise PromptError(f"no prompt template at {path}")
    template = _load_cached(path.resolve())
    if template.name != name or template.version != version:
        raise PromptError(f"{path} declares {template.key}, expected {name}/v{version}")
    return template
