"""`wmr-codegen simulate`: one closed loop; summary.json, timeseries.csv and figures."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from wmr_codegen.cli.common import EXIT_CODES_HELP, exit_status, floats, name_arg, path_arg, tracking_bound_option, verdict_line
from wmr_codegen.errors import InputError
from wmr_codegen.sim.single import DEFAULT_RATE

# What `simulate` prints of summary.json: the error, and the torque judged as a motor would.
SUMMARY_KEYS_SHOWN = (
    "status", "message", "controller_impl", "steady_state_max_abs_e", "tracking_bound", "steady_state_peak_abs_tau",
    "steady_state_saturated_fraction", "steady_state_vd_capped_fraction", "tau_variation", "gain_drift", "clipped_fraction",
    "clipped_sign_changes_per_s", "peak_tau_commanded", "zeta1_min", "estimator_rms_position_error", "estimator_bound",
    "feasible", "wall_s",
)


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "simulate",
        help="run one closed loop and write summary.json, timeseries.csv and figures",
        description=(
            "Simulate the WMR of (5) under wheel slip with one controller. The sampled mode runs "
            "the controller step at --rate with a zero-order hold (the loop's definition, compiled once and "
            "cached); --controller-impl c or c-float runs the compiled C export in the loop instead; "
            "--sensors gives the firmware encoders, a gyro and pose fixes instead of the exact state; "
            "the continuous mode uses a CasADi integrator and stops, with a reason, if it stalls. "
            "The status in summary.json is ok only when the steady-state max|e| is within the tracking bound "
            "(--tracking-bound, default the scenario's); otherwise it says what happened, and one line on stderr "
            "says it too. A run that no controller within the robot's wheel-speed bound and torque limit can track "
            "under the slip is refused before it runs, unless --allow-infeasible."
        ),
        epilog=(
            "examples:\n"
            "  wmr-codegen simulate --scenario example1 --out runs/ex1\n"
            "  wmr-codegen simulate --scenario example2 --controller linear --tau-max 30 --out runs/ex2-lin\n"
            "  wmr-codegen simulate --scenario example1 --controller-impl c-float --out runs/sil\n"
            "  wmr-codegen simulate --sensors lab --tau-max 30 --out runs/lab   # encoders, gyro, motion capture, the EKF\n"
            "  wmr-codegen simulate --mode continuous --integrator cvodes --out runs/cont\n"
            "  wmr-codegen simulate --tracking-bound 0.25 --sensors field --tau-max 30 --out runs/field   # a looser bound\n\n"
            + EXIT_CODES_HELP
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--scenario", default="example1", type=name_arg, metavar="NAME|FILE", help="example1, example2, a packaged path (figure_eight, rounded_square, aisle_uturn) or a scenario TOML (default: example1)")
    p.add_argument("--controller", choices=("proposed", "linear", "world"), help="control law (default: the config's, proposed)")
    p.add_argument("--config", metavar="FILE", type=path_arg, help="controller TOML (default: packaged controller_smooth.toml, chatter-free under a limit; the paper's values are controller_paper.toml)")
    p.add_argument("--mode", choices=("sampled", "continuous"), default="sampled")
    p.add_argument("--integrator", choices=("cvodes", "idas", "rk", "collocation"), help="for --mode continuous (default cvodes)")
    p.add_argument("--controller-impl", choices=("casadi", "c", "c-float"), default="casadi", help="sampled mode: who computes the step")
    p.add_argument("--rate", type=float, metavar="HZ", help=f"controller rate (default {DEFAULT_RATE:g})")
    p.add_argument("--duration", type=float, metavar="S", help="override the scenario's duration")
    p.add_argument("--tau-max", type=float, metavar="NM", help="actuator limit in the plant, per wheel (0 = none; default: "
                   "the scenario's, else the robot's rated torque_limit)")
    p.add_argument("--sensors", default=None, type=name_arg, metavar="ideal|lab|field|field-dual|FILE",
                   help="what the firmware measures (default ideal: the exact state). lab: motion capture at 200 Hz, "
                        "4096-count encoders, a MEMS gyro; field: 20 Hz lidar/RTK fixes without heading, 1024-count "
                        "encoders; field-dual: the same with a dual-antenna heading (7 mrad); or a sensors TOML (copy wmr_codegen/data/sensors/lab.toml: every key of a raw suite "
                        "is required, 0 written out where there is none, e.g. heading_sigma = 0 for fixes without a "
                        "heading, latency = 0, bias = 0; an optional [faults] table adds outages and outliers, all five "
                        "of its keys given). Raw sensors also write sensor_log.csv, the frames the firmware saw, for 'replay'")
    p.add_argument("--estimator", choices=("ekf", "cv", "hold"), default=None,
                   help="what the firmware makes of raw sensors: ekf (default: the derived slip-aware EKF on the pose, "
                        "an observer on the wheel speeds), cv (a generic constant-velocity EKF instead, as "
                        "robot_localization models a robot) or hold (the last fix, differenced encoders: the baseline). "
                        "Raw sensors only: the ideal ones give the exact state, and --estimator with them is refused")
    p.add_argument("--tracking-bound", metavar="E|E1,E2",
                   help="m, at most 1: the steady-state max|e| (each component) within which the run is ok (default: the scenario's "
                        "tracking_bound, [0.025, 0.013] for both examples)")
    p.add_argument("--allow-infeasible", action="store_true",
                   help="run a scenario that no controller within the robot's limits can track (refused otherwise); "
                        "its status then says infeasible")
    p.add_argument("--out", type=path_arg, required=True, metavar="DIR")
    p.add_argument("--every", type=int, default=1, metavar="N",
                   help="write every Nth sample to timeseries.csv (default 1: every sample; summary.json and the figures always use every sample)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    g = p.add_argument_group("the plant and the run (sampled mode, casadi controller: the compiled parametric loop)")
    g.add_argument("--model", metavar="DIR", type=path_arg, help="a directory 'generate --params F --out DIR' wrote: plant and controller of that robot")
    g.add_argument("--params", metavar="FILE", type=path_arg, help="the plant's parameter table (Table 1 keys, and the optional friction, payload and motor keys of wmr_codegen/unmodeled.py); the controller keeps the model's, and derives v_max from motor_top_speed; ratings (top_speed, torque_limit) come from the model: the table may repeat them, not change them")
    g.add_argument("--slip-scale", type=float, metavar="K", help="factor on every slip signal of (31) (default 1; "
                   "sampled mode, any --controller-impl)")
    g.add_argument("--noise", metavar="P,H,V", help="white measurement noise std on the ideal sensors: position (m), heading (rad), wheel speeds (rad/s)")
    g.add_argument("--seed", type=int, metavar="N", help="seed of the measurement noise (default 0)")
    g.add_argument("--initial-pose", metavar="X,Y,THETA", help="override the scenario's initial pose (m, m, rad)")
    g.add_argument("--tau-dist", metavar="R,L", help="override the scenario's disturbance torque (N m)")
    g.add_argument("--backend", choices=("auto", "compiled", "sx"), default="auto",
                   help="compiled C (cached) or CasADi's SX virtual machine; auto falls back to sx without a C compiler")
    return p


def run(args: argparse.Namespace) -> int:
    import json

    from wmr_codegen.fsutil import check_output_dir, write_directory_atomically
    from wmr_codegen.interrupt import check
    from wmr_codegen.sim import limits
    from wmr_codegen.sim.results import write_run
    from wmr_codegen.sim.single import run_single

    rate = limits.finite_option(args.rate, "--rate", positive=True)
    duration = limits.finite_option(args.duration, "--duration", positive=True)
    tau_max = limits.finite_option(args.tau_max, "--tau-max", nonnegative=True)
    bound = tracking_bound_option(args.tracking_bound)
    check_output_dir(args.out, "simulate")
    if args.every < 1:
        raise InputError("command line", "--every", f"must be a whole number of at least 1 (got {args.every})")
    # Options that the chosen mode would silently ignore are refused instead.
    if args.mode == "continuous":
        for option, given in (("--controller-impl", args.controller_impl != "casadi"), ("--rate", args.rate is not None)):
            if given:
                raise InputError("command line", option, "applies to --mode sampled only (the continuous mode runs the CasADi law)")
    elif args.integrator is not None:
        raise InputError("command line", "--integrator", "applies to --mode continuous only")
    noise = floats(args.noise, 3, "--noise")
    pose, dist = floats(args.initial_pose, 3, "--initial-pose"), floats(args.tau_dist, 2, "--tau-dist")
    if noise is not None and min(noise) < 0:
        raise InputError("command line", "--noise", f"standard deviations must not be negative (got {args.noise!r})")
    limits.seed_option(args.seed, "command line", "--seed")
    if args.slip_scale is not None:
        limits.finite_option(args.slip_scale, "--slip-scale", nonnegative=True)
        if args.mode != "sampled":
            raise InputError("command line", "--slip-scale", "needs --mode sampled (any --controller-impl)")
    knobs = [name for name, v in (("--params", args.params), ("--noise", noise),
                                  ("--initial-pose", pose), ("--tau-dist", dist)) if v is not None]
    if knobs and (args.mode != "sampled" or args.controller_impl != "casadi"):
        raise InputError("command line", knobs[0], "needs --mode sampled with --controller-impl casadi (the parametric loop)")
    raw = args.sensors not in (None, "ideal")
    if raw and args.mode != "sampled":
        raise InputError("command line", "--sensors", "applies to --mode sampled only (the continuous mode has no samples to measure)")
    if raw and noise is not None:
        raise InputError("command line", "--noise", "white noise applies to the ideal sensors only; the suite models its own")
    if args.seed is not None and not raw and (args.mode != "sampled" or args.controller_impl != "casadi"):
        raise InputError("command line", "--seed", "needs --mode sampled with --controller-impl casadi, or --sensors other than ideal")

    def progress(f: float) -> None:
        check()  # between steps: a safe point to act on a swallowed signal
        print(f"\rsimulating ... {100 * f:5.1f} %", end="", file=sys.stderr)

    one = run_single(args.scenario, law=args.controller, config=args.config, mode=args.mode, integrator=args.integrator,
                     controller_impl=args.controller_impl, rate=rate, duration=duration, tau_max=tau_max, model=args.model,
                     params=args.params, slip_scale=args.slip_scale, noise=noise, seed=args.seed, initial_pose=pose,
                     tau_dist=dist, backend=args.backend, sensors=args.sensors, estimator=args.estimator, progress=progress,
                     tracking_bound=bound, allow_infeasible=args.allow_infeasible)
    print("", file=sys.stderr)
    res, scenario, config = one.result, one.scenario, one.config
    verdict: dict = {}
    title = f"{scenario.name}, {config.law}, {res.mode}"

    def fill(tmp_dir: Path) -> None:
        summary = write_run(res, scenario, tmp_dir, title, one.criteria, plots=not args.no_plots, every=args.every)
        verdict.update(status=summary["status"], message=summary["message"])
        inputs = {"scenario": scenario.source or scenario.name, "config": str(args.config or "packaged controller_smooth.toml"),
                  "controller": config.law, "mode": args.mode, "controller_impl": res.meta.get("controller_impl", "casadi"),
                  "params": None if args.params is None else str(args.params), "model": None if args.model is None else str(args.model),
                  "sensors": res.meta.get("sensors", "ideal"), "estimator": res.meta.get("estimator", "none")}
        (tmp_dir / "manifest.json").write_text(json.dumps({"generator": "wmr-codegen", "kind": "simulate", "inputs": inputs}, indent=2) + "\n")
        verdict["shown"] = {k: summary[k] for k in SUMMARY_KEYS_SHOWN}

    write_directory_atomically(args.out, fill, kind="simulate")
    print(json.dumps(verdict["shown"], indent=2))  # once the run is in place: a closed stdout cannot cost it
    if verdict["status"] != "ok":
        print(verdict_line(scenario.name, verdict["status"], verdict["message"]), file=sys.stderr)
    return exit_status(verdict["status"])
