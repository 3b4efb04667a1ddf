"""Late fixes: the estimator runs L samples behind the present and fuses each fix at its own time.

Before, a fix of L samples ago was moved forward by the estimate's own motion and fused as if it
measured the present. With more than one fix in flight (latency > fix period) the innovation
fix - (estimate then) was computed against an estimate that did not yet hold the corrections of
the fixes fused since, so each was applied again: a gain of about (fixes in flight) times the
Kalman gain, and past about 3 fixes in flight the filter diverged (lab suite at 20 ms: 8.6 km of
RMS error after 2 s, status "ok"). docs/DECISIONS.md, "The delayed-horizon estimator".
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from _estimator_frames import drive
from wmr_codegen.errors import InputError
from wmr_codegen.estimator.firmware import build_firmware, initial_state
from wmr_codegen.estimator.functions import load_functions
from wmr_codegen.sensors.stage import firmware_param_values
from wmr_codegen.sensors.suite import MAX_DELAY_SAMPLES, load_suite

DT = 1e-3


@pytest.fixture(scope="module")
def fns():
    return load_functions().functions


@pytest.fixture(scope="module")
def params():
    return firmware_param_values(load_suite("lab"), 1000.0)


def _run(fw, frames, params, pose0=(0.0, 0.0, 0.0)):
    """The firmware step over the frames: (meas (n, 5), states (n, N)), by one mapaccum."""
    import casadi as ca

    n = len(frames)
    acc = ca.Function("acc", [fw.step.sx_in(0), fw.step.sx_in(1)], list(reversed(fw.step(fw.step.sx_in(0), fw.step.sx_in(1), params, DT))))
    run = acc.mapaccum("run", n)
    states, meas = run(initial_state(fw.kind, fw.latency, pose0), frames.T)
    return np.array(meas).T, np.array(states).T


@pytest.mark.parametrize("latency, period", [(7, 5), (20, 5), (50, 5), (12, 1)])
def test_the_ekf_behind_the_present_is_the_zero_latency_ekf_on_the_same_fixes_bit_for_bit(fns, params, latency, period):
    """With L samples of latency, the EKF inside the firmware is, sample for sample, the
    zero-latency EKF L samples earlier fed the same inputs and fixes: the fixes are fused at
    their own time, exactly, however many are in flight (here up to 10)."""
    frames, _ = drive(3000, seed=3, latency=latency, period=period)
    late = build_firmware(fns, "ekf", latency, True)
    now = build_firmware(fns, "ekf", 0, True)
    # The zero-latency filter first sees L frames of rest (no increment, no rate: what the late
    # filter's input buffer holds at the start) with the fixes the late one gets meanwhile, then
    # the real inputs with each fix L samples earlier than the late filter gets it.
    rest = np.zeros((latency, 7))
    rest[:, 0:2] = frames[0, 0:2]
    rest[:, 3:7] = frames[:latency, 3:7]
    early = frames.copy()
    early[:-latency, 3:7] = frames[latency:, 3:7]
    early[-latency:, 6] = 0
    _, s_late = _run(late, frames, params)
    _, s_now = _run(now, np.vstack([rest, early]), params)
    n = late.n_xi + late.n_xi**2
    assert np.array_equal(s_late[:, :n].view(np.uint64), s_now[: len(frames), :n].view(np.uint64))


def test_the_present_estimate_is_the_late_ekf_moved_by_the_inputs_since(fns, params):
    """Without a fix in the last 2 L samples, the output predictor's pose is the EKF's estimate
    (L samples behind) propagated by the L buffered inputs through the same kinematics: the
    exact re-propagation, to rounding. (A fix changes the EKF's rates; the output poses of the
    window were propagated with the old ones, and the difference is corrected over the next L
    samples, one sample each.)"""
    import casadi as ca

    L, period = 30, 100
    frames, _ = drive(2000, seed=5, latency=L, period=period, dropout=0.0)
    fw = build_firmware(fns, "ekf", L, True)
    meas, states = _run(fw, frames, params)
    sl = fw.slices()
    q_params = ca.vertcat(params[0:2], params[4:8])
    checked = 0
    for k in range(L + 200, 2000, 97):
        if frames[k - 2 * L + 1 : k + 1, 6].any():
            continue
        xi = states[k, sl["xi"]].copy()
        inputs = states[k, sl["inputs"]].reshape(L, 3)[::-1]  # oldest first: u_{k-L+1} .. u_k
        for u in inputs:
            xi = np.array(fns["ekf_model"](xi, u, q_params, DT)[0]).ravel()
        assert np.abs(meas[k, :2] - xi[:2]).max() < 1e-9 and abs(meas[k, 2] - xi[2]) < 1e-12, k
        checked += 1
    assert checked >= 5


@pytest.mark.parametrize("latency_ms, rate", [(20, 200.0), (40, 100.0), (7, 1000.0)])
def test_fixes_in_flight_do_not_make_the_estimator_diverge_in_the_loop(latency_ms, rate):
    """Cells that diverged before (4, 4 and 7 fixes in flight) in the compiled loop: 8.6 km,
    10 m and 2e145 m of RMS error after 2 s. The slips of (31) change by up to 1 m/s^2, and
    nothing on board measures the mean slip, so the present pose is extrapolated over the
    latency T with an error of about |s'| T^2 / 2 (0.8 mm at 40 ms): bounded, not diverging."""
    import wmr_codegen

    suite = dataclasses.replace(load_suite("lab"), fix_latency=latency_ms * 1e-3, fix_rate=rate)
    run = wmr_codegen.simulate("example1", sensors=suite, duration=3.0, tau_max=30.0, seed=1)
    s = run.summary
    assert np.isfinite(run.result.meas).all()
    assert s["estimator_rms_position_error"] < 3e-3, s["estimator_rms_position_error"]
    assert s["estimator_rms_heading_error"] < 3e-3, s["estimator_rms_heading_error"]


