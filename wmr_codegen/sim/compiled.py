"""The parametric closed loop of one (model, controller, scenario, rate): built once, run many times.

The sample itself (sensors, controller, clip, plant, and the in-loop figures) is defined once,
in wmr_codegen.sim.loop.definition; this module runs it on one of its executors (loop.executors):

- "compiled": the lane library from the cache keyed by the loop's inputs
  (loop.library), one run per call for `run_full` (the scalar C99 build) and
  `lanes` runs per call for `run_metrics` (vector extensions; the sweep);
- "sx": CasADi's SX virtual machine, when there is no C compiler (one line on
  stderr says so) or when asked for.

theta = [plant parameters (Table 1 keys), slip scale, tau_dist (2), tau_max, steady_state_from,
the sensors' and the estimator's numbers] is a run-time input, so a sweep over masses, slips,
disturbances, noise or actuator limits needs no regeneration nor recompilation. The target is
one too: the reference stream (Scenario.reference_stream), computed once per loop and read by
every run, so a new path needs no recompilation either. The plant takes theta; the controller
keeps the nominal model it was built on (the mismatch a real robot has).
"""
from __future__ import annotations

import dataclasses
import functools
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from wmr_codegen import unmodeled as um
from wmr_codegen.controller.core import Controller
from wmr_codegen.sim.loop import accumulator, executors
from wmr_codegen.sim.loop.definition import IDEAL, NOISE_ROWS, LoopDefinition, ThetaIndex, initial_state
from wmr_codegen.sensors import stage as sensor_stage
from wmr_codegen.sensors.suite import SensorSuite
from wmr_codegen.sim.draws import DRAWS as _DRAWS
from wmr_codegen.sim.loop.library import LaneLibrary, cache_dir, default_vmath, native_lanes  # noqa: F401 (part of this API)
from wmr_codegen.model import Model
from wmr_codegen.cbuild import find_compiler
from wmr_codegen.sim.series import SimResult, _sampled_result
from wmr_codegen.sim.scenario import Scenario, peak_target_speed
from wmr_codegen.sim.verdict import Criteria, criteria_for, judge

if TYPE_CHECKING:
    from wmr_codegen.sim.feasibility import Feasibility

BACKENDS = ("auto", "compiled", "sx")
VMATHS = ("libmvec", "libm")


@dataclass(frozen=True)
class RunInputs:
    """What one run sets at run time; None keeps the scenario's (or the model's) value."""

    params: dict[str, float] | None = None  # the plant's parameter table (Table 1 keys)
    slip_scale: float = 1.0  # factor on every slip signal of (31)
    tau_dist: tuple[float, float] | None = None  # N m
    noise: tuple[float, float, float] = (0.0, 0.0, 0.0)  # std: position (m), heading (rad), wheel speed (rad/s)
    seed: int = 0  # of the sensor noise
    initial_pose: tuple[float, float, float] | None = None
    tau_max: float | None = None  # N m per wheel, 0 = no limit
    # The plant's unmodeled dynamics (wmr_codegen.unmodeled keys; missing = 0 = none), None = the
    # model's table. Runs only on the unmodeled variant of the loop (run_one picks it).
    unmodeled: dict[str, float] | None = None
    # The run's own sensor numbers (a sweep's [vary.sensors]): a suite with the loop's structure
    # (SensorSuite.structure, the latency in samples); None = the loop's suite.
    sensors: SensorSuite | None = None
    # The run's own controller configuration (absolute), on a loop whose controller was built with
    # run-time knobs: its knob values and initial memory; it must have the loop's structure
    # (controller.knobs.structure_key). None = the loop's controller.
    controller: ControllerConfig | None = None


def noise_matrix(noise: tuple[float, float, float], seed: int, n: int) -> np.ndarray:
    """5 x n sensor noise: column k is added to [x_M, y_M, theta, phi_R', phi_L'] at sample k.

    Gaussian, independent per sample and channel, from numpy's default_rng(seed):
    n x 5 standard normals in row order, scaled by [pos, pos, heading, speed, speed].
    """
    scale = np.array([noise[0], noise[0], noise[1], noise[2], noise[2]], dtype=float)
    if not np.any(scale):
        return np.zeros((NOISE_ROWS, n))
    return (np.random.default_rng(seed).standard_normal((n, NOISE_ROWS)) * scale).T


