"""`tune`, end to end: the problem, the search, the tuned file, its certificate and the report.

Output directory (every file written through a temporary file and renamed):

  manifest.json        what was asked (a --resume with other inputs is refused)
  model/               the robot's model, when it was given as a table (`generate` wrote it)
  search/spec.toml     the search's robustness set as a sweep spec (the knobs at run time);
                       search/nominal.toml the scenarios as printed on the robot as its table says
  search/start.toml    the start configuration as given; start.json its figures on the search's set
  study.journal        the Optuna study (every trial told); trials/trial-NNNN.toml each trial's file
  trials.csv           every trial: its knobs, objective and margins per bound
  tuned.toml           the best trial's file, saying what it was tuned for
  certificate.toml     the certificate's sweep spec; certificate/ the plain sweep of it (results.parquet,
                       report.md, worst/)
  report.md            convergence, margins per bound, the knobs that moved, the certificate, the frontier
"""
from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import math
import shutil
from dataclasses import dataclass
from pathlib import Path

from wmr_codegen.errors import InputError
from wmr_codegen.fsutil import write_file_atomically
from wmr_codegen.tomlio import read_json
from wmr_codegen.tune import bounds as bnd
from wmr_codegen.tune import search, space
from wmr_codegen.tune.checks import check_numbers, check_request
from wmr_codegen.tune.config_file import config_toml
from wmr_codegen.tune.problem import Evaluator, Problem, spec_text

MANIFEST = "manifest.json"
# search/start.json holds a score of a few dozen numbers.
MAX_SCORE_BYTES = 1 << 20


@dataclass(frozen=True)
class Request:
    """Everything `wmr-codegen tune` was asked (the manifest's inputs)."""

    robot: str | None  # a model directory, a robot table, or None (the packaged Table 1)
    scenarios: tuple[str, ...]
    sensors: str
    estimator: str
    rate: float
    tau_max: float | None
    bounds: str
    start: str | None
    mass: tuple[float, float]
    inertia: tuple[float, float]
    slip: tuple[float, float]
    points: int
    seed: int
    trials: int
    timeout_min: float | None
    sampler: str
    certificate_runs: int
    certificate_seed: int | None
    knobs: tuple[str, ...] | None
    compare: tuple[str, ...] = ()
    duration: float | None = None
    objective: str = "clipped"  # problem.score: the mean of the runs' margins clipped to [-1, target], or the worst
    target: float = 0.1  # the margin inside every bound a run is to have (the clipped objective's top)
    max_clipped: float | None = 0.01  # beyond the row: the share of a run's samples at the limit, transient too

    def to_json(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}

    def digest(self) -> str:
        """What the search depends on (the budget may grow on --resume)."""
        d = {k: v for k, v in self.to_json().items() if k not in ("trials", "timeout_min", "certificate_runs", "compare")}
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_file_atomically(path, text.encode())


def _prepare(out: Path, req: Request, resume: bool) -> None:
    from wmr_codegen.fsutil import check_resumable_output

    check_resumable_output(out, "tune", resume, "a search", "digest", req.digest(),
                           "was started with other inputs (robot, sensors, scenarios, bounds, set, seed or sampler); "
                           "--resume needs the same ones")
    out.mkdir(parents=True, exist_ok=True)
    _write(out / MANIFEST, json.dumps({"generator": "wmr-codegen", "kind": "tune", "digest": req.digest(),
                                       "request": req.to_json()}, indent=2) + "\n")


@contextlib.contextmanager
def _removed_if_refused(out: Path):
    """Undo a fresh start refused before its search: remove DIR when it did not exist (or was empty)
    before, so that the corrected command is not told the directory "holds a search already"."""
    fresh = not out.exists() or (out.is_dir() and not any(out.iterdir()))
    existed = out.exists()
    try:
        yield
    except InputError:
        if fresh and out.is_dir() and not out.is_symlink():
            if existed:
                for p in out.iterdir():
                    shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
            else:
                shutil.rmtree(out)
        raise


def _model_dir(req: Request, out: Path) -> Path:
    """The robot as a model directory: given, or generated from its table into out/model."""
    from wmr_codegen.model import Model

    if req.robot is None:
        return Path(Model.load().source)
    p = Path(req.robot)
    if p.is_dir():
        if not (p / "model_functions.py").is_file():
            raise InputError(str(p), None, "is not a directory written by 'wmr-codegen generate'")
        return p.resolve()
    target = out / "model"
    if not (target / "model_functions.py").is_file():  # what `wmr-codegen generate --params TABLE` writes
        from wmr_codegen.controller.config import load_config
        from wmr_codegen.fsutil import GENERATE_KIND, check_output_dir
        from wmr_codegen.generate import render_all, write_rendered
        from wmr_codegen.params import load_params, load_ratings, load_unmodeled

        params, unmodeled, ratings = load_params(p), load_unmodeled(p), load_ratings(p)
        check_output_dir(target, GENERATE_KIND)
        write_rendered(render_all(params, load_config(None), source=str(p), unmodeled=unmodeled, ratings=ratings), target)
    return target.resolve()


