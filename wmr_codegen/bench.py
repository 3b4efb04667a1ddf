"""`wmr-codegen bench`: speed and size of the controller and the runner, with baselines.

Every figure is measured in the same run as its baseline: the C step against
one CasADi call from Python, and the CasADi sampled runner against a plain
scipy.integrate.solve_ivp loop of the same closed loop.
"""
from __future__ import annotations

import re
import shutil
import statistics
import subprocess
import tempfile
import time
import timeit
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from wmr_codegen.cbuild import FLOAT_FLAGS, STRICT_FLAGS, compiler
from wmr_codegen.cexport import arithmetic_operation_count, kernel_function, template_text

if TYPE_CHECKING:
    from wmr_codegen.controller.core import Controller
    from wmr_codegen.model import Model
    from wmr_codegen.sim.scenario import Scenario



def _text_bytes(size_tool: str, objects: list[Path]) -> int | None:
    if not shutil.which(size_tool):
        return None
    out = subprocess.run([size_tool, "-t", *map(str, objects)], capture_output=True, text=True, check=True).stdout
    m = re.search(r"^\s*(\d+)\s+\d+\s+\d+\s+\d+\s+\w+\s+\(TOTALS\)", out, re.M)
    return int(m.group(1)) if m else None


def c_step_ns(c_dir: Path, work: Path, precision: str = "double") -> float:
    """Median time of one wmr_controller_step in C (-O2), over 15 batches of 20 000."""
    harness = work / "bench_main.c"
    harness.write_text(template_text("bench_synthetic.c"))
    exe = work / f"bench_{precision}"
    kernel = "wmr_step_double.c" if precision == "double" else "wmr_step_float.c"
    flags = STRICT_FLAGS + (FLOAT_FLAGS if precision == "float" else [])
    subprocess.run(
        [compiler(), *flags, f"-I{c_dir}", "-o", str(exe), str(harness), str(c_dir / "wmr_controller.c"), str(c_dir / kernel), "-lm"],
        check=True, capture_output=True,
    )
    runs = [float(x) for x in subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()]
    return statistics.median(runs)


def record_trajectory(model: "Model", controller: "Controller", scenario: "Scenario", path: Path) -> int:
    """The inputs of every step of a CasADi closed loop (meas, ref, dt), as bench_replay.c reads them."""
    import casadi as ca

    from wmr_codegen.sim.runner import simulate_sampled

    res = simulate_sampled(model, controller, scenario)
    t = ca.SX.sym("t")
    refs = np.array(ca.Function("ref", [t], [scenario.ref(t)]).map(res.t.size)(ca.DM(res.t).T))
    dt = np.full((1, res.t.size), float(res.t[1] - res.t[0]))
    rec = np.ascontiguousarray(np.vstack([res.x, refs, dt]).T, dtype=np.float64)
    path.write_bytes(rec.tobytes())
    return rec.shape[0]


def c_step_trajectory_ns(c_dir: Path, work: Path, record: Path, precision: str, repeats: int = 5) -> dict:
    """Each step of a recorded closed loop, timed one by one (fastest of `repeats` passes).

    Returns the median and the worst step, their ratio and the clock's overhead (ns).
    Issue 9 asks that no input costs 5x the median: subnormal floats used to.
    """
    src = work / "bench_replay.c"
    src.write_text(template_text("bench_replay.c"))
    exe = work / f"bench_replay_{precision}"
    kernel = "wmr_step_double.c" if precision == "double" else "wmr_step_float.c"
    flags = STRICT_FLAGS + (FLOAT_FLAGS if precision == "float" else [])
    subprocess.run(
        [compiler(), *flags, f"-I{c_dir}", "-o", str(exe), str(src), str(c_dir / "wmr_controller.c"), str(c_dir / kernel), "-lm"],
        check=True, capture_output=True,
    )
    out = subprocess.run([str(exe), str(record), str(repeats)], capture_output=True, text=True, check=True).stdout.split()
    overhead, steps = float(out[0]), np.array([float(x) for x in out[1:]])
    med, worst = float(np.median(steps)), float(np.max(steps))
    return {"median_ns": med, "worst_ns": worst, "worst_over_median": worst / med, "p99_ns": float(np.percentile(steps, 99)),
            "clock_overhead_ns": overhead, "steps": int(steps.size)}


