"""The estimator firmware, defined once: a raw sensor frame in, the controller's measurement out.

One CasADi function, `step(state, frame, params, dt) -> (meas, state_next)`, run inline by the
loop's sensor stage (sensors.stage) and exported as C (estimator.cexport) for the robot:

  frame   [enc_R, enc_L, gyro, fix_x, fix_y, fix_theta, fix_valid]: the quantised encoder angles
          (counts x step, rad), the gyro rate (rad/s), the last pose fix and whether it is new
          and valid (1) or absent (0; the fix values are then not read);
  params  [encoder_sigma, gyro_density, fix_position_sigma, fix_heading_sigma]: the sensors'
          figures the filter is tuned with (rad per increment, rad/s/sqrt(Hz), m, rad);
  meas    [x_M, y_M, theta, phi_R', phi_L']: what the controller sees;
  state   [xi (n), P (n x n, column-major), hist (3 L), phi_hat (2), w_hat (2), q_prev (2), started]

The pose comes from an EKF of derive/estimator.py ("ekf": slip-aware; "cv": the generic
constant-velocity filter, fed the encoders' forward speed and the gyro as a twist), predicted
by the encoder increments and the gyro each sample; a fix describes the pose of L samples ago,
so it is moved forward by the estimate's own motion since then (hist holds the estimate's last
L poses) and fused. The wheel speeds come from a critically damped second-order observer on
each encoder angle. At the first sample (started = 0) there is no increment and the observer
starts at the encoder reading, so the firmware needs no sample index.

The step is the composition of two cuts that the C export runs as two kernels: `predict`
(everything as if there were no fix) and `correct` (the fix's update, run only when it is
valid). The selection between them is CasADi's if_else, (c ? a : 0) + (!c ? b : 0), which the
C repeats as (valid ? a : b) + 0, so that the double C equals `step` bit for bit.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from wmr_codegen.estimator.filter import Q_BIAS, Q_SLIP, RL_PROCESS_NOISE, initial_covariance

FRAME = ("enc_R", "enc_L", "gyro", "fix_x", "fix_y", "fix_theta", "fix_valid")
PARAMS = ("encoder_sigma", "gyro_density", "fix_position_sigma", "fix_heading_sigma")
KINDS = ("ekf", "cv")
N_XI = {"ekf": 6, "cv": 5}  # the states of the slip-aware and the generic EKF (generated/estimator_functions.py)
# The wheel-speed observer's bandwidth (rad/s, DECISIONS section 12): the one place it is set.
WHEEL_BANDWIDTH = 80.0


@dataclass(frozen=True)
class Firmware:
    """The firmware of one configuration: the step, its two cuts, and its state's layout."""

    kind: str
    latency: int  # samples: the pose history's length
    heading_fix: bool  # whether fixes carry a heading (else only the position is fused)
    bandwidth: float
    q_bias: float
    q_slip: float
    step: ca.Function  # (state, frame, params, dt) -> (meas, state_next)
    predict: ca.Function  # (state, frame, params, dt) -> (pred, meas_pred, motion): step without a fix
    correct: ca.Function  # (frame, params, pred, motion, dt) -> (xi_u, P_u): the fix's update

    @property
    def n_xi(self) -> int:
        return N_XI[self.kind]

    @property
    def n_state(self) -> int:
        return state_size(self.kind, self.latency)

    @property
    def P0(self) -> np.ndarray:
        return initial_covariance("slip" if self.kind == "ekf" else "cv")

    def slices(self) -> dict[str, slice]:
        """Where each part of the state is."""
        return state_slices(self.kind, self.latency)

    def initial_state(self, pose) -> np.ndarray:
        return initial_state(self.kind, self.latency, pose)


def initial_state(kind: str, latency: int, pose) -> np.ndarray:
    """At rest at a known pose: no bias, no slip, P0 of estimator.filter, not yet started."""
    pose = np.asarray(pose, float)
    xi0 = np.r_[pose, np.zeros(N_XI[kind] - 3)]
    P0 = initial_covariance("slip" if kind == "ekf" else "cv")
    return np.r_[xi0, P0.ravel(order="F"), np.tile(pose, latency), np.zeros(7)]


def state_slices(kind: str, latency: int) -> dict[str, slice]:
    n, L = N_XI[kind], latency
    i = [0, n, n + n * n, n + n * n + 3 * L]
    names = ("xi", "P", "hist")
    out = {name: slice(i[j], i[j + 1]) for j, name in enumerate(names)}
    h = i[3]
    out.update(phi_hat=slice(h, h + 2), w_hat=slice(h + 2, h + 4), q_prev=slice(h + 4, h + 6), started=slice(h + 6, h + 7))
    return out


def state_size(kind: str, latency: int) -> int:
    n = N_XI[kind]
    return n + n * n + 3 * latency + 7


