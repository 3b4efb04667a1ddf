"""`wmr-codegen pil`: the float32 controller in closed loop on an emulated Cortex-M4F.

The plant runs on the host (the sampled runner's RK4 step), the controller runs on QEMU's
mps2-an386, and the two exchange binary frames every sample (templates/pil_target.c). The
same closed loop then runs with the host float build (SIL) and with CasADi in double, and
the three are compared: torques, trajectories, and the target's instruction count, stack
and code size. With raw sensors the loop is cut at the raw frame (controller_port(cut="raw")):
the host sends encoders, gyro and fix, the target runs the estimator firmware's C
(estimator.cexport) and then the controller, and the host SIL reference runs the same two
in float on the host.
"""
from __future__ import annotations

import json
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from wmr_codegen.fsutil import PIL_KIND
from wmr_codegen.pil.build import build_target, export_c
from wmr_codegen.pil.target import PilTarget
from wmr_codegen.pil.toolchain import require_tools

if TYPE_CHECKING:
    from wmr_codegen.controller.core import Controller
    from wmr_codegen.model import Model
    from wmr_codegen.pil.build import TargetImage
    from wmr_codegen.sim.runner import SimResult
    from wmr_codegen.sim.scenario import Scenario

# The PIL goals (docs/DECISIONS.md, section 9), checked and reported (not enforced) in the summary.
GOALS = {"max_rel_diff_vs_host_float": 1e-4, "instructions_per_step_mean": 2500,
         "controller_text_bytes": 8192, "stack_bytes_measured": 512}
# With raw sensors, estimator and controller together.
GOALS_RAW = {"instructions_per_step_mean": 8000, "controller_text_bytes": 24576, "stack_bytes_measured": 1024,
             "max_abs_position_diff_vs_host_float": 1e-3}


# What the summary carries of the target loop's own summary (sim.results.summarize): its verdict and
# the figures that it rests on.
VERDICT_KEYS = ("status", "message", "finished", "t_reached", "tracking_bound", "steady_state_max_abs_e",
                "steady_state_peak_abs_tau", "steady_state_saturated_fraction", "steady_state_vd_capped_fraction",
                "tau_variation", "wheel_speed_bound", "torque_limit", "estimator_rms_position_error", "estimator_bound",
                "feasible", "feasible_wheel_speed", "feasible_torque_share")


def rel_diff(a: np.ndarray, b: np.ndarray) -> float:
    """Normwise relative difference of torque vectors (2 x n): max over samples of
    |a_k - b_k|_inf / max(1 N m, |b_k|_inf). Relative for large torques, absolute below 1 N m."""
    if a.size == 0:
        return 0.0
    return float(np.max(np.max(np.abs(a - b), axis=0) / np.maximum(1.0, np.max(np.abs(b), axis=0))))


