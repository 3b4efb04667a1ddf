"""Running a sweep: chunks of runs on CasADi threads or as Dask tasks, each chunk saved at once.

A chunk is `spec.chunk` consecutive design points run with one controller. It is the unit of work
(one `ClosedLoop.run_metrics` call, one Dask task) and of saving (one Parquet file under chunks/,
written through a temporary file and renamed, so that an interrupt never leaves half a chunk).
`--resume` skips every chunk whose file exists; nothing is computed twice.
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wmr_codegen.errors import InputError
from wmr_codegen.fsutil import check_resumable_output, missing_parents, write_file_atomically
from wmr_codegen.interrupt import check as check_signals
from wmr_codegen.interrupt import signals_blocked
from wmr_codegen.sim.sweep.checks import check_design_rows, check_saved_chunks
from wmr_codegen.sim.sweep.cluster import CONNECT_TIMEOUT_S, _dask_client, _run_dask  # noqa: F401 (CONNECT_TIMEOUT_S: this module's API)
from wmr_codegen.sim.sweep.judge import feasibility_columns, load_model, resolve_spec, status_bound, success  # noqa: F401 (this module's API)
from wmr_codegen.sim.sweep.dists import timing_tau_max
from wmr_codegen.sim.sweep.spec import DIST_KEYS, NOISE_KEYS, POSE_KEYS, Spec, design, row_sensors

CHUNKS = "chunks"
RESULTS = "results.parquet"
MANIFEST = "manifest.json"
# Run-samples a thread computes between two checks for a signal within a chunk: about a second
# (0.14 us each on the 2-core machine of DECISIONS section 10), and so many that the fixed cost
# of a call (about 3 runs' worth) is 1 %. The packaged specs' chunks take one call.
SAFE_POINT_RUN_SAMPLES = 10_000_000
# List-valued summary figures become two columns: e per component, torques per wheel.
_PAIR_SUFFIX = {"steady_state_max_abs_e": ("1", "2"), "rms_e": ("1", "2"), "tracking_bound": ("1", "2")}


@dataclass(frozen=True)
class ChunkTask:
    """Everything a worker needs to run one chunk; plain data, so that Dask can ship it."""

    spec: dict  # Spec.to_json()
    controller: int
    start: int
    stop: int
    rows: dict  # design column -> values of the points start..stop-1
    scenario: int = 0  # index into the spec's scenarios (a spec with several runs every point in each)

    @property
    def name(self) -> str:
        if len(self.spec.get("scenarios", ())) > 1:
            return f"chunk-c{self.controller}-s{self.scenario}-p{self.start:07d}.parquet"
        return f"chunk-c{self.controller}-p{self.start:07d}.parquet"

    @property
    def size(self) -> int:
        return self.stop - self.start


_SETUP: dict = {}
_KNOB_LOOPS: dict = {}  # (structure, spec, scenario) -> the loop of a spec with knobs
_MAX_SETUPS = 256




def knobs_structure(cfg, knobs):
    from wmr_codegen.controller.knobs import structure_key

    return structure_key(cfg, knobs)


def scenario_of(spec: dict, index: int) -> str:
    """The spec's scenario `index` (a packaged name or an absolute path)."""
    return spec["scenarios"][index] if len(spec.get("scenarios", ())) > 1 else spec["scenario"]


