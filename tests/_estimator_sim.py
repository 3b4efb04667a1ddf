"""Synthetic recordings for the estimator tests.

The truth is the model's own slip kinematics (1)-(3), `Model.functions["xdot"]` of
generated/model_functions.py (its pose rows do not depend on the torque), integrated by
RK4 with the wheel speeds and the slips held over each sample. The sensors are the
issue's lab suite unless told: quantised encoders, a biased white-noise gyro (its mean
over each sample), position fixes with an optional heading.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from wmr_codegen.estimator.filter import DEG, LAB_CPR, LAB_GYRO_DENSITY, wrap

Signal = Callable[[np.ndarray], np.ndarray]  # t (n,) -> (n, k)


@dataclass(frozen=True)
class Truth:
    dt: float
    t: np.ndarray  # (n+1,)
    pose: np.ndarray  # (n+1, 3) [x_M, y_M, theta]
    phi: np.ndarray  # (n+1, 2) wheel angles
    omega: np.ndarray  # (n,) yaw rate of (2) over each sample
    slip: np.ndarray  # (n, 3) [gamma_R', gamma_L', eta'] over each sample

    @property
    def n(self) -> int:
        return self.omega.size


@dataclass(frozen=True)
class Recording:
    angles: np.ndarray  # (n+1, 2) quantised encoder angles
    gyro: np.ndarray  # (n,)
    fixes: np.ndarray  # (n+1, 2 or 3), NaN where none
    R_fix: np.ndarray
    gyro_bias: float


def wheel_speeds(t: np.ndarray) -> np.ndarray:
    """A winding path at about 0.9 m/s with yaw rates up to about 1 rad/s (Table 1: r = 0.15, b = 0.3)."""
    return np.column_stack([6 + 2 * np.sin(0.4 * t), 6 - 2 * np.sin(0.4 * t + 0.5)])


def paper_slips(t: np.ndarray) -> np.ndarray:
    """The slips (31) of the paper's examples."""
    return np.column_stack([np.sin(t), 1.5 * np.cos(0.75 * t), 0.5 * np.ones_like(t)])


def constant_slips(values: tuple[float, float, float]) -> Signal:
    return lambda t: np.tile(np.asarray(values, float), (t.size, 1))


def _step(model, dt: float, substeps: int) -> ca.Function:
    x, w = ca.SX.sym("pose", 3), ca.SX.sym("w", 5)  # w = [v_R, v_L, gamma_R', gamma_L', eta']
    xdot = model.functions["xdot"]

    def rate(p):
        return xdot(ca.vertcat(p, w[:2]), ca.DM.zeros(2), w[2:], ca.DM.zeros(3), ca.DM.zeros(2))[:3]

    h, p = dt / substeps, x
    for _ in range(substeps):
        k1 = rate(p)
        k2 = rate(p + h / 2 * k1)
        k3 = rate(p + h / 2 * k2)
        k4 = rate(p + h * k3)
        p = p + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("truth_step", [x, w], [p, rate(x)[2]])


def simulate_truth(
    model, dt: float, n: int, slips: Signal | np.ndarray, speeds: Signal | np.ndarray = wheel_speeds,
    pose0: tuple[float, float, float] = (0.0, 0.0, 0.0), substeps: int = 4,
) -> Truth:
    """n samples of the truth by (1)-(3) through the model's functions, inputs held per sample.

    slips and speeds are functions of the sample times or arrays (n, 3) and (n, 2)."""
    t = np.arange(n + 1) * dt
    v = speeds(t[:-1]) if callable(speeds) else np.asarray(speeds, float)
    sl = slips(t[:-1]) if callable(slips) else np.asarray(slips, float)
    acc = _step(model, dt, substeps).mapaccum("truth", n, [0], [0])
    poses, omegas = acc(ca.DM(pose0), ca.DM(np.column_stack([v, sl]).T))
    pose = np.vstack([np.asarray(pose0, float), np.asarray(poses).T])
    phi = np.vstack([np.zeros(2), np.cumsum(v * dt, axis=0)])
    return Truth(dt, t, pose, phi, np.asarray(omegas).reshape(-1), sl)


def sensors(
    truth: Truth, rng: np.random.Generator, *, cpr: int = LAB_CPR, gyro_density: float = LAB_GYRO_DENSITY,
    gyro_bias: float = 0.5 * DEG, fix_every: int = 5, sigma_pos: float = 2e-4, sigma_heading: float | None = 2e-3,
) -> Recording:
    """The lab suite: 4096-count encoders, gyro 0.014 deg/s/sqrt(Hz) with 0.5 deg/s bias, fixes at
    200 Hz (every 5th sample at 1 kHz) with 0.2 mm and 2 mrad; headings given in (-pi, pi]."""
    q = 2 * math.pi / cpr
    angles = np.floor(truth.phi / q) * q
    gyro = truth.omega + gyro_bias + gyro_density / math.sqrt(truth.dt) * rng.standard_normal(truth.n)
    m = 2 if sigma_heading is None else 3
    fixes = np.full((truth.n + 1, m), np.nan)
    k = np.arange(0, truth.n + 1, fix_every)
    fixes[k, :2] = truth.pose[k, :2] + sigma_pos * rng.standard_normal((k.size, 2))
    if sigma_heading is not None:
        fixes[k, 2] = wrap(truth.pose[k, 2] + sigma_heading * rng.standard_normal(k.size))
    R = np.diag([sigma_pos**2] * 2 + ([] if sigma_heading is None else [sigma_heading**2]))
    return Recording(angles, gyro, fixes, R, gyro_bias)


def position_rms(xi: np.ndarray, truth: Truth, start: int = 0) -> float:
    e = xi[start:, :2] - truth.pose[start:, :2]
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))
