"""The estimator firmware, defined once: a raw sensor frame in, the controller's measurement out.

One CasADi function, `step(state, frame, params, dt) -> (meas, state_next)`, run inline by the
loop's sensor stage (sensors.stage) and exported as C (estimator.cexport) for the robot:

  frame   [enc_R, enc_L, gyro, fix_x, fix_y, fix_theta, fix_valid]: the quantised encoder angles
          (counts x step, rad), the gyro rate (rad/s), the pose fix of L samples ago and whether
          it is new and valid (1) or absent (0; the fix values are then not read);
  params  [encoder_sigma, gyro_density, fix_position_sigma, fix_heading_sigma]: the sensors'
          figures the filter is tuned with (rad per increment, rad/s/sqrt(Hz), m, rad), then the
          estimator's own settings (SETTINGS): the random walks of the gyro offset (rad/s/sqrt(s)),
          the mean longitudinal and the lateral slip (m/s/sqrt(s)), the output predictor's gain
          (0 < g <= 1), the wheel observer's bandwidth (rad/s), the innovation gate (a chi-square
          value, 0: none) and the consecutive rejections after which a fix resets the pose
          (0: never). All are run-time inputs, so a sweep or a search varies them without a
          recompile, and the C takes them at init;
  meas    [x_M, y_M, theta, phi_R', phi_L']: what the controller sees;
  state   the core [xi (n), P (n x n, column-major), gate (2), offset (3), out (3), phi_hat (2),
          w_hat (2), q_prev (2), started], then the buffers inputs (3 L) and outputs (3 L), newest
          first (offset, out and the buffers only when L > 0); gate: the fixes rejected in a row,
          and those fused since the start or the last reset
  report  [nu_x, nu_y, nu_theta, nis, decision] of the sample's fix (step_report): its innovation
          (nu_theta 0 for position fixes), its normalised innovation squared nu' S^-1 nu, and
          DECISION's code (none, rejected, fused, reset)

A delayed-horizon filter, the structure of PX4's EKF2 (docs/DECISIONS.md, "The delayed-horizon
estimator"). A fix describes the pose of L samples ago, so the EKF of derive/estimator.py ("ekf":
slip-aware; "cv": the generic constant-velocity filter) runs L samples behind the present: each
sample it is predicted with the input of L samples ago (the `inputs` buffer holds the encoder
increments and gyro rates of the last L samples) and fused with the fix, which then describes
exactly the EKF's own time. Nothing is shifted and nothing is approximated, however many fixes
are in flight. An output predictor brings the estimate to the present: `out`, the present pose,
is propagated each sample by the newest input through the same kinematics (the slip-aware
filter's f with the EKF's bias and slips; the generic filter's constant velocity with the
encoders' and gyro's twist), and `outputs` holds its last L poses; then the EKF's pose is
compared with the output's pose of the same time (the oldest), and the difference is added to
the present pose and to every pose kept (times `output_gain`, 1 by default: the present estimate
is then the EKF's pose plus the motion since). The buffer holds each pose minus `offset`, the sum
of the corrections so far, so adding a correction to the offset adds it to every entry; each
sample touches one entry of each buffer, and the C keeps them as rings. With L = 0 there is no
buffer and the measurement is the EKF's pose.

The fix's update is gated (`_gated_update`): a fix whose NIS exceeds the gate is rejected, and
after `reset_after` consecutive rejections the next fix resets the EKF's position (and heading,
with heading fixes) to itself with the fix's covariance, PX4 EKF2's way back after an outage in
which the estimate drifted beyond its covariance. The gate is armed once `reset_after` fixes
have been fused since the start or the last reset: before the filter has converged its
innovations test nothing (docs/DECISIONS.md, "Faults of the fixes").

The wheel speeds come from a critically damped second-order observer on each encoder angle. At
the first sample (started = 0) there is no increment and the observer starts at the encoder
reading, so the firmware needs no sample index.

The step is the composition of three cuts that the C export runs as three kernels: `predict`
(the EKF's prediction with the delayed input, the observer), `correct` (the fix's update, run
only when it is valid) and `output` (the output predictor on the EKF's estimate). The selection between the first two is CasADi's if_else, (c ? a : 0) + (!c ? b : 0),
which the C repeats as (valid ? a : b) + 0, so that the double C equals `step` bit for bit.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from wmr_codegen.estimator.filter import RL_PROCESS_NOISE, initial_covariance
from wmr_codegen.estimator.settings import SETTINGS

FRAME = ("enc_R", "enc_L", "gyro", "fix_x", "fix_y", "fix_theta", "fix_valid")
SENSOR_PARAMS = ("encoder_sigma", "gyro_density", "fix_position_sigma", "fix_heading_sigma")
# Then the estimator's own settings (estimator.settings: q_bias, q_slip, q_lateral, q_slip_rate,
# output_gain, wheel_bandwidth; the generic filter uses robot_localization's process noise, not the q's).
PARAMS = SENSOR_PARAMS + tuple(SETTINGS)
KINDS = ("ekf", "cv")
# What became of a sample's fix (the report's last entry): no fix, rejected by the gate, fused,
# or accepted as a reset of the pose after `reset_after` rejections in a row.
DECISION = {"none": -1, "rejected": 0, "fused": 1, "reset": 2}
N_REPORT = 5
N_XI = {"ekf": 7, "cv": 5}  # the states of the slip-aware and the generic EKF (generated/estimator_functions.py)


@dataclass(frozen=True)
class Firmware:
    """The firmware of one configuration: the step, its three cuts, and its state's layout."""

    kind: str
    latency: int  # samples: how far the EKF runs behind the present (the buffers' length)
    heading_fix: bool  # whether fixes carry a heading (else only the position is fused)
    step: ca.Function  # (state, frame, params, dt) -> (meas, state_next)
    # The cuts act on the core of the state and on one entry of each buffer, so that a C
    # firmware keeps the buffers as rings and each sample costs the same whatever L is:
    predict: ca.Function  # (core, frame, u_old, params, dt) -> (pred, w_next, u_new)
    correct: ca.Function  # (frame, params, pred) -> (xi_u, P_u): the fix's update of the EKF in pred
    output: ca.Function  # (core, frame, stored_old, params, xi, dt) -> (tail, stored_new, pose)
    step_report: ca.Function  # (state, frame, params, dt) -> (meas, state_next, report): the step and its fix's report

    @property
    def n_xi(self) -> int:
        return N_XI[self.kind]

    @property
    def n_state(self) -> int:
        return state_size(self.kind, self.latency)

    @property
    def n_core(self) -> int:
        return core_size(self.kind, self.latency)

    @property
    def P0(self) -> np.ndarray:
        return initial_covariance("slip" if self.kind == "ekf" else "cv")

    def slices(self) -> dict[str, slice]:
        """Where each part of the state is."""
        return state_slices(self.kind, self.latency)

    def initial_state(self, pose) -> np.ndarray:
        return initial_state(self.kind, self.latency, pose)