class ClosedLoop:
    """The loop definition of (model, controller, scenario signals, rate) on one executor."""

    def __init__(self, model: Model, controller: Controller, scenario: Scenario, rate: float = 1000.0,
                 substeps: int = 1, backend: str = "auto", lanes: int | None = None, isa: str = "native",
                 vmath: str | None = None, sensors: SensorSuite = IDEAL, firmware: str = "ekf", unmodeled: bool = False):
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS} (got {backend!r})")
        self.model, self.controller, self.scenario, self.sensors = model, controller, scenario, sensors
        self.unmodeled = bool(unmodeled)  # the variant with the motor, friction and a payload (wmr_codegen.unmodeled)
        self.firmware = "hold" if sensors.ideal else firmware
        self.rate, self.dt, self.substeps = rate, 1.0 / rate, substeps
        self.n = int(round(scenario.duration * rate))
        self.times = np.arange(self.n) * self.dt
        self.lanes = native_lanes() if lanes is None else int(lanes)
        self.isa, self.vmath = isa, default_vmath() if vmath is None else vmath
        self.compile_s = 0.0
        self._run_configs: dict = {}  # the runs' own configurations checked (knobs): their knob values and mem(0)
        self.library: Path | None = None
        self.backend = "sx"
        self._definition: LoopDefinition | None = None
        self._executors: dict[int, object] = {}
        self._cc = None
        self._target_speed: float | None = None  # the target's peak steady-state speed (the estimator's bound)
        if backend != "sx":
            self._cc = find_compiler()
            if self._cc is None:
                if backend == "compiled":
                    raise RuntimeError("no C compiler (cc, gcc or clang, or $CC) for the compiled closed loop")
                print("wmr-codegen: no C compiler found; the closed loop runs in CasADi's SX virtual machine (slower)", file=sys.stderr)
            else:
                self.backend = "compiled"
                self._executor(1)  # the scalar build: what run_full uses, and the layout
        if self.backend == "sx":
            self._sx = executors.SXExecutor(self.definition)
            self.layout = self.definition.layout

    @property
    def definition(self) -> LoopDefinition:
        """The CasADi graph of the sample: built only when an executor needs it (a cache miss, or SX)."""
        if self._definition is None:
            self._definition = LoopDefinition(self.model, self.controller, self.scenario, self.rate, self.substeps, self.sensors,
                                              self.firmware, self.unmodeled)
        return self._definition

    @functools.cached_property
    def reference(self) -> np.ndarray:
        """The scenario's reference at the loop's samples, (n, 4): one buffer for every run."""
        return self.scenario.reference_stream(self.rate, self.n)

    def _executor(self, lanes: int) -> LaneLibrary:
        if lanes not in self._executors:
            # The scalar build calls libmvec too, so that a run gives the same numbers alone
            # (simulate) as in a sweep's lanes: the AVX2 variant, which equals the AVX-512 one
            # bit for bit (tests/test_loop.py) at a third of its cost on one value.
            width = min(lanes, native_lanes()) if lanes > 1 else min(self.lanes, 4, native_lanes())
            inputs = executors.key_inputs(self.model, self.controller.config, self.scenario, self.rate, self.substeps,
                                          lanes, self.isa, self._cc, self.vmath, self.sensors, vmath_width=width,
                                          firmware=self.firmware)
            if self.unmodeled:
                inputs["unmodeled"] = list(um.KEYS)  # the variant (absent from the plain loop's key)
            if self.controller.knobs:  # the knobs' values are run-time inputs: only the structure is compiled in
                from wmr_codegen.controller.knobs import structure_key

                inputs["config"] = structure_key(self.controller.config, self.controller.knobs)
            entry = executors.compiled_entry(inputs, self._cc, lambda: self.definition, self.scenario.name)
            from wmr_codegen.sim.loop.definition import Layout

            self.layout = Layout.from_dict(entry.meta["layout"])
            self.compile_s += entry.compile_s
            if lanes == 1:
                self.library = entry.library
            lay = self.layout
            self._executors[lanes] = LaneLibrary(entry.library, lay.n_s, lay.n_theta, lay.n_noise, lay.n_y)
        return self._executors[lanes]

    # -- inputs ----------------------------------------------------------------------------
    @property
    def param_keys(self) -> tuple[str, ...]:
        return self.layout.param_keys

    @property
    def n_par(self) -> int:
        return len(self.layout.param_keys)

    @property
    def theta_index(self) -> ThetaIndex:
        """Where each run-time input sits in theta (loop.definition.ThetaIndex)."""
        return ThetaIndex(self.n_par)

    def theta(self, run: RunInputs) -> np.ndarray:
        params = dict(self.model.params)
        if run.params:
            unknown = set(run.params) - set(params)
            if unknown:
                raise KeyError(f"unknown plant parameters {sorted(unknown)} (known: {', '.join(self.param_keys)})")
            params.update(run.params)
        sc = self.scenario
        dist = sc.tau_dist if run.tau_dist is None else run.tau_dist
        tau_max = sc.tau_max if run.tau_max is None else run.tau_max
        if any(run.noise) and not self.sensors.ideal:
            raise ValueError(f"white noise applies to the ideal sensors only; the {self.sensors.name!r} suite models its own")
        stage = sensor_stage.theta_values(self.suite_of(run), self.rate, run.noise, self.controller.config.estimator_settings())
        extra: list[float] = []
        if self.unmodeled:
            extra = list(um.complete(self.model.unmodeled if run.unmodeled is None else run.unmodeled).values())
        elif run.unmodeled and any(run.unmodeled.values()):
            raise ValueError("unmodeled dynamics need the unmodeled variant of the loop (closed_loop(..., unmodeled=True))")
        return np.array([*(params[k] for k in self.param_keys), run.slip_scale, *dist, tau_max, sc.steady_state_from, *stage,
                         *extra, *self.knob_values(run)], dtype=float)

    def config_of(self, run: RunInputs) -> ControllerConfig:
        """The run's controller configuration: its own (on a loop with knobs, of the loop's structure) or the loop's."""
        cfg = self.controller.config if run.controller is None else run.controller
        if run.controller is not None and run.controller is not self.controller.config and cfg not in self._run_configs:
            from wmr_codegen.controller import knobs

            if not self.controller.knobs:
                raise ValueError("a run's own controller configuration needs a loop whose controller has run-time knobs")
            if cfg.is_relative:
                raise ValueError("a run's controller configuration must be resolved on the robot (controller.robot.for_robot)")
            if not knobs.same_structure(cfg, self.controller.config, self.controller.knobs):
                raise ValueError("the run's controller configuration differs from the loop's in more than its knobs' values "
                                 f"({', '.join(self.controller.knobs)}), or turns a term off")
            from wmr_codegen.controller.core import initial_memory

            if len(self._run_configs) > 64:
                self._run_configs.clear()
            # checked once: its knob values and initial memory, for every run that has it
            self._run_configs[cfg] = (knobs.values(cfg, self.controller.knobs), initial_memory(cfg))
        return cfg

    def knob_values(self, run: RunInputs) -> np.ndarray:
        """The end of theta: the values of the controller's run-time knobs (none without knobs)."""
        if not self.controller.knobs:
            return np.zeros(0)
        cfg = self.config_of(run)
        if cfg in self._run_configs:
            return self._run_configs[cfg][0]
        from wmr_codegen.controller import knobs

        return knobs.values(cfg, self.controller.knobs)

    def suite_of(self, run: RunInputs) -> SensorSuite:
        """The run's sensor numbers: its own suite, which must compile to this loop, or the loop's."""
        suite = self.sensors if run.sensors is None else run.sensors
        if suite is not self.sensors and (suite.structure() != self.sensors.structure()
                                          or suite.latency_samples(self.rate) != self.sensors.latency_samples(self.rate)):
            raise ValueError(f"the run's sensors {suite.structure()} are not those this loop compiles in ({self.sensors.structure()})")
        return suite

    def state0(self, run: RunInputs) -> np.ndarray:
        """The lane state at k = 0: pose, wheel speeds, the controller's memory, fresh figures."""
        pose = self.scenario.initial_pose if run.initial_pose is None else run.initial_pose
        mem0 = self.controller.mem0
        if run.controller is not None and self.controller.knobs:
            cfg = self.config_of(run)  # the initial values are knobs of the state
            mem0 = self._run_configs[cfg][1] if cfg in self._run_configs else mem0
        return initial_state(pose, self.scenario, mem0, self.suite_of(run), self.rate, self.firmware,
                             getattr(self.layout, "n_act", 0))

    def noise(self, run: RunInputs) -> np.ndarray:
        """The 5 x n noise the run's sensors add (noise_matrix)."""
        return noise_matrix(run.noise, run.seed, self.n)

    # -- runs ----------------------------------------------------------------------------
    def _run(self, runs: list[RunInputs], record: bool, threads: int, lanes: int):
        TH = np.column_stack([self.theta(r) for r in runs])
        S = np.column_stack([self.state0(r) for r in runs])
        ex = self._sx if self.backend == "sx" else self._executor(lanes)
        draws = None
        if not self.sensors.ideal or any(any(r.noise) for r in runs):
            rows = self.layout.n_noise

            def draws(j: int, out: np.ndarray) -> None:
                """Run j's standard normal draws, (n, rows) in row order; theta scales them. The draws of a
                seed are kept a while: every controller of a sweep's design point, and every trial of a
                search, draws the same ones."""
                key = (int(runs[j].seed), self.n, rows)
                kept = _DRAWS.get(key)
                if kept is not None:
                    np.copyto(out, kept)
                    return
                np.random.default_rng(runs[j].seed).standard_normal((self.n, rows), out=out)
                _DRAWS.put(key, out)
        return TH, ex.run(TH, S, self.n, self.reference, draws, record=record, threads=threads)

    def run_full(self, run: RunInputs = RunInputs()) -> SimResult:
        """Every sample of one run, as runner.simulate_sampled returns it (the scalar build)."""
        import time

        t0 = time.perf_counter()
        _, (_, Y) = self._run([run], True, 1, 1)
        wall = time.perf_counter() - t0
        return _sampled_result(Y[:, :, 0].T, self.times, self.controller, wall, "sampled",
                               {"rate": self.rate, "substeps": self.substeps, "controller_impl": "casadi", "backend": self.backend})

    def run_metrics(self, runs: list[RunInputs], threads: int = 1, lanes: int | None = None,
                    criteria: list[Criteria] | None = None) -> list[dict]:
        """The summary figures of each run, accumulated inside the loop (no time series), and its
        verdict against its criteria (sim.verdict; default: `self.criteria(run)`).

        lanes: runs per vector (default: the machine's; 1 is the scalar build).
        """
        if not runs:
            return []
        if criteria is not None and len(criteria) != len(runs):
            raise ValueError(f"{len(criteria)} criteria for {len(runs)} runs")
        TH, (S, _) = self._run(runs, False, threads, self.lanes if lanes is None else lanes)
        off = self.layout.n_x + self.layout.n_mem + self.layout.n_sens
        judged = criteria or [self.criteria(r) for r in runs]
        return [self.figures(S[off:off + self.layout.n_acc, j], TH[:, j], judged[j]) for j in range(len(runs))]

    def figures(self, acc: np.ndarray, theta: np.ndarray, criteria: Criteria) -> dict:
        """The keys of results.summarize (and metrics.torque_metrics) from the accumulator, judged."""
        out = accumulator.figures(acc, self.times, self.scenario.duration, float(theta[self.theta_index.tau_max]), float(theta[self.theta_index.steady_state_from]),
                                  criteria.limits.wheel_speed)
        return {**out, **judge(out, criteria)}

    def criteria(self, run: RunInputs, feasibility: Feasibility | None = None) -> Criteria:
        """What a run of this loop is judged against: the scenario's tracking bound, the run's
        torque limit, the controller's wheel-speed bound and the run's sensors (sim.verdict)."""
        if self._target_speed is None:
            self._target_speed = peak_target_speed(self.scenario, self.rate)
        return criteria_for(effective_scenario(self.scenario, run), self.controller.config, self.suite_of(run),
                            feasibility, self.rate, self._target_speed)


