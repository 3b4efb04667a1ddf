"""Raw sensor frames for the estimator's C tests: a robot driving with slip, seen by its sensors.

The truth is the slip kinematics (1)-(3) integrated at 1 kHz (the midpoint rule); the frames
are what the loop's sensor stage delivers (sensors.stage.raw_frame): quantised encoder angles,
the gyro with bias and white noise, the pose of L samples ago with noise, fixes every P
samples, each lost with probability `dropout`.
"""
from __future__ import annotations

import numpy as np


def drive(n: int, seed: int, dt: float = 1e-3, cpr: int = 4096, latency: int = 7, period: int = 5,
          pos_sd: float = 2e-4, head_sd: float = 2e-3, density: float = 2.44e-4, bias: float = 8.7e-3,
          dropout: float = 0.02, r: float = 0.15, b: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """(frames (n, 7), true poses (n, 3)) along a winding path at about 0.9 m/s with slips."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    wR = 6.0 + 1.5 * np.sin(0.9 * t) + 0.3 * np.sin(5 * t)
    wL = 6.0 - 1.5 * np.sin(0.9 * t + 0.4)
    s_lon, slip_diff, eta = 0.05 * np.sin(0.3 * t), 0.02 * np.cos(0.5 * t), 0.1 * np.sin(0.2 * t)
    vel = r * (wR + wL) / 2 + s_lon
    omega = r * (wR - wL) / (2 * b) + slip_diff / b
    heading = np.r_[0.0, np.cumsum(omega[:-1]) * dt]
    mid = heading + omega * dt / 2
    dx = (vel * np.cos(mid) - eta * np.sin(mid)) * dt
    dy = (vel * np.sin(mid) + eta * np.cos(mid)) * dt
    pose = np.column_stack([np.r_[0.0, np.cumsum(dx[:-1])], np.r_[0.0, np.cumsum(dy[:-1])], heading])
    phi = np.column_stack([np.r_[0.0, np.cumsum(wR[:-1]) * dt], np.r_[0.0, np.cumsum(wL[:-1]) * dt]])
    step = 2 * np.pi / cpr
    frames = np.empty((n, 7))
    frames[:, 0:2] = step * np.floor(phi / step)
    frames[:, 2] = omega + bias + density / np.sqrt(dt) * rng.standard_normal(n)
    delayed = pose[np.maximum(np.arange(n) - latency, 0)]
    frames[:, 3:6] = delayed + rng.standard_normal((n, 3)) * [pos_sd, pos_sd, head_sd]
    frames[:, 6] = (np.arange(n) % period == 0) & (rng.random(n) >= dropout)
    return frames, pose


def random_frames(n: int, seed: int) -> np.ndarray:
    """Frames far from any robot: jumps of the encoders, wild gyro rates and fixes, random flags."""
    rng = np.random.default_rng(seed)
    f = np.empty((n, 7))
    f[:, 0:2] = np.cumsum(rng.choice([0.0, 1e-3, -1e-3, 0.1, -5.0], (n, 2)), axis=0)
    f[:, 2] = rng.choice([0.0, 1.0, -1.0, 50.0]) * rng.standard_normal(n)
    f[:, 3:6] = rng.choice([1e-3, 1.0, 10.0]) * rng.standard_normal((n, 3))
    f[:, 5] += rng.choice([0.0, 2 * np.pi, -6 * np.pi, 100.0], n)  # headings far from the estimate: the innovation wraps
    f[:, 6] = rng.random(n) < 0.3
    return f
