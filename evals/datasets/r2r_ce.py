"""R2R-CE episodes (the ``R2R_VLNCE_v1-3`` schema of VLN-CE) and their shortest-path ground truth.

One split lives in two gzipped JSON files:

* ``{split}.json.gz``: ``{"episodes": [...], "instruction_vocab": {...}}``; every episode has exactly
  ``episode_id``, ``trajectory_id``, ``scene_id``, ``start_position``, ``start_rotation``, ``info``
  (``geodesic_distance``), ``goals`` (``position``, ``radius``), ``instruction``
  (``instruction_text``, ``instruction_tokens``) and ``reference_path``.
* ``{split}_gt.json.gz``: ``{str(episode_id): {"locations": [...], "forward_steps": n, "actions": [...]}}``.

Frames are Habitat's: world y up, positions in metres, quaternions ``[x, y, z, w]`` rotating the
agent frame (which looks along -z) into the world. Values are kept exactly as read: a real R2R-CE
file loads and saves back with every coordinate unchanged. ``scene_id`` names a Matterport scan
(``mp3d/<scan>/<scan>.glb``) or a generated house (``house_000123``).
"""

from __future__ import annotations

import gzip
import io
import json
import math
import os
import re
import tempfile
import zlib
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, Self

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from graph.env import FORWARD

#: R2R-CE pads ``instruction_tokens`` with PAD_INDEX to this length
INSTRUCTION_TOKENS_LENGTH = 200
#: default success radius of an R2R-CE goal (VLN-CE ``SUCCESS_DISTANCE``)
GOAL_RADIUS_M = 3.0

#: the largest inflated size of a gzipped episode file (a guard against decompression bombs; R2R-CE's
#: val_seen, 778 episodes, inflates to 1.4 MB, so 256 MiB holds ~140 000 such episodes)
MAX_INFLATED_BYTES = 256 << 20
#: a start rotation may tilt the agent's up axis off world +y by this much (R2R-CE's are yaw only)
MAX_START_TILT_RAD = 1e-3

_STRICT = ConfigDict(strict=True, frozen=True, extra="forbid", allow_inf_nan=False)
#: ids are stored as SQLite / msgpack integers: 64-bit signed
Int64 = Annotated[int, Field(ge=-(2**63), le=2**63 - 1)]

Vec3 = tuple[float, float, float]
QuatXYZW = tuple[float, float, float, float]