def _setup(spec: dict, controller: int, scenario: int = 0):
    """(model, controller, scenario, ClosedLoop) of one spec controller, built once per process.

    With unmodeled dynamics in the spec or the model, the loop is the unmodeled variant and the
    controller's normalized keys are resolved on the model's robot (its ratings, or an old table's
    motor_top_speed, swept or not: controller/robot.py)."""
    from wmr_codegen import unmodeled as um
    from wmr_codegen.controller.config import load_config
    from wmr_codegen.controller.core import build_controller
    from wmr_codegen.sim.compiled import closed_loop
    from wmr_codegen.sim.scenario import load_scenario

    key = (json.dumps({k: spec.get(k) for k in ("scenario", "model", "duration", "rate", "sensors", "factors", "success",
                                                "tracking_bound", "knobs")}, sort_keys=True),
           json.dumps(spec["controllers"][controller], sort_keys=True), scenario_of(spec, scenario))
    if len(_SETUP) > _MAX_SETUPS:  # a search makes a controller per trial; the loops stay cached (closed_loop)
        _SETUP.clear()
    if key not in _SETUP:
        model = load_model(spec["model"])
        c = spec["controllers"][controller]
        cfg = load_config(c["config"])
        if c.get("law"):
            cfg = cfg.replace(law=c["law"])
        swept = {k: v for k, v in spec.get("factors", {}).items() if k in um.KEYS}
        nominal = {**model.unmodeled, **({"motor_top_speed": swept["motor_top_speed"]} if "motor_top_speed" in swept else {})}
        from wmr_codegen.controller.robot import for_robot

        cfg = for_robot(cfg, model, unmodeled=nominal)  # normalized keys in the robot's units
        sc = load_scenario(scenario_of(spec, scenario)).replace(tracking_bound=status_bound(spec))
        if spec.get("duration"):
            sc = sc.replace(duration=spec["duration"], steady_state_from=min(sc.steady_state_from, spec["duration"] / 2))
        from wmr_codegen.sensors.suite import load_suite

        suite = load_suite(spec.get("sensors"))
        from wmr_codegen.sim.scenario import time_scenario

        sc = time_scenario(sc.replace(tau_max=timing_tau_max(spec, sc.tau_max)), model, cfg)
        knobs = tuple(spec.get("knobs", ()))
        loop_key = (json.dumps(knobs_structure(cfg, knobs), sort_keys=True) if knobs else None, key[0], key[2])
        if knobs and loop_key in _KNOB_LOOPS:  # this structure's loop is built: only the numbers differ
            ctl = dataclasses.replace(_KNOB_LOOPS[loop_key].controller, config=cfg)
        else:
            ctl = build_controller(model, cfg, knobs)
        loop = closed_loop(model, ctl, sc, rate=spec["rate"], sensors=suite, unmodeled=bool(swept or model.unmodeled))
        if knobs:
            _KNOB_LOOPS[loop_key] = loop
        _SETUP[key] = (model, ctl, sc, loop)
    return _SETUP[key]


def run_inputs(model, scenario, row: dict, suite=None):
    """The RunInputs of one design row (factors on the model's parameters, absolute pose, ...);
    suite: the spec's raw SensorSuite, whose numbers the row's sensors_<table>_<key> columns replace."""
    from wmr_codegen.sim.compiled import RunInputs

    params = {k: model.params[k] * float(row[f"{k}_factor"]) for k in model.params if f"{k}_factor" in row}
    pose = tuple(float(row.get(f"initial_pose_{k}", v)) for k, v in zip(POSE_KEYS, scenario.initial_pose))
    dist = tuple(float(row.get(f"tau_dist_{k}", v)) for k, v in zip(DIST_KEYS, scenario.tau_dist))
    noise = tuple(float(row.get(f"noise_{k}", 0.0)) for k in NOISE_KEYS)
    from wmr_codegen.unmodeled import KEYS

    drawn = {k: float(row[k]) for k in KEYS if k in row}  # absolute values (vary.unmodeled)
    unmodeled = {**model.unmodeled, **drawn} if drawn else None
    return RunInputs(params=params or None, slip_scale=float(row.get("slip_scale", 1.0)), tau_dist=dist, noise=noise,
                     seed=int(row["seed"]), initial_pose=pose, tau_max=float(row.get("tau_max", scenario.tau_max or model.ratings.plant_torque_limit)),
                     unmodeled=unmodeled, sensors=row_sensors(row, suite))


def flatten(figures: dict) -> dict:
    """summary figures -> one flat row: [a, b] becomes key_1, key_2 (e) or key_R, key_L (torques)."""
    out = {}
    for k, v in figures.items():
        if isinstance(v, list):
            a, b = _PAIR_SUFFIX.get(k, ("R", "L"))
            out[f"{k}_{a}"], out[f"{k}_{b}"] = (np.nan if x is None else float(x) for x in v)
        elif v is None:
            out[k] = np.nan
        else:
            out[k] = v
    return out


