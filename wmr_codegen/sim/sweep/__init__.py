"""Monte Carlo robustness sweeps of the compiled closed loop (`wmr-codegen sweep`, `wmr_codegen.sweep`).

spec.py reads SPEC.toml and draws the design; run.py runs it in chunks (CasADi
threads on one machine, Dask tasks on a cluster) and saves each chunk at once;
report.py writes report.md and the figures.
"""
from __future__ import annotations

import time
from pathlib import Path

from wmr_codegen.sim.sweep.spec import PACKAGED, Spec, load_spec

__all__ = ["sweep", "Spec", "load_spec", "PACKAGED"]


def sweep(spec: str | Path | Spec, out: str | Path | None = None, *, runs: int | None = None, workers: int | None = None,
          scheduler: str | None = None, threads: int | None = None, resume: bool = False, progress: bool = True,
          report: bool = True, on_chunk=None):
    """Run a sweep and return its results table (a pandas DataFrame, one row per closed loop).

    spec: a packaged name (robustness, postures), a SPEC.toml path or a Spec.
    out: the directory for chunks/, results.parquet, report.md and the figures
    (None: nothing is written). runs overrides the spec's run count. workers
    starts a Dask LocalCluster of that many processes; scheduler
    ("tcp://host:port") uses a running Dask cluster; neither runs on this
    machine with `threads` CasADi threads (default: every core). resume
    finishes a sweep in `out` that was interrupted, computing nothing twice.
    """
    from wmr_codegen.fsutil import write_file_atomically
    from wmr_codegen.sim.sweep.judge import load_model
    from wmr_codegen.sim.sweep.report import write_report
    from wmr_codegen.sim.sweep.run import RESULTS, execute, resolve_spec, success

    sp = resolve_spec(spec, runs)
    t0 = time.perf_counter()
    df, computed = execute(sp, Path(out) if out is not None else None, workers=workers, scheduler=scheduler,
                           threads=threads, resume=resume, progress=progress, on_chunk=on_chunk)
    df["success"] = success(df, sp)
    wall = time.perf_counter() - t0
    df.attrs.update({"spec": sp.to_json(), "computed_chunks": computed, "wall_s": wall})
    if out is not None:
        out = Path(out)
        import io

        buf = io.BytesIO()
        df.to_parquet(buf, index=False)
        write_file_atomically(out / RESULTS, buf.getvalue())
        if report:
            write_report(df, sp, out, load_model(sp.model).params, wall, computed)
    return df
