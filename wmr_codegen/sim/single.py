"""One closed loop as `wmr-codegen simulate` runs it: the scenario and the configuration with
their overrides, the size limits, and the executor that the mode and implementation ask for.

The command line checks its options and writes the run directory; everything between is
here. The limits' errors name the options a user gives (--duration, --rate), since only
the command line calls this.
"""
from __future__ import annotations

from wmr_codegen.errors import InputError

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from wmr_codegen.sim import limits

if TYPE_CHECKING:  # the heavy modules are imported when a run starts, not with the command line
    from wmr_codegen.controller.config import ControllerConfig
    from wmr_codegen.sim.runner import SimResult
    from wmr_codegen.sim.scenario import Scenario
    from wmr_codegen.sim.verdict import Criteria

DEFAULT_RATE = 1000.0


@dataclass
class Single:
    """The run's samples, the scenario as the run saw it, the configuration it ran, and what
    it is judged against (its tracking bound, the robot's limits, the feasibility before it)."""

    result: SimResult
    scenario: Scenario
    config: ControllerConfig
    criteria: Criteria


def run_single(
    scenario: str | Path,
    *,
    law: str | None = None,
    config: Path | None = None,
    mode: str = "sampled",
    integrator: str | None = None,
    controller_impl: str = "casadi",
    rate: float | None = None,
    duration: float | None = None,
    tau_max: float | None = None,
    model: Path | None = None,
    params: Path | None = None,
    slip_scale: float | None = None,
    noise: tuple[float, float, float] | None = None,
    seed: int | None = None,
    initial_pose: tuple[float, float, float] | None = None,
    tau_dist: tuple[float, float] | None = None,
    backend: str = "auto",
    sensors: str | Path | None = None,
    estimator: str | None = None,
    progress: Callable[[float], None] | None = None,
    tracking_bound: tuple[float, float] | None = None,
    allow_infeasible: bool = False,
) -> Single:
    """Load, size-check, assess and run one closed loop. None is "not given": the scenario's value,
    the configuration's law, DEFAULT_RATE, the packaged model, the robot's rated torque limit, the
    "ekf" estimator (given with the ideal sensors, which have none, it is refused). slip_scale
    applies in the sampled mode (CasADi or C); params, noise, initial_pose and tau_dist are inputs
    of the compiled parametric loop (mode sampled, controller_impl casadi); the caller refuses them
    elsewhere. The continuous mode and the C implementations report through `progress`.
    A run that no controller within the robot's limits can track (sim.feasibility) is refused,
    naming what cannot be followed and by how much, unless allow_infeasible; tracking_bound (m)
    replaces the scenario's."""
    from wmr_codegen.controller.config import load_config
    from wmr_codegen.controller.core import N_DIAG, build_controller
    from wmr_codegen.model import Model
    from wmr_codegen.sensors.suite import estimator_for, load_suite
    from wmr_codegen.sim.scenario import check_reachable, load_scenario, time_scenario

    sc = load_scenario(scenario)
    own_duration = sc.duration
    suite = load_suite(sensors)
    estimator = estimator_for(suite, estimator, "command line", "--estimator")
    if duration is not None:
        sc = sc.replace(duration=duration, steady_state_from=min(sc.steady_state_from, duration / 2))
    if tracking_bound is not None:
        sc = sc.replace(tracking_bound=tuple(tracking_bound))
    cfg = load_config(config)
    if law:
        cfg = cfg.replace(law=law)
    duration_from = limits.Source("command line", "--duration") if duration is not None else limits.Source(sc.source, "duration")
    rate_from = limits.Source("command line", "--rate") if rate is not None else limits.Source("default", "--rate")
    rate = DEFAULT_RATE if rate is None else rate
    if mode == "sampled" and not suite.ideal and estimator != "hold":  # the firmware's wheel observer runs at the rate
        from wmr_codegen.controller.config import default_config_path
        from wmr_codegen.estimator.settings import check_wheel_bandwidth

        check_wheel_bandwidth(cfg.wheel_bandwidth, rate, str(config or default_config_path()),
                              "--rate" if rate_from.file == "command line" else "the default rate")
    samples = limits.check_sample_count(sc.duration, rate, mode, duration_from, rate_from, (own_duration, DEFAULT_RATE))
    m = Model.load(model)
    # The actuator limit: the option, else the scenario's, else the robot's rated torque limit.
    rated_torque = tau_max is None and not sc.tau_max  # the limit is the robot's rating: name it if it is at fault
    sc = sc.replace(tau_max=tau_max if tau_max is not None else sc.tau_max or m.ratings.plant_torque_limit)
    # The plant's unmodeled dynamics (wmr_codegen.unmodeled): the --params table's optional keys, else the model's.
    from wmr_codegen.sim.plant import plant_unmodeled
    from wmr_codegen.controller.robot import for_robot
    from wmr_codegen.unmodeled import run_top_speed_source

    unmodeled = plant_unmodeled(params) if params else None
    robot = m.unmodeled if unmodeled is None else unmodeled
    if robot and (mode != "sampled" or controller_impl != "casadi"):
        hint = (" (the robot's top speed for the controller is the rating top_speed, which every executor takes)"
                if next(iter(robot)) == "motor_top_speed" else "")
        raise InputError(str(params or m.source), next(iter(robot)), "unmodeled dynamics need --mode sampled with "
                         "--controller-impl casadi (the parametric loop's unmodeled variant)" + hint)
    # normalized keys in the robot's units (its ratings, its M)
    cfg = for_robot(cfg, m, unmodeled=unmodeled, speed_from=run_top_speed_source(unmodeled, str(params), m))
    sc = time_scenario(sc, m, cfg)  # a path timed for this robot, its duration and tau_max
    out_rate = rate if mode == "sampled" else 1 / limits.CONTINUOUS_OUTPUT_DT
    check_reachable(sc, m.params, cfg, out_rate, run_top_speed_source(unmodeled, str(params), m))
    # Feasibility under the slip, the top speed and the torque limit, before anything runs.
    from wmr_codegen.sim import feasibility
    from wmr_codegen.sim.plant import plant_params

    plant = plant_params(params, m) if params else None
    as_run = sc.replace(**({"initial_pose": initial_pose} if initial_pose is not None else {}),
                        **({"tau_dist": tau_dist} if tau_dist is not None else {}))
    sources = feasibility.limit_sources(robot, str(params or m.source), None if config is None else str(config),
                                        "--tau-max" if tau_max is not None else
                                        feasibility.rated_torque_source(m) if rated_torque else None, sc)
    verdict = feasibility.check_before_run(as_run, m, cfg, params=plant, slip_scale=1.0 if slip_scale is None else slip_scale,
                                           unmodeled=robot, allow=allow_infeasible, sources=sources)
    controller = build_controller(m, cfg)
    # The C runs keep a CasADi run beside the C one, to compare them; the sampled
    # runs go through CasADi's mapaccum, whose memory grows with the step's work vector.
    runs = 2 if mode == "sampled" and controller_impl != "casadi" else 1
    work = controller.step.sz_w() if mode == "sampled" else 0
    per, budget = limits.bytes_per_sample(cfg.n_sigma, controller.n_mem, N_DIAG, work), limits.memory_budget()
    # Name the option that alone is at fault (with the other at its nominal value).
    source = limits.culprit(sc.duration, rate, duration_from, rate_from, (own_duration, DEFAULT_RATE),
                            lambda n: runs * n * per <= budget)
    limits.check_memory(runs * samples, cfg.n_sigma, controller.n_mem, N_DIAG, source, budget=budget, step_work=work)
    if mode == "continuous":
        from wmr_codegen.sim.runner import simulate_continuous

        res = simulate_continuous(m, controller, sc, integrator=integrator or "cvodes", output_dt=limits.CONTINUOUS_OUTPUT_DT, progress=progress)
    elif controller_impl == "casadi":
        from wmr_codegen.sim.compiled import RunInputs, run_one

        run = RunInputs(params=plant,
                        slip_scale=1.0 if slip_scale is None else slip_scale, noise=noise or (0.0, 0.0, 0.0),
                        seed=seed or 0, initial_pose=initial_pose, tau_dist=tau_dist, unmodeled=unmodeled)
        one = run_one(m, controller, sc, run, rate=rate, backend=backend, sensors=suite, firmware=estimator)
        res, sc = one.result, one.scenario
    else:
        from wmr_codegen.sim.sil import simulate_c

        res = simulate_c(m, controller, sc, controller_impl, rate=rate, progress=progress, sensors=suite, seed=seed or 0,
                         firmware=estimator, slip_scale=1.0 if slip_scale is None else slip_scale)
        res.meta["slip_scale"] = 1.0 if slip_scale is None else slip_scale
    res.meta["c"] = m.params["c"]
    res.meta["sensors"] = suite.name
    res.meta["estimator"] = "none" if suite.ideal else estimator
    if not suite.ideal and mode == "sampled":  # what the run's sensor log needs (sim.results.write_run)
        res.meta["fix_latency_samples"] = suite.latency_samples(rate)
        res.meta["fix_heading"] = int(suite.fix_heading_sigma > 0)
    from wmr_codegen.sim.verdict import criteria_for

    return Single(res, sc, cfg, criteria_for(sc, cfg, suite, verdict, out_rate))
