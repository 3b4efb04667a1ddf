"""`wmr-codegen pil`: processor in the loop, the float32 controller on an emulated Cortex-M4F."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from wmr_codegen.cli.common import EXIT_CODES_HELP, EXIT_RUN_FAILED, exit_status, tracking_bound_option, verdict_line
from wmr_codegen.errors import InputError


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "pil",
        help="processor in the loop: the float32 controller on an emulated Cortex-M4F, in closed loop",
        description=(
            "Cross-compile the float32 controller and a target program, run them on QEMU's "
            "mps2-an386 (Cortex-M4F) in closed loop with the plant on the host (one binary frame "
            "each way per sample), and compare with the host float build and CasADi in double. "
            "Writes DIR/pil/summary.json, DIR/report.md and DIR/timeseries.csv. Needs the Debian "
            "packages qemu-system-arm, gcc-arm-none-eabi and libnewlib-arm-none-eabi."
        ),
        epilog="example:\n  wmr-codegen pil --scenario example1 --duration 2 --out runs/pil\n\n" + EXIT_CODES_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--scenario", default="example1", metavar="NAME|FILE", help="example1, example2 or a scenario TOML (default: example1)")
    p.add_argument("--config", metavar="FILE", type=Path, help="controller TOML (default: packaged)")
    p.add_argument("--duration", type=float, metavar="S", help="override the scenario's duration")
    p.add_argument("--opt", choices=("O2", "Os"), default="O2",
                   help="target optimisation: O2 (default: fewer instructions, less stack) or Os (less text)")
    p.add_argument("--sensors", default=None, metavar="ideal|lab|field|FILE",
                   help="what the firmware measures (default ideal; see 'wmr-codegen simulate --help'); with raw "
                        "sensors the target runs the estimator firmware (slip-aware EKF) before the controller")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the sensors' draws (default 0)")
    p.add_argument("--tracking-bound", metavar="E|E1,E2",
                   help="m: the steady-state max|e| within which the target's loop is ok (default: the scenario's)")
    p.add_argument("--allow-infeasible", action="store_true",
                   help="run a scenario that no controller within the robot's limits can track (refused otherwise)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    return p


def run(args: argparse.Namespace) -> int:
    import math

    from wmr_codegen.controller.config import load_config
    from wmr_codegen.controller.core import build_controller
    from wmr_codegen.model import Model
    from wmr_codegen.pil.run import run_pil
    from wmr_codegen.pil.toolchain import require_tools
    from wmr_codegen.sensors.suite import load_suite
    from wmr_codegen.sim.scenario import load_scenario

    if args.duration is not None and not (math.isfinite(args.duration) and 1e-3 <= args.duration <= 3600):
        raise InputError("command line", "--duration", f"must be between 0.001 and 3600 s (got {args.duration})")
    from wmr_codegen.fsutil import is_ours

    require_tools()
    if not is_ours(args.out):  # say so before a long run, not after it
        raise InputError(str(args.out), None, "exists and is not a wmr-codegen output directory; refusing to replace it")
    if args.seed < 0:
        raise InputError("command line", "--seed", f"must not be negative (got {args.seed})")
    bound = tracking_bound_option(args.tracking_bound)
    scenario = load_scenario(args.scenario)
    if args.duration is None and scenario.duration > 3600:  # the file's own duration, as --duration is checked
        raise InputError(scenario.source, "duration", f"must be at most 3600 s for pil (got {scenario.duration:g})")
    suite = load_suite(args.sensors)
    if args.duration:
        scenario = scenario.replace(duration=args.duration, steady_state_from=min(scenario.steady_state_from, args.duration / 2))
    if bound is not None:
        scenario = scenario.replace(tracking_bound=bound)
    model = Model.load()
    config = load_config(args.config)
    from wmr_codegen.sim import feasibility
    from wmr_codegen.sim.scenario import check_reachable

    check_reachable(scenario, model.params, config, 1000.0)
    sources = feasibility.limit_sources(model.unmodeled, str(model.source), None if args.config is None else str(args.config),
                                        None, scenario)
    verdict = feasibility.check_before_run(scenario, model, config, unmodeled=model.unmodeled, allow=args.allow_infeasible,
                                           sources=sources)
    controller = build_controller(model, config)
    try:
        s = run_pil(model, controller, scenario, args.out, progress=lambda msg: print(f"pil: {msg} ...", file=sys.stderr),
                    opt=f"-{args.opt}", sensors=suite, seed=args.seed, feasibility=verdict)
    except RuntimeError as exc:  # QEMU died, or a build failed (a step the target refused ends the run: its status)
        print(f"wmr-codegen: pil stopped: {str(exc).splitlines()[0][:300]}", file=sys.stderr)
        return EXIT_RUN_FAILED
    print(f"target vs host float: max rel torque diff {s['max_rel_diff_vs_host_float']:.3g} "
          f"(abs {s['max_abs_diff_vs_host_float']:.3g} N m); vs CasADi double: abs {s['max_abs_diff_vs_casadi']:.3g} N m")
    print(f"instructions per step: mean {s['instructions_per_step_mean']:.0f}, max {s['instructions_per_step_max']:.0f}; "
          f"stack {s['stack_bytes_measured']} B measured, {s['stack_bytes_static']} B static; "
          f"controller text {s['controller_text_bytes']} B")
    if s["cut"] == "raw":
        print(f"estimator firmware on the target: {s['estimator_instructions_per_step_mean']:.0f} instructions per step (mean); "
              f"trajectory {s['max_abs_position_diff_vs_host_float'] * 1e3:.3g} mm from the host float loop")
    print(f"wrote {args.out / 'pil' / 'summary.json'} and {args.out / 'report.md'}")
    if s["status"] != "ok":
        print(verdict_line(f"pil {scenario.name}", s["status"], s["message"]), file=sys.stderr)
    return exit_status(s["status"])
