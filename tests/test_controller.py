"""The controller laws of Section 3: each equation checked against what it must satisfy."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from wmr_codegen import Model
from wmr_codegen.controller import laws
from wmr_codegen.controller.config import ControllerConfig, as_printed_config_path, load_config, paper_config_path
from wmr_codegen.controller.core import build_controller
from wmr_codegen.errors import InputError
from wmr_codegen.sim.runner import simulate_sampled
from wmr_codegen.sim.scenario import load_scenario


@pytest.fixture(scope="module")
def model():
    return Model.load()


def ev(expr_fn, *args):
    syms = [ca.SX.sym(f"a{i}", np.size(a)) for i, a in enumerate(args)]
    f = ca.Function("f", syms, [expr_fn(*syms)])
    return np.array(f(*[np.atleast_1d(np.asarray(a, float)) for a in args]), dtype=float)


def test_gaussian_6_has_its_minus_sign():
    cfg = ControllerConfig()
    centres = ca.DM(cfg.centres())
    scale = ca.DM(cfg.input_scale)
    at_centre = ev(lambda x: laws.rbf_activations(x, centres, cfg.width, scale), cfg.centres()[3] * np.array(cfg.input_scale))
    assert at_centre[0] == 1.0 and at_centre[4] == pytest.approx(1.0)  # bias, then neuron 3
    far = ev(lambda x: laws.rbf_activations(x, centres, cfg.width, scale), np.full(6, 1e3))
    assert np.all(far[1:] < 1e-12) and np.all(at_centre[1:] <= 1.0)


def test_kinematic_law_gives_error_dynamics_16_without_slip(model):
    """With v = v_d and no slip, (12) and (14) give e' = -Lambda e - Gamma_hat e/|e| (16)."""
    cfg = load_config(as_printed_config_path()).replace(psi=0.0)
    ctl = build_controller(model, cfg)
    rng = np.random.default_rng(5)
    for _ in range(50):
        pose = rng.uniform(-2, 2, 3)
        zeta = np.array([rng.uniform(0.3, 3.0), rng.uniform(-2, 2)])
        R = np.array([[np.cos(pose[2]), np.sin(pose[2])], [-np.sin(pose[2]), np.cos(pose[2])]])
        ref = np.r_[pose[:2] + R.T @ zeta, rng.uniform(-1, 1, 2)]
        Gamma = rng.uniform(0, 2)
        adapt = ctl.adapt0.copy()
        adapt[0] = Gamma
        diag = np.array(ctl.law(np.r_[pose, 0, 0], ref, [0, 0], adapt)[2]).ravel()
        e, v_d = diag[0:2], diag[4:6]
        zeta_dot = model.h(zeta) @ v_d + R @ ref[2:] + model.chi(zeta, [0, 0, 0])
        want = -np.array(cfg.Lambda) * e - Gamma * e / np.linalg.norm(e)
        np.testing.assert_allclose(zeta_dot, want, rtol=1e-9, atol=1e-9)


def test_world_frame_law_makes_P_converge_exponentially_without_slip(model):
    cfg = load_config(paper_config_path()).replace(law="world")
    ctl = build_controller(model, cfg)
    c, r, b = (model.params[k] for k in ("c", "r", "b"))
    rng = np.random.default_rng(6)
    for _ in range(20):
        pose, ref = rng.uniform(-2, 2, 3), rng.uniform(-2, 2, 4)
        v_d = np.array(ctl.law(np.r_[pose, 0, 0], ref, [0, 0], ctl.adapt0)[2]).ravel()[4:6]
        speed, omega = r * (v_d[0] + v_d[1]) / 2, r * (v_d[0] - v_d[1]) / (2 * b)
        th = pose[2]
        p_P = pose[:2] + c * np.array([np.cos(th), np.sin(th)])
        pP_dot = np.array([speed * np.cos(th) - c * omega * np.sin(th), speed * np.sin(th) + c * omega * np.cos(th)])
        np.testing.assert_allclose(pP_dot - ref[2:], -np.array(cfg.Lambda) * (p_P - ref[:2]), atol=1e-9)


def test_vd_dot_equals_the_derivative_of_vd_along_a_no_slip_motion(model):
    """v_d' by AD equals a central difference of v_d along the known kinematics."""
    ctl = build_controller(model, load_config(paper_config_path()))
    sc = load_scenario("example2")
    meas = np.array([0.3, -0.2, 0.4, 2.0, 3.0])
    adapt = ctl.adapt0.copy()
    xdot_known = model.xdot(meas, [0, 0], [0, 0, 0], [0, 0, 0])
    t, h = 3.0, 1e-6
    ref_f = ca.Function("r", [tt := ca.SX.sym("t")], [sc.ref(tt), sc.ref_acc(tt)])

    def vd_at(dt):
        ref, acc = (np.array(o).ravel() for o in ref_f(t + dt))
        m = meas + dt * np.r_[xdot_known[:3], 0, 0]
        a = adapt.copy()
        a[0] += dt * np.array(ctl.law(meas, ref_f(t)[0], ref_f(t)[1], adapt)[1]).ravel()[0]
        return np.array(ctl.law(m, ref, acc, a)[2]).ravel()

    central = (vd_at(h)[4:6] - vd_at(-h)[4:6]) / (2 * h)
    np.testing.assert_allclose(vd_at(0.0)[6:8], central, rtol=1e-5, atol=1e-5)