def m4_instructions(model: "Model", controller: "Controller", scenario: "Scenario") -> dict | None:
    """Instructions per step on the emulated Cortex-M4F, over a closed loop (None without the tools)."""
    from wmr_codegen.pil.toolchain import missing_tools

    if missing_tools():
        return None
    from wmr_codegen.pil.run import measure_on_target

    return measure_on_target(model, controller, scenario)


def object_sizes(c_dir: Path, work: Path) -> dict[str, int | None]:
    host = []
    for src in ("wmr_controller.c", "wmr_step_double.c"):
        obj = work / (src[:-2] + ".o")
        subprocess.run([compiler(), *STRICT_FLAGS, "-c", str(c_dir / src), "-o", str(obj)], check=True)
        host.append(obj)
    sizes: dict[str, int | None] = {"text_bytes_host": _text_bytes("size", host), "text_bytes_cortex_m4": None}
    if shutil.which("arm-none-eabi-gcc"):
        arm = []
        flags = [*STRICT_FLAGS, *FLOAT_FLAGS, "-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"]
        for src in ("wmr_controller.c", "wmr_step_float.c"):
            obj = work / ("arm_" + src[:-2] + ".o")
            subprocess.run(["arm-none-eabi-gcc", *flags, "-c", str(c_dir / src), "-o", str(obj)], check=True)
            arm.append(obj)
        sizes["text_bytes_cortex_m4"] = _text_bytes("arm-none-eabi-size", arm)
    return sizes


def python_step_us(controller) -> float:
    """One call of the CasADi step function from Python (median of 7 x 200 calls)."""
    meas, ref, mem = np.zeros(5), np.array([4.0, -0.5, 0.4, 0.3]), controller.mem0
    f = controller.step
    runs = timeit.repeat(lambda: f(meas, ref, mem, 1e-3), number=200, repeat=7)
    return statistics.median(runs) / 200 * 1e6


def solve_ivp_baseline_s(model, controller, scenario, rate: float) -> float:
    """The same sampled closed loop, written plainly: a Python loop, solve_ivp per sample."""
    from scipy.integrate import solve_ivp

    dt = 1.0 / rate
    n = int(round(scenario.duration * rate))
    import casadi as ca

    t_sym = ca.SX.sym("t")
    ref_f = ca.Function("ref", [t_sym], [scenario.ref(t_sym)])
    slip_f = ca.Function("slip", [t_sym], [scenario.slip_values(t_sym), scenario.slip_values(t_sym, 1)])
    xdot = model.functions["xdot"]
    x, mem = np.array(scenario.initial_state(), float), controller.mem0.copy()
    t0 = time.perf_counter()
    for k in range(n):
        tk = k * dt
        tau, mem_next, _ = controller.step(x, ref_f(tk), mem, dt)
        tau = np.array(tau).ravel()
        if scenario.tau_max > 0:
            tau = np.clip(tau, -scenario.tau_max, scenario.tau_max)

        def rhs(t, y, tau=tau):
            s, sr = slip_f(t)
            return np.array(xdot(y, tau, s, sr, scenario.tau_dist)).ravel()

        x = solve_ivp(rhs, (tk, tk + dt), x, method="RK45", rtol=1e-6, atol=1e-8).y[:, -1]
        mem = np.array(mem_next).ravel()
    return time.perf_counter() - t0


SATURATION_KEYS = ("steady_state_max_abs_e", "steady_state_peak_abs_tau", "steady_state_saturated_fraction",
                   "tau_variation", "gain_drift", "clipped_fraction", "clipped_sign_changes_per_s", "peak_tau_commanded")


def saturation_figures(model) -> dict:
    """The full-rate torque metrics of the smooth default against the tuned configuration, 30 N m limit.

    Always the whole 40 s of Example 1, --quick or not: the steady state starts at 20 s.
    """
    from wmr_codegen.controller.config import data_path, load_config
    from wmr_codegen.controller.core import build_controller
    from wmr_codegen.sim.results import summarize
    from wmr_codegen.sim.runner import simulate_sampled
    from wmr_codegen.sim.scenario import load_scenario
    from wmr_codegen.sim.verdict import criteria_for

    sc = load_scenario("example1").replace(tau_max=30.0)
    out = {}
    for name, cfg in (("smooth", load_config()), ("tuned", load_config(data_path("controller_tuned.toml")))):
        s = summarize(simulate_sampled(model, build_controller(model, cfg), sc), sc, criteria_for(sc, cfg))
        out[name] = {k: s[k] for k in SATURATION_KEYS}
    return out


