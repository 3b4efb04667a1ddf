"""Who runs the firmware over the frames: its exported C in float32 or double, or its CasADi step.

- "float" (the default) and "double": the estimator's C export (estimator.cexport) for the
  log's configuration, compiled with the strict flags (estimator.cbuild) and stepped through
  its API, wmr_estimator_step and wmr_estimator_fix_report: the code the MCU runs.
- "casadi": the CasADi step of estimator.firmware (`step_report`), emitted by the compiled
  loop's own C emitter (sim.loop.lanes_c) with the loop's vector math and its parametric
  split, so that a log that `simulate` wrote replays to the run's estimate bit for bit; built
  once into the loop's cache. Without a C compiler it runs in CasADi's virtual machine (one
  line on stderr says so), which differs from the compiled loop in the last bits.

Every engine returns the same `Replayed`: the measurement the controller would have seen, the
EKF's state and its covariance's diagonal (at the EKF's own time, L samples behind), and the
fix report of each sample (estimator.firmware's report: innovation, NIS, decision).
"""
from __future__ import annotations

import ctypes
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from wmr_codegen.estimator.firmware import DECISION, N_REPORT, Firmware

ENGINES = ("float", "double", "casadi")


@dataclass(frozen=True)
class Replayed:
    meas: np.ndarray  # (5, n): x_M, y_M, theta, phi_R', phi_L'
    xi: np.ndarray  # (n_xi, n): the EKF's state after each sample (at its own time)
    P_diag: np.ndarray  # (n_xi, n)
    P_pose_off: np.ndarray  # (3, n): P[0,1], P[0,2], P[1,2], the pose block's other entries (NEES)
    report: np.ndarray  # (5, n): nu_x, nu_y, nu_theta, nis, decision (estimator.firmware.DECISION)
    engine: str
    stopped_at: int | None = None  # the sample the C refused (status), or None
    status: int = 0


def recorded(fw: Firmware) -> np.ndarray:
    """The state entries an engine keeps each sample: xi, P's diagonal, then P[0,1], P[0,2], P[1,2]
    (P column-major)."""
    sl = fw.slices()
    n, p0 = fw.n_xi, fw.slices()["P"].start
    return np.r_[np.arange(sl["xi"].start, sl["xi"].stop), p0 + np.arange(n) * (n + 1), p0 + np.array([n, 2 * n, 2 * n + 1])]


def run_c(fw: Firmware, precision: str, frames: np.ndarray, dt: float, pose0, params: np.ndarray, model_params: dict,
          settings: dict, header_dir: Path) -> Replayed:
    """The exported C of `fw` in `precision`, one wmr_estimator_step a sample."""
    import shutil

    from wmr_codegen.estimator.cbuild import load_estimator
    from wmr_codegen.estimator.cexport import export_c

    n = frames.shape[1]
    idx = recorded(fw)
    with tempfile.TemporaryDirectory(prefix="wmr-replay-") as tmp:
        c_dir = export_c(fw, model_params, Path(tmp), settings)
        shutil.copy(Path(header_dir) / "wmr_controller.h", c_dir / "wmr_controller.h")
        est = load_estimator(c_dir, precision, fw.n_state, Path(tmp) / "build")
    status = est.init(pose0, params)
    if status != 0:
        raise ValueError(f"wmr_estimator_init refused the firmware's parameters (status {status})")
    meas, states, report = np.full((5, n), np.nan), np.full((idx.size, n), np.nan), np.full((N_REPORT, n), np.nan)
    for k in range(n):
        status, m = est.step(frames[:, k], dt)
        if status != 0:
            return _replayed(fw, meas[:, :k], states[:, :k], report[:, :k], precision, k, status)
        meas[:, k] = m
        states[:, k] = est.state()[idx]
        nu, nis, decision, _ = est.fix_report()
        report[:, k] = [*nu, nis, decision]
    return _replayed(fw, meas, states, report, precision)


def _replayed(fw: Firmware, meas, states, report, engine, stopped=None, status=0) -> Replayed:
    n = fw.n_xi
    return Replayed(meas, states[:n], states[n : 2 * n], states[2 * n :], report, engine, stopped, status)


def step_function(fw: Firmware, suite, rate: float) -> tuple[ca.Function, ca.Function]:
    """(derived, step) as the compiled loop splits them: derived(theta) -> q once per run, then
    step(state, frame, theta, q) -> (meas, state_next, report) a sample; theta is the sensor
    stage's (sensors.stage.theta_values), dt the loop's constant 1 / rate."""
    from wmr_codegen.sensors import stage

    s, fr = ca.SX.sym("s", fw.n_state), ca.SX.sym("frame", 7)
    th = ca.SX.sym("theta", len(stage.RAW_THETA))
    outs = fw.step_report(s, fr, stage.firmware_params(suite, rate, th), 1.0 / rate)
    outs, q_syms, q_exprs = ca.extract_parametric(list(outs), th)
    q = ca.vertcat(*q_syms)
    derived = ca.Function("wmr_rp_derived", [th], [ca.vertcat(*q_exprs)], ["theta"], ["q"])
    outs = ca.cse(list(outs))
    step = ca.Function("wmr_rp_step", [s, fr, th, q], outs, ["s", "frame", "theta", "q"], ["meas", "s_next", "report"])
    return derived, step


