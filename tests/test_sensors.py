"""Sensor suites and the loop's sensor stage: the files, and what each sensor delivers."""
from __future__ import annotations

import math

import numpy as np
import pytest

from wmr_codegen import Model
from wmr_codegen.controller.config import load_config
from wmr_codegen.controller.core import build_controller
from wmr_codegen.errors import InputError
from wmr_codegen.sim.loop.definition import LoopDefinition
from wmr_codegen.sensors import stage
from wmr_codegen.sensors.suite import SensorSuite, load_suite
from wmr_codegen.sim.scenario import load_scenario

RATE = 1000.0


@pytest.fixture(scope="module")
def model():
    return Model.load()


@pytest.fixture(scope="module")
def controller(model):
    return build_controller(model, load_config())


def test_packaged_suites_say_what_the_issue_asks_for():
    lab, field, ideal = load_suite("lab"), load_suite("field"), load_suite("ideal")
    assert ideal.ideal and not lab.ideal and not field.ideal
    assert (lab.fix_rate, lab.fix_position_sigma, lab.fix_heading_sigma, lab.fix_latency, lab.counts_per_rev) == (200.0, 2e-4, 2e-3, 0.007, 4096)
    assert (field.fix_rate, field.fix_position_sigma, field.fix_heading_sigma, field.fix_latency, field.counts_per_rev) == (20.0, 0.01, 0.0, 0.05, 1024)
    for s in (lab, field):  # 0.014 deg/s/sqrt(Hz) and a 0.5 deg/s bias
        assert s.gyro_noise_density == pytest.approx(math.radians(0.014), rel=1e-3)
        assert s.gyro_bias == pytest.approx(math.radians(0.5), rel=1e-3)


def _raw_toml(cpr="64", gyro="noise_density = 0.0", fixes="rate = 10.0\nposition_sigma = 0.0", extra=""):
    """A raw suite with every key (all are required), some of them replaced."""
    f = dict(line.split(" = ") for line in fixes.split("\n"))
    full = {"rate": "10.0", "position_sigma": "0.0", "heading_sigma": "0.0", "latency": "0.0", "dropout": "0.0", **f}
    return (f'kind = "raw"\n[encoders]\ncounts_per_rev = {cpr}\n[gyro]\n{gyro}\nbias = 0.0\nbias_walk = 0.0\n{extra}'
            "[fixes]\n" + "\n".join(f"{k} = {v}" for k, v in full.items()))


@pytest.mark.parametrize("text, key", [
    ('kind = "magic"', "kind"),
    ('kind = "ideal"\n[gyro]\nnoise_density = 1.0', "gyro"),
    ('kind = "raw"\n[encoders]\ncounts_per_rev = 4096\n[gyro]\nnoise_density = 0.0\n', "fixes"),
    (_raw_toml(cpr="40.5"), "encoders.counts_per_rev"),
    (_raw_toml(cpr="0"), "encoders.counts_per_rev"),
    (_raw_toml(gyro="noise_density = -1.0"), "gyro.noise_density"),
    (_raw_toml(fixes="rate = 0.0"), "fixes.rate"),
    (_raw_toml(fixes="dropout = 1.0"), "fixes.dropout"),
    (_raw_toml(fixes="latency = 5.0"), "fixes.latency"),
    (_raw_toml(extra="what = 1\n"), "gyro.what"),
])
def test_a_bad_sensors_file_names_the_file_and_the_key(tmp_path, text, key):
    f = tmp_path / "s.toml"
    f.write_text(text)
    with pytest.raises(InputError) as err:
        load_suite(f)
    assert err.value.file == str(f) and err.value.key == key


def _raw(**changes) -> SensorSuite:
    base = dict(name="t", kind="raw", counts_per_rev=1000, gyro_noise_density=0.0, gyro_bias=0.0, gyro_bias_walk=0.0,
                fix_rate=100.0, fix_position_sigma=0.0, fix_heading_sigma=0.001, fix_latency=0.005, fix_dropout=0.0)
    return SensorSuite(**{**base, **changes})


def _drive(model, controller, suite: SensorSuite, n: int, seed: int = 0):
    """The sensor stage alone along a synthetic truth: (truths, measurements, the gyro heading)."""
    sc = load_scenario("example1")
    sc = sc.replace(slip=tuple(type(sig)() for sig in sc.slip))  # no slip: the yaw rate is r (phi_R' - phi_L') / (2 b)
    d = LoopDefinition(model, controller, sc, RATE, sensors=suite)
    theta = np.r_[[model.params[k] for k in d.param_keys], 1.0, 0.0, 0.0, 0.0, 20.0, stage.theta_values(suite, RATE, (0, 0, 0))]
    t = np.arange(n + 1) / RATE
    # A smooth truth: wheels accelerating, the heading their integral (the rectangle rule the gyro's is).
    wheels = np.column_stack([3.0 + np.sin(3 * t), 2.0 + 0.5 * np.cos(2 * t)])
    r, b = model.params["r"], model.params["b"]
    heading = np.r_[0.0, np.cumsum(r * (wheels[:-1, 0] - wheels[:-1, 1]) / (2 * b)) / RATE]
    xs = np.column_stack([0.3 * t, 0.1 * np.sin(t), heading, wheels])
    draws = np.random.default_rng(seed).standard_normal((n, d.n_draws))
    sens = stage.initial_state(suite, RATE, xs[0, :3])
    meas = []
    for k in range(n):
        m, mid = d.sensors(xs[k], sens, draws[k], k, theta)
        sens = np.array(d.advance(mid, xs[k], xs[k + 1])).ravel()
        meas.append(np.array(m).ravel())
    return xs[:n], np.array(meas)


