"""`wmr-codegen tune`: search the controller's knobs for a robot, sensors and bounds; certify the result."""
from __future__ import annotations

import argparse
import os
from pathlib import Path

from wmr_codegen.errors import InputError


def _range(text: str, key: str) -> tuple[float, float]:
    """LO:HI (or one number, the same as N:N: held fixed) of the command line, LO <= HI, non-negative."""
    import math

    parts = text.split(":")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise InputError("command line", key, f"must be LO:HI or a number (got {text!r})") from None
    if len(vals) not in (1, 2) or not all(math.isfinite(v) and v >= 0 for v in vals) or vals[0] > vals[-1]:
        raise InputError("command line", key, f"must be LO:HI with 0 <= LO <= HI (got {text!r})")
    return vals[0], vals[-1]


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "tune",
        help="search the controller's knobs for a robot, sensors and bounds; write tuned.toml, its certificate and a report",
        description=(
            "Maximise the normalised margin to the bounds (1 - figure/bound, each run's worst over the bounds; by default "
            "the mean over the attainable runs of a robustness set, clipped to [-1, --target]; --objective worst: the worst "
            "run) over the controller's knobs, with Optuna "
            "(CMA-ES or TPE), every trial a sweep of the compiled loop with the knobs as run-time inputs. Then a fresh "
            "sweep of the tuned file with another seed (the certificate, a plain `sweep` of certificate.toml) and "
            "report.md. --resume continues an interrupted search (no finished trial runs twice)."
        ),
        epilog=(
            "examples:\n"
            "  wmr-codegen tune --start controller_paper.toml --sensors lab --bounds lab --out tune/lab\n"
            "  wmr-codegen tune --robot agv.toml --bounds lab --trials 300 --out tune/agv\n"
            "  wmr-codegen tune --sensors field --bounds field --compare controller_field.toml --out tune/field\n"
            "  wmr-codegen tune ... --out tune/lab --resume          # after an interrupt"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument("--robot", metavar="DIR|TABLE", help="a directory `generate` wrote, or a robot table (default: Table 1)")
    p.add_argument("--sensors", default="lab", metavar="ideal|lab|field|FILE", help="the sensor suite (default: lab)")
    p.add_argument("--estimator", default="ekf", choices=("ekf",), help="the firmware's estimator (default: ekf)")
    p.add_argument("--scenario", action="append", metavar="NAME|FILE", help="a scenario (repeat for several; default: example1 and example2)")
    p.add_argument("--rate", type=float, default=1000.0, help="control rate, Hz (default: 1000)")
    p.add_argument("--tau-max", type=float, metavar="N_M", help="torque limit per wheel (default: the robot's rated torque_limit)")
    p.add_argument("--bounds", default="lab", metavar="ideal|lab|field|FILE", help="the bounds to meet (default: lab)")
    p.add_argument("--max-clipped", type=float, default=0.01, metavar="SHARE",
                   help="and at most this share of a run's samples clipped, the transient too (default: 0.01; 1: no such bound)")
    p.add_argument("--start", metavar="FILE", help="the start configuration (default: the packaged default)")
    p.add_argument("--mass", default="0.7:1.3", metavar="LO:HI", help="factors on m_c and m_w; one number (or LO = HI) holds it fixed (default: 0.7:1.3)")
    p.add_argument("--inertia", default="0.7:1.3", metavar="LO:HI", help="factors on I_c and I_w; one number (or LO = HI) holds it fixed (default: 0.7:1.3)")
    p.add_argument("--slip", default="0:1.25", metavar="LO:HI", help="slip scales on (31); one number (or LO = HI) holds it fixed (default: 0:1.25)")
    p.add_argument("--points", type=int, default=12, metavar="N", help="design points of the search's set a scenario (default: 12)")
    p.add_argument("--seed", type=int, default=0, help="of the search's design and of the sampler (default: 0)")
    p.add_argument("--trials", type=int, default=150, metavar="N", help="the budget in trials (default: 150)")
    p.add_argument("--timeout", type=float, metavar="MIN", help="and at most this many minutes of search")
    p.add_argument("--objective", default="clipped", choices=("clipped", "bounds", "worst"),
                   help="clipped (default): the mean of the runs' margins clipped to [-1, --target]; bounds: the mean over the "
                   "runs and every bound, clipped to [-3, --target] (for bounds out of reach); worst: the worst run's margin")
    p.add_argument("--target", type=float, default=0.1, metavar="MARGIN",
                   help="the margin inside every bound a run is to have, the clipped objective's top (default: 0.1)")
    p.add_argument("--sampler", default="cmaes", choices=("cmaes", "tpe"), help="Optuna's sampler (default: cmaes)")
    p.add_argument("--knobs", metavar="A,B,...", help="search only these knobs (default: all of wmr_codegen.tune.space.SPACE)")
    p.add_argument("--certificate-runs", type=int, default=512, metavar="N", help="runs of the certificate (default: 512, at least 500)")
    p.add_argument("--certificate-seed", type=int, metavar="N", help="its design's seed (default: --seed + 1)")
    p.add_argument("--compare", action="append", default=[], metavar="FILE", help="another controller TOML the certificate also runs")
    p.add_argument("--duration", type=float, metavar="S", help="override the scenarios' duration")
    p.add_argument("--threads", type=int, metavar="N", help="without Dask: threads (default: every core)")
    p.add_argument("--workers", type=int, metavar="N", help="a Dask LocalCluster of N processes")
    p.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler (tcp://HOST:PORT)")
    p.add_argument("--resume", action="store_true", help="continue the search in DIR")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def run(args: argparse.Namespace) -> int:
    from wmr_codegen.controller.config import data_path
    from wmr_codegen.tune import Request, tune

    for name in ("points", "trials", "threads", "workers"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise InputError("command line", f"--{name}", f"must be at least 1 (got {v})")
    if args.certificate_runs < 500:
        raise InputError("command line", "--certificate-runs", f"a certificate has at least 500 runs (got {args.certificate_runs})")
    if not 0 <= args.max_clipped <= 1:
        raise InputError("command line", "--max-clipped", f"must be from 0 to 1 (got {args.max_clipped})")
    if not 0 < args.target < 1:
        raise InputError("command line", "--target", f"must be between 0 and 1 (got {args.target})")
    if args.timeout is not None and not args.timeout > 0:
        raise InputError("command line", "--timeout", f"must be positive (got {args.timeout})")
    if not args.rate > 0:
        raise InputError("command line", "--rate", f"must be positive (got {args.rate})")
    if args.tau_max is not None and not args.tau_max > 0:
        raise InputError("command line", "--tau-max", f"must be positive (got {args.tau_max})")
    start = args.start
    if start is not None and not os.path.exists(start) and data_path(start).exists():
        start = str(data_path(start))  # a packaged configuration by name
    compare = []
    for c in args.compare:
        compare.append(c if os.path.exists(c) or not data_path(c).exists() else str(data_path(c)))
    req = Request(robot=args.robot, scenarios=tuple(args.scenario or ("example1", "example2")), sensors=args.sensors,
                  estimator=args.estimator, rate=args.rate, tau_max=args.tau_max, bounds=args.bounds, start=start,
                  mass=_range(args.mass, "--mass"), inertia=_range(args.inertia, "--inertia"), slip=_range(args.slip, "--slip"),
                  points=args.points, seed=args.seed, trials=args.trials, timeout_min=args.timeout, sampler=args.sampler,
                  certificate_runs=args.certificate_runs, certificate_seed=args.certificate_seed,
                  knobs=None if args.knobs is None else tuple(args.knobs.split(",")), compare=tuple(compare), duration=args.duration, objective=args.objective,
                  target=args.target, max_clipped=None if args.max_clipped >= 1 else args.max_clipped)
    facts = tune(req, args.out, resume=args.resume, progress=not args.no_progress, threads=args.threads, workers=args.workers,
                 scheduler=args.scheduler)
    c = facts["certificate"]["tuned"]
    print(f"wrote {args.out / 'tuned.toml'} and {args.out / 'report.md'}: {facts['trials']} trials, best worst margin "
          f"{facts['best']['worst']:+.4f}; certificate {c['runs']} runs, {c['feasible']} feasible, "
          f"{100 * c['success_feasible']:.1f} % of them within every bound")
    return 0