def build_firmware(fns: dict, kind: str, latency: int, heading_fix: bool, bandwidth: float = WHEEL_BANDWIDTH,
                   q_bias: float = Q_BIAS, q_slip: float = Q_SLIP) -> Firmware:
    """The firmware on the emitted EKF functions `fns` (by name, generated/estimator_functions.py).

    kind: "ekf" or "cv"; latency: the fixes' delay in samples; heading_fix: whether a fix's
    heading is fused; bandwidth: the wheel observer's (rad/s); q_bias, q_slip: the slip-aware
    filter's random walks (estimator.filter's defaults; DECISIONS section 13).
    """
    if kind not in KINDS:
        raise ValueError(f"firmware kind must be one of {KINDS} (got {kind!r})")
    n, L = N_XI[kind], int(latency)
    sl = state_slices(kind, L)
    s, fr = ca.SX.sym("state", state_size(kind, L)), ca.SX.sym("frame", len(FRAME))
    p, dt = ca.SX.sym("params", len(PARAMS)), ca.SX.sym("dt")
    xi, P = s[sl["xi"]], ca.reshape(s[sl["P"]], n, n)
    hist, phi_hat, w_hat, q_prev, started = (s[sl[k]] for k in ("hist", "phi_hat", "w_hat", "q_prev", "started"))
    q, gyro, fix, valid = fr[0:2], fr[2], fr[3:6], fr[6]

    # -- predict: the encoder increments and the gyro; the wheel observer ----------------------
    u = ca.vertcat(ca.if_else(started, q - q_prev, ca.SX.zeros(2)), gyro)  # no increment at the first sample
    sensor_noise = p[0:2]
    if kind == "ekf":
        xi_p, P_p = fns["ekf_predict"](xi, P, u, ca.vertcat(sensor_noise, q_bias, q_slip, q_slip), dt)
    else:
        xi_c, P_c = fns["cv_predict"](xi, P, ca.DM(RL_PROCESS_NOISE), dt)
        z_tw, R_tw = fns["cv_twist"](u, sensor_noise, dt)
        xi_p, P_p, _, _ = fns["cv_update_twist"](xi_c, P_c, z_tw, R_tw)
    wb = float(bandwidth)
    phi0 = ca.if_else(started, phi_hat, q)  # the observer starts at the first reading
    r = q - phi0
    phi_next = phi0 + dt * w_hat + 2 * wb * dt * r
    w_next = w_hat + wb * wb * dt * r

    def assemble(xi_n, P_n):
        hist_next = ca.vertcat(xi_n[:3], hist[: 3 * (L - 1)]) if L > 0 else hist
        state_next = ca.vertcat(xi_n, ca.reshape(P_n, n * n, 1), hist_next, phi_next, w_next, q, ca.SX(1))
        return ca.vertcat(xi_n[:3], w_next), state_next

    # The estimate's motion since the fix's time: computed here, in the graph of xi, because SX
    # simplifies (x + d) - x to d when `then` is xi itself (L = 0), and the cuts must agree.
    then = hist[3 * (L - 1) : 3 * L] if L > 0 else xi[:3]
    motion = xi_p[:3] - then
    meas_p, pred = assemble(xi_p, P_p)
    predict = ca.Function("wmr_est_predict", [s, fr, p, dt], [pred, meas_p, motion], ["state", "frame", "params", "dt"],
                          ["pred", "meas_pred", "motion"])

    # -- correct: the delayed fix, brought to now by the estimate's motion since ---------------
    pr, mo, dt_c = ca.SX.sym("pred", pred.numel()), ca.SX.sym("motion", 3), ca.SX.sym("dt")
    xi_pr, P_pr = pr[sl["xi"]], ca.reshape(pr[sl["P"]], n, n)
    xi_u, P_u = _update(fns, kind, heading_fix, fix, mo, p, xi_pr, P_pr, L * dt_c)
    correct = ca.Function("wmr_est_correct", [fr, p, pr, mo, dt_c], [xi_u, ca.reshape(P_u, n * n, 1)],
                          ["frame", "params", "pred", "motion", "dt"], ["xi_u", "P_u"])

    # -- the step: the two, selected by the fix's flag -------------------------------------------
    xi_u, P_u = _update(fns, kind, heading_fix, fix, motion, p, xi_p, P_p, L * dt)
    meas, state_next = assemble(ca.if_else(valid, xi_u, xi_p), ca.if_else(valid, P_u, P_p))
    step = ca.Function("wmr_est_step", [s, fr, p, dt], [meas, state_next], ["state", "frame", "params", "dt"],
                       ["meas", "state_next"])
    return Firmware(kind, L, bool(heading_fix), wb, float(q_bias), float(q_slip), step, predict, correct)


# The states whose error moves the pose over the fix's delay: (position, heading) rates.
_RATE_STATES = {"ekf": ((4, 5), (3,)), "cv": ((3,), (4,))}


def _update(fns, kind, heading_fix, fix, motion, p, xi_p, P_p, lag):
    """The fix's update. z = fix + motion brings a fix of `lag` seconds ago to now by the estimate's
    own motion since, and that motion is wrong by lag times the error of the rate states (the
    slips, or the gyro's offset for the heading): its variance is added to R. Without it, fixes
    far better than that (1-30 um) made the filter diverge within 25 ms: the gain, computed for a
    measurement of now, over-corrected the slips by about the delay in samples (DECISIONS 13).
    """
    z = fix + motion
    pos_rates, head_rates = _RATE_STATES[kind]
    shift_pos = lag**2 * sum(P_p[i, i] for i in pos_rates)
    shift_head = lag**2 * sum(P_p[i, i] for i in head_rates)
    if heading_fix:
        R = ca.diag(ca.vertcat(p[2] ** 2 + shift_pos, p[2] ** 2 + shift_pos, p[3] ** 2 + shift_head))
        xi_u, P_u, _, _ = fns[f"{kind}_update_pose"](xi_p, P_p, z, R)
    else:
        R = ca.diag(ca.vertcat(p[2] ** 2 + shift_pos, p[2] ** 2 + shift_pos))
        xi_u, P_u, _, _ = fns[f"{kind}_update_pos"](xi_p, P_p, z[:2], R)
    return xi_u, P_u
