"""The ``lgvln`` command line: the one place that wires world, agent and tools together."""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys
from collections.abc import Sequence
from types import ModuleType

import evals.commands


def command_modules() -> list[ModuleType]:
    """Every module of ``evals.commands``; each exposes ``register(subparsers)``.

    ``basic`` comes first, the rest in name order, which is the order of ``lgvln --help``.
    """
    found = pkgutil.iter_modules(evals.commands.__path__)
    names = sorted(m.name for m in found if not m.name.startswith("_"))
    names.sort(key=lambda n: n != "basic")
    return [importlib.import_module(f"evals.commands.{n}") for n in names]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lgvln",
        description="LG-VLN: zero-shot vision-and-language navigation with a LangGraph agent.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in command_modules():
        module.register(sub)
    return parser


#: OpenMP threads sleep when idle instead of spinning (libgomp's default spins for a while after
#: every parallel region: a fifth of an episode's CPU went there, `lgvln eval nav` under py-spy /
#: perf; issue 18). Read once when the library loads, so it is set before any command module
#: imports torch; numerics do not depend on it. An explicit setting in the environment wins.
OMP_WAIT_POLICY = "PASSIVE"


def main(argv: Sequence[str] | None = None) -> int:
    os.environ.setdefault("OMP_WAIT_POLICY", OMP_WAIT_POLICY)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code: int = args.func(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader of our output went away (e.g. `lgvln graph show | head`): not an error of ours
        sys.stderr.close()
        return 0
    return code


if __name__ == "__main__":
    raise SystemExit(main())
