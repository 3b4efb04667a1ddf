"""The sensor stage of the loop definition: the plant's truth in, what the firmware sees out.

Two kinds (sensors.suite):
- ideal: meas = x + white noise (deviations in theta; zero is the exact state);
- raw: encoders, gyro and delayed, noisy, lossy pose fixes from the truth, then what a
  firmware without an estimator makes of them ("hold"): the last fix's position (and
  heading, or the gyro's integral without heading fixes) and wheel speeds differenced from
  consecutive encoder angles. The estimator issue replaces "hold" by a derived EKF.

The raw stage carries a state (per lane, in the loop's lane state):
  phi (2)       true wheel angles, integrated from phi' by the trapezoid over each sample
                (the plant has no angle state; the error is O(dt^3 phi'''), far below a count)
  q_prev (2)    the previous encoder angles (quantised)
  bias (1)      the gyro's bias (a random walk)
  line (3 L)    the true poses of the last L samples: a fix reports the pose of L samples ago
  held (3)      the last valid fix (and, without heading fixes, the gyro heading)
Its draws (standard normal, one row a sample): gyro noise, bias walk, fix x, y, heading and
the dropout draw (a fix is lost when that draw is below Phi^-1(dropout)).
Run-time inputs (theta): the encoder step 2 pi / cpr, the gyro's per-sample deviation
density / sqrt(dt), the walk's density sqrt(dt), the fix period in samples, the fix
deviations and the dropout threshold. The latency (in samples) and whether fixes carry a
heading are compiled in.
"""
from __future__ import annotations

import math
from statistics import NormalDist

import casadi as ca
import numpy as np

from wmr_codegen.sensors.suite import SensorSuite

IDEAL_DRAWS = 5  # white noise on x_M, y_M, theta, phi_R', phi_L'
RAW_DRAWS = 6
RAW_THETA = ("encoder_step", "gyro_sd", "bias_walk_sd", "fix_period", "fix_position_sd", "fix_heading_sd", "dropout_threshold")
IDEAL_THETA = ("noise_position", "noise_heading", "noise_wheel_speed")


def n_draws(suite: SensorSuite) -> int:
    return IDEAL_DRAWS if suite.ideal else RAW_DRAWS


def theta_names(suite: SensorSuite) -> tuple[str, ...]:
    return IDEAL_THETA if suite.ideal else RAW_THETA


N_XI = {"ekf": 6, "cv": 5}  # the states of the slip-aware and the generic EKF (generated/estimator_functions.py)
# The EKF's random walks (wmr_codegen.estimator.filter's defaults, DECISIONS section 13) and the
# wheel-speed observer's bandwidth (DECISIONS section 12).
Q_BIAS, Q_SLIP, WHEEL_BANDWIDTH = 1e-4, 0.1, 80.0


def _firmware_size(suite: SensorSuite, rate: float, firmware: str) -> int:
    if firmware == "hold":
        return 3
    n = N_XI[firmware]
    return n + n * n + 3 * suite.latency_samples(rate) + 4


def n_state(suite: SensorSuite, rate: float, firmware: str = "hold") -> int:
    if suite.ideal:
        return 0
    return 2 + 2 + 1 + 3 * suite.latency_samples(rate) + _firmware_size(suite, rate, firmware)


def theta_values(suite: SensorSuite, rate: float, noise: tuple[float, float, float]) -> list[float]:
    """The stage's run-time inputs for one run (noise: the ideal suite's white noise deviations)."""
    if suite.ideal:
        return [float(v) for v in noise]
    dt = 1.0 / rate
    # A threshold far below any draw when nothing is lost (-inf would make 0 * inf elsewhere).
    drop = NormalDist().inv_cdf(suite.fix_dropout) if suite.fix_dropout > 0 else -1e300
    return [2 * math.pi / suite.counts_per_rev, suite.gyro_noise_density / math.sqrt(dt), suite.gyro_bias_walk * math.sqrt(dt),
            float(suite.fix_period_samples(rate)), suite.fix_position_sigma, suite.fix_heading_sigma, drop]


