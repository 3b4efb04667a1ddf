"""A log's streams on the firmware's control grid: one raw frame (estimator.firmware.FRAME) a sample.

The firmware runs at one rate and takes, each sample, the encoder angles, the gyro rate and at
most one fix of L samples ago (its latency L is compiled in). A log has its own times:

- the grid is t_j = t0 + j dt, from the first time both the encoders and the gyro have read to
  the last (dt = 1 / rate; the rate by default the encoders' median rate, to 6 digits);
- the encoder angles and the gyro rate at t_j are interpolated linearly between the readings
  around it (a reading at t_j exactly is taken as it is; the angle of a counter read between
  two control ticks is what it had counted by then), so the sensors' rates may differ from
  each other and from the control rate; gaps are bridged the same way and reported;
- fixes, timing "measured" (the default): the fix that describes time tau is placed at
  j = round((tau - t0) / dt) + L, the sample where its delay is exactly L, so the EKF fuses it
  at its own time (within dt / 2) whatever its delay in the log; "arrival": at the first sample
  at or after its arrival, as the robot's firmware received it, and fused as the pose of L
  samples before (docs/DECISIONS.md, "Replay"). Fixes placed before the grid or after it are
  dropped; of two on one sample the later-measured one is kept. All of it is counted.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from wmr_codegen.replay.log import SensorLog

TIMINGS = ("measured", "arrival")


@dataclass(frozen=True)
class Grid:
    """The frames (7, n) on t (n,), the truth and torque there (or None), and what was placed how."""

    t: np.ndarray
    dt: float
    latency: int
    frames: np.ndarray
    truth: np.ndarray | None  # (3, n): x_M, y_M, theta at t_j
    torque: np.ndarray | None  # (2, n)
    fix_time: np.ndarray  # (n,): the time the sample's fix describes (NaN: none)
    facts: dict = field(default_factory=dict)


def infer_rate(log: SensorLog) -> float:
    """The encoders' median rate, rounded to 6 significant digits (1000.0 for ticks of 1 ms)."""
    period = float(np.median(np.diff(log.encoders.t)))
    return float(f"{1.0 / period:.6g}")


def _interp(t: np.ndarray, ts: np.ndarray, vs: np.ndarray) -> np.ndarray:
    """Linear interpolation column by column, held at the ends; exact at a reading's own time."""
    out = np.empty((t.size, vs.shape[1]))
    idx = np.searchsorted(ts, t, side="right") - 1  # the reading at or before t
    idx = np.clip(idx, 0, ts.size - 1)
    nxt = np.minimum(idx + 1, ts.size - 1)
    exact = ts[idx] == t
    span = ts[nxt] - ts[idx]
    w = np.where((span > 0) & ~exact, (t - ts[idx]) / np.where(span > 0, span, 1.0), 0.0)
    w = np.clip(w, 0.0, 1.0)
    for c in range(vs.shape[1]):
        a, b = vs[idx, c], vs[nxt, c]
        out[:, c] = np.where(exact | (w == 0), a, a + w * (b - a))
    return out


def _unwrap(theta: np.ndarray) -> np.ndarray:
    return np.unwrap(theta) if theta.size else theta


def longest_gap(ts: np.ndarray) -> float:
    return float(np.diff(ts).max()) if ts.size > 1 else 0.0


def on_grid(log: SensorLog, rate: float, latency: int, timing: str = "measured", max_samples: int = 10_000_000) -> Grid:
    """The frames of the log at `rate` for a firmware `latency` samples behind (see the module)."""
    if timing not in TIMINGS:
        raise ValueError(f"timing must be one of {TIMINGS} (got {timing!r})")
    dt = 1.0 / rate
    t0 = max(log.encoders.t[0], log.gyro.t[0])
    t_end = min(log.encoders.t[-1], log.gyro.t[-1])
    n = int(np.floor((t_end - t0) / dt + 1e-9)) + 1
    if n > max_samples:
        raise OverflowError(n)
    t = t0 + np.arange(n) * dt
    enc = _interp(t, log.encoders.t, log.encoders.values)
    gyro = _interp(t, log.gyro.t, log.gyro.values)[:, 0]
    frames = np.zeros((7, n))
    frames[0:2], frames[2] = enc.T, gyro
    fix_time = np.full(n, np.nan)
    facts = {"rate": rate, "samples": n, "t0": float(t0), "fix_timing": timing, "fixes_in_log": log.fixes.n,
             "longest_gap_encoders_s": longest_gap(log.encoders.t), "longest_gap_gyro_s": longest_gap(log.gyro.t),
             "longest_gap_fixes_s": longest_gap(log.fixes.t)}
    delay = log.fixes.t - log.fix_time
    if log.fixes.n:
        facts.update({"fix_delay_median_s": log.median_fix_delay, "fix_delay_min_s": float(delay.min()),
                      "fix_delay_max_s": float(delay.max())})
    if timing == "measured":
        j = np.rint((log.fix_time - t0) / dt).astype(np.int64) + latency
    else:
        j = np.ceil((log.fixes.t - t0) / dt - 1e-9).astype(np.int64)
    inside = (j >= 0) & (j < n)
    order = np.lexsort((log.fix_time, j))  # by sample, then by measurement time: the last of a sample wins
    placed = np.zeros(n, bool)
    for i in order[inside[order]]:
        frames[3:5, j[i]] = log.fixes.values[i, :2]
        frames[5, j[i]] = 0.0 if np.isnan(log.fixes.values[i, 2]) else log.fixes.values[i, 2]
        fix_time[j[i]] = log.fix_time[i]
        placed[j[i]] = True
    frames[6] = placed
    used = int(placed.sum())
    # Fused before it arrived: its delay in the log is longer than the firmware's L (measured timing).
    early = int(np.sum(inside & (t0 + j * dt < log.fixes.t - dt / 2))) if timing == "measured" else 0
    facts.update({"fixes_placed": used, "fixes_outside_grid": int((~inside).sum()),
                  "fixes_sharing_a_sample": int(inside.sum()) - used, "fixes_fused_before_arrival": early})
    truth = torque = None
    if log.truth is not None:
        v = log.truth.values.copy()
        v[:, 2] = _unwrap(v[:, 2])
        truth = _interp(t, log.truth.t, v).T
        inside_truth = (t >= log.truth.t[0]) & (t <= log.truth.t[-1])
        truth[:, ~inside_truth] = np.nan
    if log.torque is not None:
        torque = _interp(t, log.torque.t, log.torque.values).T
    return Grid(t, dt, latency, frames, truth, torque, fix_time, facts)
