"""Closed-loop simulation of the plant (5) with a controller, on CasADi.

Three modes:
- sampled (default): the controller step runs at `rate` with a zero-order hold
  and the plant is integrated between samples by fixed-step RK4: the one loop
  definition of wmr_codegen.sim.loop, on its compiled executor (or the SX VM).
- sil: the same definition's stages, but the controller is the compiled C from
  an export directory (double or float32), called through ctypes every sample.
- continuous: the continuous-time law and adaptation under a CasADi
  integrator (cvodes, idas, rk, collocation), chunk by chunk, so that a
  stalling solver is stopped, reported, and what it computed is kept.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import casadi as ca
import numpy as np

from wmr_codegen.controller.core import N_DIAG, Controller
from wmr_codegen.model import Model
from wmr_codegen.sim.scenario import Scenario
from wmr_codegen.sim.series import SimResult, _gains, _sampled_result  # noqa: F401 (re-exported)

INTEGRATORS = ("cvodes", "idas", "rk", "collocation")
Progress = Callable[[float], None]


def _clip(tau, tau_max: float):
    return tau if tau_max <= 0 else ca.fmin(ca.fmax(tau, -tau_max), tau_max)


def plant_step_function(model: Model, scenario: Scenario, dt: float, substeps: int) -> ca.Function:
    """x(t) -> x(t + dt) under a held torque: xdot of (5) with the scenario's slip (31).

    CasADi's "rk" integrator (classical RK4, `substeps` steps per sample) with
    `simplify`, so that the step is a plain function that expands to SX and
    code-generates (sim/plant.py). It equals the hand-written RK4 it replaced
    (tests/test_compiled.py).
    """
    from wmr_codegen.sim.plant import rk4_step

    dist = ca.DM(scenario.tau_dist)

    def xdot(x, tau, t, _p):
        return model.functions["xdot"](x, tau, scenario.slip_values(t), scenario.slip_values(t, 1), dist)

    step = rk4_step(xdot, 0, dt, substeps)
    x, tau, t = ca.SX.sym("x", 5), ca.SX.sym("tau", 2), ca.SX.sym("t")
    return ca.Function("plant_step", [x, tau, t], [step(x, tau, t, ca.SX(0, 1))], ["x", "tau", "t"], ["x_next"])


def simulate_sampled(
    model: Model, controller: Controller, scenario: Scenario, rate: float = 1000.0, substeps: int = 1, backend: str = "auto",
    slip_scale: float = 1.0,
) -> SimResult:
    """Sampled-data closed loop: the loop definition (wmr_codegen.sim.loop), compiled (or in the SX virtual machine).
    slip_scale multiplies the slips of (31)."""
    from wmr_codegen.sim.compiled import ClosedLoop, RunInputs, _neutral

    loop = ClosedLoop(model, controller, _neutral(scenario), rate=rate, substeps=substeps, backend=backend)
    run = RunInputs(tau_max=scenario.tau_max, tau_dist=scenario.tau_dist, initial_pose=scenario.initial_pose,
                    slip_scale=float(slip_scale))
    res = loop.run_full(run)
    res.meta.pop("backend", None)
    return res


def simulate_sil(
    model: Model,
    controller: Controller,
    scenario: Scenario,
    c_dir: Path,
    precision: str = "double",
    rate: float = 1000.0,
    substeps: int = 1,
    progress: Progress | None = None,
    stepper=None,
    sensors=None,
    seed: int = 0,
    firmware: str = "ekf",
    cut: str = "meas",
    slip_scale: float = 1.0,
) -> SimResult:
    """Software in the loop: the loop definition's stages, compiled, with the C controller behind their port.

    slip_scale multiplies the slips of (31), as in the compiled loop (a run-time input of the stages).

    `stepper`, when given, replaces the library compiled from c_dir: any object with
    mem() and step(meas, ref, dt) -> (tau, diag), such as the PIL target (wmr_codegen.pil).
    sensors: a sensors.suite.SensorSuite (default ideal); seed: of its draws.
    cut "raw" (raw sensors, firmware "ekf" or "cv"): the stages stop at the raw frame and the
    C estimator exported into c_dir (estimator.cexport) runs before the C controller (or the
    stepper runs both, as the PIL target does).
    """
    from wmr_codegen.cbuild import find_compiler, load_controller
    from wmr_codegen.sim.loop.executors import key_inputs
    from wmr_codegen.sim.loop.port import port_library
    from wmr_codegen.sim.loop.definition import IDEAL
    from wmr_codegen.sensors import stage
    from wmr_codegen.sim.compiled import ClosedLoop, RunInputs, _neutral, native_lanes

    suite = IDEAL if sensors is None else sensors
    if cut == "raw" and (suite.ideal or firmware not in ("ekf", "cv")):
        raise ValueError("the raw cut needs raw sensors and an EKF firmware ('ekf' or 'cv')")
    if stepper is not None:
        lib = stepper
    elif cut == "raw":
        from wmr_codegen.estimator.cbuild import CFirmwarePair

        lib = CFirmwarePair(c_dir, precision)
        lib.init(scenario.initial_pose, stage.firmware_param_values(suite, rate, controller.config.estimator_settings()))
    else:
        lib = load_controller(c_dir, precision, controller.n_mem, N_DIAG)
    neutral = _neutral(scenario)
    loop = ClosedLoop(model, controller, neutral, rate=rate, substeps=substeps, backend="sx", sensors=suite, firmware=firmware)
    cc = find_compiler()
    # The scalar build's vector math (sim.compiled), so that the stages compute what the compiled loop does.
    inputs = key_inputs(model, controller.config, neutral, rate, substeps, 1, "native", cc, loop.vmath, sensors=suite,
                        vmath_width=min(loop.lanes, 4, native_lanes()), firmware=loop.firmware)
    stages = port_library(inputs, cc, lambda: loop.definition, scenario.name, cut)
    run = RunInputs(tau_max=scenario.tau_max, tau_dist=scenario.tau_dist, seed=seed, slip_scale=float(slip_scale))
    draws = None if suite.ideal else np.random.default_rng(seed).standard_normal((loop.n, loop.layout.n_noise))
    t0 = time.perf_counter()
    sens0 = (stage.sensor_initial_state(suite, rate, scenario.initial_pose) if cut == "raw" else
             stage.initial_state(suite, rate, scenario.initial_pose, loop.firmware))
    Y, refused = stages.run(loop.theta(run), np.asarray(scenario.initial_state(), float), sens0, loop.n, loop.dt, lib,
                            loop.reference, draws, progress=progress)
    wall = time.perf_counter() - t0
    res = _sampled_result(Y, loop.times[: Y.shape[1]], controller, wall, f"sil-{precision}",
                          {"rate": rate, "substeps": substeps, "controller_impl": "c" if precision == "double" else "c-float",
                           **({"cut": cut} if cut != "meas" else {})})
    if refused is not None and res.status == "finished":
        # The controller refused sample k: the run stops there. With the meas cut its input is the
        # estimate (the reference and dt are finite), so WMR_ERR_INPUT means a non-finite estimate.
        k = refused.samples
        res.status, res.t_reached = "stopped", float(loop.times[max(k - 1, 0)])
        res.message = f"{refused.reason} at t = {loop.times[min(k, loop.n - 1)]:.4f} s"
        res.nonfinite = "estimate" if cut == "meas" and refused.status == 1 and not suite.ideal else "controller output"
    return res


def integrator_options(name: str, chunk: float, max_steps: int) -> dict:
    if name == "cvodes":
        return {"max_num_steps": max_steps, "abstol": 1e-8, "reltol": 1e-6}
    if name == "idas":
        return {"max_num_steps": max_steps, "abstol": 1e-8, "reltol": 1e-6}
    if name == "rk":
        return {"number_of_finite_elements": max(1, int(round(chunk * 1000)))}
    if name == "collocation":
        return {"number_of_finite_elements": max(1, int(round(chunk * 200))), "interpolation_order": 3}
    raise ValueError(f"unknown integrator {name!r} (choose from {', '.join(INTEGRATORS)})")


def simulate_continuous(
    model: Model,
    controller: Controller,
    scenario: Scenario,
    integrator: str = "cvodes",
    output_dt: float = 0.01,
    chunk: float = 0.5,
    max_steps: int = 20000,
    max_wall_s: float = 120.0,
    progress: Progress | None = None,
) -> SimResult:
    """The continuous-time law under a CasADi integrator; never hangs.

    The horizon is integrated in chunks with an output grid; each chunk is
    capped at `max_steps` solver steps and the whole run at `max_wall_s`. On a
    failure the run stops, says when and why, and keeps every chunk done.
    """
    n_adapt = controller.n_adapt
    # A path's reference is CasADi's bspline of t, which takes MX; the harmonic forms stay SX.
    sym = ca.MX.sym if scenario.symbolic == "MX" else ca.SX.sym
    x, adapt = sym("x", 5), sym("adapt", n_adapt)
    tau_s, t_off = sym("t"), sym("t_offset")
    t = tau_s + t_off
    tau, adapt_dot, diag = controller.law(x, scenario.ref(t), scenario.ref_acc(t), adapt)
    applied = _clip(tau, scenario.tau_max)
    xdot = model.functions["xdot"](x, applied, scenario.slip_values(t), scenario.slip_values(t, 1), ca.DM(scenario.tau_dist))
    z = ca.vertcat(x, adapt)
    n_out = int(round(chunk / output_dt))
    grid = list(np.arange(1, n_out + 1) * output_dt)
    opts = integrator_options(integrator, chunk, max_steps)
    F = ca.integrator("closed_loop", integrator, {"x": z, "t": tau_s, "p": t_off, "ode": ca.vertcat(xdot, adapt_dot)}, 0.0, grid, opts)
    t_abs = sym("t_abs")
    tau_o, _, diag_o = controller.law(x, scenario.ref(t_abs), scenario.ref_acc(t_abs), adapt)
    outputs = ca.Function(
        "outputs", [z, t_abs],
        [ca.vertcat(x, tau_o, _clip(tau_o, scenario.tau_max), diag_o, adapt[: 2 + 2 * controller.config.n_sigma])],
    )
    n_chunks = int(np.ceil(scenario.duration / chunk - 1e-9))
    z0 = np.r_[scenario.initial_state(), controller.adapt0]
    cols, times = [np.array(outputs(z0, 0.0)).ravel()], [0.0]
    status, msg = "finished", ""
    t0 = time.perf_counter()
    for i in range(n_chunks):
        start = i * chunk
        try:
            # CasADi prints the whole argument dump of a failing call on stderr; keep
            # it off the terminal and report one line (the dump goes with the capture).
            from wmr_codegen.sim.quiet import captured_stderr

            with captured_stderr():
                res = F(x0=z0, p=start)
        except RuntimeError as exc:
            reason = next((ln.strip() for ln in reversed(str(exc).splitlines()) if ln.strip()), type(exc).__name__)
            status, msg = "stopped", f"{integrator} failed in [{start:.2f}, {start + chunk:.2f}] s: {reason[:200]}"
            break
        zf = np.array(res["xf"])
        if not np.all(np.isfinite(zf)):
            status, msg = "stopped", f"{integrator} returned non-finite values in [{start:.2f}, {start + chunk:.2f}] s"
            break
        for j in range(n_out):
            tj = start + grid[j]
            if tj > scenario.duration + 1e-9:
                break
            cols.append(np.array(outputs(zf[:, j], tj)).ravel())
            times.append(tj)
        z0 = zf[:, -1]
        if progress:
            progress(min(1.0, (i + 1) / n_chunks))
        if time.perf_counter() - t0 > max_wall_s:
            status, msg = "stopped", f"wall-time cap of {max_wall_s:.0f} s reached at t = {times[-1]:.2f} s"
            break
    wall = time.perf_counter() - t0
    Y = np.array(cols).T
    res = _sampled_result(Y, np.array(times), controller, wall, f"continuous-{integrator}", {"integrator": integrator, "output_dt": output_dt, "controller_impl": "casadi"})
    if status != "finished":
        res.status, res.message, res.t_reached = status, msg, float(times[-1])
    return res