def tune(req: Request, out: Path, *, resume: bool = False, progress: bool = True, threads: int | None = None,
         workers: int | None = None, scheduler: str | None = None, say=print, certify: bool = True) -> dict:
    """Run the whole of `wmr-codegen tune`; returns the report's facts (also in report.json).

    certify=False stops after tuned.toml and the report of the search (no certificate)."""
    import time

    from wmr_codegen.controller.config import load_config
    from wmr_codegen.controller.robot import scales_of
    from wmr_codegen.model import Model
    from wmr_codegen.sensors.suite import BUILTIN, load_suite

    out = Path(out)
    if req.estimator != "ekf":
        raise InputError("command line", "--estimator", "the search runs the firmware's EKF (the sweep's estimator); got "
                         f"{req.estimator!r}")
    # Everything is checked before anything is written (tune.checks): a refusal leaves no directory behind.
    check_numbers(req)
    bounds_name, b = bnd.load_bounds(req.bounds)
    if req.max_clipped is not None and "max_clipped_fraction" not in b:
        b["max_clipped_fraction"] = float(req.max_clipped)
    start = load_config(req.start)
    dims = space.dimensions(req.knobs)
    sensors = req.sensors if req.sensors in BUILTIN else str(Path(req.sensors).resolve())
    if not load_suite(sensors).ideal:  # the firmware's EKF and wheel observer run at the search's rate
        from wmr_codegen.controller.config import default_config_path
        from wmr_codegen.estimator.settings import check_wheel_bandwidth

        check_wheel_bandwidth(start.wheel_bandwidth, req.rate, str(req.start or default_config_path()), "--rate")
    inputs = check_request(req, b, bounds_name, sensors)
    with _removed_if_refused(out):
        _prepare(out, req, resume)
        t_start = time.perf_counter()
        model_dir = _model_dir(req, out)
        model = Model.load(model_dir)
        tau_max = req.tau_max if req.tau_max is not None else model.ratings.plant_torque_limit
        if not tau_max:
            raise InputError("command line", "--tau-max", "the robot has no rated torque_limit: give the limit to tune under")
        problem = Problem(str(model_dir), inputs.scenarios, sensors, req.rate, float(tau_max), b, bounds_name, tuple(req.mass),
                          tuple(req.inertia), tuple(req.slip), req.duration)
        structure = space.complete_structure(start)
        scales = scales_of(structure, model)
        x0 = space.start_point(start, scales, start.alpha, dims)
    knob_names = tuple(d.knob for d in dims)
    start_file = out / "search" / "start.toml"
    _write(start_file, config_toml(start, [f"the start configuration of the search ({req.start or 'the packaged default'})"]))
    spec_file = out / "search" / "spec.toml"
    _write(spec_file, spec_text(problem, seed=req.seed, points=req.points, controllers=[("trial", str(start_file.resolve()))],
                                knobs=knob_names, title="the search's robustness set (tune); the knobs are run-time inputs"))
    nominal_file = out / "search" / "nominal.toml"
    _write(nominal_file, spec_text(problem, seed=req.seed, points=1, controllers=[("trial", str(start_file.resolve()))],
                                   knobs=knob_names, title="the nominal runs of the search (tune)", nominal=True))
    with contextlib.ExitStack() as stack:
        client = None
        if workers is not None or scheduler is not None:
            from wmr_codegen.sim.sweep.cluster import _dask_client

            client = stack.enter_context(_dask_client(workers, scheduler))
        ev = Evaluator([spec_file, nominal_file], b, threads=threads, client=client, objective=req.objective, target=req.target)
        start_json = out / "search" / "start.json"
        if start_json.exists():
            start_score = read_json(start_json, MAX_SCORE_BYTES, "saved score")
        else:
            say("tune: the start configuration on the search's set (its own compiled loop)")
            start_score = ev.evaluate("start", start_file, knobs=False)
            _write(start_json, json.dumps(start_score, indent=2) + "\n")

        def evaluate(number: int, params: dict) -> dict:
            cfg = space.point_config(structure, params, dims)
            try:
                cfg, _ = space.on_robot(cfg, model)
            except InputError:  # a point the configuration's own checks refuse
                return {"objective": bnd.FLOOR, "worst": bnd.FLOOR, "clipped_mean": bnd.FLOOR, "per_bound": {}, "mean_run_worst": bnd.FLOOR,
                        "success_feasible": 0.0, "feasible": 0, "runs": 0, "worst_figures": {}}
            path = out / "trials" / f"trial-{number:04d}.toml"
            _write(path, config_toml(cfg, [f"tune trial {number}"]))
            return ev.evaluate(f"trial {number}", path)

        study = search.open_study(out / "study.journal", search.make_sampler(req.sampler, req.seed, x0), resume)
        timeout = None if req.timeout_min is None else 60.0 * req.timeout_min
        # The clipped objective's top is every attainable run `target` inside every bound: nothing to gain past it.
        top = req.target - 1e-12 if req.objective in ("clipped", "bounds") else None
        ran = search.run(study, dims, evaluate, req.trials, timeout, x0, progress=progress, stop_at=top)
        rows = search.trial_rows(study)
        if not rows:
            raise InputError("command line", "--trials", "no trial finished within the budget")
        best = max(rows, key=lambda r: (r["objective"], -r["number"]))
        best_file = out / "trials" / f"trial-{best['number']:04d}.toml"
        tuned_cfg = load_config(best_file)
        t_search = time.perf_counter() - t_start
        header = tuned_header(req, problem, best, len(rows), t_search)
        tuned = out / "tuned.toml"
        _write(tuned, config_toml(tuned_cfg, header))
        if not certify:
            from wmr_codegen.tune import report

            return report.write(out, req, problem, rows, best, start_score, None, None, dims, x0, scales, start.alpha, ran, t_search)
        # The certificate: the plain sweep of a fresh design (another seed), never seen by the search.
        from wmr_codegen.sim.sweep import sweep

        cseed = inputs.certificate_seed
        points = math.ceil(req.certificate_runs / len(problem.scenarios))
        controllers = [("tuned", str(tuned.resolve()))]
        for i, c in enumerate(req.compare):
            controllers.append((f"compare {i + 1}: {Path(c).stem}", str(Path(c).resolve())))
        cert_dir = out / "certificate"
        cert_spec = out / "certificate.toml"
        text = spec_text(problem, seed=cseed, points=points, controllers=controllers,
                         title=f"the certificate of {tuned.name}: a fresh design (seed {cseed}) the search never saw")
        if cert_spec.exists() and cert_spec.read_text() != text:  # a new best since: the old certificate is stale
            shutil.rmtree(cert_dir, ignore_errors=True)  # it may be gone already (a damaged output to resume)
        _write(cert_spec, text)
        say(f"tune: the certificate, {points * len(problem.scenarios) * len(controllers)} runs (seed {cseed})")
        df = sweep(cert_spec, cert_dir, resume=True, progress=progress, workers=workers, scheduler=scheduler)
    from wmr_codegen.tune import report

    facts = report.write(out, req, problem, rows, best, start_score, df, cert_spec, dims, x0, scales, start.alpha, ran, t_search)
    return facts