@dataclass
class Run:
    """One closed loop: every sample (`result`), its summary.json figures, and what set it up."""

    result: SimResult
    summary: dict
    scenario: Scenario  # with the run's tau_max, tau_dist and initial pose
    inputs: RunInputs
    loop: ClosedLoop | None = field(default=None, repr=False)  # None: a SIL or continuous run (wmr_codegen.simulate)


_LOOPS: dict[tuple, ClosedLoop] = {}


def _neutral(scenario: Scenario) -> Scenario:
    """The scenario with its run-time inputs zeroed: the closed loop's code does not depend on them."""
    return scenario.replace(tau_max=0.0, tau_dist=(0.0, 0.0), initial_pose=(0.0, 0.0, 0.0), source="")


def closed_loop(model: Model, controller: Controller, scenario: Scenario, rate: float = 1000.0, backend: str = "auto",
                sensors: SensorSuite = IDEAL, firmware: str = "ekf", unmodeled: bool = False) -> ClosedLoop:
    """A ClosedLoop for (model, controller configuration, scenario signals, rate), built once per process.
    unmodeled: the variant with the motor, friction and a payload as run-time inputs (wmr_codegen.unmodeled)."""
    import json

    cfg_key = controller.config.to_dict()
    if controller.knobs:  # one loop serves every configuration of this structure (RunInputs.controller)
        from wmr_codegen.controller.knobs import structure_key

        cfg_key = structure_key(controller.config, controller.knobs)
    key = (str(model.source), tuple(sorted(model.params.items())), json.dumps(cfg_key, sort_keys=True),
           _neutral(scenario), scenario.tracking_bound, float(rate), backend, sensors, firmware, bool(unmodeled))
    if key not in _LOOPS:
        _LOOPS[key] = ClosedLoop(model, controller, _neutral(scenario), rate=rate, backend=backend, sensors=sensors, firmware=firmware,
                                 unmodeled=unmodeled)
    return _LOOPS[key]