def compiled_loop_figures(model, scenario, quick: bool, say) -> dict:
    """The compiled closed loop against its SX path, on Example 1 with the default (smooth) controller, 30 N m limit.

    compile_s is measured into a fresh cache directory; a second build of the
    same loop must then find the library and compile nothing. compiled_run_ms
    is one run returning the in-loop metrics (what a sweep does),
    compiled_full_run_ms one run returning every sample (what simulate does),
    sx_run_ms the same full run in CasADi's virtual machine (best of 3 each).
    sweep_runs_per_s runs varied inputs in chunks of 50 on 2 threads, with lanes (see sim/sweep/).
    lane_speedup is the scalar build's time per run over the lane build's, one thread
    each, on the same runs (sim.loop.lanes_c).
    """
    import os

    from wmr_codegen.controller.config import load_config
    from wmr_codegen.controller.core import build_controller
    from wmr_codegen.sim.compiled import ClosedLoop, RunInputs, _neutral

    controller = build_controller(model, load_config())
    sc = _neutral(scenario)
    run = RunInputs(tau_max=30.0)
    out: dict = {"compiled_horizon_s": scenario.duration}
    old = os.environ.get("WMR_CODEGEN_CACHE")
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["WMR_CODEGEN_CACHE"] = tmp
        try:
            say("compiled closed loop: build and compile")
            t0 = time.perf_counter()
            loop = ClosedLoop(model, controller, sc)
            out["compiled_build_s"] = time.perf_counter() - t0 - loop.compile_s
            out["compile_s"] = loop.compile_s
            out["compiled_backend"] = loop.backend
            again = ClosedLoop(model, controller, sc)
            out["cached_second_build_compile_s"] = again.compile_s
            out["cached_second_build_same_library"] = again.library == loop.library
        finally:
            if old is None:
                os.environ.pop("WMR_CODEGEN_CACHE", None)
            else:
                os.environ["WMR_CODEGEN_CACHE"] = old

        def best(f, k=3):
            ts = []
            for _ in range(k):
                t0 = time.perf_counter()
                f()
                ts.append(time.perf_counter() - t0)
            return min(ts) * 1e3

        say("compiled run (metrics in the loop, every sample)")
        out["compiled_run_ms"] = best(lambda: loop.run_metrics([run], lanes=1))
        out["compiled_full_run_ms"] = best(lambda: loop.run_full(run))
        say("SX virtual machine run, same loop")
        sx = ClosedLoop(model, controller, sc, backend="sx")
        out["sx_run_ms"] = best(lambda: sx.run_full(run), 2)
        out["sx_metrics_run_ms"] = best(lambda: sx.run_metrics([run]), 2)
        out["sx_over_compiled_ratio"] = out["sx_run_ms"] / out["compiled_run_ms"]
        out["compiled_realtime_factor"] = scenario.duration / (out["compiled_run_ms"] / 1e3)
        n_runs = 32 if quick else 200
        rng = np.random.default_rng(0)
        runs = [RunInputs(params={"m_c": 30.0 * f}, slip_scale=s, tau_max=30.0) for f, s in zip(rng.uniform(0.7, 1.3, n_runs), rng.uniform(0, 2, n_runs))]
        if loop.backend == "compiled":
            # Lanes against the scalar build, one thread each, the same runs, in this run of bench.
            k = 2 * loop.lanes
            say(f"lanes: {k} runs, {loop.lanes} per vector ({loop.vmath}), against the scalar build")
            loop.run_metrics(runs[:k])  # builds (or loads) the lane library outside the timing
            out["lanes"], out["lanes_vmath"] = loop.lanes, loop.vmath
            out["scalar_run_ms"] = best(lambda: loop.run_metrics(runs[:k], lanes=1)) / k
            out["lane_run_ms"] = best(lambda: loop.run_metrics(runs[:k])) / k
            out["lane_speedup"] = out["scalar_run_ms"] / out["lane_run_ms"]
        say(f"sweep rate, {n_runs} runs on 2 threads")
        t0 = time.perf_counter()
        for i in range(0, n_runs, 50):
            loop.run_metrics(runs[i : i + 50], threads=2)
        wall = time.perf_counter() - t0
        out["sweep_runs"] = n_runs
        out["sweep_runs_per_s"] = n_runs / wall
        out["sweep_1000_runs_s_projected"] = 1000 / out["sweep_runs_per_s"]
    return out