class EpisodeFormatError(ValueError):
    """A malformed episode or ground-truth file; names the file, the episode index and the field."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        problem: str,
        episode_index: int | None = None,
        field: str | None = None,
    ) -> None:
        self.path = str(path)
        self.episode_index = episode_index
        self.field = field
        self.problem = problem
        where = [self.path]
        if episode_index is not None:
            where.append(f"episode {episode_index}")
        if field:
            where.append(f"field '{field}'")
        super().__init__(f"{': '.join(where)}: {problem}")


class Goal(BaseModel):
    """A navigation goal: success when the agent stops within ``radius`` metres (geodesic)."""

    model_config = _STRICT
    position: Vec3
    radius: Annotated[float, Field(gt=0.0)] = GOAL_RADIUS_M


class EpisodeInfo(BaseModel):
    model_config = _STRICT
    #: geodesic start-to-goal distance, metres
    geodesic_distance: Annotated[float, Field(ge=0.0)]


class Instruction(BaseModel):
    model_config = _STRICT
    instruction_text: str
    #: indices into the file's ``instruction_vocab``, padded with PAD_INDEX (0) to 200
    instruction_tokens: tuple[Annotated[int, Field(ge=0)], ...]


class Episode(BaseModel):
    """One R2R-CE episode, field for field as in ``R2R_VLNCE_v1-3``."""

    model_config = _STRICT
    episode_id: Int64
    trajectory_id: Int64
    scene_id: Annotated[str, Field(min_length=1)]
    #: world frame, metres (the agent's feet on the floor)
    start_position: Vec3
    #: agent-to-world rotation ``[x, y, z, w]``; yaw only in R2R-CE
    start_rotation: QuatXYZW
    info: EpisodeInfo
    goals: Annotated[tuple[Goal, ...], Field(min_length=1)]
    instruction: Instruction
    #: the R2R viewpoints of the path, start first and goal last, world frame
    reference_path: Annotated[tuple[Vec3, ...], Field(min_length=1)]

    @field_validator("start_rotation")
    @classmethod
    def _unit_quaternion(cls, q: QuatXYZW) -> QuatXYZW:
        norm = math.sqrt(sum(c * c for c in q))
        if abs(norm - 1.0) > 1e-3:
            raise ValueError(f"must be a unit quaternion [x, y, z, w], its norm is {norm:.6g}")
        # the angle between the agent's up axis and world +y: 2 atan2(|(x, z)|, |(y, w)|)
        tilt = 2.0 * math.atan2(math.hypot(q[0], q[2]), math.hypot(q[1], q[3]))
        if tilt > MAX_START_TILT_RAD:
            raise ValueError(
                f"must be a rotation about +y only (yaw, as in R2R-CE); it tilts the agent's up axis by "
                f"{math.degrees(tilt):.3g} deg"
            )
        return q

    @property
    def goal_position(self) -> Vec3:
        return self.goals[0].position

    @property
    def success_radius_m(self) -> float:
        return self.goals[0].radius


class GroundTruth(BaseModel):
    """The shortest-path follower's run of one episode (``{split}_gt.json.gz``)."""

    model_config = _STRICT
    #: agent positions, world frame, metres: the start, then one per action taken (STOP excluded)
    locations: Annotated[tuple[Vec3, ...], Field(min_length=1)]
    #: number of FORWARD actions
    forward_steps: Annotated[int, Field(ge=0)]
    #: VLN-CE action ids (0 STOP, 1 FORWARD, 2 TURN_LEFT, 3 TURN_RIGHT), STOP last
    actions: tuple[Annotated[int, Field(ge=0, le=3)], ...]

    @model_validator(mode="after")
    def _consistent(self) -> Self:
        forwards = sum(1 for a in self.actions if a == FORWARD)
        if forwards != self.forward_steps:
            raise ValueError(f"forward_steps is {self.forward_steps} but actions hold {forwards} FORWARD")
        return self

    @classmethod
    def from_actions(cls, locations: Sequence[Sequence[float]], actions: Sequence[int]) -> GroundTruth:
        return cls.model_validate(
            {
                "locations": [tuple(float(c) for c in p) for p in locations],
                "forward_steps": sum(1 for a in actions if a == FORWARD),
                "actions": [int(a) for a in actions],
            },
            strict=False,
        )


# ---- instruction vocabulary ----------------------------------------------------------------

_SPLIT_RE = re.compile(r"([^\w-]+)")


def tokenize(text: str) -> list[str]:
    """Lower-case word tokens the way R2R-CE made ``instruction_tokens``.

    Habitat's rule: commas and question marks are dropped, and the text is split at runs of
    non-word characters, which become tokens of their own (``.``, ``'``: "man's" gives ``man ' s``).
    """
    text = text.lower().replace("'s", " 's").replace(",", "").replace("?", "")
    return [t.strip() for t in _SPLIT_RE.split(text) if t.strip()]