_DRIVER = """
/* Samples 0 .. n - 1 of the firmware's step over frames (n, 7): meas (n, 5), the state entries
 * idx (n, m) and the fix report (n, 5) after each. */
void wmr_replay_run(long n, const double* theta, const double* s0, const double* frames, const long* idx, long m,
                    double* meas, double* rec, double* report)
{
    double q[N_Q + 1], s[N_S], s_next[N_S];
    long k, i;
    wmr_rp_derived(theta, q);
    memcpy(s, s0, sizeof s);
    for (k = 0; k < n; ++k) {
        wmr_rp_step(s, frames + 7 * k, theta, q, meas + 5 * k, s_next, report + 5 * k);
        memcpy(s, s_next, sizeof s);
        for (i = 0; i < m; ++i) rec[k * m + i] = s[idx[i]];
    }
}
"""


def _library(fw: Firmware, suite, rate: float, model) -> Path | None:
    """The emitted step's library from the loop's cache (built on a miss), or None without a compiler."""
    import hashlib

    from wmr_codegen.cbuild import find_compiler
    from wmr_codegen.sim.loop import lanes_c, library
    from wmr_codegen.sim.loop.executors import _estimator_digest
    from wmr_codegen.sim.compiled import default_vmath, native_lanes

    cc = find_compiler()
    if cc is None:
        return None
    # The scalar loop's vector math (sim.compiled.ClosedLoop: libmvec's variant of at most 4 lanes).
    vmath, width = default_vmath(), min(4, native_lanes())
    inputs = {"variant": "replay firmware", "code": library.code_fingerprint(), "driver": hashlib.sha256(_DRIVER.encode()).hexdigest(),
              "estimator_sha256": _estimator_digest(model),
              "kind": fw.kind, "latency": fw.latency, "heading_fix": fw.heading_fix, "rate": float(rate), "vmath": vmath,
              "vmath_width": width, "casadi": ca.__version__, "compiler": library.compiler_identity(cc),
              "flags": library.flags(1, "native", vmath), "libs": ["-lmvec", "-lm"] if vmath == "libmvec" else ["-lm"]}

    def source() -> tuple[str, dict]:
        derived, step = step_function(fw, suite, rate)
        code = "\n".join(["#include <math.h>", "#include <string.h>", lanes_c.prelude(1, vmath, width),
                          f"#define N_S {fw.n_state}", f"#define N_Q {derived.nnz_out(0)}",
                          lanes_c.emit_function(derived, "wmr_rp_derived", 1, vmath=vmath).code,
                          lanes_c.emit_function(step, "wmr_rp_step", 1, vmath=vmath).code, _DRIVER])
        return code, {"n_state": fw.n_state}

    entry = library.lookup(inputs) or library.build(inputs, cc, source)
    return entry.library


def run_casadi(fw: Firmware, frames: np.ndarray, suite, rate: float, pose0, settings: dict, model) -> Replayed:
    """The CasADi step as the compiled loop runs it (or in CasADi's virtual machine without a compiler)."""
    from wmr_codegen.sensors import stage

    n = frames.shape[1]
    theta = np.ascontiguousarray(stage.theta_values(suite, rate, (0.0, 0.0, 0.0), settings), dtype=float)
    s0 = np.ascontiguousarray(fw.initial_state(pose0), dtype=float)
    idx = recorded(fw)
    path = _library(fw, suite, rate, model)
    if path is None:
        print("wmr-codegen: no C compiler found; the CasADi step runs in CasADi's virtual machine (not bit for bit "
              "the compiled loop)", file=sys.stderr)
        from wmr_codegen.estimator.functions import Buffered

        step = Buffered(fw.step_report)
        params = np.array(ca.evalf(stage.firmware_params(suite, rate, ca.DM(theta)))).ravel()
        meas, states, report, s = np.empty((5, n)), np.empty((idx.size, n)), np.empty((N_REPORT, n)), s0
        for k in range(n):
            meas[:, k], s, report[:, k] = step(s, frames[:, k], params, 1.0 / rate)
            states[:, k] = s[idx]
        return _replayed(fw, meas, states, report, "casadi-vm")
    lib = ctypes.CDLL(str(path))
    fn = lib.wmr_replay_run
    fn.restype = None
    fn.argtypes = [ctypes.c_long, *[ctypes.c_void_p] * 4, ctypes.c_long, *[ctypes.c_void_p] * 3]
    fr = np.ascontiguousarray(frames.T, dtype=float)
    ix = np.ascontiguousarray(idx, dtype=np.int64)
    meas, rec, report = np.empty((n, 5)), np.empty((n, idx.size)), np.empty((n, N_REPORT))
    ptr = lambda a: a.ctypes.data  # noqa: E731
    fn(n, ptr(theta), ptr(s0), ptr(fr), ptr(ix), idx.size, ptr(meas), ptr(rec), ptr(report))
    return _replayed(fw, meas.T, rec.T, report.T, "casadi")


__all__ = ["DECISION", "ENGINES", "Replayed", "run_c", "run_casadi", "step_function"]
