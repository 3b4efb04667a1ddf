"""The `wmr-codegen` command line."""
from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from wmr_codegen.errors import InputError

EXIT_BAD_INPUT = 2
EXIT_STALE = 1

Command = Callable[[argparse.Namespace], int]
_COMMANDS: dict[str, tuple[Callable[[argparse._SubParsersAction], argparse.ArgumentParser], Command]] = {}


def command(name: str):
    """Register a sub-command: the decorated function adds its parser, `run` executes."""

    def wrap(add_parser):
        def register(run: Command) -> Command:
            _COMMANDS[name] = (add_parser, run)
            return run

        return register

    return wrap


def _add_generate(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "generate",
        help="derive the model and write generated/ (CasADi functions, report, manifest)",
        description=(
            "Derive M, B and the slip torque of (5) by Euler-Lagrange from a parameter file, "
            "and write the CasADi functions, a model report and a manifest into DIR. "
            "The output is byte-identical on a rerun; it is built in a temporary "
            "directory and moved into place only when complete."
        ),
        epilog=(
            "examples:\n"
            "  wmr-codegen generate                         # Table 1 -> ./generated\n"
            "  wmr-codegen generate --params my.toml --out build/my_robot\n"
            "  wmr-codegen generate --check                 # exit 1 and a diff if stale"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--params", metavar="FILE", type=Path, help="parameter TOML (default: packaged Table 1)")
    p.add_argument("--config", metavar="FILE", type=Path, help="controller TOML for the C export (default: packaged, the paper's Section 4 values)")
    p.add_argument("--out", metavar="DIR", type=Path, default=Path("generated"), help="output directory (default: ./generated)")
    p.add_argument("--check", action="store_true", help="do not write; exit 1 with a diff if DIR is stale")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    return p


@command("generate")(_add_generate)
def run_generate(args: argparse.Namespace) -> int:
    from wmr_codegen.generate import render_all, stale_report, write_rendered
    from wmr_codegen.controller.config import load_config
    from wmr_codegen.params import load_params

    params = load_params(args.params)
    config = load_config(args.config)
    rendered = render_all(params, config)
    if args.check:
        diff = stale_report(rendered, args.out)
        if diff:
            print("\n".join(diff))
            cmd = "wmr-codegen generate" + (f" --params {args.params}" if args.params else "") + (
                f" --config {args.config}" if args.config else ""
            ) + (
                f" --out {args.out}" if args.out != Path("generated") else ""
            )
            print(f"\n{args.out} is stale. Update it with:\n  {cmd}", file=sys.stderr)
            return EXIT_STALE
        if not args.quiet:
            print(f"{args.out} is up to date ({len(rendered.files)} files)")
        return 0
    write_rendered(rendered, args.out)
    if not args.quiet:
        print(f"wrote {len(rendered.files)} files to {args.out}")
        for stage, sec in rendered.seconds.items():
            print(f"  {stage:<40s} {sec:7.2f} s")
    return 0


def _add_bench(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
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


@command("bench")(_add_bench)
def run_bench_cmd(args: argparse.Namespace) -> int:
    import json

    from wmr_codegen.bench import format_table, run_bench

    result = run_bench(quick=args.quick, progress=lambda msg: print(f"bench: {msg} ...", file=sys.stderr))
    print(json.dumps(result, indent=2) if args.json else format_table(result))
    return 0


def build_parser() -> argparse.ArgumentParser:
    from wmr_codegen import __version__

    parser = argparse.ArgumentParser(
        prog="wmr-codegen",
        description=(
            "Derive, verify and generate code for a differential-drive robot with wheel slip "
            "and its robust adaptive tracking controller."
        ),
    )
    parser.add_argument("--version", action="version", version=f"wmr-codegen {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (add_parser, _) in _COMMANDS.items():
        add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return _COMMANDS[args.command][1](args)
    except InputError as exc:
        print(f"wmr-codegen: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("wmr-codegen: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