def initial_state(suite: SensorSuite, rate: float, pose, firmware: str = "hold") -> np.ndarray:
    """The stage's state at k = 0: the robot at rest at its initial pose, the gyro at its bias.

    The firmware knows the initial pose and that the robot is at rest; the EKF starts with
    no bias and no slip, and the covariance of wmr_codegen.estimator.filter.
    """
    if suite.ideal:
        return np.zeros(0)
    L = suite.latency_samples(rate)
    pose = np.asarray(pose, float)
    sensors = np.r_[0.0, 0.0, 0.0, 0.0, suite.gyro_bias, np.tile(pose, L)]
    if firmware == "hold":
        return np.r_[sensors, pose]
    from wmr_codegen.estimator.filter import initial_covariance

    P0 = initial_covariance("slip" if firmware == "ekf" else "cv")
    xi0 = np.r_[pose, np.zeros(N_XI[firmware] - 3)]
    return np.r_[sensors, xi0, P0.ravel(order="F"), np.tile(pose, L), 0.0, 0.0, 0.0, 0.0]


def stage(suite: SensorSuite, rate: float, x: ca.SX, sens: ca.SX, draws: ca.SX, k: ca.SX, p: ca.SX,
          yaw_rate: ca.SX, firmware: str = "hold", ekf: dict | None = None) -> tuple[ca.SX, ca.SX]:
    """(meas, sens after the measurement) at sample k; p: the stage's theta entries.

    yaw_rate: the plant's true theta' at k (its slip included), what the gyro measures.
    firmware: what turns the raw frame into the controller's measurement: "hold", "ekf" (the
    slip-aware EKF) or "cv" (the generic constant-velocity EKF); ekf: the emitted functions of
    generated/estimator_functions.py, by name.
    """
    if suite.ideal:
        scale = ca.vertcat(p[0], p[0], p[1], p[2], p[2])
        return x + draws * scale, sens
    dt, L = 1.0 / rate, suite.latency_samples(rate)
    phi, q_prev, bias = sens[0:2], sens[2:4], sens[4]
    line, fw = sens[5 : 5 + 3 * L], sens[5 + 3 * L :]
    step, gyro_sd, walk_sd, period, pos_sd, head_sd, drop = (p[i] for i in range(len(RAW_THETA)))
    q = step * ca.floor(phi / step)  # what the encoders count
    gyro = yaw_rate + bias + gyro_sd * draws[0]
    delayed = line[3 * (L - 1) : 3 * L] if L > 0 else x[:3]
    fix = delayed + ca.vertcat(pos_sd * draws[2], pos_sd * draws[3], head_sd * draws[4])
    valid = ca.logic_and(ca.fmod(k, period) == 0, draws[5] >= drop)
    line_next = ca.vertcat(x[:3], line[: 3 * (L - 1)]) if L > 0 else line
    sensors_next = ca.vertcat(phi, q, bias + walk_sd * draws[1], line_next)
    raw = q, q_prev, gyro, fix, valid
    if firmware == "hold":
        meas, fw_next = _hold(suite, dt, k, fw, *raw)
    else:
        meas, fw_next = _ekf(suite, dt, L, k, fw, p, ekf, firmware, *raw)
    return meas, ca.vertcat(sensors_next, fw_next)


def _hold(suite, dt, k, held, q, q_prev, gyro, fix, valid):
    """The last valid fix (the gyro's integral for the heading without heading fixes); differenced encoders."""
    if suite.fix_heading_sigma > 0:
        heading = ca.if_else(valid, fix[2], held[2])
    else:
        heading = held[2] + gyro * dt
    held_next = ca.vertcat(ca.if_else(valid, fix[0], held[0]), ca.if_else(valid, fix[1], held[1]), heading)
    speeds = ca.if_else(k > 0, (q - q_prev) / dt, ca.SX.zeros(2))  # nothing to difference at the first sample
    return ca.vertcat(held_next, speeds), held_next


