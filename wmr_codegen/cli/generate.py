"""`wmr-codegen generate`: derive the model and write generated/ (or check that it is current)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from wmr_codegen.cli.common import EXIT_STALE, name_arg, path_arg
from wmr_codegen.errors import InputError


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "generate",
        help="derive the model and write generated/ (CasADi functions, report, manifest)",
        description=(
            "Derive M, B and the slip torque of (5) by Euler-Lagrange from a parameter file, "
            "and write the CasADi functions, a model report, a manifest and the robot's C firmware "
            "(controller, estimator, plant, and an example main.c that runs them in a closed loop "
            "and says PASS or FAIL) into DIR. "
            "The output is byte-identical on a rerun; it is built in a temporary "
            "directory and moved into place only when complete."
        ),
        epilog=(
            "examples:\n"
            "  wmr-codegen generate                         # Table 1 -> ./generated\n"
            "  wmr-codegen generate --params my.toml --out build/my_robot\n"
            "  cd build/my_robot/c && make run              # the firmware in a closed loop: PASS or FAIL\n"
            "  wmr-codegen generate --check                 # exit 1 and a diff if stale"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--params", metavar="FILE", type=path_arg, help="parameter TOML (default: packaged Table 1)")
    p.add_argument("--config", metavar="FILE", type=path_arg, help="controller TOML for the C export (default: packaged controller_smooth.toml; the paper's values are controller_paper.toml)")
    p.add_argument("--scenario", metavar="NAME|FILE", type=name_arg,
                   help="what the firmware example c/main.c runs: example1 (default), example2 or a scenario TOML")
    p.add_argument("--out", metavar="DIR", type=path_arg, default=Path("generated"), help="output directory (default: ./generated)")
    p.add_argument("--check", action="store_true", help="do not write; exit 1 with a diff if DIR is stale")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    return p


def run(args: argparse.Namespace) -> int:
    from wmr_codegen.controller.config import load_config
    from wmr_codegen.fsutil import GENERATE_KIND, check_output_dir
    from wmr_codegen.generate import render_all, stale_report, write_rendered
    from wmr_codegen.params import default_params_path, load_params, load_ratings, load_unmodeled

    params = load_params(args.params)
    unmodeled = load_unmodeled(args.params)
    ratings = load_ratings(args.params)
    config = load_config(args.config)
    from wmr_codegen.controller.config import default_config_path
    from wmr_codegen.estimator.cexport import DEFAULT_RATE
    from wmr_codegen.estimator.settings import check_wheel_bandwidth

    # The estimator firmware is exported for DEFAULT_RATE (its latency in samples is built in).
    check_wheel_bandwidth(config.wheel_bandwidth, DEFAULT_RATE, str(args.config or default_config_path()),
                          "the rate the estimator firmware is exported for")
    if args.scenario is not None:
        from wmr_codegen.sim.scenario import load_scenario

        load_scenario(args.scenario)  # a bad file is refused before the derivation
    if not args.check:
        check_output_dir(args.out, GENERATE_KIND)  # before the derivation, not after it
    rendered = render_all(params, config, source=str(args.params or default_params_path()), unmodeled=unmodeled, ratings=ratings,
                          scenario=None if args.scenario is None else str(args.scenario))
    if args.check:
        try:
            diff = stale_report(rendered, args.out)
        except OSError as exc:
            raise InputError(str(args.out), None, f"cannot be read ({exc.strerror or exc})") from None
        if diff:
            print("\n".join(diff))
            cmd = "wmr-codegen generate" + (f" --params {args.params}" if args.params else "") + (
                f" --config {args.config}" if args.config else ""
            ) + (
                f" --scenario {args.scenario}" if args.scenario is not None else ""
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
