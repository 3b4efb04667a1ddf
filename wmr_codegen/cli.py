"""The `wmr-codegen` command line."""
from __future__ import annotations

import argparse
import re
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from wmr_codegen.errors import InputError
from wmr_codegen.interrupt import Terminated

EXIT_BAD_INPUT = 2
EXIT_STALE = 1
# What `simulate` prints of summary.json: the error, and the torque judged as a motor would.
SUMMARY_KEYS_SHOWN = (
    "status", "message", "controller_impl", "steady_state_max_abs_e", "steady_state_peak_abs_tau",
    "steady_state_saturated_fraction", "tau_variation", "gain_drift", "clipped_fraction",
    "clipped_sign_changes_per_s", "peak_tau_commanded", "zeta1_min", "wall_s",
)
DEFAULT_RATE = 1000.0


class _Parser(argparse.ArgumentParser):
    """argparse with the one-line error of every other bad input (exit 2, no usage dump)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        m = re.match(r"argument (\S+?)(?:/\S+)?: (.*)", message, re.S)
        key, reason = (m.group(1), m.group(2)) if m else (None, message)
        err = InputError("command line", key, f"{reason} (see '{self.prog} --help')")
        print(f"wmr-codegen: error: {err}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)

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
    p.add_argument("--config", metavar="FILE", type=Path, help="controller TOML for the C export (default: packaged controller_smooth.toml; the paper's values are controller_paper.toml)")
    p.add_argument("--out", metavar="DIR", type=Path, default=Path("generated"), help="output directory (default: ./generated)")
    p.add_argument("--check", action="store_true", help="do not write; exit 1 with a diff if DIR is stale")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    return p


@command("generate")(_add_generate)
def run_generate(args: argparse.Namespace) -> int:
    from wmr_codegen.controller.config import load_config
    from wmr_codegen.fsutil import GENERATE_KIND, check_output_dir
    from wmr_codegen.generate import render_all, stale_report, write_rendered
    from wmr_codegen.params import default_params_path, load_params

    params = load_params(args.params)
    config = load_config(args.config)
    if not args.check:
        check_output_dir(args.out, GENERATE_KIND)  # before the derivation, not after it
    rendered = render_all(params, config, source=str(args.params or default_params_path()))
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


def _add_simulate(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "simulate",
        help="run one closed loop and write summary.json, timeseries.csv and figures",
        description=(
            "Simulate the WMR of (5) under wheel slip with one controller. The sampled mode runs "
            "the controller step at --rate with a zero-order hold (the whole horizon is one CasADi "
            "call); --controller-impl c or c-float runs the compiled C export in the loop instead; "
            "the continuous mode uses a CasADi integrator and stops, with a reason, if it stalls."
        ),
        epilog=(
            "examples:\n"
            "  wmr-codegen simulate --scenario example1 --out runs/ex1\n"
            "  wmr-codegen simulate --scenario example2 --controller linear --tau-max 30 --out runs/ex2-lin\n"
            "  wmr-codegen simulate --scenario example1 --controller-impl c-float --out runs/sil\n"
            "  wmr-codegen simulate --mode continuous --integrator cvodes --out runs/cont"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--scenario", default="example1", metavar="NAME|FILE", help="example1, example2 or a scenario TOML (default: example1)")
    p.add_argument("--controller", choices=("proposed", "linear", "world"), help="control law (default: the config's, proposed)")
    p.add_argument("--config", metavar="FILE", type=Path, help="controller TOML (default: packaged controller_smooth.toml, chatter-free under a limit; the paper's values are controller_paper.toml)")
    p.add_argument("--mode", choices=("sampled", "continuous"), default="sampled")
    p.add_argument("--integrator", choices=("cvodes", "idas", "rk", "collocation"), help="for --mode continuous (default cvodes)")
    p.add_argument("--controller-impl", choices=("casadi", "c", "c-float"), default="casadi", help="sampled mode: who computes the step")
    p.add_argument("--rate", type=float, metavar="HZ", help=f"controller rate (default {DEFAULT_RATE:g})")
    p.add_argument("--duration", type=float, metavar="S", help="override the scenario's duration")
    p.add_argument("--tau-max", type=float, metavar="NM", help="actuator limit in the plant, per wheel (0 = none)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument("--every", type=int, default=1, metavar="N",
                   help="write every Nth sample to timeseries.csv (default 1: every sample; summary.json and the figures always use every sample)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    g = p.add_argument_group("the plant and the run (sampled mode, casadi controller: the compiled parametric loop)")
    g.add_argument("--model", metavar="DIR", type=Path, help="a directory 'generate --params F --out DIR' wrote: plant and controller of that robot")
    g.add_argument("--params", metavar="FILE", type=Path, help="the plant's parameter table (Table 1 keys); the controller keeps the model's")
    g.add_argument("--slip-scale", type=float, metavar="K", help="factor on every slip signal of (31) (default 1)")
    g.add_argument("--noise", metavar="P,H,V", help="measurement noise std: position (m), heading (rad), wheel speeds (rad/s)")
    g.add_argument("--seed", type=int, metavar="N", help="seed of the measurement noise (default 0)")
    g.add_argument("--initial-pose", metavar="X,Y,THETA", help="override the scenario's initial pose (m, m, rad)")
    g.add_argument("--tau-dist", metavar="R,L", help="override the scenario's disturbance torque (N m)")
    g.add_argument("--backend", choices=("auto", "compiled", "sx"), default="auto",
                   help="compiled C (cached) or CasADi's SX virtual machine; auto falls back to sx without a C compiler")
    return p


def _floats(text: str | None, n: int, option: str) -> tuple[float, ...] | None:
    """'a,b,c' -> n floats, or an InputError naming the option."""
    if text is None:
        return None
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != n or not all(v == v and abs(v) != float("inf") for v in vals):
        raise InputError("command line", option, f"must be {n} comma-separated numbers (got {text!r})")
    return vals


@command("simulate")(_add_simulate)
def run_simulate(args: argparse.Namespace) -> int:
    import json

    from wmr_codegen import Model
    from wmr_codegen.controller.config import load_config
    from wmr_codegen.controller.core import N_DIAG, build_controller
    from wmr_codegen.fsutil import check_output_dir, write_directory_atomically
    from wmr_codegen.sim import limits
    from wmr_codegen.sim.results import write_run
    from wmr_codegen.sim.runner import simulate_continuous
    from wmr_codegen.sim.scenario import check_reachable, load_scenario

    rate = limits.finite_option(args.rate, "--rate", positive=True)
    duration = limits.finite_option(args.duration, "--duration", positive=True)
    tau_max = limits.finite_option(args.tau_max, "--tau-max", nonnegative=True)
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
    noise = _floats(args.noise, 3, "--noise")
    pose, dist = _floats(args.initial_pose, 3, "--initial-pose"), _floats(args.tau_dist, 2, "--tau-dist")
    if noise is not None and min(noise) < 0:
        raise InputError("command line", "--noise", f"standard deviations must not be negative (got {args.noise!r})")
    limits.seed_option(args.seed, "command line", "--seed")
    knobs = [name for name, v in (("--params", args.params), ("--slip-scale", args.slip_scale), ("--noise", noise),
                                  ("--seed", args.seed), ("--initial-pose", pose), ("--tau-dist", dist)) if v is not None]
    if knobs and (args.mode != "sampled" or args.controller_impl != "casadi"):
        raise InputError("command line", knobs[0], "needs --mode sampled with --controller-impl casadi (the parametric loop)")
    scenario = load_scenario(args.scenario)
    own_duration = scenario.duration
    if duration is not None:
        scenario = scenario.replace(duration=duration, steady_state_from=min(scenario.steady_state_from, duration / 2))
    if tau_max is not None:
        scenario = scenario.replace(tau_max=tau_max)
    config = load_config(args.config)
    if args.controller:
        config = config.replace(law=args.controller)
    duration_from = limits.Source("command line", "--duration") if duration is not None else limits.Source(scenario.source, "duration")
    rate_from = limits.Source("command line", "--rate") if rate is not None else limits.Source("default", "--rate")
    rate = DEFAULT_RATE if rate is None else rate
    samples = limits.check_sample_count(scenario.duration, rate, args.mode, duration_from, rate_from, (own_duration, DEFAULT_RATE))
    model = Model.load(args.model)
    check_reachable(scenario, model.params, config, rate if args.mode == "sampled" else 1 / limits.CONTINUOUS_OUTPUT_DT)
    controller = build_controller(model, config)
    # The C runs keep a CasADi run beside the C one, to compare them; the sampled
    # runs go through CasADi's mapaccum, whose memory grows with the step's work vector.
    runs = 2 if args.mode == "sampled" and args.controller_impl != "casadi" else 1
    work = controller.step.sz_w() if args.mode == "sampled" else 0
    limits.check_memory(
        runs * samples, config.n_sigma, controller.n_mem, N_DIAG, limits.blame(duration_from, rate_from), step_work=work
    )
    from wmr_codegen.interrupt import check

    def progress(f: float) -> None:
        check()  # between steps: a safe point to act on a swallowed signal
        print(f"\rsimulating ... {100 * f:5.1f} %", end="", file=sys.stderr)

    if args.mode == "continuous":
        res = simulate_continuous(model, controller, scenario, integrator=args.integrator or "cvodes", output_dt=limits.CONTINUOUS_OUTPUT_DT, progress=progress)
    elif args.controller_impl == "casadi":
        from wmr_codegen.sim.compiled import RunInputs, run_one
        from wmr_codegen.sim.plant import plant_params

        run = RunInputs(params=plant_params(args.params, model) if args.params else None,
                        slip_scale=1.0 if args.slip_scale is None else args.slip_scale, noise=noise or (0.0, 0.0, 0.0),
                        seed=args.seed or 0, initial_pose=pose, tau_dist=dist)
        one = run_one(model, controller, scenario, run, rate=rate, backend=args.backend)
        res, scenario = one.result, one.scenario
    else:
        from wmr_codegen.sim.sil import simulate_c

        res = simulate_c(model, controller, scenario, args.controller_impl, rate=rate, progress=progress)
    print("", file=sys.stderr)
    res.meta["c"] = model.params["c"]
    title = f"{scenario.name}, {config.law}, {res.mode}"

    def fill(tmp_dir: Path) -> None:
        summary = write_run(res, scenario, tmp_dir, title, plots=not args.no_plots, every=args.every)
        inputs = {"scenario": scenario.source or scenario.name, "config": str(args.config or "packaged controller_smooth.toml"),
                  "controller": config.law, "mode": args.mode, "controller_impl": res.meta.get("controller_impl", "casadi"),
                  "params": None if args.params is None else str(args.params), "model": None if args.model is None else str(args.model)}
        (tmp_dir / "manifest.json").write_text(json.dumps({"generator": "wmr-codegen", "kind": "simulate", "inputs": inputs}, indent=2) + "\n")
        print(json.dumps({k: summary[k] for k in SUMMARY_KEYS_SHOWN}, indent=2))

    write_directory_atomically(args.out, fill, kind="simulate")
    return 0 if res.status == "ok" else 1


def _add_sweep(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "sweep",
        help="Monte Carlo robustness sweep of the compiled closed loop: results.parquet, report.md, figures",
        description=(
            "Run many closed loops of one scenario with one or more controllers, with the plant's parameters, "
            "slip, initial pose, disturbance, noise and actuator limit drawn from SPEC.toml by a seeded Sobol "
            "design. Each chunk of runs is saved as soon as it is done (chunks/*.parquet); --resume finishes an "
            "interrupted sweep without computing anything twice. One machine: CasADi threads; --workers N: a "
            "Dask LocalCluster; --scheduler ADDRESS: a running Dask cluster."
        ),
        epilog=(
            "examples:\n"
            "  wmr-codegen sweep --spec robustness --out sweeps/rob\n"
            "  wmr-codegen sweep --spec postures --runs 100 --out sweeps/post\n"
            "  wmr-codegen sweep --spec my_spec.toml --workers 2 --out sweeps/mine\n"
            "  wmr-codegen sweep --spec robustness --out sweeps/rob --resume      # after an interrupt"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--spec", required=True, metavar="robustness|postures|FILE", help="a packaged spec or a SPEC.toml")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument("--runs", type=int, metavar="N",
                   help="override the spec's number of runs (rounded up to whole design points: every point runs every controller)")
    p.add_argument("--workers", type=int, metavar="N", help="start a Dask LocalCluster of N worker processes")
    p.add_argument("--scheduler", metavar="ADDRESS", help="send the chunks to a running Dask scheduler (tcp://HOST:PORT)")
    p.add_argument("--threads", type=int, metavar="N", help="without Dask: CasADi threads (default: every core)")
    p.add_argument("--resume", action="store_true", help="finish the sweep in DIR; chunks already saved are not rerun")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


@command("sweep")(_add_sweep)
def run_sweep_cmd(args: argparse.Namespace) -> int:
    from wmr_codegen.sim.sweep import sweep

    for name in ("runs", "workers", "threads"):
        val = getattr(args, name)
        if val is not None and val < 1:
            raise InputError("command line", f"--{name}", f"must be at least 1 (got {val})")
    if args.workers is not None and args.scheduler:
        raise InputError("command line", "--workers", "give --workers (a local cluster) or --scheduler (a running one), not both")
    try:
        df = sweep(args.spec, args.out, runs=args.runs, workers=args.workers, scheduler=args.scheduler,
                   threads=args.threads, resume=args.resume, progress=not args.no_progress)
    except KeyboardInterrupt:
        print(f"wmr-codegen: interrupted; the chunks saved in {args.out} are kept. Finish with --resume", file=sys.stderr)
        return 130
    rates = df.groupby("controller", sort=False)["success"].mean()
    print(f"wrote {args.out / 'results.parquet'} and {args.out / 'report.md'}: {len(df)} runs, "
          f"{df.attrs['computed_chunks']} chunks computed in {df.attrs['wall_s']:.1f} s")
    for name, rate in rates.items():
        print(f"  {name:<24s} success {100 * rate:5.1f} %")
    return 0


def _add_reproduce(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "reproduce",
        help="the paper's Section 4: both examples, both comparisons, Fig. 14, a report",
        description=(
            "Run Example 1 (with the world-frame baseline) and Example 2 (with the linear [11] "
            "baseline), as printed and in the documented tuned configuration, plus Fig. 14 without "
            "boundary layers; write runs.json, report.md (paper vs measured) and the figures."
        ),
    )
    p.add_argument("--out", type=Path, default=Path("reproduce"), metavar="DIR", help="output directory (default: ./reproduce)")
    return p


@command("reproduce")(_add_reproduce)
def run_reproduce(args: argparse.Namespace) -> int:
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


def _add_pil(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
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
        epilog="example:\n  wmr-codegen pil --scenario example1 --duration 2 --out runs/pil",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--scenario", default="example1", metavar="NAME|FILE", help="example1, example2 or a scenario TOML (default: example1)")
    p.add_argument("--config", metavar="FILE", type=Path, help="controller TOML (default: packaged)")
    p.add_argument("--duration", type=float, metavar="S", help="override the scenario's duration")
    p.add_argument("--opt", choices=("O2", "Os"), default="O2",
                   help="target optimisation: O2 (default: fewer instructions, less stack) or Os (less text)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    return p


@command("pil")(_add_pil)
def run_pil_cmd(args: argparse.Namespace) -> int:
    import math

    from wmr_codegen import Model
    from wmr_codegen.controller.config import load_config
    from wmr_codegen.controller.core import build_controller
    from wmr_codegen.pil.run import run_pil
    from wmr_codegen.pil.toolchain import require_tools
    from wmr_codegen.sim.scenario import load_scenario

    if args.duration is not None and not (math.isfinite(args.duration) and 1e-3 <= args.duration <= 3600):
        raise InputError("command line", "--duration", f"must be between 0.001 and 3600 s (got {args.duration})")
    from wmr_codegen.fsutil import is_ours

    require_tools()
    if not is_ours(args.out):  # say so before a long run, not after it
        raise InputError(str(args.out), None, "exists and is not a wmr-codegen output directory; refusing to replace it")
    scenario = load_scenario(args.scenario)
    if args.duration:
        scenario = scenario.replace(duration=args.duration, steady_state_from=min(scenario.steady_state_from, args.duration / 2))
    model = Model.load()
    controller = build_controller(model, load_config(args.config))
    try:
        s = run_pil(model, controller, scenario, args.out, progress=lambda msg: print(f"pil: {msg} ...", file=sys.stderr), opt=f"-{args.opt}")
    except RuntimeError as exc:  # the target refused a step, QEMU died, or a build failed
        print(f"wmr-codegen: pil stopped: {str(exc).splitlines()[0][:300]}", file=sys.stderr)
        return 1
    print(f"target vs host float: max rel torque diff {s['max_rel_diff_vs_host_float']:.3g} "
          f"(abs {s['max_abs_diff_vs_host_float']:.3g} N m); vs CasADi double: abs {s['max_abs_diff_vs_casadi']:.3g} N m")
    print(f"instructions per step: mean {s['instructions_per_step_mean']:.0f}, max {s['instructions_per_step_max']:.0f}; "
          f"stack {s['stack_bytes_measured']} B measured, {s['stack_bytes_static']} B static; "
          f"controller text {s['controller_text_bytes']} B")
    print(f"wrote {args.out / 'pil' / 'summary.json'} and {args.out / 'report.md'}")
    return 0 if s["status"] == "ok" else 1


def build_parser() -> argparse.ArgumentParser:
    from wmr_codegen import __version__

    parser = _Parser(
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
    """Run one command. Bad input: one line on stderr, exit 2. SIGINT and SIGTERM
    unwind like an exception (exit 130 and 143), so temporary directories go and
    earlier output stays."""
    from wmr_codegen import interrupt

    with interrupt.terminate_as_interrupt():
        try:
            parser = build_parser()
            args = parser.parse_args(argv)
            code = _COMMANDS[args.command][1](args)
            interrupt.check()  # a signal whose exception a C extension swallowed
            return code
        except InputError as exc:
            print(f"wmr-codegen: error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        except SystemExit:
            raise
        except BaseException as exc:  # noqa: BLE001 - sorted out below, or raised again
            signum = exc.signum if isinstance(exc, Terminated) else interrupt.received()
            if signum is None and isinstance(exc, KeyboardInterrupt):
                signum = signal.SIGINT
            if signum is not None:
                what = "interrupted" if signum == signal.SIGINT else f"terminated ({signal.Signals(signum).name})"
                print(f"\nwmr-codegen: {what}", file=sys.stderr)
                return 128 + signum
            if isinstance(exc, MemoryError):
                print("wmr-codegen: error: out of memory", file=sys.stderr)
                return 1
            from wmr_codegen.cbuild import CompileError

            if isinstance(exc, CompileError):
                # The machine, not the input: no compiler, or the export does not build.
                print(f"wmr-codegen: error: the C controller could not be built: {exc}", file=sys.stderr)
                return 1
            raise


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
