"""`wmr-codegen bench`: the C step, the CasADi step, code size and the runner, against baselines."""
from __future__ import annotations

import argparse
import sys


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "bench",
        help="measure the C step, the CasADi step, code size and the runner, against baselines",
        description=(
            "Benchmark the exported controller and the simulator. Each figure comes with a "
            "baseline measured in the same run: the C step against one CasADi call from Python, "
            "the CasADi sampled runner against a plain solve_ivp loop."
        ),
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.add_argument("--quick", action="store_true", help="4 s horizons for the runner figures (default 40 s)")
    return p


def run(args: argparse.Namespace) -> int:
    import json

    from wmr_codegen.bench import format_table, run_bench

    result = run_bench(quick=args.quick, progress=lambda msg: print(f"bench: {msg} ...", file=sys.stderr))
    print(json.dumps(result, indent=2) if args.json else format_table(result))
    return 0
