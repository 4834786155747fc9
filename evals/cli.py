"""The ``lgvln`` command line: the one place that wires world, agent and tools together."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from evals.commands import basic

# Each module adds its subcommands; the order here is the order of `lgvln --help`.
COMMAND_MODULES = [basic]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lgvln",
        description="LG-VLN: zero-shot vision-and-language navigation with a LangGraph agent.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in COMMAND_MODULES:
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code: int = args.func(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return code


if __name__ == "__main__":
    raise SystemExit(main())
