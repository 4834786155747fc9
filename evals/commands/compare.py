"""``lgvln compare RUN_A RUN_B``: paired comparison of two evaluation runs (issue 19)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def cmd_compare(args: argparse.Namespace) -> int:
    from evals.compare import CompareError, compare_runs, load_run_dir, render_text
    from evals.rundir import RunDirError

    try:
        result = compare_runs(load_run_dir(Path(args.run_a)), load_run_dir(Path(args.run_b)))
    except (CompareError, RunDirError) as exc:
        print(f"lgvln: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result, allow_nan=True))
    else:
        print(render_text(result))
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser(
        "compare",
        help="paired comparison of two `lgvln eval nav` runs: differences with intervals, McNemar's test",
        description="Compare two runs of `lgvln eval nav` over the same episode file on the episodes both "
        "finished (matched by episode id and scene): per rate (SR, OSR, SPL, nDTW, sDTW, NE) both runs' "
        "95 %% intervals and the difference B - A with a paired bootstrap interval; McNemar's exact test "
        "and the 2x2 table of success; the episodes whose success flipped. Runs over different episode "
        "files are refused.",
    )
    p.add_argument("run_a", metavar="RUN_DIR_A", help="output directory of the first run (A)")
    p.add_argument("run_b", metavar="RUN_DIR_B", help="output directory of the second run (B)")
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")
    p.set_defaults(func=cmd_compare)
