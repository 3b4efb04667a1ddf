"""The sensor stage of the loop definition: the plant's truth in, what the firmware sees out.

Two kinds (sensors.suite):
- ideal: meas = x + white noise (deviations in theta; zero is the exact state);
- raw: encoders, gyro and delayed, noisy, lossy pose fixes from the truth, then what a
  firmware without an estimator makes of them ("hold"): the last fix's position (and
  heading, or the gyro's integral without heading fixes) and wheel speeds differenced from
  consecutive encoder angles; or the derived EKF firmware (estimator.firmware: "ekf", "cv"),
  one CasADi function from the raw frame to the measurement, also exported as C.

The raw stage carries a state (per lane, in the loop's lane state): first the sensors' own,
  phi (2)       true wheel angles, integrated from phi' by the trapezoid over each sample
                (the plant has no angle state; the error is O(dt^3 phi'''), far below a count)
  bias (1)      the gyro's bias (a random walk)
  line (3 L)    the true poses of the last L samples: a fix reports the pose of L samples ago
then the firmware's: for "hold"
  q_prev (2)    the previous encoder angles (quantised)
  held (3)      the last valid fix (and, without heading fixes, the gyro heading)
and for an EKF the state of estimator.firmware.
Its draws (standard normal, one row a sample): gyro noise, bias walk, fix x, y, heading and
the dropout draw (a fix is lost when that draw is below Phi^-1(dropout), and is an outlier
when it is above Phi^-1(1 - outlier_probability): the two tails, so one draw gives both and
the draws of a suite without faults are what they were). An outlier is displaced by
outlier_size along the direction of its own noise draws (x, y), which is uniformly random.
Fixes arriving at t_k = k dt inside an outage (sensors.suite) are lost.
Run-time inputs (theta): the encoder step 2 pi / cpr, the gyro's per-sample deviation
density / sqrt(dt), the walk's density sqrt(dt), the fix period in samples, the fix
deviations and the dropout threshold, the outages' start, length and period, the outlier
threshold and size; then the estimator firmware's settings
(estimator.firmware.SETTINGS, the configuration's [estimator] section). The latency (in samples) and whether fixes carry a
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
SENSOR_THETA = ("encoder_step", "gyro_sd", "bias_walk_sd", "fix_period", "fix_position_sd", "fix_heading_sd", "dropout_threshold",
                "outage_start", "outage_length", "outage_period", "outlier_threshold", "outlier_size")
SETTINGS_THETA = ("q_bias", "q_slip", "q_lateral", "q_slip_rate", "output_gain", "wheel_bandwidth", "innovation_gate",
                  "reset_after")  # estimator.settings.SETTINGS
RAW_THETA = SENSOR_THETA + SETTINGS_THETA
IDEAL_THETA = ("noise_position", "noise_heading", "noise_wheel_speed")


def n_draws(suite: SensorSuite) -> int:
    return IDEAL_DRAWS if suite.ideal else RAW_DRAWS


def theta_names(suite: SensorSuite) -> tuple[str, ...]:
    return IDEAL_THETA if suite.ideal else RAW_THETA


def n_sensor_state(suite: SensorSuite, rate: float) -> int:
    """The sensors' own state (no firmware): true wheel angles, the gyro's bias, the fix delay line."""
    return 0 if suite.ideal else 2 + 1 + 3 * suite.latency_samples(rate)


def _firmware_size(suite: SensorSuite, rate: float, firmware: str) -> int:
    if firmware == "hold":
        return 2 + 3
    from wmr_codegen.estimator.firmware import state_size

    return state_size(firmware, suite.latency_samples(rate))


def n_state(suite: SensorSuite, rate: float, firmware: str = "hold") -> int:
    if suite.ideal:
        return 0
    return n_sensor_state(suite, rate) + _firmware_size(suite, rate, firmware)


def theta_values(suite: SensorSuite, rate: float, noise: tuple[float, float, float], settings=None) -> list[float]:
    """The stage's run-time inputs for one run (noise: the ideal suite's white noise deviations;
    settings: the estimator's, a mapping over estimator.firmware.SETTINGS' defaults)."""
    if suite.ideal:
        return [float(v) for v in noise]
    from wmr_codegen.estimator.firmware import settings_values

    dt = 1.0 / rate
    # A threshold far below any draw when nothing is lost (-inf would make 0 * inf elsewhere).
    drop = NormalDist().inv_cdf(suite.fix_dropout) if suite.fix_dropout > 0 else -1e300
    outlier = NormalDist().inv_cdf(1 - suite.outlier_probability) if suite.outlier_probability > 0 else 1e300
    return [2 * math.pi / suite.counts_per_rev, suite.gyro_noise_density / math.sqrt(dt), suite.gyro_bias_walk * math.sqrt(dt),
            float(suite.fix_period_samples(rate)), suite.fix_position_sigma, suite.fix_heading_sigma, drop,
            suite.outage_start, suite.outage_length, suite.outage_period, outlier, suite.outlier_size,
            *settings_values(settings).tolist()]


def initial_state(suite: SensorSuite, rate: float, pose, firmware: str = "hold") -> np.ndarray:
    """The stage's state at k = 0: the robot at rest at its initial pose, the gyro at its bias.

    The firmware knows the initial pose and that the robot is at rest; the EKF starts with
    no bias and no slip, and the covariance of wmr_codegen.estimator.filter.
    """
    if suite.ideal:
        return np.zeros(0)
    sensors = sensor_initial_state(suite, rate, pose)
    pose = np.asarray(pose, float)
    if firmware == "hold":
        return np.r_[sensors, 0.0, 0.0, pose]
    from wmr_codegen.estimator.firmware import initial_state as firmware_initial_state

    return np.r_[sensors, firmware_initial_state(firmware, suite.latency_samples(rate), pose)]


def sensor_initial_state(suite: SensorSuite, rate: float, pose) -> np.ndarray:
    """The sensors' own state at k = 0 (the firmware's is not in it): wheel angles 0, the bias, the delay line."""
    if suite.ideal:
        return np.zeros(0)
    return np.r_[0.0, 0.0, suite.gyro_bias, np.tile(np.asarray(pose, float), suite.latency_samples(rate))]


def firmware_params(suite: SensorSuite, rate: float, p) -> ca.SX:
    """The firmware's params (estimator.firmware.PARAMS) from the stage's theta entries p.

    The values a robot's firmware would be configured with: the encoder increment's deviation
    step / sqrt(12), the gyro's density, the fixes' deviations, then the estimator's settings.
    """
    dt = 1.0 / rate
    n = len(SENSOR_THETA)
    return ca.vertcat(p[0] / np.sqrt(12.0), p[1] * np.sqrt(dt), p[4], p[5], p[n : n + len(SETTINGS_THETA)])


def firmware_param_values(suite: SensorSuite, rate: float, settings=None) -> np.ndarray:
    """firmware_params evaluated for one suite and the estimator's settings (what the C
    estimator is initialised with)."""
    th = theta_values(suite, rate, (0.0, 0.0, 0.0), settings)
    return np.array(ca.evalf(firmware_params(suite, rate, ca.DM(th)))).ravel()


def raw_frame(suite: SensorSuite, rate: float, x: ca.SX, sens: ca.SX, draws: ca.SX, k: ca.SX, p: ca.SX,
              yaw_rate: ca.SX) -> tuple[ca.SX, ca.SX]:
    """(frame, sensors' state after the measurement): what the hardware delivers at sample k.

    sens: the sensors' own state (n_sensor_state); frame: estimator.firmware.FRAME.
    """
    L = suite.latency_samples(rate)
    phi, bias, line = sens[0:2], sens[2], sens[3 : 3 + 3 * L]
    step, gyro_sd, walk_sd, period, pos_sd, head_sd, drop, out_start, out_length, out_period, outlier, outlier_size = (
        p[i] for i in range(len(SENSOR_THETA)))
    q = step * ca.floor(phi / step)  # what the encoders count
    gyro = yaw_rate + bias + gyro_sd * draws[0]
    delayed = line[3 * (L - 1) : 3 * L] if L > 0 else x[:3]
    fix = delayed + ca.vertcat(pos_sd * draws[2], pos_sd * draws[3], head_sd * draws[4])
    # An outlier: displaced by outlier_size along its own noise draws' direction (uniform in angle).
    r = ca.sqrt(draws[2] ** 2 + draws[3] ** 2)
    away = ca.if_else(ca.logic_and(draws[5] > outlier, r > 0), ca.vertcat(outlier_size * draws[2] / r, outlier_size * draws[3] / r, 0), ca.SX.zeros(3))
    fix = fix + away
    # Outages: no fix arrives from out_start for out_length s, again every out_period s (0: once).
    since = k * (1.0 / rate) - out_start
    into = ca.if_else(out_period > 0, ca.fmod(since, ca.if_else(out_period > 0, out_period, 1.0)), since)
    outage = ca.logic_and(ca.logic_and(out_length > 0, since >= 0), into < out_length)
    valid = ca.logic_and(ca.logic_and(ca.fmod(k, period) == 0, draws[5] >= drop), ca.logic_not(outage))
    line_next = ca.vertcat(x[:3], line[: 3 * (L - 1)]) if L > 0 else line
    return ca.vertcat(q, gyro, fix, valid), ca.vertcat(phi, bias + walk_sd * draws[1], line_next)


def stage(suite: SensorSuite, rate: float, x: ca.SX, sens: ca.SX, draws: ca.SX, k: ca.SX, p: ca.SX,
          yaw_rate: ca.SX, firmware: str = "hold", ekf: dict | None = None) -> tuple[ca.SX, ca.SX, ca.SX]:
    """(meas, sens after the measurement, frame) at sample k; p: the stage's theta entries.

    yaw_rate: the plant's true theta' at k (its slip included), what the gyro measures.
    firmware: what turns the raw frame into the controller's measurement: "hold", "ekf" (the
    slip-aware EKF) or "cv" (the generic constant-velocity EKF), the last two the one firmware
    definition of estimator.firmware; ekf: the emitted functions of
    generated/estimator_functions.py, by name. frame: the raw frame the firmware saw
    (estimator.firmware.FRAME; empty for the ideal suite), which a run records as its sensor log.
    """
    if suite.ideal:
        scale = ca.vertcat(p[0], p[0], p[1], p[2], p[2])
        return x + draws * scale, sens, ca.SX(0, 1)
    dt, n_s = 1.0 / rate, n_sensor_state(suite, rate)
    frame, sensors_next = raw_frame(suite, rate, x, sens[:n_s], draws, k, p, yaw_rate)
    fw = sens[n_s:]
    if firmware == "hold":
        meas, fw_next = _hold(suite, dt, k, fw, frame)
    else:
        from wmr_codegen.estimator.firmware import build_firmware

        f = build_firmware(ekf, firmware, suite.latency_samples(rate), suite.fix_heading_sigma > 0)
        meas, fw_next = f.step(fw, frame, firmware_params(suite, rate, p), dt)
    return meas, ca.vertcat(sensors_next, fw_next), frame


def _hold(suite, dt, k, state, frame):
    """The last valid fix (the gyro's integral for the heading without heading fixes); differenced encoders."""
    q_prev, held = state[0:2], state[2:5]
    q, gyro, fix, valid = frame[0:2], frame[2], frame[3:6], frame[6]
    if suite.fix_heading_sigma > 0:
        heading = ca.if_else(valid, fix[2], held[2])
    else:
        heading = held[2] + gyro * dt
    held_next = ca.vertcat(ca.if_else(valid, fix[0], held[0]), ca.if_else(valid, fix[1], held[1]), heading)
    speeds = ca.if_else(k > 0, (q - q_prev) / dt, ca.SX.zeros(2))  # nothing to difference at the first sample
    return ca.vertcat(held_next, speeds), ca.vertcat(q, held_next)


def advance(suite: SensorSuite, rate: float, sens: ca.SX, x: ca.SX, x_next: ca.SX) -> ca.SX:
    """The true wheel angles over the sample (trapezoid of phi'), after the plant's step."""
    if suite.ideal:
        return sens
    dt = 1.0 / rate
    return ca.vertcat(sens[0:2] + dt / 2 * (x[3:5] + x_next[3:5]), sens[2:])