def test_encoders_count_whole_steps_and_fixes_come_at_their_rate_with_their_latency(model, controller):
    suite = _raw()
    xs, meas = _drive(model, controller, suite, 600)
    step = 2 * math.pi / suite.counts_per_rev
    counts = meas[1:, 3:5] * (1 / RATE) / step
    assert np.allclose(counts, np.round(counts), atol=1e-6)  # differenced counts: whole numbers of steps
    L, P = suite.latency_samples(RATE), suite.fix_period_samples(RATE)
    changes = np.flatnonzero(np.any(np.diff(meas[:, :2], axis=0) != 0, axis=1)) + 1
    assert set(changes) <= set(range(0, 600, P)) and len(changes) >= 600 // P - 1
    for k in changes:  # no noise: each fix is exactly the pose of L samples ago
        assert np.allclose(meas[k, :2], xs[k - L, :2], atol=0, rtol=0)


def test_the_gyro_heading_integrates_bias_and_noise_without_heading_fixes(model, controller):
    suite = _raw(fix_heading_sigma=0.0, gyro_bias=0.01, gyro_noise_density=1e-3)
    xs, meas = _drive(model, controller, suite, 2000)
    drift = meas[-1, 2] - xs[-1, 2]  # meas at k holds the integral up to and including sample k
    expected = 0.01 * 2.0 + (xs[-1, 2] - xs[-2, 2])
    # 2 s of a 0.01 rad/s bias, plus a random walk of 1e-3 sqrt(2) rad: within 4 of its sigma.
    assert abs(drift - expected) <= 4 * 1e-3 * math.sqrt(2.0)


def test_fixes_are_lost_at_the_dropout_rate(model, controller):
    suite = _raw(fix_dropout=0.3, fix_rate=1000.0, fix_latency=0.0)
    _, meas = _drive(model, controller, suite, 3000, seed=2)
    held = np.all(np.diff(meas[:, :2], axis=0) == 0, axis=1).mean()  # the truth moves every sample
    assert abs(held - 0.3) < 0.03


def test_the_ideal_suite_is_the_exact_state(model, controller):
    xs, meas = _drive(model, controller, load_suite("ideal"), 50)
    assert np.array_equal(xs, meas)


def test_the_ekf_firmware_turns_lab_noise_into_far_less_torque_than_holding_the_fixes():
    """The derived EKF and the wheel-speed observer against the baseline, Example 1, lab sensors, 30 N m."""
    import wmr_codegen

    hold = wmr_codegen.simulate("example1", sensors="lab", estimator="hold", tau_max=30.0, seed=1).summary
    ekf = wmr_codegen.simulate("example1", sensors="lab", estimator="ekf", tau_max=30.0, seed=1).summary
    assert max(ekf["tau_variation"]) < max(hold["tau_variation"]) / 10
    # The tracking error stays within the paper's Example 1 bound ...
    assert ekf["steady_state_max_abs_e"][0] <= 0.025 and ekf["steady_state_max_abs_e"][1] <= 0.013
    assert ekf["estimator"] == "ekf" and ekf["sensors"] == "lab" and hold["estimator"] == "hold"


@pytest.mark.parametrize("suite", ["lab", "field"])
def test_the_slip_aware_ekf_estimates_the_pose_better_than_the_generic_one(suite):
    """In the loop, Example 1 with its slips (31): the derived EKF against robot_localization's kind."""
    import wmr_codegen

    err = {est: wmr_codegen.simulate("example1", sensors=suite, estimator=est, tau_max=30.0, seed=2).summary
           for est in ("ekf", "cv")}
    assert err["ekf"]["estimator_rms_position_error"] < err["cv"]["estimator_rms_position_error"] / 2
    assert err["ekf"]["estimator_rms_heading_error"] < err["cv"]["estimator_rms_heading_error"]
    if suite == "lab":  # the issue's accuracy goal for lab sensors: steady-state RMS <= 1 mm
        assert err["ekf"]["estimator_rms_position_error"] <= 1e-3


def test_the_ekf_firmware_does_not_diverge_when_the_fixes_get_better():
    """Fixes of 1 um with the lab suite's 7 ms latency: the shifted fix's error (the delay times
    the slips' error) is in R, so the filter stays at a fraction of a millimetre. Without it the
    estimate left by kilometres within a second (DECISIONS section 13)."""
    import dataclasses

    import wmr_codegen
    from wmr_codegen.sensors.suite import load_suite

    suite = dataclasses.replace(load_suite("lab"), fix_position_sigma=1e-6)
    s = wmr_codegen.simulate("example1", sensors=suite, tau_max=30.0, seed=1, duration=6.0).summary
    # 6 s is the transient (status wheel_speed_bound): what matters is that the estimate held
    assert s["finished"] and s["status"] != "estimator_diverged" and s["estimator_rms_position_error"] < 5e-4