def initial_state(kind: str, latency: int, pose) -> np.ndarray:
    """At rest at a known pose for the last L samples: no bias, no slip, P0 of estimator.filter,
    no input (zero increments and rates), no correction yet, not yet started."""
    pose = np.asarray(pose, float)
    xi0 = np.r_[pose, np.zeros(N_XI[kind] - 3)]
    P0 = initial_covariance("slip" if kind == "ekf" else "cv")
    L = int(latency)
    output = np.r_[np.zeros(3), pose] if L > 0 else np.zeros(0)  # the offset, the present pose
    buffers = np.r_[np.zeros(3 * L), np.tile(pose, L)] if L > 0 else np.zeros(0)
    return np.r_[xi0, P0.ravel(order="F"), 0.0, 0.0, output, np.zeros(7), buffers]


def state_slices(kind: str, latency: int) -> dict[str, slice]:
    """The core [xi, P, gate, (offset, out), phi_hat, w_hat, q_prev, started], then the two buffers."""
    n, L = N_XI[kind], int(latency)
    edges = [("xi", n), ("P", n * n), ("gate", 2)]  # the gate's counts: rejected in a row, fused since a (re)start
    if L > 0:
        edges += [("offset", 3), ("out", 3)]
    edges += [("phi_hat", 2), ("w_hat", 2), ("q_prev", 2), ("started", 1)]
    if L > 0:
        edges += [("inputs", 3 * L), ("outputs", 3 * L)]
    out, i = {}, 0
    for name, size in edges:
        out[name], i = slice(i, i + size), i + size
    if L > 0:
        out["tail"] = slice(out["offset"].start, out["out"].stop)  # what the output cut writes of the core
    out["core"] = slice(0, core_size(kind, L))
    return out


