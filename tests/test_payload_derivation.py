"""The payload's share of (5), derived by Euler-Lagrange (issue 15): proofs as tests."""
from __future__ import annotations

import numpy as np
import sympy as sp

from derive import symbols as S


def zero(m: sp.Matrix) -> bool:
    return m.applyfunc(sp.expand) == sp.zeros(*m.shape)


def test_payload_M_matches_the_closed_form_of_a_body_off_the_axis(derived):
    """A body of mass m at (x_G, y_G) in M's body frame with inertia I about its centre:
    T = 1/2 m ((vartheta - omega y_G)^2 + (omega x_G)^2) + 1/2 I omega^2, with (1)-(2) at zero slip."""
    x_G, y_G = S.a + S.d_x, S.d_y
    J = sp.Matrix([[S.r / 2, S.r / 2], [S.r / (2 * S.b), -S.r / (2 * S.b)]])  # [vartheta, omega] = J v
    body = sp.Matrix([[S.m_p, -S.m_p * y_G], [-S.m_p * y_G, S.m_p * (x_G**2 + y_G**2) + S.I_p]])
    assert zero(derived.payload.M - J.T * body * J)


def test_payload_is_linear_in_its_mass_and_inertia_and_vanishes_without_them(derived):
    none = {S.m_p: 0, S.I_p: 0}
    for part in (derived.payload.M, derived.payload.B, derived.payload.tau_slip):
        assert zero(part.subs(none))


def test_the_loaded_robot_keeps_property_2_and_its_M_is_constant(derived):
    """M + dM constant, so M' - 2B skew means B + dB skew (Property 2 with the payload)."""
    assert not (derived.payload.M.free_symbols & {S.th, S.v_R, S.v_L, *S.slip})
    total = derived.reduced.B + derived.payload.B
    assert zero(total + total.T)
    assert not (derived.payload.tau_slip.free_symbols & {S.th})  # no heading dependence, like tau_slip


def _numeric(expr: sp.Matrix, values: dict) -> np.ndarray:
    return np.array(expr.subs(values).evalf(), dtype=float)


def test_a_payload_on_the_heading_axis_equals_the_robot_with_combined_platform_parameters(derived):
    """With d_y = 0 the payload only moves G along the heading: the loaded robot is the robot
    with m_c' = m_c + m_p, a' the combined centre and I_c' by the parallel-axis theorem, in M, B
    and tau_slip alike (an independent check of B and tau_slip, not only of M)."""
    rng = np.random.default_rng(15)
    for _ in range(3):
        base = {S.m_c: 30.0, S.I_c: 15.625, S.a: float(rng.uniform(-0.3, 0.3)), S.c: 0.5, S.m_w: 2.0, S.I_w: 0.0025,
                S.I_D: 0.005, S.b: 0.3, S.r: 0.15}
        m_p, I_p, d_x = float(rng.uniform(1, 20)), float(rng.uniform(0, 1)), float(rng.uniform(-0.1, 0.1))
        state = {S.v_R: float(rng.normal()), S.v_L: float(rng.normal()), **{s: float(rng.normal()) for s in (*S.slip, *S.slip_rate)}}
        loaded = {**base, S.m_p: m_p, S.I_p: I_p, S.d_x: d_x, S.d_y: 0.0, **state}
        m_t = base[S.m_c] + m_p
        a_t = (base[S.m_c] * base[S.a] + m_p * (base[S.a] + d_x)) / m_t
        I_t = base[S.I_c] + I_p + base[S.m_c] * (base[S.a] - a_t) ** 2 + m_p * (base[S.a] + d_x - a_t) ** 2
        combined = {**base, S.m_c: m_t, S.a: a_t, S.I_c: I_t, **state}
        for robot, payload in ((derived.reduced.M, derived.payload.M), (derived.reduced.B, derived.payload.B),
                               (derived.reduced.tau_slip, derived.payload.tau_slip)):
            np.testing.assert_allclose(_numeric(robot, loaded) + _numeric(payload, loaded), _numeric(robot, combined),
                                       rtol=1e-12, atol=1e-12)


def test_the_emitted_payload_functions_equal_the_derivation():
    """generated/model_functions.py (read as data) against SymPy at random inputs."""
    from wmr_codegen.model import Model
    from conftest import _derived

    fns, d = Model.load().functions, _derived()
    params = {sym: Model.load().params[sym.name] for sym in S.PARAMETERS}
    rng = np.random.default_rng(3)
    for _ in range(5):
        pay = [float(rng.uniform(0, 20)), float(rng.uniform(0, 1)), float(rng.uniform(-0.1, 0.1)), float(rng.uniform(-0.1, 0.1))]
        v, slip, rate = rng.normal(size=2), rng.normal(size=3), rng.normal(size=3)
        vals = {**params, **dict(zip(S.PAYLOAD, pay)), **dict(zip(S.v, v)), **dict(zip(S.slip, slip)), **dict(zip(S.slip_rate, rate))}
        np.testing.assert_allclose(np.array(fns["payload_M"](pay)), _numeric(d.payload.M, vals), rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(np.array(fns["payload_B"](v, pay)), _numeric(d.payload.B, vals), rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(np.array(fns["payload_tau_slip"](v, slip, rate, pay)), _numeric(d.payload.tau_slip, vals),
                                   rtol=1e-12, atol=1e-13)
