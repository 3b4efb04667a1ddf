"""The closed-loop sample, defined once: sensors -> controller -> actuator clip -> plant.

Every executor runs this definition (wmr_codegen.sim.loop.executors): the SX
virtual machine and the compiled lane library run `sample`, the composition
of the stages; the C controller in the loop (SIL) and the target over the PIL
link run the same stages one by one with their own controller in the
controller's place. A new stage is added here, once, and every executor and
the sweep get it.

Signals of one sample k (t_k = k dt):

  x       plant state [x_M, y_M, theta, phi_R', phi_L'] (the truth)
  noise   the sensor stage's standard normal draws at k (sensors.stage)
  sens    the sensor stage's state (none for the ideal suite)
  meas    what the controller sees: sensors(x, sens, noise, k, theta)
  ref     [x_D, y_D, x_D', y_D'] of the scenario at t_k: an input stream (Scenario.reference_stream),
          the same for every run of the scenario, as k is; the target is not compiled in, so a
          new path needs no recompilation (the slips are)
  mem     the controller's memory (adaptive states of (15), (20), (23), ...)
  tau     the commanded torque; applied = clip(tau, tau_max)
  theta   run-time inputs: [plant parameters (Table 1 keys), slip scale, tau_dist (2), tau_max,
          steady_state_from, the sensor stage's numbers (sensors.stage.theta_names)], and in the
          unmodeled variant the plant's unmodeled dynamics (wmr_codegen.unmodeled.KEYS) after them,
          and last, with a controller built with run-time knobs (controller/knobs.py), their values
  act     the unmodeled variant's actuator state: the motor's torque (2), empty otherwise

and the lane state s = [x, mem, sens, acc, act], with acc the in-loop figures of
summary.json (loop.accumulator). The unmodeled variant (wmr_codegen.unmodeled) puts the motor (lag, rate
limit, torque-speed curve) between the clip and the plant, and friction and a payload in
the plant; with every one of them at 0 it computes what the plain loop computes. The recorded y is
[x, tau, applied, e_true, diag[2:], mem[:n_w], meas, frame]: e_true is the tracking error
of the plant's true pose, not of the measurement; frame is the raw sensor frame the firmware
saw (raw suites only: estimator.firmware.FRAME), the run's sensor log.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from wmr_codegen import unmodeled as um
from wmr_codegen.controller.core import N_DIAG, Controller, desired_velocity_function
from wmr_codegen.sim.loop import accumulator
from wmr_codegen.model import Model
from wmr_codegen.sensors import stage as sensor_stage
from wmr_codegen.sensors.suite import SensorSuite
from wmr_codegen.sim.plant import parametric_functions, rk4_step
from wmr_codegen.sim.scenario import Scenario

NOISE_ROWS = sensor_stage.IDEAL_DRAWS  # the ideal suite's white noise on x_M, y_M, theta, phi_R', phi_L'
N_X = 5
N_REF = 4  # [x_D, y_D, x_D', y_D'] a sample: the reference stream's row
THETA_TAIL = ("slip_scale", "tau_dist_R", "tau_dist_L", "tau_max", "steady_state_from")


@dataclass(frozen=True)
class ThetaIndex:
    """Where each run-time input sits in theta: the plant's parameters, then THETA_TAIL in its order,
    then the sensor stage's numbers (and the unmodeled variant's, and the knobs). Made once with the
    definition, so that no stage reads theta by a bare offset."""

    n_par: int

    @property
    def params(self) -> slice:
        return slice(0, self.n_par)

    @property
    def slip_scale(self) -> int:
        return self.n_par + THETA_TAIL.index("slip_scale")

    @property
    def tau_dist(self) -> slice:
        return slice(self.n_par + THETA_TAIL.index("tau_dist_R"), self.n_par + THETA_TAIL.index("tau_dist_L") + 1)

    @property
    def tau_max(self) -> int:
        return self.n_par + THETA_TAIL.index("tau_max")

    @property
    def steady_state_from(self) -> int:
        return self.n_par + THETA_TAIL.index("steady_state_from")

    @property
    def n_plant(self) -> int:
        """The plant's inputs, theta[:n_plant]: its parameters, the slip scale and tau_dist."""
        return self.tau_dist.stop

    @property
    def sensors(self) -> slice:
        """From the sensor stage's numbers to the end (the stage reads its own, sensors.stage.theta_names)."""
        return slice(self.n_par + len(THETA_TAIL), None)
