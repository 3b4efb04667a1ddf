"""What `tune` tunes for, written as sweep specs, and one trial's score through the sweep machinery.

A problem is a robot (a model directory), a sensor suite with its estimator, scenarios, a rate and
a torque limit, the bounds, and a robustness set: factors on the masses and inertias of the robot's
table, a range of slip scales, and a number of design points (robots, slips and sensor-noise seeds
drawn by the sweep's scrambled Sobol design from a seed). The search's set and the certificate's
are the same kind of sweep spec with different seeds and sizes: `spec_text` writes one, and
`wmr-codegen sweep --spec` runs it as well as `tune` does.

A trial runs its configuration over the search's set through wmr_codegen.sim.sweep.run.execute
(the lane library on local threads, or the chunks as Dask tasks), with the controller's knobs as
run-time inputs of the loop (spec key `knobs`): one compiled loop serves every trial.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wmr_codegen.sim.sweep.judge import finished
from wmr_codegen.tune import bounds as bnd


@dataclass(frozen=True)
class Problem:
    model: str  # a directory `generate` wrote
    scenarios: tuple[str, ...]
    sensors: str  # packaged suite name or absolute path
    rate: float
    tau_max: float  # N m per wheel
    bounds: dict[str, float]
    bounds_name: str
    mass: tuple[float, float] = (0.7, 1.3)  # factors on m_c and m_w
    inertia: tuple[float, float] = (0.7, 1.3)  # factors on I_c and I_w
    slip: tuple[float, float] = (0.0, 1.25)
    duration: float | None = None

    def to_json(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}


def _range(r: tuple[float, float]) -> str:
    return f"[{float(r[0])!r}, {float(r[1])!r}]" if r[0] != r[1] else repr(float(r[0]))


def spec_text(p: Problem, *, seed: int, points: int, controllers: list[tuple[str, str]], knobs: tuple[str, ...] = (),
              title: str, nominal: bool = False) -> str:
    """A sweep spec of the problem: `points` design points in each scenario for each controller
    (nominal: the one point of the robot as its table says and the slips of (31) as printed)."""
    runs = points * len(p.scenarios) * len(controllers)
    scen = "[" + ", ".join(f'"{s}"' for s in p.scenarios) + "]" if len(p.scenarios) > 1 else f'"{p.scenarios[0]}"'
    lines = [f"# {title}", "# Rerun: wmr-codegen sweep --spec THIS_FILE --out DIR", f"scenario = {scen}", f"runs = {runs}",
             f"seed = {int(seed)}", f'model = "{p.model}"', f"rate = {float(p.rate)!r}", "chunk = 64", f'sensors = "{p.sensors}"']
    if p.duration:
        lines.append(f"duration = {float(p.duration)!r}")
    if knobs:
        lines.append("knobs = [" + ", ".join(f'"{k}"' for k in knobs) + "]")
    for name, path in controllers:
        lines += ["", "[[controller]]", f'name = "{name}"', f'config = "{path}"']
    b = p.bounds
    e = f"[{b['max_abs_e']!r}, {b['max_abs_e_2']!r}]" if "max_abs_e_2" in b else repr(b["max_abs_e"])
    mass, inertia, slip = ((1.0, 1.0),) * 3 if nominal else (p.mass, p.inertia, p.slip)
    lines += ["", "[vary]", f"slip_scale = {_range(slip)}", f"tau_max = {float(p.tau_max)!r}", "", "[vary.params]",
              f"m_c = {_range(mass)}", f"m_w = {_range(mass)}", f"I_c = {_range(inertia)}", f"I_w = {_range(inertia)}",
              "", f"[success]                      # the {p.bounds_name} bounds", f"max_abs_e = {e}",
              f"max_abs_tau = {b['max_abs_tau']!r}"]
    for k in ("max_saturated_fraction", "max_tau_variation", "max_clipped_fraction"):
        if k in b:
            lines.append(f"{k} = {b[k]!r}")
    return "\n".join(lines) + "\n"


OBJECTIVES = ("clipped", "bounds", "worst")
CLIP_LOW = -1.0  # a run's margin counts at most this far below the bound in the clipped objective


def score(df, b: dict, objective: str = "clipped", target: float = 0.1) -> dict:
    """A trial's figures over its runs (the attainable ones: bounds.attainable). A run's margin is its
    worst over the bounds. The objective:

    - "clipped": the mean of the runs' margins clipped to [CLIP_LOW, target]. Every run that misses
      a bound pulls it down by how much it misses (a miss by 2.7 times the bound or more counts as
      one), and a run with the target margin inside every bound gains nothing more, so the search
      does not trade the many runs' margins for the few hardest ones, nor the reverse; its maximum,
      `target`, is every run `target` inside every bound;
    - "bounds": the mean over the runs and over the bounds of each margin clipped to [3 CLIP_LOW,
      target], for bounds out of reach: where one bound is missed in every run (the field row's
      error) a run's worst margin is that bound's alone, and the others would not count at all;
    - "worst": the worst run's margin, plus a hundredth of the runs' mean (a tie-break on plateaus).

    Also: the worst margin, the worst per bound, success among the attainable runs, and the worst
    value of each figure (the frontier)."""
    feasible = bnd.attainable(df, b)  # the runs the bounds can be met on
    m = bnd.margins(df, b)
    fig = bnd.figures(df)
    if not feasible.any():
        return {"objective": bnd.FLOOR, "worst": bnd.FLOOR, "clipped_mean": bnd.FLOOR, "per_bound": {k: bnd.FLOOR for k in m}, "mean_run_worst": bnd.FLOOR,
                "feasible": 0, "runs": int(len(df)), "success_feasible": 0.0, "worst_figures": {}}
    per_run = np.min(np.vstack([v for v in m.values()]), axis=0)[feasible]
    per_bound = {k: float(np.min(v[feasible])) for k, v in m.items()}
    worst = float(np.min(per_run))
    clipped = float(np.mean(np.clip(per_run, CLIP_LOW, target)))
    ok = finished(df).to_numpy()[feasible]  # ran to its end
    worst_fig = {k: (float(np.nanmax(v[feasible])) if ok.all() else float("inf")) for k, v in fig.items()}
    every = float(np.mean(np.clip(np.vstack(list(m.values()))[:, feasible], 3 * CLIP_LOW, target)))
    value = {"clipped": clipped, "bounds": every}.get(objective, worst + 0.01 * float(np.mean(per_run)))
    return {"objective": value, "worst": worst, "clipped_mean": clipped, "per_bound": per_bound, "mean_run_worst": float(np.mean(per_run)),
            "feasible": int(feasible.sum()), "runs": int(len(df)), "success_feasible": float(np.mean(per_run >= 0)),
            "worst_figures": worst_fig}


class Evaluator:
    """Runs a configuration file over the search's sweep specs (local threads or a Dask client): the
    robustness set, and the nominal runs (each scenario as printed, on the robot as its table says),
    which a Sobol design does not contain and which a tuned file must meet too."""

    def __init__(self, spec_paths, b: dict, threads: int | None = None, client=None, objective: str = "clipped",
                 target: float = 0.1):
        from wmr_codegen.sim.sweep.judge import load_model
        from wmr_codegen.sim.sweep.spec import load_spec

        paths = [Path(spec_paths)] if isinstance(spec_paths, (str, Path)) else [Path(p) for p in spec_paths]
        self.bounds, self.threads, self.client = b, threads, client
        self.objective, self.target = objective, target
        self.specs = []
        for path in paths:
            sp = load_spec(path)
            self.specs.append(load_spec(path, param_keys=tuple(load_model(sp.model).params)))
        self.spec = self.specs[0]

    def run(self, name: str, config: Path, knobs: bool = True):
        """The sweeps' rows for one configuration (knobs=False: its own compiled loop, the plain sweep's)."""
        import pandas as pd

        from wmr_codegen.sim.sweep.run import execute, success
        from wmr_codegen.sim.sweep.spec import ControllerSpec

        frames = []
        for i, spec in enumerate(self.specs):
            sp = dataclasses.replace(spec, controllers=(ControllerSpec(name, str(Path(config).resolve())),),
                                     knobs=spec.knobs if knobs else ())
            df, _ = execute(sp, None, threads=self.threads, progress=False, client=self.client)
            df["success"] = success(df, sp)
            frames.append(df.assign(set=i))
        return pd.concat(frames, ignore_index=True)

    def evaluate(self, name: str, config: Path, knobs: bool = True) -> dict:
        return score(self.run(name, config, knobs), self.bounds, self.objective, self.target)
