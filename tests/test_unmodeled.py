"""Unmodeled dynamics in the plant only (issue 15, item 1): friction, a payload, the motor.

The loop's unmodeled variant (loop.definition) against hand-written references, and with
every new input at 0 against today's loop, bit for bit.
"""
from __future__ import annotations

import functools

import casadi as ca
import numpy as np
import pytest

from wmr_codegen import unmodeled as um
from wmr_codegen.controller.config import load_config
from wmr_codegen.controller.core import build_controller
from wmr_codegen.model import Model
from wmr_codegen.sim.compiled import RunInputs, closed_loop, run_one
from wmr_codegen.sim.scenario import load_scenario

DT = 1e-3


@functools.lru_cache(maxsize=None)
def _setup(backend: str = "sx"):
    m = Model.load()
    ctl = build_controller(m, load_config(None))
    sc = load_scenario("example1").replace(tau_max=30.0)
    return m, ctl, sc, closed_loop(m, ctl, sc, backend=backend, unmodeled=True)


def _theta(loop, **unmodeled) -> np.ndarray:
    return loop.theta(RunInputs(tau_max=30.0, tau_dist=(0.3, -0.2), unmodeled=unmodeled))


def _reference_step(m: Model, sc, x, tau, t, u: dict, slip_scale: float = 1.0) -> np.ndarray:
    """One RK4 step of (M + dM) v' = tau - f(v) - (B + dB(v)) v - tau_slip - dtau_slip - tau_dist, by hand."""
    F = m.functions
    pay = [u.get("payload_mass", 0.0), u.get("payload_inertia", 0.0), u.get("payload_dx", 0.0), u.get("payload_dy", 0.0)]
    ts = ca.SX.sym("t")
    slip_f = ca.Function("s", [ts], [slip_scale * sc.slip_values(ts), slip_scale * sc.slip_values(ts, 1)])

    def f(xx, tt):
        s, sr = (np.array(a, dtype=float).ravel() for a in slip_f(tt))
        v = xx[3:5]
        fric = np.array([u.get(f"friction_coulomb_{w}", 0.0) * np.tanh(v[i] / um.FRICTION_EPS) + u.get(f"friction_viscous_{w}", 0.0) * v[i]
                         for i, w in enumerate("RL")])
        Mt = m.M() + np.array(F["payload_M"](pay))
        Bt = np.array(F["B"](v)) + np.array(F["payload_B"](v, pay))
        rest = (np.array(F["tau_slip"](v, s, sr)).ravel() + np.array(F["payload_tau_slip"](v, s, sr, pay)).ravel()
                + np.array([0.3, -0.2]))
        vdot = np.linalg.solve(Mt, tau - fric - Bt @ v - rest)
        pose = np.array(F["xdot"](xx, tau, s, sr, [0.0, 0.0])).ravel()[:3]
        return np.r_[pose, vdot]

    k1 = f(x, t)
    k2 = f(x + DT / 2 * k1, t + DT / 2)
    k3 = f(x + DT / 2 * k2, t + DT / 2)
    k4 = f(x + DT * k3, t + DT)
    return x + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


CASES = {
    "friction, unequal wheels": {"friction_coulomb_R": 1.0, "friction_coulomb_L": 0.3, "friction_viscous_R": 0.05, "friction_viscous_L": 0.01},
    "payload off both axes": {"payload_mass": 20.0, "payload_inertia": 0.4, "payload_dx": 0.1, "payload_dy": -0.08},
    "all of them": {"friction_coulomb_R": 0.5, "friction_viscous_L": 0.02, "payload_mass": 12.0, "payload_dy": 0.1, "motor_lag": 0.005},
}


@pytest.mark.parametrize("case", list(CASES))
def test_the_plant_step_equals_a_hand_written_rk4_of_the_loaded_robot_with_friction(case):
    m, _, sc, loop = _setup()
    defn = loop.definition
    u = CASES[case]
    th = _theta(loop, **u)
    rng = np.random.default_rng(7)
    for k in (0, 1234, 20000):
        x = np.r_[rng.normal(size=2), rng.uniform(-np.pi, np.pi), rng.uniform(-12, 12, size=2)]
        tau = rng.uniform(-20, 20, size=2)
        got = np.array(defn.plant(x, tau, k, th)).ravel()
        np.testing.assert_allclose(got, _reference_step(m, sc, x, tau, k * DT, u), rtol=1e-10, atol=1e-12)