class InstructionVocab(BaseModel):
    """R2R-CE's ``instruction_vocab`` block: ``itos`` lists words by index, ``stoi`` inverts it."""

    model_config = _STRICT
    word_list: tuple[str, ...]
    word2idx_dict: dict[str, int]
    stoi: dict[str, int]
    itos: tuple[str, ...]
    num_vocab: int
    UNK_INDEX: int
    PAD_INDEX: int

    @model_validator(mode="after")
    def _consistent(self) -> Self:
        if len(self.itos) != self.num_vocab:
            raise ValueError(f"num_vocab is {self.num_vocab} but itos has {len(self.itos)} words")
        for word, idx in self.stoi.items():
            if not 0 <= idx < len(self.itos) or self.itos[idx] != word:
                raise ValueError(f"stoi[{word!r}] = {idx} does not match itos")
        if not (0 <= self.UNK_INDEX < self.num_vocab and 0 <= self.PAD_INDEX < self.num_vocab):
            raise ValueError("UNK_INDEX and PAD_INDEX must index itos")
        return self

    @classmethod
    def build(cls, texts: Iterable[str]) -> InstructionVocab:
        """``<pad>`` = 0, ``<unk>`` = 1, then every token of ``texts`` in sorted order (as R2R-CE)."""
        words = sorted({tok for text in texts for tok in tokenize(text)} - {"<pad>", "<unk>"})
        itos = ("<pad>", "<unk>", *words)
        stoi = {w: i for i, w in enumerate(itos)}
        return cls(
            word_list=itos,
            word2idx_dict=stoi,
            stoi=dict(stoi),
            itos=itos,
            num_vocab=len(itos),
            UNK_INDEX=1,
            PAD_INDEX=0,
        )

    def encode(self, text: str, length: int = INSTRUCTION_TOKENS_LENGTH) -> tuple[int, ...]:
        """Token ids of ``text`` padded (or cut) to ``length``; unknown words map to UNK_INDEX."""
        ids = [self.stoi.get(tok, self.UNK_INDEX) for tok in tokenize(text)][:length]
        return (*ids, *([self.PAD_INDEX] * (length - len(ids))))

    def decode(self, tokens: Iterable[int]) -> list[str]:
        """Words of ``tokens`` with padding removed."""
        return [self.itos[t] for t in tokens if t != self.PAD_INDEX]


class EpisodeDataset(BaseModel):
    """The whole ``{split}.json.gz`` document."""

    model_config = _STRICT
    episodes: tuple[Episode, ...]
    instruction_vocab: InstructionVocab | None = None

    @model_validator(mode="after")
    def _unique_ids(self) -> Self:
        counts = Counter(ep.episode_id for ep in self.episodes)
        dup = sorted(i for i, c in counts.items() if c > 1)
        if dup:
            shown = ", ".join(str(i) for i in dup[:10]) + (", ..." if len(dup) > 10 else "")
            raise ValueError(
                f"duplicate episode_id {shown} ({len(dup)} ids appear more than once; R2R-CE ids are unique)"
            )
        return self


# ---- reading -------------------------------------------------------------------------------


def _read_bytes(path: Path) -> bytes:
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise EpisodeFormatError(path, "no such file") from None
    except OSError as exc:
        raise EpisodeFormatError(path, f"cannot read: {exc.strerror or exc}") from None
    if raw[:2] == b"\x1f\x8b":
        try:
            with gzip.GzipFile(fileobj=io.BytesIO(raw)) as gz:
                data = gz.read(MAX_INFLATED_BYTES + 1)  # never more than the cap in memory
        except (OSError, EOFError, zlib.error) as exc:
            raise EpisodeFormatError(path, f"corrupt gzip data: {exc}") from None
        if len(data) > MAX_INFLATED_BYTES:
            raise EpisodeFormatError(
                path,
                f"inflates to more than {MAX_INFLATED_BYTES >> 20} MiB (the cap of an episode file, "
                f"{len(raw)} bytes compressed); refusing it",
            )
        return data
    if path.suffix == ".gz":
        raise EpisodeFormatError(path, "named .gz but is not gzip data")
    return raw


