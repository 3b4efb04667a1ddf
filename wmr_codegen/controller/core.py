"""The whole controller of Fig. 6 as CasADi functions: continuous law and sampled step.

Signals (all column vectors):
  meas = [x_M, y_M, theta, phi_R', phi_L']     measured pose and wheel speeds
  ref  = [x_D, y_D, x_D', y_D']                target position and velocity
  adapt = [Gamma_hat, gamma_hat, vec(W_hat)]   adaptive states of (15), (20), (23)
  mem  = [adapt, previous [x_D', y_D'], started]  what the sampled step carries
  diag = [e (2), s (2), v_d (2), v_d' (2), zeta_1]

v_d' (the paper calls it measured) is the exact time derivative of the
kinematic law along what the controller knows: the measured pose moving by the
no-slip kinematics (1)-(3), the reference velocity, the reference acceleration
(differenced from consecutive reference velocities in the sampled step) and
the adaptation (15). CasADi's forward AD (jtimes) computes it, so it costs a
few dozen operations and needs no filter state. The unknown slip term chi is
left out: it is what the robust terms are for.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from wmr_codegen.controller import laws
from wmr_codegen.controller.config import N_OUTPUTS, ControllerConfig
from wmr_codegen.model import Model

N_MEAS, N_REF, N_DIAG = 5, 4, 9
DIAG_NAMES = ("e1", "e2", "s_R", "s_L", "vd_R", "vd_L", "vddot_R", "vddot_L", "zeta1")


@dataclass(frozen=True)
class Controller:
    """CasADi functions of one controller configuration on one model."""

    config: ControllerConfig
    law: ca.Function  # (meas, ref, ref_acc, adapt) -> (tau, adapt_dot, diag)
    step: ca.Function  # (meas, ref, mem, dt) -> (tau, mem_next, diag)
    adapt0: np.ndarray
    mem0: np.ndarray
    # (meas, ref, mem, dt) -> (tau, mem_next, diag, adapt_inc): the C kernel. adapt_inc =
    # dt * adapt_dot, so that the float C API can add it with a compensated sum.
    step_export: ca.Function | None = None
    # The robot's limits the controller was built for (wmr_codegen.ratings), for the C header:
    # top_speed and torque_limit (0: not rated), v_max (0: no bound) and the torque scale T.
    limits: tuple[tuple[str, float], ...] = ()
    # The run-time knobs (controller/knobs.py): step then takes (meas, ref, mem, dt, knobs), and the
    # numbers of config named here are only its start values; empty: every number a constant.
    knobs: tuple[str, ...] = ()

    @property
    def n_adapt(self) -> int:
        return self.adapt0.size

    @property
    def n_mem(self) -> int:
        return self.mem0.size


def _desired_velocity(model: Model, cfg: ControllerConfig, pose, p_D, pdot_D, Gamma_hat, chi_hat=None, num=None):
    """v_d of (14)/(36) for the body-frame laws, or of the world-frame baseline.

    With h_at = "target", h of (12) is evaluated at zeta_d = (c, 0) instead of
    at the measured zeta: h(zeta) v = h(zeta_d) v + omega J e with J = [[0, 1], [-1, 0]],
    and e^T J e = 0, so V' of (24) keeps its form while h(zeta_d) is never
    singular (docs/DECISIONS.md, "h at zeta_d"). num: the numbers (knobs.Numbers; None: cfg's own).
    """
    p = model.params
    num = cfg if num is None else num
    Lambda = ca.diag(ca.vertcat(*num.Lambda))
    zeta = laws.body_frame_target(pose, p_D)
    e = laws.tracking_error(zeta, p["c"])
    if cfg.law == "world":
        v_d = laws.world_frame_law(pose, p_D, pdot_D, Lambda, p["c"], p["r"], p["b"])
    else:
        zeta_h = ca.vertcat(p["c"], 0) if cfg.h_at == "target" else zeta
        h = model.functions["h"](zeta_h)  # the derived h of (12)
        guard = "none" if cfg.h_at == "target" else cfg.singularity  # h(zeta_d) is regular
        h_inv = laws.invert_h(h, model.functions["det_h"](zeta_h), guard, cfg.mu)
        v_d = laws.kinematic_law(e, h_inv, laws.rotation(pose[2]), pdot_D, Lambda, Gamma_hat, num.psi, chi_hat)
    excess = laws.wheel_speed_excess(v_d, cfg.v_max)
    return v_d / excess, e, zeta, excess


def lambda_min_M(model: Model) -> float:
    """M1 of Property 1, the smallest eigenvalue of the (nominal) inertia matrix M of (5)."""
    return float(np.linalg.eigvalsh(model.M()).min())


def _law_expressions(model: Model, cfg: ControllerConfig, meas, ref, ref_acc, adapt, dt, num=None):
    """tau, the adaptive rates and diag of Fig. 6; dt (symbolic) sizes the layers, None = continuous.

    Which terms exist is decided on cfg; their numbers are read from num (knobs.Numbers: the
    run-time knobs as symbols, the rest cfg's values; None: cfg's own).
    Returns (tau, adapt_dot, diag).
    """
    num = cfg if num is None else num
    n_sigma = cfg.n_sigma
    pose, v = meas[:3], meas[3:]
    p_D, pdot_D = ref[:2], ref[2:]
    Gamma_hat, gamma_hat = adapt[0], adapt[1]
    n_w = n_sigma * N_OUTPUTS
    W_hat = ca.reshape(adapt[2 : 2 + n_w], n_sigma, N_OUTPUTS)
    k = 2 + n_w
    chi_hat = None
    if cfg.estimates_slip:
        chi_hat, k = adapt[k : k + 2], k + 2

    v_d, e, zeta, excess = _desired_velocity(model, cfg, pose, p_D, pdot_D, Gamma_hat, chi_hat, num)
    uses_gamma = cfg.law != "world"
    Gamma_rate = laws.kinematic_gain_rate(e, num.H, num.psi, cfg.dead_zone) if uses_gamma else ca.SX(0)
    extra_rates = []
    if chi_hat is not None:
        # chi_hat' = slip_gain e while e is a measurement of slip: inside the boundary layer
        # of (36), with v_d not saturated by v_max and the wheels tracking it (|s| small).
        # Conditional integration, the anti-windup of the estimate (docs/DECISIONS.md, "integral slip estimate").
        w = laws.conditional_integration_weight(e, num.psi, excess, v - v_d, 2 * num.kappa)
        extra_rates.append(w * num.slip_gain * e)

    # v_d' along the known motion: no-slip kinematics of the measured wheel speeds.
    zero3, zero2 = ca.SX.zeros(3), ca.SX.zeros(2)
    pose_rate = model.functions["xdot"](meas, zero2, zero3, zero3, zero2)[:3]
    if chi_hat is not None:
        # ... plus the estimated slip: e = R(theta)(p_D - p_M) - zeta_d moves by chi_hat
        # when p_M moves by -R(theta)^T chi_hat (docs/DECISIONS.md, "integral slip estimate").
        pose_rate = pose_rate + ca.vertcat(-ca.mtimes(laws.rotation(pose[2]).T, chi_hat), 0)
    args = ca.vertcat(pose, p_D, pdot_D, Gamma_hat, *([chi_hat] if chi_hat is not None else []))
    rates = ca.vertcat(pose_rate, pdot_D, ref_acc, Gamma_rate, *extra_rates)
    vd_dot = ca.jtimes(v_d, args, rates)
    s = v - v_d
    sigma = laws.rbf_activations(
        ca.vertcat(v, v_d, vd_dot), ca.DM(cfg.centres()), cfg.width, ca.DM(cfg.input_scale)
    )
    f_hat = laws.rbf_output(W_hat, sigma)
    K = ca.diag(ca.vertcat(*num.K))
    gain_cap = None
    if dt is not None and cfg.sample_gain > 0:
        # chord-gain cap of each nonlinear term: rho M1 / dt (dt floored: dt = 0 means no cap)
        gain_cap = num.sample_gain * lambda_min_M(model) / ca.fmax(dt, 1e-9)
        if cfg.layer_gain_max > 0:
            # ... and at most layer_gain_max whatever the rate: what limits it on real sensors is
            # the noise it amplifies, which does not shrink with dt (DECISIONS: gains for real sensors).
            gain_cap = ca.fmin(gain_cap, num.layer_gain_max)
    kappa = laws.sampled_layer(num.kappa, gamma_hat, gain_cap)
    tau = laws.dynamic_law(s, f_hat, gamma_hat, K, cfg.alpha, kappa, linear=cfg.law == "linear", gain_cap=gain_cap)
    if cfg.damping > 0:
        tau = tau + laws.inertia_damping(s, ca.DM(model.M()), num.damping, num.damping_max)
    s_excess = laws.adaptation_norm(s, kappa, cfg.dead_zone)
    s_adapt = s * (s_excess / laws.safe_norm(s)) if cfg.dead_zone else s  # Slotine's s_Delta
    W_rate = laws.weight_rate(sigma, s_adapt, num.Q, cfg.weight_law_sign)
    if cfg.filters_torque:
        # The torque sent is (19) through tau_f' = w_tau (tau - tau_f): the loops cross over
        # below 10 Hz and the sensors' noise reaches (19) above 100 Hz (docs/DECISIONS.md, "gains for real sensors").
        tau_f = adapt[k : k + 2]
        extra_rates.append(num.torque_filter * (tau - tau_f))
        tau = tau_f
    adapt_dot = ca.vertcat(Gamma_rate, num.P * s_excess, ca.vec(W_rate), *extra_rates)
    diag = ca.vertcat(e, s, v_d, vd_dot, zeta[0])
    return tau, adapt_dot, diag


def projected_increment(cfg: ControllerConfig, adapt, increment, num=None):
    """The Euler increment of (15), (20), (23) projected onto the bounds of the configuration
    (their numbers from num, knobs.Numbers; None: cfg's own)."""
    num = cfg if num is None else num
    n_sigma = cfg.n_sigma
    d_Gamma = laws.projected_gain_increment(adapt[0], increment[0], num.Gamma_hat_max)
    d_gamma = laws.projected_gain_increment(adapt[1], increment[1], num.gamma_hat_max)
    n_w = n_sigma * N_OUTPUTS
    W = ca.reshape(adapt[2 : 2 + n_w], n_sigma, N_OUTPUTS)
    dW = ca.reshape(increment[2 : 2 + n_w], n_sigma, N_OUTPUTS)
    parts = [d_Gamma, d_gamma, ca.vec(laws.projected_ball_increment(W, dW, num.W_max))]
    k = 2 + n_w
    if cfg.estimates_slip:
        parts.append(laws.projected_ball_increment(adapt[k : k + 2], increment[k : k + 2], num.slip_max))
        k += 2
    return ca.vertcat(*parts, increment[k:])


def memory_size(cfg: ControllerConfig) -> int:
    """Length of the memory build_controller gives the step: the adaptive states, then 3 more."""
    return cfg.n_adapt + 3


def initial_memory(cfg: ControllerConfig) -> np.ndarray:
    """mem(0) of the sampled step for an absolute configuration: (15), (20), (23) at their initial
    values, chi_hat(0) = 0, tau_f(0) = 0, then the previous reference velocity and `started`."""
    adapt0 = np.concatenate([
        [cfg.Gamma_hat_0, cfg.gamma_hat_0], cfg.W0().ravel(order="F"),
        [0.0, 0.0] if cfg.estimates_slip else [],
        [0.0, 0.0] if cfg.filters_torque else [],  # tau_f(0) = 0: no torque before the first sample
    ])
    return np.concatenate([adapt0, [0.0, 0.0, 0.0]])


def build_controller(model: Model, cfg: ControllerConfig, knobs: tuple[str, ...] = ()) -> Controller:
    """Assemble Fig. 6 from the laws: kinematic loop, v_d', RBF, dynamic loop, adaptation.

    A configuration with normalized keys is first resolved on the model's robot (controller/robot.py).
    knobs: numbers of the configuration that the sampled step takes at run time (controller/knobs.py,
    one compiled loop for all their values); the step is then (meas, ref, mem, dt, knobs) and there
    is no C kernel (the exported C keeps its constants: build it without knobs)."""
    from wmr_codegen.controller import knobs as knob_table
    from wmr_codegen.controller.robot import for_robot

    if cfg.is_relative:
        cfg = for_robot(cfg, model)
    ratings = model.ratings
    limits = (("top_speed", float(ratings.top_speed or 0.0)), ("torque_limit", float(ratings.torque_limit or 0.0)),
              ("v_max", float(cfg.v_max)), *cfg.resolved_scales)
    n_adapt = cfg.n_adapt
    meas, ref = ca.SX.sym("meas", N_MEAS), ca.SX.sym("ref", N_REF)
    ref_acc, adapt = ca.SX.sym("ref_acc", 2), ca.SX.sym("adapt", n_adapt)
    tau, adapt_dot, diag = _law_expressions(model, cfg, meas, ref, ref_acc, adapt, None)
    law = ca.Function(
        "wmr_law", [meas, ref, ref_acc, adapt], [tau, adapt_dot, diag],
        ["meas", "ref", "ref_acc", "adapt"], ["tau", "adapt_dot", "diag"],
    )

    # The sampled step: difference the reference velocity, Euler-integrate (15), (20), (23)
    # (and chi_hat), project onto the bounds; the layers are sized to dt when sample_gain > 0.
    mem, dt = ca.SX.sym("mem", n_adapt + 3), ca.SX.sym("dt")
    knobs = knob_table.check_names(knobs)
    kn = ca.SX.sym("knobs", knob_table.n_values(knobs))
    num = knob_table.Numbers(cfg, knobs, kn) if knobs else None
    adapt_m, pdot_prev, started = mem[:n_adapt], mem[n_adapt : n_adapt + 2], mem[n_adapt + 2]
    pdot_D = ref[2:]
    ok = ca.logic_and(started > 0.5, dt > 0)
    acc = ca.if_else(ok, (pdot_D - pdot_prev) / dt, ca.SX.zeros(2))
    tau_k, adapt_dot_k, diag_k = _law_expressions(model, cfg, meas, ref, acc, adapt_m, dt, num)
    increment = projected_increment(cfg, adapt_m, dt * adapt_dot_k, num)
    mem_next = ca.vertcat(adapt_m + increment, pdot_D, 1)
    if cfg.filters_torque:
        # The filter's state after this sample's Euler step is what is sent: the command
        # responds within the sample, by w_tau dt of the change of (19).
        tau_k = mem_next[n_adapt - 2 : n_adapt]
    if knobs:
        step = ca.Function("wmr_step", [meas, ref, mem, dt, kn], [tau_k, mem_next, diag_k],
                           ["meas", "ref", "mem", "dt", "knobs"], ["tau", "mem_next", "diag"])
        mem0 = initial_memory(cfg)
        return Controller(cfg, law, step, mem0[:n_adapt], mem0, None, limits, knobs)
    step = ca.Function(
        "wmr_step", [meas, ref, mem, dt], [tau_k, mem_next, diag_k],
        ["meas", "ref", "mem", "dt"], ["tau", "mem_next", "diag"],
    )

    mem0 = initial_memory(cfg)
    adapt0 = mem0[:n_adapt]
    # The exported kernel: the step plus the (projected) Euler increment of (15), (20), (23)
    # and chi_hat on its own.
    # Kahan summation cannot live in the SX graph (SX simplifies (x + y) - x to y), so the
    # float C API adds adapt_inc itself; the double API takes mem_next as CasADi computes it.
    step_export = ca.Function(
        "wmr_step_export", [meas, ref, mem, dt], [tau_k, mem_next, diag_k, increment],
        ["meas", "ref", "mem", "dt"], ["tau", "mem_next", "diag", "adapt_inc"],
    )
    return Controller(cfg, law, step, adapt0, mem0, step_export, limits)


def desired_velocity_function(model: Model, cfg: ControllerConfig) -> ca.Function:
    """(pose, p_D, p_D', Gamma_hat) -> (v_d, e): the kinematic loop alone, (11)-(15), (36)."""
    pose, p_D, pdot_D, G = ca.SX.sym("pose", 3), ca.SX.sym("p_D", 2), ca.SX.sym("pdot_D", 2), ca.SX.sym("Gamma_hat")
    v_d, e, _, _ = _desired_velocity(model, cfg, pose, p_D, pdot_D, G)
    return ca.Function("kinematic_loop", [pose, p_D, pdot_D, G], [v_d, e], ["pose", "p_D", "pdot_D", "Gamma_hat"], ["v_d", "e"])
