"""``lgvln parse``: decompose instructions (one text, or every instruction of an R2R / R2R-CE file).

Also holds the implementation of ``lgvln eval instructions`` (registered by ``evals.commands.eval``).
"""

from __future__ import annotations

import argparse
import gzip
import json
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from tqdm import tqdm

from evals import instructions_eval as ev
from graph.instructions import (
    InstructionError,
    LocationConstraint,
    MotionConstraint,
    ObjectConstraint,
    ParsedInstruction,
    RuleParser,
    TurnConstraint,
)

BATCH = 256


class Parser(Protocol):
    @property
    def name(self) -> str: ...

    def parse(self, instruction: str) -> ParsedInstruction: ...

    def parse_many(self, instructions: Sequence[str]) -> list[ParsedInstruction]: ...


def add_parser_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--parser",
        choices=("rules", "llm", "hybrid"),
        default="rules",
        help="rules: offline default; llm / hybrid: a chat model (needs --model and the `llm` extra)",
    )
    p.add_argument(
        "--model", help="chat model for --parser llm|hybrid as provider:name, e.g. openai:gpt-4o-mini"
    )
    p.add_argument(
        "--cache",
        type=Path,
        default=Path("runs/llm_parse_cache.sqlite"),
        help="SQLite cache of LLM parses (default: %(default)s)",
    )


def make_parser(args: argparse.Namespace) -> Parser:
    if args.parser == "rules":
        return RuleParser()
    if not args.model:
        raise SystemExit(f"--parser {args.parser} needs --model provider:name")
    from graph.instructions.llm import HybridParser, LLMParser, ParseCache, build_chat_model

    try:
        model = build_chat_model(args.model)
    except ValueError as exc:
        raise SystemExit(str(exc)) from exc
    cache = ParseCache(args.cache)
    if args.parser == "llm":
        return LLMParser(model, cache=cache, model_name=args.model)
    return HybridParser(model, cache=cache, model_name=args.model)


# --------------------------------------------------------------------------- reading R2R files


@dataclass(frozen=True)
class SourceInstruction:
    id_key: str  # "path_id" (R2R) or "episode_id" (R2R-CE)
    id_value: Any
    index: int
    text: str


def _load_json(path: Path) -> Any:
    try:
        if path.suffix == ".gz":
            with gzip.open(path, "rt", encoding="utf-8") as fh:
                return json.load(fh)
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError, EOFError) as exc:
        raise SystemExit(f"cannot read {path}: {exc}") from exc


def read_instructions(path: Path) -> list[SourceInstruction]:
    """Every instruction of an R2R file (list of {path_id, instructions}) or R2R-CE file ({episodes})."""
    data = _load_json(path)
    out: list[SourceInstruction] = []
    if isinstance(data, dict) and isinstance(data.get("episodes"), list):
        for ep in data["episodes"]:
            text = (ep.get("instruction") or {}).get("instruction_text") if isinstance(ep, dict) else None
            if not isinstance(text, str):
                raise SystemExit(f"{path}: an episode has no instruction.instruction_text")
            out.append(SourceInstruction("episode_id", ep.get("episode_id"), 0, text))
        return out
    if isinstance(data, list):
        for item in data:
            texts = item.get("instructions") if isinstance(item, dict) else None
            if not isinstance(texts, list) or not all(isinstance(t, str) for t in texts):
                raise SystemExit(f"{path}: a record has no list of instructions")
            out.extend(SourceInstruction("path_id", item.get("path_id"), i, t) for i, t in enumerate(texts))
        return out
    raise SystemExit(f"{path}: neither an R2R list nor an R2R-CE object with episodes")


def row(src: SourceInstruction, parsed: ParsedInstruction | None, error: str | None) -> dict[str, Any]:
    out: dict[str, Any] = {src.id_key: src.id_value, "instruction_index": src.index, "instruction": src.text}
    if parsed is None:
        out.update(sub_instructions=[], landmarks=[], error=error)
        return out
    out["sub_instructions"] = [
        {
            "text": s.text,
            "start": s.start,
            "end": s.end,
            "constraints": [c.model_dump(mode="json") for c in s.constraints],
        }
        for s in parsed.sub_instructions
    ]
    out["landmarks"] = [lm.model_dump(mode="json") for lm in parsed.landmarks]
    return out