def test_linear_variant_replaces_sgn_alpha_by_s(model):
    base = load_config(paper_config_path())
    prop, lin = build_controller(model, base), build_controller(model, base.replace(law="linear"))
    meas, ref = np.array([0, 0, 0.1, 3.0, 1.0]), np.array([2.0, 0.5, 0.4, 0.3])
    tp, _, dp = (np.array(o).ravel() for o in prop.law(meas, ref, [0, 0], prop.adapt0))
    tl, _, _ = (np.array(o).ravel() for o in lin.law(meas, ref, [0, 0], lin.adapt0))
    s = dp[2:4]
    K = np.array(base.K)
    np.testing.assert_allclose(tl - tp, -K * s + K * np.abs(s) ** base.alpha * np.sign(s), rtol=1e-12)


def test_sampled_step_is_explicit_euler_of_the_continuous_law(model):
    ctl = build_controller(model, load_config(paper_config_path()))
    meas, ref, dt = np.array([0.1, 0.2, 0.3, 1.0, 2.0]), np.array([3.0, 1.0, 0.4, 0.3]), 1e-3
    mem = ctl.mem0.copy()
    mem[-3:] = [0.39, 0.31, 1.0]
    tau, mem_next, _ = (np.array(o).ravel() for o in ctl.step(meas, ref, mem, dt))
    acc = (ref[2:] - mem[-3:-1]) / dt
    tau_c, rates, _ = (np.array(o).ravel() for o in ctl.law(meas, ref, acc, mem[: ctl.n_adapt]))
    np.testing.assert_allclose(tau, tau_c, rtol=1e-14)
    np.testing.assert_allclose(mem_next[: ctl.n_adapt], mem[: ctl.n_adapt] + dt * rates, rtol=1e-14)
    np.testing.assert_array_equal(mem_next[-3:], [ref[2], ref[3], 1.0])


def test_weight_law_sign_from_the_proof_keeps_weights_bounded_and_the_printed_sign_does_not(model):
    """Closed loop, 10 s of Example 1: the proof's + sign against the printed - sign of (23)."""
    sc = load_scenario("example1").replace(duration=10.0)
    runs = {}
    for sign in (1, -1):
        ctl = build_controller(model, load_config(paper_config_path()).replace(weight_law_sign=sign, v_max=20.0))
        runs[sign] = simulate_sampled(model, ctl, sc)
    good, bad = runs[1], runs[-1]
    late = good.t >= 5.0
    assert good.status == "finished" and np.all(np.isfinite(good.gains))
    assert good.gains[2].max() < 50.0  # |W_hat|_F stays bounded
    assert np.abs(good.diag[0:2, late]).max() < 0.1  # and the tracking converges
    assert bad.gains[2, -1] > 10 * good.gains[2, -1]  # the printed sign lets W_hat run away
    assert np.sqrt(np.mean(bad.diag[2:4, late] ** 2)) > 10 * np.sqrt(np.mean(good.diag[2:4, late] ** 2))


def test_config_rejects_unknown_options(tmp_path):
    with pytest.raises(TypeError, match="unknown controller option"):
        load_config(paper_config_path()).replace(gain=3)
    f = tmp_path / "c.toml"
    f.write_text("[dynamic]\nK = [3.0, 3.0]\nkapa = 0.1\n")
    with pytest.raises(InputError, match=r"key 'dynamic.kapa': unknown key"):
        load_config(f)
    f.write_text("[dynamic]\nalpha = 1.5\n")
    with pytest.raises(InputError, match=r"dynamic.alpha"):
        load_config(f)


def test_defaults_are_the_papers_section_4_values():
    cfg = load_config(paper_config_path())
    assert cfg.K == (3.0, 3.0) and cfg.Lambda == (5.0, 5.0) and cfg.alpha == pytest.approx(1 / 3)
    assert (cfg.H, cfg.P, cfg.Gamma_hat_0, cfg.gamma_hat_0, cfg.psi, cfg.kappa, cfg.Q) == (0.1, 1.0, 0.5, 2.0, 0.05, 0.05, 2.0)
    assert cfg.hidden == 20 and cfg.n_sigma == 21
    W0 = cfg.W0()
    assert W0.shape == (21, 2) and W0.min() >= 0 and W0.max() < 1
    assert load_config(as_printed_config_path()).singularity == "none"
