"""The run directory of ``lgvln eval nav --out DIR``: its file names, the typed episode record, and
the one writer and reader every consumer uses (eval nav, report, compare, figures).

One directory holds one run (one agent, profile and variant):

- ``episodes.jsonl``: one :class:`EpisodeRecord` per line, appended whole and fsynced by
  :class:`RecordWriter`. A later line of an episode replaces an earlier one (an ``error`` record is
  followed by the record of the rerun). A last line without its newline (a writer killed mid-line)
  is never read; :func:`read_records` with ``repair=True`` (the writer's side) also cuts it off.
- ``summary.json``: the run's summary (:func:`evals.nav_eval.summarize`), written atomically.
- ``run.json``: what identifies the run (:meth:`evals.nav_eval.NavRun.identity`); a directory of
  another run is refused by :func:`claim_run_dir`.
- ``checkpoints.sqlite`` (the graph agents' default ``--db``) and its traces beside it.
"""

from __future__ import annotations

import errno
import json
import os
import sys
import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, ValidationError

from evals.metrics import EpisodeMetrics

EPISODES_FILE = "episodes.jsonl"
SUMMARY_FILE = "summary.json"
RUN_FILE = "run.json"
DEFAULT_DB_FILE = "checkpoints.sqlite"

Outcome = Literal["stop", "budget", "unrecoverable", "error"]
#: the outcomes a record may carry
OUTCOMES: tuple[Outcome, ...] = ("stop", "budget", "unrecoverable", "error")


class RunDirError(ValueError):
    """A run directory that cannot be read or written: a broken record, a foreign directory, a full
    disk. The message names the file and what to do."""


class RunInfo(BaseModel):
    """Which run a record belongs to (``NavRun.run_dict()``; further keys are kept)."""

    model_config = ConfigDict(frozen=True, extra="allow")
    agent: str
    profile: str | None = None
    variant: str = "default"
    split: str = "val_unseen"


class EpisodeRecord(BaseModel):
    """One line of ``episodes.jsonl``: how one episode of a run went.

    ``actions`` are action names (``STOP``, ``FORWARD``, ``TURN_LEFT``, ``TURN_RIGHT``),
    ``trajectory`` the agent's world positions in metres after each action (start included),
    ``sec`` the worker's wall time for the episode (a resumed episode: its resumed part only).
    ``subs_done``/``subs_total``/``recoveries`` are the language agent's (None for the others);
    ``thread`` is the graph agents' checkpoint thread."""

    model_config = ConfigDict(frozen=True, extra="allow")
    run: RunInfo
    episode_id: int
    scene_id: str
    instruction: str = ""
    actions: list[str] = []
    trajectory: list[list[float]] = []
    metrics: EpisodeMetrics
    outcome: Outcome
    error: str | None = None
    subs_done: int | None = None
    subs_total: int | None = None
    recoveries: int | None = None
    thread: str | None = None
    sec: float = 0.0

    def to_line(self) -> bytes:
        """The record as one compact JSON line (with its newline)."""
        return (json.dumps(self.model_dump(mode="json"), separators=(",", ":")) + "\n").encode()


# ---- reading ------------------------------------------------------------------------------------


def read_records(path: Path, *, repair: bool = False) -> list[EpisodeRecord]:
    """Every record of an ``episodes.jsonl`` in file order (an episode may appear more than once;
    :func:`latest_records` keeps the last). A missing file has none. A last line without its
    newline is left out, and with ``repair`` cut off the file (the writer does this before it
    appends); a broken line before it is a :class:`RunDirError` naming the line."""
    if not path.exists():
        return []
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    if end < len(data) and repair:
        print(
            f"lgvln: {path}: dropping an incomplete last line ({len(data) - end} bytes, the run was killed "
            "while writing it)",
            file=sys.stderr,
        )
        with path.open("r+b") as fh:
            fh.truncate(end)
            fh.flush()
            os.fsync(fh.fileno())
    records = []
    for lineno, line in enumerate(data[:end].splitlines(), 1):
        if not line.strip():
            continue
        try:
            records.append(EpisodeRecord.model_validate(json.loads(line)))
        except (json.JSONDecodeError, UnicodeDecodeError, ValidationError) as exc:
            first = str(exc).splitlines()[0]
            raise RunDirError(
                f"{path}:{lineno}: not an episode record ({first}); remove the line or the file"
            ) from None
    return records


def latest_records(records: Iterable[EpisodeRecord]) -> list[EpisodeRecord]:
    """One record per episode, the last one given, in episode-id order."""
    by_id = {r.episode_id: r for r in records}
    return [by_id[k] for k in sorted(by_id)]


def read_json(path: Path) -> dict[str, Any] | None:
    """A JSON object file of a run directory (``summary.json``, ``run.json``); None when missing."""
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise RunDirError(f"{path} is not JSON ({exc}); is {path.parent} an evaluation directory?") from None
    if not isinstance(data, dict):
        raise RunDirError(f"{path} holds {type(data).__name__}, not a JSON object")
    return data