def _parse_batch(
    parser: Parser, texts: Sequence[str]
) -> Iterator[tuple[ParsedInstruction | None, str | None]]:
    try:
        for parsed in parser.parse_many(texts):
            yield parsed, None
        return
    except InstructionError:
        pass  # one bad text in the batch: redo it one by one to keep the others
    for text in texts:
        try:
            yield parser.parse(text), None
        except InstructionError as exc:
            yield None, str(exc)


# --------------------------------------------------------------------------- printing


def _constraint_line(c: Any) -> str:
    if isinstance(c, ObjectConstraint):
        attrs = f" {', '.join(c.attributes)}" if c.attributes else ""
        return f"object    {c.phrase.text!r} head={c.head}{attrs} relation={c.relation}"
    if isinstance(c, LocationConstraint):
        return f"location  {c.phrase.text!r} region={c.region} mode={c.mode}"
    if isinstance(c, TurnConstraint):
        sign = "|dpsi|" if c.either_sign else "dpsi"
        return f"turn      {c.trigger.text!r} {c.direction}: {c.min_deg:g} <= {sign} <= {c.max_deg:g} deg"
    if isinstance(c, MotionConstraint):
        return f"motion    {c.trigger.text!r} {c.direction}"
    return str(c)


def pretty(parsed: ParsedInstruction) -> str:
    lines = [f"instruction: {parsed.instruction}", f"parser: {parsed.parser}"]
    for k, s in enumerate(parsed.sub_instructions, 1):
        lines.append(f"{k:2d}. [{s.start}:{s.end}] {s.text}")
        lines.extend(f"      {_constraint_line(c)}" for c in s.constraints)
    marks = ", ".join(f"{lm.text!r} [{lm.start}:{lm.end}]" for lm in parsed.landmarks) or "-"
    lines.append(f"landmarks: {marks}")
    d = parsed.destination
    lines.append(f"destination: {d.text!r} [{d.start}:{d.end}]" if d else "destination: -")
    return "\n".join(lines)


# --------------------------------------------------------------------------- lgvln parse


def _cmd_parse(args: argparse.Namespace) -> int:
    if (args.text is None) == (args.r2r is None):
        print("give either an instruction TEXT or --r2r FILE", file=sys.stderr)
        return 2
    parser = make_parser(args)
    if args.text is not None:
        try:
            parsed = parser.parse(args.text)
        except InstructionError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        print(parsed.model_dump_json(indent=2) if args.json else pretty(parsed))
        return 0
    return _parse_file(parser, args)


def _parse_file(parser: Parser, args: argparse.Namespace) -> int:
    sources = read_instructions(args.r2r)
    if args.limit is not None:
        sources = sources[: args.limit]
    out_path: Path = args.out or Path("runs") / f"{args.r2r.name.split('.')[0]}.parsed.jsonl"
    out_path.parent.mkdir(parents=True, exist_ok=True)
    errors = 0
    t_load = time.perf_counter()
    parser.parse("Walk to the door.")  # load models before the timed run
    load_seconds = time.perf_counter() - t_load
    t0 = time.perf_counter()
    with (
        out_path.open("w", encoding="utf-8") as fh,
        tqdm(total=len(sources), unit="instr", file=sys.stderr, disable=args.quiet) as bar,
    ):
        for lo in range(0, len(sources), BATCH):
            chunk = sources[lo : lo + BATCH]
            for src, (parsed, error) in zip(
                chunk, _parse_batch(parser, [s.text for s in chunk]), strict=True
            ):
                errors += parsed is None
                fh.write(json.dumps(row(src, parsed, error), ensure_ascii=False) + "\n")
            bar.update(len(chunk))
    seconds = time.perf_counter() - t0
    summary = {
        "file": str(args.r2r),
        "out": str(out_path),
        "parser": parser.name,
        "instructions": len(sources),
        "errors": errors,
        "load_seconds": load_seconds,
        "seconds": seconds,
        "instructions_per_s": len(sources) / seconds if seconds > 0 else 0.0,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"parsed {len(sources)} instructions ({errors} errors) with {parser.name} in {seconds:.2f} s "
            f"(+{load_seconds:.1f} s loading): "
            f"{summary['instructions_per_s']:.0f} instructions/s -> {out_path}"
        )
    return 0


# --------------------------------------------------------------------------- lgvln eval instructions


def _method(parser: Parser) -> ev.Method:
    def run(texts: Sequence[str]) -> list[ev.Prediction]:
        return [
            ev.Prediction(tuple(s.start for s in p.sub_instructions), tuple(p.landmarks))
            for p in parser.parse_many(texts)
        ]

    return run