def tuned_header(req: Request, problem: Problem, best: dict, n_trials: int, wall_s: float) -> list[str]:
    """The comment block of tuned.toml: what it was tuned for, and how."""
    return [
        "A controller configuration tuned by `wmr-codegen tune` (docs/DECISIONS.md, \"Tuning as a command\").",
        f"robot: {req.robot or 'the packaged Table 1'} (model {problem.model})",
        f"sensors: {req.sensors}, estimator: {req.estimator}; rate {problem.rate:g} Hz; torque limit {problem.tau_max:g} N m",
        f"scenarios: {', '.join(Path(s).stem for s in problem.scenarios)}",
        f"bounds: {problem.bounds_name} ({bnd.describe(problem.bounds)})",
        f"robustness set: masses x{list(problem.mass)}, inertias x{list(problem.inertia)}, slip x{list(problem.slip)}, "
        f"{req.points} design points a scenario",
        f"search: {req.sampler}, seed {req.seed}, budget {req.trials} trials"
        + (f" or {req.timeout_min:g} min" if req.timeout_min else "") + f"; {n_trials} trials run in {wall_s:.0f} s",
        f"start: {req.start or 'the packaged default'}; this is trial {best['number']}, worst margin {best['worst']:+.4f} "
        f"({100 * best['success_feasible']:.0f} % of the attainable runs of the search within the bounds)",
        "",
    ]
