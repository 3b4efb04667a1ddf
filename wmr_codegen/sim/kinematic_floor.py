"""The slip floor of the kinematic loop: the error left with perfect velocity tracking.

If the dynamic loop were perfect (v = v_d at every instant), the tracking error
would follow e' = h v_d + R p_D' + chi of (12) with v_d from (14)/(36) and
Gamma_hat from (15). Integrating that tells how much of the measured error
is the kinematic gains' fault, whatever the dynamic loop does.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from wmr_codegen.controller.config import ControllerConfig
from wmr_codegen.controller.core import desired_velocity_function
from wmr_codegen.model import Model
from wmr_codegen.sim.scenario import Scenario


def perfect_velocity_tracking(model: Model, cfg: ControllerConfig, scenario: Scenario, rate: float = 1000.0) -> dict:
    """Integrate pose and Gamma_hat with v = v_d (RK4, 1/rate); return e over time."""
    kin = desired_velocity_function(model, cfg)
    sym = ca.MX.sym if scenario.symbolic == "MX" else ca.SX.sym  # a path's bspline takes MX
    z, t = sym("z", 4), sym("t")  # [x_M, y_M, theta, Gamma_hat]
    dt = 1.0 / rate

    def f(zz, tt):
        ref = scenario.ref(tt)
        v_d, e = kin(zz[:3], ref[:2], ref[2:], zz[3])
        x = ca.vertcat(zz[:3], v_d)
        xdot = model.functions["xdot"](x, ca.DM.zeros(2), scenario.slip_values(tt), scenario.slip_values(tt, 1), ca.DM.zeros(2))
        return ca.vertcat(xdot[:3], cfg.H * ca.norm_2(e)), e

    k1, e = f(z, t)
    k2, _ = f(z + dt / 2 * k1, t + dt / 2)
    k3, _ = f(z + dt / 2 * k2, t + dt / 2)
    k4, _ = f(z + dt * k3, t + dt)
    F = ca.Function("F", [z, t], [z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), e])
    n = int(round(scenario.duration * rate))
    times = np.arange(n) * dt
    _, E = F.mapaccum(n)(np.r_[scenario.initial_pose, cfg.Gamma_hat_0], ca.DM(times).T)
    E = np.array(E)
    ss = times >= scenario.steady_state_from
    return {"t": times, "e": E, "steady_state_max_abs_e": np.abs(E[:, ss]).max(axis=1).tolist()}