def _ekf(suite, dt, L, k, fw, p, fns, kind, q, q_prev, gyro, fix, valid):
    """An EKF of derive/estimator.py on the pose, an observer on each wheel's speed.

    kind "ekf": the slip-aware filter; "cv": the generic one, robot_localization's way (the
    encoders' forward speed and the gyro fused as a twist measurement, its default process
    noise). Prediction by the encoder increments and the gyro; a fix of L samples ago is moved forward
    by the estimate's own motion since then (the delayed pose it describes is in the EKF's pose
    history), then fused. Wheel speeds: a second-order observer on the encoder angles,
    bandwidth WHEEL_BANDWIDTH, critically damped.
    """
    n = N_XI[kind]
    xi, P = fw[:n], ca.reshape(fw[n : n + n * n], n, n)
    hist = fw[n + n * n : n + n * n + 3 * L]
    phi_hat, w_hat = fw[n + n * n + 3 * L : n + n * n + 3 * L + 2], fw[n + n * n + 3 * L + 2 :]
    step, gyro_sd = p[0], p[1]
    sensor_noise = ca.vertcat(step / np.sqrt(12.0), gyro_sd * np.sqrt(dt))
    u = ca.vertcat(ca.if_else(k > 0, q - q_prev, ca.SX.zeros(2)), gyro)
    if kind == "ekf":
        xi_p, P_p = fns["ekf_predict"](xi, P, u, ca.vertcat(sensor_noise, Q_BIAS, Q_SLIP, Q_SLIP), dt)
    else:
        from wmr_codegen.estimator.filter import RL_PROCESS_NOISE

        xi_c, P_c = fns["cv_predict"](xi, P, ca.DM(RL_PROCESS_NOISE), dt)
        z_tw, R_tw = fns["cv_twist"](u, sensor_noise, dt)
        xi_p, P_p, _, _ = fns["cv_update_twist"](xi_c, P_c, z_tw, R_tw)
    then = hist[3 * (L - 1) : 3 * L] if L > 0 else xi[:3]
    z = fix + (xi_p[:3] - then)  # the delayed fix, brought to now by the estimate's motion since
    if suite.fix_heading_sigma > 0:
        R = ca.diag(ca.vertcat(p[4] ** 2, p[4] ** 2, p[5] ** 2))
        xi_u, P_u, _, _ = fns[f"{kind}_update_pose"](xi_p, P_p, z, R)
    else:
        R = ca.diag(ca.vertcat(p[4] ** 2, p[4] ** 2))
        xi_u, P_u, _, _ = fns[f"{kind}_update_pos"](xi_p, P_p, z[:2], R)
    xi_n = ca.if_else(valid, xi_u, xi_p)
    P_n = ca.if_else(valid, P_u, P_p)
    hist_next = ca.vertcat(xi_n[:3], hist[: 3 * (L - 1)]) if L > 0 else hist
    wb = WHEEL_BANDWIDTH
    r = q - phi_hat
    phi_next = phi_hat + dt * w_hat + 2 * wb * dt * r
    w_next = w_hat + wb * wb * dt * r
    meas = ca.vertcat(xi_n[:3], w_next)
    return meas, ca.vertcat(xi_n, ca.reshape(P_n, n * n, 1), hist_next, phi_next, w_next)


def advance(suite: SensorSuite, rate: float, sens: ca.SX, x: ca.SX, x_next: ca.SX) -> ca.SX:
    """The true wheel angles over the sample (trapezoid of phi'), after the plant's step."""
    if suite.ideal:
        return sens
    dt = 1.0 / rate
    return ca.vertcat(sens[0:2] + dt / 2 * (x[3:5] + x_next[3:5]), sens[2:])
