"""The time series of one closed-loop run, whichever executor produced it."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from wmr_codegen.controller.core import N_DIAG, Controller


@dataclass
class SimResult:
    """Time series of one run; column k is the sample at t[k]."""

    t: np.ndarray
    x: np.ndarray  # 5 x n plant state
    tau: np.ndarray  # 2 x n commanded torque
    tau_applied: np.ndarray  # 2 x n after the plant's actuator limit
    diag: np.ndarray  # 9 x n, see controller.core.DIAG_NAMES
    gains: np.ndarray  # 3 x n: Gamma_hat, gamma_hat, |W_hat|_F
    mode: str
    wall_s: float
    t_reached: float
    # Whether the run reached its end: finished | stopped. Not whether it tracks: that is the
    # verdict of its summary (sim.verdict), whose status alone may say ok.
    status: str = "finished"
    message: str = ""
    meta: dict = field(default_factory=dict)
    meas: np.ndarray | None = None  # 5 x n: what the controller saw (the sensors' and estimator's output)
    # What went non-finite first where the run stopped: "state", "estimate" (the state finite) or
    # "controller output" (both finite: its torque, diagnostics or memory); "" when it did not.
    nonfinite: str = ""
    frames: np.ndarray | None = None  # 7 x n: the raw sensor frames the firmware saw (raw suites; estimator.firmware.FRAME)


def _gains(mem_or_adapt: np.ndarray, n_sigma: int) -> np.ndarray:
    W = mem_or_adapt[2 : 2 + 2 * n_sigma]
    return np.vstack([mem_or_adapt[0], mem_or_adapt[1], np.sqrt(np.sum(W**2, axis=0))])


def _sampled_result(Y: np.ndarray, times, controller: Controller, wall: float, mode: str, meta: dict) -> SimResult:
    """Y rows: x (5), tau (2), applied (2), diag, mem[:n_w] and, from the sampled loop, meas (5) and,
    on raw sensors, the raw frame (7)."""
    n_w = 2 + 2 * controller.config.n_sigma
    x, tau, applied = Y[0:5], Y[5:7], Y[7:9]
    diag = Y[9 : 9 + N_DIAG]
    gains = _gains(Y[9 + N_DIAG : 9 + N_DIAG + n_w], controller.config.n_sigma)
    meas = Y[9 + N_DIAG + n_w : 14 + N_DIAG + n_w] if Y.shape[0] >= 14 + N_DIAG + n_w else None
    frames = Y[14 + N_DIAG + n_w : 21 + N_DIAG + n_w] if Y.shape[0] >= 21 + N_DIAG + n_w else None
    finite = np.all(np.isfinite(Y), axis=0)
    status, msg, reached, what = "finished", "", float(times[-1]), ""
    if not finite.all():
        k = int(np.argmin(finite))
        # What went non-finite first, as the in-loop figures name it (loop.accumulator.NONFINITE).
        x_ok, meas_ok = bool(np.all(np.isfinite(x[:, k]))), meas is None or bool(np.all(np.isfinite(meas[:, k])))
        what = "state" if not x_ok else "estimate" if not meas_ok else "controller output"
        status, msg, reached = "stopped", f"non-finite {what} at t = {times[k]:.4f} s", float(times[max(k - 1, 0)])
        keep = slice(0, k)
        x, tau, applied, diag, gains, times = x[:, keep], tau[:, keep], applied[:, keep], diag[:, keep], gains[:, keep], times[keep]
        meas = None if meas is None else meas[:, keep]
        frames = None if frames is None else frames[:, keep]
    return SimResult(times, x, tau, applied, diag, gains, mode, wall, reached, status, msg, meta, meas, what, frames)