def run_bench(quick: bool = False, progress=None) -> dict:
    """Measure everything; `quick` shortens the runner figures to a 4 s horizon."""
    from wmr_codegen.model import Model
    from wmr_codegen.controller.config import load_config
    from wmr_codegen.controller.core import build_controller
    from wmr_codegen.model import packaged_generated_dir
    from wmr_codegen.sim.runner import INTEGRATORS, simulate_continuous, simulate_sampled
    from wmr_codegen.sim.scenario import load_scenario

    say = progress or (lambda msg: None)
    model = Model.load()
    controller = build_controller(model, load_config())
    c_dir = packaged_generated_dir() / "c"
    out: dict = {"ops": arithmetic_operation_count(kernel_function(controller, "double"))}
    scenario = load_scenario("example1")
    horizon = 4.0 if quick else scenario.duration
    scenario = scenario.replace(duration=horizon)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        say("C step (double, float)")
        out["c_step_ns"] = c_step_ns(c_dir, work, "double")
        out["c_step_float_ns"] = c_step_ns(c_dir, work, "float")
        say(f"C step on a recorded closed loop (example1, {horizon:g} s)")
        record = work / "trajectory.bin"
        record_trajectory(model, controller, scenario, record)
        out["c_step_trajectory"] = {p: c_step_trajectory_ns(c_dir, work, record, p) for p in ("double", "float")}
        out.update(object_sizes(c_dir, work))
    say("instructions per step on the emulated Cortex-M4F (2 s closed loop)")
    m4 = m4_instructions(model, controller, scenario.replace(duration=min(horizon, 2.0), steady_state_from=min(horizon, 2.0) / 2))
    out["m4_instructions_per_step"] = m4["instructions_per_step_mean"] if m4 else None
    out["m4_instructions_per_step_max"] = m4["instructions_per_step_max"] if m4 else None
    say("CasADi step from Python")
    out["python_step_us"] = python_step_us(controller)
    out["python_over_c_ratio"] = out["python_step_us"] * 1e3 / out["c_step_ns"]

    say(f"sampled run, {horizon:g} s at 1 kHz")
    res = simulate_sampled(model, controller, scenario)
    out["sampled_run_horizon_s"] = horizon
    out["sampled_run_wall_s"] = res.wall_s
    out["sampled_realtime_factor"] = horizon / res.wall_s
    base_horizon = min(horizon, 2.0)
    say(f"solve_ivp baseline, {base_horizon:g} s")
    base = solve_ivp_baseline_s(model, controller, scenario.replace(duration=base_horizon), 1000.0)
    out["solve_ivp_baseline_wall_s"] = base * horizon / base_horizon
    out["solve_ivp_baseline_measured_horizon_s"] = base_horizon
    out["solve_ivp_over_sampled_ratio"] = out["solve_ivp_baseline_wall_s"] / res.wall_s
    out.update(compiled_loop_figures(model, scenario, quick, say))
    out["solve_ivp_over_compiled_ratio"] = out["solve_ivp_baseline_wall_s"] * 1e3 / out["compiled_run_ms"]
    cont = {}
    for name in INTEGRATORS:
        say(f"continuous, {name}")
        r = simulate_continuous(model, controller, scenario, integrator=name, max_wall_s=60.0)
        cont[name] = {"wall_s": r.wall_s, "t_reached": r.t_reached, "status": r.status, "message": r.message}
    out["continuous"] = cont
    say("torque metrics under a 30 N m limit (smooth vs tuned)")
    out["saturation"] = saturation_figures(model)
    return out


