"""`wmr-codegen pil`: processor in the loop, the float32 controller on an emulated Cortex-M4F."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from wmr_codegen.cli.common import (EXIT_CODES_HELP, EXIT_RUN_FAILED, exit_status, name_arg, path_arg, tracking_bound_option,
                                    verdict_line)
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
        epilog=("examples:\n  wmr-codegen pil --scenario example1 --duration 2 --out runs/pil\n"
                "  wmr-codegen pil --model build/my_robot --sensors lab --duration 2 --out runs/pil-mine\n\n" + EXIT_CODES_HELP),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--scenario", default="example1", type=name_arg, metavar="NAME|FILE", help="example1, example2, a packaged path (figure_eight, rounded_square, aisle_uturn) or a scenario TOML (default: example1)")
    p.add_argument("--config", metavar="FILE", type=path_arg, help="controller TOML (default: packaged)")
    p.add_argument("--duration", type=float, metavar="S", help="override the scenario's duration")
    p.add_argument("--opt", choices=("O2", "Os"), default="O2",
                   help="target optimisation: O2 (default: fewer instructions, less stack) or Os (less text)")
    p.add_argument("--sensors", default=None, type=name_arg, metavar="ideal|lab|field|field-dual|FILE",
                   help="what the firmware measures (default ideal; see 'wmr-codegen simulate --help': in a sensors TOML "
                        "every key of a raw suite is required); with raw sensors the target runs the estimator firmware "
                        "(slip-aware EKF) before the controller")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the sensors' draws (default 0)")
    p.add_argument("--model", metavar="DIR", type=path_arg, help="a directory 'generate --params F --out DIR' wrote: the robot "
                   "(plant, controller and its ratings; default: the packaged Table 1 robot)")
    p.add_argument("--tau-max", type=float, metavar="NM", help="actuator limit in the plant, per wheel (0 = none; default: "
                   "the scenario's, else the robot's rated torque_limit)")
    p.add_argument("--slip-scale", type=float, metavar="K", help="factor on every slip signal of (31) (default 1)")
    p.add_argument("--tracking-bound", metavar="E|E1,E2",
                   help="m, at most 1: the steady-state max|e| within which the target's loop is ok (default: the scenario's)")
    p.add_argument("--allow-infeasible", action="store_true",
                   help="run a scenario that no controller within the robot's limits can track (refused otherwise)")
    p.add_argument("--out", type=path_arg, required=True, metavar="DIR")
    return p


def run(args: argparse.Namespace) -> int:
    import math

    from wmr_codegen.controller.config import load_config
    from wmr_codegen.controller.core import build_controller
    from wmr_codegen.fsutil import PIL_KIND, check_output_dir
    from wmr_codegen.model import Model
    from wmr_codegen.pil.run import run_pil
    from wmr_codegen.pil.toolchain import require_tools
    from wmr_codegen.sensors.suite import load_suite
    from wmr_codegen.sim.scenario import load_scenario

    # Before the tools, the build and QEMU: the checks of every other command (a path that cannot be
    # written, another command's output), not a refusal after seconds of emulation.
    check_output_dir(args.out, PIL_KIND)
    if args.duration is not None and not (math.isfinite(args.duration) and 1e-3 <= args.duration <= 3600):
        raise InputError("command line", "--duration", f"must be between 0.001 and 3600 s (got {args.duration})")
    require_tools()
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
    from wmr_codegen.controller.robot import for_robot
    from wmr_codegen.sim import feasibility, limits
    from wmr_codegen.sim.scenario import check_reachable, time_scenario

    tau_max = limits.finite_option(args.tau_max, "--tau-max", nonnegative=True)
    slip_scale = limits.finite_option(args.slip_scale, "--slip-scale", nonnegative=True)
    slip_scale = 1.0 if slip_scale is None else slip_scale
    model = Model.load(args.model)
    if model.unmodeled:  # the PIL loop is the plain one, as SIL's
        raise InputError(str(model.source), next(iter(model.unmodeled)), "unmodeled dynamics need 'simulate' with "
                         "--controller-impl casadi (the parametric loop's unmodeled variant)")
    rated_torque = tau_max is None and not scenario.tau_max  # the limit is the robot's rating
    scenario = scenario.replace(tau_max=tau_max if tau_max is not None else scenario.tau_max or model.ratings.plant_torque_limit)
    config = for_robot(load_config(args.config), model)
    if not suite.ideal:  # the firmware's wheel observer runs on the target at pil's 1 kHz
        from wmr_codegen.controller.config import default_config_path
        from wmr_codegen.estimator.settings import check_wheel_bandwidth

        check_wheel_bandwidth(config.wheel_bandwidth, 1000.0, str(args.config or default_config_path()), "pil's rate")
    scenario = time_scenario(scenario, model, config)  # a path, timed for the robot
    check_reachable(scenario, model.params, config, 1000.0)
    sources = feasibility.limit_sources(model.unmodeled, str(model.source), None if args.config is None else str(args.config),
                                        "--tau-max" if tau_max is not None else
                                        feasibility.rated_torque_source(model) if rated_torque else None, scenario)
    verdict = feasibility.check_before_run(scenario, model, config, slip_scale=slip_scale, unmodeled=model.unmodeled,
                                           allow=args.allow_infeasible, sources=sources)
    controller = build_controller(model, config)
    try:
        s = run_pil(model, controller, scenario, args.out, progress=lambda msg: print(f"pil: {msg} ...", file=sys.stderr),
                    opt=f"-{args.opt}", sensors=suite, seed=args.seed, slip_scale=slip_scale, feasibility=verdict)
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
