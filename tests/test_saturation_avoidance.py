"""Saturation avoidance judged the way a motor would: full-rate metrics, both examples, float32 C.

The bounds are those of the saturation-avoidance issue, under a 30 N m limit in
the plant at 1 kHz: steady-state max|e| <= [0.025, 0.013] m, steady-state peak
|tau| <= 2 N m, no saturated steady-state sample, tau_variation <= 0.05 N m per
sample, gain drift <= 1 %, clipped in <= 20 % of samples with <= 5 sign changes
per second among them; and the stretch goal the smooth configuration reaches:
never clipped, commanded |tau| <= 30 N m throughout.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from wmr_codegen import Model
from wmr_codegen.controller import laws
from wmr_codegen.controller.config import data_path, default_config_path, load_config, paper_config_path
from wmr_codegen.controller.core import build_controller, desired_velocity_function, lambda_min_M
from wmr_codegen.errors import InputError
from wmr_codegen.sim.results import summarize
from wmr_codegen.sim.runner import simulate_sampled, simulate_sil
from wmr_codegen.sim.scenario import load_scenario
from wmr_codegen.sim.verdict import criteria_for

TAU_MAX = 30.0
PAPER_E = {"example1": [0.025, 0.013], "example2": [0.025, 0.013]}


@pytest.fixture(scope="module")
def model():
    return Model.load()


@pytest.fixture(scope="module")
def smooth(model):
    """The smooth default resolved on Table 1 (its _rel keys in the robot's units: DECISIONS 16)."""
    from wmr_codegen.controller.robot import for_robot

    return for_robot(load_config(data_path("controller_smooth.toml")), model)


def assert_motor_friendly(s: dict, example: str, stretch: bool = True) -> None:
    assert s["status"] == "ok", s["message"]
    e = s["steady_state_max_abs_e"]
    assert e[0] <= PAPER_E[example][0] and e[1] <= PAPER_E[example][1], e
    assert max(s["steady_state_peak_abs_tau"]) <= 2.0, s["steady_state_peak_abs_tau"]
    assert s["steady_state_saturated_fraction"] == 0.0
    assert max(s["tau_variation"]) <= 0.05, s["tau_variation"]
    assert abs(s["gain_drift"]) <= 0.01 and abs(s["kinematic_gain_drift"]) <= 0.01
    assert s["clipped_fraction"] <= 0.20
    assert max(s["clipped_sign_changes_per_s"]) <= 5.0
    if stretch:
        assert s["clipped_fraction"] == 0.0 and s["peak_tau_commanded"] <= TAU_MAX


def _run(model, cfg, example: str):
    sc = load_scenario(example).replace(tau_max=TAU_MAX)
    res = simulate_sampled(model, build_controller(model, cfg), sc)
    return res, summarize(res, sc, criteria_for(sc, cfg))


def test_the_smooth_configuration_is_the_default():
    assert default_config_path().name == "controller_smooth.toml"
    assert load_config() == load_config(data_path("controller_smooth.toml"))


def test_smooth_example_1_at_1_khz_meets_every_bound_and_never_clips(model, smooth):
    res, s = _run(model, smooth, "example1")
    assert_motor_friendly(s, "example1")
    assert s["zeta1_min"] > 0  # P never passes behind the axle in Example 1
    e = np.linalg.norm(res.diag[0:2], axis=0)
    assert e[0] > 3.0  # it did start 3.5 m away


@pytest.mark.slow
def test_smooth_example_2_meets_every_bound_and_never_clips(model, smooth):
    _, s = _run(model, smooth, "example2")
    assert_motor_friendly(s, "example2")


def _scaled_slip(sc, k: float):
    import dataclasses

    return sc.replace(slip=tuple(dataclasses.replace(g, offset=k * g.offset, cos=k * g.cos, sin=k * g.sin) for g in sc.slip))


def test_without_slip_the_smooth_configuration_settles_instead_of_cycling(model, smooth):
    """The slip estimate integrates only while the wheels track v_d; without that, no slip at all
    ended in a 1 Hz limit cycle at the torque authority (DECISIONS.md, S5)."""
    sc = _scaled_slip(load_scenario("example1").replace(tau_max=TAU_MAX), 0.0)
    res = simulate_sampled(model, build_controller(model, smooth), sc)
    assert_motor_friendly(summarize(res, sc, criteria_for(sc, smooth)), "example1")


@pytest.mark.slow
@pytest.mark.parametrize("example,k", [("example2", 0.0), ("example1", 0.5), ("example2", 0.5)])
def test_the_smooth_configuration_meets_every_bound_under_weaker_slip(model, smooth, example, k):
    sc = _scaled_slip(load_scenario(example).replace(tau_max=TAU_MAX), k)
    res = simulate_sampled(model, build_controller(model, smooth), sc)
    assert_motor_friendly(summarize(res, sc, criteria_for(sc, smooth)), example)


def test_todays_tuned_configuration_is_caught_chattering(model):
    """The configuration that met Example 1 by living at the limit: its bound holds, the motor's don't."""
    _, s = _run(model, load_config(data_path("controller_tuned.toml")), "example1")
    assert s["max_abs_tau"] <= TAU_MAX + 1e-9  # what a clip guarantees, for any controller
    assert min(s["tau_variation"]) > 20 * 0.05  # a +-30 N m square wave: about 60 N m per sample
    assert s["steady_state_saturated_fraction"] > 0.9
    assert min(s["clipped_sign_changes_per_s"]) > 100
    assert s["gain_drift"] > 0.001 and s["final_gamma_hat"] > 50  # gamma_hat integrates the chatter


@pytest.mark.slow
@pytest.mark.parametrize("example", ["example1", "example2"])
def test_float32_c_in_the_loop_meets_every_bound_within_1_mm_of_double(model, smooth, repo, example, tmp_path):
    from wmr_codegen.cexport import c_banner_lines, render_c
    from wmr_codegen.generate import tool_versions

    ctl = build_controller(model, smooth)
    for rel, data in render_c(ctl, c_banner_lines(tool_versions(), "test", smooth.law), "test").items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_bytes(data)
    sc = load_scenario(example).replace(tau_max=TAU_MAX)
    res = simulate_sil(model, ctl, sc, tmp_path / "c", "float")
    ref = simulate_sampled(model, ctl, sc)
    s = summarize(res, sc, criteria_for(sc, smooth))
    assert s["controller_impl"] == "c-float"
    assert_motor_friendly(s, example)
    assert np.abs(res.x[:2] - ref.x[:2]).max() <= 1e-3


def test_h_at_the_target_differs_from_h_at_zeta_by_a_rotation_that_leaves_v_unchanged(model):
    """h(zeta) v = h(zeta_d) v + omega J e with e^T J e = 0: (24) keeps its form with h(zeta_d)."""
    p = model.params
    rng = np.random.default_rng(3)
    J = np.array([[0.0, 1.0], [-1.0, 0.0]])
    zeta_d = np.array([p["c"], 0.0])
    for _ in range(50):
        zeta, v = rng.uniform(-3, 3, 2), rng.uniform(-20, 20, 2)
        e = zeta - zeta_d
        omega = p["r"] * (v[0] - v[1]) / (2 * p["b"])  # no-slip yaw rate of (2)
        np.testing.assert_allclose(model.h(zeta) @ v, model.h(zeta_d) @ v + omega * J @ e, atol=1e-12)
        assert abs(e @ J @ e) < 1e-15
    assert abs(model.det_h(zeta_d)) > 0.01  # h(zeta_d) is never singular


def test_zeta1_crossing_zero_is_harmless_with_h_at_the_target(model, smooth):
    """v_d is continuous and finite through zeta_1 = 0; with h at zeta it blows up there."""
    kin_target = desired_velocity_function(model, smooth)
    kin_measured = desired_velocity_function(model, smooth.replace(h_at="measured", singularity="none"))
    pose, pdot = [0.0, 0.0, 0.0], [0.0, 0.0]
    vd = {z1: np.array(kin_target(pose, [z1, 0.3], pdot, 1.0)[0]).ravel() for z1 in (-1e-6, 0.0, 1e-6)}
    assert all(np.all(np.isfinite(v)) for v in vd.values())
    assert np.abs(vd[1e-6] - vd[-1e-6]).max() < 1e-3
    raw = np.array(kin_measured(pose, [1e-6, 0.3], pdot, 1.0)[0]).ravel()
    raw_bounded = np.abs(raw).max()
    assert raw_bounded >= smooth.v_max - 1e-9  # the exact inverse asks for the wheel-speed bound


def test_the_capped_fractional_term_is_linear_inside_its_sampled_layer():
    s = ca.SX.sym("s", 2)
    K, alpha, cap = ca.DM([3.0, 3.0]), 1.0 / 3.0, 77.0
    f = ca.Function("f", [s], [laws.fractional_feedback(s, K, alpha, cap)])
    small = np.array([1e-6, -2e-5])
    np.testing.assert_allclose(np.array(f(small)).ravel(), cap * small, rtol=1e-12)
    large = np.array([2.0, -5.0])
    np.testing.assert_allclose(np.array(f(large)).ravel(), 3.0 * np.abs(large) ** alpha * np.sign(large), rtol=1e-12)


def test_sampled_fractional_term_chatters_in_a_period_2_cycle_unless_its_chord_gain_is_capped():
    """The mechanism of S1: s' = -(K/m) sgn^alpha(s) under a zero-order hold at dt."""
    K, alpha, m, dt = 3.0, 1.0 / 3.0, 0.385, 1e-3
    predicted = (K * dt / (2 * m)) ** (1 / (1 - alpha))  # amplitude of the period-2 cycle

    def iterate(cap):
        x, out = 0.3, []
        for _ in range(3000):
            g = np.sign(x) * min(K * abs(x) ** alpha, cap * abs(x))
            x -= dt / m * g
            out.append(x)
        return np.array(out)

    free = iterate(np.inf)
    tail = free[-200:]
    assert np.all(tail[1:] * tail[:-1] < 0)  # sign change every sample
    np.testing.assert_allclose(np.abs(tail), predicted, rtol=1e-6)
    capped = iterate(0.2 * m / dt)  # sample_gain = 0.2
    assert abs(capped[-1]) < 1e-12 and np.all(capped > 0)  # monotone, no sign change


def test_projection_keeps_every_adaptive_state_bounded_for_a_blocked_robot(model, smooth):
    """Wheels held still while the target runs away: the gains stop at their bounds, tau stays finite."""
    ctl = build_controller(model, smooth)
    meas, t = ca.DM.zeros(5), ca.SX.sym("t")
    mem = ca.SX.sym("mem", ctl.n_mem)
    ref = ca.vertcat(4 + 0.4 * t, -0.5 + 0.3 * t, 0.4, 0.3)
    tau, mem_next, _ = ctl.step(meas, ref, mem, 1e-3)
    F = ca.Function("F", [mem, t], [mem_next, ca.vertcat(tau, mem)]).mapaccum(20000)
    _, out = F(ctl.mem0, ca.DM(np.arange(20000) * 1e-3).T)
    out = np.array(out)
    assert np.all(np.isfinite(out))
    tau, mem = out[:2], out[2:]
    n_w = 2 * smooth.n_sigma
    assert mem[0].max() <= smooth.Gamma_hat_max + 1e-12
    assert mem[1].max() <= smooth.gamma_hat_max + 1e-12 and mem[1, -1] == pytest.approx(smooth.gamma_hat_max)
    assert np.linalg.norm(mem[2 : 2 + n_w], axis=0).max() <= smooth.W_max + 1e-9
    assert np.linalg.norm(mem[2 + n_w : 4 + n_w], axis=0).max() <= smooth.slip_max + 1e-9
    # the torque budget: |tau_i| <= K |s|^alpha + gamma_hat_max + W_max |sigma|, with |s| <= v_max here
    budget = smooth.K[0] * (np.sqrt(2) * smooth.v_max) ** smooth.alpha + smooth.gamma_hat_max + smooth.W_max * np.sqrt(smooth.n_sigma)
    assert np.abs(tau).max() <= budget


def test_the_dead_zone_stops_all_adaptation_inside_the_boundary_layers(model, smooth):
    ctl = build_controller(model, smooth)
    p = model.params
    # target exactly at zeta_d, wheels at v_d: e = 0, s = 0
    ref = np.array([p["c"], 0.0, 0.0, 0.0])
    adapt = ctl.adapt0.copy()
    _, _, diag = ctl.law([0, 0, 0, 0, 0], ref, [0, 0], adapt)
    v_d = np.array(diag).ravel()[4:6]
    _, rates, _ = ctl.law([0, 0, 0, *v_d], ref, [0, 0], adapt)
    assert np.all(np.array(rates).ravel()[: 2 + 2 * smooth.n_sigma] == 0.0)
    # and without the dead zone, (15) and (20) still integrate the norm floor and the robust gains move
    plain = build_controller(model, smooth.replace(dead_zone=False))
    _, rates_plain, _ = plain.law([0, 0, 0, *v_d], ref, [0, 0], adapt)
    assert np.array(rates_plain).ravel()[0] > 0


def test_the_sample_gain_bound_is_the_nominal_lambda_min_of_M(model):
    assert lambda_min_M(model) == pytest.approx(np.linalg.eigvalsh(model.M()).min())
    assert lambda_min_M(model) == pytest.approx(0.385, rel=1e-3)


@pytest.mark.parametrize(
    "section,key,value,reason",
    [
        ("kinematic", "h_at", '"somewhere"', "must be one of"),
        ("dynamic", "sample_gain", "1.0", "0 <= sample_gain < 1"),
        ("adaptation", "dead_zone", "1", "true or false"),
        ("adaptation", "gamma_hat_max_rel", "0.03", "not be below the initial value"),
        ("adaptation", "W_max_rel", "0.02", "not be below |W_hat(0)|_F"),
        ("adaptation", "unknown", "1.0", "unknown key"),
    ],
)
def test_the_new_options_reject_bad_values_naming_the_key(tmp_path, section, key, value, reason):
    text = data_path("controller_smooth.toml").read_text()
    lines = [ln for ln in text.splitlines() if not ln.startswith(f"{key} =")]
    out = []
    for ln in lines:
        out.append(ln)
        if ln.startswith(f"[{section}]"):
            out.append(f"{key} = {value}")
    bad = tmp_path / "c.toml"
    bad.write_text("\n".join(out) + "\n")
    with pytest.raises(InputError) as err:
        load_config(bad)
    assert f"{section}.{key}" in str(err.value) and reason in str(err.value) and "c.toml" in str(err.value)


def test_the_paper_configuration_keeps_the_printed_laws():
    cfg = load_config(paper_config_path())
    assert (cfg.h_at, cfg.sample_gain, cfg.dead_zone, cfg.slip_gain) == ("measured", 0.0, False, 0.0)
    assert (cfg.Gamma_hat_max, cfg.gamma_hat_max, cfg.W_max) == (0.0, 0.0, 0.0)