_PAIRED = ("steady_state_max_abs_e", "rms_e", "peak_tau", "steady_state_peak_abs_tau", "tau_variation",
           "clipped_sign_changes_per_s", "steady_state_sign_changes_per_s")


def run_chunk(task: ChunkTask, threads: int = 1):
    """The rows of one chunk: its inputs (as drawn and as resolved), status and figures."""
    import pandas as pd

    model, ctl, sc, loop = _setup(task.spec, task.controller, task.scenario)
    n = task.size
    rows = [{k: task.rows[k][i] for k in task.rows} for i in range(n)]
    runs = [run_inputs(model, sc, r, loop.sensors) for r in rows]
    if task.spec.get("knobs"):  # the controller's numbers go in at run time (one loop for the structure)
        runs = [dataclasses.replace(r, controller=ctl.config) for r in runs]
    # A long chunk runs in several calls, each a safe point for a signal; a lane's result does not
    # depend on its neighbours, so the figures are the same.
    # Each row is judged as simulate judges a run (sim.verdict): the spec's tracking bound, the
    # robot's limits, its sensors, and the feasibility assessed before it.
    feasible, verdicts = feasibility_columns(model, ctl, sc, runs, with_verdicts=True)
    criteria = [loop.criteria(r, v) for r, v in zip(runs, verdicts)]
    vectors = max(1, SAFE_POINT_RUN_SAMPLES // max(1, loop.n * loop.lanes))
    step = vectors * loop.lanes * max(1, threads)
    figures: list[dict] = []
    for i in range(0, n, step):
        figures += loop.run_metrics(runs[i:i + step], threads=threads, criteria=criteria[i:i + step])
        check_signals()
    n_sc = max(1, len(task.spec.get("scenarios", ())))
    points = math.ceil(task.spec["runs"] / (len(task.spec["controllers"]) * n_sc))
    records = []
    for i, (row, run, fig) in enumerate(zip(rows, runs, figures)):
        point = task.start + i
        rec = {"run_id": (task.controller * n_sc + task.scenario) * points + point, "point": point,
               "controller": task.spec["controllers"][task.controller]["name"], **row,
               **({"scenario": scenario_of(task.spec, task.scenario)} if n_sc > 1 else {}), **feasible[i],
               "x0": run.initial_pose[0], "y0": run.initial_pose[1], "theta0": run.initial_pose[2],
               "tau_max_applied": run.tau_max, "tau_dist_R_applied": run.tau_dist[0], "tau_dist_L_applied": run.tau_dist[1],
               "backend": loop.backend}
        for name in _PAIRED:
            fig.setdefault(name, None)
            if fig[name] is None:
                fig[name] = [None, None]
        rec.update(flatten({k: v for k, v in fig.items()}))
        records.append(rec)
    df = pd.DataFrame.from_records(records)
    for name in _PAIRED:
        for col in [c for c in df.columns if c.startswith(name + "_")]:
            df[col] = df[col].astype(float)
    return df


def tasks(spec: Spec) -> list[ChunkTask]:
    """The chunks, the controllers of the same points one after the other: they draw the same sensor
    noise (a paired comparison), which the loop then draws once (compiled._DRAWS)."""
    cols = design(spec)
    sj = spec.to_json()
    out = []
    for start in range(0, spec.points, spec.chunk):
        stop = min(start + spec.chunk, spec.points)
        for s in range(max(1, len(spec.scenarios))):  # every point in every scenario: the same robots in each
            for c in range(len(spec.controllers)):
                out.append(ChunkTask(sj, c, start, stop, {k: v[start:stop].tolist() for k, v in cols.items()}, s))
    return out


def _write_parquet(df, path: Path) -> None:
    """Write through a temporary sibling and rename: a chunk file is whole or absent."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(fd)
    try:
        df.to_parquet(tmp, index=False)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _check_out(out: Path, spec: Spec, resume: bool) -> None:
    """Refuse an unusable --out before anything is computed or written: the checks of `simulate`
    (for a directory written in place) and those of a sweep to resume."""
    check_resumable_output(out, "sweep", resume, "a sweep", "spec_sha256", spec.digest(),
                           "was started with another spec (or --runs); --resume needs the same one")


def _prepare_out(out: Path, spec: Spec) -> None:
    """The manifest and chunks/; if they cannot be written, what was made for them goes again."""
    made, wrote = missing_parents(out / CHUNKS), False
    try:
        # Held: chunks/ without its manifest would make the directory look like someone else's.
        with signals_blocked():
            if not (out / MANIFEST).exists():
                write_file_atomically(out / MANIFEST, json.dumps(
                    {"generator": "wmr-codegen", "kind": "sweep", "spec_sha256": spec.digest(), "spec": spec.to_json()},
                    indent=2) + "\n")
                wrote = True
            (out / CHUNKS).mkdir(exist_ok=True)
    except OSError as exc:
        if wrote:
            with contextlib.suppress(OSError):
                (out / MANIFEST).unlink()
        for d in made:  # deepest first; one not made yet is skipped, one not empty stays with its parents
            try:
                d.rmdir()
            except FileNotFoundError:
                continue
            except OSError:
                break
        raise InputError(str(out), None, f"cannot be written ({exc.strerror or exc})") from None


def execute(spec: Spec, out: Path | None, *, workers: int | None = None, scheduler: str | None = None,
            threads: int | None = None, resume: bool = False, progress: bool = True, on_chunk=None, client=None):
    """Run every chunk not yet saved; return (results DataFrame, number of chunks computed now).

    client: a Dask Client to send the chunks to (a caller that runs many sweeps keeps one open).

    Every check comes first (--out, then the Dask scheduler), so that a refusal writes nothing.
    Between chunks, and every few runs within one, a signal whose exception was lost is acted on.
    """
    import pandas as pd
    from tqdm import tqdm

    if out is not None:
        out = Path(out)
        _check_out(out, spec, resume)
    check_design_rows(spec, load_model(spec.model), design(spec))  # every robot drawn, M + dM usable
    all_tasks = tasks(spec)
    with contextlib.ExitStack() as stack:
        if client is None and (scheduler is not None or workers is not None):
            client = stack.enter_context(_dask_client(workers, scheduler))
        if out is not None:
            _prepare_out(out, spec)
            pending = [t for t in all_tasks if not (out / CHUNKS / t.name).exists()]
            check_saved_chunks(out / CHUNKS, [t for t in all_tasks if t not in pending])
        else:
            pending = list(all_tasks)
        total = spec.points * len(spec.controllers) * max(1, len(spec.scenarios))
        done_runs = total - sum(t.size for t in pending)
        frames: dict[str, pd.DataFrame] = {}
        bar = stack.enter_context(tqdm(total=total, initial=done_runs, unit="run", disable=not progress, file=sys.stderr,
                                       dynamic_ncols=True, desc=f"sweep {spec.name}"))

        def finished(task: ChunkTask, df: pd.DataFrame) -> None:
            if out is not None:
                try:
                    _write_parquet(df, out / CHUNKS / task.name)
                except OSError as exc:
                    raise InputError(str(out), None, f"cannot be written ({exc.strerror or exc}); the chunks saved are kept") from None
            else:
                frames[task.name] = df
            bar.update(task.size)
            if on_chunk is not None:
                on_chunk(task)
            check_signals()

        if client is None:
            n_threads = threads or os.cpu_count() or 1
            for task in pending:
                finished(task, run_chunk(task, threads=n_threads))
        else:
            _run_dask(pending, finished, client, run_chunk)
    if out is not None:
        parts = [pd.read_parquet(out / CHUNKS / t.name) for t in all_tasks]
    else:
        parts = [frames[t.name] for t in all_tasks]
    df = pd.concat(parts, ignore_index=True).sort_values("run_id", kind="stable").reset_index(drop=True)
    return df, len(pending)