def _cell(scores: dict[str, float | int], key: str) -> str:
    return f"{scores[key]:6.3f}" if key in scores else f"{'-':>6s}"


def cmd_eval_instructions(args: argparse.Namespace) -> int:
    """Boundary and landmark scores of the parser and the two baselines, side by side."""
    for path in (args.fgr2r, args.lar2r):
        if not path.is_file():
            print(f"no such file: {path}", file=sys.stderr)
            return 2
    try:
        segmented, skipped = ev.load_fgr2r(args.fgr2r)
        segmented = [s for s in segmented if ev.in_half(s.path_id, args.paths)]
        texts = {(s.path_id, s.instruction_index): s.instruction for s in segmented}
        landmarked = ev.load_lar2r(args.lar2r, texts)
    except (ev.DataFormatError, ValueError, SyntaxError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    parser = make_parser(args)
    parser.parse("Walk to the door.")  # load the pipeline outside the timed run
    methods: list[tuple[str, ev.Method]] = [
        (parser.name, _method(parser)),
        ("baseline: punctuation + and/then", ev.punctuation_baseline),
        ("baseline: spaCy noun chunks", ev.noun_chunk_baseline),
    ]
    reports = [ev.evaluate_method(name, m, segmented, landmarked, args.tolerance) for name, m in methods]
    counts = ev.count_errors(_method(parser), segmented)
    result = {
        "fgr2r": str(args.fgr2r),
        "lar2r": str(args.lar2r),
        "fgr2r_instructions": len(segmented),
        "fgr2r_skipped_unaligned": skipped,
        "lar2r_instructions": len(landmarked),
        "tolerance_tokens": args.tolerance,
        "paths": args.paths,
        "methods": [r.as_dict() for r in reports],
        "segment_count_errors": counts,
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(
        f"FGR2R: {len(segmented)} instructions ({skipped} without segments or not aligned, skipped); "
        f"LAR2R: {len(landmarked)} instructions; boundaries match within {args.tolerance} token(s); "
        f"paths: {args.paths}"
    )
    header = f"{'method':36s} {'bnd P':>6s} {'bnd R':>6s} {'bnd F1':>6s} {'count':>6s} "
    header += f"{'lm R':>6s} {'lm P':>6s} {'lmO R':>6s} {'lmO P':>6s} {'inst/s':>8s}"
    print(header)
    for r in reports:
        b, lm, lo = r.boundaries, r.landmarks, r.landmarks_open_class
        cells = [_cell(b, "precision"), _cell(b, "recall"), _cell(b, "f1"), _cell(b, "right_count_share")]
        cells += [_cell(lm, "recall"), _cell(lm, "precision"), _cell(lo, "recall"), _cell(lo, "precision")]
        print(f"{r.name[:36]:36s} {' '.join(cells)} {r.instructions_per_s:8.0f}")
    ref = reports[2].instructions_per_s
    print(
        f"speed: {parser.name} {reports[0].instructions_per_s:.0f} instructions/s, "
        f"{reports[0].instructions_per_s / ref:.2f}x spaCy's full pipeline (noun-chunk baseline) in this run"
    )
    print(
        "count = share with FGR2R's number of sub-instructions; lm = landmark tokens except articles; "
        "lmO = open-class tokens only"
    )
    print(
        f"{parser.name}: {counts['too_many']} instructions over-split, {counts['too_few']} under-split, "
        f"{counts['same_count_misplaced']} with the right count but a misplaced boundary"
    )
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser(
        "parse",
        help="decompose an instruction (or every instruction of an R2R / R2R-CE file) into sub-instructions",
        description="Decompose navigation instructions into sub-instructions with object, location, "
        "turn and motion constraints and landmark spans (character offsets into the instruction).",
    )
    p.add_argument("text", nargs="?", help="the instruction to parse")
    p.add_argument(
        "--r2r", type=Path, help="R2R .json (list of {path_id, instructions}) or R2R-CE .json[.gz]"
    )
    p.add_argument("--out", type=Path, help="JSONL output for --r2r (default: runs/<file>.parsed.jsonl)")
    p.add_argument("--limit", type=int, help="parse only the first N instructions of --r2r")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print JSON (the parse, or the --r2r summary)")
    add_parser_options(p)
    p.set_defaults(func=_cmd_parse)