def _loc_to_field(loc: Sequence[int | str]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _format_error(path: Path, exc: ValidationError, episodes_key: str | None) -> EpisodeFormatError:
    err = exc.errors()[0]
    loc = tuple(err["loc"])
    more = f" (and {exc.error_count() - 1} more problems)" if exc.error_count() > 1 else ""
    problem = err["msg"] + more
    if err["type"] == "json_invalid":
        return EpisodeFormatError(path, f"not valid JSON: {err.get('ctx', {}).get('error', err['msg'])}")
    if episodes_key is not None and len(loc) >= 2 and loc[0] == episodes_key and isinstance(loc[1], int):
        return EpisodeFormatError(path, problem, episode_index=loc[1], field=_loc_to_field(loc[2:]) or None)
    return EpisodeFormatError(path, problem, field=_loc_to_field(loc) or None)


def load_dataset(path: str | os.PathLike[str]) -> EpisodeDataset:
    """Reads a ``{split}.json.gz`` (or plain ``.json``) episode file with its vocabulary, if any."""
    p = Path(path)
    raw = _read_bytes(p)
    try:
        dataset = EpisodeDataset.model_validate_json(raw)
    except ValidationError as exc:
        raise _format_error(p, exc, "episodes") from None
    _check_tokens(p, dataset)
    return dataset


def _check_tokens(path: Path, dataset: EpisodeDataset) -> None:
    vocab = dataset.instruction_vocab
    if vocab is None:
        return
    for i, ep in enumerate(dataset.episodes):
        bad = next((t for t in ep.instruction.instruction_tokens if t >= vocab.num_vocab), None)
        if bad is not None:
            raise EpisodeFormatError(
                path,
                f"token {bad} is outside the vocabulary of {vocab.num_vocab} words",
                episode_index=i,
                field="instruction.instruction_tokens",
            )


def load_episodes(path: str | os.PathLike[str]) -> list[Episode]:
    """The episodes of a ``{split}.json.gz`` file (see :func:`load_dataset` for the vocabulary)."""
    return list(load_dataset(path).episodes)


class _GroundTruthFile(BaseModel):
    model_config = _STRICT
    ground_truth: dict[str, GroundTruth]


def load_ground_truth(path: str | os.PathLike[str]) -> dict[int, GroundTruth]:
    """Reads ``{split}_gt.json.gz``: shortest-path ``locations`` and ``actions`` keyed by episode id."""
    p = Path(path)
    raw = _read_bytes(p)
    try:
        parsed = _GroundTruthFile.model_validate_json(b'{"ground_truth":' + raw + b"}")
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = tuple(err["loc"])[1:]
        if err["type"] == "json_invalid":
            raise EpisodeFormatError(p, "not valid JSON") from None
        field = _loc_to_field(loc[1:]) or None
        where = f"episode_id {loc[0]}: " if loc else ""
        raise EpisodeFormatError(p, where + err["msg"], field=field) from None
    out: dict[int, GroundTruth] = {}
    for key, gt in parsed.ground_truth.items():
        try:
            out[int(key)] = gt
        except ValueError:
            raise EpisodeFormatError(p, f"key {key!r} is not an episode id") from None
    return out


# ---- writing -------------------------------------------------------------------------------


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _write_atomic(path: Path, document: Any) -> None:
    """Writes ``document`` as JSON (gzipped when the name ends in .gz) through a temp file + rename."""
    text = json.dumps(document, separators=(",", ":"), allow_nan=False).encode()
    data = gzip.compress(text, mtime=0) if path.suffix == ".gz" else text
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    tmp = Path(tmp_name)
    try:
        tmp.chmod(0o666 & ~_umask())
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def save_episodes(
    path: str | os.PathLike[str], episodes: Sequence[Episode], vocab: InstructionVocab | None = None
) -> None:
    """Writes ``{"episodes": [...], "instruction_vocab": ...}`` atomically (the vocab block only if given)."""
    document: dict[str, Any] = {"episodes": [ep.model_dump(mode="json") for ep in episodes]}
    if vocab is not None:
        document["instruction_vocab"] = vocab.model_dump(mode="json")
    _write_atomic(Path(path), document)


def save_ground_truth(path: str | os.PathLike[str], ground_truth: Mapping[int, GroundTruth]) -> None:
    """Writes ``{split}_gt.json.gz`` atomically, keyed by ``str(episode_id)`` as R2R-CE does."""
    _write_atomic(Path(path), {str(k): gt.model_dump(mode="json") for k, gt in ground_truth.items()})


def split_paths(directory: str | os.PathLike[str], split: str) -> tuple[Path, Path]:
    """``({dir}/{split}.json.gz, {dir}/{split}_gt.json.gz)``."""
    d = Path(directory)
    return d / f"{split}.json.gz", d / f"{split}_gt.json.gz"