def core_size(kind: str, latency: int) -> int:
    n, L = N_XI[kind], int(latency)
    return n + n * n + 2 + (6 if L > 0 else 0) + 7


def state_size(kind: str, latency: int) -> int:
    return core_size(kind, latency) + 6 * int(latency)


def build_firmware(fns: dict, kind: str, latency: int, heading_fix: bool) -> Firmware:
    """The firmware on the emitted EKF functions `fns` (by name, generated/estimator_functions.py).

    kind: "ekf" or "cv"; latency: the fixes' delay in samples (the EKF runs that far behind);
    heading_fix: whether a fix's heading is fused. The sensors' figures and the settings are the
    step's `params` input (PARAMS; settings_values gives the defaults).
    """
    if kind not in KINDS:
        raise ValueError(f"firmware kind must be one of {KINDS} (got {kind!r})")
    n, L = N_XI[kind], int(latency)
    sl = state_slices(kind, L)
    n_core = core_size(kind, L)
    core, fr = ca.SX.sym("core", n_core), ca.SX.sym("frame", len(FRAME))
    p, dt = ca.SX.sym("params", len(PARAMS)), ca.SX.sym("dt")
    # [sigma_enc, N_g, q_b, q_s, q_eta, q_a] of derive/estimator.py; the output gain; the observer's bandwidth
    q_params, gain, wb = ca.vertcat(p[0:2], p[4:8]), p[8], p[9]

    def new_input(state, frame):
        """u_k = [dphi_R, dphi_L, omega_g]: no increment at the first sample."""
        q, q_prev, started = frame[0:2], state[sl["q_prev"]], state[sl["started"]]
        return ca.vertcat(ca.if_else(started, q - q_prev, ca.SX.zeros(2)), frame[2])

    # -- predict: the EKF with the input of L samples ago; the observer ------------------------
    u_old = ca.SX.sym("u_old", 3)
    xi, P = core[sl["xi"]], ca.reshape(core[sl["P"]], n, n)
    u = new_input(core, fr)
    u_ekf = u_old if L > 0 else u
    if kind == "ekf":
        xi_p, P_p = fns["ekf_predict"](xi, P, u_ekf, q_params, dt)
    else:
        xi_c, P_c = fns["cv_predict"](xi, P, ca.DM(RL_PROCESS_NOISE), dt)
        z_tw, R_tw = fns["cv_twist"](u_ekf, p[0:2], dt)
        xi_p, P_p, _, _ = fns["cv_update_twist"](xi_c, P_c, z_tw, R_tw)
    q, started = fr[0:2], core[sl["started"]]
    phi_hat, w_hat = core[sl["phi_hat"]], core[sl["w_hat"]]
    phi0 = ca.if_else(started, phi_hat, q)  # the observer starts at the first reading
    r = q - phi0
    phi_next = phi0 + dt * w_hat + 2 * wb * dt * r
    w_next = w_hat + wb * wb * dt * r
    parts = [xi_p, ca.reshape(P_p, n * n, 1), core[sl["gate"]]]
    if L > 0:
        parts.append(core[sl["tail"]])  # the output cut overwrites it
    pred = ca.vertcat(*parts, phi_next, w_next, q, ca.SX(1))
    predict = ca.Function("wmr_est_predict", [core, fr, u_old, p, dt], [pred, w_next, u],
                          ["core", "frame", "u_old", "params", "dt"], ["pred", "w_next", "u_new"])

    # -- correct: the fix, gated and fused at its own time (the EKF's) ---------------------------
    pr = ca.SX.sym("pred", n_core)
    xi_u, P_u, gate_u, report = _gated_update(fns, kind, heading_fix, fr[3:6], p, pr[sl["xi"]], ca.reshape(pr[sl["P"]], n, n),
                                              pr[sl["gate"]])
    correct = ca.Function("wmr_est_correct", [fr, p, pr], [xi_u, ca.reshape(P_u, n * n, 1), gate_u, report],
                          ["frame", "params", "pred"], ["xi_u", "P_u", "gate_u", "report"])

    # -- output: the present pose from the EKF's, L samples behind -----------------------------
    xi_e, stored_old = ca.SX.sym("xi", n), ca.SX.sym("stored_old", 3)
    tail, stored_new, pose = _output(fns, kind, L, sl, core, new_input(core, fr), stored_old, xi_e, q_params, p[0:2], dt,
                                     gain)
    output = ca.Function("wmr_est_output", [core, fr, stored_old, p, xi_e, dt], [tail, stored_new, pose],
                         ["core", "frame", "stored_old", "params", "xi", "dt"], ["tail", "stored_new", "pose"])

    # -- the step on the whole state: the buffers as shift registers, newest first ---------------
    s = ca.SX.sym("state", state_size(kind, L))
    c = s[sl["core"]]
    inputs, outputs = (s[sl["inputs"]], s[sl["outputs"]]) if L > 0 else (ca.SX(0, 1), ca.SX(0, 1))
    oldest = slice(3 * (L - 1), 3 * L)
    pred_s, w_s, u_new = predict(c, fr, inputs[oldest] if L > 0 else ca.SX.zeros(3), p, dt)
    xi_u_s, P_u_s, gate_u_s, report_s = correct(fr, p, pred_s)
    xi_p_s, P_p_s, gate_p_s = pred_s[sl["xi"]], pred_s[sl["P"]], pred_s[sl["gate"]]
    xi_d, P_d = ca.if_else(fr[6], xi_u_s, xi_p_s), ca.if_else(fr[6], P_u_s, P_p_s)
    gate_d = ca.if_else(fr[6], gate_u_s, gate_p_s)
    tail_s, stored_s, pose_s = output(c, fr, outputs[oldest] if L > 0 else ca.SX.zeros(3), p, xi_d, dt)
    core_next = ca.vertcat(xi_d, P_d, gate_d, tail_s, pred_s[sl["phi_hat"].start :])
    buffers = [ca.vertcat(u_new, inputs[: 3 * (L - 1)]), ca.vertcat(stored_s, outputs[: 3 * (L - 1)])] if L > 0 else []
    meas, state_next = ca.vertcat(pose_s, w_s), ca.vertcat(core_next, *buffers)
    step = ca.Function("wmr_est_step", [s, fr, p, dt], [meas, state_next], ["state", "frame", "params", "dt"],
                       ["meas", "state_next"])
    none = ca.DM([0, 0, 0, 0, DECISION["none"]])
    step_report = ca.Function("wmr_est_step_report", [s, fr, p, dt], [meas, state_next, ca.if_else(fr[6], report_s, none)],
                              ["state", "frame", "params", "dt"], ["meas", "state_next", "report"])
    return Firmware(kind, L, bool(heading_fix), step, predict, correct, output, step_report)