def test_friction_brakes_each_wheel_by_its_own_coefficients():
    """No torque, no slip: a spinning wheel decelerates, the one with more friction faster."""
    _, _, _, loop = _setup()
    th = loop.theta(RunInputs(slip_scale=0.0, tau_max=30.0, tau_dist=(0.0, 0.0),
                              unmodeled={"friction_coulomb_R": 1.0, "friction_coulomb_L": 0.2}))
    th0 = loop.theta(RunInputs(slip_scale=0.0, tau_max=30.0, tau_dist=(0.0, 0.0), unmodeled={}))
    x = np.array([0.0, 0.0, 0.0, 5.0, 5.0])
    free = np.array(loop.definition.plant(x, [0.0, 0.0], 0, th0)).ravel()
    braked = np.array(loop.definition.plant(x, [0.0, 0.0], 0, th)).ravel()
    np.testing.assert_array_equal(free[3:], x[3:])  # equal speeds, no torque, no slip: nothing changes
    dv = braked[3:] - x[3:]
    assert dv[0] < 0 and dv[1] < 0  # both brake (M couples the wheels)
    assert dv[0] < dv[1]  # the right wheel, with five times the friction, more


def _actuator(loop, th, taus, x=np.zeros(5)):
    act, out = np.zeros(2), []
    for tau in taus:
        wheel, act = (np.array(a).ravel() for a in loop.definition.actuator(act, tau, x, th))
        out.append(wheel)
    return np.array(out)


def test_the_motor_lag_is_a_sampled_first_order_lag_and_zero_lag_passes_the_torque_through():
    _, _, _, loop = _setup()
    steps = [np.array([10.0, -4.0])] * 30
    lagged = _actuator(loop, _theta(loop, motor_lag=0.005), steps)
    n = np.arange(1, 31)[:, None]
    np.testing.assert_allclose(lagged, np.array([10.0, -4.0]) * (1 - np.exp(-n * DT / 0.005)), rtol=1e-12)
    np.testing.assert_array_equal(_actuator(loop, _theta(loop), steps), np.array(steps))


def test_the_torque_rate_limit_bounds_the_change_per_sample():
    _, _, _, loop = _setup()
    out = _actuator(loop, _theta(loop, motor_torque_rate=2000.0), [np.array([10.0, -10.0])] * 8)
    np.testing.assert_allclose(out[:5, 0], 2.0 * np.arange(1, 6))  # 2000 N m/s x 1 ms = 2 N m a sample
    np.testing.assert_allclose(out[5:, 0], 10.0)
    np.testing.assert_allclose(out[:, 1], -out[:, 0])


def test_the_torque_falls_to_zero_at_the_top_speed_and_braking_keeps_the_limit():
    _, _, _, loop = _setup()
    th = _theta(loop, motor_top_speed=20.0)
    for speed, hi in ((0.0, 30.0), (10.0, 15.0), (20.0, 0.0), (24.0, -6.0)):
        x = np.array([0.0, 0.0, 0.0, speed, -speed])
        wheel = _actuator(loop, th, [np.array([30.0, -30.0])], x)[0]
        np.testing.assert_allclose(wheel, [hi, -hi], atol=1e-12)  # forward drive is limited on both wheels
        brake = _actuator(loop, th, [np.array([-30.0, 30.0])], x)[0]
        np.testing.assert_allclose(brake, [-30.0, 30.0])  # against the motion: the full limit


@pytest.mark.parametrize("scenario", ["example1", "example2"])
def test_with_every_unmodeled_input_at_zero_the_loop_gives_todays_results_bit_for_bit(scenario):
    """The variant (motor state, friction, payload terms in the graph) at 0 against the plain loop:
    every sample of a 40 s run (scalar build), and the in-loop figures of the lanes."""
    m = Model.load()
    ctl = build_controller(m, load_config(None))
    sc = load_scenario(scenario).replace(tau_max=30.0)
    plain = run_one(m, ctl, sc, RunInputs(slip_scale=1.2))
    zero = run_one(m, ctl, sc, RunInputs(slip_scale=1.2, unmodeled=dict(um.NONE)))
    assert zero.loop.unmodeled and not plain.loop.unmodeled and zero.loop.layout.n_act == 2
    for name in ("x", "tau", "tau_applied", "diag", "gains"):
        np.testing.assert_array_equal(getattr(zero.result, name), getattr(plain.result, name), err_msg=name)
    runs = [RunInputs(slip_scale=s, tau_max=30.0, initial_pose=sc.initial_pose, tau_dist=(0.0, 0.0)) for s in (0.0, 0.7, 1.4)]
    import dataclasses

    assert plain.loop.run_metrics(runs, threads=1) == zero.loop.run_metrics(
        [dataclasses.replace(r, unmodeled={}) for r in runs], threads=1)


def test_a_loaded_robot_with_friction_and_a_slow_motor_still_runs_and_differs():
    m, ctl, sc, _ = _setup()
    heavy = run_one(m, ctl, sc, RunInputs(unmodeled={**CASES["all of them"], "motor_top_speed": 20.0}))
    plain = run_one(m, ctl, sc, RunInputs())
    assert heavy.result.status == "finished"
    assert not np.array_equal(heavy.result.x, plain.result.x)
    assert max(heavy.summary["steady_state_max_abs_e"]) < 0.05  # the smooth default copes with this one