IDEAL = SensorSuite("ideal")
N_ACT = 2  # the unmodeled variant's actuator state: the motor's torque on each wheel


@dataclass(frozen=True)
class Layout:
    """Sizes and named slices of one loop's vectors (what an executor needs without the graph)."""

    n_x: int
    n_mem: int
    n_sens: int
    n_acc: int
    n_noise: int
    n_theta: int
    n_q: int
    n_y: int
    n_w: int
    param_keys: tuple[str, ...]
    n_act: int = 0  # the unmodeled variant's motor torque (2); the state ends with it
    knobs: tuple[str, ...] = ()  # the controller's run-time knobs; their values end theta
    n_knob: int = 0

    @property
    def n_s(self) -> int:
        return self.n_x + self.n_mem + self.n_sens + self.n_acc + self.n_act

    def to_dict(self) -> dict:
        d = {**self.__dict__, "param_keys": list(self.param_keys), "knobs": list(self.knobs)}
        if not self.knobs:  # a loop without knobs keeps the layout it always had
            del d["knobs"], d["n_knob"]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Layout":
        return cls(**{**d, "param_keys": tuple(d["param_keys"]), "knobs": tuple(d.get("knobs", ()))})


class LoopDefinition:
    """The stages of one (model, controller, scenario signals, rate) and their composition."""

    def __init__(self, model: Model, controller: Controller, scenario: Scenario, rate: float, substeps: int = 1,
                 sensors: SensorSuite = IDEAL, firmware: str = "hold", unmodeled: bool = False):
        self.model, self.controller, self.scenario, self.suite = model, controller, scenario, sensors
        self.unmodeled, self.n_act = bool(unmodeled), N_ACT if unmodeled else 0
        self.firmware = firmware
        self.rate, self.dt, self.substeps = float(rate), 1.0 / float(rate), substeps
        fns, self.param_keys = parametric_functions(model)
        n_par = len(self.param_keys)
        self.n_par = n_par
        ix = self.theta_index = ThetaIndex(n_par)
        self.n_w = 2 + 2 * controller.config.n_sigma
        dt, sc = self.dt, scenario
        self.n_theta = n_par + len(THETA_TAIL) + len(sensor_stage.theta_names(sensors))
        self.u0 = self.n_theta  # where the unmodeled inputs start in theta (the variant only)
        self.n_theta += len(um.KEYS) if unmodeled else 0
        from wmr_codegen.controller import knobs as knob_table

        self.k0, self.n_knob = self.n_theta, knob_table.n_values(controller.knobs)  # the knobs end theta
        self.n_theta += self.n_knob
        self.n_sens, self.n_draws = sensor_stage.n_state(sensors, self.rate, firmware), sensor_stage.n_draws(sensors)
        x, tau, k = ca.SX.sym("x", N_X), ca.SX.sym("tau", 2), ca.SX.sym("k")
        noise, th = ca.SX.sym("noise", self.n_draws), ca.SX.sym("theta", self.n_theta)
        sens = ca.SX.sym("sens", self.n_sens)
        t = k * dt  # equals numpy's arange(n) * dt bit for bit

        # -- the stages ----------------------------------------------------------------------
        # Sensors: the ideal suite's exact state plus white noise, or encoders, gyro and fixes
        # (sensors.stage); the gyro measures the plant's true yaw rate, its slip included.
        slip_k = th[ix.slip_scale] * sc.slip_values(t), th[ix.slip_scale] * sc.slip_values(t, 1)
        yaw_rate = fns["xdot"](th[ix.params], x, ca.SX.zeros(2), *slip_k, ca.SX.zeros(2))[2]
        ekf = None
        if firmware in ("ekf", "cv") and not sensors.ideal:
            from wmr_codegen.estimator.functions import load_functions

            ekf = load_functions(model.source).functions  # derived for this robot (generate)
        meas, sens_mid, frame = sensor_stage.stage(sensors, self.rate, x, sens, noise, k, th[ix.sensors], yaw_rate,
                                            firmware, ekf)
        self.sensors = ca.Function("sensors", [x, sens, noise, k, th], [meas, sens_mid], ["x", "sens", "noise", "k", "theta"],
                                   ["meas", "sens_mid"])
        # The same, with the raw frame the firmware saw (raw suites: estimator.firmware.FRAME), recorded in y.
        self.sensors_frame = ca.Function("sensors_frame", [x, sens, noise, k, th], [meas, sens_mid, frame],
                                         ["x", "sens", "noise", "k", "theta"], ["meas", "sens_mid", "frame"])
        self.yaw_rate = ca.Function("yaw_rate", [x, k, th], [yaw_rate])  # for the port's raw cut
        x_next_s = ca.SX.sym("x_next", N_X)
        self.advance = ca.Function("sensors_advance", [sens, x, x_next_s], [sensor_stage.advance(sensors, self.rate, sens, x, x_next_s)])
        self.clip = ca.Function("clip", [tau, th], [ca.if_else(th[ix.tau_max] > 0, ca.fmin(ca.fmax(tau, -th[ix.tau_max]), th[ix.tau_max]), tau)],
                                ["tau", "theta"], ["applied"])
        if self.unmodeled:
            self._unmodeled_plant(fns, x, tau, k, th, t)
        else:
            def xdot(xx, uu, tt, p):
                slip = p[ix.slip_scale] * sc.slip_values(tt), p[ix.slip_scale] * sc.slip_values(tt, 1)
                return fns["xdot"](p[ix.params], xx, uu, *slip, p[ix.tau_dist])

            rk4 = rk4_step(xdot, ix.n_plant, dt, substeps)
            self.plant = ca.Function("plant", [x, tau, k, th], [rk4(x, tau, t, th[: ix.n_plant])], ["x", "applied", "k", "theta"], ["x_next"])
        mem, ref = ca.SX.sym("mem", controller.n_mem), ca.SX.sym("ref", 4)
        _, e_true = desired_velocity_function(model, controller.config)(x[:3], ref[:2], ref[2:], mem[0])
        self.truth_error = ca.Function("truth_error", [x, ref, mem], [e_true], ["x", "ref", "mem"], ["e"])
        self._compose()

    def _unmodeled_plant(self, fns: dict, x: ca.SX, tau: ca.SX, k: ca.SX, th: ca.SX, t: ca.SX) -> None:
        """The variant's motor (`actuator`) and plant with friction and a payload (`plant`).

        The motor, per sample: m_k = m_{k-1} + d with d = (1 - exp(-dt/T))(applied - m_{k-1})
        (the first-order lag T sampled exactly), |d| <= R dt (the rate limit R), or m_k = applied
        when T = R = 0; then the wheel gets m_k limited to the torque-speed line of a
        voltage-limited drive, tau_max (1 - phi'/w_top) above and -tau_max (1 + phi'/w_top)
        below (w_top = motor_top_speed; none when it or tau_max is 0), held over the sample.
        The plant: (5) with the payload's share and friction,
        (M + dM) v' = tau - f(v) - (B + dB) v - tau_slip - dtau_slip - tau_dist, f_i = c_i tanh(v_i/eps) + b_i v_i,
        solved as v' = (I + M^-1 dM)^-1 (v'_0 - M^-1 (dB v + dtau_slip)) around v'_0, today's xdot at
        tau - f(v): with no payload and no friction that is v'_0 itself, bit for bit.
        """
        ix = self.theta_index
        sc, dt, n_u = self.scenario, self.dt, len(um.KEYS)
        for name in ("payload_M", "payload_B", "payload_tau_slip"):
            if name not in fns:
                from wmr_codegen.errors import InputError

                raise InputError(str(self.model.source), None, f"its model_functions.py has no {name} (written before the unmodeled variant); "
                                 "regenerate it with 'wmr-codegen generate' for the unmodeled dynamics")
        u, act = th[self.u0 : self.u0 + n_u], ca.SX.sym("act", N_ACT)
        lag, rate, top, tau_max = u[8], u[9], u[10], th[ix.tau_max]
        alpha = 1 - ca.exp(-dt / ca.if_else(lag > 0, lag, 1.0))
        step = ca.if_else(lag > 0, alpha, 1.0) * (tau - act)
        step = ca.if_else(rate > 0, ca.fmin(ca.fmax(step, -rate * dt), rate * dt), step)
        motor = ca.if_else(ca.logic_or(lag > 0, rate > 0), act + step, tau)
        w = x[3:5] / ca.if_else(top > 0, top, 1.0)
        curve = ca.fmin(ca.fmax(motor, -tau_max * (1 + w)), tau_max * (1 - w))
        wheel = ca.if_else(ca.logic_and(top > 0, tau_max > 0), curve, motor)
        self.actuator = ca.Function("actuator", [act, tau, x, th], [wheel, motor], ["act", "applied", "x", "theta"],
                                    ["wheel", "act_next"])

        def smooth_sign(z: ca.SX) -> ca.SX:
            """tanh(z) as 1 - 2/(1 + exp(2z)): exp has a vector form (libmvec), tanh has not; +-1 at +-inf."""
            return 1 - 2 / (1 + ca.exp(2 * z))

        def xdot(xx, uu, tt, p):
            par, uu_, slip = p[ix.params], p[ix.n_plant :], (p[ix.slip_scale] * sc.slip_values(tt), p[ix.slip_scale] * sc.slip_values(tt, 1))
            v = xx[3:5]
            fric = ca.vertcat(*(uu_[i] * smooth_sign(v[i] / um.FRICTION_EPS) + uu_[2 + i] * v[i] for i in range(2)))
            f0 = fns["xdot"](par, xx, uu - fric, *slip, p[ix.tau_dist])
            pay = uu_[4:8]
            M = fns["M"](par)
            Minv = ca.vertcat(ca.horzcat(M[1, 1], -M[0, 1]), ca.horzcat(-M[1, 0], M[0, 0])) / (M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0])
            dh = ca.mtimes(fns["payload_B"](par, v, pay), v) + fns["payload_tau_slip"](par, v, *slip, pay)
            A = ca.SX.eye(2) + ca.mtimes(Minv, fns["payload_M"](par, pay))
            rhs = f0[3:5] - ca.mtimes(Minv, dh)
            det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
            vdot = ca.vertcat(A[1, 1] * rhs[0] - A[0, 1] * rhs[1], A[0, 0] * rhs[1] - A[1, 0] * rhs[0]) / det
            return ca.vertcat(f0[:3], vdot)

        p = ca.vertcat(th[: ix.n_plant], u)
        rk4 = rk4_step(xdot, ix.n_plant + n_u, dt, self.substeps)
        self.plant = ca.Function("plant", [x, tau, k, th], [rk4(x, tau, t, p)], ["x", "wheel", "k", "theta"], ["x_next"])

    def _compose(self) -> None:
        """sample(s, k, ref, noise, theta, q) -> (s_next, y): the stages in order, and the figures."""
        ctl, ix = self.controller, self.theta_index
        n_mem, n_sens, n_acc = ctl.n_mem, self.n_sens, accumulator.N_ACC
        n_act = self.n_act
        s, k = ca.SX.sym("s", N_X + n_mem + n_sens + n_acc + n_act), ca.SX.sym("k")
        noise, th = ca.SX.sym("noise", self.n_draws), ca.SX.sym("theta", self.n_theta)
        x, mem = s[:N_X], s[N_X : N_X + n_mem]
        sens, acc = s[N_X + n_mem : N_X + n_mem + n_sens], s[N_X + n_mem + n_sens : N_X + n_mem + n_sens + n_acc]
        ref = ca.SX.sym("ref", N_REF)
        meas, sens_mid, frame = self.sensors_frame(x, sens, noise, k, th)
        knob_in = (th[self.k0 : self.k0 + self.n_knob],) if ctl.knobs else ()
        tau, mem_next, diag = ctl.step(meas, ref, mem, self.dt, *knob_in)
        applied = self.clip(tau, th)
        if n_act:  # the unmodeled variant: the motor between the clip and the plant
            wheel, act_next = self.actuator(s[N_X + n_mem + n_sens + n_acc :], applied, x, th)
            x_next = self.plant(x, wheel, k, th)
        else:
            x_next = self.plant(x, applied, k, th)
        diag = ca.vertcat(self.truth_error(x, ref, mem), diag[2:])
        y = ca.vertcat(x, tau, applied, diag, mem[: self.n_w], meas, frame)
        W = mem[2 : self.n_w]
        gains = ca.vertcat(mem[0], mem[1], ca.sqrt(ca.sumsqr(W)))
        d_meas = meas[:3] - x[:3]
        heading_err = d_meas[2] - 2 * np.pi * ca.floor((d_meas[2] + np.pi) / (2 * np.pi))  # wrapped to [-pi, pi)
        x_ok, meas_ok = accumulator.all_finite(x), accumulator.all_finite(meas)
        culprit = ca.if_else(x_ok, ca.if_else(meas_ok, 3, 2), 1)  # accumulator.NONFINITE: state, estimate, controller output
        acc_next = accumulator.update(acc, k * self.dt, accumulator.all_finite(y), tau, applied, diag[0:2], diag[4:6],
                                      diag[8], gains, th[ix.tau_max], th[ix.steady_state_from],
                                      ca.vertcat(d_meas[0] ** 2 + d_meas[1] ** 2, heading_err**2),
                                      ctl.config.v_max, culprit)
        s_next = ca.vertcat(x_next, mem_next, self.advance(sens_mid, x, x_next), acc_next, *([act_next] if n_act else []))
        # What depends on theta alone (the plant's parameter arithmetic) is computed once per
        # run, not once per sample; shared subexpressions once per sample.
        (s_next, y), q_syms, q_exprs = ca.extract_parametric([s_next, y], th)
        q = ca.vertcat(*q_syms)
        self.derived = ca.Function("wmr_cl_derived", [th], [ca.vertcat(*q_exprs)], ["theta"], ["q"])
        s_next, y = ca.cse([s_next, y])
        self.sample = ca.Function("wmr_cl_sample", [s, k, ref, noise, th, q], [s_next, y],
                                  ["s", "k", "ref", "noise", "theta", "q"], ["s_next", "y"])
        self.layout = Layout(N_X, n_mem, n_sens, n_acc, self.n_draws, th.numel(), q.numel(), y.numel(), self.n_w, tuple(self.param_keys),
                             n_act, tuple(ctl.knobs), self.n_knob)

    def controller_port(self, cut: str = "meas") -> tuple[ca.Function, ca.Function]:
        """The stages around the controller, for an executor that brings its own controller.

        before(x, sens, noise, k, theta) -> (meas, sens', frame), after(x, tau, mem, sens', k, ref,
        theta) -> (applied, e_true, x_next, sens_next): the sensors ahead of it, the clip, the
        true error, the plant and the sensors' own advance behind it (the SIL and PIL
        executors). The reference is the stream the executor reads, as `sample`'s; frame is the
        raw frame the firmware saw (empty for the ideal suite).

        cut "raw" (raw suites): the stages stop at the raw sensor frame (estimator.firmware.FRAME)
        and the executor brings the firmware too; before gives the frame in place of meas, and
        sens is the sensors' own state only (sensors.stage.n_sensor_state: the firmware's state
        lives with the executor's firmware).
        """
        lay = self.layout
        x, noise, k = ca.SX.sym("x", N_X), ca.SX.sym("noise", lay.n_noise), ca.SX.sym("k")
        th, tau, mem, ref = ca.SX.sym("theta", lay.n_theta), ca.SX.sym("tau", 2), ca.SX.sym("mem", lay.n_mem), ca.SX.sym("ref", 4)
        if cut == "raw":
            if self.suite.ideal:
                raise ValueError("the raw cut needs a raw sensor suite")
            sens = ca.SX.sym("sens", sensor_stage.n_sensor_state(self.suite, self.rate))
            stage_theta = th[self.theta_index.sensors]
            meas, sens_mid = sensor_stage.raw_frame(self.suite, self.rate, x, sens, noise, k, stage_theta, self.yaw_rate(x, k, th))
            frame = meas
        elif cut == "meas":
            sens = ca.SX.sym("sens", lay.n_sens)
            meas, sens_mid, frame = self.sensors_frame(x, sens, noise, k, th)
        else:
            raise ValueError(f"cut must be 'meas' or 'raw' (got {cut!r})")
        before = ca.Function("wmr_cl_before", [x, sens, noise, k, th], [meas, sens_mid, frame])
        applied = self.clip(tau, th)
        x_next = self.plant(x, applied, k, th)
        after = ca.Function("wmr_cl_after", [x, tau, mem, sens, k, ref, th],
                            [applied, self.truth_error(x, ref, mem), x_next,
                             sensor_stage.advance(self.suite, self.rate, sens, x, x_next) if cut == "raw" else self.advance(sens, x, x_next)])
        return before, after

    def initial_state(self, pose: tuple[float, float, float]) -> np.ndarray:
        """s at k = 0 for an initial pose: the scenario's wheel speeds, the controller's memory, fresh figures."""
        return initial_state(pose, self.scenario, self.controller.mem0, self.suite, self.rate, self.firmware, self.n_act)


def initial_state(pose, scenario: Scenario, mem0: np.ndarray, suite: SensorSuite = IDEAL, rate: float = 1000.0,
                  firmware: str = "hold", n_act: int = 0) -> np.ndarray:
    """The lane state at k = 0; the motor (unmodeled variant) starts at zero torque."""
    return np.r_[np.asarray(pose, float), scenario.initial_wheel_speeds, mem0,
                 sensor_stage.initial_state(suite, rate, pose, firmware), accumulator.ACC0, np.zeros(n_act)]