def rel_diff_elementwise(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| / max(1 N m, |b|) wheel by wheel: harsh on a wheel whose torque crosses zero."""
    if a.size == 0:
        return 0.0
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))


def host_float_replay(controller: Controller, c_dir: Path, res: SimResult, target: PilTarget, dt: float) -> np.ndarray:
    """The host float build (cbuild) on exactly what the target saw: isolates libm and compiler differences."""
    from wmr_codegen.cbuild import load_controller
    from wmr_codegen.controller.core import N_DIAG

    lib = load_controller(c_dir, "float", controller.n_mem, N_DIAG)
    out = np.empty((2, res.t.size))
    for k in range(res.t.size):
        lib.set_mem(target.mem_before[k])
        out[:, k] = lib.step(target.inputs[k][:5], target.inputs[k][5:], dt)[0]
    return out


def host_float_estimator_replay(c_dir: Path, target: PilTarget, suite, rate: float, pose0, n_state: int,
                                settings=None) -> np.ndarray:
    """The host float estimator (estimator.cbuild) on exactly the frames the target saw: meas (5 x n)."""
    from wmr_codegen.estimator.cbuild import load_estimator
    from wmr_codegen.sensors.stage import firmware_param_values

    est = load_estimator(c_dir, "float", n_state)
    if est.init(pose0, firmware_param_values(suite, rate, settings)) != 0:
        raise RuntimeError("wmr_estimator_init refused the suite's figures")
    out = np.empty((5, len(target.frames)))
    for k, f in enumerate(target.frames):
        status, out[:, k] = est.step(f, 1.0 / rate)
        if status != 0:
            raise RuntimeError(f"wmr_estimator_step returned {status} on the host at sample {k}")
    return out


def casadi_replay(controller: Controller, res: SimResult, target: PilTarget, dt: float) -> np.ndarray:
    """CasADi's double step on exactly what the target saw: its inputs and its memory before each step."""
    n = res.t.size
    seen = np.array(target.inputs[:n]).T
    mem = np.array(target.mem_before[:n]).T
    tau, _, _ = controller.step.map(n)(seen[:5], seen[5:], mem, dt)
    return np.array(tau)


def pil_closed_loop(model: Model, controller: Controller, scenario: Scenario, tmp: Path, rate: float = 1000.0,
                    say: Callable[[str], None] = lambda msg: None, opt: str = "-O2", sensors=None, seed: int = 0,
                    firmware: str = "ekf", slip_scale: float = 1.0) -> tuple[SimResult, PilTarget, TargetImage, Path]:
    """Export, cross-compile and run the closed loop on the target; (result, target, image, c_dir).

    slip_scale multiplies the slips of (31) in the host's plant.

    With raw sensors the target runs the estimator firmware (`firmware`: "ekf" or "cv") too.
    """
    from wmr_codegen.controller.core import N_DIAG
    from wmr_codegen.sim.runner import simulate_sil

    require_tools()
    raw = sensors is not None and not sensors.ideal
    c_dir = export_c(model, controller, tmp)
    if raw:
        export_firmware(model, sensors, rate, firmware, tmp)
    say(f"cross-compiling the float32 {'estimator, ' if raw else ''}controller and the target program")
    image = build_target(c_dir, tmp / "build", opt=opt, raw=raw)
    say(f"closed loop on the emulated Cortex-M4F, {scenario.duration:g} s")
    target = PilTarget(image.elf, tmp / "run", controller.n_mem, N_DIAG, raw=raw)
    t0 = time.perf_counter()
    try:
        if raw:
            from wmr_codegen.sensors.stage import firmware_param_values

            target.init_estimator(scenario.initial_pose, firmware_param_values(sensors, rate, controller.config.estimator_settings()))
        pil = simulate_sil(model, controller, scenario, c_dir, "float", rate=rate, stepper=target, sensors=sensors, seed=seed,
                           firmware=firmware, cut="raw" if raw else "meas", slip_scale=slip_scale)
    finally:
        target.exit_status = target.close()
    pil.mode, pil.wall_s = "pil-cortex-m4f", time.perf_counter() - t0
    return pil, target, image, c_dir


def export_firmware(model: Model, suite, rate: float, firmware: str, dest: Path) -> Path:
    """The C of the estimator firmware for this suite and rate, under dest/c beside the controller's."""
    from wmr_codegen.estimator.cexport import export_c as export_estimator
    from wmr_codegen.estimator.firmware import build_firmware
    from wmr_codegen.estimator.functions import load_functions

    fw = build_firmware(load_functions(model.source).functions, firmware, suite.latency_samples(rate), suite.fix_heading_sigma > 0)
    return export_estimator(fw, model.params, dest)


def measure_on_target(model: Model, controller: Controller, scenario: Scenario) -> dict:
    """Instructions per step (mean, max) of a closed loop on the target, for `bench`."""
    with tempfile.TemporaryDirectory(prefix="wmr-pil-") as tmp:
        pil, target, image, _ = pil_closed_loop(model, controller, scenario, Path(tmp))
    instr = target.instructions()
    return {"instructions_per_step_mean": float(np.mean(instr)), "instructions_per_step_max": float(np.max(instr)),
            "stack_bytes_measured": int(max(target.stack)), "controller_text_bytes": image.controller_linked_text}


def run_pil(model: Model, controller: Controller, scenario: Scenario, out_dir: Path, rate: float = 1000.0,
            progress: Callable[[str], None] | None = None, opt: str = "-O2", sensors=None, seed: int = 0,
            slip_scale: float = 1.0, feasibility=None) -> dict:
    """Run the PIL closed loop and its two references; write summary.json, report.md, timeseries.csv.

    sensors: a sensors.suite.SensorSuite (default ideal); the references run on the same draws (seed)
    and the same slip scale (a factor on the slips of (31)). The summary's status is the target
    loop's verdict (sim.verdict) against the scenario's tracking bound, with feasibility
    (sim.feasibility.Feasibility) the assessment before the run, if any.
    """
    from wmr_codegen.sim.loop.definition import IDEAL
    from wmr_codegen.sim.compiled import RunInputs, run_one
    from wmr_codegen.sim.results import estimator_errors, summarize, timeseries_csv
    from wmr_codegen.sim.runner import simulate_sil
    from wmr_codegen.sim.verdict import criteria_for

    from wmr_codegen.fsutil import check_output_dir

    check_output_dir(out_dir, PIL_KIND)  # before the build and the emulation, as the command line does
    suite = IDEAL if sensors is None else sensors
    raw = not suite.ideal
    say = progress or (lambda msg: None)
    dt = 1.0 / rate
    with tempfile.TemporaryDirectory(prefix="wmr-pil-") as tmp_name:
        pil, target, image, c_dir = pil_closed_loop(model, controller, scenario, Path(tmp_name), rate, say, opt, suite, seed,
                                                      slip_scale=slip_scale)
        exit_status = target.exit_status
        say("host float SIL and CasADi double, same closed loop")
        host = simulate_sil(model, controller, scenario, c_dir, "float", rate=rate, sensors=suite, seed=seed,
                            cut="raw" if raw else "meas", slip_scale=slip_scale)
        dbl = run_one(model, controller, scenario, RunInputs(seed=seed, slip_scale=float(slip_scale)), rate=rate,
                      sensors=suite).result
        tau_host_same = host_float_replay(controller, c_dir, pil, target, dt)
        if raw:
            from wmr_codegen.estimator.firmware import state_size

            n_state = state_size("ekf", suite.latency_samples(rate))
            meas_host_same = host_float_estimator_replay(c_dir, target, suite, rate, scenario.initial_pose, n_state,
                                                         controller.config.estimator_settings())
            meas_target = np.array(target.inputs)[:, :5].T
    tau_casadi = casadi_replay(controller, pil, target, dt)
    n = min(pil.t.size, host.t.size, dbl.t.size)
    instr = target.instructions()[: pil.t.size]
    qemu = subprocess.run(["qemu-system-arm", "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    pil.meta["c"] = model.params["c"]
    judged = summarize(pil, scenario, criteria_for(scenario, controller.config, suite, feasibility, rate))
    summary = {
        "scenario": scenario.name,
        "law": controller.config.law,
        "sensors": suite.name,
        "estimator": "ekf" if raw else "none",
        "cut": "raw" if raw else "meas",
        "duration_s": scenario.duration,
        "rate_hz": rate,
        "steps": int(pil.t.size),
        # The target loop's verdict: ok only within the tracking bound (sim.verdict), and its figures.
        **{k: judged[k] for k in VERDICT_KEYS if k in judged},
        "target": "QEMU mps2-an386, Cortex-M4F (fpv4-sp-d16), -icount shift=0",
        "target_opt": opt,
        "qemu": qemu,
        "target_exit_status": exit_status,
        "inputs_sha256": target.inputs_hash,
        "max_abs_diff_vs_host_float": float(np.max(np.abs(pil.tau[:, :n] - host.tau[:, :n]))) if n else 0.0,
        "max_rel_diff_vs_host_float": rel_diff(pil.tau[:, :n], host.tau[:, :n]),
        "max_rel_diff_vs_host_float_elementwise": rel_diff_elementwise(pil.tau[:, :n], host.tau[:, :n]),
        "max_abs_diff_vs_host_float_same_inputs": float(np.max(np.abs(pil.tau - tau_host_same))) if n else 0.0,
        "max_rel_diff_vs_host_float_same_inputs": rel_diff(pil.tau, tau_host_same),
        "max_abs_diff_vs_casadi": float(np.max(np.abs(pil.tau - tau_casadi))) if n else 0.0,
        "max_abs_meas_position_diff_vs_host_float_same_frames":
            float(np.max(np.abs(meas_target[:2] - meas_host_same[:2]))) if raw and n else 0.0,
        "max_abs_meas_heading_diff_vs_host_float_same_frames":
            float(np.max(np.abs(meas_target[2] - meas_host_same[2]))) if raw and n else 0.0,
        "max_rel_diff_vs_casadi": rel_diff(pil.tau, tau_casadi),
        "max_abs_state_diff_vs_host_float": float(np.max(np.abs(pil.x[:, :n] - host.x[:, :n]))) if n else 0.0,
        "max_abs_position_diff_vs_host_float": float(np.max(np.abs(pil.x[:2, :n] - host.x[:2, :n]))) if n else 0.0,
        "max_abs_position_diff_vs_casadi": float(np.max(np.abs(pil.x[:2, :n] - dbl.x[:2, :n]))) if n else 0.0,
        "max_abs_state_diff_vs_casadi": float(np.max(np.abs(pil.x[:, :n] - dbl.x[:, :n]))) if n else 0.0,
        "max_abs_tau_diff_closed_loop_vs_casadi": float(np.max(np.abs(pil.tau[:, :n] - dbl.tau[:, :n]))) if n else 0.0,
        "instructions_per_step_mean": float(np.mean(instr)),
        "instructions_per_step_median": float(np.median(instr)),
        "instructions_per_step_max": float(np.max(instr)),
        "instructions_per_step_min": float(np.min(instr)),
        "estimator_instructions_per_step_mean": float(np.mean(target.estimator_instructions())) if raw else 0.0,
        "estimator_instructions_per_step_max": float(np.max(target.estimator_instructions())) if raw else 0.0,
        "instructions_per_systick_tick": target.instructions_per_tick,
        "timing_overhead_instructions": target.overhead_instructions,
        "stack_bytes_measured": int(max(target.stack)),
        "stack_bytes_static": image.stack_bytes_static,
        "controller_text_bytes": image.controller_linked_text,
        "controller_object_text_bytes": image.controller_sizes["text"],
        "controller_data_bytes": image.controller_sizes["data"],
        "controller_bss_bytes": image.controller_sizes["bss"],
        "controller_state_bytes": target.state_bytes,
        "image_text_bytes": image.image_sizes["text"],
        "heap_symbols_in_image": image.heap_symbols,
        "pil_wall_s": pil.wall_s,
        # What the target's estimate was worth: steady-state RMS against the plant's truth.
        **estimator_errors(pil, pil.t >= scenario.steady_state_from),
    }
    summary["goals"] = {k: {"goal": g, "measured": summary[k], "met": summary[k] <= g} for k, g in (GOALS_RAW if raw else GOALS).items()}
    summary["goals"]["no_heap_in_image"] = {"goal": [], "measured": image.heap_symbols, "met": not image.heap_symbols}

    def fill(d: Path) -> None:
        (d / "pil").mkdir()
        (d / "pil" / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        (d / "pil" / "stack_usage.json").write_text(json.dumps(image.stack_frames, indent=2, sort_keys=True) + "\n")
        (d / "timeseries.csv").write_text(timeseries_csv(pil))
        (d / "report.md").write_text(report_markdown(summary))
        (d / "manifest.json").write_text(json.dumps({"generator": "wmr-codegen", "kind": PIL_KIND}) + "\n")

    from wmr_codegen.fsutil import write_directory_atomically

    write_directory_atomically(out_dir, fill, PIL_KIND)
    return summary


def report_markdown(s: dict) -> str:
    g = s["goals"]

    def mark(key: str) -> str:
        if key not in g:
            return "no goal"
        return ("met" if g[key]["met"] else "**not met**")

    def goal(key: str, unit: str = "") -> str:
        return f"<= {g[key]['goal']:g}{unit}: {mark(key)}" if key in g else ""

    raw = s.get("cut") == "raw"
    what = "estimator firmware and controller" if raw else "controller"

    def _fmt(v, unit):
        return "-" if v is None else f"{v:.3g}{unit}"

    return f"""# Processor in the loop: {s['scenario']}, law '{s['law']}'

{s['steps']} samples at {s['rate_hz']:g} Hz ({s['duration_s']:g} s). The plant runs on the host; the float32
{what} run on {s['target']} ({s['qemu']}), one binary frame each way per sample.

Status: **{s['status']}**: {s['message']}.

Relative differences are normwise: max over samples of |tau_a - tau_b|_inf / max(1 N m, |tau_b|_inf).

| comparison | max abs | max rel |
| --- | --- | --- |
| target torque vs host float SIL (closed loop) | {s['max_abs_diff_vs_host_float']:.3g} N m | {s['max_rel_diff_vs_host_float']:.3g} (wheel by wheel: {s['max_rel_diff_vs_host_float_elementwise']:.3g}) |
| target torque vs host float build (same inputs and memory) | {s['max_abs_diff_vs_host_float_same_inputs']:.3g} N m | {s['max_rel_diff_vs_host_float_same_inputs']:.3g} |
| target torque vs CasADi double step (same inputs and memory) | {s['max_abs_diff_vs_casadi']:.3g} N m | {s['max_rel_diff_vs_casadi']:.3g} |
| target estimate vs host float estimator (same raw frames): position, heading | {s['max_abs_meas_position_diff_vs_host_float_same_frames']:.3g} m, {s['max_abs_meas_heading_diff_vs_host_float_same_frames']:.3g} rad | |
| target estimate vs the plant's truth, steady-state RMS: position, heading | {_fmt(s['estimator_rms_position_error'], ' m')}, {_fmt(s['estimator_rms_heading_error'], ' rad')} | |
| trajectory vs host float SIL | {s['max_abs_state_diff_vs_host_float']:.3g} | |
| trajectory vs CasADi double closed loop | {s['max_abs_state_diff_vs_casadi']:.3g} | |

| target figure | value | goal |
| --- | --- | --- |
| instructions per step, mean / median / max | {s['instructions_per_step_mean']:.0f} / {s['instructions_per_step_median']:.0f} / {s['instructions_per_step_max']:.0f} | mean {goal('instructions_per_step_mean')} |
| of which the estimator, mean / max | {s['estimator_instructions_per_step_mean']:.0f} / {s['estimator_instructions_per_step_max']:.0f} | |
| trajectory vs host float SIL, position | {s['max_abs_position_diff_vs_host_float']:.3g} m | {goal('max_abs_position_diff_vs_host_float', ' m')} |
| stack, measured by painting (incl. libm) | {s['stack_bytes_measured']} B | {goal('stack_bytes_measured', ' B')} |
| stack, static chain from -fstack-usage (libm excluded) | {s['stack_bytes_static']} B | |
| {what}: code and constants kept in the linked image (--gc-sections) | {s['controller_text_bytes']} B | {goal('controller_text_bytes', ' B')} |
| controller objects text / data / bss (incl. CasADi's unused introspection functions) | {s['controller_object_text_bytes']} / {s['controller_data_bytes']} / {s['controller_bss_bytes']} B | |
| controller state struct (caller-owned) | {s['controller_state_bytes']} B | |
| whole image text (with libm) | {s['image_text_bytes']} B | |
| heap symbols in the linked image | {', '.join(s['heap_symbols_in_image']) or 'none'} | none: {mark('no_heap_in_image')} |

Torque equality with the host float build: {s['max_rel_diff_vs_host_float']:.3g} against the goal 1e-4,
{mark('max_rel_diff_vs_host_float')}. Instructions are counted with SysTick under `-icount shift=0`,
{s['instructions_per_systick_tick']:g} instructions per tick (calibrated on the target), so one step's count
has a resolution of one tick; the mean over {s['steps']} steps does not.
"""
