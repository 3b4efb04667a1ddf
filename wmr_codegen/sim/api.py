"""`wmr_codegen.simulate`: the Python twin of `wmr-codegen simulate` (sampled mode) on the compiled loop.

The same checks as the command line, each naming the keyword; the feasibility of the run before
it runs (sim.feasibility), and its verdict against the tracking bound (sim.verdict).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from wmr_codegen.controller.config import ControllerConfig
from wmr_codegen.errors import InputError
from wmr_codegen.model import Model
from wmr_codegen.sensors.suite import SensorSuite
from wmr_codegen.sim.compiled import Run, RunInputs, effective_scenario, resolved_inputs, run_one
from wmr_codegen.sim.scenario import Scenario


def _api_number(value, key: str, *, positive: bool = False, nonnegative: bool = False, bound: float | None = None) -> float:
    """A keyword of the Python API: a finite real, positive or non-negative if asked, at most bound in magnitude."""
    from wmr_codegen.tomlio import number

    if isinstance(value, np.generic):  # numpy scalars are welcome
        value = value.item()
    return number(value, "wmr_codegen.simulate", key, positive=positive, nonnegative=nonnegative, bound=bound)


def simulate(
    scenario: str | Path | Scenario = "example1",
    *,
    controller: str | None = None,
    config: str | Path | ControllerConfig | None = None,
    model: str | Path | Model | None = None,
    params: dict[str, float] | str | Path | None = None,
    slip_scale: float = 1.0,
    noise: tuple[float, float, float] = (0.0, 0.0, 0.0),
    seed: int = 0,
    tau_max: float | None = None,
    tau_dist: tuple[float, float] | None = None,
    initial_pose: tuple[float, float, float] | None = None,
    duration: float | None = None,
    rate: float = 1000.0,
    backend: str = "auto",
    sensors: str | Path | SensorSuite | None = None,
    estimator: str | None = None,
    tracking_bound: float | tuple[float, float] | None = None,
    allow_infeasible: bool = False,
    controller_impl: str = "casadi",
    mode: str = "sampled",
    integrator: str | None = None,
) -> Run:
    """The Python twin of `wmr-codegen simulate` (sampled mode): one closed loop, every sample.

    scenario: example1, example2, a packaged path, a scenario TOML or a Scenario. config: a controller
    TOML or a ControllerConfig (None: the default), resolved on the robot (its ratings, its M);
    controller overrides its law. model: a directory `generate` wrote (the plant and the controller
    then both come from it). params: the plant's parameter table (a dict of Table 1 keys, or a TOML
    file); the controller keeps the model's. tau_max: N m (default: the scenario's, else the robot's
    rated torque limit). slip_scale multiplies the slips of (31); noise is the standard deviation of
    the measurement noise on position (m), heading (rad) and wheel speeds (rad/s), drawn from `seed`;
    sensors: ideal (default), lab, field or a sensors TOML (their draws come from `seed` too);
    estimator: what the firmware makes of raw sensors, "ekf" (default: the derived EKF and a
    wheel-speed observer), "cv" (the generic constant-velocity EKF) or "hold" (the last fix,
    differenced encoders); none on ideal ones.
    tracking_bound: m, one number or [e_1, e_2] (default: the scenario's); the summary's status
    is "ok" only within it (sim.verdict). A run that no controller within the robot's limits can
    track (sim.feasibility) is refused with an InputError, unless allow_infeasible: it then runs
    and its status says "infeasible".
    controller_impl: "casadi" (default: the compiled parametric loop), "c" or "c-float" (the
    exported C controller, and on raw sensors the exported C estimator, in the loop: SIL); mode:
    "sampled" (default) or "continuous" (the continuous-time law under a CasADi `integrator`,
    cvodes by default). The other executors take what `wmr-codegen simulate` gives them: a scenario
    by name or file, a config and a model by path; params, noise, tau_dist and initial_pose are
    inputs of the parametric loop only.
    Returns a Run: `.result` (every sample) and `.summary` (the figures of summary.json).
    """
    from wmr_codegen.controller.config import load_config
    from wmr_codegen.controller.core import build_controller
    from wmr_codegen.sim import limits
    from wmr_codegen.sim.plant import plant_params
    from wmr_codegen.sim.scenario import check_reachable, load_scenario, time_scenario

    # The same checks as the command line, naming the keyword.
    _api_number(slip_scale, "slip_scale", nonnegative=True)
    _api_number(rate, "rate", positive=True)
    for name, value in (("tau_max", tau_max), ("duration", duration)):
        if value is not None:
            _api_number(value, name, positive=name == "duration", nonnegative=True)
    from wmr_codegen.sim.scenario import MAX_MAGNITUDE  # as in a scenario file: --noise=1e300,0,0 went non-finite

    for v in noise:
        _api_number(v, "noise", nonnegative=True, bound=MAX_MAGNITUDE)
    for name, vec in (("tau_dist", tau_dist), ("initial_pose", initial_pose)):
        for v in vec or ():
            _api_number(v, name, bound=MAX_MAGNITUDE)
    seed = limits.seed_option(seed, "wmr_codegen.simulate", "seed")
    bound = None  # the tracking bound, checked as a scenario's is (at most 1 m)
    if tracking_bound is not None:
        from wmr_codegen.sim.scenario import tracking_bound as bound_of

        bound = bound_of(list(tracking_bound) if isinstance(tracking_bound, (tuple, list)) else tracking_bound,
                         "wmr_codegen.simulate", "tracking_bound")
    # The same keyword checks above for every executor; the SIL and continuous ones from here on.
    if controller_impl != "casadi" or mode != "sampled" or integrator is not None:
        return _other_executor(scenario, controller=controller, config=config, model=model, params=params, noise=noise,
                               tau_dist=tau_dist, initial_pose=initial_pose, slip_scale=slip_scale, seed=seed, tau_max=tau_max,
                               duration=duration, rate=rate, backend=backend, sensors=sensors, estimator=estimator,
                               bound=bound, allow_infeasible=allow_infeasible,
                               controller_impl=controller_impl, mode=mode, integrator=integrator)
    m = model if isinstance(model, Model) else Model.load(model)
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if duration is not None:
        sc = sc.replace(duration=float(duration), steady_state_from=min(sc.steady_state_from, float(duration) / 2))
    cfg = config if isinstance(config, ControllerConfig) else load_config(config)
    if controller:
        cfg = cfg.replace(law=controller)
    # The checks generate makes, M of (5) included, naming the keyword (or the file).
    plant = None if params is None else plant_params(params, m, "wmr_codegen.simulate(params=...)")
    from wmr_codegen.controller.robot import for_robot
    from wmr_codegen.sim.plant import plant_unmodeled
    from wmr_codegen.unmodeled import run_top_speed_source

    unmodeled = None if params is None else plant_unmodeled(params, "wmr_codegen.simulate(params=...)")
    robot = m.unmodeled if unmodeled is None else unmodeled
    cfg = for_robot(cfg, m, unmodeled=unmodeled, speed_from=run_top_speed_source(  # normalized keys in the robot's units
        unmodeled, "wmr_codegen.simulate(params=...)" if isinstance(params, dict) else str(params), m))
    rated_torque = tau_max is None and not sc.tau_max
    if rated_torque:  # the robot's rated torque limit, when the scenario sets none
        sc = sc.replace(tau_max=m.ratings.plant_torque_limit)
    sc = time_scenario(sc if tau_max is None else sc.replace(tau_max=float(tau_max)), m, cfg)  # a path, timed for this robot
    if bound is not None:
        sc = sc.replace(tracking_bound=bound)
    check_reachable(sc, m.params, cfg, rate, run_top_speed_source(
        unmodeled, "wmr_codegen.simulate(params=...)" if isinstance(params, dict) else str(params), m))
    run = RunInputs(params=dict(plant) if plant else None, unmodeled=unmodeled, slip_scale=float(slip_scale),
                    noise=tuple(float(v) for v in noise), seed=int(seed), tau_max=tau_max, tau_dist=None if tau_dist is None else
                    tuple(tau_dist), initial_pose=None if initial_pose is None else tuple(initial_pose))
    from wmr_codegen.sim import feasibility

    config_file = None if isinstance(config, ControllerConfig) or config is None else str(config)
    robot_file = (str(params) if isinstance(params, (str, Path)) else "params") if unmodeled else str(m.source)
    sources = feasibility.limit_sources(robot, robot_file, config_file,
                                        "tau_max" if tau_max is not None else
                                        feasibility.rated_torque_source(m) if rated_torque else None, sc)
    verdict = feasibility.check_before_run(effective_scenario(sc, resolved_inputs(sc, run)), m, cfg, params=plant,
                                           slip_scale=float(slip_scale), unmodeled=robot, allow=allow_infeasible,
                                           sources=sources, option="allow_infeasible=True")
    from wmr_codegen.sensors.suite import estimator_for, load_suite

    suite = sensors if isinstance(sensors, SensorSuite) else load_suite(sensors)
    if any(noise) and not suite.ideal:
        raise InputError("wmr_codegen.simulate", "noise", f"white noise applies to the ideal sensors only; {suite.name!r} models its own")
    estimator = estimator_for(suite, estimator, "wmr_codegen.simulate", "estimator")
    if not suite.ideal and estimator != "hold":  # the firmware's wheel observer runs at the rate
        from wmr_codegen.controller.config import default_config_path
        from wmr_codegen.estimator.settings import check_wheel_bandwidth

        shown = config_file or ("wmr_codegen.simulate(config=...)" if config is not None else str(default_config_path()))
        check_wheel_bandwidth(cfg.wheel_bandwidth, float(rate), shown, "the keyword rate")
    return run_one(m, build_controller(m, cfg), sc, run, rate=rate, backend=backend, sensors=suite, firmware=estimator,
                   feasibility=verdict)


def _other_executor(scenario, *, controller, config, model, params, noise, tau_dist, initial_pose, slip_scale, seed, tau_max,
                    duration, rate, backend, sensors, estimator, bound, allow_infeasible, controller_impl, mode,
                    integrator) -> Run:
    """The SIL and continuous executors, through what `wmr-codegen simulate` runs (sim.single), with
    the keywords' checks of the command line's options."""
    from wmr_codegen.sim.results import summarize
    from wmr_codegen.sim.single import run_single

    def refuse(key: str, why: str) -> InputError:
        return InputError("wmr_codegen.simulate", key, why)

    if controller_impl not in ("casadi", "c", "c-float"):
        raise refuse("controller_impl", f"must be 'casadi', 'c' or 'c-float' (got {controller_impl!r})")
    if mode not in ("sampled", "continuous"):
        raise refuse("mode", f"must be 'sampled' or 'continuous' (got {mode!r})")
    if mode == "continuous" and controller_impl != "casadi":
        raise refuse("controller_impl", "applies to mode='sampled' only (the continuous mode runs the CasADi law)")
    if mode == "sampled" and integrator is not None:
        raise refuse("integrator", "applies to mode='continuous' only")
    for key, given in (("params", params is not None), ("noise", any(noise)), ("tau_dist", tau_dist is not None),
                       ("initial_pose", initial_pose is not None)):
        if given:
            raise refuse(key, "is an input of the parametric loop: needs mode='sampled' with controller_impl='casadi'")
    for key, value in (("scenario", scenario), ("config", config), ("model", model), ("sensors", sensors)):
        if isinstance(value, (Scenario, ControllerConfig, Model, SensorSuite)):
            raise refuse(key, f"a {type(value).__name__} object needs controller_impl='casadi' and mode='sampled'; give its name or file")
    one = run_single(scenario, law=controller, config=None if config is None else Path(config), mode=mode, integrator=integrator,
                     controller_impl=controller_impl, rate=rate, duration=duration, tau_max=tau_max,
                     model=None if model is None else Path(model), slip_scale=None if mode == "continuous" else slip_scale,
                     seed=seed, backend=backend, sensors=sensors, estimator=estimator, tracking_bound=bound,
                     allow_infeasible=allow_infeasible)
    return Run(one.result, summarize(one.result, one.scenario, one.criteria), one.scenario,
               RunInputs(slip_scale=float(slip_scale), seed=int(seed), tau_max=tau_max))