def write_json(path: Path, data: Mapping[str, Any], *, sort_keys: bool = False) -> None:
    """Writes a JSON object file atomically (a temporary file renamed over it)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=sort_keys) + "\n")
    tmp.replace(path)


# ---- writing ------------------------------------------------------------------------------------


class RecordWriter:
    """Appends records to ``episodes.jsonl``: whole lines, fsynced, or a loud failure.

    A short ``os.write`` (a full disk, a file-size limit) is continued until the line is complete;
    when the rest cannot be written, the file is cut back to where the line began and
    :class:`RunDirError` says so: a record is never left half-written for the next one to be glued
    to."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self.fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        except OSError as exc:
            raise RunDirError(f"cannot write {path}: {exc.strerror or exc}") from None

    def write(self, record: EpisodeRecord) -> None:
        line = record.to_line()
        start = os.lseek(self.fd, 0, os.SEEK_END)
        rest = memoryview(line)
        try:
            while rest:
                n = os.write(self.fd, rest)
                if n <= 0:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                rest = rest[n:]
            os.fsync(self.fd)
        except OSError as exc:
            cut = ""
            try:
                os.ftruncate(self.fd, start)
                os.fsync(self.fd)
            except OSError as undo:
                cut = f"; cutting the partial line failed too ({undo.strerror}), the next run drops it"
            raise RunDirError(
                f"{self.path}: writing the record of episode {record.episode_id} failed "
                f"({exc.strerror or exc}){cut}; free space and rerun the same command"
            ) from None

    def close(self) -> None:
        os.close(self.fd)


def check_writable_dir(out: Path) -> None:
    """Creates ``out`` if needed and checks a file can be written there (one line when not)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        raise RunDirError(f"cannot write to {out}: {exc.strerror or exc}") from None


def claim_run_dir(out: Path, identity: Mapping[str, Any]) -> None:
    """Makes ``out`` the directory of the run ``identity``: writes its ``run.json`` when new; a
    directory of another run, or records without a ``run.json``, is a :class:`RunDirError`."""
    check_writable_dir(out)
    path = out / RUN_FILE
    old = read_json(path)
    if old is not None:
        if old != dict(identity):
            diff = [k for k in sorted(set(old) | set(identity)) if old.get(k) != identity.get(k)]
            raise RunDirError(
                f"{out} holds another run ({', '.join(f'{k}: {old.get(k)!r}' for k in diff)}; "
                f"this command: {', '.join(f'{k}: {identity.get(k)!r}' for k in diff)}); use another --out"
            )
        return
    if (out / EPISODES_FILE).exists():
        raise RunDirError(f"{out} has {EPISODES_FILE} but no {RUN_FILE}: not a directory of this tool")
    write_json(path, identity, sort_keys=True)


# ---- a run, read --------------------------------------------------------------------------------


def run_dir_name(agent: str, profile: str | None, variant: str) -> str:
    """``<agent>-<profile>-<variant>`` with characters unsafe in a path replaced by ``_``."""
    raw = f"{agent}-{profile or 'none'}-{variant}"
    return "".join(c if c.isalnum() or c in "-_.=" else "_" for c in raw)


@dataclass
class RunData:
    """One run directory, read: its latest record per episode and its summary."""

    path: Path
    run: RunInfo
    records: list[EpisodeRecord]
    summary: dict[str, Any] | None = None

    @property
    def key(self) -> tuple[str, str | None, str]:
        return (self.run.agent, self.run.profile, self.run.variant)

    @property
    def name(self) -> str:
        return run_dir_name(self.run.agent, self.run.profile, self.run.variant)

    @property
    def episode_ids(self) -> set[int]:
        return {r.episode_id for r in self.records}

    @property
    def episode_keys(self) -> set[tuple[int, str]]:
        """(episode id, scene id): an id names the same episode in two runs only in the same scene."""
        return {(r.episode_id, r.scene_id) for r in self.records}

    def db(self) -> Path | None:
        """The run's checkpoint database: ``checkpoints.sqlite``, else the one SQLite file there."""
        default = self.path / DEFAULT_DB_FILE
        if default.exists():
            return default
        found = sorted(p for p in self.path.iterdir() if p.suffix in (".sqlite", ".db") and p.is_file())
        return found[0] if found else None

    def identity(self) -> dict[str, Any] | None:
        """The run's ``run.json`` (episodes, houses, budget) when the eval runner wrote one."""
        return read_json(self.path / RUN_FILE)

    def trace_files(self) -> list[Path]:
        db = self.db()
        if db is None:
            return []
        return sorted(db.with_name(db.name + ".traces").glob("*.jsonl"))


def load_run(path: Path) -> RunData | None:
    """The run in ``path`` (None when it holds no records yet)."""
    records = latest_records(read_records(path / EPISODES_FILE))
    if not records:
        return None
    runs = {(r.run.agent, r.run.profile, r.run.variant) for r in records}
    if len(runs) > 1:
        raise RunDirError(f"{path / EPISODES_FILE} mixes runs {sorted(runs, key=str)}; one run per directory")
    return RunData(path, records[0].run, records, read_json(path / SUMMARY_FILE))


def find_runs(root: Path) -> list[RunData]:
    """Every run directory under ``root`` (any depth), in path order."""
    if not root.exists():
        return []
    out = []
    for f in sorted(root.rglob(EPISODES_FILE)):
        run = load_run(f.parent)
        if run is not None:
            out.append(run)
    return out