def _output(fns, kind, L, sl, core, u, stored_old, xi_d, q_params, sensor_noise, dt, gain):
    """(tail, stored_new, pose): the output predictor's offset and present pose, the entry its
    buffer gets, and the present pose.

    The present pose `out` is propagated by the newest input u through the filter's own
    kinematics, with the EKF's rates brought to the newest sample (the mean slip moved by its
    rate over the L - 1 samples since the EKF's time); the EKF's pose xi_d[:3] (L samples behind) is compared with the output's pose of
    that time, the buffer's oldest entry; gain times the difference is the correction. It is
    added to the present pose and to every pose of the buffer, which holds each pose minus the
    offset (the sum of the corrections) at its time, so that adding the correction to the offset
    adds it to every entry: O(1) a sample, the buffer a ring in C.
    """
    if L == 0:
        return ca.SX(0, 1), ca.SX(0, 1), xi_d[:3]
    offset, out = core[sl["offset"]], core[sl["out"]]
    if kind == "ekf":
        # The rate states at the start of the newest sample, L - 1 samples after the EKF's time:
        # b and eta' are random walks (their mean stays), the mean slip moves by its rate.
        b, s, eta, a = xi_d[3], xi_d[4], xi_d[5], xi_d[6]
        rates = ca.vertcat(b, s + a * ((L - 1) * dt), eta, a)
        moved = fns["ekf_model"](ca.vertcat(out, rates), u, q_params, dt)[0][:3]
    else:
        z_tw = fns["cv_twist"](u, sensor_noise, dt)[0]
        moved = fns["cv_model"](ca.vertcat(out, z_tw), ca.DM(RL_PROCESS_NOISE), dt)[0][:3]
    corr = gain * (xi_d[:3] - (stored_old + offset))
    offset_next, out_next = offset + corr, moved + corr
    return ca.vertcat(offset_next, out_next), out_next - offset_next, out_next