def test_a_delay_line_longer_than_the_limit_is_refused_with_the_file_and_the_key(tmp_path):
    """The delay lines are compiled into the loop; their compile time grows faster than their
    length (1 s at 1 kHz took 42 s, at 5 kHz over 300 s): refused up front, in one line."""
    f = tmp_path / "late.toml"
    f.write_text((load_suite("lab").to_toml()).replace("latency = 0.007", "latency = 0.6"))
    suite = load_suite(f)
    assert suite.latency_samples(100.0) == 60
    with pytest.raises(InputError) as err:
        suite.latency_samples(1000.0)
    assert str(f) in str(err.value) and "fixes.latency" in str(err.value) and str(MAX_DELAY_SAMPLES) in str(err.value)


_CONSTANT_SLIPS = """
duration = 10.0
steady_state_from = 5.0
initial_pose = [0.0, 0.0, 0.0]
[target.x]
offset = 4.0
rate = 0.4
[target.y]
offset = -0.5
rate = 0.3
[slip.gamma_R]
offset = 0.3
[slip.gamma_L]
offset = -0.2
[slip.eta]
offset = 0.3
"""
RATES, IN_FLIGHT = (20.0, 100.0, 200.0, 1000.0), (1, 2, 3, 5, 10)


def _grid(scenario, duration):
    import wmr_codegen

    lab, out = load_suite("lab"), {}
    for rate in RATES:
        for n in IN_FLIGHT:
            suite = dataclasses.replace(lab, fix_rate=rate, fix_latency=n / rate)
            s = wmr_codegen.simulate(scenario, sensors=suite, duration=duration, tau_max=30.0, seed=1).summary
            out[rate, n] = s["estimator_rms_position_error"]
    return out


@pytest.mark.slow
def test_the_latency_grid_stays_within_3x_of_one_fix_in_flight_when_the_slips_are_what_the_ekf_models(tmp_path):
    """Fix rate 20 Hz-1 kHz x 1-10 fixes in flight (latency up to 0.5 s), constant slips (the
    random walks of the EKF's model): every cell within 3x of its rate's 1-fix-in-flight cell."""
    f = tmp_path / "constant_slips.toml"
    f.write_text(_CONSTANT_SLIPS)
    grid = _grid(f, 10.0)
    for (rate, n), rms in grid.items():
        assert np.isfinite(rms) and rms <= 3 * grid[rate, 1], (rate, n, rms, grid[rate, 1])


@pytest.mark.slow
def test_the_latency_grid_under_the_slips_of_31_is_bounded_by_the_extrapolation_floor():
    """The same grid under (31), whose mean slip s changes by up to |s'| = 1.06 m/s^2: the
    present pose is the EKF's (T = latency behind) moved by the encoders and the gyro, which do
    not see s, so the extrapolation errs by about |s'| T^2 / 2 (33 mm at 0.25 s). Every cell
    stays within 3x of (its rate's 1-fix-in-flight error + that floor)."""
    grid = _grid("example1", 6.0)
    for (rate, n), rms in grid.items():
        T = n / rate
        assert np.isfinite(rms) and rms <= 3 * (grid[rate, 1] + 1.06 * T**2 / 2), (rate, n, rms)


@pytest.mark.slow
@pytest.mark.parametrize("impl", ["c", "c-float"])
def test_the_exported_estimator_keeps_4_fixes_in_flight_bounded_in_both_precisions(impl, tmp_path):
    """The C estimator (double and float32) with the C controller, lab suite at 20 ms."""
    from wmr_codegen.sim.results import summarize
    from wmr_codegen.sim.single import run_single

    f = tmp_path / "lab20ms.toml"
    f.write_text(load_suite("lab").to_toml().replace("latency = 0.007", "latency = 0.02"))
    one = run_single("example1", controller_impl=impl, sensors=f, duration=3.0, tau_max=30.0, seed=1)
    rms = summarize(one.result, one.scenario, one.criteria)["estimator_rms_position_error"]
    assert rms < 2e-3, rms
