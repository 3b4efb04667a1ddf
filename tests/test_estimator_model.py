"""The EKFs' models (derive/estimator.py) as emitted: equal to the derivation, Jacobians equal to
finite differences, and the slip-aware prediction equal to the slip kinematics (1)-(3)."""
from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from derive import estimator as E
from derive import symbols as S
from derive.kinematics import solve_slip_kinematics
from wmr_codegen import Model
from wmr_codegen.estimator import load_functions
from wmr_codegen.estimator.filter import mirror_upper, wrap

RNG = np.random.default_rng(11)


@pytest.fixture(scope="module")
def fns():
    return load_functions()


@pytest.fixture(scope="module")
def slip_ekf():
    return E.slip_ekf(solve_slip_kinematics())


def _state(rng):
    return np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-4, 4), rng.normal(0, 0.01), rng.normal(0, 1), rng.normal(0, 1),
                     rng.normal(0, 1)])


def _inputs(rng, dt):
    return np.array([*(rng.uniform(-20, 20, 2) * dt), rng.uniform(-3, 3)])


def _spd(rng, n):
    A = rng.normal(size=(n, n)) * np.logspace(-3, 0, n)
    return A @ A.T + 1e-6 * np.eye(n)


def test_translation_ignores_the_differential_slip_and_the_gyro_offset_is_bias_plus_slip_term(slip_ekf):
    """The docstring's claim about b, in symbols: f has no delta, and gyro - encoder yaw = b + delta/b."""
    delta = sp.Symbol("delta_slip", real=True)
    assert not slip_ekf.f.has(delta)
    assert sp.simplify(slip_ekf.notes["gyro minus encoder yaw rate"] - (E.b_omega + delta / S.b)) == 0
    # and the yaw rate of (2) with the increments as r phi' dt
    want = (S.r * (E.dphi_R - E.dphi_L) / E.dt + 2 * delta) / (2 * S.b)
    assert sp.simplify(slip_ekf.notes["yaw rate of (2)"] - want) == 0


def test_emitted_model_equals_the_derivation(fns, slip_ekf):
    p = fns.params
    num = {S.r: p["r"], S.b: p["b"]}
    args = [*slip_ekf.state, *slip_ekf.inputs, *slip_ekf.q_params, E.dt]
    lam = {k: sp.lambdify(args, getattr(slip_ekf, k).subs(num), "numpy") for k in ("f", "F", "G", "Q")}
    for _ in range(50):
        dt = RNG.uniform(1e-4, 5e-2)
        xi, u, q = _state(RNG), _inputs(RNG, dt), RNG.uniform(1e-4, 1, 6)
        got = fns["ekf_model"](xi, u, q, dt)
        for name, out in zip(("f", "F", "G", "Q"), got):
            want = np.array(lam[name](*xi, *u, *q, dt), dtype=float).reshape(np.asarray(out).shape)
            np.testing.assert_allclose(np.asarray(out), want, rtol=1e-13, atol=1e-15)


def _central(fun, x, h):
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h[i]
        cols.append((fun(x + e) - fun(x - e)) / (2 * h[i]))
    return np.column_stack(cols)


def test_jacobians_equal_central_finite_differences(fns):
    for _ in range(20):
        dt = RNG.uniform(1e-3, 2e-2)
        xi, u, q = _state(RNG), _inputs(RNG, dt), RNG.uniform(1e-4, 1, 6)
        _, F, G, _ = fns["ekf_model"](xi, u, q, dt)  # h = 1e-4 below: truncation and rounding < 1e-10
        f_xi = lambda x: np.asarray(fns["ekf_model"](x, u, q, dt)[0]).ravel()  # noqa: E731
        f_u = lambda v: np.asarray(fns["ekf_model"](xi, v, q, dt)[0]).ravel()  # noqa: E731
        np.testing.assert_allclose(np.asarray(F), _central(f_xi, xi, np.full(7, 1e-4)), rtol=1e-6, atol=1e-10)
        np.testing.assert_allclose(np.asarray(G), _central(f_u, u, np.full(3, 1e-4)), rtol=1e-6, atol=1e-10)
        cv_xi = np.array([*xi[:3], RNG.normal(), RNG.normal()])
        _, Fc, _ = fns["cv_model"](cv_xi, q[:5], dt)
        g = lambda x: np.asarray(fns["cv_model"](x, q[:5], dt)[0]).ravel()  # noqa: E731
        np.testing.assert_allclose(np.asarray(Fc), _central(g, cv_xi, np.full(5, 1e-4)), rtol=1e-6, atol=1e-10)


def test_process_noise_is_the_input_noise_through_G_plus_the_random_walks(fns):
    dt = 1e-3
    xi, u, q = _state(RNG), _inputs(RNG, dt), np.array([4.4e-4, 2.4e-4, 1e-4, 0.1, 0.2, 0.5])
    _, F, G, Q = (np.asarray(a) for a in fns["ekf_model"](xi, u, q, dt))
    Qu = np.diag([q[0] ** 2, q[0] ** 2, q[1] ** 2 / dt])
    want = G @ Qu @ G.T + np.diag([0, 0, 0, q[2] ** 2 * dt, q[3] ** 2 * dt, q[4] ** 2 * dt, 0])
    # The integrated random walk of (s, a): white noise of density q_a on a', exactly discretised.
    want[4, 4] += q[5] ** 2 * dt**3 / 3
    want[4, 6] = want[6, 4] = q[5] ** 2 * dt**2 / 2
    want[6, 6] = q[5] ** 2 * dt
    np.testing.assert_allclose(Q, want, rtol=1e-12, atol=1e-25)
    P = _spd(RNG, 7)
    xn, Pn = (np.asarray(a) for a in fns["ekf_predict"](xi, P, u, q, dt))
    np.testing.assert_allclose(xn.ravel(), np.asarray(fns["ekf_model"](xi, u, q, dt)[0]).ravel(), rtol=0, atol=0)
    np.testing.assert_allclose(Pn, mirror_upper(F @ P @ F.T + Q), rtol=1e-12, atol=1e-18)
    assert np.array_equal(Pn, Pn.T)


