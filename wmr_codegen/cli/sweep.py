"""`wmr-codegen sweep`: a Monte Carlo robustness sweep of the compiled closed loop."""
from __future__ import annotations

import argparse
import os
from pathlib import Path

from wmr_codegen.cli.common import name_arg, path_arg
from wmr_codegen.errors import InputError


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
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
    p.add_argument("--spec", required=True, type=name_arg, metavar="robustness|postures|FILE", help="a packaged spec or a SPEC.toml")
    p.add_argument("--out", type=path_arg, required=True, metavar="DIR")
    p.add_argument("--runs", type=int, metavar="N",
                   help="override the spec's number of runs (rounded up to whole design points: every point runs every controller)")
    p.add_argument("--workers", type=int, metavar="N", help="start a Dask LocalCluster of N worker processes")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="send the chunks to a running Dask scheduler (tcp://HOST:PORT); refused if none answers within 5 s")
    p.add_argument("--threads", type=int, metavar="N", help="without Dask: CasADi threads (default: every core)")
    p.add_argument("--resume", action="store_true", help="finish the sweep in DIR; chunks already saved are not rerun")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def run(args: argparse.Namespace) -> int:
    from wmr_codegen import interrupt
    from wmr_codegen.sim.sweep import sweep
    from wmr_codegen.sim.sweep.run import MANIFEST

    for name in ("runs", "workers", "threads"):
        val = getattr(args, name)
        if val is not None and val < 1:
            raise InputError("command line", f"--{name}", f"must be at least 1 (got {val})")
    cores = os.cpu_count() or 1
    if args.workers is not None and args.workers > 4 * cores:  # a LocalCluster on this machine; more only queue
        raise InputError("command line", "--workers", f"must be at most 4 x the {cores} cores of this machine, {4 * cores} "
                         f"(got {args.workers}); a larger cluster is a --scheduler")
    if args.workers is not None and args.scheduler:
        raise InputError("command line", "--workers", "give --workers (a local cluster) or --scheduler (a running one), not both")
    try:
        df = sweep(args.spec, args.out, runs=args.runs, workers=args.workers, scheduler=args.scheduler,
                   threads=args.threads, resume=args.resume, progress=not args.no_progress)
    except BaseException as exc:
        # main() reports the signal, on one line; this says what is kept. A signal whose exception
        # a C extension turned into another one counts too (interrupt.received()).
        stopped = isinstance(exc, KeyboardInterrupt) or interrupt.received() is not None
        if stopped and os.path.isfile(args.out / MANIFEST):
            exc.add_note(f"the chunks saved in {args.out} are kept; finish with --resume")
        raise
    groups = df.groupby("controller", sort=False)
    rates, tracks = groups["success"].mean(), groups["status"].apply(lambda s: (s == "ok").mean())
    print(f"wrote {args.out / 'results.parquet'} and {args.out / 'report.md'}: {len(df)} runs, "
          f"{df.attrs['computed_chunks']} chunks computed in {df.attrs['wall_s']:.1f} s")
    for name, rate in rates.items():
        print(f"  {name:<24s} success {100 * rate:5.1f} %, status ok (tracks) {100 * tracks[name]:5.1f} %")
    return 0