def effective_scenario(scenario: Scenario, run: RunInputs) -> Scenario:
    """The scenario as the run sees it (its limit, disturbance and initial pose)."""
    changes: dict = {}
    if run.tau_max is not None:
        changes["tau_max"] = float(run.tau_max)
    if run.tau_dist is not None:
        changes["tau_dist"] = tuple(float(v) for v in run.tau_dist)
    if run.initial_pose is not None:
        changes["initial_pose"] = tuple(float(v) for v in run.initial_pose)
    return scenario.replace(**changes) if changes else scenario


def resolved_inputs(scenario: Scenario, run: RunInputs) -> RunInputs:
    """`run` with every None replaced by the scenario's value, so that it no longer depends on a default."""
    sc = effective_scenario(scenario, run)
    return dataclasses.replace(run, tau_max=sc.tau_max, tau_dist=sc.tau_dist, initial_pose=sc.initial_pose)


def run_one(model: Model, controller: Controller, scenario: Scenario, run: RunInputs = RunInputs(),
            rate: float = 1000.0, backend: str = "auto", sensors: SensorSuite = IDEAL, firmware: str = "ekf",
            feasibility: Feasibility | None = None) -> Run:
    """One closed loop with every sample, on the compiled (or SX) parametric loop, judged by the
    loop's criteria (ClosedLoop.criteria) and, when given, the feasibility assessed before it."""
    from wmr_codegen.sim.results import summarize

    unmodeled = bool(model.unmodeled) if run.unmodeled is None else bool(run.unmodeled)
    loop = closed_loop(model, controller, scenario, rate, backend, sensors, firmware, unmodeled)
    run = resolved_inputs(scenario, run)
    sc = effective_scenario(scenario, run)
    res = loop.run_full(run)
    res.meta.update({"slip_scale": run.slip_scale, "seed": run.seed, "noise_position": run.noise[0],
                     "noise_heading": run.noise[1], "noise_wheel_speed": run.noise[2], "c": model.params["c"],
                     "sensors": sensors.name, "estimator": loop.firmware if not sensors.ideal else "none"})
    return Run(res, summarize(res, sc, loop.criteria(run, feasibility)), sc, run, loop)