def test_zero_slip_prediction_with_exact_increments_equals_the_no_slip_kinematics_to_rounding(fns):
    """One step: dt times the plant's pose rates of (1)-(3) (Model.xdot) at the midpoint heading."""
    model = Model.load()
    worst = 0.0
    for _ in range(200):
        dt = RNG.uniform(1e-4, 1e-2)
        v = RNG.uniform(-15, 15, 2)
        omega = float(model.xdot([0, 0, 0, *v], [0, 0], [0, 0, 0], [0, 0, 0])[2])  # (2), the exact gyro
        pose = np.array([RNG.uniform(-20, 20), RNG.uniform(-20, 20), RNG.uniform(-4, 4)])
        xi = np.array([*pose, 0.0, 0.0, 0.0, 0.0])
        got = np.asarray(fns["ekf_model"](xi, [*(v * dt), omega], np.ones(6), dt)[0]).ravel()
        mid = model.xdot([*pose[:2], pose[2] + omega * dt / 2, *v], [0, 0], [0, 0, 0], [0, 0, 0])
        want = np.array([pose[0] + dt * mid[0], pose[1] + dt * mid[1], pose[2] + dt * omega])
        err = np.abs(got[:3] - want) / np.maximum(np.abs(want), 1.0)
        worst = max(worst, float(err.max()))
        np.testing.assert_array_equal(got[3:], 0.0)
    assert worst <= 4 * np.finfo(float).eps, worst


def test_zero_slip_prediction_converges_to_the_exact_arc_at_second_order(fns):
    """Constant wheel speeds give a circle; the midpoint chord errs by v dt (omega dt)^2 / 24 a step."""
    model = Model.load()
    v = np.array([8.0, 4.0])
    rates = model.xdot([0, 0, 0, *v], [0, 0], [0, 0, 0], [0, 0, 0])
    speed, omega = math.hypot(rates[0], rates[1]), rates[2]
    errors = []
    for dt in (2e-3, 1e-3):
        n = round(1.0 / dt)
        xi = np.zeros(7)
        f = fns["ekf_model"]
        for _ in range(n):
            xi = np.asarray(f(xi, [*(v * dt), omega], np.ones(6), dt)[0]).ravel()
        exact = np.array([speed / omega * math.sin(omega), speed / omega * (1 - math.cos(omega))])
        errors.append(float(np.hypot(*(xi[:2] - exact))))
    assert errors[1] < 1e-7, errors  # 1 s at 1 kHz: tens of nanometres
    assert 3.5 < errors[0] / errors[1] < 4.5, errors


def test_updates_are_the_kalman_formulas_with_joseph_form_and_wrapped_heading(fns):
    for name, n in (("ekf", 7), ("cv", 5)):
        for m in (2, 3):
            xi, P = RNG.normal(size=n), _spd(RNG, n)
            R = _spd(RNG, m) * 1e-2
            z = xi[:m] + RNG.normal(size=m) * 0.1
            if m == 3:
                z[2] += 2 * math.pi * RNG.choice([-3, 1, 2])  # a fix in another turn of the circle
            out = [np.asarray(a) for a in fns[f"{name}_update_{'pos' if m == 2 else 'pose'}"](xi, P, z, R)]
            H = np.eye(m, n)
            nu = z - xi[:m]
            if m == 3:
                nu[2] = wrap(nu[2])
            S_ = H @ P @ H.T + R
            K = P @ H.T @ np.linalg.inv(S_)
            A = np.eye(n) - K @ H
            np.testing.assert_allclose(out[2].ravel(), nu, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(out[3], S_, rtol=1e-12)
            np.testing.assert_allclose(out[0].ravel(), xi + K @ nu, rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(out[1], A @ P @ A.T + K @ R @ K.T, rtol=1e-9, atol=1e-14)
            assert np.array_equal(out[1], out[1].T)


@pytest.mark.parametrize("d, want", [(math.pi, math.pi), (-math.pi, math.pi), (3 * math.pi, math.pi), (0.1 - 4 * math.pi, 0.1), (-0.1, -0.1)])
def test_heading_innovation_is_wrapped_to_minus_pi_exclusive_pi_inclusive(fns, d, want):
    xi, P = np.zeros(7), np.eye(7)
    nu = np.asarray(fns["ekf_update_pose"](xi, P, [0.0, 0.0, d], np.eye(3))[2]).ravel()
    assert nu[2] == pytest.approx(want, abs=1e-12)
    assert -math.pi < nu[2] <= math.pi


def test_twist_of_the_generic_filter_is_1_without_slip_and_its_noise_follows(fns):
    model = Model.load()
    dt, v, wg = 1e-3, np.array([7.0, 3.0]), 0.4
    z, R = (np.asarray(a) for a in fns["cv_twist"]([*(v * dt), wg], [4.4e-4, 2.4e-4], dt))
    rates = model.xdot([0, 0, 0, *v], [0, 0], [0, 0, 0], [0, 0, 0])
    assert z.ravel() == pytest.approx([math.hypot(rates[0], rates[1]), wg], rel=1e-14)
    r = fns.params["r"]
    np.testing.assert_allclose(R, np.diag([2 * (r / (2 * dt)) ** 2 * 4.4e-4**2, 2.4e-4**2 / dt]), rtol=1e-12)