def format_table(b: dict) -> str:
    rows = [
        ("operations per step", f"{b['ops']}"),
        ("C step, double (host, -O2)", f"{b['c_step_ns']:.0f} ns"),
        ("C step, float (host, -O2)", f"{b['c_step_float_ns']:.0f} ns"),
        *[(f"C step, {p}, recorded closed loop", f"median {r['median_ns']:.0f} ns, worst {r['worst_ns']:.0f} ns "
           f"({r['worst_over_median']:.1f}x the median; clock overhead {r['clock_overhead_ns']:.0f} ns included)")
          for p, r in b["c_step_trajectory"].items()],
        ("instructions per step, Cortex-M4F (QEMU)", f"mean {b['m4_instructions_per_step']:.0f}, max {b['m4_instructions_per_step_max']:.0f}"
         if b["m4_instructions_per_step"] is not None else "n/a (no qemu-system-arm / gcc-arm-none-eabi)"),
        ("CasADi step from Python", f"{b['python_step_us']:.1f} us  ({b['python_over_c_ratio']:.0f}x the C step)"),
        ("text bytes, host (double)", f"{b['text_bytes_host']}"),
        ("text bytes, Cortex-M4F (float)", f"{b['text_bytes_cortex_m4'] if b['text_bytes_cortex_m4'] is not None else 'n/a (no arm-none-eabi-gcc)'}"),
        (f"sampled run, {b['sampled_run_horizon_s']:g} s at 1 kHz", f"{b['sampled_run_wall_s']:.2f} s  ({b['sampled_realtime_factor']:.0f}x real time)"),
        ("solve_ivp baseline, same loop", f"{b['solve_ivp_baseline_wall_s']:.2f} s  ({b['solve_ivp_over_sampled_ratio']:.0f}x the sampled runner; "
         f"timed over {b['solve_ivp_baseline_measured_horizon_s']:g} s, scaled)"),
    ]
    rows.extend(compiled_rows(b))
    for name, r in b["continuous"].items():
        state = "" if r["status"] == "finished" else f"  stopped at t = {r['t_reached']:.2f} s: {r['message']}"
        rows.append((f"continuous, {name}", f"{r['wall_s']:.2f} s{state}"))
    for name, m in b.get("saturation", {}).items():
        rows.append((f"{name}, 30 N m: tau variation", f"{max(m['tau_variation']):.3g} N m/sample, clipped {100 * m['clipped_fraction']:.1f} %, "
                     f"ss peak {max(m['steady_state_peak_abs_tau']):.3g} N m, peak commanded {m['peak_tau_commanded']:.3g} N m"))
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)


def compiled_rows(b: dict) -> list[tuple[str, str]]:
    """The compiled closed loop's lines of the table (Example 1 tuned, 30 N m limit)."""
    h = b["compiled_horizon_s"]
    return [
        ("compiled loop: compile (once, cached)", f"{b['compile_s']:.2f} s (build {b['compiled_build_s']:.2f} s; second build compiles "
         f"{b['cached_second_build_compile_s']:.2f} s, same library: {b['cached_second_build_same_library']}; backend {b['compiled_backend']})"),
        (f"compiled run, {h:g} s at 1 kHz, metrics", f"{b['compiled_run_ms']:.1f} ms  ({b['compiled_realtime_factor']:.0f}x real time; "
         f"goal for 40 s: <= 40 ms)"),
        (f"compiled run, {h:g} s, every sample", f"{b['compiled_full_run_ms']:.1f} ms"),
        (f"SX virtual machine, same run", f"{b['sx_run_ms']:.1f} ms every sample, {b['sx_metrics_run_ms']:.1f} ms metrics  "
         f"({b['sx_over_compiled_ratio']:.1f}x the compiled metrics run)"),
        ("solve_ivp baseline over the compiled run", f"{b['solve_ivp_over_compiled_ratio']:.0f}x"),
        (f"sweep, {b['sweep_runs']} runs of {h:g} s, 2 threads", f"{b['sweep_runs_per_s']:.1f} runs/s  (1000 runs: {b['sweep_1000_runs_s_projected']:.1f} s)"),
    ] + ([(f"lanes: {b['lanes']} runs per vector ({b['lanes_vmath']})", f"{b['lane_run_ms']:.1f} ms a run against {b['scalar_run_ms']:.1f} ms scalar, "
           f"one thread: lane_speedup {b['lane_speedup']:.2f} (goal >= 4)")] if "lanes" in b else [])
