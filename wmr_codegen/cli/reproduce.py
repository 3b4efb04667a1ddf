"""`wmr-codegen reproduce`: the paper's Section 4, both examples and a report."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from wmr_codegen.cli.common import path_arg


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "reproduce",
        help="the paper's Section 4: both examples, both comparisons, Fig. 14, a report",
        description=(
            "Run Example 1 (with the world-frame baseline) and Example 2 (with the linear [11] "
            "baseline), as printed and in the documented tuned configuration, plus Fig. 14 without "
            "boundary layers; write runs.json, report.md (paper vs measured) and the figures."
        ),
    )
    p.add_argument("--out", type=path_arg, default=Path("reproduce"), metavar="DIR", help="output directory (default: ./reproduce)")
    return p


def run(args: argparse.Namespace) -> int:
    import json

    from wmr_codegen.fsutil import check_output_dir, write_directory_atomically
    from wmr_codegen.interrupt import check
    from wmr_codegen.sim.reproduce import reproduce

    check_output_dir(args.out, "reproduce")
    done = {}

    def say(msg: str) -> None:
        check()  # between runs: a safe point to act on a swallowed signal
        print(msg, file=sys.stderr)

    def fill(tmp: Path) -> None:
        done.update(reproduce(tmp, say=say))
        (tmp / "manifest.json").write_text(json.dumps({"generator": "wmr-codegen", "kind": "reproduce"}) + "\n")

    write_directory_atomically(args.out, fill, kind="reproduce")
    print(f"wrote {args.out / 'report.md'} ({done['runs']} runs in {done['wall_s']:.1f} s)")
    return 0