def settings_values(settings=None) -> np.ndarray:
    """The settings part of params, SETTINGS' order, with `settings` (a mapping) over the defaults."""
    merged = {**SETTINGS, **dict(settings or {})}
    unknown = set(merged) - set(SETTINGS)
    if unknown:
        raise ValueError(f"unknown estimator settings: {sorted(unknown)}")
    return np.array([float(merged[k]) for k in SETTINGS])


def _update(fns, kind, heading_fix, fix, p, xi_p, P_p):
    """The fix's update, at the fix's own time: R = diag of the fixes' variances.
    Returns (xi_u, P_u, innovation, S, R)."""
    if heading_fix:
        R = ca.diag(ca.vertcat(p[2] ** 2, p[2] ** 2, p[3] ** 2))
        xi_u, P_u, nu, S = fns[f"{kind}_update_pose"](xi_p, P_p, fix, R)
    else:
        R = ca.diag(ca.vertcat(p[2] ** 2, p[2] ** 2))
        xi_u, P_u, nu, S = fns[f"{kind}_update_pos"](xi_p, P_p, fix[:2], R)
    return xi_u, P_u, nu, S, R


def _gated_update(fns, kind, heading_fix, fix, p, xi_p, P_p, gate_state):
    """(xi, P, gate_state, report) after a valid fix: fused, rejected by the gate, or a reset.

    The gate is the fix's normalised innovation squared, nis = nu' S^-1 nu with S = H P H' + R,
    against params' innovation_gate g (chi-square with 2 or 3 degrees of freedom for a
    consistent filter; g = 0: no gate), armed once N = reset_after fixes have been fused since
    the start or the last reset (gate_state = [rejected in a row, fused], the second counted up
    to N). A rejected fix leaves the prediction and counts; the fix after N rejections in a row
    (N > 0) is accepted as a reset: the EKF's position (and heading, with heading fixes) becomes
    the fix with the covariance R; the other states keep their values, their covariance back to
    the initial one, uncorrelated, and the gate disarms until N more fixes are fused.
    """
    n = xi_p.numel()
    xi_f, P_f, nu, S, R = _update(fns, kind, heading_fix, fix, p, xi_p, P_p)
    m = nu.numel()
    nis = ca.dot(nu, ca.mtimes(ca.inv(S), nu))
    gate, reset_after = p[PARAMS.index("innovation_gate")], p[PARAMS.index("reset_after")]
    rejections, fused = gate_state[0], gate_state[1]
    passed = ca.logic_or(ca.logic_or(gate <= 0, fused < reset_after), nis <= gate)
    reset = ca.logic_and(ca.logic_not(passed), ca.logic_and(reset_after > 0, rejections >= reset_after))
    xi_r = ca.vertcat(xi_p[:m] + nu, xi_p[m:])  # the fix, its heading on the estimate's branch (nu is wrapped)
    # As at power-up, but at the fix: the pose's covariance R, the other states' their initial
    # one (their estimates kept but no longer trusted, so that the next fixes correct them too).
    P0 = initial_covariance("slip" if kind == "ekf" else "cv")
    P_r = ca.SX(ca.DM(P0))
    P_r[:m, :m] = R
    if m == 2:  # position fixes: the heading keeps its own variance
        P_r[2, 2] = P_p[2, 2]
    xi_u = ca.if_else(passed, xi_f, ca.if_else(reset, xi_r, xi_p))
    P_u = ca.if_else(passed, P_f, ca.if_else(reset, P_r, P_p))
    rej_u = ca.if_else(ca.logic_or(passed, reset), 0.0, rejections + 1)
    fused_u = ca.if_else(reset, 0.0, ca.if_else(passed, ca.fmin(fused + 1, reset_after), fused))
    decision = ca.if_else(passed, DECISION["fused"], ca.if_else(reset, DECISION["reset"], DECISION["rejected"]))
    report = ca.vertcat(nu, ca.SX.zeros(3 - m), nis, decision)
    return xi_u, P_u, ca.vertcat(rej_u, fused_u), report
