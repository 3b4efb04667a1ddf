"""`wmr-codegen frontier`: the noise frontier and the design frontier, figures and JSON."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from wmr_codegen.cli.common import path_arg


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "frontier",
        help="tracking and torque noise against the sensors' noise and over the design's knobs",
        description=(
            "Run Example 1 on the lab sensors with the fixes' position deviation from 1 um to 2 cm, "
            "for the default controller and the linear law [11] with the same gains (the noise "
            "frontier), and the default with its two high-frequency knobs (sample_gain, "
            "torque_filter) moved, on exact states and on lab sensors (the design frontier). "
            "Writes frontier.json, noise_frontier.png and design_frontier.png; about 100 closed "
            "loops, a minute or two."
        ),
    )
    p.add_argument("--out", type=path_arg, default=Path("frontier"), metavar="DIR", help="output directory (default: ./frontier)")
    return p


def run(args: argparse.Namespace) -> int:
    from wmr_codegen.fsutil import check_output_dir, write_directory_atomically
    from wmr_codegen.interrupt import check
    from wmr_codegen.sim import frontier

    check_output_dir(args.out, "frontier")
    done: dict = {}

    def say(msg: str) -> None:
        check()  # between runs: a safe point to act on a swallowed signal
        print(msg, file=sys.stderr)

    def fill(tmp: Path) -> None:
        import json

        done.update(frontier.write(tmp, say))
        (tmp / "manifest.json").write_text(json.dumps({"generator": "wmr-codegen", "kind": "frontier"}) + "\n")

    write_directory_atomically(args.out, fill, kind="frontier")
    met = sum(r["meets_lab_row"] for r in done["noise"] if r["law"].startswith("proposed"))
    print(f"wrote {args.out / 'frontier.json'}: the default meets the lab row at {met} of {len(frontier.POSITION_SIGMAS)} fix deviations")
    return 0
